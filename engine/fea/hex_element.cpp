#include "fea/hex_element.h"

#include <cmath>

#include "core/error.h"
#include "core/text.h"

namespace castforge::fea {

namespace {

/// Derivatives of the 8 trilinear shape functions of the unit cube at local point xi, as a 3x8 matrix
/// (row = axis of the derivative, column = corner).
Eigen::Matrix<double, 3, 8> shapeGradients(const Eigen::Vector3d& xi) {
  Eigen::Matrix<double, 3, 8> g;
  for (int c = 0; c < 8; ++c) {
    const IntCoord o = cornerOffset(c);
    double f[3], df[3];
    for (int d = 0; d < 3; ++d) {
      f[d] = o[d] ? xi[d] : 1 - xi[d];
      df[d] = o[d] ? 1 : -1;
    }
    g(0, c) = df[0] * f[1] * f[2];
    g(1, c) = f[0] * df[1] * f[2];
    g(2, c) = f[0] * f[1] * df[2];
  }
  return g;
}

/// The 6x24 strain-displacement matrix for shape-function gradients g (Voigt xx, yy, zz, xy, yz, xz).
Eigen::Matrix<double, 6, 24> strainMatrix(const Eigen::Matrix<double, 3, 8>& g) {
  Eigen::Matrix<double, 6, 24> B = Eigen::Matrix<double, 6, 24>::Zero();
  for (int c = 0; c < 8; ++c) {
    const double gx = g(0, c), gy = g(1, c), gz = g(2, c);
    B(0, 3 * c + 0) = gx;
    B(1, 3 * c + 1) = gy;
    B(2, 3 * c + 2) = gz;
    B(3, 3 * c + 0) = gy, B(3, 3 * c + 1) = gx;
    B(4, 3 * c + 1) = gz, B(4, 3 * c + 2) = gy;
    B(5, 3 * c + 0) = gz, B(5, 3 * c + 2) = gx;
  }
  return B;
}

}  // namespace

Eigen::Matrix<double, 6, 6> isotropicElasticity(double youngs_modulus, double poisson_ratio) {
  if (!(poisson_ratio > -1 && poisson_ratio < 0.5))
    throw InputError("material: poisson_ratio = " + formatNumber(poisson_ratio) + " is outside (-1, 0.5)");
  const double E = youngs_modulus, nu = poisson_ratio;
  const double lambda = E * nu / ((1 + nu) * (1 - 2 * nu)), mu = E / (2 * (1 + nu));
  Eigen::Matrix<double, 6, 6> D = Eigen::Matrix<double, 6, 6>::Zero();
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) D(i, j) = lambda;
    D(i, i) = lambda + 2 * mu;
    D(3 + i, 3 + i) = mu;
  }
  return D;
}

Eigen::Matrix<double, 24, 24> unitHexStiffness(double poisson_ratio) {
  const Eigen::Matrix<double, 6, 6> D = isotropicElasticity(1.0, poisson_ratio);
  const double a = 0.5 - 0.5 / std::sqrt(3.0), b = 0.5 + 0.5 / std::sqrt(3.0);
  Eigen::Matrix<double, 24, 24> K = Eigen::Matrix<double, 24, 24>::Zero();
  for (int q = 0; q < 8; ++q) {
    const IntCoord o = cornerOffset(q);
    const Eigen::Vector3d xi(o[0] ? b : a, o[1] ? b : a, o[2] ? b : a);
    const Eigen::Matrix<double, 6, 24> B = strainMatrix(shapeGradients(xi));
    // Gauss weight 1/8 on the unit cube, det J = 1; coefficient-based products (no GEMM kernels).
    const Eigen::Matrix<double, 24, 6> BtD = B.transpose().lazyProduct(D);
    K.noalias() += 0.125 * BtD.lazyProduct(B);
  }
  return 0.5 * (K + K.transpose());  // exactly symmetric
}

Eigen::Matrix<double, 6, 24> unitHexCentreStrain() { return strainMatrix(shapeGradients(Eigen::Vector3d::Constant(0.5))); }

double vonMises(const Vector6d& s) {
  const double dxy = s[0] - s[1], dyz = s[1] - s[2], dzx = s[2] - s[0];
  return std::sqrt(0.5 * (dxy * dxy + dyz * dyz + dzx * dzx) + 3 * (s[3] * s[3] + s[4] * s[4] + s[5] * s[5]));
}

Eigen::Matrix<double, 24, 24> childProlongation(int child) {
  CASTFORGE_ASSERT(child >= 0 && child < 8, "child position out of range");
  const IntCoord oc = cornerOffset(child);
  Eigen::Matrix<double, 24, 24> P = Eigen::Matrix<double, 24, 24>::Zero();
  for (int a = 0; a < 8; ++a) {  // fine corner, at (oc + offset(a)) / 2 in coarse local coordinates
    const IntCoord oa = cornerOffset(a);
    for (int b = 0; b < 8; ++b) {  // coarse corner
      const IntCoord ob = cornerOffset(b);
      double w = 1;
      for (int d = 0; d < 3; ++d) {
        const double t = 0.5 * (oc[d] + oa[d]);
        w *= ob[d] ? t : 1 - t;
      }
      for (int d = 0; d < 3; ++d) P(3 * a + d, 3 * b + d) = w;
    }
  }
  return P;
}

}  // namespace castforge::fea
