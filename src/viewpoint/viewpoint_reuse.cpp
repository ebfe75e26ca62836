// bubble::viewpoint — SphereViewpointGenerator::reuse: region-level reuse of
// the viewpoints of earlier generate() calls (see the header).
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <utility>

#include "bubble/core/error.hpp"
#include "bubble/viewpoint/sphere_viewpoint_generator.hpp"
#include "common.hpp"

namespace bubble {
namespace viewpoint {

namespace {

/// The cells of `fresh` by key, in blocks of 4 x 4 x 4 cells: an open-
/// addressing table (linear probing, at most half full) from the block key
/// to a block of 64 values in a pool. value = fresh cluster index + 1 (0:
/// not a fresh cell), the top bit set once a kept viewpoint claimed it. A
/// viewpoint's cells and a cluster's sorted keys fall in a few blocks, so
/// the ~200,000 look-ups per plan on Forest/MID360 hit the same cache lines
/// (a table per cell missed the cache on nearly every one).
class CellIndex {
 public:
  static constexpr std::uint32_t kClaimed = 0x80000000u;
  explicit CellIndex(std::size_t cells) {
    std::size_t cap = 256;
    while (cap < cells / 4 + 16) cap *= 2;
    slots_.assign(cap, Slot{});
    mask_ = cap - 1;
    pool_.reserve(cells / 8 + 16);
  }
  void insert(const map::CellKey& k, std::uint32_t v) {
    std::uint32_t& x = block(blockKey(k), true)->v[local(k)];
    if (x == 0) x = v;  // a cell in two clusters: the first keeps it
  }
  /// The value of `k` (0 when it is not a fresh cell); null when its block has none.
  std::uint32_t* find(const map::CellKey& k) {
    Block* b = block(blockKey(k), false);
    if (!b) return nullptr;
    std::uint32_t* x = &b->v[local(k)];
    return *x ? x : nullptr;
  }

