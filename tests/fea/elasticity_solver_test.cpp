#include "fea/elasticity_solver.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>

#include "core/error.h"
#include "core/random.h"
#include "fea_test_grids.h"

using namespace castforge;
using namespace castforge::fea;
using test::nodePosition;
using test::nodesWhere;

namespace {

constexpr double kE = 3500, kNu = 0.36;  // PLA, the default Material

double near(double a, double b, double h) { return std::abs(a - b) < 0.25 * h; }

/// Timoshenko shear coefficient of a rectangular section (Cowper).
double kappaRect(double nu) { return 10 * (1 + nu) / (12 + 11 * nu); }

/// Mean of component d of the displacement over `nodes`.
double meanDisplacement(const ElasticityResult& r, const std::vector<uint32_t>& nodes, int d) {
  double s = 0;
  for (const uint32_t n : nodes) s += r.displacement_mm[n][d];
  return s / double(nodes.size());
}

/// Cantilever 100 x 10 x 10 mm along x, clamped at x = 0, tip load F (N, -z) as a uniform traction on
/// the face x = 100. Returns the mean tip deflection (mm, positive down) and the iterations.
std::pair<double, int> cantileverTip(double h, double F, const ElasticitySolverOptions& options = {}) {
  const int nx = int(std::lround(100 / h)), ny = int(std::lround(10 / h));
  ElasticitySolver solver(test::boxGrid(nx, ny, ny, h), Material{}, options);
  const HexLevel& level = solver.level();
  LoadCase load = test::emptyLoad(level);
  for (const uint32_t n : nodesWhere(level, [&](const Eigen::Vector3d& p) { return near(p.x(), 0, h); })) load.fixed_mask[n] = 7;
  const double area = test::addFaceTraction(level, 0, +1, Eigen::Vector3d(0, 0, -F / 100), [](const Eigen::Vector3d&) { return true; }, load);
  EXPECT_NEAR(area, 100, 1e-9);
  const ElasticityResult r = solver.solve(load);
  const auto tip = nodesWhere(level, [&](const Eigen::Vector3d& p) { return near(p.x(), 100, h); });
  return {-meanDisplacement(r, tip, 2), r.iterations};
}

}  // namespace

TEST(ElasticitySolver, patch_test_uniform_tension_gives_uniform_stress) {
  // A 6 x 4 x 3 mm block on rollers on x = 0, y = 0, z = 0, uniform traction sigma on x = 6: the exact
  // solution is the uniform stress sigma_xx = sigma, u = (sigma / E) (x, -nu y, -nu z), which trilinear
  // hexahedra reproduce exactly. Multigrid forced (small coarsest level).
  const double h = 0.5, sigma = 10;
  ElasticitySolverOptions options;
  options.tolerance = 1e-12;
  options.multigrid.coarsest_max_dofs = 100;
  VoxelGrid grid = test::boxGrid(12, 8, 6, h);
  grid.origin_mm = Eigen::Vector3d::Zero();
  ElasticitySolver solver(grid, Material{}, options);
  const HexLevel& level = solver.level();
  LoadCase load = test::emptyLoad(level);
  for (std::size_t n = 0; n < level.nodeCount(); ++n) {
    const Eigen::Vector3d p = nodePosition(level, n);
    for (int d = 0; d < 3; ++d)
      if (near(p[d], 0, h)) load.fixed_mask[n] |= uint8_t(1u << d);
  }
  test::addFaceTraction(level, 0, +1, Eigen::Vector3d(sigma, 0, 0), [](const Eigen::Vector3d&) { return true; }, load);
  const ElasticityResult r = solver.solve(load);
  EXPECT_GT(r.levels, 1);
  double worst = 0;
  for (std::size_t e = 0; e < level.elementCount(); ++e) {
    Vector6d expected = Vector6d::Zero();
    expected[0] = sigma;
    worst = std::max(worst, (r.stress_mpa[e] - expected).cwiseAbs().maxCoeff() / sigma);
    EXPECT_NEAR(r.von_mises_mpa[e], sigma, 1e-6 * sigma);
  }
  EXPECT_LT(worst, 1e-6);
  double worst_u = 0;
  for (std::size_t n = 0; n < level.nodeCount(); ++n) {
    const Eigen::Vector3d p = nodePosition(level, n);
    const Eigen::Vector3d expected = sigma / kE * Eigen::Vector3d(p.x(), -kNu * p.y(), -kNu * p.z());
    worst_u = std::max(worst_u, (r.displacement_mm[n] - expected).norm());
  }
  EXPECT_LT(worst_u, 1e-6 * sigma / kE * 6);
  // compliance = f . u = sigma * A * u_x(6) = sigma^2 A L / E
  EXPECT_NEAR(r.compliance_nmm, sigma * sigma * 12 * 6 / kE, 1e-6 * r.compliance_nmm);
  std::printf("patch test: max relative stress error %.2e after %d iterations (%d levels)\n", worst, r.iterations, r.levels);
}

