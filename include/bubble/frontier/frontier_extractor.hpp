// bubble::frontier — incremental frontier cells and clusters over an
// OccupancyGrid, restricted to an exploration box (ARCHITECTURE.md step 2;
// FUEL, Zhou et al., RA-L 2021, Sec. IV-A).
//
//   bubble::frontier::FrontierParams fp;  fp.box = exploration_box;
//   bubble::frontier::FrontierExtractor fe(grid, fp);
//   fe.update(grid.integrate(scan));           // touches only what the scan changed
//   for (const auto& c : fe.clusters()) if (c.changed) ...;
//   fe.clearChangedFlags();
//
// Definitions (documented connectivity):
// - A cell is in the box when its centre is.
// - A frontier cell is a Free cell in the box with at least one Unknown
//   6-neighbour (face neighbour) that is itself in the box. Unknown space
//   outside the box is not to be explored, so it makes no frontier.
// - Frontier cells are grouped into components by 26-connectivity (region
//   growing). Components with fewer than `min_cluster_size` cells produce no
//   cluster. Components are grown as pieces inside blocks of
//   `component_block_chunks`^3 chunks (0 = no blocks); with
//   keep_border_pieces (default) every piece of a large enough component is
//   clustered, so the clustered cells are those of block-free growing. A
//   piece whose extent along its first principal axis (PCA of the cell
//   centres) exceeds `max_cluster_extent_m` is split in two by the plane
//   through its centroid normal to that axis, recursively (FUEL's
//   splitLargeFrontiers, in 3-D). The parts are the clusters.
//
// Incremental update: the frontier status of a cell depends only on its own
// state and its 6 neighbours', so only the chunks (16^3 cells) that hold a
// changed cell and their 6 face neighbours are re-examined. Detection works
// on the grid's per-chunk state bitmasks, 64 cells per machine word:
// frontier = free & in_box & dilate6(unknown & in_box), the dilation done by
// word shifts (z inside a 16-bit lane, y across lanes, x across words, and
// the neighbour chunks' faces at the borders). XOR with the chunk's stored
// frontier mask gives exactly the cells whose frontier status changed, so the
// clustering is confined to the blocks (see component_block_chunks) holding
// such a cell. With blocks of 1, 2 or 4 chunks (the default 2 included) the
// components of a dirty block are regrown from the stored masks on bit
// columns, one machine word per (x, y) column of the block (z-runs closed by
// a Kogge-Stone fill, dilated by one in z and intersected with the 8
// neighbouring columns), with no per-cell hash lookups; a regrown component
// whose cell set equals one the block had before keeps that component's
// clusters and ids; the split works on the columns too (whole z-runs per
// cut). Unbounded components (0) use per-cell region
// growing from the changed cells, where a component is rebuilt when it lost
// a cell or when a new frontier cell touches it (26-adjacency). Either way
// all other components and their clusters are kept with their ids, and the
// result equals recomputeAll() as sets of cells per cluster (ids aside); the
// tests check this, and the id stability, on random scan sequences.
//
// Lifetime/threading: keeps a reference to the grid, which must outlive the
// extractor; call update() with every MapChange of the grid, in order.
// Not thread-safe; const methods may be called concurrently.
#pragma once

#include <cstddef>
#include <cstdint>
#include <unordered_map>
#include <vector>

#include "bubble/core/timing.hpp"
#include "bubble/core/types.hpp"
#include "bubble/map/occupancy_grid.hpp"

