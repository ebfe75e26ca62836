#include <gtest/gtest.h>

#include <set>

#include "bubble/viewpoint/sampling_viewpoint_generator.hpp"
#include "test_helpers.hpp"

namespace bubble {
namespace {

using viewpoint::SamplingViewpointGenerator;
using viewpoint::SamplingViewpointParams;
using viewpoint::ViewpointSet;

SamplingViewpointParams testParams() {
  SamplingViewpointParams p;
  p.sensor = SensorModelParams::livoxAvia(8.0);
  p.min_coverage = 5;
  // A modest candidate set keeps the (ray-casting) baseline cheap in the
  // sanitizer build: 2 radii x 8 angles x 2 heights.
  p.angle_step_rad = 45.0 * 3.14159265358979323846 / 180.0;
  p.radius_samples = 2;
  p.height_samples = 2;
  p.max_viewpoints_per_cluster = 2;
  return p;
}

void checkSamplingSet(const vptest::World& w, const ViewpointSet& set, const SamplingViewpointParams& p) {
  const SensorModel sensor(p.sensor);
  std::map<std::uint64_t, std::set<vptest::KeyT>> cells_of;
  std::map<std::uint64_t, std::size_t> per_cluster;
  for (const auto& c : w.clusters)
    for (const auto& q : c.cellCentres()) cells_of[c.id].insert(vptest::keyOf(w.grid, q));
  for (const auto& vp : set.viewpoints) {
    vptest::checkViewpoint(vp, w.grid, sensor, p.min_clearance_m, p.min_coverage);
    EXPECT_EQ(vp.sphere_radius_m, 0.0);
    EXPECT_FALSE(vp.from_fallback);
    ASSERT_TRUE(cells_of.count(vp.cluster_id));
    for (const auto& q : vp.covered_cells) EXPECT_TRUE(cells_of[vp.cluster_id].count(vptest::keyOf(w.grid, q)));
    // On the cylinder around the centroid.
    const Vec3d d = vp.position - vp.sphere_center;
    const double rho = std::hypot(d.x(), d.y());
    EXPECT_GE(rho, p.min_radius_m - 1e-9);
    EXPECT_LE(rho, p.max_radius_m + 1e-9);
    EXPECT_GE(d.z(), p.min_height_m - 1e-9);
    EXPECT_LE(d.z(), p.max_height_m + 1e-9);
    ++per_cluster[vp.cluster_id];
  }
  for (const auto& kv : per_cluster) EXPECT_LE(kv.second, p.max_viewpoints_per_cluster);
  EXPECT_EQ(set.stats.spheres, 0u);
  EXPECT_TRUE(set.spheres.empty());
}

TEST(SamplingViewpoint, PropertiesOnRandomScenes) {
  const auto b = vptest::makeWorld(vptest::makeBuilding(14.0, 9.0, 3.0, 14, 21),
                                   {Vec3d(2.5, 2.0, 1.2), Vec3d(7.8, 6.5, 1.5)}, 5.0, 360, 90);
  const auto f = vptest::makeWorld(vptest::makeForest(16.0, 16.0, 4.0, 40, 22),
                                   {Vec3d(4.0, 4.0, 1.3), Vec3d(10.0, 9.0, 1.7)}, 5.0, 360, 90);
  for (const vptest::World* w : {b.get(), f.get()}) {
    const SamplingViewpointParams p = testParams();
    const auto set = SamplingViewpointGenerator(p).generate(w->clusters, w->grid);
    EXPECT_EQ(set.status, viewpoint::GeneratorStatus::Ok);
    EXPECT_GT(set.viewpoints.size(), 3u);
    EXPECT_GT(set.stats.rays_cast, 0u);
    EXPECT_GT(set.stats.candidates_evaluated, 0u);
    checkSamplingSet(*w, set, p);
    // Deterministic for a seed.
    const auto again = SamplingViewpointGenerator(p).generate(w->clusters, w->grid);
    ASSERT_EQ(again.viewpoints.size(), set.viewpoints.size());
    for (std::size_t i = 0; i < set.viewpoints.size(); ++i) {
      EXPECT_EQ(again.viewpoints[i].position, set.viewpoints[i].position);
      EXPECT_EQ(again.viewpoints[i].yaw_rad, set.viewpoints[i].yaw_rad);
      EXPECT_EQ(again.viewpoints[i].covered_cells, set.viewpoints[i].covered_cells);
    }
    EXPECT_EQ(again.stats.rays_cast, set.stats.rays_cast);
  }
}

TEST(SamplingViewpoint, EmptyAndNonFinite) {
  map::OccupancyGrid grid;
  const SamplingViewpointGenerator gen(testParams());
  EXPECT_EQ(gen.generate({}, grid).status, viewpoint::GeneratorStatus::NoFrontier);
  frontier::FrontierCluster c;
  c.keys.emplace_back(0, 0, 0);
  c.resolution_m = std::numeric_limits<double>::quiet_NaN();  // non-finite centre
  const auto s = gen.generate({c}, grid);
  EXPECT_EQ(s.stats.dropped_nonfinite, 1u);
  EXPECT_EQ(s.status, viewpoint::GeneratorStatus::NoFrontier);
}

TEST(SamplingViewpoint, ParamsValidateNamesField) {
  const auto expectThrow = [](SamplingViewpointParams p, const char* field) {
    try {
      SamplingViewpointGenerator g(p);
      ADD_FAILURE() << "no throw for " << field;
    } catch (const InvalidArgument& e) {
      EXPECT_NE(std::string(e.what()).find(field), std::string::npos) << e.what();
    }
  };
  SamplingViewpointParams p;
  p.min_radius_m = 0.0;
  expectThrow(p, "SamplingViewpointParams.min_radius_m");
  p = {};
  p.max_radius_m = 1.0;
  expectThrow(p, "SamplingViewpointParams.max_radius_m");
  p = {};
  p.radius_samples = 0;
  expectThrow(p, "SamplingViewpointParams.radius_samples");
  p = {};
  p.angle_step_rad = 0.0;
  expectThrow(p, "SamplingViewpointParams.angle_step_rad");
  p = {};
  p.max_height_m = -1.0;
  expectThrow(p, "SamplingViewpointParams.max_height_m");
  p = {};
  p.max_viewpoints_per_cluster = 0;
  expectThrow(p, "SamplingViewpointParams.max_viewpoints_per_cluster");
  p = {};
  p.min_coverage = 0;
  expectThrow(p, "SamplingViewpointParams.min_coverage");
}

}  // namespace
}  // namespace bubble
