#include "thermal/skin_under_cast.h"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "core/error.h"
#include "mesh/mesh_topology.h"

namespace castforge::thermal {
namespace {

// An open cylinder along z: radius R, z from z0 to z1, nu vertices around, nz rings.
mesh::TriangleMesh cylinder(double R, double z0, double z1, int nu, int nz) {
  mesh::TriangleMesh m;
  for (int j = 0; j < nz; ++j)
    for (int i = 0; i < nu; ++i) {
      const double a = 2 * std::numbers::pi * i / nu;
      m.positions.emplace_back(R * std::cos(a), R * std::sin(a), z0 + (z1 - z0) * j / (nz - 1));
    }
  for (int j = 0; j + 1 < nz; ++j)
    for (int i = 0; i < nu; ++i) {
      const uint32_t a = uint32_t(j * nu + i), b = uint32_t(j * nu + (i + 1) % nu), c = a + uint32_t(nu), d = b + uint32_t(nu);
      m.triangles.push_back({a, b, d});
      m.triangles.push_back({a, d, c});
    }
  return m;
}

double faceZ(const mesh::TriangleMesh& m, std::size_t f) {
  const auto& t = m.triangles[f];
  return (m.positions[t[0]].z() + m.positions[t[1]].z() + m.positions[t[2]].z()) / 3;
}

TEST(SkinUnderCast, a_cylinder_covered_uniformly_with_fraction_f_gives_tau_plus_f_times_the_warming) {
  // A fine pattern (diagonal stripes 1.75 mm apart << l = 5 mm) covering 60 % of every ring and column.
  const int nu = 512, nz = 201;
  const mesh::TriangleMesh m = cylinder(40, 0, 100, nu, nz);  // 0.49 x 0.5 mm quads
  std::vector<double> covered(m.faceCount());
  for (std::size_t f = 0; f < m.faceCount(); ++f) {
    const std::size_t quad = f / 2, ring = quad / std::size_t(nu), column = quad % std::size_t(nu);
    covered[f] = (ring + column) % 5 < 3 ? 1.0 : 0.0;
  }
  const std::vector<double> T(m.vertexCount(), 35.0), tau(m.vertexCount(), 32.0);
  const SkinUnderCast s = predictSkinUnderCast(m, T, tau, covered, {});
  // Within 1 % of tau + 0.6 (T - tau) more than l from the cut ends; at the ends, where the pattern
  // stops and conduction averages over one side only, within 2 %.
  double worst_inside = 0, worst_end = 0;
  for (std::size_t i = 0; i < m.vertexCount(); ++i) {
    const double e = std::abs((s.theta[i] - tau[i]) / 3.0 - 0.6) / 0.6, z = m.positions[i].z();
    (z > 5 && z < 95 ? worst_inside : worst_end) = std::max(z > 5 && z < 95 ? worst_inside : worst_end, e);
  }
  EXPECT_LT(worst_inside, 0.01);
  EXPECT_LT(worst_end, 0.02);
  // Every face covered by the same share 0.6 (a pattern finer than the mesh): 0.6 everywhere.
  const SkinUnderCast even = predictSkinUnderCast(m, T, tau, std::vector<double>(m.faceCount(), 0.6), {});
  for (std::size_t i = 0; i < m.vertexCount(); i += 97) ASSERT_NEAR(even.theta[i], 32 + 0.6 * 3, 1e-6);
  // Without lateral conduction the pattern shows through.
  const std::vector<double> raw = coveredFraction(m, covered, 0);
  EXPECT_GT(*std::max_element(raw.begin(), raw.end()) - *std::min_element(raw.begin(), raw.end()), 0.3);
}

TEST(SkinUnderCast, a_coverage_step_decays_as_exp_of_minus_x_over_l) {
  // Covered for z < 0, open for z > 0; far ends (Neumann) 10 l away.
  const double l = 5.0;
  const mesh::TriangleMesh m = cylinder(40, -50, 50, 128, 401);  // 0.25 mm rings
  std::vector<double> covered(m.faceCount());
  for (std::size_t f = 0; f < m.faceCount(); ++f) covered[f] = faceZ(m, f) < 0 ? 1.0 : 0.0;
  const std::vector<double> f = coveredFraction(m, covered, l);
  double worst = 0;
  for (std::size_t i = 0; i < m.vertexCount(); ++i) {
    const double z = m.positions[i].z();
    if (std::abs(z) > 4 * l) continue;
    const double exact = z < 0 ? 1 - 0.5 * std::exp(z / l) : 0.5 * std::exp(-z / l);
    worst = std::max(worst, std::abs(f[i] - exact) / 0.5);  // against the step's half-height
  }
  EXPECT_LT(worst, 0.02);
  // The decay length fitted between l and 3 l on the open side.
  double sxx = 0, sxy = 0, sx = 0, sy = 0;
  int n = 0;
  for (std::size_t i = 0; i < m.vertexCount(); i += 128) {
    const double z = m.positions[i].z();
    if (z < l || z > 3 * l) continue;
    const double y = std::log(f[i]);
    sx += z, sy += y, sxx += z * z, sxy += z * y, ++n;
  }
  const double slope = (n * sxy - sx * sy) / (n * sxx - sx * sx);
  EXPECT_NEAR(-1 / slope, l, 0.02 * l);
}

TEST(SkinUnderCast, face_coverage_clips_each_triangle_at_the_band_iso_line) {
  mesh::TriangleMesh m;
  m.positions = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
  m.triangles = {{0, 1, 2}};
  EXPECT_DOUBLE_EQ(faceCoverage(m, {0.f, 0.f, 0.f}, 1.5)[0], 1.0);
  EXPECT_DOUBLE_EQ(faceCoverage(m, {2.f, 2.f, 2.f}, 1.5)[0], 0.0);
  // d = 2 x: covered where x <= 0.75, i.e. all but the corner triangle beyond x = 0.75 (0.25^2 of the area).
  EXPECT_NEAR(faceCoverage(m, {0.f, 2.f, 0.f}, 1.5)[0], 1 - 0.25 * 0.25, 1e-12);
  // d = 2 (1 - x): covered only beyond x = 0.25: the corner at (1, 0), (0.75)^2 of the area.
  EXPECT_NEAR(faceCoverage(m, {2.f, 0.f, 2.f}, 1.5)[0], 0.75 * 0.75, 1e-12);
}

TEST(SkinUnderCast, the_local_sensation_follows_zhangs_static_model_and_the_options_are_validated) {
  EXPECT_DOUBLE_EQ(localSensation(0, sample::BodyPart::Forearm), 0);
  // Forearm: C1+ 0.7 + K1 0.1 = 0.8 per degC.
  EXPECT_NEAR(localSensation(2, sample::BodyPart::Forearm), 4 * (2 / (1 + std::exp(-1.6)) - 1), 1e-12);
  EXPECT_NEAR(localSensation(-2, sample::BodyPart::LowerLeg), 4 * (2 / (1 + std::exp(0.78)) - 1), 1e-12);
  EXPECT_GT(localSensation(1, sample::BodyPart::Neck), localSensation(1, sample::BodyPart::LowerLeg));
  SkinUnderCastOptions o;
  o.conduction_length_mm = -1;
  EXPECT_THROW(o.validate(), InputError);
}

TEST(SkinUnderCast, comfort_figures_split_the_sensitive_half_by_the_area_median_of_C) {
  const mesh::TriangleMesh m = cylinder(40, 0, 100, 64, 51);
  std::vector<double> tau(m.vertexCount(), 32), theta(m.vertexCount()), C(m.vertexCount());
  for (std::size_t i = 0; i < m.vertexCount(); ++i) {
    const bool upper = m.positions[i].z() > 50;
    C[i] = upper ? 3 : -1;
    theta[i] = 32 + (upper ? 2.0 : 0.5);
  }
  const ComfortFigures c = comfortFigures(m, theta, tau, C);
  EXPECT_NEAR(c.sensitive.mean, 2.0, 1e-9);
  EXPECT_NEAR(c.sensitive.p95, 2.0, 1e-9);
  EXPECT_NEAR(c.sensitive.above_1c_fraction, 1.0, 1e-9);
  EXPECT_NEAR(c.all.above_1c_fraction, c.sensitive.area_mm2 / c.all.area_mm2, 1e-9);
  EXPECT_NEAR(c.all.area_mm2, 100 * 64 * 80 * std::sin(std::numbers::pi / 64), 1.0);  // the 64-gon's lateral area
}

}  // namespace
}  // namespace castforge::thermal
