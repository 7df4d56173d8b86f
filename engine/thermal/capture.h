#pragma once
// @brief A thermal capture: the views of the T set (skin right after 30 minutes under plastic film)
// and of the tau set (neutral nude skin), each view an image with its camera, described by one JSON
// file (schema and example in docs/capture-format.md).
//
//   castforge::thermal::Capture capture = castforge::thermal::loadCapture("capture.json", scan);
//   for (const auto& view : capture.T) std::puts(view.name.c_str());

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "mesh/triangle_mesh.h"
#include "thermal/camera.h"
#include "thermal/thermal_image.h"

namespace castforge::thermal {

/// Where a person roughly took a view, in the rig's convention (rigCameras): the angle around the
/// limb axis, the distance from it, and the height along it. capture.json's `"hint"`.
struct PoseHint {
  double angle_deg = 0;
  double distance_mm = 500;
  double height_fraction = 0.5;
};

struct ThermalView {
  std::string name;      ///< e.g. "T/front"
  Camera camera;         ///< the pose is meaningful only when `posed`
  ThermalImage image;    ///< its size equals the camera's image size
  /// false: the camera file held only intrinsics (or the FLIR file's field of view gave them) and the
  /// pose is to be found from the image (thermal/camera_registration.h) starting from `hint`.
  bool posed = true;
  std::optional<PoseHint> hint;
  /// Where the image came from (empty for synthetic views): the file, its scale and offset or FLIR
  /// overrides, so that a registered capture can refer to the same file.
  ImageSource source;
};

struct Capture {
  std::vector<ThermalView> T;    ///< 1 to 8 views
  std::vector<ThermalView> tau;  ///< 1 to 8 views
  std::optional<double> ambient_celsius;
  std::optional<std::string> body_part;  ///< "forearm", "lower-leg", "neck" when the file names it
};

/// Reads the capture JSON; relative paths are relative to the JSON file's folder. Cameras come from
/// per-view FileStorage files or from a `rig` block (rigCameras on `mesh`). Throws InputError naming
/// the file, the JSON field and the value for any problem: missing or unknown fields, 0 or more than 8
/// views in a set, an image whose size differs from its camera's, unreadable images or cameras.
Capture loadCapture(const std::filesystem::path& json_path, const mesh::TriangleMesh& mesh);

/// Writes `capture` as a folder: capture.json, one camera file per view (<set>_<view>.yml) and one
/// image per view (<set>_<view>.png, 16-bit with `image_options`' scale/offset), all atomically.
void writeCapture(const std::filesystem::path& folder, const Capture& capture, const ImageWriteOptions& image_options = {});

}  // namespace castforge::thermal
