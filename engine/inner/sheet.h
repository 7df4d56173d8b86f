#pragma once
// @brief The inner layer as it is cut or printed (the consistently-fitting paper's section 5.3,
// "Joint enhancement", and section 6, "Parts assembly"): the planar linkage's rigid triangles, a disk
// at every joint (so the hinges do not tear when the sheet is stretched), and a stitching border with
// holes along both seam edges; its outlines (Clipper's union, 0.1 um integer grid) and the flat sheet
// extruded to its thickness (CGAL's constrained Delaunay triangulation of the outline).
//
//   Sheet s = buildSheet(linkage, flat.joints, {});
//   s.outlines;          // closed polylines, mm: each part's outer outline and its holes
//   s.solid;             // the flat sheet, closed and manifold, thickness_mm thick (z from 0)

#include <Eigen/Core>
#include <string_view>
#include <vector>

#include "inner/linkage.h"
#include "mesh/triangle_mesh.h"

namespace castforge::inner {

struct SheetOptions {
  double thickness_mm = 1.0;            ///< the paper prints the inner layer 1 mm thick (TPU)
  double joint_disk_radius_mm = 1.0;    ///< disk at each joint
  double border_width_mm = 2.5;         ///< the stitching border along each seam edge (CF: 2.5 mm)
  double stitch_hole_diameter_mm = 1.2; ///< holes for the thread, on the border's centre line
  double stitch_spacing_mm = 8.0;       ///< between neighbouring holes along the border
  int circle_segments = 24;             ///< polygon of a disk or hole
};
/// Throws InputError "<path>.<field> = <value> ..." for non-positive sizes, holes wider than the
/// border, or fewer than 8 circle segments.
void validate(const SheetOptions& options, std::string_view path);

struct Outline {
  std::vector<Eigen::Vector2d> points;  ///< closed (the last point joins the first), mm
  bool hole = false;                    ///< inside a part (an opening, a stitch hole)
  double length_mm = 0;
};

struct Sheet {
  std::vector<Outline> outlines;
  std::size_t parts = 0;                ///< outer outlines (1 for a connected sheet)
  std::size_t stitch_holes = 0;
  mesh::TriangleMesh solid;             ///< z in [0, thickness]
  double area_mm2 = 0;                  ///< of the sheet (outer minus holes)
  Eigen::Vector2d min = Eigen::Vector2d::Zero(), max = Eigen::Vector2d::Zero();  ///< bounding box
};

/// `joints`: the planar layout's joint positions. Throws InputError for invalid options.
Sheet buildSheet(const Linkage& linkage, const std::vector<Eigen::Vector2d>& joints, const SheetOptions& options = {});

}  // namespace castforge::inner
