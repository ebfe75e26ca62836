#include "common.hpp"

#include <numeric>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

namespace bubble {
namespace viewpoint {
namespace detail {

namespace {
double halfWidthAt(const SensorModel& sensor, double elevation) {
  const SensorModelParams& sp = sensor.params();
  const double r = 0.5 * (sp.min_range_m + sp.max_range_m);
  const double ce = std::cos(elevation), se = std::sin(elevation);
  const auto in = [&](double delta) {
    return sensor.inViewLocal(Vec3d(r * ce * std::cos(delta), r * ce * std::sin(delta), r * se));
  };
  if (!in(0.0)) return -1.0;
  if (in(kPi)) return kPi;
  double lo = 0.0, hi = kPi;  // in(lo), !in(hi)
  for (int it = 0; it < 40; ++it) {
    const double mid = 0.5 * (lo + hi);
    (in(mid) ? lo : hi) = mid;
  }
  return lo;
}
}  // namespace

FovTable buildFovTable(const SensorModel& sensor) {
  const auto elevOf = [](double s) { return std::asin(std::min(1.0, std::max(-1.0, s))); };
  std::vector<double> edge(kYawTableBins + 1);
  for (int i = 0; i <= kYawTableBins; ++i)
    edge[static_cast<std::size_t>(i)] = halfWidthAt(sensor, elevOf(-1.0 + 2.0 * i / kYawTableBins));
  FovTable t;
  t.inner.resize(kYawTableBins);
  std::vector<double> mx(kYawTableBins);
  for (int i = 0; i < kYawTableBins; ++i) {
    const auto u = static_cast<std::size_t>(i);
    const double mid = halfWidthAt(sensor, elevOf(-1.0 + 2.0 * (i + 0.5) / kYawTableBins));
    t.inner[u] = std::min({edge[u], edge[u + 1], mid});
    mx[u] = std::max({edge[u], edge[u + 1], mid});
  }
  // Lower bound per bin over the bin and its neighbours (edges and
  // midpoints: for the Cone the half-width is concave in the elevation, for
  // Rectangular and Ring a step, so the minimum over an interval is at a
  // sample). A bin whose range touches a direction out of view gets -1.
  std::vector<double> mn(kYawTableBins);
  for (int i = 0; i < kYawTableBins; ++i) {
    const auto u = static_cast<std::size_t>(i);
    const double lo_edge = edge[u], hi_edge = edge[u + 1];
    mn[u] = (lo_edge < 0.0 || hi_edge < 0.0 || t.inner[u] < 0.0) ? -1.0 : t.inner[u];
  }
  t.sure.resize(kYawTableBins);
  for (int i = 0; i < kYawTableBins; ++i) {
    double m = mn[static_cast<std::size_t>(i)];
    if (i > 0) m = std::min(m, mn[static_cast<std::size_t>(i - 1)]);
    if (i + 1 < kYawTableBins) m = std::min(m, mn[static_cast<std::size_t>(i + 1)]);
    t.sure[static_cast<std::size_t>(i)] = m < 0.0 ? -1.0 : m - kSureMarginRad;
  }
  t.sure_valid = sensor.params().mount_pitch_rad == 0.0;
  t.outer.resize(kYawTableBins);
  for (int i = 0; i < kYawTableBins; ++i) {
    double m = mx[static_cast<std::size_t>(i)];
    if (i > 0) m = std::max(m, mx[static_cast<std::size_t>(i - 1)]);
    if (i + 1 < kYawTableBins) m = std::max(m, mx[static_cast<std::size_t>(i + 1)]);
    t.outer[static_cast<std::size_t>(i)] = m < 0.0 ? -1.0 : std::min(kPi, m + kOuterMarginRad);
  }
  return t;
}

ViewTest::ViewTest(const SensorModel& sensor, const FovTable& table, const Vec3d& p, double yaw_rad)
    : sensor_(&sensor), table_(&table), p_(p), yaw_(yaw_rad), c_(std::cos(yaw_rad)), s_(std::sin(yaw_rad)) {
  const SensorModelParams& sp = sensor.params();
  const double mn2 = sp.min_range_m * sp.min_range_m, mx2 = sp.max_range_m * sp.max_range_m;
  // The exact test measures the range on the rotated vector (a few ulps off
  // |q - p|): reject / accept only outside a relative band of 1e-9.
  min_r2_out_ = mn2 * (1.0 - 1e-9);
  max_r2_out_ = mx2 * (1.0 + 1e-9);
  min_r2_in_ = mn2 * (1.0 + 1e-9) + 1e-300;
  max_r2_in_ = mx2 * (1.0 - 1e-9);
  // The fast angle test assumes yaw in [0, 2 pi) (what the generators emit).
  sure_ok_ = table.sure_valid && yaw_rad >= 0.0 && yaw_rad < kTwoPi && std::isfinite(yaw_rad);
}

void GroupArrays::assign(const std::vector<CellGroup>& groups) {
  const std::size_t n = groups.size();
  x.resize(n);
  y.resize(n);
  z.resize(n);
  weight.resize(n);
  for (std::size_t k = 0; k < n; ++k) {
    x[k] = groups[k].p.x();
    y[k] = groups[k].p.y();
    z[k] = groups[k].p.z();
    weight[k] = groups[k].weight;
  }
}

void BatchAngles::compute(const GroupArrays& g, const Vec3d& p, double min_r2, double max_r2) {
  const std::size_t n = g.size();
  sin_el.resize(n);
  alpha.resize(n);
  valid.resize(n);
  std::size_t k = 0;
#if defined(__SSE2__)
  const __m128d px = _mm_set1_pd(p.x()), py = _mm_set1_pd(p.y()), pz = _mm_set1_pd(p.z());
  const __m128d lo = _mm_set1_pd(min_r2), hi = _mm_set1_pd(max_r2), zero = _mm_setzero_pd();
  const __m128d sign = _mm_set1_pd(-0.0);
  const __m128d c0 = _mm_set1_pd(-0.0464964749), c1 = _mm_set1_pd(0.15931422), c2 = _mm_set1_pd(0.327622764);
  const __m128d half_pi = _mm_set1_pd(0.5 * kPi), pi = _mm_set1_pd(kPi);
  for (; k + 2 <= n; k += 2) {
    const __m128d dx = _mm_sub_pd(_mm_loadu_pd(&g.x[k]), px);
    const __m128d dy = _mm_sub_pd(_mm_loadu_pd(&g.y[k]), py);
    const __m128d dz = _mm_sub_pd(_mm_loadu_pd(&g.z[k]), pz);
    const __m128d d2 = _mm_add_pd(_mm_add_pd(_mm_mul_pd(dx, dx), _mm_mul_pd(dy, dy)), _mm_mul_pd(dz, dz));
    // valid: !(d2 < min_r2 || d2 > max_r2 || d2 <= 0)
    const __m128d bad = _mm_or_pd(_mm_or_pd(_mm_cmplt_pd(d2, lo), _mm_cmpgt_pd(d2, hi)), _mm_cmple_pd(d2, zero));
    const int bad_mask = _mm_movemask_pd(bad);
    valid[k] = (bad_mask & 1) ? 0 : 1;
    valid[k + 1] = (bad_mask & 2) ? 0 : 1;
    if (bad_mask == 3) continue;
    _mm_storeu_pd(&sin_el[k], _mm_div_pd(dz, _mm_sqrt_pd(d2)));
    // fastAtan2(dy, dx), lane-wise.
    const __m128d ax = _mm_andnot_pd(sign, dx), ay = _mm_andnot_pd(sign, dy);
    // std::max(ax, ay) = ax < ay ? ay : ax; std::min(ax, ay) = ay < ax ? ay : ax.
    const __m128d ax_lt_ay = _mm_cmplt_pd(ax, ay);
    const __m128d mx = _mm_or_pd(_mm_and_pd(ax_lt_ay, ay), _mm_andnot_pd(ax_lt_ay, ax));
    const __m128d ay_lt_ax = _mm_cmplt_pd(ay, ax);
    const __m128d mn = _mm_or_pd(_mm_and_pd(ay_lt_ax, ay), _mm_andnot_pd(ay_lt_ax, ax));
    const __m128d a = _mm_div_pd(mn, mx);
    const __m128d s2 = _mm_mul_pd(a, a);
    // ((-0.0464964749 * s + 0.15931422) * s - 0.327622764) * s * a + a
    __m128d r = _mm_add_pd(_mm_mul_pd(c0, s2), c1);
    r = _mm_sub_pd(_mm_mul_pd(r, s2), c2);
    r = _mm_add_pd(_mm_mul_pd(_mm_mul_pd(r, s2), a), a);
    const __m128d ay_gt_ax = _mm_cmpgt_pd(ay, ax);
    r = _mm_or_pd(_mm_and_pd(ay_gt_ax, _mm_sub_pd(half_pi, r)), _mm_andnot_pd(ay_gt_ax, r));
    const __m128d x_neg = _mm_cmplt_pd(dx, zero);
    r = _mm_or_pd(_mm_and_pd(x_neg, _mm_sub_pd(pi, r)), _mm_andnot_pd(x_neg, r));
    const __m128d y_neg = _mm_cmplt_pd(dy, zero);
    r = _mm_or_pd(_mm_and_pd(y_neg, _mm_xor_pd(r, sign)), _mm_andnot_pd(y_neg, r));
    // mx == 0 (dx = dy = 0): 0.
    r = _mm_andnot_pd(_mm_cmpeq_pd(mx, zero), r);
    _mm_storeu_pd(&alpha[k], r);
  }
#endif
  for (; k < n; ++k) {
    const Vec3d d(g.x[k] - p.x(), g.y[k] - p.y(), g.z[k] - p.z());
    const double d2 = (d.x() * d.x() + d.y() * d.y()) + d.z() * d.z();
    valid[k] = (d2 < min_r2 || d2 > max_r2 || d2 <= 0.0) ? 0 : 1;
    if (!valid[k]) continue;
    sin_el[k] = d.z() / std::sqrt(d2);
    alpha[k] = fastAtan2(d.y(), d.x());
  }
}

void groupCells(const FrontierSet& F, const std::vector<std::uint32_t>& idx, double voxel_m, GroupScratch& sc,
                std::vector<CellGroup>& out) {
  out.clear();
  if (voxel_m <= 0.0 || idx.empty()) {
    out.reserve(idx.size());
    for (const std::uint32_t k : idx) out.push_back({F.pos(k), 1});
    return;
  }
  // Groups by a dense slot key (stamped slots, no clearing per call), in
  // first-appearance order.
  const auto groupDense = [&](std::size_t slots, const auto& keyOf) {
    if (sc.stamp.size() < slots) {
      sc.stamp.assign(slots, 0);
      sc.slot.resize(slots);
      sc.gen = 0;
    }
    if (++sc.gen == 0) {  // wrapped: clear the stamps once
      std::fill(sc.stamp.begin(), sc.stamp.end(), 0);
      sc.gen = 1;
    }
    for (const std::uint32_t k : idx) {
      const Vec3d& q = F.pos(k);
      const std::size_t key = keyOf(k, q);
      if (sc.stamp[key] != sc.gen) {
        sc.stamp[key] = sc.gen;
        sc.slot[key] = static_cast<std::uint32_t>(out.size());
        out.push_back({q, 1});
      } else {
        CellGroup& g = out[sc.slot[key]];
        g.p += q;
        ++g.weight;
      }
    }
  };
  if (F.hasVoxelKeys(voxel_m)) {
    // One pass: the voxel of each cell is precomputed (same voxels, same
    // first-appearance order and summation order as below).
    groupDense(F.voxelCount(), [&](std::uint32_t k, const Vec3d&) { return static_cast<std::size_t>(F.voxelKey(k)); });
  } else {
    const double inv = 1.0 / voxel_m;
    // Voxel bounds of the cells (aligned to the world origin, as the grouping
    // must not depend on the query).
    std::int64_t lo[3], hi[3];
    for (int a = 0; a < 3; ++a) {
      lo[a] = std::numeric_limits<std::int64_t>::max();
      hi[a] = std::numeric_limits<std::int64_t>::min();
    }
    const auto vox = [inv](double v) { return floorToInt(v * inv); };
    for (const std::uint32_t k : idx)
      for (int a = 0; a < 3; ++a) {
        const std::int64_t v = vox(F.pos(k)[a]);
        lo[a] = std::min(lo[a], v);
        hi[a] = std::max(hi[a], v);
      }
    const std::int64_t nx = hi[0] - lo[0] + 1, ny = hi[1] - lo[1] + 1, nz = hi[2] - lo[2] + 1;
    const std::int64_t n = nx * ny * nz;
    if (n <= 0 || n > (std::int64_t{1} << 22)) {
      // Too sparse for a dense slot grid (huge ball, tiny voxel): a hash map.
      std::unordered_map<std::uint64_t, std::uint32_t> slot;
      slot.reserve(idx.size() / 4 + 8);
      for (const std::uint32_t k : idx) {
        const Vec3d& q = F.pos(k);
        const std::uint64_t key = (static_cast<std::uint64_t>(vox(q.x()) - lo[0]) * static_cast<std::uint64_t>(ny) +
                                   static_cast<std::uint64_t>(vox(q.y()) - lo[1])) *
                                      static_cast<std::uint64_t>(nz) +
                                  static_cast<std::uint64_t>(vox(q.z()) - lo[2]);
        const auto it = slot.emplace(key, static_cast<std::uint32_t>(out.size()));
        if (it.second) {
          out.push_back({q, 1});
        } else {
          CellGroup& g = out[it.first->second];
          g.p += q;
          ++g.weight;
        }
      }
    } else {
      groupDense(static_cast<std::size_t>(n), [&](std::uint32_t, const Vec3d& q) {
        return static_cast<std::size_t>(((vox(q.x()) - lo[0]) * ny + (vox(q.y()) - lo[1])) * nz + (vox(q.z()) - lo[2]));
      });
    }
  }
  for (CellGroup& g : out) g.p /= static_cast<double>(g.weight);
}

bool RayTester::blocked(const Vec3d& a, const Vec3d& b) const {
  namespace md = map::detail;
  // OccupancyGrid::coordToKeyChecked on both endpoints.
  const double lim = static_cast<double>(md::kKeyLimit - 1);
  double A[3], B[3];
  for (int i = 0; i < 3; ++i) {
    A[i] = a[i] * inv_res_;
    B[i] = b[i] * inv_res_;
    // floor(x) > -lim and floor(x) < lim, lim an integer: x >= 1 - lim and
    // x < lim (false for NaN and inf, as there).
    if (!(A[i] >= 1.0 - lim && A[i] < lim && B[i] >= 1.0 - lim && B[i] < lim)) return true;
  }
  // map::detail::Dda's set-up (the same cells in the same order as castRay).
  constexpr double kInf = std::numeric_limits<double>::infinity();
  const md::Dda d(a, b, inv_res_);
  // The walk, in scalars (registers): per axis the next boundary t, its
  // increment, the steps left and the local coordinate in the chunk. An
  // exhausted axis gets t = inf: Dda::advance skips axes without steps left,
  // and among the others picks the lowest t_max, ties to the lower axis;
  // with inf for the exhausted ones the same comparison picks the same axis.
  double tx = d.t_max[0], ty = d.t_max[1], tz = d.t_max[2];
  const double dx = d.t_delta[0], dy = d.t_delta[1], dz = d.t_delta[2];
  std::int64_t rx = d.remaining[0], ry = d.remaining[1], rz = d.remaining[2];
  std::int64_t total = rx + ry + rz;
  int lx = d.key[0] & md::kChunkMask, ly = d.key[1] & md::kChunkMask, lz = d.key[2] & md::kChunkMask;
  const int sx = d.step[0], sy = d.step[1], sz = d.step[2];
  std::int32_t kx = d.key[0], ky = d.key[1], kz = d.key[2];
  // A missing chunk is all Unknown, which does not block: a zero bitset.
  static const std::uint64_t kNoBits[md::kChunkWords] = {};
  const auto bitsOf = [&]() {
    const md::GridChunk* c = chunk(md::chunkOfKey(kx, ky, kz));
    return c != nullptr ? c->occ_bits : kNoBits;
  };
  const std::uint64_t* bits = bitsOf();
  int li = md::localIndex(lx, ly, lz);
  for (;;) {
    if ((bits[li >> 6] >> (li & 63)) & 1u) return true;
    if (total == 0) return false;
    --total;
    if (tx <= ty && tx <= tz) {
      tx = --rx == 0 ? kInf : tx + dx;
      kx += sx;
      lx += sx;
      li += sx * (1 << (2 * md::kChunkBits));
      if (lx & ~md::kChunkMask) {
        lx &= md::kChunkMask;
        bits = bitsOf();
        li = md::localIndex(lx, ly, lz);
      }
    } else if (ty <= tz) {
      ty = --ry == 0 ? kInf : ty + dy;
      ky += sy;
      ly += sy;
      li += sy * (1 << md::kChunkBits);
      if (ly & ~md::kChunkMask) {
        ly &= md::kChunkMask;
        bits = bitsOf();
        li = md::localIndex(lx, ly, lz);
      }
    } else {
      tz = --rz == 0 ? kInf : tz + dz;
      kz += sz;
      lz += sz;
      li += sz;
      if (lz & ~md::kChunkMask) {
        lz &= md::kChunkMask;
        bits = bitsOf();
        li = md::localIndex(lx, ly, lz);
      }
    }
  }
}

void FrontierSet::build(const std::vector<frontier::FrontierCluster>& clusters, double bucket_m,
                        std::size_t& dropped_nonfinite) {
  // Three passes over the clusters' keys (the centres are recomputed, which
  // is cheaper than a temporary copy of every cell: on a 360-degree sensor
  // ~70,000 cells per call, and the copy was most of this function): the
  // bounding box, the bucket of every kept cell, the counting-sort scatter.
  // Kept: every coordinate finite and within 1e6 (NaN fails the compare).
  const auto kept = [](const Vec3d& q) {
    return std::abs(q.x()) <= 1e6 && std::abs(q.y()) <= 1e6 && std::abs(q.z()) <= 1e6;
  };
  constexpr double kBig = std::numeric_limits<double>::infinity();
  double lo[3] = {kBig, kBig, kBig}, hi[3] = {-kBig, -kBig, -kBig};
  std::size_t n = 0;
  for (const auto& c : clusters)
    for (std::size_t k = 0; k < c.size(); ++k) {
      const Vec3d q = c.cellCentre(k);
      if (!kept(q)) {
        ++dropped_nonfinite;
        continue;
      }
      for (int a = 0; a < 3; ++a) {
        lo[a] = std::min(lo[a], q[a]);
        hi[a] = std::max(hi[a], q[a]);
      }
      ++n;
    }
  lo_ = hi_ = Vec3d::Zero();
  if (n > 0) {
    lo_ = Vec3d(lo[0], lo[1], lo[2]);
    hi_ = Vec3d(hi[0], hi[1], hi[2]);
  }
  // Dense buckets over the bounding box; coarser when the box is huge (at
  // most ~2^21 buckets, so the CSR index stays small next to the cells).
  double b = bucket_m;
  for (;;) {
    inv_bucket_ = 1.0 / b;
    double cnt = 1.0;
    for (int a = 0; a < 3; ++a) cnt *= std::floor((hi_[a] - lo_[a]) * inv_bucket_) + 1.0;
    if (cnt <= static_cast<double>(1 << 21)) break;
    b *= 2.0;
  }
  for (int a = 0; a < 3; ++a) n_[a] = coord(hi_[a], a) + 1;
  const std::size_t nb = static_cast<std::size_t>(n_[0] * n_[1] * n_[2]);
  const auto bucketOf = [&](const Vec3d& q) {
    std::int64_t c[3];
    for (int a = 0; a < 3; ++a) c[a] = std::min(std::max<std::int64_t>(coord(q[a], a), 0), n_[a] - 1);
    return static_cast<std::uint32_t>((c[0] * n_[1] + c[1]) * n_[2] + c[2]);
  };
  // Counting sort by bucket (stable: input order within a bucket).
  std::vector<std::uint32_t> bucket(n);
  start_.assign(nb + 1, 0);
  std::size_t i = 0;
  for (const auto& c : clusters)
    for (std::size_t k = 0; k < c.size(); ++k) {
      const Vec3d q = c.cellCentre(k);
      if (!kept(q)) continue;
      bucket[i] = bucketOf(q);
      ++start_[bucket[i] + 1];
      ++i;
    }
  for (std::size_t k = 0; k < nb; ++k) start_[k + 1] += start_[k];
  std::vector<std::uint32_t> fill(start_.begin(), start_.end() - 1);
  pos_.resize(n);
  cluster_.resize(n);
  cluster_ids_.clear();
  cluster_ids_.reserve(clusters.size());
  i = 0;
  for (const auto& c : clusters) {
    const auto ci = static_cast<std::uint32_t>(cluster_ids_.size());
    cluster_ids_.push_back(c.id);
    for (std::size_t k = 0; k < c.size(); ++k) {
      const Vec3d q = c.cellCentre(k);
      if (!kept(q)) continue;
      const std::uint32_t j = fill[bucket[i++]]++;
      pos_[j] = q;
      cluster_[j] = ci;
    }
  }
  alive_.assign(n, 1);
  alive_bits_.assign((n + 63) / 64, ~std::uint64_t{0});
  if (n % 64 != 0) alive_bits_.back() = (std::uint64_t{1} << (n % 64)) - 1;
  alive_count_ = n;
}

bool FrontierSet::computeVoxelKeys(double voxel_m) {
  vkey_.clear();
  voxel_m_ = 0.0;
  voxel_count_ = 0;
  if (!(voxel_m > 0.0) || pos_.empty()) return false;
  const double inv = 1.0 / voxel_m;
  // Positions are within 1e6 (build); keep the voxel coordinates far from
  // the int64 limits.
  if (1e6 * inv > 1e15) return false;
  std::int64_t lo[3], n[3];
  double count = 1.0;
  for (int a = 0; a < 3; ++a) {
    lo[a] = floorToInt(lo_[a] * inv);
    n[a] = floorToInt(hi_[a] * inv) - lo[a] + 1;
    count *= static_cast<double>(n[a]);
  }
  if (count > std::max(65536.0, 8.0 * static_cast<double>(pos_.size())) || count > static_cast<double>(1 << 24))
    return false;
  vkey_.resize(pos_.size());
  for (std::size_t i = 0; i < pos_.size(); ++i) {
    const Vec3d& q = pos_[i];
    // floor(q / voxel) is monotone in q, so it lies in [lo, lo + n).
    const std::int64_t x = floorToInt(q.x() * inv) - lo[0], y = floorToInt(q.y() * inv) - lo[1],
                       z = floorToInt(q.z() * inv) - lo[2];
    vkey_[i] = static_cast<std::uint32_t>((x * n[1] + y) * n[2] + z);
  }
  voxel_m_ = voxel_m;
  voxel_count_ = static_cast<std::size_t>(count);
  return true;
}

namespace {
/// Index of the lowest set bit (bits != 0).
inline std::uint32_t lowestBit(std::uint64_t bits) {
#if defined(__GNUC__)
  return static_cast<std::uint32_t>(__builtin_ctzll(bits));
#else
  std::uint32_t n = 0;
  while (!(bits & 1u)) {
    bits >>= 1;
    ++n;
  }
  return n;
#endif
}
}  // namespace

void FrontierSet::inBall(const Vec3d& c, double r, bool alive_only, std::vector<std::uint32_t>& out) const {
  if (pos_.empty() || !(r >= 0.0) || !c.allFinite()) return;
  const double r2 = r * r;
  std::int64_t a0[3], a1[3];
  for (int a = 0; a < 3; ++a) {
    a0[a] = std::max<std::int64_t>(coord(c[a] - r, a), 0);
    a1[a] = std::min<std::int64_t>(coord(c[a] + r, a), n_[a] - 1);
    if (a0[a] > a1[a]) return;
  }
  // Buckets in increasing linear order and cells stored in bucket order: the
  // output comes out in cell order. A z run of buckets is one cell range.
  for (std::int64_t x = a0[0]; x <= a1[0]; ++x)
    for (std::int64_t y = a0[1]; y <= a1[1]; ++y) {
      const std::int64_t base = (x * n_[1] + y) * n_[2];
      const std::uint32_t i0 = start_[static_cast<std::size_t>(base + a0[2])];
      const std::uint32_t i1 = start_[static_cast<std::size_t>(base + a1[2] + 1)];
      if (!alive_only) {
        for (std::uint32_t i = i0; i < i1; ++i)
          if ((pos_[i] - c).squaredNorm() <= r2) out.push_back(i);
        continue;
      }
      // Alive cells of [i0, i1) word by word, in increasing order.
      for (std::uint32_t w = i0 >> 6; i0 < i1 && w <= (i1 - 1) >> 6; ++w) {
        std::uint64_t bits = alive_bits_[w];
        const std::uint32_t wb = w << 6;
        if (i0 > wb) bits &= ~std::uint64_t{0} << (i0 - wb);
        if (i1 - wb < 64) bits &= (std::uint64_t{1} << (i1 - wb)) - 1;
        while (bits != 0) {
          const std::uint32_t i = wb + lowestBit(bits);
          bits &= bits - 1;
          if ((pos_[i] - c).squaredNorm() <= r2) out.push_back(i);
        }
      }
    }
}

}  // namespace detail
}  // namespace viewpoint
}  // namespace bubble
