#include "bubble/map/astar.hpp"

#include <algorithm>
#include <cmath>
#include <array>
#include <limits>
#include <unordered_map>

#include "bubble/core/error.hpp"
#include "bubble/map/detail/dda.hpp"

namespace bubble {
namespace map {

const char* toString(PathStatus s) {
  switch (s) {
    case PathStatus::Success: return "Success";
    case PathStatus::Unreachable: return "Unreachable";
    case PathStatus::BudgetExceeded: return "BudgetExceeded";
    case PathStatus::StartBlocked: return "StartBlocked";
    case PathStatus::GoalBlocked: return "GoalBlocked";
  }
  return "?";
}

void AStarParams::validate() const {
  BUBBLE_CHECK_PARAM(std::isfinite(vehicle_radius_m) && vehicle_radius_m >= 0.0 && vehicle_radius_m <= 100.0,
                     "AStarParams.vehicle_radius_m", vehicle_radius_m);
  BUBBLE_CHECK_PARAM(max_expansions >= 1, "AStarParams.max_expansions", max_expansions);
  BUBBLE_CHECK_PARAM(std::isfinite(heuristic_weight) && heuristic_weight >= 1.0 && heuristic_weight <= 10.0,
                     "AStarParams.heuristic_weight", heuristic_weight);
  BUBBLE_CHECK_PARAM(bounds.isEmpty() || (bounds.min.allFinite() && bounds.max.allFinite()),
                     "AStarParams.bounds", bounds.min.norm());
}

double pathLength(const std::vector<Vec3d>& path) {
  double l = 0.0;
  for (std::size_t i = 1; i < path.size(); ++i) l += (path[i] - path[i - 1]).norm();
  return l;
}

namespace detail {

std::vector<CellKey> inflationOffsets(double radius_m, double resolution_m) {
  std::vector<CellKey> out;
  const double r = radius_m / resolution_m;  // in cells
  const int n = static_cast<int>(std::ceil(r + 0.5));
  const double r2 = r * r;
  const auto gap = [](int d) { return std::max(0.0, std::abs(d) - 0.5); };
  for (int x = -n; x <= n; ++x)
    for (int y = -n; y <= n; ++y)
      for (int z = -n; z <= n; ++z) {
        const double d2 = gap(x) * gap(x) + gap(y) * gap(y) + gap(z) * gap(z);
        if (d2 <= r2) out.emplace_back(x, y, z);
      }
  // Nearest first: an occupied neighbour is found sooner.
  std::sort(out.begin(), out.end(), [](const CellKey& a, const CellKey& b) {
    const int da = a.x * a.x + a.y * a.y + a.z * a.z, db = b.x * b.x + b.y * b.y + b.z * b.z;
    if (da != db) return da < db;
    return a < b;
  });
  return out;
}


namespace {

constexpr std::uint32_t kNone = 0xffffffffu;
constexpr int kMaxFastPad = 24;  // padded column (16 + 2 * pad bits) fits in 64 bits

/// The 26 moves, indexed 0..25; kBox[d] = bits of the 3x3x3 neighbourhood
/// (bit (dx+1)*9 + (dy+1)*3 + (dz+1)) that the box spanned by the move covers.
struct Moves {
  int dx[26], dy[26], dz[26];
  std::uint32_t box[26];
  int len2[26];
  Moves() {
    int d = 0;
    for (int x = -1; x <= 1; ++x)
      for (int y = -1; y <= 1; ++y)
        for (int z = -1; z <= 1; ++z) {
          if (x == 0 && y == 0 && z == 0) continue;
          dx[d] = x;
          dy[d] = y;
          dz[d] = z;
          len2[d] = x * x + y * y + z * z;
          std::uint32_t m = 0;
          for (int ix = std::min(0, x); ix <= std::max(0, x); ++ix)
            for (int iy = std::min(0, y); iy <= std::max(0, y); ++iy)
              for (int iz = std::min(0, z); iz <= std::max(0, z); ++iz)
                m |= 1u << ((ix + 1) * 9 + (iy + 1) * 3 + (iz + 1));
          box[d] = m;
          ++d;
        }
  }
};
const Moves& moves() {
  static const Moves m;
  return m;
}

struct NodeCell {
  double g;
  std::uint32_t gen;
  std::uint8_t dir;     ///< move index that reached this cell (parent = cell - move)
  std::uint8_t closed;
  std::uint8_t goal;    ///< a pending goal of the current search sits here
};

struct OpenEntry {
  double f, g;
  std::uint32_t id;  ///< (chunk index << 12) | local index
};
/// Heap order for std::push_heap (max-heap: "less" = worse): lower f first,
/// on ties larger g (deeper, i.e. toward the goal), which cuts expansions on
/// the plateaus of equal f that open space produces.
struct WorseEntry {
  bool operator()(const OpenEntry& a, const OpenEntry& b) const {
    if (a.f != b.f) return a.f > b.f;
    return a.g < b.g;
  }
};

}  // namespace
}  // namespace detail

struct PathPlanner::Impl {
  struct Chunk {
    std::int32_t cx, cy, cz;
    std::uint32_t index;  ///< position in `chunks`
    bool trav_valid = false;
    std::uint16_t trav[256];  ///< column (lx << 4 | ly), bit lz: traversable
    std::unique_ptr<detail::NodeCell[]> nodes;
    /// The 27 chunks around this one ((dx+1)*9 + (dy+1)*3 + (dz+1)), filled
    /// on first use: a search crossing a chunk face skips the table probe.
    /// Chunks are never deleted (invalidation only clears trav_valid), so
    /// the pointers stay valid.
    Chunk* nbr[27] = {};
    /// pocketOf's visited stamps (flood_gen), allocated on first use.
    std::unique_ptr<std::uint32_t[]> flood;
  };

