#include "bubble/viewpoint/sphere_viewpoint_generator.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <queue>
#include <unordered_map>
#include <utility>

#include "bubble/core/error.hpp"
#include "common.hpp"

namespace bubble {
namespace viewpoint {

using detail::kPi;
using detail::kTwoPi;

const char* toString(GeneratorStatus s) {
  switch (s) {
    case GeneratorStatus::Ok: return "Ok";
    case GeneratorStatus::NoFrontier: return "NoFrontier";
    case GeneratorStatus::NoViewpoint: return "NoViewpoint";
  }
  return "Unknown";
}

const char* toString(SphereOutcome s) {
  switch (s) {
    case SphereOutcome::Viewpoint: return "Viewpoint";
    case SphereOutcome::FallbackViewpoint: return "FallbackViewpoint";
    case SphereOutcome::CentreCovered: return "CentreCovered";
    case SphereOutcome::NoViewpoint: return "NoViewpoint";
  }
  return "Unknown";
}

void SphereViewpointParams::validate() const {
  BUBBLE_CHECK_PARAM(center_downsample_m > 0.0 && center_downsample_m <= 100.0,
                     "SphereViewpointParams.center_downsample_m", center_downsample_m);
  BUBBLE_CHECK_PARAM(max_sphere_radius_m > 0.0 && max_sphere_radius_m <= 1000.0,
                     "SphereViewpointParams.max_sphere_radius_m", max_sphere_radius_m);
  BUBBLE_CHECK_PARAM(small_sphere_threshold_m >= 0.0 && small_sphere_threshold_m <= max_sphere_radius_m,
                     "SphereViewpointParams.small_sphere_threshold_m", small_sphere_threshold_m);
  BUBBLE_CHECK_PARAM(azimuth_samples >= 1 && azimuth_samples <= 360, "SphereViewpointParams.azimuth_samples",
                     azimuth_samples);
  BUBBLE_CHECK_PARAM(elevation_samples >= 1 && elevation_samples <= 180,
                     "SphereViewpointParams.elevation_samples", elevation_samples);
  BUBBLE_CHECK_PARAM(yaw_resolution_rad >= 1e-3 && yaw_resolution_rad <= kPi,
                     "SphereViewpointParams.yaw_resolution_rad", yaw_resolution_rad);
  sensor.validate();
  BUBBLE_CHECK_PARAM(min_clearance_m >= 0.0 && min_clearance_m <= 100.0, "SphereViewpointParams.min_clearance_m",
                     min_clearance_m);
  BUBBLE_CHECK_PARAM(min_coverage >= 1, "SphereViewpointParams.min_coverage", min_coverage);
  BUBBLE_CHECK_PARAM(obstacle_point_margin_m >= 0.0 && obstacle_point_margin_m <= 10.0,
                     "SphereViewpointParams.obstacle_point_margin_m", obstacle_point_margin_m);
  BUBBLE_CHECK_PARAM(fallback_min_radius_m >= 0.0 && fallback_min_radius_m <= 100.0,
                     "SphereViewpointParams.fallback_min_radius_m", fallback_min_radius_m);
  BUBBLE_CHECK_PARAM(fallback_shell_factor >= 1.0 && fallback_shell_factor <= 100.0,
                     "SphereViewpointParams.fallback_shell_factor", fallback_shell_factor);
  BUBBLE_CHECK_PARAM(ranking_voxel_m >= 0.0 && ranking_voxel_m <= 10.0, "SphereViewpointParams.ranking_voxel_m",
                     ranking_voxel_m);
  BUBBLE_CHECK_PARAM(fallback_ray_candidates >= 1 && fallback_ray_candidates <= 10000,
                     "SphereViewpointParams.fallback_ray_candidates", fallback_ray_candidates);
  BUBBLE_CHECK_PARAM(refill_passes >= 0 && refill_passes <= 10, "SphereViewpointParams.refill_passes",
                     refill_passes);
  BUBBLE_CHECK_PARAM(leftover_max_rays >= 1 && leftover_max_rays <= 10000, "SphereViewpointParams.leftover_max_rays",
                     leftover_max_rays);
  BUBBLE_CHECK_PARAM(leftover_max_distance_m >= 0.0 && leftover_max_distance_m <= 1000.0,
                     "SphereViewpointParams.leftover_max_distance_m", leftover_max_distance_m);
  BUBBLE_CHECK_PARAM(fallback_radial_samples >= 1 && fallback_radial_samples <= 100,
                     "SphereViewpointParams.fallback_radial_samples", fallback_radial_samples);
  BUBBLE_CHECK_PARAM(reuse_min_live_fraction >= 0.0 && reuse_min_live_fraction <= 1.0,
                     "SphereViewpointParams.reuse_min_live_fraction", reuse_min_live_fraction);
}

SphereViewpointGenerator::SphereViewpointGenerator(const SphereViewpointParams& params)
    : params_(params), sensor_((params.validate(), params.sensor)) {
  const detail::FovTable t = detail::buildFovTable(sensor_);
  yaw_inner_ = t.inner;
  yaw_outer_ = t.outer;
  yaw_sure_ = t.sure;
  sure_valid_ = t.sure_valid;
}

double SphereViewpointGenerator::radiusCap() const {
  return std::min(params_.max_sphere_radius_m, 0.5 * params_.sensor.max_range_m);
}

double SphereViewpointGenerator::sphereRadius(double nearest_obstacle_distance_m, double grid_resolution_m) const {
  const double cap = radiusCap();
  if (!(nearest_obstacle_distance_m < std::numeric_limits<double>::infinity())) return cap;
  // The tree holds cell centres: the occupied cell box reaches half a diagonal
  // closer. The tiny extra keeps rays that graze the box out of the DDA's tie
  // cases.
  const double r = nearest_obstacle_distance_m - 0.5 * std::sqrt(3.0) * grid_resolution_m -
                   params_.obstacle_point_margin_m - 1e-3 * grid_resolution_m;
  return std::max(0.0, std::min(r, cap));
}

ViewpointSet SphereViewpointGenerator::generate(const std::vector<frontier::FrontierCluster>& clusters,
                                                const kdtree::IkdTree<Vec3f>& obstacles,
                                                const map::OccupancyGrid& grid) const {
  // A bounded 1-NN search: beyond max_distance the answer does not matter, and
  // in open space an unbounded search would visit far more of the tree.
  return generate(clusters, detail::kdObstacleDistance(obstacles), grid);
}

namespace {

struct Candidate {
  Vec3d p = Vec3d::Zero();
  double yaw = 0.0;
  std::size_t score = 0;
  std::size_t order = 0;
};

constexpr std::uint32_t kNoCell = std::numeric_limits<std::uint32_t>::max();

bool byScore(const Candidate& a, const Candidate& b) {
  return a.score != b.score ? a.score > b.score : a.order < b.order;
}

}  // namespace

ViewpointSet SphereViewpointGenerator::generate(const std::vector<frontier::FrontierCluster>& clusters,
                                                const ObstacleDistance& obstacle_distance,
                                                const map::OccupancyGrid& grid) const {
  Stopwatch total;
  ViewpointSet out;
  GeneratorStats& st = out.stats;
  const SphereViewpointParams& P = params_;
  const double res = grid.resolution();
  const double half_diag = 0.5 * std::sqrt(3.0) * res;
  const double min_r2 = P.sensor.min_range_m * P.sensor.min_range_m;
  const double max_r2 = P.sensor.max_range_m * P.sensor.max_range_m;
  detail::FovTable fov;
  fov.inner = yaw_inner_;
  fov.outer = yaw_outer_;
  fov.sure = yaw_sure_;
  fov.sure_valid = sure_valid_;

  // ---- DownsampleFrontier ----------------------------------------------------
  detail::FrontierSet F;
  {
    ScopedStageTimer t(st.timings, "downsample");
    F.build(clusters, std::max(1.0, 4.0 * res), st.dropped_nonfinite);
    if (P.ranking_voxel_m > 0.0) F.computeVoxelKeys(P.ranking_voxel_m);
    st.frontier_cells = F.size();
  }
  if (F.size() == 0) {
    out.status = GeneratorStatus::NoFrontier;
    st.timings.add("total", total.elapsedSeconds());
    return out;
  }
  // One centre per cube of center_downsample_m: the alive cell nearest the
  // cube centre (ties: lower index); returned in cell order. Cells that were
  // already the centre of a processed sphere are not picked again. The cubes
  // are a dense array over the frontier's bounding box when that is small
  // next to the cell count, a hash map otherwise.
  std::vector<std::uint8_t> tried(F.size(), 0);
  std::vector<std::uint32_t> owner(F.size(), kNoCell);  // viewpoint that covered the cell
  struct Best {
    double d2;
    std::uint32_t i;
  };
  std::vector<Best> dense_cubes;
  const auto downsample = [&]() {
    const double cd = P.center_downsample_m, inv = 1.0 / cd;
    const auto cube = [inv](double v) { return detail::floorToInt(v * inv); };
    std::int64_t lo[3], n[3];
    double count = 1.0;
    for (int a = 0; a < 3; ++a) {
      lo[a] = cube(F.lo()[a]);
      n[a] = cube(F.hi()[a]) - lo[a] + 1;
      count *= static_cast<double>(n[a]);
    }
    std::vector<std::uint32_t> c;
    const auto consider = [&](Best& b, double d2, std::uint32_t i) {
      if (b.i == kNoCell || d2 < b.d2) b = Best{d2, i};
    };
    const auto dist2 = [&](const Vec3d& q, const std::int64_t* f) {
      const Vec3d m((static_cast<double>(f[0]) + 0.5) * cd, (static_cast<double>(f[1]) + 0.5) * cd,
                    (static_cast<double>(f[2]) + 0.5) * cd);
      return (q - m).squaredNorm();
    };
    if (count <= std::max(4096.0, 4.0 * static_cast<double>(F.size()))) {
      dense_cubes.assign(static_cast<std::size_t>(count), Best{0.0, kNoCell});
      for (std::uint32_t i = 0; i < F.size(); ++i) {
        if (!F.alive(i) || tried[i]) continue;
        const Vec3d& q = F.pos(i);
        const std::int64_t f[3] = {cube(q.x()), cube(q.y()), cube(q.z())};
        const auto key = static_cast<std::size_t>(((f[0] - lo[0]) * n[1] + (f[1] - lo[1])) * n[2] + (f[2] - lo[2]));
        consider(dense_cubes[key], dist2(q, f), i);
      }
      for (const Best& b : dense_cubes)
        if (b.i != kNoCell) c.push_back(b.i);
    } else {
      std::unordered_map<std::uint64_t, Best> cubes;
      cubes.reserve(F.size() / 8 + 16);
      for (std::uint32_t i = 0; i < F.size(); ++i) {
        if (!F.alive(i) || tried[i]) continue;
        const Vec3d& q = F.pos(i);
        const std::int64_t f[3] = {cube(q.x()), cube(q.y()), cube(q.z())};
        const std::uint64_t key = (static_cast<std::uint64_t>(f[0] - lo[0]) * static_cast<std::uint64_t>(n[1]) +
                                   static_cast<std::uint64_t>(f[1] - lo[1])) *
                                      static_cast<std::uint64_t>(n[2]) +
                                  static_cast<std::uint64_t>(f[2] - lo[2]);
        consider(cubes.emplace(key, Best{0.0, kNoCell}).first->second, dist2(q, f), i);
      }
      c.reserve(cubes.size());
      for (const auto& kv : cubes) c.push_back(kv.second.i);
    }
    std::sort(c.begin(), c.end());
    return c;
  };

  std::vector<std::uint32_t> centres;  // centre cell of every sphere
  const double search = radiusCap() + half_diag + P.obstacle_point_margin_m + 2e-3 * res;
  // GenerateNewSphere for each new centre; returns the first new sphere index.
  const auto addSpheres = [&](const std::vector<std::uint32_t>& cs, int pass) {
    const std::size_t first = out.spheres.size();
    for (const std::uint32_t c : cs) {
      Sphere sp;
      sp.center = F.pos(c);
      sp.radius_m = sphereRadius(obstacle_distance(sp.center, search), res);
      sp.cluster_id = F.cluster(c);
      sp.pass = pass;
      out.spheres.push_back(sp);
      centres.push_back(c);
    }
    st.spheres += cs.size();
    return first;
  };

  // ---- the queue loop ----------------------------------------------------------
  double t_loop = 0.0, t_fallback = 0.0, t_leftover = 0.0;
  const auto cmp = [&](std::size_t a, std::size_t b) {
    // std::priority_queue pops the "largest": larger radius first, then lower index.
    if (out.spheres[a].radius_m != out.spheres[b].radius_m) return out.spheres[a].radius_m < out.spheres[b].radius_m;
    return a > b;
  };
  std::priority_queue<std::size_t, std::vector<std::size_t>, decltype(cmp)> queue(cmp);

  detail::YawBins bins(fov, P.yaw_resolution_rad);
  detail::GroupScratch group_scratch;
  // OccupancyGrid::isFree through a cached chunk and the chunk's free-cell
  // bitset (512 B per chunk instead of the 8 KB cell array: the candidates of
  // a sphere are near each other, but spread over cache lines).
  std::uint64_t last_chunk_key = ~0ull;
  const map::detail::GridChunk* last_chunk = nullptr;
  // The key as coordToKeyChecked computes it (floor(p * inv_res), range
  // check included), without its libm floor calls.
  const double inv_res = 1.0 / res;
  const double key_lim = static_cast<double>(map::detail::kKeyLimit - 1);
  const auto isFree = [&](const Vec3d& p) {
    std::int32_t kk[3];
    for (int a = 0; a < 3; ++a) {
      const double q = p[a] * inv_res;
      if (!(q >= 1.0 - key_lim && q < key_lim)) return false;  // also NaN / inf
      kk[a] = static_cast<std::int32_t>(detail::floorToInt(q));
    }
    const map::CellKey k(kk[0], kk[1], kk[2]);
    const std::uint64_t ck = map::detail::chunkOfKey(k.x, k.y, k.z);
    if (ck != last_chunk_key) {
      last_chunk_key = ck;
      last_chunk = grid.findChunkPacked(ck);
    }
    if (!last_chunk) return false;
    const int li = map::detail::localIndexOfKey(k.x, k.y, k.z);
    return ((last_chunk->free_bits[li >> 6] >> (li & 63)) & 1u) != 0;
  };
  std::vector<std::uint32_t> inside, in_fov, visible, best_visible, covered;
  std::vector<detail::CellGroup> groups;
  std::vector<Candidate> cands;
  std::size_t pop = 0;
  const double clearance_search = P.min_clearance_m + half_diag + P.obstacle_point_margin_m + 1e-3 * res;
  const auto clearanceOk = [&](const Vec3d& p) {
    return obstacle_distance(p, clearance_search) - half_diag - P.obstacle_point_margin_m > P.min_clearance_m;
  };
  // Unit directions of the (azimuth, elevation) sample grid at phase 0; a
  // sphere's phase rotates them about z.
  std::vector<Vec3d> dirs0;
  for (int j = 0; j < P.elevation_samples; ++j)
    for (int i = 0; i < P.azimuth_samples; ++i) {
      const double az = kTwoPi * i / P.azimuth_samples;
      const double el = -0.5 * kPi + kPi * (j + 0.5) / P.elevation_samples;
      dirs0.emplace_back(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));
    }
  double cph = 1.0, sph = 0.0;
  const auto dir = [&](int i, int j) {
    const Vec3d& u = dirs0[static_cast<std::size_t>(j * P.azimuth_samples + i)];
    return Vec3d(cph * u.x() - sph * u.y(), sph * u.x() + cph * u.y(), u.z());
  };
  // Ranks a free candidate over the cell groups: the best yaw bin's count.
  // The per-group arithmetic runs two groups at a time (detail::BatchAngles,
  // bit-identical to the scalar form), the yaw-interval insertion after it.
  detail::GroupArrays garr;
  detail::BatchAngles angles;
  const auto rank = [&](const Vec3d& p, std::size_t order) {
    bins.reset();
    angles.compute(garr, p, min_r2, max_r2);
    const std::size_t ng = garr.size();
    for (std::size_t k = 0; k < ng; ++k)
      if (angles.valid[k]) bins.addAngles(angles.sin_el[k], angles.alpha[k], garr.weight[k]);
    if (bins.added() < static_cast<std::int64_t>(P.min_coverage)) return;
    const auto b = bins.best();
    if (b.second >= P.min_coverage) cands.push_back({p, bins.yawOf(b.first), b.second, order});
  };

