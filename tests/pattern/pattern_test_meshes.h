#pragma once
// Small analytic meshes and mesh checks shared by the pattern tests.

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cstdint>
#include <map>
#include <utility>
#include <vector>

#include "mesh/triangle_mesh.h"

namespace castforge::test {

/// A square [0, size]^2 in z = 0 meshed with n x n quads split along alternating diagonals.
inline mesh::TriangleMesh square(double size, int n) {
  mesh::TriangleMesh m;
  for (int j = 0; j <= n; ++j)
    for (int i = 0; i <= n; ++i) m.positions.emplace_back(size * i / n, size * j / n, 0.0);
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      uint32_t a = j * (n + 1) + i, b = a + 1, c = a + n + 1, d = c + 1;
      if ((i + j) % 2) {
        m.triangles.push_back({a, b, d});
        m.triangles.push_back({a, d, c});
      } else {
        m.triangles.push_back({a, b, c});
        m.triangles.push_back({b, d, c});
      }
    }
  return m;
}

inline Eigen::Vector3d faceCentroid(const mesh::TriangleMesh& m, std::size_t f) {
  const auto& t = m.triangles[f];
  return (m.positions[t[0]] + m.positions[t[1]] + m.positions[t[2]]) / 3.0;
}

inline double meshArea(const mesh::TriangleMesh& m) {
  double a = 0;
  for (const auto& t : m.triangles) a += 0.5 * (m.positions[t[1]] - m.positions[t[0]]).cross(m.positions[t[2]] - m.positions[t[0]]).norm();
  return a;
}

/// Directed-edge census: how many undirected edges have one face (boundary), two faces traversing them
/// in opposite directions (manifold, consistently oriented), or anything else (bad).
struct EdgeCensus {
  std::size_t boundary = 0, interior = 0, bad = 0;
};
inline EdgeCensus edgeCensus(const mesh::TriangleMesh& m) {
  std::map<std::pair<uint32_t, uint32_t>, std::array<int, 2>> edges;  // (lo, hi) -> uses lo->hi, hi->lo
  for (const auto& t : m.triangles)
    for (int k = 0; k < 3; ++k) {
      const uint32_t a = t[k], b = t[(k + 1) % 3];
      ++edges[{std::min(a, b), std::max(a, b)}][a < b ? 0 : 1];
    }
  EdgeCensus c;
  for (const auto& [e, uses] : edges) {
    if (uses[0] + uses[1] == 1) ++c.boundary;
    else if (uses[0] == 1 && uses[1] == 1) ++c.interior;
    else ++c.bad;
  }
  return c;
}

/// Pairs of distinct vertices closer than `tolerance` (a welded mesh has none).
inline std::size_t coincidentVertexPairs(const mesh::TriangleMesh& m, double tolerance) {
  std::vector<uint32_t> order(m.vertexCount());
  for (uint32_t v = 0; v < order.size(); ++v) order[v] = v;
  std::sort(order.begin(), order.end(), [&](uint32_t a, uint32_t b) { return m.positions[a].x() < m.positions[b].x(); });
  std::size_t pairs = 0;
  for (std::size_t i = 0; i < order.size(); ++i)
    for (std::size_t j = i + 1; j < order.size() && m.positions[order[j]].x() - m.positions[order[i]].x() < tolerance; ++j)
      pairs += (m.positions[order[j]] - m.positions[order[i]]).norm() < tolerance;
  return pairs;
}

}  // namespace castforge::test