  const OccupancyGrid* grid;
  AStarParams p;
  double res, inv_res;
  int pad = 0;
  bool fast = true;
  std::vector<CellKey> offsets;
  struct XyOff {
    int dx, dy, h;
  };
  std::vector<XyOff> xy_offsets;
  std::vector<std::unique_ptr<Chunk>> chunks;
  detail::ChunkTable table;
  std::uint64_t last_packed = ~0ull;
  Chunk* last_chunk = nullptr;
  std::uint32_t gen = 0;
  std::vector<detail::OpenEntry> heap;
  std::vector<std::uint64_t> occ_scratch, dil_scratch;
  std::vector<std::uint64_t> occ_changed_scratch;  // invalidate(MapChange)

  Impl(const OccupancyGrid& g, const AStarParams& params) : grid(&g), p(params) {
    p.validate();
    res = g.resolution();
    inv_res = 1.0 / res;
    offsets = detail::inflationOffsets(p.vehicle_radius_m, res);
    for (const CellKey& o : offsets) pad = std::max({pad, std::abs(o.x), std::abs(o.y), std::abs(o.z)});
    fast = pad <= detail::kMaxFastPad;
    if (fast) {
      // The inflation set is symmetric and, for each (dx, dy), an interval
      // in dz: store its half-height, so one dilated column covers it.
      const int n = 2 * pad + 1;
      std::vector<int> h(static_cast<std::size_t>(n * n), -1);
      for (const CellKey& o : offsets) {
        int& v = h[static_cast<std::size_t>((o.x + pad) * n + (o.y + pad))];
        v = std::max(v, std::abs(o.z));
      }
      for (int x = 0; x < n; ++x)
        for (int y = 0; y < n; ++y) {
          const int v = h[static_cast<std::size_t>(x * n + y)];
          if (v >= 0) xy_offsets.push_back(XyOff{x - pad, y - pad, v});
        }
    }
  }

  Chunk* chunkOf(std::int32_t x, std::int32_t y, std::int32_t z) {
    const std::uint64_t packed = detail::chunkOfKey(x, y, z);
    if (packed == last_packed) return last_chunk;
    std::uint32_t i = table.find(packed);
    if (i == detail::ChunkTable::kNone) {
      i = static_cast<std::uint32_t>(chunks.size());
      auto c = std::make_unique<Chunk>();
      c->cx = x >> detail::kChunkBits;
      c->cy = y >> detail::kChunkBits;
      c->cz = z >> detail::kChunkBits;
      c->index = i;
      chunks.push_back(std::move(c));
      table.insert(packed, i);
    }
    Chunk* c = chunks[i].get();
    if (!c->trav_valid) computeMask(*c);
    last_packed = packed;
    last_chunk = c;
    return c;
  }
  static std::uint32_t chunkIndex(const Chunk* c) { return c->index; }

  /// The chunk at offset (dcx, dcy, dcz) in {-1, 0, 1}^3 from c, created and
  /// its mask (re)computed as chunkOf does.
  Chunk* nbrChunk(Chunk* c, int dcx, int dcy, int dcz) {
    Chunk*& s = c->nbr[(dcx + 1) * 9 + (dcy + 1) * 3 + (dcz + 1)];
    if (s == nullptr) {
      s = chunkOf((c->cx + dcx) * detail::kChunkDim, (c->cy + dcy) * detail::kChunkDim,
                  (c->cz + dcz) * detail::kChunkDim);
    } else if (!s->trav_valid) {
      computeMask(*s);
    }
    return s;
  }

  bool trav(std::int32_t x, std::int32_t y, std::int32_t z) {
    const Chunk* c = chunkOf(x, y, z);
    return (c->trav[((x & detail::kChunkMask) << detail::kChunkBits) | (y & detail::kChunkMask)] >>
            (z & detail::kChunkMask)) & 1u;
  }

  /// Per-axis validity of a cell index for `bounds` and the key range.
  bool axisOk(std::int64_t k, int axis) const {
    if (k <= -detail::kKeyLimit || k >= detail::kKeyLimit) return false;
    if (p.bounds.isEmpty()) return true;
    const double c = (static_cast<double>(k) + 0.5) * res;  // as keyToCoord
    return c >= p.bounds.min[axis] && c <= p.bounds.max[axis];
  }

