#include "mesh/mesh_topology.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_sort.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <numeric>
#include <string>
#include <utility>

#include "core/error.h"
#include "mesh/detail/disjoint_sets.h"

namespace castforge::mesh {
namespace {

bool repeatsIndex(const std::array<uint32_t, 3>& t) { return t[0] == t[1] || t[1] == t[2] || t[0] == t[2]; }

Eigen::Vector3d crossOf(const TriangleMesh& mesh, std::size_t f) {
  const auto& t = mesh.triangles[f];
  const Eigen::Vector3d& p0 = mesh.positions[t[0]];
  return (mesh.positions[t[1]] - p0).cross(mesh.positions[t[2]] - p0);
}

void checkIndices(const TriangleMesh& mesh) {
  const std::size_t V = mesh.vertexCount();
  CASTFORGE_ASSERT(V < kInvalid && mesh.faceCount() < kInvalid / 3,
                   "mesh too large for uint32_t adjacency: " + std::to_string(V) + " vertices, " +
                       std::to_string(mesh.faceCount()) + " faces");
  for (std::size_t f = 0; f < mesh.faceCount(); ++f)
    for (uint32_t v : mesh.triangles[f])
      CASTFORGE_ASSERT(v < V, "face " + std::to_string(f) + " uses vertex " + std::to_string(v) + " of " +
                                  std::to_string(V));
}

using detail::DisjointSets;

}  // namespace

MeshTopology buildTopology(const TriangleMesh& mesh) {
  checkIndices(mesh);
  const std::size_t V = mesh.vertexCount(), F = mesh.faceCount();
  MeshTopology topo;

  // Half-edges keyed by their undirected edge. The half-edge id makes every entry unique, so the
  // parallel sort has a total order and its result does not depend on scheduling.
  std::vector<std::pair<uint64_t, uint32_t>> half_edges;
  half_edges.reserve(3 * F);
  for (std::size_t f = 0; f < F; ++f) {
    const auto& t = mesh.triangles[f];
    // A face that repeats an index has no surface; letting it join edges would make it a neighbor
    // of itself or fake a manifold edge.
    if (repeatsIndex(t)) continue;
    for (int i = 0; i < 3; ++i) {
      const uint64_t a = t[i], b = t[(i + 1) % 3];
      half_edges.emplace_back(std::min(a, b) << 32 | std::max(a, b), static_cast<uint32_t>(3 * f + i));
    }
  }
  tbb::parallel_sort(half_edges.begin(), half_edges.end());

  topo.face_neighbors.assign(3 * F, kInvalid);
  topo.face_edges.assign(3 * F, kInvalid);
  topo.edge_face_offsets.push_back(0);
  topo.edge_faces.reserve(half_edges.size());
  for (std::size_t begin = 0; begin < half_edges.size();) {
    std::size_t end = begin + 1;
    while (end < half_edges.size() && half_edges[end].first == half_edges[begin].first) ++end;
    const auto e = static_cast<uint32_t>(topo.edges.size() / 2);
    const uint64_t key = half_edges[begin].first;
    topo.edges.push_back(static_cast<uint32_t>(key >> 32));
    topo.edges.push_back(static_cast<uint32_t>(key & 0xFFFFFFFFu));
    for (std::size_t k = begin; k < end; ++k) {
      topo.face_edges[half_edges[k].second] = e;
      topo.edge_faces.push_back(half_edges[k].second / 3);
    }
    topo.edge_face_offsets.push_back(static_cast<uint32_t>(topo.edge_faces.size()));
    const std::size_t n = end - begin;
    if (n == 1) {
      const uint32_t he = half_edges[begin].second;
      const auto& t = mesh.triangles[he / 3];
      topo.boundary_edges.push_back(t[he % 3]);
      topo.boundary_edges.push_back(t[(he % 3 + 1) % 3]);
    } else if (n == 2) {
      const uint32_t h0 = half_edges[begin].second, h1 = half_edges[begin + 1].second;
      topo.face_neighbors[h0] = h1 / 3;
      topo.face_neighbors[h1] = h0 / 3;
    } else {
      topo.non_manifold_edges.push_back(static_cast<uint32_t>(key >> 32));
      topo.non_manifold_edges.push_back(static_cast<uint32_t>(key & 0xFFFFFFFFu));
    }
    begin = end;
  }

  // Vertex -> faces by counting sort in face order, so each list comes out ascending.
  topo.vertex_face_offsets.assign(V + 1, 0);
  auto forDistinctCorners = [&](std::size_t f, auto&& visit) {
    const auto& t = mesh.triangles[f];
    visit(t[0]);
    if (t[1] != t[0]) visit(t[1]);
    if (t[2] != t[0] && t[2] != t[1]) visit(t[2]);
  };
  for (std::size_t f = 0; f < F; ++f) forDistinctCorners(f, [&](uint32_t v) { ++topo.vertex_face_offsets[v + 1]; });
  std::partial_sum(topo.vertex_face_offsets.begin(), topo.vertex_face_offsets.end(), topo.vertex_face_offsets.begin());
  topo.vertex_faces.resize(topo.vertex_face_offsets.back());
  {
    std::vector<uint32_t> cursor(topo.vertex_face_offsets.begin(), topo.vertex_face_offsets.end() - 1);
    for (std::size_t f = 0; f < F; ++f)
      forDistinctCorners(f, [&](uint32_t v) { topo.vertex_faces[cursor[v]++] = static_cast<uint32_t>(f); });
  }

  // Vertex -> vertices. Edges are sorted by (a, b), a < b, so filling in edge order gives each
  // vertex first its smaller neighbors ascending, then its larger ones ascending: already sorted.
  const std::size_t E = topo.edgeCount();
  topo.vertex_vertex_offsets.assign(V + 1, 0);
  for (std::size_t e = 0; e < E; ++e) {
    ++topo.vertex_vertex_offsets[topo.edges[2 * e] + 1];
    ++topo.vertex_vertex_offsets[topo.edges[2 * e + 1] + 1];
  }
  std::partial_sum(topo.vertex_vertex_offsets.begin(), topo.vertex_vertex_offsets.end(),
                   topo.vertex_vertex_offsets.begin());
  topo.vertex_neighbors.resize(topo.vertex_vertex_offsets.back());
  {
    std::vector<uint32_t> cursor(topo.vertex_vertex_offsets.begin(), topo.vertex_vertex_offsets.end() - 1);
    for (std::size_t e = 0; e < E; ++e) {
      const uint32_t a = topo.edges[2 * e], b = topo.edges[2 * e + 1];
      topo.vertex_neighbors[cursor[a]++] = b;
      topo.vertex_neighbors[cursor[b]++] = a;
    }
  }

  topo.face_areas.resize(F);
  topo.face_normals.resize(3 * F);
  topo.face_centroids.resize(3 * F);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, F, 4096), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t f = r.begin(); f != r.end(); ++f) {
      const auto& t = mesh.triangles[f];
      const Eigen::Vector3d c = crossOf(mesh, f);
      const double len = c.norm();
      const Eigen::Vector3d n = len > 0 ? Eigen::Vector3d(c / len) : Eigen::Vector3d::Zero();
      const Eigen::Vector3d centroid =
          (mesh.positions[t[0]] + mesh.positions[t[1]] + mesh.positions[t[2]]) / 3.0;
      topo.face_areas[f] = static_cast<float>(0.5 * len);
      for (int k = 0; k < 3; ++k) {
        topo.face_normals[3 * f + k] = static_cast<float>(n[k]);
        topo.face_centroids[3 * f + k] = static_cast<float>(centroid[k]);
      }
    }
  });

  topo.vertex_normals.assign(3 * V, 0.0f);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, V, 4096), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t v = r.begin(); v != r.end(); ++v) {
      // The unnormalized cross product is twice the area times the normal: area weighting for free.
      Eigen::Vector3d sum = Eigen::Vector3d::Zero();
      for (uint32_t k = topo.vertex_face_offsets[v]; k < topo.vertex_face_offsets[v + 1]; ++k)
        sum += crossOf(mesh, topo.vertex_faces[k]);
      const double len = sum.norm();
      if (len > 0)
        for (int k = 0; k < 3; ++k) topo.vertex_normals[3 * v + k] = static_cast<float>(sum[k] / len);
    }
  });
  return topo;
}

