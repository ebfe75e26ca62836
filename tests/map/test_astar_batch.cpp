// PathPlanner (cached traversability masks), pathCostsFrom, weighted A* and
// cache invalidation, checked against brute-force oracles on random worlds
// that straddle chunk boundaries (negative keys included).
#include <gtest/gtest.h>

#include <cmath>
#include <memory>
#include <queue>
#include <random>
#include <vector>

#include "bubble/core/error.hpp"
#include "bubble/map/astar.hpp"

using bubble::Aabb;
using bubble::Vec3d;
using bubble::map::AStarParams;
using bubble::map::CellKey;
using bubble::map::CellState;
using bubble::map::OccupancyGrid;
using bubble::map::PathPlanner;
using bubble::map::PathResult;
using bubble::map::PathStatus;

namespace {

// World box [X0, X0+NX) x [Y0, Y0+NY) x [Z0, Z0+NZ): crosses the chunk
// boundaries at 0 and -16 on x, 0 on y and z.
constexpr int X0 = -19, Y0 = -6, Z0 = -3, NX = 24, NY = 12, NZ = 6;

struct World {
  OccupancyGrid grid;
  std::vector<CellKey> occupied;
};

// Every cell of the box is free, occupied (p_occ) or left unknown (p_unk).
World makeWorld(unsigned seed, double p_occ, double p_unk) {
  World w;
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0, 1);
  for (int x = X0; x < X0 + NX; ++x)
    for (int y = Y0; y < Y0 + NY; ++y)
      for (int z = Z0; z < Z0 + NZ; ++z) {
        const double r = u(rng);
        if (r < p_occ) {
          w.grid.setCellState(CellKey(x, y, z), CellState::Occupied);
          w.occupied.emplace_back(x, y, z);
        } else if (r >= p_occ + p_unk) {
          w.grid.setCellState(CellKey(x, y, z), CellState::Free);
        }
      }
  return w;
}

// Squared distance from the centre of k to the nearest occupied cell's box.
double nearestOccupied2(const World& w, const CellKey& k) {
  const Vec3d c = w.grid.keyToCoord(k);
  double best = 1e300;
  for (const CellKey& o : w.occupied) best = std::min(best, w.grid.cellBox(o).squaredDistance(c));
  return best;
}

// The documented definition, by brute force over all occupied cells
// (`d2` = nearestOccupied2, when already known).
bool bruteTraversable(const World& w, const CellKey& k, const AStarParams& p, double d2 = -1.0) {
  const Vec3d c = w.grid.keyToCoord(k);
  if (!p.bounds.isEmpty() && !p.bounds.contains(c)) return false;
  const CellState s = w.grid.state(k);
  if (s == CellState::Occupied || (s == CellState::Unknown && !p.unknown_is_free)) return false;
  if (d2 < 0) d2 = nearestOccupied2(w, k);
  return d2 > p.vehicle_radius_m * p.vehicle_radius_m;
}

