// NAMED BASELINE (benchmarks only): the bubble::atsp solver as of session 4
// (main at c8e866f), unchanged except for the namespace bubble::atsp_s4, so
// bench_atsp can time it against the current solver in the same run.
// bubble::atsp — asymmetric travelling salesman on a dense cost matrix.
//
// The global tour of Bubble Explorer (paper Sec. IV-C, as in FUEL) visits the
// n_q best viewpoints starting at the vehicle and never returns: an *open*
// asymmetric TSP. FUEL writes it to files and runs LKH; this component solves
// it in memory:
//   * n <= AtspParams::exact_max_n: Held–Karp dynamic programming
//     (Held & Karp 1962), proven optimal;
//   * larger n: an LKH-style iterated local search working directly on the
//     directed tour (no reversals): greedy construction on candidate edges,
//     variable-depth moves chained LK-style: the reversal-free segment swap
//     ("or-3opt", which contains Or-opt segment insertion) and the 2-opt
//     segment reversal (exact O(1) gain from prefix sums, for near-symmetric
//     costs), the 3-opt move that moves a segment in front of t2 reversed,
//     plus Or-opt (single nodes; 2-3 nodes reversed); AP-reduced-cost candidate lists, a
//     don't-look-bit queue, and multi-trial search with
//     local reversal-free double-bridge kicks (Martin, Otto & Felten 1991;
//     Johnson & McGeoch 2002 "Experimental analysis of heuristics for the ATSP").
//
//   Eigen::MatrixXd c = ...;                       // c(i, j): cost from i to j
//   bubble::atsp::TourResult r = bubble::atsp::solveOpenTour(c, /*start=*/0);
//   if (r.status == bubble::atsp::TourStatus::Infeasible) { ... }
//   for (int v : r.order) { ... }                  // r.order[0] == 0
//
// Costs: row = from, column = to. Entries may be +infinity (forbidden edge);
// the diagonal is ignored. NaN or -infinity off the diagonal is bad input.
// Threading: the free functions are reentrant (no global state). An AtspSolver
// keeps buffers between calls and must not be shared between threads: use one
// per thread.
#pragma once

#include <cstdint>
#include <limits>
#include <vector>

#include <Eigen/Core>

namespace bubble::atsp_s4 {

/// Outcome of a solve. Exceptions are for bad input only (InvalidArgument).
enum class TourStatus {
  Optimal,       ///< proven optimal (exact solver, or heuristic reached params.target_cost's bound)
  Heuristic,     ///< best tour of the heuristic after its trial budget
  Infeasible,    ///< no tour avoiding the forbidden (+inf) edges was found (proven when exact)
  Timeout,       ///< time budget ran out first; the best tour found so far is returned
  InvalidInput,  ///< reserved for callers that map exceptions to a status; never returned here
};
const char* toString(TourStatus status);

struct AtspParams {
  /// Trials (kick + local search) of the heuristic; 0 = automatic,
  /// max(min_auto_trials, trials_per_node * n).
  int max_trials = 0;
  int min_auto_trials = 100;      ///< [1, ...) floor of the automatic trial count
  int trials_per_node = 50;       ///< [1, ...) automatic trial count per node
  /// Stop after this many consecutive trials without improvement; 0 = never.
  int max_stall_trials = 0;
  /// Start a new run (randomised greedy tour) after this many trials without
  /// improving the current run; 0 = automatic, min(max(50, 2n), max(25, n²/36, T/8))
  /// for a budget of T trials (frequent restarts pay off on small budgets).
  int restart_stall_trials = 0;
  /// [0, inf) randomisation of a restart's greedy tour: each candidate edge's
  /// key gets up to restart_noise x the mean candidate reduced cost added.
  double restart_noise = 3.0;
  /// Wall-clock budget of one solve, seconds (> 0). On expiry: Timeout + best tour.
  double time_limit_s = 10.0;
  std::uint64_t seed = 1;         ///< every random choice derives from this
  int exact_max_n = 13;           ///< [0, 16] Held–Karp for n <= this (memory 2^(n-1)(n-1) doubles)
  int candidates = 8;             ///< [1, 64] out-candidates per node (k cheapest edges)
  /// [1, 64] candidates of the second node tried for the second new edge of a
  /// segment swap (capped at `candidates`): the inner loop of the search.
  int inner_candidates = 5;
  /// [0, 64] in-candidates of t2 tried by the 3-opt move that moves a segment
  /// of any length in front of t2, reversed; 0 = move off. Off by default
  /// (the TSPLIB budget was tuned without it), on (3) in replanning().
  int in_candidates = 0;
  /// Or-opt of single nodes in the insertion pass; off by default, on in
  /// replanning(). With in_candidates 0 this is the session-3 search.
  bool forward_insertion = false;
  int kick_window = 40;           ///< [4, ...) tour positions a kick may span (locality)
  /// [1, 10] steps of the LK-style chain (segment swaps and 2-opt
  /// reversals); a chain of s segment swaps is a sequential (2s+1)-opt
  /// reversal-free move. For open tours of n ~ 30 under a millisecond,
  /// max_depth = 1 with max_trials ~ 7n is the better trade-off
  /// (docs/benchmarks.md, "## atsp").
  int max_depth = 3;
  /// Stop as soon as a tour with cost <= target_cost is found (like LKH's
  /// OPTIMUM); the default -inf disables it. Status is then Optimal if
  /// target_is_lower_bound, else Heuristic.
  double target_cost = -std::numeric_limits<double>::infinity();
  bool target_is_lower_bound = false;

