#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <map>
#include <random>
#include <set>
#include <vector>

#include "bubble/core/error.hpp"
#include "bubble/frontier/frontier_extractor.hpp"
#include "scenes.hpp"

using bubble::Aabb;
using bubble::Vec3d;
using bubble::frontier::FrontierCluster;
using bubble::frontier::FrontierExtractor;
using bubble::frontier::FrontierParams;
using bubble::map::CellKey;
using bubble::map::CellState;
using bubble::map::OccupancyGrid;

namespace {

const Vec3d kLo(-4.0, -3.0, -0.5), kHi(4.0, 3.0, 2.0);

FrontierParams defaultParams() {
  FrontierParams p;
  p.box = Aabb(Vec3d(-3.5, -2.5, -0.3), Vec3d(3.5, 2.5, 1.8));  // inside the room
  p.min_cluster_size = 8;
  p.max_cluster_extent_m = 1.0;
  return p;
}

// Brute force frontier definition over all known cells.
std::vector<CellKey> bruteFrontier(const OccupancyGrid& g, const Aabb& box) {
  std::vector<CellKey> out;
  const auto inBox = [&](const CellKey& k) { return box.contains(g.keyToCoord(k)); };
  g.forEachKnownCell([&](const CellKey& k, CellState s) {
    if (s != CellState::Free || !inBox(k)) return;
    const CellKey n[6] = {{k.x + 1, k.y, k.z}, {k.x - 1, k.y, k.z}, {k.x, k.y + 1, k.z},
                          {k.x, k.y - 1, k.z}, {k.x, k.y, k.z + 1}, {k.x, k.y, k.z - 1}};
    for (const CellKey& m : n)
      if (inBox(m) && g.state(m) == CellState::Unknown) {
        out.push_back(k);
        return;
      }
  });
  std::sort(out.begin(), out.end());
  return out;
}

/// Every field of a cluster agrees with its keys (the update recycles the
/// storage of retired clusters and emits split parts read backwards, so
/// check what it wrote, not only the key sets).
void expectConsistentCluster(const FrontierCluster& c, double res, double max_extent_m) {
  ASSERT_EQ(c.size(), c.keys.size());
  EXPECT_EQ(c.resolution_m, res);
  ASSERT_FALSE(c.keys.empty());
  EXPECT_TRUE(std::is_sorted(c.keys.begin(), c.keys.end()));
  EXPECT_TRUE(std::adjacent_find(c.keys.begin(), c.keys.end()) == c.keys.end());
  Vec3d mean = Vec3d::Zero(), lo = Vec3d::Constant(1e300), hi = Vec3d::Constant(-1e300);
  for (std::size_t i = 0; i < c.keys.size(); ++i) {
    const CellKey& k = c.keys[i];
    const Vec3d centre((k.x + 0.5) * res, (k.y + 0.5) * res, (k.z + 0.5) * res);
    EXPECT_LT((c.cellCentre(i) - centre).norm(), 1e-9);
    mean += centre;
    lo = lo.cwiseMin(centre), hi = hi.cwiseMax(centre);
  }
  mean /= static_cast<double>(c.keys.size());
  EXPECT_LT((c.centroid - mean).norm(), 1e-9);
  EXPECT_LT((c.bbox.min - (lo - Vec3d::Constant(0.5 * res))).norm(), 1e-9);
  EXPECT_LT((c.bbox.max - (hi + Vec3d::Constant(0.5 * res))).norm(), 1e-9);
  double pmin = 1e300, pmax = -1e300;
  for (const Vec3d& q : c.cellCentres()) {
    pmin = std::min(pmin, (q - mean).dot(c.principal_axis));
    pmax = std::max(pmax, (q - mean).dot(c.principal_axis));
  }
  EXPECT_NEAR(c.extent_m, pmax - pmin, 1e-6);
  if (c.keys.size() > 1) {
    EXPECT_LE(c.extent_m, max_extent_m + 1e-9);
  }
}

std::multiset<std::vector<CellKey>> clusterSets(const FrontierExtractor& fe) {
  std::multiset<std::vector<CellKey>> s;
  for (const FrontierCluster& c : fe.clusters()) s.insert(c.keys);
  return s;
}

// Floor division (block index of a key along one axis).
int floorDiv(int k, int d) { return static_cast<int>(std::floor(static_cast<double>(k) / d)); }

// 26-connected components of a key set, by brute force; with block_cells > 0
// two cells join only when they lie in the same block of that edge.
std::vector<std::vector<CellKey>> components(const std::vector<CellKey>& cells, int block_cells = 0) {
  const auto same = [&](const CellKey& a, const CellKey& b) {
    return block_cells == 0 || (floorDiv(a.x, block_cells) == floorDiv(b.x, block_cells) &&
                                floorDiv(a.y, block_cells) == floorDiv(b.y, block_cells) &&
                                floorDiv(a.z, block_cells) == floorDiv(b.z, block_cells));
  };
  std::set<CellKey> left(cells.begin(), cells.end());
  std::vector<std::vector<CellKey>> out;
  while (!left.empty()) {
    std::vector<CellKey> comp, stack{*left.begin()};
    left.erase(left.begin());
    while (!stack.empty()) {
      const CellKey k = stack.back();
      stack.pop_back();
      comp.push_back(k);
      for (int dx = -1; dx <= 1; ++dx)
        for (int dy = -1; dy <= 1; ++dy)
          for (int dz = -1; dz <= 1; ++dz) {
            auto it = left.find(CellKey(k.x + dx, k.y + dy, k.z + dz));
            if (it != left.end() && same(k, *it)) {
              stack.push_back(*it);
              left.erase(it);
            }
          }
    }
    std::sort(comp.begin(), comp.end());
    out.push_back(comp);
  }
  return out;
}

}  // namespace

