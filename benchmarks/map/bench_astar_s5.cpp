// Session 5: the hot paths of a FUEL-style plan, new code vs the frozen
// session-4 code in the same run, on the same inputs, with the same answers
// (the counters, blocked_rate, sum_len_m etc., match between S4 and S5; the
// tests check the answers bit for bit):
// - CastRay*: OccupancyGrid::castRay(unknown_blocks = false) batches as the
//   sampling viewpoint generator casts them (from candidate viewpoints 1.5 -
//   2.5 m around frontier-like targets to cells around the target), on a map
//   built from 16 AVIA scans of the cluttered 60 m scene (unknown space
//   included). S4 = the session-4 walk (detail::Dda + Accessor, copied below).
// - CostsFrom30*: PathPlanner::pathCostsFrom, one start to 30 goals within
//   12 m, 8 starts, warm masks, connectivity caches dropped before each row
//   as after a scan: on the scanned map with the explorer's cost-matrix
//   params (below; Bubble's cost matrix), and (Known) on the fully known
//   scene with the defaults (vehicle 0.3 m, exact, 2e5 expansions).
// - FuelMatrix20*: the explorer's FUEL cost matrix: all pairs of 20
//   viewpoints, segmentFree then (if blocked) findPath with the matrix
//   planner's params (radius 0.4 m, unknown free, no straight-line shortcut,
//   2,500 expansions), on the scanned map, derived caches dropped first.
// S4 = bubble::map_s4::PathPlanner (astar_s4_baseline.cpp, the session-4
// source in its own namespace). Each benchmark reports its per-iteration
// thread CPU time (median_ms over the iterations) besides Google Benchmark's
// CPU column; run with repetitions and random interleaving (docs/benchmarks.md).
#include <benchmark/benchmark.h>
#include <time.h>

#include <algorithm>
#include <random>
#include <stdexcept>

#include "astar_s4_baseline.hpp"
#include "avia_scene.hpp"
#include "bubble/map/astar.hpp"
#include "bubble/map/detail/dda.hpp"