  void computeMask(Chunk& c) {
    c.trav_valid = true;
    const std::int32_t bx = c.cx * detail::kChunkDim, by = c.cy * detail::kChunkDim, bz = c.cz * detail::kChunkDim;
    bool xok[16], yok[16];
    std::uint16_t zmask = 0;
    for (int i = 0; i < 16; ++i) {
      xok[i] = axisOk(static_cast<std::int64_t>(bx) + i, 0);
      yok[i] = axisOk(static_cast<std::int64_t>(by) + i, 1);
      if (axisOk(static_cast<std::int64_t>(bz) + i, 2)) zmask = static_cast<std::uint16_t>(zmask | (1u << i));
    }
    const detail::GridChunk* gc = grid->findChunkPacked(detail::packChunk(c.cx, c.cy, c.cz));
    // Candidate cells: Free, or Unknown when allowed.
    std::uint16_t cand[256];
    for (int col = 0; col < 256; ++col) {
      std::uint16_t m = 0;
      if (gc) {
        const std::uint16_t* cells = gc->cell + col * 16;
        for (int z = 0; z < 16; ++z) {
          const std::uint8_t s = detail::cellState(cells[z]);
          if (s == 1 || (s == 0 && p.unknown_is_free)) m = static_cast<std::uint16_t>(m | (1u << z));
        }
      } else if (p.unknown_is_free) {
        m = 0xFFFF;
      }
      const bool ok = xok[col >> 4] && yok[col & 15];
      c.trav[col] = ok ? static_cast<std::uint16_t>(m & zmask) : 0;
      cand[col] = c.trav[col];
    }
    bool any = false;
    for (int col = 0; col < 256; ++col) any = any || cand[col] != 0;
    if (!any || pad == 0) return;  // pad 0: the only offset is the cell itself
    if (!fast) {
      OccupancyGrid::Accessor acc(*grid);
      for (int col = 0; col < 256; ++col)
        for (int z = 0; z < 16; ++z) {
          if (!((c.trav[col] >> z) & 1u)) continue;
          const std::int32_t x = bx + (col >> 4), y = by + (col & 15), zz = bz + z;
          for (const CellKey& o : offsets)
            if (acc.state(x + o.x, y + o.y, zz + o.z) == CellState::Occupied) {
              c.trav[col] = static_cast<std::uint16_t>(c.trav[col] & ~(1u << z));
              break;
            }
        }
      return;
    }
    // Occupied bits of the padded block [b - pad, b + 16 + pad) per axis, as
    // z columns (bit j = z of bz - pad + j), from the (up to) 27 grid chunks
    // it overlaps.
    const int W = 16 + 2 * pad;
    occ_scratch.assign(static_cast<std::size_t>(W * W), 0ull);
    bool any_occ = false;
    const int dlo = pad > 0 ? -1 : 0, dhi = pad > 0 ? 1 : 0;
    for (int dcx = dlo; dcx <= dhi; ++dcx)
      for (int dcy = dlo; dcy <= dhi; ++dcy)
        for (int dcz = dlo; dcz <= dhi; ++dcz) {
          const std::uint16_t* oc = occColumns(c.cx + dcx, c.cy + dcy, c.cz + dcz);
          if (!oc) continue;
          // Overlap in block-local padded coordinates (0..W-1); (ox, oy, oz)
          // is where the neighbour chunk's local (0, 0, 0) lands.
          const int ox = dcx * 16 + pad, oy = dcy * 16 + pad, oz = dcz * 16 + pad;
          const int x0 = std::max(0, ox), x1 = std::min(W, ox + 16);
          const int y0 = std::max(0, oy), y1 = std::min(W, oy + 16);
          const std::uint64_t wmask = W >= 64 ? ~0ull : (1ull << W) - 1;
          for (int x = x0; x < x1; ++x)
            for (int y = y0; y < y1; ++y) {
              const std::uint64_t col = oc[((x - ox) << 4) | (y - oy)];
              const std::uint64_t bits = oz >= 0 ? (col << oz) : (col >> -oz);
              occ_scratch[static_cast<std::size_t>(x * W + y)] |= bits & wmask;
              any_occ = any_occ || (bits & wmask) != 0;
            }
        }
    if (!any_occ) return;  // nothing occupied within reach: candidates stand
    // z dilation by each half-height h: dil[h] = OR of occ shifted by -h..h.
    const std::size_t WW = static_cast<std::size_t>(W * W);
    dil_scratch.assign(WW * static_cast<std::size_t>(pad + 1), 0ull);
    for (std::size_t i = 0; i < WW; ++i) {
      const std::uint64_t o = occ_scratch[i];
      std::uint64_t d = o;
      dil_scratch[i] = d;
      for (int h = 1; h <= pad; ++h) {
        d |= (o << h) | (o >> h);
        dil_scratch[static_cast<std::size_t>(h) * WW + i] = d;
      }
    }
    for (int lx = 0; lx < 16; ++lx)
      for (int ly = 0; ly < 16; ++ly) {
        const int col = (lx << 4) | ly;
        if (c.trav[col] == 0) continue;
        std::uint64_t blocked = 0;
        for (const XyOff& o : xy_offsets)
          blocked |= dil_scratch[static_cast<std::size_t>(o.h) * WW +
                                 static_cast<std::size_t>((lx + pad + o.dx) * W + (ly + pad + o.dy))];
        c.trav[col] = static_cast<std::uint16_t>(c.trav[col] & ~(blocked >> pad));
      }
  }

  /// `k` became Occupied: clears, in every current mask (trav_valid), the
  /// bits of the cells within the inflation offsets of k (fast path: per
  /// (dx, dy) the z interval of half-height h; the offsets are symmetric),
  /// i.e. computeMask's result with k occupied (traversability only falls).
  void clearAround(const CellKey& k) {
    // The chunks the offsets reach: up to 4 per axis (2 * kMaxFastPad + 1
    // cells), mostly 1.
    Chunk* near[64];
    const std::int32_t kk[3] = {k.x, k.y, k.z};
    std::int32_t base[3];
    int n[3];
    for (int a = 0; a < 3; ++a) {
      base[a] = (kk[a] - pad) >> detail::kChunkBits;
      n[a] = ((kk[a] + pad) >> detail::kChunkBits) - base[a] + 1;
    }
    bool any = false;
    for (int ix = 0; ix < n[0]; ++ix)
      for (int iy = 0; iy < n[1]; ++iy)
        for (int iz = 0; iz < n[2]; ++iz) {
          const std::uint32_t i = table.find(detail::packChunk(base[0] + ix, base[1] + iy, base[2] + iz));
          Chunk* c = i == detail::ChunkTable::kNone ? nullptr : chunks[i].get();
          if (c && !c->trav_valid) c = nullptr;
          near[(ix * 4 + iy) * 4 + iz] = c;
          any = any || c != nullptr;
        }
    if (!any) return;
    for (const XyOff& o : xy_offsets) {
      const std::int32_t x = k.x + o.dx, y = k.y + o.dy;
      const int ix = (x >> detail::kChunkBits) - base[0], iy = (y >> detail::kChunkBits) - base[1];
      const int col = ((x & detail::kChunkMask) << detail::kChunkBits) | (y & detail::kChunkMask);
      const std::int32_t z0 = k.z - o.h, z1 = k.z + o.h;
      for (std::int32_t cz = z0 >> detail::kChunkBits; cz <= (z1 >> detail::kChunkBits); ++cz) {
        Chunk* c = near[(ix * 4 + iy) * 4 + (cz - base[2])];
        if (!c) continue;
        const std::int32_t b = cz * detail::kChunkDim;
        const int lo = std::max(z0, b) - b, hi = std::min(z1, b + detail::kChunkMask) - b;
        const std::uint32_t bits = ((2u << hi) - 1u) & ~((1u << lo) - 1u);
        c->trav[col] = static_cast<std::uint16_t>(c->trav[col] & ~bits);
      }
    }
  }

