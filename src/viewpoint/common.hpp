// Internal pieces shared by the two viewpoint generators (not installed).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <unordered_map>
#include <utility>
#include <vector>

#include "bubble/core/sensor_model.hpp"
#include "bubble/core/types.hpp"
#include "bubble/frontier/frontier_extractor.hpp"
#include "bubble/map/occupancy_grid.hpp"
#include "bubble/viewpoint/sphere_viewpoint_generator.hpp"

namespace bubble {
namespace viewpoint {
namespace detail {

constexpr double kPi = 3.14159265358979323846;
constexpr double kTwoPi = 2.0 * kPi;

/// SplitMix64 (Steele et al. 2014): a stateless hash -> uniform [0, 1) so that
/// a sphere's / cluster's random phase depends only on (seed, its index), not
/// on the order in which the queue visits it.
inline double uniform01(std::uint64_t seed, std::uint64_t index) {
  std::uint64_t z = seed + 0x9E3779B97F4A7C15ull * (index + 1);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  z ^= z >> 31;
  return static_cast<double>(z >> 11) * (1.0 / 9007199254740992.0);
}

/// std::floor(v) as an integer, without the libm call the x86-64 baseline
/// makes for std::floor (no SSE4.1 roundsd): truncate, then step down when
/// truncation went up (negative non-integers). Exact for |v| < 2^52, which
/// every caller ensures (keys and bucket coordinates are range-checked or
/// bounded) — the same domain in which the former static_cast of std::floor
/// was defined.
inline std::int64_t floorToInt(double v) {
  const auto t = static_cast<std::int64_t>(v);
  return t - (static_cast<double>(t) > v ? 1 : 0);
}

/// atan2 to ~1e-5 rad (minimax polynomial on [0, 1]). Only used to place a
/// cell's yaw interval into bins for ranking candidates; the winner's
/// coverage is recomputed with the exact SensorModel test.
inline double fastAtan2(double y, double x) {
  const double ax = std::abs(x), ay = std::abs(y);
  const double mx = std::max(ax, ay), mn = std::min(ax, ay);
  if (mx == 0.0) return 0.0;
  const double a = mn / mx, s = a * a;
  double r = ((-0.0464964749 * s + 0.15931422) * s - 0.327622764) * s * a + a;
  if (ay > ax) r = 0.5 * kPi - r;
  if (x < 0.0) r = kPi - r;
  return y < 0.0 ? -r : r;
}

/// Half-width [rad] of the set of relative azimuths (cell azimuth minus
/// vehicle yaw) that keep a direction of elevation e in the FoV, tabulated
/// over sin(e): -1 never in view, >= pi in view at every yaw.
/// `inner` holds per bin the minimum over its edges and midpoint (used to rank
/// candidates; the winner is re-checked exactly), `outer` an upper bound
/// (maximum over the bin and its neighbours plus kOuterMarginRad) used only to
/// skip the exact test for cells that cannot be in view.
constexpr int kYawTableBins = 256;
constexpr double kOuterMarginRad = 0.02;
constexpr double kSureMarginRad = 1e-3;
struct FovTable {
  std::vector<double> inner, outer;
  /// Per bin a lower bound of the half-width over the bin and its neighbours
  /// minus kSureMarginRad (-1: none), valid only when sure_valid: the FoV
  /// types whose in-view yaws at a fixed elevation provably form one interval
  /// around the cell's azimuth (no mount pitch). Used by ViewTest to accept
  /// without the exact test.
  std::vector<double> sure;
  bool sure_valid = false;
  static int bin(double sin_elevation) {
    const int i = static_cast<int>((sin_elevation + 1.0) * (0.5 * kYawTableBins));
    return std::min(std::max(i, 0), kYawTableBins - 1);
  }
};
FovTable buildFovTable(const SensorModel& sensor);

/// Wraps to [-pi, pi].
inline double wrapPi(double a) {
  a = std::fmod(a + kPi, kTwoPi);
  if (a < 0.0) a += kTwoPi;
  return a - kPi;
}

/// SensorModel::inView(p, yaw, q), with the outer table as a cheap pre-filter
/// (the result is exactly the SensorModel's whenever the filter passes).
inline bool inViewExact(const SensorModel& sensor, const FovTable& t, const Vec3d& p, double yaw, const Vec3d& q) {
  const Vec3d d = q - p;
  const double dist = d.norm();
  if (!(dist > 0.0)) return false;
  const double w = t.outer[static_cast<std::size_t>(FovTable::bin(d.z() / dist))];
  if (w < 0.0) return false;
  if (w < kPi && std::abs(wrapPi(fastAtan2(d.y(), d.x()) - yaw)) > w) return false;
  return sensor.inView(p, yaw, q);
}

/// Counts, per yaw bin, the (weighted) cells in the FoV: a difference array
/// over the circle of yaw bins.
class YawBins {
 public:
  YawBins(const FovTable& table, double yaw_resolution_rad)
      : table_(&table.inner),
        n_(std::max(1, static_cast<int>(std::ceil(kTwoPi / yaw_resolution_rad - 1e-9)))),
        res_(kTwoPi / n_),
        inv_res_(n_ / kTwoPi),
        diff_(static_cast<std::size_t>(n_) + 1, 0) {}
  // Counts are int32 (a weight is at most the frontier size): half the
  // memory traffic of reset() and best(), which run once per candidate.