// Dijkstra over the 26-connected graph (no corner cutting) restricted to the
// world box plus a one-cell margin, on the brute-force traversability.
struct Oracle {
  static constexpr int M = 1;  // margin (unknown cells may be traversable)
  static constexpr int SX = NX + 2 * M, SY = NY + 2 * M, SZ = NZ + 2 * M;
  std::vector<char> trav;
  double h;
  Oracle(const World& w, const AStarParams& p) : trav(SX * SY * SZ, 0), h(w.grid.resolution()) {
    for (int x = 0; x < SX; ++x)
      for (int y = 0; y < SY; ++y)
        for (int z = 0; z < SZ; ++z) trav[idx(x, y, z)] = bruteTraversable(w, key(x, y, z), p);
  }
  static int idx(int x, int y, int z) { return (x * SY + y) * SZ + z; }
  static CellKey key(int x, int y, int z) { return CellKey(x + X0 - M, y + Y0 - M, z + Z0 - M); }
  bool at(const CellKey& k) const {
    const int x = k.x - X0 + M, y = k.y - Y0 + M, z = k.z - Z0 + M;
    if (x < 0 || y < 0 || z < 0 || x >= SX || y >= SY || z >= SZ) return false;
    return trav[idx(x, y, z)] != 0;
  }
  // Shortest path length, -1 when unreachable.
  double dist(const CellKey& s, const CellKey& g) const {
    std::vector<double> d(trav.size(), 1e300);
    using QE = std::pair<double, int>;
    std::priority_queue<QE, std::vector<QE>, std::greater<QE>> q;
    const int si = idx(s.x - X0 + M, s.y - Y0 + M, s.z - Z0 + M);
    d[si] = 0;
    q.push({0.0, si});
    while (!q.empty()) {
      auto [dd, i] = q.top();
      q.pop();
      if (dd > d[i]) continue;
      const int x = i / (SY * SZ), y = (i / SZ) % SY, z = i % SZ;
      if (key(x, y, z) == g) return dd;
      for (int dx = -1; dx <= 1; ++dx)
        for (int dy = -1; dy <= 1; ++dy)
          for (int dz = -1; dz <= 1; ++dz) {
            const int nx = x + dx, ny = y + dy, nz = z + dz;
            if ((dx | dy | dz) == 0 || nx < 0 || ny < 0 || nz < 0 || nx >= SX || ny >= SY || nz >= SZ) continue;
            bool clear = true;
            for (int ix = std::min(x, nx); ix <= std::max(x, nx); ++ix)
              for (int iy = std::min(y, ny); iy <= std::max(y, ny); ++iy)
                for (int iz = std::min(z, nz); iz <= std::max(z, nz); ++iz) clear &= trav[idx(ix, iy, iz)] != 0;
            if (!clear) continue;
            const int j = idx(nx, ny, nz);
            const double nd = dd + h * std::sqrt(static_cast<double>(dx * dx + dy * dy + dz * dz));
            if (nd < d[j]) {
              d[j] = nd;
              q.push({nd, j});
            }
          }
    }
    return -1.0;
  }
};

// Path shape: ends exact, inner vertices are centres of traversable cells,
// consecutive cells 26-neighbours.
void expectValidPath(const OccupancyGrid& g, const Oracle& o, const PathResult& r, const Vec3d& s, const Vec3d& t) {
  ASSERT_GE(r.path.size(), 2u);
  EXPECT_EQ(r.path.front(), s);
  EXPECT_EQ(r.path.back(), t);
  for (std::size_t i = 0; i < r.path.size(); ++i) {
    const CellKey k = g.coordToKey(r.path[i]);
    EXPECT_TRUE(o.at(k));
    if (i > 0 && r.path.size() > 2) {
      const CellKey a = g.coordToKey(r.path[i - 1]);
      EXPECT_LE(std::max({std::abs(a.x - k.x), std::abs(a.y - k.y), std::abs(a.z - k.z)}), 1);
    }
  }
  EXPECT_NEAR(r.length_m, bubble::map::pathLength(r.path), 1e-12);
}

// Bounds covering the world box plus the oracle's margin: with unknown free
// the search could otherwise leave the oracle's region.
Aabb oracleBounds() {
  return Aabb(Vec3d((X0 - 1 + 0.4) * 0.1, (Y0 - 1 + 0.4) * 0.1, (Z0 - 1 + 0.4) * 0.1),
              Vec3d((X0 + NX + 0.6) * 0.1, (Y0 + NY + 0.6) * 0.1, (Z0 + NZ + 0.6) * 0.1));
}

// Length of the path with its exact end points replaced by their cell
// centres: the graph distance, independent of which of several equally
// short cell sequences was chosen.
double centreLength(const OccupancyGrid& g, const PathResult& r) {
  std::vector<Vec3d> c = r.path;
  c.front() = g.keyToCoord(g.coordToKey(c.front()));
  c.back() = g.keyToCoord(g.coordToKey(c.back()));
  return bubble::map::pathLength(c);
}

CellKey randomCell(std::mt19937& rng) {
  std::uniform_int_distribution<int> ux(X0, X0 + NX - 1), uy(Y0, Y0 + NY - 1), uz(Z0, Z0 + NZ - 1);
  return CellKey(ux(rng), uy(rng), uz(rng));
}

