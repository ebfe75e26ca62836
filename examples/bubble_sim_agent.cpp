// makeAgent(): the bridge from bubble_sim's --planner to an ExplorationAgent.
//
// "bubble", "fuel" and "greedy" are the strategies of bubble::explorer's
// Explorer; ExplorerSimAgent (explorer_sim_agent.hpp) adapts it to the
// simulator. The scene is passed only for its exploration box: an agent must
// not read the ground truth.
#include "bubble_sim_agent.hpp"

#include <cmath>
#include <cstdlib>
#include <functional>
#include <map>
#include <stdexcept>

#include "bubble/explorer/explorer.hpp"
#include "explorer_sim_agent.hpp"

namespace bubble_sim {

namespace {
using Setter = std::function<void(bubble::explorer::ExplorerParams&, double)>;
const std::map<std::string, Setter>& setters() {
  using P = bubble::explorer::ExplorerParams;
  static const std::map<std::string, Setter> m = {
      {"fly_through", [](P& p, double v) { p.fly_through = v != 0.0; }},
      {"frontier_dead_unknown_side", [](P& p, double v) { p.frontier_dead_unknown_side = v != 0.0; }},
      {"bubble_gain", [](P& p, double v) {
         // 0 sphere_radius, 1 coverage, 2 radius_times_coverage
         if (v != 0.0 && v != 1.0 && v != 2.0) throw std::runtime_error("--param bubble_gain expects 0, 1 or 2");
         p.bubble_gain = static_cast<bubble::explorer::BubbleGain>(static_cast<int>(v));
       }},
      {"bubble_unknown_weight", [](P& p, double v) { p.bubble_unknown_weight = v; }},
      {"bubble_time_cost", [](P& p, double v) { p.bubble_time_cost = v != 0.0; }},
      {"tsp_time_limit_s", [](P& p, double v) { p.tsp_time_limit_s = v; }},
      {"lambda_per_m", [](P& p, double v) { p.lambda_per_m = v; }},
      {"n_q", [](P& p, double v) { p.n_q = static_cast<std::size_t>(v); }},
      {"horizon_m", [](P& p, double v) { p.horizon_m = v; }},
      {"viewpoint_range_m", [](P& p, double v) { p.viewpoint_range_m = v; }},
      {"map_free_space_range_m", [](P& p, double v) { p.map_free_space_range_m = v; }},
      {"replan_remaining_s", [](P& p, double v) { p.replan_remaining_s = v; }},
      {"replan_target_covered_fraction", [](P& p, double v) { p.replan_target_covered_fraction = v; }},
      {"arrival_backoff_max_m", [](P& p, double v) { p.arrival_backoff_max_m = v; }},
      {"safety_margin_m", [](P& p, double v) { p.safety_margin_m = v; }},
      {"frontier_dead_after_scans", [](P& p, double v) { p.frontier_dead_after_scans = static_cast<std::size_t>(v); }},
      {"frontier.min_cluster_size", [](P& p, double v) { p.frontier.min_cluster_size = static_cast<std::size_t>(v); }},
      {"frontier.max_cluster_extent_m", [](P& p, double v) { p.frontier.max_cluster_extent_m = v; }},
      {"sphere.min_coverage", [](P& p, double v) { p.sphere.min_coverage = static_cast<std::size_t>(v); }},
      {"sphere.max_sphere_radius_m", [](P& p, double v) { p.sphere.max_sphere_radius_m = v; }},
      {"sphere.reuse_min_live_fraction", [](P& p, double v) { p.sphere.reuse_min_live_fraction = v; }},
      {"stagnation_window_s", [](P& p, double v) { p.stagnation_window_s = v; }},
      {"stagnation_growth", [](P& p, double v) { p.stagnation_growth = v; }},
      {"relocate_window_s", [](P& p, double v) { p.relocate_window_s = v; }},
      {"stagnation_far_target_m", [](P& p, double v) { p.stagnation_far_target_m = v; }},
      {"relocate_lambda_factor", [](P& p, double v) { p.relocate_lambda_factor = v; }},
      {"relocate_unknown_weight", [](P& p, double v) { p.relocate_unknown_weight = v; }},
      {"bubble_depth_weight", [](P& p, double v) { p.bubble_depth_weight = v; }},
      {"relocate_depth_weight", [](P& p, double v) { p.relocate_depth_weight = v; }},
      {"optimizer.rho_time", [](P& p, double v) { p.optimizer.rho_time = v; }},
  };
  return m;
}
}  // namespace

std::string explorerParamNames() {
  std::string s;
  for (const auto& kv : setters()) s += (s.empty() ? "" : ", ") + kv.first;
  return s;
}

std::unique_ptr<bubble::sim::ExplorationAgent> makeAgent(const std::string& planner,
                                                         const bubble::sim::Scene& scene,
                                                         const AgentOptions& options) {
  if (planner != "bubble" && planner != "fuel" && planner != "greedy")
    throw std::runtime_error("unknown planner '" + planner + "' (known: bubble, fuel, greedy)");
  bubble::explorer::ExplorerParams p;
  p.box = options.exploration_box.isEmpty() ? scene.exploration_box : options.exploration_box;
  p.strategy = bubble::explorer::strategyFromString(planner);
  p.sensor = options.lidar.fov;
  p.vehicle_radius_m = options.vehicle.radius_m;
  // Plan a little below the vehicle's limits so that the tracking controller
  // has authority left to correct errors.
  p.v_max_mps = options.vehicle.v_max_mps;
  p.a_max_mps2 = 0.8 * options.vehicle.a_max_mps2;
  p.yaw_rate_max_rps = 0.9 * options.vehicle.yaw_rate_max_rps;
  p.seed = options.seed;
  if (options.free_range_m >= 0.0) p.map_free_space_range_m = options.free_range_m;
  for (const auto& [name, value] : options.params) {
    auto it = setters().find(name);
    if (it == setters().end())
      throw std::runtime_error("--param: unknown name '" + name + "' (known: " + explorerParamNames() + ")");
    char* end = nullptr;
    double v = std::strtod(value.c_str(), &end);
    if (value == "true") v = 1.0;
    else if (value == "false") v = 0.0;
    else if (value.empty() || *end != '\0' || !std::isfinite(v) || v < 0.0 || v > 1e9)
      throw std::runtime_error("--param " + name + ": expects a finite number in [0, 1e9] or true/false, got '" +
                               value + "'");
    it->second(p, v);
  }
  // Out-of-range values are reported by the Explorer, naming the field.
  return std::make_unique<bubble_examples::ExplorerSimAgent>(p);
}

}  // namespace bubble_sim
