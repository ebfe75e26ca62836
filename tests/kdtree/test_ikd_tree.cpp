// Tests of bubble::kdtree::IkdTree against a brute-force oracle (linear scan)
// and nanoflann's static index (second oracle) after random sequences of
// insert / remove / removeBox / removeOutside, plus the down-sampling
// invariant, size accounting, empty-tree and error paths, NaN rejection, a
// user-defined point type and concurrent const queries.
#include <gtest/gtest.h>
#include <nanoflann.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <map>
#include <random>
#include <set>
#include <thread>
#include <tuple>
#include <vector>

#include "bubble/kdtree/ikd_tree.hpp"

namespace {

using bubble::Aabb;
using bubble::Vec3d;
using bubble::Vec3f;
using bubble::kdtree::IkdTree;
using bubble::kdtree::IkdTreeParams;
using bubble::kdtree::InsertStats;
using bubble::kdtree::PointTraits;

template <typename P>
Vec3d toD(const P& p) {
  using T = PointTraits<P>;
  return Vec3d(T::coord(p, 0), T::coord(p, 1), T::coord(p, 2));
}

template <typename P>
std::tuple<double, double, double> key(const P& p) {
  const Vec3d d = toD(p);
  return {d.x(), d.y(), d.z()};
}

template <typename P>
std::multiset<std::tuple<double, double, double>> keys(const std::vector<P>& v) {
  std::multiset<std::tuple<double, double, double>> s;
  for (const auto& p : v) s.insert(key(p));
  return s;
}

template <typename P>
P makePoint(double x, double y, double z) {
  using S = typename PointTraits<P>::Scalar;
  P p;
  p.x() = static_cast<S>(x);
  p.y() = static_cast<S>(y);
  p.z() = static_cast<S>(z);
  return p;
}

// The oracle: a plain vector of live points with the same semantics.
template <typename P>
struct BruteForce {
  std::vector<P> pts;

