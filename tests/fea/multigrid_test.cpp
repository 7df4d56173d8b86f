#include "fea/multigrid.h"

#include <gtest/gtest.h>

#include <random>

#include "core/error.h"
#include "core/random.h"
#include "fea_test_grids.h"

using namespace castforge;
using namespace castforge::fea;

namespace {

/// About 80% of a 9 x 7 x 6 box (seeded): holes and thin parts, so coarse voxels have 1 to 8 children.
VoxelGrid holeyGrid(uint64_t seed) {
  std::mt19937_64 rng(seed);
  VoxelGrid out;
  out.voxel_size_mm = 1;
  for (const auto& v : test::boxGrid(9, 7, 6, 1).voxels)
    if (unitInterval(rng) < 0.8 || v[0] == 0) out.voxels.push_back(v), out.youngs_scale.push_back(float(0.5 + unitInterval(rng)));
  return out;
}

/// The nodes with x <= 2 fixed (so that the coarse nodes at x = 0 have only fixed fine dependents),
/// plus random single DOFs elsewhere.
std::vector<uint8_t> someFixed(const HexLevel& level, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::vector<uint8_t> mask(level.nodeCount(), 0);
  for (std::size_t n = 0; n < level.nodeCount(); ++n) {
    if (level.node_coords[n][0] <= 2) mask[n] = 7;
    else if (unitInterval(rng) < 0.05) mask[n] = uint8_t(1u << (rng() % 3));
  }
  return mask;
}

/// The masked prolongation P~ = M_fine P from level l + 1 to level l, assembled.
Eigen::SparseMatrix<double> maskedProlongation(const Multigrid& mg, std::size_t l) {
  const MultigridLevel& fine = mg.level(l);
  const auto& mask = fine.op->fixedMask();
  std::vector<Eigen::Triplet<double>> t;
  for (std::size_t n = 0; n < fine.hex.nodeCount(); ++n)
    for (uint32_t k = fine.prolong_offsets[n]; k < fine.prolong_offsets[n + 1]; ++k)
      for (int d = 0; d < 3; ++d)
        if (!(mask[n] >> d & 1)) t.emplace_back(int(3 * n + d), int(3 * fine.prolong_nodes[k] + d), fine.prolong_weights[k]);
  Eigen::SparseMatrix<double> P(int(fine.dofCount()), int(mg.level(l + 1).dofCount()));
  P.setFromTriplets(t.begin(), t.end());
  return P;
}

MultigridOptions threeLevels() {
  MultigridOptions o;
  o.levels = 3;
  return o;
}

}  // namespace

TEST(Multigrid, per_element_galerkin_equals_the_assembled_triple_product) {
  Multigrid mg(buildHexLevel(holeyGrid(1)), Material{}, threeLevels());
  ASSERT_EQ(mg.levelCount(), 3u);
  mg.setConstraints(someFixed(mg.level(0).hex, 2));
  for (std::size_t l = 0; l + 1 < mg.levelCount(); ++l) {
    const Eigen::SparseMatrix<double> A = assembleStiffness(*mg.level(l).op);
    const Eigen::SparseMatrix<double> P = maskedProlongation(mg, l);
    const Eigen::MatrixXd G = Eigen::MatrixXd(Eigen::SparseMatrix<double>(P.transpose() * A * P));
    const Eigen::MatrixXd Ac = Eigen::MatrixXd(assembleStiffness(*mg.level(l + 1).op));
    const auto& coarse_mask = mg.level(l + 1).op->fixedMask();
    double scale = 0;
    for (Eigen::Index i = 0; i < G.size(); ++i) scale = std::max(scale, std::abs(G.data()[i]));
    double worst = 0;
    std::size_t fixed_coarse = 0;
    for (Eigen::Index i = 0; i < G.rows(); ++i) {
      const bool fi = coarse_mask[i / 3] >> (i % 3) & 1;
      fixed_coarse += fi;
      // A coarse DOF is fixed exactly when no free fine DOF depends on it (its column of P~ is zero).
      EXPECT_EQ(fi, P.col(int(i)).norm() == 0) << "level " << l + 1 << " DOF " << i;
      for (Eigen::Index j = 0; j < G.cols(); ++j) {
        const bool fj = coarse_mask[j / 3] >> (j % 3) & 1;
        const double expected = (fi || fj) ? (i == j ? 1.0 : 0.0) : G(i, j);
        if (fi || fj) {
          EXPECT_EQ(G(i, j), 0.0);  // the triple product has zero rows there
        }
        worst = std::max(worst, std::abs(Ac(i, j) - expected) / ((fi || fj) ? 1.0 : scale));
      }
    }
    // Coarse matrices are stored as floats: exact up to float rounding of each entry.
    EXPECT_LT(worst, 1e-6) << "level " << l + 1;
    std::printf("level %zu: %td DOFs, %zu fixed, max |A_c - P~^T A P~| / max|entry| = %.2e\n", l + 1, G.rows(),
                fixed_coarse, worst);
  }
}

