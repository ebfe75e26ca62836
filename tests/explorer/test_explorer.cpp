// Explorer facade: parameters, statuses on bad input, queue/tour invariants,
// trajectory safety and the replanning triggers.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <limits>
#include <random>
#include <map>
#include <set>
#include <tuple>

#include "bubble/core/error.hpp"
#include "bubble/core/sensor_model.hpp"
#include "bubble/explorer/explorer.hpp"
#include "bubble/map/astar.hpp"
#include "scenes.hpp"

using namespace bubble;
using explorer::Explorer;
using explorer::ExplorerParams;
using explorer::PlanStatus;
using explorer::Strategy;

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

/// The explorer after a few scans from the start of `scene`, spinning in place.
struct Warm {
  sim::Scene scene;
  sim::LidarModel lidar = test_scenes::testLidar();
  ExplorerParams params;
  std::unique_ptr<Explorer> ex;
  VehicleState state;

  explicit Warm(sim::Scene s, Strategy strategy = Strategy::Bubble, int scans = 12) : scene(std::move(s)) {
    params = test_scenes::explorerParamsFor(scene);
    params.strategy = strategy;
    ex = std::make_unique<Explorer>(params);
    state = scene.startState();
    for (int i = 0; i < scans; ++i) scanAt(state.position, scene.start_yaw_rad + 0.5 * i, 0.1 * i);
    state.stamp_s = 0.1 * scans;
  }
  void scanAt(const Vec3d& pos, double yaw, double t) {
    PointCloud pc;
    lidar.scan(scene.occupancy, lidar.sensorPose(pos, yaw), t, pc);
    ASSERT_TRUE(ex->addScan(pc));
  }
};

bool isPermutationOf(const std::vector<viewpoint::Viewpoint>& a, const std::vector<viewpoint::Viewpoint>& b) {
  if (a.size() != b.size()) return false;
  std::multiset<std::tuple<double, double, double>> sa, sb;
  for (const auto& v : a) sa.emplace(v.position.x(), v.position.y(), v.position.z());
  for (const auto& v : b) sb.emplace(v.position.x(), v.position.y(), v.position.z());
  return sa == sb;
}

/// Every sample of the trajectory is in known free space and keeps the
/// vehicle radius from every occupied cell of the explorer's own map.
void expectSafe(const Explorer& ex, const explorer::PlanResult& r) {
  ASSERT_TRUE(r.hasTrajectory());
  const double T = r.trajectory.duration();
  const double rad = ex.params().vehicle_radius_m;
  for (double t = 0.0; t <= T + 1e-9; t += 0.02) {
    const Vec3d q = r.trajectory.position(t);
    if (t > 0.2) {
      EXPECT_TRUE(ex.grid().isFree(q)) << "t=" << t << " at " << q.transpose();
    }
    if (const auto d = ex.obstacles().nearestDistance(q)) {
      // Distance to a cell centre minus the half diagonal bounds the
      // distance to the cell box from below.
      EXPECT_GT(*d - 0.87 * ex.params().map_resolution_m, rad - 0.12) << "t=" << t;
    }
  }
  EXPECT_LE(r.trajectory.maxSpeed(0.01), ex.params().v_max_mps * 1.05);
  EXPECT_LE(r.trajectory.maxAcceleration(0.01), ex.params().a_max_mps2 * 1.05);
}

/// The first time (0.1 s steps) cell centre c is in the sensor's view along
/// the plan's trajectory at its yaw reference; infinity when never.
double firstSeen(const SensorModel& sensor, const explorer::PlanResult& r, const Vec3d& c) {
  const double T = r.trajectory.duration();
  for (double ts = 0.0; ts <= T + 1e-9; ts += 0.1)
    if (sensor.inView(r.trajectory.position(std::min(ts, T)), r.yawAt(ts), c)) return ts;
  return std::numeric_limits<double>::infinity();
}

/// The unknown share around a cluster centroid, by its definition
/// (ExplorerParams::bubble_unknown_weight): a 0.3 m lattice in the 1.5 m
/// ball, points inside the box.
double unknownShareOracle(const Explorer& ex, const Vec3d& o) {
  int n = 0, unk = 0;
  for (int dx = -5; dx <= 5; ++dx)
    for (int dy = -5; dy <= 5; ++dy)
      for (int dz = -5; dz <= 5; ++dz) {
        const Vec3d d = 0.3 * Vec3d(dx, dy, dz);
        if (d.norm() > 1.5 + 1e-9 || !ex.params().box.contains(o + d)) continue;
        ++n;
        unk += ex.grid().isUnknown(o + d) ? 1 : 0;
      }
  return n > 0 ? static_cast<double>(unk) / n : 0.0;
}

/// The unknown depth behind a viewpoint's frontier (ExplorerParams::
/// bubble_depth_weight), from its definition: over up to 32 covered cells
/// (evenly strided), the unknown cells beyond each along the ray from the
/// viewpoint, in map-resolution steps, until an occupied cell, the box or
/// 4 m; the mean, as a length over the 4 m.
double unknownDepthOracle(const Explorer& ex, const viewpoint::Viewpoint& v) {
  const std::size_t n = v.covered_cells.size();
  if (n == 0) return 0.0;
  const std::size_t m = std::min<std::size_t>(n, 32);
  const double step = ex.grid().resolution(), cap = 4.0;
  double sum = 0.0;
  for (std::size_t j = 0; j < m; ++j) {
    const Vec3d q = v.covered_cells[j * n / m];
    const Vec3d dir = (q - v.position).normalized();
    const map::CellKey kq = ex.grid().coordToKey(q);
    double unknown = 0.0;
    for (int i = 1; i * step <= cap + 1e-9; ++i) {
      const Vec3d x = q + (i * step) * dir;
      if (!ex.params().box.contains(x)) break;
      if (ex.grid().coordToKey(x) == kq) continue;
      if (ex.grid().isOccupied(x)) break;
      unknown += ex.grid().isUnknown(x) ? step : 0.0;
    }
    sum += std::min(1.0, unknown / cap);
  }
  return sum / static_cast<double>(m);
}

/// Constructing an Explorer from `p` throws InvalidArgument naming `field`.
void expectRejected(const ExplorerParams& p, const std::string& field) {
  try {
    Explorer ex(p);
    ADD_FAILURE() << "no throw for " << field;
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find(field), std::string::npos) << e.what();
  }
}

/// No candidate outside the plan's queue has a gain above the queue's last
/// entry (by `gain`, the test's oracle), within rel * last + abs.
template <class Gain>
void expectQueueHoldsTheBest(const Explorer& ex, const explorer::PlanResult& r, const Gain& gain, double rel,
                             double abs) {
  for (const auto& v : ex.viewpoints()) {
    bool queued = false;
    for (const auto& q : r.queue) queued = queued || (q.position - v.position).norm() < 1e-12;
    if (!queued) {
      EXPECT_LE(gain(v), r.queue_gains.back() * (1.0 + rel) + abs);
    }
  }
}

}  // namespace

// ---------------------------------------------------------------- params

TEST(ExplorerParams, DefaultsAreValidWithABox) {
  ExplorerParams p;
  EXPECT_THROW(p.validate(), InvalidArgument);  // no box
  p.box = Aabb(Vec3d(0, 0, 0), Vec3d(4, 4, 2));
  EXPECT_NO_THROW(p.validate());
  EXPECT_DOUBLE_EQ(p.v_max_mps, 2.5);
  EXPECT_DOUBLE_EQ(p.horizon_m, 15.0);
}

TEST(ExplorerParams, BadFieldsAreNamed) {
  const auto expectField = [](ExplorerParams p, const std::string& field) {
    p.box = Aabb(Vec3d(0, 0, 0), Vec3d(4, 4, 2));
    expectRejected(p, field);
  };
  ExplorerParams p;
  p.v_max_mps = -1;
  expectField(p, "ExplorerParams.v_max_mps");
  p = {};
  p.n_q = 0;
  expectField(p, "ExplorerParams.n_q");
  p = {};
  p.horizon_m = kNaN;
  expectField(p, "ExplorerParams.horizon_m");
  p = {};
  p.arrival_backoff_max_m = -0.1;
  expectField(p, "ExplorerParams.arrival_backoff_max_m");
  p = {};
  p.arrival_backoff_max_m = kNaN;
  expectField(p, "ExplorerParams.arrival_backoff_max_m");
  p = {};
  p.stagnation_window_s = kNaN;
  expectField(p, "ExplorerParams.stagnation_window_s");
  p = {};
  p.stagnation_growth = -0.1;
  expectField(p, "ExplorerParams.stagnation_growth");
  p = {};
  p.lambda_per_m = -0.1;
  expectField(p, "ExplorerParams.lambda_per_m");
  p = {};
  p.matrix_astar_calls_per_plan = 0;
  expectField(p, "ExplorerParams.matrix_astar_calls_per_plan");
  p = {};
  p.map_free_space_range_m = -1.0;
  expectField(p, "ExplorerParams.map_free_space_range_m");
  p = {};
  p.astar_heuristic_weight = 0.5;
  expectField(p, "ExplorerParams.astar_heuristic_weight");
  p = {};
  p.map_resolution_m = 0.0;
  expectField(p, "ExplorerParams.map_resolution_m");
  p = {};
  p.vehicle_radius_m = 0.0;
  expectField(p, "ExplorerParams.vehicle_radius_m");
  p = {};
  p.bubble_gain = static_cast<explorer::BubbleGain>(7);
  expectField(p, "ExplorerParams.bubble_gain");
  p = {};
  p.optimizer.rho_time = -1.0;  // component params are checked too, with their own names
  expectField(p, "rho_time");
}

TEST(ExplorerParams, StrategyNames) {
  EXPECT_EQ(explorer::strategyFromString("bubble"), Strategy::Bubble);
  EXPECT_EQ(explorer::strategyFromString("fuel"), Strategy::Fuel);
  EXPECT_EQ(explorer::strategyFromString("greedy"), Strategy::Greedy);
  EXPECT_THROW(explorer::strategyFromString("nbvp"), InvalidArgument);
  EXPECT_STREQ(explorer::toString(PlanStatus::NoReachableFrontier), "NoReachableFrontier");
  EXPECT_STREQ(explorer::toString(explorer::BubbleGain::RadiusTimesCoverage), "radius_times_coverage");
}

// ---------------------------------------------------------------- bad input

