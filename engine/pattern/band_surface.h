#pragma once
// @brief The band surface P of a Hollowed Voronoi Tessellation as a mesh: the geodesic distance of
// every vertex to the cell boundary, and P = {x : distance(x) < r} cut out of the surface along the
// iso-line distance = r (marching triangles). This is the cast's material before extrusion.
//
//   castforge::pattern::GeodesicVoronoiSolver solver(region, {});
//   std::vector<float> d = castforge::pattern::cellBoundaryDistance(solver, region, result.tessellation.face_cell);
//   castforge::mesh::TriangleMesh band = castforge::pattern::cutBandSurface(region, result.tessellation.face_cell, d, 1.5);
//   // band.vertex_properties["distance"] (mm), band.face_properties["cell"]
//
// Lengths are mm. The per-triangle band flag of PatternResult (Eq. 3 at the centroid, what the Lloyd
// loop optimizes) and this surface describe the same set; this one follows the iso-line inside each
// triangle instead of keeping or dropping whole triangles. Method and accuracy: docs/pattern.md.

#include <cstdint>
#include <vector>

#include "mesh/triangle_mesh.h"
#include "pattern/geodesic_voronoi.h"

namespace castforge::pattern {

/// Per-vertex geodesic distance (mm) to the cell boundary: the union of the mesh edges between faces
/// of different cells (any two of an edge's faces, so non-manifold edges count too) and of the mesh's
/// own boundary edges (one face), so the cut ends of a tube get a rim. Vertices on those edges get 0;
/// the rest is propagated by `solver.solveFromValues` (plane-wave updates: exact for a straight
/// boundary, see docs/geodesic-voronoi.md). +inf where no boundary is reachable (a closed component
/// lying in one cell).
/// @param solver     built for `mesh`
/// @param face_cell  #F cell id per face
/// @return           #V distances, mm
/// Throws InputError when face_cell does not have one entry per face.
std::vector<float> cellBoundaryDistance(GeodesicVoronoiSolver& solver, const mesh::TriangleMesh& mesh,
                                        const std::vector<uint32_t>& face_cell);

/// The band surface P = {x : distance(x) < r} as an open triangle mesh. The distance is interpolated
/// linearly along each edge; a face with every corner below r is kept whole, one with none below r is
/// dropped, and a face the iso-line crosses is cut there (one triangle, or a quad split along its
/// shorter diagonal). The crossing on an edge is one vertex shared by all faces of that edge, so P is
/// welded, and manifold where the input is; corners within 1e-6 r of r are snapped onto the iso-line
/// so no sliver triangles arise. Faces keep their orientation.
/// Properties of the result: every vertex property of `mesh` linearly interpolated onto the crossings,
/// plus "distance" (mm, r on the cut); every face property of `mesh` copied from the source face, plus
/// "cell" (the source face's cell id, as a double). Unused vertices are dropped.
/// @param face_cell        #F cell id per face
/// @param vertex_distance  #V mm, e.g. from cellBoundaryDistance
/// @param r                band half-width, mm, > 0
/// Throws InputError for wrong sizes, a non-positive r, or a NaN or negative distance.
mesh::TriangleMesh cutBandSurface(const mesh::TriangleMesh& mesh, const std::vector<uint32_t>& face_cell,
                                  const std::vector<float>& vertex_distance, double r);

}  // namespace castforge::pattern
