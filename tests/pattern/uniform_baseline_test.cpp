#include "pattern/uniform_baseline.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <set>

#include "core/error.h"
#include "pattern/pattern_test_meshes.h"

using namespace castforge;
using namespace castforge::pattern;

namespace {

PatternOptions smallPatchOptions(std::size_t cells, uint64_t seed) {
  PatternOptions o;
  o.initial_cells = cells;
  o.band_width_mm = 0.5;
  o.max_iterations = 25;
  o.seed = seed;
  o.backend = gpu::Backend::Cpu;
  return o;
}

}  // namespace

// The paper's fair comparison: a uniform CVT (lambda = 0) covering the same area as a given pattern.
// The target is A(P) of a 45-cell CVT drawn with another seed; the search starts from 20 cells.
TEST(UniformBaseline, matches_a_target_covered_area_within_one_percent) {
  const auto m = castforge::test::square(30, 60);  // 7,200 triangles of 0.5 mm
  const std::vector<double> C(m.vertexCount(), 1.0), rho(m.vertexCount(), 1.0);
  PatternOptions reference = smallPatchOptions(45, 11);
  reference.lambda = 0;
  const double target = optimizePattern(m, C, rho, reference).energies.covered_area;

  PatternOptions options = smallPatchOptions(20, 0);
  options.lambda = 75;  // ignored: the baseline is lambda = 0
  const auto r = uniformBaseline(m, C, rho, options, target, 0.01);
  std::printf("uniform baseline: target %.2f mm^2, got %.2f (%+.3f %%) with %zu initial cells (%zu at the end) after %zu trials:",
              target, r.pattern.energies.covered_area, 100 * r.relativeError(), r.cells, r.pattern.cells_end, r.history.size());
  for (const auto& t : r.history) std::printf(" (%zu, %d it, %.1f)", t.cells, t.max_iterations, t.covered_area_mm2);
  std::printf("\n");
  EXPECT_TRUE(r.tolerance_met);
  EXPECT_NEAR(r.pattern.energies.covered_area, target, 0.01 * target);
  EXPECT_EQ(r.target_covered_area_mm2, target);
  EXPECT_EQ(r.pattern.cells_start, r.cells);
  EXPECT_DOUBLE_EQ(r.pattern.energies.E, r.pattern.energies.E_P) << "lambda = 0";
  ASSERT_FALSE(r.history.empty());
  EXPECT_EQ(r.history.front().cells, 20u);
  // Short search trials first, then full-length ones (the returned trial is one of those).
  EXPECT_LT(r.history.front().max_iterations, options.max_iterations);
  EXPECT_EQ(r.history.back().max_iterations, options.max_iterations);
  std::size_t full = 0;
  for (const auto& t : r.history) full += t.max_iterations == options.max_iterations;
  EXPECT_LE(full, 10u);
  // The history holds the returned trial, and every trial once.
  std::set<std::pair<std::size_t, int>> seen;
  bool found = false;
  for (const auto& t : r.history) {
    EXPECT_TRUE(seen.insert({t.cells, t.max_iterations}).second) << t.cells << " tried twice";
    found |= t.cells == r.cells && t.max_iterations == options.max_iterations && t.covered_area_mm2 == r.pattern.energies.covered_area;
  }
  EXPECT_TRUE(found);
}

TEST(UniformBaseline, a_target_no_cell_count_reaches_is_an_input_error) {
  const auto m = castforge::test::square(20, 40);  // 3,200 triangles
  const std::vector<double> C(m.vertexCount(), 0.0), rho(m.vertexCount(), 1.0);
  const auto options = smallPatchOptions(10, 0);
  const double total = 400;
  EXPECT_THROW(uniformBaseline(m, C, rho, options, total), InputError);        // all of A(M)
  EXPECT_THROW(uniformBaseline(m, C, rho, options, 0), InputError);
  EXPECT_THROW(uniformBaseline(m, C, rho, options, 100, 0), InputError);       // tolerance
  EXPECT_THROW(uniformBaseline(m, C, rho, options, 5), InputError);            // below the rim of one cell
  try {
    uniformBaseline(m, C, rho, options, 5);
  } catch (const InputError& e) {
    std::printf("below one cell: %s\n", e.what());
  }
}
