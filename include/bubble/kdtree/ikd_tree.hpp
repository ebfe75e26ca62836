// bubble::kdtree — an incremental k-d tree for obstacle points (ikd-tree).
//
// Implements the ikd-Tree of Cai, Xu & Zhang, "ikd-Tree: An Incremental K-D
// Tree for Robotic Applications" (arXiv:2102.10808, 2021) from the paper:
// insertion with optional voxel down-sampling (Sec. III-C/D), lazy deletion
// of whole subtrees by flags (Sec. III-C), partial re-building of the
// topmost subtree that breaks the alpha-balance or alpha-deletion criterion
// (Sec. III-E, eq. 1-2), and k-NN / radius / box queries pruned by
// per-subtree bounding boxes of the live points (Sec. III-F).
//
// Departures from the paper, for speed on large maps (docs/kdtree.md): the
// points sit in leaf buckets of up to 96 (built with 48) instead of one per
// node; inserts are batches split down the tree; with down-sampling every
// split lies on a cube boundary, so a cube's points share one leaf and the
// leaf does the one-point-per-cube test (no search per point, no global
// cube map), in the same descent that inserts the points of new cubes; it
// compares 2-byte cube tags kept beside each leaf's points and reads only
// the point whose tag matches.
//
//   bubble::kdtree::IkdTree<bubble::Vec3f> tree;          // default params
//   tree.build(first_scan_points);
//   tree.insert(next_scan_points);                        // down-samples if asked
//   tree.removeBox(bubble::Aabb::around({5, 5, 1}, 0.75));
//   if (auto d = tree.nearestDistance({1.0, 2.0, 1.5})) { /* sphere radius *d */ }
//
// Threading: const member functions (queries) may run concurrently with each
// other; they use no shared scratch. Any non-const call needs exclusive
// access (no query may run during insert/remove/build/clear).
//
// Rebuilds run synchronously in the calling thread (the paper's optional
// second rebuild thread is not used: see docs/kdtree.md for the cost).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <functional>
#include <memory>
#include <new>
#include <limits>
#include <optional>
#include <type_traits>
#include <utility>
#include <vector>

#if defined(__linux__)
#include <sys/mman.h>
#endif
#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include "bubble/core/error.hpp"
#include "bubble/core/types.hpp"

namespace bubble {
namespace kdtree {

/// How the tree reads coordinates from a user point type without copying it
/// into ours. The primary template works for any struct with members x, y, z
/// of the same floating type (float or double), e.g. pcl::PointXYZ or
///   struct MyPoint { float x, y, z; std::uint8_t label; };
/// Specialise it for other layouts: provide `using Scalar = float|double;`,
/// `static Scalar coord(const Point&, int axis)` (axis 0..2) and
/// `static bool equal(const Point&, const Point&)` (coordinate equality used by
/// exact-match removal).
template <typename Point>
struct PointTraits {
  using Scalar = std::decay_t<decltype(std::declval<const Point&>().x)>;
  static_assert(std::is_floating_point<Scalar>::value,
                "PointTraits<Point>: Point::x must be float or double (or specialise PointTraits)");
  static Scalar coord(const Point& p, int axis) { return axis == 0 ? p.x : (axis == 1 ? p.y : p.z); }
  static bool equal(const Point& a, const Point& b) { return a.x == b.x && a.y == b.y && a.z == b.z; }
};

/// Eigen 3-vectors (bubble::Vec3f, bubble::Vec3d).
template <typename S>
struct PointTraits<Eigen::Matrix<S, 3, 1>> {
  using Scalar = S;
  static Scalar coord(const Eigen::Matrix<S, 3, 1>& p, int axis) { return p[axis]; }
  static bool equal(const Eigen::Matrix<S, 3, 1>& a, const Eigen::Matrix<S, 3, 1>& b) {
    return a[0] == b[0] && a[1] == b[1] && a[2] == b[2];
  }
};

/// Settings of the tree. Defaults follow the paper's experiments.
struct IkdTreeParams {
  /// alpha_bal of eq. (1): a subtree is rebuilt when one child holds more than
  /// alpha_balance of its point slots. Range (0.5, 1); typical [0.6, 0.8]. Lower
  /// keeps the tree shallower (faster queries) at the cost of more rebuilds.
  double alpha_balance = 0.7;
  /// alpha_del of eq. (2): a subtree is rebuilt when more than alpha_delete of
  /// its point slots are dead (deleted with a whole subtree, not yet
  /// reclaimed). Range (0, 1); typical [0.3, 0.7].
  double alpha_delete = 0.5;
  /// Down-sampling cube side [m] (Sec. III-D): insert() keeps at most one live
  /// point per cube of this side (grid aligned at the origin), the one nearest
  /// the cube centre. 0 = off. Range 0 or [1e-6, 1e6].
  double downsample_m = 0.0;
  /// Subtrees of fewer points than this are never checked against the
  /// criteria (rebuilding tiny subtrees costs more than it saves). Range [2, 2^20].
  std::size_t min_rebuild_size = 16;
  /// Keep every removed point (remove*, down-sampling replacements) until
  /// takeRemoved() is called. Off saves the memory and the collection cost
  /// when nobody reads them.
  bool record_removed = true;

  /// Throws bubble::InvalidArgument naming the first bad field.
  void validate() const {
    BUBBLE_CHECK_PARAM(alpha_balance > 0.5 && alpha_balance < 1.0, "IkdTreeParams.alpha_balance",
                       alpha_balance);
    BUBBLE_CHECK_PARAM(alpha_delete > 0.0 && alpha_delete < 1.0, "IkdTreeParams.alpha_delete",
                       alpha_delete);
    BUBBLE_CHECK_PARAM(downsample_m == 0.0 || (downsample_m >= 1e-6 && downsample_m <= 1e6),
                       "IkdTreeParams.downsample_m", downsample_m);
    BUBBLE_CHECK_PARAM(min_rebuild_size >= 2 && min_rebuild_size <= (std::size_t{1} << 20),
                       "IkdTreeParams.min_rebuild_size", min_rebuild_size);
  }
};

/// What one insert() call did with its input.
struct InsertStats {
  std::size_t inserted = 0;            ///< points now live in the tree
  std::size_t rejected_nonfinite = 0;  ///< NaN/Inf points dropped
  std::size_t downsample_dropped = 0;  ///< new points dropped: their cube already had a nearer one
  std::size_t replaced = 0;            ///< live points evicted by a new point nearer the cube centre
  /// Down-sampling only: points whose cube index does not fit in 32 bits
  /// (|coordinate| >= 2^31 * downsample_m), dropped.
  std::size_t rejected_out_of_range = 0;
};

namespace detail {
/// std::allocator, except that blocks of 4 MiB and more are 2 MiB aligned and
/// marked for transparent huge pages (Linux madvise; a no-op elsewhere or
/// when the system disables them). The node pool and the point chunks
/// of a 2-million-point tree span ~10^8 bytes that every query and insert
/// touches at random: with 4 KiB pages nearly each of those accesses is
/// also a TLB miss, which in a virtual machine is a two-level page walk
/// (when added: LiDAR benchmark insert median 8 % lower in the same run).
template <typename T>
struct LargePageAllocator {
  using value_type = T;
  LargePageAllocator() noexcept = default;
  template <typename U>
  LargePageAllocator(const LargePageAllocator<U>&) noexcept {}  // NOLINT: allocator rebinding
  static constexpr std::size_t kHuge = std::size_t{2} << 20;
  static bool large(std::size_t n) { return n * sizeof(T) >= 2 * kHuge; }
  T* allocate(std::size_t n) {
#if defined(__linux__) && defined(MADV_HUGEPAGE)
    if (large(n)) {
      if (n > std::numeric_limits<std::size_t>::max() / sizeof(T) - kHuge) throw std::bad_alloc();
      const std::size_t bytes = (n * sizeof(T) + kHuge - 1) / kHuge * kHuge;
      void* p = std::aligned_alloc(kHuge, bytes);
      if (p == nullptr) throw std::bad_alloc();
      (void)::madvise(p, bytes, MADV_HUGEPAGE);  // advice only: failure is harmless
      return static_cast<T*>(p);
    }
#endif
    return std::allocator<T>().allocate(n);
  }
  void deallocate(T* p, std::size_t n) noexcept {
#if defined(__linux__) && defined(MADV_HUGEPAGE)
    if (large(n)) {
      std::free(p);
      return;
    }
#endif
    std::allocator<T>().deallocate(p, n);
  }
  template <typename U>
  bool operator==(const LargePageAllocator<U>&) const noexcept {
    return true;
  }
  template <typename U>
  bool operator!=(const LargePageAllocator<U>&) const noexcept {
    return false;
  }
};
template <typename T>
using LargeVector = std::vector<T, LargePageAllocator<T>>;

/// Integer cube index of the down-sampling grid.
struct CubeKey {
  std::int32_t x, y, z;
  bool operator==(const CubeKey& o) const { return x == o.x && y == o.y && z == o.z; }
};

}  // namespace detail

/// Incremental k-d tree over points of type `Point` (stored by value in leaf
/// buckets of up to 96 points). Queries take double-precision points whatever
/// `Point` is.
///
/// Semantics:
/// - A point is "in" a box when its coordinates (as double) lie in the closed Aabb.
/// - radius(q, r) returns the points with distance <= r.
/// - remove(points) removes every live point whose coordinates equal one of
///   the given points exactly (duplicates in the tree all go).
/// - NaN/Inf input points are dropped and counted; NaN/Inf query points,
///   negative/NaN radii and NaN boxes throw bubble::InvalidArgument.
/// - State: nodes of nodeBytes() bytes (48 B for Vec3f; about one node per
///   17 points) and leaf chunks of 96 point slots (with down-sampling also
///   96 two-byte cube tags); memoryBytes() reports the
///   total (about 47 B per live Vec3f point on the LiDAR benchmark, capacity
///   slack included). Points deleted with whole subtrees are reclaimed by
///   rebuilds, single deletions at once.
/// - Point must be default-constructible and copyable.
template <typename Point, typename Traits = PointTraits<Point>>
class IkdTree {
 public:
  using Scalar = typename Traits::Scalar;
  static_assert(std::is_floating_point<Scalar>::value, "IkdTree: Traits::Scalar must be float or double");

  struct Neighbor {
    Point point;
    double squared_distance;  ///< [m^2]
  };

  explicit IkdTree(const IkdTreeParams& params = {}) : params_(params) {
    params_.validate();
    inv_m_ = params_.downsample_m > 0.0 ? 1.0 / params_.downsample_m : 0.0;
  }

  const IkdTreeParams& params() const { return params_; }

  /// Replaces the contents by a balanced tree over `points` (NaN/Inf dropped
  /// and counted). With down-sampling on, the same one-per-cube rule as
  /// insert() applies. Points discarded by build() are not reported as removed.
  void build(const std::vector<Point>& points) {
    nodes_.clear();
    free_.clear();
    slots_.clear();
    cube_tags_.clear();
    free_chunks_.clear();
    root_ = kNil;
    batch_.clear();
    if (params_.downsample_m > 0.0) {
      InsertStats st;
      selectPerCube(points, st);
    } else {
      batch_.reserve(points.size());
      for (const Point& p : points) {
        if (finite(p)) {
          batch_.push_back(p);
        } else {
          ++rejected_nonfinite_;
        }
      }
    }
    root_ = buildRange(batch_, 0, batch_.size());
    batch_.clear();
  }

