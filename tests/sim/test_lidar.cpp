#include <gtest/gtest.h>

#include <cmath>
#include <set>

#include "bubble/core/error.hpp"
#include "bubble/sim/lidar.hpp"
#include "bubble/sim/scene.hpp"

using bubble::Aabb;
using bubble::PointCloud;
using bubble::Vec3d;
using namespace bubble::sim;

namespace {
constexpr double kDeg = 3.14159265358979323846 / 180.0;

Scene smallPillars() {
  PillarsParams p;
  p.size_x_m = 10.0;
  p.size_y_m = 10.0;
  p.height_m = 2.5;
  p.pillar_count = 12;
  p.seed = 3;
  return makePillarsScene(p);
}
}  // namespace

TEST(Lidar, AviaPatternWithinFovAndNonRepetitive) {
  const LidarModel avia(LidarParams::livoxAvia());
  EXPECT_EQ(avia.raysPerScan(), 24000u);
  std::vector<Vec3d> d0, d1, d0b;
  avia.beamDirections(0.0, d0);
  avia.beamDirections(0.1, d1);
  avia.beamDirections(0.0, d0b);
  ASSERT_EQ(d0.size(), 24000u);
  const double hh = 35.2 * kDeg, hv = 38.6 * kDeg;
  for (const Vec3d& d : d0) {
    EXPECT_NEAR(d.norm(), 1.0, 1e-12);
    const double az = std::atan2(d.y(), d.x()), el = std::asin(d.z());
    ASSERT_LE((az / hh) * (az / hh) + (el / hv) * (el / hv), 1.0 + 1e-9);
    EXPECT_TRUE(avia.fovModel().inViewLocal(d * 5.0 * (1.0 - 1e-9)) ||
                (az / hh) * (az / hh) + (el / hv) * (el / hv) > 1.0 - 1e-6);
  }
  EXPECT_EQ(d0, d0b);  // reproducible from the start time
  // Non-repetitive: the next scan covers different directions, and the
  // integrated pattern fills more of the FoV over time (0.25 deg bins).
  auto bins = [&avia](double t0, int scans) {
    std::set<long long> b;
    std::vector<Vec3d> d;
    for (int s = 0; s < scans; ++s) {
      avia.beamDirections(t0 + 0.1 * s, d);
      for (const Vec3d& v : d) {
        const long long ia = std::llround(std::atan2(v.y(), v.x()) / (0.25 * kDeg));
        const long long ie = std::llround(std::asin(v.z()) / (0.25 * kDeg));
        b.insert(ia * 100000 + ie);
      }
    }
    return b.size();
  };
  const std::size_t one = bins(0.0, 1), ten = bins(0.0, 10);
  EXPECT_GT(ten, 2 * one) << one << " bins after one scan";
  // The ellipse holds ~69,000 quarter-degree bins; one second covers most.
  EXPECT_GT(static_cast<double>(ten), 0.6 * 3.14159 * 35.2 * 38.6 * 16.0) << ten;
  EXPECT_NE(d0[100], d1[100]);
}

TEST(Lidar, Mid360PatternWithinFov) {
  const LidarModel m(LidarParams::livoxMid360());
  EXPECT_EQ(m.raysPerScan(), 20000u);
  std::vector<Vec3d> d;
  m.beamDirections(0.37, d);
  double el_min = 1e9, el_max = -1e9;
  std::set<long> az_bins;
  for (const Vec3d& v : d) {
    const double el = std::asin(v.z());
    el_min = std::min(el_min, el);
    el_max = std::max(el_max, el);
    az_bins.insert(std::lround(std::atan2(v.y(), v.x()) / (10 * kDeg)));
  }
  EXPECT_GE(el_min, -7.0 * kDeg - 1e-9);
  EXPECT_LE(el_max, 52.0 * kDeg + 1e-9);
  EXPECT_LT(el_min, -6.0 * kDeg);
  EXPECT_GT(el_max, 51.0 * kDeg);
  EXPECT_GE(az_bins.size(), 36u);  // full circle in one scan
}

