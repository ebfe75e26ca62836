#include <gtest/gtest.h>

#include <cmath>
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
using bubble::map::PathResult;
using bubble::map::PathStatus;

namespace {

constexpr int NX = 14, NY = 12, NZ = 4;

struct RandomWorld {
  OccupancyGrid grid;
  std::vector<CellKey> occupied;
  std::vector<char> traversable;  // brute-force definition, NX*NY*NZ
  int idx(int x, int y, int z) const { return (x * NY + y) * NZ + z; }
};

// Random known world: every cell in [0,NX)x[0,NY)x[0,NZ) is free or occupied
// (density `p_occ`), the rest unknown.
RandomWorld makeWorld(unsigned seed, double p_occ, double radius_m) {
  RandomWorld w;
  std::mt19937 rng(seed);
  std::bernoulli_distribution occ(p_occ);
  for (int x = 0; x < NX; ++x)
    for (int y = 0; y < NY; ++y)
      for (int z = 0; z < NZ; ++z) {
        const bool o = occ(rng);
        w.grid.setCellState(CellKey(x, y, z), o ? CellState::Occupied : CellState::Free);
        if (o) w.occupied.emplace_back(x, y, z);
      }
  w.traversable.assign(NX * NY * NZ, 0);
  for (int x = 0; x < NX; ++x)
    for (int y = 0; y < NY; ++y)
      for (int z = 0; z < NZ; ++z) {
        const CellKey k(x, y, z);
        if (w.grid.state(k) != CellState::Free) continue;
        bool ok = true;
        const Vec3d c = w.grid.keyToCoord(k);
        for (const CellKey& o : w.occupied)
          if (w.grid.cellBox(o).squaredDistance(c) <= radius_m * radius_m) ok = false;
        w.traversable[w.idx(x, y, z)] = ok;
      }
  return w;
}

// Dijkstra over the same 26-connected graph, by brute force.
double dijkstra(const RandomWorld& w, const CellKey& s, const CellKey& g) {
  const double h = w.grid.resolution();
  std::vector<double> dist(NX * NY * NZ, 1e300);
  using QE = std::pair<double, int>;
  std::priority_queue<QE, std::vector<QE>, std::greater<QE>> q;
  dist[w.idx(s.x, s.y, s.z)] = 0;
  q.push({0.0, w.idx(s.x, s.y, s.z)});
  while (!q.empty()) {
    auto [d, i] = q.top();
    q.pop();
    if (d > dist[i]) continue;
    const int x = i / (NY * NZ), y = (i / NZ) % NY, z = i % NZ;
    if (x == g.x && y == g.y && z == g.z) return d;
    for (int dx = -1; dx <= 1; ++dx)
      for (int dy = -1; dy <= 1; ++dy)
        for (int dz = -1; dz <= 1; ++dz) {
          const int nx = x + dx, ny = y + dy, nz = z + dz;
          if ((dx | dy | dz) == 0 || nx < 0 || ny < 0 || nz < 0 || nx >= NX || ny >= NY || nz >= NZ) continue;
          const int j = w.idx(nx, ny, nz);
          if (!w.traversable[j]) continue;
          bool clear = true;  // no corner cutting
          for (int ix = std::min(x, nx); ix <= std::max(x, nx); ++ix)
            for (int iy = std::min(y, ny); iy <= std::max(y, ny); ++iy)
              for (int iz = std::min(z, nz); iz <= std::max(z, nz); ++iz) clear &= w.traversable[w.idx(ix, iy, iz)] != 0;
          if (!clear) continue;
          const double nd = d + h * std::sqrt(static_cast<double>(dx * dx + dy * dy + dz * dz));
          if (nd < dist[j]) {
            dist[j] = nd;
            q.push({nd, j});
          }
        }
  }
  return -1.0;
}

}  // namespace

