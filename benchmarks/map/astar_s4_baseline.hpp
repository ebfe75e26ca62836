// Session-4 PathPlanner, kept verbatim (namespace bubble::map_s4) as the
// same-run baseline of bench_astar_s5 (see astar_s4_baseline.inc). Same
// params and result types as bubble::map. Not part of the library.
#pragma once

#include <cstddef>
#include <memory>
#include <vector>

#include "bubble/map/astar.hpp"

namespace bubble {
namespace map_s4 {

using map::AStarParams;
using map::PathResult;

class PathPlanner {
 public:
  explicit PathPlanner(const map::OccupancyGrid& grid, const AStarParams& params = {});
  ~PathPlanner();
  PathPlanner(PathPlanner&&) noexcept;
  PathPlanner& operator=(PathPlanner&&) noexcept;
  PathPlanner(const PathPlanner&) = delete;
  PathPlanner& operator=(const PathPlanner&) = delete;

  const AStarParams& params() const;
  PathResult findPath(const Vec3d& start, const Vec3d& goal);
  PathResult findPath(const Vec3d& start, const Vec3d& goal, std::size_t max_expansions);
  bool segmentFree(const Vec3d& a, const Vec3d& b);
  std::vector<Vec3d> shortenPath(const std::vector<Vec3d>& path);
  std::vector<PathResult> pathCostsFrom(const Vec3d& start, const std::vector<Vec3d>& goals);
  bool traversable(const map::CellKey& k);
  void invalidate(const Aabb& box);
  void invalidate(const map::MapChange& change);
  void invalidateAll();
  std::size_t cachedChunkCount() const;
  std::size_t memoryBytes() const;

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

}  // namespace map_s4
}  // namespace bubble