/// The first point of the ray o + t d, t in [0, range], on one of
/// the boxes; o + range d when it meets none (slab test).
Vec3d firstBoxHit(const std::vector<Aabb>& boxes, const Vec3d& o, const Vec3d& d, double range) {
  double best = range;
  for (const Aabb& b : boxes) {
    double t0 = 0.0, t1 = best;
    bool hit = true;
    for (int a = 0; a < 3 && hit; ++a) {
      if (std::abs(d[a]) < 1e-12) {
        hit = o[a] >= b.min[a] && o[a] <= b.max[a];
        continue;
      }
      double ta = (b.min[a] - o[a]) / d[a], tb = (b.max[a] - o[a]) / d[a];
      if (ta > tb) std::swap(ta, tb);
      t0 = std::max(t0, ta);
      t1 = std::min(t1, tb);
      hit = t0 <= t1;
    }
    if (hit && t0 < best) best = t0;
  }
  return o + best * d;
}

}  // namespace

TEST(PathPlanner, TraversabilityMatchesBruteForce) {
  // Radii: none, face neighbours, the default 0.3 m (pad 3), 0.93 m (pad 10)
  // and, once, 2.53 m (pad 25 > 24: the generic per-cell path).
  // Radii avoid exact half-cell distances, where the oracle's rounding decides.
  const double radii[] = {0.0, 0.06, 0.16, 0.3, 0.93, 2.53};
  int checked = 0, traversable = 0;
  for (int trial = 0; trial < 10; ++trial) {
    const World w = makeWorld(10 + trial, trial < 5 ? 0.02 : 0.08, 0.2);
    std::vector<double> d2;
    for (int x = X0 - 2; x < X0 + NX + 2; ++x)
      for (int y = Y0 - 2; y < Y0 + NY + 2; ++y)
        for (int z = Z0 - 2; z < Z0 + NZ + 2; ++z) d2.push_back(nearestOccupied2(w, CellKey(x, y, z)));
    for (double r : radii) {
      for (int unk = 0; unk < 2; ++unk) {
        // The generic path scans ~7e4 offsets per far-from-obstacle cell:
        // once, without the unbounded unknown space around the world.
        if (r > 2 && (trial > 0 || unk)) continue;
        AStarParams p;
        p.vehicle_radius_m = r;
        p.unknown_is_free = unk != 0;
        if (trial % 3 == 2) p.bounds = Aabb(Vec3d(-1.23, -0.41, -0.2), Vec3d(0.31, 0.44, 0.27));
        PathPlanner pl(w.grid, p);
        std::size_t i = 0;
        for (int x = X0 - 2; x < X0 + NX + 2; ++x)
          for (int y = Y0 - 2; y < Y0 + NY + 2; ++y)
            for (int z = Z0 - 2; z < Z0 + NZ + 2; ++z) {
              const CellKey k(x, y, z);
              const bool b = bruteTraversable(w, k, p, d2[i++]);
              ASSERT_EQ(pl.traversable(k), b) << "r=" << r << " unk=" << unk << " key " << x << "," << y << "," << z;
              ++checked;
              traversable += b;
            }
      }
    }
  }
  EXPECT_GT(traversable, checked / 10);
  EXPECT_LT(traversable, checked - checked / 10);
}

TEST(PathPlanner, LengthEqualsDijkstraAcrossChunks) {
  std::mt19937 rng(3);
  int solved = 0, unreachable = 0;
  for (int trial = 0; trial < 24; ++trial) {
    const World w = makeWorld(200 + trial, 0.12, trial % 3 == 0 ? 0.1 : 0.0);
    AStarParams p;
    p.vehicle_radius_m = (trial % 2) ? 0.0 : 0.07;
    p.unknown_is_free = trial % 3 == 0;
    if (p.unknown_is_free) p.bounds = oracleBounds();
    p.shortcut_straight_line = false;
    const Oracle o(w, p);
    PathPlanner pl(w.grid, p);  // shared across queries: cache reuse is part of the test
    for (int q = 0; q < 12; ++q) {
      const CellKey s = randomCell(rng), g = randomCell(rng);
      if (!o.at(s) || !o.at(g)) continue;
      const double ref = o.dist(s, g);
      const Vec3d a = w.grid.keyToCoord(s), b = w.grid.keyToCoord(g);
      const PathResult r = pl.findPath(a, b);
      if (ref < 0) {
        EXPECT_EQ(r.status, PathStatus::Unreachable);
        ++unreachable;
        continue;
      }
      ASSERT_EQ(r.status, PathStatus::Success) << bubble::map::toString(r.status);
      EXPECT_NEAR(r.length_m, ref, 1e-9);
      expectValidPath(w.grid, o, r, a, b);
      ++solved;
    }
  }
  EXPECT_GT(solved, 100);
  EXPECT_GT(unreachable, 0);
}

