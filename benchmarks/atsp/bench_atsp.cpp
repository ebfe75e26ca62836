// Benchmarks of bubble::atsp (issue #5). Run:
//   ./build/benchmarks/atsp/bench_atsp --benchmark_counters_tabular=true
// Each case runs once (Iterations(1)) over a batch of seeds/instances and
// reports medians as counters; the baseline is measured in the same run.
#include <benchmark/benchmark.h>

#include <time.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <limits>
#include <numeric>
#include <string>
#include <vector>

#include "bubble/atsp/atsp.hpp"
#include "bubble/atsp/tsplib.hpp"
#include "instances.hpp"

namespace ba = bubble::atsp;

namespace {

// The machine is shared (load ~10 on 2 cores while this was written): per-solve
// times are thread CPU time; TourResult::time_s (wall clock) is reported too.
double cpuSeconds() {
  timespec t;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const std::size_t m = v.size() / 2;
  return v.size() % 2 ? v[m] : 0.5 * (v[m - 1] + v[m]);
}

struct Known { const char* name; double optimum; };
const Known kTsplib[] = {{"br17", 39},    {"ftv33", 1286}, {"ftv38", 1530},
                         {"ftv47", 1776}, {"ft53", 6905},  {"ftv55", 1608},
                         {"ftv64", 1839}, {"ft70", 38673}, {"ftv70", 1950}};

// Time to the proven optimum (LKH's OPTIMUM stop), 5 seeds, file already read.
// Baseline in the same run: the same seeds with the default budget and no
// target (what a user gets without knowing the optimum).
void BM_TsplibTimeToOptimum(benchmark::State& state) {
  const Known& k = kTsplib[state.range(0)];
  const std::string path = std::string(BUBBLE_SHARED_DATA_DIR) + "/tsplib/" + k.name + ".atsp";
  if (!std::filesystem::exists(path)) { state.SkipWithError("shared TSPLIB folder absent"); return; }
  const ba::TsplibInstance inst = ba::readTsplibAtsp(path);
  std::vector<double> t_target, w_target, t_default;
  int hits = 0, hits_default = 0;
  for (auto _ : state) {
    for (std::uint64_t seed = 1; seed <= 5; ++seed) {
      ba::AtspParams p;
      p.seed = seed;
      p.target_cost = k.optimum;
      const double c0 = cpuSeconds();
      const ba::TourResult r = ba::solveClosedTour(inst.costs, p);
      t_target.push_back(cpuSeconds() - c0);
      w_target.push_back(r.time_s);
      hits += r.cost <= k.optimum;
      ba::AtspParams q;
      q.seed = seed;
      const double c1 = cpuSeconds();
      const ba::TourResult d = ba::solveClosedTour(inst.costs, q);
      t_default.push_back(cpuSeconds() - c1);
      hits_default += d.cost <= k.optimum;
    }
  }
  state.SetLabel(k.name);
  state.counters["n"] = inst.dimension;
  state.counters["opt_of_5"] = hits;
  state.counters["median_ms"] = median(t_target) * 1e3;
  state.counters["max_ms"] = *std::max_element(t_target.begin(), t_target.end()) * 1e3;
  state.counters["wall_median_ms"] = median(w_target) * 1e3;
  state.counters["default_opt_of_5"] = hits_default;
  state.counters["default_median_ms"] = median(t_default) * 1e3;
}
BENCHMARK(BM_TsplibTimeToOptimum)->DenseRange(0, 8)->Iterations(1)->Unit(benchmark::kMillisecond);

// Best-known open-tour costs of the path-like instances 500, 501, ...: the best
// of two 20,000-trial runs with seeds that no measured solve uses (99, 98),
// computed once per n and instance count and shared by the rows (the n = 30
// rows below never beat it: `beat_best_known` = 0).
struct BestKnown { int n = 0; std::vector<double> cost; };

// The reference costs take ~5 CPU minutes at n = 30 (400 instances x 2 x
// 20,000 trials), so they are cached on disk beside the benchmark binary
// (BUBBLE_ATSP_BENCH_CACHE_DIR, the build folder): one file per n and count,
// keyed by a checksum of the instance matrices (a changed generator
// recomputes). A change of the reference solver does not invalidate it; the
// `beat_best_known` counters show if a reference is ever beaten.
double instancesChecksum(int n, int count) {
  double s = 0.0;
  for (int i = 0; i < count; ++i) s += ba::bench::pathLikeCosts(n, 500 + i).sum() * (1 + i % 7);
  return s;
}
std::string bestKnownPath(int n, int count) {
  return std::string(BUBBLE_ATSP_BENCH_CACHE_DIR) + "/best_known_open_n" + std::to_string(n) + "_" +
         std::to_string(count) + "_t20000_s99_98.txt";
}
bool readBestKnown(const std::string& path, double checksum, int count, std::vector<double>& out) {
  std::ifstream in(path);
  if (!in) return false;
  double sum = 0.0;
  int m = 0;
  in >> sum >> m;
  if (!in || m != count || std::abs(sum - checksum) > 1e-6 * std::abs(checksum)) return false;
  out.resize(static_cast<std::size_t>(count));
  for (double& v : out) in >> v;
  return static_cast<bool>(in);
}

const std::vector<double>& bestKnown(int n, int count) {
  static std::vector<BestKnown> cache;  // benchmark-local; the library keeps no state
  for (const BestKnown& b : cache)
    if (b.n == n && static_cast<int>(b.cost.size()) == count) return b.cost;
  BestKnown b;
  b.n = n;
  const double checksum = instancesChecksum(n, count);
  const std::string path = bestKnownPath(n, count);
  if (!readBestKnown(path, checksum, count, b.cost)) {
    b.cost.clear();
    for (int i = 0; i < count; ++i) {
      const Eigen::MatrixXd c = ba::bench::pathLikeCosts(n, 500 + i);
      double best = std::numeric_limits<double>::infinity();
      for (std::uint64_t seed : {99u, 98u}) {
        ba::AtspParams lp;
        lp.max_trials = 20000;
        lp.seed = seed;
        best = std::min(best, ba::solveOpenTour(c, 0, lp).cost);
      }
      b.cost.push_back(best);
    }
    std::ofstream out(path + ".tmp");
    out << std::setprecision(17) << checksum << ' ' << count << '\n';
    for (double v : b.cost) out << v << '\n';
    out.close();
    if (out) std::filesystem::rename(path + ".tmp", path);
  }
  cache.push_back(b);
  return cache.back().cost;
}

// Instances per n for the open-tour rows. Two disjoint sets of 200 n = 30
// instances gave 95.7% and 97.9% at best-known for the same solver and budget
// (5 seeds each, session 4): the instance sample dominates the error of a
// 96% figure, so n = 30 uses 400 instances.
int openCount(int n) { return n == 30 ? 400 : n <= 20 ? 200 : 30; }

// Random open tours from path-like 3-D instances, one solve (seed 1) per
// instance. Best-known: bestKnown() for n <= 30 (400 instances at n = 30); for
// n = 60 (30 instances) the best of this solve and an 8000-trial run (seed 99).
// range(0) = n, range(1) = max_trials (0 = default), range(2) = max_depth
// (0 = default; 1 = replanning() with max_trials set as the cap, 0 = its
// automatic cap). The row 30/0/1 is AtspParams::replanning() at n = 30 (the
// issue's target; session 4's replanning() was 150 fixed trials, so rows
// 30/100/1 and 30/150/1 are the session-5 search with the agreement stop
// under a lower cap).
void BM_OpenRandom(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  const int trials = static_cast<int>(state.range(1));
  const int count = openCount(n);
  const std::vector<double>* known = n <= 30 && n > 13 ? &bestKnown(n, count) : nullptr;
  std::vector<double> times, walls, gaps;
  int at_best = 0, beat = 0;
  for (auto _ : state) {
    for (int i = 0; i < count; ++i) {
      const Eigen::MatrixXd c = ba::bench::pathLikeCosts(n, 500 + i);
      // max_depth 1 rows: replanning() with max_trials set (its moves included).
      ba::AtspParams p = state.range(2) == 1 ? ba::AtspParams::replanning() : ba::AtspParams{};
      p.max_trials = trials;
      if (state.range(2) > 0) p.max_depth = static_cast<int>(state.range(2));
      const double c0 = cpuSeconds();
      const ba::TourResult r = ba::solveOpenTour(c, 0, p);
      times.push_back(cpuSeconds() - c0);
      walls.push_back(r.time_s);
      double best = r.cost;
      if (known) {
        best = std::min(best, (*known)[static_cast<std::size_t>(i)]);
        beat += r.cost < (*known)[static_cast<std::size_t>(i)] - 1e-9;
      } else if (!r.exact) {
        ba::AtspParams lp;
        lp.max_trials = 8000;
        lp.seed = 99;
        best = std::min(best, ba::solveOpenTour(c, 0, lp).cost);
      }
      gaps.push_back(r.cost / best - 1.0);
      at_best += r.cost <= best + 1e-9;
    }
  }
  state.counters["instances"] = count;
  state.counters["median_ms"] = median(times) * 1e3;
  state.counters["wall_median_ms"] = median(walls) * 1e3;
  state.counters["pct_at_best"] = 100.0 * at_best / count;
  state.counters["mean_gap_pct"] = 100.0 * std::accumulate(gaps.begin(), gaps.end(), 0.0) / count;
  state.counters["max_gap_pct"] = 100.0 * *std::max_element(gaps.begin(), gaps.end());
  state.counters["beat_best_known"] = beat;
}
BENCHMARK(BM_OpenRandom)
    ->Args({10, 0, 0})->Args({30, 0, 0})->Args({30, 60, 0})->Args({30, 0, 1})->Args({30, 100, 1})
    ->Args({30, 150, 1})->Args({60, 0, 0})->Args({60, 0, 1})->Args({60, 300, 1})
    ->Iterations(1)->Unit(benchmark::kMillisecond);

// Named baseline for speed: Held–Karp on the same n = 12 open instances; the
// heuristic must find the same optimum (exact solver switched off).
void BM_OpenVsHeldKarp12(benchmark::State& state) {
  std::vector<double> th, te;
  int same = 0;
  const int count = 50;
  for (auto _ : state) {
    for (int i = 0; i < count; ++i) {
      const Eigen::MatrixXd c = ba::bench::pathLikeCosts(12, 900 + i);
      ba::AtspParams p;
      p.exact_max_n = 0;
      const double c0 = cpuSeconds();
      const ba::TourResult h = ba::solveOpenTour(c, 0, p);
      const double c1 = cpuSeconds();
      const ba::TourResult e = ba::solveOpenTourExact(c, 0);
      th.push_back(c1 - c0);
      te.push_back(cpuSeconds() - c1);
      same += h.cost <= e.cost + 1e-9;
    }
  }
  state.counters["heuristic_median_ms"] = median(th) * 1e3;
  state.counters["heldkarp_median_ms"] = median(te) * 1e3;
  state.counters["speedup"] = median(te) / median(th);
  state.counters["pct_optimal"] = 100.0 * same / count;
}
BENCHMARK(BM_OpenVsHeldKarp12)->Iterations(1)->Unit(benchmark::kMillisecond);

// 150–450 nodes, closed: 2 s budget vs the best of a 4x longer run (other seed).
void BM_LargeClosed(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  const Eigen::MatrixXd c = ba::bench::pathLikeCosts(n, 7000 + n);
  double cost = 0, ref = 0, t = 0, ttb = 0;
  for (auto _ : state) {
    ba::AtspParams p;
    p.max_trials = 100000000;
    p.time_limit_s = 2.0;
    const ba::TourResult r = ba::solveClosedTour(c, p);
    ba::AtspParams lp = p;
    lp.time_limit_s = 8.0;
    lp.seed = 77;
    ref = std::min(r.cost, ba::solveClosedTour(c, lp).cost);
    cost = r.cost;
    t = r.time_s;
    ttb = r.time_to_best_s;
    // Time to within 1% of the reference, from a fresh run with that target.
    ba::AtspParams tp = p;
    tp.target_cost = 1.01 * ref;
    state.counters["time_to_1pct_s"] = ba::solveClosedTour(c, tp).time_s;
  }
  state.counters["gap_pct"] = 100.0 * (cost / ref - 1.0);
  state.counters["time_s"] = t;
  state.counters["time_to_best_s"] = ttb;
}
BENCHMARK(BM_LargeClosed)->Arg(150)->Arg(300)->Arg(450)->Iterations(1)->Unit(benchmark::kSecond);

}  // namespace

BENCHMARK_MAIN();
