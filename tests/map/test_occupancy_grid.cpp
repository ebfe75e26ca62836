#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <random>
#include <set>
#include <string>
#include <thread>
#include <unordered_map>

#include "bubble/core/error.hpp"
#include "bubble/map/detail/dda.hpp"
#include "bubble/map/occupancy_grid.hpp"
#include "scenes.hpp"

#include <sched.h>

using bubble::Aabb;
using bubble::PointCloud;
using bubble::Vec3d;
using bubble::Vec3f;
using bubble::map::CellKey;
using bubble::map::CellKeyHash;
using bubble::map::CellState;
using bubble::map::MapChange;
using bubble::map::OccupancyGrid;
using bubble::map::OccupancyGridParams;

namespace {

// Room walls just inside the wall cells (x, y in [-3.001, 3.001], z in
// [-1.001, 2.001] at 0.1 m), so rays barely graze wall cells they do not end in.
const Vec3d kLo(-3.001, -3.001, -1.001), kHi(3.001, 3.001, 2.001);
const Vec3d kOrigin(0.013, 0.027, 0.511);

using Snapshot = std::unordered_map<CellKey, CellState, CellKeyHash>;
Snapshot snapshot(const OccupancyGrid& g) {
  Snapshot s;
  g.forEachKnownCell([&](const CellKey& k, CellState st) { s[k] = st; });
  return s;
}

bool isWallKey(const CellKey& k) {
  return k.x == -31 || k.x == 30 || k.y == -31 || k.y == 30 || k.z == -11 || k.z == 20;
}
bool isInteriorKey(const CellKey& k) {
  return k.x > -31 && k.x < 30 && k.y > -31 && k.y < 30 && k.z > -11 && k.z < 20;
}

}  // namespace

TEST(OccupancyGrid, BoxRoomInteriorFreeWallsOccupiedOutsideUnknown) {
  OccupancyGrid g;
  const PointCloud scan = bubble::test::roomScan(kLo, kHi, kOrigin, 20000, 1);
  const MapChange ch = g.integrate(scan);
  EXPECT_EQ(ch.points_integrated, 20000u);
  EXPECT_EQ(ch.points_dropped_nonfinite, 0u);
  EXPECT_EQ(ch.points_beyond_range, 0u);
  for (const Vec3f& p : scan.points) EXPECT_EQ(g.state(p.cast<double>()), CellState::Occupied);
  std::size_t wall_known = 0, wall_occ = 0;
  g.forEachKnownCell([&](const CellKey& k, CellState s) {
    ASSERT_TRUE(isInteriorKey(k) || isWallKey(k)) << k.x << " " << k.y << " " << k.z;
    if (isInteriorKey(k)) {
      EXPECT_EQ(s, CellState::Free);
    } else {
      ++wall_known;
      wall_occ += s == CellState::Occupied;
    }
  });
  EXPECT_GT(wall_known, 1000u);
  EXPECT_GT(static_cast<double>(wall_occ) / static_cast<double>(wall_known), 0.95);
  EXPECT_EQ(g.state(g.coordToKey(kOrigin)), CellState::Free);
  EXPECT_EQ(g.state(Vec3d(5, 0, 0)), CellState::Unknown);
  EXPECT_EQ(g.knownCellCount(), snapshot(g).size());
}

TEST(OccupancyGrid, EarlyTerminationClearsNearlyTheExactFreeSet) {
  OccupancyGridParams exact_p;
  exact_p.early_termination_cells = 0;
  OccupancyGrid fast, exact(exact_p);  // default: early termination after 8 cells
  const PointCloud scan = bubble::test::roomScan(kLo, kHi, kOrigin, 20000, 2);
  const MapChange cf = fast.integrate(scan);
  const MapChange ce = exact.integrate(scan);
  EXPECT_LT(cf.cells_visited, ce.cells_visited);
  const Snapshot se = snapshot(exact), sf = snapshot(fast);
  std::size_t free_exact = 0, free_both = 0;
  for (const auto& kv : se)
    if (kv.second == CellState::Free) {
      ++free_exact;
      auto it = sf.find(kv.first);
      free_both += it != sf.end() && it->second == CellState::Free;
    }
  // Never clears a cell the exact traversal does not clear...
  for (const auto& kv : sf) {
    auto it = se.find(kv.first);
    ASSERT_TRUE(it != se.end());
    if (kv.second == CellState::Occupied) {
      EXPECT_EQ(it->second, CellState::Occupied);
    }
  }
  // ...and misses only slivers.
  EXPECT_GT(static_cast<double>(free_both) / static_cast<double>(free_exact), 0.99);
}

namespace {
// Brute-force oracle: cells whose box the segment a-b intersects (slab test),
// for segments that do not pass within 1e-6 of a cell edge.
std::set<CellKey> segmentCellsBrute(const OccupancyGrid& g, const Vec3d& a, const Vec3d& b) {
  std::set<CellKey> out;
  const CellKey ka = g.coordToKey(a), kb = g.coordToKey(b);
  const double r = g.resolution();
  for (int x = std::min(ka.x, kb.x); x <= std::max(ka.x, kb.x); ++x)
    for (int y = std::min(ka.y, kb.y); y <= std::max(ka.y, kb.y); ++y)
      for (int z = std::min(ka.z, kb.z); z <= std::max(ka.z, kb.z); ++z) {
        const Vec3d lo(x * r, y * r, z * r), hi = lo + Vec3d::Constant(r);
        double t0 = 0, t1 = 1;
        bool ok = true;
        for (int i = 0; i < 3 && ok; ++i) {
          const double d = b[i] - a[i];
          if (std::abs(d) < 1e-15) {
            ok = a[i] >= lo[i] && a[i] < hi[i];
          } else {
            double u0 = (lo[i] - a[i]) / d, u1 = (hi[i] - a[i]) / d;
            if (u0 > u1) std::swap(u0, u1);
            t0 = std::max(t0, u0);
            t1 = std::min(t1, u1);
            ok = t0 < t1;
          }
        }
        if (ok) out.insert(CellKey(x, y, z));
      }
  return out;
}
}  // namespace

