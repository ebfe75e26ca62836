// Internal: the state behind bubble::explorer::Explorer.
#pragma once

#include <cstdint>
#include <deque>
#include <functional>
#include <limits>
#include <unordered_map>
#include <utility>
#include <vector>

#include "bubble/atsp/atsp.hpp"
#include "bubble/explorer/explorer.hpp"
#include "bubble/map/astar.hpp"
#include "bubble/trajectory/collision_validator.hpp"

namespace bubble {
namespace explorer {

/// Open-addressing (linear probing) hash map keyed by CellKey, for the
/// per-cell bookkeeping that runs over every frontier cell of a scan or a
/// plan: one probe into a flat array instead of std::unordered_map's bucket
/// and node (two dependent cache misses and a division per look-up, which
/// were most of observeFrontier's and refreshViewpoints' time). Insert-only
/// (nothing is ever erased), kept at most half full.
template <typename V>
class CellTable {
 public:
  std::size_t size() const { return full_; }
  const V* find(const map::CellKey& k) const {
    if (slots_.empty()) return nullptr;
    for (std::size_t i = home(k);; i = (i + 1) & mask_) {
      const Slot& s = slots_[i];
      if (!s.used) return nullptr;
      if (s.key == k) return &s.value;
    }
  }
  /// The value of `k`, value-initialised when absent. Valid until the next insertion.
  V& findOrInsert(const map::CellKey& k) {
    if (2 * (full_ + 1) > slots_.size()) grow();
    for (std::size_t i = home(k);; i = (i + 1) & mask_) {
      Slot& s = slots_[i];
      if (!s.used) {
        s.used = true;
        s.key = k;
        ++full_;
        return s.value;
      }
      if (s.key == k) return s.value;
    }
  }

 private:
  struct Slot {
    map::CellKey key;
    bool used = false;
    V value{};
  };
  std::size_t home(const map::CellKey& k) const { return map::CellKeyHash{}(k) & mask_; }
  void grow() {
    std::vector<Slot> old;
    old.swap(slots_);
    const std::size_t cap = old.empty() ? 1024 : 2 * old.size();
    slots_.assign(cap, Slot{});
    mask_ = cap - 1;
    full_ = 0;
    for (Slot& s : old)
      if (s.used) findOrInsert(s.key) = s.value;
  }
  std::vector<Slot> slots_;
  std::size_t mask_ = 0, full_ = 0;
};

/// uid -> index for one refreshViewpoints (open addressing, uid 0 = empty
/// slot: uids start at 1); the first insertion of a uid wins.
class UidIndex {
 public:
  explicit UidIndex(std::size_t n) {
    std::size_t cap = 16;
    while (cap < 2 * n) cap *= 2;
    slots_.assign(cap, Slot{});
    mask_ = cap - 1;
  }
  void insert(std::uint64_t uid, std::size_t index) {
    for (std::size_t i = home(uid);; i = (i + 1) & mask_) {
      Slot& s = slots_[i];
      if (s.uid == 0) {
        s.uid = uid;
        s.index = index;
        return;
      }
      if (s.uid == uid) return;
    }
  }
  const std::size_t* find(std::uint64_t uid) const {
    for (std::size_t i = home(uid);; i = (i + 1) & mask_) {
      const Slot& s = slots_[i];
      if (s.uid == 0) return nullptr;
      if (s.uid == uid) return &s.index;
    }
  }

