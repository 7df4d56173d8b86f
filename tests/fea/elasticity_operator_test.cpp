#include "fea/elasticity_operator.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <random>

#include "core/error.h"
#include "core/random.h"
#include "fea/hex_element.h"
#include "fea_test_grids.h"

using namespace castforge;
using namespace castforge::fea;

namespace {

/// About 70% of a 7 x 5 x 4 box (seeded), with per-voxel moduli in [0.5, 2].
VoxelGrid irregularGrid(uint64_t seed) {
  std::mt19937_64 rng(seed);
  VoxelGrid g = test::boxGrid(7, 5, 4, 0.75);
  VoxelGrid out;
  out.voxel_size_mm = g.voxel_size_mm;
  out.origin_mm = Eigen::Vector3d(1, -2, 0.5);
  for (const auto& v : g.voxels)
    if (unitInterval(rng) < 0.7) out.voxels.push_back(v), out.youngs_scale.push_back(float(0.5 + 1.5 * unitInterval(rng)));
  return out;
}

std::vector<uint8_t> randomFixed(std::size_t nodes, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::vector<uint8_t> mask(nodes, 0);
  for (auto& m : mask)
    if (unitInterval(rng) < 0.15) m = uint8_t(1 + rng() % 7);
  return mask;
}

Eigen::VectorXd randomVector(std::size_t n, uint64_t seed) {
  std::mt19937_64 rng(seed);
  Eigen::VectorXd v(n);
  for (std::size_t i = 0; i < n; ++i) v[i] = 2 * unitInterval(rng) - 1;
  return v;
}

}  // namespace

TEST(ElasticityOperator, matrix_free_apply_matches_the_assembled_matrix) {
  const VoxelGrid grid = irregularGrid(3);
  const HexLevel level = buildHexLevel(grid);
  const Material pla;
  const auto fixed = randomFixed(level.nodeCount(), 4);
  const auto op = ElasticityOperator::finest(level, pla, fixed);
  const Eigen::SparseMatrix<double> A = assembleStiffness(op);
  ASSERT_EQ(std::size_t(A.rows()), op.dofCount());
  EXPECT_LT((Eigen::SparseMatrix<double>(A.transpose()) - A).norm(), 1e-12 * A.norm());

  const Eigen::VectorXd u = randomVector(op.dofCount(), 5);
  const Eigen::VectorXd expected = A * u;
  Eigen::VectorXd y(op.dofCount());
  op.apply(u.data(), y.data());
  EXPECT_LT(test::norm(y - expected), 1e-10 * test::norm(expected));

  // float: entries and sums rounded to float
  const Eigen::VectorXf uf = u.cast<float>();
  Eigen::VectorXf yf(op.dofCount());
  op.apply(uf.data(), yf.data());
  EXPECT_LT(test::norm(yf.cast<double>() - expected), 1e-5 * test::norm(expected));

  // fixed DOFs: identity rows
  for (std::size_t n = 0; n < level.nodeCount(); ++n)
    for (int d = 0; d < 3; ++d)
      if (fixed[n] >> d & 1) {
        EXPECT_EQ(y[3 * n + d], u[3 * n + d]);
      }

  const std::vector<double> diag = op.diagonal();
  for (int i = 0; i < A.rows(); ++i) EXPECT_NEAR(diag[i], A.coeff(i, i), 1e-9 * std::abs(A.coeff(i, i)));
}

TEST(ElasticityOperator, coarse_level_with_explicit_matrices_matches_its_assembly) {
  const VoxelGrid grid = irregularGrid(8);
  const HexLevel level = buildHexLevel(grid);
  // Element matrices: the finest ones, perturbed per element (still symmetric) and rounded to float.
  const auto unit = unitHexStiffness(0.3);
  std::vector<float> mats(576 * level.elementCount());
  for (std::size_t e = 0; e < level.elementCount(); ++e)
    for (int i = 0; i < 24; ++i)
      for (int j = 0; j < 24; ++j) mats[576 * e + 24 * i + j] = float((1 + 0.1 * double(e % 5)) * unit(i, j) * (i == j ? 1.5 : 1.0));
  const auto op = ElasticityOperator::withElementMatrices(level, mats, randomFixed(level.nodeCount(), 9));
  const Eigen::SparseMatrix<double> A = assembleStiffness(op);
  const Eigen::VectorXd u = randomVector(op.dofCount(), 10);
  Eigen::VectorXd y(op.dofCount());
  op.apply(u.data(), y.data());
  const Eigen::VectorXd Au = A * u;
  // The block rows hold each sum of element entries rounded once to float: ~1e-7 relative.
  EXPECT_LT(test::norm(y - Au), 1e-6 * test::norm(Au));
}

TEST(ElasticityOperator, unconstrained_stiffness_has_the_rigid_motions_as_null_space) {
  const VoxelGrid grid = irregularGrid(11);
  const HexLevel level = buildHexLevel(grid);
  const auto op = ElasticityOperator::finest(level, Material{}, {});
  Eigen::VectorXd u(op.dofCount()), y(op.dofCount());
  const Eigen::Vector3d w(0.3, -0.5, 0.2), t(1, 2, 3);
  for (std::size_t n = 0; n < level.nodeCount(); ++n) u.segment<3>(3 * n) = w.cross(test::nodePosition(level, n)) + t;
  op.apply(u.data(), y.data());
  const Eigen::VectorXd v = randomVector(op.dofCount(), 12);
  Eigen::VectorXd yv(op.dofCount());
  op.apply(v.data(), yv.data());
  EXPECT_LT(test::norm(y), 1e-11 * test::norm(yv) * test::norm(u) / test::norm(v));
}

TEST(ElasticityOperator, rejects_a_fixed_mask_of_the_wrong_size) {
  const HexLevel level = buildHexLevel(test::boxGrid(2, 2, 2, 1));
  EXPECT_THROW(ElasticityOperator::finest(level, Material{}, std::vector<uint8_t>(3, 1)), InputError);
  EXPECT_THROW(ElasticityOperator::finest(level, Material{}, std::vector<uint8_t>(level.nodeCount(), 9)), InputError);
  Material bad;
  bad.youngs_modulus_mpa = -1;
  EXPECT_THROW(ElasticityOperator::finest(level, bad, {}), InputError);
}