namespace bubble {
namespace frontier {

struct FrontierParams {
  /// Exploration box (must be non-empty and finite).
  Aabb box;
  /// Components below this many cells make no cluster (>= 1). FUEL uses 100
  /// at 0.1 m; smaller keeps narrow openings visible.
  std::size_t min_cluster_size = 20;
  /// Split components longer than this along their first principal axis [m]
  /// (> 0). FUEL: 2 m.
  double max_cluster_extent_m = 2.0;
  /// Components are grown only inside blocks of this many chunks per axis
  /// (a chunk is 16 cells, 1.6 m at 0.1 m): cells in different blocks never
  /// join. 0 = unbounded components. Why: the frontier surface of a scan is
  /// one huge connected sheet, so with unbounded components every scan
  /// touches it and the whole sheet (~2e5 cells) is regrown and re-split;
  /// with blocks only the blocks holding a changed frontier cell are. The
  /// default 2 (3.2 m) exceeds FUEL's 2 m split extent, so most cuts are
  /// still made by the PCA split. 1, 2 and 4 take the word-parallel column
  /// path (about 5x faster per update than the per-cell path of 0). A block border cuts clusters (see keep_border_pieces).
  /// 0, 1, 2 or 4.
  int component_block_chunks = 2;
  /// Block path (1, 2, 4): a piece that a block border cut below
  /// min_cluster_size is still a cluster when its block-free 26-component
  /// has >= min_cluster_size cells (true: the clustered cells are exactly
  /// those of block-free region growing). false drops such pieces (the
  /// behaviour before this field: fewer tiny clusters, 0.6-0.9% of the
  /// frontier cells in no cluster; see docs/frontier.md).
  bool keep_border_pieces = true;

  void validate() const;
};

struct FrontierCluster {
  std::uint64_t id = 0;             ///< stable while the cluster is unchanged; never reused
  std::vector<map::CellKey> keys;   ///< the cells, sorted
  /// Cell edge of the grid the keys belong to [m] (the extractor sets the
  /// grid's; set it when building a cluster by hand). Cell centres are not
  /// stored (since session 6): cellCentre(i) computes them from the keys.
  double resolution_m = 0.1;
  Vec3d centroid = Vec3d::Zero();
  Aabb bbox;                        ///< box of the cells' boxes
  Vec3d principal_axis = Vec3d::UnitX();  ///< unit first principal axis
  double extent_m = 0.0;            ///< extent of the cell centres along principal_axis
  bool changed = true;              ///< created since the last clearChangedFlags()

  std::size_t size() const { return keys.size(); }
  /// Centre of cell keys[i], as OccupancyGrid::keyToCoord: (key + 0.5) * resolution_m.
  Vec3d cellCentre(std::size_t i) const {
    const map::CellKey& k = keys[i];
    return Vec3d((k.x + 0.5) * resolution_m, (k.y + 0.5) * resolution_m, (k.z + 0.5) * resolution_m);
  }
  /// All cell centres, in key order (a convenience; allocates).
  std::vector<Vec3d> cellCentres() const {
    std::vector<Vec3d> out;
    out.reserve(keys.size());
    for (std::size_t i = 0; i < keys.size(); ++i) out.push_back(cellCentre(i));
    return out;
  }
};

class FrontierExtractor {
 public:
  /// Validates params; starts empty (call recomputeAll() for a grid that
  /// already holds data).
  FrontierExtractor(const map::OccupancyGrid& grid, const FrontierParams& params);

  /// Incremental update after grid.integrate() returned `change`.
  void update(const map::MapChange& change);
  /// Everything from scratch (the test oracle, and for a grid modified
  /// without MapChange records, e.g. imported).
  void recomputeAll();

  /// Clusters sorted by id (ascending: older clusters first).
  const std::vector<FrontierCluster>& clusters() const { return clusters_; }
  /// Ids removed since the last clearChangedFlags().
  const std::vector<std::uint64_t>& removedIds() const { return removed_ids_; }
  /// Marks every cluster unchanged and forgets removedIds().
  void clearChangedFlags();

  std::size_t frontierCellCount() const { return frontier_count_; }
  bool isFrontier(const map::CellKey& k) const;
  /// Evaluates the frontier definition on the grid directly (no cache).
  bool isFrontierCellInGrid(const map::CellKey& k) const;
  /// All frontier cells, sorted.
  std::vector<map::CellKey> frontierCells() const;

  const FrontierParams& params() const { return params_; }
  /// Stages "frontier/detect", "frontier/cluster" of the last update/recompute.
  const StageTimings& lastTimings() const { return timings_; }

 private:
  static constexpr std::uint32_t kNone = 0xffffffffu;
  static constexpr std::uint32_t kPending = 0xfffffffeu;

