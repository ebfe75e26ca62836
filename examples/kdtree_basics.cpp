// kdtree_basics: the incremental kd-tree (ikd-tree) in a few steps.
//
// Build a tree from a first batch of obstacle points, insert a second batch
// with voxel down-sampling, delete a box (as when the map scrolls or an
// obstacle is cleared), and ask the question Bubble Explorer asks for every
// sphere: how far is the nearest obstacle from this point?
#include <cmath>
#include <cstdio>
#include <limits>
#include <random>
#include <vector>

#include "bubble/kdtree/ikd_tree.hpp"

int main() {
  using bubble::Aabb;
  using bubble::Vec3d;
  using bubble::Vec3f;

  // Keep at most one point per 0.1 m cube: the map density stops growing
  // when the same surface is seen again and again.
  bubble::kdtree::IkdTreeParams params;
  params.downsample_m = 0.1;
  bubble::kdtree::IkdTree<Vec3f> tree(params);

  // A first "scan": points on a 10 m x 10 m floor and a wall at x = 5.
  std::mt19937 rng(1);
  std::uniform_real_distribution<float> u(0.f, 10.f), h(0.f, 3.f);
  std::vector<Vec3f> scan;
  for (int i = 0; i < 20000; ++i) scan.emplace_back(u(rng), u(rng), 0.f);
  for (int i = 0; i < 5000; ++i) scan.emplace_back(5.f, u(rng), h(rng));
  tree.build(scan);
  std::printf("after build:  %zu live points (from %zu)\n", tree.size(), scan.size());

  // A second scan of the same wall plus a new box; many points fall in
  // cubes that already hold a point and are dropped (or replace it when they
  // are nearer the cube centre).
  std::vector<Vec3f> next;
  for (int i = 0; i < 5000; ++i) next.emplace_back(5.f, u(rng), h(rng));
  for (int i = 0; i < 2000; ++i) next.emplace_back(2.f + 0.5f * h(rng), 2.f + 0.5f * h(rng), h(rng));
  next.emplace_back(std::numeric_limits<float>::quiet_NaN(), 0.f, 0.f);  // bad points are counted, not stored
  const bubble::kdtree::InsertStats st = tree.insert(next);
  std::printf("insert:       %zu inserted, %zu dropped by down-sampling, %zu replaced, %zu NaN/Inf rejected\n",
              st.inserted, st.downsample_dropped, st.replaced, st.rejected_nonfinite);

  // Sphere radius for a candidate centre: the distance to the nearest obstacle.
  const Vec3d centre(3.0, 5.0, 1.5);
  if (const auto r = tree.nearestDistance(centre)) std::printf("free radius at (3, 5, 1.5): %.3f m\n", *r);

  // Clear the box (the obstacle left); whole subtrees inside it are marked
  // deleted in O(1) (lazy), and the tree rebuilds the parts that became
  // mostly deleted.
  const std::size_t gone = tree.removeBox(Aabb(Vec3d(1.9, 1.9, -0.1), Vec3d(3.6, 3.6, 3.1)));
  std::printf("removeBox:    %zu points removed, %zu live\n", gone, tree.size());
  std::printf("takeRemoved:  %zu points handed back (including replaced ones)\n", tree.takeRemoved().size());

  // The five nearest obstacles to a point near the wall, nearest first.
  for (const auto& n : tree.knn(Vec3d(4.5, 5.0, 1.0), 5))
    std::printf("  knn: (%.2f, %.2f, %.2f) at %.3f m\n", n.point.x(), n.point.y(), n.point.z(),
                std::sqrt(n.squared_distance));

  // An empty tree answers "no point", not a magic number.
  bubble::kdtree::IkdTree<Vec3f> empty;
  std::printf("empty tree nearestDistance has a value: %s\n", empty.nearestDistance(centre) ? "yes" : "no");
  return 0;
}
