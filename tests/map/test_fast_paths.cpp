// Session 5 speed-ups of OccupancyGrid::castRay and PathPlanner, checked for
// IDENTICAL answers (the closed-loop runs must stay bit-for-bit the same):
// - castRay against the session-4 implementation (detail::Dda + Accessor,
//   frozen below) on random grids: blocked, key, point (bitwise), state, for
//   both unknown_blocks settings, segments crossing chunk boundaries and
//   negative keys, starting/ending on exact cell boundaries, degenerate
//   (from == to), axis-aligned, out of key range and non-finite.
// - castRay's visited cells against a brute-force box-segment overlap test.
// - PathPlanner (findPath, pathCostsFrom, segmentFree, shortenPath) against
//   the frozen session-4 PathPlanner (benchmarks/map/astar_s4_baseline.cpp):
//   same statuses, expansions, lengths and paths bit for bit, over a
//   sequence of queries with grid changes and invalidations in between.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <vector>

#include "../../benchmarks/map/astar_s4_baseline.hpp"
#include "bubble/map/astar.hpp"
#include "bubble/map/detail/dda.hpp"
#include "bubble/map/occupancy_grid.hpp"

using bubble::Aabb;
using bubble::Vec3d;
using bubble::map::AStarParams;
using bubble::map::CellKey;
using bubble::map::CellState;
using bubble::map::OccupancyGrid;
using bubble::map::PathResult;

namespace {

// ---- session-4 castRay, verbatim in behaviour ------------------------------
OccupancyGrid::RayHit castRayS4(const OccupancyGrid& g, const Vec3d& from, const Vec3d& to, bool unknown_blocks) {
  OccupancyGrid::RayHit hit;
  CellKey ka, kb;
  if (!g.coordToKeyChecked(from, ka) || !g.coordToKeyChecked(to, kb)) {
    hit.blocked = true;
    hit.state = CellState::Unknown;
    hit.point = from;
    hit.key = ka;
    return hit;
  }
  bubble::map::detail::Dda dda(from, to, 1.0 / g.resolution());
  OccupancyGrid::Accessor acc(g);
  while (true) {
    const CellState s = acc.state(dda.key[0], dda.key[1], dda.key[2]);
    if (s == CellState::Occupied || (unknown_blocks && s == CellState::Unknown)) {
      hit.blocked = true;
      hit.key = CellKey(dda.key[0], dda.key[1], dda.key[2]);
      hit.point = from + std::min(1.0, std::max(0.0, dda.t_entry)) * (to - from);
      hit.state = s;
      return hit;
    }
    if (dda.done()) {
      hit.blocked = false;
      hit.key = CellKey(dda.key[0], dda.key[1], dda.key[2]);
      hit.point = to;
      hit.state = s;
      return hit;
    }
    dda.advance();
  }
}

bool sameBits(const Vec3d& a, const Vec3d& b) { return std::memcmp(a.data(), b.data(), sizeof(double) * 3) == 0; }

::testing::AssertionResult sameHit(const OccupancyGrid::RayHit& a, const OccupancyGrid::RayHit& b) {
  if (a.blocked != b.blocked) return ::testing::AssertionFailure() << "blocked " << a.blocked << " vs " << b.blocked;
  if (!(a.key == b.key))
    return ::testing::AssertionFailure() << "key (" << a.key.x << "," << a.key.y << "," << a.key.z << ") vs ("
                                         << b.key.x << "," << b.key.y << "," << b.key.z << ")";
  if (a.state != b.state) return ::testing::AssertionFailure() << "state";
  if (!sameBits(a.point, b.point)) return ::testing::AssertionFailure() << "point " << a.point.transpose() << " vs " << b.point.transpose();
  return ::testing::AssertionSuccess();
}

// Random cells of the box [lo, hi) (keys) set free / occupied / left unknown,
// some of them written twice (occupied -> free, free -> unknown) so that the
// state bitsets go through every transition.
OccupancyGrid randomGrid(unsigned seed, const CellKey& lo, const CellKey& hi, double p_occ, double p_unk,
                         double res = 0.1) {
  bubble::map::OccupancyGridParams gp;
  gp.resolution_m = res;
  OccupancyGrid g(gp);
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0, 1);
  for (int x = lo.x; x < hi.x; ++x)
    for (int y = lo.y; y < hi.y; ++y)
      for (int z = lo.z; z < hi.z; ++z) {
        const double r = u(rng);
        const CellKey k(x, y, z);
        if (r < p_occ) {
          g.setCellState(k, CellState::Occupied);
        } else if (r >= p_occ + p_unk) {
          if (u(rng) < 0.05) g.setCellState(k, CellState::Occupied);
          g.setCellState(k, CellState::Free);
          if (u(rng) < 0.03) g.setCellState(k, CellState::Unknown);
        }
      }
  return g;
}

}  // namespace