TEST(PathPlanner, WeightedAStarWithinBound) {
  std::mt19937 rng(4);
  int solved = 0;
  for (int trial = 0; trial < 12; ++trial) {
    const World w = makeWorld(300 + trial, 0.15, 0.0);
    AStarParams p;
    p.vehicle_radius_m = 0.0;
    p.shortcut_straight_line = false;
    p.heuristic_weight = 1.0 + 0.5 * (trial % 3 + 1);
    const Oracle o(w, p);
    PathPlanner pl(w.grid, p);
    for (int q = 0; q < 10; ++q) {
      const CellKey s = randomCell(rng), g = randomCell(rng);
      if (!o.at(s) || !o.at(g)) continue;
      const double ref = o.dist(s, g);
      const PathResult r = pl.findPath(w.grid.keyToCoord(s), w.grid.keyToCoord(g));
      if (ref < 0) {
        EXPECT_EQ(r.status, PathStatus::Unreachable);
        continue;
      }
      ASSERT_TRUE(r);
      EXPECT_GE(r.length_m, ref - 1e-9);
      EXPECT_LE(r.length_m, p.heuristic_weight * ref + 1e-9);
      expectValidPath(w.grid, o, r, w.grid.keyToCoord(s), w.grid.keyToCoord(g));
      ++solved;
    }
  }
  EXPECT_GT(solved, 50);
}

TEST(PathPlanner, PathCostsFromEqualsPerPairFindPath) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> jitter(0.01, 0.09);
  int compared = 0, searched = 0;
  for (int trial = 0; trial < 16; ++trial) {
    const World w = makeWorld(400 + trial, trial % 2 ? 0.1 : 0.05, 0.05);
    AStarParams p;
    p.vehicle_radius_m = (trial % 4 < 2) ? 0.0 : 0.07;
    p.shortcut_straight_line = trial % 3 != 0;
    p.unknown_is_free = trial % 5 == 0;
    if (p.unknown_is_free) p.bounds = oracleBounds();
    const Oracle o(w, p);
    // Points off the cell centres, goals include duplicates, blocked cells
    // and the start cell itself.
    const auto pt = [&](const CellKey& k) {
      return Vec3d((k.x + jitter(rng) * 10) * 0.1, (k.y + jitter(rng) * 10) * 0.1, (k.z + jitter(rng) * 10) * 0.1);
    };
    CellKey sk = randomCell(rng);
    while (!o.at(sk)) sk = randomCell(rng);
    const Vec3d s = pt(sk);
    std::vector<Vec3d> goals;
    for (int i = 0; i < 14; ++i) goals.push_back(pt(randomCell(rng)));
    goals.push_back(goals[3]);
    goals.push_back(pt(sk));
    const std::vector<PathResult> batch = bubble::map::pathCostsFrom(w.grid, s, goals, p);
    ASSERT_EQ(batch.size(), goals.size());
    for (std::size_t i = 0; i < goals.size(); ++i) {
      const PathResult single = bubble::map::findPath(w.grid, s, goals[i], p);
      ASSERT_EQ(batch[i].status, single.status) << i;
      ++compared;
      if (!single) continue;
      if (single.path.size() > 2) EXPECT_NEAR(centreLength(w.grid, batch[i]), centreLength(w.grid, single), 1e-9) << i;
      else EXPECT_NEAR(batch[i].length_m, single.length_m, 1e-12) << i;
      EXPECT_EQ(batch[i].path.front(), s);
      EXPECT_EQ(batch[i].path.back(), goals[i]);
      if (batch[i].path.size() > 2) {
        ++searched;
        EXPECT_NEAR(centreLength(w.grid, batch[i]), o.dist(sk, w.grid.coordToKey(goals[i])), 1e-9);
      }
    }
  }
  EXPECT_GT(compared, 200);
  EXPECT_GT(searched, 20);
}

