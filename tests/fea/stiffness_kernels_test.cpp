// Conformance of the FEA kernels (engine/fea/stiffness_kernels.h): the Vulkan shaders and their native
// twins against an operator assembled here from scratch in double (Eigen sparse), on random sparse
// voxel grids with random fixed masks, random element scales and random per-element SPD matrices.
// Tolerance: relative 1e-5, norm-wise (issue 5); both backends compute in fp32.

// GCC 12 with -march=native reports Eigen's AVX-512 packet code (dense reductions, the eigensolver of
// the reference) as reading uninitialized registers (_mm512_undefined_pd): false positives inside the
// library, silenced for this file before any header pulls in the intrinsics.
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"
#include "fea/stiffness_kernels.h"

#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>
#include <Eigen/SparseCholesky>
#include <Eigen/SparseCore>
#include <cmath>
#include <functional>
#include <random>
#include <string>
#include <vector>

#include "../gpu/gpu_test_support.h"
#include "core/error.h"
#include "core/random.h"
#include "fea/hex_element.h"
#include "fea/voxel_grid.h"
#include "gpu/kernel.h"

using namespace castforge;
using namespace castforge::fea;

namespace {

using Matrix24d = Eigen::Matrix<double, 24, 24>;
using SpMat = Eigen::SparseMatrix<double>;

constexpr double kTolerance = 1e-5;
constexpr double kYoungs = 3500;  // MPa, PLA

/// Random active voxels of an n^3 box (each with probability `density`), sorted (k, j, i), with
/// random Young's scales in [0.5, 2]; or, `few_scales`, 1 with 2 on a random 3% (so that many nodes
/// have 8 elements of one scale: the kernels' uniform path).
VoxelGrid randomGrid(uint64_t seed, int n, double density, bool few_scales = false, double voxel_size = 0.5) {
  std::mt19937_64 rng(seed);
  VoxelGrid grid;
  grid.voxel_size_mm = voxel_size;
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i)
        if (unitInterval(rng) < density) {
          grid.voxels.push_back({i, j, k});
          const double u = unitInterval(rng);
          grid.youngs_scale.push_back(few_scales ? (u < 0.03 ? 2.0f : 1.0f) : float(0.5 + 1.5 * u));
        }
  return grid;
}

/// A tube along `axis` (its voxels' centres 2 to 6 voxels from the axis), 14 voxels long, with
/// scales 1 or 2 (3%): long runs of nodes along the axis, which the native kernel vectorizes along.
VoxelGrid tubeGrid(uint64_t seed, int axis) {
  std::mt19937_64 rng(seed);
  VoxelGrid grid;
  grid.voxel_size_mm = 0.5;
  for (int k = 0; k < 14; ++k)
    for (int j = 0; j < 14; ++j)
      for (int i = 0; i < 14; ++i) {
        const int c[3] = {i, j, k};
        const double u = c[(axis + 1) % 3] + 0.5 - 7, v = c[(axis + 2) % 3] + 0.5 - 7;
        const double r = std::hypot(u, v);
        if (r < 2 || r > 6) continue;
        grid.voxels.push_back({i, j, k});
        grid.youngs_scale.push_back(unitInterval(rng) < 0.03 ? 2.0f : 1.0f);
      }
  return grid;
}

/// Per node: 70% free, 15% fully fixed, 15% one or two random DOFs fixed.
std::vector<uint8_t> randomMask(uint64_t seed, std::size_t N) {
  std::mt19937_64 rng(seed);
  std::vector<uint8_t> mask(N, 0);
  for (auto& m : mask) {
    const double u = unitInterval(rng);
    if (u < 0.15)
      m = 7;
    else if (u < 0.30)
      m = uint8_t(1 + int(unitInterval(rng) * 6));  // 1..6
  }
  return mask;
}

/// A random symmetric positive definite 24x24 matrix of entries ~ `scale`.
Matrix24d randomSpd(std::mt19937_64& rng, double scale) {
  Matrix24d B;
  for (int i = 0; i < 24; ++i)
    for (int j = 0; j < 24; ++j) B(i, j) = unitInterval(rng) - 0.5;
  return scale * (B * B.transpose() / 24.0 + 0.5 * Matrix24d::Identity());
}

