#pragma once
// @brief Skin temperatures on the scan from a thermal capture: every view projected onto the
// vertices (visibility by depth map, bilinear sampling, weighted blend; Vulkan or native backend),
// then the vertices no view sees filled by a harmonic extension of their neighbours.
//
//   castforge::thermal::MappingResult r = castforge::thermal::mapCapture(scan, capture, {});
//   // r.T.celsius, r.tau.celsius: one value per vertex, degC; r.T.coverage: area fraction seen

#include <string>
#include <vector>

#include "core/progress.h"
#include "gpu/backend.h"
#include "mesh/triangle_mesh.h"
#include "thermal/capture.h"
#include "thermal/thermal_projection.h"

namespace castforge::thermal {

struct MappingOptions {
  ProjectionOptions projection;
  gpu::Backend backend = gpu::Backend::Auto;  ///< auto: Vulkan on a real GPU, native on a CPU driver
  /// A vertex whose summed view weight is below this is "unseen" and filled (weights are a cosine
  /// times the border ramp, so 0.02 ~ one view at 89 degrees or one pixel inside the border).
  double min_weight = 0.02;
  Progress progress;
};

struct TemperatureMap {
  std::vector<double> celsius;       ///< #V, degC; unseen vertices hold the harmonic fill
  std::vector<uint8_t> seen;         ///< #V, 1 where some view gave weight >= min_weight
  double coverage = 0;               ///< seen area / total area (vertex areas = 1/3 of adjacent faces)
  std::size_t filled_vertices = 0;
  std::vector<std::size_t> vertices_seen_per_view;
};

struct MappingResult {
  TemperatureMap T, tau;
  std::string backend;   ///< "gpu" or "cpu": which implementation ran
  std::string device;    ///< Vulkan device name for gpu, "native C++ (TBB)" for cpu
  double projection_ms = 0;  ///< wall time of projection + blending, both sets
  double fill_ms = 0;        ///< wall time of the harmonic fills
  std::vector<std::string> warnings;  ///< one line each (NaN pixels, low coverage, isolated unseen regions)
};

/// Throws InputError when a view sees no vertex (camera looking away or misplaced) naming the view.
MappingResult mapCapture(const mesh::TriangleMesh& mesh, const Capture& capture, const MappingOptions& options = {});

/// Per-vertex values where `known` is 0 replaced by the harmonic extension (cotangent Laplacian,
/// weights clamped to >= 0, Dirichlet data at the known vertices; Eigen SimplicialLDLT). Unknown
/// regions touching no known vertex get the mean of the known values and a warning in `warnings`.
std::vector<double> harmonicFill(const mesh::TriangleMesh& mesh, std::vector<double> values, const std::vector<uint8_t>& known,
                                 std::vector<std::string>* warnings = nullptr);

/// One third of the area of the faces around each vertex, mm^2.
std::vector<double> vertexAreas(const mesh::TriangleMesh& mesh);

/// Area-weighted unit vertex normals in float, as the kernels take them.
std::vector<Eigen::Vector3f> vertexNormals(const mesh::TriangleMesh& mesh);

}  // namespace castforge::thermal