  void insert(const std::vector<P>& in) {
    for (const auto& p : in)
      if (toD(p).allFinite()) pts.push_back(p);
  }
  std::size_t remove(const std::vector<P>& in) {
    std::size_t n = 0;
    for (const auto& q : in) {
      auto it = std::remove_if(pts.begin(), pts.end(), [&](const P& p) { return key(p) == key(q); });
      n += static_cast<std::size_t>(pts.end() - it);
      pts.erase(it, pts.end());
    }
    return n;
  }
  std::size_t removeIf(bool inside, const Aabb& b, std::vector<P>* removed) {
    std::vector<P> keep;
    for (const auto& p : pts) {
      if (b.contains(toD(p)) == inside) {
        removed->push_back(p);
      } else {
        keep.push_back(p);
      }
    }
    const std::size_t n = pts.size() - keep.size();
    pts.swap(keep);
    return n;
  }
  std::vector<double> knnD2(const Vec3d& q, std::size_t k, double maxd) const {
    std::vector<double> d;
    for (const auto& p : pts) {
      const double d2 = (toD(p) - q).squaredNorm();
      if (d2 <= maxd * maxd) d.push_back(d2);
    }
    std::sort(d.begin(), d.end());
    if (d.size() > k) d.resize(k);
    return d;
  }
  std::vector<P> radius(const Vec3d& q, double r) const {
    std::vector<P> out;
    for (const auto& p : pts)
      if ((toD(p) - q).squaredNorm() <= r * r) out.push_back(p);
    return out;
  }
  std::vector<P> box(const Aabb& b) const {
    std::vector<P> out;
    for (const auto& p : pts)
      if (b.contains(toD(p))) out.push_back(p);
    return out;
  }
};

// nanoflann second oracle over a copy of the oracle's points.
struct NfCloud {
  std::vector<Vec3d> pts;
  std::size_t kdtree_get_point_count() const { return pts.size(); }
  double kdtree_get_pt(std::size_t i, std::size_t d) const { return pts[i][static_cast<int>(d)]; }
  template <class B>
  bool kdtree_get_bbox(B&) const {
    return false;
  }
};
using NfIndex = nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<double, NfCloud>, NfCloud, 3>;

template <typename P>
std::vector<P> randomPoints(std::mt19937& rng, std::size_t n, double lo, double hi) {
  std::uniform_real_distribution<double> u(lo, hi);
  std::vector<P> v;
  v.reserve(n);
  for (std::size_t i = 0; i < n; ++i) v.push_back(makePoint<P>(u(rng), u(rng), u(rng)));
  return v;
}

Aabb randomBox(std::mt19937& rng, double lo, double hi, double max_side) {
  std::uniform_real_distribution<double> u(lo, hi), s(0.1, max_side);
  const Vec3d a(u(rng), u(rng), u(rng));
  return Aabb(a, a + Vec3d(s(rng), s(rng), s(rng)));
}

template <typename P>
void expectQueriesAgree(const IkdTree<P>& tree, const BruteForce<P>& bf, std::mt19937& rng, int n_queries) {
  ASSERT_EQ(tree.size(), bf.pts.size());
  NfCloud cloud;
  for (const auto& p : bf.pts) cloud.pts.push_back(toD(p));
  NfIndex nf(3, cloud, nanoflann::KDTreeSingleIndexAdaptorParams(10));
  if (!cloud.pts.empty()) nf.buildIndex();

  // Unbounded queries must still skip tombstones and dead subtrees.
  const double inf = std::numeric_limits<double>::infinity();
  EXPECT_EQ(tree.radius(Vec3d(5, 5, 5), inf).size(), bf.pts.size());
  EXPECT_EQ(tree.knn(Vec3d(5, 5, 5), bf.pts.size() + 10).size(), bf.pts.size());

  std::uniform_real_distribution<double> u(-1.0, 11.0);
  for (int t = 0; t < n_queries; ++t) {
    const Vec3d q(u(rng), u(rng), u(rng));
    // k-NN (unbounded and bounded) vs brute force and nanoflann.
    for (std::size_t k : {std::size_t{1}, std::size_t{5}, std::size_t{17}}) {
      const auto got = tree.knn(q, k);
      const auto want = bf.knnD2(q, k, std::numeric_limits<double>::infinity());
      ASSERT_EQ(got.size(), want.size());
      for (std::size_t i = 0; i < got.size(); ++i) {
        EXPECT_DOUBLE_EQ(got[i].squared_distance, want[i]) << "k " << k << " i " << i;
        EXPECT_DOUBLE_EQ((toD(got[i].point) - q).squaredNorm(), got[i].squared_distance);
        if (i > 0) {
          EXPECT_LE(got[i - 1].squared_distance, got[i].squared_distance);
        }
      }
      if (!cloud.pts.empty()) {
        std::vector<std::uint32_t> idx(k);
        std::vector<double> d2(k);
        const std::size_t n = nf.knnSearch(q.data(), k, idx.data(), d2.data());
        ASSERT_EQ(n, got.size());
        for (std::size_t i = 0; i < n; ++i) EXPECT_NEAR(d2[i], got[i].squared_distance, 1e-12);
      }
      const double maxd = 0.8;
      const auto gotb = tree.knn(q, k, maxd);
      const auto wantb = bf.knnD2(q, k, maxd);
      ASSERT_EQ(gotb.size(), wantb.size());
      for (std::size_t i = 0; i < gotb.size(); ++i) EXPECT_DOUBLE_EQ(gotb[i].squared_distance, wantb[i]);
    }
    // Bounded nearest distance vs brute force, at bounds below, near and
    // above the nearest distance (the bound is inclusive: the exact nearest
    // distance as bound finds it).
    {
      const auto all = bf.knnD2(q, 1, std::numeric_limits<double>::infinity());
      const double exact = all.empty() ? 0.0 : std::sqrt(all[0]);
      for (double maxd : {0.0, 0.3, 0.8, 2.0, exact, 0.999 * exact, std::numeric_limits<double>::infinity()}) {
        const auto want = bf.knnD2(q, 1, maxd);
        const double got = tree.nearestDistanceWithin(q, maxd);
        if (want.empty()) {
          EXPECT_EQ(got, std::numeric_limits<double>::infinity()) << "maxd " << maxd;
        } else {
          EXPECT_DOUBLE_EQ(got, std::sqrt(want[0])) << "maxd " << maxd;
        }
        const auto k1 = tree.knn(q, 1, maxd);
        EXPECT_EQ(k1.empty(), got == std::numeric_limits<double>::infinity());
        if (!k1.empty()) {
          EXPECT_EQ(got, std::sqrt(k1.front().squared_distance));
        }
      }
    }
    // nearest / nearestDistance.
    const auto nn = tree.nearest(q);
    const auto nd = tree.nearestDistance(q);
    if (bf.pts.empty()) {
      EXPECT_FALSE(nn.has_value());
      EXPECT_FALSE(nd.has_value());
    } else {
      const auto want = bf.knnD2(q, 1, std::numeric_limits<double>::infinity());
      ASSERT_TRUE(nn.has_value());
      ASSERT_TRUE(nd.has_value());
      EXPECT_DOUBLE_EQ(nn->squared_distance, want[0]);
      EXPECT_DOUBLE_EQ(*nd, std::sqrt(want[0]));
    }
    // radius set vs brute force, and its size vs nanoflann (strict < radius
    // there; ties have probability zero on continuous random data).
    const double r = 0.9;
    const auto rad = tree.radius(q, r);
    EXPECT_EQ(keys(rad), keys(bf.radius(q, r)));
    if (!cloud.pts.empty()) {
      std::vector<std::pair<std::uint32_t, double>> m;
      nf.radiusSearch(q.data(), r * r, m, nanoflann::SearchParams());
      EXPECT_EQ(m.size(), rad.size());
    }
    // box set.
    const Aabb b = randomBox(rng, -1.0, 10.0, 3.0);
    EXPECT_EQ(keys(tree.box(b)), keys(bf.box(b)));
  }
}

template <typename P>
void randomSequence(unsigned seed, const IkdTreeParams& params) {
  std::mt19937 rng(seed);
  IkdTree<P> tree(params);
  BruteForce<P> bf;
  auto init = randomPoints<P>(rng, 800, 0.0, 10.0);
  tree.build(init);
  bf.insert(init);
  ASSERT_TRUE(tree.checkInvariants());
  ASSERT_EQ(keys(tree.box(Aabb(Vec3d::Constant(-1e9), Vec3d::Constant(1e9)))), keys(bf.pts));
  expectQueriesAgree(tree, bf, rng, 10);
  std::uniform_int_distribution<int> op(0, 9);
  for (int step = 0; step < 60; ++step) {
    const int o = op(rng);
    if (o <= 4) {  // insert, sometimes duplicates of live points
      auto in = randomPoints<P>(rng, 150, 0.0, 10.0);
      if (!bf.pts.empty() && o == 0) {
        for (int j = 0; j < 10; ++j) in.push_back(bf.pts[rng() % bf.pts.size()]);
      }
      const InsertStats st = tree.insert(in);
      EXPECT_EQ(st.inserted, in.size());
      bf.insert(in);
    } else if (o <= 6) {  // exact removal: some live points and some absent ones
      std::vector<P> del;
      for (int j = 0; j < 40 && !bf.pts.empty(); ++j) del.push_back(bf.pts[rng() % bf.pts.size()]);
      auto absent = randomPoints<P>(rng, 5, 0.0, 10.0);
      del.insert(del.end(), absent.begin(), absent.end());
      const std::size_t want = bf.remove(del);
      EXPECT_EQ(tree.remove(del), want);
      (void)tree.takeRemoved();
    } else if (o <= 8) {  // box delete
      const Aabb b = randomBox(rng, 0.0, 9.0, 2.5);
      std::vector<P> removed;
      const std::size_t want = bf.removeIf(true, b, &removed);
      EXPECT_EQ(tree.removeBox(b), want);
      if (params.record_removed) {
        EXPECT_EQ(keys(tree.takeRemoved()), keys(removed));
      }
    } else {  // remove outside a large box
      const Aabb b = randomBox(rng, -0.5, 1.0, 9.5);
      std::vector<P> removed;
      const std::size_t want = bf.removeIf(false, b, &removed);
      EXPECT_EQ(tree.removeOutside(b), want);
      if (params.record_removed) {
        EXPECT_EQ(keys(tree.takeRemoved()), keys(removed));
      }
    }
    ASSERT_EQ(tree.size(), bf.pts.size()) << "step " << step;
    ASSERT_TRUE(tree.checkInvariants()) << "step " << step << " op " << o;
    ASSERT_EQ(keys(tree.box(Aabb(Vec3d::Constant(-1e9), Vec3d::Constant(1e9)))), keys(bf.pts))
        << "step " << step << " op " << o;
    if (step % 6 == 5) expectQueriesAgree(tree, bf, rng, 8);
  }
  expectQueriesAgree(tree, bf, rng, 10);
}

TEST(IkdTree, RandomSequencesMatchOraclesFloat) {
  for (unsigned seed = 1; seed <= 4; ++seed) randomSequence<Vec3f>(seed, IkdTreeParams{});
}

TEST(IkdTree, RandomSequencesMatchOraclesDouble) {
  for (unsigned seed = 11; seed <= 14; ++seed) randomSequence<Vec3d>(seed, IkdTreeParams{});
}

TEST(IkdTree, RandomSequencesWithAggressiveRebuilds) {
  IkdTreeParams p;
  p.alpha_balance = 0.55;
  p.alpha_delete = 0.1;
  p.min_rebuild_size = 2;
  for (unsigned seed = 21; seed <= 23; ++seed) randomSequence<Vec3f>(seed, p);
  p.alpha_balance = 0.95;
  p.alpha_delete = 0.95;
  p.min_rebuild_size = 1024;
  p.record_removed = false;
  for (unsigned seed = 24; seed <= 26; ++seed) randomSequence<Vec3d>(seed, p);
}

TEST(IkdTree, EmptyTreeQueries) {
  IkdTree<Vec3f> tree;
  const Vec3d q(1, 2, 3);
  EXPECT_EQ(tree.size(), 0u);
  EXPECT_TRUE(tree.empty());
  EXPECT_FALSE(tree.nearest(q).has_value());
  EXPECT_FALSE(tree.nearestDistance(q).has_value());
  EXPECT_TRUE(tree.knn(q, 5).empty());
  EXPECT_EQ(tree.nearestDistanceWithin(q, 10.0), std::numeric_limits<double>::infinity());
  EXPECT_TRUE(tree.radius(q, 10.0).empty());
  EXPECT_TRUE(tree.box(Aabb(Vec3d::Constant(-100), Vec3d::Constant(100))).empty());
  EXPECT_EQ(tree.removeBox(Aabb::around(q, 1.0)), 0u);
  EXPECT_EQ(tree.removeOutside(Aabb::around(q, 1.0)), 0u);
  EXPECT_EQ(tree.remove({Vec3f(1, 2, 3)}), 0u);
  tree.build({});
  EXPECT_EQ(tree.size(), 0u);
  EXPECT_EQ(tree.insert({}).inserted, 0u);
  EXPECT_TRUE(tree.takeRemoved().empty());

  // Everything deleted: the tree answers "no point" again.
  tree.insert({Vec3f(1, 1, 1), Vec3f(2, 2, 2)});
  EXPECT_EQ(tree.knn(q, 0).size(), 0u);
  EXPECT_EQ(tree.removeOutside(Aabb()), 2u);
  EXPECT_EQ(tree.size(), 0u);
  EXPECT_FALSE(tree.nearestDistance(q).has_value());
  // And it can grow again after that.
  tree.insert({Vec3f(5, 5, 5)});
  ASSERT_TRUE(tree.nearestDistance(Vec3d(5, 5, 6)).has_value());
  EXPECT_NEAR(*tree.nearestDistance(Vec3d(5, 5, 6)), 1.0, 1e-12);
}

TEST(IkdTree, NonFiniteRejectedAndCounted) {
  IkdTree<Vec3d> tree;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  tree.build({Vec3d(0, 0, 0), Vec3d(nan, 0, 0), Vec3d(1, 1, 1)});
  EXPECT_EQ(tree.size(), 2u);
  EXPECT_EQ(tree.rejectedNonFinite(), 1u);
  const InsertStats st = tree.insert({Vec3d(0, inf, 0), Vec3d(2, 2, 2), Vec3d(0, 0, -inf)});
  EXPECT_EQ(st.inserted, 1u);
  EXPECT_EQ(st.rejected_nonfinite, 2u);
  EXPECT_EQ(tree.rejectedNonFinite(), 3u);
  EXPECT_EQ(tree.size(), 3u);
  EXPECT_EQ(tree.remove({Vec3d(nan, nan, nan)}), 0u);
  const auto all = tree.box(Aabb(Vec3d::Constant(-inf), Vec3d::Constant(inf)));
  EXPECT_EQ(all.size(), 3u);
  for (const auto& p : all) EXPECT_TRUE(p.allFinite());
  tree.clear();
  EXPECT_EQ(tree.rejectedNonFinite(), 0u);
}

TEST(IkdTree, BadInputsThrow) {
  IkdTree<Vec3f> tree;
  tree.insert({Vec3f(1, 1, 1)});
  const double nan = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW(tree.nearest(Vec3d(nan, 0, 0)), bubble::InvalidArgument);
  EXPECT_THROW(tree.nearestDistance(Vec3d(0, std::numeric_limits<double>::infinity(), 0)),
               bubble::InvalidArgument);
  EXPECT_THROW(tree.knn(Vec3d(0, 0, 0), 3, -1.0), bubble::InvalidArgument);
  EXPECT_THROW(tree.knn(Vec3d(0, 0, 0), 3, nan), bubble::InvalidArgument);
  EXPECT_THROW(tree.nearestDistanceWithin(Vec3d(0, 0, 0), -1.0), bubble::InvalidArgument);
  EXPECT_THROW(tree.nearestDistanceWithin(Vec3d(0, 0, 0), nan), bubble::InvalidArgument);
  EXPECT_THROW(tree.nearestDistanceWithin(Vec3d(nan, 0, 0), 1.0), bubble::InvalidArgument);
  EXPECT_THROW(tree.radius(Vec3d(0, 0, 0), -0.5), bubble::InvalidArgument);
  EXPECT_THROW(tree.box(Aabb(Vec3d(nan, 0, 0), Vec3d(1, 1, 1))), bubble::InvalidArgument);
  EXPECT_THROW(tree.removeBox(Aabb(Vec3d(0, 0, 0), Vec3d(1, nan, 1))), bubble::InvalidArgument);
  EXPECT_EQ(tree.size(), 1u);  // nothing half-changed
}

TEST(IkdTree, ParamsValidation) {
  auto expectField = [](IkdTreeParams p, const std::string& field) {
    try {
      IkdTree<Vec3f> t(p);
      FAIL() << "expected InvalidArgument for " << field;
    } catch (const bubble::InvalidArgument& e) {
      EXPECT_NE(std::string(e.what()).find(field), std::string::npos) << e.what();
    }
  };
  IkdTreeParams p;
  EXPECT_NO_THROW(p.validate());
  p.alpha_balance = 0.5;
  expectField(p, "IkdTreeParams.alpha_balance");
  p = {};
  p.alpha_balance = 1.0;
  expectField(p, "IkdTreeParams.alpha_balance");
  p = {};
  p.alpha_delete = 0.0;
  expectField(p, "IkdTreeParams.alpha_delete");
  p = {};
  p.alpha_delete = std::numeric_limits<double>::quiet_NaN();
  expectField(p, "IkdTreeParams.alpha_delete");
  p = {};
  p.downsample_m = -0.1;
  expectField(p, "IkdTreeParams.downsample_m");
  p = {};
  p.downsample_m = std::numeric_limits<double>::infinity();
  expectField(p, "IkdTreeParams.downsample_m");
  p = {};
  p.min_rebuild_size = 1;
  expectField(p, "IkdTreeParams.min_rebuild_size");
}

// Cube of the down-sampling grid and the distance to its centre, as the
// tree's contract states them (grid aligned at the origin).
std::array<long long, 3> cubeOf(const Vec3d& p, double m) {
  return {static_cast<long long>(std::floor(p.x() / m)), static_cast<long long>(std::floor(p.y() / m)),
          static_cast<long long>(std::floor(p.z() / m))};
}
double centreDist2(const Vec3d& p, const std::array<long long, 3>& k, double m) {
  const Vec3d c((static_cast<double>(k[0]) + 0.5) * m, (static_cast<double>(k[1]) + 0.5) * m,
                (static_cast<double>(k[2]) + 0.5) * m);
  return (p - c).squaredNorm();
}

TEST(IkdTree, DownsamplingKeepsNearestToCubeCentre) {
  const double m = 0.5;
  IkdTreeParams params;
  params.downsample_m = m;
  IkdTree<Vec3f> tree(params);
  std::mt19937 rng(7);
  std::map<std::array<long long, 3>, std::pair<double, Vec3d>> best;  // oracle: nearest per cube
  std::size_t inserted = 0, dropped = 0, replaced = 0, total = 0;
  auto feed = [&](const std::vector<Vec3f>& in) {
    for (const auto& p : in) {
      const Vec3d d = p.cast<double>();
      const auto k = cubeOf(d, m);
      const double c2 = centreDist2(d, k, m);
      auto it = best.find(k);
      if (it == best.end() || c2 < it->second.first) best[k] = {c2, d};
    }
  };
  auto first = randomPoints<Vec3f>(rng, 3000, 0.0, 5.0);
  tree.build(first);
  feed(first);
  for (int round = 0; round < 10; ++round) {
    auto in = randomPoints<Vec3f>(rng, 1000, 0.0, 5.0);
    const InsertStats st = tree.insert(in);
    feed(in);
    inserted += st.inserted;
    dropped += st.downsample_dropped;
    replaced += st.replaced;
    total += in.size();
    EXPECT_EQ(st.inserted + st.downsample_dropped, in.size());
  }
  EXPECT_EQ(tree.size(), best.size());
  EXPECT_EQ(tree.size(), std::min<std::size_t>(1000, 3000) > 0 ? best.size() : 0u);
  EXPECT_EQ(tree.takeRemoved().size(), replaced);  // replaced points are reported as removed
  EXPECT_GT(dropped, 0u);
  EXPECT_GT(replaced, 0u);
  EXPECT_EQ(inserted + dropped, total);
  const auto live = tree.box(Aabb(Vec3d::Constant(-1), Vec3d::Constant(6)));
  std::set<std::array<long long, 3>> seen;
  for (const auto& p : live) {
    const auto k = cubeOf(p.cast<double>(), m);
    EXPECT_TRUE(seen.insert(k).second) << "two live points in one cube";
    ASSERT_TRUE(best.count(k));
    EXPECT_EQ(best[k].second, p.cast<double>()) << "kept point is not the one nearest the cube centre";
  }
}

TEST(IkdTree, DownsamplingInvariantUnderRemovals) {
  const double m = 0.3;
  IkdTreeParams params;
  params.downsample_m = m;
  params.min_rebuild_size = 4;
  IkdTree<Vec3d> tree(params);
  BruteForce<Vec3d> live;  // rebuilt from the tree each round
  std::mt19937 rng(99);
  for (int round = 0; round < 25; ++round) {
    tree.insert(randomPoints<Vec3d>(rng, 400, 0.0, 4.0));
    if (round % 3 == 0) tree.removeBox(randomBox(rng, 0.0, 3.0, 1.5));
    if (round % 5 == 4) tree.removeOutside(Aabb(Vec3d::Constant(0.2), Vec3d::Constant(3.8)));
    if (round % 4 == 1) {
      auto all = tree.box(Aabb(Vec3d::Constant(-1), Vec3d::Constant(5)));
      all.resize(all.size() / 3);
      EXPECT_EQ(tree.remove(all), all.size());
    }
    const auto all = tree.box(Aabb(Vec3d::Constant(-1), Vec3d::Constant(5)));
    ASSERT_EQ(all.size(), tree.size());
    std::set<std::array<long long, 3>> seen;
    for (const auto& p : all) EXPECT_TRUE(seen.insert(cubeOf(p, m)).second) << "round " << round;
  }
  // After removals, an emptied cube accepts a new point again.
  tree.removeBox(Aabb(Vec3d::Constant(-1), Vec3d::Constant(5)));
  EXPECT_EQ(tree.size(), 0u);
  // Cube [0.9, 1.2)^3 has its centre at 1.05.
  EXPECT_EQ(tree.insert({Vec3d(1.0, 1.0, 1.0)}).inserted, 1u);
  EXPECT_EQ(tree.insert({Vec3d(1.1, 1.15, 1.0)}).downsample_dropped, 1u);
  EXPECT_EQ(tree.insert({Vec3d(1.04, 1.06, 1.05)}).replaced, 1u);
  EXPECT_EQ(tree.size(), 1u);
}

// Splits of a down-sampling tree lie on cube faces, and the per-cube
// decision is made in one leaf; points placed on and next to the faces of
// the grid (0.1 m is not a binary fraction, so float rounding sits right at
// the faces), negative coordinates included, must still leave exactly the
// nearest-to-centre point of every cube, batch after batch.
TEST(IkdTree, DownsamplingOnCubeFacesMatchesPerCubeOracle) {
  const double m = 0.1;
  IkdTreeParams params;
  params.downsample_m = m;
  params.min_rebuild_size = 8;
  IkdTree<Vec3f> tree(params);
  std::map<std::array<long long, 3>, std::pair<double, Vec3f>> best;
  std::mt19937 rng(5);
  std::uniform_int_distribution<int> cell(-12, 12);
  std::uniform_int_distribution<int> nudge(-2, 2);
  std::uniform_real_distribution<double> inside(0.0, m);
  for (int round = 0; round < 40; ++round) {
    std::vector<Vec3f> in;
    for (int j = 0; j < 300; ++j) {
      float v[3];
      for (float& x : v) {
        // A face k*m moved by a few float ulps, or a point inside a cube.
        x = static_cast<float>(cell(rng) * m);
        if (j % 3 == 0) {
          x = static_cast<float>(cell(rng) * m + inside(rng));
        } else {
          for (int s = nudge(rng); s != 0; s += s > 0 ? -1 : 1)
            x = std::nextafter(x, s > 0 ? 1e9f : -1e9f);
        }
      }
      in.emplace_back(v[0], v[1], v[2]);
    }
    tree.insert(in);
    for (const auto& p : in) {
      const Vec3d d = p.cast<double>();
      const auto k = cubeOf(d, m);
      const double c2 = centreDist2(d, k, m);
      auto it = best.find(k);
      if (it == best.end() || c2 < it->second.first) best[k] = {c2, p};
    }
    if (round % 10 == 9) {
      const Aabb b = randomBox(rng, -1.2, 0.8, 0.9);
      tree.removeBox(b);
      for (auto it = best.begin(); it != best.end();) {
        it = b.contains(it->second.second.cast<double>()) ? best.erase(it) : std::next(it);
      }
    }
    ASSERT_TRUE(tree.checkInvariants()) << "round " << round;
    BruteForce<Vec3f> want;
    for (const auto& kv : best) want.pts.push_back(kv.second.second);
    ASSERT_EQ(keys(tree.box(Aabb(Vec3d::Constant(-2), Vec3d::Constant(2)))), keys(want.pts)) << "round " << round;
  }
}

// Pools of 4 MiB and more take the huge-page allocation path
// (detail::LargePageAllocator): a tree of 400 k points crosses it for the
// point chunks and the nodes, and must still answer like brute force.
TEST(IkdTree, LargeTreeOnLargeBlocks) {
  std::mt19937 rng(17);
  IkdTree<Vec3f> tree;
  const auto pts = randomPoints<Vec3f>(rng, 400000, 0.0, 50.0);
  tree.build(pts);
  ASSERT_EQ(tree.size(), pts.size());
  EXPECT_GE(tree.memoryBytes(), std::size_t{4} << 20);
  tree.insert(randomPoints<Vec3f>(rng, 20000, 0.0, 50.0));
  EXPECT_EQ(tree.removeBox(Aabb(Vec3d(0, 0, 0), Vec3d(10, 10, 10))) > 0, true);
  const auto live = tree.box(Aabb(Vec3d::Constant(-1), Vec3d::Constant(51)));
  ASSERT_EQ(live.size(), tree.size());
  std::uniform_real_distribution<double> u(0.0, 50.0);
  for (int t = 0; t < 10; ++t) {
    const Vec3d q(u(rng), u(rng), u(rng));
    double best = std::numeric_limits<double>::infinity();
    for (const auto& p : live) best = std::min(best, (p.cast<double>() - q).squaredNorm());
    ASSERT_TRUE(tree.nearestDistance(q).has_value());
    EXPECT_DOUBLE_EQ(*tree.nearestDistance(q), std::sqrt(best));
  }
}

TEST(IkdTree, SizeAccountingAndTakeRemoved) {
  IkdTree<Vec3f> tree;
  std::mt19937 rng(3);
  auto pts = randomPoints<Vec3f>(rng, 2000, 0.0, 10.0);
  tree.build(pts);
  EXPECT_EQ(tree.size(), 2000u);
  const Aabb b(Vec3d(0, 0, 0), Vec3d(5, 10, 10));
  std::size_t in_b = 0;
  for (const auto& p : pts) in_b += b.contains(p.cast<double>()) ? 1 : 0;
  EXPECT_EQ(tree.removeBox(b), in_b);
  EXPECT_EQ(tree.removeBox(b), 0u);  // already gone
  EXPECT_EQ(tree.size(), 2000u - in_b);
  const auto removed = tree.takeRemoved();
  EXPECT_EQ(removed.size(), in_b);
  EXPECT_TRUE(tree.takeRemoved().empty());  // only since the last call
  // Re-inserting the removed points restores the original set.
  tree.insert(removed);
  EXPECT_EQ(keys(tree.box(Aabb(Vec3d::Constant(-1), Vec3d::Constant(11)))), keys(pts));
  // Exact removal of duplicates removes every copy.
  tree.insert({pts[0], pts[0]});
  EXPECT_EQ(tree.remove({pts[0]}), 3u);
  EXPECT_EQ(tree.size(), 1999u);
  // build() replaces the contents.
  tree.build({Vec3f(1, 1, 1)});
  EXPECT_EQ(tree.size(), 1u);
  tree.clear();
  EXPECT_EQ(tree.size(), 0u);
  EXPECT_EQ(tree.nodeCount(), 0u);
}

TEST(IkdTree, StaysBalancedAndReclaimsTombstones) {
  // Sorted insertion is the worst case for a naive k-d tree; the balance
  // criterion keeps the height logarithmic.
  IkdTree<Vec3d> tree;
  std::vector<Vec3d> line;
  for (int i = 0; i < 20000; ++i) line.emplace_back(i * 0.01, 0.5 * std::sin(i * 0.1), 0.0);
  for (const auto& p : line) tree.insert({p});
  EXPECT_EQ(tree.size(), line.size());
  // alpha = 0.7 bounds the height of checked subtrees by log_{1/0.7}(n), plus
  // unchecked subtrees below min_rebuild_size.
  const double bound = std::log(20000.0) / std::log(1.0 / 0.7) + 16.0;
  EXPECT_LE(static_cast<double>(tree.height()), bound);
  // Deleting most points triggers the deletion criterion: tombstones go.
  EXPECT_EQ(tree.removeBox(Aabb(Vec3d(-1, -1, -1), Vec3d(180, 1, 1))), 18001u);
  EXPECT_EQ(tree.size(), 1999u);
  EXPECT_LE(tree.nodeCount(), 2u * tree.size() + 64u);
  EXPECT_EQ(tree.knn(Vec3d(0, 0, 0), 1).at(0).point, line[18001]);
}

// A user point type with extra fields and its own coordinate layout.
struct LabeledPoint {
  float x = 0, y = 0, z = 0;
  int label = 0;
};
struct PackedPoint {
  double xyz[3] = {0, 0, 0};
  int id = 0;
};
struct PackedTraits {
  using Scalar = double;
  static double coord(const PackedPoint& p, int a) { return p.xyz[a]; }
  static bool equal(const PackedPoint& a, const PackedPoint& b) {
    return a.xyz[0] == b.xyz[0] && a.xyz[1] == b.xyz[1] && a.xyz[2] == b.xyz[2];
  }
};

TEST(IkdTree, UserDefinedPointTypes) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<float> u(0.f, 10.f);
  std::vector<LabeledPoint> pts;
  for (int i = 0; i < 1000; ++i) pts.push_back({u(rng), u(rng), u(rng), i});
  IkdTree<LabeledPoint> tree;
  tree.build(pts);
  const Vec3d q(3, 4, 5);
  const auto nn = tree.nearest(q);
  ASSERT_TRUE(nn.has_value());
  double best = std::numeric_limits<double>::infinity();
  int best_label = -1;
  for (const auto& p : pts) {
    const double d2 = (Vec3d(p.x, p.y, p.z) - q).squaredNorm();
    if (d2 < best) {
      best = d2;
      best_label = p.label;
    }
  }
  EXPECT_EQ(nn->point.label, best_label);  // the payload comes back with the point
  EXPECT_DOUBLE_EQ(nn->squared_distance, best);
  EXPECT_EQ(tree.remove({pts[best_label]}), 1u);
  EXPECT_NE(tree.nearest(q)->point.label, best_label);