TEST(PathPlanner, BatchStatusesAndBudget) {
  OccupancyGrid g;
  for (int x = -20; x <= 20; ++x)
    for (int y = -5; y <= 5; ++y)
      for (int z = -2; z <= 2; ++z) g.setCellState(CellKey(x, y, z), x == 0 && y < 4 ? CellState::Occupied : CellState::Free);
  AStarParams p;
  p.vehicle_radius_m = 0.0;
  const Vec3d s = g.keyToCoord(CellKey(-10, 0, 0));
  const std::vector<Vec3d> goals = {g.keyToCoord(CellKey(10, 0, 0)), g.keyToCoord(CellKey(0, 0, 0)),
                                    g.keyToCoord(CellKey(-12, 1, 0)), g.keyToCoord(CellKey(0, 30, 0)),
                                    g.keyToCoord(CellKey(12, -3, 1))};
  auto r = bubble::map::pathCostsFrom(g, s, goals, p);
  EXPECT_EQ(r[0].status, PathStatus::Success);
  EXPECT_GT(r[0].expansions, 0u);
  EXPECT_EQ(r[1].status, PathStatus::GoalBlocked);
  EXPECT_EQ(r[2].status, PathStatus::Success);
  EXPECT_EQ(r[2].path.size(), 2u);  // straight line
  EXPECT_EQ(r[3].status, PathStatus::GoalBlocked);  // unknown
  EXPECT_EQ(r[4].status, PathStatus::Success);
  // Tight budget: the searched goals fail with BudgetExceeded, the straight one still succeeds.
  AStarParams tight = p;
  tight.max_expansions = 10;
  r = bubble::map::pathCostsFrom(g, s, goals, tight);
  EXPECT_EQ(r[0].status, PathStatus::BudgetExceeded);
  EXPECT_EQ(r[2].status, PathStatus::Success);
  EXPECT_EQ(r[4].status, PathStatus::BudgetExceeded);
  // Start blocked: all StartBlocked. Empty goal list: empty result.
  r = bubble::map::pathCostsFrom(g, g.keyToCoord(CellKey(0, 0, 0)), goals, p);
  for (const auto& x : r) EXPECT_EQ(x.status, PathStatus::StartBlocked);
  EXPECT_TRUE(bubble::map::pathCostsFrom(g, s, {}, p).empty());
  // Bad input.
  EXPECT_THROW(bubble::map::pathCostsFrom(g, s, {Vec3d(0, std::nan(""), 0)}, p), bubble::InvalidArgument);
  AStarParams bad = p;
  bad.heuristic_weight = 0.5;
  EXPECT_THROW(bubble::map::pathCostsFrom(g, s, goals, bad), bubble::InvalidArgument);
  bad.heuristic_weight = std::nan("");
  EXPECT_THROW(PathPlanner(g, bad), bubble::InvalidArgument);
}