  struct Component {
    std::vector<map::CellKey> cells;  // sorted
    std::vector<std::uint64_t> cluster_ids;
    bool alive = false;
    bool affected = false;
  };

  bool inBox(std::int32_t x, std::int32_t y, std::int32_t z) const {
    return x >= kmin_.x && x <= kmax_.x && y >= kmin_.y && y <= kmax_.y && z >= kmin_.z && z <= kmax_.z;
  }
  /// Block of a cell along one axis (floor division by the block edge).
  std::int32_t blockOf(std::int32_t k) const {
    return k >= 0 ? k / block_cells_ : -((-k - 1) / block_cells_) - 1;
  }
  bool sameBlock(const map::CellKey& a, std::int32_t x, std::int32_t y, std::int32_t z) const {
    return block_cells_ == 0 ||
           (blockOf(a.x) == blockOf(x) && blockOf(a.y) == blockOf(y) && blockOf(a.z) == blockOf(z));
  }
  bool evalFrontier(const map::OccupancyGrid::Accessor& acc, std::int32_t x, std::int32_t y,
                    std::int32_t z) const;
  void markAffected(std::uint32_t comp);
  /// Unbounded / large-block path: per-cell region growing from seeds.
  void rebuildFrom(std::vector<map::CellKey>& seeds);
  /// Sorts keys of in-box cells (CellKey order) via packed 63-bit integers.
  void sortKeys(std::vector<map::CellKey>& keys);
  /// PCA split of one component (sorted keys, reordered in place: the
  /// clusters' ranges, each still sorted) into clusters appended to clusters_
  /// with fresh ids; their ids are appended to `ids`.
  void emitClusters(std::vector<map::CellKey>& keys, std::vector<std::uint64_t>& ids);
  /// Column path: the same split on a component in column form (ncols padded
  /// column indices, ascending, and their z bits; (ox, oy, oz) = key of
  /// padded column (0, 0), bit 0). Cuts whole z-runs per column, so the work
  /// is per column, not per cell (frontier columns hold ~7 cells on average).
  void emitColumns(const std::uint16_t* col, const std::uint64_t* bits, std::size_t ncols, std::int32_t ox,
                   std::int32_t oy, std::int32_t oz, std::vector<std::uint64_t>& ids);
  /// A cluster object with storage recycled from retired clusters (the
  /// smallest pooled vector with capacity >= n, when the pool has one).
  FrontierCluster takePooledCluster(std::size_t n);
  /// Moves a retired cluster's vectors into the pool.
  void poolStorage(FrontierCluster& c);
  /// Marks the clusters with these ids dead (their vectors go to the pool
  /// for reuse by emitClusters) and appends the ids to `dead_ids`.
  void retireClusters(const std::vector<std::uint64_t>& ids, std::vector<std::uint64_t>& dead_ids);
  std::uint32_t newComponentSlot();
  /// Removes repeated values, keeping the first occurrence of each in order.
  void dedupe(std::vector<std::uint64_t>& v);
  /// Removes the clusters with these ids (sorted here) and records them.
  void dropClusters(std::vector<std::uint64_t>& dead_ids);
  /// Column path (block of 1, 2 or 4 chunks): all components of one block
  /// from the stored frontier masks; unchanged ones keep their clusters.
  void clusterBlock(std::uint64_t packed_block, std::vector<std::uint64_t>& dead_ids);

  using Mask = map::detail::ChunkMask;
  /// Frontier mask of chunk (cx, cy, cz) from the grid's state bits.
  /// g7: the grid chunks of (cx, cy, cz) and of its face neighbours x + 1,
  /// x - 1, y + 1, y - 1, z + 1, z - 1 (nullptr: none; only g7[0] is read
  /// when it is nullptr).
  void computeChunkFrontier(std::int32_t cx, std::int32_t cy, std::int32_t cz, Mask& out,
                            const map::detail::GridChunk* const* g7) const;
  /// update(): an in-box chunk to re-examine, with its lookups done.
  struct DirtyChunk {
    std::uint64_t packed;
    std::int32_t cx, cy, cz;
    std::uint32_t mask;  ///< index into masks_, or ChunkTable::kNone
    const map::detail::GridChunk* g[7];
  };
  std::vector<DirtyChunk> dirty_chunks_;
  Mask* storedMask(std::uint64_t packed, bool create);
  const Mask* findMask(std::uint64_t packed) const;