TEST(AStar, LengthEqualsDijkstraOnRandomGrids) {
  std::mt19937 rng(1);
  int solved = 0, unreachable = 0;
  for (int trial = 0; trial < 40; ++trial) {
    const double radius = (trial % 2) ? 0.0 : 0.07;
    RandomWorld w = makeWorld(100 + trial, 0.22, radius);
    AStarParams p;
    p.vehicle_radius_m = radius;
    p.shortcut_straight_line = false;
    std::uniform_int_distribution<int> ux(0, NX - 1), uy(0, NY - 1), uz(0, NZ - 1);
    for (int q = 0; q < 10; ++q) {
      const CellKey s(ux(rng), uy(rng), uz(rng)), g(ux(rng), uy(rng), uz(rng));
      if (!w.traversable[w.idx(s.x, s.y, s.z)] || !w.traversable[w.idx(g.x, g.y, g.z)]) continue;
      const double ref = dijkstra(w, s, g);
      const PathResult r = bubble::map::findPath(w.grid, w.grid.keyToCoord(s), w.grid.keyToCoord(g), p);
      if (ref < 0) {
        EXPECT_EQ(r.status, PathStatus::Unreachable);
        ++unreachable;
        continue;
      }
      ASSERT_EQ(r.status, PathStatus::Success) << bubble::map::toString(r.status);
      EXPECT_NEAR(r.length_m, ref, 1e-9);
      ++solved;
      // Every vertex traversable, consecutive vertices 26-neighbours.
      for (std::size_t i = 0; i < r.path.size(); ++i) {
        const CellKey k = w.grid.coordToKey(r.path[i]);
        EXPECT_TRUE(w.traversable[w.idx(k.x, k.y, k.z)]);
        if (i > 0) {
          const CellKey a = w.grid.coordToKey(r.path[i - 1]);
          EXPECT_LE(std::max({std::abs(a.x - k.x), std::abs(a.y - k.y), std::abs(a.z - k.z)}), 1);
        }
      }
      // With the shortcut on, never longer, and a 2-point path is segmentFree.
      AStarParams ps = p;
      ps.shortcut_straight_line = true;
      const PathResult rs = bubble::map::findPath(w.grid, w.grid.keyToCoord(s), w.grid.keyToCoord(g), ps);
      ASSERT_TRUE(rs);
      EXPECT_LE(rs.length_m, ref + 1e-9);
      if (rs.path.size() == 2) {
        EXPECT_TRUE(bubble::map::segmentFree(w.grid, rs.path[0], rs.path[1], ps));
      }
    }
  }
  EXPECT_GT(solved, 100);
  EXPECT_GT(unreachable, 0);
}

TEST(AStar, StatusesForBlockedUnreachableBudgetAndBounds) {
  OccupancyGrid g;
  for (int x = -5; x <= 40; ++x)
    for (int y = -5; y <= 5; ++y)
      for (int z = -2; z <= 2; ++z) g.setCellState(CellKey(x, y, z), CellState::Free);
  AStarParams p;
  p.vehicle_radius_m = 0.0;
  const Vec3d a = g.keyToCoord(CellKey(0, 0, 0)), b = g.keyToCoord(CellKey(30, 0, 0));
  // Wall across the corridor at x = 15 with no gap: unreachable.
  for (int y = -6; y <= 6; ++y)
    for (int z = -3; z <= 3; ++z) g.setCellState(CellKey(15, y, z), CellState::Occupied);
  EXPECT_EQ(bubble::map::findPath(g, a, b, p).status, PathStatus::Unreachable);
  // A gap: reachable, and the path avoids the wall.
  g.setCellState(CellKey(15, 4, 1), CellState::Free);
  PathResult r = bubble::map::findPath(g, a, b, p);
  ASSERT_TRUE(r) << bubble::map::toString(r.status);
  EXPECT_GT(r.expansions, 0u);
  EXPECT_EQ(r.path.front(), a);
  EXPECT_EQ(r.path.back(), b);
  for (const Vec3d& v : r.path) EXPECT_NE(g.state(v), CellState::Occupied);
  // Inflation closes the one-cell gap.
  p.vehicle_radius_m = 0.1;
  EXPECT_EQ(bubble::map::findPath(g, a, b, p).status, PathStatus::Unreachable);
  p.vehicle_radius_m = 0.0;
  // Budget.
  AStarParams tight = p;
  tight.max_expansions = 5;
  EXPECT_EQ(bubble::map::findPath(g, a, b, tight).status, PathStatus::BudgetExceeded);
  {
    // A planner's per-query budget: the same answers, and its own budget
    // does not stick (the next plain query uses params().max_expansions).
    bubble::map::PathPlanner pl(g, p);
    EXPECT_EQ(pl.findPath(a, b, 5).status, PathStatus::BudgetExceeded);
    EXPECT_EQ(pl.findPath(a, b, 0).status, PathStatus::BudgetExceeded);
    const PathResult full = pl.findPath(a, b);
    ASSERT_TRUE(full);
    EXPECT_DOUBLE_EQ(full.length_m, r.length_m);
    EXPECT_DOUBLE_EQ(pl.findPath(a, b, full.expansions + 10).length_m, r.length_m);
    EXPECT_EQ(pl.params().max_expansions, p.max_expansions);
  }
  // Start / goal blocked.
  EXPECT_EQ(bubble::map::findPath(g, g.keyToCoord(CellKey(15, 0, 0)), b, p).status, PathStatus::StartBlocked);
  EXPECT_EQ(bubble::map::findPath(g, a, g.keyToCoord(CellKey(15, 0, 0)), p).status, PathStatus::GoalBlocked);
  // Unknown goal: blocked unless unknown_is_free.
  const Vec3d unk = g.keyToCoord(CellKey(0, 20, 0));
  EXPECT_EQ(bubble::map::findPath(g, a, unk, p).status, PathStatus::GoalBlocked);
  AStarParams opt = p;
  opt.unknown_is_free = true;
  EXPECT_TRUE(bubble::map::findPath(g, a, unk, opt));
  // Bounds: a box that excludes the gap makes the goal unreachable, and a
  // goal outside the box is blocked.
  AStarParams bounded = p;
  bounded.bounds = Aabb(Vec3d(-1, -0.3, -0.3), Vec3d(2.5, 0.3, 0.3));  // b at x = 3.05 is outside
  EXPECT_EQ(bubble::map::findPath(g, a, b, bounded).status, PathStatus::GoalBlocked);
  bounded.bounds.max.x() = 4.0;  // b inside, the gap at y = 0.45 outside
  EXPECT_EQ(bubble::map::findPath(g, a, b, bounded).status, PathStatus::Unreachable);
  bounded.bounds.max.y() = 0.5;
  EXPECT_TRUE(bubble::map::findPath(g, a, b, bounded));
  EXPECT_STREQ(bubble::map::toString(PathStatus::BudgetExceeded), "BudgetExceeded");
  EXPECT_FALSE(static_cast<bool>(PathResult{}));
}

