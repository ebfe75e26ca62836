#include <gtest/gtest.h>

#include <algorithm>
#include <map>
#include <numeric>
#include <random>
#include <set>
#include <tuple>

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

// ------------------------------------------------- reuse() with a history

namespace {

using viewpoint::OccupiedLog;
using viewpoint::ReuseCheck;
using viewpoint::ReuseHistory;
using viewpoint::ReuseResult;

// Marks `k` occupied on the map, the kd-tree and the log (a no-op when it is
// already occupied, as MapChange::newly_occupied lists only changes).
void occupy(World& w, OccupiedLog& log, const map::CellKey& k, std::uint64_t epoch) {
  if (w.grid.isOccupied(k)) return;
  w.grid.setCellState(k, map::CellState::Occupied);
  w.tree.insert({w.grid.keyToCoord(k).cast<float>()});
  log.add(k, epoch);
}

// reuse() with and without the history give the same result, field by field.
void expectSameResult(const ReuseResult& a, const ReuseResult& b) {
  ASSERT_EQ(a.kept.size(), b.kept.size());
  for (std::size_t i = 0; i < a.kept.size(); ++i) {
    const auto& x = a.kept[i];
    const auto& y = b.kept[i];
    EXPECT_EQ(x.source, y.source);
    EXPECT_EQ(x.cluster, y.cluster);
    EXPECT_EQ(x.viewpoint.covered_cells, y.viewpoint.covered_cells);
    EXPECT_EQ(x.viewpoint.coverage, y.viewpoint.coverage);
    EXPECT_EQ(x.viewpoint.leftover_cells, y.viewpoint.leftover_cells);
    EXPECT_EQ(x.viewpoint.cluster_id, y.viewpoint.cluster_id);
    EXPECT_EQ(x.viewpoint.position, y.viewpoint.position);
  }
  ASSERT_EQ(a.residual.size(), b.residual.size());
  for (std::size_t i = 0; i < a.residual.size(); ++i) {
    EXPECT_EQ(a.residual[i].id, b.residual[i].id);
    EXPECT_EQ(a.residual[i].keys, b.residual[i].keys);
  }
  EXPECT_EQ(a.cells_claimed, b.cells_claimed);
  EXPECT_EQ(a.rejected_position, b.rejected_position);
  EXPECT_EQ(a.rejected_coverage, b.rejected_coverage);
}

}  // namespace

