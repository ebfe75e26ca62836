// bubble::viewpoint — occlusion-free sphere viewpoints (Bubble Explorer,
// Tang, Ren et al., IROS 2023, Sec. III-A/B, Alg. 1).
//
//   bubble::viewpoint::SphereViewpointGenerator gen(params);
//   auto set = gen.generate(frontier.clusters(), obstacle_tree, grid);
//   for (const auto& vp : set.viewpoints) ... vp.position, vp.yaw_rad, vp.sphere_radius_m ...
//
// Algorithm (Alg. 1):
// 1. DownsampleFrontier: one sphere centre per cube of center_downsample_m,
//    the frontier cell nearest the cube centre (so every centre is a known
//    free cell).
// 2. GenerateNewSphere(c): radius = distance from c to the nearest obstacle
//    point of the kd-tree, minus half a cell diagonal (the tree holds occupied
//    cell centres, and the sphere must miss the whole cell box, not only its
//    centre) minus obstacle_point_margin_m, capped by max_sphere_radius_m and
//    by half the sensor range (every point of the sphere is then within range
//    of every point of its surface). The closed ball therefore meets no
//    occupied cell, so the segment from any surface point to any frontier
//    cell inside is unoccluded: no ray casting is needed (the paper's claim;
//    tests verify it by ray casting).
// 3. Priority queue by radius (largest first; ties by centre order). Pop a
//    sphere; skip it when its centre cell is already covered (the "remove
//    covered sphere centres" of Alg. 1, done lazily). GenerateViewpoint:
//    sample azimuth_samples x elevation_samples candidates on the surface in
//    spherical coordinates (azimuth phase drawn from the seed per sphere),
//    drop those not in known free space or closer than min_clearance_m to an
//    obstacle, search each candidate's yaw for the most remaining frontier
//    cells inside the sphere within FoV and range, keep the best candidate,
//    remove the cells it covers. Until the queue is empty.
// 4. Spheres with radius < small_sphere_threshold_m: FUEL-style fallback —
//    candidates in the spherical shell [r', 3r'] around the centre, r' =
//    max(r, fallback_min_radius_m) (the surface grid, its directions spread
//    over fallback_radial_samples depths), ranked by the remaining frontier cells
//    within 3r' their best yaw puts in FoV and range; the best
//    fallback_ray_candidates of them (that pass the clearance test) are scored
//    as FUEL does, by ray casting on the grid every cell in the FoV at that
//    yaw, and the best is kept.
// 5. Refill passes (refill_passes, an extension; 0 = Alg. 1 as published):
//    when the queue is empty, the cells left uncovered are down-sampled into
//    new centres (never a cell that already was one) and steps 2-4 run again.
//    docs/benchmarks.md: +7 % / +3 % of the frontier covered.
// 6. Leftover claim (claim_leftovers, an extension; false = Alg. 1's
//    coverage): after the last pass every cell still uncovered is offered to
//    the emitted viewpoints whose FoV and range hold it (first the viewpoints
//    that covered its neighbours, then the others nearest first) and the
//    first with an unoccluded castRay claims it. These are cells outside the
//    viewpoint's sphere, mostly next to obstacles where spheres are small, so
//    the sphere argument does not cover them and a ray is cast.
//
// Yaw search: yaw_resolution_rad bins over [0, 2 pi). For every cell the set
// of yaws that put it into the FoV is an interval around its azimuth whose
// half-width depends only on its elevation; it is tabulated once per sensor
// model, so a candidate costs one interval insertion per cell and a prefix sum
// (O(cells + bins)), not cells x bins FoV tests. Candidates are ranked over
// cells merged per ranking_voxel_m cube (weighted by count); the winner's
// coverage is then counted cell by cell with a test that answers exactly as
// SensorModel::inView (tabulated bounds decide the clear cases, the model
// itself the rest), so every reported covered cell satisfies it.
//
// Threading: generate() is const and keeps no state; concurrent calls are
// fine. Inputs are only read and must not change during the call.
#pragma once

