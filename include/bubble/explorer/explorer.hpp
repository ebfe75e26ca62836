// bubble::explorer — the facade a flight stack links against.
//
// Scans and poses in, where to fly out: every addScan() updates the occupancy
// grid, the obstacle kd-tree, the frontier and the collision gate; every
// plan() runs frontier -> viewpoints -> global tour -> local trajectory and
// returns a PlanResult with a status, the tour, the path, a trajectory that
// passed the collision gate (or none) and the per-stage timing of the
// paper's Table II (Tang, Ren et al., "Bubble Explorer", IROS 2023).
//
//   bubble::explorer::ExplorerParams p;  p.box = exploration_box;
//   bubble::explorer::Explorer ex(p);
//   ex.addScan(scan);                                 // world points + sensor pose
//   if (ex.needsReplan(state, now)) {
//     auto r = ex.plan(state);                        // r.status, r.trajectory
//     if (r.hasTrajectory()) fly(r.trajectory, r.start_time_s, r.yawAt(...));
//   }
//
// Strategies (ExplorerParams::strategy), same interface:
//  - Bubble (the paper, Sec. IV-B/C/D): occlusion-free sphere viewpoints, gain
//    g(v) = r(s) exp(-lambda c(v, xi)) with c the Euclidean distance from the
//    vehicle, the n_q best in a queue, an (n_q+1)^2 matrix of A* lengths,
//    the open ATSP from the vehicle, the local trajectory to the first
//    viewpoint through the sphere corridor and the MINCO optimiser.
//  - Fuel (baseline, Zhou et al., RA-L 2021): sampled viewpoints for every
//    frontier cluster, one per cluster, a global ATSP over all clusters with
//    FUEL's time-lower-bound costs (A* length / v_max vs yaw change / yaw
//    rate, plus the velocity-direction term on the first leg); same local
//    planner.
//  - Greedy (baseline in the spirit of NBVP/GBP): the single sampled
//    viewpoint of highest coverage * exp(-lambda c); same local planner.
//
// Receding horizon (Sec. IV-D): when the target is farther along the path
// than horizon_m, the trajectory ends at rest at the path point at the
// horizon; needsReplan() then asks for a new plan before the end is reached.
//
// Threading: not thread-safe; call everything from one thread. The
// references returned by the read-only accessors stay valid until the next
// non-const call.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "bubble/core/sensor_model.hpp"
#include "bubble/core/timing.hpp"
#include "bubble/core/types.hpp"
#include "bubble/frontier/frontier_extractor.hpp"
#include "bubble/kdtree/ikd_tree.hpp"
#include "bubble/map/occupancy_grid.hpp"
#include "bubble/trajectory/corridor_optimizer.hpp"
#include "bubble/trajectory/polynomial_trajectory.hpp"
#include "bubble/trajectory/sphere_corridor.hpp"
#include "bubble/viewpoint/sampling_viewpoint_generator.hpp"
#include "bubble/viewpoint/sphere_viewpoint_generator.hpp"
#include "bubble/viewpoint/viewpoint.hpp"

