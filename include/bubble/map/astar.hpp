// bubble::map — A* on the occupancy grid, the straight-line visibility check
// and line-of-sight path shortening. Used for the ATSP cost matrix (path
// lengths between viewpoints) and as the skeleton of the local corridor.
//
//   bubble::map::AStarParams ap;  ap.vehicle_radius_m = 0.3;
//   bubble::map::PathResult r = bubble::map::findPath(grid, start, goal, ap);
//   if (r) corridor_seed = bubble::map::shortenPath(grid, r.path, ap);
//
// Search graph: cell centres, 26-connected, edge cost = Euclidean distance
// between centres; a diagonal move needs all cells of the box it spans to be
// traversable (no corner cutting, so every edge is itself segmentFree);
// heuristic = Euclidean distance (admissible and consistent, so with
// heuristic_weight 1 the path is optimal on the graph). A cell is traversable when it is in
// `bounds` (if set), is Free (or Unknown with `unknown_is_free`), and no
// occupied cell's box lies within `vehicle_radius_m` of its centre.
//
// The returned path starts at `start` and ends at `goal` (the exact points,
// not their cell centres) with the intermediate cell centres in between.
// Thread safety: findPath only reads the grid; concurrent calls are fine.
//
// Speed: a PathPlanner caches, per 16^3 chunk, a 4096-bit traversability mask
// (occupied cells dilated by the vehicle radius with z-column bit operations,
// ANDed with free / unknown bits), so a node expansion reads 9 16-bit columns
// instead of ~120 inflation cells per neighbour. Search state lives in
// chunk-local blocks reused across queries (generation stamps, no clearing);
// the open list is a binary heap with lazy (decrease-key-free) entries,
// ties broken toward the goal (larger g). The free functions build a planner
// per call; hold one PathPlanner per planning cycle (e.g. for a cost matrix)
// to share the cache, and call invalidate(change.bbox) after the grid changes.
// Before searching, a flood of at most 2048 cells from start and goal finds
// small closed components: a goal outside the start's component is
// Unreachable at once (expansions = 0) instead of after flooding the map.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <vector>

#include "bubble/core/types.hpp"
#include "bubble/map/occupancy_grid.hpp"

namespace bubble {
namespace map {

enum class PathStatus { Success, Unreachable, BudgetExceeded, StartBlocked, GoalBlocked };
const char* toString(PathStatus s);

struct AStarParams {
  /// Inflation radius [m] (>= 0): clearance required around each cell centre.
  double vehicle_radius_m = 0.3;
  /// Treat unknown cells as traversable (optimistic planning) or blocked.
  bool unknown_is_free = false;
  /// Search only cells whose centre lies in this box; empty = unbounded.
  Aabb bounds;
  /// Node expansions before giving up with BudgetExceeded (>= 1).
  std::size_t max_expansions = 200000;
  /// Return the straight segment start -> goal without searching when it is
  /// traversable (segmentFree).
  bool shortcut_straight_line = true;
  /// f = g + heuristic_weight * h. 1.0 = optimal A* (the tests against
  /// Dijkstra use it). > 1 is weighted A* (Pohl, "Heuristic search viewed as
  /// path finding in a graph", AIJ 1970): the path is at most
  /// heuristic_weight times the optimal length, with far fewer expansions
  /// around large obstacles. Range [1, 10].
  double heuristic_weight = 1.0;

