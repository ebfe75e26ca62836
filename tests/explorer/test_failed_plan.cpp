// Explorer: what a plan that finds nothing new to fly does while the vehicle
// is moving (docs/explorer.md, "What one plan does"; statuses Failed and
// NoReachableFrontier). Either the trajectory it is flying still holds —
// then the plan carries nothing and the explorer keeps it — or it does not,
// and the plan carries a brake to rest.
//
// Set-up: the vehicle flies its first trajectory; at time tau a scan shows
// a closed shell of obstacles around it (radius R), so no viewpoint can be
// reached (NoReachableFrontier; a Failed plan follows the same rule). With
// R beyond what is left of the trajectory, the trajectory still holds; with
// the vehicle pushed 0.6 m off it, it does not, and the vehicle must brake
// inside the shell.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <memory>
#include <optional>
#include <random>

#include "bubble/explorer/explorer.hpp"
#include "scenes.hpp"

using namespace bubble;
using explorer::Explorer;
using explorer::ExplorerParams;
using explorer::PlanStatus;

namespace {

struct Flight {
  sim::Scene scene;
  sim::LidarModel lidar = test_scenes::testLidar();
  std::unique_ptr<Explorer> ex;
  explorer::PlanResult first;

  explicit Flight(sim::Scene s) : scene(std::move(s)) {
    ex = std::make_unique<Explorer>(test_scenes::explorerParamsFor(scene));
    const VehicleState st = scene.startState();
    for (int i = 0; i < 12; ++i) {
      PointCloud pc;
      lidar.scan(scene.occupancy, lidar.sensorPose(st.position, scene.start_yaw_rad + 0.5 * i), 0.1 * i, pc);
      ex->addScan(pc);
    }
    VehicleState s0 = st;
    s0.stamp_s = 1.2;
    first = ex->plan(s0);
  }

  /// The vehicle on the first trajectory at tau (s after its start).
  VehicleState at(double tau) const {
    VehicleState s;
    s.position = first.trajectory.position(tau);
    s.velocity = first.trajectory.velocity(tau);
    s.acceleration = first.trajectory.acceleration(tau);
    s.yaw_rad = first.yawAt(tau);
    s.stamp_s = first.start_time_s + tau;
    return s;
  }

  /// A scan from `c` of a spherical shell of radius R around it; rays that
  /// would cross a cell the explorer knows to be occupied are left out (the
  /// obstacle closes the shell there and is not cleared).
  void shell(const Vec3d& c, double R, double stamp) {
    PointCloud pc;
    pc.sensor_pose = Pose::fromYaw(c, 0.0);
    pc.stamp_s = stamp;
    const double step = 0.04 / R;  // about 4 cm between points on the shell
    for (double el = -0.5 * M_PI; el <= 0.5 * M_PI + 1e-9; el += step) {
      const int n = std::max(1, static_cast<int>(std::ceil(2.0 * M_PI * std::cos(el) / step)));
      for (int k = 0; k < n; ++k) {
        const double az = 2.0 * M_PI * k / n;
        const Vec3d q = c + R * Vec3d(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));
        bool clear = true;
        for (double u = 0.0; u <= R && clear; u += 0.03) clear = !ex->grid().isOccupied(c + (q - c) * (u / R));
        if (clear) pc.points.push_back(q.cast<float>());
      }
    }
    // Four scans: a cell that was known free needs three hits to turn
    // occupied (log-odds from the clamp at 0.12 with prob_hit 0.7).
    for (int k = 0; k < 4; ++k) {
      pc.stamp_s = stamp - 0.01 * (3 - k);
      ASSERT_TRUE(ex->addScan(pc));
    }
  }
};

/// Smallest distance from the samples of `tr` on [t0, T] to `c`, and largest.
std::pair<double, double> distanceRange(const trajectory::Trajectory& tr, double t0, const Vec3d& c) {
  double lo = 1e9, hi = 0.0;
  for (double t = t0; t <= tr.duration() + 1e-9; t += 0.01) {
    const double d = (tr.position(std::min(t, tr.duration())) - c).norm();
    lo = std::min(lo, d);
    hi = std::max(hi, d);
  }
  return {lo, hi};
}

