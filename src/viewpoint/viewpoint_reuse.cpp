// bubble::viewpoint — SphereViewpointGenerator::reuse: region-level reuse of
// the viewpoints of earlier generate() calls (see the header).
#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>

#include "bubble/core/error.hpp"
#include "bubble/viewpoint/sphere_viewpoint_generator.hpp"
#include "common.hpp"

namespace bubble {
namespace viewpoint {

namespace {

/// The cells of `fresh` by key: open addressing (linear probing), at most
/// half full. value = fresh cluster index + 1 (0: empty slot), the top bit
/// set once a kept viewpoint claimed the cell. One probe per covered cell of
/// the offered viewpoints (~70,000 per plan on Forest/MID360), so no
/// std::unordered_map node chasing.
class CellIndex {
 public:
  static constexpr std::uint32_t kClaimed = 0x80000000u;
  explicit CellIndex(std::size_t n) {
    std::size_t cap = 1024;
    while (cap < 2 * n + 2) cap *= 2;
    slots_.assign(cap, Slot{});
    mask_ = cap - 1;
  }
  void insert(const map::CellKey& k, std::uint32_t v) {
    for (std::size_t i = home(k);; i = (i + 1) & mask_) {
      Slot& s = slots_[i];
      if (s.value == 0) {
        s.key = k;
        s.value = v;
        return;
      }
      if (s.key == k) return;  // a cell in two clusters: the first keeps it
    }
  }
  /// The value of `k`'s slot, null when absent.
  std::uint32_t* find(const map::CellKey& k) {
    for (std::size_t i = home(k);; i = (i + 1) & mask_) {
      Slot& s = slots_[i];
      if (s.value == 0) return nullptr;
      if (s.key == k) return &s.value;
    }
  }

