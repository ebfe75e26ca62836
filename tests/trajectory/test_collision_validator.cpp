#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <tuple>

#include "bubble/core/error.hpp"
#include "bubble/trajectory/collision_validator.hpp"

namespace bt = bubble::trajectory;
using bubble::Vec3d;

namespace {

/// Straight constant-speed trajectory a -> b over `duration` seconds.
bt::Trajectory line(const Vec3d& a, const Vec3d& b, double duration) {
  bt::Trajectory::Coefficients c = bt::Trajectory::Coefficients::Zero();
  c.col(0) = a;
  c.col(1) = (b - a) / duration;
  return bt::Trajectory({duration}, {c});
}

/// Cell centres of a wall x in [x0, x0 + res), y, z in [-2, 2].
std::vector<Vec3d> wall(double x0, double res) {
  std::vector<Vec3d> cells;
  for (double y = -2.0 + res / 2; y < 2.0; y += res)
    for (double z = -2.0 + res / 2; z < 2.0; z += res) cells.emplace_back(x0 + res / 2, y, z);
  return cells;
}

}  // namespace

TEST(CollisionValidator, FindsAWallPlacedOnPurpose) {
  const double res = 0.1;
  // Cells snap to the octree grid: x0 = 5.0 covers x in [5.0, 5.1).
  bt::CollisionValidator gate(wall(5.0, res), res);
  EXPECT_GT(gate.occupiedCount(), 1000u);
  const bt::Trajectory traj = line(Vec3d(0, 0.05, 0.05), Vec3d(10, 0.05, 0.05), 5.0);  // 2 m/s
  const auto t = gate.firstCollisionTime(traj);
  ASSERT_TRUE(t.has_value());
  // Sphere of 0.3 m touches the wall face x = 5.0 when the centre is at 4.7 m (t = 2.35 s).
  EXPECT_NEAR(*t, 2.35, 0.02 + 1e-9);
  EXPECT_GE(*t, 2.35 - 1e-9 - 0.0);
  // Starting the check after the wall was passed finds nothing... the wall
  // is 0.1 m thick: centre beyond 5.4 m (t > 2.7 s) is free again.
  EXPECT_FALSE(gate.firstCollisionTime(traj, 2.8).has_value());
}

TEST(CollisionValidator, FreeTrajectoryHasNoCollision) {
  const double res = 0.1;
  bt::CollisionValidator gate(wall(5.0, res), res);
  // Parallel to the wall, 1 m in front of it.
  const bt::Trajectory traj = line(Vec3d(4.0, -5, 0), Vec3d(4.0, 5, 0), 5.0);
  EXPECT_FALSE(gate.firstCollisionTime(traj).has_value());
  EXPECT_GE(gate.lastCheckedPoses(), 250u);
  // An empty map and an empty trajectory are free.
  bt::CollisionValidator empty({}, res);
  EXPECT_FALSE(empty.firstCollisionTime(traj).has_value());
  EXPECT_FALSE(gate.firstCollisionTime(bt::Trajectory()).has_value());
}

TEST(CollisionValidator, IncrementalCellsAndNonFiniteInput) {
  const double res = 0.1;
  bt::CollisionValidator gate({Vec3d(std::nan(""), 0, 0)}, res);
  EXPECT_EQ(gate.droppedCount(), 1u);
  EXPECT_EQ(gate.occupiedCount(), 0u);
  const bt::Trajectory traj = line(Vec3d(0, 0, 0), Vec3d(6, 0, 0), 3.0);
  EXPECT_FALSE(gate.firstCollisionTime(traj).has_value());
  gate.addOccupied({Vec3d(3.05, 0.05, 0.05)});
  EXPECT_EQ(gate.occupiedCount(), 1u);
  const auto t = gate.firstCollisionTime(traj);
  ASSERT_TRUE(t.has_value());
  EXPECT_NEAR(*t, (3.0 - 0.3) / 2.0, 0.02 + 1e-9);
}

TEST(CollisionValidator, BoxShapeFollowsHeading) {
  const double res = 0.1;
  bt::CollisionValidatorParams P;
  P.shape = bt::CollisionValidatorParams::Shape::Box;
  P.box_half_extents_m = Vec3d(0.6, 0.2, 0.1);  // long along body x
  // A single cell 0.4 m beside a path along x: the box (0.2 m half width)
  // misses it when yawed along x; the same box moving along y with the cell
  // 0.4 m ahead-side hits it.
  bt::CollisionValidator gate({Vec3d(3.05, 0.45, 0.05)}, res, P);
  EXPECT_FALSE(gate.firstCollisionTime(line(Vec3d(0, 0.05, 0.05), Vec3d(6, 0.05, 0.05), 3.0)).has_value());
  EXPECT_TRUE(gate.inCollision(Vec3d(3.05, 0.05, 0.05), M_PI / 2));
  EXPECT_FALSE(gate.inCollision(Vec3d(3.05, 0.05, 0.05), 0.0));
}

