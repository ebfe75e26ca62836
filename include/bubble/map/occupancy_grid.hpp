// bubble::map — the explorer's occupancy grid: LiDAR scans are ray-cast into
// a sparse, chunked voxel grid of log-odds (unknown / free / occupied), and
// every integrate() reports exactly which cells changed state so that the
// kd-tree and the frontier extractor touch only that.
//
//   bubble::map::OccupancyGrid grid;                 // 0.1 m cells, 30 m range
//   bubble::map::MapChange ch = grid.integrate(scan); // scan.sensor_pose.position = ray origin
//   if (grid.isFree(p)) ...;  auto hit = grid.castRay(a, b);
//
// Storage: cells live in 16^3 chunks created on first touch, found through an
// open-addressing hash table, so memory follows what was observed (2 bytes per
// cell of a touched chunk: state, scan stamp and 8-bit fixed-point log-odds in
// one word), not the bounding box; keys span +-2^23 cells per axis (+-838 km
// at 0.1 m). Chunks are carved from mmap'ed slabs (detail::ChunkPool), so
// their addresses are stable until clear().
//
// Log-odds update as in OctoMap (Hornung et al., Auton. Robots 2013): each
// scan updates each cell at most once, a hit taking precedence over a miss,
// l += logit(prob_hit) or logit(prob_miss), clamped to
// [logit(clamp_min_prob), logit(clamp_max_prob)]. A cell is Occupied when
// l > logit(occupied_threshold_prob), Free otherwise once observed.
//
// Ray casting: 3-D DDA (Amanatides & Woo, Eurographics 1987) from each end
// point back towards the sensor. Early ray termination generalises FUEL's
// rule (Zhou et al., RA-L 2021: stop at the first cell this scan already
// updated): a ray stops after `early_termination_cells` consecutive cells
// already updated by this scan. Near the sensor thousands of rays share cells,
// so most of the step count (sum of ray lengths) is redundant. FUEL's single
// cell rule leaves holes, because the stopped ray's remaining cells are the
// *neighbours* of the earlier ray's cells; requiring a run of shared cells
// means the ray has merged into already-cleared space. 0 = exact traversal.
//
// Ray order and the two halves: rays are processed in a cube-map Morton
// order of their direction (neighbouring rays walk neighbouring cells, so the
// chunks they touch stay in cache), and the scan is split by an axis-aligned
// plane on a chunk boundary (any axis, within max range of the sensor),
// chosen to balance the estimated cost of the two halves (a ray-density
// model, corrected by the measured work of the previous scans' halves:
// counts, so the choice is deterministic and part of the grid's state).
// The far half (rays ending beyond the plane, up to the plane) and the near
// half (rays ending on the sensor side, then the far rays' remainders, in
// order) touch disjoint chunks, so with num_threads = 2 they run on two
// threads without locks; the split and the order are the same for 1 and 2
// threads, so the grid and the MapChange are identical.
//
// Threading: const queries may run concurrently from many threads while no
// thread calls a non-const method. With num_threads = 2 the grid owns one
// persistent worker thread, started by the first integrate() and stopped
// and joined by the destructor (it sleeps between scans); integrate() hands
// it the far half and waits for it before returning, so nothing runs in the
// background between calls. Use an Accessor (cheap, per thread) for fast
// repeated lookups; it caches the last chunk.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "bubble/core/types.hpp"
#include "bubble/map/detail/chunk_table.hpp"
#include "bubble/map/detail/dda.hpp"