  /// Inserts points (Sec. III-C). With downsample_m > 0 each cube keeps the
  /// point nearest its centre among the live one and the new ones (Sec.
  /// III-D): new points that lose are dropped, a live point that loses is
  /// removed ("replaced").
  ///
  /// How (docs/kdtree.md, "insert"): the batch is grouped by cube (radix
  /// sort of packed Morton-code keys) and keeps its best point per cube.
  /// With down-sampling every split of the tree lies on a cube boundary, so
  /// all the points of a cube lie in one leaf: the batch is split down the
  /// tree once (one partition per visited node instead of one walk per
  /// point) and each leaf decides its share (replace in place, drop, or
  /// new) and takes the new ones while it has room, else it is split (a
  /// rebuild of the leaf); a share that reaches an empty child becomes a
  /// balanced subtree, and a node that the batch would unbalance (eq. 1,
  /// checked top-down) is rebuilt with its share.
  InsertStats insert(const std::vector<Point>& points) {
    InsertStats st;
    batch_.clear();
    if (params_.downsample_m <= 0.0) {
      batch_.reserve(points.size());
      for (const Point& p : points) {
        if (finite(p)) {
          batch_.push_back(p);
        } else {
          ++st.rejected_nonfinite;
        }
      }
      rejected_nonfinite_ += st.rejected_nonfinite;
      st.inserted = batch_.size();
      insertBatch();
      return st;
    }
    selectPerCube(points, st);
    if (batch_.empty()) return st;
    fresh_count_ = 0;
    fresh_tags_.resize(batch_.size());
    leaf_cand_.resize(batch_.size());
    root_ = resolveInsertRec(root_, 0, batch_.size(), st);
    batch_.clear();
    st.inserted = st.replaced + fresh_count_;
    return st;
  }

  /// Removes every live point equal to one of `points`; returns how many.
  std::size_t remove(const std::vector<Point>& points) {
    std::size_t total = 0;
    for (const Point& p : points) {
      if (!finite(p) || root_ == kNil) continue;
      removed_count_ = 0;
      root_ = removeExactRec(root_, p);
      total += removed_count_;
    }
    return total;
  }

  /// Removes the live points inside the closed box; returns how many.
  std::size_t removeBox(const Aabb& box) {
    checkBox(box, "IkdTree::removeBox: box");
    if (box.isEmpty() || root_ == kNil) return 0;
    removed_count_ = 0;
    root_ = removeBoxRec(root_, box, /*inside=*/true);
    return removed_count_;
  }

  /// Removes the live points outside the closed box; returns how many. An
  /// empty box removes everything.
  std::size_t removeOutside(const Aabb& box) {
    checkBox(box, "IkdTree::removeOutside: box");
    if (root_ == kNil) return 0;
    removed_count_ = 0;
    root_ = removeBoxRec(root_, box, /*inside=*/false);
    return removed_count_;
  }

  /// The nearest live point, or nullopt on an empty tree.
  std::optional<Neighbor> nearest(const Vec3d& q) const {
    checkQuery(q);
    NearestSet s{std::numeric_limits<double>::infinity()};
    search(q, s);
    if (s.best == kNil) return std::nullopt;
    return Neighbor{slots_[s.best], s.best_d2};
  }

  /// Euclidean distance to the nearest live point (the sphere radius of
  /// Bubble Explorer); nullopt on an empty tree.
  std::optional<double> nearestDistance(const Vec3d& q) const {
    checkQuery(q);
    NearestSet s{std::numeric_limits<double>::infinity()};
    search(q, s);
    if (s.best == kNil) return std::nullopt;
    return std::sqrt(s.best_d2);
  }

  /// Distance to the nearest live point when it is <= max_distance, else
  /// +infinity (also on an empty tree): the distance of knn(q, 1,
  /// max_distance), without building a vector (the viewpoint generators'
  /// bounded obstacle distance, thousands of queries per plan).
  double nearestDistanceWithin(const Vec3d& q, double max_distance) const {
    checkQuery(q);
    BUBBLE_CHECK_PARAM(max_distance >= 0.0, "IkdTree::nearestDistanceWithin: max_distance", max_distance);
    if (root_ == kNil) return std::numeric_limits<double>::infinity();
    NearestSet s{strictBound(max_distance)};
    search(q, s);
    return s.best == kNil ? std::numeric_limits<double>::infinity() : std::sqrt(s.best_d2);
  }

  /// Up to k nearest live points with distance <= max_distance, sorted by
  /// ascending distance.
  std::vector<Neighbor> knn(const Vec3d& q, std::size_t k,
                            double max_distance = std::numeric_limits<double>::infinity()) const {
    checkQuery(q);
    BUBBLE_CHECK_PARAM(max_distance >= 0.0, "IkdTree::knn: max_distance", max_distance);
    std::vector<Neighbor> out;
    if (k == 0 || root_ == kNil) return out;
    if (k <= kSmallK) {
      SmallKSet s;
      s.k = k;
      s.bound = strictBound(max_distance);
      search(q, s);
      out.reserve(s.n);
      for (std::size_t j = 0; j < s.n; ++j) out.push_back(Neighbor{slots_[s.items[j].second], s.items[j].first});
    } else {
      HeapSet s;
      s.k = k;
      s.bound = strictBound(max_distance);
      s.items.reserve(std::min<std::size_t>(k, 1024));
      search(q, s);
      std::sort_heap(s.items.begin(), s.items.end());
      out.reserve(s.items.size());
      for (const auto& it : s.items) out.push_back(Neighbor{slots_[it.second], it.first});
    }
    return out;
  }

  /// All live points within distance r (inclusive), in no particular order.
  std::vector<Point> radius(const Vec3d& q, double r) const {
    checkQuery(q);
    BUBBLE_CHECK_PARAM(r >= 0.0, "IkdTree::radius: r", r);
    std::vector<Point> out;
    if (root_ != kNil) radiusRec(root_, q, r * r, out);
    return out;
  }

  /// All live points inside the closed box, in no particular order.
  std::vector<Point> box(const Aabb& b) const {
    checkBox(b, "IkdTree::box: box");
    std::vector<Point> out;
    if (root_ != kNil && !b.isEmpty()) boxRec(root_, b, out);
    return out;
  }

  /// Live points (tombstones not counted).
  std::size_t size() const { return root_ == kNil ? 0 : nodes_[root_].size - nodes_[root_].invalid; }
  bool empty() const { return size() == 0; }

  /// Every point removed (by remove, removeBox, removeOutside or a
  /// down-sampling replacement) since the last call; empty when
  /// params.record_removed is false.
  std::vector<Point> takeRemoved() {
    std::vector<Point> out;
    out.swap(removed_);
    return out;
  }

  /// NaN/Inf points dropped by build()/insert() since construction or clear().
  std::size_t rejectedNonFinite() const { return rejected_nonfinite_; }
  /// Points dropped because their down-sampling cube index overflows 32 bits.
  std::size_t rejectedOutOfRange() const { return rejected_out_of_range_; }

  /// Tree nodes held (internal nodes and leaf buckets, dead ones included;
  /// memory diagnostics).
  std::size_t nodeCount() const { return nodes_.size() - free_.size(); }
  /// Bytes held by the tree's state (nodes, leaf chunks, free lists, the
  /// removed list), capacities counted.
  std::size_t memoryBytes() const {
    return nodes_.capacity() * sizeof(Node) + slots_.capacity() * sizeof(Point) +
           cube_tags_.capacity() * sizeof(std::uint16_t) +
           (free_.capacity() + free_chunks_.capacity()) * sizeof(std::uint32_t) +
           removed_.capacity() * sizeof(Point);
  }
  /// Height of the tree (0 when empty); O(n).
  std::size_t height() const { return heightRec(root_); }
  /// Recomputes every subtree's counts and live box and compares them with
  /// the stored ones; true when consistent. O(n), for tests and debugging.
  bool checkInvariants() const {
    if (root_ == kNil) return true;
    std::uint32_t size = 0, invalid = 0;
    double lo[3], hi[3];
    return checkRec(root_, false, size, invalid, lo, hi);
  }

  /// Bytes of one node.
  static constexpr std::size_t nodeBytes() { return sizeof(Node); }

  /// Empties the tree, the removed list and the counters.
  void clear() {
    nodes_.clear();
    nodes_.shrink_to_fit();
    free_.clear();
    free_.shrink_to_fit();
    slots_.clear();
    slots_.shrink_to_fit();
    cube_tags_.clear();
    cube_tags_.shrink_to_fit();
    free_chunks_.clear();
    free_chunks_.shrink_to_fit();
    removed_.clear();
    root_ = kNil;
    rejected_nonfinite_ = 0;
    rejected_out_of_range_ = 0;
  }

 private:
  static constexpr std::uint32_t kNil = std::numeric_limits<std::uint32_t>::max();
  static constexpr std::uint8_t kLeaf = 1;      // a bucket of points (no split, no children)
  static constexpr std::uint8_t kTreeDead = 2;  // whole subtree deleted, not yet pushed down

  /// Point slots of one leaf bucket. The paper stores one point per node;
  /// buckets replace the last ~6 levels of pointer chasing (a cache miss
  /// each on a large map) by a scan of one contiguous array. Measured on the
  /// LiDAR benchmark, one process, old and new trees side by side: 16-slot
  /// buckets built with 8 -> 96 built with 48 took nearestDistance to 0.69x
  /// and the insert median to 0.77x; 128/64 gained nothing more, and 5-NN
  /// batches of the paper workload stayed below the static index's time.
  static constexpr std::uint32_t kLeafCapacity = 96;
  /// Builds split down to leaves of at most this many points, so that a new
  /// leaf has room for as many inserts before it must be split again.
  static constexpr std::uint32_t kLeafBuild = 48;

  // One node of the tree: internal (split plane, two children) or leaf (a
  // chunk of kLeafCapacity slots in slots_; `left` holds the chunk index).
  struct Node {
    Scalar lo[3];  // bounding box of the LIVE points of the subtree (empty: lo=+inf, hi=-inf)
    Scalar hi[3];
    Scalar split = 0;           // internal: left live points <= split <= right live points
    std::uint32_t left = kNil;  // internal: left child; leaf: chunk index
    std::uint32_t right = kNil;
    std::uint32_t size = 0;     // point slots in the subtree, dead ones included (paper's TreeSize)
    std::uint32_t invalid = 0;  // dead slots (paper's InvalidNum): those under a TreeDead flag
    std::uint8_t axis = 0;
    std::uint8_t flags = 0;
    std::uint8_t count = 0;  // leaf: points in its chunk
  };

  using KnnItem = std::pair<double, std::uint32_t>;