namespace bubble {
namespace explorer {

enum class Strategy { Bubble, Fuel, Greedy };
const char* toString(Strategy s);

/// Weight w(v) of the Bubble strategy's gain g(v) = w(v) exp(-lambda c(v, xi)),
/// which picks the n_q viewpoints of the queue.
enum class BubbleGain {
  SphereRadius,  ///< w = r(s), the radius of the viewpoint's sphere (the paper, Sec. IV-C)
  Coverage,      ///< w = the frontier cells the viewpoint covers (FUEL's / NBV's measure)
  RadiusTimesCoverage,  ///< w = r(s) * coverage
};
const char* toString(BubbleGain g);
/// "bubble" / "fuel" / "greedy" -> Strategy; throws InvalidArgument otherwise.
Strategy strategyFromString(const std::string& name);

struct ExplorerParams {
  /// Exploration box [m] (finite, non-empty). Frontiers outside it are ignored.
  Aabb box;
  /// Occupancy cell edge [m]. (0, 1].
  double map_resolution_m = 0.1;
  /// LiDAR rays are integrated up to this range [m]; defaults to the
  /// sensor's max range when <= 0.
  double map_max_range_m = 0.0;
  /// Free space is cleared only this far along each ray [m]; hits farther
  /// away (up to map_max_range_m) still mark their cell occupied. A LiDAR's
  /// far rays are sparse, so the far free space they clear is thin and
  /// fragmented into frontier the planner cannot use, while it costs most of
  /// the ray casting (see docs/benchmarks.md, map). 0 = map_max_range_m.
  /// >= 0.
  double map_free_space_range_m = 10.0;
  /// Vehicle collision sphere radius [m]. (0, 2].
  double vehicle_radius_m = 0.3;
  /// Extra clearance the global paths keep beyond the vehicle radius [m]
  /// (A* inflation = vehicle_radius_m + safety_margin_m). [0, 1]. With 0.1
  /// a 1 m doorway leaves a 0.2 m wide lane of path cells; 0.15 closes it.
  double safety_margin_m = 0.1;
  /// Sensor FoV used to pick viewpoints and yaws.
  SensorModelParams sensor = SensorModelParams::livoxAvia();
  /// Range within which a viewpoint counts a frontier cell as covered [m]
  /// (capped by the sensor range): far cells are seen too sparsely by a
  /// LiDAR to become known (FUEL evaluates coverage over a short range too). > 0.
  double viewpoint_range_m = 10.0;
  /// Kinodynamic limits of the local trajectory. The paper flies at 2.5 m/s.
  double v_max_mps = 2.5;    ///< (0, 20]
  double a_max_mps2 = 2.0;   ///< (0, 20]
  double yaw_rate_max_rps = 1.5;  ///< yaw reference rate limit. (0, 10]
  /// Gain decay lambda of g(v) = r(s) exp(-lambda c(v, xi)) [1/m]. [0, 10].
  double lambda_per_m = 0.15;
  /// What the Bubble queue ranks viewpoints by (w of the gain above). The
  /// default weights the paper's sphere radius by the viewpoint's coverage:
  /// the radius alone picks big spheres that see little (11-33 frontier
  /// cells) next to the vehicle. Measured closed loop, AVIA, 300 s, seeds
  /// 1 / 2 (docs/benchmarks.md, explorer): coverage Building 36.0 / 36.4%
  /// (radius alone 27.2 / 31.2%, coverage alone 26.8 / 30.8%), Forest
  /// 37.5 / 29.4% (15.0 / 34.7%, 20.5 / 16.9%).
  BubbleGain bubble_gain = BubbleGain::RadiusTimesCoverage;
  /// Bubble: weight of the unknown space around a viewpoint's cluster, w *=
  /// 1 + bubble_unknown_weight * u, with u the unknown share of a 0.3 m
  /// lattice in the 1.5 m ball around the cluster centroid (inside the box):
  /// a doorway to an unseen room over a strip beside a seen wall. 0 = off
  /// (the default). [0, 100]. Measured (1,200 s, AVIA, docs/benchmarks.md,
  /// "Session 16 (lead)"): 8 gives Building 65.1% mean over seeds 1-4
  /// (61.1% off), but Forest reaches 98% 7-10% later (seed 1, AVIA and
  /// MID360): a setting for indoor scenes with rooms, off by default.
  double bubble_unknown_weight = 0.0;
  /// Bubble tour costs in time, as FUEL's (eq. 3-4, Zhou et al. 2021):
  /// max(A* length / v_max, |yaw change| / yaw_rate_max), plus on the first
  /// leg fuel_w_consistency x the angle between the velocity and the
  /// direction to the viewpoint. false: the A* length (the paper's c).
  /// On by default: with a narrow forward FoV (AVIA, 70 deg) the yaw turns
  /// between close viewpoints cost more time than the flight. Measured 300 s,
  /// AVIA, coverage-weighted gain (docs/benchmarks.md, explorer): Forest
  /// 53.4 / 18.9 / 42.5 / 48.7 / 27.4% (5 runs, seeds 1-3, mean 38.2%) vs
  /// 37.5 / 29.4 / 20.0% without (mean 29.0%); Building 34.6 / 37.7 / 37.4 /
  /// 34.9% vs 36.0 / 36.4% (no difference). Single runs differ by +-10 points.
  bool bubble_time_cost = true;
  /// Size n_q of the viewpoint queue of the Bubble strategy. [1, 64].
  /// The tour over n_q + 1 nodes is exact (Held-Karp) for n_q + 1 <= 10, else
  /// the LK heuristic with AtspParams::replanning() (optimal on 200 of 200
  /// random open tours at n = 13, 4x faster than Held-Karp there).
  std::size_t n_q = 12;
  /// Receding planning horizon along the path [m] (paper: 15 m). > 0.
  double horizon_m = 15.0;
  /// When the vehicle's sphere at a viewpoint would reach unknown space
  /// (other than on the side it faces), the trajectory stops up to this far
  /// back along the path, where it does not [m]. 0 = never. [0, 5].
  double arrival_backoff_max_m = 1.0;
  /// Fly through the tour instead of stopping at each viewpoint: the path to
  /// tour[0] continues along the tour, through the next viewpoints (legs
  /// that are straight and known free), until it is horizon_m long; the yaw
  /// turns to each viewpoint's yaw while passing it. The trajectory still
  /// ends at rest (at the last viewpoint or the horizon point), so a failed
  /// replan never leaves the vehicle without a safe stop. false: the
  /// trajectory ends at tour[0] (the vehicle stops at every viewpoint).
  /// Off by default: on Forest and Building (300 s, 3 runs each way) it
  /// changed neither the mean speed (1.18 vs 1.19 m/s) nor the coverage
  /// (20.9% vs 21.2% mean): the plans are re-made every second and most
  /// tours' next leg fails the known-space test, so the trajectories stay
  /// short either way (docs/benchmarks.md, explorer).
  bool fly_through = false;
  Strategy strategy = Strategy::Bubble;
  /// Seeds every random choice (viewpoint sampling, ATSP).
  std::uint64_t seed = 1;

