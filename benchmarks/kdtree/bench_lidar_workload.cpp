// LiDAR-like workload for bubble::kdtree::IkdTree: scans of 24,000 points
// taken by a sensor moving through a procedural forest (ground plane plus
// tree trunks), inserted with 0.1 m down-sampling until the tree holds
// 2 million points.
//
// Targets (issue #3): median insert per scan <= 5 ms; median nearestDistance
// <= 2 us. Baselines in the same run, on the same scans:
//   insert: a voxel hash filter (first point per 0.1 m cube) feeding
//           nanoflann's KDTreeSingleIndexDynamicAdaptor;
//   query:  nanoflann's static index (leaf size 10) built on the ikd-tree's
//           final 2M points, same query points (1-NN).
// Times are thread CPU time (the machine is shared; see docs/benchmarks.md);
// wall-clock medians are reported next to them.
//
// Env: BUBBLE_BENCH_TARGET_POINTS (default 2000000) to try other sizes.
#include <benchmark/benchmark.h>

// nanoflann 1.4 copies a partly initialised bounding box inside its dynamic
// index; GCC 12 flags that in nanoflann's own code when instantiated here.
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#include <nanoflann.hpp>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <ctime>
#include <memory>
#include <random>
#include <string>
#include <unordered_set>
#include <vector>

#include "bubble/kdtree/ikd_tree.hpp"

namespace {

using bubble::Vec3d;
using bubble::Vec3f;

double cpuNow() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}
double wallNow() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}
double median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}
double percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<std::size_t>(p * static_cast<double>(v.size())))];
}

// ---- procedural forest and a ray-casting LiDAR ----------------------------
// Ground z = 0; one vertical trunk per 4 m grid cell (jittered centre, radius
// 0.15-0.45 m, height 4-12 m) except in a 3 m wide corridor along the path.
class Forest {
 public:
  static constexpr double kCell = 4.0;

  struct Trunk {
    double cx, cy, r, h;
    bool present;
  };

  Trunk trunk(long ix, long iy) const {
    // Hash of the cell -> deterministic trunk, so the forest is unbounded.
    std::uint64_t h = static_cast<std::uint64_t>(ix) * 0x9E3779B97F4A7C15ULL ^
                      static_cast<std::uint64_t>(iy) * 0xC2B2AE3D27D4EB4FULL;
    auto next = [&h]() {
      h ^= h >> 33;
      h *= 0xff51afd7ed558ccdULL;
      h ^= h >> 33;
      h *= 0xc4ceb9fe1a85ec53ULL;
      h ^= h >> 33;
      return static_cast<double>(h >> 11) * (1.0 / 9007199254740992.0);
    };
    Trunk t;
    t.cx = (static_cast<double>(ix) + 0.2 + 0.6 * next()) * kCell;
    t.cy = (static_cast<double>(iy) + 0.2 + 0.6 * next()) * kCell;
    t.r = 0.15 + 0.3 * next();
    t.h = 4.0 + 8.0 * next();
    t.present = std::abs(t.cy - pathY(t.cx)) > 1.5 + t.r;
    return t;
  }

  static double pathY(double x) { return 6.0 * std::sin(x / 25.0); }

