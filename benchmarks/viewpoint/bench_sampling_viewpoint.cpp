// SamplingViewpointGenerator (FUEL's viewpoints, the fuel planner's front
// end) against its frozen session-6 baseline (sampling_baseline.cpp, main
// 3980a5e) on the same frontier in the same run, and a check that the two
// emit the same viewpoints (positions, yaws, covered cells bit for bit).
//
//   ./build/benchmarks/viewpoint/bench_sampling_viewpoint --benchmark_repetitions=9
//       --benchmark_report_aggregates_only=true
//
// Scenes: the Building-like and Forest-like worlds of bench_viewpoint (about
// 20,000 frontier cells each, 0.1 m cells). Args: {scene, k =
// max_viewpoints_per_cluster}; k = 3 is the explorer's default.
#include <benchmark/benchmark.h>

#include <cstdio>
#include <cstdlib>
#include <memory>

#include "bubble/viewpoint/sampling_viewpoint_generator.hpp"
#include "sampling_baseline.hpp"
#include "viewpoint_scenes.hpp"

namespace {

using bubble::Vec3d;
using bubble::vptest::World;

const World& worldOf(int i) { return i == 0 ? bubble::vptest::benchBuildingWorld() : bubble::vptest::benchForestWorld(); }

bubble::viewpoint::SamplingViewpointParams params(int k) {
  bubble::viewpoint::SamplingViewpointParams p;
  p.sensor = bubble::SensorModelParams::livoxAvia(10.0);
  p.max_viewpoints_per_cluster = static_cast<std::size_t>(k);
  return p;
}

bool sameSets(const bubble::viewpoint::ViewpointSet& a, const bubble::viewpoint::ViewpointSet& b) {
  if (a.viewpoints.size() != b.viewpoints.size() || a.status != b.status) return false;
  for (std::size_t i = 0; i < a.viewpoints.size(); ++i) {
    const auto &x = a.viewpoints[i], &y = b.viewpoints[i];
    if (x.position != y.position || x.yaw_rad != y.yaw_rad || x.cluster_id != y.cluster_id ||
        x.covered_cells != y.covered_cells || x.sphere_center != y.sphere_center)
      return false;
  }
  return true;
}

void report(benchmark::State& state, const World& w, const bubble::viewpoint::ViewpointSet& set) {
  state.counters["frontier"] = static_cast<double>(w.frontier_cells);
  state.counters["viewpoints"] = static_cast<double>(set.viewpoints.size());
  state.counters["covered"] = static_cast<double>(set.stats.covered_cells);
  state.counters["rays"] = static_cast<double>(set.stats.rays_cast);
  state.counters["candidates"] = static_cast<double>(set.stats.candidates_evaluated);
  state.SetLabel(state.range(0) == 0 ? "building" : "forest");
}

void BM_SamplingFrozen(benchmark::State& state) {
  const World& w = worldOf(static_cast<int>(state.range(0)));
  const bubble::viewpoint::frozen::SamplingViewpointGenerator gen(params(static_cast<int>(state.range(1))));
  bubble::viewpoint::ViewpointSet set;
  for (auto _ : state) {
    set = gen.generate(w.clusters, w.grid);
    benchmark::DoNotOptimize(set.viewpoints.data());
  }
  report(state, w, set);
}

void BM_SamplingNew(benchmark::State& state) {
  const World& w = worldOf(static_cast<int>(state.range(0)));
  const bubble::viewpoint::SamplingViewpointGenerator gen(params(static_cast<int>(state.range(1))));
  bubble::viewpoint::ViewpointSet set;
  for (auto _ : state) {
    set = gen.generate(w.clusters, w.grid);
    benchmark::DoNotOptimize(set.viewpoints.data());
  }
  report(state, w, set);
  // Same output as the frozen baseline, or the benchmark is an error.
  const bubble::viewpoint::frozen::SamplingViewpointGenerator old(params(static_cast<int>(state.range(1))));
  if (!sameSets(set, old.generate(w.clusters, w.grid))) state.SkipWithError("output differs from the frozen baseline");
}

BENCHMARK(BM_SamplingFrozen)->Args({0, 3})->Args({1, 3})->Args({0, 1})->Args({1, 1})->Unit(benchmark::kMillisecond);
BENCHMARK(BM_SamplingNew)->Args({0, 3})->Args({1, 3})->Args({0, 1})->Args({1, 1})->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