 private:
  struct Slot {
    map::CellKey key;
    std::uint32_t value = 0;
  };
  std::size_t home(const map::CellKey& k) const { return map::CellKeyHash{}(k) & mask_; }
  std::vector<Slot> slots_;
  std::size_t mask_ = 0;
};

}  // namespace

ReuseResult SphereViewpointGenerator::reuse(const std::vector<Viewpoint>& previous,
                                            const std::vector<std::size_t>& generated_coverage,
                                            const std::vector<frontier::FrontierCluster>& fresh,
                                            const kdtree::IkdTree<Vec3f>& obstacles,
                                            const map::OccupancyGrid& grid) const {
  const ObstacleDistance dist = [&obstacles](const Vec3d& q, double max_distance_m) {
    const auto nn = obstacles.knn(q, 1, max_distance_m);
    return nn.empty() ? std::numeric_limits<double>::infinity() : std::sqrt(nn.front().squared_distance);
  };
  return reuse(previous, generated_coverage, fresh, dist, grid);
}

ReuseResult SphereViewpointGenerator::reuse(const std::vector<Viewpoint>& previous,
                                            const std::vector<std::size_t>& generated_coverage,
                                            const std::vector<frontier::FrontierCluster>& fresh,
                                            const ObstacleDistance& obstacle_distance,
                                            const map::OccupancyGrid& grid) const {
  BUBBLE_CHECK_PARAM(generated_coverage.empty() || generated_coverage.size() == previous.size(),
                     "SphereViewpointGenerator::reuse generated_coverage.size()", generated_coverage.size());
  const SphereViewpointParams& P = params_;
  ReuseResult out;
  if (!(P.reuse_min_live_fraction > 0.0) || previous.empty() || fresh.empty()) {
    out.residual = fresh;
    return out;
  }
  const double res = grid.resolution();
  const double half_diag = 0.5 * std::sqrt(3.0) * res;
  std::size_t total = 0;
  for (const auto& c : fresh) total += c.keys.size();
  CellIndex index(total);
  for (std::size_t i = 0; i < fresh.size(); ++i)
    for (const map::CellKey& k : fresh[i].keys) index.insert(k, static_cast<std::uint32_t>(i + 1));

  // What a viewpoint must keep to be kept (generated_coverage: the cells it
  // was generated with, before any earlier reuse reduced them).
  const auto need = [&](std::size_t i) {
    const std::size_t gen = generated_coverage.empty() ? previous[i].coverage : generated_coverage[i];
    const auto frac = static_cast<std::size_t>(std::ceil(P.reuse_min_live_fraction * static_cast<double>(gen) - 1e-9));
    return std::max(P.min_coverage, frac);
  };
  const auto keyOf = [&](const Vec3d& c, map::CellKey& k) { return grid.coordToKeyChecked(c, k); };

  // Offer order: most covered cells found in fresh first (ties: lower index),
  // as generate() pops the largest spheres first. Viewpoints that cannot
  // reach their quota even before any claim are not offered.
  std::vector<std::pair<std::size_t, std::size_t>> order;  // (live, index)
  order.reserve(previous.size());
  for (std::size_t i = 0; i < previous.size(); ++i) {
    std::size_t live = 0;
    map::CellKey k;
    for (const Vec3d& c : previous[i].covered_cells) live += keyOf(c, k) && index.find(k) ? 1 : 0;
    if (live >= need(i))
      order.emplace_back(live, i);
    else
      ++out.rejected_coverage;
  }
  std::sort(order.begin(), order.end(), [](const auto& a, const auto& b) {
    return a.first != b.first ? a.first > b.first : a.second < b.second;
  });

  const double clearance_search = P.min_clearance_m + half_diag + P.obstacle_point_margin_m + 1e-3 * res;
  const double sphere_search = radiusCap() + half_diag + P.obstacle_point_margin_m + 2e-3 * res;
  const detail::RayTester rays(grid);
  std::vector<std::uint32_t*> slots;
  std::vector<std::uint32_t> per_cluster(fresh.size(), 0);
  for (const auto& [live0, i] : order) {
    (void)live0;
    const Viewpoint& old = previous[i];
    // (1) Still a valid place to be: known free, min_clearance_m to every
    // occupied cell box (generate()'s test).
    if (!grid.isFree(old.position) ||
        !(obstacle_distance(old.position, clearance_search) - half_diag - P.obstacle_point_margin_m > P.min_clearance_m)) {
      ++out.rejected_position;
      continue;
    }
    // (2) The cells that need no ray: the Alg. 1 removal set of a surface
    // viewpoint (the first coverage - leftover_cells cells, inside its
    // sphere) while the sphere still meets no obstacle.
    std::size_t no_ray = 0;
    if (!old.from_fallback && old.sphere_radius_m > 0.0 &&
        sphereRadius(obstacle_distance(old.sphere_center, sphere_search), res) >= old.sphere_radius_m)
      no_ray = old.covered_cells.size() - std::min(old.leftover_cells, old.covered_cells.size());
    const std::size_t first_leftover = old.covered_cells.size() - std::min(old.leftover_cells, old.covered_cells.size());
    Viewpoint vp;
    vp.position = old.position;
    vp.yaw_rad = old.yaw_rad;
    vp.sphere_center = old.sphere_center;
    vp.sphere_radius_m = old.sphere_radius_m;
    vp.from_fallback = old.from_fallback;
    slots.clear();
    const std::size_t quota = need(i);
    for (std::size_t j = 0; j < old.covered_cells.size(); ++j) {
      const Vec3d& c = old.covered_cells[j];
      map::CellKey k;
      if (!keyOf(c, k)) continue;
      std::uint32_t* s = index.find(k);
      if (!s || (*s & CellIndex::kClaimed)) continue;
      if (j >= no_ray) {
        ++out.rays_cast;
        if (rays.blocked(old.position, c)) continue;
      }
      vp.covered_cells.push_back(c);
      vp.leftover_cells += j >= first_leftover ? 1 : 0;
      slots.push_back(s);
    }
    if (vp.covered_cells.size() < quota) {
      ++out.rejected_coverage;
      continue;
    }
    // Claim; the cluster holding most of the cells (ties: lower index).
    std::fill(per_cluster.begin(), per_cluster.end(), 0u);
    for (std::uint32_t* s : slots) {
      ++per_cluster[(*s & ~CellIndex::kClaimed) - 1];
      *s |= CellIndex::kClaimed;
    }
    const std::size_t cl = static_cast<std::size_t>(
        std::max_element(per_cluster.begin(), per_cluster.end()) - per_cluster.begin());
    vp.coverage = vp.covered_cells.size();
    vp.cluster_id = fresh[cl].id;
    out.cells_claimed += vp.coverage;
    out.kept.push_back(ReusedViewpoint{i, cl, std::move(vp)});
  }

  // The residual: the unclaimed cells, cluster by cluster.
  out.residual.reserve(fresh.size());
  for (const auto& c : fresh) {
    std::size_t left = 0;
    for (const map::CellKey& k : c.keys) {
      const std::uint32_t* s = index.find(k);
      left += s && !(*s & CellIndex::kClaimed) ? 1 : 0;
    }
    if (left == 0) continue;
    if (left == c.keys.size()) {
      out.residual.push_back(c);
      continue;
    }
    frontier::FrontierCluster r = c;
    r.keys.clear();
    r.keys.reserve(left);
    for (const map::CellKey& k : c.keys) {
      const std::uint32_t* s = index.find(k);
      if (s && !(*s & CellIndex::kClaimed)) r.keys.push_back(k);
    }
    out.residual.push_back(std::move(r));
  }
  return out;
}

}  // namespace viewpoint
}  // namespace bubble
