#pragma once
// @brief The automatic cast region of a limb scan: two cuts perpendicular to the limb axis that drop
// a margin of the length at each end, so that closed ends (a foot, a stump) and ragged scan borders
// go and an open surface with two end loops (and any openings of the scan between them) stays.
//
//   LimbRegion r = limbRegion(scan, 0.08);   // r.mesh: the tube; r.report: what was cut

#include <string>

#include "mesh/triangle_mesh.h"

namespace castforge::mesh {

struct LimbRegion {
  TriangleMesh mesh;     ///< the cast region, checked by requireCastRegion
  std::string report;    ///< "region auto: axis (...), length ... mm; cut ... mm off each end; kept ... of ... triangles"
};

/// Cuts `margin_fraction` (in [0, 0.4)) of the scan's length along its limb axis (mesh::limbAxis)
/// off each end.
/// Throws InputError when the margin is out of range or the result is not a cast region (requireCastRegion).
LimbRegion limbRegion(const TriangleMesh& scan, double margin_fraction);

}  // namespace castforge::mesh