std::vector<float> randomVector(uint64_t seed, std::size_t n) {
  std::mt19937_64 rng(seed);
  std::vector<float> v(n);
  for (float& e : v) e = float(2 * unitInterval(rng) - 1);
  return v;
}

/// A = M K M + (I - M), K = sum_e K_e, assembled in double from scratch.
SpMat assemble(const HexLevel& level, const std::function<Matrix24d(std::size_t)>& element_matrix,
               const std::vector<uint8_t>& mask) {
  const std::size_t N = level.nodeCount();
  auto fixed = [&](std::size_t dof) { return (mask[dof / 3] >> (dof % 3)) & 1; };
  std::vector<Eigen::Triplet<double>> triplets;
  for (std::size_t e = 0; e < level.elementCount(); ++e) {
    const Matrix24d K = element_matrix(e);
    for (int i = 0; i < 24; ++i)
      for (int j = 0; j < 24; ++j) {
        const std::size_t gi = 3 * std::size_t(level.element_nodes[8 * e + i / 3]) + i % 3;
        const std::size_t gj = 3 * std::size_t(level.element_nodes[8 * e + j / 3]) + j % 3;
        if (!fixed(gi) && !fixed(gj)) triplets.emplace_back(int(gi), int(gj), K(i, j));
      }
  }
  for (std::size_t dof = 0; dof < 3 * N; ++dof)
    if (fixed(dof)) triplets.emplace_back(int(dof), int(dof), 1.0);
  SpMat A(int(3 * N), int(3 * N));
  A.setFromTriplets(triplets.begin(), triplets.end());
  return A;
}

Eigen::VectorXd toEigen(const std::vector<float>& v) {
  Eigen::VectorXd r(v.size());
  for (std::size_t i = 0; i < v.size(); ++i) r[Eigen::Index(i)] = v[i];
  return r;
}

/// The 3x3 block of A at node n (rows) and node m (columns).
Eigen::Matrix3d block3(const SpMat& A, std::size_t n, std::size_t m) {
  Eigen::Matrix3d B;
  for (int a = 0; a < 3; ++a)
    for (int b = 0; b < 3; ++b) B(a, b) = A.coeff(Eigen::Index(3 * n + a), Eigen::Index(3 * m + b));
  return B;
}

double relativeError(const std::vector<float>& got, const Eigen::VectorXd& expected) {
  return (toEigen(got) - expected).norm() / expected.norm();
}

/// A test case: a level, a mask, the kernel inputs and the assembled reference.
struct Case {
  std::string name;
  HexLevel level;
  std::vector<uint8_t> mask;
  bool coarse = false;
  Matrix24d element_matrix;             // finest: E h K (scaled per element by element_scale)
  std::vector<float> element_matrices;  // coarse: #M x 576
  SpMat A;

  FeaApplyStiffness make(gpu::Backend backend, std::size_t max_binding_bytes = 0) const {
    const StiffnessKernelOptions options{.backend = backend, .max_binding_bytes = max_binding_bytes};
    return coarse ? FeaApplyStiffness::coarse(level, element_matrices, mask, options)
                  : FeaApplyStiffness::finest(level, element_matrix, mask, options);
  }
};

Case finestCase(uint64_t seed, bool real_element, int n = 12, double density = 0.55, bool few_scales = false,
                int tube_axis = -1) {
  Case c;
  c.name =
      std::string(real_element ? "finest, E h K_unit(0.36)" : "finest, random SPD") + ", seed " + std::to_string(seed) +
      (tube_axis >= 0
           ? ", tube along axis " + std::to_string(tube_axis)
           : ", " + std::to_string(n) + "^3 at " + std::to_string(density) + (few_scales ? ", scales 1 or 2" : ""));
  c.level = buildHexLevel(tube_axis >= 0 ? tubeGrid(seed, tube_axis) : randomGrid(seed, n, density, few_scales));
  c.mask = randomMask(seed + 100, c.level.nodeCount());
  std::mt19937_64 rng(seed + 200);
  c.element_matrix =
      real_element ? Matrix24d(kYoungs * c.level.element_size_mm * unitHexStiffness(0.36)) : randomSpd(rng, 1000.0);
  // The reference uses the float-rounded matrix the kernels see (rounding the input is not their error).
  const Matrix24d K = c.element_matrix.cast<float>().cast<double>();
  c.A = assemble(
      c.level, [&](std::size_t e) { return Matrix24d(double(c.level.element_scale[e]) * K); }, c.mask);
  return c;
}

