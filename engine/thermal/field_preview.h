#pragma once
// @brief Colour-mapped PNG previews of a per-vertex field seen from a camera, with a legend in the
// field's unit, for checking a thermal mapping by eye.
//
//   castforge::thermal::writeFieldPreview("out/previews/C_front.png", scan, s.C, camera,
//                                         {.title = "C (thermal-comfort sensitivity)", .unit = ""});

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "mesh/triangle_mesh.h"
#include "thermal/camera.h"

namespace castforge::thermal {

enum class ColorMap { Inferno, Viridis };

struct PreviewOptions {
  std::string title;
  std::string unit;                       ///< e.g. "degC"; empty for dimensionless fields
  ColorMap color_map = ColorMap::Inferno;
  std::optional<double> min, max;         ///< colour range; default: the field's range over all vertices
};

/// Renders the mesh from `camera` (ideal pinhole at the camera's image size; nearest surface per
/// pixel, the field interpolated perspective-correctly inside each triangle), maps the field to
/// colours (OpenCV's colour maps) and adds a legend bar with min / mid / max labels. Writes a PNG
/// through writeFileAtomically.
void writeFieldPreview(const std::filesystem::path& path, const mesh::TriangleMesh& mesh, const std::vector<double>& values,
                       const Camera& camera, const PreviewOptions& options);
/// The same picture as PNG bytes, for callers that write all their outputs only once everything is computed.
std::vector<uint8_t> renderFieldPreview(const mesh::TriangleMesh& mesh, const std::vector<double>& values, const Camera& camera,
                                        const PreviewOptions& options);

}  // namespace castforge::thermal