TEST(Explorer, BadScansAreDroppedAndTheExplorerStaysUsable) {
  Warm w(test_scenes::smallRoom(), Strategy::Bubble, 0);
  PointCloud empty;
  empty.sensor_pose = Pose::fromYaw(w.state.position, 0.0);
  EXPECT_TRUE(w.ex->addScan(empty));

  PointCloud bad_pose;
  bad_pose.sensor_pose.position = Vec3d(kNaN, 0, 0);
  bad_pose.points.push_back(Vec3f(1, 1, 1));
  EXPECT_FALSE(w.ex->addScan(bad_pose));
  EXPECT_EQ(w.ex->scanStats().rejected_scans, 1u);

  PointCloud nan_points;
  w.lidar.scan(w.scene.occupancy, w.lidar.sensorPose(w.state.position, 0.0), 0.0, nan_points);
  const std::size_t good = nan_points.size();
  nan_points.points.push_back(Vec3f(std::nanf(""), 1, 1));
  nan_points.points.push_back(Vec3f(1, std::numeric_limits<float>::infinity(), 1));
  EXPECT_TRUE(w.ex->addScan(nan_points));
  EXPECT_EQ(w.ex->scanStats().points_dropped_nonfinite, 2u);
  EXPECT_GE(w.ex->scanStats().points_integrated, good);
  EXPECT_GT(w.ex->grid().knownCellCount(), 1000u);

  // And the next plan works.
  for (int i = 1; i < 12; ++i) w.scanAt(w.state.position, 0.5 * i, 0.1 * i);
  w.state.stamp_s = 1.2;
  // A target without a safe trajectory is skipped on the next plan.
  explorer::PlanResult r;
  for (int i = 0; i < 3 && r.status != PlanStatus::Exploring; ++i) r = w.ex->plan(w.state);
  EXPECT_EQ(r.status, PlanStatus::Exploring) << toString(r.status) << ": " << r.message;
}

TEST(Explorer, BadStatesGiveStatusesAndTheNextGoodStateWorks) {
  Warm w(test_scenes::smallRoom());
  VehicleState s = w.state;
  s.velocity.x() = kNaN;
  EXPECT_EQ(w.ex->plan(s).status, PlanStatus::InvalidState);
  EXPECT_TRUE(w.ex->needsReplan(w.state, w.state.stamp_s));

  s = w.state;
  s.position = Vec3d(20.0, 3.0, 1.2);  // outside the 8 x 6 m box
  EXPECT_EQ(w.ex->plan(s).status, PlanStatus::OutsideBox);

  s = w.state;
  s.position = Vec3d(4.0, 1.0, 1.2);  // inside the dividing wall (seen from the start)
  ASSERT_TRUE(w.ex->grid().isOccupied(s.position) || w.ex->grid().isOccupied(Vec3d(3.95, 1.0, 1.2)));
  const auto blocked = w.ex->plan(s);
  EXPECT_EQ(blocked.status, PlanStatus::StartBlocked) << blocked.message;
  EXPECT_FALSE(blocked.hasTrajectory());

  explorer::PlanResult ok;
  for (int i = 0; i < 3 && ok.status != PlanStatus::Exploring; ++i) ok = w.ex->plan(w.state);
  EXPECT_EQ(ok.status, PlanStatus::Exploring) << toString(ok.status) << ": " << ok.message;
  EXPECT_TRUE(ok.hasTrajectory());
}

TEST(Explorer, NothingScannedMeansNoFrontier) {
  ExplorerParams p;
  p.box = Aabb(Vec3d(0, 0, 0), Vec3d(4, 4, 2));
  Explorer ex(p);
  VehicleState s;
  s.position = Vec3d(2, 2, 1);
  const auto r = ex.plan(s);
  // No cell is known, so there is no frontier cell (known free next to
  // unknown) and the start is not traversable either: a status, no throw.
  EXPECT_TRUE(r.status == PlanStatus::Finished || r.status == PlanStatus::StartBlocked) << toString(r.status);
  EXPECT_FALSE(r.hasTrajectory());
  EXPECT_TRUE(r.timings.has("total"));
}

// ---------------------------------------------------------------- plan invariants

class PlanInvariants : public ::testing::TestWithParam<Strategy> {};

TEST_P(PlanInvariants, QueueTourPathAndTrajectory) {
  Warm w(test_scenes::smallPillars(), GetParam());
  const auto r = w.ex->plan(w.state);
  ASSERT_EQ(r.status, PlanStatus::Exploring) << r.message;
  const ExplorerParams& p = w.ex->params();

  // Queue: at most n_q (Bubble), in descending gain order.
  if (GetParam() == Strategy::Bubble) {
    EXPECT_LE(r.queue.size(), p.n_q);
    EXPECT_EQ(r.queue.size(), std::min(p.n_q, r.stats.viewpoints));
    // Gain recomputed from its definition: w(v) exp(-lambda |v - xi|), w the
    // sphere radius times the coverage (the default bubble_gain).
    EXPECT_EQ(p.bubble_gain, explorer::BubbleGain::RadiusTimesCoverage);
    const auto gain = [&](const viewpoint::Viewpoint& v) {
      return v.sphere_radius_m * static_cast<double>(v.coverage) *
             std::exp(-p.lambda_per_m * (v.position - w.state.position).norm());
    };
    for (std::size_t i = 0; i < r.queue.size(); ++i) EXPECT_NEAR(r.queue_gains[i], gain(r.queue[i]), 1e-9);
    // No candidate outside the queue has a higher gain than its last entry.
    expectQueueHoldsTheBest(*w.ex, r, gain, 0.0, 1e-9);
  }
  for (std::size_t i = 1; i < r.queue_gains.size(); ++i) EXPECT_GE(r.queue_gains[i - 1], r.queue_gains[i]);

  // Tour: each queued viewpoint exactly once (Greedy: the best one).
  if (GetParam() == Strategy::Greedy) {
    ASSERT_EQ(r.tour.size(), 1u);
    EXPECT_EQ(r.tour[0].position, r.queue[0].position);
  } else {
    EXPECT_TRUE(isPermutationOf(r.tour, r.queue));
  }

  // Path from the vehicle to tour[0] and on through the next
  // passed_viewpoints viewpoints of the tour, in tour order (fly_through),
  // each leg segmentFree in the known map.
  ASSERT_GE(r.path.size(), 2u);
  EXPECT_LT((r.path.front() - w.state.position).norm(), 1e-9);
  ASSERT_LT(r.stats.passed_viewpoints, r.tour.size());
  EXPECT_LT((r.path.back() - r.tour[r.stats.passed_viewpoints].position).norm(), 1e-9);
  {
    std::size_t at = 0;
    for (std::size_t k = 0; k <= r.stats.passed_viewpoints; ++k) {
      while (at < r.path.size() && (r.path[at] - r.tour[k].position).norm() > 1e-9) ++at;
      EXPECT_LT(at, r.path.size()) << "tour[" << k << "] is not on the path (in order)";
    }
    map::PathPlanner check(w.ex->grid(), [&] {
      map::AStarParams a;
      a.vehicle_radius_m = p.vehicle_radius_m + p.safety_margin_m;
      return a;
    }());
    for (std::size_t i = 2; i < r.path.size(); ++i)  // the first leg may start inside the inflation
      EXPECT_TRUE(check.segmentFree(r.path[i - 1], r.path[i])) << "leg " << i;
  }

  // Trajectory starts at the vehicle, is safe and within limits.
  EXPECT_LT((r.trajectory.position(0.0) - w.state.position).norm(), 1e-6);
  EXPECT_DOUBLE_EQ(r.start_time_s, w.state.stamp_s);
  expectSafe(*w.ex, r);
  // Ends at the target or at the horizon point of the path; or short of it
  // (a known prefix: within the path's length), or where it starts (a turn
  // in place toward the path).
  if (r.stats.turn_in_place) {
    EXPECT_LT((r.trajectory.position(r.trajectory.duration()) - w.state.position).norm(), 1e-9);
  } else if (r.stats.known_prefix) {
    EXPECT_GT((r.trajectory.position(r.trajectory.duration()) - r.path.back()).norm(), 0.45);
  } else if (!r.stats.horizon_cut) {
    // (backOffArrival may stop it up to arrival_backoff_max_m before the
    // end, where the vehicle sphere is in known space.)
    EXPECT_LT((r.trajectory.position(r.trajectory.duration()) - r.path.back()).norm(),
              p.arrival_backoff_max_m + 0.05);
    // It goes to the target (a path through further viewpoints must not
    // be shortened past it).
    double closest = 1e9;
    for (double t = 0.0; t <= r.trajectory.duration(); t += 0.01)
      closest = std::min(closest, (r.trajectory.position(t) - r.tour[0].position).norm());
    EXPECT_LT(closest, std::max(1.0, p.arrival_backoff_max_m + 0.05));
  } else {
    EXPECT_GT(r.stats.path_length_m, p.horizon_m * 0.5);
  }

  // The paper's Table II stages.
  for (const char* st : {"frontier", "viewpoints", "cost_matrix", "tsp", "trajectory", "total"})
    EXPECT_TRUE(r.timings.has(st)) << st;
  EXPECT_GE(r.timings.get("total"), r.timings.get("cost_matrix"));

  // Yaw reference is continuous and within the rate limit.
  ASSERT_GE(r.yaw_rad.size(), 2u);
  for (std::size_t i = 1; i < r.yaw_rad.size(); ++i)
    EXPECT_LE(std::abs(std::remainder(r.yaw_rad[i] - r.yaw_rad[i - 1], 2 * M_PI)),
              p.yaw_rate_max_rps * r.yaw_dt_s + 1e-9);

  // Right after planning nothing asks for a replan.
  EXPECT_FALSE(w.ex->needsReplan(w.state, w.state.stamp_s));
}

INSTANTIATE_TEST_SUITE_P(Strategies, PlanInvariants,
                         ::testing::Values(Strategy::Bubble, Strategy::Fuel, Strategy::Greedy),
                         [](const auto& info) { return std::string(explorer::toString(info.param)); });

