#include "bubble/sim/lidar.hpp"

#include <cmath>

#include "bubble/core/error.hpp"
#include "bubble/sim/detail/rng.hpp"

namespace bubble {
namespace sim {
namespace {
constexpr double kPi = 3.14159265358979323846;

Vec3d dirFromAzEl(double az, double el) {
  const double ce = std::cos(el);
  return Vec3d(ce * std::cos(az), ce * std::sin(az), std::sin(el));
}

/// sin and cos for |x| <= kSmallAngle by their Taylor series (terms to x^17
/// and x^18: truncation < 1e-17, within an ulp or two of libm). A scan needs
/// two of these per beam; libm's general sincos (range reduction, special
/// cases) was ~10% of a 24,000-ray scan.
constexpr double kSmallAngle = 0.8;
inline void sinCosSmall(double x, double& s, double& c) {
  const double x2 = x * x;
  double ps = 1.0 / 355687428096000.0;  // 1/17!
  double pc = 1.0 / 6402373705728000.0;  // 1/18!
  // Horner from the highest term: k = 15, 13, ..., 1 for sin; 16, ..., 0 for cos.
  static constexpr double kInvFactSin[] = {-1.0 / 1307674368000.0, 1.0 / 6227020800.0,
                                           -1.0 / 39916800.0,      1.0 / 362880.0,
                                           -1.0 / 5040.0,          1.0 / 120.0,
                                           -1.0 / 6.0,             1.0};
  static constexpr double kInvFactCos[] = {-1.0 / 20922789888000.0, 1.0 / 87178291200.0,
                                           -1.0 / 479001600.0,      1.0 / 3628800.0,
                                           -1.0 / 40320.0,          1.0 / 720.0,
                                           -1.0 / 24.0,             1.0 / 2.0,
                                           -1.0};
  // 1/17! enters with sign + (x^17 term), 1/18! with sign - (x^18 term).
  pc = -pc;
  for (double f : kInvFactSin) ps = ps * x2 + f;
  for (double f : kInvFactCos) pc = pc * x2 + f;
  s = x * ps;
  c = -pc;
}

/// dirFromAzEl for the rosette's angles (|az|, |el| <= half the FoV < 0.8 rad).
Vec3d dirFromSmallAzEl(double az, double el) {
  if (!(std::abs(az) <= kSmallAngle && std::abs(el) <= kSmallAngle)) return dirFromAzEl(az, el);
  double sa, ca, se, ce;
  sinCosSmall(az, sa, ca);
  sinCosSmall(el, se, ce);
  return Vec3d(ce * ca, ce * sa, se);
}
}  // namespace

const char* toString(LidarPattern p) {
  switch (p) {
    case LidarPattern::AviaRosette: return "avia_rosette";
    case LidarPattern::Mid360: return "mid360";
    case LidarPattern::Grid: return "grid";
  }
  return "unknown";
}

LidarParams LidarParams::livoxAvia(double max_range_m) {
  LidarParams p;
  p.fov = SensorModelParams::livoxAvia(max_range_m);
  p.pattern = LidarPattern::AviaRosette;
  p.points_per_scan = 24000;
  return p;
}

LidarParams LidarParams::livoxMid360(double max_range_m) {
  LidarParams p;
  p.fov = SensorModelParams::livoxMid360(max_range_m);
  p.pattern = LidarPattern::Mid360;
  p.points_per_scan = 20000;
  return p;
}

LidarParams LidarParams::generic(const SensorModelParams& fov, int rows, int columns) {
  LidarParams p;
  p.fov = fov;
  p.pattern = LidarPattern::Grid;
  p.grid_rows = rows;
  p.grid_columns = columns;
  p.points_per_scan = rows * columns;
  return p;
}

void LidarParams::validate() const {
  fov.validate();
  BUBBLE_CHECK_PARAM(points_per_scan >= 1 && points_per_scan <= 2000000, "LidarParams.points_per_scan",
                     points_per_scan);
  BUBBLE_CHECK_PARAM(std::isfinite(scan_period_s) && scan_period_s > 0.0 && scan_period_s <= 10.0,
                     "LidarParams.scan_period_s", scan_period_s);
  BUBBLE_CHECK_PARAM(std::isfinite(range_noise_std_m) && range_noise_std_m >= 0.0 && range_noise_std_m <= 1.0,
                     "LidarParams.range_noise_std_m", range_noise_std_m);
  BUBBLE_CHECK_PARAM(no_return_range_m == 0.0 || (std::isfinite(no_return_range_m) &&
                                                  no_return_range_m > fov.max_range_m && no_return_range_m <= 10000.0),
                     "LidarParams.no_return_range_m", no_return_range_m);
  if (pattern == LidarPattern::AviaRosette) {
    BUBBLE_CHECK_PARAM(fov.type == SensorFovType::Cone, "LidarParams.fov.type (rosette needs Cone)",
                       std::string(toString(fov.type)));
    BUBBLE_CHECK_PARAM(rosette_f1_hz > 0.0 && std::isfinite(rosette_f1_hz), "LidarParams.rosette_f1_hz",
                       rosette_f1_hz);
    BUBBLE_CHECK_PARAM(rosette_f2_hz > 0.0 && std::isfinite(rosette_f2_hz) && rosette_f2_hz != rosette_f1_hz,
                       "LidarParams.rosette_f2_hz", rosette_f2_hz);
  } else if (pattern == LidarPattern::Mid360) {
    BUBBLE_CHECK_PARAM(fov.type == SensorFovType::Ring, "LidarParams.fov.type (mid360 needs Ring)",
                       std::string(toString(fov.type)));
    BUBBLE_CHECK_PARAM(mid360_azimuth_hz > 0.0 && std::isfinite(mid360_azimuth_hz),
                       "LidarParams.mid360_azimuth_hz", mid360_azimuth_hz);
    BUBBLE_CHECK_PARAM(mid360_elevation_hz > 0.0 && std::isfinite(mid360_elevation_hz),
                       "LidarParams.mid360_elevation_hz", mid360_elevation_hz);
  } else {
    BUBBLE_CHECK_PARAM(grid_rows >= 1 && grid_rows <= 10000, "LidarParams.grid_rows", grid_rows);
    BUBBLE_CHECK_PARAM(grid_columns >= 1 && grid_columns <= 100000, "LidarParams.grid_columns", grid_columns);
    BUBBLE_CHECK_PARAM(static_cast<long long>(grid_rows) * grid_columns <= 2000000,
                       "LidarParams.grid_rows*grid_columns", static_cast<long long>(grid_rows) * grid_columns);
  }
}

LidarModel::LidarModel(const LidarParams& params) : params_(params), fov_((params.validate(), params.fov)) {
  if (params_.pattern != LidarPattern::Grid) return;
  const SensorModelParams& f = params_.fov;
  const int rows = params_.grid_rows, cols = params_.grid_columns;
  double az0, az1, el0, el1;
  if (f.type == SensorFovType::Ring) {
    az0 = -kPi;
    az1 = kPi - 2.0 * kPi / cols;  // no duplicate seam
    el0 = f.min_elevation_rad;
    el1 = f.max_elevation_rad;
  } else {
    az0 = -0.5 * f.horizontal_fov_rad;
    az1 = -az0;
    el0 = -0.5 * f.vertical_fov_rad;
    el1 = -el0;
  }
  for (int r = 0; r < rows; ++r) {
    const double el = rows == 1 ? 0.5 * (el0 + el1) : el0 + (el1 - el0) * r / (rows - 1);
    for (int c = 0; c < cols; ++c) {
      const double az = cols == 1 ? 0.5 * (az0 + az1) : az0 + (az1 - az0) * c / (cols - 1);
      if (f.type == SensorFovType::Cone) {
        const double a = az / (0.5 * f.horizontal_fov_rad), e = el / (0.5 * f.vertical_fov_rad);
        if (a * a + e * e > 1.0) continue;
      }
      grid_dirs_.push_back(dirFromAzEl(az, el));
    }
  }
}

std::size_t LidarModel::raysPerScan() const {
  return params_.pattern == LidarPattern::Grid ? grid_dirs_.size()
                                                : static_cast<std::size_t>(params_.points_per_scan);
}

Pose LidarModel::sensorPose(const Vec3d& position, double yaw_rad) const {
  Pose p;
  p.position = position;
  // Positive mount pitch tilts the optical axis up: a rotation of -pitch about body y.
  p.orientation = Eigen::Quaterniond(Eigen::AngleAxisd(yaw_rad, Vec3d::UnitZ())) *
                  Eigen::Quaterniond(Eigen::AngleAxisd(-params_.fov.mount_pitch_rad, Vec3d::UnitY()));
  p.orientation.normalize();
  return p;
}

void LidarModel::beamDirections(double t_start_s, std::vector<Vec3d>& dirs) const {
  dirs.clear();
  if (params_.pattern == LidarPattern::Grid) {
    dirs = grid_dirs_;
    return;
  }
  const int n = params_.points_per_scan;
  dirs.resize(static_cast<std::size_t>(n));
  const double dt = params_.scan_period_s / n;
  const SensorModelParams& f = params_.fov;
  if (params_.pattern == LidarPattern::AviaRosette) {
    const double hh = 0.5 * f.horizontal_fov_rad, hv = 0.5 * f.vertical_fov_rad;
    const double w1 = 2.0 * kPi * params_.rosette_f1_hz, w2 = 2.0 * kPi * params_.rosette_f2_hz;
    // Phases from the absolute time, reduced modulo 2 pi in long double so a
    // run of hours keeps full angular precision.
    const long double two_pi = 2.0L * 3.14159265358979323846264338L;
    const double p1 = static_cast<double>(std::fmod(static_cast<long double>(w1) * t_start_s, two_pi));
    const double p2 = static_cast<double>(std::fmod(static_cast<long double>(w2) * t_start_s, two_pi));
    // The two prism phases advance by fixed angles per beam: rotate their
    // (cos, sin) by those angles (two complex products per beam instead of
    // four libm calls), re-anchored from the exact phases every kAnchor beams
    // so the rounding drift stays ~1e-14 rad.
    constexpr int kAnchor = 64;
    const double c1d = std::cos(w1 * dt), s1d = std::sin(w1 * dt);
    const double c2d = std::cos(w2 * dt), s2d = -std::sin(w2 * dt);  // a2 runs backwards
    double c1 = 1.0, s1 = 0.0, c2 = 1.0, s2 = 0.0;
    for (int i = 0; i < n; ++i) {
      if (i % kAnchor == 0) {
        const double t = i * dt;
        const double a1 = p1 + w1 * t, a2 = -(p2 + w2 * t);
        c1 = std::cos(a1);
        s1 = std::sin(a1);
        c2 = std::cos(a2);
        s2 = std::sin(a2);
      }
      const double zx = 0.5 * (c1 + c2), zy = 0.5 * (s1 + s2);
      dirs[static_cast<std::size_t>(i)] = dirFromSmallAzEl(hh * zx, hv * zy);
      const double c1n = c1 * c1d - s1 * s1d, c2n = c2 * c2d - s2 * s2d;
      s1 = s1 * c1d + c1 * s1d;
      s2 = s2 * c2d + c2 * s2d;
      c1 = c1n;
      c2 = c2n;
    }
  } else {  // Mid360
    const double wa = 2.0 * kPi * params_.mid360_azimuth_hz;
    const double fe = params_.mid360_elevation_hz;
    const long double two_pi = 2.0L * 3.14159265358979323846264338L;
    const double pa = static_cast<double>(std::fmod(static_cast<long double>(wa) * t_start_s, two_pi));
    const double pe = static_cast<double>(std::fmod(static_cast<long double>(fe) * t_start_s, 1.0L));
    const double el0 = f.min_elevation_rad, el1 = f.max_elevation_rad;
    for (int i = 0; i < n; ++i) {
      const double t = i * dt;
      double u = pe + fe * t;
      u -= std::floor(u);
      const double tri = u < 0.5 ? 2.0 * u : 2.0 - 2.0 * u;  // triangle wave in [0, 1]
      dirs[static_cast<std::size_t>(i)] = dirFromAzEl(pa + wa * t, el0 + (el1 - el0) * tri);
    }
  }
}

ScanStats LidarModel::scan(const VoxelGrid& world, const Pose& sensor_pose, double t_start_s,
                           PointCloud& out) const {
  ScanStats st;
  out.points.clear();
  out.sensor_pose = sensor_pose;
  out.stamp_s = t_start_s;
  if (!sensor_pose.isValid() || !std::isfinite(t_start_s)) return st;
  thread_local std::vector<Vec3d> dirs;
  beamDirections(t_start_s, dirs);
  const Eigen::Matrix3d R = sensor_pose.orientation.normalized().toRotationMatrix();
  const Vec3d o = sensor_pose.position;
  const double rmin = params_.fov.min_range_m, rmax = params_.fov.max_range_m;
  const double sigma = params_.range_noise_std_m;
  detail::Rng rng(detail::mixSeed(params_.seed, static_cast<std::uint64_t>(std::llround(t_start_s * 1e6))));
  out.points.reserve(dirs.size());
  st.rays = dirs.size();
  for (const Vec3d& d_s : dirs) {
    const Vec3d d = R * d_s;
    const RayHit h = world.castRay(o, d, rmax);
    if (!h.hit) {
      ++st.no_return;
      if (params_.no_return_range_m > 0.0) out.points.push_back((o + params_.no_return_range_m * d).cast<float>());
      continue;
    }
    if (h.distance_m < rmin) {
      ++st.too_close;
      continue;
    }
    double r = h.distance_m;
    if (sigma > 0.0) r = std::max(rmin, r + sigma * rng.normal());
    out.points.push_back((o + r * d).cast<float>());
  }
  st.returns = out.points.size();
  return st;
}

}  // namespace sim
}  // namespace bubble