#include <cstddef>
#include <cstdint>
#include <deque>
#include <functional>
#include <unordered_map>
#include <utility>
#include <vector>

#include "bubble/core/sensor_model.hpp"
#include "bubble/frontier/frontier_extractor.hpp"
#include "bubble/kdtree/ikd_tree.hpp"
#include "bubble/map/occupancy_grid.hpp"
#include "bubble/viewpoint/viewpoint.hpp"

namespace bubble {
namespace viewpoint {

struct SphereViewpointParams {
  /// Cube side for down-sampling frontier cells into sphere centres [m].
  /// Range (0, 100]. Smaller: more spheres (more work, denser coverage).
  double center_downsample_m = 1.0;
  /// Sphere radius cap [m]. Range (0, 1000]. The radius is also capped at
  /// sensor.max_range_m / 2.
  double max_sphere_radius_m = 3.0;
  /// Spheres below this radius use the ray-cast shell fallback [m]. Range [0, max_sphere_radius_m].
  double small_sphere_threshold_m = 0.5;
  /// Surface samples: azimuth in [0, 2 pi) and elevation in (-pi/2, pi/2),
  /// at cell centres of the (azimuth, elevation) grid. Ranges [1, 360] and [1, 180].
  int azimuth_samples = 10;
  int elevation_samples = 5;
  /// Yaw search resolution [rad]. Range [1e-3, pi].
  double yaw_resolution_rad = 5.0 * 3.14159265358979323846 / 180.0;
  /// Candidates are ranked over frontier cells merged per cube of this side
  /// [m] (count-weighted mean positions); the chosen candidate's coverage is
  /// then counted cell by cell with the exact FoV test. 0 = rank over single
  /// cells (exact, slower). Range [0, 10].
  double ranking_voxel_m = 0.5;
  /// Sensor FoV and range used for coverage.
  SensorModelParams sensor = SensorModelParams::livoxAvia(10.0);
  /// Minimum distance from a viewpoint to every occupied cell box [m] (the
  /// vehicle radius plus margin). Range [0, 100].
  double min_clearance_m = 0.3;
  /// A viewpoint is emitted only if it covers at least this many cells. >= 1.
  std::size_t min_coverage = 10;
  /// Extra radius margin [m] subtracted from the nearest-obstacle distance. 0
  /// when the kd-tree holds occupied cell centres (the explorer's setup); set
  /// half a cell diagonal (sqrt(3)/2 * resolution) when it holds raw LiDAR
  /// points. Range [0, 10].
  double obstacle_point_margin_m = 0.0;
  /// Fallback shell: inner radius max(r, this) [m], outer radius
  /// fallback_shell_factor * inner. A sphere of radius ~0 would otherwise
  /// give a degenerate shell. Range [0, 100].
  double fallback_min_radius_m = 0.5;
  /// Outer / inner shell radius (the paper: 3). Range [1, 100].
  double fallback_shell_factor = 3.0;
  /// Radial sample levels in the shell, interleaved over the surface grid:
  /// direction (i, j) is sampled at level (i + j) mod L, so the shell costs
  /// azimuth_samples x elevation_samples candidates. Range [1, 100].
  int fallback_radial_samples = 2;
  /// Fallback: only this many shell candidates, the best by their occlusion-
  /// free FoV count, are ray-cast (FUEL checks occlusion only for the
  /// candidates worth it). Range [1, 10000].
  int fallback_ray_candidates = 1;
  /// Refill passes (an extension of Alg. 1, 0 = the paper's single pass): when
  /// the queue is empty, the cells still uncovered are down-sampled again into
  /// new sphere centres and the loop runs once more. Alg. 1 drops a sphere
  /// whose centre was covered even if cells inside it were not; a pass picks
  /// those up. Range [0, 10].
  int refill_passes = 1;
  /// Leftover claim (an extension of Alg. 1; false = the paper's coverage):
  /// after each pass, every frontier cell still uncovered is offered to the
  /// emitted viewpoints whose FoV and range hold it, nearest first, and the
  /// first with an unoccluded ray (OccupancyGrid::castRay) claims it. These
  /// are cells outside the viewpoint's sphere (mostly next to obstacles, where
  /// spheres are small), for which the no-ray-casting argument does not hold.
  bool claim_leftovers = true;
  /// Rays tried per leftover cell (the nearest viewpoints first). Range [1, 10000].
  int leftover_max_rays = 16;
  /// Only viewpoints within this distance of a leftover cell are offered it
  /// [m]; 0 = the sensor range. Range [0, 1000]. Farther viewpoints rarely see
  /// a cell past the clutter that left it uncovered, and theirs are the long
  /// rays (6 m: ~5 % fewer rays, the same coverage on the benchmark scenes).
  double leftover_max_distance_m = 6.0;
  /// Region-level reuse (reuse(), an extension for callers that keep
  /// viewpoints across map updates; 0 = off): a viewpoint of an earlier call
  /// is kept only while it still sees, live and unclaimed, at least this
  /// fraction of the cells it was generated with (the explorer drops a
  /// viewpoint once half of its cells are dead: 0.5 is the same rule).
  /// Range [0, 1].
  double reuse_min_live_fraction = 0.5;
  /// reuse() with a ReuseHistory: skip the tests whose answer cannot have
  /// changed since the viewpoint's last check (a ray no newly occupied cell
  /// can lie on, an obstacle distance no new obstacle point is near). The
  /// result is the same either way; false runs every test (the baseline of
  /// bench_reuse_replay).
  bool reuse_skip_unchanged = true;
  /// Seed of the per-sphere azimuth phase.
  std::uint64_t seed = 1;

