#pragma once
// @brief Preparation of a real limb scan before its cast region is cut: the skin kept when the file
// holds several parts, small scanner holes filled, non-manifold vertices split, and coarse or uneven
// scans remeshed to the working resolution, with a report of every change.
//
//   castforge::mesh::TriangleMesh scan = castforge::mesh::readMesh("leg.stl");
//   castforge::mesh::ScanPreparation prep = castforge::mesh::prepareScan(scan, {});
//   for (const std::string& line : prep.lines()) std::cerr << line << "\n";  // "filled 1 hole ..."
//
// A scan straight from a clinic's scanner has loose fragments (the table, the other leg, a
// stray patch), pin-holes where the scanner saw nothing, faces that meet at a single vertex, and
// triangles from 0.1 mm to 10 mm or more (a 457-triangle splint surface). Every later stage (the
// region cut, the thermal mapping, the geodesic pattern whose cells must hold several triangles,
// the solid) assumes one manifold skin of even triangles near the working resolution.

#include <cstddef>
#include <string>
#include <vector>

#include "core/progress.h"
#include "mesh/mesh_repair.h"
#include "mesh/triangle_mesh.h"

namespace castforge::mesh {

struct ScanPreparationOptions {
  /// Boundary loops up to this length are holes of the scan (where the scanner saw nothing) and are
  /// filled; longer loops are the limb's ends and its openings (a thumb opening is about 70 mm round),
  /// which stay open. mm, >= 0 (0: fill nothing).
  double max_hole_perimeter_mm = 40;
  /// The working resolution: the edge length the scan is remeshed to when it is coarse or uneven.
  /// 1.5 mm gives about 40k triangles on a 25k mm^2 forearm region, the resolution the pattern's
  /// geodesics and the pins' 3 mm capsules need. mm, > 0.
  double target_edge_mm = 1.5;
  /// Remesh when the median edge is longer than coarse_factor x target_edge_mm (a coarse scan), or
  /// when the 95th percentile of the edge lengths is more than uneven_ratio x their 5th percentile
  /// (slivers beside large triangles). Both > 1.
  double coarse_factor = 1.5;
  double uneven_ratio = 12;
  /// false: never remesh (the scan's own triangles are kept, however coarse).
  bool remesh = true;
  int remesh_iterations = 3;  ///< rounds of CGAL's isotropic remeshing, >= 1
  Progress progress = nullptr;  ///< stage "prepare scan"; returning false throws castforge::Cancelled
};

/// Throws InputError "<path>.<field> = <value> ..." for a value out of range.
void validate(const ScanPreparationOptions& options, const std::string& path = "scan_preparation");

struct ScanPreparation {
  RepairReport repair;                   ///< merged, degenerate, flipped, split non-manifold vertices, dropped parts
  double kept_area_mm2 = 0;              ///< area of the part kept (the skin)
  double dropped_area_mm2 = 0;           ///< area of the parts dropped
  std::vector<double> filled_hole_perimeters_mm;  ///< each filled hole's boundary length
  std::size_t fill_faces_added = 0;
  std::size_t unfaired_holes = 0;        ///< filled but not faired (CGAL's fairing failed; flat patch)
  std::size_t open_loops_kept = 0;       ///< boundary loops longer than the hole limit (ends, openings)
  bool remeshed = false;
  double median_edge_before_mm = 0, median_edge_after_mm = 0;
  double edge_ratio_before = 0;          ///< 95th / 5th percentile of the edge lengths before remeshing
  std::size_t faces_before = 0, faces_after = 0;
  /// One line per change, for stderr and metrics.json: "kept the largest of 3 parts (...)".
  std::vector<std::string> lines() const;
};

/// Prepares `scan` in place (mm): repairMesh (merge, degenerate and duplicate faces, orientation with
/// non-manifold vertices split, the largest part kept: a skin encloses anything inside it and has the
/// largest area), fills the holes up to max_hole_perimeter_mm (CGAL triangulate_refine_and_fair_hole),
/// then remeshes a coarse or uneven scan (CGAL isotropic remeshing to target_edge_mm, the boundary
/// kept exactly). Vertex and face properties follow: a new vertex (face) takes the values of the
/// nearest old vertex (face centre). Throws InputError naming `source` when nothing is left or a
/// step cannot run.
ScanPreparation prepareScan(TriangleMesh& scan, const ScanPreparationOptions& options, const std::string& source);

}  // namespace castforge::mesh