 private:
  struct Slot {
    std::uint64_t uid = 0;
    std::size_t index = 0;
  };
  std::size_t home(std::uint64_t uid) const { return static_cast<std::size_t>((uid * 0x9E3779B97F4A7C15ull) >> 17) & mask_; }
  std::vector<Slot> slots_;
  std::size_t mask_ = 0;
};

/// A viewpoint plus the explorer's id for it (stable while its cluster is,
/// and, under Bubble, while region-level reuse keeps it: refreshViewpoints).
struct CachedViewpoint {
  viewpoint::Viewpoint vp;
  std::uint64_t uid = 0;
  /// Bumped when reuse re-attached it with fewer covered cells (cands holds
  /// a copy: uid and revision tell whether that copy is current).
  std::uint32_t revision = 0;
  /// vp.coverage when the generator emitted it (reuse keeps a viewpoint only
  /// while it still sees a fraction of these).
  std::size_t generated_coverage = 0;
  /// How many of vp.covered_cells are dead (Impl::isDead), kept current by
  /// refreshViewpoints from Impl::newly_dead instead of re-testing every
  /// covered cell of every cached viewpoint in every plan.
  std::size_t dead = 0;
  /// The keys of vp.covered_cells, sorted, and their bounding box: which of
  /// the newly dead cells it covers (a box test, then a binary search).
  std::vector<map::CellKey> keys;
  map::CellKey key_lo, key_hi;
  /// What the last SphereViewpointGenerator::reuse that kept it established
  /// (default: fresh from the generator, nothing): handed back with it, so
  /// reuse does not re-cast rays no newly occupied cell can lie on.
  viewpoint::ReuseCheck reuse_check;
};

struct PairHash {
  std::size_t operator()(const std::pair<std::uint64_t, std::uint64_t>& k) const noexcept {
    std::uint64_t h = k.first * 0x9E3779B97F4A7C15ull ^ (k.second + 0x632BE59BD9B4E019ull);
    h ^= h >> 31;
    return static_cast<std::size_t>(h * 0xBF58476D1CE4E5B9ull);
  }
};

/// A path from the vehicle to a candidate, found in this plan.
struct StartPath {
  map::PathStatus status = map::PathStatus::Unreachable;
  std::vector<Vec3d> path;
  double length_m = 0.0;
  bool full_search = false;  ///< searched with the flight budget (not the matrix budget)
};

struct Explorer::Impl {
  explicit Impl(const ExplorerParams& params);

  static ExplorerParams effective(ExplorerParams p);
  static trajectory::CollisionValidatorParams gateParams(const ExplorerParams& p);
  static atsp::AtspParams tspParams(const ExplorerParams& p);
  static map::AStarParams flyParams(const ExplorerParams& p);
  static map::AStarParams matrixParams(const ExplorerParams& p);

  bool addScan(const PointCloud& scan);
  PlanResult plan(const VehicleState& state);
  bool needsReplan(const VehicleState& state, double t_s);