TEST(Lidar, GenericGridAndValidation) {
  const LidarModel g(LidarParams::generic(bubble::SensorModelParams::rectangular(1.0, 0.5, 20.0), 8, 16));
  EXPECT_EQ(g.raysPerScan(), 128u);
  LidarParams bad = LidarParams::livoxAvia();
  bad.points_per_scan = 0;
  EXPECT_THROW(LidarModel{bad}, bubble::InvalidArgument);
  bad = LidarParams::livoxAvia();
  bad.fov = bubble::SensorModelParams::livoxMid360();
  EXPECT_THROW(LidarModel{bad}, bubble::InvalidArgument);
  bad = LidarParams::livoxMid360();
  bad.range_noise_std_m = -0.1;
  EXPECT_THROW(LidarModel{bad}, bubble::InvalidArgument);
  for (double r : {10.0, 30.0, -1.0, std::nan(""), 2e4}) {  // must be 0 or beyond max range (30 m)
    bad = LidarParams::livoxAvia();
    bad.no_return_range_m = r;
    EXPECT_THROW(LidarModel{bad}, bubble::InvalidArgument) << r;
  }
}

// No-return markers: the rays that hit nothing come back as points at
// no_return_range_m along the ray, the hits are unchanged, and a map that
// clears free space beyond its max range learns the empty space they crossed.
TEST(Lidar, NoReturnMarkersLieBeyondRangeAlongFreeRays) {
  Scene s;
  s.occupancy = VoxelGrid(Aabb(Vec3d(-1, -5, -1), Vec3d(40, 5, 3)), 0.1);
  s.occupancy.fillBox(Aabb(Vec3d(8.0, -5.0, -1.0), Vec3d(8.3, 0.0, 3.0)));  // a wall in the right half
  LidarParams p = LidarParams::livoxAvia();
  const LidarModel plain(p);
  p.no_return_range_m = 45.0;
  const LidarModel marking(p);
  const Vec3d pos(0.0, 0.0, 1.0);
  PointCloud a, b;
  const ScanStats sa = plain.scan(s.occupancy, plain.sensorPose(pos, 0.0), 0.5, a);
  const ScanStats sb = marking.scan(s.occupancy, marking.sensorPose(pos, 0.0), 0.5, b);
  ASSERT_GT(sa.no_return, 1000u);  // the left half sees nothing within 30 m
  ASSERT_GT(sa.returns, 1000u);
  EXPECT_EQ(sb.no_return, sa.no_return);
  EXPECT_EQ(sb.returns, sa.returns + sa.no_return);
  ASSERT_EQ(b.size(), a.size() + sa.no_return);
  std::size_t hits = 0, markers = 0;
  for (const auto& q : b.points) {
    const double r = (q.cast<double>() - pos).norm();
    if (r > 30.0) {
      EXPECT_NEAR(r, 45.0, 1e-3);
      ++markers;
      // Nothing within max range along a marker's ray.
      const Vec3d d = (q.cast<double>() - pos) / r;
      for (double t = 0.5; t < 30.0; t += 0.5) ASSERT_FALSE(s.occupancy.isOccupied(Vec3d(pos + t * d)));
    } else {
      ASSERT_EQ(a.points[hits], q);  // the hits, in the same order
      ++hits;
    }
  }
  EXPECT_EQ(hits, a.size());
  EXPECT_EQ(markers, sa.no_return);
}

