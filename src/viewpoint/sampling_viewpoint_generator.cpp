#include "bubble/viewpoint/sampling_viewpoint_generator.hpp"

#include <algorithm>
#include <cmath>

#include "bubble/core/error.hpp"
#include "common.hpp"

namespace bubble {
namespace viewpoint {

using detail::kPi;
using detail::kTwoPi;

void SamplingViewpointParams::validate() const {
  BUBBLE_CHECK_PARAM(min_radius_m > 0.0 && min_radius_m <= 100.0, "SamplingViewpointParams.min_radius_m",
                     min_radius_m);
  BUBBLE_CHECK_PARAM(max_radius_m >= min_radius_m && max_radius_m <= 100.0, "SamplingViewpointParams.max_radius_m",
                     max_radius_m);
  BUBBLE_CHECK_PARAM(radius_samples >= 1 && radius_samples <= 100, "SamplingViewpointParams.radius_samples",
                     radius_samples);
  BUBBLE_CHECK_PARAM(angle_step_rad >= 1e-3 && angle_step_rad <= kPi, "SamplingViewpointParams.angle_step_rad",
                     angle_step_rad);
  BUBBLE_CHECK_PARAM(std::abs(min_height_m) <= 100.0, "SamplingViewpointParams.min_height_m", min_height_m);
  BUBBLE_CHECK_PARAM(max_height_m >= min_height_m && std::abs(max_height_m) <= 100.0,
                     "SamplingViewpointParams.max_height_m", max_height_m);
  BUBBLE_CHECK_PARAM(height_samples >= 1 && height_samples <= 100, "SamplingViewpointParams.height_samples",
                     height_samples);
  BUBBLE_CHECK_PARAM(max_viewpoints_per_cluster >= 1 && max_viewpoints_per_cluster <= 1000,
                     "SamplingViewpointParams.max_viewpoints_per_cluster", max_viewpoints_per_cluster);
  BUBBLE_CHECK_PARAM(yaw_resolution_rad >= 1e-3 && yaw_resolution_rad <= kPi,
                     "SamplingViewpointParams.yaw_resolution_rad", yaw_resolution_rad);
  sensor.validate();
  BUBBLE_CHECK_PARAM(min_clearance_m >= 0.0 && min_clearance_m <= 100.0, "SamplingViewpointParams.min_clearance_m",
                     min_clearance_m);
  BUBBLE_CHECK_PARAM(min_coverage >= 1, "SamplingViewpointParams.min_coverage", min_coverage);
}

SamplingViewpointGenerator::SamplingViewpointGenerator(const SamplingViewpointParams& params)
    : params_(params), sensor_((params.validate(), params.sensor)) {
  const detail::FovTable t = detail::buildFovTable(sensor_);
  yaw_inner_ = t.inner;
  yaw_outer_ = t.outer;
  yaw_sure_ = t.sure;
  yaw_sure_valid_ = t.sure_valid;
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
  explicit ClearRayTest(const map::OccupancyGrid& grid)
      : grid_(&grid), walk_(grid), inv_res_(1.0 / grid.resolution()) {
    for (Slot& s : cache_) s.key = ~0ull;
  }

  bool blocked(const Vec3d& a, const Vec3d& b) {
    // coordToKeyChecked + coordToKey on both end points, inline (the same
    // arithmetic: floor(v) > -lim and floor(v) < lim, lim an integer, is
    // v >= 1 - lim and v < lim, false for NaN and inf; the key is
    // floorToInt(v), v = coordinate * (1 / resolution)).
    const double lim = static_cast<double>(map::detail::kKeyLimit - 1);
    double A[3], B[3];
    for (int i = 0; i < 3; ++i) {
      A[i] = a[i] * inv_res_;
      B[i] = b[i] * inv_res_;
      // Out of the key range or not finite: castRay's answer (blocked).
      if (!(A[i] >= 1.0 - lim && A[i] < lim && B[i] >= 1.0 - lim && B[i] < lim))
        return grid_->castRay(a, b, false).blocked;
    }
    const map::CellKey ka(static_cast<std::int32_t>(map::detail::floorToInt(A[0])),
                          static_cast<std::int32_t>(map::detail::floorToInt(A[1])),
                          static_cast<std::int32_t>(map::detail::floorToInt(A[2])));
    const map::CellKey kb(static_cast<std::int32_t>(map::detail::floorToInt(B[0])),
                          static_cast<std::int32_t>(map::detail::floorToInt(B[1])),
                          static_cast<std::int32_t>(map::detail::floorToInt(B[2])));
    if (boxClear(ka, kb)) return false;
    // detail::RayTester visits the cells of castRay's DDA walk on the
    // occupied bitsets (test_view_test: the same answer on every segment).
    return walk_.blocked(a, b);
  }

  /// grid.isOccupiedInflated(p, radius_m), the same answer: that test
  /// visits only cells of the key box [key(p - r), key(p + r)], so a box
  /// without an occupied brick answers false without the cell loop.
  bool occupiedInflated(const Vec3d& p, double radius_m) {
    map::CellKey c;
    if (!grid_->coordToKeyChecked(p, c)) return false;  // as isOccupiedInflated
    const double r = std::max(0.0, radius_m);
    if (boxClear(grid_->coordToKey(p - Vec3d::Constant(r)), grid_->coordToKey(p + Vec3d::Constant(r)))) return false;
    return grid_->isOccupiedInflated(p, radius_m);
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
  detail::RayTester walk_;
  double inv_res_;
  Slot cache_[kSlots];
};

struct Scored {
  Vec3d p;
  double yaw;
  std::size_t score;
  std::size_t order;
  /// Offset of its ray results in the call's ray buffer (one byte per cell
  /// of the cluster: kNotCast / kClear / kBlocked), or npos when pruned.
  std::size_t rays;
};
constexpr std::uint8_t kNotCast = 0, kClear = 1, kBlocked = 2;
constexpr std::size_t kNoRays = static_cast<std::size_t>(-1);

/// The scores of the best `k` candidates seen so far (k =
/// max_viewpoints_per_cluster), to prune the others exactly: candidates are
/// scored in `order` and the final ranking is (score desc, order asc), so a
/// later candidate enters the kept set only with a score strictly above the
/// current k-th best. One that cannot (its in-view cells not yet ray-cast,
/// plus its clear ones so far, are at most that) is never kept, whatever its
/// exact score; its remaining rays are skipped and it is ranked with score 0
/// (below every kept one: it is only pruned when k candidates scored at
/// least the bar, and a bar of 0 is only reached by a true 0).
class TopScores {
 public:
  explicit TopScores(std::size_t k) : k_(k) {}
  void reset() { best_.clear(); }
  /// Scores above bar() can enter the kept set; none below or at it can
  /// (meaningful only when full()).
  bool full() const { return best_.size() >= k_; }
  std::size_t bar() const { return best_.front(); }
  void add(std::size_t score) {
    // best_ ascending: front() is the k-th best once full.
    if (full()) {
      if (score <= best_.front()) return;
      best_.erase(best_.begin());
    }
    best_.insert(std::upper_bound(best_.begin(), best_.end(), score), score);
  }

 private:
  std::size_t k_;
  std::vector<std::size_t> best_;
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
  fov.sure = yaw_sure_;
  fov.sure_valid = yaw_sure_valid_;
  detail::YawBins bins(fov, P.yaw_resolution_rad);
  const int n_angles = std::max(1, static_cast<int>(std::floor(kTwoPi / P.angle_step_rad + 1e-9)));

  std::vector<Vec3d> cells;
  std::vector<Scored> scored;
  std::vector<std::uint32_t> visible, in_view;
  std::vector<std::uint8_t> ray_buf;
  TopScores top(P.max_viewpoints_per_cluster);
  ClearRayTest rays(grid);
  double t_sample = 0.0, t_score = 0.0, t_yaw = 0.0;

  for (std::size_t ci = 0; ci < clusters.size(); ++ci) {
    const frontier::FrontierCluster& cl = clusters[ci];
    cells.clear();
    Vec3d centroid = Vec3d::Zero();
    for (std::size_t k = 0; k < cl.size(); ++k) {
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
    ray_buf.clear();
    top.reset();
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
          if (!grid.isFree(p) || rays.occupiedInflated(p, P.min_clearance_m)) {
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
          // SensorModel::inView(p, yaw, q) for every cell (ViewTest: the same
          // answer, the rotation computed once), then the rays of the cells
          // in view, stopped as soon as the candidate cannot be kept.
          const detail::ViewTest view(sensor_, fov, p, yaw);
          in_view.clear();
          for (std::uint32_t i = 0; i < cells.size(); ++i)
            if (view(cells[i])) in_view.push_back(i);
          std::size_t count = 0;
          std::size_t off = ray_buf.size();
          ray_buf.resize(off + cells.size(), kNotCast);
          for (std::size_t k = 0; k < in_view.size(); ++k) {
            if (top.full() && count + (in_view.size() - k) <= top.bar()) {
              off = kNoRays;  // cannot be kept: rays skipped, ranked last
              count = 0;
              break;
            }
            ++st.rays_cast;
            const std::uint32_t i = in_view[k];
            const bool b = rays.blocked(p, cells[i]);  // castRay(p, q, unknown_blocks = false)
            ray_buf[off + i] = b ? kBlocked : kClear;
            if (!b) ++count;
          }
          if (off == kNoRays) {
            ray_buf.resize(ray_buf.size() - cells.size());
          } else {
            top.add(count);
          }
          t_score += w.elapsedSeconds() - t0;
          scored.push_back({p, yaw, count, order, off});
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
      // A kept candidate was never pruned (score > 0 above every pruned
      // one's 0), so its rays towards the cells in view at its scoring yaw
      // are in the buffer: only the other cells in range are cast.
      const std::uint8_t* known = ray_buf.data() + scored[k].rays;
      visible.clear();
      for (std::uint32_t i = 0; i < cells.size(); ++i) {
        const Vec3d d = cells[i] - p;
        const double d2 = d.squaredNorm();
        if (d2 < min_r2 || d2 > max_r2 || d2 <= 0.0) continue;
        bool clear;
        if (known[i] != kNotCast) {
          clear = known[i] == kClear;
        } else {
          ++st.rays_cast;
          clear = !rays.blocked(p, cells[i]);
        }
        if (clear) visible.push_back(i);
      }
      bins.reset();
      for (const std::uint32_t i : visible) {
        const Vec3d d = cells[i] - p;
        bins.add(d, d.norm());
      }
      const auto b = bins.best();
      double yaw = bins.yawOf(b.first);
      Viewpoint vp;
      {
        const detail::ViewTest view(sensor_, fov, p, yaw);
        for (const std::uint32_t i : visible)
          if (view(cells[i])) vp.covered_cells.push_back(cells[i]);
      }
      // Keep FUEL's yaw when the binned search (a ranking on tabulated FoV
      // widths) ended up worse under the exact test.
      if (vp.covered_cells.size() < scored[k].score) {
        yaw = scored[k].yaw;
        vp.covered_cells.clear();
        const detail::ViewTest view(sensor_, fov, p, yaw);
        for (const std::uint32_t i : visible)
          if (view(cells[i])) vp.covered_cells.push_back(cells[i]);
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

}  // namespace viewpoint
}  // namespace bubble
