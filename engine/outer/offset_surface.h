#pragma once
// @brief The outer layer's target surface S_o (the consistently-fitting paper's sections 4 and 6):
// the cast region offset outward by the inner layer's thickness (1 mm), on the region's own
// triangulation or isotropically remeshed, with the region's vertex fields carried over.
//
//   OffsetSurface s = offsetSurface(region, {.offset_mm = 1.0});
//   s.surface;   // S_o: same ends and openings as the region, 1 mm outside it
//
// Each vertex moves along its normal (area-weighted, averaged twice over its ring) until its distance
// to the region is the offset: it lands on the region's offset level set {x : d(x, S) = h} on the
// outer side (where the surface is concave the plain step lands closer than h, and the vertex goes
// on). Faces that still cross (CGAL's self-intersection test: a ragged cut end, a sharp fold) get
// their vertices' directions averaged again, two rings around, until none does (at most 8 rounds;
// an error after that). Remeshing (CGAL isotropic remeshing, boundary kept) follows when a face count
// is given, and the fields are interpolated from the closest point.

#include <cstddef>
#include <string_view>

#include "mesh/triangle_mesh.h"

namespace castforge::outer {

struct OffsetSurfaceOptions {
  double offset_mm = 1.0;        ///< the inner layer's thickness (the paper prints it 1 mm thick)
  /// Remesh S_o to about this many triangles, within 5 % where six tries reach it (the
  /// closest count otherwise) (0: keep the
  /// region's triangulation).
  std::size_t target_faces = 0;
  int remesh_iterations = 3;
};

/// Throws InputError "<path>.<field> = <value> ..." for a non-positive offset or iterations below 1.
void validate(const OffsetSurfaceOptions& options, std::string_view path);

struct OffsetSurface {
  mesh::TriangleMesh surface;         ///< S_o with the region's vertex properties (interpolated)
  double min_distance_mm = 0, max_distance_mm = 0;  ///< of S_o's vertices to the region
  std::size_t corrected_vertices = 0; ///< vertices the normal step left closer than the offset
  std::size_t self_intersecting_pairs = 0;  ///< of S_o at the first placement (before the repair rounds)
  int repair_rounds = 0;              ///< rounds of direction smoothing that removed them
  std::size_t collapsed_edges = 0;    ///< region edges below 1 % of the offset, collapsed first (mesh::collapseShortEdges)
  bool remeshed = false;
  double ms = 0;
};

/// Throws InputError for invalid options or an invalid region; Error when S_o intersects itself (a
/// fold in the scan sharper than the offset: the scan needs smoothing there).
OffsetSurface offsetSurface(const mesh::TriangleMesh& region, const OffsetSurfaceOptions& options = {});

}  // namespace castforge::outer
