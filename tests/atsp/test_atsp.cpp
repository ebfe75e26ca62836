#include "bubble/atsp/atsp.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <random>

#include "bubble/core/error.hpp"
#include "instances.hpp"

namespace ba = bubble::atsp;

namespace {

const double kInf = std::numeric_limits<double>::infinity();

Eigen::MatrixXd randomCosts(int n, std::mt19937_64& rng, int kind) {
  Eigen::MatrixXd c(n, n);
  std::uniform_real_distribution<double> u(0.0, 100.0);
  std::uniform_int_distribution<int> ui(0, 20);
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) c(i, j) = i == j ? 0.0 : (kind == 0 ? u(rng) : ui(rng));
  return c;
}

bool isPermutation(const std::vector<int>& order, int n) {
  std::vector<int> s = order;
  std::sort(s.begin(), s.end());
  for (int i = 0; i < n; ++i) if (static_cast<int>(s.size()) != n || s[i] != i) return false;
  return true;
}

double bruteClosed(const Eigen::MatrixXd& c) {
  const int n = static_cast<int>(c.rows());
  std::vector<int> p(n);
  std::iota(p.begin(), p.end(), 0);
  double best = kInf;
  do best = std::min(best, ba::closedTourCost(c, p));
  while (std::next_permutation(p.begin() + 1, p.end()));
  return best;
}

}  // namespace

TEST(AtspExact, HeldKarpMatchesBruteForce) {
  std::mt19937_64 rng(11);
  for (int n = 1; n <= 8; ++n) {
    for (int rep = 0; rep < 20; ++rep) {
      const Eigen::MatrixXd c = randomCosts(n, rng, rep % 2);
      const ba::TourResult r = ba::solveClosedTourExact(c);
      ASSERT_EQ(r.status, ba::TourStatus::Optimal);
      ASSERT_TRUE(isPermutation(r.order, n));
      EXPECT_NEAR(r.cost, bruteClosed(c), 1e-9) << "n=" << n;
      EXPECT_NEAR(r.cost, ba::closedTourCost(c, r.order), 1e-9);
    }
  }
}

// The heuristic (exact solver switched off) against Held–Karp on 2000 random
// instances, n in [4, 12], uniform real, small-integer (many ties) and
// path-like costs, closed and open.
TEST(AtspHeuristic, MatchesHeldKarpOnRandomInstances) {
  std::mt19937_64 rng(5);
  ba::AtspParams p;
  p.exact_max_n = 0;
  ba::AtspSolver solver(p);
  int worse = 0, total = 0;
  for (int rep = 0; rep < 2000; ++rep) {
    const int n = 4 + rep % 9;
    const int kind = rep % 3;
    const Eigen::MatrixXd c =
        kind == 2 ? ba::bench::pathLikeCosts(n, 1000 + rep) : randomCosts(n, rng, kind);
    if (rep % 2 == 0) {
      const ba::TourResult h = solver.solveClosedTour(c);
      const ba::TourResult e = ba::solveClosedTourExact(c);
      ASSERT_EQ(h.status, ba::TourStatus::Heuristic);
      ASSERT_TRUE(isPermutation(h.order, n));
      ASSERT_EQ(h.order[0], 0);
      EXPECT_NEAR(h.cost, ba::closedTourCost(c, h.order), 1e-9);
      EXPECT_GE(h.cost, e.cost - 1e-9);
      worse += h.cost > e.cost + 1e-9;
    } else {
      const int start = rep % n;
      const ba::TourResult h = solver.solveOpenTour(c, start);
      const ba::TourResult e = ba::solveOpenTourExact(c, start);
      ASSERT_TRUE(isPermutation(h.order, n));
      ASSERT_EQ(h.order[0], start);
      EXPECT_NEAR(h.cost, ba::openTourCost(c, h.order), 1e-9);
      EXPECT_GE(h.cost, e.cost - 1e-9);
      worse += h.cost > e.cost + 1e-9;
    }
    ++total;
  }
  EXPECT_EQ(worse, 0) << worse << " of " << total << " instances above the Held-Karp optimum";
}

