// Bench-only baseline: the sampling generator as it was at the start of
// session 6 (main 3980a5e), frozen to compare against in the same run
// (bench_sampling_viewpoint). Not part of the library.
#include "sampling_baseline.hpp"

#include <algorithm>
#include <cmath>

#include "bubble/core/error.hpp"
#include "../../src/viewpoint/common.hpp"

namespace bubble {
namespace viewpoint {
namespace frozen {

using detail::kPi;
using detail::kTwoPi;

SamplingViewpointGenerator::SamplingViewpointGenerator(const SamplingViewpointParams& params)
    : params_(params), sensor_((params.validate(), params.sensor)) {
  const detail::FovTable t = detail::buildFovTable(sensor_);
  yaw_inner_ = t.inner;
  yaw_outer_ = t.outer;
}

namespace {

/// grid.castRay(a, b, /*unknown_blocks=*/false).blocked, the same answer for
/// every segment, with an exact early-out: the cells the DDA walk visits lie
/// in the key box [min(ka, kb), max(ka, kb)] (each axis steps monotonically
/// from the key of a to the key of b), so when no occupied cell is in that
/// box the ray is clear. The box is tested on 4^3-cell bricks: per grid
/// chunk a 64-bit mask of the bricks holding an occupied cell, built from the
/// chunk's occupied bitset on first use (the grid does not change during a
/// generate() call) and kept in a small direct-mapped cache. Only a box
/// touching an occupied brick walks the ray. (Session 5: the walks were about
/// half of a FUEL-style plan's CPU time; on the benchmark's scanned scene
/// ~3/4 of such rays skip the walk.) Not thread-safe; one per call.
class ClearRayTest {
 public:
  explicit ClearRayTest(const map::OccupancyGrid& grid) : grid_(&grid) {
    for (Slot& s : cache_) s.key = ~0ull;
  }

  bool blocked(const Vec3d& a, const Vec3d& b) {
    map::CellKey ka, kb;
    // Out of the key range or not finite: castRay's answer (blocked).
    if (!grid_->coordToKeyChecked(a, ka) || !grid_->coordToKeyChecked(b, kb)) return grid_->castRay(a, b, false).blocked;
    if (boxClear(ka, kb)) return false;
    return grid_->castRay(a, b, false).blocked;
  }

 private:
  static constexpr int kBits = map::detail::kChunkBits;
  static constexpr int kMask = map::detail::kChunkMask;

  bool boxClear(const map::CellKey& ka, const map::CellKey& kb) {
    const std::int32_t lo[3] = {std::min(ka.x, kb.x), std::min(ka.y, kb.y), std::min(ka.z, kb.z)};
    const std::int32_t hi[3] = {std::max(ka.x, kb.x), std::max(ka.y, kb.y), std::max(ka.z, kb.z)};
    const std::int32_t c0x = lo[0] >> kBits, c1x = hi[0] >> kBits, c0y = lo[1] >> kBits, c1y = hi[1] >> kBits,
                       c0z = lo[2] >> kBits, c1z = hi[2] >> kBits;
    for (std::int32_t cx = c0x; cx <= c1x; ++cx) {
      const std::uint64_t mx = axisMask(0, cx == c0x ? (lo[0] & kMask) >> 2 : 0, cx == c1x ? (hi[0] & kMask) >> 2 : 3);
      for (std::int32_t cy = c0y; cy <= c1y; ++cy) {
        const std::uint64_t mxy =
            mx & axisMask(1, cy == c0y ? (lo[1] & kMask) >> 2 : 0, cy == c1y ? (hi[1] & kMask) >> 2 : 3);
        for (std::int32_t cz = c0z; cz <= c1z; ++cz) {
          const std::uint64_t m =
              mxy & axisMask(2, cz == c0z ? (lo[2] & kMask) >> 2 : 0, cz == c1z ? (hi[2] & kMask) >> 2 : 3);
          if (brickMask(map::detail::packChunk(cx, cy, cz)) & m) return false;
        }
      }
    }
    return true;
  }

  /// Bricks (bit bx * 16 + by * 4 + bz) with b in [b0, b1] on `axis`.
  static std::uint64_t axisMask(int axis, int b0, int b1) {
    std::uint64_t m = 0;
    for (int b = b0; b <= b1; ++b)
      m |= axis == 0 ? 0xFFFFull << (16 * b) : axis == 1 ? 0x000F000F000F000Full << (4 * b) : 0x1111111111111111ull << b;
    return m;
  }