  // planner.cpp
  void refreshViewpoints();
  void noteNewObstacles(const std::vector<Vec3d>& cells, double stamp_s);
  void adoptTrajectory(const PlanResult& r);
  bool skipped(std::uint64_t uid) const;
  void markUnreachable(std::uint64_t uid);
  /// A* from the vehicle (`start`, possibly nudged out of the inflation).
  StartPath pathFromStart(const Vec3d& goal, bool full, PlanStats& stats);
  /// Symmetric A*-length cost between two cached viewpoints (cached).
  double pairLength(std::size_t a, std::size_t b, PlanStats& stats);
  double pathCost(const Vec3d& a, const Vec3d& b, PlanStats& stats);
  /// First viewpoint of the tour with a known-free path: fills r.tour/path.
  std::vector<int> solveTour(const Eigen::MatrixXd& costs, PlanResult& r);
  bool selectTarget(std::vector<int> tour_order, const std::vector<std::size_t>& q, PlanResult& r);
  /// Strategies: fill r.queue / r.tour / r.path (and status on failure).
  void planBubble(const VehicleState& s, PlanResult& r);
  void planFuel(const VehicleState& s, PlanResult& r);
  /// FUEL's time costs over the queue q (row0: A* lengths from the vehicle).
  void fuelCostMatrix(const VehicleState& s, const std::vector<std::size_t>& q, const std::vector<double>& row0,
                      Eigen::MatrixXd& c, PlanStats& stats);
  void planGreedy(const VehicleState& s, PlanResult& r);
  /// Local planner: trajectory along r.path; false when none passed the checks.
  bool planTrajectory(const VehicleState& s, const std::vector<Vec3d>& path, double target_yaw,
                      bool target_is_viewpoint, PlanResult& r);
  bool brakeTrajectory(const VehicleState& s, PlanResult& r);
  /// A slow vehicle turns in place to face `path` (a hold trajectory with a
  /// yaw turn); false when it already faces it or moves.
  bool turnToLook(const VehicleState& s, const std::vector<Vec3d>& path, PlanResult& r);
  /// Which unknown cells the vehicle sphere may touch near the end of a
  /// trajectory: true for a cell the sensor will have looked at in time
  /// (see trajectoryKnownFree); null: none.
  using LookWaiver = std::function<bool(const map::CellKey&)>;
  /// No unknown cell touched by the vehicle sphere at q (cells for which
  /// *look returns true excepted; look null: none excepted).
  /// near_start: also excepted are the cells outside the sensor's vertical
  /// field of view as seen from q and those within a cell of the sphere at *near_start
  /// (the start waiver of trajectoryKnownFree).
  bool shellKnown(const Vec3d& q, const LookWaiver* look, const Vec3d* near_start = nullptr) const;
  /// The first time [s] (0.1 s steps from 0) at which cell centre c lies in
  /// the sensor's view along `traj` with the yaw reference of `yaw_ref`;
  /// infinity when never.
  double firstInView(const trajectory::Trajectory& traj, const PlanResult& yaw_ref, const Vec3d& c) const;
  /// Cell offsets a vehicle sphere centred anywhere in the centre cell can
  /// touch (a superset; shellKnown tests the exact distance).
  std::vector<map::CellKey> sphere_offsets;
  /// No unknown cell among below_offsets around q's cell.
  bool belowKnown(const Vec3d& q) const;
  /// The first `length_m` of `seed` break the below rule of
  /// trajectoryKnownFree for a sensor blind below (a point lower than
  /// `start`, or farther than 1.2 m from it, without known cells below).
  bool seedOverUnseenGround(const std::vector<Vec3d>& seed, const Vec3d& start, double length_m) const;
  /// Cells below (dz < 0) within vehicle_radius_m + a half cell diagonal of
  /// a cell centre: every cell of the layers below q's that the vehicle
  /// sphere touches, q anywhere in its cell.
  std::vector<map::CellKey> below_offsets;
  /// The sensor's lowest viewing elevation is above -20 deg (Ring sensors
  /// like the MID360); see trajectoryKnownFree.
  bool sensor_sees_little_below = false;
  /// Lowest and highest viewing elevation of the sensor [rad] (mount pitch
  /// included): cells outside are its blind cones (shellKnown's start waiver).
  double sensor_lowest_rad = -M_PI / 2, sensor_highest_rad = M_PI / 2;
  /// Shortens `seed` at its end to the last point (within
  /// arrival_backoff_max_m) that is free with shellKnown, excepting the
  /// unknown cells in the sensor's view from that point at `arrive_yaw`
  /// (none when null); unchanged if none.
  void backOffArrival(std::vector<Vec3d>& seed, const double* arrive_yaw) const;
  /// The start of `path` up to 0.5 m before its first point (beyond the
  /// 1.2 m start waiver) where the vehicle sphere would reach unknown
  /// space; empty when there is no such point.
  std::vector<Vec3d> knownPrefix(const std::vector<Vec3d>& path) const;
  /// Seed polyline that runs out to the stopping point along v0 and rejoins
  /// `path`; empty when v0 is slow or along the path, or the run-out is blocked.
  std::vector<Vec3d> brakingSeed(const Vec3d& pos, const Vec3d& v0, const std::vector<Vec3d>& path);
  /// Known-free test of a trajectory; `yaw_ref` (or null) holds the planned
  /// yaw reference along it (buildYaw), which decides the unknown cells the
  /// vehicle may touch near the end (see the .cpp). `below_slack_m`: how far
  /// under the start a sample may go before the below rule of a sensor
  /// blind below applies within 1.2 m of the start (only a brake from a
  /// descending state widens it, to the sink no stop can avoid).
  bool trajectoryKnownFree(const trajectory::Trajectory& traj, const Vec3d& start, const PlanResult* yaw_ref,
                           double below_slack_m = 0.001) const;
  void buildYaw(const VehicleState& s, double target_yaw, bool turn_at_end, PlanResult& r) const;
  /// fly_through: appends to r.path known-free legs (straight, or a small
  /// A*) along r.tour while the path is shorter than horizon_m; fills
  /// pass_yaws and r.stats.passed_viewpoints.
  void extendAlongTour(PlanResult& r);
  /// Viewpoints the current plan's path passes before its end: position and
  /// yaw (buildYaw turns to each while passing it).
  struct PassYaw {
    Vec3d position;
    double yaw_rad;
  };
  std::vector<PassYaw> pass_yaws;
  /// Vehicle start for A*: the position itself, or the nearest traversable
  /// cell within reach when the position is inside the inflation.
  bool searchStart(const Vec3d& pos, Vec3d& start);
  /// Blocked start (the vehicle sphere overlaps occupied cells, or no
  /// traversable cell is near): a slow trajectory from the vehicle's state
  /// to rest at the nearest free cell within 1.5 m whose sphere is clear and
  /// that A* can start from, along which the distance to the nearest
  /// occupied cell never falls below its value at the start (nor any sample
  /// leaves free space). False when there is none.
  bool escapeTrajectory(const VehicleState& s, PlanResult& r);
  /// The trajectory being flown (lastPlan) is not blocked, the vehicle is
  /// on it (within 0.5 m) before its end, and its rest passes the gate.
  bool currentTrajectoryHolds(const VehicleState& s) const;