TEST(Multigrid, vcycle_is_a_symmetric_positive_definite_operator) {
  Multigrid mg(buildHexLevel(holeyGrid(5)), Material{}, threeLevels());
  mg.setConstraints(someFixed(mg.level(0).hex, 6));
  const std::size_t n = mg.level(0).dofCount();
  const auto& mask = mg.level(0).op->fixedMask();
  std::mt19937_64 rng(7);
  std::vector<float> a(n), b(n), Ba(n), Bb(n);
  for (std::size_t i = 0; i < n; ++i) {
    const bool fixed = mask[i / 3] >> (i % 3) & 1;
    a[i] = fixed ? 0.0f : float(2 * unitInterval(rng) - 1);
    b[i] = fixed ? 0.0f : float(2 * unitInterval(rng) - 1);
  }
  mg.vcycle(a.data(), Ba.data());
  mg.vcycle(b.data(), Bb.data());
  double aBb = 0, bBa = 0, aBa = 0, norm = 0;
  for (std::size_t i = 0; i < n; ++i) aBb += a[i] * Bb[i], bBa += b[i] * Ba[i], aBa += a[i] * Ba[i], norm += std::abs(a[i] * Bb[i]);
  EXPECT_LT(std::abs(aBb - bBa), 1e-5 * norm);
  EXPECT_GT(aBa, 0);
  for (std::size_t i = 0; i < n; ++i)
    if (mask[i / 3] >> (i % 3) & 1) {
      EXPECT_EQ(Ba[i], 0.0f);
    }
}

TEST(Multigrid, lanczos_estimates_the_largest_eigenvalue_of_the_jacobi_preconditioned_operator) {
  Multigrid mg(buildHexLevel(holeyGrid(9)), Material{}, threeLevels());
  mg.setConstraints(someFixed(mg.level(0).hex, 10));
  for (std::size_t l = 0; l + 1 < mg.levelCount(); ++l) {
    // Reference: 2000 power iterations on D^-1 A (double, assembled).
    const Eigen::SparseMatrix<double> A = assembleStiffness(*mg.level(l).op);
    Eigen::VectorXd dinv(A.rows()), v = Eigen::VectorXd::Ones(A.rows());
    for (int i = 0; i < A.rows(); ++i) dinv[i] = 1 / A.coeff(i, i);
    double lambda = 0;
    for (int it = 0; it < 2000; ++it) {
      const Eigen::VectorXd w = dinv.cwiseProduct(A * v);
      lambda = test::norm(w) / test::norm(v);
      v = w / test::norm(w);
    }
    const double estimate = mg.level(l).lambda_max;
    std::printf("level %zu: lambda_max(D^-1 A) = %.4f, Lanczos estimate %.4f\n", l, lambda, estimate);
    EXPECT_GT(estimate, 0.9 * lambda);
    EXPECT_LT(estimate, 1.001 * lambda);
  }
}

TEST(Multigrid, automatic_levels_stop_at_the_coarsest_size) {
  MultigridOptions o;
  o.coarsest_max_dofs = 200;
  Multigrid mg(buildHexLevel(test::boxGrid(16, 8, 8, 1)), Material{}, o);
  EXPECT_LE(mg.level(mg.levelCount() - 1).dofCount(), 200u);
  EXPECT_GT(mg.level(mg.levelCount() - 2).dofCount(), 200u);
  for (std::size_t l = 1; l < mg.levelCount(); ++l) {
    EXPECT_DOUBLE_EQ(mg.level(l).hex.element_size_mm, 2 * mg.level(l - 1).hex.element_size_mm);
    EXPECT_EQ(mg.level(l).children.size(), 8 * mg.level(l).hex.elementCount());
  }
  EXPECT_THROW(Multigrid(buildHexLevel(test::boxGrid(2, 2, 2, 1)), Material{}, MultigridOptions{.smoothing_steps = 0}),
               InputError);
}