  /// Viewpoint generators. Their `sensor`, `min_clearance_m` and `seed` are
  /// overwritten from the fields above (sensor with viewpoint_range_m,
  /// vehicle_radius_m + safety_margin_m + a cell, seed).
  viewpoint::SphereViewpointParams sphere;
  viewpoint::SamplingViewpointParams sampling;
  /// Frontier clustering; `box` is overwritten by `box` above. The
  /// explorer's default drops the pieces a block border cuts below
  /// min_cluster_size (keep_border_pieces = false): keeping them gave 1.5x
  /// the clusters at its 10 m free range (1351 vs 887 on a Forest scan
  /// sequence, 580 vs 116 under 50 cells; docs/benchmarks.md, frontier),
  /// each a viewpoint search, for 0.6-0.9% of the frontier cells (the
  /// closed-loop effect of either setting is not measured).
  frontier::FrontierParams frontier = [] {
    frontier::FrontierParams f;
    f.keep_border_pieces = false;
    return f;
  }();
  /// Corridor and optimiser; horizon, radius and limits are overwritten from
  /// the fields above.
  trajectory::SphereCorridorParams corridor;
  trajectory::CorridorOptimizerParams optimizer;

  /// Weight w of the A* heuristic (f = g + w h) of every path search:
  /// paths are at most w times the shortest (in practice ~1% longer, see
  /// docs/benchmarks.md, A*) for a fraction of the expansions. [1, 10].
  double astar_heuristic_weight = 1.5;
  /// A* node budget for a path the vehicle will fly (vehicle -> target). >= 1.
  std::size_t astar_max_expansions = 400000;
  /// A* node budget for one cost-matrix entry (searched optimistically:
  /// unknown space counts as free, only the flown path must be known free);
  /// over budget the entry is estimated as `cost_fallback_factor` x
  /// Euclidean. >= 1.
  std::size_t matrix_astar_max_expansions = 2500;
  double cost_fallback_factor = 1.5;  ///< >= 1
  /// At most this many cost-matrix A* searches per plan (>= 1): the entries
  /// beyond it get the fallback estimate for this plan only (not cached), and
  /// are searched in later plans. Bounds the planning time of the Fuel
  /// strategy, whose all-cluster matrix otherwise needs thousands of searches
  /// per plan when clusters appear; the Bubble matrix needs at most
  /// (n_q + 1) n_q / 2.
  std::size_t matrix_astar_calls_per_plan = 300;
  /// Cost-matrix entries are cached between plans under the end points
  /// quantised to this size [m] (> 0) and reused for this many plans
  /// (Fuel: reused while they are read at least once per this many plans,
  /// never recomputed, as FUEL updates its matrix only for new clusters).
  double cost_cache_quantum_m = 0.5;
  std::size_t cost_cache_max_age_plans = 30;
  /// ATSP wall-clock budget per plan [s]. > 0.
  double tsp_time_limit_s = 0.05;