  // castRay(p, q, unknown_blocks = false) for a viewpoint p that passed the
  // clearance test: no occupied cell box is within min_clearance_m of p, so no
  // cell the segment touches before that distance can block it, and the
  // traversal starts there (the same cells after it; ~20 % fewer DDA steps on
  // the fallback's short rays).
  // detail::RayTester answers as castRay(unknown_blocks = false) does.
  const double ray_skip = std::max(0.0, P.min_clearance_m - 1e-3 * res);
  const detail::RayTester rays(grid);
  const auto rayClear = [&](const Vec3d& p, const Vec3d& q) {
    const Vec3d d = q - p;
    const double len = d.norm();
    if (len <= ray_skip) return true;  // the whole segment is in the free ball
    const Vec3d a = ray_skip > 0.0 ? Vec3d(p + (ray_skip / len) * d) : p;
    return !rays.blocked(a, q);
  };

  // ---- leftover claim (extension, SphereViewpointParams::claim_leftovers) ------
  // Every still uncovered cell is offered to the emitted viewpoints whose FoV
  // and range hold it; the first with a clear ray (castRay) claims it.
  // Outside the spheres the paper's no-ray-casting argument does not apply,
  // hence the ray. Offer order: first the owners of the covered cells next
  // to it (a leftover is mostly a cell at the rim of a covered patch, so its
  // neighbours' viewpoint usually sees it: one ray), then the others,
  // nearest first.
  std::vector<detail::ViewTest> tests;
  std::vector<std::pair<double, std::uint32_t>> offers;
  std::vector<std::uint32_t> near_cells, offered_stamp;
  std::uint32_t stamp = 0;
  const double reach = P.leftover_max_distance_m > 0.0 ? std::min(P.leftover_max_distance_m, P.sensor.max_range_m)
                                                       : P.sensor.max_range_m;
  const double reach2 = reach * reach;
  const double hint_radius = 2.5 * res;  // the 26-neighbourhood and a little more
  const auto claimLeftovers = [&]() {
    if (out.viewpoints.empty() || F.aliveCount() == 0) return;
    Stopwatch lw;
    for (std::size_t v = tests.size(); v < out.viewpoints.size(); ++v)
      tests.emplace_back(sensor_, fov, out.viewpoints[v].position, out.viewpoints[v].yaw_rad);
    offered_stamp.assign(out.viewpoints.size(), 0);
    stamp = 0;
    // The viewpoints bucketed by position (cubes a little larger than the
    // reach, CSR): a cell's admissible viewpoints, all within the reach,
    // lie in the 27 cubes around its own, so the "others" below scan those
    // instead of every viewpoint (the same admissible set: the offers are
    // sorted, so the enumeration order does not matter).
    const double vb = reach * (1.0 + 1e-6) + 1e-9;
    const double inv_vb = 1.0 / vb;
    Vec3d vlo = out.viewpoints.front().position, vhi = vlo;
    for (const Viewpoint& vp : out.viewpoints) {
      vlo = vlo.cwiseMin(vp.position);
      vhi = vhi.cwiseMax(vp.position);
    }
    std::int64_t vn[3];
    double vcount = 1.0;
    for (int a = 0; a < 3; ++a) {
      vn[a] = detail::floorToInt((vhi[a] - vlo[a]) * inv_vb) + 1;
      vcount *= static_cast<double>(vn[a]);
    }
    const bool use_vgrid = vcount <= std::max(4096.0, 8.0 * static_cast<double>(out.viewpoints.size()));
    std::vector<std::uint32_t> vstart, vidx;
    const auto vcoord = [&](double v, int a) { return detail::floorToInt((v - vlo[a]) * inv_vb); };
    if (use_vgrid) {
      const auto nb = static_cast<std::size_t>(vcount);
      vstart.assign(nb + 1, 0);
      std::vector<std::uint32_t> vbucket(out.viewpoints.size());
      for (std::size_t v = 0; v < out.viewpoints.size(); ++v) {
        const Vec3d& p = out.viewpoints[v].position;
        std::int64_t c[3];
        for (int a = 0; a < 3; ++a) c[a] = std::min(std::max<std::int64_t>(vcoord(p[a], a), 0), vn[a] - 1);
        vbucket[v] = static_cast<std::uint32_t>((c[0] * vn[1] + c[1]) * vn[2] + c[2]);
        ++vstart[vbucket[v] + 1];
      }
      for (std::size_t b = 0; b < nb; ++b) vstart[b + 1] += vstart[b];
      vidx.resize(out.viewpoints.size());
      std::vector<std::uint32_t> fill(vstart.begin(), vstart.end() - 1);
      for (std::size_t v = 0; v < out.viewpoints.size(); ++v) vidx[fill[vbucket[v]]++] = static_cast<std::uint32_t>(v);
    }
    for (std::uint32_t k = 0; k < F.size(); ++k) {
      if (!F.alive(k)) continue;
      const Vec3d& q = F.pos(k);
      ++stamp;
      int rays_left = P.leftover_max_rays;
      const auto tryOffer = [&](std::uint32_t v) {
        Viewpoint& vp = out.viewpoints[v];
        --rays_left;
        ++st.rays_cast;
        if (!rayClear(vp.position, q)) return false;
        vp.covered_cells.push_back(q);
        ++vp.coverage;
        ++vp.leftover_cells;
        ++st.covered_cells;
        ++st.leftover_cells;
        owner[k] = v;
        F.kill(k);
        return true;
      };
      const auto admissible = [&](std::uint32_t v) {
        if (offered_stamp[v] == stamp) return false;
        offered_stamp[v] = stamp;
        return (q - out.viewpoints[v].position).squaredNorm() <= reach2 && tests[v](q);
      };
      // Owners of the covered neighbours, nearest neighbour first.
      near_cells.clear();
      F.cellsInBall(q, hint_radius, near_cells);
      offers.clear();
      for (const std::uint32_t j : near_cells)
        if (owner[j] != kNoCell) offers.emplace_back((F.pos(j) - q).squaredNorm(), owner[j]);
      std::sort(offers.begin(), offers.end());
      bool done = false;
      for (const auto& o : offers) {
        if (rays_left <= 0) break;
        if (!admissible(o.second)) continue;
        if ((done = tryOffer(o.second))) break;
      }
      if (done || rays_left <= 0) continue;
      // The others, nearest first.
      offers.clear();
      if (use_vgrid) {
        std::int64_t c0[3], c1[3];
        bool none = false;
        for (int a = 0; a < 3; ++a) {
          const std::int64_t c = vcoord(q[a], a);
          c0[a] = std::max<std::int64_t>(c - 1, 0);
          c1[a] = std::min<std::int64_t>(c + 1, vn[a] - 1);
          none = none || c0[a] > c1[a];
        }
        if (!none)
          for (std::int64_t x = c0[0]; x <= c1[0]; ++x)
            for (std::int64_t y = c0[1]; y <= c1[1]; ++y) {
              const std::int64_t base = (x * vn[1] + y) * vn[2];
              const std::uint32_t i1 = vstart[static_cast<std::size_t>(base + c1[2] + 1)];
              for (std::uint32_t i = vstart[static_cast<std::size_t>(base + c0[2])]; i < i1; ++i) {
                const std::uint32_t v = vidx[i];
                if (admissible(v)) offers.emplace_back((q - out.viewpoints[v].position).squaredNorm(), v);
              }
            }
      } else {
        for (std::uint32_t v = 0; v < out.viewpoints.size(); ++v)
          if (admissible(v)) offers.emplace_back((q - out.viewpoints[v].position).squaredNorm(), v);
      }
      std::sort(offers.begin(), offers.end());
      for (const auto& o : offers) {
        if (rays_left <= 0 || tryOffer(o.second)) break;
      }
    }
    t_leftover += lw.elapsedSeconds();
  };

