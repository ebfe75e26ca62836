// Bench-only baseline: SamplingViewpointGenerator as of main 3980a5e
// (session 6 start), in namespace bubble::viewpoint::frozen.
#pragma once

#include <vector>

#include "bubble/viewpoint/sampling_viewpoint_generator.hpp"

namespace bubble {
namespace viewpoint {
namespace frozen {

class SamplingViewpointGenerator {
 public:
  explicit SamplingViewpointGenerator(const SamplingViewpointParams& params = {});
  ViewpointSet generate(const std::vector<frontier::FrontierCluster>& clusters, const map::OccupancyGrid& grid) const;

 private:
  SamplingViewpointParams params_;
  SensorModel sensor_;
  std::vector<double> yaw_inner_, yaw_outer_;
};

}  // namespace frozen
}  // namespace viewpoint
}  // namespace bubble