  /// Throws InvalidArgument naming the field when a value is out of range.
  void validate() const;
};

/// Distance [m] from `q` to the nearest obstacle point, exact whenever it is
/// <= max_distance_m; otherwise any value > max_distance_m (+inf is fine, also
/// for "no obstacle"). E.g. a bounded kd-tree 1-NN search.
using ObstacleDistance = std::function<double(const Vec3d& q, double max_distance_m)>;

/// What SphereViewpointGenerator::reuse established about a viewpoint it
/// kept (ReusedViewpoint::check). Handed back with the viewpoint in a later
/// call (ReuseHistory::checks), it lets reuse() skip the tests whose answer
/// cannot have changed since. A default ReuseCheck (epoch kNever) claims
/// nothing: every test is run (a viewpoint fresh from generate()).
struct ReuseCheck {
  static constexpr std::uint64_t kNever = ~std::uint64_t{0};
  /// ReuseHistory::epoch of the call that kept the viewpoint (0 for the
  /// overloads without a history); kNever: not checked by reuse().
  std::uint64_t epoch = kNever;
  /// At that call its sphere was known to meet no obstacle (the radius from
  /// the obstacle distance was not below sphere_radius_m).
  bool sphere_clear = false;
  /// Some of its first coverage - leftover_cells cells (inside the sphere)
  /// were kept at that call without a ray or a proof that their ray is
  /// clear (the sphere argument), so they are not known ray-clear.
  bool sphere_cells_unrayed = true;
};

/// The cells that became occupied, with the epoch of the map update that
/// occupied them (the caller's counter of updates: the map state of epoch e
/// is the state after every update tagged <= e), bucketed by blocks of
/// 32 x 32 x 32 cells, each block's entries in epoch order: "which cells
/// occupied after epoch c lie in this key box" reads only those entries of
/// the blocks the box meets. Kept by the caller across reuse() calls
/// (ReuseHistory::log); a cell may appear more than once.
class OccupiedLog {
 public:
  struct Entry {
    map::CellKey key;
    std::uint64_t epoch;
  };
  /// Records that `key` became occupied in the update of `epoch`. Throws
  /// InvalidArgument (nothing recorded) when epoch < latestEpoch() or
  /// epoch <= completeAfter(), or the key is outside the grid's key range.
  void add(const map::CellKey& key, std::uint64_t epoch);
  /// Drops the entries of epoch <= keep_after: the log is then complete
  /// after max(completeAfter(), keep_after).
  void trim(std::uint64_t keep_after);
  /// Drops the oldest epochs until at most max_entries entries are left.
  void limit(std::size_t max_entries);
  /// Every cell occupied in an update tagged > completeAfter() is in the log.
  std::uint64_t completeAfter() const { return complete_after_; }
  /// The largest epoch added (0 when none).
  std::uint64_t latestEpoch() const { return latest_; }
  std::size_t size() const { return size_; }
  /// Calls f(entry) for every entry of epoch > `after` with its key in the
  /// box [lo, hi] (order unspecified). Looks up the blocks the box meets, or
  /// walks every block when the box meets more blocks than the log holds.
  template <class F>
  void forEach(const map::CellKey& lo, const map::CellKey& hi, std::uint64_t after, F&& f) const {
    if (size_ == 0 || lo.x > hi.x || lo.y > hi.y || lo.z > hi.z) return;
    const auto visit = [&](const std::vector<Entry>& v) {
      for (std::size_t m = v.size(); m-- > 0 && v[m].epoch > after;) {  // latest first
        const map::CellKey& k = v[m].key;
        if (k.x >= lo.x && k.x <= hi.x && k.y >= lo.y && k.y <= hi.y && k.z >= lo.z && k.z <= hi.z) f(v[m]);
      }
    };
    const double span = (static_cast<double>(hi.x >> kShift) - (lo.x >> kShift) + 1.0) *
                        (static_cast<double>(hi.y >> kShift) - (lo.y >> kShift) + 1.0) *
                        (static_cast<double>(hi.z >> kShift) - (lo.z >> kShift) + 1.0);
    if (span > static_cast<double>(blocks_.size())) {
      for (const auto& b : blocks_) visit(b.second);
      return;
    }
    for (std::int32_t bx = lo.x >> kShift; bx <= (hi.x >> kShift); ++bx)
      for (std::int32_t by = lo.y >> kShift; by <= (hi.y >> kShift); ++by)
        for (std::int32_t bz = lo.z >> kShift; bz <= (hi.z >> kShift); ++bz) {
          const auto it = blocks_.find(packBlock(bx, by, bz));
          if (it != blocks_.end()) visit(it->second);
        }
  }