  IkdTree<PackedPoint, PackedTraits> t2;
  t2.insert({PackedPoint{{1, 2, 3}, 7}, PackedPoint{{4, 5, 6}, 8}});
  EXPECT_EQ(t2.nearest(Vec3d(4, 5, 5))->point.id, 8);
  EXPECT_EQ(t2.box(Aabb(Vec3d(0, 0, 0), Vec3d(2, 2, 3))).at(0).id, 7);
}

TEST(IkdTree, ConcurrentConstQueriesAgreeWithSerial) {
  IkdTree<Vec3f> tree;
  std::mt19937 rng(17);
  tree.build(randomPoints<Vec3f>(rng, 5000, 0.0, 10.0));
  tree.removeBox(Aabb(Vec3d(2, 2, 2), Vec3d(5, 5, 5)));
  const auto queries = randomPoints<Vec3d>(rng, 400, 0.0, 10.0);
  std::vector<double> serial;
  for (const auto& q : queries) serial.push_back(tree.knn(q, 5).back().squared_distance + *tree.nearestDistance(q));
  std::vector<std::vector<double>> par(4);
  std::vector<std::thread> threads;
  for (int t = 0; t < 4; ++t) {
    threads.emplace_back([&, t] {
      for (const auto& q : queries)
        par[static_cast<std::size_t>(t)].push_back(tree.knn(q, 5).back().squared_distance +
                                                   *tree.nearestDistance(q));
    });
  }
  for (auto& th : threads) th.join();
  for (const auto& v : par) EXPECT_EQ(v, serial);
}

}  // namespace