TEST(FastCastRay, SameAsSession4OnRandomGrids) {
  std::size_t n = 0, blocked = 0;
  for (unsigned seed = 1; seed <= 4; ++seed) {
    const double res = seed == 4 ? 0.25 : 0.1;
    const CellKey lo(-37, -21, -18), hi(20, 19, 15);
    const OccupancyGrid g = randomGrid(seed, lo, hi, seed == 1 ? 0.002 : 0.02, 0.2, res);
    std::mt19937 rng(100 + seed);
    // Points a little outside the filled box too (missing chunks: Unknown).
    std::uniform_real_distribution<double> ux((lo.x - 8) * res, (hi.x + 8) * res),
        uy((lo.y - 8) * res, (hi.y + 8) * res), uz((lo.z - 8) * res, (hi.z + 8) * res);
    std::uniform_int_distribution<int> kind(0, 9);
    const auto snap = [&](double v) { return std::round(v / res) * res; };  // on a cell boundary
    for (int i = 0; i < 6000; ++i) {
      Vec3d a(ux(rng), uy(rng), uz(rng)), b(ux(rng), uy(rng), uz(rng));
      switch (kind(rng)) {
        case 0: b = a; break;                                   // degenerate
        case 1: b = Vec3d(a.x(), a.y(), b.z()); break;          // axis-aligned
        case 2: b = Vec3d(b.x(), a.y(), a.z()); break;
        case 3: a = Vec3d(snap(a.x()), snap(a.y()), snap(a.z())); break;  // exact boundaries
        case 4:
          a = Vec3d(snap(a.x()), snap(a.y()), a.z());
          b = Vec3d(snap(b.x()), snap(b.y()), b.z());
          break;
        case 5: b = a + 0.3 * (b - a).normalized(); break;     // short
        case 6: b = Vec3d(snap(b.x()), a.y() + (b.x() - a.x()), snap(b.z())); break;  // 45 deg
        default: break;
      }
      for (const bool ub : {false, true}) {
        const auto r = g.castRay(a, b, ub), o = castRayS4(g, a, b, ub);
        ASSERT_TRUE(sameHit(r, o)) << "seed " << seed << " i " << i << " ub " << ub << " a " << a.transpose()
                                   << " b " << b.transpose();
        ++n;
        blocked += r.blocked ? 1 : 0;
      }
    }
  }
  // Both outcomes are well represented.
  EXPECT_GT(blocked, n / 5);
  EXPECT_LT(blocked, n - n / 5);
}

TEST(FastCastRay, OutOfRangeAndNonFiniteSameAsSession4) {
  const OccupancyGrid g = randomGrid(9, CellKey(-4, -4, -4), CellKey(4, 4, 4), 0.05, 0.2);
  const double nan = std::nan(""), inf = std::numeric_limits<double>::infinity();
  const double far = 1e9;  // beyond the key range at 0.1 m
  const std::vector<Vec3d> pts = {Vec3d(0.05, 0.05, 0.05), Vec3d(nan, 0, 0), Vec3d(0, inf, 0), Vec3d(0, 0, -inf),
                                  Vec3d(far, 0, 0),        Vec3d(0, -far, 0), Vec3d(0.3, -0.2, 0.1)};
  for (const Vec3d& a : pts)
    for (const Vec3d& b : pts)
      for (const bool ub : {false, true}) {
        const auto r = g.castRay(a, b, ub), o = castRayS4(g, a, b, ub);
        EXPECT_EQ(r.blocked, o.blocked);
        EXPECT_EQ(r.state, o.state);
        EXPECT_EQ(r.key, o.key);
        // NaN points compare by bits too.
        EXPECT_TRUE(sameBits(r.point, o.point));
      }
}

