#include "pattern/hollowed_voronoi.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <numeric>
#include <set>

#include "core/error.h"
#include "mesh/mesh_topology.h"
#include "pattern/pattern_test_meshes.h"

using namespace castforge;
using namespace castforge::pattern;

namespace {

using castforge::test::square;

Eigen::Vector3d centroid(const mesh::TriangleMesh& m, std::size_t f) {
  const auto& t = m.triangles[f];
  return (m.positions[t[0]] + m.positions[t[1]] + m.positions[t[2]]) / 3.0;
}

}  // namespace

TEST(HollowedVoronoiBand, follows_the_cell_boundary_and_the_surface_rim_within_r) {
  auto m = square(40, 80);  // 0.5 mm grid
  HollowedVoronoi hvt(m, 1.5);
  std::vector<uint32_t> cell(m.faceCount());
  for (std::size_t f = 0; f < cell.size(); ++f) cell[f] = centroid(m, f).x() < 20 ? 0 : 1;
  auto L = hvt.band(cell);
  for (std::size_t f = 0; f < cell.size(); ++f) {
    const auto c = centroid(m, f);
    // Distance to the cell boundary x = 20 or to the square's own outline.
    const double d = std::min({std::abs(c.x() - 20), c.x(), 40 - c.x(), c.y(), 40 - c.y()});
    if (d < 1.45) {
      EXPECT_EQ(L[f], 1) << c.transpose();
    }
    if (d > 1.55) {
      EXPECT_EQ(L[f], 0) << c.transpose();
    }
  }
}

TEST(HollowedVoronoiEnergies, integrate_sensitivity_over_the_band) {
  auto m = square(40, 40);
  HollowedVoronoi hvt(m, 1.5);
  Tessellation t;
  t.face_cell.assign(m.faceCount(), 0);
  t.face_band = hvt.band(t.face_cell);  // one cell: the band is the rim only
  std::vector<double> C(m.vertexCount(), 2.0), rho(m.vertexCount(), 1.0), d2(m.faceCount(), 4.0);
  auto e = hvt.energies(t, d2, C, rho, 75);
  EXPECT_NEAR(e.total_area, 1600, 1e-9);
  EXPECT_NEAR(e.E_P, 4.0 * 1600, 1e-6);
  EXPECT_NEAR(e.E_T, 2.0 * e.covered_area, 1e-9);
  EXPECT_NEAR(e.E, e.E_P + 75 * e.E_T, 1e-6);
  // Rim of width ~1.5 mm along a 40 mm square: covered area between (40-2*2)^2 and (40-2*1)^2 removed.
  EXPECT_GT(e.covered_area, 1600 - 38.0 * 38.0);
  EXPECT_LT(e.covered_area, 1600 - 36.0 * 36.0);
}

// Must show (honeycomb): constant sensitivity, lambda = 0 -> a uniform geodesic CVT. Its normalized
// energy E_P n / A^2 approaches the regular hexagon's 5 / (18 sqrt 3) = 0.160375; most interior
// cells have 6 neighbours; cell areas are nearly equal.
TEST(PatternOptimization, flat_square_converges_to_a_honeycomb) {
  auto m = square(100, 160);  // 51,200 triangles of 0.625 mm
  PatternOptions options;
  options.initial_cells = 200;
  options.lambda = 0;
  options.max_iterations = 80;
  options.seed = 7;
  options.backend = gpu::Backend::Cpu;
  std::vector<double> C(m.vertexCount(), 0.0), rho(m.vertexCount(), 1.0);
  auto r = optimizePattern(m, C, rho, options);
  const std::size_t n = r.tessellation.generators.size();
  const double A = r.energies.total_area;
  const double normalized = r.energies.E_P * double(n) / (A * A);
  // Cell adjacency and areas.
  auto topo = mesh::buildTopology(m);
  std::vector<std::set<uint32_t>> neighbours(n);
  std::vector<double> area(n, 0.0);
  std::vector<uint8_t> touches_rim(n, 0);
  for (std::size_t f = 0; f < m.faceCount(); ++f) {
    const uint32_t k = r.tessellation.face_cell[f];
    area[k] += mesh::faceArea(m, f);
    for (int e = 0; e < 3; ++e) {
      const uint32_t g = topo.face_neighbors[3 * f + e];
      if (g == mesh::kInvalid) touches_rim[k] = 1;
      else if (r.tessellation.face_cell[g] != k) neighbours[k].insert(r.tessellation.face_cell[g]);
    }
  }
  std::size_t interior = 0, hexagons = 0;
  std::vector<double> interior_areas;
  for (std::size_t k = 0; k < n; ++k) {
    if (touches_rim[k]) continue;
    ++interior;
    hexagons += neighbours[k].size() == 6;
    interior_areas.push_back(area[k]);
  }
  const double mean = std::accumulate(interior_areas.begin(), interior_areas.end(), 0.0) / interior_areas.size();
  double var = 0;
  for (double a : interior_areas) var += (a - mean) * (a - mean);
  const double cv = std::sqrt(var / interior_areas.size()) / mean;
  std::printf("honeycomb: %zu cells, %d iterations (converged %d), E_P n / A^2 = %.6f (hexagon 0.160375), "
              "interior hexagons %zu / %zu = %.1f%%, area CV %.3f\n",
              n, r.iterations, int(r.converged), normalized, hexagons, interior, 100.0 * hexagons / interior, cv);
  EXPECT_NEAR(normalized, 0.160375, 0.04 * 0.160375);
  EXPECT_GE(double(hexagons) / double(interior), 0.6);
  EXPECT_LT(cv, 0.15);
}

