// bubble_sim — how the closed-loop runner gets its agent for --planner.
//
// makeAgent() lives in its own file (bubble_sim_agent.cpp) so the explorer
// facade's adapter (bubble::explorer -> bubble::sim::ExplorationAgent) can be
// written there without touching the program itself.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "bubble/sim/agent.hpp"
#include "bubble/sim/lidar.hpp"
#include "bubble/sim/scene.hpp"
#include "bubble/sim/vehicle.hpp"

namespace bubble_sim {

/// What an agent may know about the run it is in (never the ground truth).
struct AgentOptions {
  bubble::Aabb exploration_box;
  bubble::sim::LidarParams lidar;      ///< FoV and range of the simulated sensor
  bubble::sim::VehicleParams vehicle;  ///< v_max, a_max, radius
  std::uint64_t seed = 1;
  /// ExplorerParams::map_free_space_range_m; < 0 keeps the explorer's default.
  double free_range_m = -1.0;
  /// ExplorerParams overrides (--param NAME=VALUE), applied in order; the
  /// names are listed by explorerParamNames().
  std::vector<std::pair<std::string, std::string>> params;
};

/// The ExplorerParams fields --param can set, comma-separated.
std::string explorerParamNames();

/// The agent for `planner` ("bubble", "fuel" or "greedy"). Throws
/// std::runtime_error with a one-line message when the planner is unknown or
/// the explorer is not built.
std::unique_ptr<bubble::sim::ExplorationAgent> makeAgent(const std::string& planner,
                                                         const bubble::sim::Scene& scene,
                                                         const AgentOptions& options);

}  // namespace bubble_sim