Case coarseCase(uint64_t seed, int n = 12, double density = 0.55, int tube_axis = -1) {
  Case c;
  c.name = "coarse, random SPD per element, seed " + std::to_string(seed) +
           (tube_axis >= 0 ? ", tube along axis " + std::to_string(tube_axis) : "");
  c.coarse = true;
  c.level = buildHexLevel(tube_axis >= 0 ? tubeGrid(seed, tube_axis) : randomGrid(seed, n, density));
  c.mask = randomMask(seed + 100, c.level.nodeCount());
  std::mt19937_64 rng(seed + 300);
  const std::size_t M = c.level.elementCount();
  c.element_matrices.resize(576 * M);
  for (std::size_t e = 0; e < M; ++e) {
    const Matrix24d K = randomSpd(rng, std::pow(10.0, 3 * unitInterval(rng)));  // 1 .. 1000
    for (int i = 0; i < 24; ++i)
      for (int j = 0; j < 24; ++j) c.element_matrices[576 * e + 24 * i + j] = float(K(i, j));
  }
  c.A = assemble(
      c.level,
      [&](std::size_t e) {
        Matrix24d K;
        for (int i = 0; i < 24; ++i)
          for (int j = 0; j < 24; ++j) K(i, j) = c.element_matrices[576 * e + 24 * i + j];
        return K;
      },
      c.mask);
  return c;
}

std::vector<Case> allCases() {
  std::vector<Case> cases;
  cases.push_back(finestCase(1, true));
  cases.push_back(finestCase(2, false));
  cases.push_back(finestCase(3, true, 9, 0.9));           // mostly solid
  cases.push_back(finestCase(11, true, 10, 0.95, true));  // mostly uniform nodes
  cases.push_back(finestCase(12, false, 10, 0.95, true));
  cases.push_back(finestCase(4, true, 12, 0.25));         // thin, many isolated elements
  cases.push_back(finestCase(13, true, 0, 0, true, 1));   // runs along y
  cases.push_back(finestCase(14, false, 0, 0, true, 2));  // runs along z
  cases.push_back(coarseCase(5));
  cases.push_back(coarseCase(6, 9, 0.9));
  cases.push_back(coarseCase(15, 0, 0, 2));
  return cases;
}

/// Nodes whose 8 elements exist with one scale: the kernels' uniform path (finest level).
std::size_t uniformNodes(const HexLevel& level) {
  std::size_t count = 0;
  for (std::size_t n = 0; n < level.nodeCount(); ++n) {
    bool same = true;
    for (int c = 0; c < 8; ++c) {
      const uint32_t e = level.node_elements[8 * n + c];
      same = same && e != kNone && level.element_scale[e] == level.element_scale[level.node_elements[8 * n]];
    }
    count += same;
  }
  return count;
}

void expectApplyMatches(const Case& c, const FeaApplyStiffness& op, const char* backend) {
  const std::size_t dofs = 3 * c.level.nodeCount();
  for (uint64_t s = 0; s < 2; ++s) {
    const std::vector<float> x = randomVector(1000 + s, dofs);
    std::vector<float> y(dofs);
    op.apply(x, y);
    const Eigen::VectorXd expected = c.A * toEigen(x);
    EXPECT_LT(relativeError(y, expected), kTolerance) << c.name << ", " << backend << ", apply";
    // r = b - A x
    const std::vector<float> b = randomVector(2000 + s, dofs);
    std::vector<float> r(dofs);
    op.residual(b, x, r);
    const Eigen::VectorXd expected_r = toEigen(b) - expected;
    EXPECT_LT(relativeError(r, expected_r), kTolerance) << c.name << ", " << backend << ", residual";
    // Fixed DOFs: the identity row, exactly.
    for (std::size_t dof = 0; dof < dofs; ++dof) {
      if ((c.mask[dof / 3] >> (dof % 3)) & 1) {
        ASSERT_EQ(y[dof], x[dof]) << c.name << ", " << backend << ", dof " << dof;
      }
    }
  }
}

}  // namespace

