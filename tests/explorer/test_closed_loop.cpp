// End-to-end: every strategy explores small simulated scenes to completion
// (coverage >= 95 %, no collision) through the same adapter bubble_sim uses.
#include <gtest/gtest.h>

#include <cstdio>
#include <cstdlib>

#include "bubble/explorer/explorer.hpp"
#include "bubble/sim/runner.hpp"
#include "explorer_sim_agent.hpp"
#include "scenes.hpp"

using namespace bubble;
using bubble::explorer::Strategy;

namespace {

struct Outcome {
  sim::RunResult run;
};

sim::RunResult runStrategy(const sim::Scene& scene, Strategy strategy, double time_limit_s) {
  explorer::ExplorerParams p = test_scenes::explorerParamsFor(scene);
  p.strategy = strategy;
  bubble_examples::ExplorerSimAgent agent(p);
  sim::RunParams rp;
  rp.time_limit_s = time_limit_s;
  rp.vehicle.radius_m = 0.25;
  rp.coverage_sample_size = 5000;
  if (std::getenv("BUBBLE_TEST_VERBOSE")) {
    rp.progress = [](const sim::RunProgress& pr) {
      std::printf("  t %.0f s cov %.3f dist %.1f replans %zu wall %.1f s\n", pr.t_s, pr.coverage, pr.distance_m,
                  pr.replans, pr.wall_time_s);
      std::fflush(stdout);
      return true;
    };
  }
  const sim::LidarModel lidar = test_scenes::testLidar();
  sim::RunResult r = sim::runClosedLoop(scene, lidar, agent, rp);
  std::printf("[%s/%s] status %s, coverage %.3f, t %.1f s, distance %.1f m, plans %zu, planner mean %.2f ms max %.2f ms\n",
              scene.name.c_str(), explorer::toString(strategy), sim::toString(r.status), r.coverage,
              r.completion_time_s, r.flight_distance_m, r.plan_calls, 1e3 * r.planner_time.mean_s,
              1e3 * r.planner_time.max_s);
  std::printf("    wall %.1f s: addScan %.1f s, plan %.1f s, sim %.1f s, scans %zu\n", r.wall_time_s,
              r.agent_scan_time_s, r.planner_time.total_s, r.sim_overhead_s, r.scans);
  for (const auto& st : r.stage_times)
    std::printf("    %-12s mean %.3f ms  max %.3f ms\n", st.first.c_str(), 1e3 * st.second.mean_s, 1e3 * st.second.max_s);
  if (std::getenv("BUBBLE_TEST_VERBOSE")) {
    for (const auto& c : agent.explorer().clusters()) {
      std::size_t unknown_explorable = 0;
      std::printf("  cluster %llu: %zu cells, centroid %.2f %.2f %.2f, extent %.2f\n", (unsigned long long)c.id,
                  c.size(), c.centroid.x(), c.centroid.y(), c.centroid.z(), c.extent_m);
      (void)unknown_explorable;
    }
  }
  return r;
}

}  // namespace

class ClosedLoop : public ::testing::TestWithParam<Strategy> {};

TEST_P(ClosedLoop, SmallPillarsToCompletion) {
  const sim::Scene scene = test_scenes::smallPillars();
  const char* tl = std::getenv("BUBBLE_TEST_TIME_LIMIT");
  const sim::RunResult r = runStrategy(scene, GetParam(), tl ? std::atof(tl) : 300.0);
  EXPECT_FALSE(r.collided) << "collision at " << r.collision_position.transpose();
  EXPECT_TRUE(r.finished) << sim::toString(r.status);
  EXPECT_GE(r.coverage, 0.95);
}

TEST_P(ClosedLoop, SmallRoomToCompletion) {
  const sim::Scene scene = test_scenes::smallRoom();
  const sim::RunResult r = runStrategy(scene, GetParam(), 300.0);
  EXPECT_FALSE(r.collided) << "collision at " << r.collision_position.transpose();
  EXPECT_TRUE(r.finished) << sim::toString(r.status);
  EXPECT_GE(r.coverage, 0.95);
}

INSTANTIATE_TEST_SUITE_P(Strategies, ClosedLoop,
                         ::testing::Values(Strategy::Bubble, Strategy::Fuel, Strategy::Greedy),
                         [](const auto& info) { return std::string(explorer::toString(info.param)); });