// bubble_unknown_weight: the gain of a viewpoint is multiplied by 1 + k u,
// u the unknown share of a 0.3 m lattice in the 1.5 m ball around its
// cluster's centroid (inside the box). Recomputed here from the map.
TEST(Explorer, BubbleUnknownWeightFollowsItsDefinition) {
  Warm w(test_scenes::smallPillars());
  w.params.bubble_unknown_weight = 2.0;
  // A first target whose trajectory fails is skipped by the next attempt:
  // the check against every candidate below holds for the first attempt, so
  // the warm-up (spin of 8-16 scans) is the first whose plan needs one.
  explorer::PlanResult r;
  for (const int scans : {12, 10, 14, 8, 16, 20, 24, 30, 36}) {
    w.ex = std::make_unique<Explorer>(w.params);
    for (int i = 0; i < scans; ++i) w.scanAt(w.state.position, w.scene.start_yaw_rad + 0.5 * i, 0.1 * i);
    r = w.ex->plan(w.state);
    if (r.stats.targets_tried == 1) break;
  }
  ASSERT_FALSE(r.queue.empty()) << r.message;
  ASSERT_EQ(r.stats.targets_tried, 1u);
  const ExplorerParams& p = w.ex->params();
  std::map<std::uint64_t, Vec3d> centroid;
  for (const auto& c : w.ex->clusters()) centroid[c.id] = c.centroid;
  const auto share = [&](std::uint64_t id) { return unknownShareOracle(*w.ex, centroid.at(id)); };
  const auto gain = [&](const viewpoint::Viewpoint& v) {
    return v.sphere_radius_m * static_cast<double>(v.coverage) * (1.0 + 2.0 * share(v.cluster_id)) *
           std::exp(-p.lambda_per_m * (v.position - w.state.position).norm());
  };
  std::set<double> shares;
  for (std::size_t i = 0; i < r.queue.size(); ++i) {
    EXPECT_NEAR(r.queue_gains[i], gain(r.queue[i]), 1e-9 * r.queue_gains[i]) << i;
    shares.insert(share(r.queue[i].cluster_id));
    if (i > 0) {
      EXPECT_GE(r.queue_gains[i - 1], r.queue_gains[i]);
    }
  }
  EXPECT_GE(shares.size(), 2u) << "the weight makes no difference in this scene";
  expectQueueHoldsTheBest(*w.ex, r, gain, 1e-9, 0.0);
  // Off by default; a bad value is named.
  EXPECT_EQ(ExplorerParams{}.bubble_unknown_weight, 0.0);
  for (double bad : {-1.0, kNaN}) {
    ExplorerParams b = w.params;
    b.bubble_unknown_weight = bad;
    SCOPED_TRACE(bad);
    expectRejected(b, "ExplorerParams.bubble_unknown_weight");
  }
}

// Relocation: once the map grew by less than stagnation_growth over
// relocate_window_s, the Bubble queue is ranked with the decay
// lambda_per_m * relocate_lambda_factor (and flagged), until it grows again.
TEST(Explorer, RelocationWeakensTheDistanceDecayOnlyWhileTheMapDoesNotGrow) {
  Warm w(test_scenes::smallPillars());
  w.params.relocate_window_s = 3.0;
  w.params.relocate_lambda_factor = 0.1;
  w.params.stagnation_window_s = 1000.0;  // no Finished in this test
  w.params.relocate_unknown_weight = 0.0;  // the decay alone (the weight: the next test)
  w.ex = std::make_unique<Explorer>(w.params);
  for (int i = 0; i < 12; ++i) w.scanAt(w.state.position, w.scene.start_yaw_rad + 0.5 * i, 0.1 * i);
  const ExplorerParams& p = w.ex->params();
  // The queue holds the best gains by the decay in force, in order.
  const auto checkQueue = [&](const explorer::PlanResult& r, double lambda) {
    ASSERT_FALSE(r.queue.empty()) << r.message;
    for (std::size_t i = 0; i < r.queue.size(); ++i) {
      const auto& v = r.queue[i];
      const double g = v.sphere_radius_m * static_cast<double>(v.coverage) *
                       std::exp(-lambda * (v.position - w.state.position).norm());
      EXPECT_NEAR(r.queue_gains[i], g, 1e-9 * g) << i;
      if (i > 0) {
        EXPECT_GE(r.queue_gains[i - 1], r.queue_gains[i]);
      }
    }
  };
  double far_normal = 0.0, far_relocating = 0.0;
  bool seen_relocating = false;
  // No scan between the plans: the map does not grow. The vehicle holds
  // its position (a hovering vehicle whose trajectories all fail).
  for (int k = 0; k < 7; ++k) {
    w.state.stamp_s = 1.2 + 1.0 * k;
    const auto r = w.ex->plan(w.state);
    const bool expect = w.state.stamp_s - 1.2 >= 3.0 - 1e-9;
    SCOPED_TRACE("plan " + std::to_string(k) + ": " + r.message);
    EXPECT_EQ(r.stats.relocating, expect);
    checkQueue(r, expect ? p.lambda_per_m * 0.1 : p.lambda_per_m);
    double far = 0.0;  // the queue's mean distance
    for (const auto& v : r.queue) far += (v.position - w.state.position).norm() / static_cast<double>(r.queue.size());
    (expect ? far_relocating : far_normal) = std::max(expect ? far_relocating : far_normal, far);
    seen_relocating = seen_relocating || r.stats.relocating;
  }
  ASSERT_TRUE(seen_relocating);
  std::printf("queue mean distance %.2f m, relocating %.2f m\n", far_normal, far_relocating);
  // The weaker decay queues farther viewpoints (on average) in this scene.
  EXPECT_GT(far_relocating, far_normal);
  // New cells (a scan from 3 m away) end it at the next plan.
  w.scanAt(w.state.position + Vec3d(3.0, 0.0, 0.0), w.scene.start_yaw_rad, 7.3);
  w.state.stamp_s = 8.2;
  const auto r = w.ex->plan(w.state);
  EXPECT_FALSE(r.stats.relocating) << r.message;
  // Greedy relocates too (since session 15): its one target is ranked by
  // coverage * exp(-lambda d) with the weaker decay while the map stalls.
  // Fuel (a tour over every cluster, no decay) never relocates.
  for (Strategy st : {Strategy::Greedy, Strategy::Fuel}) {
    Warm g(test_scenes::smallPillars(), st);
    g.params.relocate_window_s = 3.0;
    g.params.relocate_lambda_factor = 0.1;
    g.params.stagnation_window_s = 1000.0;
    g.ex = std::make_unique<Explorer>(g.params);
    for (int i = 0; i < 12; ++i) g.scanAt(g.state.position, g.scene.start_yaw_rad + 0.5 * i, 0.1 * i);
    bool greedy_relocated = false;
    for (int k = 0; k < 7; ++k) {
      g.state.stamp_s = 1.2 + 1.0 * k;
      const auto rg = g.ex->plan(g.state);
      SCOPED_TRACE(std::string(st == Strategy::Fuel ? "fuel" : "greedy") + " plan " + std::to_string(k) + ": " +
                   rg.message);
      const bool expect = st == Strategy::Greedy && g.state.stamp_s - 1.2 >= 3.0 - 1e-9;
      EXPECT_EQ(rg.stats.relocating, expect);
      if (st != Strategy::Greedy) continue;
      ASSERT_EQ(rg.queue.size(), 1u) << rg.message;
      const auto& v = rg.queue.front();
      const double lambda = expect ? g.params.lambda_per_m * 0.1 : g.params.lambda_per_m;
      const double gain =
          static_cast<double>(v.coverage) * std::exp(-lambda * (v.position - g.state.position).norm());
      EXPECT_NEAR(rg.queue_gains.front(), gain, 1e-9 * gain);
      greedy_relocated = greedy_relocated || rg.stats.relocating;
    }
    EXPECT_EQ(greedy_relocated, st == Strategy::Greedy);
  }
  // Bad values are named.
  EXPECT_EQ(ExplorerParams{}.relocate_window_s, 40.0);
  for (double bad : {-1.0, 0.5, 2.0e4, kNaN}) {
    ExplorerParams b = w.params;
    b.relocate_window_s = bad;
    SCOPED_TRACE(bad);
    expectRejected(b, "ExplorerParams.relocate_window_s");
  }
  for (double bad : {-0.1, 1.5, kNaN}) {
    ExplorerParams b = w.params;
    b.relocate_lambda_factor = bad;
    SCOPED_TRACE(bad);
    expectRejected(b, "ExplorerParams.relocate_lambda_factor");
  }
  ExplorerParams off = w.params;
  off.relocate_window_s = 0.0;
  EXPECT_NO_THROW(Explorer{off});
}

// The unobservable-frontier rule (frontier_dead_after_scans) with
// frontier_dead_unknown_side: a frontier cell is ignored once its unknown
// side was in view and unoccluded in that many scans and stayed unknown.
// Seen through a doorway at an angle, the frontier at the edge of the lit
// wedge is itself in plain view, but the room behind it is hidden by the
// door jamb: such cells must stay alive (with the default rule, which asks
// only for the cell in view, some die: checked too). Positive control: with
// a believed FoV wider than the LiDAR's, the cells whose unknown side lies
// in the believed FoV, in plain view, but which no ray reaches, do die.
namespace {
sim::Scene corridorWithDoor() {
  sim::Scene s;
  s.name = "corridor_with_door";
  s.occupancy = sim::VoxelGrid(Aabb(Vec3d(-0.2, -0.2, -0.2), Vec3d(10.2, 7.2, 2.7)), 0.1);
  s.occupancy.fillBox(Aabb(Vec3d(-0.2, -0.2, -0.2), Vec3d(10.2, 7.2, 0.0)));  // floor
  s.occupancy.fillBox(Aabb(Vec3d(-0.2, -0.2, 2.5), Vec3d(10.2, 7.2, 2.7)));   // ceiling
  s.occupancy.fillBox(Aabb(Vec3d(-0.2, -0.2, 0.0), Vec3d(0.0, 7.2, 2.5)));    // outer walls
  s.occupancy.fillBox(Aabb(Vec3d(10.0, -0.2, 0.0), Vec3d(10.2, 7.2, 2.5)));
  s.occupancy.fillBox(Aabb(Vec3d(-0.2, -0.2, 0.0), Vec3d(10.2, 0.0, 2.5)));
  s.occupancy.fillBox(Aabb(Vec3d(-0.2, 7.0, 0.0), Vec3d(10.2, 7.2, 2.5)));
  // The corridor y in [0, 2] and the room y in [2.2, 7] share a wall with a
  // 1 m doorway x in [4, 5] (2.1 m high).
  s.occupancy.fillBox(Aabb(Vec3d(0.0, 2.0, 0.0), Vec3d(4.0, 2.2, 2.5)));
  s.occupancy.fillBox(Aabb(Vec3d(5.0, 2.0, 0.0), Vec3d(10.0, 2.2, 2.5)));
  s.occupancy.fillBox(Aabb(Vec3d(4.0, 2.0, 2.1), Vec3d(5.0, 2.2, 2.5)));
  s.exploration_box = Aabb(Vec3d(0.0, 0.0, 0.0), Vec3d(10.0, 7.0, 2.5));
  s.start_position = Vec3d(2.5, 1.0, 1.2);
  s.start_yaw_rad = std::atan2(2.1 - 1.0, 4.5 - 2.5);  // the doorway in view, at an angle
  s.finalize();
  return s;
}
}  // namespace

