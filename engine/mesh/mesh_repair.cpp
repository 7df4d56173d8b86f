#include "mesh/mesh_repair.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <atomic>
#include <bit>
#include <cmath>
#include <iterator>
#include <numeric>
#include <sstream>
#include <unordered_map>

#include "core/error.h"
#include "mesh/detail/disjoint_sets.h"
#include "mesh/cgal_bridge.h"
#include "mesh/mesh_topology.h"

namespace castforge::mesh {
namespace {

std::string counted(std::size_t n, const std::string& singular, const std::string& plural) {
  return std::to_string(n) + " " + (n == 1 ? singular : plural);
}

bool repeatsIndex(const std::array<uint32_t, 3>& t) { return t[0] == t[1] || t[1] == t[2] || t[0] == t[2]; }

// Exact-coordinate key; +0.0 and -0.0 are the same point, so both normalize to +0.0.
struct PointKey {
  std::array<double, 3> c;
  bool operator==(const PointKey& o) const { return c == o.c; }
};
struct PointKeyHash {
  std::size_t operator()(const PointKey& k) const {
    uint64_t h = 0x9E3779B97F4A7C15ull;
    for (double x : k.c) {
      h ^= std::bit_cast<uint64_t>(x) + 0x9E3779B97F4A7C15ull + (h << 6) + (h >> 2);
    }
    return static_cast<std::size_t>(h);
  }
};

// CGAL's merge_duplicate_points_in_polygon_soup merges the same way (exact equality, first
// occurrence keeps its index order) but does not return the old -> new map that properties need.
std::size_t mergeDuplicateVertices(TriangleMesh& mesh) {
  const std::size_t V = mesh.vertexCount();
  std::unordered_map<PointKey, uint32_t, PointKeyHash> first;
  first.reserve(V);
  std::vector<uint32_t> remap(V);
  std::vector<uint32_t> kept;
  kept.reserve(V);
  for (std::size_t v = 0; v < V; ++v) {
    const Eigen::Vector3d& p = mesh.positions[v];
    const PointKey key{{p.x() + 0.0, p.y() + 0.0, p.z() + 0.0}};
    auto [it, inserted] = first.try_emplace(key, static_cast<uint32_t>(kept.size()));
    if (inserted) kept.push_back(static_cast<uint32_t>(v));
    remap[v] = it->second;
  }
  const std::size_t merged = V - kept.size();
  if (merged == 0) return 0;
  std::vector<Eigen::Vector3d> positions(kept.size());
  for (std::size_t i = 0; i < kept.size(); ++i) positions[i] = mesh.positions[kept[i]];
  mesh.positions = std::move(positions);
  for (auto& [name, values] : mesh.vertex_properties) {
    std::vector<double> compact(kept.size());
    for (std::size_t i = 0; i < kept.size(); ++i) compact[i] = values[kept[i]];
    values = std::move(compact);
  }
  for (auto& t : mesh.triangles)
    for (auto& v : t) v = remap[v];
  return merged;
}

// Marks each face whose vertex set equals that of an earlier face.
std::vector<char> duplicateFaceMask(const TriangleMesh& mesh) {
  const std::size_t F = mesh.faceCount();
  std::vector<std::pair<std::array<uint32_t, 3>, uint32_t>> keys(F);
  for (std::size_t f = 0; f < F; ++f) {
    auto t = mesh.triangles[f];
    std::sort(t.begin(), t.end());
    keys[f] = {t, static_cast<uint32_t>(f)};
  }
  std::sort(keys.begin(), keys.end());
  std::vector<char> duplicate(F, 0);
  for (std::size_t k = 1; k < F; ++k)
    if (keys[k].first == keys[k - 1].first) duplicate[keys[k].second] = 1;
  return duplicate;
}

std::vector<char> degenerateFaceMask(const TriangleMesh& mesh) {
  std::vector<char> degenerate(mesh.faceCount());
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, mesh.faceCount(), 8192),
                    [&](const tbb::blocked_range<std::size_t>& r) {
                      for (std::size_t f = r.begin(); f != r.end(); ++f) degenerate[f] = isDegenerateFace(mesh, f);
                    });
  return degenerate;
}