TEST(CollisionValidator, AgreesWithBruteForceSphereVsCells) {
  std::mt19937 rng(9);
  std::uniform_real_distribution<double> u(-3.0, 3.0);
  const double res = 0.2, r = 0.3;
  std::vector<Vec3d> cells;
  for (int i = 0; i < 150; ++i) {
    // centres on the octree grid: (k + 0.5) * res
    cells.emplace_back((std::floor(u(rng) / res) + 0.5) * res, (std::floor(u(rng) / res) + 0.5) * res,
                       (std::floor(u(rng) / res) + 0.5) * res);
  }
  bt::CollisionValidatorParams P;
  P.vehicle_radius_m = r;
  bt::CollisionValidator gate(cells, res, P);
  int agree = 0, hits = 0;
  for (int k = 0; k < 2000; ++k) {
    const Vec3d p(u(rng), u(rng), u(rng));
    double best = 1e9;
    for (const Vec3d& c : cells) {
      const Vec3d d = ((p - c).cwiseAbs() - Vec3d::Constant(res / 2)).cwiseMax(0.0);
      best = std::min(best, d.norm());
    }
    if (std::abs(best - r) < 1e-3) continue;  // too close to call
    const bool truth = best < r;
    hits += truth;
    agree += (truth == gate.inCollision(p));
    EXPECT_EQ(truth, gate.inCollision(p)) << p.transpose() << " dist " << best;
  }
  EXPECT_GT(hits, 50);
}

TEST(CollisionValidator, RejectsBadParams) {
  bt::CollisionValidatorParams P;
  P.vehicle_radius_m = 0.0;
  EXPECT_THROW(bt::CollisionValidator({}, 0.1, P), bubble::InvalidArgument);
  P = {};
  P.sample_dt_s = -1;
  EXPECT_THROW(P.validate(), bubble::InvalidArgument);
  P = {};
  P.box_half_extents_m = Vec3d(0.1, 0, 0.1);
  EXPECT_THROW(P.validate(), bubble::InvalidArgument);
  EXPECT_THROW(bt::CollisionValidator({}, 0.0), bubble::InvalidArgument);
}

TEST(CollisionValidator, RemovedCellsAgreeWithAFreshValidatorAndBruteForce) {
  // Random cells added and removed in small batches (the per-scan path that
  // updates inner nodes eagerly) and in one large batch (lazy path): every
  // query agrees with a validator built from the surviving cells and with a
  // brute-force sphere-vs-box test.
  std::mt19937 rng(21);
  std::uniform_real_distribution<double> u(-3.0, 3.0);
  const double res = 0.2, r = 0.3;
  const auto snap = [&](double v) { return (std::floor(v / res) + 0.5) * res; };
  std::vector<Vec3d> cells;
  for (int i = 0; i < 1500; ++i) cells.emplace_back(snap(u(rng)), snap(u(rng)), snap(u(rng)));
  std::sort(cells.begin(), cells.end(), [](const Vec3d& a, const Vec3d& b) {
    return std::tie(a.x(), a.y(), a.z()) < std::tie(b.x(), b.y(), b.z());
  });
  cells.erase(std::unique(cells.begin(), cells.end()), cells.end());
  bt::CollisionValidatorParams P;
  P.vehicle_radius_m = r;
  for (const bool small_batches : {true, false}) {
    bt::CollisionValidator gate(cells, res, P);
    std::vector<Vec3d> keep, gone;
    for (std::size_t i = 0; i < cells.size(); ++i) (i % 3 == 0 ? gone : keep).push_back(cells[i]);
    gone.emplace_back(100.0, 100.0, 100.0);  // never held: ignored
    if (small_batches) {
      for (std::size_t i = 0; i < gone.size(); i += 7)
        gate.removeOccupied(std::vector<Vec3d>(gone.begin() + static_cast<std::ptrdiff_t>(i),
                                               gone.begin() + static_cast<std::ptrdiff_t>(std::min(i + 7, gone.size()))));
    } else {
      gate.removeOccupied(gone);
    }
    gate.removeOccupied({Vec3d(std::nan(""), 0.0, 0.0)});
    EXPECT_EQ(gate.droppedCount(), 1u);
    EXPECT_EQ(gate.occupiedCount(), keep.size());
    const bt::CollisionValidator fresh(keep, res, P);
    // Every removed cell's centre is free unless a kept cell is within r.
    int hits = 0, checked = 0;
    for (int k = 0; k < 1500; ++k) {
      const Vec3d p = k < 300 ? gone[static_cast<std::size_t>(k) % (gone.size() - 1)] : Vec3d(u(rng), u(rng), u(rng));
      double best = 1e9;
      for (const Vec3d& c : keep) {
        const Vec3d d = ((p - c).cwiseAbs() - Vec3d::Constant(res / 2)).cwiseMax(0.0);
        best = std::min(best, d.norm());
      }
      if (std::abs(best - r) < 1e-3) continue;
      ++checked;
      hits += best < r;
      EXPECT_EQ(gate.inCollision(p), best < r) << (small_batches ? "small" : "large") << " " << p.transpose();
      EXPECT_EQ(gate.inCollision(p), fresh.inCollision(p));
    }
    EXPECT_GT(hits, 100);
    EXPECT_GT(checked - hits, 100);
  }
}
