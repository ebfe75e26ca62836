// Region-level viewpoint reuse (SphereViewpointGenerator::reuse, the
// explorer's refreshViewpoints) vs none, on the SAME map states: a recorded
// bubble_sim trajectory (trajectory.csv: t_s,x,y,z,yaw) is replayed open loop
// through two Bubble explorers in one process — both get the same LiDAR scans
// (the simulator's scene and sensor, seed 1) and plan at the same states,
// alternating, one with reuse_min_live_fraction = 0.5 (the default), one
// with 0 (off). The
// closed loop cannot compare them: the two planners fly different paths, and
// the planner's cost grows with the explored extent.
//
//   BUBBLE_REPLAY_TRAJ=DIR/trajectory.csv [BUBBLE_REPLAY_SCENE=forest]
//   [BUBBLE_REPLAY_SENSOR=mid360] [BUBBLE_REPLAY_T=300] [BUBBLE_REPLAY_PLAN_EVERY=6]
//   [BUBBLE_REPLAY_NO_RETURN=45] [BUBBLE_REPLAY_MODE=reuse|skip]
//   build/benchmarks/viewpoint/bench_reuse_replay
// (skip: cast_plan_cpu_ms / skip_plan_cpu_ms, plans whose viewpoints or
// tour differ: must be 0.)
//
// Counters: thread-CPU of plan() per call [ms] (mean) off and on and their
// ratio, the mean viewpoint count, Exploring plans. Reports an error without
// BUBBLE_REPLAY_TRAJ.
#include <benchmark/benchmark.h>
#include <time.h>

#include <cstdlib>
#include <fstream>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include "bubble/explorer/explorer.hpp"
#include "bubble/sim/lidar.hpp"
#include "bubble/sim/scene.hpp"
#include "bubble/sim/vehicle.hpp"

