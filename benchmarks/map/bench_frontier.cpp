// Frontier update after one AVIA-like scan: FrontierExtractor::update (the
// incremental path) vs recomputeAll (from scratch) on the same map, same run.
#include <benchmark/benchmark.h>

#include <algorithm>
#include <ctime>

#include "avia_scene.hpp"
#include "bubble/frontier/frontier_extractor.hpp"
#include "bubble/map/occupancy_grid.hpp"
#include "frontier_s3_baseline.hpp"
#include "frontier_s3_baseline.inc"  // the session-3 code, same run baseline

namespace {

const std::vector<bubble::PointCloud>& scans() {
  static const std::vector<bubble::PointCloud> s = bubble::bench::aviaScans(bubble::bench::makeScene());
  return s;
}

bubble::frontier::FrontierParams params(int block_chunks = 2) {
  bubble::frontier::FrontierParams p;
  p.box = bubble::Aabb(bubble::Vec3d(-30, -30, 0.1), bubble::Vec3d(30, 30, 5.0));
  p.component_block_chunks = block_chunks;
  return p;
}

bubble::map::OccupancyGridParams gridParams(double free_space_range_m) {
  bubble::map::OccupancyGridParams p;
  p.free_space_range_m = free_space_range_m;  // 0 = max_range_m (30 m)
  return p;
}

void runIncremental(benchmark::State& st, double free_space_range_m, int block_chunks = 2) {
  const auto& sc = scans();
  std::unique_ptr<bubble::map::OccupancyGrid> grid;
  std::unique_ptr<bubble::frontier::FrontierExtractor> fe;
  bubble::map::MapChange ch;
  std::size_t i = 0, cells = 0, clusters = 0, n = 0;
  double detect_ms = 0, cluster_ms = 0;
  for (auto _ : st) {
    st.PauseTiming();
    if (i % sc.size() == 0) {  // a fresh flight along the path
      grid = std::make_unique<bubble::map::OccupancyGrid>(gridParams(free_space_range_m));
      fe = std::make_unique<bubble::frontier::FrontierExtractor>(*grid, params(block_chunks));
    }
    grid->integrate(sc[i++ % sc.size()], ch);
    st.ResumeTiming();
    fe->update(ch);
    detect_ms += fe->lastTimings().get("frontier/detect") * 1e3;
    cluster_ms += fe->lastTimings().get("frontier/cluster") * 1e3;
    cells += fe->frontierCellCount();
    clusters += fe->clusters().size();
    ++n;
  }
  st.counters["frontier_cells"] = static_cast<double>(cells) / static_cast<double>(n);
  st.counters["clusters"] = static_cast<double>(clusters) / static_cast<double>(n);
  st.counters["changed_cells"] = static_cast<double>(ch.changed_cells.size());
  // Wall-clock split of update() (noisy on a loaded machine; CPU is the headline).
  st.counters["detect_ms"] = detect_ms / static_cast<double>(n);
  st.counters["cluster_ms"] = cluster_ms / static_cast<double>(n);
}

void BM_FrontierUpdate_Incremental(benchmark::State& st) { runIncremental(st, 0.0); }
/// The explorer's setting: free space cleared up to 10 m, hits up to 30 m.
void BM_FrontierUpdate_Incremental_FreeRange10(benchmark::State& st) { runIncremental(st, 10.0); }
/// Other block sizes (state.range(0) chunks per block edge), both map settings.
void BM_FrontierUpdate_Incremental_Block(benchmark::State& st) { runIncremental(st, 0.0, static_cast<int>(st.range(0))); }
void BM_FrontierUpdate_Incremental_FreeRange10_Block(benchmark::State& st) {
  runIncremental(st, 10.0, static_cast<int>(st.range(0)));
}

void BM_FrontierUpdate_FromScratch(benchmark::State& st) {
  const auto& sc = scans();
  std::unique_ptr<bubble::map::OccupancyGrid> grid;
  std::unique_ptr<bubble::frontier::FrontierExtractor> fe;
  bubble::map::MapChange ch;
  std::size_t i = 0;
  for (auto _ : st) {
    st.PauseTiming();
    if (i % sc.size() == 0) {
      grid = std::make_unique<bubble::map::OccupancyGrid>();
      fe = std::make_unique<bubble::frontier::FrontierExtractor>(*grid, params());
    }
    grid->integrate(sc[i++ % sc.size()], ch);
    st.ResumeTiming();
    fe->recomputeAll();
  }
}

/// What the block cut costs the explorer: on the map after the whole path
/// (16 scans), recomputeAll() with blocks of state.range(1) chunks (0 =
/// unbounded, FUEL-like) at free range state.range(0) m, keep_border_pieces =
/// state.range(2). Counters: share of
/// frontier cells that end up in a cluster (the rest lie in components or
/// border pieces below min_cluster_size), clusters, clusters under 50 cells.
void BM_FrontierClusterQuality(benchmark::State& st) {
  const auto& sc = scans();
  bubble::map::OccupancyGrid grid(gridParams(static_cast<double>(st.range(0))));
  for (const auto& s : sc) grid.integrate(s);
  bubble::frontier::FrontierParams fp = params(static_cast<int>(st.range(1)));
  fp.keep_border_pieces = st.range(2) != 0;
  bubble::frontier::FrontierExtractor fe(grid, fp);
  for (auto _ : st) fe.recomputeAll();
  std::size_t in = 0, small = 0;
  for (const auto& c : fe.clusters()) {
    in += c.keys.size();
    small += c.keys.size() < 50 ? 1 : 0;
  }
  st.counters["frontier_cells"] = static_cast<double>(fe.frontierCellCount());
  st.counters["clustered_pct"] = 100.0 * static_cast<double>(in) / static_cast<double>(fe.frontierCellCount());
  st.counters["clusters"] = static_cast<double>(fe.clusters().size());
  st.counters["clusters_lt50"] = static_cast<double>(small);
}

double threadCpuSeconds() {
  timespec ts;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

double medianOf(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const std::size_t m = v.size();
  return m % 2 ? v[m / 2] : 0.5 * (v[m / 2 - 1] + v[m / 2]);
}

/// Minimum thread-CPU time [s] of `reps` update(ch) calls, each on a fresh
/// copy of fe (same state, same change; copies made outside the timed call).
template <class Extractor>
double bestUpdateSeconds(const Extractor& fe, const bubble::map::MapChange& ch, int reps) {
  double best = 1e30;
  for (int r = 0; r < reps; ++r) {
    Extractor copy(fe);
    const double t0 = threadCpuSeconds();
    copy.update(ch);
    best = std::min(best, threadCpuSeconds() - t0);
  }
  return best;
}

template <class Params>
Params paramsOf(int block_chunks = 2) {
  Params p;
  p.box = bubble::Aabb(bubble::Vec3d(-30, -30, 0.1), bubble::Vec3d(30, 30, 5.0));
  p.component_block_chunks = block_chunks;
  return p;
}

/// The figure, made robust to a loaded machine: along the 16-scan
/// path at free range state.range(0) m (0 = 30 m), keep_border_pieces =
/// state.range(1) (1 = the default), each scan's update() is
/// run 7 times on copies of the extractor (same state, same MapChange) and
/// its thread-CPU minimum kept; counters: median and mean over the scans of
/// those minima [ms]. The session-3 code (bubble::frontier_s3, the same-run
/// baseline) is measured the same way, interleaved scan by scan (its 7 runs
/// right after the current code's), and `ratio` = median / s3_median.
/// (The extractors that walk the path are updated once per scan as usual.)
void BM_FrontierUpdate_PerScanMin(benchmark::State& st) {
  const auto& sc = scans();
  std::vector<double> best_ms, base_ms;
  for (auto _ : st) {
    bubble::map::OccupancyGrid grid(gridParams(static_cast<double>(st.range(0))));
    bubble::frontier::FrontierParams fp = params();
    fp.keep_border_pieces = st.range(1) != 0;
    bubble::frontier::FrontierExtractor fe(grid, fp);
    bubble::frontier_s3::FrontierExtractor base(grid, paramsOf<bubble::frontier_s3::FrontierParams>());
    bubble::map::MapChange ch;
    for (const auto& s : sc) {
      grid.integrate(s, ch);
      best_ms.push_back(bestUpdateSeconds(fe, ch, 7) * 1e3);
      base_ms.push_back(bestUpdateSeconds(base, ch, 7) * 1e3);
      fe.update(ch);
      base.update(ch);
    }
  }
  double sum = 0;
  for (const double v : best_ms) sum += v;
  st.counters["median_scan_ms"] = medianOf(best_ms);
  st.counters["mean_scan_ms"] = sum / static_cast<double>(best_ms.size());
  st.counters["s3_median_ms"] = medianOf(base_ms);
  st.counters["ratio"] = medianOf(best_ms) / medianOf(base_ms);
}

}  // namespace

BENCHMARK(BM_FrontierUpdate_PerScanMin)
    ->Args({0, 1})
    ->Args({10, 1})
    ->Args({0, 0})
    ->Args({10, 0})
    ->Unit(benchmark::kMillisecond)
    ->Iterations(1);
BENCHMARK(BM_FrontierClusterQuality)
    ->ArgsProduct({{10, 0}, {0, 1, 2, 4}, {1, 0}})
    ->Unit(benchmark::kMillisecond)
    ->Iterations(1);
BENCHMARK(BM_FrontierUpdate_Incremental)->Unit(benchmark::kMillisecond)->Iterations(16);
BENCHMARK(BM_FrontierUpdate_Incremental_FreeRange10)->Unit(benchmark::kMillisecond)->Iterations(16);
BENCHMARK(BM_FrontierUpdate_Incremental_Block)->Arg(1)->Arg(4)->Unit(benchmark::kMillisecond)->Iterations(16);
BENCHMARK(BM_FrontierUpdate_Incremental_FreeRange10_Block)->Arg(1)->Arg(4)->Unit(benchmark::kMillisecond)->Iterations(16);
BENCHMARK(BM_FrontierUpdate_FromScratch)->Unit(benchmark::kMillisecond)->Iterations(16);

BENCHMARK_MAIN();