 private:
  static constexpr int kShift = 5;
  // Keys are within +-2^23 (map::detail::kKeyLimit), blocks within +-2^18:
  // 21 bits per axis after the offset.
  static std::uint64_t packBlock(std::int32_t bx, std::int32_t by, std::int32_t bz) {
    constexpr std::int64_t kOff = std::int64_t{1} << 20;
    constexpr std::uint64_t kMask = (std::uint64_t{1} << 21) - 1;
    return ((static_cast<std::uint64_t>(bx + kOff) & kMask) << 42) |
           ((static_cast<std::uint64_t>(by + kOff) & kMask) << 21) | (static_cast<std::uint64_t>(bz + kOff) & kMask);
  }
  std::unordered_map<std::uint64_t, std::vector<Entry>> blocks_;
  std::deque<std::pair<std::uint64_t, std::size_t>> per_epoch_;  ///< (epoch, entries), increasing epochs
  std::size_t size_ = 0;
  std::uint64_t latest_ = 0, complete_after_ = 0;
};

/// What reuse() may use to skip the tests whose answer cannot have changed
/// since a viewpoint's last check: no ray is re-cast on which no newly
/// occupied cell can lie (RayTester / castRay block only on an occupied
/// cell, and the ray was clear), no obstacle distance re-queried that no new
/// obstacle point can have lowered.
struct ReuseHistory {
  /// Epoch of the map state of this call (the state `grid` and the
  /// obstacles are in); the returned checks carry it.
  std::uint64_t epoch = 0;
  /// Per reuse()'s `previous[i]`: the check a former call returned with it
  /// (ReusedViewpoint::check; the viewpoint passed back unchanged), or a
  /// default ReuseCheck. Empty: no history, every test is run.
  std::vector<ReuseCheck> checks;
  /// The cells occupied since (not owned; must hold every point added to
  /// the obstacle set, as the explorer's occupied cell centres). Null: no
  /// history. A check older than log->completeAfter() claims nothing.
  const OccupiedLog* log = nullptr;