TEST(FastCastRay, VisitsTheCellsTheSegmentCrosses) {
  // Brute force: a single occupied cell blocks a segment (unknown not
  // blocking, everything else free) iff the segment passes through its box;
  // grazing cases (within 1e-9 of the box) are skipped as ambiguous.
  OccupancyGrid g;
  for (int x = -20; x < 20; ++x)
    for (int y = -20; y < 20; ++y)
      for (int z = -20; z < 20; ++z) g.setCellState(CellKey(x, y, z), CellState::Free);
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-1.9, 1.9);
  std::uniform_int_distribution<int> uk(-6, 5);
  // Distance from a segment to a box via a fine parametric minimisation of
  // the (convex) point-box distance along the segment.
  const auto segBoxDist = [](const Vec3d& a, const Vec3d& b, const Aabb& box) {
    const auto f = [&](double t) { return box.squaredDistance(a + t * (b - a)); };
    double lo = 0.0, hi = 1.0;
    for (int it = 0; it < 200; ++it) {
      const double m1 = lo + (hi - lo) / 3, m2 = hi - (hi - lo) / 3;
      if (f(m1) <= f(m2)) hi = m2;
      else lo = m1;
    }
    return std::sqrt(std::min({f(0.5 * (lo + hi)), f(0.0), f(1.0)}));
  };
  int checked = 0, hits = 0;
  for (int i = 0; i < 3000; ++i) {
    const CellKey k(uk(rng), uk(rng), uk(rng));
    g.setCellState(k, CellState::Occupied);
    const Vec3d a(u(rng), u(rng), u(rng));
    const Vec3d c = g.keyToCoord(k) + 0.04 * Vec3d(u(rng), u(rng), u(rng));
    const Vec3d b = a + 1.7 * (c - a);  // aims near the cell
    // The box of k shrunk / grown by a margin: inside the shrunk box means a
    // clear crossing, outside the grown one a clear miss.
    const Aabb box = g.cellBox(k);
    const double d = segBoxDist(a, b, box);
    if (d > 1e-9) {
      EXPECT_FALSE(g.castRay(a, b, false).blocked) << i;
      ++checked;
    } else {
      Aabb inner(box.min + Vec3d::Constant(1e-6), box.max - Vec3d::Constant(1e-6));
      if (segBoxDist(a, b, inner) < 1e-12) {  // round-off of a + t (b - a): ~1e-16
        const auto h = g.castRay(a, b, false);
        EXPECT_TRUE(h.blocked) << i;
        EXPECT_EQ(h.key, k);
        ++checked;
        ++hits;
      }
    }
    g.setCellState(k, CellState::Free);
  }
  EXPECT_GT(checked, 2500);
  EXPECT_GT(hits, 500);
}

namespace {

::testing::AssertionResult samePath(const PathResult& a, const PathResult& b) {
  if (a.status != b.status)
    return ::testing::AssertionFailure() << "status " << toString(a.status) << " vs " << toString(b.status);
  if (a.expansions != b.expansions)
    return ::testing::AssertionFailure() << "expansions " << a.expansions << " vs " << b.expansions;
  if (std::memcmp(&a.length_m, &b.length_m, sizeof(double)) != 0)
    return ::testing::AssertionFailure() << "length " << a.length_m << " vs " << b.length_m;
  if (a.path.size() != b.path.size())
    return ::testing::AssertionFailure() << "path size " << a.path.size() << " vs " << b.path.size();
  for (std::size_t i = 0; i < a.path.size(); ++i)
    if (!sameBits(a.path[i], b.path[i])) return ::testing::AssertionFailure() << "path vertex " << i;
  return ::testing::AssertionSuccess();
}

struct PlannerCase {
  double radius_m;
  bool unknown_free;
  bool shortcut;
  double weight;
  bool bounded;
};

}  // namespace

