// makeAgent(): the bridge from bubble_sim's --planner to an ExplorationAgent.
//
// "bubble", "fuel" and "greedy" are the strategies of bubble::explorer's
// Explorer; ExplorerSimAgent (explorer_sim_agent.hpp) adapts it to the
// simulator. The scene is passed only for its exploration box: an agent must
// not read the ground truth.
#include "bubble_sim_agent.hpp"

#include <stdexcept>

#include "bubble/explorer/explorer.hpp"
#include "explorer_sim_agent.hpp"

namespace bubble_sim {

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
  return std::make_unique<bubble_examples::ExplorerSimAgent>(p);
}

}  // namespace bubble_sim
