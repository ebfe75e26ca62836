#include "bubble/map/occupancy_grid.hpp"

#include <algorithm>
#include <array>
#include <atomic>
#include <condition_variable>
#include <cstring>
#include <exception>
#include <limits>
#include <mutex>
#include <system_error>
#include <thread>

#include <new>

#include <sys/mman.h>
#include <time.h>

#include "bubble/core/error.hpp"
#include "bubble/map/detail/dda.hpp"

namespace bubble {
namespace map {

namespace {
float logit(double p) { return static_cast<float>(std::log(p / (1.0 - p))); }
/// New cell word: log-odds q, state s, stamp bits kept from `old`.
inline std::uint16_t packCell(int q, std::uint8_t s, std::uint16_t old) {
  return static_cast<std::uint16_t>((static_cast<std::uint16_t>(static_cast<std::uint8_t>(static_cast<std::int8_t>(q))) << 8) |
                                    (old & detail::kStampMask) | s);
}
constexpr std::uint8_t kUnknown = static_cast<std::uint8_t>(CellState::Unknown);
constexpr std::uint8_t kFree = static_cast<std::uint8_t>(CellState::Free);
constexpr std::uint8_t kOcc = static_cast<std::uint8_t>(CellState::Occupied);
}  // namespace

// ---- chunk storage --------------------------------------------------------------

namespace detail {

namespace {
constexpr std::size_t kHugePage = std::size_t{2} << 20;
constexpr std::size_t kFirstSlabChunks = 16;
/// From this size on a slab is 2 MiB aligned and asks for huge pages.
constexpr std::size_t kHugeSlabBytes = std::size_t{4} << 20;
constexpr std::size_t kMaxSlabBytes = std::size_t{16} << 20;
}  // namespace

void ChunkPool::swap(ChunkPool& o) noexcept {
  slabs_.swap(o.slabs_);
  std::swap(cur_, o.cur_);
  std::swap(left_, o.left_);
  std::swap(mapped_, o.mapped_);
}

void ChunkPool::release() {
  for (const Slab& s : slabs_) munmap(s.base, s.bytes);
  slabs_.clear();
  cur_ = nullptr;
  left_ = 0;
  mapped_ = 0;
}

void ChunkPool::newSlab(std::size_t min_chunks) {
  // Geometric growth from 16 chunks, capped at 16 MiB slabs (~1800 chunks)
  // so that the unused tail of the last slab stays bounded.
  std::size_t chunks = slabs_.empty() ? kFirstSlabChunks : 2 * (slabs_.back().bytes / sizeof(GridChunk));
  chunks = std::max(std::min(chunks, kMaxSlabBytes / sizeof(GridChunk)), min_chunks);
  std::size_t bytes = chunks * sizeof(GridChunk);
  const bool huge = bytes >= kHugeSlabBytes;
  if (huge) bytes = std::max(kHugeSlabBytes, (bytes + kHugePage - 1) / kHugePage * kHugePage);
  if (slabs_.capacity() == slabs_.size()) slabs_.reserve(2 * slabs_.size() + 8);  // push_back below cannot throw
  void* base = nullptr;
  if (huge) {
    // Over-map by one huge page and trim to a 2 MiB aligned range.
    const std::size_t span = bytes + kHugePage;
    void* raw = mmap(nullptr, span, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
    if (raw == MAP_FAILED) throw std::bad_alloc();
    const std::uintptr_t r = reinterpret_cast<std::uintptr_t>(raw);
    const std::uintptr_t a = (r + kHugePage - 1) & ~(static_cast<std::uintptr_t>(kHugePage) - 1);
    if (a > r) munmap(raw, a - r);
    if (a + bytes < r + span) munmap(reinterpret_cast<void*>(a + bytes), r + span - (a + bytes));
    base = reinterpret_cast<void*>(a);
#ifdef MADV_HUGEPAGE
    madvise(base, bytes, MADV_HUGEPAGE);  // advisory: without THP the slab is simply 4 KiB pages
#endif
  } else {
    base = mmap(nullptr, bytes, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
    if (base == MAP_FAILED) throw std::bad_alloc();
  }
  slabs_.push_back(Slab{base, bytes});
  mapped_ += bytes;
  cur_ = static_cast<unsigned char*>(base);
  left_ = bytes / sizeof(GridChunk);
}

void ChunkPool::reserve(std::size_t n) {
  if (left_ < n) newSlab(n);
}

GridChunk* ChunkPool::allocate() {
  if (left_ == 0) newSlab(1);
  // The slab's pages are fresh anonymous memory, i.e. zero: default
  // initialisation leaves the cell words and masks as they are (zero =
  // Unknown, no stamp) and sets the other fields to their defaults, so the
  // chunk is not written here (its pages fault in when the DDA gets there).
  GridChunk* c = new (cur_) GridChunk;
  cur_ += sizeof(GridChunk);
  --left_;
  return c;
}

}  // namespace detail

// ---- integration working memory ---------------------------------------------

namespace detail {

/// One ray of a scan, prepared for the DDA.
struct IntRay {
  Vec3d start;        ///< DDA start: the end point, or its cut at the free-space range
  CellKey start_key;  ///< cell of `start`
  CellKey hit_key;    ///< cell of the end point (when has_hit)
  bool has_hit;       ///< the end point is marked occupied
  bool skip_first;    ///< the start cell is the hit cell (it got its hit)
};

/// The DDA of integrate() in scalar form: the same cell sequence as Dda
/// (same start values, same axis choice including ties), but the three axes
/// are separate variables so that the walk keeps them in registers and each
/// axis has its own straight-line step code; Dda's per-axis `remaining`
/// test is folded into t = +inf once an axis has no cells left, which makes
/// the axis choice two comparisons (ties go to the lower axis, as in Dda).
struct Walk {
  std::int32_t kx, ky, kz;     ///< current cell
  int sx, sy, sz;              ///< step per axis (-1, 0, 1)
  double tx, ty, tz;           ///< next boundary per axis, +inf when the axis is done
  double dx, dy, dz;           ///< parameter advance per cell
  std::int64_t rx, ry, rz;     ///< cells left per axis (all 0: the current cell is the last)

  Walk() = default;
  Walk(const Vec3d& a, const Vec3d& b, double inv_res) {
    const Dda d(a, b, inv_res);
    constexpr double inf = std::numeric_limits<double>::infinity();
    kx = d.key[0], ky = d.key[1], kz = d.key[2];
    sx = d.step[0], sy = d.step[1], sz = d.step[2];
    rx = d.remaining[0], ry = d.remaining[1], rz = d.remaining[2];
    tx = rx > 0 ? d.t_max[0] : inf;
    ty = ry > 0 ? d.t_max[1] : inf;
    tz = rz > 0 ? d.t_max[2] : inf;
    dx = d.t_delta[0], dy = d.t_delta[1], dz = d.t_delta[2];
  }
};

/// Walk state of a far-half ray that reached the split plane; the near half
/// resumes it exactly where it stopped (same walk, same termination run).
struct Remainder {
  Walk walk;
  int run = 0;
  bool valid = false;
};

/// One half of a scan. It writes only chunks on its side of the split plane,
/// reads the grid's chunk table (not modified while the halves run) and keeps
/// the chunks it creates to itself until the merge, so two halves can run on
/// two threads without locks.
struct alignas(64) HalfWorker {  // aligned: the two halves' workers sit side by side and run on two threads
  // Per scan, set by integrateImpl.
  const ChunkTable* table = nullptr;
  const std::vector<GridChunk*>* chunks = nullptr;
  ChunkPool* pool = nullptr;  ///< where this half's new chunks come from
  MapChange* out = nullptr;
  std::uint16_t stamp = 0;
  std::uint64_t scan = 0;
  int q_hit = 0, q_miss = 0, q_min = 0, q_max = 0, q_occ = 0;
  double res = 0.1;
  int early = 0;

  // Results.
  std::vector<GridChunk*> fresh;  ///< created by this half, in creation order
  std::vector<std::uint64_t> fresh_keys;
  ChunkTable fresh_table;
  std::int32_t mn[3], mx[3];
  std::size_t known_delta = 0, visits = 0;

  /// Direct-mapped chunk pointer cache in front of the hash tables: with
  /// coherent ray order most chunk entries hit it (16 KiB, stays in L1/L2).
  static constexpr int kCacheBits = 12;
  struct Slot {
    std::uint64_t key;
    GridChunk* chunk;
  };
  std::array<Slot, (1u << kCacheBits)> cache;

  void begin() {
    for (Slot& s : cache) s = Slot{~0ull, nullptr};
    fresh.clear();
    fresh_keys.clear();
    fresh_table.clear();
    for (int a = 0; a < 3; ++a) {
      mn[a] = std::numeric_limits<std::int32_t>::max();
      mx[a] = std::numeric_limits<std::int32_t>::min();
    }
    known_delta = visits = 0;
  }

  GridChunk* enter(std::uint64_t packed) {
    const Slot& s = cache[static_cast<std::size_t>((packed * 0x9E3779B97F4A7C15ull) >> (64 - kCacheBits))];
    if (__builtin_expect(s.key == packed, 1)) return s.chunk;
    return enterSlow(packed);
  }

  /// enter() past the pointer cache. Out of line (as is recordChange): the
  /// walk loop then makes no call on its common path, so its DDA state stays
  /// in registers instead of being spilled around possible calls.
  __attribute__((noinline)) GridChunk* enterSlow(std::uint64_t packed) {
    Slot& s = cache[static_cast<std::size_t>((packed * 0x9E3779B97F4A7C15ull) >> (64 - kCacheBits))];
    GridChunk* c = nullptr;
    std::uint32_t i = table->find(packed);
    if (i != ChunkTable::kNone) {
      c = (*chunks)[i];
    } else {
      i = fresh_table.find(packed);
      if (i != ChunkTable::kNone) {
        c = fresh[i];
      } else {
        c = pool->allocate();
        c->stamp_since = scan;
        unpackChunk(packed, c->cx, c->cy, c->cz);
        fresh_table.insert(packed, static_cast<std::uint32_t>(fresh.size()));
        fresh.push_back(c);
        fresh_keys.push_back(packed);
      }
    }
    // Scan stamps are 6 bits (1..63) per cell; GridChunk::stamp_since keeps
    // them unambiguous: stamps older than a stamp period are wiped on entry.
    if (scan - c->stamp_since >= static_cast<std::uint64_t>(kStampPeriod)) {
      for (std::uint16_t& w : c->cell) w = static_cast<std::uint16_t>(w & ~kStampMask);
      c->stamp_since = scan;
    }
    s = Slot{packed, c};
    return c;
  }

  bool stamped(const GridChunk* c, int li) const { return (c->cell[li] & kStampMask) == stamp; }

  /// Applies one hit/miss to a cell not yet updated by this scan.
  void update(GridChunk* c, int li, int dq) {
    const std::uint16_t w = c->cell[li];
    const std::uint8_t old = cellState(w);
    int q = old == kUnknown ? 0 : cellLogOddsQ(w);
    q = std::min(q_max, std::max(q_min, q + dq));
    const std::uint8_t now = q > q_occ ? kOcc : kFree;
    c->cell[li] = static_cast<std::uint16_t>(
        (static_cast<std::uint16_t>(static_cast<std::uint8_t>(static_cast<std::int8_t>(q))) << 8) | stamp | now);
    if (__builtin_expect(now != old, 0)) recordChange(c, li, old, now);
  }

  /// The bookkeeping of a state change (counts, state masks, MapChange).
  __attribute__((noinline)) void recordChange(GridChunk* c, int li, std::uint8_t old, std::uint8_t now) {
    if (old == kUnknown) {
      ++c->known;
      ++known_delta;
    }
    setStateBits(*c, li, now);
    if (c->change_scan != scan) {
      c->change_scan = scan;
      out->changed_chunks.push_back(packChunk(c->cx, c->cy, c->cz));
    }
    const std::int32_t x = c->cx * kChunkDim + (li >> (2 * kChunkBits));
    const std::int32_t y = c->cy * kChunkDim + ((li >> kChunkBits) & kChunkMask);
    const std::int32_t z = c->cz * kChunkDim + (li & kChunkMask);
    out->changed_cells.emplace_back(x, y, z);
    if (now == kOcc)
      out->newly_occupied.emplace_back((x + 0.5) * res, (y + 0.5) * res, (z + 0.5) * res);
    else if (old == kOcc)
      out->newly_freed.emplace_back((x + 0.5) * res, (y + 0.5) * res, (z + 0.5) * res);
    mn[0] = std::min(mn[0], x), mn[1] = std::min(mn[1], y), mn[2] = std::min(mn[2], z);
    mx[0] = std::max(mx[0], x), mx[1] = std::max(mx[1], y), mx[2] = std::max(mx[2], z);
  }

  void hit(const CellKey& k) {
    GridChunk* c = enter(chunkOfKey(k.x, k.y, k.z));
    const int li = localIndexOfKey(k.x, k.y, k.z);
    if (!stamped(c, li)) update(c, li, q_hit);
  }

  /// Walks `w` from its current cell towards the sensor, clearing cells
  /// not yet updated by this scan, until the sensor cell or early
  /// termination (returns false), or, with kStopAtPlane, until the step
  /// that crosses the split plane (returns true; `w` then sits on the
  /// first near-side cell, not yet visited). `run` carries the early
  /// termination count across the stop.
  template <bool kStopAtPlane>
  bool trace(Walk& w_io, bool skip, int& run_io, int axis, std::int32_t plane, bool far_is_above) {
    constexpr double inf = std::numeric_limits<double>::infinity();
    constexpr int kX = 1 << (2 * kChunkBits), kY = 1 << kChunkBits;  // local index strides
    constexpr std::uint64_t kCx = 1ull << 42, kCy = 1ull << 21, kField = (1ull << 21) - 1;  // packChunk fields
    // Everything in locals (registers): the cell is tracked as (packed chunk,
    // local index) only; keys are rebuilt at a plane stop. The plane lies on
    // a chunk boundary, so it can only be crossed when the walk changes chunk.
    double tx = w_io.tx, ty = w_io.ty, tz = w_io.tz;
    const double dx = w_io.dx, dy = w_io.dy, dz = w_io.dz;
    std::int64_t rx = w_io.rx, ry = w_io.ry, rz = w_io.rz;
    const int sx = w_io.sx, sy = w_io.sy, sz = w_io.sz;
    int run = run_io;
    const int early_n = early;
    std::uint64_t ck = chunkOfKey(w_io.kx, w_io.ky, w_io.kz);
    int li = localIndexOfKey(w_io.kx, w_io.ky, w_io.kz);
    GridChunk* c = enter(ck);
    // Packed field of the first chunk beyond the plane, on the near side.
    const std::uint64_t plane_field = static_cast<std::uint64_t>((plane >> kChunkBits) + (1 << 20));
    const auto crossed = [&](std::uint64_t field) { return far_is_above ? field < plane_field : field >= plane_field; };
    std::size_t n = 0;
    bool stopped = false;
    while (true) {
      ++n;
      if (!skip) {
        if (stamped(c, li)) {
          if (early_n > 0 && ++run >= early_n) break;
        } else {
          run = 0;
          update(c, li, q_miss);
        }
      }
      skip = false;
      if (tx <= ty && tx <= tz) {
        if (tx == inf) break;  // every axis done: that was the last cell
        tx = --rx > 0 ? tx + dx : inf;
        const int nli = li + sx * kX;
        if (static_cast<unsigned>(nli) >= static_cast<unsigned>(kChunkCells)) {
          li = nli & (kChunkCells - 1);
          ck = sx > 0 ? ck + kCx : ck - kCx;
          if (kStopAtPlane && axis == 0 && crossed(ck >> 42)) {
            stopped = true;
            break;
          }
          c = enter(ck);
        } else {
          li = nli;
        }
      } else if (ty <= tz) {
        ty = --ry > 0 ? ty + dy : inf;
        const int nli = li + sy * kY;
        if ((nli ^ li) & ~(kX - 1)) {  // y left 0..15: the x field changed
          li = (li & ~(kX - kY)) | (nli & (kX - kY));
          ck = sy > 0 ? ck + kCy : ck - kCy;
          if (kStopAtPlane && axis == 1 && crossed((ck >> 21) & kField)) {
            stopped = true;
            break;
          }
          c = enter(ck);
        } else {
          li = nli;
        }
      } else {
        tz = --rz > 0 ? tz + dz : inf;
        const int nli = li + sz;
        if ((nli ^ li) & ~(kY - 1)) {  // z left 0..15
          li = (li & ~(kY - 1)) | (nli & (kY - 1));
          ck = sz > 0 ? ck + 1 : ck - 1;
          if (kStopAtPlane && axis == 2 && crossed(ck & kField)) {
            stopped = true;
            break;
          }
          c = enter(ck);
        } else {
          li = nli;
        }
      }
    }
    visits += n;
    if (stopped) {
      std::int32_t cx, cy, cz;
      unpackChunk(ck, cx, cy, cz);
      w_io.kx = cx * kChunkDim + (li >> (2 * kChunkBits));
      w_io.ky = cy * kChunkDim + ((li >> kChunkBits) & kChunkMask);
      w_io.kz = cz * kChunkDim + (li & kChunkMask);
      w_io.tx = tx, w_io.ty = ty, w_io.tz = tz;
      w_io.rx = rx, w_io.ry = ry, w_io.rz = rz;
      run_io = run;
    }
    return stopped;
  }
};

/// The preparation of a scan is done in kPrepBlocks blocks (ranges of the
/// cloud, then of the sorted rays) that both threads claim when
/// num_threads = 2 (claiming, not a fixed half each, so that a thread the
/// shared machine has descheduled does not hold up the other); the blocks'
/// lists are consumed in block order, so the processing order is the same
/// either way.
constexpr int kPrepBlocks = 8;
struct PrepPart {
  std::vector<std::uint64_t> order;  ///< (direction key << 32) | point index, input order
  std::vector<IntRay> sample;        ///< rays of the points with index % 16 == 0 (split estimate)
  std::size_t dropped = 0, beyond = 0;
  /// Copies of the rays and hit keys of each half in processing order: read
  /// sequentially (through an index order, the ray loads were ~10% of a
  /// half's time in cache misses).
  std::vector<IntRay> far_rays, near_rays;
  std::vector<CellKey> far_hits, near_hits;
};

/// Waiting step of a spin loop: a few hundred CPU pause hints first (the
/// other thread is usually microseconds away, and a system call costs about
/// as much on this virtualised machine), then yield, so that on a busy
/// machine the waiting thread gives its core to whoever is runnable.
inline void backoff(int spin) {
  if (spin < 256) {
#if defined(__x86_64__) || defined(__i386__)
    __builtin_ia32_pause();
#endif
  } else {
    std::this_thread::yield();
  }
}

/// The persistent second thread of integrate() with num_threads = 2. Why not
/// a std::thread per scan: creating and joining one costs ~0.1 ms on an idle
/// machine and, on a loaded one, the new thread waits for the scheduler like
/// any other (and each new thread's allocations went to a fresh malloc
/// arena). The thread starts on the first post() and sleeps on a condition
/// variable between jobs; the destructor stops and joins it. One job at a
/// time, posted and waited for by the same (integrating) thread.
class IntegrateWorker {
 public:
  IntegrateWorker() = default;
  IntegrateWorker(const IntegrateWorker&) = delete;
  IntegrateWorker& operator=(const IntegrateWorker&) = delete;
  ~IntegrateWorker() {
    if (!thread_.joinable()) return;
    {
      std::lock_guard<std::mutex> lk(m_);
      stop_ = true;
    }
    cv_.notify_one();
    thread_.join();
  }

  /// Hands fn(ctx) to the worker thread (fn must not throw). False when no
  /// thread could be started (then nothing was posted).
  bool post(void (*fn)(void*), void* ctx) {
    if (!thread_.joinable()) {
      try {
        thread_ = std::thread([this] { loop(); });
      } catch (const std::system_error&) {
        return false;
      }
    }
    {
      std::lock_guard<std::mutex> lk(m_);
      fn_ = fn;
      ctx_ = ctx;
      ++posted_;
    }
    cv_.notify_one();
    return true;
  }

  /// Returns once the last posted job has returned; everything the job wrote
  /// is then visible to the caller (release/acquire on finished_).
  void wait() const {
    for (int spin = 0; finished_.load(std::memory_order_acquire) != posted_; ++spin) backoff(spin);
  }

 private:
  void loop() {
    std::uint64_t seen = 0;
    while (true) {
      void (*fn)(void*) = nullptr;
      void* ctx = nullptr;
      {
        std::unique_lock<std::mutex> lk(m_);
        cv_.wait(lk, [&] { return stop_ || posted_ != seen; });
        if (stop_) return;  // only set while no job is pending (the grid is being destroyed)
        seen = posted_;
        fn = fn_;
        ctx = ctx_;
      }
      fn(ctx);
      finished_.store(seen, std::memory_order_release);
    }
  }

  std::mutex m_;
  std::condition_variable cv_;
  void (*fn_)(void*) = nullptr;  ///< guarded by m_
  void* ctx_ = nullptr;          ///< guarded by m_
  /// Jobs posted; written under m_ by the posting thread only, which may
  /// therefore read it without the lock.
  std::uint64_t posted_ = 0;
  bool stop_ = false;  ///< guarded by m_
  alignas(64) std::atomic<std::uint64_t> finished_{0};  ///< jobs returned
  std::thread thread_;
};

struct IntegrateScratch {
  std::vector<std::uint64_t> order, tmp;    ///< (direction key << 32) | point index
  PrepPart part[kPrepBlocks];
  std::vector<Remainder> rem;               ///< per far ray (part 0's, then part 1's)
  MapChange far_change;                     ///< the far half's records, appended after the near half's
  HalfWorker near_w, far_w;
  /// Last member: destroyed (stopped and joined) first.
  IntegrateWorker worker;
};

}  // namespace detail

const char* toString(CellState s) {
  switch (s) {
    case CellState::Unknown: return "Unknown";
    case CellState::Free: return "Free";
    case CellState::Occupied: return "Occupied";
  }
  return "?";
}

void OccupancyGridParams::validate() const {
  BUBBLE_CHECK_PARAM(std::isfinite(resolution_m) && resolution_m > 0.0 && resolution_m <= 10.0,
                     "OccupancyGridParams.resolution_m", resolution_m);
  BUBBLE_CHECK_PARAM(std::isfinite(max_range_m) && max_range_m > 0.0 && max_range_m <= 1000.0,
                     "OccupancyGridParams.max_range_m", max_range_m);
  BUBBLE_CHECK_PARAM(prob_hit > 0.5 && prob_hit < 1.0, "OccupancyGridParams.prob_hit", prob_hit);
  BUBBLE_CHECK_PARAM(prob_miss > 0.0 && prob_miss < 0.5, "OccupancyGridParams.prob_miss", prob_miss);
  BUBBLE_CHECK_PARAM(clamp_min_prob > 0.0 && clamp_min_prob < 0.5, "OccupancyGridParams.clamp_min_prob",
                     clamp_min_prob);
  BUBBLE_CHECK_PARAM(clamp_max_prob > 0.5 && clamp_max_prob < 1.0, "OccupancyGridParams.clamp_max_prob",
                     clamp_max_prob);
  BUBBLE_CHECK_PARAM(occupied_threshold_prob >= clamp_min_prob && occupied_threshold_prob < clamp_max_prob,
                     "OccupancyGridParams.occupied_threshold_prob", occupied_threshold_prob);
  BUBBLE_CHECK_PARAM(early_termination_cells >= 0 && early_termination_cells <= 1000,
                     "OccupancyGridParams.early_termination_cells", early_termination_cells);
  BUBBLE_CHECK_PARAM(std::isfinite(free_space_range_m) && free_space_range_m >= 0.0 && free_space_range_m <= 1000.0,
                     "OccupancyGridParams.free_space_range_m", free_space_range_m);
  BUBBLE_CHECK_PARAM(num_threads >= 1 && num_threads <= 2, "OccupancyGridParams.num_threads", num_threads);
}

OccupancyGrid::OccupancyGrid(const OccupancyGridParams& params) : params_(params) {
  params_.validate();
  inv_res_ = 1.0 / params_.resolution_m;
  l_hit_ = logit(params_.prob_hit);
  l_miss_ = logit(params_.prob_miss);
  l_min_ = logit(params_.clamp_min_prob);
  l_max_ = logit(params_.clamp_max_prob);
  l_occ_ = logit(params_.occupied_threshold_prob);
  // 8-bit fixed point spanning the clamping range.
  scale_ = 127.0f / std::max(std::abs(l_min_), std::abs(l_max_));
  const auto q = [&](float l) { return static_cast<int>(std::lround(l * scale_)); };
  q_min_ = q(l_min_);
  q_max_ = q(l_max_);
  q_hit_ = std::max(1, q(l_hit_));
  q_miss_ = std::min(-1, q(l_miss_));
  q_occ_ = q(l_occ_);
  // Report the values actually applied.
  l_min_ = q_min_ / scale_;
  l_max_ = q_max_ / scale_;
  l_hit_ = q_hit_ / scale_;
  l_miss_ = q_miss_ / scale_;
  l_occ_ = q_occ_ / scale_;
}

OccupancyGrid::~OccupancyGrid() = default;
OccupancyGrid::OccupancyGrid(OccupancyGrid&&) noexcept = default;
OccupancyGrid& OccupancyGrid::operator=(OccupancyGrid&&) noexcept = default;

OccupancyGrid::OccupancyGrid(const OccupancyGrid& o)
    : params_(o.params_),
      inv_res_(o.inv_res_),
      l_hit_(o.l_hit_),
      l_miss_(o.l_miss_),
      l_min_(o.l_min_),
      l_max_(o.l_max_),
      l_occ_(o.l_occ_),
      table_(o.table_),
      known_cells_(o.known_cells_),
      scale_(o.scale_),
      q_hit_(o.q_hit_),
      q_miss_(o.q_miss_),
      q_min_(o.q_min_),
      q_max_(o.q_max_),
      q_occ_(o.q_occ_),
      scan_count_(o.scan_count_),
      split_far_bias_(o.split_far_bias_) {
  chunks_.reserve(o.chunks_.size());
  pools_[0].reserve(o.chunks_.size());
  for (const detail::GridChunk* c : o.chunks_) chunks_.push_back(new (pools_[0].allocate()) detail::GridChunk(*c));
}

OccupancyGrid& OccupancyGrid::operator=(const OccupancyGrid& o) {
  if (this != &o) {
    OccupancyGrid tmp(o);
    *this = std::move(tmp);
  }
  return *this;
}

bool OccupancyGrid::coordToKeyChecked(const Vec3d& p, CellKey& key) const {
  if (!p.allFinite()) return false;
  const double lim = static_cast<double>(detail::kKeyLimit - 1);
  const Vec3d q = p * inv_res_;
  for (int i = 0; i < 3; ++i)
    if (!(std::floor(q[i]) > -lim && std::floor(q[i]) < lim)) return false;
  key = coordToKey(p);
  return true;
}

Aabb OccupancyGrid::cellBox(const CellKey& k) const {
  const double r = params_.resolution_m;
  const Vec3d mn(k.x * r, k.y * r, k.z * r);
  return Aabb(mn, mn + Vec3d::Constant(r));
}

CellState OccupancyGrid::state(const Vec3d& p) const {
  CellKey k;
  if (!coordToKeyChecked(p, k)) return CellState::Unknown;
  return state(k);
}

float OccupancyGrid::logOdds(const CellKey& k) const {
  const detail::GridChunk* c = findChunk(k);
  if (!c) return 0.0f;
  const int i = detail::localIndexOfKey(k.x, k.y, k.z);
  return detail::cellState(c->cell[i]) == kUnknown ? 0.0f : detail::cellLogOddsQ(c->cell[i]) / scale_;
}

bool OccupancyGrid::isOccupiedInflated(const Vec3d& p, double radius_m) const {
  CellKey c;
  if (!coordToKeyChecked(p, c)) return false;
  const double r = std::max(0.0, radius_m);
  const CellKey lo = coordToKey(p - Vec3d::Constant(r));
  const CellKey hi = coordToKey(p + Vec3d::Constant(r));
  const double r2 = r * r;
  const double res = params_.resolution_m;
  Accessor acc(*this);
  for (std::int32_t x = lo.x; x <= hi.x; ++x) {
    const double dx = std::max({0.0, x * res - p.x(), p.x() - (x + 1) * res});
    for (std::int32_t y = lo.y; y <= hi.y; ++y) {
      const double dy = std::max({0.0, y * res - p.y(), p.y() - (y + 1) * res});
      if (dx * dx + dy * dy > r2) continue;
      for (std::int32_t z = lo.z; z <= hi.z; ++z) {
        const double dz = std::max({0.0, z * res - p.z(), p.z() - (z + 1) * res});
        if (dx * dx + dy * dy + dz * dz > r2) continue;
        if (acc.state(x, y, z) == CellState::Occupied) return true;
      }
    }
  }
  return false;
}

OccupancyGrid::RayHit OccupancyGrid::castRay(const Vec3d& from, const Vec3d& to, bool unknown_blocks) const {
  RayHit hit;
  // coordToKeyChecked on both end points, inline: floor(v) > -lim and
  // floor(v) < lim with lim an integer is v >= 1 - lim and v < lim (false
  // for NaN and +-inf). The failure path calls the real thing so that
  // hit.key is what it always was.
  const double lim = static_cast<double>(detail::kKeyLimit - 1);
  double A[3], B[3];
  bool in_range = true;
  for (int i = 0; i < 3; ++i) {
    A[i] = from[i] * inv_res_;
    B[i] = to[i] * inv_res_;
    in_range = in_range && A[i] >= 1.0 - lim && A[i] < lim && B[i] >= 1.0 - lim && B[i] < lim;
  }
  if (!in_range) {
    CellKey ka, kb;
    if (!coordToKeyChecked(from, ka) || !coordToKeyChecked(to, kb)) {
      hit.blocked = true;
      hit.state = CellState::Unknown;
      hit.point = from;
      hit.key = ka;
      return hit;
    }
  }
  // The cells of detail::Dda(from, to, inv_res_), visited in the same order
  // (same set-up arithmetic term by term, same axis choice: the lowest t_max
  // among the axes with steps left, ties to the lower axis), so the answer,
  // the hit key and the hit point are those of the DDA walk. Only the cell
  // lookup is cheaper: the chunk's Free / Occupied bitsets, the local index
  // stepped incrementally and the chunk looked up only when the walk crosses
  // into another one (session 5: castRay from the sampling viewpoint
  // generator was half of a FUEL-style plan's CPU time).
  constexpr double kInf = std::numeric_limits<double>::infinity();
  const detail::Dda d(from, to, inv_res_);
  // An exhausted axis gets t = inf: with steps left on another axis its t
  // is finite (a step on an axis needs |D| > 2^-52 or an endpoint within
  // 1e-300 of 0, where t_max stays finite and only t_delta may overflow,
  // which matters only once that axis is exhausted), so "lowest t, ties to
  // the lower axis" picks the axis Dda::advance picks.
  double tx = d.t_max[0], ty = d.t_max[1], tz = d.t_max[2];
  const double dx = d.t_delta[0], dy = d.t_delta[1], dz = d.t_delta[2];
  std::int64_t rx = d.remaining[0], ry = d.remaining[1], rz = d.remaining[2];
  std::int64_t total = rx + ry + rz;
  int lx = d.key[0] & detail::kChunkMask, ly = d.key[1] & detail::kChunkMask, lz = d.key[2] & detail::kChunkMask;
  const int sx = d.step[0], sy = d.step[1], sz = d.step[2];
  std::int32_t kx = d.key[0], ky = d.key[1], kz = d.key[2];
  double t_entry = 0.0;
  // A missing chunk is all Unknown: zero bitsets.
  static const std::uint64_t kNoBits[detail::kChunkWords] = {};
  const std::uint64_t* occ = kNoBits;
  const std::uint64_t* fre = kNoBits;
  const auto load = [&]() {
    const detail::GridChunk* c = findChunkPacked(detail::chunkOfKey(kx, ky, kz));
    occ = c != nullptr ? c->occ_bits : kNoBits;
    fre = c != nullptr ? c->free_bits : kNoBits;
  };
  load();
  int li = detail::localIndex(lx, ly, lz);
  const auto finish = [&](bool blocked, CellState s) {
    hit.blocked = blocked;
    hit.key = CellKey(kx, ky, kz);
    hit.point = blocked ? Vec3d(from + std::min(1.0, std::max(0.0, t_entry)) * (to - from)) : to;
    hit.state = s;
    return hit;
  };
  for (;;) {
    const int w = li >> 6;
    const std::uint64_t b = std::uint64_t{1} << (li & 63);
    if (occ[w] & b) return finish(true, CellState::Occupied);
    const bool is_free = (fre[w] & b) != 0;
    if (unknown_blocks && !is_free) return finish(true, CellState::Unknown);
    if (total == 0) return finish(false, is_free ? CellState::Free : CellState::Unknown);
    --total;
    if (tx <= ty && tx <= tz) {
      t_entry = tx;
      tx = --rx == 0 ? kInf : tx + dx;
      kx += sx;
      lx += sx;
      li += sx * (1 << (2 * detail::kChunkBits));
      if (lx & ~detail::kChunkMask) {
        lx &= detail::kChunkMask;
        load();
        li = detail::localIndex(lx, ly, lz);
      }
    } else if (ty <= tz) {
      t_entry = ty;
      ty = --ry == 0 ? kInf : ty + dy;
      ky += sy;
      ly += sy;
      li += sy * (1 << detail::kChunkBits);
      if (ly & ~detail::kChunkMask) {
        ly &= detail::kChunkMask;
        load();
        li = detail::localIndex(lx, ly, lz);
      }
    } else {
      t_entry = tz;
      tz = --rz == 0 ? kInf : tz + dz;
      kz += sz;
      lz += sz;
      li += sz;
      if (lz & ~detail::kChunkMask) {
        lz &= detail::kChunkMask;
        load();
        li = detail::localIndex(lx, ly, lz);
      }
    }
  }
}

detail::GridChunk* OccupancyGrid::chunkForWrite(std::uint64_t packed) {
  std::uint32_t i = table_.find(packed);
  if (i != detail::ChunkTable::kNone) return chunks_[i];
  if (chunks_.capacity() == chunks_.size()) chunks_.reserve(2 * chunks_.size() + 16);
  detail::GridChunk* c = pools_[0].allocate();
  c->stamp_since = scan_count_;
  detail::unpackChunk(packed, c->cx, c->cy, c->cz);
  i = static_cast<std::uint32_t>(chunks_.size());
  table_.insert(packed, i);
  chunks_.push_back(c);
  return c;
}

void OccupancyGrid::setCellState(const CellKey& k, CellState s) {
  BUBBLE_CHECK_PARAM(keyInRange(k), "OccupancyGrid::setCellState key", static_cast<long long>(k.x));
  if (s == CellState::Unknown) {
    const std::uint32_t ci = table_.find(detail::chunkOfKey(k.x, k.y, k.z));
    if (ci == detail::ChunkTable::kNone) return;
    detail::GridChunk& c = *chunks_[ci];
    const int i = detail::localIndexOfKey(k.x, k.y, k.z);
    if (detail::cellState(c.cell[i]) != kUnknown) {
      c.cell[i] = static_cast<std::uint16_t>(c.cell[i] & detail::kStampMask);
      detail::setStateBits(c, i, kUnknown);
      --c.known;
      --known_cells_;
    }
    return;
  }
  setCellLogOdds(k, s == CellState::Occupied ? l_max_ : l_min_);
}

void OccupancyGrid::setCellLogOdds(const CellKey& k, float lo) {
  BUBBLE_CHECK_PARAM(keyInRange(k), "OccupancyGrid::setCellLogOdds key", static_cast<long long>(k.x));
  BUBBLE_CHECK_PARAM(std::isfinite(lo), "OccupancyGrid::setCellLogOdds logodds", lo);
  detail::GridChunk& c = *chunkForWrite(detail::chunkOfKey(k.x, k.y, k.z));
  const int i = detail::localIndexOfKey(k.x, k.y, k.z);
  const int q = std::min(q_max_, std::max(q_min_, static_cast<int>(std::lround(lo * scale_))));
  if (detail::cellState(c.cell[i]) == kUnknown) {
    ++c.known;
    ++known_cells_;
  }
  c.cell[i] = packCell(q, q > q_occ_ ? kOcc : kFree, c.cell[i]);
  detail::setStateBits(c, i, q > q_occ_ ? kOcc : kFree);
}

std::size_t OccupancyGrid::memoryBytes() const {
  return pools_[0].memoryBytes() + pools_[1].memoryBytes() + chunks_.capacity() * sizeof(void*) +
         table_.memoryBytes() + sizeof(*this);
}

Aabb OccupancyGrid::knownBounds() const {
  Aabb box;
  for (const auto& cp : chunks_) {
    if (cp->known == 0) continue;
    const detail::GridChunk& c = *cp;
    std::int32_t mn[3] = {detail::kChunkDim, detail::kChunkDim, detail::kChunkDim}, mx[3] = {-1, -1, -1};
    for (int i = 0; i < detail::kChunkCells; ++i) {
      if (detail::cellState(c.cell[i]) == kUnknown) continue;
      const int l[3] = {i >> (2 * detail::kChunkBits), (i >> detail::kChunkBits) & detail::kChunkMask,
                        i & detail::kChunkMask};
      for (int a = 0; a < 3; ++a) {
        mn[a] = std::min(mn[a], l[a]);
        mx[a] = std::max(mx[a], l[a]);
      }
    }
    const CellKey lo(c.cx * detail::kChunkDim + mn[0], c.cy * detail::kChunkDim + mn[1],
                     c.cz * detail::kChunkDim + mn[2]);
    const CellKey hi(c.cx * detail::kChunkDim + mx[0], c.cy * detail::kChunkDim + mx[1],
                     c.cz * detail::kChunkDim + mx[2]);
    box.expand(cellBox(lo));
    box.expand(cellBox(hi));
  }
  return box;
}

void OccupancyGrid::clear() {
  chunks_.clear();
  pools_[0].release();
  pools_[1].release();
  if (scratch_) {
    scratch_->near_w.fresh.clear();
    scratch_->far_w.fresh.clear();
  }
  table_.clear();
  known_cells_ = 0;
  scan_count_ = 0;
  split_far_bias_ = 1.0;
}

// ---- integration -------------------------------------------------------------

namespace {

/// CPU time of the calling thread [s] (POSIX).
double threadCpuSeconds() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

/// Spreads the low 10 bits of v to the even bits of a 20-bit word.
inline std::uint32_t spreadBits10(std::uint32_t v) {
  v &= 0x3ffu;
  v = (v | (v << 8)) & 0x00ff00ffu;
  v = (v | (v << 4)) & 0x0f0f0f0fu;
  v = (v | (v << 2)) & 0x33333333u;
  v = (v | (v << 1)) & 0x55555555u;
  return v;
}

/// Direction key: cube-map face (0..5) and the Morton code of the 1024 x 1024
/// face coordinates, so rays sorted by it sweep the scan in small patches.
inline std::uint32_t directionKey(const Vec3d& d) {
  const double ax = std::abs(d.x()), ay = std::abs(d.y()), az = std::abs(d.z());
  int face;
  double m, u, v;
  if (ax >= ay && ax >= az) {
    face = d.x() < 0 ? 1 : 0, m = ax, u = d.y(), v = d.z();
  } else if (ay >= az) {
    face = d.y() < 0 ? 3 : 2, m = ay, u = d.x(), v = d.z();
  } else {
    face = d.z() < 0 ? 5 : 4, m = az, u = d.x(), v = d.y();
  }
  if (!(m > 0.0)) return 0;
  const auto q = [](double t) {
    return static_cast<std::uint32_t>(std::min(1023.0, std::max(0.0, (t + 1.0) * 512.0)));
  };
  return (static_cast<std::uint32_t>(face) << 20) | spreadBits10(q(u / m)) | (spreadBits10(q(v / m)) << 1);
}

/// Stable LSD radix sort of (key << 32 | index) words by their 23-bit key.
void radixSortByKey(std::vector<std::uint64_t>& a, std::vector<std::uint64_t>& tmp) {
  tmp.resize(a.size());
  for (int pass = 0; pass < 3; ++pass) {
    const int shift = 32 + 8 * pass;
    std::size_t count[257] = {0};
    for (const std::uint64_t v : a) ++count[((v >> shift) & 0xff) + 1];
    for (int b = 0; b < 256; ++b) count[b + 1] += count[b];
    for (const std::uint64_t v : a) tmp[count[(v >> shift) & 0xff]++] = v;
    a.swap(tmp);
  }
}

/// Appends src to dst.
template <class T>
void append(std::vector<T>& dst, const std::vector<T>& src) {
  dst.insert(dst.end(), src.begin(), src.end());
}

}  // namespace

MapChange OccupancyGrid::integrate(const PointCloud& cloud) {
  MapChange change;
  integrate(cloud, change);
  return change;
}

void OccupancyGrid::integrate(const PointCloud& cloud, MapChange& change) {
  const Vec3d& o = cloud.origin();
  BUBBLE_CHECK_PARAM(o.allFinite(), "PointCloud.sensor_pose.position", o.norm());
  const double lim = static_cast<double>(detail::kKeyLimit) * params_.resolution_m - params_.max_range_m -
                     4.0 * params_.resolution_m;
  BUBBLE_CHECK_PARAM(o.cwiseAbs().maxCoeff() < lim, "PointCloud.sensor_pose.position (outside key range)",
                     o.cwiseAbs().maxCoeff());
  change.bbox = Aabb();
  change.changed_cells.clear();
  change.newly_occupied.clear();
  change.newly_freed.clear();
  change.points_integrated = change.points_dropped_nonfinite = change.points_beyond_range = 0;
  change.cells_visited = 0;
  change.changed_chunks.clear();
  integrateImpl(cloud, change);
}

void OccupancyGrid::integrateImpl(const PointCloud& cloud, MapChange& change) {
  const double t_start = threadCpuSeconds();
  ++scan_count_;
  if (!scratch_) scratch_ = std::make_unique<detail::IntegrateScratch>();
  detail::IntegrateScratch& S = *scratch_;
  const Vec3d o = cloud.origin();
  const CellKey ok = coordToKey(o);
  const double max_r = params_.max_range_m;
  const double free_r = freeSpaceRange();

  // Rays: end points within max range are hits; beyond the free-space range a
  // ray clears only its first free_r metres (its cut start cell is a free
  // cell); beyond max range no hit is marked. The first pass (phase A) only
  // computes the direction keys (and every 16th ray for the split
  // estimate); the rays themselves are built after the sort (phase C), in
  // processing order, from the cloud (12 bytes a point) instead of being
  // gathered from a 56-byte ray array in sorted order (~1 ms a scan in cache
  // misses). Both phases come in two parts, on two threads when asked.
  const auto makeRay = [&](const Vec3d& p, const Vec3d& d, double dist) {
    detail::IntRay r;
    r.has_hit = dist <= max_r;
    r.start = dist > free_r ? Vec3d(o + d * (free_r / dist)) : p;
    r.start_key = coordToKey(r.start);
    r.hit_key = r.has_hit ? coordToKey(p) : r.start_key;
    r.skip_first = r.has_hit && dist <= free_r;
    return r;
  };
  const std::size_t n_points = cloud.points.size();
  constexpr int kBlocks = detail::kPrepBlocks;
  const auto phaseA = [&](int part) {
    detail::PrepPart& P = S.part[part];
    P.order.clear();
    P.sample.clear();
    P.dropped = 0;
    const std::size_t b = n_points * part / kBlocks, e = n_points * (part + 1) / kBlocks;
    P.order.reserve(e - b);
    for (std::size_t i = b; i < e; ++i) {
      const Vec3f& pf = cloud.points[i];
      if (!pf.allFinite()) {
        ++P.dropped;
        continue;
      }
      const Vec3d p = pf.cast<double>();
      const Vec3d d = p - o;
      if ((i & 15) == 0) P.sample.push_back(makeRay(p, d, d.norm()));
      P.order.push_back((static_cast<std::uint64_t>(directionKey(d)) << 32) | i);
    }
  };

  // Split plane: a chunk boundary on one axis (within max range of the
  // sensor) that best balances the estimated cost of the far side against
  // the near side (which also gets the far rays' remainders). A cell step
  // costs more the likelier the cell is new to this scan: near the sensor the
  // rays are denser than the cells and share them (early termination),
  // beyond r0 (where the ray spacing reaches one cell) nearly every step is
  // a new cell. The cost density along a ray is modelled as
  // w(r) = min(1, r / r0) (cumulative W below; a quadratic ramp, the solid
  // angle argument, put too little on the near side: measured 12.6 vs 15.7
  // ms halves). r0 is estimated from the rays per steradian (occupied bins
  // of a coarse direction map). Every 16th point is enough for the estimate.
  // The split depends only on the scan, never on num_threads.
  int split_axis = 0;
  std::int32_t plane = 0;
  double est_far = 0.0, est_near = 0.0;  // the estimate at the chosen plane
  bool far_is_above = true;
  const double res = params_.resolution_m;
  const auto decideSplit = [&] {
    S.order.clear();
    change.points_dropped_nonfinite = 0;
    for (const detail::PrepPart& P : S.part) {
      append(S.order, P.order);
      change.points_dropped_nonfinite += P.dropped;
    }
    change.points_integrated = S.order.size();
    radixSortByKey(S.order, S.tmp);
    double r0 = 1.0;
    {
      std::vector<std::uint64_t>& bins = S.tmp;
      bins.assign(6 * 1024 / 64, 0);
      for (const std::uint64_t w : S.order) {
        const std::uint32_t key = static_cast<std::uint32_t>(w >> 32);
        const std::uint32_t b = ((key >> 20) << 10) | ((key >> 10) & 0x3ffu);  // face, 32 x 32 Morton bins
        bins[b >> 6] |= 1ull << (b & 63);
      }
      std::size_t occupied = 0;
      for (const std::uint64_t w : bins) occupied += static_cast<std::size_t>(__builtin_popcountll(w));
      const double sr = 4.0 * M_PI * static_cast<double>(std::max<std::size_t>(occupied, 1)) / (6.0 * 1024.0);
      r0 = std::max(res, res * std::sqrt(static_cast<double>(S.order.size()) / sr));
    }
    const auto W = [r0](double r) { return r < r0 ? r * r / (2.0 * r0) : r0 / 2.0 + (r - r0); };
    constexpr int kMaxK = 24;
    const int K = std::min(kMaxK, static_cast<int>(std::ceil(max_r * inv_res_ / detail::kChunkDim)) + 2);
    double far_est[3][2 * kMaxK + 1] = {};
    double total_est = 0.0;
    const std::int32_t okv[3] = {ok.x, ok.y, ok.z};
    const std::int32_t ocv[3] = {ok.x >> detail::kChunkBits, ok.y >> detail::kChunkBits,
                                 ok.z >> detail::kChunkBits};
    for (const detail::PrepPart& P : S.part)
      for (const detail::IntRay& ray : P.sample) {
        const Vec3d d = ray.start - o;
        const double len = d.norm();
        if (!(len > 0.0)) continue;
        const double wl = W(len) * (std::abs(d.x()) + std::abs(d.y()) + std::abs(d.z())) / len;  // x cells per metre
        total_est += wl;
        const std::int32_t kv[3] = {ray.start_key.x, ray.start_key.y, ray.start_key.z};
        for (int a = 0; a < 3; ++a) {
          const std::int32_t e = kv[a];
          if (e == okv[a] || std::abs(d[a]) < 1e-12) continue;
          const auto farCost = [&](std::int32_t B) {  // cost of the part beyond the plane at cell boundary B
            const double rc = len * std::min(1.0, std::max(0.0, (B * res - o[a]) / d[a]));
            return (W(len) - W(rc)) * wl / W(len);
          };
          if (e > okv[a]) {  // boundaries B = (oc + k) * 16 with ok < B <= e, k >= 1
            const int kmax = std::min(K, (e >> detail::kChunkBits) - ocv[a]);
            for (int kk = 1; kk <= kmax; ++kk)
              far_est[a][kk + kMaxK] += farCost((ocv[a] + kk) * detail::kChunkDim);
          } else {  // boundaries e < B <= ok, k <= 0
            const int kmin = std::max(-K + 1, (e >> detail::kChunkBits) + 1 - ocv[a]);
            for (int kk = kmin; kk <= 0; ++kk) far_est[a][kk + kMaxK] += farCost((ocv[a] + kk) * detail::kChunkDim);
          }
        }
      }
    // split_far_bias_: how much more a unit of estimated far-side work cost
    // than a unit of near-side work in the previous scans (below).
    int split_k = 1;
    double best = std::numeric_limits<double>::infinity();
    const double bias = split_far_bias_;
    for (int a = 0; a < 3; ++a)
      for (int kk = -K + 1; kk <= K; ++kk) {
        const double f = far_est[a][kk + kMaxK];
        const double cost = std::max(bias * f, total_est - f);
        if (cost < best) best = cost, split_axis = a, split_k = kk, est_far = f, est_near = total_est - f;
      }
    plane = (ocv[split_axis] + split_k) * detail::kChunkDim;
    far_is_above = split_k >= 1;
  };
  const auto isFar = [&](const CellKey& k) {
    const std::int32_t v = split_axis == 0 ? k.x : split_axis == 1 ? k.y : k.z;
    return far_is_above ? v >= plane : v < plane;
  };
  const auto phaseC = [&](int part) {
    detail::PrepPart& P = S.part[part];
    P.far_rays.clear(), P.near_rays.clear(), P.far_hits.clear(), P.near_hits.clear();
    P.beyond = 0;
    const std::size_t m = S.order.size();
    const std::size_t b = m * part / kBlocks, e = m * (part + 1) / kBlocks;
    for (std::size_t j = b; j < e; ++j) {
      const Vec3d p = cloud.points[static_cast<std::uint32_t>(S.order[j] & 0xffffffffu)].cast<double>();
      const Vec3d d = p - o;
      const detail::IntRay r = makeRay(p, d, d.norm());
      if (!r.has_hit) ++P.beyond;
      (isFar(r.start_key) ? P.far_rays : P.near_rays).push_back(r);
      if (r.has_hit) (isFar(r.hit_key) ? P.far_hits : P.near_hits).push_back(r.hit_key);
    }
  };

  const std::uint16_t stamp = static_cast<std::uint16_t>(((scan_count_ % detail::kStampPeriod) + 1) << 2);
  MapChange& fc = S.far_change;
  detail::HalfWorker* workers[2] = {&S.near_w, &S.far_w};
  MapChange* outs[2] = {&change, &fc};
  // After both phase C parts: remainder slots, the two halves' set-up.
  const auto finishPrepare = [&] {
    change.points_beyond_range = 0;
    std::size_t n_far = 0;
    for (const detail::PrepPart& P : S.part) {
      change.points_beyond_range += P.beyond;
      n_far += P.far_rays.size();
    }
    S.rem.resize(n_far);
    fc.changed_cells.clear();
    fc.newly_occupied.clear();
    fc.newly_freed.clear();
    fc.changed_chunks.clear();
    for (int w = 0; w < 2; ++w) {
      detail::HalfWorker& hw = *workers[w];
      hw.table = &table_;
      hw.chunks = &chunks_;
      hw.pool = &pools_[w];
      hw.out = outs[w];
      hw.stamp = stamp;
      hw.scan = scan_count_;
      hw.q_hit = q_hit_, hw.q_miss = q_miss_, hw.q_min = q_min_, hw.q_max = q_max_, hw.q_occ = q_occ_;
      hw.res = params_.resolution_m;
      hw.early = params_.early_termination_cells;
      hw.begin();
    }
  };

  // Hits first on each side, so that a hit takes precedence over any miss of
  // the same scan (OctoMap's rule) and rays passing through another ray's end
  // cell do not clear it: a side's hit cells are all on that side.
  std::atomic<std::size_t> far_done{0};
  std::atomic<bool> far_failed{false};  // the far half threw (bad_alloc) on the worker: stop, rethrow
  double far_cpu_on_main = 0.0;         // far half run by this thread (taken over), excluded from near_half_s
  const auto runFar = [&] {
    const double t0 = threadCpuSeconds();
    detail::HalfWorker& hw = S.far_w;
    for (const detail::PrepPart& P : S.part)
      for (const CellKey& k : P.far_hits) hw.hit(k);
    std::size_t j = 0;
    for (const detail::PrepPart& P : S.part)
      for (const detail::IntRay& r : P.far_rays) {
        detail::Remainder& rm = S.rem[j];
        rm.walk = detail::Walk(r.start, o, inv_res_);
        rm.run = 0;
        rm.valid = hw.trace<true>(rm.walk, r.skip_first, rm.run, split_axis, plane, far_is_above);
        // Released in batches of 32: a store per ray would bounce the
        // counter's cache line between the two threads 10^4 times a scan.
        if ((++j & 31) == 0) far_done.store(j, std::memory_order_release);
      }
    far_done.store(j, std::memory_order_release);
    change.cpu.far_half_s = threadCpuSeconds() - t0;
  };
  // Who runs the far half: the worker claims it when it gets there; if it
  // has not when this thread has finished its own near rays (the worker was
  // descheduled on a busy machine, or is slow to wake), this thread takes it
  // over, so a late worker never costs more than one thread would. The
  // halves write disjoint chunks and records, so who runs which (and when)
  // does not change the result.
  enum : int { kFarFree = 0, kFarWorker = 1, kFarMain = 2 };
  std::atomic<int> far_owner{kFarFree};
  const auto runNear = [&] {
    const double t0 = threadCpuSeconds();
    detail::HalfWorker& hw = S.near_w;
    for (const detail::PrepPart& P : S.part)
      for (const CellKey& k : P.near_hits) hw.hit(k);
    for (const detail::PrepPart& P : S.part)
      for (const detail::IntRay& r : P.near_rays) {
        detail::Walk walk(r.start, o, inv_res_);
        int run = 0;
        hw.trace<false>(walk, r.skip_first, run, 0, 0, false);
      }
    int free_slot = kFarFree;
    if (far_owner.load(std::memory_order_relaxed) == kFarFree &&
        far_owner.compare_exchange_strong(free_slot, kFarMain, std::memory_order_acq_rel)) {
      const double tf = threadCpuSeconds();
      runFar();
      far_cpu_on_main = threadCpuSeconds() - tf;
    }
    // The far rays' near-side remainders, in far order, as the far half
    // releases them.
    std::size_t avail = 0;  // remainders known to be released
    for (std::size_t j = 0; j < S.rem.size(); ++j) {
      if (j >= avail) {
        for (int spin = 0; (avail = far_done.load(std::memory_order_acquire)) <= j; ++spin) detail::backoff(spin);
        if (far_failed.load(std::memory_order_acquire)) break;
      }
      detail::Remainder& rm = S.rem[j];
      if (rm.valid) hw.trace<false>(rm.walk, false, rm.run, 0, 0, false);
    }
    change.cpu.near_half_s = threadCpuSeconds() - t0 - far_cpu_on_main;
  };

  // Blocks of phases A and C are claimed by whichever thread is free.
  std::atomic<int> a_next{0}, a_done{0}, c_next{0}, c_done{0};
  const auto claimA = [&] {
    for (int b; (b = a_next.fetch_add(1, std::memory_order_relaxed)) < kBlocks;) {
      phaseA(b);
      a_done.fetch_add(1, std::memory_order_release);
    }
  };
  const auto claimC = [&] {
    for (int b; (b = c_next.fetch_add(1, std::memory_order_relaxed)) < kBlocks;) {
      phaseC(b);
      c_done.fetch_add(1, std::memory_order_release);
    }
  };

  // Two threads: both claim phase A blocks; this thread decides the split
  // (main_stage 1), both claim phase C blocks, this thread sets the halves
  // up (main_stage 2), then the worker runs the far half (unless this thread
  // took it over) and this thread the near half. main_stage -1: this thread
  // failed, the worker stops. The worker is the grid's persistent thread
  // (detail::IntegrateWorker): the job below is handed to it through a
  // mutex and condition variable (it sleeps between scans), and this thread
  // waits for the job to return before anything the job refers to goes out
  // of scope.
  std::atomic<int> main_stage{0};
  std::exception_ptr err;
  const auto job = [&] {
    const auto waitMain = [&](int stage) {
      int s;
      for (int spin = 0; (s = main_stage.load(std::memory_order_acquire)) < stage && s >= 0; ++spin)
        detail::backoff(spin);
      return s >= 0;
    };
    try {
      claimA();
      if (!waitMain(1)) return;
      claimC();
      if (!waitMain(2)) return;
      int free_slot = kFarFree;
      if (far_owner.compare_exchange_strong(free_slot, kFarWorker, std::memory_order_acq_rel)) runFar();
    } catch (...) {
      err = std::current_exception();
      far_failed.store(true, std::memory_order_release);
      far_done.store(std::numeric_limits<std::size_t>::max(), std::memory_order_release);
    }
  };
  using Job = decltype(job);
  const bool two = params_.num_threads >= 2 && n_points >= 2 &&
                   S.worker.post([](void* j) { (*static_cast<const Job*>(j))(); }, const_cast<void*>(static_cast<const void*>(&job)));
  if (two) {
    const auto waitBlocks = [&](const std::atomic<int>& done) {
      for (int spin = 0;
           done.load(std::memory_order_acquire) < kBlocks && !far_failed.load(std::memory_order_acquire); ++spin)
        detail::backoff(spin);
      return !far_failed.load(std::memory_order_acquire);
    };
    try {
      claimA();
      if (waitBlocks(a_done)) {
        decideSplit();
        main_stage.store(1, std::memory_order_release);
        claimC();
        if (waitBlocks(c_done)) {
          finishPrepare();
          change.cpu.prepare_s = threadCpuSeconds() - t_start;
          main_stage.store(2, std::memory_order_release);
          runNear();
        }
      }
    } catch (...) {
      main_stage.store(-1, std::memory_order_release);
      S.worker.wait();
      throw;
    }
    S.worker.wait();
    if (err) std::rethrow_exception(err);
  } else {
    claimA();
    decideSplit();
    claimC();
    finishPrepare();
    change.cpu.prepare_s = threadCpuSeconds() - t_start;
    far_owner.store(kFarMain, std::memory_order_relaxed);
    runFar();
    runNear();
  }
  const double t_merge = threadCpuSeconds();
  // Merge: the halves' new chunks (near first, each in creation order), the
  // far half's records after the near half's.
  for (detail::HalfWorker* hw : workers) {
    for (std::size_t i = 0; i < hw->fresh.size(); ++i) {
      table_.insert(hw->fresh_keys[i], static_cast<std::uint32_t>(chunks_.size()));
      chunks_.push_back(hw->fresh[i]);
    }
    hw->fresh.clear();
    known_cells_ += hw->known_delta;
  }
  const std::size_t near_changes = change.changed_cells.size();
  append(change.changed_cells, fc.changed_cells);
  append(change.newly_occupied, fc.newly_occupied);
  append(change.newly_freed, fc.newly_freed);
  append(change.changed_chunks, fc.changed_chunks);
  change.cells_visited = S.near_w.visits + S.far_w.visits;
  // Split feedback. The estimate above models where along a ray the work is
  // (ray density) but not what the grid already knows: in new space most
  // far-side steps also change a cell (Unknown -> Free), which costs ~2.5
  // steps (least-squares fit of the halves' thread CPU time to their visits
  // and changes over the benchmark's scans: 6.8 ms per 10^6 visits, 17 ms
  // per 10^6 changes), so there the far half came out 1.4-2.5x the near one.
  // The measured ratio (in those work units, counts only, so the same for 1
  // and 2 threads and deterministic) of actual to estimated far/near work
  // corrects the next scan's choice, smoothed over scans (geometric mean
  // with the previous bias) and clamped, since the ratio moves with the
  // split.
  {
    constexpr double kChangeCost = 2.5;  // in DDA visits
    const double work_near = static_cast<double>(S.near_w.visits) + kChangeCost * static_cast<double>(near_changes);
    const double work_far =
        static_cast<double>(S.far_w.visits) + kChangeCost * static_cast<double>(fc.changed_cells.size());
    if (est_far > 0.0 && est_near > 0.0 && work_near > 0.0 && work_far > 0.0) {
      const double ratio = (work_far / est_far) / (work_near / est_near);
      split_far_bias_ = std::min(3.0, std::max(1.0 / 3.0, std::sqrt(split_far_bias_ * ratio)));
    }
  }
  change.near_work = MapChange::HalfWork{S.near_w.visits, near_changes, S.near_w.fresh_keys.size()};
  change.far_work = MapChange::HalfWork{S.far_w.visits, fc.changed_cells.size(), S.far_w.fresh_keys.size()};
  if (!change.changed_cells.empty()) {
    const double r = params_.resolution_m;
    std::int32_t mn[3], mx[3];
    for (int a = 0; a < 3; ++a) {
      mn[a] = std::min(S.near_w.mn[a], S.far_w.mn[a]);
      mx[a] = std::max(S.near_w.mx[a], S.far_w.mx[a]);
    }
    change.bbox = Aabb(Vec3d(mn[0] * r, mn[1] * r, mn[2] * r),
                       Vec3d((mx[0] + 1) * r, (mx[1] + 1) * r, (mx[2] + 1) * r));
  }
  change.cpu.merge_s = threadCpuSeconds() - t_merge;
}

}  // namespace map
}  // namespace bubble