// The session-5 PathPlanner and the frozen session-4 one, side by side on
// the same grid through the same sequence of queries and grid changes.
TEST(FastPathPlanner, SameAsSession4) {
  const PlannerCase cases[] = {{0.3, false, true, 1.0, false}, {0.3, true, false, 1.0, true},
                               {0.15, false, true, 1.5, true}, {0.0, true, true, 1.0, false},
                               {0.45, true, false, 2.0, false}};
  std::size_t searched = 0, successes = 0;
  for (unsigned ci = 0; ci < sizeof(cases) / sizeof(cases[0]); ++ci) {
    const PlannerCase& pc = cases[ci];
    // Keys [-40, 24) x [-22, 18) x [-17, 14): chunk faces at -32, -16, 0, 16.
    const CellKey lo(-40, -22, -17), hi(24, 18, 14);
    OccupancyGrid g = randomGrid(20 + ci, lo, hi, 0.035, 0.12);
    // Walls with gaps so that searches go round.
    for (int y = lo.y; y < hi.y; ++y)
      for (int z = lo.z; z < hi.z; ++z)
        if (std::abs(y - 3) > 2 || std::abs(z) > 2) g.setCellState(CellKey(-9, y, z), CellState::Occupied);
    AStarParams p;
    p.vehicle_radius_m = pc.radius_m;
    p.unknown_is_free = pc.unknown_free;
    p.shortcut_straight_line = pc.shortcut;
    p.heuristic_weight = pc.weight;
    p.max_expansions = 6000;
    if (pc.bounded) p.bounds = Aabb(Vec3d(-3.7, -2.0, -1.5), Vec3d(2.2, 1.6, 1.2));
    bubble::map::PathPlanner now(g, p);
    bubble::map_s4::PathPlanner old(g, p);
    std::mt19937 rng(300 + ci);
    std::uniform_real_distribution<double> ux(lo.x * 0.1, hi.x * 0.1), uy(lo.y * 0.1, hi.y * 0.1),
        uz(lo.z * 0.1, hi.z * 0.1), u01(0, 1);
    const auto randomPoint = [&] { return Vec3d(ux(rng), uy(rng), uz(rng)); };
    for (int round = 0; round < 6; ++round) {
      // A batch: start -> 30 goals, then per-pair findPath, segmentFree and
      // shortenPath between the same points.
      Vec3d start = randomPoint();
      for (int t = 0; t < 50 && !now.traversable(g.coordToKey(start)); ++t) start = randomPoint();
      std::vector<Vec3d> goals;
      while (goals.size() < 30) {
        const Vec3d q = randomPoint();
        if (goals.size() < 25 && !now.traversable(g.coordToKey(q))) continue;  // a few blocked ones too
        goals.push_back(q);
      }
      goals.push_back(goals[3]);  // a duplicate goal
      const auto rn = now.pathCostsFrom(start, goals), ro = old.pathCostsFrom(start, goals);
      ASSERT_EQ(rn.size(), ro.size());
      for (std::size_t i = 0; i < rn.size(); ++i) {
        ASSERT_TRUE(samePath(rn[i], ro[i])) << "case " << ci << " round " << round << " goal " << i;
        searched += rn[i].expansions > 0 ? 1 : 0;
        successes += rn[i] ? 1 : 0;
      }
      for (std::size_t i = 0; i < 12; ++i) {
        const std::size_t budget = i % 3 == 0 ? 50 : 6000;
        const auto a = now.findPath(goals[i], goals[i + 12], budget), b = old.findPath(goals[i], goals[i + 12], budget);
        ASSERT_TRUE(samePath(a, b)) << "case " << ci << " round " << round << " pair " << i;
        EXPECT_EQ(now.segmentFree(goals[i], goals[i + 12]), old.segmentFree(goals[i], goals[i + 12]));
        EXPECT_EQ(now.segmentFree(start, goals[i]), old.segmentFree(start, goals[i]));
        if (a) {
          const auto sa = now.shortenPath(a.path), sb = old.shortenPath(b.path);
          ASSERT_EQ(sa.size(), sb.size());
          for (std::size_t j = 0; j < sa.size(); ++j) EXPECT_TRUE(sameBits(sa[j], sb[j]));
        }
      }
      for (int i = 0; i < 400; ++i) {
        const CellKey k(lo.x + static_cast<int>(u01(rng) * (hi.x - lo.x)),
                        lo.y + static_cast<int>(u01(rng) * (hi.y - lo.y)),
                        lo.z + static_cast<int>(u01(rng) * (hi.z - lo.z)));
        ASSERT_EQ(now.traversable(k), old.traversable(k));
      }
      // Change the grid: a blob of new obstacles and some freed cells, then
      // the two invalidation paths in turn.
      const CellKey c = g.coordToKey(randomPoint());
      bubble::map::MapChange ch;
      for (int x = -3; x <= 3; ++x)
        for (int y = -3; y <= 3; ++y)
          for (int z = -2; z <= 2; ++z) {
            const CellKey k(c.x + x, c.y + y, c.z + z);
            const CellState s = u01(rng) < 0.3 ? CellState::Occupied : CellState::Free;
            g.setCellState(k, s);
            ch.changed_cells.push_back(k);
            ch.bbox.expand(g.cellBox(k));
          }
      if (round % 2 == 0) {
        now.invalidate(ch.bbox);
        old.invalidate(ch.bbox);
      } else {
        now.invalidate(ch);
        old.invalidate(ch);
      }
    }
  }
  EXPECT_GT(searched, 200u);
  EXPECT_GT(successes, 200u);
}