// Random scenes, random occupied insertions (most on the viewpoints' rays,
// some near their positions and spheres, some anywhere) and removals over
// several rounds, the kept viewpoints handed back with their checks: reuse()
// with the history gives exactly what casting every ray gives, and what the
// brute-force oracle gives; it does skip rays and queries.
TEST(SphereViewpointReuse, HistorySkipsGiveTheCastResult) {
  std::size_t skipped = 0, cast = 0, queries_skipped = 0;
  for (unsigned seed : {31u, 32u}) {
    SCOPED_TRACE(seed);
    const bool forest = seed == 31u;
    const auto scene = forest ? vptest::makeForest(16.0, 16.0, 4.0, 40, seed)
                              : vptest::makeBuilding(14.0, 9.0, 3.0, 14, seed);
    const std::vector<Vec3d> origins = forest ? std::vector<Vec3d>{Vec3d(4.0, 4.0, 1.3), Vec3d(10.0, 9.0, 1.7)}
                                              : std::vector<Vec3d>{Vec3d(2.5, 2.0, 1.2), Vec3d(7.8, 6.5, 1.5)};
    auto w = vptest::makeWorld(scene, origins, 5.0, 360, 90);
    SphereViewpointParams p = testParams();
    p.small_sphere_threshold_m = 0.8;  // fallback viewpoints: every cell a ray
    const SphereViewpointGenerator gen(p);
    SphereViewpointParams pc = p;
    pc.reuse_skip_unchanged = false;
    const SphereViewpointGenerator gen_cast(pc);
    const auto set = gen.generate(w->clusters, w->tree, w->grid);
    ASSERT_GT(set.viewpoints.size(), 5u);
    std::vector<viewpoint::Viewpoint> prev = set.viewpoints;
    std::vector<ReuseCheck> checks(prev.size());
    OccupiedLog log;
    std::mt19937 rng(seed);
    std::uniform_real_distribution<double> u01(0.0, 1.0);
    std::uint64_t epoch = 0;
    for (int round = 0; round < 5; ++round) {
      SCOPED_TRACE(round);
      if (round > 0) {
        // Two updates per round (the history spans several).
        for (int update = 0; update < 2; ++update) {
          ++epoch;
          const int n = round == 1 ? 0 : 12;  // round 1: a map without new cells
          for (int m = 0; m < n && !prev.empty(); ++m) {
            const auto& v = prev[rng() % prev.size()];
            Vec3d q;
            const double kind = u01(rng);
            if (kind < 0.6 && !v.covered_cells.empty()) {  // on a ray
              const Vec3d& c = v.covered_cells[rng() % v.covered_cells.size()];
              q = v.position + (0.3 + 0.6 * u01(rng)) * (c - v.position);
            } else if (kind < 0.75) {  // near the position
              q = v.position + Vec3d(u01(rng) - 0.5, u01(rng) - 0.5, u01(rng) - 0.5) * 0.9;
            } else if (kind < 0.9) {  // near the sphere
              q = v.sphere_center + Vec3d(u01(rng) - 0.5, u01(rng) - 0.5, u01(rng) - 0.5) * (2.2 * v.sphere_radius_m + 0.2);
            } else {  // anywhere
              q = scene.bounds.min + Vec3d(u01(rng), u01(rng), u01(rng)).cwiseProduct(scene.bounds.max - scene.bounds.min);
            }
            occupy(*w, log, w->grid.coordToKey(q), epoch);
          }
          // A few occupied cells freed (only the kd-tree and the grid: no log).
          for (int m = 0; m < 3 && log.size() > 0; ++m) {
            std::vector<map::CellKey> occ;
            log.forEach(map::CellKey(-100000, -100000, -100000), map::CellKey(100000, 100000, 100000), 0,
                        [&](const OccupiedLog::Entry& e) { occ.push_back(e.key); });
            ASSERT_EQ(occ.size(), log.size());
            std::sort(occ.begin(), occ.end());  // forEach's order is unspecified
            const map::CellKey k = occ[rng() % occ.size()];
            if (!w->grid.isOccupied(k)) continue;
            w->grid.setCellState(k, map::CellState::Free);
            w->tree.remove({w->grid.keyToCoord(k).cast<float>()});
          }
        }
      }
      if (round == 3) log.trim(epoch - 1);  // too old: the checks of round 2 claim nothing
      ReuseHistory h;
      h.epoch = epoch;
      h.checks = checks;
      h.log = &log;
      const auto r = gen.reuse(prev, {}, w->clusters, w->tree, w->grid, h);
      const auto rc = gen_cast.reuse(prev, {}, w->clusters, w->tree, w->grid, h);
      const auto rn = gen.reuse(prev, {}, w->clusters, w->tree, w->grid);  // no history
      expectSameResult(r, rc);
      expectSameResult(r, rn);
      checkReuse(*w, prev, w->clusters, r, p);
      EXPECT_EQ(rc.rays_skipped, 0u);
      EXPECT_EQ(r.rays_cast + r.rays_skipped, rc.rays_cast);
      EXPECT_EQ(r.distance_queries + r.distance_queries_skipped, rc.distance_queries);
      if (round == 0 || round == 3) {
        EXPECT_EQ(r.rays_skipped, 0u);  // no usable check yet / any more
      }
      if (round == 1) {
        EXPECT_EQ(r.rays_cast, 0u) << "an unchanged map needs no ray";
      }
      skipped += r.rays_skipped;
      cast += r.rays_cast;
      queries_skipped += r.distance_queries_skipped;
      // Next round: the kept viewpoints with their checks, and a few of the
      // generator's (no check) to mix in.
      std::vector<viewpoint::Viewpoint> next;
      std::vector<ReuseCheck> next_checks;
      for (const auto& k : r.kept) {
        EXPECT_EQ(k.check.epoch, epoch);
        next.push_back(k.viewpoint);
        next_checks.push_back(k.check);
      }
      for (std::size_t i = 0; i < 3 && i < set.viewpoints.size(); ++i) {
        next.push_back(set.viewpoints[(round * 3 + i) % set.viewpoints.size()]);
        next_checks.emplace_back();
      }
      prev.swap(next);
      checks.swap(next_checks);
    }
  }
  EXPECT_GT(skipped, 0u);
  EXPECT_GT(cast, 0u);
  EXPECT_GT(queries_skipped, 0u);
}

