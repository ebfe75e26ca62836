#include "bubble/sim/voxel_grid.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "bubble/core/error.hpp"

namespace bubble {
namespace sim {
namespace {
constexpr double kInf = std::numeric_limits<double>::infinity();

std::uint64_t mix64(std::uint64_t x) {
  x += 0x9e3779b97f4a7c15ull;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ull;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebull;
  return x ^ (x >> 31);
}
}  // namespace

VoxelGrid::VoxelGrid(const Aabb& bounds, double resolution_m) : res_(resolution_m) {
  BUBBLE_CHECK_PARAM(std::isfinite(resolution_m) && resolution_m > 0.0, "VoxelGrid.resolution_m",
                     resolution_m);
  BUBBLE_CHECK_PARAM(bounds.min.allFinite() && bounds.max.allFinite() && !bounds.isEmpty(),
                     "VoxelGrid.bounds", bounds.volume());
  // Origin on the global lattice (multiples of res) so cell centres are at
  // (n + 0.5) * res regardless of the requested bounds.
  origin_ = (bounds.min / res_).array().floor().matrix() * res_;
  const Vec3d top = ((bounds.max / res_).array().ceil().matrix()) * res_;
  const Vec3d cells = ((top - origin_) / res_).array().round().matrix();
  const double total_chunks = std::ceil(std::max(1.0, cells.x()) / kChunkSize) *
                              std::ceil(std::max(1.0, cells.y()) / kChunkSize) *
                              std::ceil(std::max(1.0, cells.z()) / kChunkSize);
  BUBBLE_CHECK_PARAM(total_chunks < 2.0e9, "VoxelGrid.bounds (chunk slots)", total_chunks);
  dims_ = cells.cwiseMax(Vec3d::Ones()).cast<int>();
  chunk_dims_ = Vec3i((dims_.x() + kChunkSize - 1) >> kChunkShift,
                      (dims_.y() + kChunkSize - 1) >> kChunkShift,
                      (dims_.z() + kChunkSize - 1) >> kChunkShift);
  chunk_index_.assign(static_cast<std::size_t>(chunk_dims_.x()) * chunk_dims_.y() * chunk_dims_.z(),
                      -1);
}

Aabb VoxelGrid::bounds() const {
  if (chunk_index_.empty()) return Aabb();
  return Aabb(origin_, origin_ + dims_.cast<double>() * res_);
}

bool VoxelGrid::keyOf(const Vec3d& p, Vec3i& key) const {
  if (!p.allFinite() || chunk_index_.empty()) return false;
  const Vec3d g = (p - origin_) / res_;
  if ((g.array() < 0.0).any()) return false;
  const Vec3i k = g.array().floor().cast<int>();
  if (!inside(k)) return false;
  key = k;
  return true;
}

Vec3i VoxelGrid::keyOfUnchecked(const Vec3d& p) const {
  return ((p - origin_) / res_).array().floor().cast<int>();
}

bool VoxelGrid::setOccupied(const Vec3i& key, bool occupied) {
  if (!inside(key)) return false;
  std::int32_t& ci = chunk_index_[chunkSlot(key)];
  if (ci < 0) {
    if (!occupied) return true;
    ci = static_cast<std::int32_t>(chunks_.size());
    chunks_.emplace_back();
    chunk_masks_.push_back(0);
  }
  Chunk& ch = chunks_[static_cast<std::size_t>(ci)];
  const std::size_t b = brickOf(key);
  const std::uint64_t bit = std::uint64_t{1} << cellOf(key);
  if (occupied) {
    ch.bricks[b] |= bit;
    ch.mask |= std::uint64_t{1} << b;
  } else {
    ch.bricks[b] &= ~bit;
    if (ch.bricks[b] == 0) ch.mask &= ~(std::uint64_t{1} << b);
  }
  chunk_masks_[static_cast<std::size_t>(ci)] = ch.mask;
  return true;
}

bool VoxelGrid::setOccupied(const Vec3d& p, bool occupied) {
  Vec3i k;
  return keyOf(p, k) && setOccupied(k, occupied);
}

bool VoxelGrid::cellRange(const Aabb& box, Vec3i& lo, Vec3i& hi) const {
  if (box.isEmpty() || chunk_index_.empty()) return false;
  // Cells whose centre c = origin + (k + 0.5) res satisfies min <= c <= max.
  // The small tolerance keeps boxes given on the 0.1 m lattice exact despite
  // rounding (a wall [0, 0.2] gets exactly two cells).
  constexpr double kTol = 1e-9;
  const Vec3d a = ((box.min - origin_) / res_).array() - 0.5 - kTol;
  const Vec3d b = ((box.max - origin_) / res_).array() - 0.5 + kTol;
  lo = a.array().ceil().cast<int>().max(0);
  hi = b.array().floor().cast<int>().min((dims_ - Vec3i::Ones()).array());
  return (lo.array() <= hi.array()).all();
}

void VoxelGrid::fillBox(const Aabb& box, bool occupied) {
  Vec3i lo, hi;
  if (!cellRange(box, lo, hi)) return;
  for (int z = lo.z(); z <= hi.z(); ++z)
    for (int y = lo.y(); y <= hi.y(); ++y)
      for (int x = lo.x(); x <= hi.x(); ++x) setOccupied(Vec3i(x, y, z), occupied);
}

void VoxelGrid::fillEllipsoid(const Vec3d& c, const Vec3d& r, bool occupied) {
  if ((r.array() <= 0.0).any()) return;
  Vec3i lo, hi;
  if (!cellRange(Aabb(c - r, c + r), lo, hi)) return;
  for (int z = lo.z(); z <= hi.z(); ++z)
    for (int y = lo.y(); y <= hi.y(); ++y)
      for (int x = lo.x(); x <= hi.x(); ++x) {
        const Vec3i k(x, y, z);
        const Vec3d d = (centre(k) - c).cwiseQuotient(r);
        if (d.squaredNorm() <= 1.0) setOccupied(k, occupied);
      }
}

void VoxelGrid::fillCylinderZ(double x, double y, double radius_m, double z0, double z1,
                              bool occupied) {
  if (radius_m <= 0.0 || z1 < z0) return;
  Vec3i lo, hi;
  if (!cellRange(Aabb(Vec3d(x - radius_m, y - radius_m, z0), Vec3d(x + radius_m, y + radius_m, z1)),
                 lo, hi))
    return;
  const double r2 = radius_m * radius_m;
  for (int j = lo.y(); j <= hi.y(); ++j)
    for (int i = lo.x(); i <= hi.x(); ++i) {
      const Vec3d c = centre(Vec3i(i, j, lo.z()));
      const double dx = c.x() - x, dy = c.y() - y;
      if (dx * dx + dy * dy > r2) continue;
      for (int k = lo.z(); k <= hi.z(); ++k) setOccupied(Vec3i(i, j, k), occupied);
    }
}

namespace {

/// One level of the hierarchical traversal: steps through the level's cells
/// (kScale base cells per edge, integer coordinates in [lo, hi]) along
/// g(t) = g0 + dpr * t (g in base cells, t in metres) from t_start to t_end,
/// calling visit(v, t_enter, t_leave) for each cell until it returns true.
/// `rid[a]` = res / dir[a] (metres per base cell along the ray, signed) and
/// `t_delta[a]` = |rid[a]|; kScale is a template parameter so the per-level
/// scaling folds into constants (no division on entering a level).
template <int kScale, typename Visit>
inline bool traverseLevel(const double g0[3], const double dpr[3], const double rid[3],
                          const int lo[3], const int hi[3], double t_start, double t_end,
                          const int step[3], const double t_delta[3], Visit&& visit) {
  constexpr double kInvScale = 1.0 / static_cast<double>(kScale);
  int v[3];
  double t_max[3];
  for (int a = 0; a < 3; ++a) {
    const double p = (g0[a] + dpr[a] * t_start) * kInvScale;
    v[a] = std::min(std::max(static_cast<int>(std::floor(p)), lo[a]), hi[a]);
    t_max[a] = step[a] == 0 ? kInf
                            : t_start + (static_cast<double>(v[a] + (step[a] > 0 ? 1 : 0)) - p) *
                                            (kScale * rid[a]);
  }
  // The boundary times live in three scalars (registers), not an array
  // indexed by the stepped axis: the indexed store/load pair was the
  // critical path of every step. The axis choice is branch-free (it is
  // unpredictable along a ray) with the tie rule of the ternary chain
  // t0 < t1 ? (t0 < t2 ? 0 : 2) : (t1 < t2 ? 1 : 2), so ties at edges and
  // corners step the same axis as before.
  double t0 = t_max[0], t1 = t_max[1], t2 = t_max[2];
  const double d0 = step[0] != 0 ? t_delta[0] * kScale : 0.0;
  const double d1 = step[1] != 0 ? t_delta[1] * kScale : 0.0;
  const double d2 = step[2] != 0 ? t_delta[2] * kScale : 0.0;
  double t = t_start;
  for (;;) {
    const bool lt01 = t0 < t1;
    const bool c0 = lt01 & (t0 < t2);
    const bool c1 = !lt01 & (t1 < t2);
    const bool c2 = !(c0 | c1);
    const double tm = std::min(std::min(t0, t1), t2);  // == t_max of the chosen axis
    const double t_leave = std::min(tm, t_end);
    if (visit(v, t, t_leave)) return true;
    if (tm > t_end) return false;
    t = tm;
    v[0] += c0 ? step[0] : 0;
    v[1] += c1 ? step[1] : 0;
    v[2] += c2 ? step[2] : 0;
    if (v[0] < lo[0] || v[0] > hi[0] || v[1] < lo[1] || v[1] > hi[1] || v[2] < lo[2] ||
        v[2] > hi[2])
      return false;
    t0 += c0 ? d0 : 0.0;
    t1 += c1 ? d1 : 0.0;
    t2 += c2 ? d2 : 0.0;
  }
}

}  // namespace

RayHit VoxelGrid::castRay(const Vec3d& origin, const Vec3d& dir, double max_range_m) const {
  RayHit out;
  if (chunk_index_.empty() || !origin.allFinite() || !dir.allFinite() || !(max_range_m > 0.0) ||
      !std::isfinite(max_range_m))
    return out;
  BUBBLE_ASSERT(std::abs(dir.norm() - 1.0) < 1e-6);

  // Work in cell units: g(t) = g0 + dir * t / res, t in metres. The
  // per-level scalings below are powers of two, so the arithmetic (and every
  // hit) is bit-identical to a division per level.
  const Vec3d g0 = (origin - origin_) / res_;
  const Vec3d extent = dims_.cast<double>();
  int step[3];
  double t_delta[3], g[3], dpr[3], rid[3];  // per base cell
  for (int a = 0; a < 3; ++a) {
    step[a] = dir[a] > 0.0 ? 1 : (dir[a] < 0.0 ? -1 : 0);
    rid[a] = dir[a] != 0.0 ? res_ / dir[a] : kInf;
    t_delta[a] = std::abs(rid[a]);
    g[a] = g0[a];
    dpr[a] = dir[a] / res_;
  }
  double t_enter = 0.0, t_exit = max_range_m;
  for (int a = 0; a < 3; ++a) {  // clip to the grid box (slab test)
    if (dir[a] == 0.0) {
      if (g0[a] < 0.0 || g0[a] >= extent[a]) return out;
      continue;
    }
    double t0 = (0.0 - g0[a]) * rid[a], t1 = (extent[a] - g0[a]) * rid[a];
    if (t0 > t1) std::swap(t0, t1);
    t_enter = std::max(t_enter, t0);
    t_exit = std::min(t_exit, t1);
  }
  if (t_enter > t_exit) return out;

  const int clo[3] = {0, 0, 0};
  const int chi[3] = {chunk_dims_.x() - 1, chunk_dims_.y() - 1, chunk_dims_.z() - 1};
  const int bmax[3] = {((dims_.x() + kBrickSize - 1) >> kBrickShift) - 1,
                       ((dims_.y() + kBrickSize - 1) >> kBrickShift) - 1,
                       ((dims_.z() + kBrickSize - 1) >> kBrickShift) - 1};
  const int vmax[3] = {dims_.x() - 1, dims_.y() - 1, dims_.z() - 1};

  traverseLevel<kChunkSize>(g, dpr, rid, clo, chi, t_enter, t_exit, step, t_delta,
                [&](const int* c, double tc0, double tc1) {
    const std::int32_t ci = chunkAt(c[0], c[1], c[2]);
    if (ci < 0) return false;
    // Empty bricks are rejected from the dense mask array (8 bytes a chunk,
    // cache resident); only non-empty bricks touch the chunk's 512-byte
    // payload, which for a forest does not fit in L2.
    const std::uint64_t mask = chunk_masks_[static_cast<std::size_t>(ci)];
    const Chunk& ch = chunks_[static_cast<std::size_t>(ci)];
    int blo[3], bhi[3];
    for (int a = 0; a < 3; ++a) {
      blo[a] = c[a] << (kChunkShift - kBrickShift);
      bhi[a] = std::min(blo[a] + (kChunkSize / kBrickSize) - 1, bmax[a]);
    }
    return traverseLevel<kBrickSize>(g, dpr, rid, blo, bhi, tc0, tc1, step, t_delta,
                         [&](const int* b, double tb0, double tb1) {
      const int bi = (b[0] & 3) | ((b[1] & 3) << 2) | ((b[2] & 3) << 4);
      if (!((mask >> bi) & 1u)) return false;
      const std::uint64_t word = ch.bricks[static_cast<std::size_t>(bi)];
      int vlo[3], vhi[3];
      for (int a = 0; a < 3; ++a) {
        vlo[a] = b[a] << kBrickShift;
        vhi[a] = std::min(vlo[a] + kBrickSize - 1, vmax[a]);
      }
      return traverseLevel<1>(g, dpr, rid, vlo, vhi, tb0, tb1, step, t_delta,
                           [&](const int* v, double tv0, double) {
        const unsigned bit = static_cast<unsigned>((v[0] & 3) | ((v[1] & 3) << 2) | ((v[2] & 3) << 4));
        if (!((word >> bit) & 1u)) return false;
        out.hit = true;
        out.distance_m = std::max(tv0, 0.0);
        out.cell = Vec3i(v[0], v[1], v[2]);
        return true;
      });
    });
  });
  return out;
}

bool VoxelGrid::sphereCollides(const Vec3d& p, double r) const {
  if (!p.allFinite() || !(r >= 0.0)) return false;
  Vec3i lo, hi;
  // Cells whose cube may touch the ball: centres within r + res/2 per axis.
  if (!cellRange(Aabb(p - Vec3d::Constant(r + 0.5 * res_), p + Vec3d::Constant(r + 0.5 * res_)),
                 lo, hi))
    return false;
  const double r2 = r * r, h = 0.5 * res_;
  for (int z = lo.z(); z <= hi.z(); ++z)
    for (int y = lo.y(); y <= hi.y(); ++y)
      for (int x = lo.x(); x <= hi.x(); ++x) {
        const Vec3i k(x, y, z);
        if (!isOccupied(k)) continue;
        const Vec3d c = centre(k);
        const Vec3d d = ((p - c).cwiseAbs() - Vec3d::Constant(h)).cwiseMax(Vec3d::Zero());
        if (d.squaredNorm() <= r2) return true;
      }
  return false;
}

double VoxelGrid::distanceToOccupied(const Vec3d& p, double max_distance_m) const {
  if (!p.allFinite() || !(max_distance_m > 0.0)) return 0.0;
  Vec3i lo, hi;
  const double m = max_distance_m + 0.5 * res_;
  if (!cellRange(Aabb(p - Vec3d::Constant(m), p + Vec3d::Constant(m)), lo, hi))
    return max_distance_m;
  double best2 = max_distance_m * max_distance_m;
  const double h = 0.5 * res_;
  for (int z = lo.z(); z <= hi.z(); ++z)
    for (int y = lo.y(); y <= hi.y(); ++y)
      for (int x = lo.x(); x <= hi.x(); ++x) {
        const Vec3i k(x, y, z);
        if (!isOccupied(k)) continue;
        const Vec3d d = ((p - centre(k)).cwiseAbs() - Vec3d::Constant(h)).cwiseMax(Vec3d::Zero());
        best2 = std::min(best2, d.squaredNorm());
      }
  return std::sqrt(best2);
}

std::size_t VoxelGrid::occupiedCount() const {
  std::size_t n = 0;
  for (const Chunk& ch : chunks_)
    for (std::uint64_t w : ch.bricks) n += static_cast<std::size_t>(__builtin_popcountll(w));
  return n;
}

Aabb VoxelGrid::occupiedBounds() const {
  Vec3i lo = dims_, hi = Vec3i::Constant(-1);
  forEachOccupied([&](const Vec3i& k) {
    lo = lo.cwiseMin(k);
    hi = hi.cwiseMax(k);
  });
  if ((hi.array() < 0).any()) return Aabb();
  return Aabb(origin_ + lo.cast<double>() * res_, origin_ + (hi + Vec3i::Ones()).cast<double>() * res_);
}

std::uint64_t VoxelGrid::digest() const {
  std::uint64_t sum = 0, x = 0;
  forEachOccupied([&](const Vec3i& k) {
    const Vec3d c = centre(k);
    // World-lattice coordinates, so equal worlds on different bounds agree.
    const auto q = [&](double v) { return static_cast<std::uint64_t>(std::llround(v / res_ * 2.0)); };
    const std::uint64_t h = mix64(q(c.x()) ^ mix64(q(c.y()) ^ mix64(q(c.z()))));
    sum += h;
    x ^= mix64(h);
  });
  return sum ^ (x << 1);
}

}  // namespace sim
}  // namespace bubble