  void validate() const;
};

struct PathResult {
  PathStatus status = PathStatus::Unreachable;
  std::vector<Vec3d> path;  ///< start ... goal on success, else empty
  double length_m = 0.0;    ///< polyline length of `path`
  std::size_t expansions = 0;
  explicit operator bool() const { return status == PathStatus::Success; }
};

/// A* from `start` to `goal`. Throws InvalidArgument for non-finite points or
/// bad params.
PathResult findPath(const OccupancyGrid& grid, const Vec3d& start, const Vec3d& goal,
                    const AStarParams& params = {});

/// True when every cell the segment a -> b traverses (3-D DDA, both end
/// cells included) is traversable in the sense above.
bool segmentFree(const OccupancyGrid& grid, const Vec3d& a, const Vec3d& b, const AStarParams& params = {});

/// Line-of-sight pruning: keeps path[0], then repeatedly jumps to the farthest
/// later vertex reachable by a segmentFree segment. Never longer than the
/// input; end points are kept. Paths with fewer than 3 points are returned as is.
std::vector<Vec3d> shortenPath(const OccupancyGrid& grid, const std::vector<Vec3d>& path,
                               const AStarParams& params = {});

/// Path costs from one start to many goals (the explorer's cost-matrix row):
/// result[i] is what findPath(grid, start, goals[i], params) returns, up to
/// ties between equally long paths (with heuristic_weight = 1 the lengths are
/// equal; tested). Goals whose straight segment is free get it directly; the
/// rest share ONE search: A* toward the nearest unsettled goal, the closed set
/// and open list kept when it switches target, and every goal popped on the
/// way settled at once. `expansions` of each result is the shared count at the
/// time that goal was settled. max_expansions applies per target: a target
/// not settled within max_expansions expansions after it became the target
/// fails with BudgetExceeded and the wave moves on to the next one (if the
/// wave reaches it later anyway, it gets its path: at least as many successes
/// as per-pair calls).
std::vector<PathResult> pathCostsFrom(const OccupancyGrid& grid, const Vec3d& start,
                                      const std::vector<Vec3d>& goals, const AStarParams& params = {});

/// Length of a polyline.
double pathLength(const std::vector<Vec3d>& path);

/// Reusable planner over one grid with fixed params: caches per-chunk
/// traversability and search scratch across queries. The grid must outlive
/// it. Not thread-safe (one per thread); the grid may be read concurrently.
/// After the grid changes, call invalidate(change.bbox) (or invalidateAll);
/// otherwise answers may use stale traversability.
class PathPlanner {
 public:
  /// Validates params (throws InvalidArgument).
  explicit PathPlanner(const OccupancyGrid& grid, const AStarParams& params = {});
  ~PathPlanner();
  PathPlanner(PathPlanner&&) noexcept;
  PathPlanner& operator=(PathPlanner&&) noexcept;
  PathPlanner(const PathPlanner&) = delete;
  PathPlanner& operator=(const PathPlanner&) = delete;

  const AStarParams& params() const;
  PathResult findPath(const Vec3d& start, const Vec3d& goal);
  /// Same with a node budget of its own for this query (>= 1; 0 counts as
  /// 1) instead of params().max_expansions.
  PathResult findPath(const Vec3d& start, const Vec3d& goal, std::size_t max_expansions);
  bool segmentFree(const Vec3d& a, const Vec3d& b);
  std::vector<Vec3d> shortenPath(const std::vector<Vec3d>& path);
  std::vector<PathResult> pathCostsFrom(const Vec3d& start, const std::vector<Vec3d>& goals);
  /// Traversability of one cell (bounds included), as the search sees it.
  bool traversable(const CellKey& k);

  /// Drops cached traversability of chunks whose cells may depend on cells
  /// in `box` (grown by the inflation radius). Empty box: no-op.
  void invalidate(const Aabb& box);
  /// Same, from what OccupancyGrid::integrate() returned (much less than the
  /// change's box after a long-range scan): the chunks next to those holding
  /// a cell of change.newly_occupied / newly_freed (these must list every
  /// cell that became or stopped being Occupied, as integrate() returns
  /// them), and, unless unknown_is_free, the chunks of
  /// change.changed_chunks themselves (an Unknown -> Free cell changes only
  /// its own traversability; with unknown_is_free none). Falls back to
  /// change.bbox when changed_chunks is empty.
  void invalidate(const MapChange& change);
  void invalidateAll();
  /// Chunks with a cached traversability mask (for tests / memory reports).
  std::size_t cachedChunkCount() const;
  std::size_t memoryBytes() const;

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

namespace detail {
/// Cell offsets (in cells) whose box lies within radius_m of the centre of
/// cell (0,0,0); always contains (0,0,0).
std::vector<CellKey> inflationOffsets(double radius_m, double resolution_m);
}  // namespace detail

}  // namespace map
}  // namespace bubble