TEST(OccupancyGrid, ExactTraversalMatchesBruteForceSegmentCells) {
  OccupancyGridParams p;
  p.early_termination_cells = 0;
  p.max_range_m = 100.0;
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-2.0, 2.0);
  for (int trial = 0; trial < 60; ++trial) {
    OccupancyGrid g(p);
    PointCloud pc;
    pc.sensor_pose.position = Vec3d(u(rng), u(rng), u(rng));
    const Vec3d end = pc.sensor_pose.position + 1.5 * bubble::test::randomUnit(rng) * (0.2 + std::abs(u(rng)));
    pc.points.push_back(end.cast<float>());
    const Vec3d endd = pc.points[0].cast<double>();
    g.integrate(pc);
    const std::set<CellKey> expect = segmentCellsBrute(g, pc.sensor_pose.position, endd);
    std::set<CellKey> got;
    g.forEachKnownCell([&](const CellKey& k, CellState) { got.insert(k); });
    EXPECT_EQ(got, expect) << "trial " << trial;
    EXPECT_EQ(g.state(g.coordToKey(endd)), CellState::Occupied);
  }
}

TEST(OccupancyGrid, MaxRangeRaysClearUpToRangeAndMarkNoHit) {
  OccupancyGridParams p;
  p.max_range_m = 5.0;
  OccupancyGrid g(p);
  PointCloud pc;
  pc.sensor_pose.position = Vec3d(0.05, 0.05, 0.05);
  for (int i = 0; i < 50; ++i) {
    const double a = 0.02 * i;
    pc.points.push_back(Vec3f(50.0f * static_cast<float>(std::cos(a)), 50.0f * static_cast<float>(std::sin(a)), 0.05f));
  }
  pc.points.push_back(Vec3f(0.05f, 3.05f, 0.05f));  // one real hit within range
  const MapChange ch = g.integrate(pc);
  EXPECT_EQ(ch.points_beyond_range, 50u);
  EXPECT_EQ(ch.points_integrated, 51u);
  EXPECT_EQ(ch.newly_occupied.size(), 1u);
  g.forEachKnownCell([&](const CellKey& k, CellState s) {
    const Vec3d c = g.keyToCoord(k);
    EXPECT_LE((c - pc.sensor_pose.position).norm(), 5.0 + 0.1 * std::sqrt(3.0));
    if (s == CellState::Occupied) {
      EXPECT_EQ(k, g.coordToKey(Vec3d(0.05, 3.05, 0.05)));
    }
  });
  EXPECT_TRUE(g.isFree(Vec3d(4.8, 0.05, 0.05)));
  EXPECT_TRUE(g.isUnknown(Vec3d(5.3, 0.05, 0.05)));
}

TEST(OccupancyGrid, NonFinitePointsDroppedAndCounted) {
  OccupancyGrid g, ref;
  PointCloud clean = bubble::test::roomScan(kLo, kHi, kOrigin, 500, 9);
  PointCloud dirty = clean;
  const float nan = std::numeric_limits<float>::quiet_NaN(), inf = std::numeric_limits<float>::infinity();
  dirty.points.insert(dirty.points.begin() + 10, Vec3f(nan, 0, 0));
  dirty.points.insert(dirty.points.begin() + 20, Vec3f(0, inf, 0));
  dirty.points.push_back(Vec3f(0, 0, -inf));
  const MapChange a = g.integrate(dirty);
  const MapChange b = ref.integrate(clean);
  EXPECT_EQ(a.points_dropped_nonfinite, 3u);
  EXPECT_EQ(a.points_integrated, 500u);
  EXPECT_EQ(a.changed_cells.size(), b.changed_cells.size());
  EXPECT_EQ(snapshot(g), snapshot(ref));
}

TEST(OccupancyGrid, EmptyScanChangesNothing) {
  OccupancyGrid g;
  PointCloud pc;
  pc.sensor_pose.position = Vec3d(1, 2, 3);
  const MapChange ch = g.integrate(pc);
  EXPECT_TRUE(ch.empty());
  EXPECT_TRUE(ch.bbox.isEmpty());
  EXPECT_EQ(g.knownCellCount(), 0u);
  g.integrate(bubble::test::roomScan(kLo, kHi, kOrigin, 300, 3));
  const Snapshot before = snapshot(g);
  EXPECT_TRUE(g.integrate(pc).empty());
  EXPECT_EQ(snapshot(g), before);
}

TEST(OccupancyGrid, BadOriginThrowsAndLeavesGridUnchanged) {
  OccupancyGrid g;
  PointCloud pc = bubble::test::roomScan(kLo, kHi, kOrigin, 100, 3);
  pc.sensor_pose.position.x() = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW(g.integrate(pc), bubble::InvalidArgument);
  pc.sensor_pose.position = Vec3d(1e9, 0, 0);
  EXPECT_THROW(g.integrate(pc), bubble::InvalidArgument);
  EXPECT_EQ(g.knownCellCount(), 0u);
}

