// bubble::viewpoint — the FUEL-style sampling viewpoint generator (Zhou et
// al., "FUEL", RA-L 2021, Sec. IV-B), the baseline of the sphere generator.
//
//   bubble::viewpoint::SamplingViewpointGenerator gen;
//   auto set = gen.generate(frontier.clusters(), grid);
//
// Per cluster: candidates in a cylindrical coordinate system around the
// cluster centroid (radius_samples radii in [min_radius_m, max_radius_m],
// azimuth every angle_step_rad with a per-cluster phase from the seed,
// height_samples levels in [min_height_m, max_height_m] relative to the
// centroid). A candidate is valid when it is in known free space and no
// occupied cell box is within min_clearance_m. As in FUEL, each valid
// candidate is scored at the average yaw towards the cluster's cells by
// counting the cells in FoV and range with an unoccluded ray (castRay on the
// grid); the best max_viewpoints_per_cluster candidates are kept and their yaw
// is optimised (every cell in range is ray-cast once, then the yaw bins that
// see the most of the visible cells win). Viewpoints below min_coverage are
// dropped. Viewpoint::sphere_center is the centroid, sphere_radius_m = 0.
//
// Threading: generate() is const; concurrent calls are fine.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include "bubble/core/sensor_model.hpp"
#include "bubble/frontier/frontier_extractor.hpp"
#include "bubble/map/occupancy_grid.hpp"
#include "bubble/viewpoint/viewpoint.hpp"

namespace bubble {
namespace viewpoint {

struct SamplingViewpointParams {
  /// Cylinder radii around the centroid [m] (FUEL: 1.5 ... 2.5). 0 < min <= max <= 100.
  double min_radius_m = 1.5;
  double max_radius_m = 2.5;
  /// Radius levels. Range [1, 100].
  int radius_samples = 3;
  /// Azimuth step [rad] (FUEL: 15 deg). Range [1e-3, pi].
  double angle_step_rad = 15.0 * 3.14159265358979323846 / 180.0;
  /// Height offsets from the centroid [m]. min <= max, |.| <= 100.
  double min_height_m = -0.5;
  double max_height_m = 0.5;
  /// Height levels (1: min_height_m only). Range [1, 100].
  int height_samples = 3;
  /// Viewpoints kept per cluster ("best few"). Range [1, 1000].
  std::size_t max_viewpoints_per_cluster = 3;
  /// Yaw search resolution [rad]. Range [1e-3, pi].
  double yaw_resolution_rad = 5.0 * 3.14159265358979323846 / 180.0;
  SensorModelParams sensor = SensorModelParams::livoxAvia(10.0);
  /// Minimum distance from a viewpoint to every occupied cell box [m]. Range [0, 100].
  double min_clearance_m = 0.3;
  /// Minimum covered cells of an emitted viewpoint. >= 1.
  std::size_t min_coverage = 10;
  /// Seed of the per-cluster azimuth phase.
  std::uint64_t seed = 1;

  void validate() const;
};

class SamplingViewpointGenerator {
 public:
  explicit SamplingViewpointGenerator(const SamplingViewpointParams& params = {});

  const SamplingViewpointParams& params() const { return params_; }

  ViewpointSet generate(const std::vector<frontier::FrontierCluster>& clusters,
                        const map::OccupancyGrid& grid) const;

 private:
  SamplingViewpointParams params_;
  SensorModel sensor_;
  // FoV yaw half-widths per sin(elevation) bin (detail::FovTable: inner,
  // outer, sure and whether sure is valid).
  std::vector<double> yaw_inner_, yaw_outer_, yaw_sure_;
  bool yaw_sure_valid_ = false;
};

}  // namespace viewpoint
}  // namespace bubble
