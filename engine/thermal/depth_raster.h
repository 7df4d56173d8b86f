#pragma once
// @brief Depth maps of the scan seen by a camera (ideal pinhole, distortion ignored: the depth map
// lives in undistorted pixel space), Vulkan kernel shaders/depth_raster.comp and its native twin.
//
//   castforge::thermal::DepthMap depth = castforge::thermal::rasterizeDepth(mesh, camera);
//   float z = depth.at(320, 240);  // mm along the optical axis, +inf where no triangle covers the pixel
//
// Pixels are sampled at their centres (integer coordinates); both triangle orientations are drawn;
// triangles with a vertex closer than near_mm are skipped. The native path also returns, per pixel,
// the nearest face, which the previews use to shade fields.

#include <cstdint>
#include <limits>
#include <memory>
#include <vector>

#include "gpu/buffer.h"
#include "gpu/types.h"
#include "mesh/triangle_mesh.h"
#include "thermal/camera.h"

namespace castforge::gpu {
class CommandRecorder;
}

namespace castforge::thermal {

inline constexpr float kNearPlaneMm = 1.0f;
inline constexpr uint32_t kNoFace = 0xFFFFFFFFu;

struct DepthMap {
  int width = 0, height = 0;
  std::vector<float> depth;      ///< width * height, mm; +inf = empty
  std::vector<uint32_t> face;    ///< width * height nearest face (native path only; kNoFace = empty)
  float at(int x, int y) const { return depth[std::size_t(y) * std::size_t(width) + std::size_t(x)]; }
};

/// Native backend (TBB over triangles, atomic min per pixel; deterministic: the nearest depth, ties
/// broken by the lower face index). `with_faces` also fills DepthMap::face.
DepthMap rasterizeDepth(const mesh::TriangleMesh& mesh, const Camera& camera, bool with_faces = false);

/// The camera's push constants and the mesh's vertices as float4 (world, mm): shared by the kernels.
struct CameraPush {
  float rotation_row0[4], rotation_row1[4], rotation_row2[4];  ///< R row i, w = t_i
  float focal[4];                                              ///< fx, fy, cx, cy
};
static_assert(sizeof(CameraPush) == 64);
CameraPush cameraPush(const Camera& camera);

/// Vulkan backend. Keeps the mesh on the device between views; `record` appends the clear and the
/// raster of one view to a recorder, so many views go in one submit.
class DepthRaster {
 public:
  DepthRaster(gpu::Context& context, const mesh::TriangleMesh& mesh);
  ~DepthRaster();
  /// Records clearing `depth_bits` (width * height uint32) to +inf and rasterizing the mesh into it.
  void record(gpu::CommandRecorder& recorder, const Camera& camera, gpu::DeviceArray<uint32_t>& depth_bits);
  /// One view, submitted and downloaded (for tests and tools).
  DepthMap run(const Camera& camera);
  const gpu::DeviceArray<gpu::Float4>& positions() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace castforge::thermal