namespace {

double threadCpuS() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

const char* env(const char* n, const char* d) {
  const char* v = std::getenv(n);
  return v ? v : d;
}

struct Row {
  double t, x, y, z, yaw;
};

void BM_ReuseReplay(benchmark::State& state) {
  const char* traj = std::getenv("BUBBLE_REPLAY_TRAJ");
  if (!traj) {
    state.SkipWithError("set BUBBLE_REPLAY_TRAJ to a bubble_sim trajectory.csv");
    return;
  }
  std::vector<Row> rows;
  {
    std::ifstream in(traj);
    std::string line;
    std::getline(in, line);
    while (std::getline(in, line)) {
      Row r{};
      if (std::sscanf(line.c_str(), "%lf,%lf,%lf,%lf,%lf", &r.t, &r.x, &r.y, &r.z, &r.yaw) == 5) rows.push_back(r);
    }
  }
  const double t_max = std::atof(env("BUBBLE_REPLAY_T", "300"));
  const int every = std::atoi(env("BUBBLE_REPLAY_PLAN_EVERY", "6"));
  const std::string scene_name = env("BUBBLE_REPLAY_SCENE", "forest");
  const std::string sensor = env("BUBBLE_REPLAY_SENSOR", "mid360");
  const bubble::sim::Scene scene = bubble::sim::makeScene(scene_name, 1);
  bubble::sim::LidarParams lp =
      sensor == "avia" ? bubble::sim::LidarParams::livoxAvia() : bubble::sim::LidarParams::livoxMid360();
  lp.seed = 1;
  lp.no_return_range_m = std::atof(env("BUBBLE_REPLAY_NO_RETURN", "0"));  // bubble_sim --no-return-range
  const bubble::sim::LidarModel lidar(lp);
  const bubble::sim::VehicleParams vehicle;
  // As bubble_sim's makeAgent sets them.
  bubble::explorer::ExplorerParams p;
  p.box = scene.exploration_box;
  p.strategy = bubble::explorer::Strategy::Bubble;
  p.sensor = lp.fov;
  p.vehicle_radius_m = vehicle.radius_m;
  p.v_max_mps = 2.5;
  p.a_max_mps2 = 0.8 * vehicle.a_max_mps2;
  p.yaw_rate_max_rps = 0.9 * vehicle.yaw_rate_max_rps;
  p.seed = 1;
  // BUBBLE_REPLAY_MODE=skip: both explorers reuse; [0] re-casts every ray
  // (SphereViewpointParams::reuse_skip_unchanged = false), [1] skips those
  // no newly occupied cell can lie on; every plan's viewpoints and tour are
  // compared (they must be the same; the ATSP on its trial budget).
  const bool skip_mode = std::string(env("BUBBLE_REPLAY_MODE", "reuse")) == "skip";
  for (auto _ : state) {
    // [0]: reuse off (the old behaviour), [1]: on (the default 0.5); the
    // plan() calls alternate, so both see the same load.
    std::unique_ptr<bubble::explorer::Explorer> ex[2];
    for (int m = 0; m < 2; ++m) {
      bubble::explorer::ExplorerParams q = p;
      if (skip_mode) {
        q.sphere.reuse_skip_unchanged = m == 1;
        // The ATSP ends on its trial budget, not on the clock: the tours
        // do not depend on the load (as bubble_sim --param tsp_time_limit_s=1000).
        q.tsp_time_limit_s = 1000.0;
      } else {
        q.sphere.reuse_min_live_fraction = m == 0 ? 0.0 : 0.5;
      }
      ex[m] = std::make_unique<bubble::explorer::Explorer>(q);
    }
    std::size_t differing = 0, tours_differing = 0;
    double cpu[2] = {0, 0}, vps[2] = {0, 0};
    std::size_t plans = 0, exploring[2] = {0, 0};
    for (std::size_t i = 0; i < rows.size() && rows[i].t <= t_max + 1e-9; ++i) {
      const Row& r = rows[i];
      const bubble::Vec3d pos(r.x, r.y, r.z);
      bubble::PointCloud pc;
      lidar.scan(scene.occupancy, lidar.sensorPose(pos, r.yaw), r.t, pc);
      for (auto& e : ex) e->addScan(pc);
      if (i == 0 || i % static_cast<std::size_t>(every) != 0) continue;
      bubble::VehicleState s;
      s.position = pos;
      s.velocity = (pos - bubble::Vec3d(rows[i - 1].x, rows[i - 1].y, rows[i - 1].z)) / (r.t - rows[i - 1].t);
      s.yaw_rad = r.yaw;
      s.stamp_s = r.t;
      ++plans;
      std::vector<bubble::Vec3d> held[2], targets[2];
      for (int k = 0; k < 2; ++k) {
        const int m = static_cast<int>((plans + static_cast<std::size_t>(k)) % 2);  // alternate who goes first
        const double c0 = threadCpuS();
        const auto res = ex[m]->plan(s);
        cpu[m] += threadCpuS() - c0;
        exploring[m] += res.status == bubble::explorer::PlanStatus::Exploring ? 1 : 0;
        vps[m] += static_cast<double>(ex[m]->viewpoints().size());
        for (const auto& v : ex[m]->viewpoints()) held[m].push_back(v.position);
        for (const auto& v : res.tour) targets[m].push_back(v.position);
      }
      differing += held[0] != held[1] ? 1 : 0;
      tours_differing += targets[0] != targets[1] ? 1 : 0;
    }
    const double n = plans ? static_cast<double>(plans) : 1.0;
    if (skip_mode) {
      // [0] casts every ray, [1] skips the unchanged ones: the same plans.
      state.counters["cast_plan_cpu_ms"] = 1e3 * cpu[0] / n;
      state.counters["skip_plan_cpu_ms"] = 1e3 * cpu[1] / n;
      state.counters["skip_over_cast"] = cpu[0] > 0 ? cpu[1] / cpu[0] : 0.0;
      state.counters["plans_differing"] = static_cast<double>(differing);
      state.counters["tours_differing"] = static_cast<double>(tours_differing);
      state.counters["viewpoints"] = vps[1] / n;
      state.counters["plans"] = static_cast<double>(plans);
      if (differing + tours_differing > 0) state.SkipWithError("skipping rays changed a plan");
      continue;
    }
    state.counters["off_plan_cpu_ms"] = 1e3 * cpu[0] / n;
    state.counters["on_plan_cpu_ms"] = 1e3 * cpu[1] / n;
    state.counters["on_over_off"] = cpu[0] > 0 ? cpu[1] / cpu[0] : 0.0;
    state.counters["off_viewpoints"] = vps[0] / n;
    state.counters["on_viewpoints"] = vps[1] / n;
    state.counters["plans"] = static_cast<double>(plans);
    state.counters["off_exploring"] = static_cast<double>(exploring[0]);
    state.counters["on_exploring"] = static_cast<double>(exploring[1]);
  }
}
BENCHMARK(BM_ReuseReplay)->Iterations(1)->Unit(benchmark::kSecond);

}  // namespace

BENCHMARK_MAIN();