TEST(FeaApplyStiffness, test_grids_exercise_the_uniform_and_the_general_path) {
  // The uniform path (8 elements of one scale) and the general one both carry weight in the cases.
  std::size_t uniform = 0, nodes = 0;
  for (const Case& c : allCases())
    if (!c.coarse) {
      uniform += uniformNodes(c.level);
      nodes += c.level.nodeCount();
    }
  EXPECT_GT(uniform, nodes / 10);
  EXPECT_LT(uniform, nodes / 2);
  const Case tube = finestCase(13, true, 0, 0, true, 1);
  EXPECT_GT(uniformNodes(tube.level), tube.level.nodeCount() / 7);
}

TEST(FeaApplyStiffness, native_apply_matches_the_assembled_matrix) {
  for (const Case& c : allCases()) {
    const FeaApplyStiffness op = c.make(gpu::Backend::Cpu);
    ASSERT_EQ(op.backend(), gpu::Backend::Cpu);
    expectApplyMatches(c, op, "native");
  }
}

TEST(FeaApplyStiffness, vulkan_apply_matches_the_assembled_matrix) {
  CASTFORGE_REQUIRE_VULKAN(ctx);
  for (const Case& c : allCases()) {
    const FeaApplyStiffness op = c.make(gpu::Backend::Gpu);
    ASSERT_EQ(op.backend(), gpu::Backend::Gpu);
    EXPECT_EQ(op.dispatchRanges(), 1u);
    expectApplyMatches(c, op, "vulkan");
  }
}

TEST(FeaApplyStiffness, diagonal_blocks_are_those_of_the_assembled_matrix) {
  for (const Case& c : allCases()) {
    const FeaApplyStiffness op = c.make(gpu::Backend::Cpu);
    const std::vector<float>& D = op.diagonalBlocks();
    ASSERT_EQ(D.size(), 9 * c.level.nodeCount());
    double worst = 0;
    for (std::size_t n = 0; n < c.level.nodeCount(); ++n) {
      const Eigen::Matrix3d expected = block3(c.A, n, n);
      for (int a = 0; a < 3; ++a)
        for (int b = 0; b < 3; ++b)
          worst = std::max(worst, std::fabs(D[9 * n + 3 * a + b] - expected(a, b)) / std::fabs(expected(a, a)));
    }
    EXPECT_LT(worst, 1e-6) << c.name;
  }
}