using detail::DisjointSets;

// Half-edges of `triangles` grouped by undirected edge: runs of equal key in the sorted array.
struct HalfEdge {
  uint64_t key;
  uint32_t face;
  bool forward;  // traversed from the smaller to the larger vertex index
  bool operator<(const HalfEdge& o) const { return key != o.key ? key < o.key : face < o.face; }
};
std::vector<HalfEdge> sortedHalfEdges(const std::vector<std::array<uint32_t, 3>>& triangles) {
  std::vector<HalfEdge> h;
  h.reserve(3 * triangles.size());
  for (std::size_t f = 0; f < triangles.size(); ++f)
    for (int i = 0; i < 3; ++i) {
      const uint64_t a = triangles[f][i], b = triangles[f][(i + 1) % 3];
      if (a == b) continue;
      h.push_back({std::min(a, b) << 32 | std::max(a, b), static_cast<uint32_t>(f), a < b});
    }
  std::sort(h.begin(), h.end());
  return h;
}

// Orientation: CGAL makes neighbors agree, then each consistently oriented patch is turned as a whole
// (which CGAL cannot decide: it keeps whatever its seed face had): closed patches outward, open
// patches to the side that changes fewer faces, so one bad face in a good mesh is the one flipped.
void orient(TriangleMesh& mesh, RepairReport& report) {
  std::vector<uint32_t> faces;  // faces handed to CGAL: those with three distinct vertices
  std::vector<std::array<uint32_t, 3>> soup;
  for (std::size_t f = 0; f < mesh.faceCount(); ++f)
    if (!repeatsIndex(mesh.triangles[f])) {
      faces.push_back(static_cast<uint32_t>(f));
      soup.push_back(mesh.triangles[f]);
    }
  if (soup.empty()) return;
  const std::vector<std::array<uint32_t, 3>> input = soup;
  const std::size_t V0 = mesh.vertexCount();
  const auto copies = detail::cgalOrientSoup(mesh.positions, soup);
  report.vertices_duplicated = copies.size();

  std::vector<uint32_t> origin(mesh.vertexCount());
  std::iota(origin.begin(), origin.begin() + V0, 0u);
  for (const auto& [original, copy] : copies) {
    CASTFORGE_ASSERT(copy < origin.size() && original < copy, "orient_polygon_soup appended an unexpected copy");
    origin[copy] = origin[original];
  }
  for (auto& [name, values] : mesh.vertex_properties) {
    values.resize(mesh.vertexCount());
    for (const auto& [original, copy] : copies) values[copy] = values[original];
  }

  // Whether CGAL reversed face k relative to the input: find the input's first corner and check that
  // its successor is the input's second corner.
  const std::size_t n = soup.size();
  std::vector<char> reversed(n);
  for (std::size_t k = 0; k < n; ++k) {
    const auto& t = soup[k];
    int i = 0;
    while (i < 3 && origin[t[i]] != input[k][0]) ++i;
    CASTFORGE_ASSERT(i < 3, "orient_polygon_soup changed a face's vertices");
    reversed[k] = origin[t[(i + 1) % 3]] != input[k][1];
  }

  // Patches: faces joined across edges with exactly two faces traversing them in opposite directions.
  const auto half_edges = sortedHalfEdges(soup);
  DisjointSets patches(n);
  std::vector<char> open_face(n, 0);
  for (std::size_t b = 0; b < half_edges.size();) {
    std::size_t e = b + 1;
    while (e < half_edges.size() && half_edges[e].key == half_edges[b].key) ++e;
    if (e - b == 2 && half_edges[b].forward != half_edges[b + 1].forward) {
      patches.unite(half_edges[b].face, half_edges[b + 1].face);
    } else {
      for (std::size_t k = b; k < e; ++k) open_face[half_edges[k].face] = 1;
    }
    b = e;
  }
  std::vector<double> volume(n, 0.0);
  std::vector<std::size_t> size(n, 0), flipped(n, 0);
  std::vector<char> closed(n, 1);
  for (std::size_t k = 0; k < n; ++k) {
    const uint32_t root = patches.find(static_cast<uint32_t>(k));
    const auto& t = soup[k];
    volume[root] += mesh.positions[t[0]].dot(mesh.positions[t[1]].cross(mesh.positions[t[2]])) / 6.0;
    ++size[root];
    flipped[root] += reversed[k];
    if (open_face[k]) closed[root] = 0;
  }
  std::vector<char> turn(n, 0);
  for (std::size_t r = 0; r < n; ++r) {
    if (size[r] == 0) continue;
    if (closed[r] && volume[r] != 0)
      turn[r] = volume[r] < 0;
    else
      turn[r] = 2 * flipped[r] > size[r];
  }

  // Write back in the input's corner order (reversed as (v0, v2, v1)), so unchanged faces stay
  // bit-identical and a flipped face keeps its first corner.
  for (std::size_t k = 0; k < n; ++k) {
    const bool flip = reversed[k] != turn[patches.find(static_cast<uint32_t>(k))];
    std::array<uint32_t, 3> corner{};
    for (int j = 0; j < 3; ++j)
      for (uint32_t v : soup[k])
        if (origin[v] == input[k][j]) corner[j] = v;
    mesh.triangles[faces[k]] = flip ? std::array<uint32_t, 3>{corner[0], corner[2], corner[1]} : corner;
    report.faces_flipped += flip;
  }
}