  ExplorerParams p;
  /// Effective stagnation window [s] (ExplorerParams::stagnation_window_s,
  /// automatic when negative).
  double stagnation_window_s = 0.0;
  map::OccupancyGrid grid;
  kdtree::IkdTree<Vec3f> kd;
  frontier::FrontierExtractor fe;
  trajectory::CollisionValidator gate;
  viewpoint::SphereViewpointGenerator sphere_gen;
  viewpoint::SamplingViewpointGenerator sampling_gen;
  trajectory::SphereCorridorBuilder corridor_builder;
  trajectory::CorridorOptimizer optimizer;
  atsp::AtspSolver tsp;
  /// All path searches, on `grid` with the clearance vehicle + margin: the
  /// flown paths through known free space only, the cost-matrix searches
  /// optimistic through unknown space. Invalidated by every MapChange.
  map::PathPlanner fly_planner, matrix_planner;

  // Viewpoints per cluster id (regenerated only for new cluster ids).
  std::unordered_map<std::uint64_t, std::vector<CachedViewpoint>> vp_by_cluster;
  std::vector<CachedViewpoint> cands;             // flattened, cluster order
  std::unordered_map<std::uint64_t, double> unknown_share;  // by cluster id (bubble_unknown_weight)
  /// Unknown depth behind a viewpoint's frontier (bubble_depth_weight), by
  /// viewpoint uid: (d, plan it was computed in); recomputed after
  /// kDepthMaxAgePlans plans, as the map behind the frontier fills in.
  std::unordered_map<std::uint64_t, std::pair<double, std::size_t>> unknown_depth;
  static constexpr std::size_t kDepthMaxAgePlans = 10;
  static constexpr double kDepthCap_m = 4.0;
  double unknownDepth(const viewpoint::Viewpoint& v) const;
  std::vector<viewpoint::Viewpoint> viewpoints;   // same order (for the accessor)
  std::uint64_t next_uid = 1;
  viewpoint::GeneratorStats last_gen_stats;
  // A* lengths between viewpoints, keyed by their quantised positions.
  struct CachedCost {
    double cost = 0.0;
    std::size_t plan = 0;  ///< computed in
    std::size_t used = 0;  ///< last read in
  };
  std::unordered_map<std::pair<std::uint64_t, std::uint64_t>, CachedCost, PairHash> pair_cost;
  /// pathCost, also returning the pair_cost entry that holds the answer
  /// (nullptr when the answer is an uncached estimate).
  double pathCostEntry(const Vec3d& a, const Vec3d& b, PlanStats& stats, CachedCost*& entry);
  /// Fuel's cost matrix cache (fuelCostMatrix): the pair_cost entries of the
  /// last matrix, by the slots of its viewpoint uids, so that a plan reads
  /// them without hashing. An entry pointer stays valid while its entry is
  /// read at least every cost_cache_max_age_plans plans (only the age sweep
  /// of refreshViewpoints erases entries). `fallback` holds an uncached
  /// estimate of plan `fallback_plan` (the A* budget of that plan was spent).
  struct FuelPair {
    CachedCost* entry = nullptr;
    double fallback = 0.0;
    std::size_t fallback_plan = 0;
  };
  std::vector<std::uint64_t> fuel_uids;  ///< slot -> viewpoint uid
  std::vector<FuelPair> fuel_pairs;      ///< fuel_uids.size()^2, row-major (i < j used)
  std::size_t fuel_pairs_plan = 0;       ///< plan that last read every entry of fuel_pairs
  /// Fuel's row 0 (vehicle -> viewpoint, by cands index): an uncached
  /// estimate and its plan, reused by the retries of that plan (planFuel).
  std::vector<double> fuel_row0_fallback;
  std::vector<std::size_t> fuel_row0_plan;
  std::uint64_t quantKey(const Vec3d& x) const;
  struct Skip {
    std::size_t failures = 0;
    std::size_t until_plan = 0;
    std::size_t visits = 0;  ///< arrivals while its cells stayed frontier
  };
  std::size_t dead_plans = 0;
  /// Known-cell counts per plan stamp over a sliding window.
  struct GrowthWindow {
    std::deque<std::pair<double, std::size_t>> history;  ///< (stamp, known cells)
    /// Records (stamp, known); true when the history spans `window_s` (> 0)
    /// and `known` grew by less than `growth` (relative) over it.
    bool stalled(double stamp, std::size_t known, double window_s, double growth) {
      history.emplace_back(stamp, known);
      while (history.size() > 2 && stamp - history[1].first >= window_s) history.pop_front();
      return window_s > 0.0 && stamp - history.front().first >= window_s &&
             static_cast<double>(known) < (1.0 + growth) * static_cast<double>(history.front().second);
    }
  };
  GrowthWindow stagnation_check;  ///< over stagnation_window_s (Finished)
  GrowthWindow relocate_check;    ///< over ExplorerParams::relocate_window_s
  /// This plan ranks the Bubble queue / the Greedy target with the weaker
  /// decay (relocation).
  bool relocating = false;
  /// The distance decay of this plan's ranking (Bubble, Greedy).
  double rankingLambda() const { return relocating ? p.lambda_per_m * p.relocate_lambda_factor : p.lambda_per_m; }
  /// Stamp of the first plan of the current relocation; < 0: not relocating.
  double relocating_since_s = -1.0;
  /// The current relocation's trip (a target beyond stagnation_far_target_m):
  /// the stamp (< 0: none) and A* path length of the plan that began it, and
  /// whether the vehicle has arrived at (or passed) a target since.
  double trip_since_s = -1.0;
  double trip_length_m = 0.0;
  bool trip_arrived = false;
  bool relocationTrip() const { return trip_since_s >= 0.0; }
  /// Stamp of the last plan that returned an Exploring trajectory (or of the first plan).
  double last_exploring_s = 0.0;
  // Frontier cells looked at from close range, unoccluded, in many scans but
  // still frontier (their unknown side cannot be seen: grazing surfaces,
  // gaps between obstacles): ignored from then on, or exploration would
  // never end.
  SensorModel sensor_model;
  /// Per-cell scan counts in blocks of 4 x 4 x 4 cells (one table slot per
  /// block): a cluster's sorted keys and a scan's cells are mostly in the
  /// same few blocks, so the look-ups hit the same cache lines.
  struct SeenBlock {
    std::uint16_t n[64];
  };
  CellTable<SeenBlock> seen_count;
  static map::CellKey seenBlockKey(const map::CellKey& k) { return map::CellKey(k.x >> 2, k.y >> 2, k.z >> 2); }
  static int seenBlockIndex(const map::CellKey& k) { return ((k.x & 3) << 4) | ((k.y & 3) << 2) | (k.z & 3); }
  std::uint16_t& seenCount(const map::CellKey& k) {
    return seen_count.findOrInsert(seenBlockKey(k)).n[seenBlockIndex(k)];
  }
  std::size_t dead_cells = 0;
  /// Cells that became dead since the last refreshViewpoints (a cell becomes
  /// dead once and stays dead: the count never passes the threshold twice):
  /// refreshViewpoints updates CachedViewpoint::dead from them.
  std::vector<map::CellKey> newly_dead;
  /// The cells that became Occupied, with the map epoch of the scan
  /// (viewpoint::ReuseHistory's log): map_epoch counts the scans that
  /// occupied a cell. Entries no cached viewpoint's reuse check predates
  /// are dropped in refreshViewpoints, the oldest epochs when it exceeds
  /// kOccupiedLogMax entries.
  static constexpr std::size_t kOccupiedLogMax = std::size_t{1} << 18;
  std::uint64_t map_epoch = 0;
  viewpoint::OccupiedLog occupied_log;
  bool isDead(const map::CellKey& k) const { return deadIn(seen_count.find(seenBlockKey(k)), k); }
  /// isDead given the seen-count block of k (null: none).
  bool deadIn(const SeenBlock* b, const map::CellKey& k) const {
    return b && b->n[seenBlockIndex(k)] >= p.frontier_dead_after_scans;
  }
  void observeFrontier(const PointCloud& scan);
  Vec3d search_start = Vec3d::Zero();
  std::unordered_map<std::uint64_t, Skip> skip;
  std::size_t plan_count = 0;
  std::size_t matrix_astar_left = 0;  ///< cost-matrix searches left in this plan

  double frontier_time_acc = 0.0;

  // The trajectory being flown.
  PlanResult current;
  bool has_traj = false;
  bool traj_blocked = false;
  std::vector<Vec3d> traj_samples;
  std::vector<double> traj_sample_t;
  Aabb traj_bbox;
  std::vector<map::CellKey> target_keys;
  std::uint64_t target_uid = 0;
  Vec3d target_position = Vec3d::Zero();
  /// Closest the vehicle came to target_position since the plan (needsReplan
  /// samples it): with fly_through the vehicle passes its target.
  double target_closest_m = std::numeric_limits<double>::infinity();

  Vec3d current_state_position = Vec3d::Zero();  ///< of the plan() running
  bool home_set = false;
  Vec3d home = Vec3d::Zero();
  Explorer::ScanStats scan_stats;
};

}  // namespace explorer
}  // namespace bubble