  // A batch point with its Morton code (and cube when down-sampling).
  struct Keyed {
    std::uint64_t morton;
    detail::CubeKey cube;
    std::uint32_t index;
    double centre_d2;  // squared distance to the cube centre, computed while the point is at hand
  };
  static std::uint64_t spread3(std::uint64_t v) {  // 21 bits -> every third bit
    v &= 0x1fffffULL;
    v = (v | (v << 32)) & 0x1f00000000ffffULL;
    v = (v | (v << 16)) & 0x1f0000ff0000ffULL;
    v = (v | (v << 8)) & 0x100f00f00f00f00fULL;
    v = (v | (v << 4)) & 0x10c30c30c30c30c3ULL;
    v = (v | (v << 2)) & 0x1249249249249249ULL;
    return v;
  }
  // Sorts order_ by the Morton code of the cube over the batch's cube range,
  // so that equal cubes are adjacent and consecutive cubes are near in space.
  // While every axis spans fewer than 2^21 cubes (209 km at 0.1 m) the code
  // is one-to-one on cubes and a stable LSD radix sort (6 passes of 11 bits,
  // ties in input order) does it in linear time; a 24,000-point comparison
  // sort cost about 2 ms per LiDAR scan. Wider batches fall back to a
  // comparison sort on (code, cube, index), which gives the same grouping.
  void sortBatch() {
    std::int64_t lo[3], hi[3];
    for (int a = 0; a < 3; ++a) {
      lo[a] = std::numeric_limits<std::int64_t>::max();
      hi[a] = std::numeric_limits<std::int64_t>::min();
    }
    for (const Keyed& k : order_) {
      const std::int64_t v[3] = {k.cube.x, k.cube.y, k.cube.z};
      for (int a = 0; a < 3; ++a) {
        lo[a] = std::min(lo[a], v[a]);
        hi[a] = std::max(hi[a], v[a]);
      }
    }
    const std::int64_t kMax = 2097151;  // 21 bits
    bool exact = true;
    double scale[3];
    for (int a = 0; a < 3; ++a) {
      exact = exact && hi[a] - lo[a] <= kMax;
      scale[a] = hi[a] > lo[a] ? static_cast<double>(kMax) / static_cast<double>(hi[a] - lo[a]) : 0.0;
    }
    std::uint64_t all_bits = 0;
    for (Keyed& k : order_) {
      const std::int64_t v[3] = {k.cube.x, k.cube.y, k.cube.z};
      std::uint64_t m = 0;
      for (int a = 0; a < 3; ++a) {
        const std::uint64_t qd =
            exact ? static_cast<std::uint64_t>(v[a] - lo[a])
                  : static_cast<std::uint64_t>(std::min(static_cast<double>(kMax),
                                                        static_cast<double>(v[a] - lo[a]) * scale[a]));
        m |= spread3(qd) << a;
      }
      k.morton = m;
      all_bits |= m;
    }
    if (!exact) {
      std::sort(order_.begin(), order_.end(), [](const Keyed& x, const Keyed& y) {
        if (x.morton != y.morton) return x.morton < y.morton;
        if (x.cube.x != y.cube.x) return x.cube.x < y.cube.x;
        if (x.cube.y != y.cube.y) return x.cube.y < y.cube.y;
        if (x.cube.z != y.cube.z) return x.cube.z < y.cube.z;
        return x.index < y.index;
      });
      return;
    }
    constexpr int kBits = 11;
    constexpr std::size_t kBuckets = std::size_t{1} << kBits;
    radix_tmp_.resize(order_.size());
    std::vector<std::uint32_t> count(kBuckets);
    // Only the digits that some code uses (a scan spans ~30 of the 63 bits).
    for (int shift = 0; shift < 63 && (all_bits >> shift) != 0; shift += kBits) {
      std::fill(count.begin(), count.end(), 0u);
      for (const Keyed& k : order_) ++count[(k.morton >> shift) & (kBuckets - 1)];
      if (count[order_.front().morton >> shift & (kBuckets - 1)] == order_.size()) continue;  // one digit
      std::uint32_t sum = 0;
      for (std::uint32_t& cnt : count) {
        const std::uint32_t here = cnt;
        cnt = sum;
        sum += here;
      }
      for (const Keyed& k : order_) radix_tmp_[count[(k.morton >> shift) & (kBuckets - 1)]++] = k;
      order_.swap(radix_tmp_);
    }
  }

  // ---- helpers ------------------------------------------------------------
  static bool finite(const Point& p) {
    return std::isfinite(Traits::coord(p, 0)) && std::isfinite(Traits::coord(p, 1)) &&
           std::isfinite(Traits::coord(p, 2));
  }
  static double c(const Point& p, int a) { return static_cast<double>(Traits::coord(p, a)); }
  static double dist2(const Point& p, const Vec3d& q) {
    const double dx = c(p, 0) - q.x(), dy = c(p, 1) - q.y(), dz = c(p, 2) - q.z();
    return dx * dx + dy * dy + dz * dz;
  }
  static void checkQuery(const Vec3d& q) {
    if (!q.allFinite()) ::bubble::detail::throwInvalidArgumentMessage("IkdTree: query point must be finite");
  }
  static void checkBox(const Aabb& b, const char* what) {
    if (b.min.hasNaN() || b.max.hasNaN())
      ::bubble::detail::throwInvalidArgumentMessage(std::string(what) + " must not contain NaN");
  }
  static bool alive(const Node& n) { return n.invalid < n.size; }
  static void setEmptyBox(Node& n) {
    for (int a = 0; a < 3; ++a) {
      n.lo[a] = std::numeric_limits<Scalar>::infinity();
      n.hi[a] = -std::numeric_limits<Scalar>::infinity();
    }
  }
  static void expandBox(Node& n, const Point& p) {
    for (int a = 0; a < 3; ++a) {
      const Scalar v = Traits::coord(p, a);
      n.lo[a] = std::min(n.lo[a], v);
      n.hi[a] = std::max(n.hi[a], v);
    }
  }
  static void expandBox(Node& n, const Node& child) {
    for (int a = 0; a < 3; ++a) {
      n.lo[a] = std::min(n.lo[a], child.lo[a]);
      n.hi[a] = std::max(n.hi[a], child.hi[a]);
    }
  }
  static bool onBoxBoundary(const Node& n, const Point& p) {
    for (int a = 0; a < 3; ++a) {
      const Scalar v = Traits::coord(p, a);
      if (v <= n.lo[a] || v >= n.hi[a]) return true;
    }
    return false;
  }
  static bool boxDisjoint(const Node& n, const Aabb& b) {
    for (int a = 0; a < 3; ++a) {
      if (static_cast<double>(n.hi[a]) < b.min[a] || static_cast<double>(n.lo[a]) > b.max[a]) return true;
    }
    return false;
  }
  static bool boxInside(const Node& n, const Aabb& b) {
    for (int a = 0; a < 3; ++a) {
      if (static_cast<double>(n.lo[a]) < b.min[a] || static_cast<double>(n.hi[a]) > b.max[a]) return false;
    }
    return true;
  }
  static bool pointIn(const Point& p, const Aabb& b) {
    for (int a = 0; a < 3; ++a) {
      const double v = c(p, a);
      if (v < b.min[a] || v > b.max[a]) return false;
    }
    return true;
  }

  // std::floor(v), inline: without SSE4.1 (the x86-64 baseline) std::floor
  // is a library call, and the down-sampling path floors three quotients per
  // point and per leaf point visited. Exact: for |v| < 2^52 the truncation
  // is exact and corrected by one below zero; larger |v| are integers.
  static double fastFloor(double v) {
    if (!(std::abs(v) < 4503599627370496.0)) return v;  // 2^52 (and NaN)
    const double t = static_cast<double>(static_cast<std::int64_t>(v));
    return t > v ? t - 1.0 : t;
  }
  // floor(x / downsample_m), exactly, mostly without a division: q = x *
  // (1 / m) is within |q| 2^-52 of x / m, so when q is farther than that
  // (with a 64x margin) from an integer, floor(q) is the answer; else (one
  // case in ~10^13 for LiDAR-scale coordinates) divide. Every cube decision
  // of the tree goes through here or through the division it equals.
  double slabOf(double x) const {
    const double q = x * inv_m_;
    const double k = fastFloor(q);
    const double f = q - k;
    const double eps = std::abs(q) * 0x1p-46 + 0x1p-50;
    if (f > eps && f < 1.0 - eps) return k;
    return fastFloor(x / params_.downsample_m);
  }
  // Cube of p; false when an index does not fit in 32 bits (|coordinate| >=
  // 2^31 * downsample_m, e.g. 214,000 km at 0.1 m).
  bool cubeOf(const Point& p, detail::CubeKey& k) const {
    const double lim = 2147483647.0;
    const double fx = slabOf(c(p, 0)), fy = slabOf(c(p, 1)), fz = slabOf(c(p, 2));
    if (!(std::abs(fx) < lim && std::abs(fy) < lim && std::abs(fz) < lim)) return false;
    k = detail::CubeKey{static_cast<std::int32_t>(fx), static_cast<std::int32_t>(fy), static_cast<std::int32_t>(fz)};
    return true;
  }
  detail::CubeKey cubeOf(const Point& p) const {
    detail::CubeKey k{0, 0, 0};
    cubeOf(p, k);
    return k;
  }
  double cubeCentreDist2(const Point& p, const detail::CubeKey& k) const {
    const double m = params_.downsample_m;
    const double dx = c(p, 0) - (static_cast<double>(k.x) + 0.5) * m;
    const double dy = c(p, 1) - (static_cast<double>(k.y) + 0.5) * m;
    const double dz = c(p, 2) - (static_cast<double>(k.z) + 0.5) * m;
    return dx * dx + dy * dy + dz * dz;
  }

  static bool isLeaf(const Node& n) { return (n.flags & kLeaf) != 0; }
  static bool deadFlag(const Node& n) { return (n.flags & kTreeDead) != 0; }
  Point* leafPts(const Node& n) { return &slots_[static_cast<std::size_t>(n.left) * kLeafCapacity]; }
  const Point* leafPts(const Node& n) const { return &slots_[static_cast<std::size_t>(n.left) * kLeafCapacity]; }
  std::uint32_t slotOf(const Node& n, std::uint32_t j) const { return n.left * kLeafCapacity + j; }
  std::uint16_t* leafTags(const Node& n) { return &cube_tags_[static_cast<std::size_t>(n.left) * kLeafCapacity]; }
  const std::uint16_t* leafTags(const Node& n) const {
    return &cube_tags_[static_cast<std::size_t>(n.left) * kLeafCapacity];
  }

  // ---- node and chunk pools ---------------------------------------------------
  // Both live in contiguous vectors indexed by 32-bit ids; freed ids are
  // reused (rebuilds push them sorted so that a rebuilt subtree takes them
  // back in ascending order, pre-order: parents before children in memory).
  std::uint32_t allocNode() {
    if (!free_.empty()) {
      const std::uint32_t i = free_.back();
      free_.pop_back();
      nodes_[i] = Node{};
      return i;
    }
    if (nodes_.size() >= static_cast<std::size_t>(kNil) - 1)
      ::bubble::detail::throwInvalidArgumentMessage("IkdTree: more than 2^32-2 nodes");
    nodes_.emplace_back();
    return static_cast<std::uint32_t>(nodes_.size() - 1);
  }
  std::uint32_t allocChunk() {
    if (!free_chunks_.empty()) {
      const std::uint32_t c = free_chunks_.back();
      free_chunks_.pop_back();
      return c;
    }
    const std::size_t chunks = slots_.size() / kLeafCapacity;
    if (chunks >= (static_cast<std::size_t>(kNil) - 1) / kLeafCapacity)
      ::bubble::detail::throwInvalidArgumentMessage("IkdTree: more than 2^32-2 point slots");
    slots_.resize(slots_.size() + kLeafCapacity);
    if (params_.downsample_m > 0.0) cube_tags_.resize(slots_.size());
    return static_cast<std::uint32_t>(chunks);
  }
  // Frees node i alone (a leaf's chunk too).
  void freeNode(std::uint32_t i) {
    if (isLeaf(nodes_[i])) free_chunks_.push_back(nodes_[i].left);
    free_.push_back(i);
  }

  // Recomputes size, invalid and live box of node i (the paper's Update /
  // PullUp): from its points for a leaf, from its children otherwise.
  void pullUp(std::uint32_t i) {
    Node& n = nodes_[i];
    setEmptyBox(n);
    if (isLeaf(n)) {
      n.size = n.count;
      if (deadFlag(n)) {
        n.invalid = n.count;
        return;
      }
      n.invalid = 0;
      const Point* p = leafPts(n);
      for (std::uint32_t j = 0; j < n.count; ++j) expandBox(n, p[j]);
      return;
    }
    n.size = 0;
    n.invalid = 0;
    if (n.left != kNil) {
      const Node& l = nodes_[n.left];
      n.size += l.size;
      n.invalid += l.invalid;
      if (alive(l)) expandBox(n, l);
    }
    if (n.right != kNil) {
      const Node& r = nodes_[n.right];
      n.size += r.size;
      n.invalid += r.invalid;
      if (alive(r)) expandBox(n, r);
    }
  }

