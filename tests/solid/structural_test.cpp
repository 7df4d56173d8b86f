#include "solid/structural.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <numbers>

#include "core/error.h"

using namespace castforge;
using namespace castforge::solid;

namespace {

/// An open tube along +z (radius R, length L), nu segments round and nz along, triangles CCW seen
/// from outside, with the "distance" property of cutBandSurface (0 on the two cut ends).
mesh::TriangleMesh tube(double R, double L, int nu, int nz) {
  mesh::TriangleMesh m;
  for (int j = 0; j <= nz; ++j)
    for (int i = 0; i < nu; ++i) {
      const double a = 2 * std::numbers::pi * i / nu;
      m.positions.emplace_back(R * std::cos(a), R * std::sin(a), L * j / nz);
    }
  auto id = [&](int i, int j) { return uint32_t(j * nu + (i % nu)); };
  for (int j = 0; j < nz; ++j)
    for (int i = 0; i < nu; ++i) {
      m.triangles.push_back({id(i, j), id(i + 1, j), id(i + 1, j + 1)});
      m.triangles.push_back({id(i, j), id(i + 1, j + 1), id(i, j + 1)});
    }
  std::vector<double> d(m.vertexCount());
  for (std::size_t v = 0; v < d.size(); ++v) d[v] = std::min(m.positions[v].z(), L - m.positions[v].z());
  m.vertex_properties["distance"] = d;
  return m;
}

/// A flat rectangle [0, a] x [0, b] in z = 0, n x m quads.
mesh::TriangleMesh rectangle(double a, double b, int n, int m) {
  mesh::TriangleMesh r;
  for (int j = 0; j <= m; ++j)
    for (int i = 0; i <= n; ++i) r.positions.emplace_back(a * i / n + 0.013 * a / n * ((i * 7 + j * 3) % 5 - 2) * (i > 0 && i < n),
                                                           b * j / m, 0.0);
  auto id = [&](int i, int j) { return uint32_t(j * (n + 1) + i); };
  for (int j = 0; j < m; ++j)
    for (int i = 0; i < n; ++i) {
      r.triangles.push_back({id(i, j), id(i + 1, j), id(i + 1, j + 1)});
      r.triangles.push_back({id(i, j), id(i + 1, j + 1), id(i, j + 1)});
    }
  return r;
}

StructuralOptions fastOptions() {
  StructuralOptions o;
  o.solid.voxel_size_mm = 1.0;  // tests: coarser level set than the 0.5 mm default
  o.solid.check_self_intersections = false;
  o.analysis.three_point.load_n = 200;
  return o;
}

}  // namespace

TEST(HarmonicThickness, reproduces_a_linear_field_between_two_constrained_ends) {
  // The cotangent Laplacian is exact for linear functions on any planar mesh (perturbed vertices here),
  // and the long sides are free (Neumann): t(x) = 4 + 2 x / a.
  const mesh::TriangleMesh r = rectangle(40, 10, 40, 10);
  std::vector<double> values(r.vertexCount(), 0.0);
  std::vector<uint8_t> fixed(r.vertexCount(), 0);
  for (std::size_t v = 0; v < r.vertexCount(); ++v) {
    const double x = r.positions[v].x();
    if (x < 1e-9) fixed[v] = 1, values[v] = 4;
    if (x > 40 - 1e-9) fixed[v] = 1, values[v] = 6;
  }
  const std::vector<double> t = harmonicThickness(r, values, fixed, 4, 6);
  double worst = 0;
  for (std::size_t v = 0; v < r.vertexCount(); ++v) worst = std::max(worst, std::abs(t[v] - (4 + 2 * r.positions[v].x() / 40)));
  EXPECT_LT(worst, 1e-6);
  // Clamping: constraints outside [lo, hi] are cut to the range.
  for (double& v : values) v *= 2;
  for (const double x : harmonicThickness(r, values, fixed, 4, 6)) {
    EXPECT_GE(x, 4);
    EXPECT_LE(x, 6);
  }
  EXPECT_THROW(harmonicThickness(r, std::vector<double>(3, 4.0), fixed, 4, 6), InputError);
}

TEST(HarmonicThickness, unconstrained_parts_get_the_lower_bound) {
  const mesh::TriangleMesh r = rectangle(10, 10, 5, 5);
  const std::vector<double> t = harmonicThickness(r, std::vector<double>(r.vertexCount(), 5.0),
                                                  std::vector<uint8_t>(r.vertexCount(), 0), 4, 6);
  for (const double x : t) EXPECT_NEAR(x, 4, 1e-6);
}

TEST(CastEndVertices, finds_the_cut_ends_not_the_hole_rims) {
  mesh::TriangleMesh m = tube(20, 60, 48, 30);
  std::vector<uint8_t> ends = castEndVertices(m);
  std::size_t count = 0;
  for (std::size_t v = 0; v < m.vertexCount(); ++v) {
    const double z = m.positions[v].z();
    const bool at_end = z < 1e-9 || z > 60 - 1e-9;
    EXPECT_EQ(bool(ends[v]), at_end) << v;
    count += ends[v];
  }
  EXPECT_EQ(count, 2u * 48);
  m.vertex_properties.clear();  // the fallback: extremes along the principal axis
  ends = castEndVertices(m);
  count = 0;
  for (const uint8_t e : ends) count += e;
  EXPECT_EQ(count, 2u * 48);
}

