#pragma once
// What the two backends of the projective solver's local step share (inner/projective_solver.h):
// the shape constraints as the kernel reads them and the native projections. Not a public header.

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <memory>
#include <span>
#include <vector>

namespace castforge::gpu {
class Context;
}

namespace castforge::inner::detail {

/// Constraint kinds of the local step, each projecting its points (taken relative to their mean)
/// onto the nearest configuration of its kind.
enum class ShapeKind : uint32_t {
  Equilateral = 0,  ///< 3 points -> the nearest equilateral triangle in their plane, same orientation, any size
  Line = 1,         ///< 3 points -> their best-fit line (collinear)
  Edge = 2,         ///< 2 points -> the same direction at the rest length
};

struct ShapeConstraint {
  ShapeKind kind = ShapeKind::Equilateral;
  std::array<uint32_t, 3> points = {0, 0, 0};  ///< the third unused for Edge
  double rest = 0;                             ///< Edge: the rest length, mm
  double weight = 1;
  uint32_t count() const { return kind == ShapeKind::Edge ? 2u : 3u; }
};

/// The native projection of constraint c at positions x: out[0..count) relative to the points' mean.
void projectShape(const ShapeConstraint& c, std::span<const Eigen::Vector3d> x, std::array<Eigen::Vector3d, 3>& out);

/// The Vulkan twin (shaders/linkage_projection.comp): every constraint's projection in float, the
/// positions taken relative to each constraint's first point.
class LinkageProjectionVulkan {
 public:
  LinkageProjectionVulkan(gpu::Context& context, const std::vector<ShapeConstraint>& constraints);
  ~LinkageProjectionVulkan();
  /// out: 3 entries per constraint. Returns the GPU time, ms.
  double project(std::span<const Eigen::Vector3d> x, std::vector<std::array<Eigen::Vector3d, 3>>& out);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace castforge::inner::detail