  // Marks the subtree of i dead in O(1) (the paper's TreeDeleted flag).
  void killSubtree(std::uint32_t i) {
    Node& n = nodes_[i];
    n.flags |= kTreeDead;
    n.invalid = n.size;
    setEmptyBox(n);
  }
  // Before a mutation descends below internal node i: pushes a TreeDead flag
  // one level down.
  void pushDown(std::uint32_t i) {
    Node& n = nodes_[i];
    if (!deadFlag(n)) return;
    if (n.left != kNil) killSubtree(n.left);
    if (n.right != kNil) killSubtree(n.right);
    n.flags = static_cast<std::uint8_t>(n.flags & ~kTreeDead);
  }
  // Before a mutation touches leaf i: a dead leaf drops its points.
  void materialize(std::uint32_t i) {
    Node& n = nodes_[i];
    if (!deadFlag(n)) return;
    n.count = 0;
    n.flags = static_cast<std::uint8_t>(n.flags & ~kTreeDead);
    pullUp(i);
  }

  bool violates(const Node& n) const {
    if (isLeaf(n) || n.size < params_.min_rebuild_size) return false;
    const double lim = params_.alpha_balance * static_cast<double>(n.size);
    const std::uint32_t ls = n.left == kNil ? 0 : nodes_[n.left].size;
    const std::uint32_t rs = n.right == kNil ? 0 : nodes_[n.right].size;
    if (static_cast<double>(ls) > lim || static_cast<double>(rs) > lim) return true;
    return static_cast<double>(n.invalid) > params_.alpha_delete * static_cast<double>(n.size);
  }

  // Builds a balanced subtree over pts[b, e) (the paper's Build: median on the
  // axis of largest extent, down to leaves of at most kLeafBuild points);
  // kNil for an empty range. Rebuilds dominate the insert time of a growing
  // map, so the extent is measured once per call and then narrowed at each
  // median (the children's boxes are the parent's cut at the split), instead
  // of a bounding-box pass per level; the stored live boxes are exact all the
  // same (pullUp).
  std::uint32_t buildRange(std::vector<Point>& pts, std::size_t b, std::size_t e) {
    if (b >= e) return kNil;
    if (params_.downsample_m > 0.0) {
      reserveKeyed(e - b);
      for (std::size_t i = b; i < e; ++i) kpts_.push_back(KeyedPoint{pts[i], cubeOf(pts[i])});
      return buildKeyed();
    }
    double lo[3], hi[3];
    for (int a = 0; a < 3; ++a) {
      lo[a] = std::numeric_limits<double>::infinity();
      hi[a] = -lo[a];
    }
    for (std::size_t i = b; i < e; ++i) {
      for (int a = 0; a < 3; ++a) {
        const double v = c(pts[i], a);
        lo[a] = std::min(lo[a], v);
        hi[a] = std::max(hi[a], v);
      }
    }
    return buildRec(pts, b, e, lo, hi);
  }
  // Down-sampling: every level of a build asks for the points' cube slabs
  // (histograms, partitions), and the leaves want their cube tags: each
  // point's cube is computed once (flatten, buildRange) and the build runs
  // over the (point, cube) records in kpts_. The splits, partitions and
  // leaves are the same as over the points alone (a cube comparison equals
  // the coordinate comparison with the face, by cubeBoundary's definition),
  // and the leaves come out tagged.
  // Empties kpts_ with room for n records. Growing it while it is filled
  // would copy the records and fault in pages twice: the rebuild of a large
  // subtree that needs more room than any before it cost up to 1.7x the
  // previous code's time that way. The new block gets 50% headroom (and
  // large-page advice) so that such growth stays rare.
  void reserveKeyed(std::size_t n) {
    kpts_.clear();
    if (kpts_.capacity() >= n) return;
    detail::LargeVector<KeyedPoint>().swap(kpts_);
    kpts_.reserve(n + n / 2);
  }
  std::uint32_t buildKeyed() {
    if (kpts_.empty()) return kNil;
    double lo[3], hi[3];
    for (int a = 0; a < 3; ++a) {
      lo[a] = std::numeric_limits<double>::infinity();
      hi[a] = -lo[a];
    }
    for (const KeyedPoint& kp : kpts_) {
      for (int a = 0; a < 3; ++a) {
        const double v = c(kp.p, a);
        lo[a] = std::min(lo[a], v);
        hi[a] = std::max(hi[a], v);
      }
    }
    return buildRec(kpts_, 0, kpts_.size(), lo, hi);
  }

  // A point with its down-sampling cube (builds of down-sampling trees).
  struct KeyedPoint {
    Point p;
    detail::CubeKey k;
  };
  static const Point& pointOf(const Point& p) { return p; }
  static const Point& pointOf(const KeyedPoint& p) { return p.p; }
  std::int64_t slabE(const Point& p, int axis) const { return cubeIndex(p, axis); }
  static std::int64_t slabE(const KeyedPoint& p, int axis) {
    return axis == 0 ? p.k.x : (axis == 1 ? p.k.y : p.k.z);
  }
  // "p is left of the cube face `split` = cubeBoundary(k)" on `axis`.
  static bool belowFace(const Point& p, int axis, std::int64_t, Scalar split) {
    return Traits::coord(p, axis) < split;
  }
  static bool belowFace(const KeyedPoint& p, int axis, std::int64_t k, Scalar) { return slabE(p, axis) < k; }

  template <int A, typename V>
  static void medianOn(V& pts, std::size_t b, std::size_t mid, std::size_t e) {
    std::nth_element(pts.begin() + static_cast<std::ptrdiff_t>(b), pts.begin() + static_cast<std::ptrdiff_t>(mid),
                     pts.begin() + static_cast<std::ptrdiff_t>(e), [](const auto& x, const auto& y) {
                       return Traits::coord(pointOf(x), A) < Traits::coord(pointOf(y), A);
                     });
  }

  std::uint32_t makeLeaf(const Point* p, std::size_t n) {
    const std::uint32_t idx = allocNode();
    const std::uint32_t chunk = allocChunk();
    Node& nd = nodes_[idx];
    nd.flags = kLeaf;
    nd.left = chunk;
    nd.count = static_cast<std::uint8_t>(n);
    std::copy(p, p + n, leafPts(nd));
    pullUp(idx);
    return idx;
  }
  std::uint32_t makeLeaf(const KeyedPoint* p, std::size_t n) {
    const std::uint32_t idx = allocNode();
    const std::uint32_t chunk = allocChunk();
    Node& nd = nodes_[idx];
    nd.flags = kLeaf;
    nd.left = chunk;
    nd.count = static_cast<std::uint8_t>(n);
    Point* q = leafPts(nd);
    std::uint16_t* t = leafTags(nd);
    for (std::size_t j = 0; j < n; ++j) {
      q[j] = p[j].p;
      t[j] = cubeTag(p[j].k);
    }
    pullUp(idx);
    return idx;
  }

  // Down-sampling: the smallest Scalar x whose cube index on its axis,
  // floor(x / downsample_m) as cubeOf() computes it, is >= k. Splitting at
  // x ("left iff coordinate < x", the rule of every descent) puts the cubes
  // below k left and the others right, whatever the rounding.
  Scalar cubeBoundary(std::int64_t k) const {
    const double m = params_.downsample_m;
    const double kd = static_cast<double>(k);
    Scalar x = static_cast<Scalar>(kd * m);
    const Scalar inf = std::numeric_limits<Scalar>::infinity();
    while (std::floor(static_cast<double>(x) / m) >= kd) x = std::nextafter(x, -inf);
    while (std::floor(static_cast<double>(x) / m) < kd) x = std::nextafter(x, inf);
    return x;
  }
  std::int64_t cubeIndex(const Point& p, int axis) const {
    return static_cast<std::int64_t>(slabOf(c(p, axis)));
  }
  // Down-sampling: moves the split of pts[b, e) (after the median pass,
  // pts[mid] is the median on `axis`) to the face of the median's cube that
  // splits more evenly. Returns false when every point lies in the same
  // cube slab on this axis; else sets new_mid and split.
  template <typename V>
  bool cubeSplit(V& pts, std::size_t b, std::size_t mid, std::size_t e, int axis,
                 std::size_t& new_mid, Scalar& split, std::int64_t& ksplit) const {
    const auto at = [&pts](std::size_t i) { return pts.begin() + static_cast<std::ptrdiff_t>(i); };
    const std::int64_t km = slabE(pts[mid], axis);
    // [b, mid) <= median <= (mid, e): only [b, mid) can hold points below the
    // lower face, only (mid, e) points at or above the upper face.
    const Scalar x_lo = cubeBoundary(km);
    const Scalar x_hi = cubeBoundary(km + 1);
    const std::size_t m_lo = static_cast<std::size_t>(
        std::partition(at(b), at(mid), [axis, km, x_lo](const auto& p) { return belowFace(p, axis, km, x_lo); }) -
        pts.begin());
    const std::size_t m_hi = static_cast<std::size_t>(
        std::partition(at(mid + 1), at(e),
                       [axis, km, x_hi](const auto& p) { return belowFace(p, axis, km + 1, x_hi); }) -
        pts.begin());
    const bool lo_ok = m_lo > b, hi_ok = m_hi < e;
    if (!lo_ok && !hi_ok) return false;
    const std::size_t half = b + (e - b) / 2;
    const std::size_t d_lo = half - m_lo, d_hi = m_hi - half;
    if (lo_ok && (!hi_ok || d_lo <= d_hi)) {
      new_mid = m_lo;
      split = x_lo;
      ksplit = km;
    } else {
      new_mid = m_hi;
      split = x_hi;
      ksplit = km + 1;
    }
    return true;
  }

  // Down-sampling build: the cube face on `axis` that splits pts[b, e) most
  // evenly ("left iff coordinate < split"), from a histogram of the points'
  // slab indices over the slab range of [lo, hi] (an outer bound of the
  // points). Sets the number of points left of it and the split; false when
  // all points lie in one slab. Slab ranges too wide for a histogram fall
  // back to a median selection and the nearer face of the median's cube.
  template <typename V>
  bool bestCubeFace(V& pts, std::size_t b, std::size_t e, int axis, const double* lo,
                    const double* hi, std::size_t& left, Scalar& split, std::int64_t& ksplit) {
    const double m = params_.downsample_m;
    const std::size_t n = e - b;
    const double k0d = std::floor(lo[axis] / m), k1d = std::floor(hi[axis] / m);
    const double range = k1d - k0d + 1.0;
    if (!(range <= static_cast<double>(kMaxHistogram)) || range > 4.0 * static_cast<double>(n) + 64.0) {
      std::size_t mid = b + n / 2;
      if (axis == 0) {
        medianOn<0>(pts, b, mid, e);
      } else if (axis == 1) {
        medianOn<1>(pts, b, mid, e);
      } else {
        medianOn<2>(pts, b, mid, e);
      }
      if (!cubeSplit(pts, b, mid, e, axis, mid, split, ksplit)) return false;
      left = mid - b;
      return true;
    }
    const std::size_t bins = static_cast<std::size_t>(range);
    const std::int64_t k0 = static_cast<std::int64_t>(k0d);
    hist_.assign(bins, 0u);
    for (std::size_t i = b; i < e; ++i) {
      const std::int64_t k = slabE(pts[i], axis) - k0;
      // [lo, hi] bounds the points, so k is in range; clamp all the same.
      ++hist_[static_cast<std::size_t>(std::min<std::int64_t>(std::max<std::int64_t>(k, 0),
                                                              static_cast<std::int64_t>(bins) - 1))];
    }
    std::size_t below = 0, best_j = 0, best_left = 0, best_small = 0;
    for (std::size_t j = 1; j < bins; ++j) {
      below += hist_[j - 1];
      const std::size_t small = std::min(below, n - below);
      if (small > best_small) {
        best_small = small;
        best_j = j;
        best_left = below;
      }
      if (below * 2 >= n) break;  // further faces only get less even
    }
    if (best_small == 0) return false;
    left = best_left;
    ksplit = k0 + static_cast<std::int64_t>(best_j);
    split = cubeBoundary(ksplit);
    return true;
  }
  static constexpr std::size_t kMaxHistogram = 1u << 16;