/// A cell under the lower half of the vehicle sphere at `q` (radius `rad`)
/// that `grid` does not know, if any.
std::optional<Vec3d> unknownBelow(const map::OccupancyGrid& grid, const Vec3d& q, double rad) {
  const double res = grid.resolution();
  const map::CellKey c = grid.coordToKey(q);
  for (int dx = -4; dx <= 4; ++dx)
    for (int dy = -4; dy <= 4; ++dy)
      for (int dz = -4; dz < 0; ++dz) {
        const map::CellKey k(c.x + dx, c.y + dy, c.z + dz);
        const Vec3d cc = grid.keyToCoord(k);
        if ((((q - cc).cwiseAbs().array() - 0.5 * res).cwiseMax(0.0)).matrix().norm() >= rad - 0.005) continue;
        if (grid.isUnknown(k)) return cc;
      }
  return std::nullopt;
}

/// The small pillar hall seen by a MID360 (8,000 points per scan).
struct BlindBelowHall {
  sim::Scene scene = test_scenes::smallPillars();
  sim::LidarModel lidar = [] {
    sim::LidarParams lp = sim::LidarParams::livoxMid360();
    lp.points_per_scan = 8000;
    return sim::LidarModel(lp);
  }();
  ExplorerParams params = [this] {
    ExplorerParams p = test_scenes::explorerParamsFor(scene);
    p.sensor = sim::LidarParams::livoxMid360().fov;
    return p;
  }();
};

/// Every sample (0.01 s) of `tr` more than 2 mm below `start` has every
/// cell under the lower half of the vehicle sphere known; counts them.
::testing::AssertionResult descendsOverKnownCells(const trajectory::Trajectory& tr, const Vec3d& start,
                                                  const map::OccupancyGrid& grid, double rad, int& descending) {
  const double T = tr.duration();
  for (double tt = 0.0; tt <= T + 1e-9; tt += 0.01) {
    const Vec3d q = tr.position(std::min(tt, T));
    if (q.z() >= start.z() - 0.002) continue;
    ++descending;
    if (const auto cc = unknownBelow(grid, q, rad))
      return ::testing::AssertionFailure() << "t " << tt << " of " << T << " at " << q.transpose() << " (start "
                                           << start.transpose() << "): unknown cell " << cc->transpose()
                                           << " below the sphere";
  }
  return ::testing::AssertionSuccess();
}

/// Scans of a MID360 (blind below -7 deg) from a random spot low over the
/// floor of the small pillar hall: the floor within a few metres stays
/// unknown. False when the spot is not usable.
bool scanLowOverTheFloor(const sim::Scene& scene, const sim::LidarModel& lidar, Explorer& ex, std::mt19937& rng,
                         VehicleState& st) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const double rad = ex.params().vehicle_radius_m;
  st = scene.startState();
  st.position += Vec3d(1.0 * u(rng), 1.0 * u(rng), 0.0);
  st.position.z() = rad + 0.02 + 0.15 * (1.0 + u(rng));  // 2-32 cm above the floor's top
  if (scene.occupancy.isOccupied(st.position)) return false;
  for (int i = 0; i < 6; ++i) {
    PointCloud pc;
    lidar.scan(scene.occupancy, lidar.sensorPose(st.position, 0.5 * i), 0.1 * i, pc);
    ex.addScan(pc);
  }
  st.stamp_s = 0.6;
  return true;
}

}  // namespace

