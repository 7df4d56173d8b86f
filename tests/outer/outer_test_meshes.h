#pragma once
// Analytic surfaces shared by the outer-layer tests (the flat square is test::square of the pattern tests).

#include <Eigen/Core>
#include <cmath>
#include <cstdint>
#include <numbers>

#include "../pattern/pattern_test_meshes.h"
#include "mesh/triangle_mesh.h"

namespace castforge::test {

/// An open tube of radius r along z from 0 to length, `around` x `along` quads (outward normals).
inline mesh::TriangleMesh openTube(double radius, double length, int around, int along) {
  mesh::TriangleMesh m;
  for (int j = 0; j <= along; ++j)
    for (int i = 0; i < around; ++i) {
      const double a = 2 * std::numbers::pi * i / around;
      m.positions.emplace_back(radius * std::cos(a), radius * std::sin(a), length * j / along);
    }
  for (int j = 0; j < along; ++j)
    for (int i = 0; i < around; ++i) {
      const uint32_t a = j * around + i, b = j * around + (i + 1) % around, c = a + around, d = b + around;
      m.triangles.push_back({a, b, d});
      m.triangles.push_back({a, d, c});
    }
  return m;
}

}  // namespace castforge::test