namespace bubble {
namespace map {

enum class CellState : std::uint8_t { Unknown = 0, Free = 1, Occupied = 2 };
const char* toString(CellState s);

/// Integer cell coordinates: cell (x, y, z) covers
/// [x*res, (x+1)*res) x [y*res, (y+1)*res) x [z*res, (z+1)*res).
struct CellKey {
  std::int32_t x = 0, y = 0, z = 0;
  CellKey() = default;
  CellKey(std::int32_t x_, std::int32_t y_, std::int32_t z_) : x(x_), y(y_), z(z_) {}
  bool operator==(const CellKey& o) const { return x == o.x && y == o.y && z == o.z; }
  bool operator!=(const CellKey& o) const { return !(*this == o); }
  /// Lexicographic (x, y, z): gives containers of keys a deterministic order.
  bool operator<(const CellKey& o) const {
    if (x != o.x) return x < o.x;
    if (y != o.y) return y < o.y;
    return z < o.z;
  }
};

struct CellKeyHash {
  std::size_t operator()(const CellKey& k) const noexcept {
    std::uint64_t h = static_cast<std::uint32_t>(k.x);
    h = h * 0x9E3779B97F4A7C15ull ^ static_cast<std::uint32_t>(k.y);
    h = h * 0x9E3779B97F4A7C15ull ^ static_cast<std::uint32_t>(k.z);
    h ^= h >> 29;
    return static_cast<std::size_t>(h * 0xBF58476D1CE4E5B9ull);
  }
};

struct OccupancyGridParams {
  /// Cell edge [m]. Range (0, 10].
  double resolution_m = 0.1;
  /// Rays longer than this are cut at max range: free space is cleared up to
  /// it and no hit is marked. Range (0, 1000].
  double max_range_m = 30.0;
  /// Probability that a cell holding an end point is occupied. (0.5, 1).
  double prob_hit = 0.7;
  /// Probability that a traversed cell is occupied. (0, 0.5).
  double prob_miss = 0.4;
  /// Log-odds clamping bounds (as probabilities), 0 < min < 0.5 < max < 1:
  /// they keep the map able to change its mind within a few scans.
  double clamp_min_prob = 0.12;
  double clamp_max_prob = 0.97;
  /// Occupied when the probability exceeds this. Range [clamp_min, clamp_max).
  double occupied_threshold_prob = 0.5;
  /// Early ray termination (see the header comment): a ray stops after this
  /// many consecutive cells that this scan already updated. 0 = exact
  /// traversal; 1 = FUEL's rule (fastest, but in a 6 m room it leaves ~37%
  /// of the exactly-traversed free cells unknown); 4 -> 4.5%, 8 -> 0.5% at
  /// 40% of the exact step count. Range [0, 1000].
  int early_termination_cells = 8;
  /// Free space is cleared only up to this range [m]; end points up to
  /// max_range_m are still marked as hits (and 0 means "= max_range_m", the
  /// default). Why: at 0.1 m cells and 24,000 rays in a 70 x 77 deg cone the
  /// rays are denser than the cells only up to ~12 m; beyond, each ray clears
  /// a one-cell-wide tube through unknown space, and nearly every tube cell
  /// becomes a frontier cell (~5.6e5 per scan at 30 m, vs ~10x fewer at
  /// 10 m). FUEL and similar planners use a shorter free-space range than the
  /// sensor range for this reason. Explorer setting: 10. Range [0, 1000].
  double free_space_range_m = 0.0;
  /// Worker threads for integrate(), 1 or 2. The result (grid and MapChange,
  /// including the order of its lists) does not depend on it: the scan is
  /// always split in two halves that write disjoint chunks (header comment);
  /// 2 runs the halves concurrently, the second on a persistent thread the
  /// grid owns.
  int num_threads = 1;

