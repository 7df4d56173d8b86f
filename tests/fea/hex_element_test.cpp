#include "fea/hex_element.h"

#include <gtest/gtest.h>

#include <cmath>

#include "core/error.h"
#include "fea_test_grids.h"

using namespace castforge;
using namespace castforge::fea;

namespace {

/// Nodal values (24, DOF order of voxel_grid.h) of the linear field u(x) = G x on the unit cube.
Eigen::Matrix<double, 24, 1> linearField(const Eigen::Matrix3d& G) {
  Eigen::Matrix<double, 24, 1> u;
  for (int c = 0; c < 8; ++c) {
    const IntCoord o = cornerOffset(c);
    u.segment<3>(3 * c) = G * Eigen::Vector3d(o[0], o[1], o[2]);
  }
  return u;
}

/// The displacement gradient of a Voigt strain (engineering shears), symmetric.
Eigen::Matrix3d gradientOf(const Vector6d& e) {
  Eigen::Matrix3d G;
  G << e[0], e[3] / 2, e[5] / 2, e[3] / 2, e[1], e[4] / 2, e[5] / 2, e[4] / 2, e[2];
  return G;
}

}  // namespace

TEST(HexElement, unit_stiffness_is_symmetric_and_annihilates_rigid_motions) {
  const auto K = unitHexStiffness(0.36);
  EXPECT_LT(test::maxAbs(K - K.transpose()), 1e-15);
  const double scale = test::maxAbs(K);
  for (int d = 0; d < 3; ++d) {  // translations
    Eigen::Matrix<double, 24, 1> u = Eigen::Matrix<double, 24, 1>::Zero();
    for (int c = 0; c < 8; ++c) u[3 * c + d] = 1;
    EXPECT_LT(test::maxAbs(K * u), 1e-14 * scale) << "translation " << d;
  }
  for (int d = 0; d < 3; ++d) {  // rotations: u = w x x
    Eigen::Matrix3d W = Eigen::Matrix3d::Zero();
    const int a = (d + 1) % 3, b = (d + 2) % 3;
    W(a, b) = -1, W(b, a) = 1;
    EXPECT_LT(test::maxAbs(K * linearField(W)), 1e-14 * scale) << "rotation " << d;
  }
}

TEST(HexElement, unit_stiffness_gives_the_exact_energy_of_uniform_strains) {
  // Trilinear elements reproduce linear fields, and 2x2x2 Gauss integration is exact for them, so
  // u_a^T K u_b = eps_a^T D eps_b on the unit cube for every pair of uniform strain states.
  for (const double nu : {0.0, 0.36, 0.49}) {
    const auto K = unitHexStiffness(nu);
    const auto D = isotropicElasticity(1.0, nu);
    for (int a = 0; a < 6; ++a)
      for (int b = 0; b < 6; ++b) {
        const Vector6d ea = Vector6d::Unit(a), eb = Vector6d::Unit(b);
        const double energy = test::dot(linearField(gradientOf(ea)), K * linearField(gradientOf(eb)));
        EXPECT_NEAR(energy, test::dot(ea, D * eb), 1e-13) << "nu " << nu << " strains " << a << ", " << b;
      }
  }
}

TEST(HexElement, centre_strain_of_a_linear_field_is_its_strain) {
  Vector6d e;
  e << 1e-3, -2e-4, 3e-4, 5e-4, -6e-4, 7e-4;
  Eigen::Matrix3d G = gradientOf(e);
  G(0, 1) += 0.01, G(1, 0) -= 0.01;  // plus a rotation, which has no strain
  const Vector6d strain = unitHexCentreStrain() * linearField(G);
  EXPECT_LT(test::maxAbs(strain - e), 1e-15);
}

TEST(HexElement, von_mises_of_uniaxial_and_shear_stress) {
  Vector6d s = Vector6d::Zero();
  s[2] = 12;
  EXPECT_NEAR(vonMises(s), 12, 1e-12);
  s.setZero();
  s[4] = 5;
  EXPECT_NEAR(vonMises(s), 5 * std::sqrt(3.0), 1e-12);
  s.setConstant(0);
  s.head<3>().setConstant(-7);  // hydrostatic
  EXPECT_NEAR(vonMises(s), 0, 1e-12);
}

TEST(HexElement, child_prolongation_interpolates_linear_fields_exactly) {
  Eigen::Matrix3d G;
  G << 0.3, -0.2, 0.5, 0.1, 0.7, -0.4, 0.2, 0.6, -0.1;
  const Eigen::Vector3d t(0.25, -1.5, 2);
  for (int child = 0; child < 8; ++child) {
    const IntCoord oc = cornerOffset(child);
    Eigen::Matrix<double, 24, 1> coarse, fine;
    for (int c = 0; c < 8; ++c) {
      const IntCoord o = cornerOffset(c);
      coarse.segment<3>(3 * c) = G * (2.0 * Eigen::Vector3d(o[0], o[1], o[2])) + t;  // coarse edge 2
      fine.segment<3>(3 * c) = G * Eigen::Vector3d(oc[0] + o[0], oc[1] + o[1], oc[2] + o[2]) + t;
    }
    EXPECT_LT(test::maxAbs(childProlongation(child) * coarse - fine), 1e-14) << "child " << child;
  }
}

TEST(HexElement, rejects_a_poisson_ratio_outside_the_physical_range) {
  EXPECT_THROW(unitHexStiffness(0.5), InputError);
  EXPECT_THROW(unitHexStiffness(-1.0), InputError);
  EXPECT_THROW(isotropicElasticity(1.0, std::nan("")), InputError);
}