// Boundary loops from directed boundary edges. Each step prefers the edge leaving the current vertex
// in face direction, so two loops pinched at one vertex are still told apart on an oriented mesh.
std::vector<BoundaryLoop> traceBoundaryLoops(const TriangleMesh& mesh, const std::vector<uint32_t>& boundary) {
  const std::size_t B = boundary.size() / 2;
  std::vector<BoundaryLoop> loops;
  if (B == 0) return loops;
  // CSR: boundary edges at each vertex.
  std::unordered_map<uint32_t, std::vector<uint32_t>> at;
  at.reserve(2 * B);
  for (uint32_t e = 0; e < B; ++e) {
    at[boundary[2 * e]].push_back(e);
    at[boundary[2 * e + 1]].push_back(e);
  }
  std::vector<char> used(B, 0);
  auto length = [&](uint32_t a, uint32_t b) { return (mesh.positions[a] - mesh.positions[b]).norm(); };
  for (uint32_t e0 = 0; e0 < B; ++e0) {
    if (used[e0]) continue;
    used[e0] = 1;
    BoundaryLoop loop;
    const uint32_t start = boundary[2 * e0];
    uint32_t current = boundary[2 * e0 + 1];
    loop.vertices.push_back(start);
    loop.length += length(start, current);
    while (current != start) {
      loop.vertices.push_back(current);
      uint32_t next_edge = kInvalid;
      for (uint32_t e : at[current]) {
        if (used[e]) continue;
        if (boundary[2 * e] == current) {
          next_edge = e;
          break;
        }
        if (next_edge == kInvalid) next_edge = e;
      }
      if (next_edge == kInvalid) break;  // an open chain (only on broken input); reported as a loop
      used[next_edge] = 1;
      const uint32_t next =
          boundary[2 * next_edge] == current ? boundary[2 * next_edge + 1] : boundary[2 * next_edge];
      loop.length += length(current, next);
      current = next;
    }
    loops.push_back(std::move(loop));
  }
  return loops;
}