  // Distance along the unit ray (o, d) to the first hit within max_t, or a
  // negative value for no hit.
  double cast(const Vec3d& o, const Vec3d& d, double max_t) const {
    double t_hit = max_t;
    bool hit = false;
    if (d.z() < -1e-9) {
      const double tg = -o.z() / d.z();
      if (tg < t_hit) {
        t_hit = tg;
        hit = true;
      }
    }
    // 2-D DDA over the trunk grid (Amanatides & Woo 1987).
    const double dxy = std::hypot(d.x(), d.y());
    if (dxy > 1e-9) {
      long ix = static_cast<long>(std::floor(o.x() / kCell));
      long iy = static_cast<long>(std::floor(o.y() / kCell));
      const int sx = d.x() > 0 ? 1 : -1, sy = d.y() > 0 ? 1 : -1;
      const double inf = std::numeric_limits<double>::infinity();
      double tx = std::abs(d.x()) < 1e-12 ? inf
                                          : ((static_cast<double>(ix + (sx > 0 ? 1 : 0)) * kCell) - o.x()) / d.x();
      double ty = std::abs(d.y()) < 1e-12 ? inf
                                          : ((static_cast<double>(iy + (sy > 0 ? 1 : 0)) * kCell) - o.y()) / d.y();
      const double dtx = std::abs(d.x()) < 1e-12 ? inf : kCell / std::abs(d.x());
      const double dty = std::abs(d.y()) < 1e-12 ? inf : kCell / std::abs(d.y());
      double t_cell = 0.0;
      // Trunks lie inside their cell, so the first cell with a hit wins.
      while (t_cell < t_hit) {
        const Trunk tr = trunk(ix, iy);
        if (tr.present) {
          const double ox = o.x() - tr.cx, oy = o.y() - tr.cy;
          const double a = d.x() * d.x() + d.y() * d.y();
          const double b = ox * d.x() + oy * d.y();
          const double cc = ox * ox + oy * oy - tr.r * tr.r;
          const double disc = b * b - a * cc;
          if (disc >= 0.0) {
            const double t = (-b - std::sqrt(disc)) / a;
            const double z = o.z() + t * d.z();
            if (t > 0.0 && t < t_hit && z >= 0.0 && z <= tr.h) {
              t_hit = t;
              hit = true;
              break;
            }
          }
        }
        if (tx < ty) {
          t_cell = tx;
          tx += dtx;
          ix += sx;
        } else {
          t_cell = ty;
          ty += dty;
          iy += sy;
        }
      }
    }
    return hit ? t_hit : -1.0;
  }
};

// A Livox-like non-repetitive pattern: random directions over a 360 deg x
// [-30, +20] deg field of view, 40 m range, 2 cm range noise; rays are cast
// until `points` of them hit something.
std::vector<Vec3f> scan(const Forest& f, const Vec3d& origin, std::size_t points, std::mt19937& rng) {
  std::uniform_real_distribution<double> az(-M_PI, M_PI);
  std::uniform_real_distribution<double> el(std::sin(-30.0 * M_PI / 180.0), std::sin(20.0 * M_PI / 180.0));
  std::normal_distribution<double> noise(0.0, 0.02);
  std::vector<Vec3f> out;
  out.reserve(points);
  for (std::size_t attempts = 0; out.size() < points && attempts < 20 * points; ++attempts) {
    const double a = az(rng), sz = el(rng);
    const double cz = std::sqrt(1.0 - sz * sz);
    const Vec3d d(cz * std::cos(a), cz * std::sin(a), sz);
    const double t = f.cast(origin, d, 40.0);
    if (t > 0.0) out.push_back((origin + (t + noise(rng)) * d).cast<float>());
  }
  return out;
}

// ---- baselines -------------------------------------------------------------
struct Cloud {
  std::vector<Vec3f> pts;
  std::size_t kdtree_get_point_count() const { return pts.size(); }
  double kdtree_get_pt(std::size_t i, std::size_t d) const { return pts[i][static_cast<int>(d)]; }
  template <class B>
  bool kdtree_get_bbox(B&) const {
    return false;
  }
};
using Metric = nanoflann::L2_Simple_Adaptor<double, Cloud, double>;
using DynIndex = nanoflann::KDTreeSingleIndexDynamicAdaptor<Metric, Cloud, 3>;
using StaticIndex = nanoflann::KDTreeSingleIndexAdaptor<Metric, Cloud, 3>;

struct KeyHash {
  std::size_t operator()(const std::array<std::int64_t, 3>& k) const {
    return static_cast<std::size_t>((static_cast<std::uint64_t>(k[0]) * 73856093ULL) ^
                                    (static_cast<std::uint64_t>(k[1]) * 19349663ULL) ^
                                    (static_cast<std::uint64_t>(k[2]) * 83492791ULL));
  }
};

