#include "thermal/thermal_mapping.h"

#include <gtest/gtest.h>

#include <cmath>

#include "../gpu/gpu_test_support.h"
#include "core/error.h"
#include "mesh/trim.h"
#include "sample/body_part.h"
#include "thermal/synthetic_capture.h"
#include "thermal_test_support.h"

using namespace castforge;
using namespace castforge::thermal;

TEST(HarmonicFill, reproduces_a_linear_field_on_a_plane) {
  auto square = test::gridSquare(50, 0, 20);
  std::vector<double> values(square.vertexCount());
  std::vector<uint8_t> known(square.vertexCount(), 1);
  for (std::size_t i = 0; i < values.size(); ++i) {
    const auto& p = square.positions[i];
    values[i] = 30.0 + 0.05 * p.x() - 0.02 * p.y();
    if (p.head<2>().norm() < 30) known[i] = 0;  // a hole of unknown values
  }
  auto exact = values;
  for (std::size_t i = 0; i < values.size(); ++i)
    if (!known[i]) values[i] = 0;
  auto filled = harmonicFill(square, values, known);
  for (std::size_t i = 0; i < values.size(); ++i) EXPECT_NEAR(filled[i], exact[i], 1e-4) << i;
}

TEST(HarmonicFill, regions_without_known_neighbours_get_the_mean_and_a_warning) {
  auto scene = test::gridSquare(50, 0, 4);
  test::append(scene, test::gridSquare(10, 50, 2));  // a separate component, entirely unknown
  std::vector<double> values(scene.vertexCount(), 0.0);
  std::vector<uint8_t> known(scene.vertexCount(), 0);
  for (std::size_t i = 0; i < 25; ++i) {
    values[i] = i % 2 ? 30.0 : 34.0;
    known[i] = 1;
  }
  std::vector<std::string> warnings;
  auto filled = harmonicFill(scene, values, known, &warnings);
  ASSERT_EQ(warnings.size(), 1u);
  EXPECT_NE(warnings[0].find("9 vertices"), std::string::npos) << warnings[0];
  for (std::size_t i = 25; i < scene.vertexCount(); ++i) EXPECT_NEAR(filled[i], (12 * 30.0 + 13 * 34.0) / 25.0, 1e-12);
}

namespace {
MappingOptions on(gpu::Backend backend) {
  MappingOptions options;
  options.backend = backend;
  return options;
}

struct RoundTrip {
  mesh::TriangleMesh arm;
  ThermalFields fields;
  Capture capture;
};
const RoundTrip& forearmRoundTrip() {
  static const RoundTrip rt = [] {
    RoundTrip r;
    r.arm = sample::generateSample(sample::BodyPart::Forearm, {});  // the 120k-triangle sample
    r.fields = syntheticThermalFields(r.arm, {.part = sample::BodyPart::Forearm, .seed = 3});
    SyntheticCaptureOptions options;
    options.body_part = "forearm";
    r.capture = renderSyntheticCapture(r.arm, r.fields, options);  // 4 views, 640 x 480
    return r;
  }();
  return rt;
}

double rmsOnSeen(const std::vector<double>& mapped, const std::vector<double>& truth, const std::vector<uint8_t>& seen) {
  double sum = 0;
  std::size_t n = 0;
  for (std::size_t i = 0; i < truth.size(); ++i)
    if (seen[i]) sum += (mapped[i] - truth[i]) * (mapped[i] - truth[i]), ++n;
  return std::sqrt(sum / double(n));
}
}  // namespace

// Must show: fields rendered into 4 views (by ray casting, an independent code path) and mapped
// back agree within 0.2 degC RMS on the vertices seen by a view, on the forearm sample.
TEST(ThermalMappingRoundTrip, four_views_of_the_forearm_map_back_within_0_2_degC_rms) {
  const auto& rt = forearmRoundTrip();
  auto result = mapCapture(rt.arm, rt.capture, on(gpu::Backend::Cpu));
  EXPECT_EQ(result.backend, "cpu");
  const double rms_T = rmsOnSeen(result.T.celsius, rt.fields.T, result.T.seen);
  const double rms_tau = rmsOnSeen(result.tau.celsius, rt.fields.tau, result.tau.seen);
  std::printf("round trip RMS: T %.4f degC, tau %.4f degC; coverage %.3f\n", rms_T, rms_tau, result.T.coverage);
  EXPECT_LT(rms_T, 0.2);
  EXPECT_LT(rms_tau, 0.2);
  EXPECT_GT(result.T.coverage, 0.9);  // four views around the limb see nearly all of it
  // The filled vertices stay within the field's range (maximum principle of the harmonic fill).
  const auto [lo, hi] = std::minmax_element(rt.fields.T.begin(), rt.fields.T.end());
  for (std::size_t i = 0; i < rt.arm.vertexCount(); ++i)
    if (!result.T.seen[i]) {
      EXPECT_GE(result.T.celsius[i], *lo - 0.2);
      EXPECT_LE(result.T.celsius[i], *hi + 0.2);
    }
}

