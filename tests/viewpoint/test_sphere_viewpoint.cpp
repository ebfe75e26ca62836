#include <gtest/gtest.h>

#include <algorithm>
#include <map>
#include <numeric>
#include <random>
#include <set>

#include "bubble/viewpoint/sphere_viewpoint_generator.hpp"
#include "test_helpers.hpp"

namespace bubble {
namespace {

using viewpoint::SphereOutcome;
using viewpoint::SphereViewpointGenerator;
using viewpoint::SphereViewpointParams;
using viewpoint::ViewpointSet;
using vptest::World;

constexpr double kPi = 3.14159265358979323846;

std::unique_ptr<World> buildingWorld(unsigned seed) {
  const auto scene = vptest::makeBuilding(14.0, 9.0, 3.0, 14, seed);
  return vptest::makeWorld(scene, {Vec3d(2.5, 2.0, 1.2), Vec3d(7.8, 6.5, 1.5)}, 5.0, 360, 90);
}
std::unique_ptr<World> forestWorld(unsigned seed) {
  const auto scene = vptest::makeForest(16.0, 16.0, 4.0, 40, seed);
  return vptest::makeWorld(scene, {Vec3d(4.0, 4.0, 1.3), Vec3d(10.0, 9.0, 1.7)}, 5.0, 360, 90);
}

SphereViewpointParams testParams() {
  SphereViewpointParams p;
  p.sensor = SensorModelParams::livoxAvia(8.0);
  p.min_coverage = 5;
  return p;
}

void checkSphereSet(const World& w, const ViewpointSet& set, const SphereViewpointParams& p) {
  const SensorModel sensor(p.sensor);
  const SphereViewpointGenerator gen(p);
  ASSERT_EQ(set.stats.spheres, set.spheres.size());
  // Every sphere: radius as the brute-force nearest occupied centre gives, and
  // its closed ball meets no occupied cell box.
  for (const auto& s : set.spheres) {
    // Beyond cap + a cell diagonal the radius is the cap whatever the distance.
    const double d = vptest::nearestOccupiedCentre(w.grid, s.center, p.max_sphere_radius_m + 2.0 * w.grid.resolution());
    EXPECT_NEAR(s.radius_m, gen.sphereRadius(d, w.grid.resolution()), 1e-5);
    EXPECT_LE(s.radius_m, p.max_sphere_radius_m + 1e-12);
    EXPECT_LE(s.radius_m, 0.5 * p.sensor.max_range_m + 1e-12);
    EXPECT_TRUE(vptest::ballFreeOfOccupied(w.grid, s.center, s.radius_m))
        << "sphere at " << s.center.transpose() << " r " << s.radius_m;
  }
  // The queue was emptied in radius order: pop orders are a permutation, radii
  // non-increasing along it.
  std::vector<std::size_t> by_pop(set.spheres.size());
  std::vector<bool> seen(set.spheres.size(), false);
  for (std::size_t i = 0; i < set.spheres.size(); ++i) {
    const std::size_t o = set.spheres[i].pop_order;
    ASSERT_LT(o, set.spheres.size());
    ASSERT_FALSE(seen[o]);
    seen[o] = true;
    by_pop[o] = i;
  }
  // Passes run one after the other; within a pass, largest radius first.
  for (std::size_t o = 1; o < by_pop.size(); ++o) {
    const auto& prev = set.spheres[by_pop[o - 1]];
    const auto& cur = set.spheres[by_pop[o]];
    ASSERT_LE(prev.pass, cur.pass);
    if (prev.pass == cur.pass) {
      EXPECT_GE(prev.radius_m, cur.radius_m);
    }
  }
  for (const auto& s : set.spheres) {
    EXPECT_GE(s.pass, 0);
    EXPECT_LE(s.pass, p.refill_passes);
  }

  // Frontier cells of the input.
  std::set<vptest::KeyT> frontier;
  for (const auto& c : w.clusters)
    for (const auto& q : c.cellCentres()) frontier.insert(vptest::keyOf(w.grid, q));

  std::set<vptest::KeyT> removed;
  std::size_t fallback_spheres = 0, covered_total = 0;
  for (const auto& s : set.spheres) {
    const bool small = s.radius_m < p.small_sphere_threshold_m;
    if (s.outcome != SphereOutcome::CentreCovered && small) ++fallback_spheres;
    if (s.outcome == SphereOutcome::Viewpoint) {
      EXPECT_FALSE(small);
    }
    if (s.outcome == SphereOutcome::FallbackViewpoint) {
      EXPECT_TRUE(small);
    }
    if (s.viewpoint_index >= 0) {
      ASSERT_LT(static_cast<std::size_t>(s.viewpoint_index), set.viewpoints.size());
      const auto& vp = set.viewpoints[static_cast<std::size_t>(s.viewpoint_index)];
      EXPECT_EQ(vp.sphere_center, s.center);
      EXPECT_EQ(vp.from_fallback, small);
    }
  }
  EXPECT_EQ(set.stats.fallback_spheres, fallback_spheres);
  std::size_t leftover_total = 0;
  for (const auto& vp : set.viewpoints) {
    // FoV + range + an unoccluded castRay for every covered cell, including
    // the leftover claims.
    vptest::checkViewpoint(vp, w.grid, sensor, p.min_clearance_m, 1);
    ASSERT_LE(vp.leftover_cells, vp.coverage);
    if (!p.claim_leftovers) {
      EXPECT_EQ(vp.leftover_cells, 0u);
    }
    leftover_total += vp.leftover_cells;
    const std::size_t own = vp.coverage - vp.leftover_cells;  // the Alg. 1 removal set
    EXPECT_GE(own, p.min_coverage);
    EXPECT_EQ(vp.from_fallback, vp.sphere_radius_m < p.small_sphere_threshold_m);
    if (!vp.from_fallback) {
      // On the sphere surface; the removal set lies inside the sphere, and a
      // leftover claim outside it (inside and in view, it would have been
      // removed when the viewpoint was emitted).
      EXPECT_NEAR((vp.position - vp.sphere_center).norm(), vp.sphere_radius_m, 1e-9);
      for (std::size_t i = 0; i < vp.covered_cells.size(); ++i) {
        const double d = (vp.covered_cells[i] - vp.sphere_center).norm();
        if (i < own) {
          EXPECT_LE(d, vp.sphere_radius_m + 1e-9);
        } else {
          EXPECT_GT(d, vp.sphere_radius_m - 1e-9);
        }
      }
    } else {
      const double rin = std::max(vp.sphere_radius_m, p.fallback_min_radius_m);
      const double d = (vp.position - vp.sphere_center).norm();
      EXPECT_GE(d, rin - 1e-9);
      EXPECT_LE(d, p.fallback_shell_factor * rin + 1e-9);
    }
    for (const Vec3d& q : vp.covered_cells) {
      const auto k = vptest::keyOf(w.grid, q);
      EXPECT_TRUE(frontier.count(k)) << "covered cell is not a frontier cell";
      EXPECT_TRUE(removed.insert(k).second) << "cell in two removal sets";
    }
    covered_total += vp.coverage;
  }
  EXPECT_EQ(set.stats.covered_cells, covered_total);
  EXPECT_EQ(set.stats.leftover_cells, leftover_total);
  EXPECT_LE(set.stats.candidates_evaluated, set.stats.candidates_sampled);
  EXPECT_LE(set.stats.candidates_rejected, set.stats.candidates_sampled);
}

void expectSame(const ViewpointSet& a, const ViewpointSet& b) {
  ASSERT_EQ(a.viewpoints.size(), b.viewpoints.size());
  for (std::size_t i = 0; i < a.viewpoints.size(); ++i) {
    EXPECT_EQ(a.viewpoints[i].position, b.viewpoints[i].position);
    EXPECT_EQ(a.viewpoints[i].yaw_rad, b.viewpoints[i].yaw_rad);
    EXPECT_EQ(a.viewpoints[i].covered_cells, b.viewpoints[i].covered_cells);
  }
  EXPECT_EQ(a.stats.rays_cast, b.stats.rays_cast);
  EXPECT_EQ(a.stats.candidates_evaluated, b.stats.candidates_evaluated);
}

TEST(SphereViewpoint, PropertiesOnRandomBuildings) {
  for (unsigned seed : {1u, 2u, 3u}) {
    SCOPED_TRACE(seed);
    const auto w = buildingWorld(seed);
    ASSERT_GT(w->frontier_cells, 500u);
    SphereViewpointParams p = testParams();
    p.seed = seed;
    const auto set = SphereViewpointGenerator(p).generate(w->clusters, w->tree, w->grid);
    EXPECT_EQ(set.status, viewpoint::GeneratorStatus::Ok);
    EXPECT_GT(set.viewpoints.size(), 3u);
    checkSphereSet(*w, set, p);
  }
}

TEST(SphereViewpoint, PropertiesOnRandomForests) {
  for (unsigned seed : {4u, 5u}) {
    SCOPED_TRACE(seed);
    const auto w = forestWorld(seed);
    ASSERT_GT(w->frontier_cells, 500u);
    SphereViewpointParams p = testParams();
    p.seed = seed;
    p.small_sphere_threshold_m = 0.8;  // exercise the fallback more
    const auto set = SphereViewpointGenerator(p).generate(w->clusters, w->tree, w->grid);
    EXPECT_EQ(set.status, viewpoint::GeneratorStatus::Ok);
    EXPECT_GT(set.stats.fallback_spheres, 0u);
    EXPECT_GT(set.stats.rays_cast, 0u);
    checkSphereSet(*w, set, p);
  }
}

// refill_passes = 0 is the paper's Alg. 1 exactly: one down-sampling, one
// queue; a refill pass only adds viewpoints (and never loses coverage).
TEST(SphereViewpoint, RefillPassOnlyAdds) {
  const auto w = buildingWorld(9);
  SphereViewpointParams p = testParams();
  p.claim_leftovers = false;  // Alg. 1 and its refill passes alone
  p.refill_passes = 0;
  const auto one = SphereViewpointGenerator(p).generate(w->clusters, w->tree, w->grid);
  for (const auto& s : one.spheres) EXPECT_EQ(s.pass, 0);
  checkSphereSet(*w, one, p);
  p.refill_passes = 2;
  const auto three = SphereViewpointGenerator(p).generate(w->clusters, w->tree, w->grid);
  checkSphereSet(*w, three, p);
  ASSERT_GE(three.viewpoints.size(), one.viewpoints.size());
  for (std::size_t i = 0; i < one.viewpoints.size(); ++i)
    EXPECT_EQ(three.viewpoints[i].position, one.viewpoints[i].position);
  EXPECT_GE(three.stats.covered_cells, one.stats.covered_cells);
}

// The leftover claim only adds: the same viewpoints (position, yaw, removal
// set in the same order), then cells nobody covered, each seen by a ray.
TEST(SphereViewpoint, LeftoverClaimOnlyAdds) {
  for (unsigned seed : {12u, 13u}) {
    SCOPED_TRACE(seed);
    const auto w = seed == 12u ? buildingWorld(seed) : forestWorld(seed);
    SphereViewpointParams p = testParams();
    p.claim_leftovers = false;
    const auto off = SphereViewpointGenerator(p).generate(w->clusters, w->tree, w->grid);
    p.claim_leftovers = true;
    const auto on = SphereViewpointGenerator(p).generate(w->clusters, w->tree, w->grid);
    checkSphereSet(*w, on, p);
    ASSERT_EQ(on.viewpoints.size(), off.viewpoints.size());
    std::set<vptest::KeyT> off_cells;
    for (const auto& vp : off.viewpoints)
      for (const Vec3d& q : vp.covered_cells) off_cells.insert(vptest::keyOf(w->grid, q));
    for (std::size_t i = 0; i < on.viewpoints.size(); ++i) {
      const auto& a = on.viewpoints[i];
      const auto& b = off.viewpoints[i];
      EXPECT_EQ(a.position, b.position);
      EXPECT_EQ(a.yaw_rad, b.yaw_rad);
      ASSERT_EQ(a.coverage - a.leftover_cells, b.coverage);
      for (std::size_t k = 0; k < b.coverage; ++k) EXPECT_EQ(a.covered_cells[k], b.covered_cells[k]);
      for (std::size_t k = b.coverage; k < a.coverage; ++k)
        EXPECT_FALSE(off_cells.count(vptest::keyOf(w->grid, a.covered_cells[k])));
    }
    EXPECT_GT(on.stats.leftover_cells, 0u);
    EXPECT_EQ(on.stats.covered_cells, off.stats.covered_cells + on.stats.leftover_cells);
    EXPECT_GT(on.stats.rays_cast, off.stats.rays_cast);
  }
}

TEST(SphereViewpoint, NoRayCastingWithoutSmallSpheres) {
  const auto w = buildingWorld(7);
  SphereViewpointParams p = testParams();
  p.small_sphere_threshold_m = 0.0;
  p.claim_leftovers = false;  // the leftover claim casts rays by design
  const auto set = SphereViewpointGenerator(p).generate(w->clusters, w->tree, w->grid);
  EXPECT_EQ(set.stats.fallback_spheres, 0u);
  EXPECT_EQ(set.stats.rays_cast, 0u);
  for (const auto& vp : set.viewpoints) EXPECT_FALSE(vp.from_fallback);
  checkSphereSet(*w, set, p);
}

// The paper's central claim, checked directly: from any point of a sphere's
// surface, every frontier cell inside the sphere is unoccluded (ray casting
// on the grid), for random surface points and all inside cells.
TEST(SphereViewpoint, SphereSurfaceSeesEveryInsideCellUnoccluded) {
  const auto w = forestWorld(11);
  SphereViewpointParams p = testParams();
  const auto set = SphereViewpointGenerator(p).generate(w->clusters, w->tree, w->grid);
  std::vector<Vec3d> cells;
  for (const auto& c : w->clusters)
    for (const Vec3d& q : c.cellCentres()) cells.push_back(q);
  std::mt19937 rng(3);
  std::normal_distribution<double> n(0.0, 1.0);
  std::size_t rays = 0;
  for (std::size_t s = 0; s < set.spheres.size(); s += 3) {
    const auto& sp = set.spheres[s];
    for (int k = 0; k < 4; ++k) {
      Vec3d u(n(rng), n(rng), n(rng));
      u.normalize();
      const Vec3d a = sp.center + sp.radius_m * u;
      for (const Vec3d& q : cells)
        if ((q - sp.center).norm() <= sp.radius_m) {
          ++rays;
          ASSERT_FALSE(w->grid.castRay(a, q, false).blocked) << "sphere " << s;
        }
    }
  }
  EXPECT_GT(rays, 1000u);
}

TEST(SphereViewpoint, DeterministicBySeed) {
  const auto w = forestWorld(6);
  SphereViewpointParams p = testParams();
  p.seed = 42;
  const SphereViewpointGenerator gen(p);
  const auto a = gen.generate(w->clusters, w->tree, w->grid);
  const auto b = gen.generate(w->clusters, w->tree, w->grid);
  expectSame(a, b);
  // The ObstacleDistance overload with the same distances gives the same result.
  const viewpoint::ObstacleDistance dist = [&](const Vec3d& q, double) { return *w->tree.nearestDistance(q); };
  expectSame(a, gen.generate(w->clusters, dist, w->grid));
  // Another seed rotates the surface samples: positions differ somewhere.
  p.seed = 43;
  const auto c = SphereViewpointGenerator(p).generate(w->clusters, w->tree, w->grid);
  bool differs = c.viewpoints.size() != a.viewpoints.size();
  for (std::size_t i = 0; !differs && i < a.viewpoints.size(); ++i)
    differs = a.viewpoints[i].position != c.viewpoints[i].position;
  EXPECT_TRUE(differs);
}

// Fallback exactly below the threshold: sweep thresholds over the sphere radii.
TEST(SphereViewpoint, FallbackExactlyBelowThreshold) {
  const auto w = forestWorld(8);
  for (double thr : {0.0, 0.3, 0.6, 1.0, 2.9}) {
    SCOPED_TRACE(thr);
    SphereViewpointParams p = testParams();
    p.small_sphere_threshold_m = thr;
    p.claim_leftovers = false;  // rays only from the fallback
    const auto set = SphereViewpointGenerator(p).generate(w->clusters, w->tree, w->grid);
    std::size_t expected = 0;
    for (const auto& s : set.spheres)
      if (s.outcome != SphereOutcome::CentreCovered && s.radius_m < thr) ++expected;
    EXPECT_EQ(set.stats.fallback_spheres, expected);
    for (const auto& vp : set.viewpoints) EXPECT_EQ(vp.from_fallback, vp.sphere_radius_m < thr);
    if (thr == 0.0) {
      EXPECT_EQ(set.stats.rays_cast, 0u);
    }
  }
}

// In open space with one flat frontier patch, the chosen yaw must see (almost)
// as many cells as the best yaw of a brute-force exact search at that position.
TEST(SphereViewpoint, YawSearchNearOptimal) {
  map::OccupancyGrid grid;
  // Free slab, a frontier wall of cells at x = 3 (unknown beyond).
  for (int x = -20; x < 30; ++x)
    for (int y = -30; y < 30; ++y)
      for (int z = 0; z < 30; ++z) grid.setCellState(map::CellKey(x, y, z), map::CellState::Free);
  frontier::FrontierCluster cl;
  cl.id = 7;
  for (int y = -10; y < 10; ++y)
    for (int z = 5; z < 25; ++z) cl.keys.emplace_back(29, y, z);
  cl.resolution_m = grid.resolution();
  kdtree::IkdTree<Vec3f> tree;  // no obstacles: radius = cap
  SphereViewpointParams p = testParams();
  p.max_sphere_radius_m = 1.5;
  const auto set = SphereViewpointGenerator(p).generate({cl}, tree, grid);
  ASSERT_FALSE(set.viewpoints.empty());
  const auto& vp = set.viewpoints.front();
  const SensorModel sensor(p.sensor);
  std::size_t best = 0;
  for (int k = 0; k < 3600; ++k) {
    const double yaw = 2.0 * kPi * k / 3600;
    std::size_t n = 0;
    for (const Vec3d& q : cl.cellCentres())
      if ((q - vp.sphere_center).norm() <= vp.sphere_radius_m && sensor.inView(vp.position, yaw, q)) ++n;
    best = std::max(best, n);
  }
  EXPECT_GE(vp.coverage + best / 20 + 1, best);
  EXPECT_EQ(vp.cluster_id, 7u);
}

TEST(SphereViewpoint, EmptyAndNonFiniteInput) {
  const auto w = buildingWorld(1);
  const SphereViewpointGenerator gen(testParams());
  const auto empty = gen.generate({}, w->tree, w->grid);
  EXPECT_EQ(empty.status, viewpoint::GeneratorStatus::NoFrontier);
  EXPECT_TRUE(empty.viewpoints.empty());
  EXPECT_STREQ(viewpoint::toString(empty.status), "NoFrontier");

  auto clusters = w->clusters;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  // Cell centres come from keys * resolution_m: a hand-made cluster with a
  // non-finite resolution has non-finite centres (dropped and counted).
  frontier::FrontierCluster bad = clusters.front();
  bad.id = clusters.back().id + 1;
  bad.keys.resize(2);
  bad.resolution_m = nan;
  clusters.push_back(bad);
  const auto a = gen.generate(clusters, w->tree, w->grid);
  const auto b = gen.generate(w->clusters, w->tree, w->grid);
  EXPECT_EQ(a.stats.dropped_nonfinite, 2u);
  EXPECT_EQ(a.stats.frontier_cells, b.stats.frontier_cells);
  expectSame(a, b);

  // An empty kd-tree (no obstacle seen): every radius is the cap.
  kdtree::IkdTree<Vec3f> none;
  const auto c = gen.generate(w->clusters, none, w->grid);
  for (const auto& s : c.spheres) EXPECT_DOUBLE_EQ(s.radius_m, std::min(3.0, 0.5 * 8.0));
}

TEST(SphereViewpoint, ParamsValidateNamesField) {
  const auto expectThrow = [](SphereViewpointParams p, const char* field) {
    try {
      SphereViewpointGenerator g(p);
      ADD_FAILURE() << "no throw for " << field;
    } catch (const InvalidArgument& e) {
      EXPECT_NE(std::string(e.what()).find(field), std::string::npos) << e.what();
    }
  };
  SphereViewpointParams p;
  p.center_downsample_m = 0.0;
  expectThrow(p, "SphereViewpointParams.center_downsample_m");
  p = {};
  p.max_sphere_radius_m = -1;
  expectThrow(p, "SphereViewpointParams.max_sphere_radius_m");
  p = {};
  p.small_sphere_threshold_m = 10.0;
  expectThrow(p, "SphereViewpointParams.small_sphere_threshold_m");
  p = {};
  p.azimuth_samples = 0;
  expectThrow(p, "SphereViewpointParams.azimuth_samples");
  p = {};
  p.elevation_samples = 0;
  expectThrow(p, "SphereViewpointParams.elevation_samples");
  p = {};
  p.yaw_resolution_rad = 0.0;
  expectThrow(p, "SphereViewpointParams.yaw_resolution_rad");
  p = {};
  p.min_clearance_m = std::numeric_limits<double>::quiet_NaN();
  expectThrow(p, "SphereViewpointParams.min_clearance_m");
  p = {};
  p.min_coverage = 0;
  expectThrow(p, "SphereViewpointParams.min_coverage");
  p = {};
  p.fallback_shell_factor = 0.5;
  expectThrow(p, "SphereViewpointParams.fallback_shell_factor");
  p = {};
  p.leftover_max_rays = 0;
  expectThrow(p, "SphereViewpointParams.leftover_max_rays");
  p = {};
  p.leftover_max_distance_m = -1.0;
  expectThrow(p, "SphereViewpointParams.leftover_max_distance_m");
  p = {};
  p.sensor.max_range_m = -1.0;
  expectThrow(p, "SensorModelParams.max_range_m");
}


// ---------------------------------------------------------------- reuse()

namespace {

// Brute-force oracle of SphereViewpointGenerator::reuse: the same greedy
// order and quota, every kept cell tested by castRay (no sphere shortcut),
// the clearance from the brute-force nearest occupied centre, cell sets in
// std::set. reuse() must keep the same viewpoints with the same cells.
struct OracleKept {
  std::size_t source;
  std::vector<Vec3d> cells;
};
std::vector<OracleKept> reuseOracle(const std::vector<viewpoint::Viewpoint>& prev,
                                    const std::vector<frontier::FrontierCluster>& fresh, const World& w,
                                    const SphereViewpointParams& p) {
  const double res = w.grid.resolution();
  const double half_diag = 0.5 * std::sqrt(3.0) * res;
  std::set<vptest::KeyT> live, claimed;
  for (const auto& c : fresh)
    for (const auto& k : c.keys) live.insert(vptest::KeyT(k.x, k.y, k.z));
  const auto quota = [&](const viewpoint::Viewpoint& v) {
    return std::max(p.min_coverage, static_cast<std::size_t>(std::ceil(p.reuse_min_live_fraction * v.coverage - 1e-9)));
  };
  std::vector<std::pair<std::size_t, std::size_t>> order;
  for (std::size_t i = 0; i < prev.size(); ++i) {
    std::size_t n = 0;
    for (const Vec3d& q : prev[i].covered_cells) n += live.count(vptest::keyOf(w.grid, q));
    if (n >= quota(prev[i])) order.emplace_back(n, i);
  }
  std::sort(order.begin(), order.end(),
            [](const auto& a, const auto& b) { return a.first != b.first ? a.first > b.first : a.second < b.second; });
  std::vector<OracleKept> out;
  for (const auto& [n, i] : order) {
    const auto& v = prev[i];
    const double d = vptest::nearestOccupiedCentre(w.grid, v.position, p.min_clearance_m + 2.0 * res);
    if (!w.grid.isFree(v.position) || !(d - half_diag > p.min_clearance_m)) continue;
    OracleKept k{i, {}};
    for (const Vec3d& q : v.covered_cells) {
      const auto key = vptest::keyOf(w.grid, q);
      if (!live.count(key) || claimed.count(key)) continue;
      if (w.grid.castRay(v.position, q, /*unknown_blocks=*/false).blocked) continue;
      k.cells.push_back(q);
    }
    if (k.cells.size() < quota(v)) continue;
    for (const Vec3d& q : k.cells) claimed.insert(vptest::keyOf(w.grid, q));
    out.push_back(std::move(k));
  }
  return out;
}

// The properties of a reuse() result against the map it was run on.
void checkReuse(const World& w, const std::vector<viewpoint::Viewpoint>& prev,
                const std::vector<frontier::FrontierCluster>& fresh, const viewpoint::ReuseResult& r,
                const SphereViewpointParams& p) {
  const SensorModel sensor(p.sensor);
  std::set<vptest::KeyT> fresh_cells, seen;
  for (const auto& c : fresh)
    for (const auto& k : c.keys) fresh_cells.insert(vptest::KeyT(k.x, k.y, k.z));
  std::size_t claimed = 0;
  for (const auto& kv : r.kept) {
    ASSERT_LT(kv.source, prev.size());
    ASSERT_LT(kv.cluster, fresh.size());
    const auto& v = kv.viewpoint;
    const auto& old = prev[kv.source];
    // Safe, in view and unoccluded on the current map, enough cells.
    vptest::checkViewpoint(v, w.grid, sensor, p.min_clearance_m, p.min_coverage);
    EXPECT_GE(static_cast<double>(v.coverage), p.reuse_min_live_fraction * static_cast<double>(old.coverage) - 1e-9);
    EXPECT_EQ(v.position, old.position);
    EXPECT_EQ(v.yaw_rad, old.yaw_rad);
    EXPECT_EQ(v.cluster_id, fresh[kv.cluster].id);
    // Its cells: a subsequence of its old cells, all fresh, disjoint from the
    // other kept viewpoints'; the leftover tail stays the tail.
    std::size_t at = 0, leftovers = 0;
    const std::size_t first_leftover = old.coverage - old.leftover_cells;
    std::map<std::uint64_t, std::size_t> per_cluster;
    for (const Vec3d& q : v.covered_cells) {
      while (at < old.covered_cells.size() && old.covered_cells[at] != q) ++at;
      ASSERT_LT(at, old.covered_cells.size()) << "not one of its old cells, in order";
      leftovers += at >= first_leftover ? 1 : 0;
      const auto key = vptest::keyOf(w.grid, q);
      EXPECT_TRUE(fresh_cells.count(key));
      EXPECT_TRUE(seen.insert(key).second) << "cell claimed twice";
      for (const auto& c : fresh)
        if (std::binary_search(c.keys.begin(), c.keys.end(), w.grid.coordToKey(q))) ++per_cluster[c.id];
    }
    EXPECT_EQ(v.leftover_cells, leftovers);
    std::size_t best = 0;
    for (const auto& pc : per_cluster) best = std::max(best, pc.second);
    EXPECT_EQ(per_cluster[v.cluster_id], best) << "not attached to the cluster holding most of its cells";
    claimed += v.coverage;
  }
  EXPECT_EQ(r.cells_claimed, claimed);
  // The residual and the kept cells partition the fresh cells; the residual
  // keeps the clusters' order, ids and sorted keys.
  std::size_t ri = 0;
  for (const auto& c : r.residual) {
    while (ri < fresh.size() && fresh[ri].id != c.id) ++ri;
    ASSERT_LT(ri, fresh.size()) << "residual cluster not in fresh order";
    EXPECT_FALSE(c.keys.empty());
    EXPECT_TRUE(std::is_sorted(c.keys.begin(), c.keys.end()));
    for (const auto& k : c.keys) {
      EXPECT_TRUE(std::binary_search(fresh[ri].keys.begin(), fresh[ri].keys.end(), k));
      EXPECT_TRUE(seen.insert(vptest::KeyT(k.x, k.y, k.z)).second) << "residual cell also claimed";
    }
  }
  EXPECT_EQ(seen, fresh_cells) << "a fresh cell neither claimed nor in the residual";
  // The same as the brute-force oracle.
  const auto oracle = reuseOracle(prev, fresh, w, p);
  ASSERT_EQ(oracle.size(), r.kept.size());
  for (std::size_t i = 0; i < oracle.size(); ++i) {
    EXPECT_EQ(oracle[i].source, r.kept[i].source);
    EXPECT_EQ(oracle[i].cells, r.kept[i].viewpoint.covered_cells);
  }
}

}  // namespace

// An unchanged map: every viewpoint is kept with all its cells, and the
// residual is exactly what the viewpoints did not cover.
TEST(SphereViewpointReuse, UnchangedMapKeepsEverything) {
  const auto w = forestWorld(21);
  SphereViewpointParams p = testParams();
  p.small_sphere_threshold_m = 0.8;  // fallback viewpoints (ray-cast cells) too
  const SphereViewpointGenerator gen(p);
  const auto set = gen.generate(w->clusters, w->tree, w->grid);
  ASSERT_GT(set.viewpoints.size(), 3u);
  ASSERT_GT(set.stats.fallback_spheres, 0u);
  const auto r = gen.reuse(set.viewpoints, {}, w->clusters, w->tree, w->grid);
  checkReuse(*w, set.viewpoints, w->clusters, r, p);
  ASSERT_EQ(r.kept.size(), set.viewpoints.size());
  std::set<std::size_t> sources;
  for (const auto& k : r.kept) {
    sources.insert(k.source);
    EXPECT_EQ(k.viewpoint.covered_cells, set.viewpoints[k.source].covered_cells);
  }
  EXPECT_EQ(sources.size(), set.viewpoints.size());
  EXPECT_EQ(r.cells_claimed, set.stats.covered_cells);
  std::size_t residual = 0;
  for (const auto& c : r.residual) residual += c.keys.size();
  EXPECT_EQ(residual, set.stats.frontier_cells - set.stats.covered_cells);
  // Off: nothing kept, the input as residual.
  p.reuse_min_live_fraction = 0.0;
  const auto off = SphereViewpointGenerator(p).reuse(set.viewpoints, {}, w->clusters, w->tree, w->grid);
  EXPECT_TRUE(off.kept.empty());
  ASSERT_EQ(off.residual.size(), w->clusters.size());
  for (std::size_t i = 0; i < off.residual.size(); ++i) EXPECT_EQ(off.residual[i].keys, w->clusters[i].keys);
}

// After more scans (new obstacles, cells observed, clusters re-made with new
// ids): the kept viewpoints are safe and see their cells on the new map,
// meet the live-fraction quota, claim disjoint cells, and with the residual
// partition the new frontier; the same as the brute-force oracle.
TEST(SphereViewpointReuse, ChangedMapMatchesBruteForce) {
  for (unsigned seed : {22u, 23u, 24u}) {
    SCOPED_TRACE(seed);
    const bool forest = seed != 23u;
    const auto scene = forest ? vptest::makeForest(16.0, 16.0, 4.0, 40, seed)
                              : vptest::makeBuilding(14.0, 9.0, 3.0, 14, seed);
    std::vector<Vec3d> origins = forest ? std::vector<Vec3d>{Vec3d(4.0, 4.0, 1.3), Vec3d(10.0, 9.0, 1.7)}
                                        : std::vector<Vec3d>{Vec3d(2.5, 2.0, 1.2)};
    const auto before = vptest::makeWorld(scene, origins, 5.0, 360, 90);
    origins.push_back(forest ? Vec3d(7.0, 6.0, 1.5) : Vec3d(7.8, 6.5, 1.5));
    const auto after = vptest::makeWorld(scene, origins, 5.0, 360, 90);
    SphereViewpointParams p = testParams();
    p.small_sphere_threshold_m = 0.8;
    const SphereViewpointGenerator gen(p);
    const auto set = gen.generate(before->clusters, before->tree, before->grid);
    ASSERT_GT(set.viewpoints.size(), 3u);
    const auto r = gen.reuse(set.viewpoints, {}, after->clusters, after->tree, after->grid);
    checkReuse(*after, set.viewpoints, after->clusters, r, p);
    // The scene changed enough to drop some, and kept some.
    EXPECT_GT(r.kept.size(), 0u);
    EXPECT_LT(r.kept.size(), set.viewpoints.size());
    EXPECT_GT(r.rays_cast, 0u);
    // generated_coverage raises the quota: a stricter keep set.
    std::vector<std::size_t> gen_cov;
    for (const auto& v : set.viewpoints) gen_cov.push_back(2 * v.coverage);
    const auto strict = gen.reuse(set.viewpoints, gen_cov, after->clusters, after->tree, after->grid);
    EXPECT_LE(strict.kept.size(), r.kept.size());
    for (const auto& k : strict.kept)
      EXPECT_GE(static_cast<double>(k.viewpoint.coverage), 0.5 * 2.0 * set.viewpoints[k.source].coverage - 1e-9);
    // A generate() over the residual never covers a kept cell.
    const auto rest = gen.generate(r.residual, after->tree, after->grid);
    std::set<vptest::KeyT> kept_cells;
    for (const auto& k : r.kept)
      for (const Vec3d& q : k.viewpoint.covered_cells) kept_cells.insert(vptest::keyOf(after->grid, q));
    for (const auto& v : rest.viewpoints)
      for (const Vec3d& q : v.covered_cells) EXPECT_FALSE(kept_cells.count(vptest::keyOf(after->grid, q)));
  }
}

TEST(SphereViewpointReuse, BadInputIsNamed) {
  SphereViewpointParams p = testParams();
  p.reuse_min_live_fraction = 1.5;
  try {
    SphereViewpointGenerator g(p);
    FAIL() << "no throw";
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("SphereViewpointParams.reuse_min_live_fraction"), std::string::npos);
  }
  const auto w = buildingWorld(25);
  const SphereViewpointGenerator gen(testParams());
  const auto set = gen.generate(w->clusters, w->tree, w->grid);
  ASSERT_FALSE(set.viewpoints.empty());
  EXPECT_THROW(gen.reuse(set.viewpoints, {1, 2}, w->clusters, w->tree, w->grid), InvalidArgument);
  // Nothing offered, or nothing fresh: nothing kept.
  EXPECT_TRUE(gen.reuse({}, {}, w->clusters, w->tree, w->grid).kept.empty());
  const auto none = gen.reuse(set.viewpoints, {}, {}, w->tree, w->grid);
  EXPECT_TRUE(none.kept.empty());
  EXPECT_TRUE(none.residual.empty());
}

}  // namespace
}  // namespace bubble