  template <typename V>
  std::uint32_t buildRec(V& pts, std::size_t b, std::size_t e, const double* lo, const double* hi) {
    if (e - b <= kLeafBuild) return makeLeaf(pts.data() + b, e - b);
    // Axes by decreasing extent; down-sampling may have to skip an axis.
    int axes[3] = {0, 1, 2};
    std::sort(axes, axes + 3, [lo, hi](int x, int y) { return hi[x] - lo[x] > hi[y] - lo[y]; });
    std::size_t mid = 0;
    int axis = axes[0];
    Scalar split = 0;
    const auto medianSplit = [&](int ax) {
      mid = b + (e - b) / 2;
      if (ax == 0) {
        medianOn<0>(pts, b, mid, e);
      } else if (ax == 1) {
        medianOn<1>(pts, b, mid, e);
      } else {
        medianOn<2>(pts, b, mid, e);
      }
      // [b, mid) <= split <= [mid, e) on the axis; both halves non-empty.
      split = Traits::coord(pointOf(pts[mid]), ax);
    };
    if (params_.downsample_m <= 0.0) {
      medianSplit(axis);
    } else {
      // A cube slab can unbalance a small split beyond alpha_balance, and a
      // rebuild would then be retried on every insert below it: take the
      // first axis (by extent) whose best cube face splits within
      // alpha_balance, else the most even one. The faces are ranked by a
      // histogram of the points' cube slabs (one counting pass, no data
      // moved), then one partition moves the points: a rebuild of a growing
      // map costs about half of what a median selection (nth_element) plus a
      // shift to the nearest face did.
      const double lim = params_.alpha_balance * static_cast<double>(e - b);
      int best_axis = -1;
      std::size_t best_big = e - b + 1;
      Scalar best_split = 0;
      std::int64_t best_k = 0;
      for (int t = 0; t < 3; ++t) {
        std::size_t left = 0;
        Scalar sp = 0;
        std::int64_t ks = 0;
        if (!bestCubeFace(pts, b, e, axes[t], lo, hi, left, sp, ks)) continue;
        const std::size_t big = std::max(left, (e - b) - left);
        if (big < best_big) {
          best_big = big;
          best_axis = axes[t];
          best_split = sp;
          best_k = ks;
        }
        if (static_cast<double>(big) <= lim) break;
      }
      if (best_axis < 0) {
        // Unreachable while the tree holds one point per cube (more than
        // kLeafBuild points span several cubes); a plain median split keeps
        // the tree valid for queries.
        medianSplit(axes[0]);
        axis = axes[0];
      } else {
        axis = best_axis;
        split = best_split;
        const int ax = axis;
        mid = static_cast<std::size_t>(
            std::partition(pts.begin() + static_cast<std::ptrdiff_t>(b), pts.begin() + static_cast<std::ptrdiff_t>(e),
                           [ax, best_k, split](const auto& p) { return belowFace(p, ax, best_k, split); }) -
            pts.begin());
      }
    }
    const std::uint32_t idx = allocNode();
    nodes_[idx].axis = static_cast<std::uint8_t>(axis);
    nodes_[idx].split = split;
    double clo[3], chi[3];
    for (int a = 0; a < 3; ++a) {
      clo[a] = lo[a];
      chi[a] = hi[a];
    }
    chi[axis] = std::min(hi[axis], static_cast<double>(split));
    const std::uint32_t l = buildRec(pts, b, mid, clo, chi);
    chi[axis] = hi[axis];
    clo[axis] = std::max(lo[axis], static_cast<double>(split));
    const std::uint32_t r = buildRec(pts, mid, e, clo, chi);
    nodes_[idx].left = l;
    nodes_[idx].right = r;
    pullUp(idx);
    return idx;
  }

  // Collects the live points of subtree i into scratch_pts_ and all its node
  // indices into scratch_idx_ (the paper's Flatten).
  // Down-sampling trees collect (point, cube) records into kpts_ instead.
  void flatten(std::uint32_t i, bool dead) {
    if (i == kNil) return;
    const Node& n = nodes_[i];
    scratch_idx_.push_back(i);
    dead = dead || deadFlag(n);
    if (isLeaf(n)) {
      if (dead) return;
      if (params_.downsample_m > 0.0) {
        const Point* p = leafPts(n);
        for (std::uint32_t j = 0; j < n.count; ++j) kpts_.push_back(KeyedPoint{p[j], cubeOf(p[j])});
      } else {
        scratch_pts_.insert(scratch_pts_.end(), leafPts(n), leafPts(n) + n.count);
      }
      return;
    }
    const std::uint32_t l = n.left, r = n.right;
    flatten(l, dead);
    flatten(r, dead);
  }

  // Rebuilds subtree i, adding batch_[b, e) (an empty range for none);
  // returns the new root or kNil.
  std::uint32_t rebuild(std::uint32_t i, std::size_t b = 0, std::size_t e = 0) {
    const bool keyed = params_.downsample_m > 0.0;
    scratch_pts_.clear();
    scratch_idx_.clear();
    if (keyed) reserveKeyed(static_cast<std::size_t>(nodes_[i].size - nodes_[i].invalid) + (e - b));
    flatten(i, false);
    if (keyed) {
      for (std::size_t k = b; k < e; ++k) kpts_.push_back(KeyedPoint{batch_[k], cubeOf(batch_[k])});
    } else {
      scratch_pts_.insert(scratch_pts_.end(), batch_.begin() + static_cast<std::ptrdiff_t>(b),
                          batch_.begin() + static_cast<std::ptrdiff_t>(e));
    }
    std::sort(scratch_idx_.begin(), scratch_idx_.end(), std::greater<std::uint32_t>());
    scratch_chunks_.clear();
    for (const std::uint32_t k : scratch_idx_) {
      if (isLeaf(nodes_[k])) scratch_chunks_.push_back(nodes_[k].left);
      free_.push_back(k);
    }
    std::sort(scratch_chunks_.begin(), scratch_chunks_.end(), std::greater<std::uint32_t>());
    free_chunks_.insert(free_chunks_.end(), scratch_chunks_.begin(), scratch_chunks_.end());
    if (keyed) return buildKeyed();
    // buildRange permutes its input: hand it the scratch vector, then give
    // the storage back for the next rebuild.
    std::vector<Point> pts;
    pts.swap(scratch_pts_);
    const std::uint32_t root = buildRange(pts, 0, pts.size());
    pts.clear();
    scratch_pts_.swap(pts);
    return root;
  }

  void recordRemoved(const Point& p) {
    if (params_.record_removed) removed_.push_back(p);
  }
  // Records the live points of subtree i as removed (before it is killed).
  void recordSubtree(std::uint32_t i) {
    if (i == kNil || !params_.record_removed) return;
    const Node& n = nodes_[i];
    if (!alive(n) || deadFlag(n)) return;
    if (isLeaf(n)) {
      const Point* p = leafPts(n);
      for (std::uint32_t j = 0; j < n.count; ++j) recordRemoved(p[j]);
      return;
    }
    recordSubtree(n.left);
    recordSubtree(n.right);
  }

  // Inserts batch_ (all finite) into the tree.
  void insertBatch() {
    if (batch_.empty()) return;
    root_ = insertRec(root_, 0, batch_.size());
    batch_.clear();
  }

  // Inserts batch_[b, e) into subtree i; returns the subtree's new root.
  // Each visited node partitions its share of the batch by its split once; a
  // leaf takes its share while it has room, else it is rebuilt with it
  // (split into new leaves). The balance criterion (eq. 1) is checked
  // top-down with the child sizes the insertion will produce, so the first
  // violation met is the topmost one (Sec. III-E) and that subtree is
  // rebuilt together with its share.
  std::uint32_t insertRec(std::uint32_t i, std::size_t b, std::size_t e) {
    if (b >= e) return i;
    if (i == kNil) return buildRange(batch_, b, e);
    if (isLeaf(nodes_[i])) {
      materialize(i);
      Node& n = nodes_[i];
      if (n.count + (e - b) > kLeafCapacity) return rebuild(i, b, e);
      Point* p = leafPts(n);
      const bool tags = params_.downsample_m > 0.0;
      for (std::size_t k = b; k < e; ++k) {
        if (tags) leafTags(n)[n.count] = cubeTag(cubeOf(batch_[k]));
        p[n.count++] = batch_[k];
        expandBox(n, batch_[k]);
      }
      n.size = n.count;
      return i;
    }
    pushDown(i);
    const int a = nodes_[i].axis;
    const Scalar split = nodes_[i].split;
    prefetchNode(nodes_[i].left);
    prefetchNode(nodes_[i].right);
    const auto mid_it = std::partition(batch_.begin() + static_cast<std::ptrdiff_t>(b),
                                       batch_.begin() + static_cast<std::ptrdiff_t>(e),
                                       [a, split](const Point& p) { return Traits::coord(p, a) < split; });
    const std::size_t mid = static_cast<std::size_t>(mid_it - batch_.begin());
    {
      const Node& n = nodes_[i];
      const std::size_t size = n.size + (e - b);
      if (size >= params_.min_rebuild_size) {
        const std::size_t ls = (n.left == kNil ? 0 : nodes_[n.left].size) + (mid - b);
        const std::size_t rs = (n.right == kNil ? 0 : nodes_[n.right].size) + (e - mid);
        const double lim = params_.alpha_balance * static_cast<double>(size);
        if (static_cast<double>(ls) > lim || static_cast<double>(rs) > lim) return rebuild(i, b, e);
      }
    }
    const std::uint32_t l = insertRec(nodes_[i].left, b, mid);  // may reallocate nodes_
    nodes_[i].left = l;
    const std::uint32_t r = insertRec(nodes_[i].right, mid, e);
    nodes_[i].right = r;
    pullUp(i);
    return i;
  }