namespace {
TEST(IkdTree, DownsamplingRejectsCubeIndexOverflow) {
  IkdTreeParams p;
  p.downsample_m = 1e-6;
  IkdTree<Vec3d> tree(p);
  const auto st = tree.insert({Vec3d(1e4, 0, 0), Vec3d(1.0, 2.0, 3.0)});  // 1e4 m / 1e-6 m > 2^31
  EXPECT_EQ(st.inserted, 1u);
  EXPECT_EQ(st.rejected_out_of_range, 1u);
  EXPECT_EQ(tree.rejectedOutOfRange(), 1u);
  EXPECT_EQ(tree.size(), 1u);
}
}  // namespace

namespace {
TEST(IkdTree, DownsamplingWithinOneBatch) {
  IkdTreeParams p;
  p.downsample_m = 1.0;
  IkdTree<Vec3d> tree(p);
  // Three points in cube [0,1)^3 (centre 0.5) in one batch: only the nearest
  // to the centre goes in; the others never enter, so nothing is "replaced".
  const auto st = tree.insert({Vec3d(0.1, 0.1, 0.1), Vec3d(0.45, 0.5, 0.55), Vec3d(0.9, 0.9, 0.9)});
  EXPECT_EQ(st.inserted, 1u);
  EXPECT_EQ(st.downsample_dropped, 2u);
  EXPECT_EQ(st.replaced, 0u);
  EXPECT_TRUE(tree.takeRemoved().empty());
  EXPECT_EQ(tree.nearest(Vec3d(0, 0, 0))->point, Vec3d(0.45, 0.5, 0.55));
  // A point exactly on a cube face belongs to the upper cube (floor).
  EXPECT_EQ(tree.insert({Vec3d(1.0, 0.5, 0.5)}).inserted, 1u);
  EXPECT_EQ(tree.size(), 2u);
}

// Cube indices are computed by a reciprocal multiply with an exactness
// check (falling back to the division): points on and one ulp either side of
// the faces of 0.1 m cubes (not a power of two), in dense batches (leaf cube
// tables) and sparse ones (coordinate prefilter), and one batch whose cube
// range is too wide for the packed sort keys, must follow floor(x / m)
// exactly: one live point per cube, the one nearest the centre.
template <typename P>
void checkFacesFollowFloor() {
  using S = typename P::Scalar;
  const double m = 0.1;
  IkdTreeParams params;
  params.downsample_m = m;
  IkdTree<P> tree(params);
  std::mt19937 rng(31);
  std::uniform_int_distribution<int> face(-40, 40), side(0, 2);
  std::map<std::array<long long, 3>, std::pair<double, Vec3d>> best;
  auto coord = [&]() {
    const S f = static_cast<S>(face(rng) * m);
    const int sd = side(rng);
    return sd == 0 ? std::nextafter(f, -std::numeric_limits<S>::infinity())
                   : (sd == 1 ? f : std::nextafter(f, std::numeric_limits<S>::infinity()));
  };
  for (int round = 0; round < 12; ++round) {
    std::vector<P> in;
    const int n = round % 3 == 0 ? 40 : 3000;  // sparse and dense batches
    for (int i = 0; i < n; ++i) in.push_back(P(coord(), coord(), coord()));
    if (round == 5) in.push_back(P(S(1e6), S(-1e6), S(3e5)));  // wide batch: keyed fallback
    for (const auto& p : in) {
      const Vec3d d = p.template cast<double>();
      const auto k = cubeOf(d, m);
      const double c2 = centreDist2(d, k, m);
      auto it = best.find(k);
      if (it == best.end() || c2 < it->second.first) best[k] = {c2, d};
    }
    const InsertStats st = tree.insert(in);
    EXPECT_EQ(st.inserted + st.downsample_dropped, in.size());
    ASSERT_TRUE(tree.checkInvariants());
  }
  const auto live = tree.box(Aabb(Vec3d::Constant(-2e6), Vec3d::Constant(2e6)));
  ASSERT_EQ(live.size(), best.size());
  std::set<std::array<long long, 3>> seen;
  for (const auto& p : live) {
    const Vec3d d = p.template cast<double>();
    const auto k = cubeOf(d, m);
    EXPECT_TRUE(seen.insert(k).second) << "two live points in one cube";
    auto it = best.find(k);
    ASSERT_NE(it, best.end());
    EXPECT_EQ(centreDist2(d, k, m), it->second.first);
  }
}

TEST(IkdTree, DownsamplingFacesFollowFloorFloat) { checkFacesFollowFloor<Vec3f>(); }
TEST(IkdTree, DownsamplingFacesFollowFloorDouble) { checkFacesFollowFloor<Vec3d>(); }

TEST(IkdTree, DeterministicForTheSameInput) {
  auto run = [] {
    IkdTreeParams p;
    p.downsample_m = 0.25;
    IkdTree<Vec3f> tree(p);
    std::mt19937 rng(8);
    for (int i = 0; i < 10; ++i) {
      tree.insert(randomPoints<Vec3f>(rng, 500, 0.0, 5.0));
      tree.removeBox(randomBox(rng, 0.0, 4.0, 1.0));
    }
    return tree.box(Aabb(Vec3d::Constant(-1), Vec3d::Constant(6)));
  };
  EXPECT_EQ(run(), run());  // same points in the same order
}
}  // namespace

