// Sphere (Alg. 1) vs FUEL-style sampling viewpoint generation on the same
// frontier of partly explored Building-like and Forest-like scenes (scanned
// into an OccupancyGrid with synthetic full-sphere LiDAR rays).
//
//   ./build/benchmarks/viewpoint/bench_viewpoint --benchmark_repetitions=5
//       --benchmark_report_aggregates_only=true   (one line)
//
// Counters: frontier (input cells), viewpoints, covered (distinct frontier
// cells covered by the union of the viewpoints), rays (castRay calls),
// candidates (evaluated), spheres. After the run a table prints the median
// times and the sampling / sphere ratio per scene.
#include <benchmark/benchmark.h>

#include <algorithm>
#include <cstdio>
#include <map>
#include <memory>
#include <set>
#include <string>
#include <tuple>

#include "bubble/viewpoint/sampling_viewpoint_generator.hpp"
#include "bubble/viewpoint/sphere_viewpoint_generator.hpp"
#include "viewpoint_scenes.hpp"

namespace {

using bubble::Vec3d;
using bubble::vptest::World;

const World& worldOf(int i) { return i == 0 ? bubble::vptest::benchBuildingWorld() : bubble::vptest::benchForestWorld(); }
const char* nameOf(int i) { return i == 0 ? "building" : "forest"; }

bubble::SensorModelParams sensor() { return bubble::SensorModelParams::livoxAvia(10.0); }

std::size_t unionCoverage(const World& w, const bubble::viewpoint::ViewpointSet& set) {
  std::set<std::tuple<int, int, int>> cells;
  for (const auto& vp : set.viewpoints)
    for (const auto& q : vp.covered_cells) {
      const auto k = w.grid.coordToKey(q);
      cells.emplace(k.x, k.y, k.z);
    }
  return cells.size();
}

void report(benchmark::State& state, const World& w, const bubble::viewpoint::ViewpointSet& set) {
  state.counters["frontier"] = static_cast<double>(w.frontier_cells);
  state.counters["viewpoints"] = static_cast<double>(set.viewpoints.size());
  state.counters["covered"] = static_cast<double>(unionCoverage(w, set));
  state.counters["rays"] = static_cast<double>(set.stats.rays_cast);
  state.counters["candidates"] = static_cast<double>(set.stats.candidates_evaluated);
  state.counters["spheres"] = static_cast<double>(set.stats.spheres);
  state.counters["fallback"] = static_cast<double>(set.stats.fallback_spheres);
  state.counters["leftover"] = static_cast<double>(set.stats.leftover_cells);
}

void BM_Sphere(benchmark::State& state) {
  const World& w = worldOf(static_cast<int>(state.range(0)));
  bubble::viewpoint::SphereViewpointParams p;
  p.sensor = sensor();
  p.refill_passes = static_cast<int>(state.range(1));
  p.claim_leftovers = state.range(2) != 0;
  const bubble::viewpoint::SphereViewpointGenerator gen(p);
  bubble::viewpoint::ViewpointSet set;
  // Per-stage wall time [ms per call] from the generator's own StageTimings
  // (where the time goes; wall clock, so inflated under load like "Time").
  std::map<std::string, double> stage_ms;
  for (auto _ : state) {
    set = gen.generate(w.clusters, w.tree, w.grid);
    benchmark::DoNotOptimize(set.viewpoints.data());
    for (const auto& e : set.stats.timings.entries()) stage_ms[e.first] += 1e3 * e.second;
  }
  state.SetLabel(nameOf(static_cast<int>(state.range(0))));
  report(state, w, set);
  const double n = static_cast<double>(std::max<benchmark::IterationCount>(1, state.iterations()));
  for (const char* k : {"spheres", "viewpoints", "fallback", "leftovers"})
    state.counters[std::string("ms_") + k] = stage_ms[k] / n;
}

void BM_Sampling(benchmark::State& state) {
  const World& w = worldOf(static_cast<int>(state.range(0)));
  bubble::viewpoint::SamplingViewpointParams p;
  p.sensor = sensor();
  p.max_viewpoints_per_cluster = static_cast<std::size_t>(state.range(1));
  const bubble::viewpoint::SamplingViewpointGenerator gen(p);
  bubble::viewpoint::ViewpointSet set;
  for (auto _ : state) {
    set = gen.generate(w.clusters, w.grid);
    benchmark::DoNotOptimize(set.viewpoints.data());
  }
  state.SetLabel(nameOf(static_cast<int>(state.range(0))));
  report(state, w, set);
}

// Sphere: {scene, refill_passes, claim_leftovers}. {1, 1} is the default;
// {0, 0} is the paper's Alg. 1 exactly; {1, 0} is the session-1 default.
BENCHMARK(BM_Sphere)
    ->Args({0, 1, 1})
    ->Args({1, 1, 1})
    ->Args({0, 1, 0})
    ->Args({1, 1, 0})
    ->Args({0, 0, 0})
    ->Args({1, 0, 0})
    ->Unit(benchmark::kMillisecond);
// Sampling: k = 1 viewpoint per cluster (what FUEL's tour visits) and k = 3
// (the "best few"). Slow, so a single iteration per repetition.
BENCHMARK(BM_Sampling)->Args({0, 1})->Args({1, 1})->Args({0, 3})->Args({1, 3})->Unit(benchmark::kMillisecond)->Iterations(1);

/// Keeps the console output and remembers the median (or the single run) of
/// every benchmark, to print the ratios at the end.
class RatioReporter : public benchmark::ConsoleReporter {
 public:
  void ReportRuns(const std::vector<Run>& runs) override {
    for (const Run& r : runs) {
      if (r.run_type == Run::RT_Aggregate && r.aggregate_name != "median") continue;
      std::string name = r.run_name.function_name + "/" + r.run_name.args;
      if (!r.run_name.iterations.empty()) name += "/" + r.run_name.iterations;
      Entry& e = entries_[name];
      e.ms = r.GetAdjustedRealTime();
      e.cpu_ms = r.GetAdjustedCPUTime();
      const auto get = [&](const char* c) {
        const auto it = r.counters.find(c);
        return it == r.counters.end() ? 0.0 : static_cast<double>(it->second);
      };
      e.viewpoints = get("viewpoints");
      e.covered = get("covered");
      e.rays = get("rays");
      e.frontier = get("frontier");
    }
    ConsoleReporter::ReportRuns(runs);
  }
  void printRatios() const {
    std::printf("\n%-9s %8s | %-9s %9s %9s %5s %8s %8s | %8s %8s %8s\n", "scene", "frontier", "generator",
                "real ms", "cpu ms", "#vp", "covered", "rays", "x real", "x cpu", "coverage");
    for (int i = 0; i < 2; ++i) {
      const std::string a = std::string("BM_Sphere/") + std::to_string(i) + "/1/1";
      if (!entries_.count(a)) continue;
      const Entry& s = entries_.at(a);
      std::printf("%-9s %8.0f | %-9s %9.2f %9.2f %5.0f %8.0f %8.0f |\n", nameOf(i), s.frontier, "sphere", s.ms,
                  s.cpu_ms, s.viewpoints, s.covered, s.rays);
      for (const char* v : {"1/0", "0/0"}) {
        const std::string a0 = std::string("BM_Sphere/") + std::to_string(i) + "/" + v;
        if (!entries_.count(a0)) continue;
        const Entry& z = entries_.at(a0);
        std::printf("%-9s %8s | sphere %s %6.2f %9.2f %5.0f %8.0f %8.0f |\n", "", "", v, z.ms, z.cpu_ms, z.viewpoints,
                    z.covered, z.rays);
      }
      for (int k : {1, 3}) {
        const std::string b = std::string("BM_Sampling/") + std::to_string(i) + "/" + std::to_string(k) +
                              "/iterations:1";
        if (!entries_.count(b)) continue;
        const Entry& f = entries_.at(b);
        std::printf("%-9s %8s | sample k=%d %7.1f %9.1f %5.0f %8.0f %8.0f | %7.1fx %7.1fx %8.3f\n", "", "", k, f.ms,
                    f.cpu_ms, f.viewpoints, f.covered, f.rays, f.ms / s.ms, f.cpu_ms / s.cpu_ms,
                    s.covered / std::max(1.0, f.covered));
      }
    }
    std::printf("sphere: refill 1 + leftover claim (default); sphere 1/0: refill 1, no claim; sphere 0/0: Alg. 1 as in the paper\n");
    std::printf("x = sampling time / sphere time; coverage = sphere covered / sampling covered\n");
  }

 private:
  struct Entry {
    double ms = 0, cpu_ms = 0, viewpoints = 0, covered = 0, rays = 0, frontier = 0;
  };
  std::map<std::string, Entry> entries_;
};

}  // namespace

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  RatioReporter reporter;
  benchmark::RunSpecifiedBenchmarks(&reporter);
  reporter.printRatios();
  benchmark::Shutdown();
  return 0;
}
