// The pattern stage's Must-show figures on the forearm sample: larger lambda gives a larger size
// difference between cells on sensitive and on insensitive skin (the paper's Fig. 18), and the
// optimized pattern covers less sensitivity than the uniformly-sparse baseline of the same covered
// area (the paper's comparison). The sample at 30k triangles with n = 250 keeps the cell size of the
// paper's setting (120k triangles, n = 1000: ~120 triangles per cell) at a test's cost; synthetic
// thermal fields (seed 1) through Eq. 2 give C in [-2, 3.3].
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <vector>

#include "../gpu/gpu_test_support.h"
#include "mesh/mesh_topology.h"
#include "pattern/band_surface.h"
#include "pattern/hollowed_voronoi.h"
#include "pattern/uniform_baseline.h"
#include "sample/body_part.h"
#include "thermal/sensitivity.h"
#include "thermal/synthetic_capture.h"

using namespace castforge;
using namespace castforge::pattern;

namespace {

struct Forearm {
  mesh::TriangleMesh mesh;
  std::vector<double> C, rho, face_C;
};

const Forearm& forearm() {
  static const Forearm f = [] {
    Forearm r;
    sample::SampleOptions sample_options;
    sample_options.target_triangles = 30000;
    r.mesh = sample::generateSample(sample::BodyPart::Forearm, sample_options);
    thermal::SyntheticFieldOptions fields_options;
    fields_options.seed = 1;
    const auto fields = thermal::syntheticThermalFields(r.mesh, fields_options);
    r.C = thermal::computeSensitivity(r.mesh, fields.T, fields.tau, thermal::alphaForBodyPart("forearm")).C;
    r.rho.assign(r.mesh.vertexCount(), 1.0);
    for (const auto& t : r.mesh.triangles) r.face_C.push_back((r.C[t[0]] + r.C[t[1]] + r.C[t[2]]) / 3);
    return r;
  }();
  return f;
}

PatternOptions forearmOptions(double lambda) {
  PatternOptions options;
  options.initial_cells = 250;
  options.lambda = lambda;
  options.backend = gpu::Backend::Cpu;
  return options;
}

// Mean cell area of the cells on the most sensitive third of the skin (by the cell's mean C) over
// that of the cells on the least sensitive third.
double sizeContrast(const Forearm& f, const Tessellation& t) {
  const std::size_t n = t.generators.size();
  std::vector<double> area(n, 0.0), c_area(n, 0.0);
  for (std::size_t face = 0; face < f.mesh.faceCount(); ++face) {
    const double a = mesh::faceArea(f.mesh, face);
    area[t.face_cell[face]] += a;
    c_area[t.face_cell[face]] += f.face_C[face] * a;
  }
  std::vector<std::pair<double, double>> cells;  // (mean C, area)
  for (std::size_t k = 0; k < n; ++k)
    if (area[k] > 0) cells.emplace_back(c_area[k] / area[k], area[k]);
  std::sort(cells.begin(), cells.end());
  const std::size_t third = cells.size() / 3;
  double low = 0, high = 0;
  for (std::size_t k = 0; k < third; ++k) low += cells[k].second, high += cells[cells.size() - 1 - k].second;
  return high / low;
}

}  // namespace

TEST(ForearmPattern, larger_lambda_gives_larger_cells_on_sensitive_skin) {
  const auto& f = forearm();
  std::vector<double> contrast;
  for (double lambda : {0.0, 50.0, 75.0, 125.0}) {
    const auto r = optimizePattern(f.mesh, f.C, f.rho, forearmOptions(lambda));
    contrast.push_back(sizeContrast(f, r.tessellation));
    std::printf("lambda %5.1f: cells %zu -> %zu, %d iterations (%s), A(P)/A(M) %.4f, E_T %.1f, "
                "cell area sensitive / insensitive third %.3f\n",
                lambda, r.cells_start, r.cells_end, r.iterations, r.stop_reason.c_str(), r.energies.coveredFraction(),
                r.energies.E_T, contrast.back());
  }
  EXPECT_NEAR(contrast[0], 1.0, 0.25);  // the uniform CVT: no systematic difference
  for (std::size_t k = 1; k < contrast.size(); ++k) EXPECT_GT(contrast[k], contrast[k - 1]) << "lambda step " << k;
}

TEST(ForearmPattern, optimized_pattern_covers_less_sensitivity_than_the_uniform_baseline) {
  const auto& f = forearm();
  const auto options = forearmOptions(75);
  const auto optimized = optimizePattern(f.mesh, f.C, f.rho, options);
  const auto uniform = uniformBaseline(f.mesh, f.C, f.rho, options, optimized.energies.covered_area);
  std::printf("optimized: %zu cells, A(P) %.1f mm^2, E_T %.1f; uniform baseline: %zu initial cells (%zu trials), "
              "A(P) %.1f mm^2 (%+.2f %%), E_T %.1f\n",
              optimized.cells_end, optimized.energies.covered_area, optimized.energies.E_T, uniform.cells,
              uniform.history.size(), uniform.pattern.energies.covered_area, 100 * uniform.relativeError(),
              uniform.pattern.energies.E_T);
  // Every cell that has triangles has a hole: a vertex at least r from its boundary.
  pattern::GeodesicVoronoiSolver solver(f.mesh, {});
  const auto distance = cellBoundaryDistance(solver, f.mesh, optimized.tessellation.face_cell);
  std::vector<int> state(optimized.tessellation.generators.size(), 0);  // 1 = has triangles, 2 = has a hole
  for (std::size_t face = 0; face < f.mesh.faceCount(); ++face) {
    int& s = state[optimized.tessellation.face_cell[face]];
    s = std::max(s, 1);
    for (uint32_t v : f.mesh.triangles[face])
      if (distance[v] >= options.band_width_mm) s = 2;
  }
  EXPECT_EQ(std::count(state.begin(), state.end(), 1), 0) << "cells without a hole";
  ASSERT_TRUE(uniform.tolerance_met);
  EXPECT_LE(std::abs(uniform.relativeError()), 0.01);
  EXPECT_LT(optimized.energies.E_T, uniform.pattern.energies.E_T);
}

// Conformance of the whole loop: with both kernels on Vulkan (lavapipe here) the optimization takes
// the same path as on the native backend, so the tessellations are identical and the energies equal.
TEST(ForearmPattern, vulkan_and_native_loops_give_the_same_pattern) {
  CASTFORGE_REQUIRE_VULKAN(ctx);
  const auto& f = forearm();
  auto options = forearmOptions(75);
  options.max_iterations = 8;
  const auto native = optimizePattern(f.mesh, f.C, f.rho, options);
  options.backend = gpu::Backend::Gpu;
  const auto vulkan = optimizePattern(f.mesh, f.C, f.rho, options);
  EXPECT_EQ(native.backend, "cpu");
  EXPECT_EQ(vulkan.backend, "gpu");
  EXPECT_EQ(native.iterations, vulkan.iterations);
  EXPECT_EQ(native.tessellation.face_cell, vulkan.tessellation.face_cell);
  EXPECT_EQ(native.tessellation.face_band, vulkan.tessellation.face_band);
  EXPECT_NEAR(vulkan.energies.E, native.energies.E, 1e-5 * std::abs(native.energies.E));
  EXPECT_NEAR(vulkan.energies.E_T, native.energies.E_T, 1e-5 * std::abs(native.energies.E_T));
  std::printf("%d iterations, E %.8g (native) %.8g (Vulkan on %s)\n", native.iterations, native.energies.E, vulkan.energies.E,
              ctx->device().name.c_str());
}
