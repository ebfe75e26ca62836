// ExplorerSimAgent — bubble::explorer::Explorer driven by the closed-loop
// simulator (bubble::sim::ExplorationAgent). Used by bubble_sim (through
// makeAgent() in bubble_sim_agent.cpp) and by tests/explorer.
//
// The adapter only translates: scans go to Explorer::addScan, plan() results
// become ReferenceTrajectory objects that sample the optimised trajectory and
// its yaw reference, and isKnown() reads the explorer's own grid (never the
// ground truth). One policy lives here, not in the library: a run is over
// when the explorer reports Finished, or when it has reported
// NoReachableFrontier for `finish_after_unreachable_s` of simulated time in a
// row (10 s; the frontier
// left is out of reach of the known free space, e.g. behind furniture).
#pragma once

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <utility>

#include "bubble/explorer/explorer.hpp"
#include "bubble/sim/agent.hpp"

namespace bubble_examples {

class ExplorerSimAgent : public bubble::sim::ExplorationAgent {
 public:
  explicit ExplorerSimAgent(const bubble::explorer::ExplorerParams& params, double finish_after_unreachable_s = 10.0)
      : explorer_(params), finish_after_s_(finish_after_unreachable_s), debug_(debugRequested()) {}

  /// BUBBLE_EXPLORER_DEBUG set to anything but "" or "0" prints a line per plan.
  static bool debugRequested() {
    const char* v = std::getenv("BUBBLE_EXPLORER_DEBUG");
    return v != nullptr && v[0] != '\0' && !(v[0] == '0' && v[1] == '\0');
  }

  void addScan(const bubble::PointCloud& scan) override { explorer_.addScan(scan); }

  bubble::sim::AgentCommand plan(const bubble::VehicleState& state) override {
    using bubble::explorer::PlanStatus;
    using bubble::sim::AgentStatus;
    auto r = std::make_shared<bubble::explorer::PlanResult>(explorer_.plan(state));
    timings_ = r->timings;
    if (debug_) {
      std::fprintf(stderr,
                   "plan t=%.2f %s clusters %zu vps %zu queue %zu astar %zu straight %zu cached %zu unreach %zu "
                   "attempts %zu path %.1f pass %zu cut %d prefix %d reloc %d | fr %.1f vp %.1f cm %.1f tsp %.1f traj %.1f ms %s\n",
                   state.stamp_s, bubble::explorer::toString(r->status), r->stats.clusters, r->stats.viewpoints,
                   r->stats.queue_size, r->stats.astar_calls, r->stats.straight_line_costs, r->stats.cached_costs,
                   r->stats.unreachable, r->stats.trajectory_attempts, r->stats.path_length_m, r->stats.passed_viewpoints,
                   int(r->stats.horizon_cut), int(r->stats.known_prefix), int(r->stats.relocating), 1e3 * r->timings.get("frontier"), 1e3 * r->timings.get("viewpoints"),
                   1e3 * r->timings.get("cost_matrix"), 1e3 * r->timings.get("tsp"),
                   1e3 * r->timings.get("trajectory"), r->message.c_str());
      if (!r->tour.empty())
        std::fprintf(stderr,
                     "   at %.2f %.2f %.2f -> target %.2f %.2f %.2f yaw %.2f cov %zu r %.2f cluster %llu | T %.2f "
                     "goal %.2f %.2f %.2f\n",
                     state.position.x(), state.position.y(), state.position.z(), r->tour[0].position.x(),
                     r->tour[0].position.y(), r->tour[0].position.z(), r->tour[0].yaw_rad, r->tour[0].coverage,
                     r->tour[0].sphere_radius_m, (unsigned long long)r->tour[0].cluster_id, r->trajectory.duration(),
                     r->goal.x(), r->goal.y(), r->goal.z());
    }
    last_status_ = r->status;
    bubble::sim::AgentCommand cmd;
    for (const auto& v : r->tour) cmd.tour.push_back(v.position);
    if (!r->tour.empty()) cmd.target = r->tour.front().position;
    if (r->status != PlanStatus::NoReachableFrontier)
      unreachable_since_s_ = -1.0;
    else if (unreachable_since_s_ < 0.0)
      unreachable_since_s_ = state.stamp_s;
    switch (r->status) {
      case PlanStatus::Exploring:
        cmd.status = AgentStatus::Exploring;
        break;
      case PlanStatus::Finished:
        cmd.status = r->hasTrajectory() ? AgentStatus::Exploring : AgentStatus::Finished;
        break;
      case PlanStatus::NoReachableFrontier:
        // It may carry a brake to rest (a moving vehicle whose trajectory
        // no longer holds): fly it.
        cmd.status = state.stamp_s - unreachable_since_s_ >= finish_after_s_ ? AgentStatus::Finished
                     : r->hasTrajectory()                                     ? AgentStatus::Exploring
                                                                              : AgentStatus::NoPlan;
        break;
      default:
        // Failed and StartBlocked may carry a trajectory (a brake to rest,
        // a turn in place, an escape from a blocked start): fly it. Without
        // one the vehicle keeps its reference (the explorer's lastPlan()).
        cmd.status = r->hasTrajectory() ? AgentStatus::Exploring : AgentStatus::NoPlan;
        break;
    }
    if (r->hasTrajectory()) cmd.reference = toReference(r);
    return cmd;
  }

  bool needsReplan(const bubble::VehicleState& state, double t_s) override {
    return explorer_.needsReplan(state, t_s);
  }
  bool isKnown(const bubble::Vec3d& cell_centre) const override { return explorer_.isKnown(cell_centre); }
  bubble::StageTimings lastPlanTimings() const override { return timings_; }

  const bubble::explorer::Explorer& explorer() const { return explorer_; }
  bubble::explorer::Explorer& explorer() { return explorer_; }
  bubble::explorer::PlanStatus lastStatus() const { return last_status_; }

  /// The reference the simulated vehicle follows: position, velocity and
  /// acceleration of the trajectory, yaw and yaw rate of the yaw reference.
  static bubble::sim::ReferenceTrajectory toReference(std::shared_ptr<const bubble::explorer::PlanResult> r) {
    bubble::sim::ReferenceTrajectory ref;
    ref.start_time_s = r->start_time_s;
    ref.duration_s = r->referenceDuration();
    ref.sample = [r](double t) {
      bubble::VehicleState s;
      const double tt = std::min(t, r->trajectory.duration());
      const auto e = r->trajectory.evaluate(tt);
      s.position = e.position;
      s.velocity = t > r->trajectory.duration() ? bubble::Vec3d::Zero() : e.velocity;
      s.acceleration = t > r->trajectory.duration() ? bubble::Vec3d::Zero() : e.acceleration;
      s.yaw_rad = r->yawAt(t);
      s.yaw_rate_rps = r->yawRateAt(t);
      s.stamp_s = r->start_time_s + t;
      return s;
    };
    return ref;
  }

 private:
  bubble::explorer::Explorer explorer_;
  double finish_after_s_;
  bool debug_ = false;
  double unreachable_since_s_ = -1.0;  ///< stamp of the first NoReachableFrontier in a row
  bubble::StageTimings timings_;
  bubble::explorer::PlanStatus last_status_ = bubble::explorer::PlanStatus::Failed;
};

}  // namespace bubble_examples