  /// Throws InvalidArgument naming the field when a value is out of range.
  void validate() const;
};

/// What one integrate() changed. Cells are reported once, with their final
/// state transition of this scan (Unknown/Free/Occupied -> another state).
struct MapChange {
  /// Union of the boxes of the changed cells (empty when nothing changed).
  Aabb bbox;
  /// Keys of the cells whose state changed, each once, in processing order
  /// (deterministic, the same for 1 and 2 threads).
  std::vector<CellKey> changed_cells;
  /// Centres of the cells that became Occupied (from Unknown or Free), and of
  /// the cells that went from Occupied to Free: exactly the kd-tree's inserts
  /// and deletes. (Unknown -> Free cells are only in changed_cells.)
  std::vector<Vec3d> newly_occupied;
  std::vector<Vec3d> newly_freed;
  /// Finite points ray-cast (including those beyond range), NaN/Inf points
  /// dropped, and points beyond max range (a subset of points_integrated).
  std::size_t points_integrated = 0;
  std::size_t points_dropped_nonfinite = 0;
  std::size_t points_beyond_range = 0;
  /// DDA cell visits performed (a cost measure for benchmarks).
  std::size_t cells_visited = 0;
  /// Packed chunk coordinates (detail::packChunk) of the chunks holding at
  /// least one changed cell, each once, in first-change order. The frontier
  /// extractor works on these; when empty but changed_cells is not (a
  /// hand-made MapChange), consumers derive it from changed_cells.
  std::vector<std::uint64_t> changed_chunks;
  /// Thread CPU time [s] of integrate()'s stages: preparing the rays (order,
  /// split), each half (see the header comment), and the merge. With
  /// num_threads = 2 the halves run concurrently, so prepare_s +
  /// max(near_half_s, far_half_s) + merge_s is the critical path; with 1 the
  /// sum is the cost.
  struct CpuTimes {
    double prepare_s = 0.0, near_half_s = 0.0, far_half_s = 0.0, merge_s = 0.0;
  } cpu;
  /// Work of each half (deterministic, the same for 1 and 2 threads): DDA
  /// cell visits, state changes recorded and chunks created.
  struct HalfWork {
    std::size_t visits = 0, changes = 0, new_chunks = 0;
  } near_work, far_work;

  bool empty() const { return changed_cells.empty(); }
};

namespace detail {
struct IntegrateScratch;
/// One 16^3 chunk. Each cell is one 16-bit word, so a DDA step costs one
/// memory access: bits 0-1 state, bits 2-7 scan stamp (1..63; which scan last
/// updated it), bits 8-15 log-odds as signed 8-bit fixed point.
constexpr int kChunkWords = kChunkCells / 64;
struct alignas(64) GridChunk {
  std::uint16_t cell[kChunkCells];
  /// State bitmasks, bit i of the 4096 = cell with localIndex i (word i >> 6):
  /// Free and Occupied (Unknown = neither). They let the frontier extractor
  /// evaluate a whole chunk with 64-bit word operations.
  std::uint64_t free_bits[kChunkWords];
  std::uint64_t occ_bits[kChunkWords];
  std::uint64_t change_scan = 0;  ///< last scan that recorded a change here
  std::uint32_t known = 0;  ///< cells with state != Unknown
  std::int32_t cx = 0, cy = 0, cz = 0;
  /// Stamps in this chunk were all written at or after this scan number, so
  /// within 63 scans of it the 6-bit stamp is unambiguous; older chunks get
  /// their stamps cleared when a scan enters them.
  std::uint64_t stamp_since = 0;
};
constexpr std::uint16_t kStateMask = 0x3;
constexpr std::uint16_t kStampMask = 0xFC;
constexpr int kStampPeriod = 63;
inline std::uint8_t cellState(std::uint16_t c) { return static_cast<std::uint8_t>(c & kStateMask); }
inline int cellLogOddsQ(std::uint16_t c) { return static_cast<std::int8_t>(static_cast<std::uint8_t>(c >> 8)); }
/// Keeps free_bits / occ_bits in step with a cell's new state.
inline void setStateBits(GridChunk& c, int li, std::uint8_t s) {
  const std::uint64_t b = 1ull << (li & 63);
  const int w = li >> 6;
  c.free_bits[w] = (c.free_bits[w] & ~b) | (s == 1 ? b : 0ull);
  c.occ_bits[w] = (c.occ_bits[w] & ~b) | (s == 2 ? b : 0ull);
}

/// Chunk storage: chunks are carved from anonymous memory slabs (mmap) that
/// the pool owns, instead of one heap allocation each. Why: in new space a
/// scan creates ~500 chunks (~5 MB), and one malloc + memset + ~3 page
/// faults per chunk cost about as much as ray-casting into it. Fresh
/// anonymous pages are zero, so a new chunk needs no memset, and slabs from
/// 4 MiB on are 2 MiB aligned and marked for transparent huge pages, so the
/// kernel faults them in 2 MiB at a time. Slabs grow geometrically (16
/// chunks first) so that a small grid stays small. Chunks are never freed
/// one by one; release() unmaps everything. Not thread-safe: integrate()
/// gives each half its own pool.
class ChunkPool {
 public:
  ChunkPool() = default;
  ChunkPool(const ChunkPool&) = delete;
  ChunkPool& operator=(const ChunkPool&) = delete;
  ChunkPool(ChunkPool&& o) noexcept { swap(o); }
  ChunkPool& operator=(ChunkPool&& o) noexcept {
    if (this != &o) {
      release();
      swap(o);
    }
    return *this;
  }
  ~ChunkPool() { release(); }