// Down-sampling replacements overwrite the evicted point's node in place
// (one walk, no tombstone). Feed points that approach the cube centres so
// most inserts replace, mixed with removals, and check against an oracle of
// the nearest point per cube: same live set, exact queries, consistent
// subtree boxes and counts, and no node growth from pure replacements.
TEST(IkdTree, InPlaceReplacementKeepsDownsamplingInvariantAndOracle) {
  const double m = 0.5;
  IkdTreeParams params;
  params.downsample_m = m;
  params.min_rebuild_size = 8;
  IkdTree<Vec3f> tree(params);
  std::map<std::array<long long, 3>, std::pair<double, Vec3f>> best;  // oracle
  std::mt19937 rng(31);
  auto feed = [&](const std::vector<Vec3f>& in) {
    for (const auto& p : in) {
      const auto k = cubeOf(p.cast<double>(), m);
      const double c2 = centreDist2(p.cast<double>(), k, m);
      auto it = best.find(k);
      if (it == best.end() || c2 < it->second.first) best[k] = {c2, p};
    }
  };
  std::uniform_real_distribution<double> in_cube(0.0, m);
  std::vector<Vec3f> first;  // one point in every cube of the 8 m cube
  for (int x = 0; x < 16; ++x)
    for (int y = 0; y < 16; ++y)
      for (int z = 0; z < 16; ++z)
        first.emplace_back(static_cast<float>(x * m + in_cube(rng)), static_cast<float>(y * m + in_cube(rng)),
                           static_cast<float>(z * m + in_cube(rng)));
  tree.build(first);
  feed(first);
  ASSERT_EQ(tree.size(), 4096u);
  ASSERT_EQ(tree.size(), best.size());
  std::uniform_int_distribution<long long> cube(0, 15);
  std::size_t replaced_total = 0, removed_reported = 0;
  for (int round = 0; round < 30; ++round) {
    // Points ever nearer the centres of random cubes: mostly replacements.
    const double spread = 0.5 * m * std::pow(0.85, round);
    std::uniform_real_distribution<double> off(-spread, spread);
    std::vector<Vec3f> in;
    for (int j = 0; j < 300; ++j) {
      const std::array<long long, 3> k{cube(rng), cube(rng), cube(rng)};
      in.emplace_back(static_cast<float>((static_cast<double>(k[0]) + 0.5) * m + off(rng)),
                      static_cast<float>((static_cast<double>(k[1]) + 0.5) * m + off(rng)),
                      static_cast<float>((static_cast<double>(k[2]) + 0.5) * m + off(rng)));
    }
    const std::size_t nodes_before = tree.nodeCount();
    const std::size_t size_before = tree.size();
    const InsertStats st = tree.insert(in);
    feed(in);
    replaced_total += st.replaced;
    EXPECT_EQ(st.inserted + st.downsample_dropped, in.size());
    // New cubes add one live point each; replacements add no node (a
    // rebuild may only reclaim tombstones).
    EXPECT_EQ(tree.size() - size_before, st.inserted - st.replaced) << "round " << round;
    EXPECT_LE(tree.nodeCount(), nodes_before + (tree.size() - size_before)) << "a replacement allocated a node";
    const auto removed = tree.takeRemoved();
    removed_reported += removed.size();
    if (round % 5 == 0) {  // remove a box: tombstones next to replaced nodes
      const Aabb b = randomBox(rng, 0.0, 6.0, 2.0);
      std::vector<std::array<long long, 3>> gone;
      for (const auto& kv : best)
        if (b.contains(kv.second.second.cast<double>())) gone.push_back(kv.first);
      EXPECT_EQ(tree.removeBox(b), gone.size());
      for (const auto& k : gone) best.erase(k);
      (void)tree.takeRemoved();
    }
    ASSERT_TRUE(tree.checkInvariants()) << "round " << round;
    BruteForce<Vec3f> bf;
    for (const auto& kv : best) bf.pts.push_back(kv.second.second);
    ASSERT_EQ(keys(tree.box(Aabb(Vec3d::Constant(-1), Vec3d::Constant(9)))), keys(bf.pts)) << "round " << round;
    if (round % 3 == 2) expectQueriesAgree(tree, bf, rng, 6);
  }
  EXPECT_GT(replaced_total, 2000u);
  EXPECT_EQ(removed_reported, replaced_total);  // every evicted point is reported once
}

