// bubble::sim — closed-loop exploration runs and their metrics.
//
// runClosedLoop() advances simulated time in fixed vehicle steps; every
// 1 / scan_rate_hz it takes a LiDAR scan from the vehicle's pose and hands it
// to the agent, then asks needsReplan() (and replans at least every
// replan_interval_s while exploring). plan() is timed on the wall clock; the
// simulated clock does not advance while the agent thinks (the vehicle keeps
// flying its previous reference in the paper's setup, which this models as
// an instantaneous switch; planner cost is reported separately). The run
// stops when the agent reports Finished or Failed, on the time limit, on a
// collision of the vehicle sphere with the ground truth, or when the progress
// callback returns false.
//
// Coverage = |{c in explorable set : agent.isKnown(c)}| / |explorable set|.
// During the run it is estimated every coverage_interval_s on a fixed seeded
// subsample of coverage_sample_size cells (cells once known are assumed to
// stay known, so only the not-yet-known ones are re-queried); at the end it
// is computed exactly over the whole set. explored_volume_m3 = coverage x
// explorable_volume_m3.
//
//   bubble::sim::RunParams rp;  rp.time_limit_s = 300;
//   auto r = bubble::sim::runClosedLoop(scene, lidar, agent, rp);
//   if (r.finished) report(r.completion_time_s);   // the caller logs; the library never prints
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <utility>
#include <vector>

#include "bubble/sim/agent.hpp"
#include "bubble/sim/lidar.hpp"
#include "bubble/sim/scene.hpp"
#include "bubble/sim/vehicle.hpp"

namespace bubble {
namespace sim {

enum class RunStatus {
  Finished,     ///< the agent reported Finished
  TimeLimit,    ///< time_limit_s reached
  Collided,     ///< the vehicle touched an obstacle (run failed)
  AgentFailed,  ///< the agent reported Failed
  Cancelled,    ///< the progress callback asked to stop
};
const char* toString(RunStatus s);

/// Periodic view of a running simulation (for progress bars).
struct RunProgress {
  double t_s = 0.0;
  double time_limit_s = 0.0;
  double coverage = 0.0;      ///< subsample estimate
  double distance_m = 0.0;
  std::size_t replans = 0;
  double wall_time_s = 0.0;
};

struct RunParams {
  double scan_rate_hz = 10.0;        ///< LiDAR scans per simulated second. (0, 100]
  double replan_interval_s = 1.0;    ///< replan at least this often while exploring; 0 = only on request
  double no_plan_retry_s = 0.5;      ///< after NoPlan, ask again after this long. > 0
  double time_limit_s = 1200.0;      ///< the paper's budget. > 0
  VehicleParams vehicle;             ///< v_max, a_max, radius, tracking model
  std::uint64_t seed = 1;            ///< coverage subsample (LiDAR noise has its own LidarParams.seed)
  double timeline_interval_s = 1.0;  ///< one TimelineSample per interval. > 0
  double coverage_interval_s = 1.0;  ///< subsample coverage evaluation rate. > 0
  std::size_t coverage_sample_size = 20000;  ///< >= 1
  bool exact_final_coverage = true;  ///< evaluate every explorable cell at the end
  double trajectory_interval_s = 0.1;  ///< one TrajectorySample per interval. > 0
  double progress_interval_s = 1.0;    ///< simulated seconds between progress calls. > 0
  /// Called every progress_interval_s of simulated time; return false to stop.
  std::function<bool(const RunProgress&)> progress;
  void validate() const;
};

struct TimelineSample {
  double t_s = 0.0;
  double explored_volume_m3 = 0.0;
  double coverage = 0.0;
  double distance_m = 0.0;
  /// Wall-clock time spent in plan() since the previous sample [s].
  double planner_time_s = 0.0;
};

struct TrajectorySample {
  double t_s = 0.0;
  Vec3d position = Vec3d::Zero();
  double yaw_rad = 0.0;
  double speed_mps = 0.0;
};

/// mean / max / 99th percentile (nearest rank) of a set of durations [s].
struct TimeStats {
  std::size_t count = 0;
  double mean_s = 0.0, max_s = 0.0, p99_s = 0.0, total_s = 0.0;
  static TimeStats of(std::vector<double> samples);
};

struct RunResult {
  RunStatus status = RunStatus::TimeLimit;
  bool finished = false;               ///< status == Finished
  bool collided = false;               ///< status == Collided
  double completion_time_s = 0.0;      ///< simulated time when the run ended
  double flight_distance_m = 0.0;
  double coverage = 0.0;               ///< exact (or the last estimate when exact_final_coverage is off)
  double explored_volume_m3 = 0.0;
  double explorable_volume_m3 = 0.0;
  TimeStats planner_time;              ///< per plan() call, wall clock
  /// Per plan() call, CPU time of the calling thread: on a shared machine
  /// the measure that other processes do not inflate (plan() runs on the
  /// caller's thread; equal to the wall clock on an idle machine).
  TimeStats planner_cpu_time;
  /// Per-stage statistics from ExplorationAgent::lastPlanTimings(), in first-seen order.
  std::vector<std::pair<std::string, TimeStats>> stage_times;
  std::size_t plan_calls = 0;
  std::size_t replans = 0;             ///< plan() calls that returned a new reference
  std::size_t no_plan_count = 0;
  std::size_t scans = 0;
  std::size_t collisions = 0;          ///< 0 or 1 (a collision ends the run)
  Vec3d collision_position = Vec3d::Constant(std::numeric_limits<double>::quiet_NaN());
  /// Centre of the ground-truth cell the vehicle touched (nearest one), and
  /// whether the agent's map knew that cell (free or occupied) at that time:
  /// "unknown" means an obstacle the agent never saw.
  Vec3d collision_obstacle = Vec3d::Constant(std::numeric_limits<double>::quiet_NaN());
  bool collision_obstacle_known = false;
  std::size_t limit_violations = 0;    ///< reference samples beyond v_max / a_max
  double max_speed_mps = 0.0;
  double wall_time_s = 0.0;            ///< whole run
  /// CPU time of the calling thread over the run: on a shared machine the
  /// honest measure of "faster than real time on one core".
  double cpu_time_s = 0.0;
  double sim_overhead_s = 0.0;         ///< wall time in LiDAR + vehicle + coverage (not the agent)
  double agent_scan_time_s = 0.0;      ///< wall time in addScan()
  std::vector<TimelineSample> timeline;
  std::vector<TrajectorySample> trajectory;
};

/// Runs one closed-loop exploration. Throws InvalidArgument for bad params.
/// Exceptions thrown by the agent propagate.
RunResult runClosedLoop(const Scene& scene, const LidarModel& lidar, ExplorationAgent& agent,
                        const RunParams& params = {});

/// Exact coverage of `agent`'s map over the scene's explorable set.
double exactCoverage(const Scene& scene, const ExplorationAgent& agent);

}  // namespace sim
}  // namespace bubble