TEST(AtspOpen, StructureAndAutomaticExact) {
  const Eigen::MatrixXd c = ba::bench::pathLikeCosts(30, 3);
  for (int start : {0, 7, 29}) {
    const ba::TourResult r = ba::solveOpenTour(c, start);
    ASSERT_TRUE(static_cast<bool>(r));
    ASSERT_EQ(r.order.size(), 30u);
    EXPECT_EQ(r.order[0], start);
    EXPECT_TRUE(isPermutation(r.order, 30));
    EXPECT_NEAR(r.cost, ba::openTourCost(c, r.order), 1e-9);
    EXPECT_FALSE(r.exact);
    EXPECT_GE(r.trials, 1);
  }
  const Eigen::MatrixXd small = ba::bench::pathLikeCosts(10, 4);
  const ba::TourResult r = ba::solveOpenTour(small, 3);
  EXPECT_TRUE(r.exact);
  EXPECT_EQ(r.status, ba::TourStatus::Optimal);
  EXPECT_EQ(r.order[0], 3);
  // Tiny sizes.
  Eigen::MatrixXd one(1, 1);
  one << 5.0;
  EXPECT_EQ(ba::solveOpenTour(one, 0).order, std::vector<int>{0});
  EXPECT_EQ(ba::solveOpenTour(one, 0).cost, 0.0);
  Eigen::MatrixXd two(2, 2);
  two << 0, 3, 4, 0;
  EXPECT_EQ(ba::solveOpenTour(two, 1).order, (std::vector<int>{1, 0}));
  EXPECT_EQ(ba::solveOpenTour(two, 1).cost, 4.0);
  EXPECT_EQ(ba::solveClosedTour(two).cost, 7.0);
  EXPECT_TRUE(ba::solveClosedTour(Eigen::MatrixXd(0, 0)).order.empty());
}

TEST(AtspForbidden, AvoidsForbiddenEdgesAndReportsInfeasible) {
  // A forced cycle: only i -> i+1 (mod n) is allowed; the heuristic must find it.
  for (int n : {6, 20, 50}) {
    Eigen::MatrixXd c = Eigen::MatrixXd::Constant(n, n, kInf);
    for (int i = 0; i < n; ++i) c(i, (i + 1) % n) = 1.0 + i % 3;
    ba::AtspParams p;
    p.exact_max_n = 0;
    const ba::TourResult r = ba::solveClosedTour(c, p);
    ASSERT_EQ(r.status, ba::TourStatus::Heuristic) << "n=" << n;
    EXPECT_TRUE(std::isfinite(r.cost));
    for (int i = 0; i < n; ++i) EXPECT_EQ(r.order[i], i);
  }
  // Node 2 cannot be entered: no tour exists.
  for (int n : {5, 12, 40}) {
    Eigen::MatrixXd c = ba::bench::pathLikeCosts(n, 9);
    for (int i = 0; i < n; ++i) c(i, 2) = kInf;
    const ba::TourResult r = ba::solveClosedTour(c);
    EXPECT_EQ(r.status, ba::TourStatus::Infeasible) << "n=" << n;
    EXPECT_TRUE(std::isinf(r.cost));
    EXPECT_TRUE(isPermutation(r.order, n));
    // The open tour starting at 2 never enters it: feasible.
    const ba::TourResult o = ba::solveOpenTour(c, 2);
    EXPECT_NE(o.status, ba::TourStatus::Infeasible);
    EXPECT_TRUE(std::isfinite(o.cost));
  }
  // Everything forbidden.
  const Eigen::MatrixXd all = Eigen::MatrixXd::Constant(30, 30, kInf);
  EXPECT_EQ(ba::solveClosedTour(all).status, ba::TourStatus::Infeasible);
  // Random sparse forbidden sets against Held–Karp: feasibility must agree.
  std::mt19937_64 rng(3);
  std::bernoulli_distribution forbid(0.5);
  ba::AtspParams p;
  p.exact_max_n = 0;
  int agree = 0;
  for (int rep = 0; rep < 200; ++rep) {
    const int n = 5 + rep % 7;
    Eigen::MatrixXd c = randomCosts(n, rng, 0);
    for (int i = 0; i < n; ++i)
      for (int j = 0; j < n; ++j) if (i != j && forbid(rng)) c(i, j) = kInf;
    const ba::TourResult e = ba::solveClosedTourExact(c);
    const ba::TourResult h = ba::solveClosedTour(c, p);
    agree += (e.status == ba::TourStatus::Infeasible) == (h.status == ba::TourStatus::Infeasible);
    if (e.status == ba::TourStatus::Optimal && h.status != ba::TourStatus::Infeasible) {
      EXPECT_NEAR(h.cost, e.cost, 1e-9);
    }
  }
  EXPECT_EQ(agree, 200);
}

