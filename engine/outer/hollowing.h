#pragma once
// @brief B-spline controlled hollowing of the outer layer (the consistently-fitting paper's section
// 4.2, Fig. 4): each restricted Voronoi cell's true polygon (its RVD border on the surface) is shrunk
// by the border width r in the cell's tangent plane, the shrunk polygon's vertices are the control
// points of a closed uniform cubic B-spline, and the surface inside the curve is cut out, giving the
// hollowed surface S_h.
//
//   RestrictedVoronoiDiagram d = rvd.diagram(cvt.sites);
//   HollowedSurface h = hollowCells(s_o, rho, d, cvt.sites, {.border_mm = 3});
//   h.surface;   // S_h: S_o with a smooth hole in every cell that keeps one of at least 2 mm
//
// Why it holds: the shrunk polygon is the intersection of the half-planes r inside every piece of the
// border (chords of at most border_piece_mm, offset past the farthest border point they cover), so
// it is convex and every border point's projection is >= r from it; a cubic B-spline lies in the
// convex hull of its control points, and the tangent-plane projection shortens distances, so the
// curve (lifted to the surface along the cell's normal) is >= r from the cell's border in 3D.
// Convex control polygons give a B-spline whose derivative never vanishes: G1 (indeed C2).
// The cut: each vertex of the cell gets its signed distance to the curve in the tangent plane; an
// edge from inside to outside is split where its projection crosses the sampled curve (exactly, so
// the cut's new vertices lie on the curve), and the inside is removed; the faces next to the cut are
// then remeshed (CGAL isotropic remeshing, the rims kept exactly). Method: docs/outer-layer.md.

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "mesh/triangle_mesh.h"
#include "outer/restricted_voronoi.h"

namespace castforge::outer {

struct HollowingOptions {
  double border_mm = 3.0;          ///< r: the solid border kept around each hole (the paper: 3 mm)
  double min_hole_mm = 2.0;        ///< a hole narrower than this (its curve's least width) is not cut
  /// The B-spline's samples: at most this far apart along each segment's chord, at least 4 per
  /// segment, and more where a segment turns (about 5 degrees between samples at most).
  double sample_spacing_mm = 0.5;
  /// Border pieces: the cell's border is cut into chords of at most this length, each a half-plane.
  double border_piece_mm = 4.0;
  /// Curves (e.g. the seams where the layer is split) that holes keep `keep_out_mm` away from: each
  /// piece of such a curve near a cell is one more half-plane, keep_out_mm on the site's side of it (a
  /// cell across a seam keeps a hole on its site's side where one fits).
  std::vector<std::vector<Eigen::Vector3d>> keep_out_lines;
  double keep_out_mm = 0;
  /// Remesh the faces next to the cut (CGAL isotropic remeshing at S_o's median edge, the holes' rims
  /// and the rest of the surface kept exactly): the cut leaves slivers where the curve passes near a vertex.
  bool remesh_near_curves = true;
};

/// Throws InputError "<path>.<field> = <value> ..." for a non-positive or non-finite size.
void validate(const HollowingOptions& options, std::string_view path);

struct CellHole {
  uint32_t site = 0;
  bool hollowed = false;
  std::string solid_reason;                    ///< why not: "shrunk polygon empty", "hole 1.6 mm wide", ...
  Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();  ///< the cell's tangent plane normal (area-weighted)
  std::vector<std::vector<Eigen::Vector3d>> border;   ///< the cell's RVD border loops, 3D
  std::size_t voronoi_vertices = 0;            ///< corners of the border (where its neighbour changes)
  std::vector<Eigen::Vector3d> control_points; ///< the shrunk polygon's vertices, in the tangent plane, 3D
  std::vector<Eigen::Vector3d> curve;          ///< the B-spline's samples lifted onto the surface
  double width_mm = 0;                         ///< least width of the curve (0 when not hollowed)
  double hole_area_mm2 = 0;                    ///< area removed from the surface
  /// Least 3D distance from the cut's vertices to the border loops, mm (>= border_mm by construction).
  double border_distance_mm = 0;
  /// Largest turning angle between consecutive samples of the curve, degrees, and the samples whose
  /// turn exceeds what the analytic curvature allows over their two half-segments (1.25 x the largest
  /// curvature of the three samples x the mean segment length, + 0.1 degree): a corner. 0 for a G1 curve.
  double max_turn_deg = 0;
  std::size_t sharp_samples = 0;
  /// Largest distance from a sample's tangent-plane point to its lifted point on the surface, mm.
  double lift_mm = 0;
};

struct HollowedSurface {
  /// S_h: vertex properties "rho" and "cell" (the site nearest each vertex), face property "cell".
  mesh::TriangleMesh surface;
  std::vector<CellHole> cells;    ///< one per site
  std::size_t holes = 0, solid_cells = 0;
  /// The cut's new vertices on the curves (their projections lie on the sampled curves exactly).
  std::size_t cut_vertices = 0;
  std::size_t remeshed_faces = 0;     ///< faces next to the cut that were remeshed (0 without remesh_near_curves)
  double min_angle_deg = 0;           ///< the smallest angle of S_h's triangles
  double min_border_distance_mm = 0;  ///< over all holes
  double ms = 0;
};

/// @param surface  S_o (mm); @param density per vertex; @param diagram its RVD for `sites`.
/// Throws InputError for invalid options or sizes.
HollowedSurface hollowCells(const mesh::TriangleMesh& surface, std::span<const double> density,
                            const RestrictedVoronoiDiagram& diagram, std::span<const Eigen::Vector3d> sites,
                            const HollowingOptions& options = {});

/// The closed uniform cubic B-spline of the control polygon, each segment sampled at
/// max(4, ceil(chord / spacing), ceil(turn / 5 degrees)) parameters (turn: between the segment's end
/// tangents); with `curvature` also the analytic curvature at each sample.
std::vector<Eigen::Vector2d> closedCubicBSpline(const std::vector<Eigen::Vector2d>& control, double spacing_mm,
                                                std::vector<double>* curvature = nullptr);

}  // namespace castforge::outer
