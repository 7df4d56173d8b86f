#include "thermal/thermal_projection.h"

#include <gtest/gtest.h>

#include <cmath>

#include "../gpu/gpu_test_support.h"
#include "sample/body_part.h"
#include "thermal/thermal_mapping.h"
#include "thermal_test_support.h"

using namespace castforge;
using namespace castforge::thermal;

namespace {

// An image whose value is a smooth function of the pixel, with a NaN block to exercise no-data.
ThermalImage smoothImage(const Camera& camera, bool with_nan_block) {
  ThermalImage img;
  img.width = camera.intrinsics.width;
  img.height = camera.intrinsics.height;
  img.celsius.resize(std::size_t(img.width) * img.height);
  for (int y = 0; y < img.height; ++y)
    for (int x = 0; x < img.width; ++x) {
      float v = 30.0f + 4.0f * std::sin(0.03f * x) * std::cos(0.02f * y);
      if (with_nan_block && x > 100 && x < 130 && y > 60 && y < 90) v = NAN;
      img.celsius[std::size_t(y) * img.width + x] = v;
    }
  return img;
}

std::vector<ThermalView> forearmViews(int count, int width, int height) {
  std::vector<ThermalView> views;
  for (int v = 0; v < count; ++v) {
    const double angle = v * 2 * M_PI / count + 0.3;
    auto camera = test::lookAt({500 * std::cos(angle), 500 * std::sin(angle), 125}, {0, 0, 125}, {0, 0, 1}, width, height,
                               0.9 * height, "view" + std::to_string(v));
    camera.intrinsics.distortion = {-0.05, 0.01, 0.001, -0.0005, 0.0};
    views.push_back({camera.name, camera, smoothImage(camera, v == 0)});
  }
  return views;
}

}  // namespace

// Visibility: a small square 100 mm in front of a large one hides its centre from the camera;
// the hidden vertices of the back square take no weight from that view, the others do.
TEST(ThermalProjection, hidden_vertices_take_no_colour_from_the_view) {
  auto scene = test::gridSquare(60, 0, 24);  // back square, vertices every 5 mm
  const std::size_t back_vertices = scene.vertexCount();
  test::append(scene, test::gridSquare(20, 100, 4));
  auto camera = test::lookAt({0, 0, 600}, {0, 0, 0}, {0, 1, 0}, 201, 201, 250);
  ThermalImage img;
  img.width = img.height = 201;
  img.celsius.assign(201 * 201, 33.0f);
  std::vector<ThermalView> views{{"front", camera, img}};
  const auto normals = vertexNormals(scene);
  auto check = [&](const ViewAccumulation& acc) {
    std::size_t hidden = 0, shown = 0;
    for (std::size_t i = 0; i < back_vertices; ++i) {
      const auto& p = scene.positions[i];
      // The front square (half 20 at distance 500) shadows |x|, |y| < 20 * 600 / 500 = 24 mm on the back one.
      const bool in_shadow = std::abs(p.x()) < 23 && std::abs(p.y()) < 23;
      // Vertices on the square's own outline are silhouette vertices (background beside them): excluded.
      const bool on_outline = std::abs(p.x()) > 58 || std::abs(p.y()) > 58;
      const bool clear = (std::abs(p.x()) > 26 || std::abs(p.y()) > 26) && !on_outline;
      if (in_shadow) {
        EXPECT_EQ(acc.weight[i], 0.0f) << "hidden vertex " << i << " at " << p.transpose();
        ++hidden;
      } else if (clear) {
        EXPECT_GT(acc.weight[i], 0.5f) << "visible vertex " << i << " at " << p.transpose();
        EXPECT_NEAR(acc.weighted_celsius[i] / acc.weight[i], 33.0f, 1e-4f);
        ++shown;
      }
    }
    EXPECT_GT(hidden, 50u);
    EXPECT_GT(shown, 300u);
    for (std::size_t i = back_vertices; i < scene.vertexCount(); ++i)  // the occluder's inner vertices are seen
      if (scene.positions[i].head<2>().lpNorm<Eigen::Infinity>() < 19) {
        EXPECT_GT(acc.weight[i], 0.5f);
      }
  };
  check(projectViewsNative({scene, normals, views}, {}));
  CASTFORGE_REQUIRE_VULKAN(context);
  ThermalProjection projection(*context, scene, normals);
  check(projection.run(views, {}));
}