TEST(AtspDeterminism, SameSeedSameTourDifferentSeedsStillValid) {
  const Eigen::MatrixXd c = ba::bench::pathLikeCosts(80, 21);
  ba::AtspParams p;
  p.max_trials = 300;
  p.seed = 42;
  const ba::TourResult a = ba::solveClosedTour(c, p);
  ba::AtspSolver solver(p);
  solver.solveClosedTour(ba::bench::pathLikeCosts(40, 1));  // buffers reused across sizes
  const ba::TourResult b = solver.solveClosedTour(c);
  EXPECT_EQ(a.order, b.order);
  EXPECT_EQ(a.cost, b.cost);
  EXPECT_EQ(a.trials, b.trials);
  p.seed = 43;
  const ba::TourResult d = ba::solveClosedTour(c, p);
  EXPECT_TRUE(isPermutation(d.order, 80));
  EXPECT_NEAR(d.cost, a.cost, 0.05 * a.cost);
}

TEST(AtspBudget, TimeLimitGivesTimeoutWithValidTour) {
  const Eigen::MatrixXd c = ba::bench::pathLikeCosts(200, 2);
  ba::AtspParams p;
  p.max_trials = 100000000;
  p.time_limit_s = 0.02;
  const ba::TourResult r = ba::solveClosedTour(c, p);
  EXPECT_EQ(r.status, ba::TourStatus::Timeout);
  EXPECT_TRUE(static_cast<bool>(r));
  EXPECT_TRUE(isPermutation(r.order, 200));
  EXPECT_LT(r.time_s, 1.0);
  // A target cost stops the search early.
  ba::AtspParams q;
  q.target_cost = kInf;
  EXPECT_EQ(ba::solveClosedTour(c, q).trials, 1);
}

