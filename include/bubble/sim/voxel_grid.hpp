// bubble::sim — ground-truth occupancy: a sparse bit grid with fast ray marching.
//
// The simulator's world is a set of occupied cubes of side `resolution_m`
// (0.1 m by default). Storage is sparse and two-level: the bounds are cut
// into chunks of 16 x 16 x 16 cells; a dense index (one int32 per chunk,
// 1/4096 of the cells) points to the chunks that hold at least one occupied
// cell. A chunk is 64 bricks of 4 x 4 x 4 cells, each brick one 64-bit word,
// plus a 64-bit mask of its non-empty bricks (520 bytes). A 60 m x 40 m x 7 m
// building has ~4,000 chunk slots; only those touched by walls are allocated.
//
// Ray casting is a hierarchical Amanatides & Woo traversal ("A Fast Voxel
// Traversal Algorithm for Ray Tracing", Eurographics 1987) on three levels:
// the ray steps through chunks (1.6 m), skipping empty ones in one step;
// inside an allocated chunk through bricks (0.4 m), skipping empty bricks;
// and only inside non-empty bricks cell by cell. That is what makes a
// 24,000-ray LiDAR scan cheap in open forest and in closed rooms alike.
//
//   bubble::sim::VoxelGrid g(bubble::Aabb({0, 0, 0}, {10, 10, 3}), 0.1);
//   g.fillBox(bubble::Aabb({4, 4, 0}, {5, 5, 3}));        // a pillar
//   auto hit = g.castRay({1, 4.5, 1}, {1, 0, 0}, 30.0);  // hit.distance_m == 3.0
//
// Cell (i, j, k) covers [origin + i*res, origin + (i+1)*res) per axis; the
// origin is a multiple of the resolution, so cell centres sit at
// (n + 0.5) * res in world coordinates whatever the bounds (the same lattice
// as OctoMap's keys). Thread safety: const methods may run concurrently;
// mutation needs exclusive access.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "bubble/core/types.hpp"

namespace bubble {
namespace sim {

/// Result of VoxelGrid::castRay.
struct RayHit {
  bool hit = false;
  /// Distance along the ray to where it enters the first occupied cell [m]
  /// (0 when the origin lies in an occupied cell). Only meaningful when hit.
  double distance_m = 0.0;
  /// The occupied cell that was hit.
  Vec3i cell = Vec3i::Zero();
};

class VoxelGrid {
 public:
  static constexpr int kChunkShift = 4;
  static constexpr int kChunkSize = 1 << kChunkShift;  ///< cells per chunk edge (16)
  static constexpr int kBrickShift = 2;
  static constexpr int kBrickSize = 1 << kBrickShift;  ///< cells per brick edge (4)
  /// 4 x 4 bricks of 4^3 cells; bit (x | y << 2 | z << 4) of a word is a cell,
  /// and the same index over bricks is a bit of `mask`.
  struct Chunk {
    std::uint64_t mask = 0;
    std::array<std::uint64_t, 64> bricks{};
  };

  /// An empty grid with no cells (every query answers "free / outside").
  VoxelGrid() = default;
  /// A grid covering at least `bounds` at `resolution_m`. Throws
  /// InvalidArgument for a non-finite/empty box, a resolution <= 0, or more
  /// than 2^31 chunk slots.
  explicit VoxelGrid(const Aabb& bounds, double resolution_m = 0.1);

  double resolution() const { return res_; }
  /// Min corner of cell (0, 0, 0).
  const Vec3d& origin() const { return origin_; }
  /// Number of cells per axis.
  const Vec3i& dims() const { return dims_; }
  /// The covered box (cell aligned, contains the constructor's bounds).
  Aabb bounds() const;

  /// Cell containing `p`; false (key untouched) when `p` is outside or not finite.
  bool keyOf(const Vec3d& p, Vec3i& key) const;
  /// Cell containing `p` without a range check (may be outside).
  Vec3i keyOfUnchecked(const Vec3d& p) const;
  Vec3d centre(const Vec3i& key) const {
    return origin_ + (key.cast<double>() + Vec3d::Constant(0.5)) * res_;
  }
  bool inside(const Vec3i& k) const {
    return k.x() >= 0 && k.y() >= 0 && k.z() >= 0 && k.x() < dims_.x() && k.y() < dims_.y() &&
           k.z() < dims_.z();
  }

  /// Occupancy of a cell; cells outside the grid are free.
  bool isOccupied(const Vec3i& key) const {
    if (!inside(key)) return false;
    const std::int32_t ci = chunk_index_[chunkSlot(key)];
    if (ci < 0) return false;
    const Chunk& ch = chunks_[static_cast<std::size_t>(ci)];
    return (ch.bricks[brickOf(key)] >> cellOf(key)) & 1u;
  }
  bool isOccupied(const Vec3d& p) const {
    Vec3i k;
    return keyOf(p, k) && isOccupied(k);
  }