// Voxel filter (first point per cube) + nanoflann dynamic adaptor.
struct HashPlusDynamic {
  double m;
  Cloud cloud;
  std::unordered_set<std::array<std::int64_t, 3>, KeyHash> cubes;
  DynIndex index;
  explicit HashPlusDynamic(double m_) : m(m_), index(3, cloud, nanoflann::KDTreeSingleIndexAdaptorParams(10)) {}
  void insert(const std::vector<Vec3f>& scan) {
    const std::size_t first = cloud.pts.size();
    for (const auto& p : scan) {
      const std::array<std::int64_t, 3> k{static_cast<std::int64_t>(std::floor(p.x() / m)),
                                          static_cast<std::int64_t>(std::floor(p.y() / m)),
                                          static_cast<std::int64_t>(std::floor(p.z() / m))};
      if (cubes.insert(k).second) cloud.pts.push_back(p);
    }
    if (cloud.pts.size() > first)
      index.addPoints(static_cast<std::uint32_t>(first), static_cast<std::uint32_t>(cloud.pts.size() - 1));
  }
  double nearestDistance(const Vec3d& q) const {
    std::uint32_t idx = 0;
    double d2 = 0.0;
    nanoflann::KNNResultSet<double, std::uint32_t> rs(1);
    rs.init(&idx, &d2);
    index.findNeighbors(rs, q.data(), nanoflann::SearchParams());
    return std::sqrt(d2);
  }
};

std::size_t targetPoints() {
  const char* e = std::getenv("BUBBLE_BENCH_TARGET_POINTS");
  return e != nullptr ? static_cast<std::size_t>(std::atoll(e)) : std::size_t{2000000};
}

// Query points around the sensor, as sphere centres would be.
std::vector<Vec3d> queriesAround(const Vec3d& c, std::size_t n, std::mt19937& rng) {
  std::uniform_real_distribution<double> u(-10.0, 10.0), uz(0.3, 4.0);
  std::vector<Vec3d> q(n);
  for (auto& p : q) p = Vec3d(c.x() + u(rng), c.y() + u(rng), uz(rng));
  return q;
}