  // Occupied bits per z column of grid chunks (read once per chunk, shared
  // by the masks of its up to 27 neighbours). Dropped on any invalidate
  // that may change occupancy (invalidate(MapChange): only when it did).
  detail::ChunkTable occ_table;
  std::vector<std::array<std::uint16_t, 256>> occ_cols;
  static constexpr std::uint32_t kNoOccupied = 0xfffffffeu;
  const std::uint16_t* occColumns(std::int32_t cx, std::int32_t cy, std::int32_t cz) {
    const std::uint64_t packed = detail::packChunk(cx, cy, cz);
    std::uint32_t i = occ_table.find(packed);
    if (i == detail::ChunkTable::kNone) {
      const detail::GridChunk* g = grid->findChunkPacked(packed);
      std::array<std::uint16_t, 256> cols{};
      bool any = false;
      if (g && g->known) {
        for (int col = 0; col < 256; ++col) {
          const std::uint16_t* cells = g->cell + col * 16;
          std::uint16_t m = 0;
          for (int z = 0; z < 16; ++z)
            if (detail::cellState(cells[z]) == 2) m = static_cast<std::uint16_t>(m | (1u << z));
          cols[static_cast<std::size_t>(col)] = m;
          any = any || m != 0;
        }
      }
      if (any) {
        i = static_cast<std::uint32_t>(occ_cols.size());
        occ_cols.push_back(cols);
      } else {
        i = kNoOccupied;
      }
      occ_table.insert(packed, i);
    }
    return i == kNoOccupied ? nullptr : occ_cols[i].data();
  }
  void dropOccupiedColumns() {
    occ_table.clear();
    occ_cols.clear();
  }
  /// After any invalidation: the chunk-pointer shortcut, the connectivity
  /// caches (connectivity may change anywhere) and the occupied columns.
  /// What is derived from the masks (the last-chunk cache, pockets).
  void dropMaskDerivedCaches() {
    last_packed = ~0ull;
    last_chunk = nullptr;
    pocket_of.clear();
    large_component.clear();
  }
  void dropDerivedCaches() {
    dropMaskDerivedCaches();
    dropOccupiedColumns();
  }

  detail::NodeCell& node(Chunk* c, int local) {
    if (!c->nodes) {
      c->nodes.reset(new detail::NodeCell[detail::kChunkCells]);
      for (int i = 0; i < detail::kChunkCells; ++i) c->nodes[i].gen = 0;
    }
    detail::NodeCell& n = c->nodes[local];
    if (n.gen != gen) {
      n.g = std::numeric_limits<double>::infinity();
      n.gen = gen;
      n.dir = 0;
      n.closed = 0;
      n.goal = 0;
    }
    return n;
  }
  CellKey keyOf(std::uint32_t id) const {
    const Chunk& c = *chunks[id >> 12];
    const int l = static_cast<int>(id & 4095u);
    return CellKey(c.cx * detail::kChunkDim + (l >> 8), c.cy * detail::kChunkDim + ((l >> 4) & 15),
                   c.cz * detail::kChunkDim + (l & 15));
  }

  /// The cells of detail::Dda(a, b, inv_res) (the same set-up arithmetic and
  /// axis choice, so the same cells in the same order, see
  /// OccupancyGrid::castRay), read from the chunk masks with the local
  /// column index stepped incrementally; the chunk is looked up only when
  /// the walk crosses into another one.
  bool segmentFree(const Vec3d& a, const Vec3d& b) {
    // coordToKeyChecked on both ends (v >= 1 - lim and v < lim is floor(v)
    // in (-lim, lim); false for NaN and inf).
    const double lim = static_cast<double>(detail::kKeyLimit - 1);
    double A[3], B[3];
    for (int i = 0; i < 3; ++i) {
      A[i] = a[i] * inv_res;
      B[i] = b[i] * inv_res;
      if (!(A[i] >= 1.0 - lim && A[i] < lim && B[i] >= 1.0 - lim && B[i] < lim)) return false;
    }
    constexpr double kInf = std::numeric_limits<double>::infinity();
    const detail::Dda d(a, b, inv_res);
    // Exhausted axes get t = inf (see OccupancyGrid::castRay for why the
    // axis choice stays that of Dda::advance).
    double tx = d.t_max[0], ty = d.t_max[1], tz = d.t_max[2];
    const double dx = d.t_delta[0], dy = d.t_delta[1], dz = d.t_delta[2];
    std::int64_t rx = d.remaining[0], ry = d.remaining[1], rz = d.remaining[2];
    std::int64_t total = rx + ry + rz;
    std::int32_t kx = d.key[0], ky = d.key[1], kz = d.key[2];
    const int sx = d.step[0], sy = d.step[1], sz = d.step[2];
    int lx = kx & detail::kChunkMask, ly = ky & detail::kChunkMask, lz = kz & detail::kChunkMask;
    const Chunk* c = chunkOf(kx, ky, kz);
    for (;;) {
      if (!((c->trav[(lx << detail::kChunkBits) | ly] >> lz) & 1u)) return false;
      if (total == 0) return true;
      --total;
      if (tx <= ty && tx <= tz) {
        tx = --rx == 0 ? kInf : tx + dx;
        kx += sx;
        lx += sx;
        if (lx & ~detail::kChunkMask) {
          lx &= detail::kChunkMask;
          c = chunkOf(kx, ky, kz);
        }
      } else if (ty <= tz) {
        ty = --ry == 0 ? kInf : ty + dy;
        ky += sy;
        ly += sy;
        if (ly & ~detail::kChunkMask) {
          ly &= detail::kChunkMask;
          c = chunkOf(kx, ky, kz);
        }
      } else {
        tz = --rz == 0 ? kInf : tz + dz;
        kz += sz;
        lz += sz;
        if (lz & ~detail::kChunkMask) {
          lz &= detail::kChunkMask;
          c = chunkOf(kx, ky, kz);
        }
      }
    }
  }