namespace {

/// The smoothing steps with the assembled A in double: r = b - A x, p = omega D^-1 r + beta p, x += p.
Eigen::VectorXd referenceSmooth(const Case& c, const std::vector<float>& dinv, const Eigen::VectorXd& b,
                                Eigen::VectorXd x, const std::vector<std::pair<float, float>>& steps) {
  const std::size_t N = c.level.nodeCount();
  Eigen::VectorXd p = Eigen::VectorXd::Zero(x.size());
  for (auto [omega, beta] : steps) {
    const Eigen::VectorXd r = b - c.A * x;
    for (std::size_t n = 0; n < N; ++n)
      for (int a = 0; a < 3; ++a) {
        double z = 0;
        for (int k = 0; k < 3; ++k) z += double(dinv[9 * n + 3 * a + k]) * r[Eigen::Index(3 * n + k)];
        const Eigen::Index i = Eigen::Index(3 * n + a);
        p[i] = omega * z + beta * p[i];
      }
    x += p;
  }
  return x;
}

void expectSmoothingMatches(const Case& c, const FeaApplyStiffness& op, const char* backend,
                            SmootherDiagonal diagonal = SmootherDiagonal::Block) {
  const FeaSmooth smoother(op, diagonal);
  const std::size_t dofs = 3 * c.level.nodeCount();
  const std::vector<float> b = randomVector(3000, dofs), x0 = randomVector(3001, dofs);
  // D^-1 is the inverse of the assembled diagonal block (or of its diagonal).
  for (std::size_t n = 0; n < c.level.nodeCount(); n += 7) {
    Eigen::Matrix3d D = block3(c.A, n, n);
    if (diagonal == SmootherDiagonal::Scalar) D = Eigen::Matrix3d(D.diagonal().asDiagonal());
    const Eigen::Matrix3d Dinv = D.inverse();
    for (int a = 0; a < 3; ++a)
      for (int k = 0; k < 3; ++k)
        ASSERT_NEAR(smoother.inverseDiagonalBlocks()[9 * n + 3 * a + k], Dinv(a, k), 1e-5 * Dinv.norm()) << c.name;
  }
  // Damped Jacobi, 3 steps.
  {
    std::vector<float> x = x0;
    smoother.jacobi(b, x, 0.6f, 3);
    const Eigen::VectorXd expected = referenceSmooth(c, smoother.inverseDiagonalBlocks(), toEigen(b), toEigen(x0),
                                                     {{0.6f, 0.f}, {0.6f, 0.f}, {0.6f, 0.f}});
    EXPECT_LT(relativeError(x, expected), kTolerance) << c.name << ", " << backend << ", jacobi";
  }
  // Chebyshev, 4 steps on [0.1, 2.5].
  {
    std::vector<float> x = x0;
    smoother.chebyshev(b, x, 0.1, 2.5, 4);
    const Eigen::VectorXd expected = referenceSmooth(c, smoother.inverseDiagonalBlocks(), toEigen(b), toEigen(x0),
                                                     FeaSmooth::chebyshevCoefficients(0.1, 2.5, 4));
    EXPECT_LT(relativeError(x, expected), kTolerance) << c.name << ", " << backend << ", chebyshev";
  }
  // One explicit step with a given p (beta != 0 reads it).
  {
    std::vector<float> x = x0, p = randomVector(3002, dofs);
    const std::vector<float> p0 = p;
    smoother.step(b, x, p, 0.7f, 0.3f);
    const Eigen::VectorXd r = toEigen(b) - c.A * toEigen(x0);
    Eigen::VectorXd pe = Eigen::VectorXd::Zero(Eigen::Index(dofs));
    for (std::size_t n = 0; n < c.level.nodeCount(); ++n)
      for (int a = 0; a < 3; ++a) {
        double z = 0;
        for (int k = 0; k < 3; ++k)
          z += double(smoother.inverseDiagonalBlocks()[9 * n + 3 * a + k]) * r[Eigen::Index(3 * n + k)];
        pe[Eigen::Index(3 * n + a)] = 0.7 * z + 0.3 * p0[3 * n + a];
      }
    EXPECT_LT(relativeError(p, pe), kTolerance) << c.name << ", " << backend << ", step p";
    EXPECT_LT(relativeError(x, toEigen(x0) + pe), kTolerance) << c.name << ", " << backend << ", step x";
  }
}

}  // namespace

TEST(FeaSmooth, native_steps_match_the_assembled_matrix) {
  for (const Case& c : allCases()) {
    const FeaApplyStiffness op = c.make(gpu::Backend::Cpu);
    expectSmoothingMatches(c, op, "native, block D");
    expectSmoothingMatches(c, op, "native, scalar D", SmootherDiagonal::Scalar);
  }
}

TEST(FeaSmooth, vulkan_steps_match_the_assembled_matrix) {
  CASTFORGE_REQUIRE_VULKAN(ctx);
  for (const Case& c : allCases()) {
    const FeaApplyStiffness op = c.make(gpu::Backend::Gpu);
    expectSmoothingMatches(c, op, "vulkan, block D");
    expectSmoothingMatches(c, op, "vulkan, scalar D", SmootherDiagonal::Scalar);
  }
}

