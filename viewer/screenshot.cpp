#include <imgui.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/atomic_file.h"
#include "core/error.h"
#include "detail/vulkan_renderer.h"
#include "viewer.h"

namespace castforge::viewer {

namespace detail {
DrawSettings drawSettings(const Field& field, const ViewOptions& options) {
  DrawSettings s;
  s.lighting = options.lighting;
  s.deformation_scale = options.deformation_scale;
  s.range_min = options.range_min.value_or(field.range_min);
  s.range_max = options.range_max.value_or(field.range_max);
  s.map = field.hasLegendBar() ? options.colour_map.value_or(field.map) : field.map;
  return s;
}
}  // namespace detail

Screenshot renderScreenshot(const Scene& scene, const ViewOptions& options) {
  const std::size_t field_index = scene.fieldIndex(options.field);
  const Field& field = scene.fields[field_index];
  if (options.width < 64 || options.height < 64 || options.width > 8192 || options.height > 8192)
    throw InputError("--size " + std::to_string(options.width) + "x" + std::to_string(options.height) + ": each side must be 64 to 8192 px");
  if (options.range_min && options.range_max && !(*options.range_max > *options.range_min))
    throw InputError("--range: the maximum must be above the minimum");
  const detail::DrawSettings settings = detail::drawSettings(field, options);

  detail::RendererSetup setup;
  setup.device = options.device;
  detail::VulkanRenderer renderer(setup);
  renderer.createPipelines(vk::Format::eB8G8R8A8Unorm);
  renderer.setScene(scene);

  Screenshot shot;
  shot.width = options.width;
  shot.height = options.height;
  shot.camera = presetCamera(frameFor(scene, field), options.view, options.width, options.height);
  shot.range_min = settings.range_min;
  shot.range_max = settings.range_max;
  shot.map = settings.map;
  shot.device = renderer.device_name;

  // ImGui without a platform back end: the legend is one frame of draw lists.
  IMGUI_CHECKVERSION();
  ImGuiContext* imgui = ImGui::CreateContext();
  struct ContextGuard {
    ImGuiContext* c;
    ~ContextGuard() { ImGui::DestroyContext(c); }
  } guard{imgui};
  ImGuiIO& io = ImGui::GetIO();
  io.IniFilename = nullptr;
  io.DisplaySize = ImVec2(float(options.width), float(options.height));
  io.DeltaTime = 1.0f / 60.0f;
  {
    detail::ImGuiVulkanLayer layer(renderer, renderer.offscreen_pass, 2);
    ImGui::NewFrame();
    detail::drawLegend(field, settings, options.width, options.height);
    ImGui::Render();
    shot.rgba = renderer.renderImage(scene, field_index, shot.camera, settings, options.width, options.height,
                                     [&](const vk::raii::CommandBuffer& cmd) { layer.record(cmd); });
    renderer.device.waitIdle();
  }
  return shot;
}

void writePng(const std::filesystem::path& path, const Screenshot& shot) {
  cv::Mat rgba(shot.height, shot.width, CV_8UC4, const_cast<uint8_t*>(shot.rgba.data()));
  cv::Mat bgr;
  cv::cvtColor(rgba, bgr, cv::COLOR_RGBA2BGR);
  std::vector<uint8_t> bytes;
  if (!cv::imencode(".png", bgr, bytes)) throw Error(path.string() + ": PNG encoding failed");
  if (!path.parent_path().empty() && !std::filesystem::is_directory(path.parent_path()))
    throw InputError("--screenshot " + path.string() + ": the folder " + path.parent_path().string() + " does not exist");
  writeFileAtomically(path, [&](std::ostream& os) { os.write(reinterpret_cast<const char*>(bytes.data()), std::streamsize(bytes.size())); });
}

}  // namespace castforge::viewer