TEST(Lidar, HitsLieOnSurfacesAndNothingBeyondFirstHit) {
  const Scene s = smallPillars();
  for (const LidarParams& lp : {LidarParams::livoxAvia(), LidarParams::livoxMid360()}) {
    LidarParams p = lp;
    p.fov.mount_pitch_rad = lp.pattern == LidarPattern::AviaRosette ? 10.0 * kDeg : 0.0;
    const LidarModel lidar(p);
    const Vec3d pos = s.start_position + Vec3d(2.0, 0.3, 0.1);
    const double yaw = 0.4;
    PointCloud cloud;
    const ScanStats st = lidar.scan(s.occupancy, lidar.sensorPose(pos, yaw), 1.3, cloud);
    EXPECT_EQ(st.rays, lidar.raysPerScan());
    EXPECT_EQ(st.returns + st.no_return + st.too_close, st.rays);
    EXPECT_GT(cloud.size(), st.rays * 9 / 10);  // a closed hall: almost every ray returns
    EXPECT_EQ(cloud.stamp_s, 1.3);
    const bubble::SensorModel& fov = lidar.fovModel();
    EXPECT_TRUE(fov.inView(pos, yaw, pos + lidar.sensorPose(pos, yaw).orientation * Vec3d(5, 0, 0)));
    for (std::size_t i = 0; i < cloud.size(); ++i) {
      const Vec3d q = cloud.points[i].cast<double>();
      // On a surface: within float rounding of an occupied cube.
      ASSERT_LE(s.occupancy.distanceToOccupied(q, 0.05), 1e-4) << i;
      // In the FoV (with the mount pitch) and in range.
      const Vec3d d = q - pos;
      EXPECT_TRUE(fov.inRange(d.norm() + 1e-4) || fov.inRange(d.norm() - 1e-4));
      const Vec3d b = cloud.sensor_pose.toBody(q).normalized();
      const double az = std::atan2(b.y(), b.x()), el = std::asin(b.z());
      if (p.pattern == LidarPattern::AviaRosette) {
        const double hh = 0.5 * p.fov.horizontal_fov_rad, hv = 0.5 * p.fov.vertical_fov_rad;
        ASSERT_LE((az / hh) * (az / hh) + (el / hv) * (el / hv), 1.0 + 1e-4) << i;
      } else {
        ASSERT_GE(el, p.fov.min_elevation_rad - 1e-4) << i;
        ASSERT_LE(el, p.fov.max_elevation_rad + 1e-4) << i;
      }
      // The core FoV model (with the mount pitch) agrees away from the boundary.
      const bool interior = p.pattern == LidarPattern::AviaRosette
                                ? std::pow(az / (0.5 * p.fov.horizontal_fov_rad), 2) +
                                          std::pow(el / (0.5 * p.fov.vertical_fov_rad), 2) < 0.98
                                : el > p.fov.min_elevation_rad + 0.01 && el < p.fov.max_elevation_rad - 0.01;
      if (interior && d.norm() > p.fov.min_range_m + 0.01) {
        ASSERT_TRUE(fov.inView(pos, yaw, q)) << i;
      }
      // Free before the hit: no occupied cell on the way (sampled every 2 cm).
      if (i % 20 == 0) {
        const double len = d.norm();
        for (double t = 0.0; t < len - 0.02; t += 0.02)
          ASSERT_FALSE(s.occupancy.isOccupied(Vec3d(pos + d * (t / len)))) << i << " at " << t;
      }
    }
  }
}

TEST(Lidar, RangeNoiseIsUnbiasedAndDeterministic) {
  const Scene s = smallPillars();
  LidarParams p = LidarParams::livoxAvia();
  p.range_noise_std_m = 0.03;
  const LidarModel noisy(p), exact(LidarParams::livoxAvia());
  const bubble::Pose pose = exact.sensorPose(s.start_position, 0.0);
  PointCloud a, b, c;
  noisy.scan(s.occupancy, pose, 2.0, a);
  noisy.scan(s.occupancy, pose, 2.0, c);
  exact.scan(s.occupancy, pose, 2.0, b);
  ASSERT_EQ(a.size(), b.size());
  EXPECT_EQ(a.points, c.points);
  double sum = 0, sum2 = 0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    const double e = (a.points[i].cast<double>() - pose.position).norm() -
                     (b.points[i].cast<double>() - pose.position).norm();
    sum += e;
    sum2 += e * e;
  }
  const double n = static_cast<double>(a.size());
  EXPECT_NEAR(sum / n, 0.0, 0.003);
  EXPECT_NEAR(std::sqrt(sum2 / n), 0.03, 0.003);
}