TEST(ElasticitySolver, cantilever_tip_deflection_converges_to_timoshenko_theory) {
  const double F = 10, L = 100, b = 10, I = b * b * b * b / 12, A = b * b, G = kE / (2 * (1 + kNu));
  const double bending = F * L * L * L / (3 * kE * I), shear = F * L / (kappaRect(kNu) * G * A);
  const double theory = bending + shear;
  ElasticitySolverOptions options;
  options.tolerance = 1e-8;
  const auto [d1, it1] = cantileverTip(1.0, F, options);
  const auto [d05, it05] = cantileverTip(0.5, F, options);
  const double e1 = (d1 - theory) / theory, e05 = (d05 - theory) / theory;
  std::printf("cantilever 100 x 10 x 10 mm, F = %g N: Timoshenko %.5f mm (bending %.5f + shear %.5f)\n", F, theory,
              bending, shear);
  std::printf("  h = 1 mm:   %.5f mm, error %+.2f%% (%d iterations)\n", d1, 100 * e1, it1);
  std::printf("  h = 0.5 mm: %.5f mm, error %+.2f%% (%d iterations)\n", d05, 100 * e05, it05);
  EXPECT_LT(std::abs(e1), 0.05);
  EXPECT_LT(std::abs(e05), std::abs(e1));
}

TEST(ElasticitySolver, three_point_bending_matches_beam_theory_with_shear) {
  // Beam 110 x 10 x 10 mm, supports on the bottom as lines across the width at x = 5 and x = 105
  // (span 100), load F down on the top line at x = 55. Deflection: the neutral axis at mid-span
  // relative to the neutral axis above the supports (removes the local indentation at the support lines).
  const double h = 1, F = 50, L = 100, b = 10, I = b * b * b * b / 12, A = b * b, G = kE / (2 * (1 + kNu));
  const double theory = F * L * L * L / (48 * kE * I) + F * L / (4 * kappaRect(kNu) * G * A);
  ElasticitySolverOptions options;
  options.tolerance = 1e-8;
  ElasticitySolver solver(test::boxGrid(110, 10, 10, h), Material{}, options);
  const HexLevel& level = solver.level();
  LoadCase load = test::emptyLoad(level);
  auto line = [&](double x, double z) {
    return nodesWhere(level, [&](const Eigen::Vector3d& p) { return near(p.x(), x, h) && near(p.z(), z, h); });
  };
  for (const uint32_t n : line(5, 0)) load.fixed_mask[n] = 1 | 4;  // pin: x and z
  for (const uint32_t n : line(105, 0)) load.fixed_mask[n] = 4;     // roller: z
  for (const uint32_t n : line(5, 0))
    if (near(nodePosition(level, n).y(), 5, h)) load.fixed_mask[n] |= 2;  // one y against rigid sliding
  const auto top = line(55, 10);
  for (std::size_t i = 0; i < top.size(); ++i)  // consistent line load: end nodes take half
    load.nodal_force_n[top[i]].z() = -F / 10 * ((i == 0 || i + 1 == top.size()) ? 0.5 : 1.0);
  const ElasticityResult r = solver.solve(load);
  const double mid = meanDisplacement(r, line(55, 5), 2);
  const double supports = 0.5 * (meanDisplacement(r, line(5, 5), 2) + meanDisplacement(r, line(105, 5), 2));
  const double deflection = supports - mid;
  const double error = (deflection - theory) / theory;
  std::printf("3-point bending, span 100 mm, F = %g N: beam theory %.5f mm (shear term %.1f%%), FE %.5f mm, error %+.2f%% "
              "(%d iterations, %d levels)\n",
              F, theory, 100 * (F * L / (4 * kappaRect(kNu) * G * A)) / theory, deflection, 100 * error, r.iterations, r.levels);
  EXPECT_LT(std::abs(error), 0.05);
}

