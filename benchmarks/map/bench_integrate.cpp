// Scan integration: OccupancyGrid::integrate vs octomap::OcTree::insertPointCloud
// and vs a plain dense-array DDA, on the same AVIA-like scans in the same run.
// Each benchmark integrates the scan sequence in order into one persistent map
// (cycling; a fresh map per repetition), so the first 16 scans map new space
// and later ones update a populated map, as in flight.
//
// Reported time (every row): the wall clock of the integrate() /
// insertPointCloud call alone (manual time, steady_clock), so the Time column
// is the MEAN wall time per scan over the repetition, cold first scan
// included. Counters (medians over the repetition's scans): wall_ms (all
// scans; the target's figure), wall_new_ms (the first 16 scans: new space),
// wall_seen_ms (the later scans), first_scan_ms (the first scan into the
// empty map: every vector and chunk slab grows from nothing); for ours also
// the library's own per-stage thread CPU record (MapChange::cpu): prep, near,
// far, merge, crit_path_ms (prepare + max(halves) + merge) and scan_cpu_ms
// (their sum, the total work).
#include <benchmark/benchmark.h>
#include <octomap/OcTree.h>

#include <algorithm>
#include <chrono>
#include <cstring>
#include <ctime>
#include <memory>
#include <vector>

#include "avia_scene.hpp"
#include "bubble/map/detail/dda.hpp"
#include "bubble/map/occupancy_grid.hpp"

namespace {

using bubble::PointCloud;

double threadCpuMs() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return 1e3 * static_cast<double>(ts.tv_sec) + 1e-6 * static_cast<double>(ts.tv_nsec);
}
double medianOf(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0.0 : v[v.size() / 2];
}
double wallMs() {
  return 1e-6 * static_cast<double>(
                    std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now().time_since_epoch())
                        .count());
}
/// Wall-clock record of one repetition: per-scan ms, split at the first pass.
struct WallRecord {
  std::vector<double> all, fresh, seen;
  double first = 0.0;
  void add(benchmark::State& st, std::size_t scan_index, std::size_t n_scans, double ms) {
    st.SetIterationTime(1e-3 * ms);
    if (all.empty()) first = ms;
    all.push_back(ms);
    (scan_index < n_scans ? fresh : seen).push_back(ms);
  }
  void report(benchmark::State& st) const {
    st.counters["wall_ms"] = medianOf(all);
    st.counters["wall_new_ms"] = medianOf(fresh);
    st.counters["wall_seen_ms"] = medianOf(seen);
    st.counters["first_scan_ms"] = first;
  }
};
using bubble::Vec3d;

const std::vector<PointCloud>& scans() {
  static const std::vector<PointCloud> s = bubble::bench::aviaScans(bubble::bench::makeScene());
  return s;
}

void runOurs(benchmark::State& st, bubble::map::OccupancyGridParams p) {
  bubble::map::OccupancyGrid grid(p);
  const auto& sc = scans();
  std::size_t i = 0, visits = 0, changed = 0, n = 0;
  bubble::map::MapChange ch;
  std::vector<double> crit, total, prep, near_h, far_h, merge;
  WallRecord wall;
  for (auto _ : st) {
    const double w0 = wallMs();
    grid.integrate(sc[i % sc.size()], ch);
    wall.add(st, i, sc.size(), wallMs() - w0);
    ++i;
    visits += ch.cells_visited;
    changed += ch.changed_cells.size();
    ++n;
    crit.push_back(ch.cpu.prepare_s + std::max(ch.cpu.near_half_s, ch.cpu.far_half_s) + ch.cpu.merge_s);
    total.push_back(ch.cpu.prepare_s + ch.cpu.near_half_s + ch.cpu.far_half_s + ch.cpu.merge_s);
    prep.push_back(ch.cpu.prepare_s);
    near_h.push_back(ch.cpu.near_half_s);
    far_h.push_back(ch.cpu.far_half_s);
    merge.push_back(ch.cpu.merge_s);
    benchmark::DoNotOptimize(ch.changed_cells.data());
  }
  const auto median_ms = [](std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return v.empty() ? 0.0 : 1e3 * v[v.size() / 2];
  };
  // Thread CPU times from the library's own record: with 2 threads the
  // critical path (prepare + max(halves) + merge) is what an idle 2-core
  // machine would take; the process CPU time is the total work.
  wall.report(st);
  st.counters["crit_path_ms"] = median_ms(crit);
  st.counters["scan_cpu_ms"] = median_ms(total);
  st.counters["prep_ms"] = median_ms(prep);
  st.counters["near_ms"] = median_ms(near_h);
  st.counters["far_ms"] = median_ms(far_h);
  st.counters["merge_ms"] = median_ms(merge);
  st.counters["cell_visits_per_scan"] = static_cast<double>(visits) / static_cast<double>(n);
  st.counters["changed_per_scan"] = static_cast<double>(changed) / static_cast<double>(n);
  st.counters["map_MB"] = static_cast<double>(grid.memoryBytes()) / 1e6;
  st.counters["rays"] = static_cast<double>(sc[0].size());
}

