#pragma once
// @brief The automatic cast region of a limb scan: two cuts perpendicular to the limb axis that drop
// a margin of the length at each end, so that closed ends (a foot, a stump, a hand) and ragged scan
// borders go and an open surface with two end loops (and any openings between them) stays.
//
//   LimbRegion r = limbRegion(scan, 0.08);   // r.mesh: the region; r.report: what was cut
//
// Each end's plane must cut the limb in one place: of the loops it leaves (those with most of their
// length in the plane), exactly one, the end loop, is at least half as long as the longest of both
// planes' loops; the shorter ones are openings (a thumb cut apart from the palm). A plane that leaves
// no such loop (it crosses the fingers) or several (it crosses two toes' worth of ragged border, a
// fork) is moved towards the middle in steps of 2 % of the length until one does, up to 40 %.

#include <string>

#include "mesh/triangle_mesh.h"

namespace castforge::mesh {

struct LimbRegion {
  TriangleMesh mesh;     ///< the cast region, checked by requireCastRegion
  std::string report;    ///< "region auto: axis (...), length ... mm; cut ... mm off each end; kept ... of ... triangles"
  double first_cut_fraction = 0;   ///< of the length, cut at the end the axis starts from
  double second_cut_fraction = 0;  ///< ... at the end it points to
  std::size_t openings = 0;        ///< loops besides the two end loops (scan's own and the planes' short ones)
};

/// Cuts `margin_fraction` (in [0, 0.4)) of the scan's length along its limb axis (mesh::limbAxis)
/// off each end, moving a plane inward as above where it does not cut the limb in one place.
/// Throws InputError when the margin is out of range, when no plane up to 40 % of the length cuts
/// the limb in one place (naming the end and what its planes found), or when the result is not a cast
/// region (requireCastRegion).
LimbRegion limbRegion(const TriangleMesh& scan, double margin_fraction);

}  // namespace castforge::mesh
