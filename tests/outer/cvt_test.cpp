// The restricted CVT against CVT theory: cell areas ~ rho^(-1/2) across a density step, the hexagon
// optimum and hexagonal cells at uniform density, boundary cells of an open tube not shrunk, and
// L-BFGS against Lloyd.

#include "outer/cvt.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <Eigen/Geometry>
#include <cmath>
#include <cstdio>

#include "outer_test_meshes.h"

namespace castforge::outer {
namespace {

// Cells whose site lies at least `margin` from the square's sides.
bool interior(const Eigen::Vector3d& s, double size, double margin) {
  return s.x() > margin && s.x() < size - margin && s.y() > margin && s.y() < size - margin;
}

TEST(RestrictedCvt, cell_areas_follow_rho_to_the_minus_half_across_a_density_step) {
  const double size = 100;
  const mesh::TriangleMesh sq = test::square(size, 100);
  std::vector<double> rho(sq.vertexCount());
  for (std::size_t v = 0; v < rho.size(); ++v) rho[v] = sq.positions[v].x() <= size / 2 ? 1.0 : 4.0;
  CvtOptions o;
  o.sites = 400;
  o.method = CvtMethod::Lbfgs;
  o.max_iterations = 400;
  o.relative_energy_tolerance = 1e-9;
  o.backend = gpu::Backend::Cpu;
  const CvtResult cvt = restrictedCvt(sq, rho, o);
  // Optimal CVT: cell area = K rho^(-1/2) with n K = integral of rho^(1/2) = 50 x 100 x (1 + 2).
  const double K = size * size / 2 * 3 / o.sites;
  double sum[2] = {0, 0};
  int count[2] = {0, 0};
  for (int i = 0; i < o.sites; ++i) {
    const auto& s = cvt.sites[i];
    if (!interior(s, size, 10) || std::abs(s.x() - size / 2) < 10) continue;
    const int half = s.x() < size / 2 ? 0 : 1;
    sum[half] += cvt.cells.area_mm2[i];
    ++count[half];
  }
  ASSERT_GT(count[0], 10);
  ASSERT_GT(count[1], 10);
  const double low = sum[0] / count[0], high = sum[1] / count[1];
  std::printf("  density step 1 | 4, 400 sites, L-BFGS %d iterations (%s): mean interior cell %.2f mm^2 (theory %.2f) "
              "on rho 1, %.2f (theory %.2f) on rho 4; ratio %.3f (theory 2); %d + %d cells; sites on rho 1: %d\n",
              cvt.iterations, cvt.stop_reason.c_str(), low, K, high, K / 2, low / high, count[0], count[1],
              int(std::count_if(cvt.sites.begin(), cvt.sites.end(), [&](const auto& s) { return s.x() < size / 2; })));
  EXPECT_NEAR(low / K, 1.0, 0.10);
  EXPECT_NEAR(high / (K / 2), 1.0, 0.10);
  EXPECT_NEAR(low / high, 2.0, 0.2);
}

TEST(RestrictedCvt, uniform_density_reaches_the_hexagon_optimum_with_hexagonal_cells) {
  const double size = 100;
  const mesh::TriangleMesh sq = test::square(size, 100);
  const std::vector<double> rho(sq.vertexCount(), 1.0);
  CvtOptions o;
  o.sites = 300;
  o.method = CvtMethod::Lbfgs;
  o.max_iterations = 400;
  o.relative_energy_tolerance = 1e-9;
  o.backend = gpu::Backend::Cpu;
  RestrictedVoronoi rvd(sq, rho, {.backend = gpu::Backend::Cpu});
  for (uint64_t seed : {1, 2}) {
    o.seed = seed;
    const CvtResult cvt = restrictedCvt(rvd, sampleSites(sq, rho, o.sites, seed), o);
    // A regular hexagon of area a: integral of |x - c|^2 = 5 / (18 sqrt 3) a^2.
    const double a = size * size / o.sites;
    const double hexagon = o.sites * 5 / (18 * std::sqrt(3.0)) * a * a;
    const RestrictedVoronoiDiagram d = rvd.diagram(cvt.sites);
    int interior_cells = 0, hexagons = 0;
    for (int i = 0; i < o.sites; ++i) {
      bool touches_boundary = false;
      for (uint32_t p : d.cell_pieces[i])
        for (uint32_t label : d.pieces[p].edge_label) touches_boundary |= label == kSurfaceBoundary;
      if (touches_boundary) continue;
      // Interior: none of its neighbours touches the square's sides either (their shape is the boundary's).
      bool near_boundary = false;
      for (uint32_t j : d.neighbours[i])
        for (uint32_t p : d.cell_pieces[j])
          for (uint32_t label : d.pieces[p].edge_label) near_boundary |= label == kSurfaceBoundary;
      if (near_boundary) continue;
      ++interior_cells;
      hexagons += d.neighbours[i].size() == 6;
    }
    const double ratio = cvt.cells.total_energy / hexagon;
    std::printf("  uniform density, 300 sites, seed %llu, L-BFGS %d iterations: E / E_hexagon %.4f; %d of %d interior "
                "cells hexagons (%.0f %%)\n",
                (unsigned long long)seed, cvt.iterations, ratio, hexagons, interior_cells, 100.0 * hexagons / interior_cells);
    EXPECT_GE(ratio, 1.0 - 1e-3);
    EXPECT_LT(ratio, 1.04);
    EXPECT_GE(hexagons, 0.7 * interior_cells);
    EXPECT_GT(interior_cells, 100);
  }
}

TEST(RestrictedCvt, lloyd_lowers_the_energy_every_step_and_lbfgs_gets_lower_in_fewer_iterations) {
  const mesh::TriangleMesh tube = test::openTube(35, 200, 96, 120);
  std::vector<double> rho(tube.vertexCount());
  for (std::size_t v = 0; v < rho.size(); ++v) rho[v] = 0.3 + 0.7 * std::pow(std::sin(tube.positions[v].z() / 30), 2);
  CvtOptions o;
  o.backend = gpu::Backend::Cpu;
  o.method = CvtMethod::Lloyd;
  o.max_iterations = 60;
  o.relative_energy_tolerance = 0;
  const CvtResult lloyd = restrictedCvt(tube, rho, o);
  for (std::size_t k = 1; k < lloyd.energy_history.size(); ++k)
    EXPECT_LE(lloyd.energy_history[k], lloyd.energy_history[k - 1] * (1 + 1e-12)) << "Lloyd step " << k;
  o.method = CvtMethod::Lbfgs;
  o.max_iterations = 30;
  const CvtResult lbfgs = restrictedCvt(tube, rho, o);
  std::printf("  tube, 150 sites: E %.4g initially, Lloyd 60 steps %.6g (%.0f ms), L-BFGS 30 iterations %.6g (%.0f ms)\n",
              lloyd.energy_history.front(), lloyd.cells.total_energy, lloyd.ms, lbfgs.cells.total_energy, lbfgs.ms);
  EXPECT_LT(lbfgs.cells.total_energy, lloyd.cells.total_energy);
  // Sites lie on the tube.
  for (const auto& s : lbfgs.sites) EXPECT_NEAR(std::hypot(s.x(), s.y()), 35, 0.1);
}

TEST(RestrictedCvt, cells_at_the_open_ends_of_a_tube_are_not_shrunk) {
  const mesh::TriangleMesh tube = test::openTube(35, 200, 96, 120);
  const std::vector<double> rho(tube.vertexCount(), 1.0);
  CvtOptions o;
  o.backend = gpu::Backend::Cpu;
  o.method = CvtMethod::Lbfgs;
  o.max_iterations = 200;
  RestrictedVoronoi rvd(tube, rho, {.backend = gpu::Backend::Cpu});
  const CvtResult cvt = restrictedCvt(rvd, sampleSites(tube, rho, o.sites, 3), o);
  const RestrictedVoronoiDiagram d = rvd.diagram(cvt.sites);
  double sum[2] = {0, 0};
  int count[2] = {0, 0};
  for (int i = 0; i < o.sites; ++i) {
    bool end = false;
    for (uint32_t p : d.cell_pieces[i])
      for (uint32_t label : d.pieces[p].edge_label) end |= label == kSurfaceBoundary;
    sum[end] += cvt.cells.area_mm2[i];
    ++count[end];
  }
  const double inner = sum[0] / count[0], ends = sum[1] / count[1];
  std::printf("  tube, 150 sites: %d cells on the open ends, mean %.1f mm^2; %d inside, mean %.1f mm^2 (ratio %.3f)\n",
              count[1], ends, count[0], inner, ends / inner);
  EXPECT_GT(count[1], 10);
  EXPECT_GT(ends / inner, 0.85);
  EXPECT_LT(ends / inner, 1.25);
}

TEST(RestrictedCvt, same_seed_same_sites_and_options_are_validated) {
  const mesh::TriangleMesh tube = test::openTube(35, 200, 48, 60);
  const std::vector<double> rho(tube.vertexCount(), 1.0);
  CvtOptions o;
  o.backend = gpu::Backend::Cpu;
  o.max_iterations = 5;
  const CvtResult a = restrictedCvt(tube, rho, o), b = restrictedCvt(tube, rho, o);
  ASSERT_EQ(a.sites.size(), b.sites.size());
  for (std::size_t i = 0; i < a.sites.size(); ++i) EXPECT_EQ(a.sites[i], b.sites[i]);
  o.sites = 0;
  EXPECT_THROW(validate(o, "outer.cvt"), InputError);
  o.sites = 10;
  o.lbfgs_memory = 0;
  EXPECT_THROW(validate(o, "outer.cvt"), InputError);
  EXPECT_THROW(parseCvtMethod("newton"), InputError);
}

}  // namespace
}  // namespace castforge::outer
