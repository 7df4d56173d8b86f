#include "pattern/band_surface.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <unordered_map>

#include "core/error.h"
#include "core/text.h"
#include "mesh/mesh_repair.h"
#include "mesh/mesh_topology.h"

namespace castforge::pattern {

std::vector<float> cellBoundaryDistance(GeodesicVoronoiSolver& solver, const mesh::TriangleMesh& mesh,
                                        const std::vector<uint32_t>& face_cell) {
  const std::size_t V = mesh.vertexCount(), F = mesh.faceCount();
  if (face_cell.size() != F)
    throw InputError("cell boundary distance: " + std::to_string(face_cell.size()) + " cell ids for " + std::to_string(F) + " faces");
  const mesh::MeshTopology topo = mesh::buildTopology(mesh);
  std::vector<float> distance(V, std::numeric_limits<float>::infinity());
  std::vector<uint32_t> label(V, kNoLabel);
  bool any = false;
  for (std::size_t e = 0; e < topo.edgeCount(); ++e) {
    const uint32_t begin = topo.edge_face_offsets[e], end = topo.edge_face_offsets[e + 1];
    bool cut = end - begin < 2;  // the surface's own boundary
    for (uint32_t k = begin + 1; k < end && !cut; ++k) cut = face_cell[topo.edge_faces[k]] != face_cell[topo.edge_faces[begin]];
    if (!cut) continue;
    for (int i = 0; i < 2; ++i) {
      distance[topo.edges[2 * e + i]] = 0.0f;
      label[topo.edges[2 * e + i]] = 0;
    }
    any = true;
  }
  if (!any) return distance;  // one cell on a closed surface: no boundary anywhere
  return solver.solveFromValues(distance, label).distance;
}

namespace {

// A vertex of the band surface: source vertex a, or the point a + t (b - a) on edge (a, b).
struct Source {
  uint32_t a, b;
  double t;
};

}  // namespace

mesh::TriangleMesh cutBandSurface(const mesh::TriangleMesh& mesh, const std::vector<uint32_t>& face_cell,
                                  const std::vector<float>& vertex_distance, double r) {
  mesh::requireValidMesh(mesh, "band surface");
  const std::size_t V = mesh.vertexCount(), F = mesh.faceCount();
  if (face_cell.size() != F)
    throw InputError("band surface: " + std::to_string(face_cell.size()) + " cell ids for " + std::to_string(F) + " faces");
  if (vertex_distance.size() != V)
    throw InputError("band surface: " + std::to_string(vertex_distance.size()) + " distances for " + std::to_string(V) + " vertices");
  if (!(r > 0) || !std::isfinite(r)) throw InputError("band surface: r = " + formatNumber(r) + " mm: must be positive");
  // Distances within 1e-6 r of the iso-value are snapped onto it: such a corner is "on" the cut and
  // counts as outside; every crossing ending there is that corner itself.
  std::vector<double> d(V);
  for (std::size_t v = 0; v < V; ++v) {
    const double x = vertex_distance[v];
    if (std::isnan(x) || x < 0)
      throw InputError("band surface: distance[" + std::to_string(v) + "] = " + formatNumber(x) + " mm (expected >= 0)");
    d[v] = std::abs(x - r) <= 1e-6 * r ? r : x;
  }

  mesh::TriangleMesh out;
  std::vector<Source> sources;
  std::vector<uint32_t> source_face;
  std::vector<uint32_t> kept(V, mesh::kInvalid);  // source vertex -> band vertex
  std::unordered_map<uint64_t, uint32_t> crossings;  // edge (a < b) or on-cut vertex (v, v) -> band vertex
  auto inside = [&](uint32_t v) { return d[v] < r; };
  auto keep = [&](uint32_t v) {
    if (kept[v] == mesh::kInvalid) {
      kept[v] = uint32_t(sources.size());
      sources.push_back({v, v, 0.0});
      out.positions.push_back(mesh.positions[v]);
    }
    return kept[v];
  };
  // The crossing on edge (a inside, b not).
  auto cross = [&](uint32_t a, uint32_t b) {
    const bool on = d[b] == r;
    const uint64_t key = on ? (uint64_t(b) << 32 | b) : (uint64_t(std::min(a, b)) << 32 | std::max(a, b));
    auto [it, inserted] = crossings.try_emplace(key, uint32_t(sources.size()));
    if (inserted) {
      const double t = on ? 1.0 : (std::isfinite(d[b]) ? std::clamp((r - d[a]) / (d[b] - d[a]), 0.0, 1.0) : 0.5);
      sources.push_back(on ? Source{b, b, 0.0} : Source{a, b, t});
      out.positions.push_back(on ? mesh.positions[b] : Eigen::Vector3d(mesh.positions[a] + t * (mesh.positions[b] - mesh.positions[a])));
    }
    return it->second;
  };
  auto emit = [&](uint32_t a, uint32_t b, uint32_t c, uint32_t f) {
    out.triangles.push_back({a, b, c});
    source_face.push_back(f);
  };

  for (uint32_t f = 0; f < F; ++f) {
    const auto& t = mesh.triangles[f];
    if (t[0] == t[1] || t[1] == t[2] || t[2] == t[0]) continue;  // no surface
    const int count = int(inside(t[0])) + int(inside(t[1])) + int(inside(t[2]));
    if (count == 0) continue;
    if (count == 3) {
      emit(keep(t[0]), keep(t[1]), keep(t[2]), f);
      continue;
    }
    // Rotate (keeping the orientation) so that corner 0 is the odd one out: the only inside corner
    // (count 1) or the only outside one (count 2).
    int k = 0;
    while (inside(t[k]) != (count == 1)) ++k;
    const uint32_t i = t[k], j = t[(k + 1) % 3], l = t[(k + 2) % 3];
    if (count == 1) {
      const uint32_t I = keep(i), Xij = cross(i, j), Xil = cross(i, l);
      emit(I, Xij, Xil, f);
      continue;
    }
    // i outside, j and l inside: the quad j, l, X_li, X_ij.
    const uint32_t J = keep(j), L = keep(l), Xli = cross(l, i), Xij = cross(j, i);
    if (Xli == Xij) {  // i is on the cut: the whole triangle
      emit(Xij, J, L, f);
      continue;
    }
    // Split along the shorter diagonal.
    if ((out.positions[J] - out.positions[Xli]).squaredNorm() <= (out.positions[L] - out.positions[Xij]).squaredNorm()) {
      emit(J, L, Xli, f);
      emit(J, Xli, Xij, f);
    } else {
      emit(J, L, Xij, f);
      emit(L, Xli, Xij, f);
    }
  }

  for (const auto& [name, values] : mesh.vertex_properties) {
    auto& o = out.vertex_properties[name];
    o.resize(sources.size());
    for (std::size_t v = 0; v < sources.size(); ++v) {
      const Source& s = sources[v];
      o[v] = s.a == s.b ? values[s.a] : values[s.a] + s.t * (values[s.b] - values[s.a]);
    }
  }
  auto& dist = out.vertex_properties["distance"];
  dist.resize(sources.size());
  for (std::size_t v = 0; v < sources.size(); ++v) dist[v] = sources[v].a == sources[v].b ? d[sources[v].a] : r;
  for (const auto& [name, values] : mesh.face_properties) {
    auto& o = out.face_properties[name];
    o.resize(source_face.size());
    for (std::size_t f = 0; f < source_face.size(); ++f) o[f] = values[source_face[f]];
  }
  auto& cell = out.face_properties["cell"];
  cell.resize(source_face.size());
  for (std::size_t f = 0; f < source_face.size(); ++f) cell[f] = face_cell[source_face[f]];
  return out;
}

}  // namespace castforge::pattern