TEST(AtspInput, BadInputThrowsNamingTheArgument) {
  auto throwsWith = [](auto&& f, const std::string& needle) {
    try {
      f();
    } catch (const bubble::InvalidArgument& e) {
      return std::string(e.what()).find(needle) != std::string::npos;
    }
    return false;
  };
  const Eigen::MatrixXd c = ba::bench::pathLikeCosts(5, 1);
  EXPECT_TRUE(throwsWith([] { ba::solveClosedTour(Eigen::MatrixXd(3, 4)); }, "costs"));
  EXPECT_TRUE(throwsWith([&] { ba::solveOpenTour(c, 5); }, "start"));
  EXPECT_TRUE(throwsWith([&] { ba::solveOpenTour(c, -1); }, "start"));
  Eigen::MatrixXd bad = c;
  bad(1, 3) = std::nan("");
  EXPECT_TRUE(throwsWith([&] { ba::solveClosedTour(bad); }, "costs(1, 3)"));
  bad(1, 3) = -kInf;
  EXPECT_TRUE(throwsWith([&] { ba::solveClosedTour(bad); }, "costs(1, 3)"));
  Eigen::MatrixXd diag = c;
  diag(2, 2) = std::nan("");  // diagonal is ignored
  EXPECT_NO_THROW(ba::solveClosedTour(diag));
  ba::AtspParams p;
  p.candidates = 0;
  EXPECT_TRUE(throwsWith([&] { p.validate(); }, "AtspParams.candidates"));
  p = {};
  p.inner_candidates = 65;
  EXPECT_TRUE(throwsWith([&] { p.validate(); }, "AtspParams.inner_candidates"));
  p = ba::AtspParams{};
  p.in_candidates = -1;
  EXPECT_TRUE(throwsWith([&] { p.validate(); }, "AtspParams.in_candidates"));
  p.in_candidates = 65;
  EXPECT_TRUE(throwsWith([&] { p.validate(); }, "AtspParams.in_candidates"));
  p = {};
  p.time_limit_s = 0.0;
  EXPECT_TRUE(throwsWith([&] { ba::AtspSolver s(p); }, "AtspParams.time_limit_s"));
  p = {};
  p.exact_max_n = 17;
  EXPECT_TRUE(throwsWith([&] { ba::solveClosedTour(c, p); }, "AtspParams.exact_max_n"));
  p = {};
  p.max_trials = -1;
  EXPECT_TRUE(throwsWith([&] { p.validate(); }, "AtspParams.max_trials"));
  p = {};
  p.stop_after_agreeing_runs = -1;
  EXPECT_TRUE(throwsWith([&] { p.validate(); }, "AtspParams.stop_after_agreeing_runs"));
  p = {};
  p.restart_noise = -0.5;
  EXPECT_TRUE(throwsWith([&] { p.validate(); }, "AtspParams.restart_noise"));
  p.restart_noise = std::nan("");
  EXPECT_TRUE(throwsWith([&] { ba::AtspSolver s(p); }, "AtspParams.restart_noise"));
  EXPECT_TRUE(throwsWith([] { ba::solveClosedTourExact(Eigen::MatrixXd::Zero(21, 21)); }, "costs"));
  EXPECT_TRUE(throwsWith([&] { ba::closedTourCost(c, {0, 1, 2, 3, 3}); }, "order"));
}

// The sub-millisecond planner configuration (docs/benchmarks.md: max_depth 1,
// 200 trials) on near-symmetric open n = 30 instances: valid open tours, never
// below a long run's cost (the long run is not proven optimal, so compare
// loosely), and within 1% of it on every instance.
// The replanning preset: valid, at most 8 trials per node at n = 30 (the
// agreement stop ends most solves earlier, after at least 4 runs), open tours
// within 1% of a long run on path-like instances.
TEST(AtspOpen, ReplanningPreset) {
  const ba::AtspParams p = ba::AtspParams::replanning();
  EXPECT_NO_THROW(p.validate());
  EXPECT_EQ(p.max_depth, 1);
  EXPECT_EQ(p.stop_after_agreeing_runs, 4);
  int early = 0;
  for (int i = 0; i < 10; ++i) {
    const Eigen::MatrixXd c = ba::bench::pathLikeCosts(30, 3000 + i);
    const ba::TourResult r = ba::solveOpenTour(c, 0, p);
    ASSERT_TRUE(r);
    EXPECT_EQ(r.status, ba::TourStatus::Heuristic);
    EXPECT_LE(r.trials, 240);
    if (r.trials < 240) {
      ++early;
      // Stopped by agreement: 4 runs ended at the best cost, so at least 3
      // restarts, each run given 30 stalled trials unless it re-found the best.
      EXPECT_GE(r.restarts, 3) << "instance " << i;
    }
    EXPECT_EQ(r.order.front(), 0);
    ba::AtspParams lp;
    lp.max_trials = 3000;
    lp.seed = 7;
    const double ref = ba::solveOpenTour(c, 0, lp).cost;
    EXPECT_LE(r.cost, 1.01 * ref) << "instance " << i;
  }
  EXPECT_GE(early, 5);  // the rule stops typical instances before the cap
}