  // Down-sampling insert in one descent (Sec. III-C/D/E). batch_[b, e) holds
  // one point per cube; it is split down the tree by the splits, which all
  // lie on cube boundaries, so a cube's live point, if any, is in the leaf
  // its batch point reaches. That leaf replaces the live point in place when
  // the batch point is nearer the cube centre (no count change; a point in
  // the same cube is on the same side of every split, so the planes stay
  // valid) or drops the batch point (resolveLeaf). The points of cubes
  // without a live point ("fresh") are added to the leaf while it has room,
  // else the leaf is rebuilt with them; empty or dead subtrees take their
  // share through the plain insert.
  //
  // The balance criterion (eq. 1) is checked top-down, as in insertRec, but
  // the number of fresh points is only known below. The share (e - b) bounds
  // it: when even the share cannot unbalance node i, the descent goes on in
  // one pass (the common case: most of a scan re-observes known cubes); else
  // the subtree's share is resolved first (resolveOnly), and node i is
  // rebuilt with the fresh points or they go down through insertRec, exactly
  // as the two-pass insert did. Returns the subtree's new root.
  std::uint32_t resolveInsertRec(std::uint32_t i, std::size_t b, std::size_t e, InsertStats& st) {
    if (b >= e) return i;
    if (i == kNil) {
      fresh_count_ += e - b;
      return buildRange(batch_, b, e);
    }
    if (!alive(nodes_[i])) {
      fresh_count_ += e - b;
      return insertRec(i, b, e);
    }
    if (isLeaf(nodes_[i])) return finishLeaf(i, b, e, st);
    const std::size_t mid = partitionAt(i, b, e);
    const Node& n = nodes_[i];
    const std::uint32_t l = n.left, r = n.right;
    const std::size_t size = n.size + (e - b);
    if (size >= params_.min_rebuild_size) {
      const std::size_t lsize = l == kNil ? 0 : nodes_[l].size;
      const std::size_t rsize = r == kNil ? 0 : nodes_[r].size;
      const double lim = params_.alpha_balance * static_cast<double>(size);
      if (static_cast<double>(lsize + (mid - b)) > lim || static_cast<double>(rsize + (e - mid)) > lim) {
        // The share might unbalance i: count the fresh points first.
        const std::size_t fl = resolveOnly(l, b, mid, st);
        const std::size_t fr = resolveOnly(r, mid, e, st);
        moveBatch(mid, fr, fl);
        const std::size_t f = fl + (fr - mid);
        fresh_count_ += f - b;
        const std::size_t fsize = nodes_[i].size + (f - b);
        const double flim = params_.alpha_balance * static_cast<double>(fsize);
        if (fsize >= params_.min_rebuild_size &&
            (static_cast<double>(lsize + (fl - b)) > flim || static_cast<double>(rsize + (fr - mid)) > flim))
          return rebuild(i, b, f);
        const std::uint32_t nl = insertRec(l, b, fl);  // may reallocate nodes_
        nodes_[i].left = nl;
        const std::uint32_t nr = insertRec(r, fl, f);
        nodes_[i].right = nr;
        pullUp(i);
        return i;
      }
    }
    const std::uint32_t nl = resolveInsertRec(l, b, mid, st);  // may reallocate nodes_
    nodes_[i].left = nl;
    const std::uint32_t nr = resolveInsertRec(r, mid, e, st);
    nodes_[i].right = nr;
    pullUp(i);
    return i;
  }

  // Live leaf i and its share batch_[b, e): resolves, then appends the fresh
  // points or splits the leaf with them; returns the subtree's new root.
  std::uint32_t finishLeaf(std::uint32_t i, std::size_t b, std::size_t e, InsertStats& st) {
    const std::size_t nf = resolveLeaf(i, b, e, st);
    if (nf == b) return i;
    fresh_count_ += nf - b;
    Node& n = nodes_[i];
    if (n.count + (nf - b) > kLeafCapacity) return rebuild(i, b, nf);
    Point* q = leafPts(n);
    std::uint16_t* t = leafTags(n);
    for (std::size_t k = b; k < nf; ++k) {
      t[n.count] = fresh_tags_[k];  // resolveLeaf computed them
      q[n.count++] = batch_[k];
      expandBox(n, batch_[k]);
    }
    n.size = n.count;
    return i;
  }

  // Partitions batch_[b, e) by the split of internal node i ("left iff
  // coordinate < split"); returns the first right index. Prefetches the
  // children (and their leaf chunks) while it runs.
  std::size_t partitionAt(std::uint32_t i, std::size_t b, std::size_t e) {
    const Node& n = nodes_[i];
    const int a = n.axis;
    const Scalar split = n.split;
    const std::uint32_t l = n.left, r = n.right;
    prefetchNode(l);  // the loads overlap with the partition
    prefetchNode(r);
    // Hoare partition of batch_ and batch_keys_ in step (the same exchanges
    // as std::partition's bidirectional algorithm, so the same order).
    std::size_t f = b, t = e;
    for (;;) {
      while (f != t && Traits::coord(batch_[f], a) < split) ++f;
      if (f == t) break;
      --t;
      while (f != t && !(Traits::coord(batch_[t], a) < split)) --t;
      if (f == t) break;
      std::swap(batch_[f], batch_[t]);
      std::swap(batch_keys_[f], batch_keys_[t]);
      ++f;
    }
    const std::size_t mid = f;
    if (mid > b) prefetchChunk(l);
    if (e > mid) prefetchChunk(r);
    return mid;
  }
  // batch_[from, to) (and its cubes) moved down to start at `dest` <= from.
  void moveBatch(std::size_t from, std::size_t to, std::size_t dest) {
    std::copy(batch_.begin() + static_cast<std::ptrdiff_t>(from), batch_.begin() + static_cast<std::ptrdiff_t>(to),
              batch_.begin() + static_cast<std::ptrdiff_t>(dest));
    std::copy(batch_keys_.begin() + static_cast<std::ptrdiff_t>(from),
              batch_keys_.begin() + static_cast<std::ptrdiff_t>(to),
              batch_keys_.begin() + static_cast<std::ptrdiff_t>(dest));
  }

  // Live leaf i against batch_[b, e) (one point per cube): replaces or drops
  // as described above and compacts the fresh points to batch_[b, return)
  // (their cube tags to fresh_tags_[b, return)).
  //
  // The cube test reads 16-bit cube tags (cubeTag of each slot's cube, kept
  // beside the chunk) instead of the points: a leaf of ~40 points is 480 B
  // of coordinates and 120 floor computations, but 80 B of tags; only a
  // slot whose tag matches is read (sameCubeAsTagged confirms it). Every
  // leaf of a down-sampling tree keeps its tags: builds write them from the
  // cubes they compute anyway (makeLeaf of KeyedPoint), appends add the new
  // points' tags, in-place replacements keep the cube and so the tag, and a
  // removal moves the last tag with the last point.
  std::size_t resolveLeaf(std::uint32_t i, std::size_t b, std::size_t e, InsertStats& st) {
    Node& n = nodes_[i];
    Point* q = leafPts(n);
    const std::uint16_t* tags = leafTags(n);
    const std::uint32_t cnt = n.count;
    const Scalar ms = static_cast<Scalar>(params_.downsample_m) * Scalar(1.0001);  // a superset of "same cube"
    // Pass 1 finds each batch point's candidate slot from the tags alone and
    // starts loading that slot's point; pass 2 decides. The loads of a
    // leaf's candidates then overlap instead of one cache miss per point.
    for (std::size_t k = b; k < e; ++k) {
      const Point& p = batch_[k];
      const detail::CubeKey kp = batch_keys_[k];  // from the grouping pass
      const std::uint16_t tp = cubeTag(kp);
      fresh_tags_[k] = tp;
      std::uint32_t j = cnt;
      // Farther than a cube side from every leaf point: a new cube, known
      // without reading the tags.
      const bool outside = Traits::coord(p, 0) < n.lo[0] - ms || Traits::coord(p, 0) > n.hi[0] + ms ||
                           Traits::coord(p, 1) < n.lo[1] - ms || Traits::coord(p, 1) > n.hi[1] + ms ||
                           Traits::coord(p, 2) < n.lo[2] - ms || Traits::coord(p, 2) > n.hi[2] + ms;
      if (!outside) {
        j = findTag(tags, 0, cnt, tp);
#if defined(__GNUC__)
        if (j < cnt) __builtin_prefetch(&q[j]);
#endif
      }
      leaf_cand_[k] = static_cast<std::uint8_t>(j);
    }
    bool shrink = false;
    std::size_t nf = b;
    for (std::size_t k = b; k < e; ++k) {
      const Point p = batch_[k];
      const detail::CubeKey kp = batch_keys_[k];
      const std::uint16_t tp = fresh_tags_[k];
      std::uint32_t j = leaf_cand_[k];
      while (j < cnt && !sameCubeAsTagged(q[j], p, kp)) j = findTag(tags, j + 1, cnt, tp);
      if (j == cnt) {
        fresh_tags_[nf] = tp;
        batch_keys_[nf] = kp;
        batch_[nf++] = p;
      } else if (cubeCentreDist2(p, kp) < cubeCentreDist2(q[j], kp)) {
        recordRemoved(q[j]);
        // The live box stays exact without a pass over the leaf unless the
        // evicted point was on its boundary (then recomputed once below).
        shrink = shrink || onBoxBoundary(n, q[j]);
        q[j] = p;  // same cube: the stored index and tag stay right
        expandBox(n, p);
        ++st.replaced;
      } else {
        ++st.downsample_dropped;
      }
    }
    if (shrink) pullUp(i);
    return nf;
  }
  // First slot j in [from, cnt) of a leaf's tags with tags[j] == t, else cnt.
  // SSE2 (the x86-64 baseline) compares 8 tags per instruction: a new cube's
  // point is compared with every tag of its leaf (~40), which scalar code
  // did one at a time. Reads stay inside the chunk's kLeafCapacity tags.
  static std::uint32_t findTag(const std::uint16_t* tags, std::uint32_t from, std::uint32_t cnt, std::uint16_t t) {
    std::uint32_t j = from;
#if defined(__SSE2__)
    const __m128i tv = _mm_set1_epi16(static_cast<short>(t));
    for (; j < cnt && j + 8 <= kLeafCapacity; j += 8) {
      const __m128i v = _mm_loadu_si128(reinterpret_cast<const __m128i*>(tags + j));
      const unsigned mask = static_cast<unsigned>(_mm_movemask_epi8(_mm_cmpeq_epi16(v, tv)));
      if (mask != 0) {
        const std::uint32_t hit = j + static_cast<std::uint32_t>(__builtin_ctz(mask)) / 2;
        return hit < cnt ? hit : cnt;
      }
    }
#endif
    for (; j < cnt && tags[j] != t; ++j) {
    }
    return j < cnt ? j : cnt;  // the vector loop may step past cnt
  }
  static_assert(kLeafCapacity % 8 == 0, "findTag reads tags in groups of 8");

  // The cube's indices modulo 32, 32 and 64 (5 + 5 + 6 bits). Two cubes
  // with equal tags are equal or at least 32 cubes apart on some axis, so
  // equal tags of points less than 30 cube sides apart on every axis (their
  // indices then differ by at most 31 on each, rounding included) mean the
  // same cube, decided without computing the leaf point's cube; farther
  // pairs (sparse leaves) are compared exactly.
  static std::uint16_t cubeTag(const detail::CubeKey& k) {
    return static_cast<std::uint16_t>((static_cast<std::uint32_t>(k.x) & 31u) |
                                      ((static_cast<std::uint32_t>(k.y) & 31u) << 5) |
                                      ((static_cast<std::uint32_t>(k.z) & 63u) << 10));
  }
  // q (a leaf point with the tag of kp) is in cube kp, the cube of p.
  bool sameCubeAsTagged(const Point& q, const Point& p, const detail::CubeKey& kp) const {
    const double lim = 30.0 * params_.downsample_m;
    if (std::abs(c(q, 0) - c(p, 0)) < lim && std::abs(c(q, 1) - c(p, 1)) < lim && std::abs(c(q, 2) - c(p, 2)) < lim)
      return true;
    return cubeOf(q) == kp;
  }

