#include "bubble/frontier/frontier_extractor.hpp"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <iterator>
#include <cstring>
#include <limits>

#include "bubble/core/error.hpp"

namespace bubble {
namespace frontier {

namespace {
constexpr int kWordsPublic = map::detail::kChunkCells / 64;
}  // namespace

using map::CellKey;
using map::CellState;

void FrontierParams::validate() const {
  BUBBLE_CHECK_PARAM(!box.isEmpty(), "FrontierParams.box (empty)", box.extent().norm());
  BUBBLE_CHECK_PARAM(box.min.allFinite() && box.max.allFinite(), "FrontierParams.box (not finite)",
                     box.extent().norm());
  BUBBLE_CHECK_PARAM(min_cluster_size >= 1, "FrontierParams.min_cluster_size", min_cluster_size);
  BUBBLE_CHECK_PARAM(std::isfinite(max_cluster_extent_m) && max_cluster_extent_m > 0.0,
                     "FrontierParams.max_cluster_extent_m", max_cluster_extent_m);
  BUBBLE_CHECK_PARAM(component_block_chunks == 0 || component_block_chunks == 1 || component_block_chunks == 2 ||
                         component_block_chunks == 4,
                     "FrontierParams.component_block_chunks (0, 1, 2 or 4)", component_block_chunks);
}

FrontierExtractor::FrontierExtractor(const map::OccupancyGrid& grid, const FrontierParams& params)
    : grid_(grid), params_(params) {
  params_.validate();
  // Cells whose centre lies in the box.
  const double inv = 1.0 / grid.resolution();
  const double lim = static_cast<double>(map::detail::kKeyLimit - 2);
  const auto lo = [&](double v) {
    return static_cast<std::int32_t>(std::max(-lim, std::min(lim, std::ceil(v * inv - 0.5))));
  };
  const auto hi = [&](double v) {
    return static_cast<std::int32_t>(std::max(-lim, std::min(lim, std::floor(v * inv - 0.5))));
  };
  kmin_ = CellKey(lo(params_.box.min.x()), lo(params_.box.min.y()), lo(params_.box.min.z()));
  kmax_ = CellKey(hi(params_.box.max.x()), hi(params_.box.max.y()), hi(params_.box.max.z()));
  block_cells_ = params_.component_block_chunks * map::detail::kChunkDim;
  // Blocks of 1, 2 or 4 chunks: a block column (16, 32 or 64 cells in z) fits
  // one machine word, so components are grown on bit columns.
  const int bc = params_.component_block_chunks;
  block_shift_ = bc == 1 ? 0 : bc == 2 ? 1 : bc == 4 ? 2 : -1;
  box_has_cells_ = kmin_.x <= kmax_.x && kmin_.y <= kmax_.y && kmin_.z <= kmax_.z;
}

bool FrontierExtractor::evalFrontier(const map::OccupancyGrid::Accessor& acc, std::int32_t x, std::int32_t y,
                                     std::int32_t z) const {
  if (!inBox(x, y, z)) return false;
  if (acc.state(x, y, z) != CellState::Free) return false;
  static constexpr int kN[6][3] = {{1, 0, 0}, {-1, 0, 0}, {0, 1, 0}, {0, -1, 0}, {0, 0, 1}, {0, 0, -1}};
  for (const auto& n : kN) {
    const std::int32_t nx = x + n[0], ny = y + n[1], nz = z + n[2];
    if (inBox(nx, ny, nz) && acc.state(nx, ny, nz) == CellState::Unknown) return true;
  }
  return false;
}

bool FrontierExtractor::isFrontierCellInGrid(const CellKey& k) const {
  const map::OccupancyGrid::Accessor acc(grid_);
  return evalFrontier(acc, k.x, k.y, k.z);
}

bool FrontierExtractor::isFrontier(const CellKey& k) const {
  const Mask* m = findMask(map::detail::chunkOfKey(k.x, k.y, k.z));
  if (!m) return false;
  const int li = map::detail::localIndexOfKey(k.x, k.y, k.z);
  return ((*m)[li >> 6] >> (li & 63)) & 1ull;
}

std::vector<CellKey> FrontierExtractor::frontierCells() const {
  std::vector<CellKey> out;
  out.reserve(frontier_count_);
  for (std::size_t i = 0; i < masks_.size(); ++i) {
    std::int32_t cx, cy, cz;
    map::detail::unpackChunk(mask_keys_[i], cx, cy, cz);
    for (int w = 0; w < kWordsPublic; ++w)
      for (std::uint64_t v = masks_[i][w]; v; v &= v - 1) {
        const int li = (w << 6) | __builtin_ctzll(v);
        out.emplace_back(cx * map::detail::kChunkDim + (li >> (2 * map::detail::kChunkBits)),
                         cy * map::detail::kChunkDim + ((li >> map::detail::kChunkBits) & map::detail::kChunkMask),
                         cz * map::detail::kChunkDim + (li & map::detail::kChunkMask));
      }
  }
  std::sort(out.begin(), out.end());
  return out;
}

void FrontierExtractor::clearChangedFlags() {
  for (FrontierCluster& c : clusters_) c.changed = false;
  removed_ids_.clear();
}

std::uint32_t FrontierExtractor::newComponentSlot() {
  if (!free_slots_.empty()) {
    const std::uint32_t s = free_slots_.back();
    free_slots_.pop_back();
    return s;
  }
  components_.emplace_back();
  return static_cast<std::uint32_t>(components_.size() - 1);
}

void FrontierExtractor::markAffected(std::uint32_t comp) {
  Component& c = components_[comp];
  if (!c.affected) {
    c.affected = true;
    affected_.push_back(comp);
  }
}

namespace {
/// localIndex offsets of the 26 neighbours (valid when all lie in the chunk).
struct NeighbourOffsets {
  int off[26];
  int d[26][3];
  NeighbourOffsets() {
    int n = 0;
    for (int dx = -1; dx <= 1; ++dx)
      for (int dy = -1; dy <= 1; ++dy)
        for (int dz = -1; dz <= 1; ++dz) {
          if (dx == 0 && dy == 0 && dz == 0) continue;
          off[n] = dx * (1 << (2 * map::detail::kChunkBits)) + dy * (1 << map::detail::kChunkBits) + dz;
          d[n][0] = dx, d[n][1] = dy, d[n][2] = dz;
          ++n;
        }
  }
};
const NeighbourOffsets kN26;
/// True when all 26 neighbours of k lie in k's chunk (hence in its block).
inline bool chunkInterior(const CellKey& k) {
  const unsigned lx = static_cast<unsigned>(k.x & map::detail::kChunkMask) - 1u;
  const unsigned ly = static_cast<unsigned>(k.y & map::detail::kChunkMask) - 1u;
  const unsigned lz = static_cast<unsigned>(k.z & map::detail::kChunkMask) - 1u;
  constexpr unsigned lim = map::detail::kChunkMask - 2u;  // local 1..14
  return lx <= lim && ly <= lim && lz <= lim;
}
constexpr std::uint64_t kLaneTop = 0x8000800080008000ull;     // z = 15 of each column
constexpr std::uint64_t kLaneBottom = 0x0001000100010001ull;  // z = 0 of each column
constexpr int kWords = map::detail::kChunkCells / 64;
/// Bit count without a libgcc call (the library is built without -mpopcnt);
/// frontier columns hold one or two bits most of the time.
inline int popcount64(std::uint64_t v) {
  if ((v & (v - 1)) == 0) return v != 0;
  v = v - ((v >> 1) & 0x5555555555555555ull);
  v = (v & 0x3333333333333333ull) + ((v >> 2) & 0x3333333333333333ull);
  v = (v + (v >> 4)) & 0x0F0F0F0F0F0F0F0Full;
  return static_cast<int>((v * 0x0101010101010101ull) >> 56);
}
}  // namespace

FrontierExtractor::Mask* FrontierExtractor::storedMask(std::uint64_t packed, bool create) {
  std::uint32_t i = mask_table_.find(packed);
  if (i == map::detail::ChunkTable::kNone) {
    if (!create) return nullptr;
    i = static_cast<std::uint32_t>(masks_.size());
    masks_.pushZero();
    mask_keys_.push_back(packed);
    mask_table_.insert(packed, i);
  }
  return &masks_[i];
}

const FrontierExtractor::Mask* FrontierExtractor::findMask(std::uint64_t packed) const {
  const std::uint32_t i = mask_table_.find(packed);
  return i == map::detail::ChunkTable::kNone ? nullptr : &masks_[i];
}

namespace {
/// In-box cells of one chunk, separably: word w (x = w >> 2, y lanes of
/// group w & 3) holds lane[w & 3] when x lies in [xlo, xhi], else 0.
struct BoxWords {
  int xlo = 0, xhi = -1;
  std::uint64_t lane[4] = {0, 0, 0, 0};
  std::uint64_t word(int w) const {
    const int x = w >> 2;
    return x >= xlo && x <= xhi ? lane[w & 3] : 0;
  }
};
}  // namespace

void FrontierExtractor::computeChunkFrontier(std::int32_t cx, std::int32_t cy, std::int32_t cz, Mask& out,
                                             const map::detail::GridChunk* const* g7) const {
  const map::detail::GridChunk* g = g7[0];
  out.fill(0);
  if (!g) return;
  const std::int32_t kmn[3] = {kmin_.x, kmin_.y, kmin_.z}, kmx[3] = {kmax_.x, kmax_.y, kmax_.z};
  const auto boxWords = [&](std::int32_t x, std::int32_t y, std::int32_t z) {
    BoxWords b;
    const std::int32_t c[3] = {x, y, z};
    int lo[3], hi[3];
    for (int a = 0; a < 3; ++a) {
      const std::int64_t base = static_cast<std::int64_t>(c[a]) * map::detail::kChunkDim;
      lo[a] = static_cast<int>(std::max<std::int64_t>(0, kmn[a] - base));
      hi[a] = static_cast<int>(std::min<std::int64_t>(map::detail::kChunkMask, kmx[a] - base));
      if (lo[a] > hi[a]) return b;  // no cell in the box
    }
    b.xlo = lo[0], b.xhi = hi[0];
    const std::uint64_t zl = ((1ull << (hi[2] - lo[2] + 1)) - 1) << lo[2];
    for (int j = 0; j < 16; ++j)
      if (j >= lo[1] && j <= hi[1]) b.lane[j >> 2] |= zl << (16 * (j & 3));
    return b;
  };
  const BoxWords box = boxWords(cx, cy, cz);
  Mask cand;
  std::uint64_t any = 0;
  for (int w = 0; w < kWords; ++w) any |= cand[w] = g->free_bits[w] & box.word(w);
  if (any == 0) return;
  // Unknown-and-in-box of this chunk, and of the face planes of its 6 face
  // neighbours that the dilation reads (only those words are formed).
  Mask u;
  for (int w = 0; w < kWords; ++w) u[w] = box.word(w) & ~(g->free_bits[w] | g->occ_bits[w]);
  struct Nbr {
    const map::detail::GridChunk* g = nullptr;
    BoxWords box;
  };
  const auto prepare = [&](std::int32_t x, std::int32_t y, std::int32_t z, Nbr& n) {
    // g7: self, x + 1, x - 1, y + 1, y - 1, z + 1, z - 1.
    const int k = x != cx ? (x > cx ? 1 : 2) : y != cy ? (y > cy ? 3 : 4) : (z > cz ? 5 : 6);
    n.g = g7[k];
    n.box = boxWords(x, y, z);
  };
  const auto unknownWord = [](const Nbr& n, int w) {
    const std::uint64_t b = n.box.word(w);
    return n.g ? b & ~(n.g->free_bits[w] | n.g->occ_bits[w]) : b;
  };
  Nbr nb, nzp, nzm;
  std::uint64_t xp[4], xm[4], yp[16], ym[16];
  prepare(cx + 1, cy, cz, nb);
  for (int j = 0; j < 4; ++j) xp[j] = unknownWord(nb, j);  // its x = 0 plane
  prepare(cx - 1, cy, cz, nb);
  for (int j = 0; j < 4; ++j) xm[j] = unknownWord(nb, ((kWords / 4 - 1) << 2) | j);  // its x = 15 plane
  prepare(cx, cy + 1, cz, nb);
  for (int x = 0; x < 16; ++x) yp[x] = unknownWord(nb, x << 2);  // y = 0 lanes
  prepare(cx, cy - 1, cz, nb);
  for (int x = 0; x < 16; ++x) ym[x] = unknownWord(nb, (x << 2) | 3);  // y = 15 lanes
  // The z neighbours' face words only where this chunk has candidates.
  prepare(cx, cy, cz + 1, nzp);
  prepare(cx, cy, cz - 1, nzm);
  for (int w = 0; w < kWords; ++w) {
    if (cand[w] == 0) continue;
    const int x = w >> 2, yg = w & 3;
    const std::uint64_t zp = unknownWord(nzp, w) & kLaneBottom, zm = unknownWord(nzm, w) & kLaneTop;
    // Bit of cell c in each term = unknown at c + e (one per face direction).
    const std::uint64_t n_zp = ((u[w] >> 1) & ~kLaneTop) | (zp << 15);
    const std::uint64_t n_zm = ((u[w] << 1) & ~kLaneBottom) | (zm >> 15);
    const std::uint64_t nxt = yg < 3 ? u[w + 1] : yp[x];
    const std::uint64_t prv = yg > 0 ? u[w - 1] : ym[x];
    const std::uint64_t n_yp = (u[w] >> 16) | ((nxt & 0xFFFFull) << 48);
    const std::uint64_t n_ym = (u[w] << 16) | (prv >> 48);
    const std::uint64_t n_xp = x < map::detail::kChunkMask ? u[w + 4] : xp[yg];
    const std::uint64_t n_xm = x > 0 ? u[w - 4] : xm[yg];
    out[w] = cand[w] & (n_zp | n_zm | n_yp | n_ym | n_xp | n_xm);
  }
}

void FrontierExtractor::update(const map::MapChange& change) {
  timings_.clear();
  if (change.changed_cells.empty() || !box_has_cells_) return;
  Stopwatch sw;
  std::vector<CellKey> seeds;
  affected_.clear();

  // Chunks to re-examine: those with a changed cell and their face
  // neighbours (a cell's frontier status depends on its 6-neighbours only).
  std::vector<std::uint64_t>& dirty = dirty_;
  dirty.clear();
  // Only chunks that hold cells of the box are kept (the others have no
  // frontier): a scan's rays change as many chunks above and below the
  // box as in it, so the list to dedupe and sort is much shorter.
  const std::int32_t ckmin[3] = {kmin_.x >> map::detail::kChunkBits, kmin_.y >> map::detail::kChunkBits,
                                 kmin_.z >> map::detail::kChunkBits};
  const std::int32_t ckmax[3] = {kmax_.x >> map::detail::kChunkBits, kmax_.y >> map::detail::kChunkBits,
                                 kmax_.z >> map::detail::kChunkBits};
  const auto addIfInBox = [&](std::int32_t cx, std::int32_t cy, std::int32_t cz) {
    if (cx < ckmin[0] || cx > ckmax[0] || cy < ckmin[1] || cy > ckmax[1] || cz < ckmin[2] || cz > ckmax[2]) return;
    dirty.push_back(map::detail::packChunk(cx, cy, cz));
  };
  const auto addWithNeighbours = [&](std::uint64_t packed) {
    std::int32_t cx, cy, cz;
    map::detail::unpackChunk(packed, cx, cy, cz);
    // The box in chunks grown by one: no face neighbour of a chunk outside it is in the box.
    if (cx < ckmin[0] - 1 || cx > ckmax[0] + 1 || cy < ckmin[1] - 1 || cy > ckmax[1] + 1 || cz < ckmin[2] - 1 ||
        cz > ckmax[2] + 1)
      return;
    addIfInBox(cx, cy, cz);
    addIfInBox(cx + 1, cy, cz);
    addIfInBox(cx - 1, cy, cz);
    addIfInBox(cx, cy + 1, cz);
    addIfInBox(cx, cy - 1, cz);
    addIfInBox(cx, cy, cz + 1);
    addIfInBox(cx, cy, cz - 1);
  };
  if (!change.changed_chunks.empty()) {
    for (const std::uint64_t c : change.changed_chunks) addWithNeighbours(c);
  } else {  // hand-made MapChange: derive the chunks from the cells
    std::uint64_t last = ~0ull;
    for (const CellKey& k : change.changed_cells) {
      const std::uint64_t c = map::detail::chunkOfKey(k.x, k.y, k.z);
      if (c != last) addWithNeighbours(c);
      last = c;
    }
  }
  dedupe(dirty);  // the detection result does not depend on the order
  // ... but its speed does: in packed (x, y, z) order a chunk's z and y
  // neighbours, whose state words the detection reads, were read for the
  // chunks just before it (still in cache), instead of ~10 cold cache lines
  // per face in the scan's first-change order.
  std::sort(dirty.begin(), dirty.end());

  // Two passes: first every in-box dirty chunk's grid chunks (itself and
  // its 6 face neighbours) and stored-mask index are looked up (short,
  // independent hash lookups: their cache misses overlap), then the
  // detection runs with the next chunk's state words and mask prefetched
  // (they are cold: a chunk's state bits lie on their own page, and the
  // lookups and loads of one chunk used to wait for each other).
  std::vector<DirtyChunk>& dcs = dirty_chunks_;
  dcs.clear();
  for (const std::uint64_t packed : dirty) {
    DirtyChunk d;
    map::detail::unpackChunk(packed, d.cx, d.cy, d.cz);
    if (d.cx < ckmin[0] || d.cx > ckmax[0] || d.cy < ckmin[1] || d.cy > ckmax[1] || d.cz < ckmin[2] ||
        d.cz > ckmax[2])
      continue;
    d.packed = packed;
    d.g[0] = grid_.findChunkPacked(packed);
    if (d.g[0]) {
      d.g[1] = grid_.findChunkPacked(map::detail::packChunk(d.cx + 1, d.cy, d.cz));
      d.g[2] = grid_.findChunkPacked(map::detail::packChunk(d.cx - 1, d.cy, d.cz));
      d.g[3] = grid_.findChunkPacked(map::detail::packChunk(d.cx, d.cy + 1, d.cz));
      d.g[4] = grid_.findChunkPacked(map::detail::packChunk(d.cx, d.cy - 1, d.cz));
      d.g[5] = grid_.findChunkPacked(map::detail::packChunk(d.cx, d.cy, d.cz + 1));
      d.g[6] = grid_.findChunkPacked(map::detail::packChunk(d.cx, d.cy, d.cz - 1));
    } else {
      for (int k = 1; k < 7; ++k) d.g[k] = nullptr;  // not read: no chunk, no frontier
    }
    d.mask = mask_table_.find(packed);
    dcs.push_back(d);
  }
  const auto prefetchChunk = [&](const DirtyChunk& d) {
    constexpr int kLine = 64 / static_cast<int>(sizeof(std::uint64_t));  // words per cache line
    if (d.mask != map::detail::ChunkTable::kNone)
      for (int l = 0; l < kWords; l += kLine) __builtin_prefetch(&masks_[d.mask][l]);
    if (!d.g[0]) return;
    for (int k = 0; k < 7; ++k) {
      const map::detail::GridChunk* g = d.g[k];
      if (!g) continue;
      // x neighbours: only their face plane's line is read.
      const int l0 = k == 2 ? kWords - kLine : 0, l1 = k == 1 ? kLine : k == 2 ? kWords : kWords;
      for (int l = l0; l < l1; l += kLine) {
        __builtin_prefetch(&g->free_bits[l]);
        __builtin_prefetch(&g->occ_bits[l]);
      }
    }
  };
  // Prefetch distance in chunks: a chunk's detection is short next to the
  // latency of its ~30 cold state lines, so one chunk ahead left most of
  // the latency exposed.
  constexpr std::size_t kAhead = 3;
  for (std::size_t di = 1; di < kAhead && di < dcs.size(); ++di) prefetchChunk(dcs[di]);
  Mask fresh;
  dirty_blocks_.clear();
  changed_masks_.clear();
  for (std::size_t di = 0; di < dcs.size(); ++di) {
    if (di + kAhead < dcs.size()) prefetchChunk(dcs[di + kAhead]);
    const DirtyChunk& d = dcs[di];
    const std::uint64_t packed = d.packed;
    const std::int32_t cx = d.cx, cy = d.cy, cz = d.cz;
    computeChunkFrontier(cx, cy, cz, fresh, d.g);
    Mask* old = d.mask == map::detail::ChunkTable::kNone ? nullptr : &masks_[d.mask];
    std::uint64_t any = 0;
    for (const std::uint64_t w : fresh) any |= w;
    if (!old) {
      if (any == 0) continue;
      old = storedMask(packed, true);
    }
    if (block_shift_ >= 0) {
      // Column path: only the masks and the count here; components are
      // regrown per block from the masks below.
      bool changed = false;
      for (int w = 0; w < kWords; ++w) {
        if ((*old)[w] == fresh[w]) continue;
        frontier_count_ += static_cast<std::size_t>(popcount64(fresh[w]));
        frontier_count_ -= static_cast<std::size_t>(popcount64((*old)[w]));
        (*old)[w] = fresh[w];
        changed = true;
      }
      if (changed) {
        dirty_blocks_.push_back(map::detail::packChunk(cx >> block_shift_, cy >> block_shift_, cz >> block_shift_));
        changed_masks_.push_back(packed);
      }
      continue;
    }
    const std::int32_t bx = cx * map::detail::kChunkDim, by = cy * map::detail::kChunkDim,
                       bz = cz * map::detail::kChunkDim;
    for (int w = 0; w < kWords; ++w) {
      std::uint64_t diff = (*old)[w] ^ fresh[w];
      if (diff == 0) continue;
      const std::uint64_t added = diff & fresh[w];
      (*old)[w] = fresh[w];
      while (diff) {
        const int b = __builtin_ctzll(diff);
        diff &= diff - 1;
        const int li = (w << 6) | b;
        const CellKey k(bx + (li >> (2 * map::detail::kChunkBits)),
                        by + ((li >> map::detail::kChunkBits) & map::detail::kChunkMask),
                        bz + (li & map::detail::kChunkMask));
        std::uint32_t& slot = comp_of_.at(k.x, k.y, k.z);
        if (!(added >> b & 1ull)) {  // no longer a frontier cell
          if (slot != kPending && slot != kNone) markAffected(slot);
          slot = kNone;
          --frontier_count_;
          continue;
        }
        slot = kPending;
        ++frontier_count_;
        seeds.push_back(k);
        // A new frontier cell merges every component it touches.
        if (chunkInterior(k)) {
          const std::uint32_t* base = comp_of_.chunkData(k.x, k.y, k.z) + li;
          for (int j = 0; j < 26; ++j) {
            const std::uint32_t c = base[kN26.off[j]];
            if (c != kNone && c != kPending) markAffected(c);
          }
        } else {
          for (int j = 0; j < 26; ++j) {
            const std::int32_t nx = k.x + kN26.d[j][0], ny = k.y + kN26.d[j][1], nz = k.z + kN26.d[j][2];
            if (!sameBlock(k, nx, ny, nz)) continue;  // never joined
            const std::uint32_t c = comp_of_.get(nx, ny, nz);
            if (c != kNone && c != kPending) markAffected(c);
          }
        }
      }
    }
  }

  if (block_shift_ >= 0) {
    timings_.add("frontier/detect", sw.elapsedSeconds());
    sw.restart();
    dedupe(dirty_blocks_);
    std::sort(dirty_blocks_.begin(), dirty_blocks_.end());  // deterministic cluster order
    std::vector<std::uint64_t> dead_ids;
    // New clusters wait in staged_ until the dead ones are dropped: clusters_
    // is then compacted once and the new ones appended, instead of growing
    // it first (a reallocation that moves every cluster) and compacting it
    // after.
    staging_ = true;
    if (staged_.capacity() < 1024) staged_.reserve(1024);
    pending_emit_.clear();
    for (const std::uint64_t b : dirty_blocks_) clusterBlock(b, dead_ids);
    emitPending();
    std::sort(changed_masks_.begin(), changed_masks_.end());
    resolveSmallPieces(dirty_blocks_, true, dead_ids);
    staging_ = false;
    dropClusters(dead_ids);
    timings_.add("frontier/cluster", sw.elapsedSeconds());
    return;
  }
  // Affected components dissolve: their remaining cells become seeds again.
  if (!affected_.empty()) {
    std::vector<std::uint64_t> dead_ids;
    for (const std::uint32_t ci : affected_) {
      Component& c = components_[ci];
      for (const CellKey& k : c.cells) {
        std::uint32_t& slot = comp_of_.at(k.x, k.y, k.z);
        if (slot == ci) {
          slot = kPending;
          seeds.push_back(k);
        }
      }
      dead_ids.insert(dead_ids.end(), c.cluster_ids.begin(), c.cluster_ids.end());
      c = Component();
      free_slots_.push_back(ci);
    }
    dropClusters(dead_ids);
  }
  timings_.add("frontier/detect", sw.elapsedSeconds());
  sw.restart();
  rebuildFrom(seeds);
  timings_.add("frontier/cluster", sw.elapsedSeconds());
}

void FrontierExtractor::dedupe(std::vector<std::uint64_t>& v) {
  // Open addressing on packed chunk keys (never ~0): keeps the first
  // occurrence of each value, in order; no sort of the ~10^4 entries.
  std::size_t cap = 64;
  while (cap < 2 * v.size()) cap <<= 1;
  dedupe_table_.assign(cap, ~0ull);
  const std::size_t mask = cap - 1;
  int shift = 64;
  for (std::size_t c = cap; c > 1; c >>= 1) --shift;
  std::size_t out = 0;
  for (std::size_t i = 0; i < v.size(); ++i) {
    const std::uint64_t key = v[i];
    std::size_t h = static_cast<std::size_t>((key * 0x9E3779B97F4A7C15ull) >> shift) & mask;
    bool seen = false;
    while (dedupe_table_[h] != ~0ull) {
      if (dedupe_table_[h] == key) {
        seen = true;
        break;
      }
      h = (h + 1) & mask;
    }
    if (seen) continue;
    dedupe_table_[h] = key;
    v[out++] = key;
  }
  v.resize(out);
}

void FrontierExtractor::dropClusters(std::vector<std::uint64_t>& dead_ids) {
  if (!dead_ids.empty()) {
    std::sort(dead_ids.begin(), dead_ids.end());
    removed_ids_.insert(removed_ids_.end(), dead_ids.begin(), dead_ids.end());
    // clusters_ and dead_ids are both sorted by id: one merge pass from the
    // first dead cluster on (kept clusters move forward, in order).
    const auto first = std::lower_bound(clusters_.begin(), clusters_.end(), dead_ids.front(),
                                        [](const FrontierCluster& c, std::uint64_t v) { return c.id < v; });
    std::size_t w = static_cast<std::size_t>(first - clusters_.begin()), d = 0;
    for (std::size_t r = w; r < clusters_.size(); ++r) {
      const std::uint64_t id = clusters_[r].id;
      while (d < dead_ids.size() && dead_ids[d] < id) ++d;
      if (d < dead_ids.size() && dead_ids[d] == id) continue;
      if (w != r) clusters_[w] = std::move(clusters_[r]);
      ++w;
    }
    clusters_.erase(clusters_.begin() + static_cast<std::ptrdiff_t>(w), clusters_.end());
  }
  if (!staged_.empty()) {
    // Staged clusters have larger ids than every cluster in clusters_, so
    // appending them keeps clusters_ sorted by id.
    // Geometric growth: an exact reserve would move every cluster whenever
    // the count grows.
    const std::size_t need = clusters_.size() + staged_.size();
    if (clusters_.capacity() < need) clusters_.reserve(std::max(need, 2 * clusters_.capacity()));
    for (FrontierCluster& c : staged_)
      if (!std::binary_search(dead_ids.begin(), dead_ids.end(), c.id)) clusters_.push_back(std::move(c));
    staged_.clear();
  }
}

void FrontierExtractor::recomputeAll() {
  timings_.clear();
  Stopwatch sw;
  for (FrontierCluster& c : clusters_) {
    removed_ids_.push_back(c.id);
    poolStorage(c);  // keep the storage for the clusters about to be emitted (as update does)
  }
  clusters_.clear();
  components_.clear();
  free_slots_.clear();
  comp_of_.clear();
  mask_table_.clear();
  masks_.clear();
  mask_keys_.clear();
  block_comps_.clear();
  frontier_count_ = 0;
  std::vector<CellKey> seeds;
  if (box_has_cells_) {
    const map::OccupancyGrid::Accessor acc(grid_);
    const double r = grid_.resolution();
    const Aabb cells_box(Vec3d((kmin_.x + 0.5) * r, (kmin_.y + 0.5) * r, (kmin_.z + 0.5) * r),
                         Vec3d((kmax_.x + 0.5) * r, (kmax_.y + 0.5) * r, (kmax_.z + 0.5) * r));
    grid_.forEachCellInBox(cells_box, [&](const CellKey& k, CellState s) {
      if (s != CellState::Free || !evalFrontier(acc, k.x, k.y, k.z)) return;
      ++frontier_count_;
      if (block_shift_ < 0) {
        comp_of_.at(k.x, k.y, k.z) = kPending;
        seeds.push_back(k);
      }
      const int li = map::detail::localIndexOfKey(k.x, k.y, k.z);
      (*storedMask(map::detail::chunkOfKey(k.x, k.y, k.z), true))[li >> 6] |= 1ull << (li & 63);
    });
  }
  timings_.add("frontier/detect", sw.elapsedSeconds());
  sw.restart();
  if (block_shift_ >= 0) {
    dirty_blocks_.clear();
    for (const std::uint64_t c : mask_keys_) {
      std::int32_t cx, cy, cz;
      map::detail::unpackChunk(c, cx, cy, cz);
      dirty_blocks_.push_back(map::detail::packChunk(cx >> block_shift_, cy >> block_shift_, cz >> block_shift_));
    }
    std::sort(dirty_blocks_.begin(), dirty_blocks_.end());
    dirty_blocks_.erase(std::unique(dirty_blocks_.begin(), dirty_blocks_.end()), dirty_blocks_.end());
    std::vector<std::uint64_t> dead_ids;
    pending_emit_.clear();
    for (const std::uint64_t b : dirty_blocks_) clusterBlock(b, dead_ids);
    emitPending();
    resolveSmallPieces(dirty_blocks_, false, dead_ids);
  } else {
    rebuildFrom(seeds);
  }
  timings_.add("frontier/cluster", sw.elapsedSeconds());
}

void FrontierExtractor::sortKeys(std::vector<CellKey>& keys) {
  // All keys lie in the box: packed as 21-bit offsets from its minimum corner,
  // one integer compare orders them like CellKey::operator< (x, y, z).
  constexpr std::int64_t kSpan = std::int64_t{1} << 21;
  if (static_cast<std::int64_t>(kmax_.x) - kmin_.x >= kSpan || static_cast<std::int64_t>(kmax_.y) - kmin_.y >= kSpan ||
      static_cast<std::int64_t>(kmax_.z) - kmin_.z >= kSpan || keys.size() < 64) {
    std::sort(keys.begin(), keys.end());
    return;
  }
  std::vector<std::uint64_t>& packed = sort_scratch_;
  packed.resize(keys.size());
  for (std::size_t i = 0; i < keys.size(); ++i)
    packed[i] = (static_cast<std::uint64_t>(keys[i].x - kmin_.x) << 42) |
                (static_cast<std::uint64_t>(keys[i].y - kmin_.y) << 21) |
                static_cast<std::uint64_t>(keys[i].z - kmin_.z);
  std::sort(packed.begin(), packed.end());
  constexpr std::uint64_t m = (std::uint64_t{1} << 21) - 1;
  for (std::size_t i = 0; i < keys.size(); ++i)
    keys[i] = CellKey(kmin_.x + static_cast<std::int32_t>(packed[i] >> 42),
                      kmin_.y + static_cast<std::int32_t>((packed[i] >> 21) & m),
                      kmin_.z + static_cast<std::int32_t>(packed[i] & m));
}

void FrontierExtractor::rebuildFrom(std::vector<CellKey>& seeds) {
  // Deterministic: components are grown from seeds in key order, and each
  // component's cells are sorted before PCA, so the result does not depend on
  // the order in which the scan reported its cells.
  sortKeys(seeds);
  std::vector<CellKey> stack;
  for (const CellKey& s : seeds) {
    std::uint32_t& s_slot = comp_of_.at(s.x, s.y, s.z);
    if (s_slot != kPending) continue;
    const std::uint32_t ci = newComponentSlot();
    s_slot = ci;
    std::vector<CellKey> cells;
    stack.clear();
    stack.push_back(s);
    while (!stack.empty()) {
      const CellKey k = stack.back();
      stack.pop_back();
      cells.push_back(k);
      if (chunkInterior(k) && k.x > kmin_.x && k.x < kmax_.x && k.y > kmin_.y && k.y < kmax_.y &&
          k.z > kmin_.z && k.z < kmax_.z) {
        // Fast path: all 26 neighbours in this chunk (so in the block) and box.
        std::uint32_t* base = comp_of_.chunkData(k.x, k.y, k.z) + map::detail::localIndexOfKey(k.x, k.y, k.z);
        for (int j = 0; j < 26; ++j) {
          std::uint32_t& slot = base[kN26.off[j]];
          if (slot == kPending) {
            slot = ci;
            stack.emplace_back(k.x + kN26.d[j][0], k.y + kN26.d[j][1], k.z + kN26.d[j][2]);
          }
        }
        continue;
      }
      for (int j = 0; j < 26; ++j) {
        const CellKey n(k.x + kN26.d[j][0], k.y + kN26.d[j][1], k.z + kN26.d[j][2]);
        if (!inBox(n.x, n.y, n.z) || !sameBlock(s, n.x, n.y, n.z)) continue;
        std::uint32_t* slot = const_cast<std::uint32_t*>(comp_of_.find(n.x, n.y, n.z));
        if (slot && *slot == kPending) {
          *slot = ci;
          stack.push_back(n);
        }
      }
    }
    sortKeys(cells);
    Component& comp = components_[ci];
    comp.alive = true;
    comp.affected = false;
    comp.cells = std::move(cells);
    comp.cluster_ids.clear();
    if (comp.cells.size() >= params_.min_cluster_size) {
      split_keys_.assign(comp.cells.begin(), comp.cells.end());
      emitClusters(split_keys_, comp.cluster_ids);
    }
  }
}

namespace {
/// Moments of a cell set, coordinates relative to a reference cell, in
/// doubles: integer sums stay exact below 2^53 (a block's offsets are < 64,
/// so a block component's sums are < 2^31), and doubles keep the partition
/// loop's accumulators in vector registers. Plus the set's key bounds.
struct Moments {
  double n = 0, s[3] = {0, 0, 0}, ss[6] = {0, 0, 0, 0, 0, 0};  // xx xy xz yy yz zz
  std::int32_t lo[3] = {std::numeric_limits<std::int32_t>::max(), std::numeric_limits<std::int32_t>::max(),
                        std::numeric_limits<std::int32_t>::max()};
  std::int32_t hi[3] = {std::numeric_limits<std::int32_t>::min(), std::numeric_limits<std::int32_t>::min(),
                        std::numeric_limits<std::int32_t>::min()};
  /// Sums of (this - o); bounds are not subtracted (set by the caller).
  Moments minus(const Moments& o) const {
    Moments m;
    m.n = n - o.n;
    for (int i = 0; i < 3; ++i) m.s[i] = s[i] - o.s[i];
    for (int i = 0; i < 6; ++i) m.ss[i] = ss[i] - o.ss[i];
    return m;
  }
};
/// Accumulators of Moments in locals (so they live in registers).
struct MomentSums {
  double n = 0, sx = 0, sy = 0, sz = 0, xx = 0, xy = 0, xz = 0, yy = 0, yz = 0, zz = 0;
  void add(double x, double y, double z) {
    n += 1.0, sx += x, sy += y, sz += z;
    xx += x * x, xy += x * y, xz += x * z, yy += y * y, yz += y * z, zz += z * z;
  }
  void store(Moments& m) const {
    m.n = n, m.s[0] = sx, m.s[1] = sy, m.s[2] = sz;
    m.ss[0] = xx, m.ss[1] = xy, m.ss[2] = xz, m.ss[3] = yy, m.ss[4] = yz, m.ss[5] = zz;
  }
};
/// Mean and first principal axis of a part's moments, the axis with a
/// canonical sign (largest component positive, so equal inputs split
/// identically); UnitX for a single cell. Returns the variance of the cells'
/// projections on the axis [cells^2]. Closed-form 3x3 solver: much cheaper
/// than the iterative one, and a scan emits ~10^3 parts; its accuracy only
/// moves the cut plane.
double principalAxis(const Moments& m, Vec3d& mean, Vec3d& axis) {
  const double inv_n = 1.0 / m.n;
  mean = Vec3d(m.s[0] * inv_n, m.s[1] * inv_n, m.s[2] * inv_n);
  axis = Vec3d::UnitX();
  if (m.n < 1.5) return 0.0;
  Eigen::Matrix3d cov;
  cov(0, 0) = m.ss[0] * inv_n - mean.x() * mean.x();
  cov(0, 1) = cov(1, 0) = m.ss[1] * inv_n - mean.x() * mean.y();
  cov(0, 2) = cov(2, 0) = m.ss[2] * inv_n - mean.x() * mean.z();
  cov(1, 1) = m.ss[3] * inv_n - mean.y() * mean.y();
  cov(1, 2) = cov(2, 1) = m.ss[4] * inv_n - mean.y() * mean.z();
  cov(2, 2) = m.ss[5] * inv_n - mean.z() * mean.z();
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es;
  es.computeDirect(cov);
  axis = es.eigenvectors().col(2);  // eigenvalues ascending
  if (!axis.allFinite() || axis.squaredNorm() < 0.5) axis = Vec3d::UnitX();
  axis.normalize();
  int big = 0;
  for (int i = 1; i < 3; ++i)
    if (std::abs(axis[i]) > std::abs(axis[big])) big = i;
  if (axis[big] < 0) axis = -axis;
  return axis.dot(cov * axis);
}
}  // namespace

void FrontierExtractor::retireClusters(const std::vector<std::uint64_t>& ids, std::vector<std::uint64_t>& dead_ids) {
  // clusters_ is sorted by id (new clusters get larger ids and are appended).
  for (const std::uint64_t id : ids) {
    dead_ids.push_back(id);
    const auto it = std::lower_bound(clusters_.begin(), clusters_.end(), id,
                                     [](const FrontierCluster& c, std::uint64_t v) { return c.id < v; });
    if (it == clusters_.end() || it->id != id) continue;
    // Keep the storage: the next cluster of similar size reuses it instead
    // of a fresh allocation (a scan re-emits ~2e5 cells, see docs/frontier.md).
    poolStorage(*it);
  }
}

void FrontierExtractor::emitClusters(std::vector<CellKey>& a, std::vector<std::uint64_t>& ids) {
  // FUEL's splitLargeFrontiers in 3-D: cut by the plane through the centroid
  // normal to the first principal axis while the extent along that axis
  // exceeds max_cluster_extent_m. One pass per level and cell: the pass
  // projects the cells of a part, measures the extent and, speculatively,
  // partitions them into the other of two buffers (side "a" forward from the
  // part's start, side "b" backward from its end, so "b" lies reversed) with
  // the moments and key bounds of both halves (b's moments are the
  // difference). If the extent is within the limit the part stays where it
  // was (the written copy is ignored). Every part is thus a sorted range,
  // read forward or backward. A part whose bounding box, projected on the
  // axis, is within the limit cannot be cut and skips the pass.
  if (a.empty()) return;
  const double r = grid_.resolution();
  const CellKey ref = a.front();
  std::vector<CellKey>& tmp = split_tmp_;
  if (tmp.size() < a.size()) tmp.resize(a.size());
  CellKey* const buf[2] = {a.data(), tmp.data()};
  Moments all;
  {
    MomentSums ms;
    std::int32_t ylo = all.lo[1], yhi = all.hi[1], zlo = all.lo[2], zhi = all.hi[2];
    for (const CellKey& k : a) {
      ms.add(k.x - ref.x, k.y - ref.y, k.z - ref.z);
      ylo = std::min(ylo, k.y), yhi = std::max(yhi, k.y);
      zlo = std::min(zlo, k.z), zhi = std::max(zhi, k.z);
    }
    ms.store(all);
    all.lo[0] = a.front().x, all.hi[0] = a.back().x;  // sorted by x first
    all.lo[1] = ylo, all.hi[1] = yhi, all.lo[2] = zlo, all.hi[2] = zhi;
  }
  struct Part {
    std::size_t begin, end;
    int buf;   // which buffer holds it
    bool rev;  // stored in descending order
    Moments m;
  };
  std::vector<Part> work;
  work.push_back(Part{0, a.size(), 0, false, all});
  // Box bound with a relative margin, so rounding in the projections can
  // never give an uncut part an extent above the limit.
  const double safe_cells = params_.max_cluster_extent_m / r * (1.0 - 1e-9);
  while (!work.empty()) {
    const Part part = work.back();
    work.pop_back();
    const std::size_t n = part.end - part.begin;
    Vec3d mean, axis;
    principalAxis(part.m, mean, axis);
    // Projection of cell k: (k - ref - mean) . axis = k' . axis - c0.
    const double c0 = mean.dot(axis);
    const double box_proj = std::abs(axis.x()) * (part.m.hi[0] - part.m.lo[0]) +
                            std::abs(axis.y()) * (part.m.hi[1] - part.m.lo[1]) +
                            std::abs(axis.z()) * (part.m.hi[2] - part.m.lo[2]);
    const CellKey* src = buf[part.buf] + part.begin;
    const std::ptrdiff_t step = part.rev ? -1 : 1;
    if (part.rev) src = buf[part.buf] + part.end - 1;
    double spec_pmin = 0.0, spec_pmax = 0.0;  // extent from a speculative pass
    bool have_extent = false;
    if (n > 1 && box_proj >= safe_cells) {
      CellKey* dst = buf[1 - part.buf];
      std::size_t wa = part.begin, wb = part.end;
      double pmin = std::numeric_limits<double>::infinity(), pmax = -pmin;
      const double ax = axis.x(), ay = axis.y(), az = axis.z();
      // Lean loop (project, extent, partition); the halves' moments and
      // bounds are summed afterwards, only when the part is cut, in two
      // branch-free reductions (fewer live values: no register spills).
      const CellKey* s = src;
      for (std::size_t i = 0; i < n; ++i, s += step) {
        const CellKey k = *s;
        const double p = (k.x - ref.x) * ax + (k.y - ref.y) * ay + (k.z - ref.z) * az - c0;
        pmin = std::min(pmin, p);
        pmax = std::max(pmax, p);
        if (p < 0.0)
          dst[wa++] = k;
        else
          dst[--wb] = k;
      }
      if ((pmax - pmin) * r > params_.max_cluster_extent_m && wa > part.begin && wb < part.end) {
        MomentSums ma;
        std::int32_t ylo = std::numeric_limits<std::int32_t>::max(), yhi = std::numeric_limits<std::int32_t>::min();
        std::int32_t zlo = ylo, zhi = yhi;
        for (std::size_t i = part.begin; i < wa; ++i) {
          const CellKey k = dst[i];
          ma.add(k.x - ref.x, k.y - ref.y, k.z - ref.z);
          ylo = std::min(ylo, k.y), yhi = std::max(yhi, k.y);
          zlo = std::min(zlo, k.z), zhi = std::max(zhi, k.z);
        }
        Moments mA;
        ma.store(mA);
        Moments rest = part.m.minus(mA);
        // Side a lies forward in [begin, wa), side b backward in [wb, end).
        mA.lo[0] = dst[part.begin].x, mA.hi[0] = dst[wa - 1].x;
        mA.lo[1] = ylo, mA.hi[1] = yhi, mA.lo[2] = zlo, mA.hi[2] = zhi;
        ylo = std::numeric_limits<std::int32_t>::max(), yhi = std::numeric_limits<std::int32_t>::min();
        zlo = ylo, zhi = yhi;
        for (std::size_t i = wb; i < part.end; ++i) {
          const CellKey k = dst[i];
          ylo = std::min(ylo, k.y), yhi = std::max(yhi, k.y);
          zlo = std::min(zlo, k.z), zhi = std::max(zhi, k.z);
        }
        rest.lo[0] = dst[part.end - 1].x, rest.hi[0] = dst[wb].x;
        rest.lo[1] = ylo, rest.hi[1] = yhi, rest.lo[2] = zlo, rest.hi[2] = zhi;
        const Moments& ma_m = mA;
        // Push b first so a (lower side) is emitted first: deterministic order.
        work.push_back(Part{wb, part.end, 1 - part.buf, true, rest});
        work.push_back(Part{part.begin, wa, 1 - part.buf, false, ma_m});
        continue;
      }
      // Within the limit (or, which cannot happen for n > 1 distinct cells,
      // all on one side): a cluster, read from where it was.
      spec_pmin = pmin, spec_pmax = pmax, have_extent = true;
    }
    // Output pass: keys and the extent along the axis in one sweep,
    // into storage recycled from retired clusters when there is some.
    FrontierCluster fc = takePooledCluster(n);
    fc.keys.clear();
    if (part.rev) {
      const std::reverse_iterator<const CellKey*> rb(buf[part.buf] + part.end), re(buf[part.buf] + part.begin);
      fc.keys.assign(rb, re);
    } else {
      fc.keys.assign(buf[part.buf] + part.begin, buf[part.buf] + part.end);
    }
    fc.resolution_m = r;
    const CellKey* kd = fc.keys.data();
    double pmin = spec_pmin, pmax = spec_pmax;
    if (!have_extent) {
      pmin = std::numeric_limits<double>::infinity(), pmax = -pmin;
      const double ax = axis.x(), ay = axis.y(), az = axis.z();
      for (std::size_t i = 0; i < n; ++i) {
        const CellKey k = kd[i];
        const double p = (k.x - ref.x) * ax + (k.y - ref.y) * ay + (k.z - ref.z) * az - c0;
        pmin = std::min(pmin, p);
        pmax = std::max(pmax, p);
      }
    }
    const std::int32_t* lo = part.m.lo;
    const std::int32_t* hi = part.m.hi;
    fc.bbox = Aabb(Vec3d(lo[0] * r, lo[1] * r, lo[2] * r), Vec3d((hi[0] + 1) * r, (hi[1] + 1) * r, (hi[2] + 1) * r));
    fc.centroid = (Vec3d(ref.x, ref.y, ref.z) + mean + Vec3d::Constant(0.5)) * r;
    fc.principal_axis = axis;
    fc.extent_m = (pmax - pmin) * r;
    fc.id = next_id_++;
    fc.changed = true;
    ids.push_back(fc.id);
    clusters_.push_back(std::move(fc));
  }
}

namespace {
inline int floorLog2(std::size_t v) { return v == 0 ? 0 : 63 - __builtin_clzll(static_cast<unsigned long long>(v)); }
}  // namespace

void FrontierExtractor::poolStorage(FrontierCluster& c) {
  // Contents are kept (no clear): see PooledStorage.
  const std::size_t n = c.keys.capacity();
  if (n == 0 || pool_count_ >= 4096) return;
  const int cls = std::min(kPoolClasses - 1, floorLog2(n));
  pool_[cls].push_back(PooledStorage{std::move(c.keys)});
  ++pool_count_;
}

FrontierCluster FrontierExtractor::takePooledCluster(std::size_t n) {
  // Best fit: the smallest pooled vector that holds n elements, from class
  // floor(log2 n) up (a scan of one class, ~10^2 vectors). Taking the
  // smallest that fits keeps the large vectors for the large clusters: with
  // "any vector of the next class" about half of the emitted cells went into
  // fresh memory (cold, slow to write) while small vectors piled up unused.
  FrontierCluster fc;
  if (pool_count_ == 0) return fc;
  for (int cls = std::min(kPoolClasses - 1, floorLog2(n)); cls < kPoolClasses; ++cls) {
    std::vector<PooledStorage>& v = pool_[cls];
    std::size_t best = v.size(), best_cap = ~std::size_t{0};
    for (std::size_t i = 0; i < v.size(); ++i) {
      const std::size_t c = v[i].keys.capacity();
      if (c >= n && c < best_cap) best = i, best_cap = c;
    }
    if (best == v.size()) continue;
    fc.keys = std::move(v[best].keys);
    v[best] = std::move(v.back());
    v.pop_back();
    --pool_count_;
    return fc;
  }
  return fc;
}

namespace {
/// Count, sum and sum of squares of the bit positions of each byte value at
/// each byte position k of a word (bit positions 8k..8k+7), packed in one
/// word per entry: count in bits 0-15, sum in 16-31, sum of squares in
/// 32-63. A column word's totals are the packed sum of its bytes' entries:
/// no field overflows (at most 64 bits: count <= 64, sum <= 2016, sum of
/// squares <= 85344), so the three sums take one load and one add per byte.
struct ByteSums {
  std::uint64_t e[8][256];
  ByteSums() {
    for (int k = 0; k < 8; ++k)
      for (int v = 0; v < 256; ++v) {
        std::uint64_t n = 0, s = 0, q = 0;
        for (int b = 0; b < 8; ++b)
          if (v >> b & 1) {
            const std::uint64_t z = static_cast<std::uint64_t>(8 * k + b);
            ++n, s += z, q += z * z;
          }
        e[k][v] = n | (s << 16) | (q << 32);
      }
  }
};
const ByteSums kByteSums;
/// Count, sum and sum of squares of the bit positions of b (bits >= 8 *
/// nbytes are zero), in exact integers, by byte table.
inline void columnSums(std::uint64_t b, int nbytes, std::int64_t& n, std::int64_t& sz, std::int64_t& szz) {
  std::uint64_t acc = 0;
  for (int k = 0; k < nbytes; ++k) acc += kByteSums.e[k][(b >> (8 * k)) & 0xFFu];
  n = static_cast<std::int64_t>(acc & 0xFFFFu);
  sz = static_cast<std::int64_t>((acc >> 16) & 0xFFFFu);
  szz = static_cast<std::int64_t>(acc >> 32);
}
/// Key value marking an empty slot of componentReaches' set (no key reaches it).
constexpr std::int32_t kEmptyKey = std::numeric_limits<std::int32_t>::min();
inline std::size_t CellKeyHashLocal(const CellKey& k) {
  std::uint64_t h = static_cast<std::uint32_t>(k.x);
  h = h * 0x9E3779B97F4A7C15ull ^ static_cast<std::uint32_t>(k.y);
  h = h * 0x9E3779B97F4A7C15ull ^ static_cast<std::uint32_t>(k.z);
  return static_cast<std::size_t>((h * 0xBF58476D1CE4E5B9ull) >> 32);
}
inline std::uint64_t lowBits(std::int64_t t) { return t >= 64 ? ~0ull : t <= 0 ? 0 : (1ull << t) - 1; }
}  // namespace

void FrontierExtractor::emitColumns(const std::uint16_t* col, const std::uint64_t* bits, std::size_t ncols,
                                    std::int32_t ox, std::int32_t oy, std::int32_t oz,
                                    std::vector<std::uint64_t>& ids) {
  // The split of emitClusters on columns: a cut plane p(x, y, z) = A(x, y) +
  // a_z z, p < 0 on side "a", is monotone in z along a column, so each
  // column's cells on side a are one contiguous z range, found from the
  // column's lowest and highest cell and, when they straddle the plane, a
  // threshold (exactly the cells with p < 0 as evaluated in doubles). Both
  // sides stay sorted (a subsequence of the sorted columns). Coordinates are
  // local: padded column x, y and bit z (all < 66), so the moments are exact
  // integers.
  if (ncols == 0) return;
  const double r = grid_.resolution();
  // The arena holds parts as ranges of column records (one array: one store
  // stream per side in the partition). Its size only grows; `top` is the
  // used length, so no value-initialisation on every cut.
  std::vector<ArenaCol>& arena = arena_;
  if (arena.size() < 4 * ncols + 64) arena.resize(4 * ncols + 64);
  std::size_t top = ncols;
  const std::uint8_t* colx = col_x_.data();
  const std::uint8_t* coly = col_y_.data();
  const int nbytes = (map::detail::kChunkDim << block_shift_) / 8;
  // Each column record carries its x, y, lowest and highest z and its
  // cells' count, sum and sum of squares of z: a column wholly on one side
  // of a cut keeps them, only the columns the plane crosses are summed again.
  {
    ArenaCol* ac = arena.data();
    for (std::size_t i = 0; i < ncols; ++i) {
      std::int64_t n, sz, szz;
      columnSums(bits[i], nbytes, n, sz, szz);
      ac[i] = ArenaCol{bits[i], static_cast<std::int32_t>(n), static_cast<std::int32_t>(sz),
                       static_cast<std::int32_t>(szz), colx[col[i]], coly[col[i]],
                       static_cast<std::uint8_t>(__builtin_ctzll(bits[i])),
                       static_cast<std::uint8_t>(63 - __builtin_clzll(bits[i]))};
    }
  }
  const auto sums = [&](std::size_t b0, std::size_t e0) {
    const ArenaCol* ac = arena.data();
    std::int64_t n = 0, sx = 0, sy = 0, szs = 0, xx = 0, xy = 0, xz = 0, yy = 0, yz = 0, zz = 0;
    std::int32_t ylo = std::numeric_limits<std::int32_t>::max(), yhi = std::numeric_limits<std::int32_t>::min();
    std::int32_t zlo = ylo, zhi = yhi;
    for (std::size_t i = b0; i < e0; ++i) {
      const std::int64_t x = ac[i].x, y = ac[i].y;
      const std::int64_t nc = ac[i].n, sc = ac[i].sz, scc = ac[i].szz;
      const std::int64_t xn = x * nc, yn = y * nc;
      n += nc, sx += xn, sy += yn, szs += sc;
      xx += x * xn, xy += y * xn, xz += x * sc, yy += y * yn, yz += y * sc, zz += scc;
      ylo = std::min(ylo, static_cast<std::int32_t>(y)), yhi = std::max(yhi, static_cast<std::int32_t>(y));
      zlo = std::min(zlo, static_cast<std::int32_t>(ac[i].zl));
      zhi = std::max(zhi, static_cast<std::int32_t>(ac[i].zh));
    }
    Moments m;
    m.n = static_cast<double>(n);
    m.s[0] = static_cast<double>(sx), m.s[1] = static_cast<double>(sy), m.s[2] = static_cast<double>(szs);
    m.ss[0] = static_cast<double>(xx), m.ss[1] = static_cast<double>(xy), m.ss[2] = static_cast<double>(xz);
    m.ss[3] = static_cast<double>(yy), m.ss[4] = static_cast<double>(yz), m.ss[5] = static_cast<double>(zz);
    m.lo[0] = ac[b0].x, m.hi[0] = ac[e0 - 1].x;  // columns sorted by x first
    m.lo[1] = ylo, m.hi[1] = yhi, m.lo[2] = zlo, m.hi[2] = zhi;
    return m;
  };
  struct Part {
    std::size_t begin, end;
    Moments m;
  };
  std::vector<Part> work;
  work.push_back(Part{0, ncols, sums(0, ncols)});
  const double safe_cells = params_.max_cluster_extent_m / r * (1.0 - 1e-9);
  while (!work.empty()) {
    const Part part = work.back();
    work.pop_back();
    Vec3d mean, axis;
    const double var_axis = principalAxis(part.m, mean, axis);  // [cells^2]
    const double ax = axis.x(), ay = axis.y(), az = axis.z();
    const double c0 = mean.dot(axis);
    const double box_proj = std::abs(ax) * (part.m.hi[0] - part.m.lo[0]) + std::abs(ay) * (part.m.hi[1] - part.m.lo[1]) +
                            std::abs(az) * (part.m.hi[2] - part.m.lo[2]);
    // The projections' products by coordinate, over the part's key bounds
    // (padded x, y and z are < 66): px[x] = x * ax etc. are the very
    // products the passes below formed per column (x * ax + y * ay - c0,
    // then + az * z), so every projection is bit-identical, without two
    // int-to-double conversions and multiplies per value.
    double px[66], py[66], pz[66];
    for (int v = part.m.lo[0]; v <= part.m.hi[0]; ++v) px[v] = static_cast<double>(v) * ax;
    for (int v = part.m.lo[1]; v <= part.m.hi[1]; ++v) py[v] = static_cast<double>(v) * ay;
    for (int v = part.m.lo[2]; v <= part.m.hi[2]; ++v) pz[v] = az * static_cast<double>(v);
    const std::size_t len = part.end - part.begin;
    double pmin = std::numeric_limits<double>::infinity(), pmax = -pmin;
    bool have_extent = false;
    const auto extentPass = [&]() {
      const ArenaCol* ac = arena.data();
      for (std::size_t i = part.begin; i < part.end; ++i) {
        const double A = px[ac[i].x] + py[ac[i].y] - c0;
        const double p1 = A + pz[ac[i].zl];
        const double p2 = A + pz[ac[i].zh];
        pmin = std::min(pmin, std::min(p1, p2));
        pmax = std::max(pmax, std::max(p1, p2));
      }
    };
    // Popoviciu: a range is at least twice the standard deviation, so a part
    // with 2 sqrt(var) above the limit (margin for rounding) has an extent
    // above it and is cut without measuring it.
    bool must_cut = part.m.n > 1.5 && 2.0 * std::sqrt(std::max(0.0, var_axis)) * r >
                                          params_.max_cluster_extent_m * (1.0 + 1e-6);
    if (!must_cut && part.m.n > 1.5 && box_proj >= safe_cells) {
      // A lower bound first: the extent over the end cells of the part's
      // first and last columns (lowest and highest x), projected exactly as
      // the extent pass projects them. It is a min / max over a subset of
      // the same values, so a bound above the limit means the extent pass
      // would find the extent above it too: cut without the pass (most
      // parts that get here are cut, the first and last columns lie near
      // the ends of the long axis).
      const ArenaCol* ac = arena.data();
      double bmin = std::numeric_limits<double>::infinity(), bmax = -bmin;
      const std::size_t nsamp = std::min<std::size_t>(len, 16);
      for (std::size_t k = 0; k < nsamp; ++k) {
        const std::size_t i = part.begin + (nsamp > 1 ? k * (len - 1) / (nsamp - 1) : 0);
        const double A = px[ac[i].x] + py[ac[i].y] - c0;
        const double p1 = A + pz[ac[i].zl];
        const double p2 = A + pz[ac[i].zh];
        bmin = std::min(bmin, std::min(p1, p2));
        bmax = std::max(bmax, std::max(p1, p2));
      }
      must_cut = (bmax - bmin) * r > params_.max_cluster_extent_m;
    }
    if (!must_cut && part.m.n > 1.5 && box_proj >= safe_cells) {
      // A lean pass for the extent first: most parts that get here are
      // within the limit (leaves), and the partition pass costs ~4x more.
      extentPass();
      have_extent = true;
    }
    if (must_cut || (have_extent && (pmax - pmin) * r > params_.max_cluster_extent_m)) {
      // Partition into the arena's end: side a at [E, E + na),
      // side b at [E + len, E + len + nb) (parts need not be adjacent).
      // A lean loop (side test and records only: no moment accumulators,
      // which spilled to the stack); side a's moments and both sides'
      // bounds are summed afterwards by tight passes over the written
      // records (exact integer sums: the same values in any order).
      const std::size_t E = top;
      if (arena.size() < E + 2 * len) arena.resize(2 * (E + 2 * len));
      ArenaCol* ac = arena.data();
      ArenaCol* outa = ac + E;
      ArenaCol* outb = ac + E + len;
      std::size_t na = 0, nb = 0;
      // Threshold estimate by the reciprocal (no division per crossed
      // column); the check and steps below on the very doubles the side
      // test forms make it exact (A + az z is monotone in z, so the result
      // does not depend on the estimate).
      const double inv_az = 1.0 / az;
      for (std::size_t i = part.begin; i < part.end; ++i) {
        const ArenaCol c = ac[i];
        const double A = px[c.x] + py[c.y] - c0;
        const std::int64_t zl = c.zl, zh = c.zh;
        const double p1 = A + pz[zl], p2 = A + pz[zh];
        const bool a1 = p1 < 0.0;
        if (a1 == (p2 < 0.0)) {
          // Wholly on one side (most columns), branch-free: the record goes
          // to both outputs, only that side's count advances.
          outa[na] = c;
          outb[nb] = c;
          na += static_cast<std::size_t>(a1);
          nb += static_cast<std::size_t>(!a1);
          continue;
        }
        const std::uint64_t w = c.bits;
        std::uint64_t ma;
        // The threshold t: from e = floor(-A / a_z) (clamped to the column),
        // one branch-free step up covers the rounding of the estimate; t is
        // then checked against its definition and, should the check fail,
        // found by the exact steps (the loops; never needed on the bench).
        const auto p = [&](std::int64_t z) { return A + az * static_cast<double>(z); };
        const std::int64_t e =
            static_cast<std::int64_t>(std::max(-1.0, std::min(65.0, -A * inv_az)));  // truncation = floor here
        std::int64_t t = std::max(zl, std::min(zh + 1, e));
        if (az > 0.0) {  // side a: z below the first z with p >= 0
          t += static_cast<std::int64_t>((t <= zh) & (p(t) < 0.0));
          if (!((t == zl || p(t - 1) < 0.0) && (t > zh || p(t) >= 0.0))) {
            while (t > zl && p(t - 1) >= 0.0) --t;
            while (t <= zh && p(t) < 0.0) ++t;
          }
          ma = w & lowBits(t);
        } else {  // az < 0 (az == 0 gives p1 == p2): side a from the first z with p < 0
          t += static_cast<std::int64_t>((t <= zh) & (p(t) >= 0.0));
          if (!((t == zl || p(t - 1) >= 0.0) && (t > zh || p(t) < 0.0))) {
            while (t > zl && p(t - 1) < 0.0) --t;
            while (t <= zh && p(t) >= 0.0) ++t;
          }
          ma = w & ~lowBits(t);
        }
        const std::uint64_t mb = w & ~ma;
        // The plane crosses the column (p1, p2 on both sides), so both
        // halves hold cells: ma holds the end with p < 0, mb the other
        // (guarded all the same).
        if (ma == 0 || mb == 0) {
          if (ma)
            outa[na++] = c;
          else
            outb[nb++] = c;
          continue;
        }
        std::int64_t n1, s1, q1;
        columnSums(ma, nbytes, n1, s1, q1);
        ArenaCol a = c, b = c;
        a.bits = ma, a.n = static_cast<std::int32_t>(n1), a.sz = static_cast<std::int32_t>(s1),
        a.szz = static_cast<std::int32_t>(q1);
        a.zl = static_cast<std::uint8_t>(__builtin_ctzll(ma)), a.zh = static_cast<std::uint8_t>(63 - __builtin_clzll(ma));
        b.bits = mb, b.n = c.n - a.n, b.sz = c.sz - a.sz, b.szz = c.szz - a.szz;
        b.zl = static_cast<std::uint8_t>(__builtin_ctzll(mb)), b.zh = static_cast<std::uint8_t>(63 - __builtin_clzll(mb));
        outa[na++] = a;
        outb[nb++] = b;
      }
      if (na > 0 && nb > 0) {
        top = E + len + nb;  // side b stays where it was written (no move)
        // The smaller side's moments are summed, the other's are the
        // difference (exact: integer-valued doubles, so the same values as
        // summing it); the larger side gets a pass for its bounds only.
        const auto boundsOf = [&](std::size_t b0, std::size_t e0, Moments& m) {
          std::int32_t ylo = std::numeric_limits<std::int32_t>::max(), yhi = std::numeric_limits<std::int32_t>::min();
          std::int32_t zlo = ylo, zhi = yhi;
          for (std::size_t i = b0; i < e0; ++i) {
            const std::int32_t y = ac[i].y;
            ylo = std::min(ylo, y), yhi = std::max(yhi, y);
            zlo = std::min(zlo, static_cast<std::int32_t>(ac[i].zl));
            zhi = std::max(zhi, static_cast<std::int32_t>(ac[i].zh));
          }
          m.lo[0] = ac[b0].x, m.hi[0] = ac[e0 - 1].x;
          m.lo[1] = ylo, m.hi[1] = yhi, m.lo[2] = zlo, m.hi[2] = zhi;
        };
        Moments ma_m, mb_m;
        if (na <= nb) {
          ma_m = sums(E, E + na);
          mb_m = part.m.minus(ma_m);
          boundsOf(E + len, E + len + nb, mb_m);
        } else {
          mb_m = sums(E + len, E + len + nb);
          ma_m = part.m.minus(mb_m);
          boundsOf(E, E + na, ma_m);
        }
        // Push b first so a (lower side) is emitted first: deterministic order.
        work.push_back(Part{E + len, E + len + nb, mb_m});
        work.push_back(Part{E, E + na, ma_m});
        continue;
      }
      // All on one side (cannot happen for an extent above the limit, > 0):
      // the part stays as it is.
      have_extent = false;
      pmin = std::numeric_limits<double>::infinity(), pmax = -pmin;
    }
    // Output: the keys, columns ascending and z ascending (CellKey order),
    // straight into the cluster's vector (centres are not stored: see
    // FrontierCluster::cellCentre). A part whose extent was not measured
    // gets it in the same sweep (the extent pass's projections, per column).
    const std::size_t n = static_cast<std::size_t>(part.m.n);
    FrontierCluster fc = takePooledCluster(n);
    fc.resolution_m = r;
    const ArenaCol* ac = arena.data();
    const bool measure = !have_extent;
    // Pooled storage: no allocation (initialises only what the old size
    // lacks). Fresh storage: allocated and zeroed in one block fill before
    // the keys go in (cheaper than appending key by key to cold memory).
    if (fc.keys.capacity() < n) fc.keys = std::vector<CellKey>();
    fc.keys.resize(n);
    CellKey* kd = fc.keys.data();
    CellKey* const kend = kd + n;
    if (measure) extentPass();
    // Keys per column: the first four slots are written unconditionally
    // (slots past the column's cells are overwritten by the next column's)
    // and the pointer advances by the cell count, the rest, if any, one by
    // one: a loop per cell ended in a mispredicted branch at most columns
    // (frontier columns hold 1 to 8 cells, about evenly). Near the end of
    // the vector, where four slots may not fit, cell by cell.
    std::size_t i = part.begin;
    for (; i < part.end && kend - kd >= 4; ++i) {
      const std::int32_t x = ox + ac[i].x, y = oy + ac[i].y;
      const std::uint64_t v0 = ac[i].bits;
      const std::uint64_t v1 = v0 & (v0 - 1), v2 = v1 & (v1 - 1), v3 = v2 & (v2 - 1);
      constexpr std::uint64_t kTop = 1ull << 63;  // ctz of an empty word: a harmless 63
      kd[0] = CellKey(x, y, oz + __builtin_ctzll(v0 | kTop));
      kd[1] = CellKey(x, y, oz + __builtin_ctzll(v1 | kTop));
      kd[2] = CellKey(x, y, oz + __builtin_ctzll(v2 | kTop));
      kd[3] = CellKey(x, y, oz + __builtin_ctzll(v3 | kTop));
      kd += ac[i].n < 4 ? ac[i].n : 4;
      for (std::uint64_t v = v3 & (v3 - 1); v; v &= v - 1) *kd++ = CellKey(x, y, oz + __builtin_ctzll(v));
    }
    for (; i < part.end; ++i) {
      const std::int32_t x = ox + ac[i].x, y = oy + ac[i].y;
      for (std::uint64_t v = ac[i].bits; v; v &= v - 1) *kd++ = CellKey(x, y, oz + __builtin_ctzll(v));
    }
    const std::int32_t* lo = part.m.lo;
    const std::int32_t* hi = part.m.hi;
    fc.bbox = Aabb(Vec3d((ox + lo[0]) * r, (oy + lo[1]) * r, (oz + lo[2]) * r),
                   Vec3d((ox + hi[0] + 1) * r, (oy + hi[1] + 1) * r, (oz + hi[2] + 1) * r));
    fc.centroid = (Vec3d(ox, oy, oz) + mean + Vec3d::Constant(0.5)) * r;
    fc.principal_axis = axis;
    fc.extent_m = (pmax - pmin) * r;
    fc.id = next_id_++;
    fc.changed = true;
    ids.push_back(fc.id);
    (staging_ ? staged_ : clusters_).push_back(std::move(fc));
  }
}

namespace {
/// Cells of `prop` connected along z (within the word) to a cell of `gen`
/// (gen is a subset of prop): Kogge-Stone occluded fill, both directions.
inline std::uint64_t fillRuns(std::uint64_t gen, std::uint64_t prop) {
  std::uint64_t up = gen, pu = prop;
  up |= pu & (up << 1), pu &= pu << 1;
  up |= pu & (up << 2), pu &= pu << 2;
  up |= pu & (up << 4), pu &= pu << 4;
  up |= pu & (up << 8), pu &= pu << 8;
  up |= pu & (up << 16), pu &= pu << 16;
  up |= pu & (up << 32);
  std::uint64_t dn = gen, pd = prop;
  dn |= pd & (dn >> 1), pd &= pd >> 1;
  dn |= pd & (dn >> 2), pd &= pd >> 2;
  dn |= pd & (dn >> 4), pd &= pd >> 4;
  dn |= pd & (dn >> 8), pd &= pd >> 8;
  dn |= pd & (dn >> 16), pd &= pd >> 16;
  dn |= pd & (dn >> 32);
  return up | dn;
}
}  // namespace

void FrontierExtractor::clusterBlock(std::uint64_t packed_block, std::vector<std::uint64_t>& dead_ids) {
  // Region growing on bit columns: the block's frontier cells as one word per
  // (x, y) column (bit = z), grown by word operations: a column's new cells
  // are closed along z (fillRuns, skipped when no remaining cell of the
  // column touches them), dilated by one in z, and intersected with the 8
  // neighbouring columns' remaining cells (26-connectivity). The column
  // array has a one-column empty border, so neighbours need no bounds test.
  // Seeds are taken in (x, y) column order and from low z, so components
  // come out ordered by (first column, lowest bit): the same order as the
  // block's stored components, which are matched by a merge.
  std::int32_t bx, by, bz;
  map::detail::unpackChunk(packed_block, bx, by, bz);
  const int kb = 1 << block_shift_;
  const int W = kb * map::detail::kChunkDim;
  const int P = W + 2;  // padded column rows
  const std::size_t PP = static_cast<std::size_t>(P) * static_cast<std::size_t>(P);
  const std::uint64_t zmask = W == 64 ? ~0ull : ((1ull << W) - 1);
  const std::uint64_t edge_z = 1ull | (1ull << (W - 1));
  const std::size_t need = params_.min_cluster_size;
  cols_.assign(PP, 0);
  if (comp_bits_.size() != PP) comp_bits_.assign(PP, 0);
  const std::size_t nbw = (PP + 63) / 64;
  if (touched_bits_.size() != nbw) touched_bits_.assign(nbw, 0);
  if (nonzero_bits_.size() != nbw) nonzero_bits_.assign(nbw, 0);  // columns holding frontier bits
  if (col_x_.size() != PP) {  // padded column -> (x, y), no division per column
    col_x_.resize(PP);
    col_y_.resize(PP);
    for (std::size_t c = 0; c < PP; ++c) {
      col_x_[c] = static_cast<std::uint8_t>(c / static_cast<std::size_t>(P));
      col_y_[c] = static_cast<std::uint8_t>(c % static_cast<std::size_t>(P));
    }
  }
  for (int ix = 0; ix < kb; ++ix)
    for (int iy = 0; iy < kb; ++iy)
      for (int iz = 0; iz < kb; ++iz) {
        const Mask* m = findMask(map::detail::packChunk(bx * kb + ix, by * kb + iy, bz * kb + iz));
        if (!m) continue;
        for (int w = 0; w < kWords; ++w) {
          const std::uint64_t v = (*m)[w];
          if (!v) continue;
          const std::size_t x = static_cast<std::size_t>(ix * map::detail::kChunkDim + (w >> 2) + 1);
          const std::size_t y0 = static_cast<std::size_t>(iy * map::detail::kChunkDim + ((w & 3) << 2) + 1);
          // Branch-free over the 4 lanes (whether a lane holds bits is
          // unpredictable; an empty lane ORs zeros).
          for (int j = 0; j < 4; ++j) {
            const std::uint64_t seg = (v >> (16 * j)) & 0xFFFFull;
            const std::size_t c = x * static_cast<std::size_t>(P) + y0 + static_cast<std::size_t>(j);
            cols_[c] |= seg << (16 * iz);
            nonzero_bits_[c >> 6] |= static_cast<std::uint64_t>(seg != 0) << (c & 63);
          }
        }
      }
  {  // the growing's ring buffer: a power of two above PP + 9 slots
    std::size_t qs = 64;
    while (qs < PP + 9) qs <<= 1;
    if (stack_.size() != qs) stack_.resize(qs);
  }
  if (pend_.size() != PP) pend_.assign(PP, 0);
  if (touched_.size() < PP) touched_.resize(PP);
  std::vector<BlockComp>& old = old_comps_;
  old.clear();
  auto it = block_comps_.find(packed_block);
  if (it != block_comps_.end()) old.swap(it->second);
  std::size_t oi = 0;  // next stored component not yet matched or retired
  std::vector<BlockComp>& now = now_comps_;
  now.clear();
  std::vector<std::uint32_t>& emit = emit_comps_;  // components of `now` to split, in order
  emit.clear();
  // A retired component's vectors are reused (contents kept, as pool_).
  const auto retireComp = [&](BlockComp& bc) {
    retireClusters(bc.cluster_ids, dead_ids);
    if (comp_pool_.size() < 4096) comp_pool_.push_back(std::move(bc));
  };
  const std::int32_t ox = bx * W - 1, oy = by * W - 1, oz = bz * W;  // -1: padding
  const std::ptrdiff_t off[8] = {-P - 1, -P, -P + 1, -1, 1, P - 1, P, P + 1};
  std::uint64_t* cols = cols_.data();
  std::vector<std::uint16_t>& sc_col = scratch_col_;
  std::vector<std::uint64_t>& sc_bits = scratch_bits_;
  // Seeds in column order: only the columns that hold frontier bits.
  for (std::size_t wi = 0; wi < nbw; ++wi) {
   for (std::uint64_t nzw = nonzero_bits_[wi]; nzw; nzw &= nzw - 1) {
    const std::size_t c0 = (wi << 6) | static_cast<std::size_t>(__builtin_ctzll(nzw));
    while (cols[c0]) {
      const std::uint64_t seed = cols[c0] & (~cols[c0] + 1);
      cols[c0] &= ~seed;
      // Breadth-first over columns, from a ring buffer. A column's newly
      // reached cells wait in pend_ until it is taken, so a column reached
      // from several neighbours is queued once. Branch-free pushes: a slot
      // is always written and the tail advances only for a column not yet
      // waiting (a column is in the queue at most once, since it is pushed
      // only while nothing waits for it, so a ring of more than PP + 9 slots
      // never overruns). A queue, not a stack: the column taken next was
      // written long before, so the loads of successive columns do not wait
      // for the previous column's pushes (the grown set does not depend on
      // the order: it is the closure of the seed).
      std::uint32_t* q = stack_.data();
      const std::size_t qmask = stack_.size() - 1;
      std::uint64_t* pend = pend_.data();
      std::uint32_t* tch = touched_.data();
      std::size_t head = 0, tail = 0, nt = 0;
      q[tail++] = static_cast<std::uint32_t>(c0);
      pend[c0] = seed;
      std::size_t count = 0;
      while (head != tail) {
        const std::uint32_t ci = q[head++ & qmask];
        const std::uint64_t add = pend[ci];
        pend[ci] = 0;
        std::uint64_t g = add;
        const std::uint64_t rest = cols[ci];
        if (rest & ((add << 1) | (add >> 1))) {
          g = fillRuns(add, add | rest);
          cols[ci] = rest & ~g;
        }
        tch[nt] = ci;
        nt += comp_bits_[ci] == 0;
        comp_bits_[ci] |= g;
        if (count < need) count += static_cast<std::size_t>(popcount64(g));  // only "small?" is asked
        const std::uint64_t d = (g | (g << 1) | (g >> 1)) & zmask;
        // The 8 neighbour columns' hits first (independent loads), then all
        // 8 updated branch-free (a miss changes nothing and queues nothing):
        // a loop over the hit columns ended in a mispredicted branch at
        // most columns.
        const std::uint64_t* cn = cols + ci;
        std::uint64_t hits[8];
        for (int j = 0; j < 8; ++j) hits[j] = cn[off[j]] & d;
        for (int j = 0; j < 8; ++j) {
          const std::size_t nc = static_cast<std::size_t>(static_cast<std::ptrdiff_t>(ci) + off[j]);
          cols[nc] &= ~hits[j];
          q[tail & qmask] = static_cast<std::uint32_t>(nc);
          tail += static_cast<std::size_t>((pend[nc] == 0) & (hits[j] != 0));
          pend[nc] |= hits[j];
        }
      }
      const bool small = count < need;
      if (small) {
        // A piece below the minimum that does not touch the block's border
        // layer is a whole 26-component of the frontier: never a cluster,
        // nothing to keep. One that does may belong to a larger component
        // across the border; it is kept and resolved by resolveSmallPieces.
        bool border = false;
        for (std::size_t i = 0; i < nt && !border && params_.keep_border_pieces; ++i) {
          const int x = col_x_[tch[i]], y = col_y_[tch[i]];
          border = x == 1 || x == W || y == 1 || y == W || (comp_bits_[tch[i]] & edge_z) != 0;
        }
        if (!border) {
          for (std::size_t i = 0; i < nt; ++i) comp_bits_[tch[i]] = 0;
          continue;
        }
      }
      // The component in column form, columns ascending (via a bitmap).
      for (std::size_t i = 0; i < nt; ++i) touched_bits_[tch[i] >> 6] |= 1ull << (tch[i] & 63);
      sc_col.clear();
      sc_bits.clear();
      sc_col.reserve(nt);  // one allocation at most (the vectors are recycled ones of any size)
      sc_bits.reserve(nt);
      for (std::size_t w = c0 >> 6; w < nbw; ++w) {
        for (std::uint64_t v = touched_bits_[w]; v; v &= v - 1) {
          const std::size_t ci = (w << 6) | static_cast<std::size_t>(__builtin_ctzll(v));
          sc_col.push_back(static_cast<std::uint16_t>(ci));
          sc_bits.push_back(comp_bits_[ci]);
          comp_bits_[ci] = 0;
        }
        touched_bits_[w] = 0;
        if (sc_col.size() == nt) break;
      }
      // Stored components ordered before this one no longer exist.
      const auto orderKey = [](std::size_t col, std::uint64_t bits) {
        return (static_cast<std::uint64_t>(col) << 6) | static_cast<std::uint64_t>(__builtin_ctzll(bits));
      };
      const std::uint64_t key = orderKey(c0, seed);
      while (oi < old.size() && orderKey(old[oi].col.front(), old[oi].bits.front()) < key) {
        retireComp(old[oi]);
        ++oi;
      }
      // Unchanged component (same cell set as before): keep its clusters.
      if (oi < old.size() && old[oi].col == sc_col && old[oi].bits == sc_bits) {
        now.push_back(std::move(old[oi]));
        ++oi;
        continue;
      }
      if (comp_pool_.empty()) {
        now.emplace_back();
      } else {
        now.push_back(std::move(comp_pool_.back()));
        comp_pool_.pop_back();
      }
      BlockComp& nc = now.back();
      nc.col.swap(sc_col);  // no copy: the scratch takes the recycled vectors
      nc.bits.swap(sc_bits);
      nc.cluster_ids.clear();
      nc.small = small;
      nc.fresh = small;
      if (!small) emit.push_back(static_cast<std::uint32_t>(now.size() - 1));
    }
   }
   nonzero_bits_[wi] = 0;
  }
  for (; oi < old.size(); ++oi) retireComp(old[oi]);
  // The changed components are split only now, after every component of
  // the block that is gone has been retired: the new clusters then reuse
  // the storage of the ones they replace (similar sizes), not fresh memory.
  // Same order as the components, so the same ids.
  // The changed components are split only after every dirty block has
  // retired what is gone (emitPending): the new clusters then reuse the
  // storage of all the clusters this update removed, not only of those in
  // their own block (a block whose frontier grew took fresh memory, ~30 % of
  // the emitted cells, while another block's retired storage lay unused).
  // Same order as before (blocks, then components), so the same ids.
  std::vector<BlockComp>* stored = nullptr;
  if (now.empty()) {
    if (it != block_comps_.end()) block_comps_.erase(it);
  } else if (it != block_comps_.end()) {
    it->second.swap(now);
    stored = &it->second;
  } else {
    stored = &block_comps_.emplace(packed_block, std::move(now)).first->second;
  }
  // (Elements of an unordered_map keep their address when it rehashes, and
  // a block is clustered once per update, so `stored` stays valid.)
  for (const std::uint32_t k : emit) pending_emit_.push_back(PendingEmit{stored, k, ox, oy, oz});
}

void FrontierExtractor::emitPending() {
  for (const PendingEmit& e : pending_emit_) {
    BlockComp& c = (*e.comps)[e.index];
    emitColumns(c.col.data(), c.bits.data(), c.col.size(), e.ox, e.oy, e.oz, c.cluster_ids);
  }
  pending_emit_.clear();
}

bool FrontierExtractor::componentReaches(std::uint64_t packed_block, BlockComp& piece) {
  // Bounded region growing over the stored frontier masks (no block limits):
  // does the piece's 26-component hold at least min_cluster_size cells? It
  // stops as soon as it has counted that many. The piece is a maximal
  // connected set inside its block, so growth leaves it only across the
  // block's border: from a piece cell only the neighbours outside the block
  // are looked at, and a cell inside the block reached from outside is
  // counted unless it is a piece cell.
  std::int32_t bx, by, bz;
  map::detail::unpackChunk(packed_block, bx, by, bz);
  const int W = map::detail::kChunkDim << block_shift_;
  const std::int32_t ox = bx * W - 1, oy = by * W - 1, oz = bz * W;
  const std::int32_t lo[3] = {bx * W, by * W, bz * W};
  const auto inBlock = [&](std::int32_t x, std::int32_t y, std::int32_t z) {
    return static_cast<std::uint32_t>(x - lo[0]) < static_cast<std::uint32_t>(W) &&
           static_cast<std::uint32_t>(y - lo[1]) < static_cast<std::uint32_t>(W) &&
           static_cast<std::uint32_t>(z - lo[2]) < static_cast<std::uint32_t>(W);
  };
  // The piece's bits by padded column (a direct lookup; cleared on return).
  const std::size_t PP = static_cast<std::size_t>(W + 2) * static_cast<std::size_t>(W + 2);
  if (piece_map_.size() != PP) piece_map_.assign(PP, 0);
  std::uint64_t* pmap = piece_map_.data();
  for (std::size_t i = 0; i < piece.col.size(); ++i) pmap[piece.col[i]] = piece.bits[i];
  const auto inPiece = [&](std::int32_t x, std::int32_t y, std::int32_t z) {  // (x, y, z) in the block
    const std::size_t c = static_cast<std::size_t>((x - ox) * (W + 2) + (y - oy));
    return ((pmap[c] >> (z - oz)) & 1ull) != 0;
  };
  std::vector<CellKey>& todo = reach_todo_;
  todo.clear();
  std::size_t count = 0;
  std::int32_t wlo[3] = {std::numeric_limits<std::int32_t>::max(), std::numeric_limits<std::int32_t>::max(),
                         std::numeric_limits<std::int32_t>::max()};
  std::int32_t whi[3] = {std::numeric_limits<std::int32_t>::min(), std::numeric_limits<std::int32_t>::min(),
                         std::numeric_limits<std::int32_t>::min()};
  const auto widen = [&](std::int32_t x, std::int32_t y, std::int32_t z) {
    wlo[0] = std::min(wlo[0], x), wlo[1] = std::min(wlo[1], y), wlo[2] = std::min(wlo[2], z);
    whi[0] = std::max(whi[0], x), whi[1] = std::max(whi[1], y), whi[2] = std::max(whi[2], z);
  };
  for (std::size_t i = 0; i < piece.col.size(); ++i) {
    const int cx = col_x_[piece.col[i]], cy = col_y_[piece.col[i]];
    const std::int32_t x = ox + cx, y = oy + cy;
    const bool side = cx == 1 || cx == W || cy == 1 || cy == W;
    for (std::uint64_t v = piece.bits[i]; v; v &= v - 1) {
      const int bz = __builtin_ctzll(v);
      ++count;
      widen(x, y, oz + bz);
      if (side || bz == 0 || bz == W - 1) todo.emplace_back(x, y, oz + bz);  // on the border layer
    }
  }
  const std::size_t need = params_.min_cluster_size;
  // The answer can only change when a frontier cell in the box of the cells
  // looked at, grown by one, changes (true: one of those cells went; false:
  // they were the whole component, which only a cell next to it can join).
  // Reached non-piece cells: a small open-addressing set (at most need - 1
  // entries, so at most a quarter full), cleared on return.
  std::size_t hcap = 64;
  while (hcap < 4 * need) hcap <<= 1;
  if (reach_hash_.size() != hcap) reach_hash_.assign(hcap, CellKey(kEmptyKey, 0, 0));
  CellKey* hset = reach_hash_.data();
  std::vector<std::uint32_t>& hused = reach_slots_;
  hused.clear();
  const std::size_t hmask = hcap - 1;
  const auto insertSeen = [&](const CellKey& n) {  // false when present already
    std::size_t h = CellKeyHashLocal(n) & hmask;
    while (hset[h].x != kEmptyKey) {
      if (hset[h] == n) return false;
      h = (h + 1) & hmask;
    }
    hset[h] = n;
    hused.push_back(static_cast<std::uint32_t>(h));
    return true;
  };
  const auto finish = [&](bool reach) {
    for (const std::uint32_t h : hused) hset[h].x = kEmptyKey;
    for (const std::uint16_t c : piece.col) pmap[c] = 0;
    for (int a = 0; a < 3; ++a) piece.watch_lo[a] = wlo[a] - 1, piece.watch_hi[a] = whi[a] + 1;
    return reach;
  };
  if (count >= need) return finish(true);
  // The growth crosses chunk borders all the time (a block border is one):
  // a small direct-mapped cache of mask lookups.
  std::uint64_t cache_key[8];
  const Mask* cache_mask[8];
  for (int i = 0; i < 8; ++i) cache_key[i] = ~0ull, cache_mask[i] = nullptr;
  // The frontier bits of column (x, y) at z - 1, z, z + 1 (bits 0, 1, 2):
  // one mask word per chunk the three cells lie in, so a cell's 26
  // neighbours take 9 column lookups, not 26 cell lookups.
  const auto laneOf = [&](std::int32_t x, std::int32_t y, std::int32_t cz) -> std::uint32_t {
    const std::int32_t cx = x >> map::detail::kChunkBits, cy = y >> map::detail::kChunkBits;
    const std::uint64_t c = map::detail::packChunk(cx, cy, cz);
    const int slot = static_cast<int>((cx & 1) | ((cy & 1) << 1) | ((cz & 1) << 2));
    if (cache_key[slot] != c) cache_key[slot] = c, cache_mask[slot] = findMask(c);
    const Mask* m = cache_mask[slot];
    if (!m) return 0;
    const int lx = x & map::detail::kChunkMask, ly = y & map::detail::kChunkMask;
    return static_cast<std::uint32_t>(((*m)[(lx << 2) | (ly >> 2)] >> (16 * (ly & 3))) & 0xFFFFu);
  };
  const auto column3 = [&](std::int32_t x, std::int32_t y, std::int32_t z) -> std::uint32_t {
    const std::int32_t cz = z >> map::detail::kChunkBits;
    const int lz = z & map::detail::kChunkMask;
    const std::uint32_t lane = laneOf(x, y, cz);
    if (lz >= 1 && lz <= map::detail::kChunkMask - 1) return (lane >> (lz - 1)) & 7u;
    if (lz == 0) return ((lane & 3u) << 1) | ((laneOf(x, y, cz - 1) >> map::detail::kChunkMask) & 1u);
    return ((lane >> (map::detail::kChunkMask - 1)) & 3u) | ((laneOf(x, y, cz + 1) & 1u) << 2);
  };
  while (!todo.empty()) {
    const CellKey k = todo.back();
    todo.pop_back();
    const bool from_piece = inBlock(k.x, k.y, k.z) && inPiece(k.x, k.y, k.z);
    // Neighbours in the order dx, dy, dz ascending (the order of kN26).
    // Bit 1 + dz: z + dz lies in the block's z range (k may lie outside it).
    std::uint32_t zin = 0;
    for (int dz = -1; dz <= 1; ++dz)
      zin |= static_cast<std::uint32_t>(static_cast<std::uint32_t>(k.z + dz - lo[2]) < static_cast<std::uint32_t>(W))
             << (dz + 1);
    for (int dx = -1; dx <= 1; ++dx)
      for (int dy = -1; dy <= 1; ++dy) {
        const std::int32_t nx = k.x + dx, ny = k.y + dy;
        const bool col_in = static_cast<std::uint32_t>(nx - lo[0]) < static_cast<std::uint32_t>(W) &&
                            static_cast<std::uint32_t>(ny - lo[1]) < static_cast<std::uint32_t>(W);
        std::uint32_t m3 = 7u;
        if (dx == 0 && dy == 0) m3 = 5u;                // not k itself
        if (from_piece && col_in) m3 &= ~zin;           // in the piece or not a frontier cell
        if (m3 == 0) continue;
        m3 &= column3(nx, ny, k.z);
        for (; m3; m3 &= m3 - 1) {
          const int b = __builtin_ctz(m3);
          const CellKey n(nx, ny, k.z + b - 1);
          const bool nin = col_in && ((zin >> b) & 1u);
          if (nin && inPiece(n.x, n.y, n.z)) continue;  // counted already
          if (!insertSeen(n)) continue;
          widen(n.x, n.y, n.z);
          if (++count >= need) return finish(true);
          todo.push_back(n);
        }
      }
  }
  return finish(false);
}

void FrontierExtractor::resolveSmallPieces(const std::vector<std::uint64_t>& blocks, bool ring,
                                           std::vector<std::uint64_t>& dead_ids) {
  // A block piece below min_cluster_size that touches its block's border is
  // a cluster exactly when its (unbounded) 26-component has at least
  // min_cluster_size cells, so the set of clustered frontier cells is the
  // one of block-free region growing. Its status depends on the frontier
  // cells within min_cluster_size - 1 steps of it, hence on the blocks
  // within ceil((min_cluster_size - 1) / block edge) blocks: with `ring`,
  // the pieces of those blocks around every dirty block are re-evaluated.
  std::vector<std::uint64_t>& todo = resolve_blocks_;
  todo.clear();
  const int W = map::detail::kChunkDim << block_shift_;
  const int rad = ring ? static_cast<int>((params_.min_cluster_size - 1 + static_cast<std::size_t>(W) - 1) /
                                          static_cast<std::size_t>(W))
                       : 0;
  const double ring_blocks = std::pow(2.0 * rad + 1.0, 3.0) * static_cast<double>(blocks.size());
  if (ring && rad > 2 && ring_blocks > static_cast<double>(block_comps_.size())) {
    // A wide ring (large min_cluster_size): every stored block instead (the
    // watch boxes below skip the pieces the change cannot reach).
    for (const auto& kv : block_comps_) todo.push_back(kv.first);
  } else
  for (const std::uint64_t b : blocks) {
    std::int32_t bx, by, bz;
    map::detail::unpackChunk(b, bx, by, bz);
    for (int dx = -rad; dx <= rad; ++dx)
      for (int dy = -rad; dy <= rad; ++dy)
        for (int dz = -rad; dz <= rad; ++dz) todo.push_back(map::detail::packChunk(bx + dx, by + dy, bz + dz));
  }
  // Candidates first deduplicated (neighbouring dirty blocks share most of
  // their rings), then looked up once each.
  dedupe(todo);
  {
    std::size_t m = 0;
    for (const std::uint64_t b : todo)
      if (block_comps_.count(b)) todo[m++] = b;
    todo.resize(m);
  }
  std::sort(todo.begin(), todo.end());  // deterministic id order
  // A piece resolved before is looked at again only when its watch box (see
  // componentReaches) meets a chunk whose frontier mask changed (sorted
  // changed_masks_): elsewhere no frontier cell changed.
  const auto watchTouchesChange = [&](const BlockComp& bc) {
    std::int32_t lo[3], hi[3];
    for (int a = 0; a < 3; ++a)
      lo[a] = bc.watch_lo[a] >> map::detail::kChunkBits, hi[a] = bc.watch_hi[a] >> map::detail::kChunkBits;
    for (std::int32_t x = lo[0]; x <= hi[0]; ++x)
      for (std::int32_t y = lo[1]; y <= hi[1]; ++y)
        for (std::int32_t z = lo[2]; z <= hi[2]; ++z)
          if (std::binary_search(changed_masks_.begin(), changed_masks_.end(), map::detail::packChunk(x, y, z)))
            return true;
    return false;
  };
  for (const std::uint64_t b : todo) {
    auto it = block_comps_.find(b);
    std::int32_t bx, by, bz;
    map::detail::unpackChunk(b, bx, by, bz);
    for (BlockComp& bc : it->second) {
      if (!bc.small) continue;
      if (!bc.fresh && !watchTouchesChange(bc)) continue;
      bc.fresh = false;
      const bool reach = componentReaches(b, bc);
      if (reach && bc.cluster_ids.empty()) {
        emitColumns(bc.col.data(), bc.bits.data(), bc.col.size(), bx * W - 1, by * W - 1, bz * W, bc.cluster_ids);
      } else if (!reach && !bc.cluster_ids.empty()) {
        retireClusters(bc.cluster_ids, dead_ids);
        bc.cluster_ids.clear();
      }
    }
  }
}

}  // namespace frontier
}  // namespace bubble
