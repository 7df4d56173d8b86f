#include "solid/detail/solid_level_set.h"

#include <openvdb/tools/VolumeToMesh.h>

#include <Eigen/Geometry>  // cross
#include <cmath>
#include <vector>

#include "mesh/mesh_repair.h"

namespace castforge::solid::detail {

using Vec3 = Eigen::Vector3d;

mesh::TriangleMesh polygonizeLevelSet(const openvdb::FloatGrid& grid, bool relax_disoriented) {
  std::vector<openvdb::Vec3s> points;
  std::vector<openvdb::Vec3I> triangles;
  std::vector<openvdb::Vec4I> quads;
  openvdb::tools::volumeToMesh(grid, points, triangles, quads, 0.0, 0.0, relax_disoriented);
  mesh::TriangleMesh m;
  m.positions.reserve(points.size());
  for (const auto& p : points) m.positions.emplace_back(p.x(), p.y(), p.z());
  m.triangles.reserve(triangles.size() + 2 * quads.size());
  for (const auto& t : triangles) m.triangles.push_back({t[0], t[1], t[2]});
  for (const auto& q : quads) {
    const double d02 = (m.positions[q[0]] - m.positions[q[2]]).squaredNorm();
    const double d13 = (m.positions[q[1]] - m.positions[q[3]]).squaredNorm();
    if (d02 <= d13) {
      m.triangles.push_back({q[0], q[1], q[2]});
      m.triangles.push_back({q[0], q[2], q[3]});
    } else {
      m.triangles.push_back({q[0], q[1], q[3]});
      m.triangles.push_back({q[1], q[2], q[3]});
    }
  }
  if (signedVolume(m) < 0)
    for (auto& t : m.triangles) std::swap(t[1], t[2]);
  return m;
}

double signedVolume(const mesh::TriangleMesh& m) {
  if (m.positions.empty()) return 0;
  const Vec3 o = m.positions.front();
  double sum = 0, carry = 0;  // Kahan: ~10^6 terms of both signs
  for (const auto& tri : m.triangles) {
    const Vec3 a = m.positions[tri[0]] - o, b = m.positions[tri[1]] - o, c = m.positions[tri[2]] - o;
    const double term = a.dot(b.cross(c)) / 6 - carry;
    const double next = sum + term;
    carry = (next - sum) - term;
    sum = next;
  }
  return sum;
}


std::pair<std::size_t, double> dropSmallPieces(mesh::TriangleMesh& m, double min_volume) {
  std::vector<uint32_t> parent(m.vertexCount());
  for (uint32_t v = 0; v < parent.size(); ++v) parent[v] = v;
  auto find = [&](uint32_t v) {
    while (parent[v] != v) v = parent[v] = parent[parent[v]];
    return v;
  };
  for (const auto& t : m.triangles) {
    parent[find(t[1])] = find(t[0]);
    parent[find(t[2])] = find(t[0]);
  }
  std::vector<double> volume(m.vertexCount(), 0.0);
  for (const auto& t : m.triangles) {
    const Vec3& a = m.positions[t[0]];
    const Vec3 ab = m.positions[t[1]] - a, ac = m.positions[t[2]] - a;
    volume[find(t[0])] += (a - m.positions.front()).dot(ab.cross(ac)) / 6;
  }
  std::size_t removed = 0;
  double removed_volume = 0;
  std::vector<char> keep_root(m.vertexCount(), 1);
  for (uint32_t v = 0; v < parent.size(); ++v)
    if (parent[v] == v && std::abs(volume[v]) < min_volume) keep_root[v] = 0;
  std::vector<char> keep(m.faceCount(), 1);
  std::vector<char> counted(m.vertexCount(), 0);
  for (std::size_t f = 0; f < m.faceCount(); ++f) {
    const uint32_t r = find(m.triangles[f][0]);
    if (keep_root[r]) continue;
    keep[f] = 0;
    if (!counted[r]) counted[r] = 1, ++removed, removed_volume += std::abs(volume[r]);
  }
  if (removed == 0) return {0, 0.0};
  mesh::keepFaces(m, keep);
  mesh::removeUnusedVertices(m);
  return {removed, removed_volume};
}

}  // namespace castforge::solid::detail
