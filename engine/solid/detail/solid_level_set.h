#pragma once
// @brief The cast solid's level set as CastSolidResult::level_set hands it on (to splitCast), and the
// level-set-to-mesh steps buildCastSolid and splitCast share: internal to engine/solid, because it
// names OpenVDB types, which public headers keep out.

#include <openvdb/openvdb.h>

#include <cstddef>
#include <utility>

#include "mesh/triangle_mesh.h"

namespace castforge::solid {

/// phi of docs/cast-solid.md: mm, negative inside Q, active on the narrow band of the mid-surface
/// (all of Q's interior and 3 voxels outside), inactive voxels positive (outside); index (i, j, k) at
/// world voxel_size_mm * (i, j, k). Crumbs the mesh dropped are still in it.
struct SolidLevelSet {
  openvdb::FloatGrid::ConstPtr grid;
  double voxel_size_mm = 0;
};

namespace detail {

/// The zero level of `grid` (world coordinates): OpenVDB's dual marching cubes at adaptivity 0 (quads
/// only, welded, manifold; `relax_disoriented` as volumeToMesh's relaxDisorientedTriangles), each
/// quad split along its shorter diagonal (better-shaped triangles on curved parts), oriented outward
/// (positive volume: OpenVDB's winding is consistent over the whole surface, so one global decision).
mesh::TriangleMesh polygonizeLevelSet(const openvdb::FloatGrid& grid, bool relax_disoriented);

/// Volume enclosed by a closed mesh (divergence theorem, about its first vertex, Kahan-summed: ~10^6
/// terms of both signs), mm^3; negative for an inward-oriented one.
double signedVolume(const mesh::TriangleMesh& m);

/// Removes the vertex-connected pieces enclosing less than `min_volume` (mm^3) and the vertices only
/// they used; returns (pieces removed, their volume).
std::pair<std::size_t, double> dropSmallPieces(mesh::TriangleMesh& m, double min_volume);

}  // namespace detail
}  // namespace castforge::solid