  std::uint64_t brickMask(std::uint64_t packed) {
    // Multiplicative hash (top bits): chunk coordinates XOR-folded collide
    // for diagonal neighbours, which a ray's box visits together.
    Slot& s = cache_[(packed * 0x9E3779B97F4A7C15ull) >> (64 - kSlotBits)];
    if (s.key == packed) return s.mask;
    s.key = packed;
    s.mask = 0;
    if (const map::detail::GridChunk* c = grid_->findChunkPacked(packed)) {
      // Word w of the bitset holds lx = w >> 2, ly = 4 (w & 3) .. + 3, all
      // lz (bit (ly & 3) * 16 + lz): brick (w >> 4, w & 3, lz >> 2).
      for (int w = 0; w < map::detail::kChunkWords; ++w) {
        const std::uint64_t o = c->occ_bits[w];
        if (o == 0) continue;
        for (int bz = 0; bz < 4; ++bz)
          if (o & (0x000F000F000F000Full << (4 * bz))) s.mask |= 1ull << ((w >> 4) * 16 + (w & 3) * 4 + bz);
      }
    }
    return s.mask;
  }

  struct Slot {
    std::uint64_t key;
    std::uint64_t mask;
  };
  static constexpr int kSlotBits = 10;
  static constexpr std::size_t kSlots = std::size_t{1} << kSlotBits;
  const map::OccupancyGrid* grid_;
  Slot cache_[kSlots];
};

struct Scored {
  Vec3d p;
  double yaw;
  std::size_t score;
  std::size_t order;
};
}  // namespace

ViewpointSet SamplingViewpointGenerator::generate(const std::vector<frontier::FrontierCluster>& clusters,
                                                  const map::OccupancyGrid& grid) const {
  Stopwatch total;
  ViewpointSet out;
  GeneratorStats& st = out.stats;
  const SamplingViewpointParams& P = params_;
  const double min_r2 = P.sensor.min_range_m * P.sensor.min_range_m;
  const double max_r2 = P.sensor.max_range_m * P.sensor.max_range_m;
  detail::FovTable fov;
  fov.inner = yaw_inner_;
  fov.outer = yaw_outer_;
  detail::YawBins bins(fov, P.yaw_resolution_rad);
  const int n_angles = std::max(1, static_cast<int>(std::floor(kTwoPi / P.angle_step_rad + 1e-9)));

  std::vector<Vec3d> cells;
  std::vector<Scored> scored;
  std::vector<std::uint32_t> visible;
  ClearRayTest rays(grid);
  double t_sample = 0.0, t_score = 0.0, t_yaw = 0.0;

  for (std::size_t ci = 0; ci < clusters.size(); ++ci) {
    const frontier::FrontierCluster& cl = clusters[ci];
    cells.clear();
    Vec3d centroid = Vec3d::Zero();
    for (std::size_t k = 0; k < cl.size(); ++k) {  // (stored centres until session 6)
      const Vec3d q = cl.cellCentre(k);
      if (!q.allFinite() || q.cwiseAbs().maxCoeff() > 1e6) {
        ++st.dropped_nonfinite;
        continue;
      }
      cells.push_back(q);
      centroid += q;
    }
    st.frontier_cells += cells.size();
    if (cells.size() < P.min_coverage) continue;
    centroid /= static_cast<double>(cells.size());

    // Cylindrical candidates around the centroid, validity, and the FUEL score
    // at the average yaw towards the cells.
    Stopwatch w;
    scored.clear();
    const double phase = detail::uniform01(P.seed, cl.id) * P.angle_step_rad;
    std::size_t order = 0;
    for (int ri = 0; ri < P.radius_samples; ++ri) {
      const double rho = P.radius_samples == 1
                             ? P.min_radius_m
                             : P.min_radius_m + (P.max_radius_m - P.min_radius_m) * ri / (P.radius_samples - 1);
      for (int ai = 0; ai < n_angles; ++ai) {
        const double a = phase + ai * P.angle_step_rad;
        for (int hi = 0; hi < P.height_samples; ++hi, ++order) {
          const double h = P.height_samples == 1
                               ? P.min_height_m
                               : P.min_height_m + (P.max_height_m - P.min_height_m) * hi / (P.height_samples - 1);
          const Vec3d p = centroid + Vec3d(rho * std::cos(a), rho * std::sin(a), h);
          ++st.candidates_sampled;
          if (!grid.isFree(p) || grid.isOccupiedInflated(p, P.min_clearance_m)) {
            ++st.candidates_rejected;
            continue;
          }
          ++st.candidates_evaluated;
          const double t0 = w.elapsedSeconds();
          double sx = 0.0, sy = 0.0;
          for (const Vec3d& q : cells) {
            const double dx = q.x() - p.x(), dy = q.y() - p.y(), n = std::hypot(dx, dy);
            if (n > 0.0) {
              sx += dx / n;
              sy += dy / n;
            }
          }
          double yaw = std::atan2(sy, sx);
          if (yaw < 0.0) yaw += kTwoPi;
          std::size_t count = 0;
          for (const Vec3d& q : cells) {
            if (!detail::inViewExact(sensor_, fov, p, yaw, q)) continue;
            ++st.rays_cast;
            if (!rays.blocked(p, q)) ++count;  // castRay(p, q, unknown_blocks = false)
          }
          t_score += w.elapsedSeconds() - t0;
          scored.push_back({p, yaw, count, order});
        }
      }
    }
    t_sample += w.elapsedSeconds();

    // Best few, then yaw optimisation of each.
    Stopwatch wy;
    const std::size_t keep = std::min(P.max_viewpoints_per_cluster, scored.size());
    std::partial_sort(scored.begin(), scored.begin() + static_cast<std::ptrdiff_t>(keep), scored.end(),
                      [](const Scored& a, const Scored& b) {
                        return a.score != b.score ? a.score > b.score : a.order < b.order;
                      });
    std::vector<Viewpoint> emitted;
    for (std::size_t k = 0; k < keep; ++k) {
      if (scored[k].score == 0) break;
      const Vec3d p = scored[k].p;
      visible.clear();
      for (std::uint32_t i = 0; i < cells.size(); ++i) {
        const Vec3d d = cells[i] - p;
        const double d2 = d.squaredNorm();
        if (d2 < min_r2 || d2 > max_r2 || d2 <= 0.0) continue;
        ++st.rays_cast;
        if (!rays.blocked(p, cells[i])) visible.push_back(i);
      }
      bins.reset();
      for (const std::uint32_t i : visible) {
        const Vec3d d = cells[i] - p;
        bins.add(d, d.norm());
      }
      const auto b = bins.best();
      double yaw = bins.yawOf(b.first);
      Viewpoint vp;
      for (const std::uint32_t i : visible)
        if (detail::inViewExact(sensor_, fov, p, yaw, cells[i])) vp.covered_cells.push_back(cells[i]);
      // Keep FUEL's yaw when the binned search (a ranking on tabulated FoV
      // widths) ended up worse under the exact test.
      if (vp.covered_cells.size() < scored[k].score) {
        yaw = scored[k].yaw;
        vp.covered_cells.clear();
        for (const std::uint32_t i : visible)
          if (detail::inViewExact(sensor_, fov, p, yaw, cells[i])) vp.covered_cells.push_back(cells[i]);
      }
      vp.coverage = vp.covered_cells.size();
      if (vp.coverage < P.min_coverage) continue;
      vp.position = p;
      vp.yaw_rad = yaw;
      vp.sphere_center = centroid;
      vp.sphere_radius_m = 0.0;
      vp.cluster_id = cl.id;
      emitted.push_back(std::move(vp));
    }
    std::stable_sort(emitted.begin(), emitted.end(),
                     [](const Viewpoint& a, const Viewpoint& b) { return a.coverage > b.coverage; });
    for (auto& vp : emitted) {
      st.covered_cells += vp.coverage;
      out.viewpoints.push_back(std::move(vp));
    }
    t_yaw += wy.elapsedSeconds();
  }
  st.timings.add("candidates", t_sample - t_score);
  st.timings.add("coverage", t_score);
  st.timings.add("yaw", t_yaw);
  out.status = st.frontier_cells == 0 ? GeneratorStatus::NoFrontier
               : out.viewpoints.empty() ? GeneratorStatus::NoViewpoint
                                        : GeneratorStatus::Ok;
  st.timings.add("total", total.elapsedSeconds());
  return out;
}

}  // namespace frozen
}  // namespace viewpoint
}  // namespace bubble