// A cell occupied on a kept viewpoint's ray (to a ray-tested cell) makes it
// lose that cell at the next call, though every other ray of it may be
// skipped; a log that misses the cell would keep it (the test is sensitive).
TEST(SphereViewpointReuse, NewOccupiedCellOnARayLosesThatCell) {
  auto w = forestWorld(33);
  SphereViewpointParams p = testParams();
  p.small_sphere_threshold_m = 0.8;
  const SphereViewpointGenerator gen(p);
  SphereViewpointParams pc = p;
  pc.reuse_skip_unchanged = false;
  const SphereViewpointGenerator gen_cast(pc);
  const auto set = gen.generate(w->clusters, w->tree, w->grid);
  OccupiedLog log;
  ReuseHistory h;
  h.epoch = 1;
  h.checks.assign(set.viewpoints.size(), ReuseCheck{});
  h.log = &log;
  const auto first = gen.reuse(set.viewpoints, {}, w->clusters, w->tree, w->grid, h);
  ASSERT_EQ(first.kept.size(), set.viewpoints.size());  // unchanged map
  std::vector<viewpoint::Viewpoint> prev;
  std::vector<ReuseCheck> checks;
  for (const auto& k : first.kept) {
    prev.push_back(k.viewpoint);
    checks.push_back(k.check);
  }
  // A fallback viewpoint (its cells are ray-tested) with a far cell, and
  // room in its quota; the cell half-way is free and none of its cells.
  const double res = w->grid.resolution();
  std::size_t vi = prev.size(), cj = 0;
  map::CellKey block;
  for (std::size_t i = 0; i < prev.size() && vi == prev.size(); ++i) {
    const auto& v = prev[i];
    if (!v.from_fallback || v.coverage < 2 * p.min_coverage + 4) continue;
    std::set<vptest::KeyT> own;
    for (const Vec3d& q : v.covered_cells) own.insert(vptest::keyOf(w->grid, q));
    for (std::size_t j = 0; j < v.covered_cells.size(); ++j) {
      const Vec3d q = v.covered_cells[j];
      if ((q - v.position).norm() < 1.2) continue;
      const Vec3d mid = 0.5 * (v.position + q);
      const map::CellKey k = w->grid.coordToKey(mid);
      if (!w->grid.isFree(k) || own.count(vptest::KeyT(k.x, k.y, k.z))) continue;
      if ((w->grid.keyToCoord(k) - v.position).norm() < p.min_clearance_m + 3 * res) continue;
      vi = i;
      cj = j;
      block = k;
      break;
    }
  }
  ASSERT_LT(vi, prev.size()) << "no fallback viewpoint with a far ray-tested cell";
  const Vec3d lost = prev[vi].covered_cells[cj];
  ASSERT_TRUE(w->grid.castRay(prev[vi].position, lost, false).blocked == false);
  OccupiedLog missing = log;  // the same log without the new cell
  occupy(*w, log, block, 2);
  ASSERT_TRUE(w->grid.castRay(prev[vi].position, lost, false).blocked);
  h.epoch = 2;
  h.checks = checks;
  const auto r = gen.reuse(prev, {}, w->clusters, w->tree, w->grid, h);
  const auto rc = gen_cast.reuse(prev, {}, w->clusters, w->tree, w->grid, h);
  expectSameResult(r, rc);
  checkReuse(*w, prev, w->clusters, r, p);
  EXPECT_GT(r.rays_skipped, 0u);
  EXPECT_GT(r.rays_cast, 0u);
  EXPECT_LT(r.rays_cast, rc.rays_cast);
  bool found = false;
  for (const auto& k : r.kept) {
    if (k.source != vi) continue;
    found = true;
    EXPECT_EQ(std::count(k.viewpoint.covered_cells.begin(), k.viewpoint.covered_cells.end(), lost), 0);
    EXPECT_LT(k.viewpoint.coverage, prev[vi].coverage);
  }
  EXPECT_TRUE(found) << "the viewpoint should still be kept with its other cells";
  // Sensitivity: with a log that misses the cell the skip keeps it (wrongly).
  h.log = &missing;
  const auto wrong = gen.reuse(prev, {}, w->clusters, w->tree, w->grid, h);
  bool kept_lost = false;
  for (const auto& k : wrong.kept)
    if (k.source == vi)
      kept_lost = std::count(k.viewpoint.covered_cells.begin(), k.viewpoint.covered_cells.end(), lost) > 0;
  EXPECT_TRUE(kept_lost);
}

