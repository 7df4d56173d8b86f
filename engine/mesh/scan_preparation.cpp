// Scan preparation: repair, hole filling and remeshing of a real limb scan (scan_preparation.h).
#include "mesh/scan_preparation.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <exception>
#include <limits>

#include "core/checks.h"
#include "core/error.h"
#include "core/text.h"
#include "mesh/cgal_bridge.h"
#include "mesh/mesh_topology.h"

namespace castforge::mesh {
namespace {

using Vec3 = Eigen::Vector3d;

/// Edge lengths, one per (face, corner): every interior edge twice, which leaves percentiles as they are.
std::vector<double> edgeLengths(const TriangleMesh& m) {
  std::vector<double> e;
  e.reserve(3 * m.faceCount());
  for (const auto& t : m.triangles)
    for (int i = 0; i < 3; ++i) e.push_back((m.positions[t[std::size_t(i)]] - m.positions[t[std::size_t((i + 1) % 3)]]).norm());
  return e;
}

double percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  const std::size_t k = std::min(v.size() - 1, std::size_t(q * double(v.size() - 1) + 0.5));
  std::nth_element(v.begin(), v.begin() + std::ptrdiff_t(k), v.end());
  return v[k];
}

std::vector<Vec3> faceCentres(const TriangleMesh& m) {
  std::vector<Vec3> c(m.faceCount());
  for (std::size_t f = 0; f < m.faceCount(); ++f) {
    const auto& t = m.triangles[f];
    c[f] = (m.positions[t[0]] + m.positions[t[1]] + m.positions[t[2]]) / 3.0;
  }
  return c;
}

/// Properties of `after` from `before`: each vertex (face) takes the values of the nearest vertex
/// (face centre) of `before`.
void transferProperties(const TriangleMesh& before, TriangleMesh& after) {
  if (!before.vertex_properties.empty()) {
    const std::vector<uint32_t> nearest = detail::cgalNearestPoints(before.positions, after.positions);
    for (const auto& [name, values] : before.vertex_properties) {
      auto& out = after.vertex_properties[name];
      out.resize(after.vertexCount());
      for (std::size_t v = 0; v < out.size(); ++v) out[v] = values[nearest[v]];
    }
  }
  if (!before.face_properties.empty()) {
    const std::vector<uint32_t> nearest = detail::cgalNearestPoints(faceCentres(before), faceCentres(after));
    for (const auto& [name, values] : before.face_properties) {
      auto& out = after.face_properties[name];
      out.resize(after.faceCount());
      for (std::size_t f = 0; f < out.size(); ++f) out[f] = values[nearest[f]];
    }
  }
}

std::string mm(double v, double unit = 0.1) { return formatNumber(std::round(v / unit) * unit) + " mm"; }

}  // namespace

void validate(const ScanPreparationOptions& o, const std::string& path) {
  check::nonNegative(o.max_hole_perimeter_mm, path, "max_hole_perimeter_mm");
  check::positive(o.target_edge_mm, path, "target_edge_mm");
  if (!(o.coarse_factor > 1)) check::fail(path, "coarse_factor", o.coarse_factor, "must be above 1");
  if (!(o.uneven_ratio > 1)) check::fail(path, "uneven_ratio", o.uneven_ratio, "must be above 1");
  check::atLeast(o.remesh_iterations, 1, path, "remesh_iterations");
}

std::vector<std::string> ScanPreparation::lines() const {
  std::vector<std::string> out = repair.messages();
  if (repair.components_removed)
    out.push_back("kept the skin, the largest part (" + formatNumber(std::round(kept_area_mm2)) + " mm^2); dropped " +
                  std::to_string(repair.components_removed) + " other part" + (repair.components_removed == 1 ? "" : "s") +
                  " (" + formatNumber(std::round(dropped_area_mm2)) + " mm^2 in all)");
  if (!filled_hole_perimeters_mm.empty()) {
    std::string list;
    for (std::size_t i = 0; i < filled_hole_perimeters_mm.size() && i < 5; ++i)
      list += (i ? ", " : "") + mm(filled_hole_perimeters_mm[i]);
    if (filled_hole_perimeters_mm.size() > 5) list += ", ...";
    out.push_back("filled " + std::to_string(filled_hole_perimeters_mm.size()) + " hole" +
                  (filled_hole_perimeters_mm.size() == 1 ? "" : "s") + " of the scan (perimeter " + list + "; " +
                  std::to_string(fill_faces_added) + " triangles added" +
                  (unfaired_holes ? ", " + std::to_string(unfaired_holes) + " left flat: fairing failed" : std::string()) + ")");
  }
  if (remeshed)
    out.push_back("remeshed to the working resolution: " + std::to_string(faces_before) + " triangles, median edge " +
                  mm(median_edge_before_mm, 0.01) + " (95th/5th percentile " + formatNumber(std::round(edge_ratio_before * 10) / 10) +
                  ") -> " + std::to_string(faces_after) + " triangles, median edge " + mm(median_edge_after_mm, 0.01));
  return out;
}