TEST(ElasticitySolver, multigrid_iterations_on_a_3mm_shell_are_few_and_grow_little_with_resolution) {
  // Tube, inner radius 29 mm, wall 3 mm, length 128 mm: a 64 x 32 x 32 grid at 2 mm, 128 x 64 x 64 at
  // 1 mm. Ends clamped, 100 N down on a top patch at mid-length.
  int iterations[2];
  const double sizes[2] = {2.0, 1.0};
  for (int k = 0; k < 2; ++k) {
    const double h = sizes[k], R = 29, t = 3, L = 128;
    ElasticitySolver solver(test::cylinderShell(R, t, L, h), Material{}, {});
    const HexLevel& level = solver.level();
    LoadCase load = test::emptyLoad(level);
    for (const uint32_t n : nodesWhere(level, [&](const Eigen::Vector3d& p) { return near(p.x(), 0, h) || near(p.x(), L, h); }))
      load.fixed_mask[n] = 7;
    const auto patch = nodesWhere(level, [&](const Eigen::Vector3d& p) {
      return std::abs(p.x() - L / 2) <= 4 + 1e-9 && p.z() >= R + t - 2.5 && std::abs(p.y()) <= 4 + 1e-9;
    });
    ASSERT_FALSE(patch.empty());
    for (const uint32_t n : patch) load.nodal_force_n[n].z() = -100.0 / double(patch.size());
    const ElasticityResult r = solver.solve(load);
    iterations[k] = r.iterations;
    std::printf("3 mm shell at %g mm: %zu voxels, %zu DOFs, %d levels, %d iterations to %.0e; setup %.0f ms, solve %.0f ms "
                "(%.1f ms per V-cycle), peak |u| %.4f mm\n",
                h, level.elementCount(), r.dofs, r.levels, r.iterations, solver.options().tolerance, r.timings.setup_ms,
                r.timings.solve_ms, r.timings.ms_per_vcycle, r.peak_displacement_mm);
    EXPECT_LE(r.iterations, 40);
  }
  EXPECT_LE(iterations[1], 1.5 * iterations[0]);
}

TEST(ElasticitySolver, damped_jacobi_smoothing_converges_with_the_estimated_lambda_max) {
  ElasticitySolverOptions options;
  options.multigrid.smoother = Smoother::DampedJacobi;
  options.multigrid.smoothing_steps = 3;
  const auto [tip, iterations] = cantileverTip(1.0, 10, options);
  EXPECT_GT(tip, 0);
  EXPECT_LE(iterations, 60);
  std::printf("damped Jacobi (omega = 4 / (3 lambda_max), 3 sweeps): cantilever at 1 mm in %d iterations\n", iterations);
}

TEST(ElasticitySolver, many_scattered_constraints_keep_multigrid_convergent) {
  // A plate with 5% of its nodes fixed in one random direction each and one face clamped: coarse DOFs
  // near constraints mix fixed and free fine DOFs.
  const double h = 1;
  ElasticitySolverOptions options;
  options.multigrid.coarsest_max_dofs = 300;
  ElasticitySolver solver(test::boxGrid(40, 30, 3, h), Material{}, options);
  const HexLevel& level = solver.level();
  LoadCase load = test::emptyLoad(level);
  std::mt19937_64 rng(3);
  for (std::size_t n = 0; n < level.nodeCount(); ++n) {
    if (level.node_coords[n][0] == 0) load.fixed_mask[n] = 7;
    else if (unitInterval(rng) < 0.05) load.fixed_mask[n] = uint8_t(1u << (rng() % 3));
    load.nodal_force_n[n] = Eigen::Vector3d(0.01, -0.02, -0.05);
  }
  const ElasticityResult r = solver.solve(load);
  EXPECT_TRUE(r.converged);
  EXPECT_LE(r.final_residual, 1e-6);
  EXPECT_LE(r.iterations, 40);
  std::printf("scattered constraints: %d iterations, %d levels\n", r.iterations, r.levels);
}