TEST(OccupancyGrid, ChangeReportMatchesStateDiffOverRandomScans) {
  OccupancyGrid g;
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-2.5, 2.5);
  // Random clutter: a few boxes inside the room, scanned from random spots.
  for (int s = 0; s < 12; ++s) {
    const Snapshot before = snapshot(g);
    const Vec3d o(u(rng), u(rng), 0.2 * u(rng) + 0.5);
    PointCloud pc = bubble::test::roomScan(kLo, kHi, o, 1500, 100 + s);
    // Shorten some rays so cells flip between free and occupied over time.
    for (std::size_t i = 0; i < pc.points.size(); i += 3)
      pc.points[i] = (o + (pc.points[i].cast<double>() - o) * (0.3 + 0.2 * (s % 3))).cast<float>();
    const MapChange ch = g.integrate(pc);
    const Snapshot after = snapshot(g);
    std::set<CellKey> diff, occ, freed;
    for (const auto& kv : after) {
      auto it = before.find(kv.first);
      const CellState old = it == before.end() ? CellState::Unknown : it->second;
      if (old != kv.second) {
        diff.insert(kv.first);
        if (kv.second == CellState::Occupied) occ.insert(kv.first);
        if (old == CellState::Occupied) freed.insert(kv.first);
      }
    }
    EXPECT_EQ(after.size(), g.knownCellCount());
    const std::set<CellKey> reported(ch.changed_cells.begin(), ch.changed_cells.end());
    EXPECT_EQ(reported.size(), ch.changed_cells.size()) << "a cell reported twice";
    EXPECT_EQ(reported, diff);
    std::set<CellKey> rocc, rfree;
    for (const Vec3d& c : ch.newly_occupied) rocc.insert(g.coordToKey(c));
    for (const Vec3d& c : ch.newly_freed) rfree.insert(g.coordToKey(c));
    EXPECT_EQ(rocc, occ);
    EXPECT_EQ(rfree, freed);
    for (const CellKey& k : diff) EXPECT_TRUE(ch.bbox.contains(g.keyToCoord(k)));
    // changed_chunks: exactly the chunks of the changed cells, each once.
    std::set<std::uint64_t> chunks_of_diff;
    for (const CellKey& k : diff) chunks_of_diff.insert(bubble::map::detail::chunkOfKey(k.x, k.y, k.z));
    const std::set<std::uint64_t> rchunks(ch.changed_chunks.begin(), ch.changed_chunks.end());
    EXPECT_EQ(rchunks.size(), ch.changed_chunks.size()) << "a chunk reported twice";
    EXPECT_EQ(rchunks, chunks_of_diff);
    // The per-chunk state bitmasks agree with the cell words everywhere.
    std::size_t free_bits = 0, occ_bits = 0;
    for (const CellKey& k : std::set<CellKey>(diff)) {
      const bubble::map::detail::GridChunk* c = g.findChunk(k);
      ASSERT_NE(c, nullptr);
      for (int i = 0; i < bubble::map::detail::kChunkCells; ++i) {
        const std::uint8_t st = bubble::map::detail::cellState(c->cell[i]);
        ASSERT_EQ((c->free_bits[i >> 6] >> (i & 63)) & 1u, st == 1 ? 1u : 0u);
        ASSERT_EQ((c->occ_bits[i >> 6] >> (i & 63)) & 1u, st == 2 ? 1u : 0u);
      }
      break;  // one whole chunk per scan; every known cell is checked below
    }
    g.forEachKnownCell([&](const CellKey& k, CellState st) {
      const bubble::map::detail::GridChunk* c = g.findChunk(k);
      const int i = bubble::map::detail::localIndexOfKey(k.x, k.y, k.z);
      const bool fb = (c->free_bits[i >> 6] >> (i & 63)) & 1u, ob = (c->occ_bits[i >> 6] >> (i & 63)) & 1u;
      EXPECT_EQ(fb, st == CellState::Free);
      EXPECT_EQ(ob, st == CellState::Occupied);
      free_bits += fb;
      occ_bits += ob;
    });
    EXPECT_EQ(free_bits + occ_bits, g.knownCellCount());
  }
}

TEST(OccupancyGrid, FreeSpaceRangeClearsShortAndStillMarksHits) {
  OccupancyGridParams p;
  p.max_range_m = 8.0;
  p.free_space_range_m = 3.0;
  OccupancyGrid g(p);
  PointCloud pc;
  pc.sensor_pose.position = Vec3d(0.05, 0.05, 0.05);
  pc.points.push_back(Vec3f(6.05f, 0.05f, 0.05f));   // hit beyond the free range
  pc.points.push_back(Vec3f(0.05f, 2.05f, 0.05f));   // hit within it
  pc.points.push_back(Vec3f(0.05f, -20.0f, 0.05f));  // beyond max range
  const MapChange ch = g.integrate(pc);
  EXPECT_EQ(ch.points_beyond_range, 1u);
  EXPECT_EQ(ch.newly_occupied.size(), 2u);
  EXPECT_TRUE(g.isOccupied(Vec3d(6.05, 0.05, 0.05)));
  EXPECT_TRUE(g.isOccupied(Vec3d(0.05, 2.05, 0.05)));
  EXPECT_TRUE(g.isFree(Vec3d(2.9, 0.05, 0.05)));
  EXPECT_TRUE(g.isUnknown(Vec3d(3.3, 0.05, 0.05)));
  EXPECT_TRUE(g.isUnknown(Vec3d(5.9, 0.05, 0.05)));
  EXPECT_TRUE(g.isFree(Vec3d(0.05, 1.9, 0.05)));
  EXPECT_TRUE(g.isFree(Vec3d(0.05, -2.9, 0.05)));
  EXPECT_TRUE(g.isUnknown(Vec3d(0.05, -3.3, 0.05)));
  std::size_t free_cells = 0;
  g.forEachKnownCell([&](const CellKey& k, CellState s) {
    if (s == CellState::Free) {
      ++free_cells;
      EXPECT_LE((g.keyToCoord(k) - pc.sensor_pose.position).norm(), 3.0 + 0.1 * std::sqrt(3.0));
    }
  });
  EXPECT_GT(free_cells, 60u);
  // 0 and values above max range mean "= max_range_m".
  p.free_space_range_m = 0.0;
  EXPECT_DOUBLE_EQ(OccupancyGrid(p).freeSpaceRange(), 8.0);
  p.free_space_range_m = 50.0;
  EXPECT_DOUBLE_EQ(OccupancyGrid(p).freeSpaceRange(), 8.0);
}