  int bins() const { return n_; }
  double yawOf(int k) const { return k * res_; }

  void reset() {
    std::fill(diff_.begin(), diff_.end(), 0);
    full_ = 0;
    added_ = 0;
  }
  /// Total weight added since reset() that some yaw sees: an upper bound of
  /// best().second (callers skip best() when it cannot reach a threshold).
  std::int64_t added() const { return added_ + full_; }
  /// Adds a cell (or a group of `weight` cells) at offset d = q - p, |d| =
  /// dist > 0. False when no yaw bin sees it.
  bool add(const Vec3d& d, double dist, std::int32_t weight = 1) {
    const double w = (*table_)[static_cast<std::size_t>(FovTable::bin(d.z() / dist))];
    if (w < 0.0) return false;
    if (w >= kPi) {
      full_ += weight;
      return true;
    }
    return insert(w, fastAtan2(d.y(), d.x()), weight);
  }
  /// add() with sin(elevation) = d.z / dist and alpha = fastAtan2(d.y, d.x)
  /// computed by the caller (BatchAngles: two cells at a time).
  bool addAngles(double sin_elevation, double alpha, std::int32_t weight) {
    const double w = (*table_)[static_cast<std::size_t>(FovTable::bin(sin_elevation))];
    if (w < 0.0) return false;
    if (w >= kPi) {
      full_ += weight;
      return true;
    }
    return insert(w, alpha, weight);
  }

 private:
  bool insert(double w, double alpha, std::int32_t weight) {
    // alpha in [-pi, pi] and w < pi, so (alpha -+ w) / res lies in (-n, n):
    // shifting by n makes truncation a floor and the wrap a single compare
    // (no integer division in the hot loop).
    const double a_lo = (alpha - w) * inv_res_ + n_, a_hi = (alpha + w) * inv_res_ + n_;
    int lo = static_cast<int>(a_lo);
    if (static_cast<double>(lo) < a_lo) ++lo;  // ceil
    const int hi = static_cast<int>(a_hi);     // floor (a_hi > 0)
    if (hi < lo) return false;
    const int len = hi - lo + 1;
    if (len >= n_) {
      full_ += weight;
      return true;
    }
    added_ += weight;
    int lm = lo - n_;
    if (lm < 0) lm += n_;
    if (lm >= n_) lm -= n_;
    diff_[static_cast<std::size_t>(lm)] += weight;
    if (lm + len <= n_) {
      diff_[static_cast<std::size_t>(lm + len)] -= weight;
    } else {
      diff_[static_cast<std::size_t>(n_)] -= weight;
      diff_[0] += weight;
      diff_[static_cast<std::size_t>(lm + len - n_)] -= weight;
    }
    return true;
  }

 public:
  /// Best bin (lowest index among ties) and its count.
  std::pair<int, std::size_t> best() const {
    std::int32_t run = 0, best = -1;
    int bk = 0;
    const std::int32_t* d = diff_.data();
    for (int k = 0; k < n_; ++k) {
      run += d[k];
      if (run > best) {
        best = run;
        bk = k;
      }
    }
    return {bk, static_cast<std::size_t>(std::max<std::int32_t>(0, best)) + static_cast<std::size_t>(full_)};
  }