// A vertex is manifold when the faces around it form one fan: connected through edges at the vertex.
std::vector<uint32_t> nonManifoldVertices(const TriangleMesh& mesh, const MeshTopology& topo) {
  const std::size_t V = mesh.vertexCount();
  std::vector<char> bad(V, 0);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, V, 2048), [&](const tbb::blocked_range<std::size_t>& r) {
    std::vector<std::pair<uint32_t, uint32_t>> spokes;  // (other vertex, local face)
    std::vector<uint32_t> parent;
    for (std::size_t v = r.begin(); v != r.end(); ++v) {
      spokes.clear();
      uint32_t local = 0;
      for (uint32_t k = topo.vertex_face_offsets[v]; k < topo.vertex_face_offsets[v + 1]; ++k) {
        const auto& t = mesh.triangles[topo.vertex_faces[k]];
        if (repeatsIndex(t)) continue;
        for (uint32_t w : t)
          if (w != v) spokes.emplace_back(w, local);
        ++local;
      }
      if (local < 2) continue;
      parent.resize(local);
      std::iota(parent.begin(), parent.end(), 0u);
      auto find = [&](uint32_t x) {
        while (parent[x] != x) x = parent[x] = parent[parent[x]];
        return x;
      };
      std::sort(spokes.begin(), spokes.end());
      uint32_t fans = local;
      for (std::size_t i = 1; i < spokes.size(); ++i) {
        if (spokes[i].first != spokes[i - 1].first) continue;
        const uint32_t a = find(spokes[i].second), b = find(spokes[i - 1].second);
        if (a != b) {
          parent[std::max(a, b)] = std::min(a, b);
          --fans;
        }
      }
      bad[v] = fans > 1;
    }
  });
  std::vector<uint32_t> ids;
  for (std::size_t v = 0; v < V; ++v)
    if (bad[v]) ids.push_back(static_cast<uint32_t>(v));
  return ids;
}

std::string formatMm(double x) {
  std::ostringstream s;
  s.precision(x >= 100 ? 4 : 3);
  s << x;
  return s.str();
}

}  // namespace

bool RepairReport::changedAnything() const {
  return merged_vertices || degenerate_faces_removed || duplicate_faces_removed || faces_flipped ||
         vertices_duplicated || components_removed || unused_vertices_removed;
}

std::vector<std::string> RepairReport::messages() const {
  std::vector<std::string> m;
  if (merged_vertices) m.push_back("merged " + counted(merged_vertices, "duplicate vertex", "duplicate vertices"));
  if (degenerate_faces_removed)
    m.push_back("removed " + counted(degenerate_faces_removed, "degenerate face", "degenerate faces") +
                " (zero area)");
  if (duplicate_faces_removed)
    m.push_back("removed " + counted(duplicate_faces_removed, "duplicate face", "duplicate faces"));
  if (faces_flipped)
    m.push_back("flipped " + counted(faces_flipped, "face", "faces") + " to make the orientation consistent");
  if (vertices_duplicated)
    m.push_back("split " + counted(vertices_duplicated, "non-manifold vertex", "non-manifold vertices") +
                " to orient the surface");
  if (components_removed)
    m.push_back("removed " + counted(components_removed, "smaller component", "smaller components") + " (" +
                counted(component_faces_removed, "face", "faces") + ")");
  if (unused_vertices_removed)
    m.push_back("removed " + counted(unused_vertices_removed, "unused vertex", "unused vertices"));
  return m;
}

void requireValidMesh(const TriangleMesh& mesh, const std::string& context) {
  const std::size_t V = mesh.vertexCount(), F = mesh.faceCount();
  for (std::size_t v = 0; v < V; ++v) {
    const Eigen::Vector3d& p = mesh.positions[v];
    if (!p.allFinite()) {
      std::ostringstream s;
      s << context << ": vertex " << v << " has a non-finite coordinate (" << p.x() << ", " << p.y() << ", "
        << p.z() << ")";
      throw InputError(s.str());
    }
  }
  for (std::size_t f = 0; f < F; ++f)
    for (uint32_t v : mesh.triangles[f])
      if (v >= V)
        throw InputError(context + ": face " + std::to_string(f) + " uses vertex " + std::to_string(v) +
                         ", but the mesh has only " + std::to_string(V) + " vertices");
  for (const auto& [name, values] : mesh.vertex_properties)
    if (values.size() != V)
      throw InputError(context + ": vertex property '" + name + "' has " + std::to_string(values.size()) +
                       " values for " + std::to_string(V) + " vertices");
  for (const auto& [name, values] : mesh.face_properties)
    if (values.size() != F)
      throw InputError(context + ": face property '" + name + "' has " + std::to_string(values.size()) +
                       " values for " + std::to_string(F) + " faces");
}