TEST(OccupancyGrid, LogOddsFollowHitMissModelWithClamping) {
  OccupancyGrid g;
  const CellKey k(3, 0, 0);
  PointCloud hit;
  hit.sensor_pose.position = Vec3d(0.05, 0.05, 0.05);
  hit.points.push_back(Vec3f(0.35f, 0.05f, 0.05f));
  PointCloud pass = hit;
  pass.points[0] = Vec3f(1.05f, 0.05f, 0.05f);
  // Stored as 8-bit fixed point: within half a step of the exact values.
  const double tol = 0.5 * g.logOddsStep() + 1e-6;
  EXPECT_LT(g.logOddsStep(), 0.03);
  g.integrate(hit);
  EXPECT_NEAR(g.logOdds(k), std::log(0.7 / 0.3), tol);
  EXPECT_FLOAT_EQ(g.logOdds(k), g.logOddsHit());
  for (int i = 0; i < 30; ++i) g.integrate(hit);
  EXPECT_NEAR(g.logOdds(k), std::log(0.97 / 0.03), tol);  // clamped
  // From the upper clamp, misses of logit(0.4) = -0.405 flip it after
  // ceil(3.476 / 0.405) = 9 scans.
  int flips_after = 0;
  for (int i = 1; i <= 20 && g.isOccupied(k); ++i) {
    g.integrate(pass);
    flips_after = i;
  }
  EXPECT_EQ(flips_after, 9);
  EXPECT_TRUE(g.isFree(k));
  for (int i = 0; i < 30; ++i) g.integrate(pass);
  EXPECT_NEAR(g.logOdds(k), std::log(0.12 / 0.88), tol);
  // The reusing overload gives the same record as the returning one.
  OccupancyGrid g2 = g, g3 = g;
  MapChange reused;
  reused.changed_cells.resize(100);
  reused.points_integrated = 77;
  g2.integrate(hit, reused);
  const MapChange fresh = g3.integrate(hit);
  EXPECT_EQ(reused.changed_cells, fresh.changed_cells);
  EXPECT_EQ(reused.points_integrated, fresh.points_integrated);
  EXPECT_EQ(reused.newly_occupied, fresh.newly_occupied);
}

TEST(OccupancyGrid, KeysAndCheckedConversion) {
  OccupancyGrid g;
  std::mt19937 rng(2);
  std::uniform_real_distribution<double> u(-1000, 1000);
  for (int i = 0; i < 1000; ++i) {
    const Vec3d p(u(rng), u(rng), u(rng));
    CellKey k;
    ASSERT_TRUE(g.coordToKeyChecked(p, k));
    EXPECT_EQ(k, g.coordToKey(p));
    EXPECT_TRUE(g.cellBox(k).contains(p));
    EXPECT_EQ(g.coordToKey(g.keyToCoord(k)), k);
  }
  CellKey k(7, 7, 7);
  EXPECT_FALSE(g.coordToKeyChecked(Vec3d(std::nan(""), 0, 0), k));
  EXPECT_FALSE(g.coordToKeyChecked(Vec3d(0, 1e9, 0), k));
  EXPECT_EQ(k, CellKey(7, 7, 7));
  EXPECT_EQ(g.coordToKey(Vec3d(-0.01, -0.1, 0.0999)), CellKey(-1, -1, 0));
  EXPECT_EQ(g.state(Vec3d(std::nan(""), 0, 0)), CellState::Unknown);
  EXPECT_STREQ(bubble::map::toString(CellState::Occupied), "Occupied");
}

TEST(OccupancyGrid, ParamsValidateNamesTheField) {
  const auto expectField = [](OccupancyGridParams p, const char* field) {
    try {
      OccupancyGrid g(p);
      ADD_FAILURE() << "no throw for " << field;
    } catch (const bubble::InvalidArgument& e) {
      EXPECT_NE(std::string(e.what()).find(field), std::string::npos) << e.what();
    }
  };
  OccupancyGridParams p;
  p.resolution_m = 0;
  expectField(p, "OccupancyGridParams.resolution_m");
  p = {};
  p.free_space_range_m = -1.0;
  expectField(p, "OccupancyGridParams.free_space_range_m");
  p.free_space_range_m = std::numeric_limits<double>::quiet_NaN();
  expectField(p, "OccupancyGridParams.free_space_range_m");
  p = {};
  p.max_range_m = -1;
  expectField(p, "OccupancyGridParams.max_range_m");
  p = {};
  p.prob_hit = 0.4;
  expectField(p, "OccupancyGridParams.prob_hit");
  p = {};
  p.prob_miss = 0.6;
  expectField(p, "OccupancyGridParams.prob_miss");
  p = {};
  p.clamp_min_prob = 0.6;
  expectField(p, "OccupancyGridParams.clamp_min_prob");
  p = {};
  p.clamp_max_prob = 1.0;
  expectField(p, "OccupancyGridParams.clamp_max_prob");
  p = {};
  p.occupied_threshold_prob = 0.99;
  expectField(p, "OccupancyGridParams.occupied_threshold_prob");
  p = {};
  p.num_threads = 3;
  expectField(p, "OccupancyGridParams.num_threads");
  p = {};
  p.early_termination_cells = -1;
  expectField(p, "OccupancyGridParams.early_termination_cells");
}