TEST(Explorer, UnknownSideRuleKeepsFrontierBehindADoorJambAndUnreachableSidesDie) {
  const sim::Scene scene = corridorWithDoor();
  const sim::LidarModel lidar = test_scenes::testLidar();
  const int kFaces[6][3] = {{1, 0, 0}, {-1, 0, 0}, {0, 1, 0}, {0, -1, 0}, {0, 0, 1}, {0, 0, -1}};
  EXPECT_FALSE(ExplorerParams{}.frontier_dead_unknown_side);
  for (const int mode : {0, 1, 2}) {  // unknown side: believed FoV = the LiDAR's, wider; 2: the cell (default)
    const bool wide_belief = mode == 1;
    SCOPED_TRACE(mode == 2 ? "the default rule" : wide_belief ? "believed FoV 70 x 150 deg" : "believed FoV = the LiDAR's");
    ExplorerParams params = test_scenes::explorerParamsFor(scene);
    params.frontier_dead_unknown_side = mode != 2;
    if (wide_belief) params.sensor.vertical_fov_rad = 150.0 * M_PI / 180.0;
    ASSERT_EQ(params.frontier_dead_after_scans, 3u);
    Explorer ex(params);
    const Pose pose = lidar.sensorPose(scene.start_position, scene.start_yaw_rad);
    const Vec3d o = pose.position;
    for (int i = 0; i < 8; ++i) {
      PointCloud pc;
      lidar.scan(scene.occupancy, pose, 0.1 * i, pc);
      ASSERT_TRUE(ex.addScan(pc));
    }
    const SensorModel model(params.sensor);
    const double res = ex.grid().resolution();
    // Ground truth: the segment o -> u meets a wall more than 0.35 m before u.
    const auto hidden = [&](const Vec3d& u) {
      const double len = (u - o).norm();
      for (double s = 0.0; s < len - 0.35; s += 0.02)
        if (scene.occupancy.isOccupied(Vec3d(o + (u - o) * (s / len)))) return true;
      return false;
    };
    std::size_t behind_jamb = 0, plain = 0, dead = 0, dead_plain = 0, dead_behind = 0;
    for (const auto& c : ex.clusters()) {
      for (std::size_t i = 0; i < c.keys.size(); ++i) {
        const Vec3d q = c.cellCentre(i);
        const bool is_dead = ex.isUnobservableFrontier(q);
        dead += is_dead;
        if ((q - o).norm() > params.frontier_dead_range_m - 0.2 || !model.inView(o, pose.yaw(), q)) continue;
        bool all_hidden = true, any_plain = false;
        for (const auto& f : kFaces) {
          const Vec3d u = q + res * Vec3d(f[0], f[1], f[2]);
          if (!ex.grid().isUnknown(u)) continue;
          const bool h = hidden(u);
          all_hidden = all_hidden && h;
          any_plain = any_plain || (!h && model.inView(o, pose.yaw(), u));
        }
        if (all_hidden && q.y() > 2.25) {
          ++behind_jamb;
          dead_behind += is_dead;
          if (mode != 2) {
            EXPECT_FALSE(is_dead) << "frontier in the room at " << q.transpose()
                                  << " died though its unknown side is hidden by the wall";
          }
        }
        if (any_plain && !all_hidden) {
          ++plain;
          dead_plain += is_dead;
        }
      }
    }
    // Not vacuous: the wedge's edges in the room are in range and in view.
    EXPECT_GE(behind_jamb, 20u);
    if (mode == 2) {
      EXPECT_GE(dead_behind, 20u) << "the default rule asks for the cell only";
    }
    if (wide_belief) {
      // Under the LiDAR's real FoV the floor close in front is never lit:
      // the edge of what it cleared has its unknown side in the believed FoV.
      EXPECT_GE(dead_plain, 20u);
      EXPECT_GT(dead_plain * 2, plain) << dead_plain << " of " << plain;
    }
    std::printf("[ mode %d ] behind the jamb %zu (dead %zu), plain-view %zu (dead %zu), dead in all %zu\n", mode,
                behind_jamb, dead_behind, plain, dead_plain, dead);
  }
}

// relocate_unknown_weight: while relocating (and only then), the Bubble gain
// is also multiplied by 1 + k u (u: the unknown share around the cluster),
// so a doorway to unseen space outranks the leftovers the weak decay alone
// ranks by r * coverage; the queue is the n_q best by that gain.
TEST(Explorer, RelocationWeighsTheUnknownSpaceAroundClustersWhenAsked) {
  Warm w(test_scenes::smallPillars());
  w.params.relocate_window_s = 3.0;
  w.params.relocate_lambda_factor = 0.1;
  w.params.stagnation_window_s = 1000.0;  // no Finished in this test
  w.params.relocate_unknown_weight = 4.0;
  w.ex = std::make_unique<Explorer>(w.params);
  for (int i = 0; i < 12; ++i) w.scanAt(w.state.position, w.scene.start_yaw_rad + 0.5 * i, 0.1 * i);
  const ExplorerParams& p = w.ex->params();
  std::set<double> relocating_shares;
  int relocating_plans = 0, normal_plans = 0, selection_checks = 0;
  bool failed_before = false;
  for (int k = 0; k < 6; ++k) {
    w.state.stamp_s = 1.2 + 1.0 * k;
    const auto r = w.ex->plan(w.state);
    SCOPED_TRACE("plan " + std::to_string(k) + ": " + r.message);
    const bool relocating = w.state.stamp_s - 1.2 >= 3.0 - 1e-9;
    ASSERT_EQ(r.stats.relocating, relocating);
    ASSERT_FALSE(r.queue.empty());
    // The queue is the n_q best of all candidates only on a plan's first
    // attempt, and until a target failed (it is skipped by the next plans);
    // the gains of the queued viewpoints follow the definition always.
    const bool check_selection = !failed_before && r.stats.targets_tried == 1u;
    failed_before = failed_before || r.stats.targets_tried != 1u;
    (relocating ? relocating_plans : normal_plans) += 1;
    std::map<std::uint64_t, Vec3d> centroid;
    for (const auto& c : w.ex->clusters()) centroid[c.id] = c.centroid;
    const double lambda = relocating ? p.lambda_per_m * p.relocate_lambda_factor : p.lambda_per_m;
    const auto gain = [&](const viewpoint::Viewpoint& v) {
      const double u = unknownShareOracle(*w.ex, centroid.at(v.cluster_id));
      return v.sphere_radius_m * static_cast<double>(v.coverage) * (1.0 + (relocating ? 4.0 * u : 0.0)) *
             std::exp(-lambda * (v.position - w.state.position).norm());
    };
    for (std::size_t i = 0; i < r.queue.size(); ++i) {
      EXPECT_NEAR(r.queue_gains[i], gain(r.queue[i]), 1e-9 * r.queue_gains[i]) << i;
      if (i > 0) {
        EXPECT_GE(r.queue_gains[i - 1], r.queue_gains[i]);
      }
      if (relocating) relocating_shares.insert(unknownShareOracle(*w.ex, centroid.at(r.queue[i].cluster_id)));
    }
    if (!check_selection) continue;
    ++selection_checks;
    expectQueueHoldsTheBest(*w.ex, r, gain, 1e-9, 0.0);
  }
  EXPECT_GT(relocating_plans, 0);
  EXPECT_GT(normal_plans, 0);
  EXPECT_GE(relocating_shares.size(), 2u) << "the weight makes no difference in this scene";
  EXPECT_GT(*relocating_shares.rbegin(), 0.0);
  EXPECT_GT(selection_checks, 0);
  // 8 by default; bad values are named.
  EXPECT_EQ(ExplorerParams{}.relocate_unknown_weight, 8.0);
  for (double bad : {-1.0, 101.0, kNaN}) {
    ExplorerParams b = w.params;
    b.relocate_unknown_weight = bad;
    SCOPED_TRACE(bad);
    expectRejected(b, "ExplorerParams.relocate_unknown_weight");
  }
}

// bubble_depth_weight / relocate_depth_weight: the Bubble gain times
// 1 + k d, d the unknown depth behind the viewpoint's frontier (the oracle
// above); always (bubble_depth_weight) or only while relocating; the queue
// is the n_q best by that gain.
TEST(Explorer, DepthWeightsFollowTheirDefinition) {
  for (const bool only_relocating : {false, true})
  for (const int scans : {12, 16, 20, 24, 30, 36}) {
    // The warm-up spin: the first whose plans check the selection (a first
    // target whose trajectory fails makes the later plans skip it).
    SCOPED_TRACE(std::string(only_relocating ? "relocate_depth_weight = 4" : "bubble_depth_weight = 4") +
                 ", warm-up of " + std::to_string(scans) + " scans");
    Warm w(test_scenes::smallPillars());
    w.params.relocate_window_s = 3.0;
    w.params.relocate_lambda_factor = 0.1;
    w.params.stagnation_window_s = 1000.0;  // no Finished in this test
    w.params.relocate_unknown_weight = 0.0;  // the depth weight alone
    (only_relocating ? w.params.relocate_depth_weight : w.params.bubble_depth_weight) = 4.0;
    w.ex = std::make_unique<Explorer>(w.params);
    for (int i = 0; i < scans; ++i) w.scanAt(w.state.position, w.scene.start_yaw_rad + 0.5 * i, 0.1 * i);
    const double t0 = 0.1 * scans;
    const ExplorerParams& p = w.ex->params();
    std::set<double> depths;
    int weighted_plans = 0, selection_checks = 0;
    bool failed_before = false;
    for (int k = 0; k < 6; ++k) {
      w.state.stamp_s = t0 + 1.0 * k;
      const auto r = w.ex->plan(w.state);
      SCOPED_TRACE("plan " + std::to_string(k) + ": " + r.message);
      ASSERT_EQ(r.stats.relocating, w.state.stamp_s - t0 >= 3.0 - 1e-9);
      ASSERT_FALSE(r.queue.empty());
      const bool weighted = !only_relocating || r.stats.relocating;
      weighted_plans += weighted;
      // As in the unknown-weight tests: the selection holds on a first
      // attempt until a target failed; the queued gains always.
      const bool check_selection = !failed_before && r.stats.targets_tried == 1u;
      failed_before = failed_before || r.stats.targets_tried != 1u;
      const double lambda = r.stats.relocating ? p.lambda_per_m * p.relocate_lambda_factor : p.lambda_per_m;
      const auto gain = [&](const viewpoint::Viewpoint& v) {
        return v.sphere_radius_m * static_cast<double>(v.coverage) *
               (1.0 + (weighted ? 4.0 * unknownDepthOracle(*w.ex, v) : 0.0)) *
               std::exp(-lambda * (v.position - w.state.position).norm());
      };
      for (std::size_t i = 0; i < r.queue.size(); ++i) {
        EXPECT_NEAR(r.queue_gains[i], gain(r.queue[i]), 1e-9 * r.queue_gains[i]) << i;
        if (i > 0) {
          EXPECT_GE(r.queue_gains[i - 1], r.queue_gains[i]);
        }
        if (weighted) depths.insert(unknownDepthOracle(*w.ex, r.queue[i]));
      }
      if (!check_selection) continue;
      ++selection_checks;
      expectQueueHoldsTheBest(*w.ex, r, gain, 1e-9, 0.0);
    }
    EXPECT_EQ(weighted_plans, only_relocating ? 3 : 6);
    EXPECT_GE(depths.size(), 2u) << "the weight makes no difference in this scene";
    EXPECT_GT(*depths.rbegin(), 0.1);
    if (selection_checks > 0) break;
    ASSERT_NE(scans, 36) << "no warm-up gave a plan whose first target was flown";
  }
  // Off by default; bad values are named.
  EXPECT_EQ(ExplorerParams{}.bubble_depth_weight, 0.0);
  EXPECT_EQ(ExplorerParams{}.relocate_depth_weight, 0.0);
  for (const bool reloc : {false, true})
    for (double bad : {-1.0, 101.0, kNaN}) {
      ExplorerParams b = test_scenes::explorerParamsFor(test_scenes::smallPillars());
      (reloc ? b.relocate_depth_weight : b.bubble_depth_weight) = bad;
      SCOPED_TRACE(bad);
      expectRejected(b, reloc ? "ExplorerParams.relocate_depth_weight" : "ExplorerParams.bubble_depth_weight");
    }
}