  /// 27-bit traversability of the 3x3x3 neighbourhood of k (bit
  /// (dx+1)*9 + (dy+1)*3 + (dz+1)); cc = the chunk of k. Inside the chunk
  /// (about 2/3 of the cells) 9 column reads from cc; at its faces the
  /// neighbour chunks come from cc's neighbour cache. Same bits as reading
  /// trav() cell by cell.
  std::uint32_t neighbourhood(const CellKey& k, Chunk* cc) {
    const int lx = k.x & detail::kChunkMask, ly = k.y & detail::kChunkMask, lz = k.z & detail::kChunkMask;
    std::uint32_t nb = 0;
    if (lx >= 1 && lx <= 14 && ly >= 1 && ly <= 14 && lz >= 1 && lz <= 14) {
      const std::uint16_t* t = cc->trav;
      const int sh = lz - 1;
      for (int dx = -1; dx <= 1; ++dx) {
        const int row = (lx + dx) << detail::kChunkBits;
        for (int dy = -1; dy <= 1; ++dy)
          nb |= ((static_cast<std::uint32_t>(t[row | (ly + dy)]) >> sh) & 7u) << ((dx + 1) * 9 + (dy + 1) * 3);
      }
      return nb;
    }
    for (int dx = -1; dx <= 1; ++dx) {
      int ax = lx + dx;
      const int dcx = ax < 0 ? -1 : (ax > detail::kChunkMask ? 1 : 0);
      ax &= detail::kChunkMask;
      for (int dy = -1; dy <= 1; ++dy) {
        int ay = ly + dy;
        const int dcy = ay < 0 ? -1 : (ay > detail::kChunkMask ? 1 : 0);
        ay &= detail::kChunkMask;
        const int col = (ax << detail::kChunkBits) | ay;
        const std::uint32_t c0 = nbrChunk(cc, dcx, dcy, 0)->trav[col];
        std::uint32_t bits;
        if (lz >= 1 && lz <= 14) {
          bits = (c0 >> (lz - 1)) & 7u;
        } else if (lz == 0) {
          const std::uint32_t below = nbrChunk(cc, dcx, dcy, -1)->trav[col];
          bits = ((below >> 15) & 1u) | ((c0 & 3u) << 1);
        } else {
          const std::uint32_t above = nbrChunk(cc, dcx, dcy, 1)->trav[col];
          bits = ((c0 >> 14) & 3u) | ((above & 1u) << 2);
        }
        nb |= bits << ((dx + 1) * 9 + (dy + 1) * 3);
      }
    }
    return nb;
  }
  std::uint32_t neighbourhood(const CellKey& k) { return neighbourhood(k, chunkOf(k.x, k.y, k.z)); }

  // Small closed components ("pockets"): a goal in a pocket the start is not
  // in is unreachable, which A* alone only finds after flooding everything
  // reachable from the start (the whole budget in a large map). The graph is
  // undirected (a move's box test is symmetric), so a flood from the goal
  // that runs out of cells within kPocketCells proves it. Cached per planner.
  static constexpr std::size_t kPocketCells = 2048;
  std::unordered_map<CellKey, std::uint32_t, CellKeyHash> pocket_of;
  std::unordered_map<CellKey, char, CellKeyHash> large_component;
  std::uint32_t pockets = 0;
  std::uint32_t flood_gen = 0;
  std::vector<CellKey> stack_scratch;
  /// Pocket id of k's component, or -1 when it has more than kPocketCells.
  std::int64_t pocketOf(const CellKey& k) {
    const auto it = pocket_of.find(k);
    if (it != pocket_of.end()) return it->second;
    if (large_component.count(k)) return -1;
    const detail::Moves& mv = detail::moves();
    // Visited cells: stamps in per-chunk arrays (no hash set per flood; the
    // flood order, and so the answer, is the same).
    if (++flood_gen == 0) {
      for (auto& ch : chunks)
        if (ch->flood) std::fill(ch->flood.get(), ch->flood.get() + detail::kChunkCells, 0u);
      flood_gen = 1;
    }
    const auto visit = [&](Chunk* ch, int local) {  // true when newly visited
      if (!ch->flood) ch->flood.reset(new std::uint32_t[detail::kChunkCells]());
      std::uint32_t& f = ch->flood[local];
      if (f == flood_gen) return false;
      f = flood_gen;
      return true;
    };
    stack_scratch.clear();
    stack_scratch.push_back(k);
    std::vector<CellKey>& stack = stack_scratch;
    std::vector<CellKey> seen{k};
    visit(chunkOf(k.x, k.y, k.z), detail::localIndexOfKey(k.x, k.y, k.z));
    while (!stack.empty()) {
      const CellKey c = stack.back();
      stack.pop_back();
      Chunk* cc = chunkOf(c.x, c.y, c.z);
      const std::uint32_t nb = neighbourhood(c, cc);
      const int lx = c.x & detail::kChunkMask, ly = c.y & detail::kChunkMask, lz = c.z & detail::kChunkMask;
      for (int d = 0; d < 26; ++d) {
        if ((nb & mv.box[d]) != mv.box[d]) continue;
        const CellKey n(c.x + mv.dx[d], c.y + mv.dy[d], c.z + mv.dz[d]);
        const int nlx = lx + mv.dx[d], nly = ly + mv.dy[d], nlz = lz + mv.dz[d];
        Chunk* nc = ((nlx | nly | nlz) & ~detail::kChunkMask) == 0
                        ? cc
                        : nbrChunk(cc, nlx < 0 ? -1 : (nlx > detail::kChunkMask ? 1 : 0),
                                   nly < 0 ? -1 : (nly > detail::kChunkMask ? 1 : 0),
                                   nlz < 0 ? -1 : (nlz > detail::kChunkMask ? 1 : 0));
        if (!visit(nc, detail::localIndexOfKey(n.x, n.y, n.z))) continue;
        if (seen.size() >= kPocketCells) {
          large_component.emplace(k, 1);
          return -1;
        }
        seen.push_back(n);
        stack.push_back(n);
      }
    }
    const std::uint32_t id = pockets++;
    for (const CellKey& c : seen) pocket_of.emplace(c, id);
    return id;
  }