// Batch insertion splits a batch down the tree and builds balanced subtrees
// where it reaches empty children. Grow the tree along +x in slabs (the
// worst case for a kd-tree: every batch lands on one side of the root), with
// and without down-sampling, and check the oracle, the invariants and that
// the height stays logarithmic.
TEST(IkdTree, BatchInsertionOfSweptSlabsStaysBalancedAndExact) {
  for (const double ds : {0.0, 0.2}) {
    IkdTreeParams params;
    params.downsample_m = ds;
    IkdTree<Vec3d> tree(params);
    BruteForce<Vec3d> bf;
    std::mt19937 rng(41);
    std::map<std::array<long long, 3>, Vec3d> best;  // down-sampling oracle
    for (int slab = 0; slab < 40; ++slab) {
      std::uniform_real_distribution<double> ux(0.25 * slab, 0.25 * slab + 1.0), u(0.0, 3.0);
      std::vector<Vec3d> in;
      for (int j = 0; j < 1500; ++j) in.emplace_back(ux(rng), u(rng), u(rng));
      const InsertStats st = tree.insert(in);
      if (ds == 0.0) {
        EXPECT_EQ(st.inserted, in.size());
        bf.insert(in);
      } else {
        for (const auto& p : in) {
          const auto k = cubeOf(p, ds);
          auto it = best.find(k);
          if (it == best.end() || centreDist2(p, k, ds) < centreDist2(it->second, k, ds)) best[k] = p;
        }
      }
      ASSERT_TRUE(tree.checkInvariants()) << "slab " << slab;
    }
    if (ds > 0.0) {
      for (const auto& kv : best) bf.pts.push_back(kv.second);
    }
    ASSERT_EQ(tree.size(), bf.pts.size());
    ASSERT_EQ(keys(tree.box(Aabb(Vec3d::Constant(-1), Vec3d::Constant(20)))), keys(bf.pts));
    // alpha_bal = 0.7 bounds the height by log_{1/0.7}(n) plus the
    // min_rebuild_size tail; 2 log2(n) + 16 is a loose form of that.
    const double n = static_cast<double>(tree.size());
    EXPECT_LE(static_cast<double>(tree.height()), 2.0 * std::log2(n) + 16.0) << "ds " << ds;
    std::uniform_real_distribution<double> u(-1.0, 11.0);
    for (int t = 0; t < 40; ++t) {
      const Vec3d q(u(rng), 0.3 * u(rng), 0.3 * u(rng));
      const auto got = tree.knn(q, 5);
      const auto want = bf.knnD2(q, 5, std::numeric_limits<double>::infinity());
      ASSERT_EQ(got.size(), want.size());
      for (std::size_t i = 0; i < got.size(); ++i) EXPECT_DOUBLE_EQ(got[i].squared_distance, want[i]);
      EXPECT_DOUBLE_EQ(*tree.nearestDistance(q), std::sqrt(want[0]));
    }
  }
}