 private:
  struct Block {
    std::uint32_t v[64];
  };
  struct Slot {
    map::CellKey key;
    std::uint32_t block = 0;  // pool index + 1; 0 = empty
  };
  static map::CellKey blockKey(const map::CellKey& k) { return map::CellKey(k.x >> 2, k.y >> 2, k.z >> 2); }
  static int local(const map::CellKey& k) { return ((k.x & 3) << 4) | ((k.y & 3) << 2) | (k.z & 3); }
  Block* block(const map::CellKey& bk, bool create) {
    if (last_ && last_key_ == bk) return last_;
    for (std::size_t i = map::CellKeyHash{}(bk) & mask_;; i = (i + 1) & mask_) {
      Slot& s = slots_[i];
      if (s.block == 0) {
        if (!create) return nullptr;
        if (2 * (pool_.size() + 1) > slots_.size()) {
          grow();
          return block(bk, true);
        }
        pool_.push_back(Block{});
        s.key = bk;
        s.block = static_cast<std::uint32_t>(pool_.size());
        last_key_ = bk;
        return last_ = &pool_.back();
      }
      if (s.key == bk) {
        last_key_ = bk;
        return last_ = &pool_[s.block - 1];
      }
    }
  }
  void grow() {
    std::vector<Slot> old;
    old.swap(slots_);
    slots_.assign(2 * old.size(), Slot{});
    mask_ = slots_.size() - 1;
    for (const Slot& s : old) {
      if (s.block == 0) continue;
      std::size_t i = map::CellKeyHash{}(s.key) & mask_;
      while (slots_[i].block != 0) i = (i + 1) & mask_;
      slots_[i] = s;
    }
    last_ = nullptr;
  }
  std::vector<Slot> slots_;
  std::vector<Block> pool_;
  std::size_t mask_ = 0;
  map::CellKey last_key_;
  /// The block of the last look-up (reset by grow(); a push_back that
  /// moves the pool sets it to the new block).
  Block* last_ = nullptr;
};

}  // namespace

void OccupiedLog::add(const map::CellKey& key, std::uint64_t epoch) {
  BUBBLE_CHECK_PARAM(epoch >= latest_ && epoch > complete_after_, "OccupiedLog::add epoch", epoch);
  BUBBLE_CHECK_PARAM(map::OccupancyGrid::keyInRange(key), "OccupiedLog::add key (key range)", key.x);
  blocks_[packBlock(key.x >> kShift, key.y >> kShift, key.z >> kShift)].push_back(Entry{key, epoch});
  if (per_epoch_.empty() || per_epoch_.back().first != epoch) per_epoch_.emplace_back(epoch, 0);
  ++per_epoch_.back().second;
  ++size_;
  latest_ = epoch;
}

void OccupiedLog::trim(std::uint64_t keep_after) {
  complete_after_ = std::max(complete_after_, keep_after);
  if (per_epoch_.empty() || per_epoch_.front().first > keep_after) return;
  while (!per_epoch_.empty() && per_epoch_.front().first <= keep_after) {
    size_ -= per_epoch_.front().second;
    per_epoch_.pop_front();
  }
  for (auto it = blocks_.begin(); it != blocks_.end();) {
    std::vector<Entry>& v = it->second;
    const auto cut = std::upper_bound(v.begin(), v.end(), keep_after,
                                      [](std::uint64_t e, const Entry& x) { return e < x.epoch; });
    v.erase(v.begin(), cut);
    if (v.empty())
      it = blocks_.erase(it);
    else
      ++it;
  }
}

void OccupiedLog::limit(std::size_t max_entries) {
  if (size_ <= max_entries) return;
  std::size_t left = size_;
  std::uint64_t keep_after = complete_after_;
  for (const auto& pe : per_epoch_) {
    if (left <= max_entries) break;
    left -= pe.second;
    keep_after = pe.first;
  }
  trim(keep_after);
}

void ReuseHistory::validate(std::size_t previous_size) const {
  BUBBLE_CHECK_PARAM(checks.empty() || checks.size() == previous_size, "ReuseHistory.checks.size()", checks.size());
  BUBBLE_CHECK_PARAM(log == nullptr || (log->latestEpoch() <= epoch && log->completeAfter() <= epoch),
                     "ReuseHistory.log (an epoch after ReuseHistory.epoch)", log->latestEpoch());
  for (const ReuseCheck& c : checks)
    BUBBLE_CHECK_PARAM(c.epoch == ReuseCheck::kNever || c.epoch <= epoch, "ReuseHistory.checks[].epoch", c.epoch);
}

ReuseResult SphereViewpointGenerator::reuse(const std::vector<Viewpoint>& previous,
                                            const std::vector<std::size_t>& generated_coverage,
                                            const std::vector<frontier::FrontierCluster>& fresh,
                                            const kdtree::IkdTree<Vec3f>& obstacles,
                                            const map::OccupancyGrid& grid) const {
  return reuse(previous, generated_coverage, fresh, detail::kdObstacleDistance(obstacles), grid);
}

ReuseResult SphereViewpointGenerator::reuse(const std::vector<Viewpoint>& previous,
                                            const std::vector<std::size_t>& generated_coverage,
                                            const std::vector<frontier::FrontierCluster>& fresh,
                                            const ObstacleDistance& obstacle_distance,
                                            const map::OccupancyGrid& grid) const {
  return reuseImpl(previous, generated_coverage, fresh, obstacle_distance, grid, nullptr);
}

ReuseResult SphereViewpointGenerator::reuse(const std::vector<Viewpoint>& previous,
                                            const std::vector<std::size_t>& generated_coverage,
                                            const std::vector<frontier::FrontierCluster>& fresh,
                                            const kdtree::IkdTree<Vec3f>& obstacles, const map::OccupancyGrid& grid,
                                            const ReuseHistory& history) const {
  return reuse(previous, generated_coverage, fresh, detail::kdObstacleDistance(obstacles), grid, history);
}

ReuseResult SphereViewpointGenerator::reuse(const std::vector<Viewpoint>& previous,
                                            const std::vector<std::size_t>& generated_coverage,
                                            const std::vector<frontier::FrontierCluster>& fresh,
                                            const ObstacleDistance& obstacle_distance, const map::OccupancyGrid& grid,
                                            const ReuseHistory& history) const {
  history.validate(previous.size());
  return reuseImpl(previous, generated_coverage, fresh, obstacle_distance, grid, &history);
}

ReuseResult SphereViewpointGenerator::reuseImpl(const std::vector<Viewpoint>& previous,
                                                const std::vector<std::size_t>& generated_coverage,
                                                const std::vector<frontier::FrontierCluster>& fresh,
                                                const ObstacleDistance& obstacle_distance,
                                                const map::OccupancyGrid& grid, const ReuseHistory* history) const {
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
  // OccupancyGrid::coordToKeyChecked inline (a covered cell is a cell
  // centre, well inside the key range; the check only guards odd input).
  const double inv_res = 1.0 / res;
  const double key_lim = static_cast<double>(map::detail::kKeyLimit - 1);
  const auto keyOf = [&](const Vec3d& c, map::CellKey& k) {
    std::int32_t kk[3];
    for (int a = 0; a < 3; ++a) {
      const double q = c[a] * inv_res;
      if (!(q > -key_lim && q < key_lim)) return false;  // also NaN / inf
      kk[a] = static_cast<std::int32_t>(detail::floorToInt(q));
    }
    k = map::CellKey(kk[0], kk[1], kk[2]);
    return true;
  };

  // One look-up per covered cell: the fresh cells of each viewpoint (their
  // slots and indices into covered_cells), kept for the claim below.
  // Offer order: most covered cells found in fresh first (ties: lower
  // index), as generate() pops the largest spheres first. Viewpoints that
  // cannot reach their quota even before any claim are not offered.
  std::vector<std::uint32_t*> live_slot;
  std::vector<std::uint32_t> live_idx;
  std::vector<std::size_t> live_begin(previous.size() + 1, 0);
  std::vector<std::pair<std::size_t, std::size_t>> order;  // (live, index)
  order.reserve(previous.size());
  // The history (ReuseHistory): a check is usable when the log holds every
  // cell occupied after it.
  const bool use_history =
      history != nullptr && history->log != nullptr && P.reuse_skip_unchanged && !history->checks.empty();
  const auto usable = [&](std::size_t i) -> const ReuseCheck* {
    if (!use_history) return nullptr;
    const ReuseCheck& c = history->checks[i];
    return c.epoch != ReuseCheck::kNever && c.epoch >= history->log->completeAfter() ? &c : nullptr;
  };
  // Per viewpoint with a usable check: the key box of its position and
  // covered cells (every ray lies in it).
  std::vector<map::CellKey> ray_lo, ray_hi;
  std::vector<char> has_box;
  if (use_history) {
    ray_lo.resize(previous.size());
    ray_hi.resize(previous.size());
    has_box.assign(previous.size(), 0);
  }
  for (std::size_t i = 0; i < previous.size(); ++i) {
    const auto& cells = previous[i].covered_cells;
    map::CellKey lo, hi;
    const bool boxed = usable(i) != nullptr && keyOf(previous[i].position, lo);
    if (boxed) hi = lo;
    for (std::size_t j = 0; j < cells.size(); ++j) {
      map::CellKey k;
      if (!keyOf(cells[j], k)) continue;
      if (boxed) {
        lo = map::CellKey(std::min(lo.x, k.x), std::min(lo.y, k.y), std::min(lo.z, k.z));
        hi = map::CellKey(std::max(hi.x, k.x), std::max(hi.y, k.y), std::max(hi.z, k.z));
      }
      if (std::uint32_t* s = index.find(k)) {
        live_slot.push_back(s);
        live_idx.push_back(static_cast<std::uint32_t>(j));
      }
    }
    if (boxed) {
      ray_lo[i] = lo;
      ray_hi[i] = hi;
      has_box[i] = 1;
    }
    live_begin[i + 1] = live_slot.size();
    const std::size_t live = live_begin[i + 1] - live_begin[i];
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
  // The history's tests. A ray (RayTester::blocked) visits only cells the
  // segment meets (up to rounding at cell faces): their centres are within
  // half a cell diagonal of it; a quarter cell more absorbs the rounding.
  // Distance queries: the obstacle points are the occupied cell centres,
  // new ones are the log's cells; a query's answer can only have fallen when
  // one is within its search radius (+1 % of a cell for the float kd-tree).
  const std::uint64_t now = history != nullptr ? history->epoch : 0;
  const double ray_near = half_diag + 0.25 * res, ray_near2 = ray_near * ray_near;
  const double clear_near = clearance_search + 1e-2 * res, clear_near2 = clear_near * clear_near;
  const double sphere_near = sphere_search + 1e-2 * res, sphere_near2 = sphere_near * sphere_near;
  const auto cellsOut = [&](double r) { return static_cast<std::int32_t>(std::ceil(r * inv_res)) + 1; };
  const std::int32_t clear_cells = cellsOut(clear_near), sphere_cells = cellsOut(sphere_near);
  // A viewpoint with more new cells near it than this casts its rays (as
  // many distance tests per ray cost about a ray).
  constexpr std::size_t kMaxNear = 48;
  std::vector<Vec3d> near_cells;
  const auto nearRay = [&](const Vec3d& a, const Vec3d& b) {
    const Vec3d u = b - a;
    const double uu = u.squaredNorm();
    for (const Vec3d& q : near_cells) {
      const Vec3d d = q - a;
      const double t = uu > 0.0 ? std::min(1.0, std::max(0.0, d.dot(u) / uu)) : 0.0;
      if ((d - t * u).squaredNorm() <= ray_near2) return true;
    }
    return false;
  };
  const auto grow = [](map::CellKey& lo, map::CellKey& hi, const map::CellKey& k, std::int32_t r) {
    lo = map::CellKey(std::min(lo.x, k.x - r), std::min(lo.y, k.y - r), std::min(lo.z, k.z - r));
    hi = map::CellKey(std::max(hi.x, k.x + r), std::max(hi.y, k.y + r), std::max(hi.z, k.z + r));
  };
  std::vector<std::uint32_t*> slots;
  std::vector<std::size_t> idx;
  std::vector<std::uint32_t> per_cluster(fresh.size(), 0);
  for (const auto& [live0, i] : order) {
    (void)live0;
    const Viewpoint& old = previous[i];
    // The live, unclaimed cells first (no kd query, no ray): most
    // viewpoints that fail, fail here.
    const std::size_t quota = need(i);
    slots.clear();
    idx.clear();
    for (std::size_t m = live_begin[i]; m < live_begin[i + 1]; ++m) {
      if (*live_slot[m] & CellIndex::kClaimed) continue;
      slots.push_back(live_slot[m]);
      idx.push_back(live_idx[m]);
    }
    if (slots.size() < quota) {
      ++out.rejected_coverage;
      continue;
    }
    // The history: the cells occupied since its last check near its rays,
    // its position and its sphere centre.
    const bool surface = !old.from_fallback && old.sphere_radius_m > 0.0;
    const ReuseCheck* ck = use_history && has_box[i] ? usable(i) : nullptr;
    bool new_near_position = true, new_near_sphere = true, many_near = false;
    near_cells.clear();
    if (ck != nullptr) {
      new_near_position = new_near_sphere = false;
      const bool sphere_known = surface && ck->sphere_clear;
      const map::CellKey rlo(ray_lo[i].x - 1, ray_lo[i].y - 1, ray_lo[i].z - 1);
      const map::CellKey rhi(ray_hi[i].x + 1, ray_hi[i].y + 1, ray_hi[i].z + 1);
      map::CellKey glo = rlo, ghi = rhi, pk, sk;
      const bool pk_ok = keyOf(old.position, pk);
      if (pk_ok) grow(glo, ghi, pk, clear_cells);
      const bool sk_ok = sphere_known && keyOf(old.sphere_center, sk);
      if (sk_ok) grow(glo, ghi, sk, sphere_cells);
      new_near_position = !pk_ok;
      new_near_sphere = !sk_ok;
      history->log->forEach(glo, ghi, ck->epoch, [&](const OccupiedLog::Entry& e) {
        const map::CellKey& k = e.key;
        const Vec3d centre = grid.keyToCoord(k);
        if (k.x >= rlo.x && k.x <= rhi.x && k.y >= rlo.y && k.y <= rhi.y && k.z >= rlo.z && k.z <= rhi.z) {
          if (near_cells.size() < kMaxNear)
            near_cells.push_back(centre);
          else
            many_near = true;
        }
        if (!new_near_position && (centre - old.position).squaredNorm() <= clear_near2) new_near_position = true;
        if (!new_near_sphere && (centre - old.sphere_center).squaredNorm() <= sphere_near2) new_near_sphere = true;
      });
    }
    // Every ray it was tested with (and found clear) is still clear.
    const bool rays_unchanged = ck != nullptr && !many_near && near_cells.empty();
    // (1) Still a valid place to be: known free, min_clearance_m to every
    // occupied cell box (generate()'s test). With a usable check it passed
    // that test then; no new obstacle point near: it still does.
    if (!grid.isFree(old.position)) {
      ++out.rejected_position;
      continue;
    }
    if (ck != nullptr && !new_near_position) {
      ++out.distance_queries_skipped;
    } else {
      ++out.distance_queries;
      if (!(obstacle_distance(old.position, clearance_search) - half_diag - P.obstacle_point_margin_m >
            P.min_clearance_m)) {
        ++out.rejected_position;
        continue;
      }
    }
    // (2) The cells that need no ray: the Alg. 1 removal set of a surface
    // viewpoint (the first coverage - leftover_cells cells, inside its
    // sphere) while the sphere still meets no obstacle. The distance query
    // is skipped when its answer is known (clear then, no new obstacle point
    // near the centre), or when it cannot matter (every cell was ray-clear
    // then and no new cell is near a ray: all are kept either way; the
    // sphere is then recorded as not known clear).
    const std::size_t first_leftover = old.covered_cells.size() - std::min(old.leftover_cells, old.covered_cells.size());
    bool sphere_clear = false;
    if (surface) {
      if (ck != nullptr && ck->sphere_clear && !new_near_sphere) {
        sphere_clear = true;
        ++out.distance_queries_skipped;
      } else if (rays_unchanged && !ck->sphere_cells_unrayed) {
        ++out.distance_queries_skipped;
      } else {
        ++out.distance_queries;
        sphere_clear = sphereRadius(obstacle_distance(old.sphere_center, sphere_search), res) >= old.sphere_radius_m;
      }
    }
    const std::size_t no_ray = sphere_clear ? first_leftover : 0;
    // A cell was ray-clear at the check: every cell but the sphere cells
    // kept without a ray then.
    const bool sphere_cells_rayed = ck != nullptr && !ck->sphere_cells_unrayed;
    bool unrayed = false;
    // Then the rays, while the quota can still be met.
    Viewpoint vp;
    vp.position = old.position;
    vp.yaw_rad = old.yaw_rad;
    vp.sphere_center = old.sphere_center;
    vp.sphere_radius_m = old.sphere_radius_m;
    vp.from_fallback = old.from_fallback;
    vp.covered_cells.reserve(slots.size());
    std::size_t w = 0;
    for (std::size_t m = 0; m < slots.size(); ++m) {
      if (vp.covered_cells.size() + (slots.size() - m) < quota) break;
      const std::size_t j = idx[m];
      const Vec3d& c = old.covered_cells[j];
      if (j < no_ray) {
        // Kept without a ray; ray-clear only if it was and still is.
        unrayed = unrayed || !(sphere_cells_rayed && rays_unchanged);
      } else if (ck != nullptr && (j >= first_leftover || sphere_cells_rayed) && !many_near &&
                 !nearRay(old.position, c)) {
        ++out.rays_skipped;  // clear then, no new occupied cell on it: clear now
      } else {
        ++out.rays_cast;
        if (rays.blocked(old.position, c)) continue;
      }
      vp.covered_cells.push_back(c);
      vp.leftover_cells += j >= first_leftover ? 1 : 0;
      slots[w++] = slots[m];
    }
    slots.resize(w);
    if (vp.covered_cells.size() < quota) {
      ++out.rejected_coverage;
      continue;
    }
    // Claim; the cluster holding most of the cells (ties: lower index).
    // Only the counters of the clusters touched are used and reset (a fill
    // over every fresh cluster per kept viewpoint would be ~1,000 x ~4,000
    // writes per plan on Forest/MID360).
    std::size_t cl = 0;
    std::uint32_t best = 0;
    for (std::uint32_t* s : slots) {
      const std::size_t ci = (*s & ~CellIndex::kClaimed) - 1;
      const std::uint32_t n = ++per_cluster[ci];
      if (n > best || (n == best && ci < cl)) {
        best = n;
        cl = ci;
      }
      *s |= CellIndex::kClaimed;
    }
    for (std::uint32_t* s : slots) per_cluster[(*s & ~CellIndex::kClaimed) - 1] = 0;
    vp.coverage = vp.covered_cells.size();
    vp.cluster_id = fresh[cl].id;
    out.cells_claimed += vp.coverage;
    ReuseCheck check;
    check.epoch = now;
    check.sphere_clear = sphere_clear;
    check.sphere_cells_unrayed = unrayed;
    out.kept.push_back(ReusedViewpoint{i, cl, std::move(vp), check});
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
