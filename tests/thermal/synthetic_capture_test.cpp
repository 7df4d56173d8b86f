#include "thermal/synthetic_capture.h"

#include "core/error.h"
#include "mesh/mesh_topology.h"
#include "sample/body_part.h"

#include <gtest/gtest.h>
#include <Eigen/Geometry>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <map>
#include <numeric>
#include <tuple>
#include <vector>

namespace castforge::thermal {
namespace {

using sample::BodyPart;

// Sample meshes are built once per (part, target): most tests look at the same 20k forearm.
const mesh::TriangleMesh& cachedSample(BodyPart part, std::size_t target) {
  static std::map<std::tuple<BodyPart, std::size_t>, mesh::TriangleMesh> cache;
  auto key = std::make_tuple(part, target);
  auto it = cache.find(key);
  if (it == cache.end())
    it = cache.emplace(key, sample::generateSample(part, {.target_triangles = target, .seed = 0})).first;
  return it->second;
}
const mesh::TriangleMesh& forearm20k() { return cachedSample(BodyPart::Forearm, 20000); }

// Small images keep the suite fast; the focal length keeps the default 600 px / 640 px field of view.
CameraIntrinsics smallIntrinsics() {
  return {.fx = 150, .fy = 150, .cx = 79.5, .cy = 59.5, .distortion = {}, .width = 160, .height = 120};
}

double median(std::vector<double> v) {
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

std::vector<double> riseOf(const ThermalFields& f) {
  std::vector<double> rise(f.T.size());
  for (std::size_t v = 0; v < rise.size(); ++v) rise[v] = f.T[v] - f.tau[v];
  return rise;
}

bool sameBits(const std::vector<double>& a, const std::vector<double>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(double)) == 0;
}
bool sameBits(const ThermalImage& a, const ThermalImage& b) {
  return a.width == b.width && a.height == b.height && a.celsius.size() == b.celsius.size() &&
         std::memcmp(a.celsius.data(), b.celsius.data(), a.celsius.size() * sizeof(float)) == 0;
}

// ---------------------------------------------------------------------------------------------
// Fields

TEST(SyntheticFields, same_seed_gives_identical_bits_and_seeds_differ) {
  const auto& arm = forearm20k();
  const ThermalFields a = syntheticThermalFields(arm, {.seed = 5});
  const ThermalFields b = syntheticThermalFields(arm, {.seed = 5});
  const ThermalFields c = syntheticThermalFields(arm, {.seed = 6});
  ASSERT_EQ(a.T.size(), arm.vertexCount());
  ASSERT_EQ(a.tau.size(), arm.vertexCount());
  EXPECT_TRUE(sameBits(a.T, b.T));
  EXPECT_TRUE(sameBits(a.tau, b.tau));
  double max_dT = 0, max_dtau = 0;
  for (std::size_t v = 0; v < a.T.size(); ++v) {
    max_dT = std::max(max_dT, std::abs(a.T[v] - c.T[v]));
    max_dtau = std::max(max_dtau, std::abs(a.tau[v] - c.tau[v]));
  }
  // Another seed moves the warm regions (degrees of difference) and the phases of tau.
  EXPECT_GT(max_dT, 1.0);
  EXPECT_GT(max_dtau, 0.1);
}

TEST(SyntheticFields, ranges_match_the_documented_model_for_every_part_and_seed) {
  for (BodyPart part : {BodyPart::Forearm, BodyPart::LowerLeg, BodyPart::Neck}) {
    const auto& m = cachedSample(part, 20000);
    for (uint64_t seed : {0ull, 1ull, 2ull, 3ull, 42ull, 123456789ull}) {
      SCOPED_TRACE(std::string(sample::bodyPartName(part)) + " seed " + std::to_string(seed));
      const ThermalFields f = syntheticThermalFields(m, {.part = part, .seed = seed});
      const auto [tmin, tmax] = std::minmax_element(f.tau.begin(), f.tau.end());
      EXPECT_GE(*tmin, 31.0);
      EXPECT_LE(*tmax, 34.0);
      // tau uses a good part of its range (distal-proximal ramp of 1.5-1.95 degC plus the waves).
      EXPECT_GT(*tmax - *tmin, 1.5);
      const std::vector<double> rise = riseOf(f);
      const auto [rmin, rmax] = std::minmax_element(rise.begin(), rise.end());
      EXPECT_GE(*rmin, 0.0);
      EXPECT_LE(*rmax, 4.0);
      // Base rise is 5-10 % of max_rise = 0.2-0.4 degC; the first region's centre reaches 4 degC
      // (up to the distance from the centre to the nearest vertex). The median stays below 2 degC
      // (worst measured over seeds 0-29 on these meshes: forearm 1.87, lower leg 1.70, neck 1.46).
      EXPECT_GE(*rmin, 0.2 - 1e-12);
      EXPECT_GE(*rmax, 3.9);
      EXPECT_LT(median(rise), 2.0);
    }
  }
}

TEST(SyntheticFields, large_parts_have_a_small_rise_and_a_few_regions_are_hot) {
  for (BodyPart part : {BodyPart::Forearm, BodyPart::LowerLeg, BodyPart::Neck}) {
    const ThermalFields f = syntheticThermalFields(cachedSample(part, 20000), {.part = part});
    const std::vector<double> rise = riseOf(f);
    std::size_t hot = 0, mild = 0;
    for (double r : rise) {
      hot += r >= 3.0;
      mild += r < 1.0;
    }
    const double n = double(rise.size());
    std::printf("%s seed 0: median rise %.3f degC, %.1f %% of vertices below 1 degC, %.1f %% at >= 3 degC\n",
                std::string(sample::bodyPartName(part)).c_str(), median(rise), 100 * mild / n, 100 * hot / n);
    // Measured over seeds 0-29: at least 13 % (forearm), 28 % (lower leg), 40 % (neck) of the vertices
    // below 1 degC, and 2.0-9.4 % at >= 3 degC.
    EXPECT_GT(mild / n, 0.1) << sample::bodyPartName(part);
    EXPECT_GT(hot / n, 0.01) << sample::bodyPartName(part);
    EXPECT_LT(hot / n, 0.15) << sample::bodyPartName(part);
  }
}

TEST(SyntheticFields, no_warm_regions_leaves_only_the_base_rise) {
  const auto& arm = forearm20k();
  const ThermalFields f = syntheticThermalFields(arm, {.warm_regions = 0, .max_rise_celsius = 2});
  const std::vector<double> rise = riseOf(f);
  const auto [rmin, rmax] = std::minmax_element(rise.begin(), rise.end());
  EXPECT_GE(*rmin, 0.1 - 1e-12);  // 5 % of 2 degC
  EXPECT_LE(*rmax, 0.2 + 1e-12);  // 10 %
}

TEST(SyntheticFields, tau_is_cooler_distally_on_limbs_and_at_the_top_of_the_neck) {
  for (BodyPart part : {BodyPart::Forearm, BodyPart::LowerLeg, BodyPart::Neck}) {
    const auto& m = cachedSample(part, 20000);
    const ThermalFields f = syntheticThermalFields(m, {.part = part, .seed = 9});
    double zmax = 0;
    for (const auto& p : m.positions) zmax = std::max(zmax, p.z());
    double low = 0, high = 0;
    int nlow = 0, nhigh = 0;
    for (std::size_t v = 0; v < m.vertexCount(); ++v) {
      const double s = m.positions[v].z() / zmax;
      if (s < 0.1) low += f.tau[v], ++nlow;
      if (s > 0.9) high += f.tau[v], ++nhigh;
    }
    const double proximal_minus_distal = high / nhigh - low / nlow;
    if (part == BodyPart::Neck)
      EXPECT_LT(proximal_minus_distal, -0.5) << sample::bodyPartName(part);
    else
      EXPECT_GT(proximal_minus_distal, 0.5) << sample::bodyPartName(part);
  }
}

TEST(SyntheticFields, fields_are_smooth_across_every_edge_of_the_120k_forearm) {
  const auto& arm = cachedSample(BodyPart::Forearm, 120000);
  const mesh::MeshTopology topo = mesh::buildTopology(arm);
  for (uint64_t seed : {0ull, 7ull}) {
    const ThermalFields f = syntheticThermalFields(arm, {.seed = seed});
    double max_dT = 0, max_dtau = 0, max_len = 0;
    for (std::size_t e = 0; e < topo.edgeCount(); ++e) {
      const uint32_t a = topo.edges[2 * e], b = topo.edges[2 * e + 1];
      max_dT = std::max(max_dT, std::abs(f.T[a] - f.T[b]));
      max_dtau = std::max(max_dtau, std::abs(f.tau[a] - f.tau[b]));
      max_len = std::max(max_len, (arm.positions[a] - arm.positions[b]).norm());
    }
    std::printf("120k forearm seed %llu: max edge difference T %.4f, tau %.4f degC (longest edge %.2f mm)\n",
                (unsigned long long)seed, max_dT, max_dtau, max_len);
    EXPECT_LT(max_dT, 0.1);
    EXPECT_LT(max_dtau, 0.1);
  }
}

TEST(SyntheticFields, invalid_options_throw_input_error) {
  const auto& arm = forearm20k();
  EXPECT_THROW(syntheticThermalFields(arm, {.warm_regions = -1}), InputError);
  EXPECT_THROW(syntheticThermalFields(arm, {.warm_regions = 17}), InputError);
  EXPECT_THROW(syntheticThermalFields(arm, {.tau_min_celsius = 35, .tau_max_celsius = 34}), InputError);
  EXPECT_THROW(syntheticThermalFields(arm, {.max_rise_celsius = -1}), InputError);
  EXPECT_THROW(syntheticThermalFields(arm, {.max_rise_celsius = NAN}), InputError);
  EXPECT_THROW(syntheticThermalFields(mesh::TriangleMesh{}, {}), InputError);
}

// ---------------------------------------------------------------------------------------------
// Renderer

// A 100 mm square in the plane z = 0 seen head-on by a camera at z = -200 (identity rotation).
struct FlatScene {
  mesh::TriangleMesh square;
  std::vector<double> field;
  Camera camera;
  static double analytic(double x, double y) { return 30 + 0.02 * x - 0.013 * y; }
  FlatScene() {
    square.positions = {{-50, -50, 0}, {50, -50, 0}, {50, 50, 0}, {-50, 50, 0}};
    square.triangles = {{0, 1, 2}, {0, 2, 3}};
    for (const auto& p : square.positions) field.push_back(analytic(p.x(), p.y()));
    camera.name = "head-on";
    camera.intrinsics = smallIntrinsics();
    camera.translation = {0, 0, 200};
  }
};

TEST(RenderThermalImage, flat_square_head_on_reproduces_a_linear_field_and_ambient_elsewhere) {
  const FlatScene scene;
  const ThermalImage img = renderThermalImage(scene.square, scene.field, scene.camera, 24.0);
  ASSERT_EQ(img.width, 160);
  ASSERT_EQ(img.height, 120);
  ASSERT_EQ(img.celsius.size(), 160u * 120u);
  const auto& in = scene.camera.intrinsics;
  int inside = 0, outside = 0;
  double max_error = 0;
  for (int v = 0; v < img.height; ++v) {
    for (int u = 0; u < img.width; ++u) {
      // The pixel's ray meets the plane z = 0 at 200 mm depth.
      const double x = (u - in.cx) / in.fx * 200, y = (v - in.cy) / in.fy * 200;
      const double value = img.at(u, v);
      if (std::abs(x) < 49.5 && std::abs(y) < 49.5) {
        ++inside;
        max_error = std::max(max_error, std::abs(value - FlatScene::analytic(x, y)));
      } else if (std::abs(x) > 50.5 || std::abs(y) > 50.5) {
        ++outside;
        EXPECT_EQ(value, 24.0f) << "pixel " << u << ", " << v;
      }
    }
  }
  EXPECT_GT(inside, 5000);
  EXPECT_GT(outside, 5000);
  EXPECT_LT(max_error, 1e-4);
  // Orientation: the top-left of the image sees the square's (-x, -y) corner, which is the warmest
  // corner on the y side and the coolest on the x side.
  const float top_left = img.at(50, 30), bottom_right = img.at(110, 90);
  EXPECT_NEAR(top_left, FlatScene::analytic((50 - in.cx) / in.fx * 200, (30 - in.cy) / in.fy * 200), 1e-4);
  EXPECT_NEAR(bottom_right, FlatScene::analytic((110 - in.cx) / in.fx * 200, (90 - in.cy) / in.fy * 200), 1e-4);
}

TEST(RenderThermalImage, cast_pixel_reports_face_barycentrics_and_distance) {
  const FlatScene scene;
  const ThermalRayCaster caster(scene.square);
  const auto hit = caster.castPixel(scene.camera, {79.5, 59.5});  // principal point: straight ahead
  ASSERT_TRUE(hit.has_value());
  EXPECT_NEAR(hit->distance_mm, 200, 1e-9);
  EXPECT_LT(hit->point.norm(), 1e-9);
  EXPECT_NEAR(hit->barycentric.sum(), 1, 1e-12);
  EXPECT_FALSE(caster.castPixel(scene.camera, {0, 0}).has_value());  // sees past the square's corner
}

TEST(RenderThermalImage, undistort_inverts_project_distorted) {
  Camera cam;
  cam.intrinsics = smallIntrinsics();
  cam.intrinsics.distortion = {-0.28, 0.09, 0.0012, -0.0009, -0.01};
  double worst = 0;
  for (double u = 0; u <= 159; u += 7.5) {
    for (double v = 0; v <= 119; v += 5.5) {
      const Eigen::Vector2d n = undistortPixel(cam.intrinsics, {u, v});
      const Eigen::Vector2d back = cam.projectDistorted({n.x(), n.y(), 1.0});
      worst = std::max(worst, (back - Eigen::Vector2d(u, v)).norm());
    }
  }
  EXPECT_LT(worst, 1e-9);
}

TEST(RenderThermalImage, rays_through_a_distorted_camera_hit_the_vertices_project_distorted_maps_there) {
  const auto& arm = forearm20k();
  RigOptions rig{.count = 4, .distance_mm = 0, .intrinsics = smallIntrinsics()};
  rig.intrinsics.distortion = {-0.25, 0.07, 0.0015, -0.001, 0.005};
  rig.distance_mm = rigDistanceToFit(arm, rig);
  const std::vector<Camera> cams = rigCameras(arm, rig);
  const mesh::MeshTopology topo = mesh::buildTopology(arm);
  // Rays through the open ends' boundary vertices graze the surface's edge and may miss it.
  std::vector<char> boundary(arm.vertexCount(), 0);
  for (uint32_t v : topo.boundary_edges) boundary[v] = 1;
  const ThermalRayCaster caster(arm);
  std::size_t facing = 0, projected = 0;
  double worst_facing = 0;
  for (const Camera& cam : {cams[0], cams[1]}) {
    for (std::size_t v = 0; v < arm.vertexCount(); v += 3) {
      if (boundary[v]) continue;
      const Eigen::Vector3d pc = cam.toCamera(arm.positions[v]);
      ASSERT_GT(pc.z(), 0);
      const Eigen::Vector2d px = cam.projectDistorted(pc);
      if (px.x() < 0 || px.y() < 0 || px.x() > 159 || px.y() > 119) continue;
      ++projected;
      const Eigen::Vector3d n(topo.vertex_normals[3 * v], topo.vertex_normals[3 * v + 1],
                              topo.vertex_normals[3 * v + 2]);
      const Eigen::Vector3d to_camera = (cam.center() - arm.positions[v]).normalized();
      const bool faces_camera = n.dot(to_camera) > 0.3;
      const auto hit = caster.castPixel(cam, px);
      // Only a ray grazing the silhouette may slip past the surface.
      if (!hit) {
        EXPECT_LT(n.dot(to_camera), 0.1) << "vertex " << v;
        continue;
      }
      const double vertex_distance = (arm.positions[v] - cam.center()).norm();
      // Nothing is seen behind a vertex: the first hit is at the vertex or in front of it.
      EXPECT_LT(hit->distance_mm, vertex_distance + 1e-3) << "vertex " << v;
      // A vertex whose normal faces the camera is visible on this (locally convex) limb: the ray
      // through its distorted pixel lands on it.
      if (faces_camera) {
        ++facing;
        const double d = (hit->point - arm.positions[v]).norm();
        worst_facing = std::max(worst_facing, d);
        EXPECT_LT(d, 1e-3) << "vertex " << v;
      }
    }
  }
  std::printf("distorted rays: %zu projected vertices, %zu facing, worst hit-to-vertex %.2e mm\n", projected, facing,
              worst_facing);
  EXPECT_GT(facing, 1500u);
}

TEST(RenderThermalImage, rendering_is_bit_identical_across_runs) {
  const auto& arm = forearm20k();
  const ThermalFields f = syntheticThermalFields(arm, {.seed = 2});
  RigOptions rig{.count = 1, .distance_mm = 450, .start_angle_deg = 30, .intrinsics = smallIntrinsics()};
  const Camera cam = rigCameras(arm, rig).front();
  const ThermalImage a = renderThermalImage(arm, f.T, cam, 22.0);
  const ThermalImage b = renderThermalImage(arm, f.T, cam, 22.0);
  EXPECT_TRUE(sameBits(a, b));
}

TEST(RenderThermalImage, wrong_field_size_throws_input_error) {
  const FlatScene scene;
  EXPECT_THROW(renderThermalImage(scene.square, {30, 31, 32}, scene.camera, 24), InputError);
  EXPECT_THROW(renderThermalImage(scene.square, scene.field, scene.camera, NAN), InputError);
}

TEST(RenderThermalImage, progress_is_monotone_and_cancel_throws_cancelled) {
  const FlatScene scene;
  std::vector<double> fractions;
  Progress record = [&](std::string_view, double f) {
    fractions.push_back(f);
    return true;
  };
  renderThermalImage(scene.square, scene.field, scene.camera, 24, record);
  ASSERT_GE(fractions.size(), 3u);
  EXPECT_EQ(fractions.front(), 0.0);
  EXPECT_EQ(fractions.back(), 1.0);
  EXPECT_TRUE(std::is_sorted(fractions.begin(), fractions.end()));
  int calls = 0;
  Progress cancel = [&](std::string_view, double) { return ++calls < 3; };
  EXPECT_THROW(renderThermalImage(scene.square, scene.field, scene.camera, 24, cancel), Cancelled);
  EXPECT_EQ(calls, 3);
}

// ---------------------------------------------------------------------------------------------
// Rig and capture

TEST(RigDistanceToFit, the_farthest_vertex_lands_exactly_on_the_margin) {
  const auto& arm = forearm20k();
  for (double margin : {0.0, 0.1, 0.25}) {
    RigOptions rig{.count = 4, .distance_mm = 0, .start_angle_deg = 10, .intrinsics = smallIntrinsics()};
    rig.distance_mm = rigDistanceToFit(arm, rig, margin);
    double worst = 0;  // largest pixel offset from the principal point relative to the room to the edge
    for (const Camera& cam : rigCameras(arm, rig)) {
      const auto& in = cam.intrinsics;
      for (const auto& p : arm.positions) {
        const Eigen::Vector2d px = cam.projectIdeal(cam.toCamera(p));
        const double dx = px.x() - in.cx, dy = px.y() - in.cy;
        worst = std::max({worst, dx / (in.width - 0.5 - in.cx), -dx / (in.cx + 0.5), dy / (in.height - 0.5 - in.cy),
                          -dy / (in.cy + 0.5)});
      }
    }
    EXPECT_NEAR(worst, 1 - margin, 1e-9) << "margin " << margin;
  }
  // The forearm (250 mm long) is bound by the image height: ~125 mm half-length at 150 px focal
  // length over 0.9 * 60 px, plus the depth of the limb's near side.
  RigOptions rig{.intrinsics = smallIntrinsics()};
  const double d = rigDistanceToFit(arm, rig);
  EXPECT_GT(d, 125 * 150 / (0.9 * 60));
  EXPECT_LT(d, 125 * 150 / (0.9 * 60) + 50);
  EXPECT_THROW(rigDistanceToFit(arm, rig, 0.95), InputError);
}

TEST(SyntheticCapture, four_views_show_the_limb_centred_with_ambient_corners) {
  const auto& arm = forearm20k();
  const ThermalFields f = syntheticThermalFields(arm, {.seed = 11});
  SyntheticCaptureOptions options;
  options.rig.intrinsics = smallIntrinsics();
  options.body_part = "forearm";
  const auto start = std::chrono::steady_clock::now();
  const Capture capture = renderSyntheticCapture(arm, f, options);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::printf("20k forearm, 8 images of 160x120: %.3f s (tree build included)\n", seconds);

  ASSERT_EQ(capture.T.size(), 4u);
  ASSERT_EQ(capture.tau.size(), 4u);
  ASSERT_TRUE(capture.ambient_celsius.has_value());
  EXPECT_EQ(*capture.ambient_celsius, 24.0);
  ASSERT_TRUE(capture.body_part.has_value());
  EXPECT_EQ(*capture.body_part, "forearm");
  const auto [tau_min, tau_max] = std::minmax_element(f.tau.begin(), f.tau.end());
  const double T_max = *std::max_element(f.T.begin(), f.T.end());
  for (std::size_t i = 0; i < 4; ++i) {
    const ThermalView& T = capture.T[i];
    const ThermalView& tau = capture.tau[i];
    SCOPED_TRACE(T.name);
    EXPECT_EQ(T.name, "T/view" + std::to_string(i));
    EXPECT_EQ(tau.name, "tau/view" + std::to_string(i));
    EXPECT_EQ(T.camera.name, "view" + std::to_string(i));
    EXPECT_EQ(T.camera.rotation, tau.camera.rotation);
    EXPECT_EQ(T.camera.translation, tau.camera.translation);
    ASSERT_EQ(T.image.width, 160);
    ASSERT_EQ(T.image.height, 120);
    EXPECT_EQ(T.image.invalidPixels(), 0u);
    for (const ThermalImage* img : {&T.image, &tau.image}) {
      EXPECT_EQ(img->at(0, 0), 24.0f);
      EXPECT_EQ(img->at(159, 0), 24.0f);
      EXPECT_EQ(img->at(0, 119), 24.0f);
      EXPECT_EQ(img->at(159, 119), 24.0f);
    }
    // Limb pixels: their centroid near the image centre, their extent within the fitted margin
    // (0.9 of each half-size around the principal point), and T >= tau pixel by pixel.
    double su = 0, sv = 0;
    int count = 0, umin = 160, umax = -1, vmin = 120, vmax = -1;
    for (int v = 0; v < 120; ++v) {
      for (int u = 0; u < 160; ++u) {
        const float t = T.image.at(u, v), s = tau.image.at(u, v);
        if (t == 24.0f) {
          EXPECT_EQ(s, 24.0f);
          continue;
        }
        EXPECT_GE(t, s);
        EXPECT_GE(s, float(*tau_min));
        EXPECT_LE(s, float(*tau_max));
        EXPECT_LE(t, float(T_max));
        su += u, sv += v, ++count;
        umin = std::min(umin, u), umax = std::max(umax, u), vmin = std::min(vmin, v), vmax = std::max(vmax, v);
      }
    }
    ASSERT_GT(count, 2000);
    EXPECT_NEAR(su / count, 79.5, 8);
    EXPECT_NEAR(sv / count, 59.5, 12);
    EXPECT_GE(vmin, 5);  // 6 px margin at the top and bottom (0.1 * 60)
    EXPECT_LE(vmax, 114);
    EXPECT_LE(vmax - vmin, 108);
    EXPECT_GE(vmax - vmin, 95);  // the length fills the image height up to the margin
    EXPECT_GT(umin, 20);
    EXPECT_LT(umax, 139);
  }
}

TEST(SyntheticCapture, noise_has_the_requested_spread_and_follows_the_seed) {
  const auto& arm = forearm20k();
  const ThermalFields f = syntheticThermalFields(arm, {});
  SyntheticCaptureOptions options;
  options.rig.intrinsics = smallIntrinsics();
  options.rig.count = 1;
  const Capture clean = renderSyntheticCapture(arm, f, options);
  options.noise_celsius = 0.1;
  options.seed = 3;
  const Capture noisy = renderSyntheticCapture(arm, f, options);
  const Capture again = renderSyntheticCapture(arm, f, options);
  options.seed = 4;
  const Capture other = renderSyntheticCapture(arm, f, options);
  EXPECT_TRUE(sameBits(noisy.T[0].image, again.T[0].image));
  EXPECT_FALSE(sameBits(noisy.T[0].image, other.T[0].image));
  EXPECT_FALSE(sameBits(noisy.T[0].image, noisy.tau[0].image));
  double sum = 0, sum2 = 0, worst = 0;
  const auto& a = noisy.T[0].image.celsius;
  const auto& b = clean.T[0].image.celsius;
  for (std::size_t i = 0; i < a.size(); ++i) {
    const double d = double(a[i]) - double(b[i]);
    sum += d, sum2 += d * d, worst = std::max(worst, std::abs(d));
  }
  const double n = double(a.size()), mean = sum / n, sd = std::sqrt(sum2 / n - mean * mean);
  EXPECT_NEAR(mean, 0, 0.003);
  EXPECT_NEAR(sd, 0.1, 0.003);
  EXPECT_LE(worst, 2 * std::sqrt(3.0) * 0.1 + 1e-5);
}

TEST(SyntheticCapture, capture_progress_covers_all_images_and_cancel_throws) {
  const auto& arm = forearm20k();
  const ThermalFields f = syntheticThermalFields(arm, {});
  SyntheticCaptureOptions options;
  options.rig.intrinsics = smallIntrinsics();
  options.rig.count = 2;
  std::vector<double> fractions;
  options.progress = [&](std::string_view stage, double fr) {
    EXPECT_EQ(stage, "synthetic capture: ray casting");
    fractions.push_back(fr);
    return true;
  };
  renderSyntheticCapture(arm, f, options);
  ASSERT_FALSE(fractions.empty());
  EXPECT_TRUE(std::is_sorted(fractions.begin(), fractions.end()));
  EXPECT_EQ(fractions.front(), 0.0);
  EXPECT_EQ(fractions.back(), 1.0);
  EXPECT_NE(std::find(fractions.begin(), fractions.end(), 0.5), fractions.end());  // 2 of 4 images done
  options.progress = [](std::string_view, double fr) { return fr < 0.3; };
  EXPECT_THROW(renderSyntheticCapture(arm, f, options), Cancelled);
}

TEST(SyntheticCapture, invalid_inputs_throw_input_error) {
  const auto& arm = forearm20k();
  ThermalFields f = syntheticThermalFields(arm, {});
  SyntheticCaptureOptions options;
  options.rig.intrinsics = smallIntrinsics();
  options.noise_celsius = -1;
  EXPECT_THROW(renderSyntheticCapture(arm, f, options), InputError);
  options.noise_celsius = 0;
  options.rig.distance_mm = -5;
  EXPECT_THROW(renderSyntheticCapture(arm, f, options), InputError);
  options.rig.distance_mm = 0;
  f.T.pop_back();
  EXPECT_THROW(renderSyntheticCapture(arm, f, options), InputError);
}

}  // namespace
}  // namespace castforge::thermal