// A batch spanning more than 2^21 cubes on an axis takes the comparison-sort
// path of the cube grouping (the radix path needs one-to-one Morton codes):
// both must keep exactly the point nearest the centre of each cube.
TEST(IkdTree, DownsamplingGroupingOfWideBatches) {
  for (const double m : {1e-6, 0.05}) {  // 1e-6: 10^7 cubes per axis -> fallback
    IkdTreeParams params;
    params.downsample_m = m;
    IkdTree<Vec3d> tree(params);
    std::mt19937 rng(5);
    std::map<std::array<long long, 3>, Vec3d> best;
    for (int round = 0; round < 4; ++round) {
      auto in = randomPoints<Vec3d>(rng, 3000, 0.0, 10.0);
      // Several points per cube: jittered copies well inside the cube.
      for (int j = 0; j < 600; ++j) {
        const Vec3d p = in[static_cast<std::size_t>(j)];  // copy: push_back reallocates
        const auto k = cubeOf(p, m);
        const Vec3d c((static_cast<double>(k[0]) + 0.5) * m, (static_cast<double>(k[1]) + 0.5) * m,
                      (static_cast<double>(k[2]) + 0.5) * m);
        in.push_back(c + 0.3 * (p - c));
        in.push_back(c + 0.7 * (p - c));
      }
      tree.insert(in);
      for (const auto& p : in) {
        const auto k = cubeOf(p, m);
        auto it = best.find(k);
        if (it == best.end() || centreDist2(p, k, m) < centreDist2(it->second, k, m)) best[k] = p;
      }
      ASSERT_TRUE(tree.checkInvariants());
      std::vector<Vec3d> want;
      for (const auto& kv : best) want.push_back(kv.second);
      ASSERT_EQ(keys(tree.box(Aabb(Vec3d::Constant(-1), Vec3d::Constant(11)))), keys(want)) << "m " << m;
    }
  }
}