  // Resolves batch_[b, e) against subtree i without inserting: compacts the
  // fresh points to batch_[b, return), left ones first (so that they stay
  // partitioned by i's split). Boxes changed by replacements are recomputed
  // on the way up.
  std::size_t resolveOnly(std::uint32_t i, std::size_t b, std::size_t e, InsertStats& st) {
    if (b >= e || i == kNil || !alive(nodes_[i])) return e;
    if (isLeaf(nodes_[i])) return resolveLeaf(i, b, e, st);
    const std::size_t mid = partitionAt(i, b, e);
    const std::uint32_t l = nodes_[i].left, r = nodes_[i].right;
    const std::size_t fl = resolveOnly(l, b, mid, st);
    const std::size_t fr = resolveOnly(r, mid, e, st);
    moveBatch(mid, fr, fl);
    pullUp(i);
    return fl + (fr - mid);
  }

  void prefetchNode(std::uint32_t i) const {
#if defined(__GNUC__)
    if (i != kNil) __builtin_prefetch(&nodes_[i]);
#else
    (void)i;
#endif
  }
  // The points of child i when it is a leaf (reads the node: call it once
  // the node has had time to arrive).
  void prefetchChunk(std::uint32_t i) const {
#if defined(__GNUC__)
    if (i == kNil || !isLeaf(nodes_[i])) return;
    // Down-sampling reads the tags first and then only the candidate
    // points (which resolveLeaf prefetches itself).
    const char* p = reinterpret_cast<const char*>(leafTags(nodes_[i]));
    const std::size_t bytes = static_cast<std::size_t>(nodes_[i].count) * sizeof(std::uint16_t);
    for (std::size_t off = 0; off < bytes; off += 64) __builtin_prefetch(p + off);
#else
    (void)i;
#endif
  }

  // Fills batch_ with the finite, in-range points of `points`, one per cube:
  // the one nearest the cube centre (ties: the first). Counts the rejected
  // points (in st and in the totals) and the points dropped within the batch.
  void selectPerCube(const std::vector<Point>& points, InsertStats& st) {
    batch_keys_.clear();
    if (selectPerCubePacked(points, st)) return;
    selectPerCubeKeyed(points, st);
  }

  // The common case of selectPerCube: the batch's cube range and its size
  // fit a 64-bit key (Morton code of the cube over the batch's range, then
  // the point's position in the batch), so an LSD radix sort of 8-byte keys
  // groups the cubes (ties keep input order: the position is the low part
  // of the key). A third of the memory traffic of sorting 32-byte records,
  // which is what this step costs on a 24,000-point scan. False (nothing
  // counted, nothing changed) when the keys do not fit.
  bool selectPerCubePacked(const std::vector<Point>& points, InsertStats& st) {
    if (points.size() >= (std::size_t{1} << 31)) return false;
    cubes_.clear();
    cube_src_.clear();
    cubes_.reserve(points.size());
    cube_src_.reserve(points.size());
    std::size_t nonfinite = 0, out_of_range = 0;
    std::int32_t lo[3] = {std::numeric_limits<std::int32_t>::max(), std::numeric_limits<std::int32_t>::max(),
                          std::numeric_limits<std::int32_t>::max()};
    std::int32_t hi[3] = {std::numeric_limits<std::int32_t>::min(), std::numeric_limits<std::int32_t>::min(),
                          std::numeric_limits<std::int32_t>::min()};
    for (std::size_t i = 0; i < points.size(); ++i) {
      detail::CubeKey k{0, 0, 0};
      if (!finite(points[i])) {
        ++nonfinite;
      } else if (!cubeOf(points[i], k)) {
        ++out_of_range;
      } else {
        cubes_.push_back(k);
        cube_src_.push_back(static_cast<std::uint32_t>(i));
        lo[0] = std::min(lo[0], k.x);
        hi[0] = std::max(hi[0], k.x);
        lo[1] = std::min(lo[1], k.y);
        hi[1] = std::max(hi[1], k.y);
        lo[2] = std::min(lo[2], k.z);
        hi[2] = std::max(hi[2], k.z);
      }
    }
    const std::size_t n = cubes_.size();
    int axis_bits = 0;
    for (int a = 0; a < 3; ++a) {
      if (n == 0) break;
      const std::uint64_t span = static_cast<std::uint64_t>(static_cast<std::int64_t>(hi[a]) - lo[a]);
      if (span > 2097151) return false;  // 21 bits per axis at most
      while ((span >> axis_bits) != 0) ++axis_bits;
    }
    int idx_bits = 0;
    while (n > 1 && ((n - 1) >> idx_bits) != 0) ++idx_bits;
    if (3 * axis_bits + idx_bits > 64) return false;
    st.rejected_nonfinite += nonfinite;
    st.rejected_out_of_range += out_of_range;
    rejected_nonfinite_ += nonfinite;
    rejected_out_of_range_ += out_of_range;
    if (n == 0) return true;
    keys_.resize(n);
    for (std::size_t j = 0; j < n; ++j) {
      const detail::CubeKey& k = cubes_[j];
      const std::uint64_t m = spread3(static_cast<std::uint64_t>(static_cast<std::int64_t>(k.x) - lo[0])) |
                              spread3(static_cast<std::uint64_t>(static_cast<std::int64_t>(k.y) - lo[1])) << 1 |
                              spread3(static_cast<std::uint64_t>(static_cast<std::int64_t>(k.z) - lo[2])) << 2;
      keys_[j] = (idx_bits == 0 ? m : (m << idx_bits)) | j;
    }
    // The keys are made in input order and the sort is stable, so sorting
    // by the code bits alone keeps ties in input order: the position bits
    // need no passes (3 passes instead of 5 on a LiDAR scan).
    radixSort(keys_, keys_tmp_, idx_bits, idx_bits + 3 * axis_bits);
    batch_.reserve(n);
    const std::uint64_t idx_mask = (std::uint64_t{1} << idx_bits) - 1;
    for (std::size_t g = 0; g < n;) {
      const std::uint64_t code = keys_[g] >> idx_bits;
      std::size_t e = g + 1;
      while (e < n && (keys_[e] >> idx_bits) == code) ++e;
      std::size_t best = static_cast<std::size_t>(keys_[g] & idx_mask);
      if (e - g > 1) {
        double best_d2 = cubeCentreDist2(points[cube_src_[best]], cubes_[best]);
        for (std::size_t t = g + 1; t < e; ++t) {
          const std::size_t j = static_cast<std::size_t>(keys_[t] & idx_mask);
          const double d2 = cubeCentreDist2(points[cube_src_[j]], cubes_[j]);
          if (d2 < best_d2) {
            best_d2 = d2;
            best = j;
          }
        }
        st.downsample_dropped += (e - g) - 1;
      }
      batch_.push_back(points[cube_src_[best]]);
      batch_keys_.push_back(cubes_[best]);
      g = e;
    }
    return true;
  }

  // Stable LSD radix sort of v by its bits [from, to) (digits of at most 11 bits).
  static void radixSort(std::vector<std::uint64_t>& v, std::vector<std::uint64_t>& tmp, int from, int to) {
    constexpr int kBits = 11;
    constexpr std::size_t kBuckets = std::size_t{1} << kBits;
    tmp.resize(v.size());
    std::uint32_t count[kBuckets];
    for (int shift = from; shift < to; shift += kBits) {
      std::fill(count, count + kBuckets, 0u);
      for (const std::uint64_t x : v) ++count[(x >> shift) & (kBuckets - 1)];
      if (count[(v.front() >> shift) & (kBuckets - 1)] == v.size()) continue;  // one digit value
      std::uint32_t sum = 0;
      for (std::uint32_t& cnt : count) {
        const std::uint32_t here = cnt;
        cnt = sum;
        sum += here;
      }
      for (const std::uint64_t x : v) tmp[count[(x >> shift) & (kBuckets - 1)]++] = x;
      v.swap(tmp);
    }
  }

  // selectPerCube for batches whose cube range or size does not fit the
  // packed keys: 32-byte records, radix or comparison sort (sortBatch).
  void selectPerCubeKeyed(const std::vector<Point>& points, InsertStats& st) {
    order_.clear();
    order_.reserve(points.size());
    std::size_t nonfinite = 0, out_of_range = 0;
    for (std::size_t i = 0; i < points.size(); ++i) {
      Keyed k{0, {0, 0, 0}, static_cast<std::uint32_t>(i), 0.0};
      if (!finite(points[i])) {
        ++nonfinite;
      } else if (!cubeOf(points[i], k.cube)) {
        ++out_of_range;
      } else {
        k.centre_d2 = cubeCentreDist2(points[i], k.cube);
        order_.push_back(k);
      }
    }
    st.rejected_nonfinite += nonfinite;
    st.rejected_out_of_range += out_of_range;
    rejected_nonfinite_ += nonfinite;
    rejected_out_of_range_ += out_of_range;
    if (order_.empty()) return;
    // Grouped by cube; the space-filling-curve order also keeps the batch
    // spatially coherent for the descents that follow.
    sortBatch();
    batch_.reserve(order_.size());
    for (std::size_t g = 0; g < order_.size();) {
      std::size_t e = g + 1;
      while (e < order_.size() && order_[e].cube == order_[g].cube) ++e;
      std::size_t best = g;
      double best_d2 = order_[g].centre_d2;
      for (std::size_t j = g + 1; j < e; ++j) {
        const double d2 = order_[j].centre_d2;
        if (d2 < best_d2) {
          best_d2 = d2;
          best = j;
        }
      }
      st.downsample_dropped += (e - g) - 1;
      batch_.push_back(points[order_[best].index]);
      batch_keys_.push_back(order_[best].cube);
      g = e;
    }
  }

  std::uint32_t maybeRebuild(std::uint32_t i) {
    if (i != kNil && violates(nodes_[i])) return rebuild(i);
    return i;
  }

  // After a removal below internal node i: frees it when both children are
  // gone, else recomputes it and applies the rebuild criteria.
  std::uint32_t afterRemoval(std::uint32_t i) {
    if (nodes_[i].left == kNil && nodes_[i].right == kNil) {
      freeNode(i);
      return kNil;
    }
    pullUp(i);
    return maybeRebuild(i);
  }
  // Removes slot j of leaf i by moving the last point into it (order inside
  // a leaf carries no meaning).
  void eraseSlot(Node& n, std::uint32_t j) {
    Point* q = leafPts(n);
    q[j] = q[n.count - 1];
    if (params_.downsample_m > 0.0) leafTags(n)[j] = leafTags(n)[n.count - 1];
    --n.count;
  }
  // A leaf emptied by a removal is freed (its parent may then be freed too).
  std::uint32_t afterLeafRemoval(std::uint32_t i) {
    if (nodes_[i].count == 0) {
      freeNode(i);
      return kNil;
    }
    pullUp(i);
    return i;
  }

  std::uint32_t removeExactRec(std::uint32_t i, const Point& p) {
    if (i == kNil) return i;
    Node& n = nodes_[i];
    if (!alive(n)) return i;
    for (int a = 0; a < 3; ++a) {
      const Scalar v = Traits::coord(p, a);
      if (v < n.lo[a] || v > n.hi[a]) return i;
    }
    // A live subtree carries no TreeDead flag, so no push-down is needed here.
    const std::size_t before = removed_count_;
    if (isLeaf(n)) {
      eraseLeafIf(n, [&](const Point& q) { return Traits::equal(q, p); });
      return removed_count_ == before ? i : afterLeafRemoval(i);
    }
    const std::uint32_t l = removeExactRec(nodes_[i].left, p);
    nodes_[i].left = l;
    const std::uint32_t r = removeExactRec(nodes_[i].right, p);
    nodes_[i].right = r;
    if (removed_count_ == before) return i;
    return afterRemoval(i);
  }

  /// Erases (and counts / records) the points of leaf n for which pred holds.
  template <class Pred>
  void eraseLeafIf(Node& n, Pred pred) {
    const Point* q = leafPts(n);
    for (std::uint32_t j = 0; j < n.count;) {
      if (pred(q[j])) {
        ++removed_count_;
        recordRemoved(q[j]);
        eraseSlot(n, j);
      } else {
        ++j;
      }
    }
  }