namespace {

using bubble::Vec3d;
namespace bm = bubble::map;

double threadCpuMs() {
  timespec ts;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return ts.tv_sec * 1e3 + ts.tv_nsec * 1e-6;
}
double median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

// ---- the session-4 castRay, verbatim in behaviour --------------------------
bm::OccupancyGrid::RayHit castRayS4(const bm::OccupancyGrid& g, const Vec3d& from, const Vec3d& to,
                                    bool unknown_blocks) {
  bm::OccupancyGrid::RayHit hit;
  bm::CellKey ka, kb;
  if (!g.coordToKeyChecked(from, ka) || !g.coordToKeyChecked(to, kb)) {
    hit.blocked = true;
    hit.state = bm::CellState::Unknown;
    hit.point = from;
    hit.key = ka;
    return hit;
  }
  bm::detail::Dda dda(from, to, 1.0 / g.resolution());
  bm::OccupancyGrid::Accessor acc(g);
  while (true) {
    const bm::CellState s = acc.state(dda.key[0], dda.key[1], dda.key[2]);
    if (s == bm::CellState::Occupied || (unknown_blocks && s == bm::CellState::Unknown)) {
      hit.blocked = true;
      hit.key = bm::CellKey(dda.key[0], dda.key[1], dda.key[2]);
      hit.point = from + std::min(1.0, std::max(0.0, dda.t_entry)) * (to - from);
      hit.state = s;
      return hit;
    }
    if (dda.done()) {
      hit.blocked = false;
      hit.key = bm::CellKey(dda.key[0], dda.key[1], dda.key[2]);
      hit.point = to;
      hit.state = s;
      return hit;
    }
    dda.advance();
  }
}

/// The explorer's cost-matrix planner (Explorer::Impl::matrixParams with the
/// default vehicle radius 0.3 + margin 0.1 m).
bm::AStarParams matrixParams() {
  bm::AStarParams a;
  a.vehicle_radius_m = 0.4;
  a.max_expansions = 2500;
  a.unknown_is_free = true;
  a.shortcut_straight_line = false;
  return a;
}

struct Worlds {
  bm::OccupancyGrid scanned;  ///< 16 AVIA scans integrated
  bm::OccupancyGrid known;    ///< ground truth, [-30, 30]^2 x [0, 5] m
  std::vector<std::pair<Vec3d, Vec3d>> rays;
  std::vector<Vec3d> starts, goals;  ///< CostsFrom30Known: 8 starts, 30 goals each
  std::vector<Vec3d> mstarts, mgoals;  ///< CostsFrom30: the same on the scanned map
  std::vector<Vec3d> viewpoints;     ///< FuelMatrix20
};

const Worlds& worlds() {
  static const Worlds w = [] {
    Worlds w;
    const auto scene = bubble::bench::makeScene();
    bm::OccupancyGridParams gp;
    gp.free_space_range_m = 10.0;  // as the explorer
    w.scanned = bm::OccupancyGrid(gp);
    for (const auto& s : bubble::bench::aviaScans(scene)) w.scanned.integrate(s);
    auto& g = w.known;
    for (int x = -300; x < 300; ++x)
      for (int y = -300; y < 300; ++y) {
        g.setCellState(bm::CellKey(x, y, -1), bm::CellState::Occupied);
        for (int z = 0; z < 50; ++z) g.setCellState(bm::CellKey(x, y, z), bm::CellState::Free);
      }
    for (const auto& b : scene.boxes) {
      const auto lo = g.coordToKey(b.min), hi = g.coordToKey(b.max);
      for (int x = lo.x; x <= hi.x; ++x)
        for (int y = lo.y; y <= hi.y; ++y)
          for (int z = std::max(0, lo.z); z <= std::min(49, hi.z); ++z)
            g.setCellState(bm::CellKey(x, y, z), bm::CellState::Occupied);
    }
    std::mt19937 rng(11);
    // Rays: 100 "clusters" = free cells of the scanned map near the flight
    // line; per cluster 40 candidate points on the sampling cylinder (free)
    // and 100 target cells within 0.8 m of the cluster centre.
    std::uniform_real_distribution<double> ux(-22, 24), uy(-9, 9), uz(0.3, 4.0), u1(-1, 1), ua(0, 2 * M_PI),
        ur(1.5, 2.5), uh(-0.5, 0.5);
    int clusters = 0;
    while (clusters < 100) {
      const Vec3d c(ux(rng), uy(rng), uz(rng));
      if (!w.scanned.isFree(c)) continue;
      ++clusters;
      std::vector<Vec3d> cand;
      for (int t = 0; t < 400 && cand.size() < 40; ++t) {
        const double a = ua(rng), r = ur(rng);
        const Vec3d p = c + Vec3d(r * std::cos(a), r * std::sin(a), uh(rng));
        if (w.scanned.isFree(p)) cand.push_back(p);
      }
      for (const Vec3d& p : cand)
        for (int k = 0; k < 100; ++k) w.rays.emplace_back(p, c + 0.8 * Vec3d(u1(rng), u1(rng), u1(rng)));
    }
    // A* end points: traversable cells of the known world.
    bm::AStarParams p;
    bm::PathPlanner check(g, p);
    std::uniform_real_distribution<double> uxy(-26, 26), ul(-12, 12), uz2(0.6, 4.4);
    while (w.starts.size() < 8) {
      const Vec3d s(uxy(rng), uxy(rng), uz2(rng));
      if (!check.traversable(g.coordToKey(s))) continue;
      w.starts.push_back(s);
      for (int n = 0; n < 30;) {
        const Vec3d q = s + Vec3d(ul(rng), ul(rng), 0.0);
        const Vec3d q2(q.x(), q.y(), uz2(rng));
        if (!check.traversable(g.coordToKey(q2))) continue;
        w.goals.push_back(q2);
        ++n;
      }
    }
    bm::AStarParams mp = matrixParams();
    bm::PathPlanner mcheck(w.scanned, mp);
    while (w.mstarts.size() < 8) {
      const Vec3d s(ux(rng), uy(rng), uz(rng));
      if (!w.scanned.isFree(s) || !mcheck.traversable(w.scanned.coordToKey(s))) continue;
      w.mstarts.push_back(s);
      for (int n = 0; n < 30;) {
        const Vec3d q(s.x() + ul(rng), std::max(-9.0, std::min(9.0, s.y() + ul(rng))), uz(rng));
        if (!w.scanned.isFree(q) || !mcheck.traversable(w.scanned.coordToKey(q))) continue;
        w.mgoals.push_back(q);
        ++n;
      }
    }
    while (w.viewpoints.size() < 20) {
      const Vec3d v(ux(rng), uy(rng), uz(rng));
      if (w.scanned.isFree(v) && mcheck.traversable(w.scanned.coordToKey(v))) w.viewpoints.push_back(v);
    }
    return w;
  }();
  return w;
}

// ---- castRay ----------------------------------------------------------------

template <bool kNew>
void castRays(benchmark::State& st, bool unknown_blocks) {
  const Worlds& w = worlds();
  std::vector<double> ms;
  std::size_t blocked = 0, n = 0;
  for (auto _ : st) {
    const double t0 = threadCpuMs();
    std::size_t b = 0;
    for (const auto& r : w.rays)
      b += (kNew ? w.scanned.castRay(r.first, r.second, unknown_blocks)
                 : castRayS4(w.scanned, r.first, r.second, unknown_blocks))
               .blocked;
    ms.push_back(threadCpuMs() - t0);
    benchmark::DoNotOptimize(b);
    blocked += b;
    n += w.rays.size();
  }
  st.counters["median_ms"] = median(ms);
  st.counters["rays"] = static_cast<double>(w.rays.size());
  st.counters["blocked_rate"] = static_cast<double>(blocked) / static_cast<double>(n);
}
void BM_CastRay_S4(benchmark::State& st) { castRays<false>(st, false); }
void BM_CastRay_S5(benchmark::State& st) { castRays<true>(st, false); }
void BM_CastRayUnknownBlocks_S4(benchmark::State& st) { castRays<false>(st, true); }
void BM_CastRayUnknownBlocks_S5(benchmark::State& st) { castRays<true>(st, true); }

// ---- PathPlanner ---------------------------------------------------------------

template <class Planner>
void costsFrom30(benchmark::State& st, bool known) {
  const Worlds& w = worlds();
  const bm::AStarParams p = known ? bm::AStarParams{} : matrixParams();
  Planner planner(known ? w.known : w.scanned, p);
  const std::vector<Vec3d>& starts = known ? w.starts : w.mstarts;
  const std::vector<Vec3d>& all_goals = known ? w.goals : w.mgoals;
  const std::size_t kGoals = 30;
  const auto row = [&](std::size_t s) {
    const std::vector<Vec3d> goals(all_goals.begin() + static_cast<std::ptrdiff_t>(s * kGoals),
                                   all_goals.begin() + static_cast<std::ptrdiff_t>((s + 1) * kGoals));
    return planner.pathCostsFrom(starts[s], goals);
  };
  for (std::size_t s = 0; s < starts.size(); ++s) row(s);  // warm masks
  std::vector<double> ms;
  double len = 0.0, exp = 0.0;
  std::size_t ok = 0, n = 0;
  for (auto _ : st) {
    const double t0 = threadCpuMs();
    for (std::size_t s = 0; s < starts.size(); ++s) {
      // After a scan the planner drops its connectivity caches (a tiny box
      // far away: no mask is recomputed).
      planner.invalidate(bubble::Aabb(Vec3d(500, 500, 500), Vec3d(500.01, 500.01, 500.01)));
      for (const bm::PathResult& r : row(s)) {
        ok += r.status == bm::PathStatus::Success;
        len += r.length_m;
        exp = std::max(exp, static_cast<double>(r.expansions));
        ++n;
      }
    }
    ms.push_back(threadCpuMs() - t0);
  }
  st.counters["median_ms"] = median(ms);
  st.counters["success_rate"] = static_cast<double>(ok) / static_cast<double>(n);
  st.counters["sum_len_m"] = len / static_cast<double>(st.iterations());
  st.counters["max_expansions"] = exp;
}
void BM_CostsFrom30_S4(benchmark::State& st) { costsFrom30<bubble::map_s4::PathPlanner>(st, false); }
void BM_CostsFrom30_S5(benchmark::State& st) { costsFrom30<bm::PathPlanner>(st, false); }
void BM_CostsFrom30Known_S4(benchmark::State& st) { costsFrom30<bubble::map_s4::PathPlanner>(st, true); }
void BM_CostsFrom30Known_S5(benchmark::State& st) { costsFrom30<bm::PathPlanner>(st, true); }

template <class Planner>
void fuelMatrix(benchmark::State& st) {
  const Worlds& w = worlds();
  Planner planner(w.scanned, matrixParams());
  const auto run = [&](std::size_t& ok, std::size_t& straight, double& len) {
    for (std::size_t a = 0; a < w.viewpoints.size(); ++a)
      for (std::size_t b = a + 1; b < w.viewpoints.size(); ++b) {
        if (planner.segmentFree(w.viewpoints[a], w.viewpoints[b])) {
          ++straight;
          continue;
        }
        const bm::PathResult r = planner.findPath(w.viewpoints[a], w.viewpoints[b]);
        ok += r.status == bm::PathStatus::Success;
        len += r.length_m;
      }
  };
  std::size_t ok = 0, straight = 0;
  double len = 0.0;
  run(ok, straight, len);  // warm masks
  ok = straight = 0;
  len = 0.0;
  std::vector<double> ms;
  for (auto _ : st) {
    const double t0 = threadCpuMs();
    planner.invalidate(bubble::Aabb(Vec3d(500, 500, 500), Vec3d(500.01, 500.01, 500.01)));
    run(ok, straight, len);
    ms.push_back(threadCpuMs() - t0);
  }
  const double it = static_cast<double>(st.iterations());
  st.counters["median_ms"] = median(ms);
  st.counters["searched_ok_per_iter"] = static_cast<double>(ok) / it;
  st.counters["straight_per_iter"] = static_cast<double>(straight) / it;
  st.counters["sum_len_m"] = len / it;
}
void BM_FuelMatrix20_S4(benchmark::State& st) { fuelMatrix<bubble::map_s4::PathPlanner>(st); }
void BM_FuelMatrix20_S5(benchmark::State& st) { fuelMatrix<bm::PathPlanner>(st); }

}  // namespace

BENCHMARK(BM_CastRay_S4)->Unit(benchmark::kMillisecond)->Iterations(5);
BENCHMARK(BM_CastRay_S5)->Unit(benchmark::kMillisecond)->Iterations(5);
BENCHMARK(BM_CastRayUnknownBlocks_S4)->Unit(benchmark::kMillisecond)->Iterations(5);
BENCHMARK(BM_CastRayUnknownBlocks_S5)->Unit(benchmark::kMillisecond)->Iterations(5);
BENCHMARK(BM_CostsFrom30_S4)->Unit(benchmark::kMillisecond)->Iterations(5);
BENCHMARK(BM_CostsFrom30_S5)->Unit(benchmark::kMillisecond)->Iterations(5);
BENCHMARK(BM_CostsFrom30Known_S4)->Unit(benchmark::kMillisecond)->Iterations(1);
BENCHMARK(BM_CostsFrom30Known_S5)->Unit(benchmark::kMillisecond)->Iterations(1);
BENCHMARK(BM_FuelMatrix20_S4)->Unit(benchmark::kMillisecond)->Iterations(5);
BENCHMARK(BM_FuelMatrix20_S5)->Unit(benchmark::kMillisecond)->Iterations(5);

BENCHMARK_MAIN();
