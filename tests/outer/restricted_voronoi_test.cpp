// The restricted Voronoi diagram: exact integrals of a linear density, the cells tiling the surface,
// the pieces against a brute-force nearest-site quadrature, and the Vulkan kernel against the native one.

#include "outer/restricted_voronoi.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <cstdio>
#include <random>

#include "../gpu/gpu_test_support.h"
#include "core/random.h"
#include "outer/cvt.h"
#include "outer_test_meshes.h"

namespace castforge::outer {
namespace {

Eigen::Vector3d randomPoint(std::mt19937_64& rng, double scale) {
  return {scale * (2 * unitInterval(rng) - 1), scale * (2 * unitInterval(rng) - 1), scale * (2 * unitInterval(rng) - 1)};
}

// Brute force: the triangle cut into n^2 congruent sub-triangles, each integrated by its centroid rule.
void bruteForceTriangle(const Eigen::Vector3d& a, const Eigen::Vector3d& b, const Eigen::Vector3d& c, double ra, double rb,
                        double rc, const Eigen::Vector3d& origin, int n, double out[6]) {
  for (int k = 0; k < 6; ++k) out[k] = 0;
  const double area = 0.5 * (b - a).cross(c - a).norm() / (double(n) * n);
  auto visit = [&](double u, double v) {  // barycentric (1 - u - v, u, v) of a sub-triangle centroid
    const Eigen::Vector3d x = (1 - u - v) * a + u * b + v * c;
    const double rho = (1 - u - v) * ra + u * rb + v * rc;
    out[0] += area;
    out[1] += area * rho;
    const Eigen::Vector3d q = x - origin;
    out[2] += area * rho * q.x();
    out[3] += area * rho * q.y();
    out[4] += area * rho * q.z();
    out[5] += area * rho * q.squaredNorm();
  };
  for (int i = 0; i < n; ++i)
    for (int j = 0; i + j < n; ++j) {
      visit((i + 1.0 / 3) / n, (j + 1.0 / 3) / n);
      if (i + j + 1 < n) visit((i + 2.0 / 3) / n, (j + 2.0 / 3) / n);
    }
}

TEST(RestrictedVoronoi, linear_density_integrals_match_brute_force_quadrature_on_random_triangles) {
  std::mt19937_64 rng(7);
  double worst = 0;
  for (int trial = 0; trial < 20; ++trial) {
    const Eigen::Vector3d a = randomPoint(rng, 20), b = randomPoint(rng, 20), c = randomPoint(rng, 20);
    const Eigen::Vector3d o = randomPoint(rng, 30);
    const double ra = 0.1 + unitInterval(rng), rb = 0.1 + unitInterval(rng), rc = 0.1 + unitInterval(rng);
    double exact[6], brute[6];
    integrateLinearDensity(a, b, c, ra, rb, rc, o, exact);
    bruteForceTriangle(a, b, c, ra, rb, rc, o, 400, brute);
    const double scale[6] = {exact[0], exact[1], exact[1] * 30, exact[1] * 30, exact[1] * 30, exact[5]};
    for (int k = 0; k < 6; ++k) {
      const double rel = std::abs(exact[k] - brute[k]) / scale[k];
      worst = std::max(worst, rel);
      EXPECT_LT(rel, 2e-5) << "trial " << trial << " integral " << k << ": exact " << exact[k] << " brute " << brute[k];
    }
  }
  std::printf("  linear density on 20 random triangles: worst relative difference to a 160,000-point rule %.2e\n", worst);
}

// The cells of random sites on one random triangle, against the triangle's sub-triangles assigned to
// their nearest site: mass and centroid of every cell.
TEST(RestrictedVoronoi, cell_integrals_match_brute_force_nearest_site_quadrature_on_random_triangles) {
  std::mt19937_64 rng(11);
  double worst_mass = 0, worst_centroid = 0;
  for (int trial = 0; trial < 8; ++trial) {
    mesh::TriangleMesh tri;
    tri.positions = {randomPoint(rng, 30), randomPoint(rng, 30), randomPoint(rng, 30)};
    tri.triangles = {{0, 1, 2}};
    const std::vector<double> rho = {0.2 + unitInterval(rng), 0.2 + unitInterval(rng), 0.2 + unitInterval(rng)};
    std::vector<Eigen::Vector3d> sites;
    for (int i = 0; i < 6; ++i) {  // near the triangle, off its plane too
      const double u = unitInterval(rng), v = unitInterval(rng) * (1 - u);
      sites.push_back((1 - u - v) * tri.positions[0] + u * tri.positions[1] + v * tri.positions[2] + randomPoint(rng, 4));
    }
    RestrictedVoronoi rvd(tri, rho, {.backend = gpu::Backend::Cpu});
    const CellIntegrals cells = rvd.integrate(sites);
    const int n = 600;
    const Eigen::Vector3d &a = tri.positions[0], &b = tri.positions[1], &c = tri.positions[2];
    const double sub_area = 0.5 * (b - a).cross(c - a).norm() / (double(n) * n);
    std::vector<double> mass(sites.size(), 0);
    std::vector<Eigen::Vector3d> moment(sites.size(), Eigen::Vector3d::Zero());
    auto visit = [&](double u, double v) {
      const Eigen::Vector3d x = (1 - u - v) * a + u * b + v * c;
      const double r = (1 - u - v) * rho[0] + u * rho[1] + v * rho[2];
      std::size_t best = 0;
      for (std::size_t i = 1; i < sites.size(); ++i)
        if ((x - sites[i]).squaredNorm() < (x - sites[best]).squaredNorm()) best = i;
      mass[best] += sub_area * r;
      moment[best] += sub_area * r * x;
    };
    for (int i = 0; i < n; ++i)
      for (int j = 0; i + j < n; ++j) {
        visit((i + 1.0 / 3) / n, (j + 1.0 / 3) / n);
        if (i + j + 1 < n) visit((i + 2.0 / 3) / n, (j + 2.0 / 3) / n);
      }
    const double total = cells.mass[0] + cells.mass[1] + cells.mass[2] + cells.mass[3] + cells.mass[4] + cells.mass[5];
    for (std::size_t i = 0; i < sites.size(); ++i) {
      if (mass[i] < 0.02 * total) continue;  // a sliver of a cell: the quadrature resolves it poorly
      const double dm = std::abs(cells.mass[i] - mass[i]) / mass[i];
      const double dc = (cells.centroid[i] - moment[i] / mass[i]).norm();
      worst_mass = std::max(worst_mass, dm);
      worst_centroid = std::max(worst_centroid, dc);
      EXPECT_LT(dm, 3e-3) << "trial " << trial << " site " << i;
      EXPECT_LT(dc, 0.05) << "trial " << trial << " site " << i;
    }
  }
  std::printf("  6 sites on 8 random triangles: worst cell mass %.2e relative, centroid %.4f mm off a 360,000-point "
              "nearest-site rule (its own error is O(1 / 600) at the cell borders)\n",
              worst_mass, worst_centroid);
}

TEST(RestrictedVoronoi, cells_tile_the_surface_to_1e_9) {
  const mesh::TriangleMesh tube = test::openTube(35, 200, 96, 120);
  std::vector<double> rho(tube.vertexCount());
  for (std::size_t v = 0; v < rho.size(); ++v) rho[v] = 0.3 + 0.7 * std::pow(std::sin(tube.positions[v].z() / 30), 2);
  double area = 0;
  for (const auto& t : tube.triangles)
    area += 0.5 * (tube.positions[t[1]] - tube.positions[t[0]]).cross(tube.positions[t[2]] - tube.positions[t[0]]).norm();
  RestrictedVoronoi rvd(tube, rho, {.backend = gpu::Backend::Cpu});
  for (uint64_t seed : {1, 2, 3}) {
    const auto sites = sampleSites(tube, rho, 150, seed);
    const CellIntegrals cells = rvd.integrate(sites);
    double sum = 0;
    for (double a : cells.area_mm2) sum += a;
    EXPECT_LT(std::abs(sum - area) / area, 1e-9) << "seed " << seed;
    std::printf("  tube, 150 sites, seed %llu: cells' areas add up to %.12f of the surface's %.6f mm^2 (%.1e relative), "
                "%zu pieces\n",
                (unsigned long long)seed, sum, area, std::abs(sum - area) / area, cells.pieces);
    // The diagram's pieces of each triangle add up to it, and its integrals are integrate()'s.
    const RestrictedVoronoiDiagram d = rvd.diagram(sites);
    std::vector<double> per_face(tube.faceCount(), 0);
    for (const RvdPiece& p : d.pieces) {
      double piece_area = 0;
      for (std::size_t k = 1; k + 1 < p.vertices.size(); ++k)
        piece_area += 0.5 * (p.vertices[k].position - p.vertices[0].position)
                                .cross(p.vertices[k + 1].position - p.vertices[0].position)
                                .norm();
      per_face[p.face] += piece_area;
    }
    double worst = 0;
    for (std::size_t f = 0; f < tube.faceCount(); ++f) {
      const auto& t = tube.triangles[f];
      const double a =
          0.5 * (tube.positions[t[1]] - tube.positions[t[0]]).cross(tube.positions[t[2]] - tube.positions[t[0]]).norm();
      worst = std::max(worst, std::abs(per_face[f] - a) / a);
    }
    EXPECT_LT(worst, 1e-9);
    for (std::size_t i = 0; i < sites.size(); ++i) EXPECT_DOUBLE_EQ(d.integrals.mass[i], cells.mass[i]);
  }
}

TEST(RestrictedVoronoi, vulkan_kernel_agrees_with_the_native_one) {
  CASTFORGE_REQUIRE_VULKAN(context);
  const mesh::TriangleMesh tube = test::openTube(35, 200, 96, 120);
  std::vector<double> rho(tube.vertexCount());
  for (std::size_t v = 0; v < rho.size(); ++v) rho[v] = 0.3 + 0.7 * std::pow(std::sin(tube.positions[v].z() / 30), 2);
  RestrictedVoronoi native(tube, rho, {.backend = gpu::Backend::Cpu});
  RestrictedVoronoi vulkan(tube, rho, {.backend = gpu::Backend::Gpu});
  for (int n : {20, 150, 600}) {
    const auto sites = sampleSites(tube, rho, n, 5);
    const CellIntegrals a = native.integrate(sites), b = vulkan.integrate(sites);
    EXPECT_EQ(b.backend, "gpu");
    double worst_mass = 0, worst_centroid = 0, worst_energy = 0;
    for (int i = 0; i < n; ++i) {
      worst_mass = std::max(worst_mass, std::abs(a.mass[i] - b.mass[i]) / a.mass[i]);
      worst_centroid = std::max(worst_centroid, (a.centroid[i] - b.centroid[i]).norm());
      worst_energy = std::max(worst_energy, std::abs(a.energy[i] - b.energy[i]) / a.energy[i]);
    }
    EXPECT_LT(worst_mass, 2e-5) << n << " sites";
    EXPECT_LT(worst_centroid, 2e-4) << n << " sites";
    EXPECT_LT(worst_energy, 1e-4) << n << " sites";
    EXPECT_EQ(a.pieces, b.pieces) << n << " sites";
    std::printf("  tube, %d sites: Vulkan against native: mass %.1e relative, centroid %.1e mm, energy %.1e relative "
                "(worst cell); %zu pieces; %zu triangles left to the native code\n",
                n, worst_mass, worst_centroid, worst_energy, b.pieces, b.native_fallback_faces);
  }
}

TEST(RestrictedVoronoi, refuses_a_bad_density_and_no_sites) {
  const mesh::TriangleMesh sq = test::square(10, 2);
  std::vector<double> rho(sq.vertexCount(), 1.0);
  rho[3] = 0;
  EXPECT_THROW(RestrictedVoronoi(sq, rho, {.backend = gpu::Backend::Cpu}), InputError);
  rho[3] = 1;
  EXPECT_THROW(RestrictedVoronoi(sq, std::vector<double>(2, 1.0), {.backend = gpu::Backend::Cpu}), InputError);
  RestrictedVoronoi rvd(sq, rho, {.backend = gpu::Backend::Cpu});
  EXPECT_THROW(rvd.integrate(std::vector<Eigen::Vector3d>{}), InputError);
}

}  // namespace
}  // namespace castforge::outer