TEST(Explorer, NoViewpointReachableWhileMovingKeepsAHoldingTrajectoryOrBrakesInsideTheObstacles) {
  int kept = 0, braked = 0;
  for (int which = 0; which < 2; ++which) {
    for (int trial = 0; trial < 6; ++trial) {
      Flight f(which == 0 ? test_scenes::smallPillars() : test_scenes::smallRoom());
      ASSERT_EQ(f.first.status, PlanStatus::Exploring) << f.first.message;
      ASSERT_TRUE(f.first.hasTrajectory());
      const ExplorerParams& p = f.ex->params();
      const double T = f.first.trajectory.duration();
      const bool keep_case = trial % 2 == 0;
      // Keep: late on the trajectory, still moving; brake: early on it.
      // Trials differ in where along it.
      double tau = -1.0;
      if (keep_case) {
        for (double t = T - 0.15 - 0.1 * (trial / 2); t > 0.0; t -= 0.05)
          if (f.first.trajectory.velocity(t).norm() >= 0.3) {
            tau = t;
            break;
          }
      } else {
        // Accelerating, at 0.5-0.9 m/s (a small shell holds the brake).
        const double v_want = 0.5 + 0.2 * (trial / 2);
        for (double t = 0.02; t <= 0.5 * T; t += 0.02)
          if (f.first.trajectory.velocity(t).norm() >= v_want) {
            tau = t;
            break;
          }
      }
      ASSERT_GT(tau, 0.0) << "the first trajectory never reaches the test speed";
      VehicleState s = f.at(tau);
      const double v = s.velocity.norm();
      ASSERT_GE(v, 0.2);
      if (!keep_case) {
        // The vehicle 0.6 m beside its trajectory (a gust, a tracking
        // error): the trajectory no longer holds. A clear, free spot.
        const Vec3d side = s.velocity.cross(Vec3d::UnitZ()).normalized();
        bool placed = false;
        for (double sign : {1.0, -1.0}) {
          const Vec3d q = s.position + sign * 0.6 * side;
          const auto d = f.ex->obstacles().nearestDistance(q);
          if (f.ex->grid().isFree(q) && (!d || *d > p.vehicle_radius_m + 0.5)) {
            s.position = q;
            placed = true;
            break;
          }
        }
        if (!placed) continue;
      }
      // The shell: beyond what is left of the trajectory (keep) or beyond
      // the braking distance (brake).
      const auto left = distanceRange(f.first.trajectory, tau, s.position);
      const double stop_m = v * v / (2.0 * 0.8 * p.a_max_mps2) + 0.2;
      const double R = keep_case ? left.second + p.vehicle_radius_m + 0.6 : stop_m + p.vehicle_radius_m + 0.6;
      f.shell(s.position, R, s.stamp_s - 0.01);

      const auto r = f.ex->plan(s);
      SCOPED_TRACE(std::string(keep_case ? "keep" : "brake") + " case, scene " + std::to_string(which) +
                   ", trial " + std::to_string(trial) + ": " + r.message);
      ASSERT_EQ(r.status, PlanStatus::NoReachableFrontier)
          << "R " << R << " at " << s.position.transpose()
          << (r.tour.empty() ? std::string(" no tour")
                             : " target " + std::to_string((r.tour.front().position - s.position).norm()) + " m away, prefix " + std::to_string(r.stats.known_prefix) + " path " + std::to_string(r.stats.path_length_m) + " traj reach " + std::to_string(r.hasTrajectory() ? distanceRange(r.trajectory, 0.0, s.position).second : -1.0));
      if (keep_case) {
        // Nothing new to fly, and the explorer still holds the first
        // trajectory, which keeps the vehicle radius from the shell.
        EXPECT_FALSE(r.hasTrajectory());
        EXPECT_EQ(f.ex->lastPlan().start_time_s, f.first.start_time_s);
        EXPECT_EQ(f.ex->lastPlan().trajectory.duration(), T);
        for (double t = tau; t <= T; t += 0.02) {
          const auto d = f.ex->obstacles().nearestDistance(f.first.trajectory.position(t));
          ASSERT_TRUE(d.has_value());
          EXPECT_GT(*d - 0.87 * p.map_resolution_m, p.vehicle_radius_m - 0.12) << "t=" << t;
        }
        ++kept;
      } else {
        // A brake from the vehicle's state to rest, inside the shell, clear
        // of it, within the limits, in known free space; and it is the
        // explorer's trajectory now.
        ASSERT_TRUE(r.hasTrajectory());
        const auto& tr = r.trajectory;
        EXPECT_LT((tr.position(0.0) - s.position).norm(), 1e-6);
        EXPECT_LT((tr.velocity(0.0) - s.velocity).norm(), 1e-6);
        EXPECT_LT(tr.velocity(tr.duration()).norm(), 1e-3);
        EXPECT_LE(tr.maxSpeed(0.01), std::max(v, p.v_max_mps) * 1.02);
        EXPECT_LE(tr.maxAcceleration(0.01), p.a_max_mps2 * 1.05);
        EXPECT_LT(distanceRange(tr, 0.0, s.position).second, R - p.vehicle_radius_m);
        for (double t = 0.0; t <= tr.duration() + 1e-9; t += 0.02) {
          const Vec3d q = tr.position(std::min(t, tr.duration()));
          EXPECT_TRUE(f.ex->grid().isFree(q)) << "t=" << t;
          const auto d = f.ex->obstacles().nearestDistance(q);
          ASSERT_TRUE(d.has_value());
          EXPECT_GT(*d - 0.87 * p.map_resolution_m, p.vehicle_radius_m - 0.12) << "t=" << t;
        }
        EXPECT_EQ(f.ex->lastPlan().start_time_s, s.stamp_s);
        ++braked;
      }
    }
  }
  std::printf("kept %d, braked %d\n", kept, braked);
  // Both rules were exercised (the test cannot pass on set-ups it skipped).
  EXPECT_GE(kept, 4);
  EXPECT_GE(braked, 2);
}