  /// Throws bubble::InvalidArgument naming the field ("AtspParams.candidates").
  void validate() const;

  /// Budget for a planner that solves an open tour every cycle (n ~ 10..60):
  /// max_depth 1 and 5 trials per node (>= 100), in_candidates 3 and
  /// forward_insertion on, restarts automatic
  /// (docs/atsp.md, "Choosing a budget"); n <= exact_max_n stays exact.
  /// At n = 30 (150 trials) about 96.5% of path-like instances end at the
  /// best-known tour (docs/benchmarks.md, "## atsp"). Set seed and
  /// time_limit_s as needed.
  static AtspParams replanning();
};

struct TourResult {
  TourStatus status = TourStatus::InvalidInput;
  /// Visiting order. Open tour: order[0] == start. Closed tour: order[0] == 0,
  /// the closing edge order.back() -> order.front() is implied.
  std::vector<int> order;
  /// Cost in the caller's units (+inf when Infeasible and the tour uses a forbidden edge).
  double cost = std::numeric_limits<double>::infinity();
  int trials = 0;                 ///< heuristic trials run (0 for the exact solver)
  int improvements = 0;           ///< trials that improved the best tour
  int restarts = 0;               ///< new runs started from a fresh construction
  double time_s = 0.0;            ///< wall-clock time of the solve
  double time_to_best_s = 0.0;    ///< when the returned tour was first found
  bool exact = false;             ///< solved by Held–Karp

  explicit operator bool() const {
    return status == TourStatus::Optimal || status == TourStatus::Heuristic ||
           status == TourStatus::Timeout;
  }
};

/// Reusable solver: keeps its work buffers between calls (no allocation after
/// the first call of a given size). One instance per thread.
class AtspSolver {
 public:
  explicit AtspSolver(const AtspParams& params = {});
  ~AtspSolver();
  AtspSolver(AtspSolver&&) noexcept;
  AtspSolver& operator=(AtspSolver&&) noexcept;
  AtspSolver(const AtspSolver&) = delete;
  AtspSolver& operator=(const AtspSolver&) = delete;

  const AtspParams& params() const { return params_; }
  void setParams(const AtspParams& params);  ///< validates

  TourResult solveOpenTour(const Eigen::MatrixXd& costs, int start);
  TourResult solveClosedTour(const Eigen::MatrixXd& costs);
  TourResult solveOpenTour(const Eigen::MatrixXi& costs, int start);
  TourResult solveClosedTour(const Eigen::MatrixXi& costs);

 private:
  struct Impl;
  AtspParams params_;
  Impl* impl_;  // owned; pimpl keeps buffers and the search out of the header
};

/// Open tour: order[0] == start, every node once, no return edge in the cost.
TourResult solveOpenTour(const Eigen::MatrixXd& costs, int start, const AtspParams& params = {});
/// Closed tour (classic ATSP): a cycle listed from node 0; cost includes the closing edge.
TourResult solveClosedTour(const Eigen::MatrixXd& costs, const AtspParams& params = {});
/// Integer matrices (e.g. TSPLIB); converted exactly to double (|c| < 2^53).
TourResult solveOpenTour(const Eigen::MatrixXi& costs, int start, const AtspParams& params = {});
TourResult solveClosedTour(const Eigen::MatrixXi& costs, const AtspParams& params = {});

/// Held–Karp dynamic programming, O(2^n n^2) time, O(2^n n) memory: the exact
/// closed-tour optimum. Throws InvalidArgument for n > 20. Status Optimal or
/// Infeasible. Used automatically for small n and as a test oracle.
TourResult solveClosedTourExact(const Eigen::MatrixXd& costs);
TourResult solveOpenTourExact(const Eigen::MatrixXd& costs, int start);

/// Cost of a closed tour (closing edge included) or an open path (not included).
/// +inf if it uses a forbidden edge. Throws InvalidArgument if `order` is not a
/// permutation of 0..n-1.
double closedTourCost(const Eigen::MatrixXd& costs, const std::vector<int>& order);
double openTourCost(const Eigen::MatrixXd& costs, const std::vector<int>& order);

}  // namespace bubble::atsp_s4