 private:
  const std::vector<double>* table_;
  int n_;
  double res_, inv_res_;
  std::vector<std::int32_t> diff_;
  std::int64_t full_ = 0, added_ = 0;
};

/// Frontier cells merged per cube of the ranking voxel: mean position and
/// count. From a viewpoint at least a few voxels away the cells of one cube
/// are nearly co-directional, so candidates are ranked over groups (O(groups)
/// instead of O(cells)); the winner's coverage is then counted cell by cell.
struct CellGroup {
  Vec3d p;
  std::int32_t weight;
};

/// The per-cell arithmetic of ranking a candidate p against many cell groups
/// (the hot loop of candidate ranking: a sqrt and two divisions per group),
/// for the groups stored as separate coordinate arrays, two groups per SSE2
/// instruction. The results are bit-identical to the scalar expressions
/// (d = g - p, d2 = (dx^2 + dy^2) + dz^2, sin_el = dz / sqrt(d2),
/// alpha = fastAtan2(dy, dx)): the same IEEE operations in the same order,
/// only two lanes at a time (on builds where the compiler does not contract
/// the scalar form into FMA, e.g. the default x86-64 target; with FMA the
/// two agree up to rounding). Groups outside (min_r2, max_r2) or at p get
/// valid = 0.
struct GroupArrays {
  std::vector<double> x, y, z;
  std::vector<std::int32_t> weight;
  void assign(const std::vector<CellGroup>& groups);
  std::size_t size() const { return x.size(); }
};
struct BatchAngles {
  std::vector<double> sin_el, alpha;
  std::vector<std::uint8_t> valid;
  void compute(const GroupArrays& g, const Vec3d& p, double min_r2, double max_r2);
};

/// SensorModel::inView(p, yaw, q) for many q at one (p, yaw), with the same
/// answer for every q. The rotation is precomputed exactly as
/// SensorModel::inView computes it, so the exact path is bit-identical to it.
/// Two table tests skip it for most cells: `outer` (an upper bound of the
/// yaw half-width, plus a margin) rejects, and `sure` (a lower bound, minus
/// a margin; FovTable::sure_valid) accepts cells well inside the FoV and range.
class ViewTest {
 public:
  ViewTest(const SensorModel& sensor, const FovTable& table, const Vec3d& p, double yaw_rad);
  bool operator()(const Vec3d& q) const {
    const Vec3d w = q - p_;
    const double d2 = w.squaredNorm();
    if (!(d2 > 0.0) || d2 > max_r2_out_ || d2 < min_r2_out_) return false;
    const double dist = std::sqrt(d2);
    const std::size_t b = static_cast<std::size_t>(FovTable::bin(w.z() / dist));
    const double wo = table_->outer[b];
    if (wo < 0.0) return false;
    double rel = 0.0;
    if (wo < kPi || sure_ok_) {
      // fastAtan2 in [-pi, pi], yaw_ in [0, 2 pi): rel in [-3 pi, pi].
      rel = fastAtan2(w.y(), w.x()) - yaw_;
      if (rel < -kPi) rel += kTwoPi;
      rel = std::abs(rel);
      if (wo < kPi && rel > wo) return false;
    }
    if (sure_ok_ && d2 >= min_r2_in_ && d2 <= max_r2_in_ && rel <= table_->sure[b]) return true;
    return sensor_->inViewLocal(Vec3d(c_ * w.x() + s_ * w.y(), -s_ * w.x() + c_ * w.y(), w.z()));
  }

 private:
  const SensorModel* sensor_;
  const FovTable* table_;
  Vec3d p_;
  double yaw_, c_, s_;
  double min_r2_out_, max_r2_out_, min_r2_in_, max_r2_in_;
  bool sure_ok_;
};

/// OccupancyGrid::castRay(a, b, /*unknown_blocks=*/false).blocked with the
/// same answer for every segment, about 2-3x cheaper (the fallback's and the
/// leftover claim's ~10,000 rays were ~30 % of a sphere generate() call).
/// It visits exactly the cells of map::detail::Dda (the same set-up
/// arithmetic and the same axis choice: the lowest t_max among the axes with
/// steps left, ties to the lower axis), so the visited set is identical; only
/// the cell lookup differs: the chunk's occupied bitset instead of its state
/// array, the local index stepped incrementally, and the chunk pointers of
/// recently crossed chunks kept in a small direct-mapped cache (no hash-table
/// probe per chunk crossing). Not thread-safe (the cache); one per call.
class RayTester {
 public:
  explicit RayTester(const map::OccupancyGrid& grid) : grid_(&grid), inv_res_(1.0 / grid.resolution()) {
    for (Slot& s : cache_) s.key = ~0ull;
  }
  /// True when an occupied cell is on the segment, or an endpoint is not
  /// finite or outside the key range (castRay's "blocked" for those).
  bool blocked(const Vec3d& a, const Vec3d& b) const;

