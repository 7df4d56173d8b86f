#pragma once
// @brief Analytically known meshes for the mesh tests: a cube, an open cylinder tube, a torus, and the
// STL-style soup of any mesh (every facet's corners apart).
//
//   TriangleMesh c = castforge::mesh::testing::cube(100);  // 12 faces, area 60000 mm^2, closed, genus 0

#include <Eigen/Geometry>
#include <cmath>
#include <numbers>

#include "mesh/triangle_mesh.h"

namespace castforge::mesh::testing {

/// Axis-aligned cube [0, size]^3, 8 vertices, 12 triangles, counter-clockwise seen from outside.
inline TriangleMesh cube(double size = 100) {
  TriangleMesh m;
  const double s = size;
  m.positions = {{0, 0, 0}, {s, 0, 0}, {s, s, 0}, {0, s, 0}, {0, 0, s}, {s, 0, s}, {s, s, s}, {0, s, s}};
  m.triangles = {{0, 2, 1}, {0, 3, 2}, {4, 5, 6}, {4, 6, 7}, {0, 1, 5}, {0, 5, 4},
                 {3, 7, 6}, {3, 6, 2}, {0, 4, 7}, {0, 7, 3}, {1, 2, 6}, {1, 6, 5}};
  return m;
}

/// Open cylinder of radius r around the z axis from z0 to z1: `segments` vertices per ring, `rings`
/// rings (vertex i * segments + j at angle 2 pi j / segments on ring i), outward orientation.
/// Lateral area = segments * 2 r sin(pi / segments) * (z1 - z0); each rim is a polygon of perimeter
/// segments * 2 r sin(pi / segments).
inline TriangleMesh tube(double r, double z0, double z1, int segments, int rings) {
  TriangleMesh m;
  for (int i = 0; i < rings; ++i) {
    const double z = z0 + (z1 - z0) * i / (rings - 1);
    for (int j = 0; j < segments; ++j) {
      const double a = 2 * std::numbers::pi * j / segments;
      m.positions.emplace_back(r * std::cos(a), r * std::sin(a), z);
    }
  }
  auto at = [&](int i, int j) { return static_cast<uint32_t>(i * segments + (j % segments)); };
  for (int i = 0; i + 1 < rings; ++i)
    for (int j = 0; j < segments; ++j) {
      m.triangles.push_back({at(i, j), at(i, j + 1), at(i + 1, j + 1)});
      m.triangles.push_back({at(i, j), at(i + 1, j + 1), at(i + 1, j)});
    }
  return m;
}

/// Polygon perimeter / chord helpers for tube().
inline double tubeChord(double r, int segments) { return 2 * r * std::sin(std::numbers::pi / segments); }

/// Torus around the z axis, major radius R, minor radius r, nu x nv quads split in two (genus 1).
inline TriangleMesh torus(double R, double r, int nu, int nv) {
  TriangleMesh m;
  for (int i = 0; i < nu; ++i)
    for (int j = 0; j < nv; ++j) {
      const double u = 2 * std::numbers::pi * i / nu, v = 2 * std::numbers::pi * j / nv;
      m.positions.emplace_back((R + r * std::cos(v)) * std::cos(u), (R + r * std::cos(v)) * std::sin(u), r * std::sin(v));
    }
  auto at = [&](int i, int j) { return static_cast<uint32_t>((i % nu) * nv + (j % nv)); };
  for (int i = 0; i < nu; ++i)
    for (int j = 0; j < nv; ++j) {
      m.triangles.push_back({at(i, j), at(i + 1, j), at(i + 1, j + 1)});
      m.triangles.push_back({at(i, j), at(i + 1, j + 1), at(i, j + 1)});
    }
  return m;
}

/// Every facet's corners as separate vertices, as STL stores them (vertex properties follow).
inline TriangleMesh soupOf(const TriangleMesh& mesh) {
  TriangleMesh s;
  for (const auto& t : mesh.triangles) {
    const auto base = static_cast<uint32_t>(s.positions.size());
    for (uint32_t v : t) {
      s.positions.push_back(mesh.positions[v]);
      for (const auto& [name, values] : mesh.vertex_properties) s.vertex_properties[name].push_back(values[v]);
    }
    s.triangles.push_back({base, base + 1, base + 2});
  }
  s.face_properties = mesh.face_properties;
  return s;
}

/// Signed volume enclosed by a closed mesh, mm^3 (positive when oriented outward).
inline double signedVolume(const TriangleMesh& mesh) {
  double v = 0;
  for (const auto& t : mesh.triangles)
    v += mesh.positions[t[0]].dot(mesh.positions[t[1]].cross(mesh.positions[t[2]])) / 6.0;
  return v;
}

}  // namespace castforge::mesh::testing