void BM_Integrate_Ours_1T(benchmark::State& st) {
  bubble::map::OccupancyGridParams p;
  p.num_threads = 1;
  runOurs(st, p);
}
void BM_Integrate_Ours_2T(benchmark::State& st) {
  bubble::map::OccupancyGridParams p;
  p.num_threads = 2;
  runOurs(st, p);
}
/// Explorer setting: free space cleared up to 10 m, hits marked up to 30 m.
void BM_Integrate_Ours_FreeRange10_1T(benchmark::State& st) {
  bubble::map::OccupancyGridParams p;
  p.free_space_range_m = 10.0;
  p.num_threads = 1;
  runOurs(st, p);
}
void BM_Integrate_Ours_FreeRange10_2T(benchmark::State& st) {
  bubble::map::OccupancyGridParams p;
  p.free_space_range_m = 10.0;
  p.num_threads = 2;
  runOurs(st, p);
}
void BM_Integrate_Ours_Exact_1T(benchmark::State& st) {
  bubble::map::OccupancyGridParams p;
  p.early_termination_cells = 0;
  p.num_threads = 1;
  runOurs(st, p);
}

/// Baseline 1: OctoMap, the standard (Hornung et al. 2013), same sensor model.
void BM_Integrate_OctoMap(benchmark::State& st) {
  octomap::OcTree tree(0.1);
  tree.setProbHit(0.7);
  tree.setProbMiss(0.4);
  tree.setClampingThresMin(0.12);
  tree.setClampingThresMax(0.97);
  const auto& sc = scans();
  std::vector<octomap::Pointcloud> clouds(sc.size());
  for (std::size_t k = 0; k < sc.size(); ++k)
    for (const auto& p : sc[k].points) clouds[k].push_back(p.x(), p.y(), p.z());
  std::size_t i = 0;
  std::vector<double> per_scan;
  WallRecord wall;
  for (auto _ : st) {
    const std::size_t k = i % sc.size();
    const double w0 = wallMs();
    const double t0 = threadCpuMs();
    const Vec3d& o = sc[k].origin();
    tree.insertPointCloud(clouds[k], octomap::point3d(static_cast<float>(o.x()), static_cast<float>(o.y()),
                                                      static_cast<float>(o.z())),
                          30.0);
    per_scan.push_back(threadCpuMs() - t0);
    wall.add(st, i, sc.size(), wallMs() - w0);
    ++i;
  }
  wall.report(st);
  st.counters["scan_cpu_ms"] = medianOf(per_scan);
}

/// Baseline 2: a plain dense array over the scene (64 x 64 x 16 m) with the
/// same per-scan semantics (hits first, each cell updated once per scan) and
/// a full DDA of every ray: it marks every traversed cell.
class DenseGrid {
 public:
  static constexpr int NX = 640, NY = 640, NZ = 160;
  DenseGrid() : lo_(NX * NY * NZ, 0.0f), state_(NX * NY * NZ, 0), stamp_(NX * NY * NZ, 0) {}
  std::size_t integrate(const PointCloud& pc) {
    ++scan_;
    const Vec3d o = pc.origin();
    std::size_t visits = 0;
    rays_.clear();
    for (const auto& pf : pc.points) {
      if (!pf.allFinite()) continue;
      Vec3d p = pf.cast<double>();
      const Vec3d d = p - o;
      const double n = d.norm();
      bool hit = true;
      if (n > 30.0) {
        p = o + d * (30.0 / n);
        hit = false;
      }
      rays_.push_back({p, hit});
      if (hit) {
        const long i = index(p);
        if (i >= 0 && stamp_[i] != scan_) {
          stamp_[i] = scan_;
          update(i, 0.847f);
        }
      }
    }
    for (const auto& r : rays_) {
      bubble::map::detail::Dda dda(o, r.end, 10.0);
      while (true) {
        ++visits;
        const long i = index(dda.key[0], dda.key[1], dda.key[2]);
        if (i >= 0 && stamp_[i] != scan_) {
          stamp_[i] = scan_;
          update(i, -0.405f);
        }
        if (dda.done()) break;
        dda.advance();
      }
    }
    return visits;
  }