TEST(ThermalProjection, back_faces_and_out_of_image_vertices_get_nothing) {
  auto square = test::gridSquare(50, 0, 10);
  auto behind = test::lookAt({0, 0, -500}, {0, 0, 0}, {0, 1, 0}, 101, 101, 200);  // sees the square's back
  auto aside = test::lookAt({0, 0, 500}, {1000, 0, 0}, {0, 1, 0}, 101, 101, 200);  // looks away
  ThermalImage img;
  img.width = img.height = 101;
  img.celsius.assign(101 * 101, 30.0f);
  const auto normals = vertexNormals(square);
  for (const auto& camera : {behind, aside}) {
    std::vector<ThermalView> views{{"v", camera, img}};
    auto acc = projectViewsNative({square, normals, views}, {});
    EXPECT_EQ(acc.vertices_seen_per_view[0], 0u);
  }
}

TEST(ThermalProjection, image_size_must_match_the_camera) {
  auto square = test::gridSquare(50, 0, 4);
  auto camera = test::lookAt({0, 0, 500}, {0, 0, 0}, {0, 1, 0}, 101, 101, 200);
  ThermalImage img;
  img.width = 100;
  img.height = 101;
  img.celsius.assign(100 * 101, 30.0f);
  std::vector<ThermalView> views{{"T/front", camera, img}};
  try {
    projectViewsNative({square, vertexNormals(square), views}, {});
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("T/front"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("100x101"), std::string::npos);
  }
}

// Conformance on the forearm with 4 distorted views, one with a NaN block. Both backends compute in
// float with the same operations; differences come from rounding (and the GPU compiler's freedom to
// fuse multiply-adds), which can flip a visibility or border decision for a vertex exactly at a
// threshold. Tolerance: weights and blended temperatures agree to 1e-4 relative on at least 99.9%
// of the vertices, and per-view seen counts to 0.1%.
TEST(ThermalProjectionConformance, vulkan_equals_native_on_the_forearm) {
  CASTFORGE_REQUIRE_VULKAN(context);
  auto arm = sample::generateSample(sample::BodyPart::Forearm, {.target_triangles = 40000});
  auto views = forearmViews(4, 320, 240);
  const auto normals = vertexNormals(arm);
  auto native = projectViewsNative({arm, normals, views}, {});
  ThermalProjection projection(*context, arm, normals);
  auto gpu = projection.run(views, {});
  std::size_t differ = 0, seen = 0;
  for (std::size_t i = 0; i < arm.vertexCount(); ++i) {
    seen += native.weight[i] > 0;
    const bool weight_ok = std::abs(native.weight[i] - gpu.weight[i]) <= 1e-4f * std::max(1.0f, native.weight[i]);
    const bool value_ok = native.weight[i] == 0 ||
                          std::abs(native.weighted_celsius[i] / native.weight[i] - gpu.weighted_celsius[i] / gpu.weight[i]) <= 1e-3f;
    differ += !(weight_ok && value_ok);
  }
  EXPECT_GT(seen, arm.vertexCount() * 9 / 10);
  EXPECT_LE(differ, arm.vertexCount() / 1000);
  for (std::size_t v = 0; v < views.size(); ++v) {
    EXPECT_GT(native.vertices_seen_per_view[v], arm.vertexCount() / 5);
    EXPECT_NEAR(double(gpu.vertices_seen_per_view[v]), double(native.vertices_seen_per_view[v]),
                1e-3 * native.vertices_seen_per_view[v] + 1);
  }
}