  for (int pass = 0; pass <= P.refill_passes; ++pass) {
    {
      Stopwatch ds;
      const std::vector<std::uint32_t> cs = downsample();
      st.timings.add(pass == 0 ? "downsample" : "refill_downsample", ds.elapsedSeconds());
      if (cs.empty()) break;
      Stopwatch sw;
      const std::size_t first = addSpheres(cs, pass);
      st.timings.add("spheres", sw.elapsedSeconds());
      for (std::size_t s = first; s < out.spheres.size(); ++s) queue.push(s);
    }
    Stopwatch loop_watch;
    while (!queue.empty()) {
      const std::size_t s = queue.top();
      queue.pop();
      Sphere& sp = out.spheres[s];
      sp.pop_order = pop++;
      if (!F.alive(centres[s])) {
        // Alg. 1 removes the sphere centres a viewpoint covers from the queue;
        // done lazily here, when they come up.
        sp.outcome = SphereOutcome::CentreCovered;
        ++st.spheres_skipped_covered;
        continue;
      }
      tried[centres[s]] = 1;
      const double phase = detail::uniform01(P.seed, s) * kTwoPi / P.azimuth_samples;
      cph = std::cos(phase);
      sph = std::sin(phase);
      const bool fallback = sp.radius_m < P.small_sphere_threshold_m;
      Candidate win;
      bool have = false;
      covered.clear();
      cands.clear();

      if (!fallback) {
        // GenerateViewpoint(s, F): no ray casting, the sphere is occlusion-free.
        inside.clear();
        F.aliveInBall(sp.center, sp.radius_m, inside);
        if (inside.size() >= P.min_coverage) {
          detail::groupCells(F, inside, P.ranking_voxel_m, group_scratch, groups);
          garr.assign(groups);
          for (int j = 0; j < P.elevation_samples; ++j)
            for (int i = 0; i < P.azimuth_samples; ++i) {
              const Vec3d p = sp.center + sp.radius_m * dir(i, j);
              ++st.candidates_sampled;
              if (!isFree(p)) {
                ++st.candidates_rejected;
                continue;
              }
              ++st.candidates_evaluated;
              rank(p, cands.size());
            }
          // Clearance (a kd-tree query) only for the candidates in rank order
          // until one passes: most candidates never need it.
          std::sort(cands.begin(), cands.end(), byScore);
          for (const Candidate& c : cands) {
            if (!clearanceOk(c.p)) {
              ++st.candidates_rejected;
              continue;
            }
            win = c;
            have = true;
            break;
          }
          if (have) {
            const detail::ViewTest in_view(sensor_, fov, win.p, win.yaw);
            for (const std::uint32_t k : inside)
              if (in_view(F.pos(k))) covered.push_back(k);
          }
        }
      } else {
        // FUEL-style fallback in the shell [r', 3r'] with ray casting.
        Stopwatch fw;
        ++st.fallback_spheres;
        const double rin = std::max(sp.radius_m, P.fallback_min_radius_m);
        const double rout = P.fallback_shell_factor * rin;
        inside.clear();
        F.aliveInBall(sp.center, rout, inside);
        if (inside.size() >= P.min_coverage) {
          // Rank the shell candidates by the cells their best yaw would see
          // ignoring occlusion (cheap), then ray-cast only the best few: as in
          // FUEL, occlusion is checked only for candidates worth it.
          detail::groupCells(F, inside, P.ranking_voxel_m, group_scratch, groups);
          garr.assign(groups);
          std::size_t order = 0;
          // The radial levels interleave over the surface grid: direction
          // (i, j) at level (i + j) mod L, so the shell is sampled across its
          // depth at the cost of one surface grid (azimuth x elevation).
          const int L = P.fallback_radial_samples;
          for (int j = 0; j < P.elevation_samples; ++j)
            for (int i = 0; i < P.azimuth_samples; ++i, ++order) {
              const int l = (i + j) % L;
              const double rho = rin + (rout - rin) * (l + 0.5) / L;
              {
                const Vec3d p = sp.center + rho * dir(i, j);
                ++st.candidates_sampled;
                if (!isFree(p)) {
                  ++st.candidates_rejected;
                  continue;
                }
                ++st.candidates_evaluated;
                rank(p, order);
              }
          }
          std::sort(cands.begin(), cands.end(), byScore);
          std::size_t cast = 0;
          for (const Candidate& c : cands) {
            if (cast >= static_cast<std::size_t>(P.fallback_ray_candidates)) break;
            // The occlusion-free rank bounds the visible count up to the
            // grouping error: allow 10% slack before giving up on the rest.
            if (have && 11 * c.score <= 10 * win.score) break;
            if (!clearanceOk(c.p)) {
              ++st.candidates_rejected;
              continue;
            }
            ++cast;
            // As FUEL: occlusion is checked for the cells in the FoV at the
            // candidate's yaw (here: the best occlusion-free yaw).
            visible.clear();
            in_fov.clear();
            const detail::ViewTest in_view(sensor_, fov, c.p, c.yaw);
            for (const std::uint32_t k : inside)
              if (in_view(F.pos(k))) in_fov.push_back(k);
            // The count only matters if it can reach min_coverage and beat the
            // best so far: stop casting once it cannot (the same outcome).
            const std::size_t need = std::max(P.min_coverage, have ? win.score + 1 : std::size_t{0});
            for (std::size_t m = 0; m < in_fov.size(); ++m) {
              if (visible.size() + (in_fov.size() - m) < need) break;
              ++st.rays_cast;
              if (rayClear(c.p, F.pos(in_fov[m]))) visible.push_back(in_fov[m]);
            }
            if (visible.size() >= need) {
              win = c;
              win.score = visible.size();
              have = true;
              best_visible.swap(visible);
            }
          }
          if (have) covered = best_visible;
        }
        t_fallback += fw.elapsedSeconds();
      }

      if (have && covered.size() >= P.min_coverage) {
        Viewpoint vp;
        vp.position = win.p;
        vp.yaw_rad = win.yaw;
        vp.sphere_center = sp.center;
        vp.sphere_radius_m = sp.radius_m;
        vp.from_fallback = fallback;
        vp.cluster_id = sp.cluster_id;
        vp.covered_cells.reserve(covered.size());
        for (const std::uint32_t k : covered) {
          vp.covered_cells.push_back(F.pos(k));
          owner[k] = static_cast<std::uint32_t>(out.viewpoints.size());
          F.kill(k);
        }
        vp.coverage = covered.size();
        st.covered_cells += vp.coverage;
        sp.outcome = fallback ? SphereOutcome::FallbackViewpoint : SphereOutcome::Viewpoint;
        sp.viewpoint_index = static_cast<std::int64_t>(out.viewpoints.size());
        out.viewpoints.push_back(std::move(vp));
      } else {
        sp.outcome = SphereOutcome::NoViewpoint;
        ++st.spheres_without_viewpoint;
      }
    }
    t_loop += loop_watch.elapsedSeconds();
  }
  // After the last pass: the refill passes work best on everything Alg. 1
  // left, and the claim then only sees the few cells they left in turn.
  if (P.claim_leftovers) claimLeftovers();
  st.timings.add("viewpoints", t_loop - t_fallback);
  st.timings.add("fallback", t_fallback);
  st.timings.add("leftovers", t_leftover);
  out.status = out.viewpoints.empty() ? GeneratorStatus::NoViewpoint : GeneratorStatus::Ok;
  st.timings.add("total", total.elapsedSeconds());
  return out;
}

}  // namespace viewpoint
}  // namespace bubble
