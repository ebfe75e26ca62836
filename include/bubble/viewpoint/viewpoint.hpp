// bubble::viewpoint — the viewpoint vocabulary shared by both generators.
//
// A Viewpoint is where the vehicle should go (position, yaw) to observe a set
// of frontier cells; a ViewpointSet is what one generate() call returns. The
// explorer can swap SphereViewpointGenerator (Bubble Explorer, Tang et al.
// IROS 2023, Sec. III-A/B, Alg. 1) for SamplingViewpointGenerator (FUEL, Zhou
// et al. RA-L 2021) because both produce this type.
//
// Coverage, as both generators define it (and the tests check): a frontier
// cell centre q is covered from (p, yaw) when q lies in the sensor's FoV and
// range (bubble::SensorModel::inView) and the segment p -> q meets no
// Occupied grid cell (OccupancyGrid::castRay with unknown_blocks = false;
// unknown cells may be free, exactly as the paper's occlusion-free sphere
// argument only excludes known obstacles).
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include "bubble/core/timing.hpp"
#include "bubble/core/types.hpp"

namespace bubble {
namespace viewpoint {

struct Viewpoint {
  /// Where to fly [m]: in known free space, with at least the generator's
  /// min_clearance_m to every occupied cell.
  Vec3d position = Vec3d::Zero();
  /// Vehicle yaw [rad] in [0, 2*pi).
  double yaw_rad = 0.0;
  /// Sphere generator: the occlusion-free sphere the viewpoint lies on (or, for
  /// a fallback viewpoint, the small sphere whose shell [r, 3r] it was sampled
  /// in). Sampling generator: the cluster centroid the cylinder is centred on,
  /// and sphere_radius_m = 0 (it has no sphere; the gain of the paper, r(s)
  /// exp(-lambda c), then needs another weight, e.g. coverage).
  Vec3d sphere_center = Vec3d::Zero();
  double sphere_radius_m = 0.0;
  /// Centres of the frontier cells this viewpoint covers. Sphere generator:
  /// the cells it removed from the frontier set (disjoint between viewpoints
  /// of one call): first the Alg. 1 removal set (inside the sphere, no ray
  /// cast; fallback: within the shell's outer radius, ray-cast), then the
  /// leftover_cells it claimed (ray-cast). Sampling generator: the covered cells of its cluster (the
  /// few viewpoints of one cluster may overlap).
  std::vector<Vec3d> covered_cells;
  /// covered_cells.size().
  std::size_t coverage = 0;
  /// Sphere generator: how many of covered_cells (the last ones) were claimed
  /// by the leftover pass (SphereViewpointParams::claim_leftovers): cells
  /// outside the sphere, seen by ray casting. 0 for the sampling generator.
  std::size_t leftover_cells = 0;
  /// Sphere generator: true when the sphere was below small_sphere_threshold_m
  /// and the viewpoint came from the ray-cast shell sampling.
  bool from_fallback = false;
  /// Sphere generator: id of the cluster holding the sphere centre's cell.
  /// Sampling generator: the cluster the viewpoint was sampled for.
  std::uint64_t cluster_id = 0;
};

struct GeneratorStats {
  std::size_t spheres = 0;               ///< spheres generated (sphere centres)
  std::size_t fallback_spheres = 0;      ///< spheres handled by the small-sphere fallback
  std::size_t candidates_evaluated = 0;  ///< valid candidates whose coverage was computed
  std::size_t rays_cast = 0;             ///< OccupancyGrid::castRay calls
  StageTimings timings;                  ///< per stage [s]; "total" is the whole call

  // ---- added detail ----
  std::size_t frontier_cells = 0;         ///< finite input frontier cells
  std::size_t dropped_nonfinite = 0;      ///< NaN/Inf input cells dropped
  std::size_t candidates_sampled = 0;     ///< candidates generated before validity checks
  std::size_t candidates_rejected = 0;    ///< sampled but unknown/occupied/too close to an obstacle
  std::size_t spheres_skipped_covered = 0;  ///< popped with the centre already covered
  std::size_t spheres_without_viewpoint = 0;  ///< popped, processed, no candidate reached min_coverage
  std::size_t covered_cells = 0;          ///< sum of Viewpoint::coverage
  std::size_t leftover_cells = 0;         ///< sum of Viewpoint::leftover_cells (sphere generator)
};

/// Expected outcomes of generate() (not errors).
enum class GeneratorStatus {
  Ok,               ///< at least one viewpoint
  NoFrontier,       ///< no finite frontier cell in the input
  NoViewpoint,      ///< frontier cells exist but no candidate reached min_coverage
};
const char* toString(GeneratorStatus s);

/// What happened to one sphere (for visualisation and tests).
enum class SphereOutcome {
  Viewpoint,           ///< emitted a viewpoint from its surface
  FallbackViewpoint,   ///< small sphere: emitted a viewpoint from the shell [r, 3r]
  CentreCovered,       ///< its centre was covered by an earlier viewpoint (removed from the queue)
  NoViewpoint,         ///< no valid candidate reached min_coverage
};
const char* toString(SphereOutcome s);

struct Sphere {
  Vec3d center = Vec3d::Zero();
  double radius_m = 0.0;  ///< may be 0 when the centre touches an obstacle
  SphereOutcome outcome = SphereOutcome::NoViewpoint;
  /// Index into ViewpointSet::viewpoints, or -1.
  std::int64_t viewpoint_index = -1;
  std::uint64_t cluster_id = 0;
  /// Order in which the priority queue popped it (0 = first, the largest).
  std::size_t pop_order = 0;
  /// 0: from the frontier's down-sampling (Alg. 1); k > 0: from refill pass k
  /// over the cells left uncovered (SphereViewpointParams::refill_passes).
  int pass = 0;
};

struct ViewpointSet {
  std::vector<Viewpoint> viewpoints;
  GeneratorStats stats;
  GeneratorStatus status = GeneratorStatus::NoFrontier;
  /// Sphere generator: every sphere generated, in centre order. Empty for the
  /// sampling generator.
  std::vector<Sphere> spheres;
};

}  // namespace viewpoint
}  // namespace bubble
