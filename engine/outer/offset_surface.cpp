#include "outer/offset_surface.h"

#include <tbb/parallel_for.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <string>

#include "core/checks.h"
#include "core/error.h"
#include "core/text.h"
#include "mesh/cgal_bridge.h"
#include "mesh/closest_point.h"
#include "mesh/mesh_repair.h"
#include "mesh/mesh_topology.h"

namespace castforge::outer {

void validate(const OffsetSurfaceOptions& o, std::string_view path) {
  check::positive(o.offset_mm, path, "offset_mm");
  check::atLeast(o.remesh_iterations, 1, path, "remesh_iterations");
}

OffsetSurface offsetSurface(const mesh::TriangleMesh& region_in, const OffsetSurfaceOptions& o) {
  validate(o, "offset_surface");
  mesh::requireValidMesh(region_in, "outer layer: cast region");
  const auto start = std::chrono::steady_clock::now();
  OffsetSurface out;
  // Micro-triangles (a plane cut passing microns from a vertex) fold under any offset: collapsed first.
  mesh::TriangleMesh region = region_in;
  out.collapsed_edges = mesh::collapseShortEdges(region, 1e-2 * o.offset_mm);
  const mesh::MeshTopology topo = mesh::buildTopology(region);
  const mesh::ClosestPoint onto(region);
  const double h = o.offset_mm;
  mesh::TriangleMesh s = region;
  const std::size_t V = region.vertexCount();
  // Offset directions: the area-weighted vertex normals, averaged twice over each vertex's ring. A
  // scan's cut ends carry slivers (the plane's cut through the triangles) whose own normals tilt; the
  // average keeps their offsets from folding over their neighbours'. On a smooth surface it changes the
  // normal by O(edge^2 x curvature).
  std::vector<Eigen::Vector3d> direction(V);
  for (std::size_t v = 0; v < V; ++v)
    direction[v] = Eigen::Vector3d(topo.vertex_normals[3 * v], topo.vertex_normals[3 * v + 1], topo.vertex_normals[3 * v + 2]);
  auto smooth = [&](const std::vector<char>* only) {
    std::vector<Eigen::Vector3d> next = direction;
    for (std::size_t v = 0; v < V; ++v) {
      if (only && !(*only)[v]) continue;
      Eigen::Vector3d sum = direction[v];
      for (uint32_t k = topo.vertex_vertex_offsets[v]; k < topo.vertex_vertex_offsets[v + 1]; ++k)
        sum += direction[topo.vertex_neighbors[k]];
      if (sum.norm() > 0) next[v] = sum.normalized();
    }
    direction = std::move(next);
  };
  smooth(nullptr);
  smooth(nullptr);
  std::vector<char> corrected(V, 0);
  auto place = [&](std::size_t v) {
    const Eigen::Vector3d& n = direction[v];
    Eigen::Vector3d x = region.positions[v] + h * n;
    // Along the direction until the distance is h: d grows by at most the step, so this converges from below.
    for (int k = 0; k < 20; ++k) {
      const double d = onto.closest(x).distance_mm;
      if (d >= h * (1 - 1e-4)) break;
      x += (h - d) * n;
      corrected[v] = 1;
    }
    s.positions[v] = x;
  };
  tbb::parallel_for(std::size_t(0), V, place);
  std::vector<char> skip(s.faceCount(), 0);
  for (std::size_t f = 0; f < s.faceCount(); ++f) skip[f] = mesh::isDegenerateFace(s, f);
  // Where faces of S_o still cross (a fold of the scan sharper than the offset, a ragged cut), the
  // directions of their vertices and two rings around are averaged again, up to 8 rounds.
  std::vector<std::array<uint32_t, 2>> pairs = mesh::detail::cgalSelfIntersections(s.positions, s.triangles, skip);
  out.self_intersecting_pairs = pairs.size();
  for (int round = 0; round < 8 && !pairs.empty(); ++round) {
    std::vector<char> involved(V, 0);
    for (const auto& pr : pairs)
      for (uint32_t f : pr)
        for (uint32_t v : region.triangles[f]) involved[v] = 1;
    for (int ring = 0; ring < 2; ++ring) {
      std::vector<char> grown = involved;
      for (std::size_t v = 0; v < V; ++v)
        if (involved[v])
          for (uint32_t k = topo.vertex_vertex_offsets[v]; k < topo.vertex_vertex_offsets[v + 1]; ++k) grown[topo.vertex_neighbors[k]] = 1;
      involved = std::move(grown);
    }
    for (int k = 0; k < 4; ++k) smooth(&involved);
    std::vector<uint32_t> moved;
    for (std::size_t v = 0; v < V; ++v)
      if (involved[v]) moved.push_back(uint32_t(v));
    tbb::parallel_for(std::size_t(0), moved.size(), [&](std::size_t i) { place(moved[i]); });
    ++out.repair_rounds;
    pairs = mesh::detail::cgalSelfIntersections(s.positions, s.triangles, skip);
  }
  out.corrected_vertices = std::size_t(std::count(corrected.begin(), corrected.end(), 1));
  if (!pairs.empty())
    throw Error("outer layer: the " + formatNumber(h) + " mm offset of the cast region intersects itself (" +
                std::to_string(pairs.size()) + " face pairs after " + std::to_string(out.repair_rounds) +
                " rounds of smoothing its directions): the scan has a fold sharper than the offset; smooth the scan there");
  if (o.target_faces > 0) {
    const double area = mesh::totalArea(s);
    // CGAL's remeshing leaves edges of 4/5 to 4/3 of the target: about 1.28 x the faces of the
    // equilateral count on these surfaces, hence the first guess; one correction from the count it gave.
    double edge = 1.13 * std::sqrt(4 * area / (std::sqrt(3.0) * double(o.target_faces)));
    mesh::TriangleMesh remeshed;
    double best_error = std::numeric_limits<double>::infinity();
    // The count is a step function of the edge on regular inputs: bracket the target and bisect.
    double lo = 0, hi = 0;  // edges known to give too many / too few faces
    for (int attempt = 0; attempt < 6; ++attempt) {
      mesh::TriangleMesh trial;
      trial.positions = s.positions;
      trial.triangles = s.triangles;
      mesh::detail::cgalIsotropicRemesh(trial.positions, trial.triangles, edge, o.remesh_iterations);
      const double ratio = double(trial.faceCount()) / double(o.target_faces);
      if (std::abs(ratio - 1) < best_error) {
        best_error = std::abs(ratio - 1);
        remeshed = std::move(trial);
      }
      if (best_error <= 0.05) break;
      (ratio > 1 ? lo : hi) = edge;
      edge = (lo > 0 && hi > 0) ? std::sqrt(lo * hi) : edge * std::sqrt(ratio);
    }
    // The fields at each new vertex: linear over the closest triangle of the unremeshed S_o.
    const mesh::ClosestPoint on_offset(s);
    std::vector<uint32_t> face(remeshed.vertexCount());
    std::vector<Eigen::Vector3d> bary(remeshed.vertexCount());
    tbb::parallel_for(std::size_t(0), remeshed.vertexCount(), [&](std::size_t v) {
      const auto hit = on_offset.closest(remeshed.positions[v]);
      const auto& t = s.triangles[hit.face];
      face[v] = hit.face;
      bary[v] = mesh::closestBarycentric(hit.point, s.positions[t[0]], s.positions[t[1]], s.positions[t[2]]);
    });
    for (const auto& [name, values] : s.vertex_properties) {
      std::vector<double> moved(remeshed.vertexCount());
      for (std::size_t v = 0; v < moved.size(); ++v) {
        const auto& t = s.triangles[face[v]];
        moved[v] = bary[v][0] * values[t[0]] + bary[v][1] * values[t[1]] + bary[v][2] * values[t[2]];
      }
      remeshed.vertex_properties[name] = std::move(moved);
    }
    s = std::move(remeshed);
    out.remeshed = true;
  }
  s.face_properties.clear();
  out.min_distance_mm = std::numeric_limits<double>::infinity();
  for (const auto& x : s.positions) {
    const double d = onto.closest(x).distance_mm;
    out.min_distance_mm = std::min(out.min_distance_mm, d);
    out.max_distance_mm = std::max(out.max_distance_mm, d);
  }
  out.surface = std::move(s);
  out.ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  return out;
}

}  // namespace castforge::outer