TEST(FrontierExtractor, IncrementalEqualsFromScratchOverRandomScanSequences) {
  // Seeds 1-3 with blocks of 1 chunk (many block borders in the room), seed 4
  // with unbounded components (per-cell path), 5 and 6 with blocks of 2 and 4
  // chunks (column path, 32- and 64-bit columns), 7 with 1-chunk blocks and
  // min_cluster_size 40 (small pieces resolved over a 3-block ring); seed 3
  // with keep_border_pieces = false (cut pieces below the minimum dropped). Also
  // checks id stability: every cluster of a (blocked) component whose cell
  // set did not change keeps its id, and a surviving id always names the
  // same cells; and that the clustered cells are exactly those of the
  // block-free 26-components with >= min_cluster_size cells (block borders
  // cut clusters but drop no cell).
  const int kBlock[8] = {0, 1, 1, 1, 0, 2, 4, 1};
  for (unsigned seed = 1; seed <= 7; ++seed) {
    const OccupancyGrid truth = bubble::test::clutteredRoom(kLo, kHi, 25, seed);
    OccupancyGrid g;
    FrontierParams fp = defaultParams();
    fp.component_block_chunks = kBlock[seed];
    if (seed == 7) fp.min_cluster_size = 40;
    if (seed == 3) fp.keep_border_pieces = false;  // cut pieces below the minimum dropped
    std::vector<std::vector<CellKey>> prev_comps;
    std::map<CellKey, std::uint64_t> prev_id_of;
    std::map<std::uint64_t, std::vector<CellKey>> prev_keys;
    FrontierExtractor inc(g, fp);
    std::mt19937 rng(seed * 77);
    std::uniform_real_distribution<double> ux(-3.0, 3.0), uy(-2.0, 2.0), uz(0.2, 1.2);
    std::size_t max_clusters = 0;
    for (int s = 0; s < 14; ++s) {
      Vec3d o(ux(rng), uy(rng), uz(rng));
      if (truth.isOccupied(o)) continue;
      const Vec3d axis = bubble::test::randomUnit(rng);
      const auto scan = bubble::test::gridScan(truth, o, axis, 0.6, 3.0, 1500, rng);
      bubble::map::MapChange ch = g.integrate(scan);
      // Seed 2: a hand-made change record without changed_chunks (derived path).
      if (seed == 2) ch.changed_chunks.clear();
      inc.update(ch);

      FrontierExtractor oracle(g, fp);
      oracle.recomputeAll();
      const std::vector<CellKey> brute = bruteFrontier(g, fp.box);
      ASSERT_EQ(oracle.frontierCells(), brute) << "seed " << seed << " scan " << s;
      ASSERT_EQ(inc.frontierCells(), brute) << "seed " << seed << " scan " << s;
      EXPECT_EQ(inc.frontierCellCount(), brute.size());
      for (const CellKey& k : brute) EXPECT_TRUE(inc.isFrontier(k));
      ASSERT_EQ(clusterSets(inc), clusterSets(oracle)) << "seed " << seed << " scan " << s;
      if (fp.keep_border_pieces) {
        std::vector<CellKey> want, got;
        for (const auto& comp : components(brute))
          if (comp.size() >= fp.min_cluster_size) want.insert(want.end(), comp.begin(), comp.end());
        for (const FrontierCluster& c : inc.clusters()) got.insert(got.end(), c.keys.begin(), c.keys.end());
        std::sort(want.begin(), want.end());
        std::sort(got.begin(), got.end());
        ASSERT_EQ(got, want) << "seed " << seed << " scan " << s << ": clustered cells";
      }
      for (const FrontierCluster& c : inc.clusters()) expectConsistentCluster(c, g.resolution(), fp.max_cluster_extent_m);
      max_clusters = std::max(max_clusters, inc.clusters().size());
      // Ids unique and ascending.
      for (std::size_t i = 1; i < inc.clusters().size(); ++i)
        EXPECT_LT(inc.clusters()[i - 1].id, inc.clusters()[i].id);
      // Id stability.
      std::map<CellKey, std::uint64_t> id_of;
      std::map<std::uint64_t, std::vector<CellKey>> keys_of;
      for (const FrontierCluster& c : inc.clusters()) {
        keys_of[c.id] = c.keys;
        for (const CellKey& k : c.keys) id_of[k] = c.id;
        auto it = prev_keys.find(c.id);
        if (it != prev_keys.end()) {
          EXPECT_EQ(it->second, c.keys) << "id " << c.id << " changed its cells";
        }
      }
      std::vector<std::vector<CellKey>> comps = components(brute, fp.component_block_chunks * 16);
      std::sort(comps.begin(), comps.end());
      std::size_t kept = 0;
      for (const auto& comp : comps) {
        if (comp.size() < fp.min_cluster_size || !std::binary_search(prev_comps.begin(), prev_comps.end(), comp))
          continue;
        ++kept;
        for (const CellKey& k : comp) ASSERT_EQ(id_of.at(k), prev_id_of.at(k)) << "seed " << seed << " scan " << s;
      }
      if (s > 4) {
        EXPECT_GT(kept, 0u) << "seed " << seed << " scan " << s << ": no untouched component";
      }
      prev_comps = std::move(comps);
      prev_id_of = std::move(id_of);
      prev_keys = std::move(keys_of);
    }
    EXPECT_GT(max_clusters, 3u);
  }
}