TEST(FeaApplyStiffness, vulkan_kernels_split_into_node_ranges_match_the_assembled_matrix) {
  CASTFORGE_REQUIRE_VULKAN(ctx);
  // Binding limits far below the arrays' sizes: every array is bound in windows, one dispatch per
  // range (the smoother's element-wise kernel splits too).
  const Case finest = finestCase(7, true);
  const FeaApplyStiffness a = finest.make(gpu::Backend::Gpu, 64 << 10);
  EXPECT_GT(a.dispatchRanges(), 3u);
  expectApplyMatches(finest, a, "vulkan, 64 KiB bindings");
  expectSmoothingMatches(finest, a, "vulkan, 64 KiB bindings");
  const Case coarse = coarseCase(8);
  const FeaApplyStiffness b = coarse.make(gpu::Backend::Gpu, 1 << 20);
  EXPECT_GE(b.dispatchRanges(), 3u);
  expectApplyMatches(coarse, b, "vulkan, 1 MiB bindings");
  expectSmoothingMatches(coarse, b, "vulkan, 1 MiB bindings");
}

TEST(FeaSmooth, chebyshev_coefficients_give_the_scaled_chebyshev_polynomial) {
  // On an eigenvector of D^-1 A with eigenvalue l the error e evolves as p = omega (-l e) + beta p,
  // e += p; after k steps e_k / e_0 must be T_k((theta - l) / delta) / T_k(theta / delta).
  const double lo = 0.2, hi = 3.0, theta = 0.5 * (hi + lo), delta = 0.5 * (hi - lo);
  auto T = [](int k, double t) {
    return std::fabs(t) <= 1 ? std::cos(k * std::acos(t))
                             : std::cosh(k * std::acosh(std::fabs(t))) * (t < 0 && k % 2 ? -1 : 1);
  };
  for (int k = 1; k <= 6; ++k) {
    const auto coefficients = FeaSmooth::chebyshevCoefficients(lo, hi, k);
    ASSERT_EQ(coefficients.size(), std::size_t(k));
    for (double l : {0.2, 0.5, 1.0, 1.7, 2.9, 3.0}) {
      double e = 1, p = 0;
      for (auto [omega, beta] : coefficients) {
        p = omega * (-l * e) + beta * p;
        e += p;
      }
      EXPECT_NEAR(e, T(k, (theta - l) / delta) / T(k, theta / delta), 1e-6) << "k " << k << ", lambda " << l;
    }
  }
}

TEST(FeaSmooth, largest_eigenvalue_estimate_is_close_from_below) {
  const Case c = finestCase(9, true, 5, 0.8);
  const FeaApplyStiffness op = c.make(gpu::Backend::Cpu);
  const Eigen::MatrixXd A = Eigen::MatrixXd(c.A);
  for (SmootherDiagonal diagonal : {SmootherDiagonal::Block, SmootherDiagonal::Scalar}) {
    const FeaSmooth smoother(op, diagonal);
    // Generalized eigenproblem A v = l D v, dense in double.
    Eigen::MatrixXd D = Eigen::MatrixXd::Zero(A.rows(), A.cols());
    for (Eigen::Index n = 0; n < A.rows() / 3; ++n)
      D.block<3, 3>(3 * n, 3 * n) = diagonal == SmootherDiagonal::Block
                                        ? Eigen::Matrix3d(A.block<3, 3>(3 * n, 3 * n))
                                        : Eigen::Matrix3d(A.block<3, 3>(3 * n, 3 * n).diagonal().asDiagonal());
    Eigen::GeneralizedSelfAdjointEigenSolver<Eigen::MatrixXd> eig(A, D);
    const double largest = eig.eigenvalues().maxCoeff();
    const double estimate = smoother.estimateLargestEigenvalue(60);
    EXPECT_LE(estimate, largest * (1 + 1e-4));
    EXPECT_GE(estimate, 0.95 * largest);
  }
}