TEST(PathPlanner, InvalidateAfterGridChange) {
  OccupancyGrid g;
  for (int x = -30; x <= 30; ++x)
    for (int y = -8; y <= 8; ++y)
      for (int z = -2; z <= 2; ++z) g.setCellState(CellKey(x, y, z), CellState::Free);
  AStarParams p;
  p.vehicle_radius_m = 0.15;
  PathPlanner pl(g, p);
  const Vec3d a = g.keyToCoord(CellKey(-20, 0, 0)), b = g.keyToCoord(CellKey(20, 0, 0));
  PathResult r = pl.findPath(a, b);
  ASSERT_TRUE(r);
  EXPECT_EQ(r.path.size(), 2u);
  EXPECT_GT(pl.cachedChunkCount(), 0u);
  // A wall with a gap at y = 4..8; the cached planner must see it after invalidate().
  Aabb changed;
  for (int y = -8; y <= 8; ++y)
    for (int z = -2; z <= 2; ++z)
      if (y <= 3) {
        g.setCellState(CellKey(3, y, z), CellState::Occupied);
        changed.expand(g.cellBox(CellKey(3, y, z)));
      }
  pl.invalidate(changed);
  r = pl.findPath(a, b);
  const PathResult fresh = bubble::map::findPath(g, a, b, p);
  ASSERT_TRUE(fresh);
  ASSERT_TRUE(r);
  EXPECT_GT(r.path.size(), 2u);
  EXPECT_NEAR(r.length_m, fresh.length_m, 1e-9);
  // Close the gap: unreachable after invalidateAll too.
  for (int y = 4; y <= 8; ++y)
    for (int z = -2; z <= 2; ++z) g.setCellState(CellKey(3, y, z), CellState::Occupied);
  pl.invalidateAll();
  EXPECT_EQ(pl.findPath(a, b).status, PathStatus::Unreachable);
  EXPECT_FALSE(pl.segmentFree(a, b));
  EXPECT_GT(pl.memoryBytes(), 0u);
}

TEST(PathPlanner, GoalInClosedPocketIsUnreachableWithoutFlooding) {
  // A large free slab with a closed hollow box in it: the inside is a small
  // component, the outside is large.
  OccupancyGrid g;
  for (int x = -60; x <= 60; ++x)
    for (int y = -60; y <= 60; ++y)
      for (int z = 0; z <= 4; ++z) g.setCellState(CellKey(x, y, z), CellState::Free);
  for (int x = 10; x <= 16; ++x)
    for (int y = -3; y <= 3; ++y)
      for (int z = 0; z <= 4; ++z)
        if (x == 10 || x == 16 || y == -3 || y == 3 || z == 0 || z == 4)
          g.setCellState(CellKey(x, y, z), CellState::Occupied);
  AStarParams p;
  p.vehicle_radius_m = 0.0;
  p.max_expansions = 1000000;
  const Vec3d out = g.keyToCoord(CellKey(-20, 0, 2)), in = g.keyToCoord(CellKey(13, 0, 2));
  PathResult r = bubble::map::findPath(g, out, in, p);
  EXPECT_EQ(r.status, PathStatus::Unreachable);
  EXPECT_EQ(r.expansions, 0u);  // decided by the pocket flood, no A* search
  r = bubble::map::findPath(g, in, out, p);
  EXPECT_EQ(r.status, PathStatus::Unreachable);
  // Inside the pocket, paths work; batched from inside: inside goal ok, outside unreachable.
  const auto row = bubble::map::pathCostsFrom(g, in, {g.keyToCoord(CellKey(14, 1, 3)), out, in}, p);
  EXPECT_EQ(row[0].status, PathStatus::Success);
  EXPECT_EQ(row[1].status, PathStatus::Unreachable);
  EXPECT_EQ(row[2].status, PathStatus::Success);
  // Opening the box connects the components.
  for (int z = 1; z <= 3; ++z) g.setCellState(CellKey(10, 0, z), CellState::Free);
  EXPECT_TRUE(bubble::map::findPath(g, out, in, p));
}

