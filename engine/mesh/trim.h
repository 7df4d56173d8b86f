#pragma once
// @brief The cast region: cut a limb surface down to the open surface the cast covers (two end loops,
// any number of openings), by planes or by a per-vertex mask.
//
//   using castforge::mesh::CuttingPlane;
//   // Keep 40 mm <= z <= 220 mm: each plane keeps the side its normal points to.
//   castforge::mesh::TriangleMesh region = castforge::mesh::trimByPlanes(
//       leg, {CuttingPlane{{0, 0, 40}, {0, 0, 1}}, CuttingPlane{{0, 0, 220}, {0, 0, -1}}});
//   castforge::mesh::TriangleMesh masked = castforge::mesh::trimByMask(leg, "mask");

#include <Eigen/Core>
#include <string>
#include <vector>

#include "mesh/triangle_mesh.h"

namespace castforge::mesh {

/// A plane through `point` (mm); the half-space `normal` points to is kept. `normal` need not be unit.
struct CuttingPlane {
  Eigen::Vector3d point = Eigen::Vector3d::Zero();
  Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();
};

/// What trimming checks on its result.
enum class TrimCheck {
  kCastRegion,  ///< requireCastRegion(result): what a cast region must be
  kNone,
};

/// Cuts the mesh by each plane in turn: triangles crossing a plane are split along it (one new vertex
/// per cut edge, shared by both faces of that edge), vertex properties are linearly interpolated onto
/// the new vertices and face properties copied to the pieces. Vertices within 1e-6 x the bounding-box
/// diagonal of a plane are snapped onto it first, so no sliver triangles arise; faces lying in a plane
/// are dropped. Keeps the largest connected component (by area), drops unused vertices, then runs
/// `check`. Throws InputError for a zero or non-finite normal, when nothing is left, or when the check
/// fails.
TriangleMesh trimByPlanes(const TriangleMesh& mesh, const std::vector<CuttingPlane>& planes,
                          TrimCheck check = TrimCheck::kCastRegion);

/// Keeps the faces whose three vertices all have `property` > 0.5 (a per-vertex 0/1 mask), then the
/// largest connected component, drops unused vertices, and runs `check`. Throws InputError when the
/// property is missing, no face is kept, or the check fails.
TriangleMesh trimByMask(const TriangleMesh& mesh, const std::string& property, TrimCheck check = TrimCheck::kCastRegion);

/// Throws InputError (message starting with `context`, giving the counts found) unless the mesh is one
/// manifold connected component with at least two boundary loops: the two end loops of the limb
/// (mesh::limbAxis: the two loops whose centres lie farthest apart) and any number of openings (a
/// thumb hole, a window over a wound or a pin site), which the cast keeps open with a rim.
void requireCastRegion(const TriangleMesh& mesh, const std::string& context);

}  // namespace castforge::mesh