// A sensor blind below (MID360: nothing under -7 deg) never sees the floor
// under a descending vehicle (see also SensorBlindBelowNeverDescendsIntoUnknownAtTheStart). A trajectory may go lower than its start only
// over known cells: every cell the vehicle sphere touches below its centre
// cell must be known wherever a sample is more than 1 mm under the start
// (the 5 cm slack of sessions 5-8 restarted with every replan: a
// Forest/MID360 vehicle crept down onto an unseen ground cell).
TEST(Explorer, BlindBelowSensorDescendsOnlyOverKnownCells) {
  const BlindBelowHall hall;
  const sim::Scene& scene = hall.scene;
  const sim::LidarModel& lidar = hall.lidar;
  const ExplorerParams& params = hall.params;
  const double rad = params.vehicle_radius_m;
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  int trajectories = 0, descending = 0, level_brakes = 0;
  std::size_t seed_rejections = 0;
  for (int trial = 0; trial < 40; ++trial) {
    Explorer ex(params);
    // Scans from where the vehicle is, low over the floor: the floor within
    // a few metres stays unknown (the blind cone under -7 deg).
    VehicleState st;
    if (!scanLowOverTheFloor(scene, lidar, ex, rng, st)) continue;
    const auto clear = ex.obstacles().nearestDistance(st.position);
    if (!ex.grid().isFree(st.position) || (clear && *clear < rad + 0.1)) continue;
    st.yaw_rad = M_PI * u(rng);
    const double dir = M_PI * u(rng), vh = 0.4 * (1.0 + u(rng));
    st.velocity = Vec3d(vh * std::cos(dir), vh * std::sin(dir), -0.1 * (1.0 + u(rng)));  // level or going down
    const auto r = ex.plan(st);
    seed_rejections += r.stats.seed_below_rejections;
    if (!r.hasTrajectory()) continue;
    if (r.stats.level_brake) {
      // The one exception (no trajectory to a target, and no stop keeps the
      // height): a brake that sinks no more than stopping the vertical speed
      // needs (FailedPlanWhileDescendingKeepsAHoldingTrajectoryOrBrakesLevel).
      ++level_brakes;
      const double vz = -st.velocity.z();
      for (double t = 0.0; t <= r.trajectory.duration(); t += 0.01)
        ASSERT_GE(r.trajectory.position(t).z(), st.position.z() - (vz * vz / params.a_max_mps2 + 0.02) - 1e-6)
            << "trial " << trial << " t " << t;
      continue;
    }
    ++trajectories;
    ASSERT_TRUE(descendsOverKnownCells(r.trajectory, st.position, ex.grid(), rad, descending)) << "trial " << trial;
  }
  std::printf("[blind below] %d trajectories from descending states, %d samples below their start, "
              "%zu seeds rejected before the optimiser, %d level brakes\n",
              trajectories, descending, seed_rejections, level_brakes);
  // Seeds over the unseen floor are rejected before the optimiser (the
  // trajectories above show that this keeps the rule).
  EXPECT_GT(seed_rejections, 0u);
  // (The session-8 rule fails this at trial 0: a sample 3.6 mm under its
  // start touches an unseen floor cell.)
  EXPECT_GT(trajectories, 5);

  // The other side of the rule: where the floor is known (seen from a low
  // spot 3-5 m away: the blind cone hides only the floor within ~8x the
  // sensor height), a vehicle sinking at 0.3-0.6 m/s may go below its start,
  // and its trajectories do. So the check above runs on samples below the
  // start here (it had none above: those states cannot sink).
  int known_trajectories = 0, known_descending = 0;
  for (int trial = 0; trial < 40 && known_trajectories < 8; ++trial) {
    Explorer ex(params);
    VehicleState a;
    if (!scanLowOverTheFloor(scene, lidar, ex, rng, a)) continue;
    const double bearing = M_PI * u(rng), dist = 4.0 + u(rng);
    VehicleState st = a;
    st.position = a.position + Vec3d(dist * std::cos(bearing), dist * std::sin(bearing), 0.0);
    st.position.z() = 0.9 + 0.2 * u(rng);
    if (!scene.exploration_box.contains(st.position) || !ex.grid().isFree(st.position)) continue;
    const auto clear = ex.obstacles().nearestDistance(st.position);
    if (clear && *clear < rad + 0.3) continue;
    if (unknownBelow(ex.grid(), st.position - Vec3d(0.0, 0.0, 0.3), rad)) continue;  // the floor below is known
    st.yaw_rad = M_PI * u(rng);
    const double dir = M_PI * u(rng);
    st.velocity = Vec3d(0.3 * std::cos(dir), 0.3 * std::sin(dir), -0.45 + 0.15 * u(rng));
    const auto r = ex.plan(st);
    if (!r.hasTrajectory() || r.stats.level_brake) continue;
    ++known_trajectories;
    ASSERT_TRUE(descendsOverKnownCells(r.trajectory, st.position, ex.grid(), rad, known_descending))
        << "known-floor trial " << trial;
  }
  std::printf("[blind below, known floor] %d trajectories, %d samples below their start\n", known_trajectories,
              known_descending);
  EXPECT_GE(known_trajectories, 3);
  EXPECT_GT(known_descending, 0);
}