  std::uint32_t removeBoxRec(std::uint32_t i, const Aabb& b, bool inside) {
    if (i == kNil) return i;
    Node& n = nodes_[i];
    if (!alive(n)) return i;
    const bool disjoint = b.isEmpty() || boxDisjoint(n, b);
    const bool contained = !b.isEmpty() && boxInside(n, b);
    if (inside ? disjoint : contained) return i;
    const std::size_t before = removed_count_;
    if (isLeaf(n)) {
      eraseLeafIf(n, [&](const Point& q) { return pointIn(q, b) == inside; });
      return removed_count_ == before ? i : afterLeafRemoval(i);
    }
    if (inside ? contained : disjoint) {
      removed_count_ += n.size - n.invalid;
      recordSubtree(i);
      killSubtree(i);
      return maybeRebuild(i);
    }
    const std::uint32_t l = removeBoxRec(nodes_[i].left, b, inside);
    nodes_[i].left = l;
    const std::uint32_t r = removeBoxRec(nodes_[i].right, b, inside);
    nodes_[i].right = r;
    if (removed_count_ == before) return i;
    return afterRemoval(i);
  }

  // ---- queries (const, no shared state) -------------------------------------
  // Squared distance from q to the node's live box; NaN when it holds no
  // live point, so every "< bound" / "<= bound" test fails.
  static double boxDist2(const Node& n, const Vec3d& q) {
    if (n.lo[0] > n.hi[0]) return std::numeric_limits<double>::quiet_NaN();
    double d2 = 0.0;
    for (int a = 0; a < 3; ++a) {
      const double lo = static_cast<double>(n.lo[a]), hi = static_cast<double>(n.hi[a]);
      const double v = q[a];
      const double e = v < lo ? lo - v : (v > hi ? v - hi : 0.0);
      d2 += e * e;
    }
    return d2;
  }

  // Result sets of the k-NN search, holding slot indices. worst() is a
  // strict bound: a candidate is taken when d2 < worst(). Before the set is
  // full the bound is nextafter(max_distance^2), so "d2 <= max_distance^2"
  // stays inclusive.
  struct NearestSet {
    double best_d2;
    std::uint32_t best = kNil;
    double worst() const { return best_d2; }
    void add(double d2, std::uint32_t i) {
      best_d2 = d2;
      best = i;
    }
  };
  static constexpr std::size_t kSmallK = 32;
  struct SmallKSet {  // sorted array on the stack: k <= kSmallK
    std::size_t k;
    double bound;
    std::size_t n = 0;
    KnnItem items[kSmallK];
    double worst() const { return n == k ? items[n - 1].first : bound; }
    void add(double d2, std::uint32_t i) {
      std::size_t j = n < k ? n++ : k - 1;
      while (j > 0 && items[j - 1].first > d2) {
        items[j] = items[j - 1];
        --j;
      }
      items[j] = KnnItem(d2, i);
    }
  };
  struct HeapSet {  // max-heap for large k
    std::size_t k;
    double bound;
    std::vector<KnnItem> items;
    double worst() const { return items.size() == k ? items.front().first : bound; }
    void add(double d2, std::uint32_t i) {
      if (items.size() == k) {
        std::pop_heap(items.begin(), items.end());
        items.back() = KnnItem(d2, i);
      } else {
        items.emplace_back(d2, i);
      }
      std::push_heap(items.begin(), items.end());
    }
  };

  static double strictBound(double max_distance) {
    return std::nextafter(max_distance * max_distance, std::numeric_limits<double>::infinity());
  }

  // Depth-first k-NN search (Sec. III-F): near side of the split first; the
  // far side only when the split plane and then its
  // live box are closer than the current k-th distance, so most far children
  // are never loaded. Missing/dead children have NaN box distance and fail
  // every test. Leaves are scanned.
  template <typename Set>
  void searchRec(std::uint32_t i, const Vec3d& q, Set& s) const {
    const Node& n = nodes_[i];
    if (isLeaf(n)) {
      const Point* p = leafPts(n);
      const std::uint32_t base = slotOf(n, 0);
      for (std::uint32_t j = 0; j < n.count; ++j) {
        const double d2 = dist2(p[j], q);
        if (d2 < s.worst()) s.add(d2, base + j);
      }
      return;
    }
    // Both children are read next; start their loads now so the pointer
    // chase overlaps with this node's work.
#if defined(__GNUC__)
    if (n.left != kNil) __builtin_prefetch(&nodes_[n.left]);
    if (n.right != kNil) __builtin_prefetch(&nodes_[n.right]);
#endif
    const int a = n.axis;
    const double diff = q[a] - static_cast<double>(n.split);
    const std::uint32_t near = diff < 0.0 ? n.left : n.right;
    const std::uint32_t far = diff < 0.0 ? n.right : n.left;
    if (near != kNil && boxDist2(nodes_[near], q) < s.worst()) searchRec(near, q, s);
    // The plane test needs no memory access and rejects most far children
    // before their box is read.
    if (far != kNil && diff * diff < s.worst() &&
        boxDist2(nodes_[far], q) < s.worst())
      searchRec(far, q, s);
  }

  template <typename Set>
  void search(const Vec3d& q, Set& s) const {
    if (root_ != kNil && boxDist2(nodes_[root_], q) < s.worst()) searchRec(root_, q, s);
  }

  void collectLive(std::uint32_t i, std::vector<Point>& out) const {
    if (i == kNil) return;
    const Node& n = nodes_[i];
    if (!alive(n)) return;
    if (isLeaf(n)) {
      out.insert(out.end(), leafPts(n), leafPts(n) + n.count);
      return;
    }
    collectLive(n.left, out);
    collectLive(n.right, out);
  }

  void radiusRec(std::uint32_t i, const Vec3d& q, double r2, std::vector<Point>& out) const {
    if (i == kNil) return;
    const Node& n = nodes_[i];
    if (!(boxDist2(n, q) <= r2)) return;  // NaN (no live point) fails too
    if (isLeaf(n)) {
      const Point* p = leafPts(n);
      for (std::uint32_t j = 0; j < n.count; ++j)
        if (dist2(p[j], q) <= r2) out.push_back(p[j]);
      return;
    }
    radiusRec(n.left, q, r2, out);
    radiusRec(n.right, q, r2, out);
  }

  void boxRec(std::uint32_t i, const Aabb& b, std::vector<Point>& out) const {
    if (i == kNil) return;
    const Node& n = nodes_[i];
    if (!alive(n) || boxDisjoint(n, b)) return;
    if (boxInside(n, b)) {
      collectLive(i, out);
      return;
    }
    if (isLeaf(n)) {
      const Point* p = leafPts(n);
      for (std::uint32_t j = 0; j < n.count; ++j)
        if (pointIn(p[j], b)) out.push_back(p[j]);
      return;
    }
    boxRec(n.left, b, out);
    boxRec(n.right, b, out);
  }

  bool checkRec(std::uint32_t i, bool dead, std::uint32_t& size, std::uint32_t& invalid, double* lo,
                double* hi) const {
    const Node& n = nodes_[i];
    const bool this_dead = dead || deadFlag(n);
    for (int a = 0; a < 3; ++a) {
      lo[a] = std::numeric_limits<double>::infinity();
      hi[a] = -lo[a];
    }
    if (isLeaf(n)) {
      if (n.count > kLeafCapacity || n.left >= slots_.size() / kLeafCapacity) return false;
      size = n.count;
      invalid = this_dead ? n.count : 0;
      if (!this_dead) {
        const Point* p = leafPts(n);
        for (std::uint32_t j = 0; j < n.count; ++j)
          for (int a = 0; a < 3; ++a) {
            lo[a] = std::min(lo[a], c(p[j], a));
            hi[a] = std::max(hi[a], c(p[j], a));
          }
        if (params_.downsample_m > 0.0) {  // every leaf's cube tags (resolveLeaf)
          if (cube_tags_.size() != slots_.size()) return false;
          for (std::uint32_t j = 0; j < n.count; ++j)
            if (leafTags(n)[j] != cubeTag(cubeOf(p[j]))) return false;
        }
      }
    } else {
      size = 0;
      invalid = 0;
      for (const std::uint32_t ch : {n.left, n.right}) {
        if (ch == kNil) continue;
        std::uint32_t s2 = 0, i2 = 0;
        double l2[3], h2[3];
        if (!checkRec(ch, this_dead, s2, i2, l2, h2)) return false;
        // Plane pruning needs left live points <= split <= right live points.
        const double split = static_cast<double>(n.split);
        if (!this_dead && i2 < s2 &&
            (ch == n.left ? h2[n.axis] > split : l2[n.axis] < split))
          return false;
        size += s2;
        invalid += i2;
        for (int a = 0; a < 3; ++a) {
          lo[a] = std::min(lo[a], l2[a]);
          hi[a] = std::max(hi[a], h2[a]);
        }
      }
    }
    if (dead) return true;  // stats below a TreeDead flag are stale by design
    if (n.size != size || n.invalid != invalid) return false;
    for (int a = 0; a < 3; ++a) {
      if (invalid < size && (static_cast<double>(n.lo[a]) != lo[a] || static_cast<double>(n.hi[a]) != hi[a]))
        return false;
      if (invalid == size && n.lo[a] <= n.hi[a]) return false;
    }
    return true;
  }

  std::size_t heightRec(std::uint32_t i) const {
    if (i == kNil) return 0;
    const Node& n = nodes_[i];
    if (isLeaf(n)) return 1;
    return 1 + std::max(heightRec(n.left), heightRec(n.right));
  }

  IkdTreeParams params_;
  double inv_m_ = 0.0;  // 1 / downsample_m (0 when off)
  detail::LargeVector<Node> nodes_;
  std::vector<std::uint32_t> free_;     // free node ids
  detail::LargeVector<Point> slots_;    // leaf chunks of kLeafCapacity points
  detail::LargeVector<std::uint16_t> cube_tags_;  // down-sampling: cubeTag of each slot
  std::vector<std::uint32_t> free_chunks_;
  std::uint32_t root_ = kNil;
  std::vector<Point> removed_;
  std::size_t rejected_nonfinite_ = 0;
  std::size_t rejected_out_of_range_ = 0;
  // Scratch of the mutating operations only (queries never touch these).
  std::size_t removed_count_ = 0;
  std::vector<Point> batch_;  // points insert() adds to the tree
  std::vector<Keyed> order_;
  std::vector<Keyed> radix_tmp_;
  std::size_t fresh_count_ = 0;  // insert(): batch points of cubes without a live point
  std::vector<std::uint16_t> fresh_tags_;  // insert(): cube tags of the fresh points (resolveLeaf)
  std::vector<detail::CubeKey> batch_keys_;  // down-sampling insert: cube of each batch_ point
  std::vector<std::uint8_t> leaf_cand_;     // resolveLeaf: its candidate slot (count = none)
  std::vector<Point> scratch_pts_;
  std::vector<std::uint32_t> scratch_idx_;
  std::vector<std::uint32_t> scratch_chunks_;
  std::vector<std::uint32_t> hist_;  // build: cube slab histogram
  detail::LargeVector<KeyedPoint> kpts_;  // build (down-sampling): the points with their cubes
  std::vector<detail::CubeKey> cubes_;     // selectPerCubePacked: cube of each kept point
  std::vector<std::uint32_t> cube_src_;    // ... and its index in the input
  std::vector<std::uint64_t> keys_, keys_tmp_;
};

}  // namespace kdtree
}  // namespace bubble