// The agreement stop: off, the budget runs out; on, the same seed gives the
// same (shorter) search every time, also on a reused solver.
TEST(AtspBudget, AgreeingRunsStopEarlyAndDeterministically) {
  const Eigen::MatrixXd c = ba::bench::pathLikeCosts(25, 77);
  ba::AtspParams p = ba::AtspParams::replanning();
  p.max_trials = 2000;
  p.stop_after_agreeing_runs = 0;
  const ba::TourResult full = ba::solveOpenTour(c, 0, p);
  EXPECT_EQ(full.trials, 2000);
  p.stop_after_agreeing_runs = 3;
  ba::AtspSolver solver(p);
  const ba::TourResult a = solver.solveOpenTour(c, 0);
  solver.solveOpenTour(ba::bench::pathLikeCosts(31, 5), 3);
  const ba::TourResult b = solver.solveOpenTour(c, 0);
  EXPECT_LT(a.trials, 2000);
  EXPECT_GE(a.restarts, 2);
  EXPECT_EQ(a.order, b.order);
  EXPECT_EQ(a.trials, b.trials);
  EXPECT_EQ(a.restarts, b.restarts);
  EXPECT_LE(a.cost, 1.01 * full.cost);
}

// The planner's sizes: the explorer solves n = n_q + 1 <= 13 with
// replanning() and Held-Karp only up to 10 nodes. With the exact solver off,
// the preset against Held-Karp on 600 path-like open instances, n = 5..13,
// random starts: valid tours, never below the optimum, and optimal on all but
// a few (1 of these 600 when written; on 1200 solves at n = 13 99.8% optimal,
// where the session-4 fixed budget was optimal on all at 2.3x the time).
TEST(AtspHeuristic, ReplanningPresetAgreesWithHeldKarpAtPlannerSizes) {
  ba::AtspParams p = ba::AtspParams::replanning();
  p.exact_max_n = 0;
  ba::AtspSolver solver(p);
  int worse = 0;
  for (int rep = 0; rep < 600; ++rep) {
    const int n = 5 + rep % 9;
    const Eigen::MatrixXd c = ba::bench::pathLikeCosts(n, 11000 + rep);
    const ba::TourResult h = solver.solveOpenTour(c, rep % n);
    const ba::TourResult e = ba::solveOpenTourExact(c, rep % n);
    ASSERT_TRUE(isPermutation(h.order, n));
    ASSERT_EQ(h.order[0], rep % n);
    EXPECT_NEAR(h.cost, ba::openTourCost(c, h.order), 1e-9);
    EXPECT_GE(h.cost, e.cost - 1e-9);
    worse += h.cost > e.cost + 1e-9;
  }
  EXPECT_LE(worse, 3) << worse << " of 600 above the Held-Karp optimum";
}

TEST(AtspOpen, FastConfigurationStaysCloseToLongRun) {
  ba::AtspParams fast;
  fast.max_trials = 200;
  fast.max_depth = 1;
  ba::AtspParams slow;
  slow.max_trials = 3000;
  slow.seed = 42;
  ba::AtspSolver fs(fast), ss(slow);
  int at_best = 0;
  const int count = 20;
  for (int i = 0; i < count; ++i) {
    const Eigen::MatrixXd c = ba::bench::pathLikeCosts(30, 4000 + i);
    const ba::TourResult f = fs.solveOpenTour(c, 0);
    const ba::TourResult s = ss.solveOpenTour(c, 0);
    ASSERT_TRUE(isPermutation(f.order, 30));
    ASSERT_EQ(f.order[0], 0);
    EXPECT_NEAR(f.cost, ba::openTourCost(c, f.order), 1e-9);
    EXPECT_LE(f.cost, 1.01 * s.cost) << "instance " << i;
    at_best += f.cost <= s.cost + 1e-9;
  }
  EXPECT_GE(at_best, count * 3 / 4);
}