TEST(PathPlanner, InvalidateByMapChangeMatchesFreshPlannerAfterScans) {
  // Random scans into a room with random boxes: a planner kept across scans
  // and invalidated with each MapChange answers like a fresh one.
  bubble::map::OccupancyGridParams gp;
  gp.max_range_m = 8.0;
  OccupancyGrid g(gp);
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  AStarParams p;
  p.vehicle_radius_m = 0.25;
  p.heuristic_weight = 1.5;
  p.max_expansions = 50000;
  p.bounds = Aabb(Vec3d(-6, -6, -1), Vec3d(6, 6, 2));
  PathPlanner kept(g, p);
  // Obstacles: axis boxes; a scan point is the first box / wall hit along a ray.
  std::vector<Aabb> boxes;
  for (int i = 0; i < 8; ++i) {
    const Vec3d c(4.5 * u(rng), 4.5 * u(rng), 0.5);
    boxes.emplace_back(c - Vec3d(0.4, 0.4, 1.6), c + Vec3d(0.4, 0.4, 1.6));
  }
  const auto firstHit = [&](const Vec3d& o, const Vec3d& d) { return firstBoxHit(boxes, o, d, 7.0); };
  int checked = 0;
  for (int scan = 0; scan < 12; ++scan) {
    bubble::PointCloud pc;
    pc.sensor_pose.position = Vec3d(5.0 * u(rng), 5.0 * u(rng), 0.5 + 0.3 * u(rng));
    bool inside = false;
    for (const Aabb& b : boxes) inside = inside || b.inflated(0.3).contains(pc.sensor_pose.position);
    if (inside) continue;
    for (int i = 0; i < 3000; ++i) {
      Vec3d d(u(rng), u(rng), 0.4 * u(rng));
      if (d.norm() < 1e-3) continue;
      d.normalize();
      pc.points.push_back(firstHit(pc.sensor_pose.position, d).cast<float>());
    }
    const bubble::map::MapChange ch = g.integrate(pc);
    ASSERT_FALSE(ch.changed_chunks.empty());
    kept.invalidate(ch);
    PathPlanner fresh(g, p);
    for (int q = 0; q < 6; ++q) {
      const Vec3d a(5.0 * u(rng), 5.0 * u(rng), 0.5), b(5.0 * u(rng), 5.0 * u(rng), 0.5);
      const PathResult rk = kept.findPath(a, b), rf = fresh.findPath(a, b);
      ASSERT_EQ(rk.status, rf.status) << "scan " << scan << " query " << q;
      if (rk) {
        EXPECT_NEAR(rk.length_m, rf.length_m, 1e-9);
        ++checked;
      }
      EXPECT_EQ(kept.segmentFree(a, b), fresh.segmentFree(a, b));
    }
  }
  EXPECT_GT(checked, 5);
}

TEST(PathPlanner, TraversabilityMatchesCellStatesAfterLongRangeScans) {
  // The planner reads the grid's per-chunk state bitmasks; after scans that
  // split into the integrator's two halves (long rays, many chunks), a cell
  // is traversable with radius 0 exactly when the grid says it is Free.
  OccupancyGrid g;  // 30 m range
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int scan = 0; scan < 4; ++scan) {
    bubble::PointCloud pc;
    pc.sensor_pose.position = Vec3d(3.0 * u(rng), 3.0 * u(rng), 1.0);
    for (int i = 0; i < 6000; ++i) {
      Vec3d d(u(rng), u(rng), 0.3 * u(rng));
      if (d.norm() < 1e-3) continue;
      d.normalize();
      const double len = 2.0 + 20.0 * (0.5 + 0.5 * u(rng));
      pc.points.push_back((pc.sensor_pose.position + len * d).cast<float>());
    }
    g.integrate(pc);
  }
  AStarParams p;
  p.vehicle_radius_m = 0.0;
  PathPlanner pl(g, p);
  std::size_t n = 0, mismatches = 0;
  g.forEachKnownCell([&](const CellKey& k, CellState s) {
    ++n;
    if (pl.traversable(k) != (s == CellState::Free)) ++mismatches;
  });
  EXPECT_GT(n, 100000u);
  EXPECT_EQ(mismatches, 0u);
}