// Stagnation: once the map grew by less than stagnation_growth over the
// window, the plan is Finished unless its target lies farther than
// stagnation_far_target_m along the path: then the vehicle crosses to it
// (Building runs were declared Finished at 56-64 % while flying to
// unexplored rooms); nor while relocation (which picks far targets once the
// map stalls) is younger than the window. Same map and plans for every
// set-up; only the decision differs.
TEST(Explorer, StagnantMapFinishesUnlessCrossingToAFarTargetOrRelocating) {
  double path_m = -1.0;
  struct Case {
    double far;      // stagnation_far_target_m; -1: half the first target's path length (found before)
    double reloc;    // relocate_window_s
    double end_s;    // first stamp that may be Finished (or cross)
  };
  // Stamps 1.2 + k; the map stalls from 1.2. Stagnation window 3 s: stagnant
  // from 4.2. Relocation window 2 s: relocating from 3.2, young until 6.2 —
  // which delays the end only when relocation chose a target beyond the
  // threshold (a trip; with 1e3 it never does).
  // A trip that has not arrived (the vehicle holds) holds the end off
  // further, until 3.2 + 3 + 4 x its path length / v_max (end_s -1; see
  // StagnantRelocationTripIsFlownToItsEnd).
  for (const Case c : {Case{0.0, 0.0, 4.2}, Case{1.0e3, 0.0, 4.2}, Case{-1.0, 0.0, 4.2}, Case{1.0e3, 2.0, 4.2},
                       Case{-1.0, 2.0, -1.0}}) {
    Warm w(test_scenes::smallPillars());
    w.params.stagnation_window_s = 3.0;
    w.params.relocate_window_s = c.reloc;
    w.params.stagnation_far_target_m = c.far < 0.0 ? 0.5 * path_m : c.far;
    w.ex = std::make_unique<Explorer>(w.params);
    for (int i = 0; i < 12; ++i) w.scanAt(w.state.position, w.scene.start_yaw_rad + 0.5 * i, 0.1 * i);
    SCOPED_TRACE("stagnation_far_target_m " + std::to_string(w.params.stagnation_far_target_m) +
                 ", relocate_window_s " + std::to_string(c.reloc));
    // No scan between the plans: the map does not grow; the vehicle holds
    // its position.
    double end_s = c.end_s;
    bool ended = false;
    for (int k = 0; k < 30 && !ended; ++k) {
      w.state.stamp_s = 1.2 + 1.0 * k;
      const auto r = w.ex->plan(w.state);
      SCOPED_TRACE("plan " + std::to_string(k) + ": " + r.message);
      if (end_s < 0.0 && r.stats.relocating) {
        ASSERT_GT(r.stats.path_length_m, w.params.stagnation_far_target_m);  // the trip
        end_s = w.state.stamp_s + w.params.stagnation_window_s + 4.0 * r.stats.path_length_m / w.params.v_max_mps;
        ASSERT_GT(end_s, 6.2 + 1.0);
      }
      if (end_s < 0.0 || w.state.stamp_s < end_s - 1e-9) {
        EXPECT_EQ(r.status, PlanStatus::Exploring);
        EXPECT_FALSE(r.stats.crossing);
        if (k == 0) path_m = std::max(path_m, r.stats.path_length_m);
        continue;
      }
      ended = true;
      if (c.far < 0.0) {
        // The target is farther than the threshold: cross to it.
        ASSERT_EQ(r.status, PlanStatus::Exploring);
        EXPECT_TRUE(r.stats.crossing);
        EXPECT_TRUE(r.hasTrajectory());
        EXPECT_GT(r.stats.path_length_m, w.params.stagnation_far_target_m);
        EXPECT_NE(r.message.find("crossing"), std::string::npos);
      } else {
        // Off (0), or every target nearer than the threshold: Finished, with
        // nothing of the plan's to fly.
        ASSERT_EQ(r.status, PlanStatus::Finished);
        EXPECT_EQ(r.message, "the map stopped growing");
        EXPECT_FALSE(r.stats.crossing);
        EXPECT_FALSE(r.hasTrajectory());
        EXPECT_TRUE(r.tour.empty());
        EXPECT_TRUE(r.path.empty());
        EXPECT_FALSE(w.ex->lastPlan().hasTrajectory());
      }
    }
    EXPECT_TRUE(ended);
    ASSERT_GT(path_m, 1.0) << "the first target is too near for the test";
  }
  EXPECT_EQ(ExplorerParams{}.stagnation_far_target_m, 10.0);
  for (double bad : {-0.1, kNaN, std::numeric_limits<double>::infinity()}) {
    ExplorerParams b = test_scenes::explorerParamsFor(test_scenes::smallPillars());
    b.stagnation_far_target_m = bad;
    SCOPED_TRACE(bad);
    expectRejected(b, "ExplorerParams.stagnation_far_target_m");
  }
}

// A relocation trip that has not arrived holds the stagnation end off past
// the window, also once its target has come nearer than
// stagnation_far_target_m (Building/AVIA seed 4 ended 7 m short of a 56 m
// trip), until arrival or until the trip could have been flown at a quarter
// of v_max. The vehicle is put along the trip's path between plans; no scan,
// so the map never grows.
TEST(Explorer, StagnantRelocationTripIsFlownToItsEnd) {
  // The first target's path length, for the far threshold (as above).
  double path_m = -1.0;
  {
    Warm w(test_scenes::smallPillars());
    w.state.stamp_s = 1.2;
    path_m = w.ex->plan(w.state).stats.path_length_m;
  }
  ASSERT_GT(path_m, 2.0) << "the first target is too near for the test";
  // arrive: the vehicle is put on the goal once the target has come near;
  // else it stays short of it until the cap.
  for (const bool arrive : {true, false}) {
    SCOPED_TRACE(arrive ? "arrives" : "never arrives");
    Warm w(test_scenes::smallPillars());
    w.params.stagnation_window_s = 3.0;
    w.params.relocate_window_s = 2.0;
    w.params.stagnation_far_target_m = 0.5 * path_m;
    w.ex = std::make_unique<Explorer>(w.params);
    for (int i = 0; i < 12; ++i) w.scanAt(w.state.position, w.scene.start_yaw_rad + 0.5 * i, 0.1 * i);
    const double far = w.params.stagnation_far_target_m;
    // Stamps 1.2 + k: relocating from 3.2 (the trip begins there), stagnant
    // from 4.2, relocation older than the window from 6.2.
    double trip_m = -1.0, trip_cap_s = -1.0;
    std::vector<Vec3d> trip_path;
    bool near_seen = false, ended = false;
    for (int k = 0; k < 40 && !ended; ++k) {
      w.state.stamp_s = 1.2 + 1.0 * k;
      if (w.state.stamp_s > 6.1 && !trip_path.empty() && !near_seen) {
        // Along the trip's path, to where 0.7 x the far threshold is left.
        double to_go = map::pathLength(trip_path) - 0.7 * far;
        for (std::size_t i = 0; i + 1 < trip_path.size(); ++i) {
          const double l = (trip_path[i + 1] - trip_path[i]).norm();
          if (to_go <= l) {
            w.state.position = trip_path[i] + (trip_path[i + 1] - trip_path[i]) * (to_go / l);
            break;
          }
          to_go -= l;
        }
      }
      const auto r = w.ex->plan(w.state);
      SCOPED_TRACE("plan at " + std::to_string(w.state.stamp_s) + ": " + r.message);
      if (w.state.stamp_s < 3.1) {
        EXPECT_EQ(r.status, PlanStatus::Exploring);
        continue;
      }
      if (trip_m < 0.0) {
        // The first relocating plan goes beyond the threshold: the trip.
        ASSERT_TRUE(r.stats.relocating);
        ASSERT_EQ(r.status, PlanStatus::Exploring);
        ASSERT_GT(r.stats.path_length_m, far);
        trip_m = r.stats.path_length_m;
        trip_path = r.path;
        trip_cap_s = w.state.stamp_s + w.params.stagnation_window_s + 4.0 * trip_m / w.params.v_max_mps;
        continue;
      }
      if (w.state.stamp_s < 6.1) {
        EXPECT_EQ(r.status, PlanStatus::Exploring);  // relocation younger than the window
        continue;
      }
      const bool end = r.status == PlanStatus::Finished || r.stats.crossing;
      if (!near_seen) {
        // The target has come nearer than the threshold, the trip has not
        // arrived: the old rule ended the exploration here.
        ASSERT_EQ(r.status, PlanStatus::Exploring);
        ASSERT_LT(r.stats.path_length_m, far);
        EXPECT_FALSE(r.stats.crossing);
        ASSERT_TRUE(r.hasTrajectory());
        near_seen = true;
        if (arrive) w.state.position = r.goal;  // the next plan sees the arrival
        continue;
      }
      if (arrive) {
        // Arrived (the plan before flew to its goal): the stagnation rule again.
        EXPECT_TRUE(end) << "status " << explorer::toString(r.status);
        ended = true;
        continue;
      }
      if (w.state.stamp_s < trip_cap_s - 1e-9) {
        EXPECT_FALSE(end);
        EXPECT_NE(r.status, PlanStatus::Finished);
      } else {
        EXPECT_TRUE(end) << "status " << explorer::toString(r.status) << ", cap " << trip_cap_s;
        ended = true;
      }
    }
    EXPECT_TRUE(near_seen);
    EXPECT_TRUE(ended);
  }
}

