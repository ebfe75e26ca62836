#include "bubble/trajectory/collision_validator.hpp"

#include <algorithm>
#include <cmath>
#include <fcl/geometry/octree/octree.h>
#include <fcl/geometry/shape/box.h>
#include <fcl/geometry/shape/sphere.h>
#include <fcl/narrowphase/collision.h>
#include <fcl/narrowphase/collision_request.h>
#include <fcl/narrowphase/collision_result.h>
#include <octomap/OcTree.h>

#include "bubble/core/error.hpp"

namespace bubble::trajectory {

void CollisionValidatorParams::validate() const {
  BUBBLE_CHECK_PARAM(std::isfinite(vehicle_radius_m) && vehicle_radius_m > 0.0,
                     "CollisionValidatorParams.vehicle_radius_m", vehicle_radius_m);
  BUBBLE_CHECK_PARAM(box_half_extents_m.allFinite() && (box_half_extents_m.array() > 0.0).all(),
                     "CollisionValidatorParams.box_half_extents_m (min)", box_half_extents_m.minCoeff());
  BUBBLE_CHECK_PARAM(std::isfinite(sample_dt_s) && sample_dt_s > 0.0, "CollisionValidatorParams.sample_dt_s",
                     sample_dt_s);
}

struct CollisionValidator::Impl {
  CollisionValidatorParams params;
  double resolution = 0.0;
  std::shared_ptr<octomap::OcTree> octree;
  std::shared_ptr<fcl::OcTreed> fcl_tree;
  std::shared_ptr<fcl::CollisionGeometryd> shape;
  std::size_t dropped = 0;
  mutable std::size_t last_checked = 0;

  /// Sets the cells occupied (`occupied`) or free. A batch small against the
  /// tree updates the inner nodes along each leaf's path at once (O(depth)
  /// per cell); a large one sets the leaves lazily and updates all inner
  /// nodes in one pass (O(tree)). Per LiDAR scan the batches are small, and
  /// a whole-tree pass per scan was 13% of a Forest run's CPU time.
  void update(const std::vector<Vec3d>& centres, bool occupied) {
    // Occupied at the clamping maximum so FCL (threshold = the tree's
    // occupancy threshold) sees every inserted cell as occupied; freed cells
    // at the clamping minimum (FCL's "free").
    const float value = occupied ? octree->getClampingThresMaxLog() : octree->getClampingThresMinLog();
    const bool lazy = centres.size() * 32 > octree->size();
    bool any = false;
    for (const Vec3d& c : centres) {
      if (!c.allFinite()) {
        ++dropped;
        continue;
      }
      octomap::OcTreeKey key;
      if (!octree->coordToKeyChecked(octomap::point3d(static_cast<float>(c.x()), static_cast<float>(c.y()),
                                                      static_cast<float>(c.z())),
                                     key)) {
        ++dropped;  // outside the octree's addressable range
        continue;
      }
      if (!occupied) {
        // Only cells the tree holds as occupied (never grow it with free ones).
        const octomap::OcTreeNode* n = octree->search(key);
        if (n == nullptr || !octree->isNodeOccupied(n)) continue;
      }
      octree->setNodeValue(key, value, lazy);
      any = true;
    }
    if (any && lazy) octree->updateInnerOccupancy();
    // fcl::OcTree reads the octomap tree live, but caches its bounding
    // volume at construction: rebuild the (cheap) wrapper.
    if (any || !fcl_tree) {
      fcl_tree = std::make_shared<fcl::OcTreed>(std::shared_ptr<const octomap::OcTree>(octree));
      fcl_tree->computeLocalAABB();
    }
  }

  bool collidesAt(const Vec3d& p, double yaw) const {
    fcl::Transform3d tf = fcl::Transform3d::Identity();
    tf.translation() = p;
    if (params.shape == CollisionValidatorParams::Shape::Box) {
      tf.linear() = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix();
    }
    fcl::CollisionRequestd request;  // one contact is enough
    fcl::CollisionResultd result;
    fcl::collide(shape.get(), tf, fcl_tree.get(), fcl::Transform3d::Identity(), request, result);
    return result.isCollision();
  }
};

CollisionValidator::CollisionValidator(const std::vector<Vec3d>& occupied_cell_centres, double resolution_m,
                                       const CollisionValidatorParams& params)
    : impl_(std::make_unique<Impl>()) {
  params.validate();
  BUBBLE_CHECK_PARAM(std::isfinite(resolution_m) && resolution_m > 0.0, "CollisionValidator resolution_m",
                     resolution_m);
  impl_->params = params;
  impl_->resolution = resolution_m;
  impl_->octree = std::make_shared<octomap::OcTree>(resolution_m);
  if (params.shape == CollisionValidatorParams::Shape::Sphere) {
    impl_->shape = std::make_shared<fcl::Sphered>(params.vehicle_radius_m);
  } else {
    impl_->shape = std::make_shared<fcl::Boxd>(2.0 * params.box_half_extents_m);
  }
  impl_->shape->computeLocalAABB();
  impl_->update(occupied_cell_centres, true);
}

CollisionValidator::~CollisionValidator() = default;
CollisionValidator::CollisionValidator(CollisionValidator&&) noexcept = default;
CollisionValidator& CollisionValidator::operator=(CollisionValidator&&) noexcept = default;

void CollisionValidator::addOccupied(const std::vector<Vec3d>& occupied_cell_centres) {
  impl_->update(occupied_cell_centres, true);
}

void CollisionValidator::removeOccupied(const std::vector<Vec3d>& freed_cell_centres) {
  impl_->update(freed_cell_centres, false);
}

bool CollisionValidator::inCollision(const Vec3d& position, double yaw_rad) const {
  if (!position.allFinite()) return true;  // an undefined pose is not safe
  return impl_->collidesAt(position, yaw_rad);
}

std::optional<double> CollisionValidator::firstCollisionTime(const Trajectory& traj, double t_begin) const {
  impl_->last_checked = 0;
  if (traj.empty()) return std::nullopt;
  const double D = traj.duration();
  double t = std::isfinite(t_begin) ? std::clamp(t_begin, 0.0, D) : 0.0;
  const double dt = impl_->params.sample_dt_s;
  double yaw = 0.0;
  bool have_yaw = false;
  for (;;) {
    const TrajectorySample s = traj.evaluate(t);
    if (impl_->params.shape == CollisionValidatorParams::Shape::Box) {
      const double vh = std::hypot(s.velocity.x(), s.velocity.y());
      if (vh > 0.05 || !have_yaw) {
        if (vh > 1e-9) yaw = std::atan2(s.velocity.y(), s.velocity.x());
        have_yaw = vh > 0.05;
      }
    }
    ++impl_->last_checked;
    if (impl_->collidesAt(s.position, yaw)) return t;
    if (t >= D) break;
    t = std::min(t + dt, D);
  }
  return std::nullopt;
}

const CollisionValidatorParams& CollisionValidator::params() const { return impl_->params; }
double CollisionValidator::resolution() const { return impl_->resolution; }
std::size_t CollisionValidator::droppedCount() const { return impl_->dropped; }
std::size_t CollisionValidator::lastCheckedPoses() const { return impl_->last_checked; }

std::size_t CollisionValidator::occupiedCount() const {
  std::size_t n = 0;
  for (auto it = impl_->octree->begin_leafs(), end = impl_->octree->end_leafs(); it != end; ++it) {
    if (impl_->octree->isNodeOccupied(*it)) n += static_cast<std::size_t>(1) << (3 * (impl_->octree->getTreeDepth() - it.getDepth()));
  }
  return n;
}

}  // namespace bubble::trajectory