void BM_LidarGrowTo2M(benchmark::State& state) {
  const std::size_t target = targetPoints();
  const double ds = 0.1;
  for (auto _ : state) {
    Forest forest;
    std::mt19937 rng(2023);
    bubble::kdtree::IkdTreeParams params;
    params.downsample_m = ds;
    params.record_removed = false;
    bubble::kdtree::IkdTree<Vec3f> tree(params);
    HashPlusDynamic base(ds);

    std::vector<double> ikd_cpu_ms, ikd_wall_ms, base_cpu_ms, ikd_nd_us, base_nd_us;
    std::size_t scans = 0, inserted = 0, dropped = 0, replaced = 0;
    double x = 0.0;
    while (tree.size() < target && scans < 2000) {
      const Vec3d origin(x, Forest::pathY(x), 1.5);
      const auto pts = scan(forest, origin, 24000, rng);
      const double w0 = wallNow();
      const double c0 = cpuNow();
      const auto st = tree.insert(pts);
      const double c1 = cpuNow();
      ikd_wall_ms.push_back(1e3 * (wallNow() - w0));
      ikd_cpu_ms.push_back(1e3 * (c1 - c0));
      inserted += st.inserted;
      dropped += st.downsample_dropped;
      replaced += st.replaced;
      const double b0 = cpuNow();
      base.insert(pts);
      base_cpu_ms.push_back(1e3 * (cpuNow() - b0));
      if (scans % 10 == 9) {
        const auto qs = queriesAround(origin, 2000, rng);
        double sum = 0.0;
        const double q0 = cpuNow();
        for (const auto& q : qs) sum += tree.nearestDistance(q).value_or(0.0);
        const double q1 = cpuNow();
        for (const auto& q : qs) sum -= base.nearestDistance(q);
        const double q2 = cpuNow();
        benchmark::DoNotOptimize(sum);
        ikd_nd_us.push_back(1e6 * (q1 - q0) / static_cast<double>(qs.size()));
        base_nd_us.push_back(1e6 * (q2 - q1) / static_cast<double>(qs.size()));
      }
      ++scans;
      x += 1.0;  // 1 m between scans (10 Hz at 10 m/s)
    }

    // Final tree: nearestDistance vs nanoflann's static index on the same
    // points; the two must agree.
    Cloud final_cloud;
    final_cloud.pts = tree.box(bubble::Aabb(Vec3d::Constant(-1e6), Vec3d::Constant(1e6)));
    StaticIndex stat(3, final_cloud, nanoflann::KDTreeSingleIndexAdaptorParams(10));
    stat.buildIndex();
    std::mt19937 qrng(7);
    std::uniform_real_distribution<double> ux(0.0, x), uy(-15.0, 15.0), uz(0.3, 4.0);
    std::vector<Vec3d> qs(20000);
    for (auto& q : qs) q = Vec3d(ux(qrng), Forest::pathY(q.x()) + uy(qrng), uz(qrng));
    std::vector<double> d_ikd(qs.size()), d_stat(qs.size());
    const double f0 = cpuNow();
    for (std::size_t i = 0; i < qs.size(); ++i) d_ikd[i] = *tree.nearestDistance(qs[i]);
    const double f1 = cpuNow();
    for (std::size_t i = 0; i < qs.size(); ++i) {
      std::uint32_t idx = 0;
      double d2 = 0.0;
      stat.knnSearch(qs[i].data(), 1, &idx, &d2);
      d_stat[i] = std::sqrt(d2);
    }
    const double f2 = cpuNow();
    bool agree = true;
    for (std::size_t i = 0; i < qs.size(); ++i) agree = agree && std::abs(d_ikd[i] - d_stat[i]) < 1e-9;

    state.SetIterationTime(median(ikd_cpu_ms) * 1e-3);
    auto& c = state.counters;
    c["scans"] = static_cast<double>(scans);
    c["final_points"] = static_cast<double>(tree.size());
    c["inserted"] = static_cast<double>(inserted);
    c["downsample_dropped"] = static_cast<double>(dropped);
    c["replaced"] = static_cast<double>(replaced);
    c["insert_ms_median"] = median(ikd_cpu_ms);
    c["insert_ms_p90"] = percentile(ikd_cpu_ms, 0.9);
    c["insert_ms_max"] = percentile(ikd_cpu_ms, 1.0);
    c["insert_wall_ms_median"] = median(ikd_wall_ms);
    c["base_insert_ms_median"] = median(base_cpu_ms);
    c["base_insert_ms_max"] = percentile(base_cpu_ms, 1.0);
    c["insert_ratio_ikd_over_base"] = median(ikd_cpu_ms) / median(base_cpu_ms);
    c["nd_us_median"] = median(ikd_nd_us);
    c["base_nd_us_median"] = median(base_nd_us);
    c["final_nd_us"] = 1e6 * (f1 - f0) / static_cast<double>(qs.size());
    c["final_static_nd_us"] = 1e6 * (f2 - f1) / static_cast<double>(qs.size());
    c["final_nd_ratio_ikd_over_static"] = (f1 - f0) / (f2 - f1);
    c["final_agree"] = agree ? 1.0 : 0.0;
    c["node_bytes"] = static_cast<double>(tree.nodeBytes());
    c["nodes_per_point"] = static_cast<double>(tree.nodeCount()) / static_cast<double>(tree.size());
    c["height"] = static_cast<double>(tree.height());
    c["state_bytes_per_point"] = static_cast<double>(tree.memoryBytes()) / static_cast<double>(tree.size());
    if (!agree) state.SkipWithError("nearestDistance differs from nanoflann's static index");
  }
}
BENCHMARK(BM_LidarGrowTo2M)->Iterations(1)->UseManualTime()->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
