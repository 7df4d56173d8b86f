#pragma once
// @brief The viewer's orbit camera: it turns about the scene's limb axis (kept upright on screen), and
// the CPU side of its projection, so picking and tests map pixels to points exactly as the GPU does.
//
//   Camera c = presetCamera(scene.frame, ViewPreset::Front, 1000, 800);
//   Eigen::Vector2d px = c.project(p);          // pixel coordinates, (0, 0) = top-left corner
//   Ray r = c.rayThrough(px.x(), px.y());       // the ray through that point of the image
//   c.orbit(0.3, 0);  c.zoom(0.8);  c.pan(10, 0);

#include <Eigen/Core>
#include <string>

namespace castforge::viewer {

/// The scene's orientation: the limb axis points up on screen; `front` is the side the load case
/// pushes on (+y for the samples) and is what the front view faces.
struct SceneFrame {
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();  ///< mm
  Eigen::Vector3d axis = Eigen::Vector3d::UnitZ();   ///< unit, the limb axis
  Eigen::Vector3d front = Eigen::Vector3d::UnitY();  ///< unit, perpendicular to axis
  double radius_mm = 100;                            ///< bounding sphere of what is shown
};

enum class ViewPreset { Front, Back, Left, Right, Iso };
/// "front" | "back" | "left" | "right" | "iso"; throws InputError naming `what` otherwise.
ViewPreset parseViewPreset(const std::string& name, const std::string& what);

struct Ray {
  Eigen::Vector3d origin, direction;  ///< direction is unit
};

struct Camera {
  SceneFrame frame;
  Eigen::Vector3d target = Eigen::Vector3d::Zero();
  double distance_mm = 300;
  double yaw_rad = 0;     ///< about the axis, 0 = looking at the front side
  double pitch_rad = 0;   ///< above (+) or below the axis' normal plane, |pitch| < 89 deg
  double fov_y_deg = 30;
  int width = 1000, height = 800;

  Eigen::Vector3d eye() const;
  /// Right-handed view (camera looks along -z, y up) then Vulkan clip space (y down, depth 0..1).
  Eigen::Matrix4d view() const;
  Eigen::Matrix4d projection() const;
  Eigen::Matrix4d viewProjection() const { return projection() * view(); }
  /// Pixel coordinates (x right, y down, pixel centres at half-integers) of a world point.
  Eigen::Vector2d project(const Eigen::Vector3d& p) const;
  /// The ray from the eye through image point (x, y) in the same pixel coordinates.
  Ray rayThrough(double x, double y) const;

  void orbit(double d_yaw_rad, double d_pitch_rad);
  /// Moves the target in the image plane by (dx, dy) pixels.
  void pan(double dx_px, double dy_px);
  /// Multiplies the distance (factor < 1 moves closer).
  void zoom(double factor);
};

/// The camera of a preset view that frames the whole scene: front / back / left / right look at the
/// limb from 0 / 180 / 90 / -90 degrees about its axis, iso from 45 degrees and 30 degrees above.
Camera presetCamera(const SceneFrame& frame, ViewPreset preset, int width, int height);

}  // namespace castforge::viewer