TEST(PathPlanner, IncrementalInvalidationMatchesFreshPlanner) {
  // invalidate(MapChange) recomputes only the masks an occupancy change can
  // reach, edits the current masks for newly occupied cells and, with
  // unknown_is_free, ignores Unknown -> Free changes. Checked against a
  // fresh planner, cell by cell, for both unknown modes and three radii
  // (pad 0 to 5 cells), after scans of boxes that also move (Occupied ->
  // Free; recomputed within the pad, as every change off the column fast
  // path) — every kept mask computed before each scan.
  bubble::map::OccupancyGridParams gp;
  gp.max_range_m = 7.0;
  OccupancyGrid g(gp);
  std::mt19937 rng(23);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const Aabb region(Vec3d(-3.55, -3.55, -0.75), Vec3d(3.55, 3.55, 1.55));
  std::vector<AStarParams> ps;
  for (const double radius : {0.0, 0.25, 0.45})
    for (const bool unknown_free : {false, true}) {
      AStarParams p;
      p.vehicle_radius_m = radius;
      p.unknown_is_free = unknown_free;
      p.max_expansions = 20000;
      ps.push_back(p);
    }
  std::vector<std::unique_ptr<PathPlanner>> kept;
  for (const AStarParams& p : ps) kept.push_back(std::make_unique<PathPlanner>(g, p));
  std::vector<Aabb> boxes;
  for (int i = 0; i < 6; ++i) {
    const Vec3d c(3.0 * u(rng), 3.0 * u(rng), 0.4);
    boxes.emplace_back(c - Vec3d(0.3, 0.3, 1.2), c + Vec3d(0.3, 0.3, 1.2));
  }
  const auto firstHit = [&](const Vec3d& o, const Vec3d& d) { return firstBoxHit(boxes, o, d, 6.0); };
  const CellKey lo = g.coordToKey(region.min), hi = g.coordToKey(region.max);
  std::size_t freed = 0, occupied = 0, compared = 0, blocked = 0;
  for (int scan = 0; scan < 10; ++scan) {
    // Every kept mask current before the change (so that it is edited, not recomputed).
    for (auto& pl : kept)
      for (std::int32_t x = lo.x; x <= hi.x; x += 4)
        for (std::int32_t y = lo.y; y <= hi.y; y += 4)
          for (std::int32_t z = lo.z; z <= hi.z; z += 4) (void)pl->traversable(CellKey(x, y, z));
    if (scan % 3 == 2) {  // a box moves: its old cells are seen free
      Aabb& b = boxes[static_cast<std::size_t>(scan) % boxes.size()];
      const Vec3d shift(0.8 * u(rng), 0.8 * u(rng), 0.0);
      b = Aabb(b.min + shift, b.max + shift);
    }
    bubble::PointCloud pc;
    pc.sensor_pose.position = Vec3d(2.5 * u(rng), 2.5 * u(rng), 0.3 + 0.3 * u(rng));
    bool inside = false;
    for (const Aabb& b : boxes) inside = inside || b.inflated(0.2).contains(pc.sensor_pose.position);
    if (inside) continue;
    for (int i = 0; i < 4000; ++i) {
      Vec3d d(u(rng), u(rng), 0.5 * u(rng));
      if (d.norm() < 1e-3) continue;
      d.normalize();
      pc.points.push_back(firstHit(pc.sensor_pose.position, d).cast<float>());
    }
    const bubble::map::MapChange ch = g.integrate(pc);
    ASSERT_FALSE(ch.changed_chunks.empty());
    freed += ch.newly_freed.size();
    occupied += ch.newly_occupied.size();
    for (std::size_t m = 0; m < ps.size(); ++m) {
      kept[m]->invalidate(ch);
      PathPlanner fresh(g, ps[m]);
      for (std::int32_t x = lo.x; x <= hi.x; ++x)
        for (std::int32_t y = lo.y; y <= hi.y; ++y)
          for (std::int32_t z = lo.z; z <= hi.z; ++z) {
            const CellKey k(x, y, z);
            const bool t = fresh.traversable(k);
            ASSERT_EQ(kept[m]->traversable(k), t)
                << "scan " << scan << " planner " << m << " cell " << x << " " << y << " " << z;
            ++compared;
            blocked += t ? 0 : 1;
          }
      for (int q = 0; q < 4; ++q) {
        const Vec3d a(3.0 * u(rng), 3.0 * u(rng), 0.4), b(3.0 * u(rng), 3.0 * u(rng), 0.4);
        const PathResult rk = kept[m]->findPath(a, b), rf = fresh.findPath(a, b);
        ASSERT_EQ(rk.status, rf.status) << "scan " << scan << " planner " << m << " query " << q;
        if (rk) {
          EXPECT_EQ(rk.length_m, rf.length_m);
        }
      }
    }
  }
  EXPECT_GT(freed, 20u);  // the moved boxes were seen through
  EXPECT_GT(occupied, 500u);
  EXPECT_GT(blocked, compared / 20);
  EXPECT_LT(blocked, compared);
}
