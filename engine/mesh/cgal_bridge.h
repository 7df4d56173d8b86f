#pragma once
// @brief Internal to castforge_mesh: the only door to CGAL. Every use of CGAL in the mesh module goes
// through cgal_bridge.cpp, the one translation unit that includes CGAL headers, so the 2-core build
// compiles CGAL's templates once and no other file pays for them.
//
//   std::vector<std::array<uint32_t, 2>> pairs = detail::cgalSelfIntersections(mesh.positions, mesh.triangles, skip);

#include <Eigen/Core>
#include <array>
#include <cstddef>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

namespace castforge::mesh::detail {

/// A polygon soup as CGAL's readers return it: points (file units) and polygons of point indices.
struct CgalSoup {
  std::vector<Eigen::Vector3d> points;
  std::vector<std::vector<std::size_t>> polygons;
};

enum class CgalFormat { kAsciiStl, kObj, kOff };

/// Parses `content` with CGAL::IO::read_STL / read_OBJ / read_OFF. Returns false where CGAL rejects
/// the text (its readers say no more than that); a CGAL exception is caught and its text put in
/// `failure`. The ASCII STL reader already merges exactly equal corners.
bool cgalReadSoup(CgalFormat format, const std::string& content, CgalSoup& soup, std::string& failure);

/// CGAL::Polygon_mesh_processing::orient_polygon_soup on `triangles`, in place: faces are reversed so
/// that every manifold edge is traversed once in each direction, and a vertex where the faces cannot
/// be oriented consistently (non-manifold) is duplicated, the copy appended to `positions`. Returns
/// the (original vertex, new copy) pairs in the order the copies were appended.
std::vector<std::pair<uint32_t, uint32_t>> cgalOrientSoup(std::vector<Eigen::Vector3d>& positions,
                                                          std::vector<std::array<uint32_t, 3>>& triangles);

/// Pairs (f, g), f < g, sorted, of triangles that intersect other than in their shared vertex or edge
/// (CGAL box intersection + exact Epick predicates, parallel with TBB). Triangles with skip[f] != 0
/// take no part (degenerate and duplicate faces, which castforge reports separately).
std::vector<std::array<uint32_t, 2>> cgalSelfIntersections(const std::vector<Eigen::Vector3d>& positions,
                                                           const std::vector<std::array<uint32_t, 3>>& triangles,
                                                           const std::vector<char>& skip);

/// Fills the holes whose boundary loops are listed in `holes` (each a closed vertex loop of boundary
/// edges, as mesh::inspectMesh traces them) by CGAL::Polygon_mesh_processing::
/// triangulate_refine_and_fair_hole: a minimal-area triangulation of the loop, refined to the density
/// of the surrounding mesh and faired (its new vertices placed to minimise curvature variation against
/// the boundary). The mesh must be manifold and consistently oriented. Existing vertices and faces
/// keep their indices; new vertices and faces are appended. Returns, per hole, whether fairing
/// succeeded (a hole that CGAL cannot fair keeps its refined, unfaired patch).
std::vector<bool> cgalFillHoles(std::vector<Eigen::Vector3d>& positions, std::vector<std::array<uint32_t, 3>>& triangles,
                                const std::vector<std::vector<uint32_t>>& holes);

/// CGAL::Polygon_mesh_processing::isotropic_remeshing of a manifold, oriented mesh to edges of about
/// `target_edge_mm`, `iterations` rounds. The boundary keeps its shape exactly: its long edges are
/// split first (split_long_edges), then its edges are protected (never flipped, collapsed or moved
/// off the boundary), so open ends and openings stay where the scan had them. Replaces the mesh.
void cgalIsotropicRemesh(std::vector<Eigen::Vector3d>& positions, std::vector<std::array<uint32_t, 3>>& triangles,
                         double target_edge_mm, int iterations);

/// CGAL's isotropic remeshing of the faces with selected[f] != 0 only, to edges of about
/// `target_edge_mm`: the selection's outline and the mesh's border edges are constrained (split or
/// collapsed along their own line, never flipped or moved off it), so the rest of the mesh keeps its
/// geometry (an outline edge split splits the outside face beside it in the same plane) and every
/// border stays on the polyline it was. Replaces the mesh (vertex and face order change).
void cgalIsotropicRemeshFaces(std::vector<Eigen::Vector3d>& positions, std::vector<std::array<uint32_t, 3>>& triangles,
                              const std::vector<char>& selected, double target_edge_mm, int iterations);

/// For each query, the index of the nearest of `points` (CGAL's kd-tree, built once; the same inputs give the
/// same answers).
std::vector<uint32_t> cgalNearestPoints(const std::vector<Eigen::Vector3d>& points, const std::vector<Eigen::Vector3d>& queries);


}  // namespace castforge::mesh::detail
