// Procedural cluttered scenes, scanned into an OccupancyGrid with synthetic
// LiDAR rays (analytic ray casting against boxes and vertical cylinders), for
// the viewpoint tests and benchmarks. Shared by tests/viewpoint and
// benchmarks/viewpoint.
#pragma once

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <random>
#include <vector>

#include "bubble/core/types.hpp"
#include "bubble/frontier/frontier_extractor.hpp"
#include "bubble/kdtree/ikd_tree.hpp"
#include "bubble/map/occupancy_grid.hpp"

namespace bubble {
namespace vptest {

struct Cylinder {
  double x, y, radius, z0, z1;
};

struct Scene {
  Aabb bounds;                  ///< exploration box
  std::vector<Aabb> boxes;      ///< solid boxes
  std::vector<Cylinder> cylinders;  ///< vertical solid cylinders
};

/// Ray o + t d (|d| = 1) against a box: entry t in [0, tmax), or +inf.
inline double hitBox(const Aabb& b, const Vec3d& o, const Vec3d& d, double tmax) {
  double t0 = 0.0, t1 = tmax;
  for (int i = 0; i < 3; ++i) {
    if (std::abs(d[i]) < 1e-12) {
      if (o[i] < b.min[i] || o[i] > b.max[i]) return std::numeric_limits<double>::infinity();
      continue;
    }
    double ta = (b.min[i] - o[i]) / d[i], tb = (b.max[i] - o[i]) / d[i];
    if (ta > tb) std::swap(ta, tb);
    t0 = std::max(t0, ta);
    t1 = std::min(t1, tb);
    if (t0 > t1) return std::numeric_limits<double>::infinity();
  }
  return t0;
}

inline double hitCylinder(const Cylinder& c, const Vec3d& o, const Vec3d& d, double tmax) {
  const double ox = o.x() - c.x, oy = o.y() - c.y;
  const double a = d.x() * d.x() + d.y() * d.y();
  const double b = 2.0 * (ox * d.x() + oy * d.y());
  const double cc = ox * ox + oy * oy - c.radius * c.radius;
  const double inf = std::numeric_limits<double>::infinity();
  double t;
  if (cc <= 0.0) {
    t = 0.0;  // origin inside the infinite cylinder
  } else {
    if (a < 1e-12) return inf;
    const double disc = b * b - 4.0 * a * cc;
    if (disc < 0.0) return inf;
    t = (-b - std::sqrt(disc)) / (2.0 * a);
    if (t < 0.0) return inf;
  }
  // Clip to the z-range: the side hit is valid if its z is inside; else the
  // cap planes could be hit (rays from above/below).
  double z = o.z() + t * d.z();
  if (z >= c.z0 && z <= c.z1) return t <= tmax ? t : inf;
  if (std::abs(d.z()) < 1e-12) return inf;
  const double zc = z > c.z1 ? c.z1 : c.z0;
  const double tc = (zc - o.z()) / d.z();
  if (tc < t || tc > tmax) return inf;
  const double px = o.x() + tc * d.x() - c.x, py = o.y() + tc * d.y() - c.y;
  return px * px + py * py <= c.radius * c.radius ? tc : inf;
}

inline double castScene(const Scene& s, const Vec3d& o, const Vec3d& d, double tmax) {
  double t = std::numeric_limits<double>::infinity();
  for (const auto& b : s.boxes) t = std::min(t, hitBox(b, o, d, std::min(t, tmax)));
  for (const auto& c : s.cylinders) t = std::min(t, hitCylinder(c, o, d, std::min(t, tmax)));
  return t;
}

inline bool insideObstacle(const Scene& s, const Vec3d& p, double margin) {
  for (const auto& b : s.boxes)
    if (b.inflated(margin).contains(p)) return true;
  for (const auto& c : s.cylinders)
    if (p.z() >= c.z0 - margin && p.z() <= c.z1 + margin &&
        std::hypot(p.x() - c.x, p.y() - c.y) <= c.radius + margin)
      return true;
  return false;
}

/// A full-sphere scan (n_az x n_el directions) from `o`. Rays that hit nothing
/// within `range_m` end beyond it, so the grid clears them to its max range.
inline PointCloud scanScene(const Scene& s, const Vec3d& o, int n_az, int n_el, double range_m) {
  PointCloud pc;
  pc.sensor_pose.position = o;
  const double pi = 3.14159265358979323846;
  for (int j = 0; j < n_el; ++j) {
    const double el = -0.5 * pi + pi * (j + 0.5) / n_el;
    for (int i = 0; i < n_az; ++i) {
      const double az = 2.0 * pi * (i + 0.37 * (j % 3)) / n_az;
      const Vec3d d(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));
      const double t = castScene(s, o, d, range_m);
      pc.points.push_back((o + (t <= range_m ? t : range_m + 1.0) * d).cast<float>());
    }
  }
  return pc;
}

/// Building-like: floor, ceiling, outer walls, interior walls with doors,
/// furniture boxes.
inline Scene makeBuilding(double w, double dpt, double h, int furniture, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  Scene s;
  s.bounds = Aabb(Vec3d(0, 0, 0), Vec3d(w, dpt, h));
  const double t = 0.2;
  s.boxes.push_back(Aabb(Vec3d(-t, -t, -t), Vec3d(w + t, dpt + t, 0.0)));  // floor
  s.boxes.push_back(Aabb(Vec3d(-t, -t, h), Vec3d(w + t, dpt + t, h + t)));  // ceiling
  s.boxes.push_back(Aabb(Vec3d(-t, -t, 0), Vec3d(0, dpt + t, h)));
  s.boxes.push_back(Aabb(Vec3d(w, -t, 0), Vec3d(w + t, dpt + t, h)));
  s.boxes.push_back(Aabb(Vec3d(-t, -t, 0), Vec3d(w + t, 0, h)));
  s.boxes.push_back(Aabb(Vec3d(-t, dpt, 0), Vec3d(w + t, dpt + t, h)));
  // Interior walls every ~5 m along x, each with a 1.2 m door at a random y.
  for (double x = 5.0; x < w - 1.0; x += 5.0 + 2.0 * U(rng)) {
    const double door = 1.0 + (dpt - 3.0) * U(rng);
    s.boxes.push_back(Aabb(Vec3d(x, 0, 0), Vec3d(x + 0.15, door, h)));
    s.boxes.push_back(Aabb(Vec3d(x, door + 1.2, 0), Vec3d(x + 0.15, dpt, h)));
  }
  for (int k = 0; k < furniture; ++k) {
    const Vec3d c(0.5 + (w - 1.0) * U(rng), 0.5 + (dpt - 1.0) * U(rng), 0.0);
    const Vec3d e(0.3 + 1.2 * U(rng), 0.3 + 1.2 * U(rng), 0.4 + 1.4 * U(rng));
    s.boxes.push_back(Aabb(Vec3d(c.x(), c.y(), 0.0), Vec3d(c.x() + e.x(), c.y() + e.y(), std::min(e.z(), h))));
  }
  return s;
}

/// Forest-like: ground, many trunks of random radius, some bushes.
inline Scene makeForest(double w, double dpt, double h, int trees, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  Scene s;
  s.bounds = Aabb(Vec3d(0, 0, 0), Vec3d(w, dpt, h));
  s.boxes.push_back(Aabb(Vec3d(-1, -1, -0.3), Vec3d(w + 1, dpt + 1, 0.0)));
  for (int k = 0; k < trees; ++k)
    s.cylinders.push_back({w * U(rng), dpt * U(rng), 0.12 + 0.3 * U(rng), 0.0, h * (0.6 + 0.4 * U(rng))});
  for (int k = 0; k < trees / 4; ++k) {
    const Vec3d c(w * U(rng), dpt * U(rng), 0.0);
    const double e = 0.3 + 0.6 * U(rng);
    s.boxes.push_back(Aabb(c, c + Vec3d(e, e, 0.3 + 0.7 * U(rng))));
  }
  return s;
}

/// A partly explored map: grid, kd-tree of occupied cell centres, clusters.
struct World {
  Scene scene;
  map::OccupancyGrid grid;
  kdtree::IkdTree<Vec3f> tree;
  std::vector<frontier::FrontierCluster> clusters;
  std::size_t frontier_cells = 0;
};

/// Scans `scene` from `origins` (skipping origins inside obstacles) and
/// extracts the frontier. Points that are inside obstacles are skipped.
inline std::unique_ptr<World> makeWorld(const Scene& scene, const std::vector<Vec3d>& origins, double range_m,
                                        int n_az, int n_el, double resolution_m = 0.1,
                                        std::size_t min_cluster_size = 20) {
  auto w = std::make_unique<World>();
  w->scene = scene;
  map::OccupancyGridParams gp;
  gp.resolution_m = resolution_m;
  gp.max_range_m = range_m;
  w->grid = map::OccupancyGrid(gp);
  for (const Vec3d& o : origins) {
    if (insideObstacle(scene, o, 0.05)) continue;
    w->grid.integrate(scanScene(scene, o, n_az, n_el, range_m));
  }
  std::vector<Vec3f> occ;
  w->grid.forEachKnownCell([&](const map::CellKey& k, map::CellState s) {
    if (s == map::CellState::Occupied) occ.push_back(w->grid.keyToCoord(k).cast<float>());
  });
  w->tree.build(occ);
  frontier::FrontierParams fp;
  fp.box = scene.bounds;
  fp.min_cluster_size = min_cluster_size;
  frontier::FrontierExtractor fe(w->grid, fp);
  fe.recomputeAll();
  w->clusters = fe.clusters();
  w->frontier_cells = 0;
  for (const auto& c : w->clusters) w->frontier_cells += c.size();
  return w;
}

// The benchmarks' scenes, about 20,000 frontier cells each (the viewpoint
// issue's size): a 40 x 20 x 3 m building with 60 furniture boxes scanned
// from two rooms, and a 40 x 40 x 5 m forest of 220 trunks scanned from one
// spot; 0.1 m cells, 7 / 6 m range. Built once per process.
inline const World& benchBuildingWorld() {
  static const std::unique_ptr<World> w =
      makeWorld(makeBuilding(40.0, 20.0, 3.0, 60, 7), {Vec3d(2.5, 3.0, 1.2), Vec3d(8.0, 10.0, 1.5)}, 7.0, 720, 180);
  return *w;
}
inline const World& benchForestWorld() {
  static const std::unique_ptr<World> w =
      makeWorld(makeForest(40.0, 40.0, 5.0, 220, 9), {Vec3d(5.0, 5.0, 1.5)}, 6.0, 720, 180);
  return *w;
}

}  // namespace vptest
}  // namespace bubble