TEST(OccupancyGrid, CastRayFindsFirstBlockingCell) {
  OccupancyGrid g;
  g.integrate(bubble::test::roomScan(kLo, kHi, kOrigin, 20000, 4));
  // Towards the +x wall: blocked at the wall cell.
  const auto h = g.castRay(kOrigin, Vec3d(2.9, 0.02, 0.5));
  EXPECT_FALSE(h.blocked);
  const auto w = g.castRay(kOrigin, Vec3d(4.0, 0.02, 0.5));
  ASSERT_TRUE(w.blocked);
  EXPECT_EQ(w.key.x, 30);
  EXPECT_EQ(w.state, CellState::Occupied);
  EXPECT_NEAR(w.point.x(), 3.0, 1e-9);
  // Unknown blocks only when asked.
  g.setCellState(CellKey(10, 0, 5), CellState::Unknown);
  const auto u1 = g.castRay(Vec3d(0.55, 0.05, 0.55), Vec3d(1.55, 0.05, 0.55), true);
  EXPECT_TRUE(u1.blocked);
  EXPECT_EQ(u1.state, CellState::Unknown);
  EXPECT_EQ(u1.key, CellKey(10, 0, 5));
  EXPECT_FALSE(g.castRay(Vec3d(0.55, 0.05, 0.55), Vec3d(1.55, 0.05, 0.55), false).blocked);
  EXPECT_TRUE(g.castRay(Vec3d(0, 0, 0), Vec3d(std::nan(""), 0, 0)).blocked);
}

TEST(OccupancyGrid, InflatedOccupancyMatchesBruteForce) {
  OccupancyGrid g;
  std::mt19937 rng(8);
  std::uniform_int_distribution<int> ki(-20, 20);
  std::vector<CellKey> occ;
  for (int i = 0; i < 60; ++i) {
    occ.emplace_back(ki(rng), ki(rng), ki(rng));
    g.setCellState(occ.back(), CellState::Occupied);
  }
  std::uniform_real_distribution<double> u(-2.2, 2.2), ur(0.0, 0.6);
  for (int i = 0; i < 3000; ++i) {
    const Vec3d p(u(rng), u(rng), u(rng));
    const double r = ur(rng);
    bool expect = false;
    for (const CellKey& k : occ) expect |= g.cellBox(k).squaredDistance(p) <= r * r;
    EXPECT_EQ(g.isOccupiedInflated(p, r), expect);
  }
}

TEST(OccupancyGrid, ForEachCellInBoxMatchesFilter) {
  OccupancyGrid g;
  g.integrate(bubble::test::roomScan(kLo, kHi, kOrigin, 5000, 6));
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-4, 4);
  for (int t = 0; t < 20; ++t) {
    Aabb box;
    box.expand(Vec3d(u(rng), u(rng), u(rng)));
    box.expand(Vec3d(u(rng), u(rng), u(rng)));
    if (t == 0) box = Aabb(Vec3d::Constant(-1e6), Vec3d::Constant(1e6));  // larger than the map
    std::set<CellKey> expect, got;
    g.forEachKnownCell([&](const CellKey& k, CellState) {
      if (box.contains(g.keyToCoord(k))) expect.insert(k);
    });
    g.forEachCellInBox(box, [&](const CellKey& k, CellState s) {
      EXPECT_EQ(s, g.state(k));
      EXPECT_TRUE(got.insert(k).second);
    });
    EXPECT_EQ(got, expect);
  }
  std::size_t n = 0;
  g.forEachCellInBox(Aabb(), [&](const CellKey&, CellState) { ++n; });
  EXPECT_EQ(n, 0u);
}

TEST(OccupancyGrid, SparseStorageRepresentsLargeRegionCheaply) {
  OccupancyGrid g;  // 0.1 m
  // Corners and centre of a 200 m x 200 m x 20 m region (8e8 cells dense).
  const std::vector<Vec3d> pts = {{-100, -100, 0}, {99.95, 99.95, 19.95}, {-100, 99.95, 0}, {0, 0, 10}};
  for (const Vec3d& p : pts) g.setCellState(g.coordToKey(p), CellState::Occupied);
  EXPECT_EQ(g.knownCellCount(), 4u);
  EXPECT_LT(g.memoryBytes(), 1u << 20);
  const Aabb b = g.knownBounds();
  EXPECT_NEAR(b.min.x(), -100, 1e-9);
  EXPECT_NEAR(b.max.x(), 100, 1e-9);
  EXPECT_NEAR(b.max.z(), 20, 1e-9);
  for (const Vec3d& p : pts) EXPECT_TRUE(g.isOccupied(p));
  // Copies are deep, clear() forgets everything.
  OccupancyGrid c = g;
  g.clear();
  EXPECT_EQ(g.knownCellCount(), 0u);
  EXPECT_TRUE(g.knownBounds().isEmpty());
  EXPECT_TRUE(c.isOccupied(pts[1]));
  c.setCellState(c.coordToKey(pts[1]), CellState::Unknown);
  EXPECT_EQ(c.knownCellCount(), 3u);
}

TEST(OccupancyGrid, ScanStampWrapAroundStaysExact) {
  // Stamps are 6 bits: a chunk revisited after many scans, and one visited at
  // every scan, must keep "updated by this scan" exact.
  OccupancyGridParams p;
  OccupancyGrid g(p);
  PointCloud pc;
  pc.sensor_pose.position = Vec3d(0.05, 0.05, 0.05);
  pc.points.push_back(Vec3f(0.45f, 0.05f, 0.05f));
  pc.points.push_back(Vec3f(0.45f, 0.05f, 0.05f));
  PointCloud far = pc;
  far.points[0] = Vec3f(20.05f, 0.05f, 0.05f);
  far.points[1] = Vec3f(20.05f, 0.05f, 0.05f);
  for (int i = 0; i < 300; ++i) {
    g.integrate(pc);
    if (i % 97 == 0) {
      // Each scan's log-odds step happens once per cell, however many rays.
      const float before = g.logOdds(CellKey(100, 0, 0));
      g.integrate(far);
      const float after = g.logOdds(CellKey(100, 0, 0));
      EXPECT_NEAR(after - before, before == 0.0f ? g.logOddsMiss() : std::max(g.logOddsMin() - before, g.logOddsMiss()), 1e-6);
    }
  }
  EXPECT_TRUE(g.isOccupied(Vec3d(0.45, 0.05, 0.05)));
  EXPECT_TRUE(g.isFree(Vec3d(0.25, 0.05, 0.05)));
  // 5 cells from pc, 201 (to 20.05 m: 0..200) share 4 cells with pc's ray.
  EXPECT_EQ(g.knownCellCount(), 201u);
}

