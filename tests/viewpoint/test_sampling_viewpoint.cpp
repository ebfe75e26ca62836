#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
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

// Brute-force oracle of FUEL's candidate ranking (the part the generator
// prunes): every candidate of the cylinder scored with SensorModel::inView
// and OccupancyGrid::castRay on every cell at its average yaw, the best k by
// (score desc, sampling order asc) with score > 0; the emitted viewpoints of
// a cluster must be at exactly those of them that reach min_coverage, and
// cover exactly the cells in view and unoccluded at the emitted yaw.
TEST(SamplingViewpoint, RankingMatchesBruteForce) {
  const auto f = vptest::makeWorld(vptest::makeForest(14.0, 14.0, 4.0, 30, 31),
                                   {Vec3d(4.0, 4.0, 1.3), Vec3d(9.0, 8.0, 1.6)}, 5.0, 360, 90);
  for (std::size_t k : {1u, 3u}) {
    SamplingViewpointParams p = testParams();
    p.max_viewpoints_per_cluster = k;
    const SensorModel sensor(p.sensor);
    const auto set = SamplingViewpointGenerator(p).generate(f->clusters, f->grid);
    ASSERT_EQ(set.status, viewpoint::GeneratorStatus::Ok);
    std::size_t clusters_checked = 0;
    for (const auto& cl : f->clusters) {
      if (cl.size() < p.min_coverage) continue;
      Vec3d centroid = Vec3d::Zero();
      for (const Vec3d& q : cl.cellCentres()) centroid += q;
      centroid /= static_cast<double>(cl.size());
      struct Cand {
        Vec3d p;
        std::size_t score, order;
      };
      std::vector<Cand> cands;
      const double phase = [&] {
        // The generator's per-cluster phase (SplitMix64 of (seed, id)).
        std::uint64_t z = p.seed + 0x9E3779B97F4A7C15ull * (cl.id + 1);
        z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
        z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
        z ^= z >> 31;
        return static_cast<double>(z >> 11) * (1.0 / 9007199254740992.0) * p.angle_step_rad;
      }();
      const int n_angles = static_cast<int>(std::floor(2.0 * 3.14159265358979323846 / p.angle_step_rad + 1e-9));
      std::size_t order = 0;
      for (int ri = 0; ri < p.radius_samples; ++ri) {
        const double rho = p.min_radius_m + (p.max_radius_m - p.min_radius_m) * ri / (p.radius_samples - 1);
        for (int ai = 0; ai < n_angles; ++ai) {
          const double a = phase + ai * p.angle_step_rad;
          for (int hi = 0; hi < p.height_samples; ++hi, ++order) {
            const double h = p.min_height_m + (p.max_height_m - p.min_height_m) * hi / (p.height_samples - 1);
            const Vec3d c = centroid + Vec3d(rho * std::cos(a), rho * std::sin(a), h);
            if (!f->grid.isFree(c) || f->grid.isOccupiedInflated(c, p.min_clearance_m)) continue;
            double sx = 0.0, sy = 0.0;
            for (const Vec3d& q : cl.cellCentres()) {
              const double dx = q.x() - c.x(), dy = q.y() - c.y(), n = std::hypot(dx, dy);
              if (n > 0.0) {
                sx += dx / n;
                sy += dy / n;
              }
            }
            double yaw = std::atan2(sy, sx);
            if (yaw < 0.0) yaw += 2.0 * 3.14159265358979323846;
            std::size_t score = 0;
            for (const Vec3d& q : cl.cellCentres())
              if (sensor.inView(c, yaw, q) && !f->grid.castRay(c, q, false).blocked) ++score;
            cands.push_back({c, score, order});
          }
        }
      }
      std::stable_sort(cands.begin(), cands.end(), [](const Cand& a, const Cand& b) {
        return a.score != b.score ? a.score > b.score : a.order < b.order;
      });
      std::vector<Vec3d> best;
      for (std::size_t i = 0; i < std::min(k, cands.size()) && cands[i].score > 0; ++i) best.push_back(cands[i].p);
      std::vector<const viewpoint::Viewpoint*> emitted;
      for (const auto& vp : set.viewpoints)
        if (vp.cluster_id == cl.id) emitted.push_back(&vp);
      ASSERT_LE(emitted.size(), best.size()) << "cluster " << cl.id;
      for (const auto* vp : emitted) {
        EXPECT_NE(std::find(best.begin(), best.end(), vp->position), best.end())
            << "cluster " << cl.id << ": emitted viewpoint is not among the brute-force best " << k;
        std::vector<Vec3d> covered;
        for (const Vec3d& q : cl.cellCentres())
          if (sensor.inView(vp->position, vp->yaw_rad, q) && !f->grid.castRay(vp->position, q, false).blocked)
            covered.push_back(q);
        EXPECT_EQ(vp->covered_cells, covered) << "cluster " << cl.id;
      }
      // A best candidate not emitted fell short of min_coverage at every
      // yaw tried: at its scoring yaw it saw fewer than min_coverage.
      if (emitted.size() < best.size()) {
        for (std::size_t i = 0; i < best.size(); ++i) {
          bool found = false;
          for (const auto* vp : emitted) found = found || vp->position == best[i];
          if (!found) {
            EXPECT_LT(cands[i].score, p.min_coverage) << "cluster " << cl.id;
          }
        }
      }
      ++clusters_checked;
    }
    EXPECT_GT(clusters_checked, 3u);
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