TEST(Explorer, BlindBelowSensorEscapesNoLowerOverUnseenCells) {
  // A blocked start (the sphere overlaps an occupied cell) of a descending
  // MID360 vehicle low over a floor it has not seen: the escape may not go
  // lower than the start where the cells below are unknown (a Forest/MID360
  // run, seed 4, was flown down 0.8 m in 17 successive escapes onto unseen
  // ground).
  const BlindBelowHall hall;
  const sim::Scene& scene = hall.scene;
  const sim::LidarModel& lidar = hall.lidar;
  const ExplorerParams& params = hall.params;
  const double rad = params.vehicle_radius_m;
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  int blocked = 0, escapes = 0, descending = 0;
  for (int trial = 0; trial < 60 && blocked < 20; ++trial) {
    Explorer ex(params);
    VehicleState st;
    if (!scanLowOverTheFloor(scene, lidar, ex, rng, st)) continue;
    // A blocked spot near the scan position: nearest occupied cell centre
    // 0.12-0.2 m away, at or above the scan height.
    bool found = false;
    for (int k = 0; k < 4000 && !found; ++k) {
      const Vec3d q = st.position + Vec3d(1.5 * u(rng), 1.5 * u(rng), 0.4 * (1.0 + u(rng)));
      if (!ex.grid().isFree(q)) continue;
      const auto d = ex.obstacles().nearestDistance(q);
      if (!d || *d < 0.12 || *d > 0.2) continue;
      st.position = q;
      found = true;
    }
    if (!found) continue;
    ++blocked;
    const double dir = M_PI * u(rng);
    st.velocity = Vec3d(0.2 * std::cos(dir), 0.2 * std::sin(dir), -0.1 - 0.1 * (1.0 + u(rng)));
    const auto r = ex.plan(st);
    ASSERT_EQ(r.status, PlanStatus::StartBlocked) << r.message;
    if (!r.hasTrajectory()) continue;
    ++escapes;
    ASSERT_TRUE(descendsOverKnownCells(r.trajectory, st.position, ex.grid(), rad, descending)) << "trial " << trial;
  }
  std::printf("[blind below, escape] %d blocked starts, %d escapes, %d samples below their start\n", blocked,
              escapes, descending);
  EXPECT_GE(blocked, 10);
}

