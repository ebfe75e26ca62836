// bubble::trajectory — the last gate before a trajectory is commanded: an
// independent collision check of the vehicle shape along the densely sampled
// trajectory against the occupied cells of the map, with FCL (shape vs
// fcl::OcTree over an OctoMap octree).
//
//   bubble::trajectory::CollisionValidator gate(occupied_cell_centres, 0.1);
//   gate.addOccupied(newly_occupied_centres);        // incremental map updates
//   gate.removeOccupied(newly_freed_centres);
//   if (auto t = gate.firstCollisionTime(traj)) replan_before(*t);
//
// Independent of the corridor: it checks the real shape against the real
// cells, so a bug or a stale kd-tree upstream cannot slip through. FCL and
// OctoMap stay behind a pimpl (this header pulls in neither). Not
// thread-safe for concurrent use of one instance (FCL objects are mutated
// per query); use one validator per thread.
#pragma once

#include <cstddef>
#include <memory>
#include <optional>
#include <vector>

#include "bubble/core/types.hpp"
#include "bubble/trajectory/polynomial_trajectory.hpp"

namespace bubble::trajectory {

struct CollisionValidatorParams {
  enum class Shape { Sphere, Box };
  Shape shape = Shape::Sphere;
  /// Sphere radius [m] (Shape::Sphere). > 0.
  double vehicle_radius_m = 0.3;
  /// Box half extents [m] (Shape::Box), body x forward, y left, z up; the box
  /// is yawed along the horizontal velocity (kept at the last heading when
  /// hovering). All > 0.
  Vec3d box_half_extents_m = Vec3d(0.3, 0.3, 0.1);
  /// Sampling period along the trajectory [s]. Keep speed * dt well below
  /// the resolution and the vehicle size. > 0.
  double sample_dt_s = 0.02;

  void validate() const;
};

class CollisionValidator {
 public:
  /// Builds the octree from the centres of occupied cells of a grid with
  /// cell size `resolution_m` (> 0). Non-finite centres are dropped and
  /// counted. Throws InvalidArgument for bad params or resolution.
  CollisionValidator(const std::vector<Vec3d>& occupied_cell_centres, double resolution_m,
                     const CollisionValidatorParams& params = {});
  ~CollisionValidator();
  CollisionValidator(CollisionValidator&&) noexcept;
  CollisionValidator& operator=(CollisionValidator&&) noexcept;
  CollisionValidator(const CollisionValidator&) = delete;
  CollisionValidator& operator=(const CollisionValidator&) = delete;

  /// Marks more cells occupied (incremental map update).
  void addOccupied(const std::vector<Vec3d>& occupied_cell_centres);
  /// Marks cells free again (an occupied cell the map now sees as free);
  /// cells the validator does not hold as occupied are ignored. Non-finite
  /// centres are dropped and counted.
  void removeOccupied(const std::vector<Vec3d>& freed_cell_centres);

  /// First sampled time in [t_begin, duration] at which the vehicle shape
  /// touches an occupied cell; nullopt when none (or the trajectory is
  /// empty). The end time is always checked.
  std::optional<double> firstCollisionTime(const Trajectory& traj, double t_begin = 0.0) const;
  /// Shape at `position` (yaw `yaw_rad` for the box) against the cells.
  bool inCollision(const Vec3d& position, double yaw_rad = 0.0) const;

  const CollisionValidatorParams& params() const;
  double resolution() const;
  /// Occupied leaf cells in the octree.
  std::size_t occupiedCount() const;
  /// Non-finite centres dropped so far.
  std::size_t droppedCount() const;
  /// Poses checked by the last firstCollisionTime() call.
  std::size_t lastCheckedPoses() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace bubble::trajectory