TEST(FeaVectorOps, vulkan_vector_operations_match_double) {
  CASTFORGE_REQUIRE_VULKAN(ctx);
  const std::size_t N = 70001;  // not a multiple of the workgroup size
  const std::vector<float> x = randomVector(1, 3 * N), y0 = randomVector(2, 3 * N), blocks = randomVector(3, 9 * N);
  FeaVectorOps ops(*ctx);
  DeviceNodalVector dx(*ctx, N, "x"), dy(*ctx, N, "y");
  uploadNodal(x, dx);
  std::vector<float> y(3 * N);
  gpu::CommandRecorder rec(*ctx);
  // axpy, xpay
  uploadNodal(y0, dy);
  ops.recordAxpy(rec, 0.75f, dx, dy);
  rec.submitAndWait();
  downloadNodal(dy, y);
  for (std::size_t i = 0; i < 3 * N; ++i) ASSERT_NEAR(y[i], 0.75 * x[i] + y0[i], 1e-6) << "axpy " << i;
  uploadNodal(y0, dy);
  ops.recordXpay(rec, dx, -1.5f, dy);
  rec.submitAndWait();
  downloadNodal(dy, y);
  for (std::size_t i = 0; i < 3 * N; ++i) ASSERT_NEAR(y[i], x[i] - 1.5 * y0[i], 1e-6) << "xpay " << i;
  // block multiply
  const auto dblocks = ops.uploadBlocks(blocks);
  ops.recordBlockMultiply(rec, dblocks, dx, dy);
  rec.submitAndWait();
  downloadNodal(dy, y);
  for (std::size_t n = 0; n < N; ++n)
    for (int a = 0; a < 3; ++a) {
      double e = 0;
      for (int k = 0; k < 3; ++k) e += double(blocks[9 * n + 3 * a + k]) * x[3 * n + k];
      ASSERT_NEAR(y[3 * n + a], e, 1e-6) << "block multiply " << n;
    }
  // dot, after a pending axpy in the same recorder
  uploadNodal(y0, dy);
  ops.recordAxpy(rec, 1.0f, dx, dy);
  const double got = ops.dot(rec, dx, dy);
  double expected = 0, magnitude = 0;
  for (std::size_t i = 0; i < 3 * N; ++i) {
    const double yi = double(x[i]) + y0[i];
    expected += double(x[i]) * yi;
    magnitude += std::fabs(double(x[i]) * yi);
  }
  EXPECT_NEAR(got, expected, 1e-6 * magnitude);
}

TEST(FeaVectorOps, vulkan_conjugate_gradients_solve_a_clamped_beam) {
  CASTFORGE_REQUIRE_VULKAN(ctx);
  // A 10 x 4 x 4 voxel beam, clamped at x = 0, random loads: block-Jacobi PCG entirely on the device.
  VoxelGrid grid;
  grid.voxel_size_mm = 1;
  for (int k = 0; k < 4; ++k)
    for (int j = 0; j < 4; ++j)
      for (int i = 0; i < 10; ++i) grid.voxels.push_back({i, j, k});
  const HexLevel level = buildHexLevel(grid);
  const std::size_t N = level.nodeCount();
  std::vector<uint8_t> mask(N, 0);
  for (std::size_t n = 0; n < N; ++n)
    if (level.node_coords[n][0] == 0) mask[n] = 7;
  const Matrix24d Ke = kYoungs * unitHexStiffness(0.36);
  const FeaApplyStiffness op = FeaApplyStiffness::finest(level, Ke, mask, {.backend = gpu::Backend::Gpu});
  std::vector<float> b = randomVector(5, 3 * N);
  for (std::size_t n = 0; n < N; ++n)
    for (int a = 0; a < 3; ++a)
      if (mask[n]) b[3 * n + a] = 0;

  FeaVectorOps ops(*ctx);
  const auto dinv = ops.uploadBlocks(FeaSmooth(op).inverseDiagonalBlocks());
  DeviceNodalVector x(*ctx, N, "x"), r(*ctx, N, "r"), z(*ctx, N, "z"), p(*ctx, N, "p"), q(*ctx, N, "q");
  uploadNodal(std::vector<float>(3 * N, 0.0f), x);
  uploadNodal(b, r);  // x = 0: r = b
  gpu::CommandRecorder rec(*ctx);
  ops.recordBlockMultiply(rec, dinv, r, z);
  rec.copy(z.buffer(), p.buffer(), z.buffer().bytes());
  double rz = ops.dot(rec, r, z);
  const double rz0 = rz;
  int it = 0;
  for (; it < 400 && rz > 1e-12 * rz0; ++it) {
    op.record(rec, p, q);
    const double alpha = rz / ops.dot(rec, p, q);
    ops.recordAxpy(rec, float(alpha), p, x);
    ops.recordAxpy(rec, float(-alpha), q, r);
    ops.recordBlockMultiply(rec, dinv, r, z);
    const double rz_new = ops.dot(rec, r, z);
    ops.recordXpay(rec, z, float(rz_new / rz), p);
    rz = rz_new;
  }
  rec.submitAndWait();
  std::vector<float> u(3 * N);
  downloadNodal(x, u);

  const SpMat A = assemble(
      level, [&](std::size_t) { return Matrix24d(Ke.cast<float>().cast<double>()); }, mask);
  Eigen::SimplicialLDLT<SpMat> direct(A);
  const Eigen::VectorXd expected = direct.solve(toEigen(b));
  EXPECT_LT(it, 400) << "PCG did not converge";
  EXPECT_LT(relativeError(u, expected), 1e-4) << it << " iterations";
}