TEST(PatternOptimization, is_deterministic_for_a_seed) {
  auto m = square(60, 60);
  std::vector<double> C(m.vertexCount(), 1.0), rho(m.vertexCount(), 1.0);
  PatternOptions options;
  options.initial_cells = 40;
  options.max_iterations = 10;
  options.backend = gpu::Backend::Cpu;
  auto a = optimizePattern(m, C, rho, options), b = optimizePattern(m, C, rho, options);
  EXPECT_EQ(a.tessellation.face_cell, b.tessellation.face_cell);
  EXPECT_EQ(a.energies.E, b.energies.E);
  options.seed = 1;
  auto c = optimizePattern(m, C, rho, options);
  EXPECT_NE(a.tessellation.face_cell, c.tessellation.face_cell);
}

TEST(PatternOptimization, rejects_bad_options) {
  auto m = square(10, 4);
  std::vector<double> C(m.vertexCount(), 0.0), rho(m.vertexCount(), 1.0);
  PatternOptions options;
  options.initial_cells = 100;  // 32 triangles
  EXPECT_THROW(optimizePattern(m, C, rho, options), InputError);
  options.initial_cells = 2;
  EXPECT_THROW(optimizePattern(m, std::vector<double>(3, 0.0), rho, options), InputError);
  options.band_width_mm = 0;
  EXPECT_THROW(optimizePattern(m, C, rho, options), InputError);
}

// Must show (Fig. 5): with non-uniform sensitivity the modified Lloyd method removes cells and
// uncovers skin, while E never rises from one iteration to the next. C follows Eq. 2 (alpha = 0.7)
// for skin that warms by 1.3 degC under the cover at one corner of the patch and by 8 degC at a hot
// spot, so C runs from about 0.5 to 4 (the negative-C case rewards covering; see docs/pattern.md).
TEST(PatternOptimization, fig5_non_uniform_sensitivity_removes_cells_and_uncovers_skin) {
  auto m = square(120, 120);  // 28,800 triangles of 1 mm
  std::vector<double> C(m.vertexCount()), rho(m.vertexCount(), 1.0);
  for (std::size_t v = 0; v < C.size(); ++v) {
    const Eigen::Vector3d d = m.positions[v] - Eigen::Vector3d(78, 66, 0);
    const double warming = 1.3 + 6.7 * std::exp(-d.squaredNorm() / (2 * 30.0 * 30.0));  // T - tau, degC
    C[v] = 12 / (1 + std::exp(-0.7 * warming)) - 8;
  }
  PatternOptions options;
  options.initial_cells = 200;
  options.max_iterations = 40;
  options.backend = gpu::Backend::Cpu;
  auto r = optimizePattern(m, C, rho, options);
  ASSERT_GE(r.history.size(), 3u);
  const auto& first = r.history.front();
  const auto& last = r.history.back();
  std::printf("fig5: cells %zu -> %zu, A(P)/A(M) %.4f -> %.4f, E %.6g -> %.6g, %d iterations (%s)\n", first.cells,
              last.cells, first.energies.coveredFraction(), last.energies.coveredFraction(), first.energies.E,
              last.energies.E, r.iterations, r.stop_reason.c_str());
  EXPECT_EQ(first.cells, 200u);
  EXPECT_LE(last.cells, 180u);
  EXPECT_LT(last.energies.coveredFraction(), first.energies.coveredFraction() - 0.02);
  for (std::size_t k = 1; k < r.history.size(); ++k) {
    EXPECT_LE(r.history[k].energies.E, r.history[k - 1].energies.E) << "iteration " << r.history[k].iteration;
    EXPECT_LE(r.history[k].cells, r.history[k - 1].cells);
  }
  EXPECT_TRUE(r.converged) << r.stop_reason;
  // Holes are larger where the skin is more sensitive: mean cell area of cells whose mean C is above
  // the patch's median C against those below.
  const std::size_t n = r.tessellation.generators.size();
  std::vector<double> area(n, 0.0), c_area(n, 0.0);
  for (std::size_t f = 0; f < m.faceCount(); ++f) {
    const auto& t = m.triangles[f];
    const double a = mesh::faceArea(m, f), c = (C[t[0]] + C[t[1]] + C[t[2]]) / 3;
    area[r.tessellation.face_cell[f]] += a;
    c_area[r.tessellation.face_cell[f]] += c * a;
  }
  std::vector<double> sorted_C = C;
  std::nth_element(sorted_C.begin(), sorted_C.begin() + sorted_C.size() / 2, sorted_C.end());
  const double median = sorted_C[sorted_C.size() / 2];
  double hot = 0, cold = 0;
  int nh = 0, nc = 0;
  for (std::size_t k = 0; k < n; ++k) {
    if (area[k] <= 0) continue;
    if (c_area[k] / area[k] > median) hot += area[k], ++nh;
    else cold += area[k], ++nc;
  }
  std::printf("fig5: mean cell area %.1f mm^2 where C > median (%d cells), %.1f mm^2 elsewhere (%d cells)\n", hot / nh, nh,
              cold / nc, nc);
  EXPECT_GT(hot / nh, 1.2 * cold / nc);
}