// Cube tags are the cube indices modulo 32 / 32 / 64: points of one leaf
// in cubes exactly 32 (or 64 on z) cubes apart share a tag, and only the
// exact comparison may tell them apart. A sparse lattice of such cubes in
// one leaf, then rounds of points in the same and in new same-tag cubes.
TEST(IkdTree, DownsamplingCubeTagsThatCollide) {
  const double m = 0.25;
  IkdTreeParams params;
  params.downsample_m = m;
  IkdTree<Vec3f> tree(params);
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(0.02, 0.98);
  std::map<std::array<long long, 3>, Vec3d> best;
  auto inCube = [&](long long i, long long j, long long k) {
    return Vec3d((static_cast<double>(i) + u(rng)) * m, (static_cast<double>(j) + u(rng)) * m,
                 (static_cast<double>(k) + u(rng)) * m);
  };
  auto feed = [&](const std::vector<Vec3f>& in) {
    for (const auto& pf : in) {
      const Vec3d p = pf.cast<double>();
      const auto k = cubeOf(p, m);
      auto it = best.find(k);
      if (it == best.end() || centreDist2(p, k, m) < centreDist2(it->second, k, m)) best[k] = p;
    }
  };
  std::vector<Vec3f> first;
  for (long long i = 0; i < 3; ++i)
    for (long long j = 0; j < 3; ++j)
      for (long long k = 0; k < 2; ++k) first.push_back(inCube(32 * i - 32, 32 * j, 64 * k - 64).cast<float>());
  tree.build(first);
  feed(first);
  ASSERT_EQ(tree.nodeCount(), 1u) << "the lattice should sit in one leaf";
  for (int round = 0; round < 8; ++round) {
    std::vector<Vec3f> in;
    for (long long i = -1; i < 4; ++i)
      for (long long j = -1; j < 4; ++j)
        for (long long k = 0; k < 2; ++k)
          if (((i + j + k + round) & 1) == 0) in.push_back(inCube(32 * i - 32, 32 * j, 64 * k - 64).cast<float>());
    tree.insert(in);
    feed(in);
    ASSERT_TRUE(tree.checkInvariants());
    std::vector<Vec3d> want;
    for (const auto& kv : best) want.push_back(kv.second);
    std::vector<Vec3d> got;
    for (const auto& p : tree.box(Aabb(Vec3d::Constant(-100), Vec3d::Constant(100)))) got.push_back(p.cast<double>());
    ASSERT_EQ(keys(got), keys(want)) << "round " << round;
  }
}
