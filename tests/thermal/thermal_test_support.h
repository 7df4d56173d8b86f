#pragma once
// Cameras and scenes built by hand for the thermal tests (independent of rigCameras).
#include <Eigen/Geometry>

#include "mesh/triangle_mesh.h"
#include "thermal/camera.h"

namespace castforge::test {

/// A camera at `eye` looking at `target`, image "up" as close to `up` as possible (OpenCV frame:
/// x right, y down, z forward).
inline thermal::Camera lookAt(const Eigen::Vector3d& eye, const Eigen::Vector3d& target, const Eigen::Vector3d& up, int width,
                              int height, double focal, const std::string& name = "camera") {
  const Eigen::Vector3d z = (target - eye).normalized();
  const Eigen::Vector3d x = z.cross(up).normalized();  // right
  const Eigen::Vector3d y = z.cross(x);               // down
  thermal::Camera c;
  c.name = name;
  c.rotation.row(0) = x;
  c.rotation.row(1) = y;
  c.rotation.row(2) = z;
  c.translation = -c.rotation * eye;
  c.intrinsics = {.fx = focal, .fy = focal, .cx = (width - 1) / 2.0, .cy = (height - 1) / 2.0, .distortion = {}, .width = width, .height = height};
  return c;
}

/// A square grid of n x n quads (2 triangles each) in the plane z = `z`, [-half, half]^2, normals +z.
inline mesh::TriangleMesh gridSquare(double half, double z, int n) {
  mesh::TriangleMesh m;
  for (int j = 0; j <= n; ++j)
    for (int i = 0; i <= n; ++i) m.positions.emplace_back(-half + 2 * half * i / n, -half + 2 * half * j / n, z);
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      uint32_t a = j * (n + 1) + i, b = a + 1, c = a + n + 1, d = c + 1;
      m.triangles.push_back({a, b, d});
      m.triangles.push_back({a, d, c});
    }
  return m;
}

inline void append(mesh::TriangleMesh& to, const mesh::TriangleMesh& from) {
  const uint32_t base = uint32_t(to.positions.size());
  to.positions.insert(to.positions.end(), from.positions.begin(), from.positions.end());
  for (auto t : from.triangles) to.triangles.push_back({t[0] + base, t[1] + base, t[2] + base});
}

}  // namespace castforge::test
