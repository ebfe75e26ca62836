#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>

#include "bubble/core/error.hpp"
#include "bubble/sim/voxel_grid.hpp"

using bubble::Aabb;
using bubble::Vec3d;
using bubble::Vec3i;
using bubble::sim::VoxelGrid;

namespace {

/// Brute force: entry distance of the ray into every occupied cube, minimum.
double bruteForceHit(const VoxelGrid& g, const Vec3d& o, const Vec3d& d, double max_range) {
  double best = std::numeric_limits<double>::infinity();
  g.forEachOccupied([&](const Vec3i& k) {
    const Vec3d lo = g.origin() + k.cast<double>() * g.resolution();
    const Vec3d hi = lo + Vec3d::Constant(g.resolution());
    double t0 = 0.0, t1 = max_range;
    for (int a = 0; a < 3; ++a) {
      if (d[a] == 0.0) {
        if (o[a] < lo[a] || o[a] >= hi[a]) return;
        continue;
      }
      double ta = (lo[a] - o[a]) / d[a], tb = (hi[a] - o[a]) / d[a];
      if (ta > tb) std::swap(ta, tb);
      t0 = std::max(t0, ta);
      t1 = std::min(t1, tb);
    }
    if (t0 <= t1) best = std::min(best, t0);
  });
  return best;
}

}  // namespace

TEST(VoxelGrid, LatticeAndBoxFill) {
  VoxelGrid g(Aabb(Vec3d(-1.03, 0.0, 0.0), Vec3d(2.0, 1.0, 1.0)), 0.1);
  // Origin snapped to the 0.1 m lattice.
  EXPECT_NEAR(g.origin().x(), -1.1, 1e-12);
  EXPECT_TRUE(g.bounds().contains(Aabb(Vec3d(-1.03, 0, 0), Vec3d(2, 1, 1))));
  // A wall [0, 0.2] on x is exactly two cells thick.
  g.fillBox(Aabb(Vec3d(0.0, 0.0, 0.0), Vec3d(0.2, 1.0, 1.0)));
  EXPECT_EQ(g.occupiedCount(), 2u * 10u * 10u);
  EXPECT_TRUE(g.isOccupied(Vec3d(0.05, 0.5, 0.5)));
  EXPECT_TRUE(g.isOccupied(Vec3d(0.15, 0.5, 0.5)));
  EXPECT_FALSE(g.isOccupied(Vec3d(0.25, 0.5, 0.5)));
  EXPECT_FALSE(g.isOccupied(Vec3d(-0.05, 0.5, 0.5)));
  // Outside: free, set ignored.
  EXPECT_FALSE(g.isOccupied(Vec3d(50, 0, 0)));
  EXPECT_FALSE(g.setOccupied(Vec3d(50, 0, 0)));
  EXPECT_FALSE(g.isOccupied(Vec3d(std::nan(""), 0, 0)));
  Vec3i k;
  EXPECT_FALSE(g.keyOf(Vec3d(0, std::numeric_limits<double>::infinity(), 0), k));
  g.fillBox(Aabb(Vec3d(0.0, 0.0, 0.0), Vec3d(0.2, 1.0, 1.0)), false);
  EXPECT_EQ(g.occupiedCount(), 0u);
  const Aabb ob = g.occupiedBounds();
  EXPECT_TRUE(ob.isEmpty());
}

TEST(VoxelGrid, BadConstruction) {
  EXPECT_THROW(VoxelGrid(Aabb(Vec3d(0, 0, 0), Vec3d(1, 1, 1)), 0.0), bubble::InvalidArgument);
  EXPECT_THROW(VoxelGrid(Aabb(), 0.1), bubble::InvalidArgument);
  EXPECT_THROW(VoxelGrid(Aabb(Vec3d(0, 0, 0), Vec3d(1e6, 1e6, 1e6)), 0.1), bubble::InvalidArgument);
}