TEST(Explorer, DeterministicForASeed) {
  Warm a(test_scenes::smallPillars());
  Warm b(test_scenes::smallPillars());
  const auto ra = a.ex->plan(a.state);
  const auto rb = b.ex->plan(b.state);
  ASSERT_EQ(ra.tour.size(), rb.tour.size());
  for (std::size_t i = 0; i < ra.tour.size(); ++i) EXPECT_EQ(ra.tour[i].position, rb.tour[i].position);
  EXPECT_EQ(ra.trajectory.duration(), rb.trajectory.duration());
}

// ---------------------------------------------------------------- replanning

TEST(Explorer, WallAcrossTheTrajectoryTriggersAReplan) {
  Warm w(test_scenes::smallPillars());
  const auto r = w.ex->plan(w.state);
  ASSERT_TRUE(r.hasTrajectory()) << r.message;
  ASSERT_GT(r.trajectory.duration(), 0.5);
  EXPECT_FALSE(w.ex->needsReplan(w.state, w.state.stamp_s));

  // A scan that shows a wall across the trajectory, at its mid point,
  // normal to the direction of flight there.
  const double tm = 0.5 * r.trajectory.duration();
  const Vec3d c = r.trajectory.position(tm);
  Vec3d dir = r.trajectory.velocity(tm);
  ASSERT_GT(dir.norm(), 1e-3);
  dir.normalize();
  const Vec3d u = dir.cross(Vec3d::UnitZ()).normalized();
  PointCloud wall;
  wall.sensor_pose = Pose::fromYaw(w.state.position, std::atan2(dir.y(), dir.x()));
  wall.stamp_s = w.state.stamp_s + 0.05;
  for (double a = -1.0; a <= 1.0; a += 0.05)
    for (double h = -0.8; h <= 0.8; h += 0.05) wall.points.push_back((c + a * u + h * Vec3d::UnitZ()).cast<float>());
  ASSERT_TRUE(w.ex->addScan(wall));
  EXPECT_TRUE(w.ex->needsReplan(w.state, w.state.stamp_s + 0.05));

  // The new plan avoids the wall.
  const auto r2 = w.ex->plan(w.state);
  if (r2.hasTrajectory()) expectSafe(*w.ex, r2);
}

TEST(Explorer, FastVehicleFlyingAwayFromThePathStillGetsATrajectory) {
  // A replan at speed whose new path leads the other way: the corridor
  // along the path alone cannot hold the braking manoeuvre (the optimiser
  // ends outside it); the explorer's run-out seed must. The velocity is
  // chosen among directions away from the path whose run-out is known free.
  // Tour costs in path length: FUEL's time costs (the default) depend on
  // the velocity, and the same target is expected from rest and at speed.
  Warm w(test_scenes::smallPillars());
  w.params.bubble_time_cost = false;
  w.ex = std::make_unique<Explorer>(w.params);
  for (int i = 0; i < 12; ++i) w.scanAt(w.state.position, w.scene.start_yaw_rad + 0.5 * i, 0.1 * i);
  const auto r0 = w.ex->plan(w.state);
  ASSERT_TRUE(r0.hasTrajectory()) << r0.message;
  ASSERT_GE(r0.path.size(), 2u);
  Vec3d along = r0.path[1] - r0.path[0];
  along.z() = 0.0;
  ASSERT_GT(along.norm(), 1e-6);
  along.normalize();
  const double v = 2.0;  // stops within v^2 / (2 a_max) = 1 m at 2 m/s^2
  const ExplorerParams& p = w.ex->params();
  int tried = 0;
  for (double ang : {M_PI, 0.75 * M_PI, -0.75 * M_PI, 0.5 * M_PI, -0.5 * M_PI}) {
    const Vec3d dir(std::cos(ang) * along.x() - std::sin(ang) * along.y(),
                    std::sin(ang) * along.x() + std::cos(ang) * along.y(), 0.0);
    bool clear = true;
    for (double s = 0.0; s <= 1.8 && clear; s += 0.05) {
      const Vec3d q = w.state.position + s * dir;
      const auto d = w.ex->obstacles().nearestDistance(q);
      clear = w.ex->grid().isFree(q) && (!d || *d > p.vehicle_radius_m + 0.4);
    }
    if (!clear) continue;
    ++tried;
    VehicleState moving = w.state;
    moving.velocity = v * dir;
    w.ex->resetTrajectory();
    const auto r = w.ex->plan(moving);
    ASSERT_EQ(r.status, PlanStatus::Exploring) << "angle " << ang << ": " << r.message;
    // The same target as from rest (the gains and costs do not depend on
    // the velocity): its trajectory did not fail because of the speed.
    EXPECT_LT((r.tour.front().position - r0.tour.front().position).norm(), 1e-9) << "angle " << ang;
    EXPECT_LT((r.trajectory.velocity(0.0) - moving.velocity).norm(), 1e-6);
    expectSafe(*w.ex, r);
  }
  ASSERT_GT(tried, 0) << "no direction with a clear run-out in the test scene";
}

TEST(Explorer, FlyThroughPassesViewpointsWithoutStoppingAndFacesThem) {
  // fly_through: the trajectory continues along the tour through the next
  // viewpoints; the vehicle passes tour[0] at speed, and the yaw reference
  // turns to each passed viewpoint's yaw by the time it is closest to it
  // (where the rate limit allows: checked as "closer than when it started").
  Warm on(test_scenes::smallRoom());
  on.params.fly_through = true;
  on.ex = std::make_unique<Explorer>(on.params);
  for (int i = 0; i < 12; ++i) on.scanAt(on.state.position, on.scene.start_yaw_rad + 0.5 * i, 0.1 * i);
  int passes_seen = 0;
  for (int step = 0; step < 20 && passes_seen == 0; ++step) {
    const auto r = on.ex->plan(on.state);
    ASSERT_EQ(r.status, PlanStatus::Exploring) << r.message;
    expectSafe(*on.ex, r);
    if (r.stats.passed_viewpoints > 0 && !r.stats.horizon_cut && !r.stats.known_prefix) {
      ++passes_seen;
      // Closest approach to tour[0] along the trajectory, and the speed there.
      const double T = r.trajectory.duration();
      double best = 1e9, t_best = 0.0;
      for (double t = 0.0; t <= T; t += 0.01) {
        const double d = (r.trajectory.position(t) - r.tour[0].position).norm();
        if (d < best) {
          best = d;
          t_best = t;
        }
      }
      EXPECT_LT(best, 1.0);  // the smooth trajectory cuts the corner at tour[0]
      EXPECT_LT(t_best, T - 0.2) << "the trajectory ends at tour[0]";
      EXPECT_GT(r.trajectory.velocity(t_best).norm(), 0.2) << "the vehicle stops at tour[0]";
      const double yaw_err0 = std::abs(std::remainder(r.yawAt(0.0) - r.tour[0].yaw_rad, 2 * M_PI));
      const double yaw_err = std::abs(std::remainder(r.yawAt(t_best) - r.tour[0].yaw_rad, 2 * M_PI));
      EXPECT_LE(yaw_err, std::max(0.05, yaw_err0 - on.params.yaw_rate_max_rps * 0.5 * t_best))
          << "yaw at the pass " << r.yawAt(t_best) << ", viewpoint yaw " << r.tour[0].yaw_rad;
    }
    // Move on along the trajectory to get a different situation.
    on.state.position = r.trajectory.position(std::min(1.0, r.trajectory.duration()));
    on.state.stamp_s += 1.0;
    on.scanAt(on.state.position, r.yawAt(1.0), on.state.stamp_s);
  }
  EXPECT_GT(passes_seen, 0) << "no plan passed a viewpoint in the test scene";
}

TEST(Explorer, WithoutFlyThroughTheTrajectoryEndsAtTheTarget) {
  Warm w(test_scenes::smallRoom());
  w.params.fly_through = false;
  w.ex = std::make_unique<Explorer>(w.params);
  for (int i = 0; i < 12; ++i) w.scanAt(w.state.position, w.scene.start_yaw_rad + 0.5 * i, 0.1 * i);
  const auto r = w.ex->plan(w.state);
  ASSERT_EQ(r.status, PlanStatus::Exploring) << r.message;
  EXPECT_EQ(r.stats.passed_viewpoints, 0u);
  EXPECT_LT((r.path.back() - r.tour[0].position).norm(), 1e-9);
  if (!r.stats.horizon_cut) {
    EXPECT_LT((r.trajectory.position(r.trajectory.duration()) - r.tour[0].position).norm(),
              w.params.arrival_backoff_max_m + 0.05);
  }
}

TEST(Explorer, SensorBlindBelowNeverDescendsIntoUnknownAtTheStart) {
  // MID360 (nothing below -7 deg) in the small room, started at 1.2 m: the
  // floor under the vehicle is never seen from there. Every trajectory
  // sample lower than the start must have known cells under the vehicle
  // sphere, also within the start waiver (each replan restarts it, so
  // without this a vehicle descends into the unseen floor 1.2 m at a time).
  sim::Scene scene = test_scenes::smallRoom();
  sim::LidarParams lp = sim::LidarParams::livoxMid360();
  lp.points_per_scan = 8000;
  sim::LidarModel lidar(lp);
  ExplorerParams params = test_scenes::explorerParamsFor(scene);
  params.sensor = lp.fov;
  Explorer ex(params);
  VehicleState state = scene.startState();
  double t = 0.0;
  int trajectories = 0, descending = 0;
  for (int step = 0; step < 15; ++step) {
    for (int i = 0; i < 3; ++i, t += 0.1) {
      PointCloud pc;
      lidar.scan(scene.occupancy, lidar.sensorPose(state.position, state.yaw_rad + 0.5 * i), t, pc);
      ASSERT_TRUE(ex.addScan(pc));
    }
    state.stamp_s = t;
    const auto r = ex.plan(state);
    if (!r.hasTrajectory()) continue;
    ++trajectories;
    const double T = r.trajectory.duration();
    for (double tt = 0.0; tt <= T + 1e-9; tt += 0.01) {
      const Vec3d q = r.trajectory.position(std::min(tt, T));
      if (q.z() >= state.position.z() - 0.06) continue;
      ++descending;
      // Every cell of the layers below q's cell that the vehicle sphere
      // touches (box distance < radius).
      const map::CellKey c = ex.grid().coordToKey(q);
      const double res = params.map_resolution_m;
      for (int dx = -4; dx <= 4; ++dx)
        for (int dy = -4; dy <= 4; ++dy)
          for (int dz = -4; dz <= -1; ++dz) {
            const map::CellKey k(c.x + dx, c.y + dy, c.z + dz);
            const Vec3d cc = ex.grid().keyToCoord(k);
            const Vec3d gap = ((q - cc).cwiseAbs().array() - 0.5 * res).cwiseMax(0.0);
            if (gap.norm() >= params.vehicle_radius_m) continue;
            EXPECT_FALSE(ex.grid().isUnknown(k)) << "step " << step << " t " << tt << " at " << q.transpose();
          }
    }
    state.position = r.trajectory.position(std::min(1.0, T));
    state.yaw_rad = r.yawAt(std::min(1.0, T));
  }
  EXPECT_GT(trajectories, 3) << "the MID360 vehicle hardly moved in the test scene";
  std::printf("[mid360 room] %d trajectories, %d samples below their start\n", trajectories, descending);
}