 private:
  const map::detail::GridChunk* chunk(std::uint64_t packed) const {
    Slot& s = cache_[(packed ^ (packed >> 21) ^ (packed >> 42)) & (kSlots - 1)];
    if (s.key != packed) {
      s.key = packed;
      s.chunk = grid_->findChunkPacked(packed);
    }
    return s.chunk;
  }
  struct Slot {
    std::uint64_t key;
    const map::detail::GridChunk* chunk;
  };
  static constexpr std::size_t kSlots = 256;
  const map::OccupancyGrid* grid_;
  double inv_res_;
  mutable Slot cache_[kSlots];
};

/// The frontier cells of one generate() call: finite cell centres, their
/// cluster ids, alive flags, and a dense bucket grid (counting-sorted, CSR)
/// over their bounding box for ball queries.
class FrontierSet {
 public:
  /// Collects the finite cells of `clusters` (in input order), counting the
  /// dropped non-finite ones, and orders them by bucket (cubes of at least
  /// bucket_m; larger when the bounding box would need too many buckets).
  void build(const std::vector<frontier::FrontierCluster>& clusters, double bucket_m,
             std::size_t& dropped_nonfinite);

  std::size_t size() const { return pos_.size(); }
  const Vec3d& pos(std::size_t i) const { return pos_[i]; }
  std::uint64_t cluster(std::size_t i) const { return cluster_ids_[cluster_[i]]; }
  bool alive(std::size_t i) const { return alive_[i] != 0; }
  void kill(std::size_t i) {
    alive_count_ -= alive_[i];
    alive_[i] = 0;
    alive_bits_[i >> 6] &= ~(std::uint64_t{1} << (i & 63));
  }
  std::size_t aliveCount() const { return alive_count_; }
  /// Bounding box of the cells (empty set: a zero box at the origin).
  const Vec3d& lo() const { return lo_; }
  const Vec3d& hi() const { return hi_; }

  /// Each cell's ranking voxel floor(q / voxel_m) as one index into a dense
  /// grid over the cells' voxel bounds, computed once per call: groupCells
  /// runs over the cells of every sphere, so a cell is grouped many times.
  /// False (nothing stored) when that grid would be large next to the cell
  /// count (sparse frontier, tiny voxel); groupCells then computes voxels.
  bool computeVoxelKeys(double voxel_m);
  bool hasVoxelKeys(double voxel_m) const { return voxel_m_ == voxel_m && !vkey_.empty(); }
  std::uint32_t voxelKey(std::size_t i) const { return vkey_[i]; }
  std::size_t voxelCount() const { return voxel_count_; }

  /// Appends to `out` the alive cells with |q - c| <= r, in cell order.
  void aliveInBall(const Vec3d& c, double r, std::vector<std::uint32_t>& out) const { inBall(c, r, true, out); }
  /// Same for all cells, alive or not.
  void cellsInBall(const Vec3d& c, double r, std::vector<std::uint32_t>& out) const { inBall(c, r, false, out); }

 private:
  void inBall(const Vec3d& c, double r, bool alive_only, std::vector<std::uint32_t>& out) const;
  std::int64_t coord(double v, int axis) const { return floorToInt((v - lo_[axis]) * inv_bucket_); }

  std::vector<Vec3d> pos_;
  std::vector<std::uint32_t> cluster_;       // index into cluster_ids_
  std::vector<std::uint64_t> cluster_ids_;  // FrontierCluster::id per input cluster
  std::vector<std::uint8_t> alive_;
  /// alive_ as a bitset: the alive-only ball queries skip 64 dead cells per
  /// word (late in the loop most cells in a sphere are covered).
  std::vector<std::uint64_t> alive_bits_;
  std::size_t alive_count_ = 0;
  Vec3d lo_ = Vec3d::Zero(), hi_ = Vec3d::Zero();
  double inv_bucket_ = 1.0;
  std::int64_t n_[3] = {1, 1, 1};
  std::vector<std::uint32_t> start_;  // bucket b holds cells [start_[b], start_[b + 1])
  std::vector<std::uint32_t> vkey_;   // computeVoxelKeys
  double voxel_m_ = 0.0;
  std::size_t voxel_count_ = 0;
};

/// Reusable scratch of groupCells (a stamped dense slot grid, so a call costs
/// O(cells), not a hash map per call).
struct GroupScratch {
  std::vector<std::uint32_t> stamp, slot;
  std::uint32_t gen = 0;
};
/// Groups the cells `idx` (in their order; voxels aligned to the world
/// origin) into `out`, in order of first appearance; voxel_m = 0: one group
/// per cell.
void groupCells(const FrontierSet& F, const std::vector<std::uint32_t>& idx, double voxel_m, GroupScratch& scratch,
                std::vector<CellGroup>& out);

/// The generators' obstacle distance over the kd-tree of occupied cell
/// centres: the nearest within max_distance_m, +infinity beyond.
inline ObstacleDistance kdObstacleDistance(const kdtree::IkdTree<Vec3f>& obstacles) {
  return [&obstacles](const Vec3d& q, double max_distance_m) {
    return obstacles.nearestDistanceWithin(q, max_distance_m);
  };
}

}  // namespace detail
}  // namespace viewpoint
}  // namespace bubble