void keepFaces(TriangleMesh& mesh, const std::vector<char>& keep) {
  CASTFORGE_ASSERT(keep.size() == mesh.faceCount(), "keepFaces: mask size differs from the face count");
  std::size_t out = 0;
  for (std::size_t f = 0; f < keep.size(); ++f)
    if (keep[f]) mesh.triangles[out++] = mesh.triangles[f];
  mesh.triangles.resize(out);
  for (auto& [name, values] : mesh.face_properties) {
    std::size_t o = 0;
    for (std::size_t f = 0; f < keep.size(); ++f)
      if (keep[f]) values[o++] = values[f];
    values.resize(o);
  }
}

std::size_t removeUnusedVertices(TriangleMesh& mesh) {
  const std::size_t V = mesh.vertexCount();
  std::vector<uint32_t> remap(V, kInvalid);
  for (const auto& t : mesh.triangles)
    for (uint32_t v : t) remap[v] = 0;
  uint32_t next = 0;
  for (std::size_t v = 0; v < V; ++v)
    if (remap[v] == 0) remap[v] = next++;
  if (next == V) return 0;
  for (std::size_t v = 0; v < V; ++v)
    if (remap[v] != kInvalid) mesh.positions[remap[v]] = mesh.positions[v];
  mesh.positions.resize(next);
  for (auto& [name, values] : mesh.vertex_properties) {
    for (std::size_t v = 0; v < V; ++v)
      if (remap[v] != kInvalid) values[remap[v]] = values[v];
    values.resize(next);
  }
  for (auto& t : mesh.triangles)
    for (auto& v : t) v = remap[v];
  return V - next;
}

std::size_t collapseShortEdges(TriangleMesh& mesh, double min_edge_mm) {
  std::size_t collapsed = 0;
  for (int pass = 0; pass < 10; ++pass) {
    const MeshTopology topo = buildTopology(mesh);
    const std::size_t V = mesh.vertexCount();
    std::vector<char> boundary(V, 0);
    for (std::size_t k = 0; k < topo.boundary_edges.size(); ++k) boundary[topo.boundary_edges[k]] = 1;
    std::vector<uint32_t> target(V);
    for (std::size_t v = 0; v < V; ++v) target[v] = uint32_t(v);
    std::vector<char> touched(V, 0);
    std::size_t this_pass = 0;
    for (std::size_t e = 0; e < topo.edgeCount(); ++e) {
      uint32_t a = topo.edges[2 * e], b = topo.edges[2 * e + 1];
      if ((mesh.positions[a] - mesh.positions[b]).norm() >= min_edge_mm) continue;
      if (touched[a] || touched[b]) continue;  // one collapse per neighbourhood and pass
      const uint32_t faces = topo.edge_face_offsets[e + 1] - topo.edge_face_offsets[e];
      if (faces > 2) continue;
      const bool boundary_edge = faces == 1;
      if (boundary[a] && boundary[b] && !boundary_edge) continue;
      if (boundary[b] && !boundary[a]) std::swap(a, b);  // keep a, remove b
      // Link condition: the common neighbours of a and b are exactly the edge's opposite vertices.
      std::vector<uint32_t> na(topo.vertex_neighbors.begin() + topo.vertex_vertex_offsets[a],
                               topo.vertex_neighbors.begin() + topo.vertex_vertex_offsets[a + 1]);
      std::vector<uint32_t> nb(topo.vertex_neighbors.begin() + topo.vertex_vertex_offsets[b],
                               topo.vertex_neighbors.begin() + topo.vertex_vertex_offsets[b + 1]);
      std::vector<uint32_t> common;
      std::set_intersection(na.begin(), na.end(), nb.begin(), nb.end(), std::back_inserter(common));
      if (common.size() != faces) continue;
      target[b] = a;
      touched[a] = touched[b] = 1;
      for (uint32_t n : na) touched[n] = 1;
      for (uint32_t n : nb) touched[n] = 1;
      ++this_pass;
    }
    if (this_pass == 0) break;
    collapsed += this_pass;
    std::vector<char> keep(mesh.faceCount(), 1);
    for (std::size_t f = 0; f < mesh.faceCount(); ++f) {
      auto& t = mesh.triangles[f];
      for (auto& v : t) v = target[v];
      if (t[0] == t[1] || t[1] == t[2] || t[0] == t[2]) keep[f] = 0;
    }
    keepFaces(mesh, keep);
    removeUnusedVertices(mesh);
  }
  return collapsed;
}

