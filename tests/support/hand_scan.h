#pragma once
// @brief A closed hand-wrist-forearm surface as a scanner gives it (one closed skin, no cut ends), for
// the automatic cast region's tests: a distal radius fracture's scan, which no sample body part is.
//
//   mesh::TriangleMesh hand = test::closedHandScan();   // mm, elbow at z ~ -36, fingertips at z ~ 358

#include "mesh/triangle_mesh.h"

namespace castforge::test {

/// The zero level of a union of rounded primitives, polygonized by OpenVDB on a `voxel_mm` grid,
/// oriented outward, one closed manifold component:
/// - forearm: a round cone along +z from the elbow (z 0, radius 36 mm) to the wrist (z 190, 26 mm),
///   elliptical (x 1.15, y 0.85: wider radio-ulnar than dorso-palmar);
/// - palm: a rounded box 84 x 34 x 92 mm, z 194 to 286, blended into the wrist;
/// - four fingers: capsules of radius 7.5 mm at x = -27, -9, 9, 27 (3 mm apart), z 278 to 350;
/// - thumb: a round cone from its base on the radial side (30, -6, 205), radius 11, to its tip
///   (72, -16, 290), radius 9: apart from the palm distal to z ~ 255.
/// A plane across the limb at 8 % of its length from the fingertips cuts four fingers; one through the
/// distal palm cuts the palm and the thumb apart (a thumb opening).
mesh::TriangleMesh closedHandScan(double voxel_mm = 1.5);

}  // namespace castforge::test
