// castforge view on a design folder (default out/demo/cast, from ./castforge.sh demo): reading the
// folder, one off-screen screenshot end to end (device, pipelines, upload, draw, read-back), the draw
// of one frame on a warm renderer (what the window pays per frame before presenting), and a pick; the
// baseline is the engine's CPU rasterizer of field previews (thermal::renderFieldPreview) drawing the
// same C picture at the same size, and the solid's frame without back-face culling, measured in the
// same run.
//
//   build/bench/castforge_bench_viewer [FOLDER=out/demo/cast] [runs=5]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "thermal/camera.h"
#include "thermal/field_preview.h"
#include "viewer/detail/vulkan_renderer.h"
#include "viewer/viewer.h"

namespace {
using Clock = std::chrono::steady_clock;
double msSince(Clock::time_point t) { return std::chrono::duration<double, std::milli>(Clock::now() - t).count(); }
double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.size() % 2 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]);
}

// The viewer's camera as an OpenCV-convention pinhole (x right, y down, z forward; pixel centres at
// integers), so the CPU preview draws the same picture.
castforge::thermal::Camera pinholeOf(const castforge::viewer::Camera& c) {
  castforge::thermal::Camera cam;
  const Eigen::Matrix4d view = c.view();
  const Eigen::Matrix3d flip = Eigen::Vector3d(1, -1, -1).asDiagonal();
  cam.rotation = flip * view.block<3, 3>(0, 0);
  cam.translation = flip * view.block<3, 1>(0, 3);
  const double f = 0.5 * c.height / std::tan(0.5 * c.fov_y_deg * 3.14159265358979323846 / 180);
  cam.intrinsics = {.fx = f, .fy = f, .cx = 0.5 * c.width - 0.5, .cy = 0.5 * c.height - 0.5, .distortion = {}, .width = c.width, .height = c.height};
  return cam;
}
}  // namespace

int main(int argc, char** argv) {
  using namespace castforge;
  const std::string folder = argc > 1 ? argv[1] : "out/demo/cast";
  const int runs = argc > 2 ? std::max(1, std::atoi(argv[2])) : 5;
  try {
    std::vector<double> load, shot_c, shot_stress, preview, frame_c, frame_stress, frame_stress_unculled, pick_c, pick_stress;
    viewer::Scene scene;
    for (int r = 0; r < runs; ++r) {
      auto t = Clock::now();
      scene = viewer::loadScene(folder);
      load.push_back(msSince(t));
    }
    viewer::ViewOptions o;
    o.lighting = false;
    for (int r = 0; r < runs; ++r) {
      o.field = "C";
      auto t = Clock::now();
      const viewer::Screenshot c = viewer::renderScreenshot(scene, o);
      shot_c.push_back(msSince(t));
      o.field = "stress";
      t = Clock::now();
      viewer::renderScreenshot(scene, o);
      shot_stress.push_back(msSince(t));
      // The baseline: the same C picture from the CPU preview renderer.
      const viewer::Field& C = scene.field("C");
      const auto& layer = scene.layers[C.parts.front().layer];
      const auto& values = layer.mesh.vertex_properties.at("C");
      t = Clock::now();
      thermal::renderFieldPreview(layer.mesh, values, pinholeOf(c.camera), {.title = "C", .unit = "", .color_map = thermal::ColorMap::Inferno, .min = {}, .max = {}});
      preview.push_back(msSince(t));
    }
    // Frames on a warm renderer: upload once, then draw and read back.
    viewer::detail::VulkanRenderer renderer({});
    renderer.createPipelines(vk::Format::eB8G8R8A8Unorm);
    renderer.setScene(scene);
    for (const char* name : {"C", "stress"}) {
      const std::size_t index = scene.fieldIndex(name);
      const viewer::Field& field = scene.fields[index];
      const viewer::Camera camera = viewer::presetCamera(viewer::frameFor(scene, field), viewer::ViewPreset::Front, o.width, o.height);
      viewer::detail::DrawSettings settings;
      settings.range_min = field.range_min;
      settings.range_max = field.range_max;
      renderer.renderImage(scene, index, camera, settings, o.width, o.height, {});  // warm-up: pipeline JIT, uploads
      for (int r = 0; r < runs; ++r) {
        auto t = Clock::now();
        renderer.renderImage(scene, index, camera, settings, o.width, o.height, {});
        (std::string(name) == "C" ? frame_c : frame_stress).push_back(msSince(t));
        if (std::string(name) == "stress") {
          settings.cull_closed_back_faces = false;
          t = Clock::now();
          renderer.renderImage(scene, index, camera, settings, o.width, o.height, {});
          frame_stress_unculled.push_back(msSince(t));
          settings.cull_closed_back_faces = true;
        }
        t = Clock::now();
        viewer::pickPoint(scene, field, camera, 0.5 * o.width, 0.5 * o.height, 0);
        (std::string(name) == "C" ? pick_c : pick_stress).push_back(msSince(t));
      }
    }
    std::size_t scan_triangles = scene.layers[scene.field("C").parts.front().layer].mesh.faceCount();
    std::size_t solid_triangles = scene.layers[scene.field("stress").parts.front().layer].mesh.faceCount();
    std::printf("castforge view, %s (scan %zu triangles, solid %zu), %dx%d, %s, median of %d:\n", folder.c_str(), scan_triangles,
                solid_triangles, o.width, o.height, renderer.device_name.c_str(), runs);
    std::printf("  read the folder                 %8.1f ms\n", median(load));
    std::printf("  screenshot C, end to end        %8.1f ms\n", median(shot_c));
    std::printf("  screenshot stress, end to end   %8.1f ms\n", median(shot_stress));
    std::printf("  CPU preview of C (baseline)     %8.1f ms   screenshot / preview = %.2f\n", median(preview), median(shot_c) / median(preview));
    std::printf("  frame C, warm (draw + read-back)      %8.1f ms  (%.1f frames/s)\n", median(frame_c), 1000 / median(frame_c));
    std::printf("  frame stress, warm (draw + read-back) %8.1f ms  (%.1f frames/s)\n", median(frame_stress), 1000 / median(frame_stress));
    std::printf("  frame stress, no back-face culling    %8.1f ms  (culled / not = %.2f)\n", median(frame_stress_unculled),
                median(frame_stress) / median(frame_stress_unculled));
    std::printf("  pick C / stress                 %8.2f / %.2f ms\n", median(pick_c), median(pick_stress));
  } catch (const std::exception& e) {
    std::fprintf(stderr, "castforge_bench_viewer: %s (make the folder with ./castforge.sh demo)\n", e.what());
    return 1;
  }
  return 0;
}