TEST(FrontierExtractor, ClustersPartitionLargeComponentsAndRespectPcaBound) {
  const OccupancyGrid truth = bubble::test::clutteredRoom(kLo, kHi, 20, 9);
  OccupancyGrid g;
  FrontierParams fp = defaultParams();
  std::mt19937 rng(4);
  for (int s = 0; s < 6; ++s)
    g.integrate(bubble::test::gridScan(truth, Vec3d(0.2 * s - 0.5, 0.1, 0.8),
                                       bubble::test::randomUnit(rng), 0.7, 3.5, 3000, rng));
  for (double extent : {0.5, 1.0, 3.0, 30.0})
  for (int block : {0, 1, 2, 4})
  for (bool keep : {true, false}) {
    if (block == 0 && !keep) continue;
    fp.max_cluster_extent_m = extent;
    fp.component_block_chunks = block;
    fp.keep_border_pieces = keep;
    FrontierExtractor fe(g, fp);
    fe.recomputeAll();
    ASSERT_FALSE(fe.clusters().empty());
    if (!keep) {
      // Pieces below the minimum are dropped: the clusters' union is the
      // union of the block pieces with >= min_cluster_size cells.
      std::vector<CellKey> want, got;
      for (const auto& piece : components(fe.frontierCells(), block * 16))
        if (piece.size() >= fp.min_cluster_size) want.insert(want.end(), piece.begin(), piece.end());
      for (const FrontierCluster& c : fe.clusters()) got.insert(got.end(), c.keys.begin(), c.keys.end());
      std::sort(want.begin(), want.end());
      std::sort(got.begin(), got.end());
      EXPECT_EQ(got, want) << "block " << block;
      continue;
    }
    // Union of clusters == union of the block-free components with >=
    // min_cluster_size cells.
    std::vector<CellKey> expect, got;
    const auto comps = components(fe.frontierCells());
    if (extent > 20.0) {
      // No split: the clusters are exactly the block pieces (the components
      // grown inside blocks) whose block-free component is large enough.
      std::set<CellKey> big;
      for (const auto& comp : comps)
        if (comp.size() >= fp.min_cluster_size) big.insert(comp.begin(), comp.end());
      std::multiset<std::vector<CellKey>> want;
      for (const auto& piece : components(fe.frontierCells(), block * 16))
        if (big.count(piece.front())) want.insert(piece);
      EXPECT_EQ(clusterSets(fe), want) << "block " << block;
    }
    for (const auto& comp : comps)
      if (comp.size() >= fp.min_cluster_size) expect.insert(expect.end(), comp.begin(), comp.end());
    for (const FrontierCluster& c : fe.clusters()) {
      got.insert(got.end(), c.keys.begin(), c.keys.end());
      // Independent PCA: extent along the first principal axis within bound.
      const std::vector<Vec3d> cells = c.cellCentres();
      Vec3d mean = Vec3d::Zero();
      for (const Vec3d& p : cells) mean += p;
      mean /= static_cast<double>(cells.size());
      Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
      for (const Vec3d& p : cells) cov += (p - mean) * (p - mean).transpose();
      Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(cov);
      // The reported axis is a first principal axis (eigenvalues may tie).
      const Vec3d ax = c.principal_axis;
      EXPECT_NEAR(ax.norm(), 1.0, 1e-9);
      EXPECT_LT((cov * ax - es.eigenvalues()(2) * ax).norm(), 1e-6 * (1.0 + es.eigenvalues()(2)));
      double lo = 1e300, hi = -1e300;
      for (const Vec3d& p : cells) {
        lo = std::min(lo, (p - mean).dot(ax));
        hi = std::max(hi, (p - mean).dot(ax));
      }
      if (cells.size() > 1) {
        EXPECT_LE(hi - lo, extent + 1e-6);
      }
      EXPECT_NEAR(c.extent_m, hi - lo, 1e-6);
      EXPECT_LT((c.centroid - mean).norm(), 1e-9);
      for (const Vec3d& p : cells) EXPECT_TRUE(c.bbox.contains(p));
      EXPECT_TRUE(std::is_sorted(c.keys.begin(), c.keys.end()));
    }
    std::sort(expect.begin(), expect.end());
    std::sort(got.begin(), got.end());
    EXPECT_EQ(got, expect);
  }
}