// ---- ray order, the two halves, threads --------------------------------------

namespace {

struct CellRecord {
  CellKey key;
  CellState state;
  float logodds;
  bool operator==(const CellRecord& o) const { return key == o.key && state == o.state && logodds == o.logodds; }
};
/// Every known cell with its log-odds, in the grid's own iteration order
/// (chunk storage order), so equal lists also mean equal chunk order.
std::vector<CellRecord> cellList(const OccupancyGrid& g) {
  std::vector<CellRecord> out;
  g.forEachKnownCell([&](const CellKey& k, CellState s) { out.push_back({k, s, g.logOdds(k)}); });
  return out;
}

void expectSameChange(const MapChange& a, const MapChange& b, const std::string& what) {
  EXPECT_EQ(a.changed_cells, b.changed_cells) << what;
  EXPECT_EQ(a.newly_occupied, b.newly_occupied) << what;
  EXPECT_EQ(a.newly_freed, b.newly_freed) << what;
  EXPECT_EQ(a.changed_chunks, b.changed_chunks) << what;
  EXPECT_EQ(a.bbox.isEmpty(), b.bbox.isEmpty()) << what;
  if (!a.bbox.isEmpty() && !b.bbox.isEmpty()) {
    EXPECT_EQ(a.bbox.min, b.bbox.min) << what;
    EXPECT_EQ(a.bbox.max, b.bbox.max) << what;
  }
  EXPECT_EQ(a.points_integrated, b.points_integrated) << what;
  EXPECT_EQ(a.points_dropped_nonfinite, b.points_dropped_nonfinite) << what;
  EXPECT_EQ(a.points_beyond_range, b.points_beyond_range) << what;
  EXPECT_EQ(a.cells_visited, b.cells_visited) << what;
}

/// Scans of a cluttered 20 x 20 x 6 m room from a moving sensor, cones turning
/// through all directions (so the split plane falls on different axes and
/// sides), with rays beyond max range and a few non-finite points.
std::vector<PointCloud> clutterScans(int count, int rays, double range_m, unsigned seed) {
  static const OccupancyGrid truth =
      bubble::test::clutteredRoom(Vec3d(-10, -10, -1), Vec3d(10, 10, 5), 60, 77);
  std::mt19937 rng(seed);
  std::vector<PointCloud> out;
  for (int s = 0; s < count; ++s) {
    const double a = 1.3 * s;
    const Vec3d o(-6.0 + 2.1 * s, 0.7 * std::sin(a) + 0.03, 1.2 + 0.3 * std::cos(a));
    PointCloud pc = bubble::test::gridScan(truth, o, Vec3d(std::cos(a), std::sin(a), 0.2 * std::sin(2 * a)),
                                           0.7, range_m, rays, rng);
    pc.points.push_back(Vec3f(std::numeric_limits<float>::quiet_NaN(), 0, 0));
    out.push_back(pc);
  }
  return out;
}

}  // namespace

TEST(OccupancyGrid, OneAndTwoThreadsGiveIdenticalGridAndChanges) {
  const std::vector<PointCloud> scans = clutterScans(6, 4000, 7.0, 21);
  for (const int early : {8, 0, 1}) {
    for (const double free_range : {0.0, 3.0}) {
      OccupancyGridParams p1;
      p1.early_termination_cells = early;
      p1.free_space_range_m = free_range;
      p1.max_range_m = 7.0;
      OccupancyGridParams p2 = p1;
      p2.num_threads = 2;
      OccupancyGrid g1(p1), g2(p2);
      MapChange c2;  // reused, as the explorer does
      for (std::size_t s = 0; s < scans.size(); ++s) {
        const std::string what = "early " + std::to_string(early) + " free " + std::to_string(free_range) +
                                 " scan " + std::to_string(s);
        const MapChange c1 = g1.integrate(scans[s]);
        g2.integrate(scans[s], c2);
        EXPECT_GT(c1.points_beyond_range, 0u) << what;
        EXPECT_FALSE(c1.empty()) << what;
        expectSameChange(c1, c2, what);
        EXPECT_EQ(g1.knownCellCount(), g2.knownCellCount()) << what;
        EXPECT_EQ(g1.chunkCount(), g2.chunkCount()) << what;
        ASSERT_TRUE(cellList(g1) == cellList(g2)) << what;
      }
    }
  }
}