  /// A zeroed chunk (all cells Unknown, stamps 0; fields at their defaults).
  /// Throws std::bad_alloc when the system is out of memory.
  GridChunk* allocate();
  /// Makes room for n chunks in one slab (used by copies).
  void reserve(std::size_t n);
  /// Unmaps all slabs (every chunk handed out becomes invalid).
  void release();
  /// Bytes of the slabs in use (mapped, less the untouched tail of the
  /// current slab, which holds no physical pages beyond one huge page).
  std::size_t memoryBytes() const { return mapped_ - left_ * sizeof(GridChunk); }

 private:
  void swap(ChunkPool& o) noexcept;
  void newSlab(std::size_t min_chunks);
  struct Slab {
    void* base;
    std::size_t bytes;
  };
  std::vector<Slab> slabs_;
  unsigned char* cur_ = nullptr;  ///< next free chunk in the current slab
  std::size_t left_ = 0;          ///< chunks left in the current slab
  std::size_t mapped_ = 0;
};
}  // namespace detail

class OccupancyGrid {
 public:
  /// Validates `params` (throws InvalidArgument).
  explicit OccupancyGrid(const OccupancyGridParams& params = {});
  OccupancyGrid(const OccupancyGrid& other);
  OccupancyGrid& operator=(const OccupancyGrid& other);
  OccupancyGrid(OccupancyGrid&&) noexcept;
  OccupancyGrid& operator=(OccupancyGrid&&) noexcept;
  ~OccupancyGrid();

  const OccupancyGridParams& params() const { return params_; }
  double resolution() const { return params_.resolution_m; }

  /// Ray-casts every point of `cloud` from cloud.sensor_pose.position.
  /// NaN/Inf points are dropped and counted. Throws InvalidArgument when the
  /// origin is not finite or lies outside the key range (the grid is left
  /// unchanged).
  MapChange integrate(const PointCloud& cloud);
  /// Same, writing into `change` (cleared first) so that its vectors'
  /// capacity is reused from scan to scan: at ~10^6 changed cells per scan
  /// in new territory, fresh allocations cost more than the ray casting.
  void integrate(const PointCloud& cloud, MapChange& change);

  // ---- keys ---------------------------------------------------------------
  /// Cell holding `p` (floor(p / res)). `p` must be finite and within range;
  /// use coordToKeyChecked for untrusted input.
  CellKey coordToKey(const Vec3d& p) const {
    return CellKey(static_cast<std::int32_t>(detail::floorToInt(p.x() * inv_res_)),
                   static_cast<std::int32_t>(detail::floorToInt(p.y() * inv_res_)),
                   static_cast<std::int32_t>(detail::floorToInt(p.z() * inv_res_)));
  }
  /// False (key untouched) when `p` is not finite or outside the key range.
  bool coordToKeyChecked(const Vec3d& p, CellKey& key) const;
  /// Centre of the cell.
  Vec3d keyToCoord(const CellKey& k) const {
    return Vec3d((k.x + 0.5) * params_.resolution_m, (k.y + 0.5) * params_.resolution_m,
                 (k.z + 0.5) * params_.resolution_m);
  }
  /// The closed box of the cell.
  Aabb cellBox(const CellKey& k) const;
  /// True when |k| < 2^23 on every axis.
  static bool keyInRange(const CellKey& k) {
    return k.x > -detail::kKeyLimit && k.x < detail::kKeyLimit && k.y > -detail::kKeyLimit &&
           k.y < detail::kKeyLimit && k.z > -detail::kKeyLimit && k.z < detail::kKeyLimit;
  }

