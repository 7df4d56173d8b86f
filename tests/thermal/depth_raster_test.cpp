#include "thermal/depth_raster.h"

#include <gtest/gtest.h>

#include <cmath>

#include "../gpu/gpu_test_support.h"
#include "sample/body_part.h"
#include "thermal_test_support.h"

using namespace castforge;
using namespace castforge::thermal;

TEST(DepthRaster, square_facing_the_camera_has_its_analytic_depth_and_footprint) {
  // 100 mm square at 500 mm, f = 400 px: it spans 80 px, centred in a 161 x 121 image.
  auto square = test::gridSquare(50, 0, 10);
  auto camera = test::lookAt({0, 0, 500}, {0, 0, 0}, {0, 1, 0}, 161, 121, 400);
  DepthMap d = rasterizeDepth(square, camera);
  int covered = 0;
  for (int y = 0; y < d.height; ++y)
    for (int x = 0; x < d.width; ++x)
      if (std::isfinite(d.at(x, y))) {
        ++covered;
        EXPECT_NEAR(d.at(x, y), 500.0f, 1e-3f);
      }
  // Pixel centres within [-40, 40] px of the principal point: 81 x 81.
  EXPECT_EQ(covered, 81 * 81);
  EXPECT_TRUE(std::isinf(d.at(0, 0)));
}

TEST(DepthRaster, tilted_plane_depth_is_perspective_correct) {
  // A plane tilted 45 degrees about the image x axis: depth along a column is z = 500 - y_world, and
  // pixel v sees y = (v - cy) z / f, so z = 500 / (1 + (v - cy)/f). Linear interpolation of z in
  // screen space would be wrong by up to ~1 mm here.
  mesh::TriangleMesh plane;
  plane.positions = {{-100, -100, -100}, {100, -100, -100}, {100, 100, 100}, {-100, 100, 100}};
  plane.triangles = {{0, 1, 2}, {0, 2, 3}};
  auto camera = test::lookAt({0, 0, 500}, {0, 0, 0}, {0, 1, 0}, 201, 201, 300);
  DepthMap d = rasterizeDepth(plane, camera);
  for (int v : {50, 80, 100, 120, 140}) {
    const double f = 300, cy = 100;
    // Camera y points down = world -y; world y of the ray at depth z is -(v - cy) z / f;
    // the plane has world z = world y, and camera depth = 500 - world z.
    const double z = 500.0 / (1.0 - (v - cy) / f);
    EXPECT_NEAR(d.at(100, v), z, 1e-3 * z) << v;
  }
}

TEST(DepthRaster, nearer_surface_wins_and_faces_are_reported) {
  auto scene = test::gridSquare(50, 0, 4);
  test::append(scene, test::gridSquare(20, 100, 2));  // smaller square 100 mm closer to the camera
  auto camera = test::lookAt({0, 0, 500}, {0, 0, 0}, {0, 1, 0}, 101, 101, 200);
  DepthMap d = rasterizeDepth(scene, camera, true);
  EXPECT_NEAR(d.at(50, 50), 400.0f, 1e-3f);
  EXPECT_GE(d.face[50 * 101 + 50], 32u);  // a face of the front square
  EXPECT_NEAR(d.at(50, 50 + 15), 500.0f, 1e-3f);  // outside the front square's footprint (10 px)
  EXPECT_LT(d.face[(50 + 15) * 101 + 50], 32u);
}

// Conformance: the shader and the native raster draw the same depth map of the forearm sample.
// Tolerance: pixels on triangle edges may fall either way under float rounding, so at most 0.1% of
// the covered pixels differ in coverage; where both cover a pixel the depths agree to 1e-5 relative
// or (edge pixels taking the neighbouring triangle) to 0.5 mm.
TEST(DepthRasterConformance, vulkan_equals_native_on_the_forearm) {
  CASTFORGE_REQUIRE_VULKAN(context);
  auto arm = sample::generateSample(sample::BodyPart::Forearm, {.target_triangles = 40000});
  DepthRaster raster(*context, arm);
  for (int view = 0; view < 4; ++view) {
    const double angle = view * M_PI / 2;
    auto camera = test::lookAt({500 * std::cos(angle), 500 * std::sin(angle), 125}, {0, 0, 125}, {0, 0, 1}, 320, 240, 300,
                               "view" + std::to_string(view));
    DepthMap native = rasterizeDepth(arm, camera);
    DepthMap gpu = raster.run(camera);
    std::size_t covered = 0, mismatch = 0, far = 0;
    for (std::size_t i = 0; i < native.depth.size(); ++i) {
      const bool a = std::isfinite(native.depth[i]), b = std::isfinite(gpu.depth[i]);
      covered += a;
      if (a != b) {
        ++mismatch;
        continue;
      }
      if (a && std::abs(native.depth[i] - gpu.depth[i]) > 1e-5f * native.depth[i]) far += std::abs(native.depth[i] - gpu.depth[i]) > 0.5f;
    }
    EXPECT_GT(covered, 4000u);  // the limb spans ~150 x 50 px at 500 mm with f = 300
    EXPECT_LE(mismatch, covered / 1000) << view;
    EXPECT_EQ(far, 0u) << view;
  }
}

// Edge cases on both backends: a triangle crossing the near plane (skipped by both), zero-area
// triangles (drawn by neither), a triangle whose vertices project exactly onto pixel centres on the
// image border, and a triangle partly outside the image (clipped to it).
TEST(DepthRasterConformance, edge_cases_agree) {
  CASTFORGE_REQUIRE_VULKAN(context);
  auto camera = test::lookAt({0, 0, 500}, {0, 0, 0}, {0, 1, 0}, 101, 81, 250);
  mesh::TriangleMesh scene;
  auto add = [&](Eigen::Vector3d a, Eigen::Vector3d b, Eigen::Vector3d c) {
    const uint32_t base = uint32_t(scene.positions.size());
    scene.positions.insert(scene.positions.end(), {a, b, c});
    scene.triangles.push_back({base, base + 1, base + 2});
  };
  add({-10, -10, 0}, {10, -10, 0}, {0, 10, 600});        // one vertex behind the camera: skipped
  add({-20, 0, 0}, {0, 0, 0}, {20, 0, 0});               // collinear: zero area
  add({5, 5, 0}, {5, 5, 0}, {6, 7, 0});                  // repeated vertex: zero area
  // Border pixel centres: x = 0 and x = 100 at depth 500 are (-cx) * 500 / 250 = -100 mm and +100 mm.
  add({-100, -20, 0}, {100, -20, 0}, {0, 20, 0});
  add({150, 40, 100}, {300, 40, 100}, {150, 120, 100});  // mostly outside the image
  DepthRaster raster(*context, scene);
  DepthMap native = rasterizeDepth(scene, camera), gpu = raster.run(camera);
  std::size_t covered = 0;
  for (std::size_t i = 0; i < native.depth.size(); ++i) {
    ASSERT_EQ(std::isfinite(native.depth[i]), std::isfinite(gpu.depth[i])) << "pixel " << i;
    if (std::isfinite(native.depth[i])) {
      ++covered;
      EXPECT_NEAR(native.depth[i], gpu.depth[i], 1e-4f * native.depth[i]);
    }
  }
  EXPECT_GT(covered, 500u);
  EXPECT_TRUE(std::isfinite(native.at(0, 50)));    // the border triangle's corners sit on border pixel centres
  EXPECT_TRUE(std::isfinite(native.at(100, 50)));  // (world y = -20 mm is row cy + 250 * 20 / 500 = 50)
}