  /// FUEL's cost terms (Zhou et al. 2021, eq. 3-4): weight of the yaw
  /// term and of the velocity-direction term on the first leg. >= 0.
  double fuel_w_consistency = 1.5;

  /// Replanning (Sec. IV-D): replan when the remaining flight time of the
  /// current trajectory drops below this [s] (receding horizon). >= 0.
  double replan_remaining_s = 1.0;
  /// Replan when fewer than this share of the target viewpoint's covered
  /// cells is still frontier (the target was seen on the way). [0, 1].
  double replan_target_covered_fraction = 0.3;
  /// Keep the current target on replans while it is still queued and not
  /// yet covered (the tour after it is re-solved).
  bool keep_target = true;
  /// A viewpoint the vehicle could not reach is skipped for this many plans
  /// (doubled on every further failure, capped at 64x). >= 0.
  std::size_t unreachable_skip_plans = 4;

  /// A frontier cell that was in the sensor's FoV, within
  /// frontier_dead_range_m and unoccluded, in this many scans and is still
  /// frontier is ignored (its unknown side cannot be observed: grazing
  /// surfaces, slits). 0 = never. [0, 60000].
  std::size_t frontier_dead_after_scans = 3;
  double frontier_dead_range_m = 4.0;  ///< > 0
  /// What must be in view and unoccluded for a scan to count: false (the
  /// default) the frontier cell; true its unknown side (the unknown face
  /// neighbour the ray through the cell enters next). Seen through a doorway
  /// at an angle, the frontier at the edge of the lit wedge is in plain view
  /// while the room behind it is hidden by the door jamb: with false such
  /// cells die as the vehicle flies past. true keeps them, but also keeps the
  /// shadow edges behind every trunk: Forest seed 1 reached 98% at 923 s
  /// (AVIA) and 692 s (MID360) against 747 s and 659 s; Building seed 1
  /// 63.3% at 1,200 s (64.0%), without a limit Finished at 85.7% (88.3%)
  /// (docs/benchmarks.md, explorer, "Session 17 (lead)").
  bool frontier_dead_unknown_side = false;