  // ---- queries (points outside the key range or non-finite are Unknown) ---
  CellState state(const Vec3d& p) const;
  CellState state(const CellKey& k) const {
    const detail::GridChunk* c = findChunk(k);
    return c ? static_cast<CellState>(detail::cellState(c->cell[detail::localIndexOfKey(k.x, k.y, k.z)]))
             : CellState::Unknown;
  }
  /// Log-odds of the cell (0 for unknown cells).
  float logOdds(const CellKey& k) const;
  bool isFree(const Vec3d& p) const { return state(p) == CellState::Free; }
  bool isOccupied(const Vec3d& p) const { return state(p) == CellState::Occupied; }
  bool isUnknown(const Vec3d& p) const { return state(p) == CellState::Unknown; }
  bool isFree(const CellKey& k) const { return state(k) == CellState::Free; }
  bool isOccupied(const CellKey& k) const { return state(k) == CellState::Occupied; }
  bool isUnknown(const CellKey& k) const { return state(k) == CellState::Unknown; }

  /// Inflated-occupancy view for a vehicle of radius `radius_m`: true when an
  /// occupied cell's box lies within `radius_m` of `p`. radius_m >= 0.
  bool isOccupiedInflated(const Vec3d& p, double radius_m) const;

  struct RayHit {
    bool blocked = false;  ///< an occupied (or, if asked, unknown) cell was met
    CellKey key;           ///< the blocking cell, else the cell of `to`
    Vec3d point = Vec3d::Zero();  ///< where the segment enters the blocking cell, else `to`
    CellState state = CellState::Free;  ///< state of `key`
  };
  /// First occupied cell (or unknown, when unknown_blocks) along the segment
  /// from -> to, both end cells included. Non-finite input: blocked, Unknown.
  RayHit castRay(const Vec3d& from, const Vec3d& to, bool unknown_blocks = true) const;

  /// Calls fn(const CellKey&, CellState) for every known cell whose centre
  /// lies in `box`. Order: by chunk, then x, y, z inside a chunk.
  template <class F>
  void forEachCellInBox(const Aabb& box, F&& fn) const;
  /// Calls fn(const CellKey&, CellState) for every known cell.
  template <class F>
  void forEachKnownCell(F&& fn) const;

  /// Direct write (import, tests, ground truth). Unknown forgets the cell.
  /// Free/Occupied set the log-odds to the clamping bound.
  void setCellState(const CellKey& k, CellState s);
  /// Direct write of a log-odds value (clamped); state follows the threshold.
  void setCellLogOdds(const CellKey& k, float logodds);

  std::size_t knownCellCount() const { return known_cells_; }
  std::size_t chunkCount() const { return chunks_.size(); }
  std::size_t memoryBytes() const;
  /// Box of all known cells (empty when none).
  Aabb knownBounds() const;
  void clear();

  /// Log-odds constants derived from params, as stored (8-bit fixed point with
  /// step logOddsStep(); the defaults give 0.027).
  float logOddsHit() const { return l_hit_; }
  float logOddsMiss() const { return l_miss_; }
  float logOddsMin() const { return l_min_; }
  float logOddsMax() const { return l_max_; }
  float logOddsThreshold() const { return l_occ_; }
  float logOddsStep() const { return 1.0f / scale_; }

  /// Cached read cursor: remembers the last chunk, so runs of nearby lookups
  /// cost one hash probe per chunk. One per thread; invalid after the grid's
  /// chunk set changes (integrate, setCell*, clear).
  class Accessor {
   public:
    explicit Accessor(const OccupancyGrid& g) : g_(&g) {}
    CellState state(std::int32_t x, std::int32_t y, std::int32_t z) const {
      const std::uint64_t c = detail::chunkOfKey(x, y, z);
      if (c != last_key_) {
        last_key_ = c;
        last_ = g_->findChunkPacked(c);
      }
      return last_ ? static_cast<CellState>(detail::cellState(last_->cell[detail::localIndexOfKey(x, y, z)]))
                   : CellState::Unknown;
    }
    CellState state(const CellKey& k) const { return state(k.x, k.y, k.z); }
    const OccupancyGrid& grid() const { return *g_; }