  /// Throws InvalidArgument naming the field when the history is
  /// inconsistent (checks.size() neither 0 nor previous_size, a check or the
  /// log after `epoch`).
  void validate(std::size_t previous_size) const;
};

/// One viewpoint SphereViewpointGenerator::reuse kept.
struct ReusedViewpoint {
  /// Index into reuse()'s `previous`.
  std::size_t source = 0;
  /// Index into reuse()'s `fresh`: the cluster holding most of its cells
  /// (ties: the lower index).
  std::size_t cluster = 0;
  /// previous[source] with covered_cells reduced to the cells it claimed, in
  /// their old order (coverage and leftover_cells follow) and cluster_id =
  /// fresh[cluster].id; position, yaw and sphere unchanged.
  Viewpoint viewpoint;
  /// What this call established about it: pass it back with `viewpoint` in
  /// ReuseHistory::checks of a later call.
  ReuseCheck check;
};

/// What SphereViewpointGenerator::reuse returns.
struct ReuseResult {
  /// The kept viewpoints, in claim order; their covered cells are disjoint.
  std::vector<ReusedViewpoint> kept;
  /// The cells of `fresh` no kept viewpoint claimed: the clusters in input
  /// order with the same ids, keys filtered (the other fields are fresh's),
  /// clusters left without a cell dropped. The input of generate().
  std::vector<frontier::FrontierCluster> residual;
  std::size_t cells_claimed = 0;        ///< sum of the kept viewpoints' coverage
  std::size_t rays_cast = 0;            ///< castRay-equivalent tests run
  /// Rays not cast because no cell that became occupied since the
  /// viewpoint's last check can lie on them (ReuseHistory).
  std::size_t rays_skipped = 0;
  std::size_t distance_queries = 0;          ///< obstacle-distance queries run
  std::size_t distance_queries_skipped = 0;  ///< not run: the answer is known (ReuseHistory)
  std::size_t rejected_position = 0;    ///< position no longer known free with the clearance
  std::size_t rejected_coverage = 0;    ///< too few live, unclaimed, visible cells left
};

class SphereViewpointGenerator {
 public:
  /// Validates `params` (throws InvalidArgument).
  explicit SphereViewpointGenerator(const SphereViewpointParams& params = {});

  const SphereViewpointParams& params() const { return params_; }

  /// Alg. 1 over the cells of `clusters`, with obstacle distances from the
  /// kd-tree of occupied cell centres and cell states from `grid`.
  ViewpointSet generate(const std::vector<frontier::FrontierCluster>& clusters,
                        const kdtree::IkdTree<Vec3f>& obstacles, const map::OccupancyGrid& grid) const;
  /// Same with any exact nearest-obstacle-distance query.
  ViewpointSet generate(const std::vector<frontier::FrontierCluster>& clusters,
                        const ObstacleDistance& obstacle_distance, const map::OccupancyGrid& grid) const;