  /// Finished also when the number of known cells grew by less than
  /// stagnation_growth (relative, >= 0) over the last stagnation_window_s of
  /// plan stamps: the frontier left is not being resolved. 0 = off; < 0 =
  /// automatic: max(40 s, the time to fly the box diagonal twice at v_max) —
  /// long enough to cross the map to a far frontier (a fixed 40 s ended a
  /// Forest run at 22% while it crossed explored space; a fixed 120 s added
  /// a two-minute tail to the small Pillars scene). Not when no plan found a
  /// trajectory over the whole window (the vehicle hovered, stuck): that
  /// returns NoReachableFrontier, and planning goes on.
  double stagnation_window_s = -1.0;
  double stagnation_growth = 0.002;
  /// ... except while the vehicle crosses explored space to a frontier: when
  /// the plan's target lies more than stagnation_far_target_m along the A*
  /// path, the plan flies there (PlanStats::crossing) and Finished waits for
  /// the map to stop growing with a target nearer than that. Relocation
  /// (below) picks such far targets once the map stalls, and the window can
  /// be shorter than the trip: Building runs ended "Finished" at 56 % and
  /// 64 % of the building while flying to unexplored rooms. A target that
  /// gains nothing when reached is skipped (at most twice), so this ends.
  /// 0 = off (Finished on stagnation wherever the target is); >= 0. Nor is
  /// it Finished while relocation (below) is younger than the stagnation
  /// window and has chosen a target beyond this distance: a Building run
  /// ended 3 m before the target relocation had flown it 37 m toward, 20 s
  /// after relocation began. Nor, after that, while such a trip has not
  /// arrived at (or passed) a target, until it could have been flown at a
  /// quarter of v_max: stamp - trip start < stagnation window + 4 * (path
  /// length at the trip's start) / v_max_mps (a Building run ended 7 m short
  /// of a 56 m trip whose target had come nearer than this distance).
  double stagnation_far_target_m = 10.0;
  /// Bubble and Greedy (both rank targets by gain * exp(-lambda_per_m * d);
  /// Greedy since session 15, Fuel never): when the known cells grew by
  /// less than stagnation_growth over the last relocate_window_s of plan
  /// stamps, the queue's distance decay is lambda_per_m *
  /// relocate_lambda_factor until the map grows again: the
  /// vehicle leaves the leftovers around it (slivers that barely resolve)
  /// for the best viewpoints anywhere, e.g. an unseen corner of the map 50 m
  /// away (exp(-0.15 * 50) = 5e-4 kept that out of the queue). Without it a
  /// Forest/MID360 run wandered 125 s among leftovers until the stagnation
  /// rule ended it at 97.7 %, with a 600 m^3 corner never entered.
  /// relocate_window_s: 0 = off, else [1, 10^4] (and, to act before the
  /// stagnation rule, below stagnation_window_s); 30 s made the Pillars
  /// runs 5 % slower (relocating in their last leftovers), 40 s left them
  /// unchanged. relocate_lambda_factor: [0, 1].
  double relocate_window_s = 40.0;
  double relocate_lambda_factor = 0.1;
  /// Bubble, while relocating: the weight of the unknown space around a
  /// viewpoint's cluster (as bubble_unknown_weight, which applies when it is
  /// larger). Once the map stalls, the doorway of an unseen room outranks
  /// the leftovers beside furniture in rooms already seen, which the weak
  /// decay alone ranks by r * coverage (a Building run ended Finished at
  /// 76% among them, docs/benchmarks.md "Session 16 (lead)"). 0 = off.
  /// [0, 100]. The default 8, measured against 0 (docs/benchmarks.md,
  /// "Session 17 (lead)"): that Building run Finished at 88.3% (2,613 s);
  /// at 1,200 s Building's mean over seeds 1-4 61.4% (61.1%); on Forest,
  /// seeds 1-4, AVIA and MID360, 98% as soon or sooner (742 / 982 / 733 s
  /// AVIA s2-s4 against 742 / 992 / 733 s; MID360 929 / 598 / 846 s against
  /// 940 / 598 / 909 s; seed 1 the same flights).
  double relocate_unknown_weight = 8.0;
  /// Bubble: weight of the unknown depth behind a viewpoint's frontier,
  /// w *= 1 + bubble_depth_weight * d, with d in [0, 1] the mean, over up to
  /// 32 of the cells it covers, of the unknown cells beyond the cell along
  /// the ray from the viewpoint (until an occupied cell, the box or 4 m),
  /// as a length over the 4 m. A doorway to an unseen room scores near 1; a
  /// leftover beside a seen wall near 0, because the wall's surface is
  /// known and stops the ray (the unknown share above counts the wall's
  /// never-seen inside too). Combines with the unknown weight by product.
  /// 0 = off (the default). [0, 100]. Measured with 8 (1,200 s, AVIA unless
  /// named; docs/benchmarks.md, explorer, "Session 17 (lead)"): Building
  /// seeds 1-4 66.8 / 61.1 / 65.7 / 64.3%, mean 64.5% (61.4% off); Forest
  /// seed 1 98% at 691 s (747 s off), MID360 at 732 s (659 s off). Session
  /// 18, Forest seeds 1-4: AVIA 98% sooner on 4 of 4 (-12%), MID360 later on
  /// 2 of 3 (and on Pillars): a setting for narrow-FoV sensors, off by default.
  double bubble_depth_weight = 0.0;
  /// The same weight while relocating (the larger of the two applies).
  /// 0 = off (the default). [0, 100].
  double relocate_depth_weight = 0.0;

  /// When Finished, fly back to the position of the first plan().
  bool return_home = false;

