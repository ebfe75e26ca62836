// Session-3 FrontierExtractor, kept verbatim (namespace bubble::frontier_s3) as the
// same-run baseline of bench_frontier. Not part of the library.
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
//   growing) inside blocks of `component_block_chunks`^3 chunks (cells in
//   different blocks are never joined; 0 = no blocks). Components with fewer than `min_cluster_size` cells produce no
//   cluster. A component whose extent along its first principal axis (PCA of
//   the cell centres) exceeds `max_cluster_extent_m` is split in two by the
//   plane through its centroid normal to that axis, recursively (FUEL's
//   splitLargeFrontiers, in 3-D). The pieces are the clusters.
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
// clusters and ids. Other block sizes (and 0 = unbounded) use per-cell region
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
namespace frontier_s3 {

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
  /// path (about 5x faster per update than the per-cell path the other
  /// values take). Cost of the cut: a piece of a component that a block
  /// border leaves below min_cluster_size is dropped (in the benchmark map
  /// 0.9% of the frontier cells, see docs/frontier.md). Range [0, 64].
  int component_block_chunks = 2;

  void validate() const;
};

struct FrontierCluster {
  std::uint64_t id = 0;             ///< stable while the cluster is unchanged; never reused
  std::vector<map::CellKey> keys;   ///< sorted
  std::vector<Vec3d> cells;         ///< cell centres, same order as keys
  Vec3d centroid = Vec3d::Zero();
  Aabb bbox;                        ///< box of the cells' boxes
  Vec3d principal_axis = Vec3d::UnitX();  ///< unit first principal axis
  double extent_m = 0.0;            ///< extent of the cell centres along principal_axis
  bool changed = true;              ///< created since the last clearChangedFlags()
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
  /// Marks the clusters with these ids dead (their vectors go to the pool
  /// for reuse by emitClusters) and appends the ids to `dead_ids`.
  void retireClusters(const std::vector<std::uint64_t>& ids, std::vector<std::uint64_t>& dead_ids);
  std::uint32_t newComponentSlot();
  /// Removes the clusters with these ids (sorted here) and records them.
  void dropClusters(std::vector<std::uint64_t>& dead_ids);
  /// Column path (block of 1, 2 or 4 chunks): all components of one block
  /// from the stored frontier masks; unchanged ones keep their clusters.
  void clusterBlock(std::uint64_t packed_block, std::vector<std::uint64_t>& dead_ids);

  using Mask = map::detail::ChunkMask;
  /// Frontier mask of chunk (cx, cy, cz) from the grid's state bits.
  void computeChunkFrontier(std::int32_t cx, std::int32_t cy, std::int32_t cz, Mask& out) const;
  void inBoxMask(std::int32_t cx, std::int32_t cy, std::int32_t cz, Mask& out) const;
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
  };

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
  map::detail::ChunkTable mask_table_;  ///< chunk -> index into masks_
  std::vector<Mask> masks_;             ///< stored frontier bits per chunk
  std::vector<std::uint64_t> mask_keys_;  ///< packed chunk of each masks_ entry
  std::unordered_map<std::uint64_t, std::vector<BlockComp>> block_comps_;  ///< column path
  std::vector<std::uint64_t> dirty_blocks_;
  // Column-path scratch (one block at a time).
  std::vector<std::uint64_t> cols_, comp_bits_;
  std::vector<std::uint32_t> touched_;
  std::vector<std::uint64_t> touched_bits_;  ///< bitmap over padded columns
  std::vector<std::uint16_t> scratch_col_;
  std::vector<std::uint8_t> col_x_, col_y_;  ///< padded column index -> x + 1, y + 1
  std::vector<std::uint64_t> scratch_bits_;
  std::vector<std::vector<map::CellKey>> key_pool_;  ///< retired clusters' vectors, reused
  std::vector<std::vector<Vec3d>> cell_pool_;
  std::int32_t ckin_min_[3] = {0, 0, 0}, ckin_max_[3] = {-1, -1, -1};  ///< chunks wholly in the box
  std::vector<std::pair<std::uint32_t, std::uint64_t>> queue_;
  std::vector<map::CellKey> split_keys_, split_tmp_;
  std::vector<std::uint64_t> dirty_;    ///< scratch: chunks to re-examine
  std::vector<std::uint64_t> sort_scratch_;
  std::vector<FrontierCluster> clusters_;
  std::vector<std::uint64_t> removed_ids_;
  std::uint64_t next_id_ = 1;
  std::size_t frontier_count_ = 0;
  StageTimings timings_;
};

}  // namespace frontier_s3
}  // namespace bubble