  std::vector<PathResult> costsFrom(const Vec3d& start, const std::vector<Vec3d>& goals);
};

std::vector<PathResult> PathPlanner::Impl::costsFrom(const Vec3d& start, const std::vector<Vec3d>& goals) {
  BUBBLE_CHECK_PARAM(start.allFinite(), "findPath start", start.norm());
  for (const Vec3d& g : goals) BUBBLE_CHECK_PARAM(g.allFinite(), "findPath goal", g.norm());
  std::vector<PathResult> out(goals.size());
  CellKey ks;
  if (!grid->coordToKeyChecked(start, ks) || !trav(ks.x, ks.y, ks.z)) {
    for (PathResult& r : out) r.status = PathStatus::StartBlocked;
    return out;
  }
  std::vector<std::size_t> pending;
  std::vector<CellKey> gkeys(goals.size());
  for (std::size_t i = 0; i < goals.size(); ++i) {
    CellKey& kg = gkeys[i];
    if (!grid->coordToKeyChecked(goals[i], kg) || !trav(kg.x, kg.y, kg.z)) {
      out[i].status = PathStatus::GoalBlocked;
    } else if (kg == ks || (p.shortcut_straight_line && segmentFree(start, goals[i]))) {
      out[i].status = PathStatus::Success;
      out[i].path = {start, goals[i]};
      out[i].length_m = (goals[i] - start).norm();
    } else {
      pending.push_back(i);
    }
  }
  if (pending.empty()) return out;
  {
    // Drop goals in another component than the start (see pocketOf).
    const std::int64_t ps = pocketOf(ks);
    std::vector<std::size_t> keep;
    for (std::size_t i : pending) {
      bool same;
      if (ps >= 0) {
        const auto it = pocket_of.find(gkeys[i]);
        same = it != pocket_of.end() && it->second == ps;
      } else {
        same = pocketOf(gkeys[i]) < 0;  // both in components larger than a pocket
      }
      if (same) keep.push_back(i);
      else out[i].status = PathStatus::Unreachable;
    }
    pending.swap(keep);
    if (pending.empty()) return out;
  }

  // Targets nearest first (Euclidean from the start).
  std::sort(pending.begin(), pending.end(), [&](std::size_t a, std::size_t b) {
    const double da = (goals[a] - start).squaredNorm(), db = (goals[b] - start).squaredNorm();
    return da != db ? da < db : a < b;
  });
  if (++gen == 0) {  // generation wrap: forget all stamps
    for (auto& c : chunks)
      if (c->nodes)
        for (int i = 0; i < detail::kChunkCells; ++i) c->nodes[i].gen = 0;
    gen = 1;
  }
  std::unordered_multimap<CellKey, std::size_t, CellKeyHash> goal_at;
  for (std::size_t i : pending) {
    const CellKey& k = gkeys[i];
    node(chunkOf(k.x, k.y, k.z), detail::localIndexOfKey(k.x, k.y, k.z)).goal = 1;
    goal_at.emplace(k, i);
  }
  std::vector<char> settled(goals.size(), 0);
  std::size_t target_pos = 0, remaining = pending.size();
  CellKey kt = gkeys[pending[0]];
  const double w = p.heuristic_weight;
  const auto hval = [&](std::int32_t x, std::int32_t y, std::int32_t z) {
    const double dx = x - kt.x, dy = y - kt.y, dz = z - kt.z;
    return w * res * std::sqrt(dx * dx + dy * dy + dz * dz);
  };
  const detail::Moves& mv = detail::moves();
  double step_cost[4];
  for (int i = 0; i < 4; ++i) step_cost[i] = res * std::sqrt(static_cast<double>(i));

  heap.clear();
  {
    Chunk* c = chunkOf(ks.x, ks.y, ks.z);
    detail::NodeCell& n = node(c, detail::localIndexOfKey(ks.x, ks.y, ks.z));
    n.g = 0.0;
    heap.push_back(detail::OpenEntry{hval(ks.x, ks.y, ks.z), 0.0,
                                     (chunkIndex(c) << 12) | static_cast<std::uint32_t>(
                                                                 detail::localIndexOfKey(ks.x, ks.y, ks.z))});
  }
  std::size_t expansions = 0, target_start = 0;
  // New target: re-key the open list for its heuristic (keys may go down as
  // well as up, so a lazy fix-up on pop would be wrong).
  const auto nextTarget = [&] {
    while (settled[pending[target_pos]]) ++target_pos;
    kt = gkeys[pending[target_pos]];
    target_start = expansions;
    for (detail::OpenEntry& o : heap) {
      const CellKey k = keyOf(o.id);
      o.f = o.g + hval(k.x, k.y, k.z);
    }
    std::make_heap(heap.begin(), heap.end(), detail::WorseEntry());
  };
  while (remaining > 0) {
    if (heap.empty()) break;
    std::pop_heap(heap.begin(), heap.end(), detail::WorseEntry());
    const detail::OpenEntry e = heap.back();
    heap.pop_back();
    Chunk* cc = chunks[e.id >> 12].get();
    const int cl = static_cast<int>(e.id & 4095u);
    detail::NodeCell& cur = node(cc, cl);
    if (cur.closed || e.g > cur.g) continue;  // stale entry
    cur.closed = 1;
    const CellKey ck = keyOf(e.id);
    if (cur.goal) {
      // Every goal in this cell is settled with an optimal g (consistent h).
      std::vector<Vec3d> mid;
      CellKey k = ck;
      while (k != ks) {
        const detail::NodeCell& n = node(chunkOf(k.x, k.y, k.z), detail::localIndexOfKey(k.x, k.y, k.z));
        k = CellKey(k.x - mv.dx[n.dir], k.y - mv.dy[n.dir], k.z - mv.dz[n.dir]);
        if (k != ks) mid.push_back(grid->keyToCoord(k));
      }
      auto range = goal_at.equal_range(ck);
      for (auto it = range.first; it != range.second; ++it) {
        const std::size_t gi = it->second;
        // A goal that ran out of budget as a target and is reached later
        // while searching for another one gets its (optimal) path after all.
        if (settled[gi] && out[gi].status == PathStatus::Success) continue;
        PathResult& r = out[gi];
        r.status = PathStatus::Success;
        r.path.clear();
        r.path.reserve(mid.size() + 2);
        r.path.push_back(start);
        r.path.insert(r.path.end(), mid.rbegin(), mid.rend());
        r.path.push_back(goals[gi]);
        r.length_m = pathLength(r.path);
        r.expansions = expansions;
        if (!settled[gi]) --remaining;
        settled[gi] = 1;
      }
      if (remaining == 0) break;
      if (settled[pending[target_pos]]) nextTarget();
    }
    if (expansions - target_start >= p.max_expansions) {
      // This target's budget is spent: it (and any goal in its cell) fails,
      // the search goes on toward the next one with a fresh budget.
      for (std::size_t i : pending)
        if (!settled[i] && gkeys[i] == kt) {
          out[i].status = PathStatus::BudgetExceeded;
          out[i].expansions = expansions;
          settled[i] = 1;
          --remaining;
        }
      if (remaining == 0) break;
      nextTarget();
      heap.push_back(e);  // the popped node is still unexpanded
      std::push_heap(heap.begin(), heap.end(), detail::WorseEntry());
      cur.closed = 0;
      continue;
    }
    ++expansions;
    // Traversability of the 3x3x3 neighbourhood: 9 column reads.
    const std::uint32_t nb = neighbourhood(ck, cc);
    const double cg = e.g;
    const std::uint32_t cidx = e.id >> 12;
    const int lx = ck.x & detail::kChunkMask, ly = ck.y & detail::kChunkMask, lz = ck.z & detail::kChunkMask;
    for (int d = 0; d < 26; ++d) {
      if ((nb & mv.box[d]) != mv.box[d]) continue;  // no corner cutting
      const std::int32_t nx = ck.x + mv.dx[d], ny = ck.y + mv.dy[d], nz = ck.z + mv.dz[d];
      const int nlx = lx + mv.dx[d], nly = ly + mv.dy[d], nlz = lz + mv.dz[d];
      Chunk* nc;
      std::uint32_t nidx;
      if (((nlx | nly | nlz) & ~detail::kChunkMask) == 0) {
        nc = cc;
        nidx = cidx;
      } else {
        nc = nbrChunk(cc, nlx < 0 ? -1 : (nlx > detail::kChunkMask ? 1 : 0),
                      nly < 0 ? -1 : (nly > detail::kChunkMask ? 1 : 0),
                      nlz < 0 ? -1 : (nlz > detail::kChunkMask ? 1 : 0));
        nidx = nc->index;
      }
      const int nl = detail::localIndexOfKey(nx, ny, nz);
      detail::NodeCell& n = node(nc, nl);
      if (n.closed) continue;
      const double ng = cg + step_cost[mv.len2[d]];
      if (ng < n.g) {
        n.g = ng;
        n.dir = static_cast<std::uint8_t>(d);
        heap.push_back(detail::OpenEntry{ng + hval(nx, ny, nz), ng, (nidx << 12) | static_cast<std::uint32_t>(nl)});
        std::push_heap(heap.begin(), heap.end(), detail::WorseEntry());
      }
    }
  }
  for (std::size_t i : pending)
    if (!settled[i]) {  // open list exhausted
      out[i].status = PathStatus::Unreachable;
      out[i].expansions = expansions;
    }
  return out;
}

PathPlanner::PathPlanner(const OccupancyGrid& grid, const AStarParams& params)
    : impl_(std::make_unique<Impl>(grid, params)) {}
PathPlanner::~PathPlanner() = default;
PathPlanner::PathPlanner(PathPlanner&&) noexcept = default;
PathPlanner& PathPlanner::operator=(PathPlanner&&) noexcept = default;
const AStarParams& PathPlanner::params() const { return impl_->p; }

PathResult PathPlanner::findPath(const Vec3d& start, const Vec3d& goal) {
  return std::move(impl_->costsFrom(start, {goal})[0]);
}
PathResult PathPlanner::findPath(const Vec3d& start, const Vec3d& goal, std::size_t max_expansions) {
  struct Restore {
    std::size_t& field;
    std::size_t value;
    ~Restore() { field = value; }
  } restore{impl_->p.max_expansions, impl_->p.max_expansions};
  impl_->p.max_expansions = std::max<std::size_t>(1, max_expansions);
  return std::move(impl_->costsFrom(start, {goal})[0]);
}
std::vector<PathResult> PathPlanner::pathCostsFrom(const Vec3d& start, const std::vector<Vec3d>& goals) {
  return impl_->costsFrom(start, goals);
}
bool PathPlanner::segmentFree(const Vec3d& a, const Vec3d& b) { return impl_->segmentFree(a, b); }
bool PathPlanner::traversable(const CellKey& k) {
  if (!OccupancyGrid::keyInRange(k)) return false;
  return impl_->trav(k.x, k.y, k.z);
}

std::vector<Vec3d> PathPlanner::shortenPath(const std::vector<Vec3d>& path) {
  if (path.size() < 3) return path;
  for (const Vec3d& v : path) {
    CellKey k;
    if (!impl_->grid->coordToKeyChecked(v, k)) return path;
  }
  std::vector<Vec3d> out;
  out.push_back(path.front());
  std::size_t i = 0;
  while (i + 1 < path.size()) {
    // Farthest j > i with a free segment; the next vertex always qualifies
    // (the input path is trusted to be connected), so progress is guaranteed.
    std::size_t j = path.size() - 1;
    while (j > i + 1 && !impl_->segmentFree(path[i], path[j])) --j;
    out.push_back(path[j]);
    i = j;
  }
  return out;
}

void PathPlanner::invalidate(const Aabb& box) {
  if (box.isEmpty()) return;
  Impl& m = *impl_;
  // A cell's traversability depends on cells within `pad` of it.
  const double grow = (m.pad + 1) * m.res;
  const auto ck = [&](double v) {
    const double c = std::floor(v * m.inv_res) / detail::kChunkDim;
    return static_cast<std::int64_t>(std::floor(std::max(-1e7, std::min(1e7, c))));
  };
  const std::int64_t x0 = ck(box.min.x() - grow), x1 = ck(box.max.x() + grow);
  const std::int64_t y0 = ck(box.min.y() - grow), y1 = ck(box.max.y() + grow);
  const std::int64_t z0 = ck(box.min.z() - grow), z1 = ck(box.max.z() + grow);
  const double n = static_cast<double>(x1 - x0 + 1) * static_cast<double>(y1 - y0 + 1) * static_cast<double>(z1 - z0 + 1);
  if (n > static_cast<double>(m.chunks.size())) {
    for (auto& c : m.chunks)
      if (c->cx >= x0 && c->cx <= x1 && c->cy >= y0 && c->cy <= y1 && c->cz >= z0 && c->cz <= z1) c->trav_valid = false;
  } else {
    for (std::int64_t x = x0; x <= x1; ++x)
      for (std::int64_t y = y0; y <= y1; ++y)
        for (std::int64_t z = z0; z <= z1; ++z) {
          const std::uint32_t i = m.table.find(detail::packChunk(
              static_cast<std::int32_t>(x), static_cast<std::int32_t>(y), static_cast<std::int32_t>(z)));
          if (i != detail::ChunkTable::kNone) m.chunks[i]->trav_valid = false;
        }
  }
  m.dropDerivedCaches();
}
void PathPlanner::invalidate(const MapChange& change) {
  if (change.empty()) return;
  if (change.changed_chunks.empty()) {  // a hand-made change: use its box
    invalidate(change.bbox);
    return;
  }
  Impl& m = *impl_;
  // A cell's traversability depends on its own state (Free, or Unknown when
  // unknown_is_free) and on the Occupied cells within the inflation pad
  // (computeMask). So a chunk whose cells only went Unknown -> Free (most
  // of a long-range scan's chunks) changes its own mask, and no mask at all
  // when unknown_is_free (Free and Unknown are both candidates); only the
  // chunks of cells that became or stopped being Occupied (newly_occupied,
  // newly_freed: every such change) reach their neighbours' masks.
  const auto drop = [&](std::uint64_t packed) {
    const std::uint32_t i = m.table.find(packed);
    if (i != detail::ChunkTable::kNone) m.chunks[i]->trav_valid = false;
  };
  if (!m.p.unknown_is_free)
    for (const std::uint64_t packed : change.changed_chunks) drop(packed);
  // The chunks within the inflation pad of a cell that stopped being
  // Occupied (a cell's mask bit reads the Occupied cells within `pad` cells
  // per axis: mostly only the cell's own chunk), each once: recomputed.
  // A cell that became Occupied only removes traversability: the cells
  // within its inflation offsets lose their bit in the masks that are
  // current (Impl::clearAround; the same bits computeMask would give), the
  // others are recomputed when next read. Without the column fast path
  // (pad > kMaxFastPad) they are invalidated as the freed ones.
  std::vector<std::uint64_t>& occ = m.occ_changed_scratch;
  occ.clear();
  const std::int32_t pad = m.pad;
  const auto addBox = [&](const CellKey& k) {
    const std::int32_t x0 = (k.x - pad) >> detail::kChunkBits, x1 = (k.x + pad) >> detail::kChunkBits;
    const std::int32_t y0 = (k.y - pad) >> detail::kChunkBits, y1 = (k.y + pad) >> detail::kChunkBits;
    const std::int32_t z0 = (k.z - pad) >> detail::kChunkBits, z1 = (k.z + pad) >> detail::kChunkBits;
    for (std::int32_t x = x0; x <= x1; ++x)
      for (std::int32_t y = y0; y <= y1; ++y)
        for (std::int32_t z = z0; z <= z1; ++z) occ.push_back(detail::packChunk(x, y, z));
  };
  for (const Vec3d& c : change.newly_freed) addBox(m.grid->coordToKey(c));  // cell centres
  if (!m.fast)
    for (const Vec3d& c : change.newly_occupied) addBox(m.grid->coordToKey(c));
  std::sort(occ.begin(), occ.end());
  occ.erase(std::unique(occ.begin(), occ.end()), occ.end());
  for (const std::uint64_t packed : occ) drop(packed);
  // After the invalidations: only masks that are still current are edited.
  if (m.fast)
    for (const Vec3d& c : change.newly_occupied) m.clearAround(m.grid->coordToKey(c));
  const bool occupancy_changed = !change.newly_occupied.empty() || !change.newly_freed.empty();
  if (!occupancy_changed && m.p.unknown_is_free) return;  // no mask changed
  if (!occupancy_changed)
    m.dropMaskDerivedCaches();  // only Unknown -> Free: the occupied columns still hold
  else
    m.dropDerivedCaches();
}
void PathPlanner::invalidateAll() {
  for (auto& c : impl_->chunks) c->trav_valid = false;
  impl_->dropDerivedCaches();
}
std::size_t PathPlanner::cachedChunkCount() const {
  std::size_t n = 0;
  for (const auto& c : impl_->chunks) n += c->trav_valid ? 1 : 0;
  return n;
}
std::size_t PathPlanner::memoryBytes() const {
  std::size_t b = impl_->table.memoryBytes() + impl_->heap.capacity() * sizeof(detail::OpenEntry);
  for (const auto& c : impl_->chunks)
    b += sizeof(Impl::Chunk) + (c->nodes ? detail::kChunkCells * sizeof(detail::NodeCell) : 0) +
         (c->flood ? detail::kChunkCells * sizeof(std::uint32_t) : 0);
  return b;
}

bool segmentFree(const OccupancyGrid& grid, const Vec3d& a, const Vec3d& b, const AStarParams& params) {
  PathPlanner pl(grid, params);
  return pl.segmentFree(a, b);
}

std::vector<Vec3d> shortenPath(const OccupancyGrid& grid, const std::vector<Vec3d>& path,
                               const AStarParams& params) {
  PathPlanner pl(grid, params);
  return pl.shortenPath(path);
}

PathResult findPath(const OccupancyGrid& grid, const Vec3d& start, const Vec3d& goal, const AStarParams& params) {
  PathPlanner pl(grid, params);
  return pl.findPath(start, goal);
}

std::vector<PathResult> pathCostsFrom(const OccupancyGrid& grid, const Vec3d& start,
                                      const std::vector<Vec3d>& goals, const AStarParams& params) {
  PathPlanner pl(grid, params);
  return pl.pathCostsFrom(start, goals);
}

}  // namespace map
}  // namespace bubble