  /// Sets/clears one cell; returns false (nothing changed) when outside.
  bool setOccupied(const Vec3i& key, bool occupied = true);
  bool setOccupied(const Vec3d& p, bool occupied = true);
  /// Sets (or clears) every cell whose centre lies in the closed box.
  void fillBox(const Aabb& box, bool occupied = true);
  /// Sets every cell whose centre lies in the solid ellipsoid
  /// ((x-c)/r)^2 summed <= 1.
  void fillEllipsoid(const Vec3d& centre, const Vec3d& radii, bool occupied = true);
  /// Sets every cell whose centre lies in the vertical cylinder of radius
  /// `radius_m` around (x, y), z in [z0, z1].
  void fillCylinderZ(double x, double y, double radius_m, double z0, double z1,
                     bool occupied = true);

  /// First occupied cell along origin + t * dir, t in [0, max_range_m].
  /// `dir` must be a unit vector (BUBBLE_ASSERT). A non-finite input or a
  /// ray that misses the grid gives no hit.
  RayHit castRay(const Vec3d& origin, const Vec3d& dir, double max_range_m) const;

  /// True when any occupied cell (as a solid cube) intersects the ball.
  bool sphereCollides(const Vec3d& centre, double radius_m) const;
  /// Distance from `p` to the nearest occupied cube, searched up to
  /// `max_distance_m`; returns max_distance_m when nothing is closer.
  double distanceToOccupied(const Vec3d& p, double max_distance_m) const;

  std::size_t occupiedCount() const;
  std::size_t allocatedChunks() const { return chunks_.size(); }
  /// Box of the occupied cells (empty box when none).
  Aabb occupiedBounds() const;
  /// Order-independent digest of the occupied cells (for determinism tests).
  std::uint64_t digest() const;
  /// Calls f(key) for every occupied cell.
  template <typename F>
  void forEachOccupied(F&& f) const;

  const Vec3i& chunkDims() const { return chunk_dims_; }

 private:
  std::size_t chunkSlot(const Vec3i& k) const {
    const Vec3i c(k.x() >> kChunkShift, k.y() >> kChunkShift, k.z() >> kChunkShift);
    return static_cast<std::size_t>(c.x()) +
           static_cast<std::size_t>(chunk_dims_.x()) *
               (static_cast<std::size_t>(c.y()) +
                static_cast<std::size_t>(chunk_dims_.y()) * static_cast<std::size_t>(c.z()));
  }
  /// Brick index within its chunk, and cell bit within its brick.
  static std::size_t brickOf(const Vec3i& k) {
    return static_cast<std::size_t>(((k.x() >> 2) & 3) | (((k.y() >> 2) & 3) << 2) | (((k.z() >> 2) & 3) << 4));
  }
  static unsigned cellOf(const Vec3i& k) {
    return static_cast<unsigned>((k.x() & 3) | ((k.y() & 3) << 2) | ((k.z() & 3) << 4));
  }
  std::int32_t chunkAt(int cx, int cy, int cz) const {
    return chunk_index_[static_cast<std::size_t>(cx) +
                        static_cast<std::size_t>(chunk_dims_.x()) *
                            (static_cast<std::size_t>(cy) +
                             static_cast<std::size_t>(chunk_dims_.y()) * static_cast<std::size_t>(cz))];
  }
  /// Key range [lo, hi] of the cells whose centres lie in `box` (may be empty).
  bool cellRange(const Aabb& box, Vec3i& lo, Vec3i& hi) const;

  double res_ = 0.1;
  Vec3d origin_ = Vec3d::Zero();
  Vec3i dims_ = Vec3i::Zero();
  Vec3i chunk_dims_ = Vec3i::Zero();
  std::vector<std::int32_t> chunk_index_;
  std::vector<Chunk> chunks_;
  /// chunk_masks_[i] == chunks_[i].mask: the brick masks packed densely for
  /// the ray caster's empty-brick test.
  std::vector<std::uint64_t> chunk_masks_;
};

template <typename F>
void VoxelGrid::forEachOccupied(F&& f) const {
  for (int cz = 0; cz < chunk_dims_.z(); ++cz)
    for (int cy = 0; cy < chunk_dims_.y(); ++cy)
      for (int cx = 0; cx < chunk_dims_.x(); ++cx) {
        const std::int32_t ci = chunkAt(cx, cy, cz);
        if (ci < 0) continue;
        const Chunk& ch = chunks_[static_cast<std::size_t>(ci)];
        std::uint64_t m = ch.mask;
        while (m) {
          const int b = __builtin_ctzll(m);
          m &= m - 1;
          std::uint64_t w = ch.bricks[static_cast<std::size_t>(b)];
          const int bx = (cx << 4) | ((b & 3) << 2), by = (cy << 4) | (((b >> 2) & 3) << 2),
                    bz = (cz << 4) | ((b >> 4) << 2);
          while (w) {
            const int c = __builtin_ctzll(w);
            w &= w - 1;
            f(Vec3i(bx | (c & 3), by | ((c >> 2) & 3), bz | (c >> 4)));
          }
        }
      }
}

}  // namespace sim
}  // namespace bubble