TEST(StructuralEnhancement, rejects_impossible_options_naming_the_field) {
  const mesh::TriangleMesh m = tube(20, 60, 24, 10);
  auto message = [&](StructuralOptions o) {
    try {
      enhanceStructure(m, o);
    } catch (const InputError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  StructuralOptions o;
  o.t_min_mm = 7;
  EXPECT_NE(message(o).find("t_min_mm"), std::string::npos) << message(o);
  o = {};
  o.delta_t_mm = 0;
  EXPECT_NE(message(o).find("delta_t_mm"), std::string::npos);
  o = {};
  o.safety_factor = -1;
  EXPECT_NE(message(o).find("safety_factor"), std::string::npos);
  o = {};
  o.max_iterations = 0;
  EXPECT_NE(message(o).find("max_iterations"), std::string::npos);
}

TEST(StructuralEnhancement, thickens_where_the_stress_is_high_until_the_risky_set_is_empty) {
  // A 4 mm tube (R 16 mm, 120 mm) under 3-point bending: with sigma_bar at 85 % of the first peak the
  // loop must thicken at least once, and stop with every voxel outside the contact zone below sigma_bar.
  const mesh::TriangleMesh band = tube(16, 120, 72, 60);
  StructuralOptions o = fastOptions();
  // Analysed as the loop analyses (FEA voxels sampled from the level set), so the loop's first
  // iteration must reproduce it exactly.
  CastSolidOptions first_options = o.solid;
  first_options.analysis_voxel_size_mm = o.analysis.voxel_size_mm;
  CastSolidResult first = buildCastSolid(band, std::vector<double>(band.vertexCount(), o.t_min_mm), first_options);
  const CastAnalysis a = analyzeCast(std::move(first.analysis_grid), o.analysis);
  ASSERT_GT(a.peak_von_mises_mpa, 0);
  o.sigma_bar_mpa = 0.85 * a.peak_von_mises_mpa;
  const StructuralResult s = enhanceStructure(band, o);
  for (const auto& h : s.history)
    std::printf("iteration %d: t %.2f..%.2f mm (mean %.3f), %.1f g, peak %.3f MPa (sigma_bar %.3f), |R| = %zu, stiffness %.1f N/mm\n",
                h.iteration, h.t_min_mm, h.t_max_mm, h.t_mean_mm, h.weight_g, h.peak_von_mises_mpa, s.sigma_bar_mpa,
                h.risky_vertices, h.stiffness_n_per_mm);
  ASSERT_GE(s.history.size(), 2u);
  EXPECT_TRUE(s.risky_set_empty) << s.stop_reason;
  EXPECT_EQ(s.stop_reason, "risky set empty");
  EXPECT_GT(s.history[0].risky_vertices, 0u);
  EXPECT_EQ(s.history.back().risky_vertices, 0u);
  EXPECT_LE(s.analysis.peak_von_mises_mpa, *o.sigma_bar_mpa);
  EXPECT_NEAR(s.history[0].peak_von_mises_mpa, a.peak_von_mises_mpa, 1e-9 * a.peak_von_mises_mpa);  // deterministic
  const double t_max = *std::max_element(s.thickness_mm.begin(), s.thickness_mm.end());
  const double t_min = *std::min_element(s.thickness_mm.begin(), s.thickness_mm.end());
  EXPECT_GT(t_max, o.t_min_mm + 0.4);  // raised by delta_t where it was risky
  EXPECT_LE(t_max, o.t_max_mm + 1e-9);
  EXPECT_NEAR(t_min, o.t_min_mm, 1e-6);  // the cut ends stay at t_min
  EXPECT_GT(s.history.back().weight_g, s.history[0].weight_g);
  EXPECT_EQ(s.surface_von_mises_mpa.size(), band.vertexCount());
}

TEST(StructuralEnhancement, reports_when_t_max_cannot_carry_the_load) {
  const mesh::TriangleMesh band = tube(16, 120, 72, 60);
  StructuralOptions o = fastOptions();
  o.t_max_mm = 4.5;
  o.sigma_bar_mpa = 0.05;  // far below any stress the tube reaches at 4.5 mm
  const StructuralResult s = enhanceStructure(band, o);
  EXPECT_FALSE(s.risky_set_empty);
  EXPECT_EQ(s.stop_reason.rfind("t_max reached", 0), 0u) << s.stop_reason;
  // 4 mm, then 4.5 mm where risky, until every risky vertex sits at t_max: before max_iterations.
  EXPECT_GE(s.history.size(), 2u);
  EXPECT_LT(s.history.size(), std::size_t(o.max_iterations));
  EXPECT_EQ(s.history.back().risky_at_t_max, s.history.back().risky_vertices);
  EXPECT_NEAR(*std::max_element(s.thickness_mm.begin(), s.thickness_mm.end()), o.t_max_mm, 1e-9);
  EXPECT_GT(s.history.back().risky_at_t_max, 0u);
  EXPECT_GT(s.analysis.peak_von_mises_mpa, *o.sigma_bar_mpa);
}

TEST(UniformThickness, finds_the_thickness_of_a_target_weight) {
  const mesh::TriangleMesh band = tube(16, 80, 72, 40);
  StructuralOptions o = fastOptions();
  const CastSolidResult five = buildCastSolid(band, std::vector<double>(band.vertexCount(), 5.0), o.solid);
  const UniformThicknessCast u = uniformThicknessAtWeight(band, five.weight_g, o);
  EXPECT_NEAR(u.thickness_mm, 5.0, 0.1);
  EXPECT_LE(std::abs(u.weight_error), 0.005);
  EXPECT_LE(u.solid_builds, 5);
  EXPECT_GT(u.analysis.stiffness_n_per_mm, 0);
}