TEST(ElasticitySolver, a_second_load_case_reuses_the_hierarchy) {
  ElasticitySolverOptions options;
  options.tolerance = 1e-10;
  options.multigrid.coarsest_max_dofs = 300;
  ElasticitySolver solver(test::boxGrid(30, 6, 6, 1), Material{}, options);
  ASSERT_GE(solver.multigrid().levelCount(), 3u);
  const HexLevel& level = solver.level();
  LoadCase load = test::emptyLoad(level);
  for (const uint32_t n : nodesWhere(level, [](const Eigen::Vector3d& p) { return p.x() < 0.5; })) load.fixed_mask[n] = 7;
  const auto tip = nodesWhere(level, [](const Eigen::Vector3d& p) { return p.x() > 29.5; });
  for (const uint32_t n : tip) load.nodal_force_n[n] = Eigen::Vector3d(0, 0, -1);
  const ElasticityResult first = solver.solve(load);
  const float* coarse = solver.multigrid().level(1).op->elementMatrices().data();
  for (const uint32_t n : tip) load.nodal_force_n[n] = Eigen::Vector3d(0, 0, -3);
  const ElasticityResult second = solver.solve(load);
  EXPECT_EQ(solver.multigrid().level(1).op->elementMatrices().data(), coarse);  // not rebuilt
  for (std::size_t n = 0; n < level.nodeCount(); ++n)
    EXPECT_LT((second.displacement_mm[n] - 3 * first.displacement_mm[n]).norm(), 1e-8 * first.peak_displacement_mm);
  // Other supports: the operators are rebuilt and the answer is that of a fresh solver.
  for (const uint32_t n : tip) load.fixed_mask[n] = 7, load.nodal_force_n[n].setZero();
  for (const uint32_t n : nodesWhere(level, [](const Eigen::Vector3d& p) { return std::abs(p.x() - 15) < 0.5; }))
    load.nodal_force_n[n] = Eigen::Vector3d(0, -1, 0);
  const ElasticityResult third = solver.solve(load);
  ElasticitySolver fresh(test::boxGrid(30, 6, 6, 1), Material{}, options);
  const ElasticityResult reference = fresh.solve(load);
  for (std::size_t n = 0; n < level.nodeCount(); ++n)
    EXPECT_LT((third.displacement_mm[n] - reference.displacement_mm[n]).norm(), 1e-8 * reference.peak_displacement_mm);
}

TEST(ElasticitySolver, rejects_unconstrained_and_mismatched_load_cases) {
  ElasticitySolver solver(test::boxGrid(4, 2, 2, 1), Material{}, {});
  LoadCase load = test::emptyLoad(solver.level());
  load.nodal_force_n[0].x() = 1;
  try {
    solver.solve(load);
    FAIL() << "unconstrained problem accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("no DOF is fixed"), std::string::npos) << e.what();
  }
  load.fixed_mask[0] = 7;
  load.nodal_force_n.pop_back();
  EXPECT_THROW(solver.solve(load), InputError);
  load = test::emptyLoad(solver.level());
  load.fixed_mask[0] = 7;
  load.nodal_force_n[1].y() = std::nan("");
  EXPECT_THROW(solver.solve(load), InputError);
  ElasticitySolverOptions bad;
  bad.tolerance = 0;
  EXPECT_THROW(ElasticitySolver(test::boxGrid(4, 2, 2, 1), Material{}, bad), InputError);
}

TEST(ElasticitySolver, non_convergence_throws_with_the_residual_history) {
  ElasticitySolverOptions options;
  options.tolerance = 1e-12;
  options.max_iterations = 2;
  options.multigrid.coarsest_max_dofs = 100;
  ElasticitySolver solver(test::boxGrid(20, 4, 4, 1), Material{}, options);
  LoadCase load = test::emptyLoad(solver.level());
  for (const uint32_t n : nodesWhere(solver.level(), [](const Eigen::Vector3d& p) { return p.x() < 0.5; })) load.fixed_mask[n] = 7;
  for (const uint32_t n : nodesWhere(solver.level(), [](const Eigen::Vector3d& p) { return p.x() > 19.5; }))
    load.nodal_force_n[n].z() = -1;
  try {
    solver.solve(load);
    FAIL() << "no exception";
  } catch (const NonConvergence& e) {
    const std::string what = e.what();
    EXPECT_EQ(e.residual_history.size(), 3u);
    EXPECT_NE(what.find("did not reach the tolerance in 2 iterations"), std::string::npos) << what;
    EXPECT_NE(what.find("relative residual history: 1 "), std::string::npos) << what;
  }
  // Zero load: zero displacement, no iteration.
  LoadCase zero = test::emptyLoad(solver.level());
  zero.fixed_mask[0] = 7;
  const ElasticityResult r = solver.solve(zero);
  EXPECT_EQ(r.iterations, 0);
  EXPECT_EQ(r.peak_displacement_mm, 0);
}

