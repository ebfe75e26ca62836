// bubble::explorer — the Explorer facade (see explorer.hpp for the contract).
//
// Layout of plan(): checks on the state -> viewpoint cache refresh (only the
// clusters the frontier extractor created since the last plan are handed to
// the generator; FUEL keeps per-cluster viewpoints the same way) -> the
// strategy picks a target and a tour (strategies.cpp) -> local trajectory
// with validation (local_planner.cpp).
#include "bubble/explorer/explorer.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <unordered_set>

#include "bubble/core/error.hpp"
#include "explorer_impl.hpp"

namespace bubble {
namespace explorer {

const char* toString(Strategy s) {
  switch (s) {
    case Strategy::Bubble: return "bubble";
    case Strategy::Fuel: return "fuel";
    case Strategy::Greedy: return "greedy";
  }
  return "unknown";
}

const char* toString(BubbleGain g) {
  switch (g) {
    case BubbleGain::SphereRadius: return "sphere_radius";
    case BubbleGain::Coverage: return "coverage";
    case BubbleGain::RadiusTimesCoverage: return "radius_times_coverage";
  }
  return "unknown";
}

Strategy strategyFromString(const std::string& name) {
  if (name == "bubble") return Strategy::Bubble;
  if (name == "fuel") return Strategy::Fuel;
  if (name == "greedy") return Strategy::Greedy;
  detail::throwInvalidArgumentMessage("ExplorerParams.strategy = '" + name +
                                      "' is invalid: requires bubble, fuel or greedy");
}

const char* toString(PlanStatus s) {
  switch (s) {
    case PlanStatus::Exploring: return "Exploring";
    case PlanStatus::Finished: return "Finished";
    case PlanStatus::NoReachableFrontier: return "NoReachableFrontier";
    case PlanStatus::StartBlocked: return "StartBlocked";
    case PlanStatus::OutsideBox: return "OutsideBox";
    case PlanStatus::InvalidState: return "InvalidState";
    case PlanStatus::Failed: return "Failed";
  }
  return "unknown";
}

void ExplorerParams::validate() const {
  BUBBLE_CHECK_PARAM(!box.isEmpty() && box.min.allFinite() && box.max.allFinite(), "ExplorerParams.box",
                     box.isEmpty() ? std::string("empty") : std::string("non-finite"));
  BUBBLE_CHECK_PARAM(map_resolution_m > 0.0 && map_resolution_m <= 1.0, "ExplorerParams.map_resolution_m",
                     map_resolution_m);
  BUBBLE_CHECK_PARAM(std::isfinite(map_max_range_m) && map_max_range_m <= 1000.0,
                     "ExplorerParams.map_max_range_m", map_max_range_m);
  BUBBLE_CHECK_PARAM(std::isfinite(map_free_space_range_m) && map_free_space_range_m >= 0.0,
                     "ExplorerParams.map_free_space_range_m", map_free_space_range_m);
  BUBBLE_CHECK_PARAM(astar_heuristic_weight >= 1.0 && astar_heuristic_weight <= 10.0,
                     "ExplorerParams.astar_heuristic_weight", astar_heuristic_weight);
  BUBBLE_CHECK_PARAM(vehicle_radius_m > 0.0 && vehicle_radius_m <= 2.0, "ExplorerParams.vehicle_radius_m",
                     vehicle_radius_m);
  BUBBLE_CHECK_PARAM(safety_margin_m >= 0.0 && safety_margin_m <= 1.0, "ExplorerParams.safety_margin_m",
                     safety_margin_m);
  sensor.validate();
  BUBBLE_CHECK_PARAM(std::isfinite(bubble_depth_weight) && bubble_depth_weight >= 0.0 && bubble_depth_weight <= 100.0,
                     "ExplorerParams.bubble_depth_weight", bubble_depth_weight);
  BUBBLE_CHECK_PARAM(std::isfinite(relocate_depth_weight) && relocate_depth_weight >= 0.0 &&
                         relocate_depth_weight <= 100.0,
                     "ExplorerParams.relocate_depth_weight", relocate_depth_weight);
  BUBBLE_CHECK_PARAM(std::isfinite(relocate_unknown_weight) && relocate_unknown_weight >= 0.0 &&
                         relocate_unknown_weight <= 100.0,
                     "ExplorerParams.relocate_unknown_weight", relocate_unknown_weight);
  BUBBLE_CHECK_PARAM(std::isfinite(bubble_unknown_weight) && bubble_unknown_weight >= 0.0 &&
                         bubble_unknown_weight <= 100.0,
                     "ExplorerParams.bubble_unknown_weight", bubble_unknown_weight);
  BUBBLE_CHECK_PARAM(bubble_gain == BubbleGain::SphereRadius || bubble_gain == BubbleGain::Coverage ||
                         bubble_gain == BubbleGain::RadiusTimesCoverage,
                     "ExplorerParams.bubble_gain", static_cast<int>(bubble_gain));
  BUBBLE_CHECK_PARAM(viewpoint_range_m > 0.0 && std::isfinite(viewpoint_range_m),
                     "ExplorerParams.viewpoint_range_m", viewpoint_range_m);
  BUBBLE_CHECK_PARAM(v_max_mps > 0.0 && v_max_mps <= 20.0, "ExplorerParams.v_max_mps", v_max_mps);
  BUBBLE_CHECK_PARAM(a_max_mps2 > 0.0 && a_max_mps2 <= 20.0, "ExplorerParams.a_max_mps2", a_max_mps2);
  BUBBLE_CHECK_PARAM(yaw_rate_max_rps > 0.0 && yaw_rate_max_rps <= 10.0, "ExplorerParams.yaw_rate_max_rps",
                     yaw_rate_max_rps);
  BUBBLE_CHECK_PARAM(lambda_per_m >= 0.0 && lambda_per_m <= 10.0, "ExplorerParams.lambda_per_m", lambda_per_m);
  BUBBLE_CHECK_PARAM(n_q >= 1 && n_q <= 64, "ExplorerParams.n_q", n_q);
  BUBBLE_CHECK_PARAM(horizon_m > 0.0 && std::isfinite(horizon_m), "ExplorerParams.horizon_m", horizon_m);
  BUBBLE_CHECK_PARAM(arrival_backoff_max_m >= 0.0 && arrival_backoff_max_m <= 5.0,
                     "ExplorerParams.arrival_backoff_max_m", arrival_backoff_max_m);
  BUBBLE_CHECK_PARAM(std::isfinite(stagnation_window_s), "ExplorerParams.stagnation_window_s", stagnation_window_s);
  BUBBLE_CHECK_PARAM(std::isfinite(stagnation_growth) && stagnation_growth >= 0.0, "ExplorerParams.stagnation_growth",
                     stagnation_growth);
  BUBBLE_CHECK_PARAM(std::isfinite(stagnation_far_target_m) && stagnation_far_target_m >= 0.0,
                     "ExplorerParams.stagnation_far_target_m", stagnation_far_target_m);
  BUBBLE_CHECK_PARAM(relocate_window_s == 0.0 || (relocate_window_s >= 1.0 && relocate_window_s <= 1.0e4),
                     "ExplorerParams.relocate_window_s", relocate_window_s);
  BUBBLE_CHECK_PARAM(relocate_lambda_factor >= 0.0 && relocate_lambda_factor <= 1.0,
                     "ExplorerParams.relocate_lambda_factor", relocate_lambda_factor);
  BUBBLE_CHECK_PARAM(astar_max_expansions >= 1, "ExplorerParams.astar_max_expansions", astar_max_expansions);
  BUBBLE_CHECK_PARAM(matrix_astar_calls_per_plan >= 1, "ExplorerParams.matrix_astar_calls_per_plan",
                     matrix_astar_calls_per_plan);
  BUBBLE_CHECK_PARAM(matrix_astar_max_expansions >= 1, "ExplorerParams.matrix_astar_max_expansions",
                     matrix_astar_max_expansions);
  BUBBLE_CHECK_PARAM(cost_fallback_factor >= 1.0 && std::isfinite(cost_fallback_factor),
                     "ExplorerParams.cost_fallback_factor", cost_fallback_factor);
  BUBBLE_CHECK_PARAM(frontier_dead_after_scans <= 60000, "ExplorerParams.frontier_dead_after_scans",
                     frontier_dead_after_scans);
  BUBBLE_CHECK_PARAM(frontier_dead_range_m > 0.0 && std::isfinite(frontier_dead_range_m),
                     "ExplorerParams.frontier_dead_range_m", frontier_dead_range_m);
  BUBBLE_CHECK_PARAM(cost_cache_quantum_m > 0.0 && std::isfinite(cost_cache_quantum_m),
                     "ExplorerParams.cost_cache_quantum_m", cost_cache_quantum_m);
  BUBBLE_CHECK_PARAM(tsp_time_limit_s > 0.0 && std::isfinite(tsp_time_limit_s), "ExplorerParams.tsp_time_limit_s",
                     tsp_time_limit_s);
  BUBBLE_CHECK_PARAM(fuel_w_consistency >= 0.0 && std::isfinite(fuel_w_consistency),
                     "ExplorerParams.fuel_w_consistency", fuel_w_consistency);
  BUBBLE_CHECK_PARAM(replan_remaining_s >= 0.0 && std::isfinite(replan_remaining_s),
                     "ExplorerParams.replan_remaining_s", replan_remaining_s);
  BUBBLE_CHECK_PARAM(replan_target_covered_fraction >= 0.0 && replan_target_covered_fraction <= 1.0,
                     "ExplorerParams.replan_target_covered_fraction", replan_target_covered_fraction);
  // The component params are checked after the explorer's overrides (in the
  // Explorer constructor), so their own field names appear in the message.
}

// ---------------------------------------------------------------- PlanResult

double PlanResult::yawAt(double t) const {
  if (yaw_rad.empty()) return 0.0;
  if (!(t > 0.0)) return yaw_rad.front();
  const double f = t / yaw_dt_s;
  const std::size_t i = static_cast<std::size_t>(f);
  if (i + 1 >= yaw_rad.size()) return yaw_rad.back();
  const double a = yaw_rad[i], b = yaw_rad[i + 1];
  const double d = std::remainder(b - a, 2.0 * M_PI);
  return std::remainder(a + (f - static_cast<double>(i)) * d, 2.0 * M_PI);
}

double PlanResult::yawRateAt(double t) const {
  if (yaw_rad.size() < 2 || !(t >= 0.0)) return 0.0;
  const std::size_t i = static_cast<std::size_t>(t / yaw_dt_s);
  if (i + 1 >= yaw_rad.size()) return 0.0;
  return std::remainder(yaw_rad[i + 1] - yaw_rad[i], 2.0 * M_PI) / yaw_dt_s;
}

double PlanResult::referenceDuration() const {
  const double yaw_end = yaw_rad.empty() ? 0.0 : yaw_dt_s * static_cast<double>(yaw_rad.size() - 1);
  return std::max(trajectory.duration(), yaw_end);
}

// ---------------------------------------------------------------- Impl

namespace {
map::OccupancyGridParams gridParams(const ExplorerParams& p) {
  map::OccupancyGridParams g;
  g.resolution_m = p.map_resolution_m;
  g.max_range_m = p.map_max_range_m > 0.0 ? p.map_max_range_m : p.sensor.max_range_m;
  g.free_space_range_m = p.map_free_space_range_m > 0.0 ? std::min(p.map_free_space_range_m, g.max_range_m) : 0.0;
  return g;
}
frontier::FrontierParams frontierParams(const ExplorerParams& p) {
  frontier::FrontierParams f = p.frontier;
  f.box = p.box;
  return f;
}
kdtree::IkdTreeParams kdParams() {
  kdtree::IkdTreeParams k;
  k.record_removed = false;  // nobody reads them
  return k;
}
}  // namespace

ExplorerParams Explorer::Impl::effective(ExplorerParams p) {
  p.validate();
  const double clearance = p.vehicle_radius_m + p.safety_margin_m;
  p.sphere.sensor = p.sensor;
  p.sphere.sensor.max_range_m = std::min(p.sensor.max_range_m, p.viewpoint_range_m);
  p.sphere.seed = p.seed;
  // Viewpoints must be A* goals: their centre-to-cell-centre clearance has to
  // cover the inflation radius plus half a cell diagonal.
  p.sphere.min_clearance_m = clearance + 0.87 * p.map_resolution_m;
  p.sampling.sensor = p.sphere.sensor;
  p.sampling.seed = p.seed ^ 0x5bd1e995ull;
  p.sampling.min_clearance_m = clearance + 0.87 * p.map_resolution_m;
  p.corridor.horizon_m = p.horizon_m;
  // kd-tree points are cell centres: the obstacle surface may be up to half a
  // cell closer than the centre.
  p.corridor.vehicle_radius_m = p.vehicle_radius_m + 0.5 * p.map_resolution_m;
  // Paths keep vehicle + margin + half a cell from cell centres; the corridor
  // must accept every such path (vehicle + half a cell + min radius).
  p.corridor.min_radius_m = std::min(p.corridor.min_radius_m, std::max(0.05, 0.8 * p.safety_margin_m));
  p.corridor.sample_step_m = std::min(p.corridor.sample_step_m, 0.6 * p.corridor.min_radius_m);
  p.corridor.min_overlap_m =
      std::min(p.corridor.min_overlap_m, 0.9 * (2.0 * p.corridor.min_radius_m - p.corridor.sample_step_m));
  p.optimizer.v_max_mps = p.v_max_mps;
  p.optimizer.a_max_mps2 = p.a_max_mps2;
  p.sphere.validate();
  p.sampling.validate();
  p.corridor.validate();
  p.optimizer.validate();
  return p;
}

Explorer::Impl::Impl(const ExplorerParams& params)
    : p(effective(params)),
      grid(gridParams(p)),
      kd(kdParams()),
      fe(grid, frontierParams(p)),
      gate(std::vector<Vec3d>{}, p.map_resolution_m, gateParams(p)),
      sphere_gen(p.sphere),
      sampling_gen(p.sampling),
      corridor_builder(p.corridor),
      optimizer(p.optimizer),
      tsp(tspParams(p)),
      fly_planner(grid, flyParams(p)),
      matrix_planner(grid, matrixParams(p)),
      sensor_model(p.sensor) {
  {
    const double lowest = (p.sensor.type == SensorFovType::Ring ? p.sensor.min_elevation_rad
                                                                 : -0.5 * p.sensor.vertical_fov_rad) +
                          p.sensor.mount_pitch_rad;
    sensor_sees_little_below = lowest > -20.0 * M_PI / 180.0;
    sensor_lowest_rad = lowest;
    sensor_highest_rad = (p.sensor.type == SensorFovType::Ring ? p.sensor.max_elevation_rad
                                                                : 0.5 * p.sensor.vertical_fov_rad) +
                         p.sensor.mount_pitch_rad;
    for (const map::CellKey& o : map::detail::inflationOffsets(p.vehicle_radius_m + 0.87 * p.map_resolution_m,
                                                               p.map_resolution_m))
      if (o.z < 0) below_offsets.push_back(o);
    // Every cell a sphere of vehicle_radius_m centred anywhere in the
    // centre cell can touch (shellKnown tests the exact distance).
    // With q within half a cell of the centre, the distance to cell o is at
    // least res * max(0, |o_i| - 1) per axis.
    const double lim = p.vehicle_radius_m / p.map_resolution_m;
    const int n = static_cast<int>(std::ceil(lim)) + 1;
    for (int x = -n; x <= n; ++x)
      for (int y = -n; y <= n; ++y)
        for (int z = -n; z <= n; ++z) {
          const double dx = std::max(0, std::abs(x) - 1), dy = std::max(0, std::abs(y) - 1),
                       dz = std::max(0, std::abs(z) - 1);
          if (dx * dx + dy * dy + dz * dz <= lim * lim) sphere_offsets.push_back(map::CellKey(x, y, z));
        }
  }
  stagnation_window_s = p.stagnation_window_s >= 0.0
                            ? p.stagnation_window_s
                            : std::max(40.0, 2.0 * (p.box.max - p.box.min).norm() / p.v_max_mps);
}

map::AStarParams Explorer::Impl::flyParams(const ExplorerParams& p) {
  map::AStarParams a;
  // Cells whose box lies within vehicle + margin of a path cell centre are
  // blocked.
  a.vehicle_radius_m = p.vehicle_radius_m + p.safety_margin_m;
  a.bounds = p.box.inflated(p.map_resolution_m);
  a.max_expansions = p.astar_max_expansions;
  a.heuristic_weight = p.astar_heuristic_weight;
  return a;
}

map::AStarParams Explorer::Impl::matrixParams(const ExplorerParams& p) {
  map::AStarParams a = flyParams(p);
  a.max_expansions = p.matrix_astar_max_expansions;
  // Cost estimates only (the flown path is searched in known-free space):
  // optimistic through unknown space, as FUEL's cost search, which keeps the
  // searches short and the straight-line shortcut frequent.
  a.unknown_is_free = true;
  // pathCost() tests the straight segment itself before searching.
  a.shortcut_straight_line = false;
  return a;
}

trajectory::CollisionValidatorParams Explorer::Impl::gateParams(const ExplorerParams& p) {
  trajectory::CollisionValidatorParams g;
  g.vehicle_radius_m = p.vehicle_radius_m;
  // Keep speed * dt below a third of a cell.
  g.sample_dt_s = std::min(0.02, p.map_resolution_m / (3.0 * p.v_max_mps));
  return g;
}

atsp::AtspParams Explorer::Impl::tspParams(const ExplorerParams& p) {
  // The replanning preset (max_depth 1, 7 trials per node, >= 100): at the
  // queue's size n = n_q + 1 = 13 it found the Held-Karp optimum on 200 of
  // 200 random open tours in 1.3 ms, where Held-Karp itself took 5.5 ms
  // (same run, loaded machine); exact stays for n <= 10 (< 0.5 ms).
  atsp::AtspParams a = atsp::AtspParams::replanning();
  a.exact_max_n = 10;
  a.seed = p.seed;
  a.time_limit_s = p.tsp_time_limit_s;
  return a;
}

bool Explorer::Impl::addScan(const PointCloud& scan) {
  ++scan_stats.scans;
  if (!scan.sensor_pose.position.allFinite()) {
    ++scan_stats.rejected_scans;
    return false;
  }
  map::MapChange ch;
  try {
    ch = grid.integrate(scan);
  } catch (const InvalidArgument&) {
    ++scan_stats.rejected_scans;
    return false;
  }
  scan_stats.points_dropped_nonfinite += ch.points_dropped_nonfinite;
  scan_stats.points_integrated += ch.points_integrated;
  if (ch.empty()) return true;

  if (!ch.newly_occupied.empty()) {
    std::vector<Vec3f> pts;
    pts.reserve(ch.newly_occupied.size());
    for (const Vec3d& c : ch.newly_occupied) pts.push_back(c.cast<float>());
    kd.insert(pts);
    // The reuse log (refreshViewpoints): which cells became occupied when.
    ++map_epoch;
    for (const Vec3d& c : ch.newly_occupied) occupied_log.add(grid.coordToKey(c), map_epoch);
    occupied_log.limit(kOccupiedLogMax);
    gate.addOccupied(ch.newly_occupied);
    noteNewObstacles(ch.newly_occupied, scan.stamp_s);
  }
  if (!ch.newly_freed.empty()) {  // Occupied -> Free only
    std::vector<Vec3f> pts;
    pts.reserve(ch.newly_freed.size());
    for (const Vec3d& c : ch.newly_freed) pts.push_back(c.cast<float>());
    kd.remove(pts);
    gate.removeOccupied(ch.newly_freed);
  }
  fly_planner.invalidate(ch);
  matrix_planner.invalidate(ch);
  Stopwatch sw;
  fe.update(ch);
  if (p.frontier_dead_after_scans > 0) observeFrontier(scan);
  frontier_time_acc += sw.elapsedSeconds();
  return true;
}

void Explorer::Impl::observeFrontier(const PointCloud& scan) {
  const Vec3d o = scan.sensor_pose.position;
  const double yaw = scan.sensor_pose.yaw();
  const double range = std::min(p.frontier_dead_range_m, p.sensor.max_range_m);
  const double r2 = range * range;
  const double min2 = std::max(p.sensor.min_range_m, 2.0 * p.map_resolution_m);
  static constexpr int kFaces[6][3] = {{1, 0, 0}, {-1, 0, 0}, {0, 1, 0}, {0, -1, 0}, {0, 0, 1}, {0, 0, -1}};
  const map::OccupancyGrid::Accessor acc = grid.accessor();
  for (const auto& c : fe.clusters()) {
    if (c.bbox.squaredDistance(o) > r2) continue;
    for (std::size_t i = 0; i < c.keys.size(); ++i) {
      const Vec3d q = c.cellCentre(i);
      const double d2 = (q - o).squaredNorm();
      if (d2 > r2 || d2 < min2 * min2) continue;
      // The FoV test (arithmetic) before the dead test (a hash look-up, a
      // cache miss or two: it was most of this loop's time); both are pure,
      // so the order does not change the outcome.
      if (!sensor_model.inView(o, yaw, q)) continue;
      if (isDead(c.keys[i])) continue;
      if (!p.frontier_dead_unknown_side) {
        // A ray to a cell hugging a surface clips the surface cells next to
        // it at grazing angles; only an obstacle well before the cell occludes.
        const auto hit = grid.castRay(o, q, /*unknown_blocks=*/false);
        if (hit.blocked && (hit.point - q).norm() > 1.5 * p.map_resolution_m) continue;
      } else {
        // What must be in view is the cell's unknown side, not the cell: the
        // unknown face neighbour the ray through the cell enters (the one
        // facing most away from the sensor). Seen through a doorway at an
        // angle, the frontier at the edge of the lit wedge is itself in view,
        // but the room behind it is hidden by the door jamb (the first
        // branch counts such scans, and the room's frontier dies as the
        // vehicle flies past the door).
        const map::CellKey& k = c.keys[i];
        map::CellKey u;
        double best = -std::numeric_limits<double>::infinity();
        for (const auto& f : kFaces) {
          const map::CellKey n(k.x + f[0], k.y + f[1], k.z + f[2]);
          if (acc.state(n) != map::CellState::Unknown) continue;
          const double along = f[0] * (q.x() - o.x()) + f[1] * (q.y() - o.y()) + f[2] * (q.z() - o.z());
          if (along > best) {
            best = along;
            u = n;
          }
        }
        if (!(best > -std::numeric_limits<double>::infinity())) continue;  // no longer frontier
        const Vec3d uc = grid.keyToCoord(u);
        if (!sensor_model.inView(o, yaw, uc)) continue;
        // A ray hugging a surface clips the surface cells next to it at
        // grazing angles; only an obstacle well before the unknown cell (more
        // than the frontier cell and a half beyond it) occludes.
        const auto hit = grid.castRay(o, uc, /*unknown_blocks=*/false);
        if (hit.blocked && (hit.point - uc).norm() > 2.5 * p.map_resolution_m) continue;
      }
      std::uint16_t& n = seenCount(c.keys[i]);
      if (++n >= p.frontier_dead_after_scans) {
        ++dead_cells;
        newly_dead.push_back(c.keys[i]);
      }
    }
  }
}

void Explorer::Impl::noteNewObstacles(const std::vector<Vec3d>& cells, double stamp_s) {
  if (!has_traj || traj_blocked || traj_samples.empty()) return;
  const double t_now = stamp_s - current.start_time_s;
  // Clearance the trajectory was planned with: a new cell closer than this
  // to a future sample means the plan no longer holds.
  const double r = p.vehicle_radius_m + 0.87 * p.map_resolution_m;
  const double r2 = r * r;
  for (const Vec3d& c : cells) {
    if (traj_bbox.squaredDistance(c) > r2) continue;
    for (std::size_t i = 0; i < traj_samples.size(); ++i) {
      if (traj_sample_t[i] + 0.1 < t_now) continue;
      if ((traj_samples[i] - c).squaredNorm() <= r2) {
        traj_blocked = true;
        return;
      }
    }
  }
}

void Explorer::Impl::adoptTrajectory(const PlanResult& r) {
  current = r;
  has_traj = r.hasTrajectory();
  target_closest_m = std::numeric_limits<double>::infinity();
  traj_blocked = false;
  traj_samples.clear();
  traj_sample_t.clear();
  traj_bbox = Aabb();
  if (!has_traj) return;
  const double dt = 0.05;
  const double T = r.trajectory.duration();
  for (double t = 0.0;; t += dt) {
    const double tt = std::min(t, T);
    const Vec3d q = r.trajectory.position(tt);
    traj_samples.push_back(q);
    traj_sample_t.push_back(tt);
    traj_bbox.expand(q);
    if (tt >= T) break;
  }
  target_keys.clear();
  if (!r.tour.empty() && r.status == PlanStatus::Exploring) {
    target_position = r.tour.front().position;
    for (const Vec3d& c : r.tour.front().covered_cells) {
      map::CellKey k;
      if (grid.coordToKeyChecked(c, k)) target_keys.push_back(k);
    }
  }
}

bool Explorer::Impl::needsReplan(const VehicleState& state, double t_s) {
  if (!has_traj) return true;
  if (traj_blocked) return true;
  if (state.position.allFinite())
    target_closest_m = std::min(target_closest_m, (state.position - target_position).norm());
  const double tau = t_s - current.start_time_s;
  const double T = current.trajectory.duration();
  if (!(tau >= 0.0)) return true;
  if (tau >= T) return true;  // arrived (or the horizon point was reached)
  // Receding horizon: replan before the end, so that the vehicle flies on
  // instead of stopping at the horizon point (or at a viewpoint whose cells
  // it has seen on the way there).
  if (T - tau < p.replan_remaining_s) return true;
  // Drifted far from the reference (tracking failure, external push).
  if (state.position.allFinite() && (state.position - current.trajectory.position(tau)).norm() > 1.0) return true;
  // The target was seen on the way: most of its cells are no longer frontier.
  if (!target_keys.empty()) {
    std::size_t still = 0;
    for (const map::CellKey& k : target_keys) still += fe.isFrontier(k) ? 1 : 0;
    if (static_cast<double>(still) < p.replan_target_covered_fraction * static_cast<double>(target_keys.size()))
      return true;
  }
  // A plan with a fresh FCL check of the rest of the trajectory: cells the
  // grid test above could miss (e.g. near the sampling of the check).
  if (gate.firstCollisionTime(current.trajectory, std::max(0.0, tau))) {
    traj_blocked = true;
    return true;
  }
  return false;
}

// ---------------------------------------------------------------- Explorer

Explorer::Explorer(const ExplorerParams& params) : impl_(std::make_unique<Impl>(params)) {}
Explorer::~Explorer() = default;
Explorer::Explorer(Explorer&&) noexcept = default;
Explorer& Explorer::operator=(Explorer&&) noexcept = default;

const ExplorerParams& Explorer::params() const { return impl_->p; }
bool Explorer::addScan(const PointCloud& scan) { return impl_->addScan(scan); }
PlanResult Explorer::plan(const VehicleState& state) { return impl_->plan(state); }
bool Explorer::needsReplan(const VehicleState& state, double t_s) { return impl_->needsReplan(state, t_s); }
void Explorer::resetTrajectory() {
  impl_->has_traj = false;
  impl_->traj_blocked = false;
}
const map::OccupancyGrid& Explorer::grid() const { return impl_->grid; }
const kdtree::IkdTree<Vec3f>& Explorer::obstacles() const { return impl_->kd; }
const std::vector<frontier::FrontierCluster>& Explorer::clusters() const { return impl_->fe.clusters(); }
const std::vector<viewpoint::Viewpoint>& Explorer::viewpoints() const { return impl_->viewpoints; }
std::vector<trajectory::Sphere> Explorer::spheres() const {
  std::vector<trajectory::Sphere> out;
  out.reserve(impl_->viewpoints.size());
  for (const auto& v : impl_->viewpoints) out.push_back(trajectory::Sphere{v.sphere_center, v.sphere_radius_m});
  return out;
}
const PlanResult& Explorer::lastPlan() const { return impl_->current; }
bool Explorer::isKnown(const Vec3d& p) const { return impl_->grid.state(p) != map::CellState::Unknown; }
bool Explorer::isUnobservableFrontier(const Vec3d& p) const {
  map::CellKey k;
  if (impl_->p.frontier_dead_after_scans == 0 || !impl_->grid.coordToKeyChecked(p, k)) return false;
  return impl_->isDead(k);
}
const Explorer::ScanStats& Explorer::scanStats() const { return impl_->scan_stats; }

}  // namespace explorer
}  // namespace bubble
