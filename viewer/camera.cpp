#include "camera.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <numbers>

#include "core/error.h"

namespace castforge::viewer {
namespace {
constexpr double kDeg = std::numbers::pi / 180.0;
}

ViewPreset parseViewPreset(const std::string& name, const std::string& what) {
  if (name == "front") return ViewPreset::Front;
  if (name == "back") return ViewPreset::Back;
  if (name == "left") return ViewPreset::Left;
  if (name == "right") return ViewPreset::Right;
  if (name == "iso") return ViewPreset::Iso;
  throw InputError(what + " = " + name + ": not a view (front | back | left | right | iso)");
}

Eigen::Vector3d Camera::eye() const {
  const Eigen::Vector3d side = frame.axis.cross(frame.front);
  const Eigen::Vector3d around = std::cos(yaw_rad) * frame.front + std::sin(yaw_rad) * side;
  return target + distance_mm * (std::cos(pitch_rad) * around + std::sin(pitch_rad) * frame.axis);
}

Eigen::Matrix4d Camera::view() const {
  const Eigen::Vector3d z = (eye() - target).normalized();  // towards the viewer
  Eigen::Vector3d x = frame.axis.cross(z);
  if (x.squaredNorm() < 1e-12) x = frame.front.cross(z);
  x.normalize();
  const Eigen::Vector3d y = z.cross(x);
  Eigen::Matrix4d v = Eigen::Matrix4d::Identity();
  v.block<1, 3>(0, 0) = x.transpose();
  v.block<1, 3>(1, 0) = y.transpose();
  v.block<1, 3>(2, 0) = z.transpose();
  const Eigen::Vector3d e = eye();
  v(0, 3) = -x.dot(e);
  v(1, 3) = -y.dot(e);
  v(2, 3) = -z.dot(e);
  return v;
}

Eigen::Matrix4d Camera::projection() const {
  const double f = 1.0 / std::tan(0.5 * fov_y_deg * kDeg);
  const double aspect = double(width) / double(height);
  // Near and far from the scene's bounding sphere, so zooming never clips the limb.
  const double near_mm = std::max(1e-3 * distance_mm, distance_mm - 2.5 * frame.radius_mm);
  const double far_mm = distance_mm + 2.5 * frame.radius_mm;
  Eigen::Matrix4d p = Eigen::Matrix4d::Zero();
  p(0, 0) = f / aspect;
  p(1, 1) = -f;  // Vulkan: clip y points down
  p(2, 2) = far_mm / (near_mm - far_mm);
  p(2, 3) = near_mm * far_mm / (near_mm - far_mm);
  p(3, 2) = -1;
  return p;
}

Eigen::Vector2d Camera::project(const Eigen::Vector3d& p) const {
  const Eigen::Vector4d clip = viewProjection() * p.homogeneous();
  const double nx = clip.x() / clip.w(), ny = clip.y() / clip.w();
  return {(nx + 1) * 0.5 * width, (ny + 1) * 0.5 * height};
}

Ray Camera::rayThrough(double px, double py) const {
  const double f = 1.0 / std::tan(0.5 * fov_y_deg * kDeg);
  const double aspect = double(width) / double(height);
  const double nx = 2 * px / width - 1, ny = 2 * py / height - 1;
  const Eigen::Vector3d in_view(nx * aspect / f, -ny / f, -1);
  const Eigen::Matrix3d rotation = view().block<3, 3>(0, 0).transpose();  // view -> world
  return {eye(), (rotation * in_view).normalized()};
}

void Camera::orbit(double d_yaw_rad, double d_pitch_rad) {
  yaw_rad += d_yaw_rad;
  pitch_rad = std::clamp(pitch_rad + d_pitch_rad, -89 * kDeg, 89 * kDeg);
}

void Camera::pan(double dx_px, double dy_px) {
  const Eigen::Matrix3d rotation = view().block<3, 3>(0, 0).transpose();
  const double mm_per_px = 2 * distance_mm * std::tan(0.5 * fov_y_deg * kDeg) / height;
  target += rotation * Eigen::Vector3d(-dx_px * mm_per_px, dy_px * mm_per_px, 0);
}

void Camera::zoom(double factor) { distance_mm = std::clamp(distance_mm * factor, 0.05 * frame.radius_mm, 50 * frame.radius_mm); }

Camera presetCamera(const SceneFrame& frame, ViewPreset preset, int width, int height) {
  if (width <= 0 || height <= 0) throw InputError("view size " + std::to_string(width) + "x" + std::to_string(height) + ": must be positive");
  Camera c;
  c.frame = frame;
  c.target = frame.centre;
  c.width = width;
  c.height = height;
  switch (preset) {
    case ViewPreset::Front: break;
    case ViewPreset::Back: c.yaw_rad = 180 * kDeg; break;
    case ViewPreset::Left: c.yaw_rad = 90 * kDeg; break;
    case ViewPreset::Right: c.yaw_rad = -90 * kDeg; break;
    case ViewPreset::Iso:
      c.yaw_rad = 45 * kDeg;
      c.pitch_rad = 30 * kDeg;
      break;
  }
  // The bounding sphere fits the narrower of the two fields of view, with a margin for the legend.
  const double half_y = 0.5 * c.fov_y_deg * kDeg;
  const double half_x = std::atan(std::tan(half_y) * double(width) / double(height));
  c.distance_mm = 1.08 * frame.radius_mm / std::sin(std::min(half_x * 0.82, half_y));
  return c;
}

}  // namespace castforge::viewer
