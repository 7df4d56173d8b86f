#pragma once
// @brief Projection, visibility test and weighted blending of thermal views onto the scan's
// vertices: Vulkan kernels shaders/depth_raster.comp + shaders/thermal_projection.comp and their
// native twins (TBB).
//
//   castforge::thermal::ProjectionInputs in{mesh, vertex_normals, views};
//   castforge::thermal::ViewAccumulation acc = castforge::thermal::projectViewsNative(in, {});
//   // acc.weight[i] > 0: vertex i is seen; acc.weighted_celsius[i] / acc.weight[i] is its blend
//
// A view's weight at a vertex is cos(normal, ray to the camera) times a ramp from 0 at the image
// border to 1 at border_ramp_px inside; no weight where the vertex is hidden by another part of the
// surface (depth test against the view's depth map, see ProjectionOptions), faces away
// (cos < min_cosine), projects outside the image, or meets NaN pixels. Computed in float on both
// backends; they agree to float rounding (tests/thermal/thermal_projection_test.cpp states the tolerance).

#include <cstdint>
#include <memory>
#include <vector>

#include "gpu/buffer.h"
#include "mesh/triangle_mesh.h"
#include "thermal/capture.h"

namespace castforge::gpu {
class CommandRecorder;
}

namespace castforge::thermal {

struct ProjectionOptions {
  /// A vertex is visible when its depth is at most the nearest depth-map value among the 2x2 pixels
  /// around its projection + tolerance_mm + 2 * (mm per pixel) * tan(angle to the ray): the slope term
  /// absorbs how much the surface's depth changes within those pixels. mm.
  double tolerance_mm = 1.0;
  /// Views seeing the surface at more than acos(min_cosine) from its normal (84 degrees) give nothing.
  double min_cosine = 0.1;
  /// Weight ramps from 0 at the image border to 1 at this distance inside, pixels.
  double border_ramp_px = 16.0;
};

struct ViewAccumulation {
  std::vector<float> weight;            ///< #V: sum of the views' weights
  std::vector<float> weighted_celsius;  ///< #V: sum of weight * sampled degC
  std::vector<std::size_t> vertices_seen_per_view;
};

/// Per-vertex world positions and unit normals, and the views to blend.
struct ProjectionInputs {
  const mesh::TriangleMesh& mesh;
  const std::vector<Eigen::Vector3f>& normals;
  const std::vector<ThermalView>& views;
};

/// Native backend: depth maps with rasterizeDepth, then the same per-vertex test and blend as the shader.
ViewAccumulation projectViewsNative(const ProjectionInputs& inputs, const ProjectionOptions& options);

/// Vulkan backend: the mesh stays on the device; all views go in one submit (clear, raster, project
/// per view). Stateful: construct once per mesh, call run for the T views and again for the tau views.
class ThermalProjection {
 public:
  ThermalProjection(gpu::Context& context, const mesh::TriangleMesh& mesh, const std::vector<Eigen::Vector3f>& normals);
  ~ThermalProjection();
  ViewAccumulation run(const std::vector<ThermalView>& views, const ProjectionOptions& options);
  /// GPU time of the last run's dispatches, ms (0 when the device has no timestamps).
  double lastGpuMilliseconds() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace castforge::thermal