TEST(Explorer, VehicleSphereStaysInKnownSpaceAwayFromTheEnds) {
  // AVIA-like test sensor in the pillar scene, closed loop. Beyond the
  // start waiver (1.2 m), every cell the vehicle sphere touches (box
  // distance < radius) must be known: not only the cells under 26 points of
  // its shell (a Building run hit an unseen wall cell 0.25 m beside the
  // centre that no shell point fell in). Within the last 1.5 m an unknown
  // cell may be touched only if the sensor, along the plan's own yaw
  // reference, had it in view at the start or at least 0.5 s before (a
  // look-side cone excepted an unseen window jamb touched beside the path
  // before the yaw had turned: a Building collision at 1,063 s).
  int total = 0;
  for (const bool room : {false, true}) {
    sim::Scene scene = room ? test_scenes::smallRoom() : test_scenes::smallPillars();
    sim::LidarModel lidar = test_scenes::testLidar();
    ExplorerParams params = test_scenes::explorerParamsFor(scene);
    Explorer ex(params);
    VehicleState state = scene.startState();
    double t = 0.0;
    const SensorModel sensor(params.sensor);
    int checked = 0, trajectories = 0, prefixes = 0, turns = 0, waived = 0;
    for (int step = 0; step < 25; ++step) {
      for (int i = 0; i < 3; ++i, t += 0.1) {
        PointCloud pc;
        lidar.scan(scene.occupancy, lidar.sensorPose(state.position, state.yaw_rad), t, pc);
        ASSERT_TRUE(ex.addScan(pc));
      }
      state.stamp_s = t;
      const auto r = ex.plan(state);
      if (!r.hasTrajectory()) continue;
      ++trajectories;
      const double T = r.trajectory.duration();
      const Vec3d end = r.trajectory.position(T);
      if (r.stats.turn_in_place) {
        // Holds the position and turns (by more than 0.3 rad, toward the
        // first target's path).
        ++turns;
        for (double tt = 0.0; tt <= T; tt += 0.05) EXPECT_LT((r.trajectory.position(tt) - state.position).norm(), 1e-9);
        EXPECT_GT(std::abs(std::remainder(r.yaw_rad.back() - state.yaw_rad, 2 * M_PI)), 0.29);
      }
      if (r.stats.known_prefix) {
        ++prefixes;
        ASSERT_FALSE(r.tour.empty());
        EXPECT_GT((end - r.tour[0].position).norm(), 0.45) << "a known prefix ends short of its target";
      }
      const double res = params.map_resolution_m;
      for (double tt = 0.0; tt <= T + 1e-9; tt += 0.01) {
        const Vec3d q = r.trajectory.position(std::min(tt, T));
        if ((q - state.position).norm() <= 1.25) continue;
        // 1.55 m: the explorer samples every 0.02 s, these every 0.01 s.
        const bool near_end = (q - end).norm() < 1.55;
        ++checked;
        const map::CellKey c = ex.grid().coordToKey(q);
        for (int dx = -4; dx <= 4; ++dx)
          for (int dy = -4; dy <= 4; ++dy)
            for (int dz = -4; dz <= 4; ++dz) {
              const map::CellKey k(c.x + dx, c.y + dy, c.z + dz);
              const Vec3d gap = ((q - ex.grid().keyToCoord(k)).cwiseAbs().array() - 0.5 * res).cwiseMax(0.0);
              if (gap.norm() >= params.vehicle_radius_m - 1e-9) continue;
              if (!ex.grid().isUnknown(k)) continue;
              if (near_end) {
                const double seen = firstSeen(sensor, r, ex.grid().keyToCoord(k));
                // 0.45 s: the explorer's samples are 0.02 s apart.
                if (seen == 0.0 || seen <= tt - 0.45) {
                  ++waived;
                  continue;
                }
              }
              ADD_FAILURE() << (room ? "room" : "pillars") << " step " << step << " t " << tt << " at "
                            << q.transpose() << ": unknown cell " << ex.grid().keyToCoord(k).transpose()
                            << (near_end ? " not in view early enough" : "");
              return;
            }
      }
      state.position = r.trajectory.position(std::min(1.0, T));
      state.yaw_rad = r.yawAt(std::min(1.0, T));
    }
    EXPECT_GT(trajectories, 5);
    EXPECT_GT(checked, 5) << "too few samples away from the trajectories' ends";
    total += checked;
    std::printf(
        "[sphere known] %s: %d trajectories (%d known prefixes, %d turns in place), %d samples checked, %d "
        "unknown cells touched near an end after the sensor had them in view\n",
        room ? "room" : "pillars", trajectories, prefixes, turns, checked, waived);
  }
  EXPECT_GT(total, 50);
}

TEST(Explorer, UnknownCellsTouchedOnlyWhenSeenInTimeFromRandomStates) {
  // Random states (position near the start, any yaw, flying in any
  // direction) after a few scans: the vehicle often has to move sideways
  // or backwards relative to where its forward-looking sensor faces, past
  // cells it has never seen. Every unknown cell the vehicle sphere touches
  // must be excepted by one of the two waivers: within 1.2 m of the start
  // (outside the sensor's vertical field of view, or at the start sphere),
  // or within the last 1.5 m with the cell in view along the plan's yaw
  // reference at the start or at least 0.5 s before. (The rule before
  // session 7 excepted every cell on the arrival side near the end, also
  // cells passed beside the path before the yaw had turned.)
  // (Measured: the pre-session-7 rule fails this in both scenes, at pillars
  // trial 143 and room trial 12.)
  for (const bool room : {false, true}) {
    Warm w(room ? test_scenes::smallRoom() : test_scenes::smallPillars(), Strategy::Bubble, room ? 2 : 4);
    const ExplorerParams& params = w.params;
    const SensorModel sensor(params.sensor);
    const double res = params.map_resolution_m, rad = params.vehicle_radius_m;
    const double lowest = -0.5 * params.sensor.vertical_fov_rad + params.sensor.mount_pitch_rad;
    const double highest = 0.5 * params.sensor.vertical_fov_rad + params.sensor.mount_pitch_rad;
    std::mt19937 rng(7);
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    int trajectories = 0, touched_unknown = 0;
    for (int trial = 0; trial < (room ? 100 : 200); ++trial) {
      VehicleState st = w.state;
      st.position = w.state.position + Vec3d(1.5 * u(rng), 1.5 * u(rng), 0.3 * u(rng));
      const auto clear = w.ex->obstacles().nearestDistance(st.position);
      if (!w.ex->grid().isFree(st.position) || (clear && *clear < rad + 0.2)) continue;
      st.yaw_rad = M_PI * u(rng);
      const double speed = 0.6 * (1.0 + u(rng)), dir = M_PI * u(rng);
      st.velocity = Vec3d(speed * std::cos(dir), speed * std::sin(dir), 0.0);
      w.ex->resetTrajectory();
      const auto r = w.ex->plan(st);
      if (!r.hasTrajectory()) continue;
      ++trajectories;
      const double T = r.trajectory.duration();
      const Vec3d end = r.trajectory.position(T);
      for (double tt = 0.0; tt <= T + 1e-9; tt += 0.01) {
        const Vec3d q = r.trajectory.position(std::min(tt, T));
        const bool near_end = (q - end).norm() < 1.55, near_start = (q - st.position).norm() <= 1.25;
        const map::CellKey c = w.ex->grid().coordToKey(q);
        for (int dx = -4; dx <= 4; ++dx)
          for (int dy = -4; dy <= 4; ++dy)
            for (int dz = -4; dz <= 4; ++dz) {
              const map::CellKey k(c.x + dx, c.y + dy, c.z + dz);
              const Vec3d cc = w.ex->grid().keyToCoord(k);
              if ((((q - cc).cwiseAbs().array() - 0.5 * res).cwiseMax(0.0)).matrix().norm() >= rad - 0.005) continue;
              if (!w.ex->grid().isUnknown(k)) continue;
              ++touched_unknown;
              if (near_end) {
                const double seen = firstSeen(sensor, r, cc);
                if (seen == 0.0 || seen <= tt - 0.45) continue;
              }
              if (near_start) {
                const Vec3d o = cc - q;
                const double elev = std::atan2(o.z(), std::hypot(o.x(), o.y()));
                if (elev < lowest + 0.05 || elev > highest - 0.05) continue;
                const Vec3d g = ((st.position - cc).cwiseAbs().array() - 0.5 * res).cwiseMax(0.0);
                if (g.norm() <= rad + res + 0.01) continue;
              }
              ADD_FAILURE() << (room ? "room" : "pillars") << " trial " << trial << " t " << tt << " of " << T
                            << " at " << q.transpose()
                            << " (start " << st.position.transpose() << ", yaw " << st.yaw_rad << "): unknown cell "
                            << cc.transpose() << " touched, not excepted";
              return;
            }
      }
    }
    EXPECT_GT(trajectories, room ? 15 : 40);
    std::printf("[seen in time] %s: %d trajectories from random states, %d touches of excepted unknown cells\n",
                room ? "room" : "pillars", trajectories, touched_unknown);
  }
}