TEST(OccupancyGrid, SplitFeedbackIsGridStateThatCopiesAndMovesCarry) {
  // The split plane of a scan depends on the work the previous scans' halves
  // did (integrate()'s split feedback), i.e. on the grid's history. A copy or
  // a moved-to grid must continue exactly as the original would, on either
  // thread count, and the per-half work record must add up.
  const std::vector<PointCloud> scans = clutterScans(8, 4000, 7.0, 33);
  OccupancyGridParams p1;
  p1.max_range_m = 7.0;
  OccupancyGridParams p2 = p1;
  p2.num_threads = 2;
  OccupancyGrid g1(p1), g2(p2);
  for (std::size_t s = 0; s < 4; ++s) {
    const MapChange c1 = g1.integrate(scans[s]);
    const MapChange c2 = g2.integrate(scans[s]);
    expectSameChange(c1, c2, "scan " + std::to_string(s));
    for (const MapChange* c : {&c1, &c2}) {
      EXPECT_EQ(c->near_work.visits + c->far_work.visits, c->cells_visited);
      EXPECT_EQ(c->near_work.changes + c->far_work.changes, c->changed_cells.size());
    }
    EXPECT_EQ(c1.near_work.visits, c2.near_work.visits);
    EXPECT_EQ(c1.far_work.changes, c2.far_work.changes);
    EXPECT_EQ(c1.far_work.new_chunks, c2.far_work.new_chunks);
  }
  OccupancyGrid copy2 = g2;  // 2 threads, its own worker
  OccupancyGrid tmp = g1;
  OccupancyGrid moved1 = std::move(tmp);
  OccupancyGrid assigned(p2);
  assigned = g1;  // takes g1's params (1 thread) and history
  for (std::size_t s = 4; s < scans.size(); ++s) {
    const std::string what = "scan " + std::to_string(s);
    const MapChange ref = g1.integrate(scans[s]);
    expectSameChange(ref, g2.integrate(scans[s]), what + " (2 threads)");
    expectSameChange(ref, copy2.integrate(scans[s]), what + " (copy)");
    expectSameChange(ref, moved1.integrate(scans[s]), what + " (moved)");
    expectSameChange(ref, assigned.integrate(scans[s]), what + " (assigned)");
  }
  const auto cells = cellList(g1);
  EXPECT_TRUE(cellList(g2) == cells);
  EXPECT_TRUE(cellList(copy2) == cells);
  EXPECT_TRUE(cellList(moved1) == cells);
  EXPECT_TRUE(cellList(assigned) == cells);
}

TEST(OccupancyGrid, TwoThreadWorkerLifecycleAndOneCpu) {
  // The 2-thread grid's persistent worker: grids destroyed without ever
  // integrating, right after integrating, after clear(); integrate() called
  // from different threads in turn; and the process pinned to one CPU, where
  // the integrating thread usually finishes its near rays before the worker
  // runs and takes the far half over. The result is always the 1-thread one.
  const std::vector<PointCloud> scans = clutterScans(3, 2000, 7.0, 5);
  OccupancyGridParams p1;
  p1.max_range_m = 7.0;
  OccupancyGridParams p2 = p1;
  p2.num_threads = 2;
  std::vector<MapChange> ref;
  {
    OccupancyGrid g(p1);
    for (const PointCloud& pc : scans) ref.push_back(g.integrate(pc));
  }
  for (int i = 0; i < 10; ++i) {
    OccupancyGrid idle(p2);  // never integrates: no thread to stop
    OccupancyGrid g(p2);
    expectSameChange(ref[0], g.integrate(scans[0]), "short-lived grid " + std::to_string(i));
    if (i % 2) {
      g.clear();
      expectSameChange(ref[0], g.integrate(scans[0]), "after clear");
    }
  }
  {
    OccupancyGrid g(p2);
    for (std::size_t s = 0; s < scans.size(); ++s) {
      MapChange c;
      std::thread t([&] { c = g.integrate(scans[s]); });  // a different caller each scan
      t.join();
      expectSameChange(ref[s], c, "caller thread, scan " + std::to_string(s));
    }
  }
  cpu_set_t old_set;
  ASSERT_EQ(sched_getaffinity(0, sizeof(old_set), &old_set), 0);
  int cpu = 0;
  while (cpu < CPU_SETSIZE && !CPU_ISSET(cpu, &old_set)) ++cpu;
  cpu_set_t one;
  CPU_ZERO(&one);
  CPU_SET(cpu, &one);
  ASSERT_EQ(sched_setaffinity(0, sizeof(one), &one), 0);
  {
    OccupancyGrid g(p2);  // its worker inherits the one-CPU mask
    for (int round = 0; round < 3; ++round)
      for (std::size_t s = 0; s < scans.size(); ++s) {
        OccupancyGrid fresh(p2);
        expectSameChange(ref[0], fresh.integrate(scans[0]), "one CPU, fresh grid");
        if (round == 0) expectSameChange(ref[s], g.integrate(scans[s]), "one CPU, scan " + std::to_string(s));
      }
  }
  ASSERT_EQ(sched_setaffinity(0, sizeof(old_set), &old_set), 0);
}

TEST(OccupancyGrid, ExactScanEqualsUnionOfRayCellsAcrossTheSplit) {
  // Exact traversal (no early termination) makes the result independent of
  // the ray order and of where the scan is split: every cell of every ray's
  // DDA walk (end cell back to the sensor cell) is updated once, hits first.
  // The oracle walks each ray whole; the grid walks the far rays in two
  // pieces on two threads.
  const std::vector<PointCloud> scans = clutterScans(3, 1500, 6.0, 5);
  for (const int threads : {1, 2}) {
    for (const PointCloud& pc : scans) {
      OccupancyGridParams p;
      p.early_termination_cells = 0;
      p.max_range_m = 6.0;
      p.free_space_range_m = 4.0;
      p.num_threads = threads;
      OccupancyGrid g(p);
      g.integrate(pc);
      const Vec3d o = pc.origin();
      std::set<CellKey> hits, traversed;
      for (const Vec3f& pf : pc.points) {
        if (!pf.allFinite()) continue;
        const Vec3d pt = pf.cast<double>(), d = pt - o;
        const double dist = d.norm();
        if (dist <= p.max_range_m) hits.insert(g.coordToKey(pt));
        const Vec3d start = dist > 4.0 ? Vec3d(o + d * (4.0 / dist)) : pt;
        bubble::map::detail::Dda dda(start, o, 1.0 / p.resolution_m);
        while (true) {
          traversed.insert(CellKey(dda.key[0], dda.key[1], dda.key[2]));
          if (dda.done()) break;
          dda.advance();
        }
      }
      std::size_t known = 0;
      g.forEachKnownCell([&](const CellKey& k, CellState s) {
        ++known;
        if (hits.count(k)) {
          EXPECT_EQ(s, CellState::Occupied);
          EXPECT_NEAR(g.logOdds(k), g.logOddsHit(), 1e-6);
        } else {
          ASSERT_TRUE(traversed.count(k)) << k.x << " " << k.y << " " << k.z;
          EXPECT_EQ(s, CellState::Free);
          EXPECT_NEAR(g.logOdds(k), g.logOddsMiss(), 1e-6);
        }
      });
      std::set<CellKey> all = traversed;
      all.insert(hits.begin(), hits.end());
      EXPECT_EQ(known, all.size()) << threads << " threads";
    }
  }
}