  /// A component of the column path: its sorted cells and its clusters'
  /// ids (only components that made at least one cluster are kept).
  /// Cells kept in column form: (padded column index, z bits), columns
  /// ascending; equal cell sets have equal column lists.
  struct BlockComp {
    std::vector<std::uint16_t> col;
    std::vector<std::uint64_t> bits;
    std::vector<std::uint64_t> cluster_ids;
    /// Below min_cluster_size and touching the block's border: a cluster
    /// (cluster_ids not empty) only while its unbounded 26-component has at
    /// least min_cluster_size cells.
    bool small = false;
    /// Small pieces: cell box (grown by one) of the cells the last
    /// componentReaches looked at; the answer stands while no frontier cell
    /// in it changes.
    std::int32_t watch_lo[3] = {0, 0, 0}, watch_hi[3] = {0, 0, 0};
    bool fresh = false;  ///< small piece not resolved yet
  };
  /// clusterBlock: a changed component to split once every dirty block has
  /// been regrown (so all the storage retired by the update is pooled).
  struct PendingEmit {
    std::vector<BlockComp>* comps;  ///< the block's stored components
    std::uint32_t index;
    std::int32_t ox, oy, oz;  ///< key of padded column (0, 0), bit 0
  };
  std::vector<PendingEmit> pending_emit_;
  /// Splits the pending components, in order, and forgets them.
  void emitPending();
  /// Whether the piece's unbounded 26-component holds >= min_cluster_size
  /// cells; sets the piece's watch box.
  bool componentReaches(std::uint64_t packed_block, BlockComp& piece);
  /// Re-evaluates the small pieces of these blocks (with `ring`, also of the
  /// blocks near them whose pieces' status the change may have flipped).
  void resolveSmallPieces(const std::vector<std::uint64_t>& blocks, bool ring, std::vector<std::uint64_t>& dead_ids);

  const map::OccupancyGrid& grid_;
  FrontierParams params_;
  map::CellKey kmin_, kmax_;
  bool box_has_cells_ = true;
  std::int32_t block_cells_ = 0;  ///< block edge in cells, 0 = unbounded
  int block_shift_ = -1;          ///< log2(block chunks) on the column path, -1 = per-cell path
  map::detail::SparseVolume<std::uint32_t> comp_of_{kNone};
  std::vector<Component> components_;
  std::vector<std::uint32_t> free_slots_;
  std::vector<std::uint32_t> affected_;
  /// Stored masks in pages of kPage masks, each page allocated once at its
  /// full size: adding a mask never moves the others (a plain vector of
  /// ~5e3 masks of 512 bytes copied 2.5 MB whenever it grew, e.g. on the
  /// first new mask after a copy of the extractor, whose capacity is its size).
  class MaskStore {
   public:
    static constexpr std::size_t kPage = 256;
    MaskStore() = default;
    MaskStore(const MaskStore& o) : n_(o.n_) { copyPages(o); }
    MaskStore& operator=(const MaskStore& o) {
      if (this != &o) {
        n_ = o.n_;
        copyPages(o);
      }
      return *this;
    }
    MaskStore(MaskStore&&) = default;
    MaskStore& operator=(MaskStore&&) = default;
    std::size_t size() const { return n_; }
    Mask& operator[](std::size_t i) { return pages_[i / kPage][i % kPage]; }
    const Mask& operator[](std::size_t i) const { return pages_[i / kPage][i % kPage]; }
    /// Appends an all-zero mask.
    void pushZero() {
      if (n_ / kPage == pages_.size()) {
        pages_.emplace_back();
        pages_.back().reserve(kPage);
      }
      pages_[n_ / kPage].emplace_back();
      pages_[n_ / kPage].back().fill(0);
      ++n_;
    }
    void clear() {
      pages_.clear();
      n_ = 0;
    }