  /// Throws InvalidArgument naming the field ("ExplorerParams.v_max_mps").
  void validate() const;
};

enum class PlanStatus {
  Exploring,            ///< trajectory to the next viewpoint (or the horizon point)
  Finished,             ///< no frontier left in the box (trajectory home if return_home)
  /// Frontiers exist but no viewpoint can be reached now. As for Failed:
  /// without a trajectory and the vehicle moving, the current one still
  /// holds (keep flying it); with one, a brake to rest.
  NoReachableFrontier,
  /// The vehicle is inside / too close to an obstacle. May carry an escape
  /// trajectory to the nearest clear point (stats.escape); fly it.
  StartBlocked,
  OutsideBox,           ///< the vehicle is outside the exploration box
  InvalidState,         ///< the vehicle state holds NaN/Inf
  /// A target was found but no safe trajectory to it. Without a trajectory
  /// and the vehicle moving: the current one (lastPlan()) still holds (not
  /// blocked, passes the gate), keep flying it. With one: a braking
  /// trajectory to rest (checked like any other), because the current one
  /// is blocked (or the vehicle left it); or, slow, a turn in place.
  Failed,
};
const char* toString(PlanStatus s);

/// Counters of one plan() (for logs and tests).
struct PlanStats {
  std::size_t clusters = 0;
  std::size_t viewpoints = 0;          ///< candidates the strategy chose from
  std::size_t queue_size = 0;          ///< viewpoints in the ATSP (n_q for Bubble)
  std::size_t astar_calls = 0;         ///< A* searches run
  std::size_t straight_line_costs = 0; ///< entries settled by the straight-line shortcut
  std::size_t cached_costs = 0;        ///< entries reused from earlier plans
  std::size_t unreachable = 0;         ///< candidates dropped as unreachable
  std::size_t trajectory_attempts = 0; ///< seeds tried through corridor, optimiser and checks
  /// Targets tried: one whose trajectory fails is skipped and the strategy
  /// asked again (up to 3 per plan); 1 = the queue and tour are the first
  /// the strategy made.
  std::size_t targets_tried = 0;
  /// Attempts rejected before the optimiser: a sensor blind below (MID360)
  /// whose seed path goes over ground it has not seen (see planTrajectory).
  std::size_t seed_below_rejections = 0;
  double path_length_m = 0.0;          ///< A* path to the target
  std::size_t passed_viewpoints = 0;   ///< tour viewpoints after tour[0] on the path (fly_through)
  bool horizon_cut = false;            ///< the trajectory ends at the horizon, not the target
  /// The path to the target reaches space the vehicle may not enter yet:
  /// the trajectory ends before it, on the known part of the path.
  bool known_prefix = false;
  /// No trajectory to any target passed the checks; the vehicle (slow)
  /// turns in place to face the first target's path (the trajectory holds
  /// the position, the yaw turns). Status Exploring.
  bool turn_in_place = false;
  /// The map stopped growing over the stagnation window, but the target is
  /// farther than ExplorerParams::stagnation_far_target_m along the path:
  /// the vehicle crosses explored space to it (Exploring, not Finished).
  bool crossing = false;
  /// The plan carries a brake to rest (Failed / NoReachableFrontier) of a
  /// sensor blind below (MID360) descending over cells it has not seen: it
  /// stops at the start's height and sinks on the way by no more than
  /// braking the vertical speed requires (vz^2 / a_max + 2 cm), the one
  /// exception to "no lower than the start over unseen cells".
  bool level_brake = false;
  /// Status StartBlocked with a trajectory: the vehicle sphere overlapped
  /// occupied cells (or no traversable cell was near), and the trajectory
  /// flies it slowly to the nearest clear point, never closer to an obstacle
  /// than it was (checked on the explorer's own map, not by the gate).
  bool escape = false;
  /// Bubble, Greedy: the map grew too little over
  /// ExplorerParams::relocate_window_s; the queue (Greedy: its target) was
  /// ranked with the weaker distance decay.
  bool relocating = false;
};

struct PlanResult {
  PlanStatus status = PlanStatus::Failed;
  /// The candidates the tour was solved over, in descending gain order
  /// (Bubble: the n_q queue; Fuel: one viewpoint per cluster; Greedy: one).
  std::vector<viewpoint::Viewpoint> queue;
  std::vector<double> queue_gains;  ///< same order as queue
  /// Viewpoints in visiting order (tour[0] is the current target); a
  /// permutation of `queue` for Bubble and Fuel.
  std::vector<viewpoint::Viewpoint> tour;
  /// Collision-free path vehicle -> tour[0] (shortened A*), continued
  /// through stats.passed_viewpoints further tour viewpoints (fly_through).
  std::vector<Vec3d> path;
  /// The corridor the trajectory was optimised in.
  trajectory::Corridor corridor;
  /// The trajectory, t = 0 at start_time_s; empty unless hasTrajectory().
  /// Passed the FCL gate and the known-free check when non-empty, except an
  /// escape (stats.escape), whose start overlaps occupied cells: its samples
  /// stay in free cells and never come closer to the nearest occupied cell
  /// than the start. Whatever the status, a non-empty trajectory is the
  /// reference to fly from now on.
  trajectory::Trajectory trajectory;
  double start_time_s = 0.0;
  /// Yaw reference sampled every yaw_dt_s from t = 0 (rate-limited).
  std::vector<double> yaw_rad;
  double yaw_dt_s = 0.05;
  /// End of the trajectory (target, or the horizon point).
  Vec3d goal = Vec3d::Zero();
  /// frontier, viewpoints, cost_matrix, tsp, trajectory, total [s].
  StageTimings timings;
  PlanStats stats;
  /// Why, for statuses other than Exploring (empty otherwise).
  std::string message;