TEST(FeaApplyStiffness, finest_level_of_a_material_uses_E_h_K_unit) {
  const Case c = finestCase(16, true, 6, 0.7);
  const Material pla;  // E = 3500 MPa, nu = 0.36: what finestCase uses, h = 0.5 mm
  const FeaApplyStiffness a = FeaApplyStiffness::finest(c.level, pla, c.mask, {.backend = gpu::Backend::Cpu});
  const FeaApplyStiffness b = c.make(gpu::Backend::Cpu);
  const std::vector<float> x = randomVector(17, 3 * c.level.nodeCount());
  std::vector<float> ya(x.size()), yb(x.size());
  a.apply(x, ya);
  b.apply(x, yb);
  EXPECT_EQ(ya, yb);
  EXPECT_THROW(FeaApplyStiffness::finest(c.level, Material{.youngs_modulus_mpa = -1}, c.mask), InputError);
  EXPECT_THROW(FeaApplyStiffness::finest(c.level, Material{.poisson_ratio = 0.5}, c.mask), InputError);
}

TEST(FeaApplyStiffness, rejects_inputs_that_do_not_match_the_level) {
  const Case c = finestCase(10, true, 4, 0.7);
  const std::size_t N = c.level.nodeCount();
  EXPECT_THROW(FeaApplyStiffness::finest(c.level, c.element_matrix, std::vector<uint8_t>(N + 1, 0)), InputError);
  std::vector<uint8_t> bad_mask(N, 0);
  bad_mask[0] = 8;
  EXPECT_THROW(FeaApplyStiffness::finest(c.level, c.element_matrix, bad_mask), InputError);
  Matrix24d asymmetric = c.element_matrix;
  asymmetric(0, 5) += 1;
  EXPECT_THROW(FeaApplyStiffness::finest(c.level, asymmetric, {}), InputError);
  EXPECT_THROW(FeaApplyStiffness::coarse(c.level, std::vector<float>(576 * c.level.elementCount() - 1), {}),
               InputError);
  HexLevel broken = c.level;
  broken.node_elements[8 * broken.element_nodes[0]] = kNone;
  EXPECT_THROW(FeaApplyStiffness::finest(broken, c.element_matrix, {}), InputError);
  const FeaApplyStiffness op = FeaApplyStiffness::finest(c.level, c.element_matrix, {}, {.backend = gpu::Backend::Cpu});
  std::vector<float> x(3 * N), y(3 * N - 1);
  EXPECT_THROW(op.apply(x, y), InputError);
  EXPECT_THROW(op.context(), Error);
  EXPECT_THROW(FeaSmooth::chebyshevCoefficients(0.0, 1.0, 3), InputError);
}