TEST(Explorer, FailedPlanWhileDescendingKeepsAHoldingTrajectoryOrBrakesLevel) {
  // A sensor blind below (MID360) low over a floor it has not seen: the
  // vehicle flies its first trajectory and, at tau, sinks (a downdraft): no
  // trajectory from the sinking state passes the below rule, so the plan is
  // Failed. On its trajectory, the trajectory still holds: kept. Pushed
  // 0.6 m off it as well: a brake to rest at the start's height, sinking no
  // more than braking the vertical speed needs (without one, before session
  // 12, the plan left the moving vehicle with nothing to fly).
  const BlindBelowHall hall;
  const double rad = hall.params.vehicle_radius_m, a_max = hall.params.a_max_mps2;
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  int kept = 0, braked = 0, unbraked = 0;
  for (int trial = 0; trial < 40; ++trial) {
    Explorer ex(hall.params);
    VehicleState st;
    if (!scanLowOverTheFloor(hall.scene, hall.lidar, ex, rng, st)) continue;
    st.yaw_rad = M_PI * u(rng);
    const auto first = ex.plan(st);
    if (first.status != PlanStatus::Exploring || !first.hasTrajectory()) continue;
    const double T = first.trajectory.duration();
    const double tau = (0.5 + 0.3 * u(rng)) * T;
    VehicleState s;
    s.position = first.trajectory.position(tau);
    s.velocity = first.trajectory.velocity(tau);
    s.yaw_rad = first.yawAt(tau);
    s.stamp_s = first.start_time_s + tau;
    s.velocity.z() -= 0.3 + 0.15 * u(rng);
    const bool brake_case = trial % 2 == 1;
    if (brake_case) s.position.x() += u(rng) > 0.0 ? 0.6 : -0.6;
    const auto clear = ex.obstacles().nearestDistance(s.position);
    if (!ex.grid().isFree(s.position) || (clear && *clear < rad + 0.1)) continue;
    const auto r = ex.plan(s);
    SCOPED_TRACE("trial " + std::to_string(trial) + (brake_case ? " (off the trajectory)" : "") + ": " + r.message);
    if (r.status != PlanStatus::Failed) continue;
    if (!brake_case) {
      // Nothing new to fly; the first trajectory is still the explorer's.
      EXPECT_FALSE(r.hasTrajectory());
      EXPECT_EQ(ex.lastPlan().start_time_s, first.start_time_s);
      EXPECT_EQ(ex.lastPlan().trajectory.duration(), T);
      ++kept;
      continue;
    }
    // A brake from its state to rest, within the limits, clear of the
    // obstacles, in known free cells, at most the unavoidable sink below the
    // start. None when no stop passes the other checks (the push moved the
    // vehicle next to unknown space, which every stop ahead enters).
    if (!r.hasTrajectory()) {
      ++unbraked;
      continue;
    }
    const auto& tr = r.trajectory;
    EXPECT_LT((tr.position(0.0) - s.position).norm(), 1e-6);
    EXPECT_LT((tr.velocity(0.0) - s.velocity).norm(), 1e-6);
    EXPECT_LT(tr.velocity(tr.duration()).norm(), 1e-3);
    EXPECT_LE(tr.maxAcceleration(0.01), a_max * 1.05);
    const double vz = -s.velocity.z();
    double lowest = s.position.z();
    for (double t = 0.0; t <= tr.duration() + 1e-9; t += 0.01) {
      const Vec3d q = tr.position(std::min(t, tr.duration()));
      lowest = std::min(lowest, q.z());
      EXPECT_TRUE(ex.grid().isFree(q)) << "t=" << t;
      const auto d = ex.obstacles().nearestDistance(q);
      ASSERT_TRUE(d.has_value());
      EXPECT_GT(*d - 0.87 * hall.params.map_resolution_m, rad - 0.12) << "t=" << t;
    }
    EXPECT_LE(s.position.z() - lowest, vz * vz / a_max + 0.02 + 1e-6);
    // A sinking vehicle must sink a little before it stops (the brake is not
    // a jump back up): at least what braking at a_max costs, with a margin.
    EXPECT_GE(s.position.z() - lowest, 0.5 * vz * vz / (2.0 * a_max));
    EXPECT_EQ(ex.lastPlan().start_time_s, s.stamp_s);
    ++braked;
  }
  std::printf("[blind below, failed] kept %d, braked %d, no brake %d\n", kept, braked, unbraked);
  // Both rules were exercised; without the level stop no pushed vehicle
  // braked (every line-of-flight stop sinks over the unseen floor).
  EXPECT_GE(kept, 4);
  EXPECT_GE(braked, 4);
  EXPECT_GE(braked, 2 * unbraked);
}