TEST(FrontierExtractor, MinClusterSizeStableIdsAndChangedFlags) {
  OccupancyGrid g;
  FrontierParams fp;
  fp.box = Aabb(Vec3d(-10, -10, -10), Vec3d(10, 10, 10));
  fp.min_cluster_size = 5;
  fp.max_cluster_extent_m = 100.0;
  FrontierExtractor fe(g, fp);
  // Two free 3x3x3 blocks far apart (every outer cell a frontier cell: 26),
  // and one isolated free cell (a component of 1, below min size).
  const auto block = [&](int cx) {
    bubble::map::MapChange ch;
    for (int x = 0; x < 3; ++x)
      for (int y = 0; y < 3; ++y)
        for (int z = 0; z < 3; ++z) {
          g.setCellState(CellKey(cx + x, y, z), CellState::Free);
          ch.changed_cells.emplace_back(cx + x, y, z);
        }
    return ch;
  };
  fe.update(block(0));
  fe.update(block(40));  // x 40..42: inside one 32-cell component block
  g.setCellState(CellKey(-40, 0, 0), CellState::Free);
  bubble::map::MapChange single;
  single.changed_cells.emplace_back(-40, 0, 0);
  fe.update(single);
  EXPECT_EQ(fe.frontierCellCount(), 26u * 2 + 1);
  ASSERT_EQ(fe.clusters().size(), 2u);
  EXPECT_TRUE(fe.isFrontier(CellKey(-40, 0, 0)));
  const std::uint64_t id_a = fe.clusters()[0].id, id_b = fe.clusters()[1].id;
  EXPECT_TRUE(fe.clusters()[0].changed);
  fe.clearChangedFlags();
  EXPECT_FALSE(fe.clusters()[0].changed);
  // Change block B only: A keeps its id and stays unchanged.
  g.setCellState(CellKey(41, 1, 3), CellState::Free);
  bubble::map::MapChange ch;
  ch.changed_cells.emplace_back(41, 1, 3);
  fe.update(ch);
  ASSERT_EQ(fe.clusters().size(), 2u);
  EXPECT_EQ(fe.clusters()[0].id, id_a);
  EXPECT_FALSE(fe.clusters()[0].changed);
  EXPECT_GT(fe.clusters()[1].id, id_b);
  EXPECT_TRUE(fe.clusters()[1].changed);
  ASSERT_EQ(fe.removedIds().size(), 1u);
  EXPECT_EQ(fe.removedIds()[0], id_b);
  // (41,1,2) lost its last unknown neighbour, (41,1,3) is new: still 26 cells.
  EXPECT_EQ(fe.clusters()[1].keys.size(), 26u);
  // The centre cell of block A is not a frontier cell (all neighbours known).
  EXPECT_FALSE(fe.isFrontier(CellKey(1, 1, 1)));
  EXPECT_FALSE(fe.isFrontierCellInGrid(CellKey(1, 1, 1)));
  // Empty change: nothing happens.
  fe.update(bubble::map::MapChange{});
  EXPECT_EQ(fe.clusters().size(), 2u);
}