  /// Region-level reuse (an extension of Alg. 1 for a caller that keeps
  /// viewpoints across map updates, e.g. the explorer when the frontier
  /// clusters holding them were re-clustered): which of `previous` (emitted by
  /// earlier generate() calls with these parameters) still observe the cells
  /// of `fresh` (the changed clusters, the cells to give viewpoints), so that
  /// generate() runs only on the rest.
  ///
  /// Offered in decreasing order of their covered cells found in `fresh`
  /// (ties: lower index), a viewpoint is kept when (1) its position is still
  /// known free with min_clearance_m and (2) it still sees at least
  /// max(min_coverage, reuse_min_live_fraction x generated_coverage[i]) of its
  /// covered cells that are in `fresh` and not claimed by a viewpoint kept
  /// before it. "Sees" as generate() defines coverage: its position and yaw
  /// have not changed, so FoV and range still hold; occlusion is re-tested
  /// against the current map: the cells inside its sphere need no ray while
  /// the sphere still meets no obstacle (the radius from the current obstacle
  /// distance is not below its sphere_radius_m), every other cell (fallback
  /// cells, leftover claims, all cells of a sphere an obstacle now meets) by
  /// a ray (OccupancyGrid::castRay, unknown_blocks = false). A kept viewpoint
  /// claims those cells. generated_coverage empty: previous[i].coverage.
  /// reuse_min_live_fraction = 0: nothing kept, residual = fresh.
  ReuseResult reuse(const std::vector<Viewpoint>& previous, const std::vector<std::size_t>& generated_coverage,
                    const std::vector<frontier::FrontierCluster>& fresh, const kdtree::IkdTree<Vec3f>& obstacles,
                    const map::OccupancyGrid& grid) const;
  ReuseResult reuse(const std::vector<Viewpoint>& previous, const std::vector<std::size_t>& generated_coverage,
                    const std::vector<frontier::FrontierCluster>& fresh, const ObstacleDistance& obstacle_distance,
                    const map::OccupancyGrid& grid) const;
  /// The same result, computed with `history` (reuse_skip_unchanged): a ray
  /// of a viewpoint checked at epoch c (>= history.complete_after) is not
  /// cast again when its cell was ray-clear then and no cell occupied after
  /// c can lie on the segment (conservatively: within half a cell diagonal
  /// plus a quarter cell of it); the clearance and sphere distance queries
  /// are not run again when no such cell is within their search radius
  /// (distances only fall by new obstacle points: the obstacle set must be
  /// the occupied cell centres, as in the explorer). Throws InvalidArgument
  /// (history.validate) before doing anything when the history is
  /// inconsistent.
  ReuseResult reuse(const std::vector<Viewpoint>& previous, const std::vector<std::size_t>& generated_coverage,
                    const std::vector<frontier::FrontierCluster>& fresh, const kdtree::IkdTree<Vec3f>& obstacles,
                    const map::OccupancyGrid& grid, const ReuseHistory& history) const;
  ReuseResult reuse(const std::vector<Viewpoint>& previous, const std::vector<std::size_t>& generated_coverage,
                    const std::vector<frontier::FrontierCluster>& fresh, const ObstacleDistance& obstacle_distance,
                    const map::OccupancyGrid& grid, const ReuseHistory& history) const;

  /// Sphere radius for a centre given its nearest-obstacle distance (step 2).
  double sphereRadius(double nearest_obstacle_distance_m, double grid_resolution_m) const;
  /// min(max_sphere_radius_m, sensor.max_range_m / 2).
  double radiusCap() const;

 private:
  ReuseResult reuseImpl(const std::vector<Viewpoint>& previous, const std::vector<std::size_t>& generated_coverage,
                        const std::vector<frontier::FrontierCluster>& fresh, const ObstacleDistance& obstacle_distance,
                        const map::OccupancyGrid& grid, const ReuseHistory* history) const;
  SphereViewpointParams params_;
  SensorModel sensor_;
  std::vector<double> yaw_inner_, yaw_outer_, yaw_sure_;  // FoV yaw half-widths per sin(elevation) bin
  bool sure_valid_ = false;
};

}  // namespace viewpoint
}  // namespace bubble