TEST(VoxelGrid, DigestIsContentOnly) {
  VoxelGrid a(Aabb(Vec3d(0, 0, 0), Vec3d(3, 3, 3)), 0.1), b(Aabb(Vec3d(-2, -1, 0), Vec3d(4, 3, 5)), 0.1);
  for (VoxelGrid* g : {&a, &b}) {
    g->setOccupied(Vec3d(1.05, 2.05, 0.55));
    g->fillEllipsoid(Vec3d(1.5, 1.5, 1.5), Vec3d(0.5, 0.3, 0.4));
  }
  EXPECT_EQ(a.digest(), b.digest());
  b.setOccupied(Vec3d(0.05, 0.05, 0.05));
  EXPECT_NE(a.digest(), b.digest());
}

TEST(VoxelGrid, CastRayMatchesBruteForce) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  for (int trial = 0; trial < 4; ++trial) {
    VoxelGrid g(Aabb(Vec3d(-1.0, -2.0, 0.0), Vec3d(5.0, 3.0, 2.5)), 0.1);
    // Sparse random cells plus a few solid blocks (chunks both empty and full).
    for (int i = 0; i < 300; ++i)
      g.setOccupied(Vec3d(-1 + 6 * u(rng), -2 + 5 * u(rng), 2.5 * u(rng)));
    g.fillBox(Aabb(Vec3d(2.0, -0.5, 0.0), Vec3d(2.6, 0.5, 2.0)));
    for (int i = 0; i < 400; ++i) {
      const Vec3d o(-1.5 + 7 * u(rng), -2.5 + 6 * u(rng), -0.5 + 3.5 * u(rng));
      Vec3d d(u(rng) - 0.5, u(rng) - 0.5, u(rng) - 0.5);
      if (i % 10 == 0) d = Vec3d(i % 20 == 0 ? 1.0 : 0.0, i % 20 == 0 ? 0.0 : -1.0, 0.0);  // axis aligned
      d.normalize();
      const double range = 0.5 + 8.0 * u(rng);
      const auto hit = g.castRay(o, d, range);
      const double bf = bruteForceHit(g, o, d, range);
      ASSERT_EQ(hit.hit, std::isfinite(bf)) << "trial " << trial << " ray " << i;
      if (hit.hit) {
        EXPECT_NEAR(hit.distance_m, bf, 1e-9);
        EXPECT_TRUE(g.isOccupied(hit.cell));
      }
    }
  }
}

// The hierarchical traversal against a plain cell-by-cell Amanatides & Woo
// walk: the same first cell (not only the same distance) on generic rays.
// (Rays exactly along lattice diagonals pass through cell edges, where the
// first cell depends on rounding and on how a tie is broken; they are left
// out on purpose.)
TEST(VoxelGrid, CastRayFirstCellMatchesCellByCellWalk) {
  VoxelGrid g(Aabb(Vec3d(0.0, 0.0, 0.0), Vec3d(6.4, 4.8, 3.2)), 0.1);
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  for (int i = 0; i < 1500; ++i) g.setOccupied(Vec3d(6.4 * u(rng), 4.8 * u(rng), 3.2 * u(rng)));
  auto walk = [&g](const Vec3d& o, const Vec3d& d, double range, Vec3i& cell) {
    const double res = g.resolution();
    const Vec3d g0 = (o - g.origin()) / res;
    Vec3i v = g0.array().floor().cast<int>();
    int step[3];
    double tmax[3], tdelta[3];
    for (int a = 0; a < 3; ++a) {
      step[a] = d[a] > 0 ? 1 : (d[a] < 0 ? -1 : 0);
      tdelta[a] = d[a] != 0 ? res / std::abs(d[a]) : std::numeric_limits<double>::infinity();
      tmax[a] = d[a] != 0 ? ((v[a] + (step[a] > 0 ? 1 : 0)) - g0[a]) * (res / d[a])
                          : std::numeric_limits<double>::infinity();
    }
    for (double t = 0.0; t <= range;) {
      if (g.isOccupied(v)) { cell = v; return true; }
      const int a = tmax[0] < tmax[1] ? (tmax[0] < tmax[2] ? 0 : 2) : (tmax[1] < tmax[2] ? 1 : 2);
      t = tmax[a];
      v[a] += step[a];
      tmax[a] += tdelta[a];
    }
    return false;
  };
  int hits = 0, rays = 0;
  for (int i = 0; i < 3000; ++i) {
    Vec3d o, d;
    o = Vec3d(0.2 + 6.0 * u(rng), 0.2 + 4.4 * u(rng), 0.2 + 2.8 * u(rng));
    d = Vec3d(u(rng) - 0.5, u(rng) - 0.5, u(rng) - 0.5);
    d.normalize();
    if (g.isOccupied(o)) continue;
    const double range = 3.0;
    Vec3i cell;
    const bool ref = walk(o, d, range, cell);
    const bubble::sim::RayHit h = g.castRay(o, d, range);
    ++rays;
    // The walk tests the cell it enters at t <= range, castRay clips at the
    // range: they agree except for a cell entered within rounding of it.
    ASSERT_EQ(h.hit, ref) << "ray " << i;
    if (h.hit) {
      EXPECT_EQ(h.cell, cell) << "ray " << i;
      ++hits;
    }
  }
  EXPECT_GT(hits, rays / 4);
}

