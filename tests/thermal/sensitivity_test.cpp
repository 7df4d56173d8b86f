#include "thermal/sensitivity.h"

#include <gtest/gtest.h>

#include <cmath>

#include "core/error.h"
#include "thermal_test_support.h"

using namespace castforge;
using namespace castforge::thermal;

TEST(Sensitivity, follows_equation_2_of_the_thermal_comfort_paper) {
  // No warming: C = 12 / 2 - 8 = -2; rho = (6 / 6)^2 = 1.
  EXPECT_DOUBLE_EQ(comfortSensitivity(33.0, 33.0, 0.7), -2.0);
  EXPECT_DOUBLE_EQ(cvtDensity(-2.0), 1.0);
  // Strong warming: C -> 4, rho -> 0.
  EXPECT_NEAR(comfortSensitivity(60.0, 30.0, 1.25), 4.0, 1e-12);
  EXPECT_NEAR(cvtDensity(4.0), 0.0, 1e-15);
  // T - tau = 2 degC on the forearm (alpha 0.7): 12 / (1 + e^-1.4) - 8.
  EXPECT_NEAR(comfortSensitivity(35.0, 33.0, 0.7), 12.0 / (1.0 + std::exp(-1.4)) - 8.0, 1e-12);
  EXPECT_NEAR(cvtDensity(1.0), 0.25, 1e-15);
  // T < tau is clamped to no warming.
  EXPECT_DOUBLE_EQ(comfortSensitivity(31.0, 33.0, 0.7), -2.0);
}

TEST(Sensitivity, alpha_by_body_part_and_unknown_parts_are_errors) {
  EXPECT_DOUBLE_EQ(alphaForBodyPart("forearm"), 0.7);
  EXPECT_DOUBLE_EQ(alphaForBodyPart("neck"), 1.25);
  EXPECT_DOUBLE_EQ(alphaForBodyPart("lower-leg"), 0.4);
  try {
    alphaForBodyPart("elbow");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("elbow"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("--alpha"), std::string::npos);
  }
}

TEST(Sensitivity, clamped_area_is_reported_and_all_clamped_is_an_error) {
  auto square = test::gridSquare(50, 0, 10);  // 100 x 100 mm, 121 vertices
  std::vector<double> T(square.vertexCount(), 35.0), tau(square.vertexCount(), 33.0);
  for (std::size_t i = 0; i < square.vertexCount(); ++i)
    if (square.positions[i].x() < -49) T[i] = 32.0;  // one column of 11 vertices, area 11 * (10*10/... ) below
  auto r = computeSensitivity(square, T, tau, 0.7);
  EXPECT_EQ(r.clamped_vertices, 11u);
  // Edge-column vertex areas: 2 corner vertices touching 1 or 2 triangles, 9 inner ones 3 triangles of 50 mm^2.
  EXPECT_NEAR(r.clamped_area_mm2, (9 * 3 + 1 + 2) * 50.0 / 3.0, 1e-9);
  ASSERT_EQ(r.warnings.size(), 1u);
  EXPECT_NE(r.warnings[0].find("11 vertices"), std::string::npos);
  EXPECT_DOUBLE_EQ(r.C[0], -2.0);
  EXPECT_DOUBLE_EQ(r.rho[0], 1.0);
  std::vector<double> cold(square.vertexCount(), 30.0);
  try {
    computeSensitivity(square, cold, tau, 0.7);
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("swapped"), std::string::npos);
  }
}