namespace {
// Keeps the largest component's faces (vertices stay); returns the number of components dropped.
std::size_t dropSmallerComponents(TriangleMesh& mesh) {
  if (mesh.empty()) return 0;
  const Components c = connectedComponents(mesh);
  if (c.count() > 1) {
    const uint32_t largest = c.largest();
    std::vector<char> keep(mesh.faceCount());
    for (std::size_t f = 0; f < keep.size(); ++f) keep[f] = c.face_component[f] == largest;
    keepFaces(mesh, keep);
  }
  return c.count() - 1;
}
}  // namespace

std::size_t keepLargestComponent(TriangleMesh& mesh) {
  const std::size_t removed = dropSmallerComponents(mesh);
  removeUnusedVertices(mesh);
  return removed;
}

RepairReport repairMesh(TriangleMesh& mesh, const RepairOptions& options) {
  requireValidMesh(mesh, "repair");
  RepairReport report;
  const auto step = [&](int done) { reportProgress(options.progress, "repair", done / 6.0); };
  step(0);
  if (options.merge_duplicate_vertices) report.merged_vertices = mergeDuplicateVertices(mesh);
  step(1);
  if (options.remove_degenerate_faces) {
    std::vector<char> keep = degenerateFaceMask(mesh);
    for (auto& k : keep) k = !k;
    report.degenerate_faces_removed = mesh.faceCount() - std::count(keep.begin(), keep.end(), 1);
    if (report.degenerate_faces_removed) keepFaces(mesh, keep);
  }
  step(2);
  if (options.remove_duplicate_faces) {
    std::vector<char> keep = duplicateFaceMask(mesh);
    for (auto& k : keep) k = !k;
    report.duplicate_faces_removed = mesh.faceCount() - std::count(keep.begin(), keep.end(), 1);
    if (report.duplicate_faces_removed) keepFaces(mesh, keep);
  }
  step(3);
  if (options.orient) orient(mesh, report);
  step(4);
  if (options.keep_largest_component) {
    const std::size_t before = mesh.faceCount();
    report.components_removed = dropSmallerComponents(mesh);
    report.component_faces_removed = before - mesh.faceCount();
  }
  step(5);
  if (options.remove_unused_vertices) report.unused_vertices_removed = removeUnusedVertices(mesh);
  step(6);
  return report;
}

