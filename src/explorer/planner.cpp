// bubble::explorer — plan(): viewpoint cache, the three strategies, the
// local planner and its checks.
#include <algorithm>
#include <functional>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numeric>
#include <string>
#include <unordered_set>

#include <Eigen/LU>

#include "bubble/core/error.hpp"
#include "explorer_impl.hpp"

namespace bubble {
namespace explorer {

namespace {
constexpr double kInf = std::numeric_limits<double>::infinity();
// Node budget of the A* legs of fly_through (a 26-connected search of a few
// metres round a trunk settles in a few thousand).
constexpr std::size_t kLegExpansions = 20000;
// How long before its sphere touches an unknown cell near the end the
// sensor must have had that cell in view (trajectoryKnownFree): a scan
// (0.1 s) to see it, a plan to react, and the braking of a vehicle that is
// slowing down to its viewpoint (1 m/s at 2 m/s^2 stops in 0.5 s).
constexpr double kLookLead_s = 0.5;

double wrapAngle(double a) { return std::remainder(a, 2.0 * M_PI); }

bool pathOk(map::PathStatus s) { return s == map::PathStatus::Success; }

/// The quintic from state (p0, v0, a0) to rest at p1 in T seconds: one piece
/// of the same degree as the optimiser's (minimum-jerk boundary problem).
trajectory::Trajectory quinticToRest(const Vec3d& p0, const Vec3d& v0, const Vec3d& a0, const Vec3d& p1, double T) {
  trajectory::Trajectory::Coefficients c = trajectory::Trajectory::Coefficients::Zero();
  c.col(0) = p0;
  c.col(1) = v0;
  c.col(2) = 0.5 * a0;
  Eigen::Matrix3d m;
  m << std::pow(T, 3), std::pow(T, 4), std::pow(T, 5),  //
      3.0 * T * T, 4.0 * std::pow(T, 3), 5.0 * std::pow(T, 4),  //
      6.0 * T, 12.0 * T * T, 20.0 * std::pow(T, 3);
  Eigen::Matrix3d rhs;  // rows: position, velocity, acceleration at T; columns: axes
  rhs.row(0) = (p1 - p0 - v0 * T - 0.5 * a0 * T * T).transpose();
  rhs.row(1) = (-v0 - a0 * T).transpose();
  rhs.row(2) = (-a0).transpose();
  const Eigen::Matrix3d x = m.partialPivLu().solve(rhs);
  for (int k = 0; k < 3; ++k) c.col(3 + k) = x.row(k).transpose();
  return trajectory::Trajectory({T}, {c});
}

/// Coefficients of p(t + h) for p with coefficients c (powers of t).
trajectory::Trajectory::Coefficients shifted(const trajectory::Trajectory::Coefficients& c, double h) {
  trajectory::Trajectory::Coefficients out = trajectory::Trajectory::Coefficients::Zero();
  const int n = static_cast<int>(c.cols());
  for (int k = 0; k < n; ++k) {
    double binom = 1.0;  // C(k, j), j from 0
    for (int j = 0; j <= k; ++j) {
      out.col(j) += c.col(k) * (binom * std::pow(h, k - j));
      binom = binom * (k - j) / (j + 1);
    }
  }
  return out;
}

/// A stop that keeps the height: horizontally quinticToRest over T to
/// p0 + v0_h T / 2; vertically a quintic over Tz (< T) back to p0's height at
/// rest, then holding it (two pieces).
trajectory::Trajectory levelStop(const Vec3d& p0, const Vec3d& v0, const Vec3d& a0, double T, double Tz) {
  const Vec3d vh(v0.x(), v0.y(), 0.0), ah(a0.x(), a0.y(), 0.0);
  const auto hor = quinticToRest(p0, vh, ah, p0 + vh * (0.5 * T), T).coefficients()[0];
  const auto ver = quinticToRest(p0, Vec3d(0.0, 0.0, v0.z()), Vec3d(0.0, 0.0, a0.z()), p0, Tz).coefficients()[0];
  trajectory::Trajectory::Coefficients c1 = hor, c2 = shifted(hor, Tz);
  c1.row(2) = ver.row(2);
  c2.row(2).setZero();
  c2(2, 0) = p0.z();
  return trajectory::Trajectory({Tz, T - Tz}, {c1, c2});
}
}  // namespace

// ---------------------------------------------------------------- plan()

PlanResult Explorer::Impl::plan(const VehicleState& state) {
  Stopwatch total;
  PlanResult r;
  ++plan_count;
  matrix_astar_left = p.matrix_astar_calls_per_plan;
  r.start_time_s = state.stamp_s;
  r.timings.add("frontier", frontier_time_acc);
  frontier_time_acc = 0.0;
  bool keep_current = false;  // a failed plan while the current trajectory still holds
  const auto finish = [&](PlanStatus st, std::string msg) {
    r.status = st;
    r.message = std::move(msg);
    for (const char* n : {"viewpoints", "cost_matrix", "tsp", "trajectory"})
      if (!r.timings.has(n)) r.timings.add(n, 0.0);
    r.timings.add("total", total.elapsedSeconds() + r.timings.get("frontier"));
    if (!keep_current && (r.hasTrajectory() || st != PlanStatus::Exploring)) adoptTrajectory(r);
    if (st == PlanStatus::Exploring && r.hasTrajectory()) last_exploring_s = state.stamp_s;
    return r;
  };
  // Nothing new to fly (no viewpoint reachable, or no safe trajectory to
  // one): a moving vehicle whose trajectory still holds (the new obstacles
  // do not touch it, it passes the gate) flies on along it — stopping on
  // every such plan would cost more than the plan could gain; otherwise it
  // brakes to rest. None: at rest, or no brake passed the checks.
  enum class Hold { Kept, Braked, None };
  const auto keepOrBrake = [&]() {
    r.trajectory = trajectory::Trajectory();
    if (state.velocity.norm() < 0.2) return Hold::None;
    if (currentTrajectoryHolds(state)) {
      keep_current = true;
      return Hold::Kept;
    }
    return brakeTrajectory(state, r) ? Hold::Braked : Hold::None;
  };
  // No viewpoint can be reached now: the same rule (until session 9 the
  // explorer dropped the trajectory while the vehicle flew on along it,
  // unmonitored).
  const auto unreachable = [&](std::string msg) {
    const Hold h = keepOrBrake();
    if (h == Hold::Kept) msg += "; the current trajectory still holds";
    if (h == Hold::Braked) msg += "; braking to rest";
    return finish(PlanStatus::NoReachableFrontier, std::move(msg));
  };

  if (!state.isFinite()) return finish(PlanStatus::InvalidState, "vehicle state holds NaN/Inf");
  if (!p.box.inflated(p.map_resolution_m).contains(state.position))
    return finish(PlanStatus::OutsideBox, "vehicle outside the exploration box");
  if (!home_set) {
    home_set = true;
    home = state.position;
    last_exploring_s = state.stamp_s;
  }
  // Blocked start: the vehicle sphere overlaps occupied cells (cells sensed
  // since the trajectory was planned, or tracking error), or no traversable
  // cell is near. Without a way out every later plan would fail the same
  // way and the vehicle would hover there (a Forest/MID360 run hovered for
  // 455 s): an escape trajectory to the nearest clear point, which never
  // brings the vehicle closer to an obstacle than it is now.
  current_state_position = state.position;
  const bool in_obstacle = grid.isOccupied(state.position) || gate.inCollision(state.position);
  if (in_obstacle || !searchStart(state.position, search_start)) {
    const char* why = in_obstacle ? "vehicle inside an obstacle" : "no traversable cell near the vehicle";
    if (escapeTrajectory(state, r))
      return finish(PlanStatus::StartBlocked, std::string(why) + "; escape trajectory to the nearest clear point");
    return finish(PlanStatus::StartBlocked, why);
  }
  // Arrived at the previous target but its cells are still frontier (seen
  // at grazing angles, or unobservable): do not fly there again at once, and
  // never after the second visit.
  // With fly_through the vehicle passes its target: a closest approach
  // within 1 m counts (needsReplan samples it; the smooth trajectory cuts
  // the corner at the viewpoint by up to about half a metre).
  const bool arrived = !current.stats.horizon_cut && !current.stats.known_prefix &&
                       current.stats.passed_viewpoints == 0 &&
                       (state.position - current.goal).norm() < 0.5;
  const bool passed = current.stats.passed_viewpoints > 0 &&
                      std::min(target_closest_m, (state.position - target_position).norm()) < 1.0;
  if (target_uid != 0 && has_traj && !current.tour.empty() && (arrived || passed)) {
    Skip& sk = skip[target_uid];
    ++sk.visits;
    sk.until_plan = sk.visits >= 2 ? std::numeric_limits<std::size_t>::max()
                                   : plan_count + 1 + p.unreachable_skip_plans;
    if (relocationTrip()) trip_arrived = true;
  }

  {
    ScopedStageTimer t(r.timings, "viewpoints");
    refreshViewpoints();
  }
  r.stats.clusters = fe.clusters().size();
  // Safety net for termination: the map has stopped growing for a while
  // (whatever frontier is left is not being resolved by flying to it).
  const bool stagnant =
      stagnation_check.stalled(state.stamp_s, grid.knownCellCount(), stagnation_window_s, p.stagnation_growth);
  // Relocation (Bubble, Greedy: both rank by a distance decay): too little
  // growth over the shorter window. Until session 15 Bubble only; greedy
  // runs on Forest/MID360 then turned in place toward targets over unseen
  // ground until the stagnation rule ended them at 25-68 %.
  relocating = p.strategy != Strategy::Fuel && p.relocate_window_s > 0.0 &&
               relocate_check.stalled(state.stamp_s, grid.knownCellCount(), p.relocate_window_s, p.stagnation_growth);
  r.stats.relocating = relocating;
  if (!relocating) {
    relocating_since_s = -1.0;
    trip_since_s = -1.0;
  } else if (relocating_since_s < 0.0) {
    relocating_since_s = state.stamp_s;
  }
  pass_yaws.clear();
  // Stagnant because no plan found a safe trajectory over the whole window
  // (the vehicle hovered): that is not the end of the exploration.
  if (stagnant && !fe.clusters().empty() && state.stamp_s - last_exploring_s >= stagnation_window_s)
    return unreachable(
                  "stuck: no safe trajectory to any viewpoint since t = " + std::to_string(last_exploring_s) + " s");
  const auto finishExploration = [&](const char* why) {
    if (p.return_home && (state.position - home).norm() > 0.5) {
      StartPath sp = pathFromStart(home, true, r.stats);
      if (pathOk(sp.status)) {
        r.path = sp.path;
        ScopedStageTimer t(r.timings, "trajectory");
        planTrajectory(state, sp.path, state.yaw_rad, false, r);
      }
    }
    return finish(PlanStatus::Finished, why);
  };
  if (fe.clusters().empty()) return finishExploration("no frontier left in the box");
  // Stagnant: Finished, unless relocation is still young and has sent the
  // vehicle on a trip (a target beyond stagnation_far_target_m: a Building
  // run ended 3 m before the target relocation had flown it 37 m toward,
  // 20 s after relocation began), or the plan below crosses to a far target.
  // A trip that has not arrived yet also holds the end off until it could
  // have been flown at a quarter of v_max (Building/AVIA seed 4 with
  // bubble_depth_weight=8 ended 7 m short of a 56 m trip, one window after
  // relocation began: the target had come nearer than the far threshold).
  const bool trip_flying =
      relocationTrip() && !trip_arrived &&
      state.stamp_s - trip_since_s < stagnation_window_s + 4.0 * trip_length_m / p.v_max_mps;
  const bool relocation_young =
      relocating && relocationTrip() &&
      (state.stamp_s - relocating_since_s < stagnation_window_s || trip_flying);
  const bool stagnant_end = stagnant && !relocation_young;
  const bool cross_if_far = stagnant_end && p.stagnation_far_target_m > 0.0;
  if (stagnant_end && !cross_if_far) return finishExploration("the map stopped growing");
  std::size_t live = 0;
  for (const auto& cv : cands) {
    auto it = skip.find(cv.uid);
    live += (it == skip.end() || it->second.until_plan != std::numeric_limits<std::size_t>::max()) ? 1 : 0;
  }
  if (live == 0) {
    // Frontier cells remain, but no viewpoint observes them (or they stayed
    // frontier after two visits): what is left cannot be explored.
    if (++dead_plans >= 3) return finish(PlanStatus::Finished, "remaining frontier is unobservable");
    return unreachable("no viewpoint observes the remaining frontier");
  }
  dead_plans = 0;

  // A target whose trajectory fails the checks (it would leave known free
  // space, or the corridor cannot be built) is skipped and the strategy asked
  // again, a few times per plan (the cost matrix entries are cached).
  bool ok = false;
  std::vector<Vec3d> first_path;  // the first target's path (turnToLook)
  const auto dropTour = [&]() {
    r.queue.clear();
    r.queue_gains.clear();
    r.tour.clear();
    r.path.clear();
  };
  for (int attempt = 0; attempt < 3 && !ok; ++attempt) {
    if (attempt == 1) first_path = r.path;
    if (attempt > 0) dropTour();
    r.stats.targets_tried = static_cast<std::size_t>(attempt) + 1;
    switch (p.strategy) {
      case Strategy::Bubble: planBubble(state, r); break;
      case Strategy::Fuel: planFuel(state, r); break;
      case Strategy::Greedy: planGreedy(state, r); break;
    }
    if (r.tour.empty()) {
      r.trajectory = trajectory::Trajectory();
      if (attempt == 0)
        return unreachable(r.message.empty() ? "no reachable viewpoint" : r.message);
      break;
    }
    ScopedStageTimer t(r.timings, "trajectory");
    const std::vector<Vec3d> to_target = r.path;
    extendAlongTour(r);
    ok = planTrajectory(state, r.path, r.tour[r.stats.passed_viewpoints].yaw_rad, true, r);
    if (!ok && r.stats.passed_viewpoints > 0) {
      // The legs beyond the target may be what failed (e.g. they end next
      // to unknown space): the target alone.
      r.path = to_target;
      r.stats.passed_viewpoints = 0;
      pass_yaws.clear();
      ok = planTrajectory(state, r.path, r.tour.front().yaw_rad, true, r);
    }
    // Do not insist on a target we cannot fly to now.
    if (!ok) markUnreachable(target_uid);
  }
  if (relocating && ok && p.stagnation_far_target_m > 0.0 && r.stats.path_length_m > p.stagnation_far_target_m &&
      !relocationTrip()) {
    trip_since_s = state.stamp_s;
    trip_length_m = r.stats.path_length_m;
    trip_arrived = false;
  }
  if (cross_if_far) {
    if (!ok || !(r.stats.path_length_m > p.stagnation_far_target_m)) {
      // Nothing far to cross to: Finished, with nothing of this plan's.
      dropTour();
      r.corridor = trajectory::Corridor();
      r.trajectory = trajectory::Trajectory();
      r.yaw_rad.clear();
      r.stats.passed_viewpoints = 0;
      pass_yaws.clear();
      keep_current = false;
      return finishExploration("the map stopped growing");
    }
    r.stats.crossing = true;
    return finish(PlanStatus::Exploring, "the map stopped growing; crossing " +
                                             std::to_string(static_cast<int>(r.stats.path_length_m)) +
                                             " m to a far frontier");
  }
  if (!ok) {
    ScopedStageTimer t(r.timings, "trajectory");
    pass_yaws.clear();
    if (first_path.empty()) first_path = r.path;
    // Keep or brake (or, slow, turn to face the path).
    const Hold h = keepOrBrake();
    if (h == Hold::Kept)
      return finish(PlanStatus::Failed, "no safe trajectory to the target (" + r.message +
                                            "); the current trajectory still holds");
    if (h == Hold::None && turnToLook(state, first_path, r)) {
      r.message = "turning in place to look along the path to the target (" + r.message + ")";
      return finish(PlanStatus::Exploring, r.message);
    }
  }
  if (!ok) return finish(PlanStatus::Failed, "no safe trajectory to the target (" + r.message + ")");
  return finish(PlanStatus::Exploring, "");
}

// ---------------------------------------------------------------- viewpoints

namespace {
/// The bounding box of non-empty `keys`.
void keyBounds(const std::vector<map::CellKey>& keys, map::CellKey& lo, map::CellKey& hi) {
  lo = hi = keys.front();
  for (const map::CellKey& k : keys) {
    lo = map::CellKey(std::min(lo.x, k.x), std::min(lo.y, k.y), std::min(lo.z, k.z));
    hi = map::CellKey(std::max(hi.x, k.x), std::max(hi.y, k.y), std::max(hi.z, k.z));
  }
}

/// Sorts `keys` (CellKey order: lexicographic x, y, z) and returns their
/// bounding box. The keys of one viewpoint span a few metres, so they are
/// sorted as 64-bit integers packed from their offsets to the box corner
/// (21 bits per axis: the same order, one integer compare instead of
/// CellKey::operator<'s three branches; on Forest/MID360 the sort of the
/// new viewpoints' keys was 3.5 % of plan()); a wider set takes std::sort.
void sortKeysWithBox(std::vector<map::CellKey>& keys, map::CellKey& lo, map::CellKey& hi) {
  if (keys.empty()) return;
  keyBounds(keys, lo, hi);
  constexpr std::int64_t kSpan = std::int64_t{1} << 21;
  if (std::int64_t{hi.x} - lo.x >= kSpan || std::int64_t{hi.y} - lo.y >= kSpan || std::int64_t{hi.z} - lo.z >= kSpan) {
    std::sort(keys.begin(), keys.end());
    return;
  }
  std::vector<std::uint64_t> packed;
  packed.reserve(keys.size());
  for (const map::CellKey& k : keys)
    packed.push_back((static_cast<std::uint64_t>(std::int64_t{k.x} - lo.x) << 42) |
                     (static_cast<std::uint64_t>(std::int64_t{k.y} - lo.y) << 21) |
                     static_cast<std::uint64_t>(std::int64_t{k.z} - lo.z));
  std::sort(packed.begin(), packed.end());
  constexpr std::uint64_t kMask = (std::uint64_t{1} << 21) - 1;
  for (std::size_t i = 0; i < keys.size(); ++i) {
    const std::uint64_t v = packed[i];
    keys[i] = map::CellKey(static_cast<std::int32_t>(lo.x + static_cast<std::int64_t>(v >> 42)),
                           static_cast<std::int32_t>(lo.y + static_cast<std::int64_t>((v >> 21) & kMask)),
                           static_cast<std::int32_t>(lo.z + static_cast<std::int64_t>(v & kMask)));
  }
}
}  // namespace

void Explorer::Impl::refreshViewpoints() {
  const auto& clusters = fe.clusters();
  // The live cluster ids, ascending (FrontierExtractor::clusters() is
  // sorted by id): a binary search, no hash node per cluster and plan.
  std::vector<std::uint64_t> alive;
  alive.reserve(clusters.size());
  std::vector<frontier::FrontierCluster> fresh;
  // isDead through the last 4^3 block looked up: a cluster's sorted keys
  // fall in a few blocks (nothing is inserted into seen_count here, so the
  // pointer stays valid). No cell is dead before the first one died.
  map::CellKey last_block;
  const SeenBlock* last_seen = nullptr;
  bool have_block = false;
  const auto dead = [&](const map::CellKey& k) {
    if (dead_cells == 0) return false;
    const map::CellKey bk = seenBlockKey(k);
    if (!have_block || !(bk == last_block)) {
      last_seen = seen_count.find(bk);
      last_block = bk;
      have_block = true;
    }
    return deadIn(last_seen, k);
  };
  for (const auto& c : clusters) {
    alive.push_back(c.id);
    if (vp_by_cluster.count(c.id)) continue;
    // Only the cells that can still be observed. Mostly none is dead: then
    // the cluster as it is (one copy, no filtering).
    std::size_t first_dead = 0;
    while (first_dead < c.keys.size() && !dead(c.keys[first_dead])) ++first_dead;
    if (first_dead == c.keys.size() && !c.keys.empty()) {
      fresh.push_back(c);
      continue;
    }
    frontier::FrontierCluster f = c;
    f.keys.resize(first_dead);
    for (std::size_t i = first_dead + 1; i < c.keys.size(); ++i) {
      if (dead(c.keys[i])) continue;
      f.keys.push_back(c.keys[i]);
    }
    if (f.keys.size() * 2 < c.keys.size() || f.keys.empty()) {
      vp_by_cluster[c.id];  // mostly unobservable: no viewpoints
      continue;
    }
    fresh.push_back(std::move(f));
  }
  if (!std::is_sorted(alive.begin(), alive.end())) std::sort(alive.begin(), alive.end());
  // Forget the viewpoints (and their cached costs) of clusters that are gone.
  // Region-level reuse (Bubble; SphereViewpointParams::reuse_min_live_fraction
  // > 0): their viewpoints are first offered to the fresh clusters. With a
  // 360-degree sensor nearly every cluster in range changes between two
  // plans (its id with it), while most of a viewpoint's cells stay frontier:
  // a viewpoint that still sees enough of them keeps its uid (and its skip
  // record) and is re-attached; the generator runs only on the cells no kept
  // viewpoint claimed (docs/explorer.md).
  const bool reuse = p.strategy == Strategy::Bubble && p.sphere.reuse_min_live_fraction > 0.0 && !fresh.empty();
  std::vector<CachedViewpoint> gone;
  // The uids of the viewpoints dropped with their clusters (their skip
  // records go, except for those reuse re-attaches below).
  std::vector<std::uint64_t> dead_uids;
  for (auto it = vp_by_cluster.begin(); it != vp_by_cluster.end();) {
    if (!std::binary_search(alive.begin(), alive.end(), it->first)) {
      for (auto& cv : it->second) {
        dead_uids.push_back(cv.uid);
        if (reuse && cv.dead * 2 <= cv.vp.covered_cells.size()) gone.push_back(std::move(cv));
      }
      it = vp_by_cluster.erase(it);
    } else {
      ++it;
    }
  }
  // By uid (vp_by_cluster's order is the hash map's): reuse is deterministic.
  std::sort(gone.begin(), gone.end(),
            [](const CachedViewpoint& a, const CachedViewpoint& b) { return a.uid < b.uid; });
  // The cells that became dead since the last plan, counted against the
  // cached viewpoints covering them (before the new viewpoints below, whose
  // counts start from the current state).
  if (!newly_dead.empty()) {
    map::CellKey lo, hi;
    keyBounds(newly_dead, lo, hi);
    const auto inBox = [](const map::CellKey& k, const map::CellKey& a, const map::CellKey& b) {
      return k.x >= a.x && k.x <= b.x && k.y >= a.y && k.y <= b.y && k.z >= a.z && k.z <= b.z;
    };
    for (auto& kv : vp_by_cluster)
      for (auto& cv : kv.second) {
        if (cv.keys.empty() || cv.key_lo.x > hi.x || cv.key_hi.x < lo.x || cv.key_lo.y > hi.y ||
            cv.key_hi.y < lo.y || cv.key_lo.z > hi.z || cv.key_hi.z < lo.z)
          continue;
        for (const map::CellKey& k : newly_dead) {
          if (!inBox(k, cv.key_lo, cv.key_hi)) continue;
          const auto r = std::equal_range(cv.keys.begin(), cv.keys.end(), k);
          cv.dead += static_cast<std::size_t>(r.second - r.first);
        }
      }
    newly_dead.clear();
  }
  std::vector<CachedViewpoint> kept;
  viewpoint::ReuseResult reused;
  if (reuse && !gone.empty()) {
    std::vector<viewpoint::Viewpoint> prev;
    std::vector<std::size_t> prev_coverage;
    prev.reserve(gone.size());
    prev_coverage.reserve(gone.size());
    // The map's history since their checks: rays no newly occupied cell can
    // lie on are not cast again (the same result).
    viewpoint::ReuseHistory history;
    history.epoch = map_epoch;
    history.checks.reserve(gone.size());
    history.log = &occupied_log;
    for (auto& cv : gone) {
      prev.push_back(std::move(cv.vp));
      prev_coverage.push_back(cv.generated_coverage);
      history.checks.push_back(cv.reuse_check);
    }
    reused = sphere_gen.reuse(prev, prev_coverage, fresh, kd, grid, history);
    kept.reserve(reused.kept.size());
    for (auto& rv : reused.kept) {
      const CachedViewpoint& old = gone[rv.source];
      CachedViewpoint cv;
      cv.vp = std::move(rv.viewpoint);
      cv.uid = old.uid;
      cv.revision = old.revision + 1;
      cv.generated_coverage = old.generated_coverage;
      cv.reuse_check = rv.check;
      // Its cells are cells of `fresh` (no dead one): the count starts at 0.
      cv.keys.reserve(cv.vp.covered_cells.size());
      for (const Vec3d& cc : cv.vp.covered_cells) cv.keys.push_back(grid.coordToKey(cc));
      sortKeysWithBox(cv.keys, cv.key_lo, cv.key_hi);
      kept.push_back(std::move(cv));
    }
  }
  if (!skip.empty() && !dead_uids.empty()) {
    std::vector<std::uint64_t> kept_uids;
    kept_uids.reserve(kept.size());
    for (const auto& cv : kept) kept_uids.push_back(cv.uid);
    std::sort(kept_uids.begin(), kept_uids.end());
    for (std::uint64_t u : dead_uids)
      if (!std::binary_search(kept_uids.begin(), kept_uids.end(), u)) skip.erase(u);
  }
  // The reuse log: only the entries after the oldest check held are needed.
  if (occupied_log.size() > 0) {
    std::uint64_t oldest = map_epoch;
    for (const auto& kv : vp_by_cluster)
      for (const auto& cv : kv.second)
        if (cv.reuse_check.epoch != viewpoint::ReuseCheck::kNever) oldest = std::min(oldest, cv.reuse_check.epoch);
    for (const auto& cv : kept) oldest = std::min(oldest, cv.reuse_check.epoch);
    occupied_log.trim(oldest);
  }
  if (plan_count % 16 == 0) {
    for (auto it = pair_cost.begin(); it != pair_cost.end();) {
      if (plan_count - it->second.used > p.cost_cache_max_age_plans)
        it = pair_cost.erase(it);
      else
        ++it;
    }
  }
  for (const auto& c : fresh) vp_by_cluster[c.id];  // clusters without a viewpoint stay empty
  for (auto& cv : kept) vp_by_cluster[cv.vp.cluster_id].push_back(std::move(cv));
  // The generator's input: the fresh cells no kept viewpoint claimed.
  const std::vector<frontier::FrontierCluster>& gen_input = reuse && !gone.empty() ? reused.residual : fresh;
  if (!gen_input.empty()) {
    viewpoint::ViewpointSet set = p.strategy == Strategy::Bubble
                                      ? sphere_gen.generate(gen_input, kd, grid)
                                      : sampling_gen.generate(gen_input, grid);
    last_gen_stats = set.stats;
    for (auto& v : set.viewpoints) {
      if (!v.position.allFinite() || !p.box.contains(v.position)) continue;
      auto it = vp_by_cluster.find(v.cluster_id);
      if (it == vp_by_cluster.end()) continue;
      CachedViewpoint cv;
      cv.vp = std::move(v);
      cv.uid = next_uid++;
      cv.generated_coverage = cv.vp.coverage;
      cv.keys.reserve(cv.vp.covered_cells.size());
      // The sphere generator's covered cells are cells of `fresh`, which
      // holds no dead cell (filtered above; nothing died since): its counts
      // start at 0 without a look-up per cell.
      const bool count_dead = p.strategy != Strategy::Bubble;
      for (const Vec3d& cc : cv.vp.covered_cells) {
        const map::CellKey k = grid.coordToKey(cc);
        if (count_dead) cv.dead += isDead(k) ? 1 : 0;
        cv.keys.push_back(k);
      }
      sortKeysWithBox(cv.keys, cv.key_lo, cv.key_hi);
      it->second.push_back(std::move(cv));
    }
  }
  // The candidates: the cached viewpoints in cluster order, without those
  // whose cells turned out to be unobservable. Most are the previous plan's:
  // those copies are moved over instead of copied again (a cached viewpoint
  // never changes, so the result is the same).
  std::vector<const CachedViewpoint*> sel;
  sel.reserve(cands.size() + 16);
  for (const auto& c : clusters) {
    for (const auto& cv : vp_by_cluster[c.id]) {
      if (cv.dead * 2 > cv.vp.covered_cells.size()) continue;
      sel.push_back(&cv);
    }
  }
  bool same = sel.size() == cands.size();
  for (std::size_t i = 0; same && i < sel.size(); ++i)
    same = sel[i]->uid == cands[i].uid && sel[i]->revision == cands[i].revision;
  if (same) {
    // The dead counts may have moved without dropping anything.
    for (std::size_t i = 0; i < sel.size(); ++i) cands[i].dead = sel[i]->dead;
    return;
  }
  UidIndex old_index(cands.size());
  for (std::size_t i = 0; i < cands.size(); ++i) old_index.insert(cands[i].uid, i);
  std::vector<CachedViewpoint> new_cands;
  std::vector<viewpoint::Viewpoint> new_viewpoints;
  new_cands.reserve(sel.size());
  new_viewpoints.reserve(sel.size());
  for (const CachedViewpoint* cv : sel) {
    const std::size_t* old = old_index.find(cv->uid);
    if (old && cands[*old].revision == cv->revision) {
      new_cands.push_back(std::move(cands[*old]));
      new_cands.back().dead = cv->dead;
      new_viewpoints.push_back(std::move(viewpoints[*old]));
    } else {
      // The sorted keys stay with the cache (only refreshViewpoints reads them).
      CachedViewpoint copy;
      copy.vp = cv->vp;
      copy.uid = cv->uid;
      copy.revision = cv->revision;
      copy.generated_coverage = cv->generated_coverage;
      copy.dead = cv->dead;
      new_cands.push_back(std::move(copy));
      new_viewpoints.push_back(cv->vp);
    }
  }
  cands.swap(new_cands);
  viewpoints.swap(new_viewpoints);
}

bool Explorer::Impl::skipped(std::uint64_t uid) const {
  auto it = skip.find(uid);
  return it != skip.end() && plan_count < it->second.until_plan;
}

void Explorer::Impl::markUnreachable(std::uint64_t uid) {
  if (uid == 0) return;
  Skip& s = skip[uid];
  const std::size_t mult = std::size_t{1} << std::min<std::size_t>(s.failures, 6);
  ++s.failures;
  s.until_plan = plan_count + 1 + p.unreachable_skip_plans * mult;
}

// ---------------------------------------------------------------- paths

bool Explorer::Impl::searchStart(const Vec3d& pos, Vec3d& start) {
  if (fly_planner.segmentFree(pos, pos)) {
    start = pos;
    return true;
  }
  // Inside the inflation (hugging a wall, or the map grew around us): the
  // nearest cell within 1 m that is traversable and reachable in a straight
  // line with the bare vehicle radius.
  map::AStarParams bare = fly_planner.params();
  bare.vehicle_radius_m = p.vehicle_radius_m;
  const double res = p.map_resolution_m;
  const int n = static_cast<int>(std::ceil(1.0 / res));
  const map::CellKey c = grid.coordToKey(pos);
  double best = kInf;
  for (int dx = -n; dx <= n; ++dx)
    for (int dy = -n; dy <= n; ++dy)
      for (int dz = -n; dz <= n; ++dz) {
        const Vec3d q = grid.keyToCoord(map::CellKey(c.x + dx, c.y + dy, c.z + dz));
        const double d = (q - pos).squaredNorm();
        if (d >= best || d > 1.0) continue;
        if (!grid.isFree(q) || !fly_planner.segmentFree(q, q)) continue;
        if (!map::segmentFree(grid, pos, q, bare)) continue;
        best = d;
        start = q;
      }
  return best < kInf;
}

StartPath Explorer::Impl::pathFromStart(const Vec3d& goal, bool full, PlanStats& stats) {
  StartPath out;
  Vec3d start;
  const Vec3d pos = current_state_position;
  if (!searchStart(pos, start)) {
    out.status = map::PathStatus::StartBlocked;
    return out;
  }
  ++stats.astar_calls;
  map::PathResult pr = full ? fly_planner.findPath(start, goal) : matrix_planner.findPath(start, goal);
  out.status = pr.status;
  out.full_search = full;
  if (!pr) return out;
  if (pr.path.size() == 2) ++stats.straight_line_costs;
  if (start != pos) pr.path.insert(pr.path.begin(), pos);
  out.length_m = map::pathLength(pr.path);
  out.path = std::move(pr.path);
  return out;
}

std::uint64_t Explorer::Impl::quantKey(const Vec3d& x) const {
  const double q = p.cost_cache_quantum_m;
  const auto c = [&](double v) {
    return static_cast<std::uint64_t>(static_cast<std::int64_t>(std::floor(v / q)) + (1 << 20)) & 0x1fffffull;
  };
  return (c(x.x()) << 42) | (c(x.y()) << 21) | c(x.z());
}

double Explorer::Impl::pairLength(std::size_t a, std::size_t b, PlanStats& stats) {
  return pathCost(cands[a].vp.position, cands[b].vp.position, stats);
}

double Explorer::Impl::pathCost(const Vec3d& pa, const Vec3d& pb, PlanStats& stats) {
  CachedCost* entry = nullptr;
  return pathCostEntry(pa, pb, stats, entry);
}

double Explorer::Impl::pathCostEntry(const Vec3d& pa, const Vec3d& pb, PlanStats& stats, CachedCost*& entry) {
  entry = nullptr;
  // Keyed by the quantised end points, so that costs survive the
  // regeneration of a cluster's viewpoints at nearly the same places; an
  // entry is recomputed after cost_cache_max_age_plans plans (the map grew).
  const std::uint64_t ua = quantKey(pa), ub = quantKey(pb);
  const auto key = std::make_pair(std::min(ua, ub), std::max(ua, ub));
  // Fuel keeps an entry while it is used: FUEL's frontier information
  // structure holds the connection costs of a cluster, computed once when
  // the cluster is created (Zhou et al. 2021, Sec. IV). (Session 2, when
  // Fuel recomputed every pair each cost_cache_max_age_plans plans, its
  // cost matrix took 1.1-1.3 s of its 1.4-3.0 s per plan.)
  auto it = pair_cost.find(key);
  if (it != pair_cost.end() &&
      (p.strategy == Strategy::Fuel || plan_count - it->second.plan <= p.cost_cache_max_age_plans)) {
    ++stats.cached_costs;
    it->second.used = plan_count;
    entry = &it->second;
    return it->second.cost;
  }
  const double euclid = (pa - pb).norm();
  double cost;
  if (matrix_planner.segmentFree(pa, pb)) {
    ++stats.straight_line_costs;
    cost = euclid;
  } else if (matrix_astar_left == 0) {
    return p.cost_fallback_factor * euclid;  // estimated now, searched in a later plan
  } else {
    --matrix_astar_left;
    ++stats.astar_calls;
    const map::PathResult pr = matrix_planner.findPath(pa, pb);
    // Over budget or unreachable in the known map: an estimate, so that the
    // tour stays defined (the flight path is searched again from the vehicle).
    cost = pr ? pr.length_m : p.cost_fallback_factor * euclid;
  }
  CachedCost& e = pair_cost[key];
  e = CachedCost{cost, plan_count, plan_count};
  entry = &e;
  return cost;
}

// ---------------------------------------------------------------- Bubble

double Explorer::Impl::unknownDepth(const viewpoint::Viewpoint& v) const {
  // Up to 32 of the covered cells, evenly strided; along the ray from the
  // viewpoint through each, the unknown cells beyond it (steps of the map
  // resolution) until an occupied cell, the box or the cap. Free cells do
  // not stop the ray: a LiDAR seen through a doorway clears a sparse web of
  // free cells through the room, not its volume.
  const std::size_t n = v.covered_cells.size();
  if (n == 0) return 0.0;
  const std::size_t samples = std::min<std::size_t>(n, 32);
  const double step = p.map_resolution_m;
  const int max_steps = static_cast<int>(std::ceil(kDepthCap_m / step));
  const map::OccupancyGrid::Accessor acc = grid.accessor();
  double sum = 0.0;
  for (std::size_t j = 0; j < samples; ++j) {
    const Vec3d& q = v.covered_cells[j * n / samples];
    const Vec3d d = q - v.position;
    const double len = d.norm();
    if (!(len > 1e-9)) continue;
    const Vec3d dir = d / len;
    const map::CellKey kq = grid.coordToKey(q);
    int unknown = 0;
    for (int i = 1; i <= max_steps; ++i) {
      const Vec3d x = q + (i * step) * dir;
      if (!p.box.contains(x)) break;
      const map::CellKey k = grid.coordToKey(x);
      if (k == kq) continue;
      const map::CellState st = acc.state(k);
      if (st == map::CellState::Occupied) break;
      unknown += st == map::CellState::Unknown;
    }
    sum += std::min(1.0, unknown * step / kDepthCap_m);
  }
  return sum / static_cast<double>(samples);
}

void Explorer::Impl::planBubble(const VehicleState& s, PlanResult& r) {
  // Gain (Sec. IV-C): g(v) = r(s) exp(-lambda c(v, xi)), c Euclidean (r(s)
  // or another weight, ExplorerParams::bubble_gain).
  // The unknown share around a cluster (bubble_unknown_weight), once per
  // cluster id: a cluster the map changed near gets a new id.
  // While relocating, the relocate_* weights when they are the larger.
  const auto inForce = [&](double always, double while_relocating) {
    return relocating ? std::max(always, while_relocating) : always;
  };
  const double unknown_weight = inForce(p.bubble_unknown_weight, p.relocate_unknown_weight);
  std::unordered_map<std::uint64_t, const frontier::FrontierCluster*> by_id;
  if (unknown_weight > 0.0) {
    by_id.reserve(fe.clusters().size());
    for (const auto& c : fe.clusters()) by_id.emplace(c.id, &c);
    for (auto it = unknown_share.begin(); it != unknown_share.end();)
      it = by_id.count(it->first) ? std::next(it) : unknown_share.erase(it);
  }
  const auto unknownShare = [&](std::uint64_t id) {
    const auto it = unknown_share.find(id);
    if (it != unknown_share.end()) return it->second;
    double u = 0.0;
    const auto c = by_id.find(id);
    if (c != by_id.end()) {
      int n = 0, unk = 0;
      const Vec3d o = c->second->centroid;
      for (int dx = -5; dx <= 5; ++dx)
        for (int dy = -5; dy <= 5; ++dy)
          for (int dz = -5; dz <= 5; ++dz) {
            if (dx * dx + dy * dy + dz * dz > 25) continue;
            const Vec3d q = o + 0.3 * Vec3d(dx, dy, dz);
            if (!p.box.contains(q)) continue;
            ++n;
            unk += grid.isUnknown(q) ? 1 : 0;
          }
      u = n > 0 ? static_cast<double>(unk) / n : 0.0;
    }
    unknown_share.emplace(id, u);
    return u;
  };
  // The unknown depth behind each viewpoint's frontier (bubble_depth_weight),
  // by uid, recomputed when older than kDepthMaxAgePlans plans.
  const double depth_weight = inForce(p.bubble_depth_weight, p.relocate_depth_weight);
  if (depth_weight > 0.0 && plan_count % kDepthMaxAgePlans == 0) {
    std::unordered_set<std::uint64_t> live;
    live.reserve(cands.size());
    for (const auto& cv : cands) live.insert(cv.uid);
    for (auto it = unknown_depth.begin(); it != unknown_depth.end();)
      it = live.count(it->first) ? std::next(it) : unknown_depth.erase(it);
  }
  const auto depthOf = [&](const CachedViewpoint& cv) {
    auto it = unknown_depth.find(cv.uid);
    if (it != unknown_depth.end() && plan_count - it->second.second < kDepthMaxAgePlans) return it->second.first;
    const double d = unknownDepth(cv.vp);
    unknown_depth[cv.uid] = {d, plan_count};
    return d;
  };
  const auto factor = [&](const CachedViewpoint& cv) {
    double f = 1.0;
    if (unknown_weight > 0.0) f *= 1.0 + unknown_weight * unknownShare(cv.vp.cluster_id);
    if (depth_weight > 0.0) f *= 1.0 + depth_weight * depthOf(cv);
    return f;
  };
  std::vector<std::pair<double, std::size_t>> order;
  order.reserve(cands.size());
  const double lambda = rankingLambda();
  for (std::size_t i = 0; i < cands.size(); ++i) {
    if (skipped(cands[i].uid)) continue;
    const double c = (cands[i].vp.position - s.position).norm();
    const double cov = static_cast<double>(cands[i].vp.coverage), rad = cands[i].vp.sphere_radius_m;
    const double w = p.bubble_gain == BubbleGain::SphereRadius ? rad
                     : p.bubble_gain == BubbleGain::Coverage   ? cov
                                                               : rad * cov;
    order.emplace_back(w * std::exp(-lambda * c), i);
  }
  r.stats.viewpoints = order.size();
  const auto byGain = [](const auto& x, const auto& y) { return x.first > y.first; };
  if (unknown_weight > 0.0 || depth_weight > 0.0) {
    std::stable_sort(order.begin(), order.end(), byGain);
    // The factor is in [1, (1 + weight) (1 + depth weight)]: once a base
    // gain times the largest factor falls below the n_q-th best weighted
    // gain so far, no later viewpoint can enter the queue (only those are
    // weighted; on Forest/MID360 thousands of clusters are new in every plan).
    const double top = (1.0 + unknown_weight) * (1.0 + depth_weight);
    std::vector<double> best;  // min-heap of the n_q best weighted gains
    std::size_t k = 0;
    for (; k < order.size(); ++k) {
      if (best.size() >= p.n_q && order[k].first * top < best.front()) break;
      order[k].first *= factor(cands[order[k].second]);
      best.push_back(order[k].first);
      std::push_heap(best.begin(), best.end(), std::greater<double>());
      if (best.size() > p.n_q) {
        std::pop_heap(best.begin(), best.end(), std::greater<double>());
        best.pop_back();
      }
    }
    order.resize(k);  // the rest cannot be queued
    std::stable_sort(order.begin(), order.end(), byGain);
  } else {
    // Only the n_q best are queued: those, in the order a stable sort by
    // gain would give them (equal gains by candidate index, as `order` was
    // filled), without sorting the thousands of others.
    const std::size_t k = std::min(p.n_q, order.size());
    std::partial_sort(order.begin(), order.begin() + static_cast<std::ptrdiff_t>(k), order.end(),
                      [](const auto& x, const auto& y) {
                        return x.first > y.first || (x.first == y.first && x.second < y.second);
                      });
    order.resize(k);
  }

  // The queue: the n_q best (Sec. IV-C). Row 0 of the matrix: cost from the
  // vehicle, by the same cached optimistic A* as the other entries.
  std::vector<std::size_t> q;
  std::vector<double> gains;
  std::vector<double> row0;
  {
    ScopedStageTimer t(r.timings, "cost_matrix");
    for (const auto& [g, i] : order) {
      if (q.size() >= p.n_q) break;
      q.push_back(i);
      gains.push_back(g);
      row0.push_back(pathCost(search_start, cands[i].vp.position, r.stats));
    }
  }
  r.stats.queue_size = q.size();
  for (std::size_t k = 0; k < q.size(); ++k) {
    r.queue.push_back(cands[q[k]].vp);
    r.queue_gains.push_back(gains[k]);
  }
  if (q.empty()) {
    r.message = "no viewpoint of the queue is reachable";
    return;
  }

  const int n = static_cast<int>(q.size()) + 1;
  Eigen::MatrixXd c = Eigen::MatrixXd::Zero(n, n);
  {
    ScopedStageTimer t(r.timings, "cost_matrix");
    if (p.bubble_time_cost) {
      fuelCostMatrix(s, q, row0, c, r.stats);
    } else {
      for (int i = 1; i < n; ++i) {
        c(0, i) = row0[static_cast<std::size_t>(i - 1)];
        c(i, 0) = 0.0;  // open tour: the return edge is free
        for (int j = i + 1; j < n; ++j) {
          const double l =
              pairLength(q[static_cast<std::size_t>(i - 1)], q[static_cast<std::size_t>(j - 1)], r.stats);
          c(i, j) = c(j, i) = l;
        }
      }
    }
  }
  const std::vector<int> tour_order = solveTour(c, r);
  // The flight path (known free space only) to the first viewpoint of the
  // tour; if there is none, the next ones of the tour.
  ScopedStageTimer t(r.timings, "cost_matrix");
  if (selectTarget(tour_order, q, r)) return;
  r.message = "no path to any viewpoint of the tour (" + r.message + ")";
}

// Open tour from node 0 (the vehicle) over the cost matrix, timed as "tsp".
// A failed solve falls back to the queue order, so a target is still tried.
std::vector<int> Explorer::Impl::solveTour(const Eigen::MatrixXd& c, PlanResult& r) {
  ScopedStageTimer t(r.timings, "tsp");
  const int n = static_cast<int>(c.rows());
  std::vector<int> order;
  if (n == 2) {
    order = {0, 1};
  } else {
    const atsp::TourResult tr = tsp.solveOpenTour(c, 0);
    if (tr) order = tr.order;
  }
  if (order.empty()) {
    order.resize(static_cast<std::size_t>(n));
    std::iota(order.begin(), order.end(), 0);
  }
  return order;
}

bool Explorer::Impl::selectTarget(std::vector<int> tour_order, const std::vector<std::size_t>& q,
                                  PlanResult& r) {
  // Target hysteresis: a periodic replan keeps flying to the current target
  // while it is still in the queue and not yet seen (needsReplan() fires when
  // it is covered), instead of switching on small changes of the tour costs
  // (FUEL keeps its tour consistent for the same reason).
  if (p.keep_target && target_uid != 0 && has_traj) {
    for (std::size_t k = 2; k < tour_order.size(); ++k) {
      const std::size_t qi = static_cast<std::size_t>(tour_order[k] - 1);
      if (cands[q[qi]].uid != target_uid) continue;
      const int keep = tour_order[k];
      tour_order.erase(tour_order.begin() + static_cast<std::ptrdiff_t>(k));
      tour_order.insert(tour_order.begin() + 1, keep);
      break;
    }
  }
  int path_failures[5] = {0, 0, 0, 0, 0};
  for (std::size_t k = 1; k < tour_order.size(); ++k) {
    const std::size_t qi = static_cast<std::size_t>(tour_order[k] - 1);
    const StartPath sp = pathFromStart(cands[q[qi]].vp.position, true, r.stats);
    if (!pathOk(sp.status)) {
      ++path_failures[static_cast<int>(sp.status)];
      ++r.stats.unreachable;
      markUnreachable(cands[q[qi]].uid);
      continue;
    }
    target_uid = cands[q[qi]].uid;
    r.path = sp.path;
    r.stats.path_length_m = sp.length_m;
    for (std::size_t m = k; m < tour_order.size(); ++m)
      r.tour.push_back(cands[q[static_cast<std::size_t>(tour_order[m] - 1)]].vp);
    return true;
  }
  std::string why;
  for (int st = 1; st < 5; ++st)
    if (path_failures[st] > 0)
      why += std::string(why.empty() ? "" : ", ") + map::toString(static_cast<map::PathStatus>(st)) + " x" +
             std::to_string(path_failures[st]);
  r.message = "A* from the vehicle: " + why;
  return false;
}

// ---------------------------------------------------------------- FUEL

// FUEL's cost (Zhou et al. 2021, eq. 3/4): t_lb = max(len / v_max,
// |dyaw| / yaw_rate_max), and on the first leg w_c * (angle between the
// current velocity and the direction to the viewpoint). Row 0 from the
// vehicle (row0: its A* lengths), open tour (column 0 free).
void Explorer::Impl::fuelCostMatrix(const VehicleState& s, const std::vector<std::size_t>& q,
                                    const std::vector<double>& row0, Eigen::MatrixXd& c, PlanStats& stats) {
  const auto timeCost = [&](double len, double yaw_a, double yaw_b) {
    return std::max(len / p.v_max_mps, std::abs(wrapAngle(yaw_b - yaw_a)) / p.yaw_rate_max_rps);
  };
  const int n = static_cast<int>(q.size()) + 1;
  const double speed = s.velocity.norm();
  const bool fuel = p.strategy == Strategy::Fuel;
  for (int i = 1; i < n; ++i) {
    const auto& vi = cands[q[static_cast<std::size_t>(i - 1)]].vp;
    double c0 = timeCost(row0[static_cast<std::size_t>(i - 1)], s.yaw_rad, vi.yaw_rad);
    if (speed > 0.1) {
      const Vec3d d = vi.position - s.position;
      if (d.norm() > 1e-6) {
        const double cosang = std::clamp(s.velocity.dot(d) / (speed * d.norm()), -1.0, 1.0);
        c0 += p.fuel_w_consistency * std::acos(cosang);
      }
    }
    c(0, i) = c0;
    c(i, 0) = 0.0;
    if (fuel) continue;
    for (int j = i + 1; j < n; ++j) {
      const auto& vj = cands[q[static_cast<std::size_t>(j - 1)]].vp;
      const double l = pairLength(q[static_cast<std::size_t>(i - 1)], q[static_cast<std::size_t>(j - 1)], stats);
      c(i, j) = c(j, i) = timeCost(l, vi.yaw_rad, vj.yaw_rad);
    }
  }
  if (!fuel) return;

  // Fuel: every pair of the queue (all clusters, a few hundred) each plan,
  // and again on each retry of the plan. FUEL keeps the connection costs of
  // a cluster with the cluster and updates only those of new clusters
  // (Zhou et al. 2021, Sec. IV-A); pathCost's cache has the same effect, but
  // its hashed lookups of ~10^5 pairs per matrix were most of the stage.
  // Here the entries of the previous matrix are kept by viewpoint slot and
  // read directly, with exactly pathCost's answers and side effects:
  //  - a pair_cost entry is returned for ever under Fuel (pathCost never
  //    recomputes one it finds), so its pointer gives pathCost's answer while
  //    the entry lives; it lives while read at least every
  //    cost_cache_max_age_plans plans (the sweep in refreshViewpoints erases
  //    only older ones; rehashing keeps element addresses), and every entry
  //    of the matrix is read (used = plan_count) on every call;
  //  - an uncached estimate (A* budget spent) is reused within its plan
  //    only while no entry for the pair appeared: pathCost would find no
  //    entry, test the same segment on the same map (not free, or it would
  //    have been cached) and return the same estimate with no budget left.
  const std::size_t m = q.size();
  bool same = fuel_uids.size() == m;
  for (std::size_t k = 0; same && k < m; ++k) same = fuel_uids[k] == cands[q[k]].uid;
  if (!same) {
    std::vector<FuelPair> fresh(m * m);
    const bool carry = !fuel_uids.empty() && plan_count - fuel_pairs_plan <= p.cost_cache_max_age_plans;
    if (carry) {
      std::unordered_map<std::uint64_t, std::size_t> old_slot;
      old_slot.reserve(fuel_uids.size() * 2);
      for (std::size_t k = 0; k < fuel_uids.size(); ++k) old_slot.emplace(fuel_uids[k], k);
      std::vector<std::size_t> from(m, static_cast<std::size_t>(-1));
      for (std::size_t k = 0; k < m; ++k) {
        const auto it = old_slot.find(cands[q[k]].uid);
        if (it != old_slot.end()) from[k] = it->second;
      }
      const std::size_t om = fuel_uids.size();
      for (std::size_t a = 0; a < m; ++a) {
        if (from[a] == static_cast<std::size_t>(-1)) continue;
        for (std::size_t b = a + 1; b < m; ++b) {
          if (from[b] == static_cast<std::size_t>(-1)) continue;
          const std::size_t x = std::min(from[a], from[b]), y = std::max(from[a], from[b]);
          fresh[a * m + b] = fuel_pairs[x * om + y];
        }
      }
    }
    fuel_pairs.swap(fresh);
    fuel_uids.resize(m);
    for (std::size_t k = 0; k < m; ++k) fuel_uids[k] = cands[q[k]].uid;
  } else if (plan_count - fuel_pairs_plan > p.cost_cache_max_age_plans) {
    fuel_pairs.assign(m * m, FuelPair{});
  }
  fuel_pairs_plan = plan_count;
  std::vector<std::uint64_t> qkey(m);
  for (std::size_t k = 0; k < m; ++k) qkey[k] = quantKey(cands[q[k]].vp.position);
  for (std::size_t a = 0; a < m; ++a) {
    const auto& va = cands[q[a]].vp;
    FuelPair* row = fuel_pairs.data() + a * m;
    for (std::size_t b = a + 1; b < m; ++b) {
      const auto& vb = cands[q[b]].vp;
      FuelPair& e = row[b];
      double l;
      if (e.entry == nullptr && e.fallback_plan == plan_count) {
        // pathCost's own first step: an entry for the pair may exist by now.
        const auto it = pair_cost.find(std::make_pair(std::min(qkey[a], qkey[b]), std::max(qkey[a], qkey[b])));
        if (it != pair_cost.end()) e.entry = &it->second;
      }
      if (e.entry != nullptr) {
        ++stats.cached_costs;
        e.entry->used = plan_count;
        l = e.entry->cost;
      } else if (e.fallback_plan == plan_count) {
        l = e.fallback;
      } else {
        l = pathCostEntry(va.position, vb.position, stats, e.entry);
        if (e.entry == nullptr) {
          e.fallback = l;
          e.fallback_plan = plan_count;
        }
      }
      c(static_cast<int>(a) + 1, static_cast<int>(b) + 1) = c(static_cast<int>(b) + 1, static_cast<int>(a) + 1) =
          timeCost(l, va.yaw_rad, vb.yaw_rad);
    }
  }
}

void Explorer::Impl::planFuel(const VehicleState& s, PlanResult& r) {
  // FUEL (Zhou et al. 2021, Sec. V): one viewpoint per cluster (the one of
  // highest coverage), the global tour over all clusters.
  std::unordered_map<std::uint64_t, std::size_t> best;
  for (std::size_t i = 0; i < cands.size(); ++i) {
    if (skipped(cands[i].uid)) continue;
    auto it = best.find(cands[i].vp.cluster_id);
    if (it == best.end() || cands[i].vp.coverage > cands[it->second].vp.coverage)
      best[cands[i].vp.cluster_id] = i;
  }
  std::vector<std::size_t> q;
  q.reserve(best.size());
  for (const auto& kv : best) q.push_back(kv.second);
  // Listed by descending coverage (ties: cluster order), deterministic.
  std::stable_sort(q.begin(), q.end());
  std::stable_sort(q.begin(), q.end(),
                   [&](std::size_t x, std::size_t y) { return cands[x].vp.coverage > cands[y].vp.coverage; });
  r.stats.viewpoints = q.size();

  std::vector<double> row0;
  {
    ScopedStageTimer t(r.timings, "cost_matrix");
    // pathCost from the vehicle; an uncached estimate (A* budget spent) of
    // this plan is reused by its retries while no entry for the pair
    // appeared (what pathCost would return: same segment, same map, no
    // budget left), skipping the segment test.
    if (fuel_row0_plan.size() != cands.size()) {
      fuel_row0_plan.assign(cands.size(), 0);
      fuel_row0_fallback.assign(cands.size(), 0.0);
    }
    const std::uint64_t ks = quantKey(search_start);
    for (std::size_t i : q) {
      if (fuel_row0_plan[i] == plan_count) {
        const std::uint64_t kv = quantKey(cands[i].vp.position);
        if (pair_cost.find(std::make_pair(std::min(ks, kv), std::max(ks, kv))) == pair_cost.end()) {
          row0.push_back(fuel_row0_fallback[i]);
          continue;
        }
      }
      CachedCost* entry = nullptr;
      row0.push_back(pathCostEntry(search_start, cands[i].vp.position, r.stats, entry));
      if (entry == nullptr) {
        fuel_row0_plan[i] = plan_count;
        fuel_row0_fallback[i] = row0.back();
      }
    }
  }
  r.stats.queue_size = q.size();
  for (std::size_t i : q) {
    r.queue.push_back(cands[i].vp);
    r.queue_gains.push_back(static_cast<double>(cands[i].vp.coverage));
  }
  if (q.empty()) {
    r.message = "no cluster viewpoint is reachable";
    return;
  }
  const int n = static_cast<int>(q.size()) + 1;
  Eigen::MatrixXd c = Eigen::MatrixXd::Zero(n, n);
  {
    ScopedStageTimer t(r.timings, "cost_matrix");
    fuelCostMatrix(s, q, row0, c, r.stats);
  }
  const std::vector<int> tour_order = solveTour(c, r);
  ScopedStageTimer t(r.timings, "cost_matrix");
  if (selectTarget(tour_order, q, r)) return;
  r.message = "no path to any cluster viewpoint of the tour (" + r.message + ")";
}

// ---------------------------------------------------------------- greedy

void Explorer::Impl::planGreedy(const VehicleState& s, PlanResult& r) {
  // Next-best-view: coverage * exp(-lambda c); the best reachable one. The
  // weaker decay while relocating, as Bubble's.
  const double lambda = rankingLambda();
  std::vector<std::pair<double, std::size_t>> order;
  for (std::size_t i = 0; i < cands.size(); ++i) {
    if (skipped(cands[i].uid)) continue;
    const double c = (cands[i].vp.position - s.position).norm();
    order.emplace_back(static_cast<double>(cands[i].vp.coverage) * std::exp(-lambda * c), i);
  }
  r.stats.viewpoints = order.size();
  std::stable_sort(order.begin(), order.end(),
                   [](const auto& x, const auto& y) { return x.first > y.first; });
  ScopedStageTimer t(r.timings, "cost_matrix");
  std::size_t tries = 0;
  for (const auto& [g, i] : order) {
    if (++tries > 3 * p.n_q + 8) break;
    StartPath sp = pathFromStart(cands[i].vp.position, true, r.stats);
    if (!pathOk(sp.status)) {
      ++r.stats.unreachable;
      markUnreachable(cands[i].uid);
      continue;
    }
    target_uid = cands[i].uid;
    r.queue.push_back(cands[i].vp);
    r.queue_gains.push_back(g);
    r.tour.push_back(cands[i].vp);
    r.path = sp.path;
    r.stats.path_length_m = sp.length_m;
    r.stats.queue_size = 1;
    return;
  }
  r.message = "no reachable viewpoint";
}

// ---------------------------------------------------------------- local planner

void Explorer::Impl::extendAlongTour(PlanResult& r) {
  pass_yaws.clear();
  r.stats.passed_viewpoints = 0;
  if (!p.fly_through || r.tour.size() < 2 || r.path.size() < 2) return;
  // The viewpoints of a cluttered scene are 1-3 m apart and every
  // trajectory to one ends at rest (session-3 Forest runs flew 1.1 m/s at
  // v_max 2.5). Legs in known free space only (the flown path must be
  // known free): straight, or a small A* around an obstacle. (Measured:
  // no gain in speed or coverage, see fly_through in explorer.hpp.)
  // The legs are checked as trajectoryKnownFree will check them: a viewpoint
  // sits next to its frontier, so the vehicle's sphere there often reaches
  // unknown cells; it is then the end of the path (backOffArrival handles
  // the end), not a point the vehicle flies through.
  const double step = 0.5 * p.map_resolution_m;
  // Samples of the leg a -> b up to 1.5 m before b (the end, if b is the
  // last, is backOffArrival's), a itself always.
  const auto legKnown = [&](const std::vector<Vec3d>& leg) {
    double to_end = map::pathLength(leg);
    for (std::size_t i = 0; i + 1 < leg.size(); ++i) {
      const Vec3d a = leg[i], b = leg[i + 1];
      const double l = (b - a).norm();
      for (double t = 0.0; t < l && (t == 0.0 || to_end - t > 1.5); t += step)
        if (!shellKnown(a + (b - a) * (t / std::max(l, 1e-9)), nullptr)) return false;
      to_end -= l;
    }
    return true;
  };
  double len = map::pathLength(r.path);
  for (std::size_t k = 1; k < r.tour.size() && len < p.horizon_m; ++k) {
    const Vec3d a = r.path.back(), b = r.tour[k].position;
    // Not back to where the path has been (a tour may end near the
    // vehicle): that viewpoint waits for a later plan.
    bool revisits = false;
    for (std::size_t i = 0; i + 1 < r.path.size() && !revisits; ++i)
      revisits = (r.path[i] - b).norm() < 1.0;
    if (revisits) break;
    // Nor a turn of more than 90 degrees at the viewpoint: the vehicle has
    // to slow down there anyway, and the smooth trajectory would cut the
    // corner by more than the 1 m that counts as passing it.
    if (r.path.size() >= 2 && (a - r.path[r.path.size() - 2]).dot(b - a) <= 0.0) break;
    std::vector<Vec3d> leg;
    if (fly_planner.segmentFree(a, b)) {
      leg = {a, b};
    } else {
      // Around an obstacle: a small search (a leg is a few metres; the
      // budget keeps a dead end cheap).
      ++r.stats.astar_calls;
      map::PathResult pr = fly_planner.findPath(a, b, kLegExpansions);
      if (!pr || pr.length_m > 2.0 * (b - a).norm() + 2.0) break;
      leg = fly_planner.shortenPath(pr.path);
      leg.front() = a;
    }
    if (!legKnown(leg)) break;
    pass_yaws.push_back(PassYaw{a, r.tour[k - 1].yaw_rad});
    r.path.insert(r.path.end(), leg.begin() + 1, leg.end());
    len += map::pathLength(leg);
    ++r.stats.passed_viewpoints;
  }
}

double Explorer::Impl::firstInView(const trajectory::Trajectory& traj, const PlanResult& yaw_ref,
                                   const Vec3d& c) const {
  const double T = traj.duration();
  for (double t = 0.0; t <= T + 1e-9; t += 0.1)
    if (sensor_model.inView(traj.position(std::min(t, T)), yaw_ref.yawAt(t), c)) return t;
  return kInf;
}

bool Explorer::Impl::trajectoryKnownFree(const trajectory::Trajectory& traj, const Vec3d& start,
                                         const PlanResult* yaw_ref, double below_slack_m) const {
  // The corridor only knows obstacles that were seen; the trajectory must
  // also stay in space known to be free (unknown may hide an obstacle).
  // Within a cell of the start the vehicle already is.
  const double T = traj.duration();
  const Vec3d end = traj.position(T);
  const double dt = std::max(0.01, 0.5 * p.map_resolution_m / p.v_max_mps);
  // The look waiver below: the first time each unknown cell is in view
  // (memoised: the samples near the end touch the same cells).
  double t_sample = 0.0;
  std::unordered_map<map::CellKey, double, map::CellKeyHash> first_seen;
  const LookWaiver looked = [&](const map::CellKey& k) {
    auto it = first_seen.find(k);
    if (it == first_seen.end()) it = first_seen.emplace(k, firstInView(traj, *yaw_ref, grid.keyToCoord(k))).first;
    return it->second <= 0.0 || it->second <= t_sample - kLookLead_s;
  };
  for (double t = 0.0;; t += dt) {
    const double tt = std::min(t, T);
    const Vec3d q = traj.position(tt);
    if (!p.box.inflated(p.map_resolution_m).contains(q)) return false;
    if (grid.isOccupied(q)) return false;
    // Unknown is tolerated right around the start (blind spots of a
    // forward-looking sensor next to the vehicle, which is already there).
    const double from_start = (q - start).norm();
    if (from_start > 0.6 && !grid.isFree(q)) return false;
    // Nor may the vehicle's sphere reach into unknown space: an unseen floor
    // or ceiling (a forward-looking LiDAR does not see below a descending
    // vehicle) or a wall seen only at grazing angles is an obstacle the
    // corridor cannot know. Tolerated: the sensor's blind cone above and
    // below the start (1.2 m), and within the last metres before the end
    // the unknown cells the sensor will have looked at, along the planned
    // yaw, at least kLookLead_s before the sphere touches them (or already
    // now, from the start): a viewpoint sits next to the frontier it faces,
    // by construction, and the vehicle arrives slowly, seeing them. A cell
    // in view that stays unknown is one the rays crossed without a return
    // (an obstacle there would have returned them); a cell that turns out
    // occupied is seen early enough for needsReplan's gate to replan (or
    // brake). Never beside or behind it: a Building run collided with an
    // unseen wall beside a vehicle climbing to a viewpoint, and a look-side
    // cone (offset . arrival look > 0.3 |offset|, the rule before session 7)
    // excepted an unseen window jamb touched on the way, beside the path,
    // before the yaw had turned (a Building run collided at 1,063 s).
    // Within 1.2 m of the start only the cells outside the sensor's vertical
    // field of view and those the start sphere (nearly) touches are excepted: a flat waiver there let a
    // short trajectory (a known prefix 0.8 m long, all inside it) hit an
    // unseen pillar beside the vehicle in the Pillars demo (each replan
    // restarts the waiver).
    t_sample = tt;
    if (!shellKnown(q, yaw_ref && (q - end).norm() < 1.5 ? &looked : nullptr, from_start <= 1.2 ? &start : nullptr))
      return false;
    // A sensor that sees little below the horizon (MID360: nothing below
    // -7 deg) never observes the space under the next metres of a
    // descent, and each replan restarts the waiver above: such a vehicle
    // would reach an unseen floor 1.2 m at a time (a Fuel run with the
    // MID360 touched the forest ground that way after 18 s). For it,
    // going lower than the start needs known cells below, and everywhere
    // else every cell of the sphere's lower half must be known (a Bubble
    // MID360 run touched an unseen ground cell between the shell points). (A forward-looking
    // cone like the AVIA's, down to -38.6 deg, sees the space under the
    // path ahead; it keeps the waiver, which hovering starts need.)
    // "Lower" is 1 mm, not the 5 cm of sessions 5-8: a slack restarts with
    // every replan, and a Forest/MID360 vehicle (session 9, seed 2) came
    // down 0.25 m toward a low viewpoint in short replans and sank onto an
    // unseen ground cell. A level trajectory from a level state keeps its
    // height exactly (the optimiser's axes are separate).
    if (sensor_sees_little_below && (from_start > 1.2 || q.z() < start.z() - below_slack_m) && !belowKnown(q))
      return false;
    if (tt >= T) break;
  }
  return true;
}

void Explorer::Impl::buildYaw(const VehicleState& s, double target_yaw, bool turn_at_end, PlanResult& r) const {
  // Look where we fly (the forward-looking LiDAR sees what is ahead), and
  // turn to the viewpoint's yaw when arriving; rate-limited so the vehicle
  // can follow (after FUEL's yaw planning, simplified).
  const double dt = r.yaw_dt_s;
  const double T = r.trajectory.duration();
  const double rate = p.yaw_rate_max_rps;
  double yaw = wrapAngle(s.yaw_rad);
  r.yaw_rad.clear();
  r.yaw_rad.push_back(yaw);
  double heading = yaw;
  const double extra_max = M_PI / rate + 0.5;
  // When the trajectory passes each viewpoint of pass_yaws (closest approach
  // within 1 m, in order): the yaw turns to the viewpoint's in time and
  // holds it for 0.3 s past it.
  std::vector<std::pair<double, double>> passes;  // (time, yaw)
  {
    double t0 = 0.0;
    for (const PassYaw& py : pass_yaws) {
      double best = kInf, best_t = t0;
      for (double t = t0; t <= T + 1e-9; t += dt) {
        const double d = (r.trajectory.position(std::min(t, T)) - py.position).squaredNorm();
        if (d < best) {
          best = d;
          best_t = t;
        } else if (best < 1.0 && d > best + 1.0) {
          break;  // moving away again
        }
      }
      if (best >= 1.0) break;
      passes.emplace_back(best_t, py.yaw_rad);
      t0 = best_t;
    }
  }
  std::size_t next_pass = 0;
  for (double t = dt;; t += dt) {
    double desired;
    while (next_pass < passes.size() && t > passes[next_pass].first + 0.3) ++next_pass;
    if (t <= T) {
      const Vec3d v = r.trajectory.velocity(t);
      const double vh = std::hypot(v.x(), v.y());
      if (vh > 0.3) heading = std::atan2(v.y(), v.x());
      if (next_pass < passes.size()) {
        const double turn_time = std::abs(wrapAngle(passes[next_pass].second - yaw)) / rate;
        desired = passes[next_pass].first - t < turn_time + 0.3 ? passes[next_pass].second : heading;
      } else {
        const double turn_time = std::abs(wrapAngle(target_yaw - yaw)) / rate;
        desired = (turn_at_end && T - t < turn_time + 0.3) ? target_yaw : heading;
      }
    } else {
      desired = turn_at_end ? target_yaw : heading;
    }
    const double d = wrapAngle(desired - yaw);
    const double step = std::clamp(d, -rate * dt, rate * dt);
    yaw = wrapAngle(yaw + step);
    r.yaw_rad.push_back(yaw);
    if (t > T && (std::abs(wrapAngle(desired - yaw)) < 1e-3 || t > T + extra_max)) break;
    if (t > T + extra_max) break;
  }
}

bool Explorer::Impl::planTrajectory(const VehicleState& s, const std::vector<Vec3d>& path, double target_yaw,
                                    bool target_is_viewpoint, PlanResult& r) {
  if (path.size() < 2) return false;
  const trajectory::DistanceQuery dist = [this](const Vec3d& q) -> std::optional<double> {
    return kd.nearestDistance(q);
  };
  const double v0n = s.velocity.norm(), a0n = s.acceleration.norm();
  const Vec3d v0 = v0n > p.v_max_mps ? Vec3d(s.velocity * (p.v_max_mps / v0n)) : s.velocity;
  const Vec3d a0 = a0n > p.a_max_mps2 ? Vec3d(s.acceleration * (p.a_max_mps2 / a0n)) : s.acceleration;
  const trajectory::BoundaryState start(s.position, v0, a0);

  std::vector<std::vector<Vec3d>> seeds;
  // Shortened between the viewpoints it passes (fly_through), never across
  // them: a tour that comes back near the vehicle would otherwise shorten
  // to the straight segment to its end (measured: a Forest vehicle sat for
  // 80 s at a viewpoint next to it, re-planning the same short hop).
  {
    std::vector<Vec3d> shortened, piece;
    std::size_t next = 0;
    for (std::size_t i = 0; i < path.size(); ++i) {
      piece.push_back(path[i]);
      const bool split = next < pass_yaws.size() && i > 0 && (path[i] - pass_yaws[next].position).norm() < 1e-9;
      if (split || i + 1 == path.size()) {
        if (split) ++next;
        const std::vector<Vec3d> sp = fly_planner.shortenPath(piece);
        shortened.insert(shortened.end(), sp.begin() + (shortened.empty() ? 0 : 1), sp.end());
        piece = {path[i]};
      }
    }
    seeds.push_back(std::move(shortened));
  }
  if (seeds.front().size() != path.size()) seeds.push_back(path);  // else the same polyline
  // A viewpoint sits next to the frontier it observes, often with unknown
  // space right above, below or beside it, within the vehicle's radius:
  // the known-free test below rejects such an arrival (on Forest most of
  // its rejections were in the last metre, moving toward unknown cells).
  // Stop short of it instead, where the vehicle's sphere is in known space:
  // it still sees the frontier, from up to `arrival_backoff_max_m` back.
  for (auto& seed : seeds) backOffArrival(seed, target_is_viewpoint ? &target_yaw : nullptr);
  // The back-off may end the seed before viewpoints it was to pass: those
  // are no longer passed (the pass vertices are kept by the shortening).
  if (!pass_yaws.empty()) {
    const std::vector<Vec3d>& sd = seeds.front();
    std::size_t keep = 0;
    for (const PassYaw& py : pass_yaws) {
      bool on = false;
      for (std::size_t i = 1; i + 1 < sd.size() && !on; ++i) on = (sd[i] - py.position).norm() < 1e-9;
      if (!on) break;
      ++keep;
    }
    pass_yaws.resize(keep);
    r.stats.passed_viewpoints = keep;
  }
  // A vehicle flying across (or away from) the new path cannot turn inside
  // the first spheres of a corridor along it: at 1.5 m/s and 2 m/s^2 it
  // needs 0.6 m to stop, about the radius of a sphere in clutter, and the
  // optimiser then ends outside the corridor (measured on Forest: most
  // optimiser failures had the velocity > 45 deg off the path). This seed
  // first runs out along the current velocity to the stopping point, then
  // rejoins the path, so the corridor holds the braking manoeuvre.
  std::vector<Vec3d> brake_seed = brakingSeed(s.position, v0, seeds.front());
  if (!brake_seed.empty()) {
    const Vec3d d = seeds.front()[1] - s.position;
    const bool far_off = v0.dot(d) < std::cos(M_PI / 4.0) * v0.norm() * d.norm();
    seeds.insert(far_off ? seeds.begin() : seeds.end(), std::move(brake_seed));
  }
  // The escape corridor only helps a vehicle close to an obstacle, or when
  // the corridors themselves could not be built; after optimiser or check
  // failures it would only cost another optimisation.
  const auto start_clearance = kd.nearestDistance(s.position);
  const bool near_obstacle =
      start_clearance && *start_clearance < p.corridor.vehicle_radius_m + p.corridor.min_radius_m + 0.05;
  bool only_corridor_failures = true;
  // Variant 0 is the corridor of the parameters; variant 3 the escape
  // corridor for a vehicle that ended up close to an obstacle (newly sensed,
  // or tracking error): thinner spheres with only the bare vehicle radius
  // subtracted, so the first sphere still exists; the FCL gate below checks
  // the true vehicle sphere against the cells. (Narrower corridors capped at
  // 1 m and 0.5 m, and the other seeds after a seed whose trajectory failed,
  // were tried too: on Forest they rescued 5 of 560 attempts, so a failed
  // target now goes straight to the next target of the tour.)
  enum class Outcome { Accepted, NextSeed, NextVariant };
  bool left_known = false;
  // One seed through corridor, optimiser and the checks; `is_vp`: the seed
  // ends at the viewpoint (else at an intermediate goal, see below).
  const auto trySeed = [&](const std::vector<Vec3d>& seed, const trajectory::SphereCorridorBuilder& builder,
                           bool is_vp) -> Outcome {
    ++r.stats.trajectory_attempts;
    trajectory::CorridorResult cr = builder.build(seed, dist);
    if (!cr) {
      r.message = std::string("corridor: ") + trajectory::toString(cr.status);
      return Outcome::NextSeed;
    }
    only_corridor_failures = false;
    // Shorter than the path: the target lies beyond the horizon.
    const double seed_len = map::pathLength(seed);
    const bool cut = cr.covered_path_length_m + 1e-6 < seed_len - 0.05;
    const Vec3d goal = cut ? cr.end_point : seed.back();
    // A sensor blind below: when the seed itself goes over ground the
    // vehicle has not seen, the optimised trajectory (which follows the
    // seed inside its corridor) fails the below rule of the known-space test
    // below. Measured (Forest/MID360 seed 1, 300 s): of 1,112 such seeds
    // 1,100 were rejected after the optimiser (890 by that rule), 12
    // accepted; those attempts were half of the trajectory stage's time.
    // Rejected here as leaving known space (the known prefix is tried next).
    if (sensor_sees_little_below &&
        seedOverUnseenGround(seed, s.position, cut ? cr.covered_path_length_m : seed_len)) {
      ++r.stats.seed_below_rejections;
      r.message = "leaves known free space (the seed path goes over unseen ground)";
      left_known = true;
      return Outcome::NextVariant;
    }
    trajectory::OptimizeResult opt;
    try {
      opt = optimizer.optimize(cr.corridor, start, trajectory::BoundaryState(goal));
    } catch (const InvalidArgument& e) {
      r.message = std::string("optimizer: ") + e.what();
      return Outcome::NextSeed;
    }
    if (!opt.feasible) {
      char buf[160];
      if (opt.rounds == 0)
        std::snprintf(buf, sizeof buf, "optimizer: %s (boundary state outside the corridor or over the limits)",
                      trajectory::toString(opt.status));
      else
        std::snprintf(buf, sizeof buf,
                      "optimizer: %s after %d rounds (corridor violation %.3f m, speed %.2f m/s, acc %.2f m/s^2)",
                      trajectory::toString(opt.status), opt.rounds, opt.max_corridor_violation_m, opt.max_speed_mps,
                      opt.max_acceleration_mps2);
      r.message = buf;
      return Outcome::NextVariant;
    }
    if (gate.firstCollisionTime(opt.trajectory)) {
      r.message = "collision gate";
      return Outcome::NextVariant;
    }
    // The yaw reference first: the known-space test asks where the sensor
    // looks along the way. Arriving at a viewpoint the vehicle turns to its
    // yaw; at a horizon cut (or an intermediate goal) it faces along the way.
    PlanResult yaw_ref;
    yaw_ref.yaw_dt_s = r.yaw_dt_s;
    yaw_ref.trajectory = opt.trajectory;
    buildYaw(s, target_yaw, is_vp && !cut, yaw_ref);
    if (!trajectoryKnownFree(opt.trajectory, s.position, &yaw_ref)) {
      r.message = "leaves known free space";
      left_known = true;
      return Outcome::NextVariant;
    }
    r.trajectory = std::move(opt.trajectory);
    r.corridor = std::move(cr.corridor);
    r.goal = goal;
    r.stats.horizon_cut = cut;
    r.yaw_rad = std::move(yaw_ref.yaw_rad);
    return Outcome::Accepted;
  };
  for (int variant : {0, 3}) {
    trajectory::SphereCorridorParams cp = p.corridor;
    if (variant == 3) {
      cp.vehicle_radius_m = p.vehicle_radius_m;
      cp.min_radius_m = 0.04;
      cp.sample_step_m = 0.02;
      cp.min_overlap_m = 0.03;
    }
    if (variant == 3 && !near_obstacle && !only_corridor_failures) break;
    const trajectory::SphereCorridorBuilder builder(cp);
    for (const auto& seed : seeds) {
      const Outcome o = trySeed(seed, builder, target_is_viewpoint);
      if (o == Outcome::Accepted) return true;
      if (o == Outcome::NextVariant) break;
    }
  }
  // The path runs through space the vehicle's sphere may not enter yet
  // (free cells next to unknown ones: far, sparsely seen space). Fly the
  // part of it that is known, stopping short of the first such point: the
  // vehicle sees the rest on the way and the next plan continues (without
  // this, a Forest run with 20 m free-space range hovered at the start: all
  // its targets lay beyond such space).
  if (left_known) {
    std::vector<Vec3d> prefix = knownPrefix(fly_planner.shortenPath(path));
    if (prefix.size() >= 2 && map::pathLength(prefix) >= 0.5) {
      const std::string why = r.message;
      if (trySeed(prefix, trajectory::SphereCorridorBuilder(p.corridor), false) == Outcome::Accepted) {
        r.stats.known_prefix = true;
        r.message = "known prefix of the path (beyond it: " + why + ")";
        return true;
      }
      r.message = why + "; known prefix: " + r.message;
    }
  }
  return false;
}

bool Explorer::Impl::seedOverUnseenGround(const std::vector<Vec3d>& seed, const Vec3d& start,
                                          double length_m) const {
  // Half-cell steps, as trajectoryKnownFree samples; its rule, on the seed.
  const double step = 0.5 * p.map_resolution_m;
  double walked = 0.0;
  for (std::size_t i = 1; i < seed.size() && walked < length_m; ++i) {
    const Vec3d a = seed[i - 1], b = seed[i];
    const double len = (b - a).norm();
    for (double t = 0.0; t < len && walked + t < length_m; t += step) {
      const Vec3d q = a + (b - a) * (t / len);
      if (((q - start).norm() > 1.2 || q.z() < start.z() - 0.001) && !belowKnown(q)) return true;
    }
    walked += len;
  }
  return false;
}

bool Explorer::Impl::belowKnown(const Vec3d& q) const {
  // Every cell of the lower half of the vehicle sphere, not the 26 shell
  // points: a sphere of 0.3 m touches cells between them (a MID360 run
  // touched an unseen ground cell 0.25 m from the centre, between the
  // shell points).
  const map::CellKey c = grid.coordToKey(q);
  for (const map::CellKey& o : below_offsets)
    if (grid.isUnknown(map::CellKey(c.x + o.x, c.y + o.y, c.z + o.z))) return false;
  return true;
}

bool Explorer::Impl::shellKnown(const Vec3d& q, const LookWaiver* look, const Vec3d* near_start) const {
  // Every cell the vehicle sphere touches (the cell's box within
  // vehicle_radius_m of q), not 26 points on its shell: a sphere of 0.3 m
  // touches cells between those points (a Building/AVIA run with the
  // coverage-weighted gain hit an unseen wall cell 0.25 m beside the centre
  // that no shell point fell in). Unknown cells for which *look is true
  // are excepted.
  const map::CellKey c = grid.coordToKey(q);
  const double res = p.map_resolution_m, h = 0.5 * res;
  const double r2 = p.vehicle_radius_m * p.vehicle_radius_m;
  const Vec3d rel = q - grid.keyToCoord(c);  // q within its cell, |rel_i| <= h
  for (const map::CellKey& o : sphere_offsets) {
    const double ox = o.x * res - rel.x(), oy = o.y * res - rel.y(), oz = o.z * res - rel.z();
    const double dx = std::max(0.0, std::abs(ox) - h), dy = std::max(0.0, std::abs(oy) - h),
                 dz = std::max(0.0, std::abs(oz) - h);
    if (dx * dx + dy * dy + dz * dz > r2) continue;  // the sphere does not reach this cell
    const map::CellKey k(c.x + o.x, c.y + o.y, c.z + o.z);
    if (!grid.isUnknown(k)) continue;
    if (look && (*look)(k)) continue;
    if (near_start) {
      // Excepted: cells above or below the sensor's vertical field of view
      // (its blind cones over and under a hovering vehicle: AVIA beyond
      // +-38.6 deg, MID360 below -7 deg), and cells the vehicle sphere at
      // the start touches, or nearly (within a cell): the vehicle is already
      // there.
      const double elev = std::atan2(oz, std::hypot(ox, oy));
      if (elev < sensor_lowest_rad || elev > sensor_highest_rad) continue;
      const Vec3d g = ((*near_start - grid.keyToCoord(k)).cwiseAbs().array() - h).cwiseMax(0.0);
      if (g.squaredNorm() <= (p.vehicle_radius_m + res) * (p.vehicle_radius_m + res)) continue;
    }
    return false;
  }
  return true;
}

std::vector<Vec3d> Explorer::Impl::knownPrefix(const std::vector<Vec3d>& path) const {
  // Half-cell steps from the start; beyond the start waiver (1.2 m) each
  // point must be free with every cell of the vehicle sphere known (and
  // known below for a sensor that sees little below). Cut 0.5 m before the
  // first point that is not (the smooth trajectory strays from the seed).
  const double step = 0.5 * p.map_resolution_m, back = 0.5;
  const Vec3d start = path.front();
  double walked = 0.0, cut_at = -1.0;
  for (std::size_t i = 1; i < path.size() && cut_at < 0.0; ++i) {
    const Vec3d a = path[i - 1], b = path[i];
    const double len = (b - a).norm();
    for (double t = 0.0; t < len; t += step) {
      const Vec3d q = a + (b - a) * (t / len);
      const bool near = (q - start).norm() <= 1.2;
      if (near && (q - start).norm() <= 0.6) continue;  // trajectoryKnownFree's start cell tolerance
      if (!grid.isFree(q) || !shellKnown(q, nullptr, near ? &start : nullptr) ||
          (sensor_sees_little_below && !near && !belowKnown(q))) {
        cut_at = walked + t - back;
        break;
      }
    }
    walked += len;
  }
  if (cut_at < 0.0) return {};  // the whole path is known: nothing to shorten
  std::vector<Vec3d> out{start};
  double acc = 0.0;
  for (std::size_t i = 1; i < path.size(); ++i) {
    const double len = (path[i] - path[i - 1]).norm();
    if (acc + len >= cut_at) {
      if (cut_at > acc) out.push_back(path[i - 1] + (path[i] - path[i - 1]) * ((cut_at - acc) / len));
      break;
    }
    out.push_back(path[i]);
    acc += len;
  }
  return out;
}

void Explorer::Impl::backOffArrival(std::vector<Vec3d>& seed, const double* arrive_yaw) const {
  // At the end the vehicle faces arrive_yaw: the cells in view from there
  // (trajectoryKnownFree asks the same of the yaw along the way).
  Vec3d at = Vec3d::Zero();
  const LookWaiver in_view = [&](const map::CellKey& k) {
    return sensor_model.inView(at, *arrive_yaw, grid.keyToCoord(k));
  };
  const auto known = [&](const Vec3d& q) {
    at = q;
    return grid.isFree(q) && shellKnown(q, arrive_yaw ? &in_view : nullptr);
  };
  if (seed.size() < 2 || known(seed.back())) return;
  // Walk back along the polyline in half-cell steps.
  const double step = 0.5 * p.map_resolution_m;
  double walked = 0.0;
  for (std::size_t i = seed.size() - 1; i >= 1; --i) {
    const Vec3d a = seed[i], b = seed[i - 1];
    const double len = (a - b).norm();
    for (double t = step; t <= len + 1e-9; t += step) {
      if (walked + t > p.arrival_backoff_max_m) return;
      const Vec3d q = a + (b - a) * (t / len);
      if (known(q)) {
        seed.resize(i);
        if ((q - seed.back()).norm() > 1e-6) seed.push_back(q);
        return;
      }
    }
    walked += len;
  }
}

std::vector<Vec3d> Explorer::Impl::brakingSeed(const Vec3d& pos, const Vec3d& v0,
                                               const std::vector<Vec3d>& path) {
  const double v = v0.norm();
  if (v < 0.3 || path.size() < 2) return {};
  const Vec3d d = path[1] - pos;
  const double dn = d.norm();
  // Within 30 deg of the path the plain corridor holds the turn.
  if (dn < 1e-6 || v0.dot(d) > std::cos(M_PI / 6.0) * v * dn) return {};
  const double stop_m = 1.2 * v * v / (2.0 * p.a_max_mps2) + 0.1;
  const Vec3d ps = pos + v0 * (stop_m / v);
  if (!fly_planner.segmentFree(pos, ps)) return {};
  std::vector<Vec3d> seed = {pos, ps};
  // Rejoin at the furthest of the next few path vertices seen from ps, else
  // turn back to the start of the path.
  const std::size_t last = std::min<std::size_t>(path.size() - 1, 4);
  std::size_t k = 0;
  for (std::size_t j = last; j >= 1 && k == 0; --j)
    if (fly_planner.segmentFree(ps, path[j])) k = j;
  if (k == 0) {
    seed.push_back(pos);
    k = 1;
  }
  seed.insert(seed.end(), path.begin() + static_cast<std::ptrdiff_t>(k), path.end());
  return seed;
}

bool Explorer::Impl::turnToLook(const VehicleState& s, const std::vector<Vec3d>& path, PlanResult& r) {
  // A hovering vehicle whose path leads sideways or backwards cannot fly
  // it: the sphere would enter cells its forward-looking sensor has not
  // seen (the known-space test rejects it). It turns in place to face the
  // path first (without this, a vehicle in the small-room test that had
  // only looked ahead never moved). Only when slow, and for a turn > 0.3 rad.
  if (s.velocity.norm() > 0.2 || path.size() < 2) return false;
  Vec3d dir = Vec3d::Zero();
  for (std::size_t i = 1; i < path.size(); ++i) {
    dir = path[i] - s.position;
    dir.z() = 0.0;
    if (dir.norm() > 0.3) break;
  }
  if (dir.norm() < 1e-6) return false;
  const double yaw = std::atan2(dir.y(), dir.x());
  const double turn = std::abs(wrapAngle(yaw - s.yaw_rad));
  if (turn < 0.3) return false;
  trajectory::Trajectory::Coefficients c = trajectory::Trajectory::Coefficients::Zero();
  c.col(0) = s.position;
  r.trajectory = trajectory::Trajectory({turn / p.yaw_rate_max_rps + 0.3}, {c});
  r.corridor = trajectory::Corridor();
  r.goal = s.position;
  r.stats.turn_in_place = true;
  buildYaw(s, yaw, true, r);
  return true;
}

bool Explorer::Impl::brakeTrajectory(const VehicleState& s, PlanResult& r) {
  // Come to rest on the current line of flight if that is safe.
  const double v = s.velocity.norm();
  if (v < 0.2) return false;
  const double d = v * v / (2.0 * 0.8 * p.a_max_mps2) + 0.2;
  const std::vector<Vec3d> line = {s.position, s.position + s.velocity * (d / v)};
  const trajectory::DistanceQuery dist = [this](const Vec3d& q) -> std::optional<double> {
    return kd.nearestDistance(q);
  };
  const trajectory::CorridorResult cr = corridor_builder.build(line, dist);
  // The brake found: it is the plan's trajectory, holding the yaw.
  const auto adopt = [&](trajectory::Trajectory tr, const trajectory::Corridor& corridor, const Vec3d& goal) {
    r.trajectory = std::move(tr);
    r.corridor = corridor;
    r.goal = goal;
    buildYaw(s, s.yaw_rad, false, r);
    return true;
  };
  if (cr) {
    trajectory::OptimizeResult opt;
    try {
      opt = optimizer.optimize(cr.corridor, trajectory::BoundaryState(s.position, s.velocity, s.acceleration),
                               trajectory::BoundaryState(cr.end_point));
    } catch (const InvalidArgument&) {
      opt.feasible = false;
    }
    if (opt.feasible && !gate.firstCollisionTime(opt.trajectory) &&
        trajectoryKnownFree(opt.trajectory, s.position, nullptr))
      return adopt(std::move(opt.trajectory), cr.corridor, cr.end_point);
  }
  // No corridor along the line of flight (the vehicle is close to an
  // obstacle): the shortest stop one quintic piece gives within a_max, with
  // the same two checks.
  const Vec3d a0 = s.acceleration.allFinite() ? s.acceleration : Vec3d::Zero();
  for (double T = 1.5 * v / p.a_max_mps2 + 0.2; T < 4.0 * v / p.a_max_mps2 + 2.0; T *= 1.2) {
    const Vec3d end = s.position + s.velocity * (0.5 * T);  // decelerating from v to rest: mean speed v/2
    trajectory::Trajectory tr = quinticToRest(s.position, s.velocity, a0, end, T);
    if (tr.maxAcceleration(0.02) > p.a_max_mps2 * 1.02) continue;
    if (gate.firstCollisionTime(tr) || !trajectoryKnownFree(tr, s.position, nullptr)) break;
    return adopt(std::move(tr), trajectory::Corridor(), end);
  }
  // A sensor blind below, descending over cells it has not seen: every stop
  // sinks below the start, and the below rule (no lower than the start
  // without known cells below) rejects each stop above. Without a brake the
  // plan would leave the vehicle moving with nothing to fly (a Failed plan
  // of a vehicle pushed off its trajectory while descending, in the
  // blind-below test). The stop that sinks least: back to the start's
  // height at rest within Tz, as short as a_max allows, while the
  // horizontal motion stops along its line over T (levelStop); the sink is
  // allowed up to vz^2 / a_max + 2 cm (braking the vertical speed at half
  // a_max), and every other check holds.
  if (sensor_sees_little_below && s.velocity.z() < -0.05) {
    const double vz = -s.velocity.z();
    const double slack = vz * vz / p.a_max_mps2 + 0.02;
    const double vh = std::hypot(s.velocity.x(), s.velocity.y());
    for (double T = 1.5 * vh / p.a_max_mps2 + 0.3; T < 4.0 * v / p.a_max_mps2 + 2.0; T *= 1.2) {
      // Per T the shortest Tz within a_max sinks least; a longer T leaves
      // more of a_max to the vertical stop.
      for (double Tz = 1.5 * vz / p.a_max_mps2 + 0.1; Tz < T; Tz *= 1.2) {
        trajectory::Trajectory tr = levelStop(s.position, s.velocity, a0, T, Tz);
        if (tr.maxAcceleration(0.02) > p.a_max_mps2 * 1.02) continue;
        if (gate.firstCollisionTime(tr) || !trajectoryKnownFree(tr, s.position, nullptr, slack)) break;
        r.stats.level_brake = true;
        const Vec3d goal = tr.position(tr.duration());
        return adopt(std::move(tr), trajectory::Corridor(), goal);
      }
    }
  }
  return false;
}

bool Explorer::Impl::currentTrajectoryHolds(const VehicleState& s) const {
  if (!has_traj || traj_blocked) return false;
  const double tau = s.stamp_s - current.start_time_s;
  const double T = current.trajectory.duration();
  if (!(tau >= 0.0) || tau >= T) return false;
  if ((s.position - current.trajectory.position(tau)).norm() > 0.5) return false;
  return !gate.firstCollisionTime(current.trajectory, tau);
}

bool Explorer::Impl::escapeTrajectory(const VehicleState& s, PlanResult& r) {
  const auto d0 = kd.nearestDistance(s.position);
  if (!d0) return false;  // no obstacle at all: nothing to escape from
  // The escape may not bring the vehicle closer to the nearest occupied
  // cell centre than it is now (a little slack for the sampling), unless it
  // is already clear there.
  const double clear_m = p.vehicle_radius_m + 0.87 * p.map_resolution_m;
  // A sensor blind below: no lower than the start without known cells below
  // (trajectoryKnownFree's below rule near the start; its rule beyond 1.2 m,
  // known cells below even when level, is not applied to an escape, which
  // ends within 1.5 m). Without it a Forest/MID360 vehicle (seed 4, 480 s), descending
  // when a cell beside it turned occupied, was flown down 0.8 m in 17
  // successive escapes onto ground it had never seen.
  const auto safeAt = [&](const Vec3d& q) {
    if (!grid.isFree(q)) return false;
    if (sensor_sees_little_below && q.z() < s.position.z() - 0.001 && !belowKnown(q)) return false;
    const auto d = kd.nearestDistance(q);
    return !d || *d >= clear_m || *d >= *d0 - 0.02;
  };
  // Candidates: free cells within 1.5 m whose vehicle sphere is clear of
  // occupied cells (the FCL gate) and that A* can start from, nearest first.
  const double res = p.map_resolution_m;
  const int n = static_cast<int>(std::ceil(1.5 / res));
  const map::CellKey c = grid.coordToKey(s.position);
  std::vector<std::pair<double, Vec3d>> cand;
  for (int dx = -n; dx <= n; ++dx)
    for (int dy = -n; dy <= n; ++dy)
      for (int dz = -n; dz <= n; ++dz) {
        const Vec3d q = grid.keyToCoord(map::CellKey(c.x + dx, c.y + dy, c.z + dz));
        const double d = (q - s.position).squaredNorm();
        if (d > 1.5 * 1.5 || !p.box.contains(q) || !grid.isFree(q)) continue;
        cand.emplace_back(d, q);
      }
  std::sort(cand.begin(), cand.end(), [](const auto& a, const auto& b) {
    if (a.first != b.first) return a.first < b.first;
    return std::lexicographical_compare(a.second.data(), a.second.data() + 3, b.second.data(), b.second.data() + 3);
  });
  const Vec3d v0 = s.velocity;
  const Vec3d a0 = s.acceleration.allFinite() ? s.acceleration : Vec3d::Zero();
  const double v_esc = std::min(0.5, p.v_max_mps);
  int tried = 0;
  for (const auto& [d2, q] : cand) {
    if (!fly_planner.segmentFree(q, q) || gate.inCollision(q)) continue;
    // The straight segment first (cheap), then the trajectory itself.
    const double len = std::sqrt(d2);
    bool ok = true;
    // (From the first step on: the start itself may be in an occupied cell.)
    for (double u = 0.5 * res; u <= len && ok; u += 0.5 * res) ok = safeAt(s.position + (q - s.position) * (u / len));
    if (!ok) continue;
    if (++tried > 20) break;
    // Slow: at most v_esc on the way out (and a_max), starting from the
    // vehicle's state.
    double T = std::max(0.8, 1.875 * len / v_esc + v0.norm() / p.a_max_mps2);
    trajectory::Trajectory tr;
    bool fits = false;
    for (int it = 0; it < 12 && !fits; ++it, T *= 1.25) {
      tr = quinticToRest(s.position, v0, a0, q, T);
      fits = tr.maxSpeed(0.02) <= std::max(v_esc, 1.05 * v0.norm()) && tr.maxAcceleration(0.02) <= p.a_max_mps2;
    }
    if (!fits) continue;
    const double Te = tr.duration();
    for (double t = 0.02; t <= Te + 1e-9 && ok; t += 0.02) ok = safeAt(tr.position(std::min(t, Te)));
    if (!ok) continue;
    r.trajectory = std::move(tr);
    r.corridor = trajectory::Corridor();
    r.goal = q;
    r.stats.escape = true;
    buildYaw(s, s.yaw_rad, true, r);
    return true;
  }
  return false;
}

}  // namespace explorer
}  // namespace bubble
