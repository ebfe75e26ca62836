#include "bubble/sim/runner.hpp"

#include <algorithm>
#include <cmath>
#include <ctime>

#include "bubble/core/error.hpp"
#include "bubble/core/timing.hpp"
#include "bubble/sim/detail/rng.hpp"

namespace bubble {
namespace sim {
namespace {
double threadCpuSeconds() {
  timespec ts{};
  if (clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts) != 0) return 0.0;
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}
}  // namespace

const char* toString(RunStatus s) {
  switch (s) {
    case RunStatus::Finished: return "finished";
    case RunStatus::TimeLimit: return "time_limit";
    case RunStatus::Collided: return "collided";
    case RunStatus::AgentFailed: return "agent_failed";
    case RunStatus::Cancelled: return "cancelled";
  }
  return "unknown";
}

void RunParams::validate() const {
  BUBBLE_CHECK_PARAM(std::isfinite(scan_rate_hz) && scan_rate_hz > 0.0 && scan_rate_hz <= 100.0,
                     "RunParams.scan_rate_hz", scan_rate_hz);
  BUBBLE_CHECK_PARAM(std::isfinite(replan_interval_s) && replan_interval_s >= 0.0, "RunParams.replan_interval_s",
                     replan_interval_s);
  BUBBLE_CHECK_PARAM(std::isfinite(no_plan_retry_s) && no_plan_retry_s > 0.0, "RunParams.no_plan_retry_s",
                     no_plan_retry_s);
  BUBBLE_CHECK_PARAM(std::isfinite(time_limit_s) && time_limit_s > 0.0, "RunParams.time_limit_s", time_limit_s);
  BUBBLE_CHECK_PARAM(std::isfinite(timeline_interval_s) && timeline_interval_s > 0.0,
                     "RunParams.timeline_interval_s", timeline_interval_s);
  BUBBLE_CHECK_PARAM(std::isfinite(coverage_interval_s) && coverage_interval_s > 0.0,
                     "RunParams.coverage_interval_s", coverage_interval_s);
  BUBBLE_CHECK_PARAM(coverage_sample_size >= 1, "RunParams.coverage_sample_size", coverage_sample_size);
  BUBBLE_CHECK_PARAM(std::isfinite(trajectory_interval_s) && trajectory_interval_s > 0.0,
                     "RunParams.trajectory_interval_s", trajectory_interval_s);
  BUBBLE_CHECK_PARAM(std::isfinite(progress_interval_s) && progress_interval_s > 0.0,
                     "RunParams.progress_interval_s", progress_interval_s);
  vehicle.validate();
  BUBBLE_CHECK_PARAM(vehicle.dt_s <= 1.0 / scan_rate_hz, "RunParams.vehicle.dt_s", vehicle.dt_s);
}

TimeStats TimeStats::of(std::vector<double> v) {
  TimeStats s;
  s.count = v.size();
  if (v.empty()) return s;
  std::sort(v.begin(), v.end());
  for (double x : v) s.total_s += x;
  s.mean_s = s.total_s / static_cast<double>(v.size());
  s.max_s = v.back();
  // Nearest-rank percentile: the smallest value with >= 99 % at or below it.
  const std::size_t rank = static_cast<std::size_t>(std::ceil(0.99 * static_cast<double>(v.size())));
  s.p99_s = v[std::min(v.size() - 1, rank == 0 ? 0 : rank - 1)];
  return s;
}

double exactCoverage(const Scene& scene, const ExplorationAgent& agent) {
  const ExplorableSet& e = scene.explorable;
  if (e.count() == 0) return 0.0;
  std::size_t known = 0;
  e.forEach([&](const Vec3i& k) {
    if (agent.isKnown(e.centre(k))) ++known;
  });
  return static_cast<double>(known) / static_cast<double>(e.count());
}

RunResult runClosedLoop(const Scene& scene, const LidarModel& lidar, ExplorationAgent& agent,
                        const RunParams& rp) {
  rp.validate();
  if (scene.explorable.count() == 0)
    ::bubble::detail::throwInvalidArgumentMessage("runClosedLoop: scene '" + scene.name +
                                                  "' has an empty explorable set (call Scene::finalize())");
  const Stopwatch run_watch;
  const double cpu0 = threadCpuSeconds();
  RunResult r;
  r.explorable_volume_m3 = scene.explorable.volume();

  Vehicle vehicle(rp.vehicle, scene.startState());
  const double scan_dt = 1.0 / rp.scan_rate_hz;
  // Integer step counts keep the schedule exact over long runs.
  const long long steps_per_scan = std::max(1LL, static_cast<long long>(std::llround(scan_dt / rp.vehicle.dt_s)));
  const double dt = scan_dt / static_cast<double>(steps_per_scan);
  const long long max_scans = static_cast<long long>(std::floor(rp.time_limit_s * rp.scan_rate_hz + 1e-9));

  // Coverage subsample: cells not yet known.
  std::vector<Vec3d> pending = scene.explorable.sample(rp.coverage_sample_size, detail::mixSeed(rp.seed, 17));
  const std::size_t sample_total = std::max<std::size_t>(1, pending.size());
  std::size_t sample_known = 0;
  double sim_overhead = 0.0;
  auto updateCoverage = [&]() {
    Stopwatch w;
    for (std::size_t i = 0; i < pending.size();) {
      if (agent.isKnown(pending[i])) {
        pending[i] = pending.back();
        pending.pop_back();
        ++sample_known;
      } else {
        ++i;
      }
    }
    sim_overhead += w.elapsedSeconds();
    return static_cast<double>(sample_known) / static_cast<double>(sample_total);
  };

  std::vector<double> plan_times, plan_cpu_times;
  std::vector<std::pair<std::string, std::vector<double>>> stage_samples;
  double planner_since_sample = 0.0;
  double coverage = 0.0;
  double next_replan_s = 0.0;  // plan at the first scan
  bool want_plan = true;
  PointCloud cloud;

  auto doPlan = [&](double t) -> bool {  // returns false when the run must stop
    VehicleState st = vehicle.state();
    st.stamp_s = t;
    Stopwatch w;
    const double c0 = threadCpuSeconds();
    AgentCommand cmd = agent.plan(st);
    const double el = w.elapsedSeconds();
    plan_cpu_times.push_back(threadCpuSeconds() - c0);
    plan_times.push_back(el);
    planner_since_sample += el;
    ++r.plan_calls;
    const StageTimings stages = agent.lastPlanTimings();
    for (const auto& e : stages.entries()) {
      auto it = std::find_if(stage_samples.begin(), stage_samples.end(),
                             [&](const auto& s) { return s.first == e.first; });
      if (it == stage_samples.end()) {
        stage_samples.emplace_back(e.first, std::vector<double>{});
        it = stage_samples.end() - 1;
      }
      it->second.push_back(e.second);
    }
    switch (cmd.status) {
      case AgentStatus::Finished:
        r.status = RunStatus::Finished;
        return false;
      case AgentStatus::Failed:
        r.status = RunStatus::AgentFailed;
        return false;
      case AgentStatus::NoPlan:
        ++r.no_plan_count;
        next_replan_s = t + rp.no_plan_retry_s;
        return true;
      case AgentStatus::Exploring:
        if (!cmd.reference.empty()) {
          vehicle.setReference(cmd.reference);
          ++r.replans;
        }
        next_replan_s = rp.replan_interval_s > 0.0 ? t + rp.replan_interval_s : 1e300;
        return true;
    }
    return true;
  };

  double next_timeline_s = 0.0, next_traj_s = 0.0, next_progress_s = rp.progress_interval_s,
         next_coverage_s = 0.0;
  bool running = true;
  r.status = RunStatus::TimeLimit;
  for (long long k = 0; running; ++k) {
    const double t = static_cast<double>(k) * scan_dt;
    // 1) Scan from the current pose.
    {
      Stopwatch w;
      const VehicleState& vs = vehicle.state();
      lidar.scan(scene.occupancy, lidar.sensorPose(vs.position, vs.yaw_rad), t, cloud);
      sim_overhead += w.elapsedSeconds();
      Stopwatch wa;
      agent.addScan(cloud);
      r.agent_scan_time_s += wa.elapsedSeconds();
      ++r.scans;
    }
    // 2) Bookkeeping at this instant.
    if (t + 1e-9 >= next_coverage_s) {
      coverage = updateCoverage();
      next_coverage_s += rp.coverage_interval_s;
    }
    if (t + 1e-9 >= next_timeline_s) {
      r.timeline.push_back({t, coverage * r.explorable_volume_m3, coverage, r.flight_distance_m, planner_since_sample});
      planner_since_sample = 0.0;
      next_timeline_s += rp.timeline_interval_s;
    }
    if (t + 1e-9 >= next_traj_s) {
      const VehicleState& vs = vehicle.state();
      r.trajectory.push_back({t, vs.position, vs.yaw_rad, vs.velocity.norm()});
      next_traj_s += rp.trajectory_interval_s;
    }
    if (rp.progress && t + 1e-9 >= next_progress_s) {
      next_progress_s += rp.progress_interval_s;
      RunProgress pr{t, rp.time_limit_s, coverage, r.flight_distance_m, r.replans, run_watch.elapsedSeconds()};
      if (!rp.progress(pr)) {
        r.status = RunStatus::Cancelled;
        r.completion_time_s = t;
        break;
      }
    }
    if (k >= max_scans) {
      r.status = RunStatus::TimeLimit;
      r.completion_time_s = t;
      break;
    }
    // 3) Plan when asked, periodically, or when the reference has run out.
    {
      VehicleState st = vehicle.state();
      st.stamp_s = t;
      want_plan = agent.needsReplan(st, t) || t + 1e-9 >= next_replan_s;
      if (want_plan && !doPlan(t)) {
        r.completion_time_s = t;
        break;
      }
    }
    // 4) Fly until the next scan, checking contact every step.
    Stopwatch w;
    for (long long s = 0; s < steps_per_scan; ++s) {
      r.flight_distance_m += vehicle.step(dt);
      const VehicleState& vs = vehicle.state();
      r.max_speed_mps = std::max(r.max_speed_mps, vs.velocity.norm());
      if (scene.occupancy.sphereCollides(vs.position, rp.vehicle.radius_m)) {
        r.status = RunStatus::Collided;
        r.collisions = 1;
        r.collision_position = vs.position;
        {
          // The nearest ground-truth cell within the vehicle sphere.
          const double res = scene.occupancy.resolution();
          const int n = static_cast<int>(std::ceil(rp.vehicle.radius_m / res)) + 1;
          Vec3i c;
          double best = std::numeric_limits<double>::infinity();
          if (scene.occupancy.keyOf(vs.position, c))
            for (int dz = -n; dz <= n; ++dz)
              for (int dy = -n; dy <= n; ++dy)
                for (int dx = -n; dx <= n; ++dx) {
                  const Vec3i k = c + Vec3i(dx, dy, dz);
                  if (!scene.occupancy.inside(k) || !scene.occupancy.isOccupied(k)) continue;
                  const Vec3d q = scene.occupancy.centre(k);
                  const double d = (q - vs.position).squaredNorm();
                  if (d < best) {
                    best = d;
                    r.collision_obstacle = q;
                  }
                }
          if (best < std::numeric_limits<double>::infinity())
            r.collision_obstacle_known = agent.isKnown(r.collision_obstacle);
        }
        r.completion_time_s = vs.stamp_s;
        running = false;
        break;
      }
    }
    sim_overhead += w.elapsedSeconds();
  }

  // Final coverage and last samples.
  {
    Stopwatch w;
    coverage = rp.exact_final_coverage ? exactCoverage(scene, agent) : updateCoverage();
    sim_overhead += w.elapsedSeconds();
  }
  const VehicleState& vs = vehicle.state();
  r.timeline.push_back({r.completion_time_s, coverage * r.explorable_volume_m3, coverage, r.flight_distance_m,
                        planner_since_sample});
  r.trajectory.push_back({r.completion_time_s, vs.position, vs.yaw_rad, vs.velocity.norm()});
  r.coverage = coverage;
  r.explored_volume_m3 = coverage * r.explorable_volume_m3;
  r.finished = r.status == RunStatus::Finished;
  r.collided = r.status == RunStatus::Collided;
  r.planner_time = TimeStats::of(plan_times);
  r.planner_cpu_time = TimeStats::of(plan_cpu_times);
  for (auto& s : stage_samples) r.stage_times.emplace_back(s.first, TimeStats::of(std::move(s.second)));
  r.limit_violations = vehicle.limitViolations();
  r.sim_overhead_s = sim_overhead;
  r.wall_time_s = run_watch.elapsedSeconds();
  r.cpu_time_s = threadCpuSeconds() - cpu0;
  return r;
}

}  // namespace sim
}  // namespace bubble