BoundingBox boundingBox(const TriangleMesh& mesh) {
  BoundingBox box;
  if (mesh.positions.empty()) return box;
  box.min = box.max = mesh.positions.front();
  for (const auto& p : mesh.positions) {
    box.min = box.min.cwiseMin(p);
    box.max = box.max.cwiseMax(p);
  }
  return box;
}

double faceArea(const TriangleMesh& mesh, std::size_t f) { return 0.5 * crossOf(mesh, f).norm(); }

Eigen::Vector3d faceNormal(const TriangleMesh& mesh, std::size_t f) {
  const Eigen::Vector3d c = crossOf(mesh, f);
  const double len = c.norm();
  return len > 0 ? Eigen::Vector3d(c / len) : Eigen::Vector3d::Zero();
}

double totalArea(const TriangleMesh& mesh) {
  // Neumaier summation: 10^5..10^6 small terms would otherwise lose several digits.
  double sum = 0, compensation = 0;
  for (std::size_t f = 0; f < mesh.faceCount(); ++f) {
    const double a = faceArea(mesh, f);
    const double t = sum + a;
    compensation += std::abs(sum) >= a ? (sum - t) + a : (a - t) + sum;
    sum = t;
  }
  return sum + compensation;
}

Eigen::Vector3d closestBarycentric(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                                   const Eigen::Vector3d& c) {
  using Vec3 = Eigen::Vector3d;
  const Vec3 ab = b - a, ac = c - a, ap = p - a;
  const double d1 = ab.dot(ap), d2 = ac.dot(ap);
  if (d1 <= 0 && d2 <= 0) return {1, 0, 0};
  const Vec3 bp = p - b;
  const double d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0 && d4 <= d3) return {0, 1, 0};
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) {
    const double v = d1 / (d1 - d3);
    return {1 - v, v, 0};
  }
  const Vec3 cp = p - c;
  const double d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0 && d5 <= d6) return {0, 0, 1};
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) {
    const double w = d2 / (d2 - d6);
    return {1 - w, 0, w};
  }
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) {
    const double w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
    return {0, 1 - w, w};
  }
  const double denom = 1 / (va + vb + vc);
  const double v = vb * denom, w = vc * denom;
  return {1 - v - w, v, w};
}