TEST(VoxelGrid, CastRayEdgeCases) {
  VoxelGrid g(Aabb(Vec3d(0, 0, 0), Vec3d(4, 4, 4)), 0.1);
  g.fillBox(Aabb(Vec3d(2.0, 0.0, 0.0), Vec3d(2.2, 4.0, 4.0)));
  auto h = g.castRay(Vec3d(0.55, 1.0, 1.0), Vec3d(1, 0, 0), 30.0);
  ASSERT_TRUE(h.hit);
  EXPECT_NEAR(h.distance_m, 1.45, 1e-9);
  EXPECT_FALSE(g.castRay(Vec3d(0.55, 1.0, 1.0), Vec3d(1, 0, 0), 1.4).hit);
  EXPECT_FALSE(g.castRay(Vec3d(0.55, 1.0, 1.0), Vec3d(-1, 0, 0), 30.0).hit);
  // From outside the grid.
  h = g.castRay(Vec3d(-5.0, 1.0, 1.0), Vec3d(1, 0, 0), 30.0);
  ASSERT_TRUE(h.hit);
  EXPECT_NEAR(h.distance_m, 7.0, 1e-9);
  // Origin inside an obstacle.
  h = g.castRay(Vec3d(2.1, 1.0, 1.0), Vec3d(0, 1, 0), 30.0);
  ASSERT_TRUE(h.hit);
  EXPECT_EQ(h.distance_m, 0.0);
  EXPECT_FALSE(g.castRay(Vec3d(std::nan(""), 1, 1), Vec3d(1, 0, 0), 30.0).hit);
  EXPECT_FALSE(VoxelGrid().castRay(Vec3d(0, 0, 0), Vec3d(1, 0, 0), 30.0).hit);
}

TEST(VoxelGrid, SphereCollisionMatchesBruteForce) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  VoxelGrid g(Aabb(Vec3d(0, 0, 0), Vec3d(3, 3, 3)), 0.1);
  for (int i = 0; i < 200; ++i) g.setOccupied(Vec3d(3 * u(rng), 3 * u(rng), 3 * u(rng)));
  for (int i = 0; i < 300; ++i) {
    const Vec3d p(3 * u(rng), 3 * u(rng), 3 * u(rng));
    const double r = 0.05 + 0.4 * u(rng);
    bool bf = false;
    double dmin = 1e9;
    g.forEachOccupied([&](const Vec3i& k) {
      const Vec3d c = g.centre(k);
      const Vec3d d = ((p - c).cwiseAbs() - Vec3d::Constant(0.05)).cwiseMax(Vec3d::Zero());
      bf = bf || d.norm() <= r;
      dmin = std::min(dmin, d.norm());
    });
    EXPECT_EQ(g.sphereCollides(p, r), bf);
    EXPECT_NEAR(g.distanceToOccupied(p, 0.6), std::min(dmin, 0.6), 1e-12);
  }
}