  bool hasTrajectory() const { return !trajectory.empty(); }
  /// Yaw reference and its rate at trajectory time t (clamped).
  double yawAt(double t) const;
  double yawRateAt(double t) const;
  /// How long the reference lasts: the trajectory, plus the time to turn to
  /// the target yaw at rest [s].
  double referenceDuration() const;
};

class Explorer {
 public:
  /// Validates params (throws InvalidArgument).
  explicit Explorer(const ExplorerParams& params);
  ~Explorer();
  Explorer(Explorer&&) noexcept;
  Explorer& operator=(Explorer&&) noexcept;
  Explorer(const Explorer&) = delete;
  Explorer& operator=(const Explorer&) = delete;

  const ExplorerParams& params() const;

  /// Integrates a scan (world points, sensor pose, stamp): grid ray casting,
  /// kd-tree insert of newly occupied / removal of newly freed cells,
  /// incremental frontier update, collision gate update. NaN/Inf points are
  /// dropped (counted in scanStats()); an empty scan still clears nothing and
  /// is fine; a scan with a non-finite or out-of-range sensor pose is
  /// rejected as a whole (counted, returns false). Never throws for bad data.
  bool addScan(const PointCloud& scan);

  /// Plans from `state` (its stamp is the start time of the trajectory).
  PlanResult plan(const VehicleState& state);

  /// The paper's replanning triggers (Sec. IV-D): no current trajectory; the
  /// current trajectory meets obstacles sensed since it was planned (inflated
  /// grid check and the FCL gate); its target viewpoint was covered or its
  /// cluster disappeared; or less than replan_remaining_s of it is left.
  bool needsReplan(const VehicleState& state, double t_s);

  /// Forgets the current trajectory (the next needsReplan() is true).
  void resetTrajectory();

  // ---- read-only views (for visualisation and tests) ----------------------
  const map::OccupancyGrid& grid() const;
  const kdtree::IkdTree<Vec3f>& obstacles() const;
  const std::vector<frontier::FrontierCluster>& clusters() const;
  /// Candidate viewpoints of the last plan() (all clusters).
  const std::vector<viewpoint::Viewpoint>& viewpoints() const;
  /// Occlusion-free spheres of those viewpoints (centre, radius).
  std::vector<trajectory::Sphere> spheres() const;
  /// Tour and trajectory of the last successful plan().
  const PlanResult& lastPlan() const;
  /// True when the known grid says the cell centre is Free or Occupied.
  bool isKnown(const Vec3d& p) const;
  /// True when the cell holding `p` was declared unobservable frontier
  /// (ExplorerParams::frontier_dead_after_scans): the planner ignores it.
  /// False for non-finite points and when the rule is off.
  bool isUnobservableFrontier(const Vec3d& p) const;

  struct ScanStats {
    std::size_t scans = 0;
    std::size_t rejected_scans = 0;
    std::size_t points_dropped_nonfinite = 0;
    std::size_t points_integrated = 0;
  };
  const ScanStats& scanStats() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace explorer
}  // namespace bubble