TEST(Explorer, BlockedStartEscapesWithoutApproachingTheObstacle) {
  // The vehicle sphere overlaps occupied cells (newly sensed cells beside
  // the trajectory, or tracking error): every plan from there used to
  // return StartBlocked with nothing to fly, and a Forest/MID360 run
  // hovered for 455 s. The escape trajectory must start at the vehicle's
  // state, stay in free cells, never come closer to the nearest occupied
  // cell than the start (or stay clear of it), keep to escape speed and
  // a_max, end where the vehicle sphere is clear; and the next plan from
  // there must not be blocked.
  Warm w(test_scenes::smallRoom(), Strategy::Bubble, 16);
  const ExplorerParams& p = w.ex->params();
  const double rad = p.vehicle_radius_m;
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> ux(0.05, 3.85), uy(0.05, 5.95), uz(0.3, 2.2), ua(-M_PI, M_PI);
  int blocked = 0, escapes = 0, next_ok = 0;
  for (int trial = 0; trial < 4000 && blocked < 24; ++trial) {
    const Vec3d q(ux(rng), uy(rng), uz(rng));
    if (!w.ex->grid().isFree(q)) continue;
    const auto d0 = w.ex->obstacles().nearestDistance(q);
    // Centre-to-centre 0.12-0.2 m: the sphere (0.25 m) overlaps a cell box.
    if (!d0 || *d0 < 0.12 || *d0 > 0.2) continue;
    ++blocked;
    VehicleState s = w.state;
    s.position = q;
    s.yaw_rad = ua(rng);
    const double va = ua(rng);
    s.velocity = (blocked % 2 == 0) ? Vec3d::Zero() : Vec3d(0.3 * std::cos(va), 0.3 * std::sin(va), 0.0);
    s.acceleration = Vec3d::Zero();
    w.ex->resetTrajectory();
    const auto r = w.ex->plan(s);
    ASSERT_EQ(r.status, PlanStatus::StartBlocked) << "at " << q.transpose() << ": " << r.message;
    if (!r.hasTrajectory()) continue;
    ++escapes;
    EXPECT_TRUE(r.stats.escape);
    const double T = r.trajectory.duration();
    EXPECT_LT((r.trajectory.position(0.0) - s.position).norm(), 1e-9);
    EXPECT_LT((r.trajectory.velocity(0.0) - s.velocity).norm(), 1e-9);
    EXPECT_LT(r.trajectory.velocity(T).norm(), 1e-6);
    EXPECT_LE(r.trajectory.maxSpeed(0.01), std::max(0.5, 1.05 * s.velocity.norm()) + 0.02);
    EXPECT_LE(r.trajectory.maxAcceleration(0.01), p.a_max_mps2 * 1.03);
    for (double t = 0.01; t <= T + 1e-9; t += 0.01) {
      const Vec3d x = r.trajectory.position(std::min(t, T));
      ASSERT_TRUE(w.ex->grid().isFree(x)) << "t " << t << " at " << x.transpose();
      const auto d = w.ex->obstacles().nearestDistance(x);
      ASSERT_TRUE(d);
      // The explorer checks every 0.02 s with 0.02 m of slack.
      EXPECT_TRUE(*d >= *d0 - 0.03 || *d >= rad + 0.087) << "t " << t << ": " << *d << " < start " << *d0;
    }
    const Vec3d end = r.trajectory.position(T);
    // A sphere clear of every cell box is > 0.05 m (half a cell) further
    // from the nearest cell centre than its radius.
    EXPECT_GT(*w.ex->obstacles().nearestDistance(end), rad + 0.05) << "end " << end.transpose();
    VehicleState after = s;
    after.position = end;
    after.velocity = after.acceleration = Vec3d::Zero();
    after.yaw_rad = r.yawAt(T);
    after.stamp_s = s.stamp_s + T + 0.1;
    const auto r2 = w.ex->plan(after);
    EXPECT_NE(r2.status, PlanStatus::StartBlocked) << "after the escape to " << end.transpose() << ": " << r2.message;
    next_ok += r2.status != PlanStatus::StartBlocked ? 1 : 0;
  }
  std::printf("[escape] %d blocked starts, %d escape trajectories, %d next plans not blocked\n", blocked, escapes,
              next_ok);
  ASSERT_GE(blocked, 12) << "too few blocked positions found in the room";
  // In a known room the nearest clear point is nearly always reachable.
  EXPECT_GE(escapes, blocked * 8 / 10);

  // Deep in an obstacle (inside the dividing wall): a status, never garbage.
  VehicleState inside = w.state;
  inside.position = Vec3d(4.0, 1.0, 1.2);
  w.ex->resetTrajectory();
  const auto ri = w.ex->plan(inside);
  EXPECT_EQ(ri.status, PlanStatus::StartBlocked);
  if (ri.hasTrajectory()) {
    for (double t = 0.02; t <= ri.trajectory.duration(); t += 0.02)
      EXPECT_TRUE(w.ex->grid().isFree(ri.trajectory.position(t)));
  }
}

TEST(Explorer, ReplanNearTheEndOfTheTrajectory) {
  Warm w(test_scenes::smallPillars());
  const auto r = w.ex->plan(w.state);
  ASSERT_TRUE(r.hasTrajectory());
  const double T = r.trajectory.duration();
  VehicleState at_end = w.state;
  at_end.position = r.trajectory.position(T);
  EXPECT_TRUE(w.ex->needsReplan(at_end, r.start_time_s + T + 0.01));
  // Far off the reference: replan.
  VehicleState off = w.state;
  off.position += Vec3d(0.0, 0.0, 1.1);
  EXPECT_TRUE(w.ex->needsReplan(off, r.start_time_s + 0.01));
  w.ex->resetTrajectory();
  EXPECT_TRUE(w.ex->needsReplan(w.state, r.start_time_s));
}

TEST(Explorer, ReadOnlyViews) {
  Warm w(test_scenes::smallPillars());
  const auto r = w.ex->plan(w.state);
  EXPECT_FALSE(w.ex->clusters().empty());
  EXPECT_FALSE(w.ex->viewpoints().empty());
  EXPECT_EQ(w.ex->spheres().size(), w.ex->viewpoints().size());
  EXPECT_EQ(w.ex->lastPlan().tour.size(), r.tour.size());
  EXPECT_TRUE(w.ex->isKnown(w.state.position));
  EXPECT_GT(w.ex->obstacles().size(), 0u);
}

// ---------------------------------------------------------------- region-level viewpoint reuse

// A 360-degree ring sensor (MID360) re-clusters most of the frontier between
// two plans. Bubble keeps a viewpoint of a gone cluster (same position and
// yaw, re-attached to a current cluster, a subset of its cells) only while it
// still sees its cells from known free space, unoccluded on the current map,
// all of them current frontier cells and no cell claimed by two kept
// viewpoints; the viewpoints generated in the same plan cover none of the
// kept cells (the generator ran on the rest); and reuse does happen.
TEST(Explorer, RegionLevelReuseKeepsOnlyViewpointsThatStillSeeTheirCells) {
  const sim::Scene scene = test_scenes::smallPillars();
  sim::LidarParams lp = sim::LidarParams::livoxMid360();
  lp.points_per_scan = 8000;
  const sim::LidarModel lidar(lp);
  ExplorerParams params = test_scenes::explorerParamsFor(scene);
  params.sensor = sim::LidarParams::livoxMid360().fov;
  ASSERT_GT(params.sphere.reuse_min_live_fraction, 0.0);
  Explorer ex(params);
  VehicleState state = scene.startState();
  double t = 0.0;
  const auto scanAt = [&](const Vec3d& pos, double yaw) {
    PointCloud pc;
    lidar.scan(scene.occupancy, lidar.sensorPose(pos, yaw), t, pc);
    ASSERT_TRUE(ex.addScan(pc));
    t += 0.1;
  };
  for (int i = 0; i < 5; ++i) scanAt(state.position, scene.start_yaw_rad);
  using Key = std::tuple<double, double, double, double>;
  const auto keyOf = [](const viewpoint::Viewpoint& v) {
    return Key(v.position.x(), v.position.y(), v.position.z(), v.yaw_rad);
  };
  const auto cellOf = [&](const Vec3d& q) {
    const map::CellKey k = ex.grid().coordToKey(q);
    return std::make_tuple(k.x, k.y, k.z);
  };
  std::map<Key, std::pair<std::uint64_t, std::set<std::tuple<int, int, int>>>> last;  // previous plan: cluster, cells
  std::size_t kept_seen = 0;
  for (int step = 0; step < 30; ++step) {
    state.stamp_s = t;
    const auto r = ex.plan(state);
    if (r.status == PlanStatus::Finished) break;
    std::set<std::tuple<int, int, int>> frontier_cells, kept_cells;
    std::set<std::uint64_t> ids;
    for (const auto& c : ex.clusters()) {
      ids.insert(c.id);
      for (const auto& k : c.keys) frontier_cells.insert(std::make_tuple(k.x, k.y, k.z));
    }
    std::map<Key, std::pair<std::uint64_t, std::set<std::tuple<int, int, int>>>> now;
    std::vector<std::set<std::tuple<int, int, int>>> fresh_vps;
    for (const auto& v : ex.viewpoints()) {
      const Key key = keyOf(v);
      std::set<std::tuple<int, int, int>> cells;
      for (const Vec3d& q : v.covered_cells) cells.insert(cellOf(q));
      // Unchanged (its cluster is), kept by reuse (the same pose, a subset of
      // its cells), or new (generated in this plan, possibly at the pose of
      // an old one: the generator is deterministic by sphere).
      const auto it = last.find(key);
      const bool unchanged = it != last.end() && it->second.first == v.cluster_id && it->second.second == cells;
      bool subset = it != last.end();
      for (const auto& c : cells) subset = subset && it->second.second.count(c) > 0;
      if (!unchanged && !subset) fresh_vps.push_back(cells);
      if (!unchanged && subset) {
        ++kept_seen;
        SCOPED_TRACE(step);
        EXPECT_TRUE(ids.count(v.cluster_id)) << "re-attached to a cluster that does not exist";
        // (The half-of-its-generated-cells quota is checked against a
        // brute-force oracle in test_viewpoint: from here a viewpoint the
        // generator made again at the same pose over the same cells looks
        // the same.)
        EXPECT_GE(v.coverage, ex.params().sphere.min_coverage);
        EXPECT_TRUE(ex.grid().isFree(v.position));
        for (const Vec3d& q : v.covered_cells) {
          const auto c = cellOf(q);
          EXPECT_TRUE(frontier_cells.count(c)) << "a kept viewpoint covers a cell that is no longer frontier";
          EXPECT_TRUE(kept_cells.insert(c).second) << "a cell claimed by two kept viewpoints";
          EXPECT_FALSE(ex.grid().castRay(v.position, q, /*unknown_blocks=*/false).blocked) << "occluded";
        }
      }
      now[key] = {v.cluster_id, std::move(cells)};
    }
    // The generator ran only on the cells no kept viewpoint claimed.
    for (const auto& cells : fresh_vps)
      for (const auto& c : cells) EXPECT_FALSE(kept_cells.count(c)) << "a new viewpoint covers a kept cell";
    last = std::move(now);
    // Fly 0.5 s along the plan (or turn in place), scanning as the ring does.
    const double T = r.hasTrajectory() ? std::min(0.5, r.trajectory.duration()) : 0.0;
    for (int i = 1; i <= 5; ++i) {
      const double ts = T * i / 5.0;
      if (r.hasTrajectory()) state.position = r.trajectory.position(ts);
      scanAt(state.position, r.hasTrajectory() ? r.yawAt(ts) : state.yaw_rad);
    }
    if (r.hasTrajectory()) {
      state.velocity = r.trajectory.velocity(T);
      state.yaw_rad = r.yawAt(T);
    }
  }
  EXPECT_GT(kept_seen, 10u) << "hardly any viewpoint was kept across a re-clustering";
}
