// bubble::map::detail — 3-D DDA voxel traversal (Amanatides & Woo, "A Fast
// Voxel Traversal Algorithm for Ray Tracing", Eurographics 1987).
//
// Visits every cell the segment a -> b passes through, from the cell of a to
// the cell of b inclusive. The step count is fixed up front (the L1 distance
// between the end keys) and an axis is only stepped while it still has cells
// to go, so floating-point round-off can neither overshoot nor loop forever.
#pragma once

#include <cmath>
#include <cstdint>
#include <limits>

#include "bubble/core/types.hpp"

namespace bubble {
namespace map {
namespace detail {

/// floor(v) as an integer, for |v| < 2^62. Same value as
/// static_cast<std::int64_t>(std::floor(v)), but inline: without SSE4.1
/// (the x86-64 baseline) std::floor is a libm call, and integrate() needs
/// 12 of them per ray.
inline std::int64_t floorToInt(double v) {
  const std::int64_t i = static_cast<std::int64_t>(v);  // truncates towards zero
  return i - (static_cast<double>(i) > v ? 1 : 0);
}

struct Dda {
  std::int32_t key[3];
  int step[3];
  double t_max[3];    ///< segment parameter (0..1) of the next boundary on each axis
  double t_delta[3];  ///< parameter advance per cell on each axis
  std::int64_t remaining[3];
  std::int64_t total;  ///< steps left (cells left to visit after the current one)
  double t_entry = 0;  ///< parameter where the segment entered the current cell
  int last_axis = -1;

  /// a, b in world metres; inv_res = 1 / resolution.
  Dda(const Vec3d& a, const Vec3d& b, double inv_res) {
    total = 0;
    for (int i = 0; i < 3; ++i) {
      const double A = a[i] * inv_res, B = b[i] * inv_res;
      const double D = B - A;
      const std::int64_t ka = floorToInt(A);
      const std::int64_t kb = floorToInt(B);
      key[i] = static_cast<std::int32_t>(ka);
      if (kb > ka) {
        step[i] = 1;
        t_delta[i] = 1.0 / D;
        t_max[i] = (static_cast<double>(ka + 1) - A) / D;
        remaining[i] = kb - ka;
      } else if (kb < ka) {
        step[i] = -1;
        t_delta[i] = -1.0 / D;
        t_max[i] = (A - static_cast<double>(ka)) / -D;
        remaining[i] = ka - kb;
      } else {
        step[i] = 0;
        t_delta[i] = std::numeric_limits<double>::infinity();
        t_max[i] = std::numeric_limits<double>::infinity();
        remaining[i] = 0;
      }
      total += remaining[i];
    }
  }

  bool done() const { return total == 0; }

  /// Moves to the next cell; returns the axis stepped. Requires !done().
  int advance() {
    int ax = -1;
    double best = std::numeric_limits<double>::infinity();
    for (int i = 0; i < 3; ++i)
      if (remaining[i] > 0 && (ax < 0 || t_max[i] < best)) {
        ax = i;
        best = t_max[i];
      }
    t_entry = best;
    key[ax] += step[ax];
    t_max[ax] += t_delta[ax];
    --remaining[ax];
    --total;
    last_axis = ax;
    return ax;
  }
};

}  // namespace detail
}  // namespace map
}  // namespace bubble