 private:
  struct R {
    Vec3d end;
    bool hit;
  };
  long index(int x, int y, int z) const {
    x += NX / 2, y += NY / 2, z += 40;
    if (x < 0 || y < 0 || z < 0 || x >= NX || y >= NY || z >= NZ) return -1;
    return (static_cast<long>(x) * NY + y) * NZ + z;
  }
  long index(const Vec3d& p) const {
    return index(static_cast<int>(std::floor(p.x() * 10)), static_cast<int>(std::floor(p.y() * 10)),
                 static_cast<int>(std::floor(p.z() * 10)));
  }
  void update(long i, float l) {
    float v = lo_[i] + l;
    v = std::min(3.476f, std::max(-1.992f, v));
    lo_[i] = v;
    state_[i] = v > 0.0f ? 2 : 1;
  }
  std::vector<float> lo_;
  std::vector<std::uint8_t> state_;
  std::vector<std::uint16_t> stamp_;
  std::vector<R> rays_;
  std::uint16_t scan_ = 0;
};

void BM_Integrate_DenseDDA(benchmark::State& st) {
  static DenseGrid* grid = new DenseGrid();  // 64 x 64 x 16 m at 0.1 m: ~460 MB, built once
  const auto& sc = scans();
  std::size_t i = 0, visits = 0, n = 0;
  std::vector<double> per_scan;
  WallRecord wall;
  for (auto _ : st) {
    const double w0 = wallMs();
    const double t0 = threadCpuMs();
    visits += grid->integrate(sc[i % sc.size()]);
    per_scan.push_back(threadCpuMs() - t0);
    // The dense array is built once and never "new" (its cost does not
    // depend on what it has seen), so every scan counts as seen.
    wall.add(st, sc.size() + i, sc.size(), wallMs() - w0);
    ++i;
    ++n;
  }
  wall.report(st);
  st.counters.erase("wall_new_ms");
  st.counters.erase("first_scan_ms");
  st.counters["scan_cpu_ms"] = medianOf(per_scan);
  st.counters["cell_visits_per_scan"] = static_cast<double>(visits) / static_cast<double>(n);
}

}  // namespace

// UseManualTime: the Time column is the wall clock of the integrate() calls
// only (see the header comment); the CPU column is the benchmark thread's
// CPU time (process CPU time for the 2-thread row: both threads).
#define BUBBLE_INTEGRATE_BENCH(fn) \
  BENCHMARK(fn)->UseManualTime()->Unit(benchmark::kMillisecond)->Iterations(48)->Repetitions(3)->ReportAggregatesOnly(true)
BUBBLE_INTEGRATE_BENCH(BM_Integrate_Ours_1T);
BUBBLE_INTEGRATE_BENCH(BM_Integrate_Ours_2T)->MeasureProcessCPUTime();
BUBBLE_INTEGRATE_BENCH(BM_Integrate_Ours_FreeRange10_1T);
BUBBLE_INTEGRATE_BENCH(BM_Integrate_Ours_FreeRange10_2T)->MeasureProcessCPUTime();
BUBBLE_INTEGRATE_BENCH(BM_Integrate_Ours_Exact_1T);
BUBBLE_INTEGRATE_BENCH(BM_Integrate_DenseDDA);
BENCHMARK(BM_Integrate_OctoMap)->UseManualTime()->Unit(benchmark::kMillisecond)->Iterations(3)->Repetitions(1);

BENCHMARK_MAIN();