   private:
    void copyPages(const MaskStore& o) {
      pages_.clear();
      pages_.resize(o.pages_.size());
      for (std::size_t p = 0; p < o.pages_.size(); ++p) {
        pages_[p].reserve(kPage);
        pages_[p].assign(o.pages_[p].begin(), o.pages_[p].end());
      }
    }
    std::vector<std::vector<Mask>> pages_;
    std::size_t n_ = 0;
  };
  map::detail::ChunkTable mask_table_;  ///< chunk -> index into masks_
  MaskStore masks_;                     ///< stored frontier bits per chunk
  std::vector<std::uint64_t> mask_keys_;  ///< packed chunk of each masks_ entry
  std::unordered_map<std::uint64_t, std::vector<BlockComp>> block_comps_;  ///< column path
  std::vector<std::uint64_t> dirty_blocks_;
  // Column-path scratch (one block at a time).
  std::vector<std::uint64_t> cols_, comp_bits_, pend_;
  std::vector<std::uint32_t> stack_;  ///< clusterBlock: the growing's ring buffer (power-of-two size)
  std::vector<std::uint32_t> touched_;
  std::vector<std::uint64_t> touched_bits_;  ///< bitmap over padded columns
  std::vector<std::uint64_t> nonzero_bits_;  ///< clusterBlock: padded columns holding frontier bits
  std::vector<std::uint16_t> scratch_col_;
  std::vector<std::uint8_t> col_x_, col_y_;  ///< padded column index -> x + 1, y + 1
  std::vector<std::uint64_t> scratch_bits_;
  /// emitColumns: a column of a part: its z bits, their count, sum and sum
  /// of squares, padded column x and y, lowest and highest bit.
  struct ArenaCol {
    std::uint64_t bits;
    std::int32_t n, sz, szz;
    std::uint8_t x, y, zl, zh;
  };
  std::vector<ArenaCol> arena_;  ///< emitColumns: parts as column ranges
  /// Retired clusters' vectors, reused by the next emitted clusters (best
  /// fit), in classes by floor(log2(capacity)). Pooled vectors keep their old contents
  /// (size = the retired cluster's size): a copied std::vector has capacity
  /// equal to its size, so a copy of the extractor keeps the pooled capacity.
  struct PooledStorage {
    std::vector<map::CellKey> keys;
  };
  static constexpr int kPoolClasses = 40;
  std::vector<PooledStorage> pool_[kPoolClasses];
  std::size_t pool_count_ = 0;
  /// Retired block components (their vectors keep their contents, as above).
  std::vector<BlockComp> comp_pool_;
  std::vector<BlockComp> old_comps_, now_comps_;  ///< clusterBlock scratch
  std::vector<std::uint32_t> emit_comps_;
  std::vector<map::CellKey> split_keys_, split_tmp_;
  std::vector<std::uint64_t> dirty_;    ///< scratch: chunks to re-examine
  std::vector<std::uint64_t> sort_scratch_;
  std::vector<std::uint64_t> dedupe_table_;
  std::vector<std::uint64_t> resolve_blocks_;
  std::vector<std::uint64_t> changed_masks_;  ///< update(): chunks whose frontier mask changed
  std::vector<map::CellKey> reach_todo_;
  std::vector<map::CellKey> reach_hash_;  ///< componentReaches: set of reached cells (x = INT32_MIN: empty)
  std::vector<std::uint32_t> reach_slots_;
  std::vector<std::uint64_t> piece_map_;  ///< componentReaches: piece bits by padded column
  std::vector<FrontierCluster> clusters_;
  /// update(), column path: clusters emitted in this update, appended to
  /// clusters_ by dropClusters (staging_ set while they are emitted).
  std::vector<FrontierCluster> staged_;
  bool staging_ = false;
  std::vector<std::uint64_t> removed_ids_;
  std::uint64_t next_id_ = 1;
  std::size_t frontier_count_ = 0;
  StageTimings timings_;
};

}  // namespace frontier
}  // namespace bubble
