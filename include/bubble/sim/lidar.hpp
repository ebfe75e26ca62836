// bubble::sim — LiDAR simulation against the ground truth.
//
// Three scan patterns, each a function of absolute time so that successive
// scans continue the pattern (non-repetitive sensors fill their FoV as time
// goes on, like the real ones) and a scan is reproducible from its start time:
//
// - Livox AVIA: a rosette from two counter-rotating prisms (Risley pair). The
//   beam direction in the (azimuth, elevation) plane is
//     z(t) = (e^{i w1 t} + e^{-i w2 t}) / 2,  |z| <= 1,
//   scaled to the 70.4 deg x 77.2 deg ellipse; w1, w2 incommensurate so the
//   petals never retrace (Livox, "Risley prism" scanning; Liu et al., "Low-cost
//   retina-like robotic lidars based on incommensurable scanning", IEEE/ASME
//   T-Mech 2022). 240,000 points/s -> 24,000 per 0.1 s scan. Density peaks at
//   the centre, as on the real sensor.
// - Livox MID360: 360 deg azimuth sweep per scan with a fast triangular
//   elevation oscillation in [-7, +52] deg at an incommensurate frequency
//   (the phase drifts from scan to scan): ~20,000 points per scan.
// - Generic: a fixed az/el grid over any core SensorModelParams FoV (a
//   spinning multi-line LiDAR or a depth camera).
//
// Only rays that hit within [min_range, max_range] return a point (a real
// LiDAR returns nothing for the sky). Optional Gaussian range noise.
//
//   bubble::sim::LidarModel avia(bubble::sim::LidarParams::livoxAvia());
//   bubble::PointCloud scan;
//   avia.scan(scene.occupancy, avia.sensorPose(position, yaw), t_s, scan);
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "bubble/core/sensor_model.hpp"
#include "bubble/core/types.hpp"
#include "bubble/sim/voxel_grid.hpp"

namespace bubble {
namespace sim {

enum class LidarPattern { AviaRosette, Mid360, Grid };
const char* toString(LidarPattern p);

struct LidarParams {
  /// FoV shape, range limits and mounting pitch (core sensor model).
  SensorModelParams fov = SensorModelParams::livoxAvia();
  LidarPattern pattern = LidarPattern::AviaRosette;
  /// Points per scan (AviaRosette, Mid360). [1, 2,000,000]
  int points_per_scan = 24000;
  /// Duration of one scan [s] (the pattern runs at points_per_scan / period).
  double scan_period_s = 0.1;
  /// Rosette prism frequencies [Hz]; their ratio should be irrational.
  double rosette_f1_hz = 1187.3;
  double rosette_f2_hz = 1049.1;
  /// Mid360: azimuth revolutions per second and elevation oscillations per second.
  double mid360_azimuth_hz = 10.0;
  double mid360_elevation_hz = 1931.7;
  /// Grid pattern: beams per row (azimuth) and rows (elevation).
  int grid_columns = 360;
  int grid_rows = 32;
  /// Standard deviation of the range noise [m]; 0 = exact.
  double range_noise_std_m = 0.0;
  /// Seed of the noise stream (combined with the scan time).
  std::uint64_t seed = 1;
  /// Rays without a hit within max range: 0 = return nothing (default; a
  /// LiDAR that reports only hits); > fov.max_range_m = return the point at
  /// this range along the ray, a "no return" marker beyond max range (as a
  /// driver that reports no-return directions, or a depth camera's
  /// max-range pixels). A map that clears free space along rays beyond its
  /// max range without marking a hit (OccupancyGrid does, up to its
  /// free-space range) then learns that the sky is empty; with 0 the space
  /// above obstacles is never observed. (0 or (max_range_m, 10000])
  double no_return_range_m = 0.0;

  /// Livox AVIA: elliptical 70.4 x 77.2 deg, 24,000 points per 0.1 s, 30 m.
  static LidarParams livoxAvia(double max_range_m = 30.0);
  /// Livox MID360: 360 x (-7 ... +52) deg, 20,000 points per 0.1 s.
  static LidarParams livoxMid360(double max_range_m = 30.0);
  /// Grid over `fov` with rows x columns beams.
  static LidarParams generic(const SensorModelParams& fov, int rows, int columns);

  /// Throws InvalidArgument naming the field.
  void validate() const;
};

/// Counters of one scan (NaN-free by construction: every ray is finite).
struct ScanStats {
  std::size_t rays = 0;
  std::size_t returns = 0;     ///< points written (incl. no-return markers)
  std::size_t no_return = 0;   ///< no hit within max range (a marker was written if no_return_range_m > 0)
  std::size_t too_close = 0;   ///< hit nearer than min range (dropped, as by the sensor)
};

class LidarModel {
 public:
  /// Validates `params` (throws InvalidArgument).
  explicit LidarModel(const LidarParams& params = LidarParams::livoxAvia());

  const LidarParams& params() const { return params_; }
  const SensorModel& fovModel() const { return fov_; }
  /// Nominal rays per scan (Grid/Cone: the beams inside the ellipse).
  std::size_t raysPerScan() const;

  /// Sensor pose on a level vehicle at `position` with yaw `yaw_rad`: the
  /// mounting pitch of the FoV model is applied (x forward, z up).
  Pose sensorPose(const Vec3d& position, double yaw_rad) const;

  /// Unit beam directions (sensor frame) of the scan starting at `t_start_s`.
  void beamDirections(double t_start_s, std::vector<Vec3d>& dirs) const;

  /// Simulates one scan from `sensor_pose` starting at `t_start_s`: world
  /// points of the first hits, `out.sensor_pose` and `out.stamp_s` set.
  /// `out` is cleared first. Thread-safe (const, no shared state).
  ScanStats scan(const VoxelGrid& world, const Pose& sensor_pose, double t_start_s,
                 PointCloud& out) const;

 private:
  LidarParams params_;
  SensorModel fov_;
  std::vector<Vec3d> grid_dirs_;  // Grid pattern (time invariant)
};

}  // namespace sim
}  // namespace bubble