TEST(ElasticitySolver, a_model_held_at_a_single_node_is_reported_not_solved) {
  // One fixed node leaves the rotations about it free: the stiffness is singular and a load with a
  // moment about that node has no equilibrium. The solver must fail loudly, not return a displacement.
  ElasticitySolverOptions options;
  options.multigrid.coarsest_max_dofs = 50;
  ElasticitySolver solver(test::boxGrid(8, 2, 2, 1), Material{}, options);
  LoadCase load = test::emptyLoad(solver.level());
  load.fixed_mask[0] = 7;
  for (const uint32_t n : nodesWhere(solver.level(), [](const Eigen::Vector3d& p) { return p.x() > 7.5; }))
    load.nodal_force_n[n].z() = -1;
  try {
    solver.solve(load);
    FAIL() << "a singular model was solved";
  } catch (const NonConvergence& e) {
    EXPECT_NE(std::string(e.what()).find("the stiffness looks singular"), std::string::npos) << e.what();
  }
}

TEST(ElasticitySolver, progress_callback_reports_stages_and_can_cancel) {
  ElasticitySolverOptions options;
  options.multigrid.coarsest_max_dofs = 100;
  std::vector<std::string> stages;
  options.progress = [&](std::string_view stage, double) {
    if (stages.empty() || stages.back() != stage) stages.emplace_back(stage);
    return true;
  };
  ElasticitySolver solver(test::boxGrid(12, 3, 3, 1), Material{}, options);
  LoadCase load = test::emptyLoad(solver.level());
  for (const uint32_t n : nodesWhere(solver.level(), [](const Eigen::Vector3d& p) { return p.x() < 0.5; })) load.fixed_mask[n] = 7;
  load.nodal_force_n.back().z() = -1;
  solver.solve(load);
  EXPECT_EQ(stages, (std::vector<std::string>{"fea multigrid hierarchy", "fea multigrid operators", "fea solve"}));
  options.progress = [](std::string_view stage, double) { return stage != "fea solve"; };
  ElasticitySolver cancelled(test::boxGrid(12, 3, 3, 1), Material{}, options);
  EXPECT_THROW(cancelled.solve(load), Cancelled);
}

// The FEA's size limit is the memory its solve needs, checked before any of its work.
TEST(SolveMemory, a_solve_larger_than_the_memory_given_is_refused_naming_both_figures) {
  EXPECT_NEAR(castforge::fea::solveMemoryBytes(1e6), 0.2e9 + 1.536e9, 1.0);
  EXPECT_NO_THROW(castforge::fea::checkSolveMemory(100000, 1.0, "leg.stl", 1e9));
  try {
    castforge::fea::checkSolveMemory(2000000, 0.5, "leg.stl", 1e9);
    FAIL() << "no refusal";
  } catch (const castforge::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("leg.stl: the FEA of 2000000 voxels at 0.5 mm needs about 3.3 GB, over the 1 GB"),
              std::string::npos)
        << e.what();
  }
}

TEST(ElasticitySolver, bodies_joined_at_patches_converge_faster_with_their_own_motions_to_the_same_answer) {
  // Two plates joined by two small columns (test::jointedPlates and its load).
  std::vector<uint32_t> body;
  const VoxelGrid grid = test::jointedPlates(body);
  ElasticityResult results[2];
  for (int k = 0; k < 2; ++k) {
    ElasticitySolverOptions options;
    options.max_iterations = 2000;
    options.backend = gpu::Backend::Cpu;
    if (k == 1) options.element_body = body;
    ElasticitySolver solver(grid, Material{}, options);
    results[k] = solver.solve(test::jointedPlatesLoad(solver.level()));
  }
  std::printf("jointed plates: %d iterations with the model's multigrid, %d with the bodies' motions\n", results[0].iterations,
              results[1].iterations);
  ASSERT_TRUE(results[0].converged && results[1].converged);
  EXPECT_LT(results[1].iterations, results[0].iterations);
  double d = 0, s = 0;
  for (std::size_t n = 0; n < results[0].displacement_mm.size(); ++n)
    d += (results[1].displacement_mm[n] - results[0].displacement_mm[n]).squaredNorm(), s += results[0].displacement_mm[n].squaredNorm();
  EXPECT_LT(std::sqrt(d / s), 1e-5);
}
