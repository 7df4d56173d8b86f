// Plane cutting is written by hand: CGAL's Polygon_mesh_processing::clip works on a face graph and
// creates the cut vertices itself, without carrying castforge's per-vertex properties (T, tau, ...)
// onto them, and it needs a manifold Surface_mesh where trimming runs on raw soups.
#include "mesh/trim.h"

#include <Eigen/Geometry>
#include <cmath>
#include <sstream>
#include <unordered_map>

#include "core/error.h"
#include "mesh/mesh_repair.h"
#include "mesh/mesh_topology.h"

namespace castforge::mesh {
namespace {

TriangleMesh cutByPlane(const TriangleMesh& in, const Eigen::Vector3d& point, const Eigen::Vector3d& unit_normal,
                        double snap) {
  const std::size_t V = in.vertexCount();
  TriangleMesh out;
  out.positions = in.positions;
  out.vertex_properties = in.vertex_properties;
  for (const auto& [name, values] : in.face_properties) out.face_properties[name].reserve(values.size());
  out.triangles.reserve(in.faceCount());

  std::vector<double> d(V);
  for (std::size_t v = 0; v < V; ++v) {
    d[v] = unit_normal.dot(out.positions[v] - point);
    if (std::abs(d[v]) <= snap) {
      out.positions[v] -= d[v] * unit_normal;
      d[v] = 0;
    }
  }

  // One vertex per cut edge, computed from the edge's lower-index end so both faces of the edge
  // would get bit-identical values even if it were computed twice.
  std::unordered_map<uint64_t, uint32_t> cut_vertex;
  auto vertexOnEdge = [&](uint32_t a, uint32_t b) -> uint32_t {
    const uint32_t lo = std::min(a, b), hi = std::max(a, b);
    const uint64_t key = uint64_t(lo) << 32 | hi;
    auto it = cut_vertex.find(key);
    if (it != cut_vertex.end()) return it->second;
    const double t = d[lo] / (d[lo] - d[hi]);
    Eigen::Vector3d p = out.positions[lo] + t * (out.positions[hi] - out.positions[lo]);
    p -= unit_normal.dot(p - point) * unit_normal;  // onto the plane to rounding
    const auto index = static_cast<uint32_t>(out.positions.size());
    out.positions.push_back(p);
    for (auto& [name, values] : out.vertex_properties) values.push_back(values[lo] + t * (values[hi] - values[lo]));
    d.push_back(0);
    cut_vertex.emplace(key, index);
    return index;
  };
  auto emit = [&](std::size_t face, uint32_t a, uint32_t b, uint32_t c) {
    out.triangles.push_back({a, b, c});
    for (auto& [name, values] : out.face_properties) values.push_back(in.face_properties.at(name)[face]);
  };

  for (std::size_t f = 0; f < in.faceCount(); ++f) {
    const auto& t = in.triangles[f];
    int positive = 0, negative = 0;
    for (uint32_t v : t) {
      positive += d[v] > 0;
      negative += d[v] < 0;
    }
    if (positive == 0) continue;  // beyond the plane, or lying in it
    if (negative == 0) {
      emit(f, t[0], t[1], t[2]);
      continue;
    }
    // Sutherland-Hodgman on one triangle: keeps the corner order, so the pieces keep the orientation.
    uint32_t poly[4];
    int n = 0;
    for (int i = 0; i < 3; ++i) {
      const uint32_t a = t[i], b = t[(i + 1) % 3];
      if (d[a] >= 0) poly[n++] = a;
      if ((d[a] > 0 && d[b] < 0) || (d[a] < 0 && d[b] > 0)) poly[n++] = vertexOnEdge(a, b);
    }
    if (n == 3) {
      emit(f, poly[0], poly[1], poly[2]);
    } else {
      // A quad: split along the shorter diagonal for better-shaped triangles.
      const auto& P = out.positions;
      if ((P[poly[0]] - P[poly[2]]).squaredNorm() <= (P[poly[1]] - P[poly[3]]).squaredNorm()) {
        emit(f, poly[0], poly[1], poly[2]);
        emit(f, poly[0], poly[2], poly[3]);
      } else {
        emit(f, poly[1], poly[2], poly[3]);
        emit(f, poly[1], poly[3], poly[0]);
      }
    }
  }
  return out;
}

void finish(TriangleMesh& mesh, TrimCheck check, const std::string& context) {
  keepLargestComponent(mesh);
  if (check == TrimCheck::kCastRegion) requireCastRegion(mesh, context);
}

}  // namespace

TriangleMesh trimByPlanes(const TriangleMesh& mesh, const std::vector<CuttingPlane>& planes, TrimCheck check) {
  requireValidMesh(mesh, "trim by planes");
  const double snap = 1e-6 * boundingBox(mesh).diagonal();
  TriangleMesh result = mesh;
  for (std::size_t k = 0; k < planes.size(); ++k) {
    const CuttingPlane& plane = planes[k];
    const double length = plane.normal.norm();
    if (!plane.point.allFinite() || !plane.normal.allFinite() || !(length > 0)) {
      std::ostringstream s;
      s << "trim by planes: cutting plane " << k << " (point " << plane.point.transpose() << ", normal "
        << plane.normal.transpose() << ") needs a finite point and a non-zero normal";
      throw InputError(s.str());
    }
    result = cutByPlane(result, plane.point, plane.normal / length, snap);
    if (result.empty())
      throw InputError("trim by planes: nothing of the mesh is left after cutting plane " + std::to_string(k) +
                       " (does its normal point into the cast region?)");
  }
  removeUnusedVertices(result);
  finish(result, check, "trim by planes");
  return result;
}

TriangleMesh trimByMask(const TriangleMesh& mesh, const std::string& property, TrimCheck check) {
  requireValidMesh(mesh, "trim by mask");
  const auto it = mesh.vertex_properties.find(property);
  if (it == mesh.vertex_properties.end()) {
    std::string available;
    for (const auto& [name, values] : mesh.vertex_properties) available += (available.empty() ? "" : ", ") + name;
    throw InputError("trim by mask: the mesh has no vertex property '" + property + "' (it has: " +
                     (available.empty() ? std::string("none") : available) + ")");
  }
  const std::vector<double>& mask = it->second;
  TriangleMesh result = mesh;
  std::vector<char> keep(result.faceCount());
  std::size_t kept = 0;
  for (std::size_t f = 0; f < keep.size(); ++f) {
    const auto& t = result.triangles[f];
    keep[f] = mask[t[0]] > 0.5 && mask[t[1]] > 0.5 && mask[t[2]] > 0.5;
    kept += keep[f];
  }
  if (kept == 0) throw InputError("trim by mask: no face has all three vertices with '" + property + "' > 0.5");
  keepFaces(result, keep);
  removeUnusedVertices(result);
  finish(result, check, "trim by mask '" + property + "'");
  return result;
}

void requireCastRegion(const TriangleMesh& mesh, const std::string& context) {
  const MeshReport r = inspectMesh(mesh, {.self_intersections = false});
  if (r.components == 1 && r.manifold && r.boundary_loops.size() >= 2) return;
  throw InputError(context + ": the cast region must be one manifold open surface around the limb (1 component "
                   "with 2 end loops and any openings), but it has " + std::to_string(r.components) + " component(s), " +
                   std::to_string(r.boundary_loops.size()) + " boundary loop(s), " +
                   std::to_string(r.non_manifold_edges) + " non-manifold edge(s) and " +
                   std::to_string(r.non_manifold_vertices) + " non-manifold vertex(es)");
}

}  // namespace castforge::mesh