   private:
    const OccupancyGrid* g_;
    mutable std::uint64_t last_key_ = ~0ull;
    mutable const detail::GridChunk* last_ = nullptr;
  };
  Accessor accessor() const { return Accessor(*this); }

  // ---- low level (used by the frontier extractor and A*) ------------------
  const detail::GridChunk* findChunk(const CellKey& k) const {
    return findChunkPacked(detail::chunkOfKey(k.x, k.y, k.z));
  }
  /// Effective free-space clearing range [m] (free_space_range_m, or
  /// max_range_m when that is 0 or larger).
  double freeSpaceRange() const {
    return params_.free_space_range_m > 0.0 ? std::min(params_.free_space_range_m, params_.max_range_m)
                                            : params_.max_range_m;
  }
  const detail::GridChunk* findChunkPacked(std::uint64_t packed) const {
    const std::uint32_t i = table_.find(packed);
    return i == detail::ChunkTable::kNone ? nullptr : chunks_[i];
  }

 private:
  detail::GridChunk* chunkForWrite(std::uint64_t packed);
  detail::GridChunk* newChunk(detail::ChunkPool& pool, std::uint64_t packed) const;
  void integrateImpl(const PointCloud& cloud, MapChange& change);

  OccupancyGridParams params_;
  double inv_res_ = 10.0;
  float l_hit_ = 0, l_miss_ = 0, l_min_ = 0, l_max_ = 0, l_occ_ = 0;
  /// The chunks in creation order (chunks_[table_.find(key)]); they live in
  /// pools_ (pool 0: direct writes, copies and the near half; pool 1: the
  /// far half, see integrate()).
  std::vector<detail::GridChunk*> chunks_;
  detail::ChunkPool pools_[2];
  detail::ChunkTable table_;
  std::size_t known_cells_ = 0;
  float scale_ = 1.0f;  ///< log-odds -> fixed point
  int q_hit_ = 0, q_miss_ = 0, q_min_ = 0, q_max_ = 0, q_occ_ = 0;
  std::uint64_t scan_count_ = 0;
  /// Split feedback of integrate(): measured / estimated far-side work ratio
  /// of the previous scans (counts, so deterministic; copied with the grid).
  double split_far_bias_ = 1.0;
  /// Per-scan working memory of integrate() (rays, orders, the second
  /// half's records), kept so that its capacity is reused. Not copied.
  std::unique_ptr<detail::IntegrateScratch> scratch_;
};

// ---- template implementation ----------------------------------------------

template <class F>
void OccupancyGrid::forEachCellInBox(const Aabb& box, F&& fn) const {
  if (box.isEmpty() || chunks_.empty()) return;
  // Cells whose centre lies in the box: ceil((min/res) - 0.5) .. floor((max/res) - 0.5).
  const auto lo = [&](double v) {
    const double c = std::ceil(v * inv_res_ - 0.5);
    return static_cast<std::int64_t>(std::max(c, static_cast<double>(-detail::kKeyLimit + 1)));
  };
  const auto hi = [&](double v) {
    const double c = std::floor(v * inv_res_ - 0.5);
    return static_cast<std::int64_t>(std::min(c, static_cast<double>(detail::kKeyLimit - 1)));
  };
  const std::int64_t x0 = lo(box.min.x()), y0 = lo(box.min.y()), z0 = lo(box.min.z());
  const std::int64_t x1 = hi(box.max.x()), y1 = hi(box.max.y()), z1 = hi(box.max.z());
  if (x0 > x1 || y0 > y1 || z0 > z1) return;
  const auto visitChunk = [&](const detail::GridChunk& c) {
    const std::int64_t bx = static_cast<std::int64_t>(c.cx) * detail::kChunkDim;
    const std::int64_t by = static_cast<std::int64_t>(c.cy) * detail::kChunkDim;
    const std::int64_t bz = static_cast<std::int64_t>(c.cz) * detail::kChunkDim;
    const std::int64_t ax0 = std::max(x0, bx), ax1 = std::min(x1, bx + detail::kChunkMask);
    const std::int64_t ay0 = std::max(y0, by), ay1 = std::min(y1, by + detail::kChunkMask);
    const std::int64_t az0 = std::max(z0, bz), az1 = std::min(z1, bz + detail::kChunkMask);
    if (ax0 > ax1 || ay0 > ay1 || az0 > az1 || c.known == 0) return;
    for (std::int64_t x = ax0; x <= ax1; ++x)
      for (std::int64_t y = ay0; y <= ay1; ++y) {
        const int base = detail::localIndex(static_cast<int>(x - bx), static_cast<int>(y - by), 0);
        for (std::int64_t z = az0; z <= az1; ++z) {
          const std::uint8_t s = detail::cellState(c.cell[base + static_cast<int>(z - bz)]);
          if (s != 0)
            fn(CellKey(static_cast<std::int32_t>(x), static_cast<std::int32_t>(y),
                       static_cast<std::int32_t>(z)),
               static_cast<CellState>(s));
        }
      }
  };
  const std::int64_t ncx = ((x1 >> detail::kChunkBits) - (x0 >> detail::kChunkBits) + 1);
  const std::int64_t ncy = ((y1 >> detail::kChunkBits) - (y0 >> detail::kChunkBits) + 1);
  const std::int64_t ncz = ((z1 >> detail::kChunkBits) - (z0 >> detail::kChunkBits) + 1);
  const double box_chunks = static_cast<double>(ncx) * static_cast<double>(ncy) * static_cast<double>(ncz);
  if (box_chunks > static_cast<double>(chunks_.size())) {
    // Box larger than the map: walk the chunks that exist, sorted for a
    // deterministic order.
    std::vector<const detail::GridChunk*> order;
    order.reserve(chunks_.size());
    for (const detail::GridChunk* c : chunks_) order.push_back(c);
    std::sort(order.begin(), order.end(), [](const detail::GridChunk* a, const detail::GridChunk* b) {
      if (a->cx != b->cx) return a->cx < b->cx;
      if (a->cy != b->cy) return a->cy < b->cy;
      return a->cz < b->cz;
    });
    for (const auto* c : order) visitChunk(*c);
  } else {
    for (std::int64_t cx = x0 >> detail::kChunkBits; cx <= (x1 >> detail::kChunkBits); ++cx)
      for (std::int64_t cy = y0 >> detail::kChunkBits; cy <= (y1 >> detail::kChunkBits); ++cy)
        for (std::int64_t cz = z0 >> detail::kChunkBits; cz <= (z1 >> detail::kChunkBits); ++cz) {
          const detail::GridChunk* c = findChunkPacked(detail::packChunk(
              static_cast<std::int32_t>(cx), static_cast<std::int32_t>(cy), static_cast<std::int32_t>(cz)));
          if (c) visitChunk(*c);
        }
  }
}

template <class F>
void OccupancyGrid::forEachKnownCell(F&& fn) const {
  for (const auto& cp : chunks_) {
    const detail::GridChunk& c = *cp;
    if (c.known == 0) continue;
    const std::int32_t bx = c.cx * detail::kChunkDim, by = c.cy * detail::kChunkDim,
                       bz = c.cz * detail::kChunkDim;
    for (int i = 0; i < detail::kChunkCells; ++i) {
      const std::uint8_t s = detail::cellState(c.cell[i]);
      if (s == 0) continue;
      fn(CellKey(bx + (i >> (2 * detail::kChunkBits)), by + ((i >> detail::kChunkBits) & detail::kChunkMask),
                 bz + (i & detail::kChunkMask)),
         static_cast<CellState>(s));
    }
  }
}

}  // namespace map
}  // namespace bubble