ScanPreparation prepareScan(TriangleMesh& scan, const ScanPreparationOptions& options, const std::string& source) {
  validate(options, "scan_preparation");
  ScanPreparation r;
  const double area_in = totalArea(scan);
  reportProgress(options.progress, "prepare scan", 0);
  RepairOptions repair;
  repair.keep_largest_component = true;
  r.repair = repairMesh(scan, repair);
  if (scan.empty()) throw InputError(source + ": no triangle is left after removing degenerate and duplicate faces");
  r.kept_area_mm2 = totalArea(scan);
  r.dropped_area_mm2 = std::max(0.0, area_in - r.kept_area_mm2);
  reportProgress(options.progress, "prepare scan", 0.2);

  // Holes: short boundary loops. A non-manifold vertex split by the repair is a boundary vertex of
  // each copy, which may trace loops only a few edges long; they are filled like any hole.
  MeshReport inspected = inspectMesh(scan, {.self_intersections = false});
  if (!inspected.manifold)
    throw InputError(source + ": the scan is still non-manifold after repair (" + inspected.summary() + ")");
  std::vector<std::vector<uint32_t>> holes;
  for (const BoundaryLoop& loop : inspected.boundary_loops) {
    if (loop.length <= options.max_hole_perimeter_mm) {
      holes.push_back(loop.vertices);
      r.filled_hole_perimeters_mm.push_back(loop.length);
    } else {
      ++r.open_loops_kept;
    }
  }
  if (!holes.empty()) {
    // The properties' old values are needed only when there are properties (a bare scan has none).
    const bool has_properties = !scan.vertex_properties.empty() || !scan.face_properties.empty();
    const TriangleMesh before = has_properties ? scan : TriangleMesh{};
    const std::size_t faces_before = scan.faceCount();
    std::vector<bool> faired;
    try {
      faired = detail::cgalFillHoles(scan.positions, scan.triangles, holes);
    } catch (const std::exception& e) {
      throw InputError(source + ": filling its " + std::to_string(holes.size()) + " small holes failed: " + e.what());
    }
    r.fill_faces_added = scan.faceCount() - faces_before;
    r.unfaired_holes = std::size_t(std::count(faired.begin(), faired.end(), false));
    // Old elements kept their indices; the new ones take the nearest old values.
    if (has_properties) {
      TriangleMesh props;
      props.positions = scan.positions;
      props.triangles = scan.triangles;
      transferProperties(before, props);
      for (auto& [name, values] : props.vertex_properties) {
        const auto& old = before.vertex_properties.at(name);
        std::copy(old.begin(), old.end(), values.begin());
      }
      for (auto& [name, values] : props.face_properties) {
        const auto& old = before.face_properties.at(name);
        std::copy(old.begin(), old.end(), values.begin());
      }
      scan.vertex_properties = std::move(props.vertex_properties);
      scan.face_properties = std::move(props.face_properties);
    }
  }
  reportProgress(options.progress, "prepare scan", 0.4);

  const std::vector<double> edges = edgeLengths(scan);
  r.median_edge_before_mm = r.median_edge_after_mm = percentile(edges, 0.5);
  const double p5 = percentile(edges, 0.05), p95 = percentile(edges, 0.95);
  r.edge_ratio_before = p5 > 0 ? p95 / p5 : std::numeric_limits<double>::infinity();
  r.faces_before = r.faces_after = scan.faceCount();
  const bool coarse = r.median_edge_before_mm > options.coarse_factor * options.target_edge_mm;
  const bool uneven = r.edge_ratio_before > options.uneven_ratio;
  if (options.remesh && (coarse || uneven)) {
    const TriangleMesh before = scan;
    TriangleMesh remeshed;
    remeshed.positions = scan.positions;
    remeshed.triangles = scan.triangles;
    try {
      detail::cgalIsotropicRemesh(remeshed.positions, remeshed.triangles, options.target_edge_mm, options.remesh_iterations);
    } catch (const std::exception& e) {
      throw InputError(source + ": remeshing to " + mm(options.target_edge_mm) + " edges failed: " + e.what());
    }
    transferProperties(before, remeshed);
    scan = std::move(remeshed);
    r.remeshed = true;
    r.faces_after = scan.faceCount();
    r.median_edge_after_mm = percentile(edgeLengths(scan), 0.5);
  }
  reportProgress(options.progress, "prepare scan", 1);
  return r;
}

}  // namespace castforge::mesh
