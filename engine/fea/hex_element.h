#pragma once
// @brief The 8-node trilinear hexahedron of the voxel FEA: isotropic elasticity matrix, strain at the
// element centre, von Mises stress, and the trilinear prolongation of 2x2x2 coarsening.
//
//   auto K = castforge::fea::unitHexStiffness(0.36);            // voxel_grid.h: E = 1, edge 1
//   Eigen::Matrix<double, 24, 24> Ke = E * h * K;              // voxel of edge h (mm), modulus E (MPa)
//   Vector6d strain = unitHexCentreStrain() * u_e / h;         // u_e: the element's 24 DOFs (mm)
//   Vector6d stress = isotropicElasticity(E, nu) * strain;     // MPa
//   double s = vonMises(stress);
//
// Voigt order everywhere: (xx, yy, zz, xy, yz, xz), shear strains as engineering strains
// (gamma = 2 epsilon). Local corner c of an element is at offset ((c & 1), (c >> 1) & 1, (c >> 2) & 1),
// DOFs ordered (corner 0: x, y, z), (corner 1: x, y, z), ... as in voxel_grid.h.

#include <Eigen/Core>

#include "fea/voxel_grid.h"

namespace castforge::fea {

using Vector6d = Eigen::Matrix<double, 6, 1>;

/// The 6x6 isotropic elasticity matrix D (stress = D strain) for modulus E and Poisson ratio nu.
Eigen::Matrix<double, 6, 6> isotropicElasticity(double youngs_modulus, double poisson_ratio);

/// The 6x24 strain-displacement matrix B of the unit cube at its centre: strain = B u_e / h for an
/// element of edge h.
Eigen::Matrix<double, 6, 24> unitHexCentreStrain();

/// Von Mises equivalent stress of a Voigt stress vector (same units as the stress).
double vonMises(const Vector6d& stress);

/// The trilinear prolongation from a coarse element (edge 2h) to its child element `child` in 0..7
/// (edge h, at offset ((child & 1), (child >> 1) & 1, (child >> 2) & 1) * h inside the coarse one):
/// u_child = P u_coarse, both in the 24-DOF order. Entries are products of 1, 1/2 and 1/4 (exact in
/// binary floating point).
Eigen::Matrix<double, 24, 24> childProlongation(int child);

/// Local corner offset of corner c in 0..7 (0 or 1 per axis).
inline IntCoord cornerOffset(int c) { return {c & 1, (c >> 1) & 1, (c >> 2) & 1}; }

}  // namespace castforge::fea