// Small inner candidate lists and deep chains (tentative segment swaps and
// reversals, then undo) still never go below Held–Karp and stay valid.
TEST(AtspHeuristic, DeepChainsWithSmallListsAgreeWithHeldKarp) {
  ba::AtspParams p;
  p.exact_max_n = 0;
  p.max_depth = 6;
  p.inner_candidates = 2;
  p.candidates = 4;
  p.max_trials = 300;
  ba::AtspSolver solver(p);
  int worse = 0;
  for (int rep = 0; rep < 200; ++rep) {
    const int n = 6 + rep % 7;
    const Eigen::MatrixXd c = ba::bench::pathLikeCosts(n, 7000 + rep);
    const ba::TourResult h = solver.solveOpenTour(c, rep % n);
    const ba::TourResult e = ba::solveOpenTourExact(c, rep % n);
    ASSERT_TRUE(isPermutation(h.order, n));
    ASSERT_EQ(h.order[0], rep % n);
    EXPECT_NEAR(h.cost, ba::openTourCost(c, h.order), 1e-9);
    EXPECT_GE(h.cost, e.cost - 1e-9);
    worse += h.cost > e.cost + 1e-9;
  }
  // Four candidates are too few to be exact everywhere; most must still be.
  EXPECT_LE(worse, 20);
}

// The session-4 moves (the reversed segment move from t2's in-candidates,
// Or-opt of single nodes: together at depth 1 and 3, the segment move alone)
// and the session-3 search without them: all exact on small instances.
TEST(AtspHeuristic, MoveSetsAgreeWithHeldKarp) {
  for (int variant = 0; variant < 4; ++variant) {
    ba::AtspParams p;
    p.exact_max_n = 0;
    p.max_depth = variant == 3 ? 3 : 1;
    p.max_trials = 400;
    p.in_candidates = variant == 1 ? 0 : 3;
    p.forward_insertion = variant == 0 || variant == 3;
    if (variant == 2) p.in_candidates = 5;
    ba::AtspSolver solver(p);
    int worse = 0;
    for (int rep = 0; rep < 300; ++rep) {
      const int n = 5 + rep % 8;
      const Eigen::MatrixXd c = ba::bench::pathLikeCosts(n, 9000 + rep);
      const ba::TourResult h = solver.solveOpenTour(c, rep % n);
      const ba::TourResult e = ba::solveOpenTourExact(c, rep % n);
      ASSERT_TRUE(isPermutation(h.order, n));
      ASSERT_EQ(h.order[0], rep % n);
      EXPECT_GE(h.cost, e.cost - 1e-9);
      worse += h.cost > e.cost + 1e-9;
    }
    EXPECT_EQ(worse, 0) << "variant " << variant;
  }
}

TEST(AtspInteger, IntegerMatrixOverloadMatchesDouble) {
  Eigen::MatrixXi ci(20, 20);
  std::mt19937_64 rng(8);
  std::uniform_int_distribution<int> u(1, 1000);
  for (int i = 0; i < 20; ++i) for (int j = 0; j < 20; ++j) ci(i, j) = i == j ? 0 : u(rng);
  const ba::TourResult a = ba::solveClosedTour(ci);
  const ba::TourResult b = ba::solveClosedTour(Eigen::MatrixXd(ci.cast<double>()));
  EXPECT_EQ(a.order, b.order);
  EXPECT_EQ(a.cost, b.cost);
  EXPECT_EQ(ba::solveOpenTour(ci, 4).order[0], 4);
}

TEST(AtspStatus, ToString) {
  EXPECT_STREQ(ba::toString(ba::TourStatus::Optimal), "Optimal");
  EXPECT_STREQ(ba::toString(ba::TourStatus::Heuristic), "Heuristic");
  EXPECT_STREQ(ba::toString(ba::TourStatus::Infeasible), "Infeasible");
  EXPECT_STREQ(ba::toString(ba::TourStatus::Timeout), "Timeout");
  EXPECT_STREQ(ba::toString(ba::TourStatus::InvalidInput), "InvalidInput");
}
