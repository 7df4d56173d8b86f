// The multigrid-quality figure on the real test shape: a 3 mm shell grown outward from the
// forearm sample, under the 3-point bending preset, solved in a 128^3 grid (2 mm voxels) and in a
// 256^3 grid (1 mm voxels) of the same shape.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>

#include "fea/elasticity_solver.h"
#include "fea/load_case.h"
#include "fea/voxelize.h"
#include "sample/body_part.h"

using namespace castforge;
using namespace castforge::fea;

namespace {

struct ShellSolve {
  int iterations = 0;
  double final_residual = 0, peak_mm = 0;
  int extent = 0;  ///< most voxels along an axis
};

ShellSolve solveForearmShell(const mesh::TriangleMesh& arm, double voxel_mm, int max_dimension) {
  const VoxelGrid grid = voxelizeShell(arm, 3.0, voxel_mm, max_dimension);
  ShellSolve s;
  for (const IntCoord& v : grid.voxels) s.extent = std::max({s.extent, v[0] + 1, v[1] + 1, v[2] + 1});
  ElasticitySolver solver(grid, Material{}, {});
  LoadCaseSpec spec;
  spec.three_point = ThreePointBending{};  // 200 N at mid-length on +y, supports at 15 % from the ends
  const LoadCase load = buildLoadCase(solver.level(), spec);
  const ElasticityResult r = solver.solve(load);
  std::printf("forearm 3 mm shell at %g mm (%d voxels along the longest axis): %zu DOFs, %d levels, %d iterations "
              "to %.2e; setup %.0f ms, solve %.0f ms; peak |u| %.4f mm\n",
              voxel_mm, s.extent, r.dofs, r.levels, r.iterations, r.final_residual, r.timings.setup_ms,
              r.timings.solve_ms, r.peak_displacement_mm);
  s.iterations = r.iterations;
  s.final_residual = r.final_residual;
  s.peak_mm = r.peak_displacement_mm;
  return s;
}

}  // namespace

TEST(ForearmShell, multigrid_reaches_1e_6_in_at_most_40_iterations_at_128_and_256_cubed) {
  const mesh::TriangleMesh arm = sample::generateSample(sample::BodyPart::Forearm, {.target_triangles = 60000});
  const ShellSolve coarse = solveForearmShell(arm, 2.0, 128);
  const ShellSolve fine = solveForearmShell(arm, 1.0, 256);
  EXPECT_GT(coarse.extent, 64);  // the forearm (250 mm) fills most of each grid
  EXPECT_LE(coarse.extent, 128);
  EXPECT_GT(fine.extent, 128);
  EXPECT_LE(fine.extent, 256);
  for (const ShellSolve* s : {&coarse, &fine}) {
    EXPECT_LE(s->iterations, 40);
    EXPECT_LE(s->final_residual, 1e-6);
  }
  EXPECT_LE(fine.iterations, 1.5 * coarse.iterations);
  // The same structure at both resolutions: the peak deflection agrees within 10 %.
  EXPECT_NEAR(fine.peak_mm, coarse.peak_mm, 0.1 * coarse.peak_mm);
}
