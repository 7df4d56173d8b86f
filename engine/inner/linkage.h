#pragma once
// @brief The auxetic linkage of the inner layer (the consistently-fitting paper's section 5.2,
// after Konakovic-Lukovic et al. 2018): a regular equilateral triangle lattice laid out in the
// flattened region, mapped back onto the limb, and its rotating-triangle linkage.
//
//   Linkage L = buildLinkage(cut, flattening, swollen_surface, {.edge_mm = 8});
//   L.joints[j];            // 3D joint positions (the lattice's edge midpoints), mm
//   L.triangles[t];         // the rigid triangles: three joints each (one per lattice face)
//   L.openings[h];          // the hexagonal openings: six joints around each interior lattice vertex
//
// The lattice's rows run along the end loops (the planar map is turned so that end 0 to end 1 is +y)
// and its planar edge is edge_mm times the largest conformal scale, so every edge is at least edge_mm
// long on the limb; it is enlarged until the mapped-back lattice's shortest edge is. A lattice face is
// kept when its centroid lies in the planar domain (faces straddle the boundary, so the linkage
// reaches the cast's ends); a lattice vertex outside is mapped through the nearest planar triangle's
// affine extension and projected onto the surface. Each face's medial triangle is a rigid triangle of
// the linkage; two meet at each interior lattice edge's midpoint (a joint); the six corner triangles
// around an interior lattice vertex are an opening, fully open in this initial state.

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <string_view>
#include <vector>

#include "inner/flattening.h"
#include "inner/seam_cut.h"
#include "mesh/triangle_mesh.h"

namespace castforge::inner {

struct LinkageOptions {
  /// The shortest lattice edge on the limb, mm: the paper's FDM printer realizes triangles of 8 mm
  /// edges (its linkage triangles are half that: the medial triangles).
  double edge_mm = 8.0;
};

/// Throws InputError "<path>.edge_mm = <value> ..." unless 2 <= edge_mm <= 50.
void validate(const LinkageOptions& options, std::string_view path);

struct Linkage {
  std::vector<Eigen::Vector3d> joints;                ///< mm, on the surface
  std::vector<Eigen::Vector2d> planar_joints;         ///< the same joints in the flattened plane, mm
  std::vector<std::array<uint32_t, 3>> triangles;     ///< rigid triangles (counter-clockwise in the plane)
  /// Openings: six joints around an interior lattice vertex, counter-clockwise in the plane. Consecutive
  /// joints (k, k+1) are two corners of one rigid triangle (the opening's side).
  std::vector<std::array<uint32_t, 6>> openings;
  /// Partial openings at the lattice's boundary vertices with 2 to 5 faces: their joints in
  /// counter-clockwise order, the two ends free corners (one triangle each). The planar layout keeps
  /// them from folding shut, where boundary triangles would otherwise swing into each other.
  std::vector<std::vector<uint32_t>> partial_openings;
  /// At each joint shared by two triangles, the pairs of edges that are collinear when the linkage is
  /// fully expanded: (a, joint, b) with a and b of different triangles.
  std::vector<std::array<uint32_t, 3>> straight_lines;
  std::vector<uint32_t> end_joints[2];                ///< joints held on end loop 0 and 1 (E_boundary)
  /// Boundary joints along each seam side (the stitching border follows them), in order from end 0.
  std::vector<uint32_t> seam_joints[2];
  double planar_edge_mm = 0;                          ///< the lattice's edge in the plane
  /// Of the mapped-back lattice on the limb, over the faces inside the flattened domain (those that
  /// straddle its boundary are projected onto the limb and shortened there: the ends' and seams' rows).
  double min_edge_mm = 0, max_edge_mm = 0;
  int rows = 0, columns = 0;                          ///< the lattice's extent (the paper's "PlanarRes.")
};

/// `cut` and `flattening` of the swollen limb's region; `surface` is what the joints are projected onto
/// (the region itself). Throws InputError for invalid options; Error when no lattice face fits.
Linkage buildLinkage(const SeamCut& cut, const Flattening& flattening, const LinkageOptions& options = {});

}  // namespace castforge::inner