// OccupiedLog: forEach returns exactly the entries after an epoch in a box
// (brute force over random entries), trim and limit keep it complete after
// the dropped epochs; bad input throws without recording.
TEST(SphereViewpointReuse, OccupiedLogQueriesAndBounds) {
  OccupiedLog log;
  std::vector<OccupiedLog::Entry> all;
  std::mt19937 rng(5);
  for (std::uint64_t e = 1; e <= 40; ++e)
    for (int m = 0; m < 50; ++m) {
      const map::CellKey k(static_cast<int>(rng() % 200) - 100, static_cast<int>(rng() % 200) - 100,
                           static_cast<int>(rng() % 40) - 20);
      log.add(k, e);
      all.push_back({k, e});
    }
  EXPECT_EQ(log.size(), all.size());
  EXPECT_EQ(log.latestEpoch(), 40u);
  const auto check = [&](std::uint64_t after) {
    for (int t = 0; t < 20; ++t) {
      const map::CellKey lo(static_cast<int>(rng() % 200) - 100, static_cast<int>(rng() % 200) - 100,
                            static_cast<int>(rng() % 40) - 20);
      const map::CellKey hi(lo.x + static_cast<int>(rng() % 60), lo.y + static_cast<int>(rng() % 60),
                            lo.z + static_cast<int>(rng() % 20));
      std::multiset<std::tuple<int, int, int, std::uint64_t>> want, got;
      for (const auto& x : all)
        if (x.epoch > after && x.key.x >= lo.x && x.key.x <= hi.x && x.key.y >= lo.y && x.key.y <= hi.y &&
            x.key.z >= lo.z && x.key.z <= hi.z)
          want.emplace(x.key.x, x.key.y, x.key.z, x.epoch);
      log.forEach(lo, hi, after, [&](const OccupiedLog::Entry& x) { got.emplace(x.key.x, x.key.y, x.key.z, x.epoch); });
      EXPECT_EQ(got, want);
    }
  };
  check(0);
  check(17);
  log.trim(10);
  EXPECT_EQ(log.completeAfter(), 10u);
  EXPECT_EQ(log.size(), 30u * 50u);
  check(10);
  check(25);
  log.limit(1000);  // whole epochs dropped: 20 of 50 entries left
  EXPECT_EQ(log.size(), 1000u);
  EXPECT_EQ(log.completeAfter(), 20u);
  check(20);
  EXPECT_THROW(log.add(map::CellKey(0, 0, 0), 39), InvalidArgument);  // before the latest
  EXPECT_THROW(log.add(map::CellKey(map::detail::kKeyLimit, 0, 0), 41), InvalidArgument);
  EXPECT_EQ(log.size(), 1000u);
  log.trim(40);
  EXPECT_EQ(log.size(), 0u);
  EXPECT_THROW(log.add(map::CellKey(0, 0, 0), 40), InvalidArgument);  // not after completeAfter()
  log.add(map::CellKey(0, 0, 0), 41);
  EXPECT_EQ(log.size(), 1u);
}

// An inconsistent history is named and nothing is computed.
TEST(SphereViewpointReuse, BadHistoryIsNamed) {
  const auto w = buildingWorld(34);
  const SphereViewpointGenerator gen(testParams());
  const auto set = gen.generate(w->clusters, w->tree, w->grid);
  ASSERT_FALSE(set.viewpoints.empty());
  OccupiedLog log;
  log.add(map::CellKey(1, 2, 3), 5);
  const auto expectNamed = [&](const ReuseHistory& h, const char* field) {
    try {
      gen.reuse(set.viewpoints, {}, w->clusters, w->tree, w->grid, h);
      ADD_FAILURE() << "no throw for " << field;
    } catch (const InvalidArgument& e) {
      EXPECT_NE(std::string(e.what()).find(field), std::string::npos) << e.what();
    }
  };
  ReuseHistory h;
  h.epoch = 5;
  h.log = &log;
  h.checks.resize(set.viewpoints.size() + 1);
  expectNamed(h, "ReuseHistory.checks.size()");
  h.checks.assign(set.viewpoints.size(), ReuseCheck{});
  h.checks.front().epoch = 6;
  expectNamed(h, "ReuseHistory.checks[].epoch");
  h.checks.front().epoch = 5;
  h.epoch = 4;  // the log has an entry of epoch 5
  expectNamed(h, "ReuseHistory.log");
  // Empty checks: no history, the plain result.
  h.epoch = 5;
  h.checks.clear();
  expectSameResult(gen.reuse(set.viewpoints, {}, w->clusters, w->tree, w->grid, h),
                   gen.reuse(set.viewpoints, {}, w->clusters, w->tree, w->grid));
}

}  // namespace
}  // namespace bubble