TEST(AStar, StraightLineShortcutSkipsSearch) {
  OccupancyGrid g;
  for (int x = -5; x <= 40; ++x)
    for (int y = -5; y <= 5; ++y)
      for (int z = -2; z <= 2; ++z) g.setCellState(CellKey(x, y, z), CellState::Free);
  AStarParams p;
  const Vec3d a(0.03, 0.02, 0.01), b(3.3, 0.2, -0.1);
  const PathResult r = bubble::map::findPath(g, a, b, p);
  ASSERT_TRUE(r);
  EXPECT_EQ(r.expansions, 0u);
  ASSERT_EQ(r.path.size(), 2u);
  EXPECT_NEAR(r.length_m, (b - a).norm(), 1e-12);
}

TEST(AStar, ShortenPathKeepsEndsIsFreeAndNeverLonger) {
  for (int trial = 0; trial < 20; ++trial) {
    RandomWorld w = makeWorld(500 + trial, 0.15, 0.0);
    AStarParams p;
    p.vehicle_radius_m = 0.0;
    p.shortcut_straight_line = false;
    std::mt19937 rng(trial);
    std::uniform_int_distribution<int> ux(0, NX - 1), uy(0, NY - 1), uz(0, NZ - 1);
    for (int q = 0; q < 10; ++q) {
      const CellKey s(ux(rng), uy(rng), uz(rng)), g(ux(rng), uy(rng), uz(rng));
      const PathResult r = bubble::map::findPath(w.grid, w.grid.keyToCoord(s), w.grid.keyToCoord(g), p);
      if (!r) continue;
      const auto sp = bubble::map::shortenPath(w.grid, r.path, p);
      ASSERT_GE(sp.size(), 2u);
      EXPECT_EQ(sp.front(), r.path.front());
      EXPECT_EQ(sp.back(), r.path.back());
      EXPECT_LE(sp.size(), r.path.size());
      EXPECT_LE(bubble::map::pathLength(sp), r.length_m + 1e-9);
      for (std::size_t i = 1; i < sp.size(); ++i) EXPECT_TRUE(bubble::map::segmentFree(w.grid, sp[i - 1], sp[i], p));
    }
  }
}

TEST(AStar, InflationOffsetsAndParamErrors) {
  const auto off0 = bubble::map::detail::inflationOffsets(0.0, 0.1);
  ASSERT_EQ(off0.size(), 1u);
  EXPECT_EQ(off0[0], CellKey(0, 0, 0));
  EXPECT_EQ(bubble::map::detail::inflationOffsets(0.05, 0.1).size(), 7u);  // face neighbours at 0.05
  OccupancyGrid g;
  AStarParams p;
  p.vehicle_radius_m = -1;
  EXPECT_THROW(bubble::map::findPath(g, Vec3d::Zero(), Vec3d::Ones(), p), bubble::InvalidArgument);
  p = {};
  p.max_expansions = 0;
  EXPECT_THROW(bubble::map::findPath(g, Vec3d::Zero(), Vec3d::Ones(), p), bubble::InvalidArgument);
  EXPECT_THROW(bubble::map::findPath(g, Vec3d(std::nan(""), 0, 0), Vec3d::Ones()), bubble::InvalidArgument);
}