MeshReport inspectMesh(const TriangleMesh& mesh, const InspectOptions& options) {
  requireValidMesh(mesh, "inspect");
  // The fractions are rough shares of the time on leg scans: the self-intersection test dominates.
  reportProgress(options.progress, "inspect", 0.0);
  MeshReport r;
  r.vertices = mesh.vertexCount();
  r.faces = mesh.faceCount();
  const MeshTopology topo = buildTopology(mesh);
  r.edges = topo.edgeCount();
  const BoundingBox box = boundingBox(mesh);
  r.bbox_min = box.min;
  r.bbox_max = box.max;
  r.diagonal = box.diagonal();
  r.area = totalArea(mesh);
  r.components = connectedComponents(mesh).count();

  std::size_t used = 0;
  for (std::size_t v = 0; v < r.vertices; ++v) used += topo.vertex_face_offsets[v + 1] > topo.vertex_face_offsets[v];
  r.isolated_vertices = r.vertices - used;

  r.boundary_edges = topo.boundary_edges.size() / 2;
  r.non_manifold_edges = topo.non_manifold_edges.size() / 2;
  for (std::size_t e = 0; e < topo.edgeCount(); ++e) {
    if (topo.edge_face_offsets[e + 1] - topo.edge_face_offsets[e] != 2) continue;
    const uint32_t a = topo.edges[2 * e];
    bool forward[2];
    for (int s = 0; s < 2; ++s) {
      const uint32_t f = topo.edge_faces[topo.edge_face_offsets[e] + s];
      int i = 0;
      while (topo.face_edges[3 * f + i] != e) ++i;
      forward[s] = mesh.triangles[f][i] == a;
    }
    r.inconsistent_edges += forward[0] == forward[1];
  }
  r.non_manifold_vertex_ids = nonManifoldVertices(mesh, topo);
  r.non_manifold_vertices = r.non_manifold_vertex_ids.size();

  const std::vector<char> degenerate = degenerateFaceMask(mesh);
  const std::vector<char> duplicate = duplicateFaceMask(mesh);
  r.degenerate_faces = std::count(degenerate.begin(), degenerate.end(), 1);
  r.duplicate_faces = std::count(duplicate.begin(), duplicate.end(), 1);
  r.boundary_loops = traceBoundaryLoops(mesh, topo.boundary_edges);
  reportProgress(options.progress, "inspect", options.self_intersections ? 0.2 : 1.0);

  if (options.self_intersections) {
    std::vector<char> skip(r.faces);
    for (std::size_t f = 0; f < r.faces; ++f) skip[f] = degenerate[f] || duplicate[f];
    r.self_intersecting_pairs = detail::cgalSelfIntersections(mesh.positions, mesh.triangles, skip);
    r.self_intersections_checked = true;
    reportProgress(options.progress, "inspect", 1.0);
  }

  r.closed = r.faces > 0 && r.boundary_edges == 0;
  r.manifold = r.non_manifold_edges == 0 && r.non_manifold_vertices == 0;
  r.euler_characteristic = static_cast<long>(used) - static_cast<long>(r.edges) + static_cast<long>(r.faces);
  if (r.manifold && r.faces > 0) {
    const long twice_genus = 2 * static_cast<long>(r.components) - static_cast<long>(r.boundary_loops.size()) -
                             r.euler_characteristic;
    if (twice_genus >= 0 && twice_genus % 2 == 0) r.genus = twice_genus / 2;
  }
  return r;
}

std::vector<std::string> MeshReport::findings() const {
  std::vector<std::string> f;
  if (faces == 0) f.push_back("the mesh has no faces");
  if (non_manifold_edges)
    f.push_back(counted(non_manifold_edges, "non-manifold edge", "non-manifold edges") +
                " (shared by more than two faces)");
  if (non_manifold_vertices)
    f.push_back(counted(non_manifold_vertices, "non-manifold vertex", "non-manifold vertices") +
                " (faces around it form more than one fan)");
  if (degenerate_faces) f.push_back(counted(degenerate_faces, "degenerate face", "degenerate faces") + " (zero area)");
  if (duplicate_faces) f.push_back(counted(duplicate_faces, "duplicate face", "duplicate faces"));
  if (inconsistent_edges)
    f.push_back(counted(inconsistent_edges, "inconsistently oriented edge", "inconsistently oriented edges") +
                " (its two faces disagree on orientation)");
  if (!self_intersecting_pairs.empty())
    f.push_back(counted(self_intersecting_pairs.size(), "self-intersecting face pair", "self-intersecting face pairs"));
  if (isolated_vertices) f.push_back(counted(isolated_vertices, "isolated vertex", "isolated vertices") + " (used by no face)");
  if (!boundary_loops.empty())
    f.push_back(counted(boundary_loops.size(), "boundary loop", "boundary loops") + " (the surface is open)");
  if (components > 1) f.push_back(counted(components, "connected component", "connected components"));
  return f;
}

std::string MeshReport::summary() const {
  std::ostringstream s;
  const Eigen::Vector3d size = bbox_max - bbox_min;
  s << counted(vertices, "vertex", "vertices") << ", " << counted(faces, "face", "faces") << ", "
    << counted(edges, "edge", "edges") << ", " << counted(components, "component", "components") << ", "
    << (closed ? "closed" : counted(boundary_loops.size(), "boundary loop", "boundary loops")) << ", "
    << (manifold ? "manifold" : "non-manifold");
  if (genus) s << ", genus " << *genus;
  s << ", area " << formatMm(area) << " mm^2, bbox " << formatMm(size.x()) << " x " << formatMm(size.y()) << " x "
    << formatMm(size.z()) << " mm";
  return s.str();
}

}  // namespace castforge::mesh