TEST(OccupancyGrid, EarlyStopUpdatesASubsetOfTheExactCellsWithTheSameValues) {
  // On a map that had not seen the region before, an early-stopped ray
  // updates a prefix (from its end point) of the cells the exact walk
  // updates, with the same hit/miss: every cell it knows has the exact
  // state and log-odds, the occupied cells are exactly the same (hits are
  // applied before any ray), and it only leaves cells unknown ("holes").
  // On a map that already knows the region this no longer holds cell by cell:
  // a stopped ray does not lower the log-odds of the cells it skipped
  // (including a stale Occupied cell), which the exact walk would.
  const std::vector<PointCloud> scans = clutterScans(3, 3000, 7.0, 9);
  for (const PointCloud& pc : scans) {
    OccupancyGridParams pe;
    pe.early_termination_cells = 0;
    pe.max_range_m = 7.0;
    OccupancyGrid exact(pe);
    const MapChange ce = exact.integrate(pc);
    const std::set<CellKey> exact_changed(ce.changed_cells.begin(), ce.changed_cells.end());
    std::set<CellKey> exact_occ;
    exact.forEachKnownCell([&](const CellKey& k, CellState s) {
      if (s == CellState::Occupied) exact_occ.insert(k);
    });
    for (const int early : {1, 4, 8}) {
      for (const int threads : {1, 2}) {
        OccupancyGridParams p = pe;
        p.early_termination_cells = early;
        p.num_threads = threads;
        OccupancyGrid g(p);
        const MapChange c = g.integrate(pc);
        EXPECT_LT(c.cells_visited, ce.cells_visited);
        std::set<CellKey> occ;
        std::size_t mismatches = 0;
        g.forEachKnownCell([&](const CellKey& k, CellState s) {
          if (s == CellState::Occupied) occ.insert(k);
          mismatches += exact.state(k) != s || exact.logOdds(k) != g.logOdds(k);
        });
        EXPECT_EQ(mismatches, 0u) << "early " << early;
        EXPECT_EQ(occ, exact_occ) << "early " << early;
        EXPECT_LE(g.knownCellCount(), exact.knownCellCount());
        for (const CellKey& k : c.changed_cells) ASSERT_TRUE(exact_changed.count(k));
        EXPECT_EQ(c.newly_occupied.size(), ce.newly_occupied.size());
      }
    }
  }
}

TEST(OccupancyGrid, ChunkSlabsSurviveGrowthCopyMoveAndClear) {
  // 1500 chunks: past the geometric slabs into the 2 MiB-aligned huge-page
  // ones. Copies are deep, moves keep every chunk address valid, clear()
  // releases the slabs, and the grid integrates (on two threads) afterwards.
  OccupancyGridParams p;
  p.num_threads = 2;
  OccupancyGrid g(p);
  std::mt19937 rng(11);
  std::uniform_int_distribution<int> off(0, 15);
  std::vector<CellKey> keys;
  for (int cx = 0; cx < 15; ++cx)
    for (int cy = 0; cy < 10; ++cy)
      for (int cz = 0; cz < 10; ++cz) {
        keys.emplace_back(cx * 16 + off(rng) - 128, cy * 16 + off(rng) - 80, cz * 16 + off(rng) - 80);
        g.setCellState(keys.back(), (cx + cy + cz) % 2 ? CellState::Occupied : CellState::Free);
      }
  ASSERT_EQ(g.chunkCount(), 1500u);
  ASSERT_EQ(g.knownCellCount(), 1500u);
  const std::size_t chunk_bytes = sizeof(bubble::map::detail::GridChunk);
  EXPECT_GE(g.memoryBytes(), 1500 * chunk_bytes);
  EXPECT_LT(g.memoryBytes(), 2 * 1500 * chunk_bytes + (4u << 20));
  const Snapshot before = snapshot(g);
  for (const auto* c : {g.findChunk(keys.front()), g.findChunk(keys.back())})
    EXPECT_EQ(reinterpret_cast<std::uintptr_t>(c) % 64, 0u);

  OccupancyGrid copy = g;
  EXPECT_EQ(snapshot(copy), before);
  copy.setCellState(keys[7], CellState::Unknown);
  EXPECT_EQ(snapshot(g), before);  // deep
  OccupancyGrid moved = std::move(copy);
  EXPECT_EQ(moved.knownCellCount(), 1499u);
  EXPECT_TRUE(moved.isUnknown(keys[7]));
  EXPECT_EQ(moved.state(keys[8]), before.at(keys[8]));

  // Integrate into the moved grid and into a reference built the same way
  // on one thread: identical results (the moved grid's scratch and pools
  // must follow it).
  OccupancyGridParams p1 = p;
  p1.num_threads = 1;
  OccupancyGrid ref(p1);
  for (const auto& [k, s] : snapshot(moved)) ref.setCellState(k, s);
  const PointCloud scan = bubble::test::roomScan(kLo, kHi, kOrigin, 3000, 5);
  const MapChange a = moved.integrate(scan);
  const MapChange b = ref.integrate(scan);
  EXPECT_EQ(a.changed_cells, b.changed_cells);
  EXPECT_EQ(snapshot(moved), snapshot(ref));

  g.clear();
  EXPECT_EQ(g.chunkCount(), 0u);
  EXPECT_LT(g.memoryBytes(), 1u << 20);
  const MapChange c = g.integrate(scan);
  EXPECT_FALSE(c.empty());
  EXPECT_GT(g.knownCellCount(), 0u);
}