TEST(FrontierExtractor, BorderPiecesFollowTheirWholeComponent) {
  // A line of free cells (every one a frontier cell) across the border of
  // 1-chunk blocks at x = 16: piece P = x 11..15 in block 0, piece Q in
  // block 1. With min_cluster_size 10, P is a cluster exactly while P + Q
  // has >= 10 cells, although only block 1 changes (block 0 is not dirty).
  OccupancyGrid g;
  FrontierParams fp;
  fp.box = Aabb(Vec3d(-5, -5, -5), Vec3d(5, 5, 5));
  fp.min_cluster_size = 10;
  fp.max_cluster_extent_m = 100.0;
  fp.component_block_chunks = 1;
  FrontierExtractor fe(g, fp);
  const auto setLine = [&](int x0, int x1, CellState st) {
    bubble::map::MapChange ch;
    for (int x = x0; x <= x1; ++x) {
      g.setCellState(CellKey(x, 5, 5), st);
      ch.changed_cells.emplace_back(x, 5, 5);
    }
    return ch;
  };
  const auto clusteredCells = [&]() {
    std::size_t n = 0;
    for (const FrontierCluster& c : fe.clusters()) n += c.keys.size();
    return n;
  };
  fe.update(setLine(11, 18, CellState::Free));  // 5 + 3 = 8 cells: no cluster
  EXPECT_EQ(fe.frontierCellCount(), 8u);
  EXPECT_EQ(clusteredCells(), 0u);
  fe.update(setLine(19, 21, CellState::Free));  // block 1 only: 5 + 6 = 11
  ASSERT_EQ(fe.clusters().size(), 2u);          // P and Q, cut by the border
  EXPECT_EQ(clusteredCells(), 11u);
  EXPECT_EQ(fe.clusters()[0].keys.size() + fe.clusters()[1].keys.size(), 11u);
  FrontierExtractor oracle(g, fp);
  oracle.recomputeAll();
  EXPECT_EQ(clusterSets(fe), clusterSets(oracle));
  fe.update(setLine(20, 21, CellState::Unknown));  // 5 + 4 = 9: both dropped
  EXPECT_EQ(fe.frontierCellCount(), 9u);
  EXPECT_EQ(clusteredCells(), 0u);
  EXPECT_EQ(fe.removedIds().size(), 2u);
}

TEST(FrontierExtractor, UnknownOutsideTheBoxMakesNoFrontier) {
  OccupancyGrid g;
  FrontierParams fp;
  fp.box = Aabb(Vec3d(0, 0, 0), Vec3d(0.3, 0.3, 0.3));  // cells 0..2 per axis
  fp.min_cluster_size = 1;
  for (int x = 0; x < 3; ++x)
    for (int y = 0; y < 3; ++y)
      for (int z = 0; z < 3; ++z) g.setCellState(CellKey(x, y, z), CellState::Free);
  FrontierExtractor fe(g, fp);
  fe.recomputeAll();
  EXPECT_EQ(fe.frontierCellCount(), 0u);
  g.setCellState(CellKey(1, 1, 1), CellState::Unknown);
  fe.recomputeAll();
  EXPECT_EQ(fe.frontierCellCount(), 6u);
  EXPECT_TRUE(fe.lastTimings().has("frontier/detect"));
}

TEST(FrontierExtractor, ParamsValidate) {
  OccupancyGrid g;
  FrontierParams p;
  EXPECT_THROW(FrontierExtractor(g, p), bubble::InvalidArgument);  // empty box
  p.box = Aabb(Vec3d::Zero(), Vec3d::Ones());
  p.min_cluster_size = 0;
  EXPECT_THROW(FrontierExtractor(g, p), bubble::InvalidArgument);
  p.min_cluster_size = 1;
  p.max_cluster_extent_m = 0;
  EXPECT_THROW(FrontierExtractor(g, p), bubble::InvalidArgument);
  p.max_cluster_extent_m = 1;
  p.component_block_chunks = -1;
  EXPECT_THROW(FrontierExtractor(g, p), bubble::InvalidArgument);
  p.component_block_chunks = 65;
  EXPECT_THROW(FrontierExtractor(g, p), bubble::InvalidArgument);
  p.component_block_chunks = 3;  // only 0, 1, 2, 4
  EXPECT_THROW(FrontierExtractor(g, p), bubble::InvalidArgument);
  p.component_block_chunks = 0;
  EXPECT_NO_THROW(FrontierExtractor(g, p));
}
