#pragma once
// @brief Thermal-camera model: OpenCV's pinhole camera with radial-tangential distortion, placed in
// the mesh's millimetre frame; loading and saving OpenCV FileStorage files; and the `rig` set-up of
// N cameras evenly spaced around the limb.
//
//   castforge::thermal::Camera cam = castforge::thermal::loadCamera("views/front.yml");
//   Eigen::Vector3d pc = cam.toCamera(vertex);             // mm, camera frame (x right, y down, z forward)
//   if (pc.z() > 0) Eigen::Vector2d px = cam.projectDistorted(pc);  // pixel; (0, 0) = centre of the top-left pixel
//
// Conventions are OpenCV's (cv::projectPoints): x_cam = R x_world + t, distortion (k1, k2, p1, p2, k3).

#include <Eigen/Core>
#include <array>
#include <filesystem>
#include <string>
#include <vector>

#include "mesh/triangle_mesh.h"

namespace castforge::thermal {

struct CameraIntrinsics {
  double fx = 0, fy = 0;  ///< focal lengths, pixels
  double cx = 0, cy = 0;  ///< principal point, pixels
  std::array<double, 5> distortion{};  ///< k1, k2, p1, p2, k3 (OpenCV order); zeros = ideal pinhole
  int width = 0, height = 0;           ///< image size the intrinsics belong to, pixels
};

struct Camera {
  std::string name;
  CameraIntrinsics intrinsics;
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();  ///< world -> camera
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();   ///< world -> camera, mm

  Eigen::Vector3d toCamera(const Eigen::Vector3d& world) const { return rotation * world + translation; }
  /// Camera centre in the world frame, mm.
  Eigen::Vector3d center() const { return -rotation.transpose() * translation; }
  /// Pixel of a camera-frame point (z > 0) without distortion: the depth map's image space.
  Eigen::Vector2d projectIdeal(const Eigen::Vector3d& camera_point) const;
  /// Pixel of a camera-frame point (z > 0) with distortion: where the thermal image shows it.
  Eigen::Vector2d projectDistorted(const Eigen::Vector3d& camera_point) const;
};

/// Reads an OpenCV FileStorage file (.yml, .yaml, .json, .xml) with `camera_matrix` (3x3),
/// `distortion_coefficients` (4, 5 or more values; only k1 k2 p1 p2 k3 are used, more non-zero ones
/// are an error), `image_width`, `image_height`, and the pose as `rotation_matrix` (3x3) or
/// `rotation_vector` (Rodrigues, 3), plus `translation` (3, mm). Throws InputError naming the file
/// and the missing or invalid field. With `has_pose`, a file without any of rotation_matrix,
/// rotation_vector and translation is accepted as intrinsics only (*has_pose = false, identity pose).
Camera loadCamera(const std::filesystem::path& path, bool* has_pose = nullptr);

/// The intrinsics of an ideal pinhole of `width` x `height` pixels whose horizontal field of view is
/// `horizontal_fov_deg` (a FLIR file's FieldOfView): fx = fy = (width / 2) / tan(fov / 2), the
/// principal point at the image centre. InputError for a field of view outside (1, 179) degrees.
CameraIntrinsics intrinsicsFromFieldOfView(int width, int height, double horizontal_fov_deg, const std::string& context);
/// Writes the same fields (rotation as rotation_matrix) through writeFileAtomically.
void saveCamera(const std::filesystem::path& path, const Camera& camera);
/// Throws InputError (prefixed by `context`) unless the focal lengths are finite and positive, the
/// principal point, distortion and translation finite, the image size is positive, and the rotation
/// is orthonormal with determinant +1 (within 1e-6).
void validateCamera(const Camera& camera, const std::string& context);

/// The common capture set-up: `count` cameras evenly spaced around the limb's axis (mesh::limbAxis: the
/// line through a trimmed region's end loops, else the principal axis of its surface), all at `distance_mm` from the axis and at
/// `height_fraction` along it, each looking at the axis point at its height (optical axis
/// perpendicular to the limb axis), image "up" along the limb axis.
/// Angle 0 is the reference direction: the world axis (x, y, z) least aligned with the limb axis
/// (components within 1e-6 are a tie, resolved to x, then y)
/// (ties go to x, then y) made perpendicular to it, so +x for a limb along z; camera i is at
/// start_angle_deg + i * 360 / count degrees, counter-clockwise about the axis direction. Camera +y
/// (image down) is minus the axis direction. Cameras are named "rig_<i>". count outside 1..8, a
/// non-positive distance, height_fraction outside [0, 1] or invalid intrinsics throw InputError.
struct RigOptions {
  int count = 4;                        ///< 1 to 8 views
  double distance_mm = 500;             ///< from the axis
  double height_fraction = 0.5;         ///< 0 = the axis' lower end (min projection), 1 = upper end
  double start_angle_deg = 0;           ///< angle of the first camera around the axis
  CameraIntrinsics intrinsics{.fx = 600, .fy = 600, .cx = 319.5, .cy = 239.5, .distortion = {}, .width = 640, .height = 480};
};
std::vector<Camera> rigCameras(const mesh::TriangleMesh& mesh, const RigOptions& options);

/// The frame the rig's convention places cameras in: the limb axis (mesh::limbAxis) and angle 0's
/// reference direction e0 (see rigCameras), e1 = axis x e0 (angle 90). Shared by rigCameras and the
/// pose search of thermal/camera_registration.h.
struct RigFrame {
  Eigen::Vector3d point = Eigen::Vector3d::Zero();       ///< on the axis
  Eigen::Vector3d direction = Eigen::Vector3d::UnitZ();  ///< the limb axis, unit
  Eigen::Vector3d e0 = Eigen::Vector3d::UnitX(), e1 = Eigen::Vector3d::UnitY();
  double min_projection = 0, max_projection = 0;         ///< the vertices' extent along the axis from `point`, mm
  /// The axis point at `height_fraction` of the extent (0 = lower end).
  Eigen::Vector3d target(double height_fraction) const {
    return point + direction * (min_projection + height_fraction * (max_projection - min_projection));
  }
  Eigen::Vector3d radial(double angle_deg) const;
  /// The rig's camera orientation at `angle_deg`: optical axis towards the axis, image down = -axis.
  Eigen::Matrix3d lookAtAxis(double angle_deg) const;
};
RigFrame rigFrame(const mesh::TriangleMesh& mesh);

}  // namespace castforge::thermal
