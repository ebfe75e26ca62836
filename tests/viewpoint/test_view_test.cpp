// detail::ViewTest (src/viewpoint/common.hpp) must give exactly
// SensorModel::inView: every covered cell the sphere generator reports relies
// on it. Brute-force oracle on random points, plus points placed just inside
// and just outside the FoV and range boundaries.
#include <gtest/gtest.h>

#include <random>

#include "common.hpp"
#include "viewpoint_scenes.hpp"

namespace bubble {
namespace {

constexpr double kPi = 3.14159265358979323846;

void checkSensor(const SensorModelParams& sp, unsigned seed) {
  const SensorModel sensor(sp);
  const viewpoint::detail::FovTable table = viewpoint::detail::buildFovTable(sensor);
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  std::size_t in = 0, total = 0;
  for (int trial = 0; trial < 40; ++trial) {
    const Vec3d p(20.0 * U(rng) - 10.0, 20.0 * U(rng) - 10.0, 6.0 * U(rng) - 3.0);
    const double yaw = 2.0 * kPi * U(rng) * 0.999999;
    const viewpoint::detail::ViewTest test(sensor, table, p, yaw);
    const auto expectSame = [&](const Vec3d& q) {
      ++total;
      const bool want = sensor.inView(p, yaw, q);
      in += want ? 1 : 0;
      ASSERT_EQ(test(q), want) << "p " << p.transpose() << " yaw " << yaw << " q " << q.transpose();
    };
    // Uniform in a box reaching past the range.
    const double R = 1.2 * sp.max_range_m;
    for (int k = 0; k < 3000; ++k) {
      const double x = R * (2 * U(rng) - 1), y = R * (2 * U(rng) - 1), z = R * (2 * U(rng) - 1);
      expectSame(Vec3d(p.x() + x, p.y() + y, p.z() + z));
    }
    // Near the angular boundary: at a random elevation, bisect the in-view
    // relative azimuth, then probe just either side of it.
    for (int k = 0; k < 300; ++k) {
      const double e = (U(rng) - 0.5) * kPi;
      const double r = sp.min_range_m + (sp.max_range_m - sp.min_range_m) * (0.05 + 0.9 * U(rng));
      const auto dir = [&](double delta) {
        return Vec3d(p.x() + r * std::cos(e) * std::cos(yaw + delta), p.y() + r * std::cos(e) * std::sin(yaw + delta),
                     p.z() + r * std::sin(e));
      };
      if (!sensor.inView(p, yaw, dir(0.0)) || sensor.inView(p, yaw, dir(kPi))) continue;
      double lo = 0.0, hi = kPi;
      for (int it = 0; it < 50; ++it) {
        const double mid = 0.5 * (lo + hi);
        (sensor.inView(p, yaw, dir(mid)) ? lo : hi) = mid;
      }
      for (double eps : {-1e-2, -1e-3, -1e-5, -1e-9, 0.0, 1e-9, 1e-5, 1e-3}) {
        expectSame(dir(lo + eps));
        expectSame(dir(-(lo + eps)));
      }
    }
    // Near the range limits.
    for (int k = 0; k < 300; ++k) {
      const double delta = (U(rng) - 0.5) * 0.5, e = (U(rng) - 0.5) * 0.5;
      for (double r0 : {sp.min_range_m, sp.max_range_m})
        for (double rel : {-1e-6, -1e-12, 0.0, 1e-12, 1e-6}) {
          const double r = r0 * (1.0 + rel);
          expectSame(Vec3d(p.x() + r * std::cos(e) * std::cos(yaw + delta),
                           p.y() + r * std::cos(e) * std::sin(yaw + delta), p.z() + r * std::sin(e)));
        }
    }
  }
  EXPECT_GT(in, total / 50);  // the oracle saw both answers
  EXPECT_LT(in, total);
}

TEST(ViewTest, MatchesSensorModelAvia) { checkSensor(SensorModelParams::livoxAvia(10.0), 1); }
TEST(ViewTest, MatchesSensorModelMid360) { checkSensor(SensorModelParams::livoxMid360(8.0), 2); }
TEST(ViewTest, MatchesSensorModelRectangular) {
  checkSensor(SensorModelParams::rectangular(1.2, 0.8, 5.0), 3);
  checkSensor(SensorModelParams::rectangular(4.0, 1.0, 6.0), 4);  // wider than pi
}
TEST(ViewTest, MatchesSensorModelPitchedAndMinRange) {
  SensorModelParams sp = SensorModelParams::livoxAvia(9.0);
  sp.mount_pitch_rad = 0.3;  // the sure-accept table is off: every answer exact
  sp.min_range_m = 0.8;
  checkSensor(sp, 5);
  sp.mount_pitch_rad = 0.0;
  checkSensor(sp, 6);
}

// detail::BatchAngles (two groups per SSE2 instruction) must give the scalar
// ranking arithmetic bit for bit, or candidate ranks (and so the emitted
// viewpoints) would depend on the build. Random offsets at every scale, on the
// axes, at p itself, and just inside / outside the range band.
TEST(BatchAngles, BitIdenticalToScalar) {
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> U(-1.0, 1.0);
  const Vec3d p(1.25, -3.5, 0.75);
  std::vector<viewpoint::detail::CellGroup> groups;
  for (int k = 0; k < 4001; ++k) {
    const double scale = std::pow(10.0, 2.0 * U(rng));
    Vec3d d(scale * U(rng), scale * U(rng), scale * U(rng));
    if (k % 17 == 0) d.x() = 0.0;
    if (k % 19 == 0) d.y() = 0.0;
    if (k % 23 == 0) d.z() = 0.0;
    if (k % 29 == 0) d.setZero();
    if (k % 31 == 0) d = d.normalized() * (k % 2 ? 0.3 : 9.0);  // on the band edges
    groups.push_back({p + d, 1 + k % 5});
  }
  viewpoint::detail::GroupArrays g;
  g.assign(groups);
  viewpoint::detail::BatchAngles b;
  const double min_r2 = 0.09, max_r2 = 81.0;
  b.compute(g, p, min_r2, max_r2);
  ASSERT_EQ(b.valid.size(), groups.size());
  std::size_t valid = 0;
  for (std::size_t k = 0; k < groups.size(); ++k) {
    // The scalar form the generator used before (Eigen's squaredNorm).
    const Vec3d d = groups[k].p - p;
    const double d2 = d.squaredNorm();
    const bool want = !(d2 < min_r2 || d2 > max_r2 || d2 <= 0.0);
    ASSERT_EQ(b.valid[k] != 0, want) << k;
    if (!want) continue;
    ++valid;
    const double dist = std::sqrt(d2);
#if defined(__FMA__)
    // With FMA available the compiler may contract the scalar expressions
    // (not the intrinsics): equal up to rounding only.
    EXPECT_NEAR(b.sin_el[k], d.z() / dist, 1e-12) << k;
    EXPECT_NEAR(b.alpha[k], viewpoint::detail::fastAtan2(d.y(), d.x()), 1e-12) << k;
#else
    EXPECT_EQ(b.sin_el[k], d.z() / dist) << k;
    EXPECT_EQ(b.alpha[k], viewpoint::detail::fastAtan2(d.y(), d.x())) << k;
#endif
    EXPECT_EQ(g.weight[k], groups[k].weight);
  }
  EXPECT_GT(valid, groups.size() / 4);
  EXPECT_LT(valid, groups.size());
}

// detail::RayTester must answer exactly as castRay(unknown_blocks = false):
// the fallback's and the leftover claim's coverage rely on it. Random
// segments in a scanned building (free, occupied and unknown cells; chunk
// crossings in every direction), axis-aligned and diagonal segments (the DDA's
// tie cases: endpoints on cell corners), degenerate and out-of-range ones.
TEST(RayTester, MatchesCastRay) {
  const auto w = vptest::makeWorld(vptest::makeBuilding(14.0, 9.0, 3.0, 14, 31),
                                   {Vec3d(2.5, 2.0, 1.2), Vec3d(7.8, 6.5, 1.5)}, 5.0, 180, 45);
  const map::OccupancyGrid& g = w->grid;
  const viewpoint::detail::RayTester rays(g);
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  std::size_t blocked = 0, total = 0;
  const auto expectSame = [&](const Vec3d& a, const Vec3d& b) {
    ++total;
    const bool want = g.castRay(a, b, /*unknown_blocks=*/false).blocked;
    blocked += want ? 1 : 0;
    ASSERT_EQ(rays.blocked(a, b), want) << "a " << a.transpose() << " b " << b.transpose();
  };
  const auto randomPoint = [&]() { return Vec3d(-1.0 + 16.0 * U(rng), -1.0 + 11.0 * U(rng), -0.5 + 4.0 * U(rng)); };
  for (int k = 0; k < 20000; ++k) {
    const Vec3d a = randomPoint();
    // Mostly short segments (the generator's), some across the building.
    const Vec3d b = k % 4 == 0 ? randomPoint() : Vec3d(a + Vec3d(U(rng) - 0.5, U(rng) - 0.5, U(rng) - 0.5) * 6.0);
    expectSame(a, b);
  }
  const double r = g.resolution();
  for (int k = 0; k < 5000; ++k) {
    // Endpoints on cell corners / faces, axis-aligned and exact diagonals.
    const Vec3d a(r * std::floor(U(rng) * 140.0), r * std::floor(U(rng) * 90.0), r * std::floor(U(rng) * 30.0));
    const int n = 1 + static_cast<int>(U(rng) * 40.0);
    const int dir = static_cast<int>(U(rng) * 13.0);
    static const int kDirs[13][3] = {{1, 0, 0}, {0, 1, 0},  {0, 0, 1},  {1, 1, 0},  {1, -1, 0}, {1, 0, 1},  {0, 1, -1},
                                     {1, 1, 1}, {-1, 1, 1}, {1, -1, 1}, {-1, -1, 1}, {2, 1, 0}, {-1, 2, 2}};
    const Vec3d d(kDirs[dir][0], kDirs[dir][1], kDirs[dir][2]);
    expectSame(a, a + (n * r) * d);
    expectSame(a + (n * r) * d, a);
    expectSame(a + Vec3d::Constant(0.5 * r), a + Vec3d::Constant(0.5 * r) + (n * r) * d);
  }
  const Vec3d p(3.0, 3.0, 1.0);
  expectSame(p, p);
  const double inf = std::numeric_limits<double>::infinity();
  expectSame(p, Vec3d(inf, 0.0, 0.0));
  expectSame(Vec3d(std::nan(""), 0.0, 0.0), p);
  expectSame(p, Vec3d(1e7, 0.0, 0.0));
  EXPECT_GT(blocked, total / 20);  // the oracle saw both answers
  EXPECT_LT(blocked, total - total / 20);
}

}  // namespace
}  // namespace bubble