TEST(ThermalMappingRoundTrip, vulkan_backend_gives_the_same_temperatures) {
  CASTFORGE_REQUIRE_VULKAN(context);
  const auto& rt = forearmRoundTrip();
  auto cpu = mapCapture(rt.arm, rt.capture, on(gpu::Backend::Cpu));
  auto gpu = mapCapture(rt.arm, rt.capture, on(gpu::Backend::Gpu));
  EXPECT_EQ(gpu.backend, "gpu");
  EXPECT_EQ(gpu.device, context->device().name);
  std::size_t differ = 0;
  for (std::size_t i = 0; i < rt.arm.vertexCount(); ++i) differ += std::abs(cpu.T.celsius[i] - gpu.T.celsius[i]) > 1e-3;
  EXPECT_LE(differ, rt.arm.vertexCount() / 1000);
  EXPECT_LT(rmsOnSeen(gpu.T.celsius, rt.fields.T, gpu.T.seen), 0.2);
}

TEST(ThermalMapping, a_camera_looking_away_is_an_error_naming_the_view) {
  const auto& rt = forearmRoundTrip();
  Capture capture = rt.capture;
  Camera& cam = capture.tau[1].camera;
  const Eigen::Vector3d centre = cam.center();
  cam.rotation = Eigen::Vector3d(-1, 1, -1).asDiagonal() * cam.rotation;  // turned around its own y axis
  cam.translation = -cam.rotation * centre;
  try {
    mapCapture(rt.arm, capture, on(gpu::Backend::Cpu));
    FAIL() << "expected an error";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find(capture.tau[1].name), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("looking away"), std::string::npos) << e.what();
  }
}

TEST(ThermalMapping, nan_in_every_other_column_is_blamed_on_the_image_not_the_camera) {
  const auto& rt = forearmRoundTrip();
  Capture capture = rt.capture;
  auto& img = capture.T[0].image;
  for (int y = 0; y < img.height; ++y)
    for (int x = 0; x < img.width; x += 2) img.celsius[std::size_t(y) * img.width + x] = NAN;
  try {
    mapCapture(rt.arm, capture, on(gpu::Backend::Cpu));
    FAIL() << "expected an error";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find(capture.T[0].name), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("50% of its image's pixels are NaN"), std::string::npos) << e.what();
    EXPECT_EQ(std::string(e.what()).find("looking away"), std::string::npos) << e.what();
  }
}

TEST(ThermalMapping, nan_pixels_are_a_warning_and_are_not_used) {
  const auto& rt = forearmRoundTrip();
  Capture capture = rt.capture;
  auto& img = capture.T[0].image;
  for (int y = 200; y < 280; ++y)
    for (int x = 280; x < 360; ++x) img.celsius[std::size_t(y) * img.width + x] = NAN;
  auto result = mapCapture(rt.arm, capture, on(gpu::Backend::Cpu));
  ASSERT_FALSE(result.warnings.empty());
  EXPECT_NE(result.warnings[0].find("6400 pixels"), std::string::npos) << result.warnings[0];
  for (double t : result.T.celsius) ASSERT_TRUE(std::isfinite(t));
  EXPECT_LT(rmsOnSeen(result.T.celsius, rt.fields.T, result.T.seen), 0.2);
}

// Harder than the plain round trip: lens distortion, sensor noise, and images rendered from the whole
// 120k forearm but mapped onto the trimmed cast region (what the demo does).
TEST(ThermalMappingRoundTrip, distorted_noisy_views_map_onto_the_trimmed_region) {
  auto arm = sample::generateSample(sample::BodyPart::Forearm, {});
  auto fields = syntheticThermalFields(arm, {.part = sample::BodyPart::Forearm, .seed = 5});
  SyntheticCaptureOptions options;
  options.rig.intrinsics.distortion = {-0.2, 0.05, 0.001, -0.001, 0.0};
  options.noise_celsius = 0.1;
  options.seed = 11;
  options.fit_margin_fraction = 0.25;  // distortion pulls the image corners in
  Capture capture = renderSyntheticCapture(arm, fields, options);
  // The region between z = 20 and z = 230 mm, with the true fields carried as vertex properties.
  mesh::TriangleMesh with_fields = arm;
  with_fields.vertex_properties["T_true"] = fields.T;
  auto region = mesh::trimByPlanes(with_fields, {{{0, 0, 20}, {0, 0, 1}}, {{0, 0, 230}, {0, 0, -1}}});
  auto result = mapCapture(region, capture, on(gpu::Backend::Cpu));
  const double rms = rmsOnSeen(result.T.celsius, region.vertex_properties.at("T_true"), result.T.seen);
  std::printf("distorted + noisy round trip on the trimmed region: T RMS %.4f degC, coverage %.3f\n", rms, result.T.coverage);
  EXPECT_LT(rms, 0.2);
  EXPECT_GT(result.T.coverage, 0.9);
}

// A scan wound inward (normals into the limb) is mapped as if it were wound outward, with a warning.
TEST(ThermalMapping, inward_wound_scan_is_detected_and_mapped_correctly) {
  const auto& rt = forearmRoundTrip();
  mesh::TriangleMesh flipped = rt.arm;
  for (auto& t : flipped.triangles) std::swap(t[1], t[2]);
  auto result = mapCapture(flipped, rt.capture, on(gpu::Backend::Cpu));
  ASSERT_FALSE(result.warnings.empty());
  EXPECT_NE(result.warnings.back().find("inward"), std::string::npos) << result.warnings.back();
  EXPECT_GT(result.T.coverage, 0.9);
  EXPECT_LT(rmsOnSeen(result.T.celsius, rt.fields.T, result.T.seen), 0.2);
}
