// The projective solver's local step: each projection against its analytic result, and the Vulkan
// kernel (shaders/linkage_projection.comp) against the native one on lavapipe.

#include "inner/projective_solver.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <cstdio>
#include <random>

#include "../gpu/gpu_test_support.h"

namespace castforge::inner {
namespace {

using detail::ShapeConstraint;
using detail::ShapeKind;

TEST(ProjectiveSolver, projections_match_their_analytic_results) {
  // An equilateral triangle (any size, tilted) is its own projection; a sheared one goes to the
  // equilateral triangle with the same centroid and orientation.
  const Eigen::Matrix3d R = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  std::vector<Eigen::Vector3d> x;
  for (int k = 0; k < 3; ++k) x.push_back(R * Eigen::Vector3d(5 * std::cos(2 * M_PI * k / 3), 5 * std::sin(2 * M_PI * k / 3), 0) + Eigen::Vector3d(10, 20, 30));
  x.push_back({0, 0, 0});
  x.push_back({4, 1, 0});
  x.push_back({1, 3, 0});
  x.push_back({0, 0, 0});
  x.push_back({1, 0.1, 0});
  x.push_back({2, 0, 0});
  std::array<Eigen::Vector3d, 3> out;
  detail::projectShape({ShapeKind::Equilateral, {0, 1, 2}, 0, 1}, x, out);
  const Eigen::Vector3d mean = (x[0] + x[1] + x[2]) / 3;
  for (int k = 0; k < 3; ++k) EXPECT_LT((out[k] - (x[k] - mean)).norm(), 1e-12);
  detail::projectShape({ShapeKind::Equilateral, {3, 4, 5}, 0, 1}, x, out);
  const double a = (out[1] - out[0]).norm(), b = (out[2] - out[1]).norm(), c = (out[0] - out[2]).norm();
  EXPECT_NEAR(a, b, 1e-12);
  EXPECT_NEAR(b, c, 1e-12);
  EXPECT_LT((out[0] + out[1] + out[2]).norm(), 1e-12);
  EXPECT_GT((out[1] - out[0]).cross(out[2] - out[0]).z(), 0);  // orientation kept
  // Line: the projection of three points onto their best-fit line; collinear points stay.
  detail::projectShape({ShapeKind::Line, {6, 7, 8}, 0, 1}, x, out);
  EXPECT_NEAR(std::abs(out[0].y()) + std::abs(out[1].y()) + std::abs(out[2].y()), 0, 0.05);
  EXPECT_LT(std::abs((out[1] - out[0]).cross(out[2] - out[0]).norm()), 1e-12);
  // Edge: the rest length along the edge's direction.
  detail::projectShape({ShapeKind::Edge, {3, 4, 0}, 2.5, 1}, x, out);
  EXPECT_NEAR((out[1] - out[0]).norm(), 2.5, 1e-12);
  EXPECT_LT((out[1] - out[0]).normalized().cross((x[4] - x[3]).normalized()).norm(), 1e-12);
}

TEST(ProjectiveSolver, a_stretched_chain_of_edges_settles_where_the_forces_balance) {
  // Five joints, four edges of rest 2 mm (weight 10), the ends pulled to 0 and 10 mm (weight 1):
  // E = 2 d^2 + 2 * 10 (L - 2)^2 with L = (10 - 2 d) / 4 (the centred edge's residual is (L - 2)^2 / 2)
  // is least at d = 2.5 / 3.5 = 0.714286 mm, L = 2.142857 mm, the joints straight and evenly spaced.
  std::vector<ShapeConstraint> shapes;
  for (uint32_t i = 0; i < 4; ++i) shapes.push_back({ShapeKind::Edge, {i, i + 1, 0}, 2.0, 10});
  std::vector<double> closeness = {1, 0, 0, 0, 1};
  ProjectiveSolver solver(5, shapes, closeness, {.max_iterations = 2000, .tolerance_mm = 1e-12, .backend = gpu::Backend::Cpu});
  std::vector<Eigen::Vector3d> x = {{0, 0, 0}, {1, 0.5, 0}, {3, -0.5, 0}, {5, 0.2, 0}, {10, 0, 0}};
  const ProjectiveSolveReport r = solver.solve(x, [](std::span<const Eigen::Vector3d> p, std::vector<Eigen::Vector3d>& out) {
    out[0] = Eigen::Vector3d(0, 0, 0);
    out[4] = Eigen::Vector3d(10, 0, 0);
    return (p[0]).squaredNorm() + (p[4] - Eigen::Vector3d(10, 0, 0)).squaredNorm();
  });
  const double d = 2.5 / 3.5, L = (10 - 2 * d) / 4;
  for (int i = 0; i < 5; ++i) EXPECT_NEAR(x[i].x(), d + i * L, 1e-6) << i;
  for (int i = 0; i < 5; ++i) EXPECT_NEAR(x[i].y(), 0.0, 1e-6) << i;
  EXPECT_NEAR(r.energy, 2 * d * d + 20 * (L - 2) * (L - 2), 1e-9);
}

TEST(ProjectiveSolver, vulkan_projection_agrees_with_the_native_one) {
  CASTFORGE_REQUIRE_VULKAN(context);
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-1, 1);
  const std::size_t J = 3000;
  std::vector<Eigen::Vector3d> x(J);
  for (std::size_t j = 0; j < J; ++j) x[j] = Eigen::Vector3d(100 + 80 * u(rng), -50 + 80 * u(rng), 200 + 120 * u(rng));
  std::vector<ShapeConstraint> shapes;
  for (uint32_t j = 0; j + 2 < J; j += 3) {
    // Small shapes (a linkage's are ~4 mm): the points near x[j].
    x[j + 1] = x[j] + 4 * Eigen::Vector3d(u(rng), u(rng), u(rng));
    x[j + 2] = x[j] + 4 * Eigen::Vector3d(u(rng), u(rng), u(rng));
    shapes.push_back({ShapeKind::Equilateral, {j, j + 1, j + 2}, 0, 100});
    shapes.push_back({ShapeKind::Line, {j, j + 1, j + 2}, 0, 2});
    shapes.push_back({ShapeKind::Edge, {j, j + 1, 0}, 4.0, 1});
  }
  ProjectiveSolver native(J, shapes, std::vector<double>(J, 1.0), {.backend = gpu::Backend::Cpu});
  ProjectiveSolver vulkan(J, shapes, std::vector<double>(J, 1.0), {.backend = gpu::Backend::Gpu});
  EXPECT_EQ(vulkan.backendName(), "vulkan");
  std::vector<std::array<Eigen::Vector3d, 3>> a, b;
  native.projectShapes(x, a);
  vulkan.projectShapes(x, b);
  ASSERT_EQ(a.size(), b.size());
  double worst[3] = {0, 0, 0};
  for (std::size_t c = 0; c < a.size(); ++c)
    for (uint32_t k = 0; k < shapes[c].count(); ++k)
      worst[int(shapes[c].kind)] = std::max(worst[int(shapes[c].kind)], (a[c][k] - b[c][k]).norm());
  std::printf("  %zu constraints: Vulkan against native, worst point: equilateral %.1e, line %.1e, edge %.1e mm\n", a.size(),
              worst[0], worst[1], worst[2]);
  // Float positions ~300 mm from the origin hold ~2e-5 mm; the projections add a few roundings.
  EXPECT_LT(worst[0], 1e-4);
  EXPECT_LT(worst[1], 1e-4);
  EXPECT_LT(worst[2], 1e-4);
}

}  // namespace
}  // namespace castforge::inner