bool isDegenerateFace(const TriangleMesh& mesh, std::size_t f) {
  const auto& t = mesh.triangles[f];
  if (repeatsIndex(t)) return true;
  const Eigen::Vector3d& p0 = mesh.positions[t[0]];
  const Eigen::Vector3d& p1 = mesh.positions[t[1]];
  const Eigen::Vector3d& p2 = mesh.positions[t[2]];
  const double longest2 = std::max({(p1 - p0).squaredNorm(), (p2 - p1).squaredNorm(), (p0 - p2).squaredNorm()});
  return (p1 - p0).cross(p2 - p0).norm() <= 1e-12 * longest2;
}

uint32_t Components::largest() const {
  CASTFORGE_ASSERT(!areas.empty(), "largest() of an empty component set");
  return static_cast<uint32_t>(std::max_element(areas.begin(), areas.end()) - areas.begin());
}

Components connectedComponents(const TriangleMesh& mesh) {
  checkIndices(mesh);
  DisjointSets sets(mesh.vertexCount());
  for (const auto& t : mesh.triangles) {
    sets.unite(t[0], t[1]);
    sets.unite(t[1], t[2]);
  }
  Components c;
  c.face_component.resize(mesh.faceCount());
  std::vector<uint32_t> id_of_root(mesh.vertexCount(), kInvalid);
  for (std::size_t f = 0; f < mesh.faceCount(); ++f) {
    uint32_t& id = id_of_root[sets.find(mesh.triangles[f][0])];
    if (id == kInvalid) {
      id = static_cast<uint32_t>(c.face_counts.size());
      c.face_counts.push_back(0);
      c.areas.push_back(0);
    }
    c.face_component[f] = id;
    ++c.face_counts[id];
    c.areas[id] += faceArea(mesh, f);
  }
  return c;
}

}  // namespace castforge::mesh
