// The interactive window: GLFW surface and swapchain, the orbit camera on the mouse, Dear ImGui panels
// (field, colour range, deformation, view, picked values, the pattern stage re-run in a thread).
#include "detail/vulkan_renderer.h"  // vulkan.hpp before GLFW, so GLFW declares its Vulkan helpers

#define GLFW_INCLUDE_NONE
#include <GLFW/glfw3.h>
#include <backends/imgui_impl_glfw.h>
#include <backends/imgui_impl_vulkan.h>
#include <imgui.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <mutex>
#include <thread>

#include "core/error.h"
#include "pattern/hollowed_voronoi.h"
#include "viewer.h"

namespace castforge::viewer {
namespace {

const char* kNoDisplayHint =
    "run it in a desktop session or under a virtual display (`xvfb-run -a castforge view ...`), or write a picture "
    "without any display: castforge view PATH --screenshot FILE.png --field NAME";

std::string glfw_error;
void onGlfwError(int code, const char* description) { glfw_error = std::to_string(code) + ": " + description; }

struct Swapchain {
  vk::raii::SwapchainKHR swapchain{nullptr};
  std::vector<vk::Image> images;
  std::vector<vk::raii::ImageView> views;
  detail::VulkanRenderer::ImageWithMemory depth;
  std::vector<vk::raii::Framebuffer> framebuffers;
  vk::Extent2D extent;
};

Swapchain makeSwapchain(detail::VulkanRenderer& r, const vk::raii::SurfaceKHR& surface, vk::SurfaceFormatKHR format, GLFWwindow* window,
                        vk::SwapchainKHR old) {
  Swapchain s;
  const auto caps = r.physical.getSurfaceCapabilitiesKHR(*surface);
  int w = 0, h = 0;
  glfwGetFramebufferSize(window, &w, &h);
  s.extent = caps.currentExtent.width != UINT32_MAX
                 ? caps.currentExtent
                 : vk::Extent2D(std::clamp(uint32_t(w), caps.minImageExtent.width, caps.maxImageExtent.width),
                                std::clamp(uint32_t(h), caps.minImageExtent.height, caps.maxImageExtent.height));
  uint32_t count = std::max(caps.minImageCount + 1, 2u);
  if (caps.maxImageCount > 0) count = std::min(count, caps.maxImageCount);
  vk::SwapchainCreateInfoKHR info({}, *surface, count, format.format, format.colorSpace, s.extent, 1,
                                  vk::ImageUsageFlagBits::eColorAttachment | (caps.supportedUsageFlags & vk::ImageUsageFlagBits::eTransferSrc),
                                  vk::SharingMode::eExclusive, {}, caps.currentTransform,
                                  vk::CompositeAlphaFlagBitsKHR::eOpaque, vk::PresentModeKHR::eFifo, true, old);
  s.swapchain = vk::raii::SwapchainKHR(r.device, info);
  s.images = s.swapchain.getImages();
  s.depth = r.makeImage(s.extent, detail::VulkanRenderer::kDepthFormat, vk::ImageUsageFlagBits::eDepthStencilAttachment,
                        vk::ImageAspectFlagBits::eDepth);
  for (const vk::Image image : s.images) {
    s.views.emplace_back(r.device, vk::ImageViewCreateInfo({}, image, vk::ImageViewType::e2D, format.format, {},
                                                           vk::ImageSubresourceRange(vk::ImageAspectFlagBits::eColor, 0, 1, 0, 1)));
    const std::array<vk::ImageView, 2> attachments{*s.views.back(), *s.depth.view};
    s.framebuffers.emplace_back(r.device, vk::FramebufferCreateInfo({}, *r.present_pass, attachments, s.extent.width, s.extent.height, 1));
  }
  return s;
}

/// The pattern stage run on a worker thread while the window keeps drawing.
struct PatternRun {
  std::thread thread;
  std::atomic<bool> running{false}, cancel{false};
  std::atomic<double> fraction{0};
  std::mutex mutex;
  std::string stage, error;
  std::optional<pattern::PatternResult> result;
  double seconds = 0;

  /// `surface` must outlive the run; C and rho are the run's own copies.
  void start(const mesh::TriangleMesh& surface, std::vector<double> C, std::vector<double> rho, pattern::PatternOptions options) {
    finish();
    cancel = false;
    fraction = 0;
    running = true;
    result.reset();
    error.clear();
    options.progress = [this](std::string_view s, double f) {
      fraction = f;
      std::lock_guard lock(mutex);
      stage = std::string(s);
      return !cancel.load();
    };
    thread = std::thread([this, &surface, C = std::move(C), rho = std::move(rho), options] {
      const auto start_time = std::chrono::steady_clock::now();
      std::optional<pattern::PatternResult> r;
      std::string e;
      try {
        r = pattern::optimizePattern(surface, C, rho, options);
      } catch (const Cancelled&) {
        e = "cancelled";
      } catch (const std::exception& ex) {
        e = ex.what();
      }
      std::lock_guard lock(mutex);
      result = std::move(r);
      error = e;
      seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_time).count();
      running = false;
    });
  }
  void finish() {
    if (thread.joinable()) thread.join();
  }
  ~PatternRun() {
    cancel = true;
    finish();
  }
};

}  // namespace

void runWindow(Scene& scene, const ViewOptions& options) {
  const char* x11 = std::getenv("DISPLAY");
  const char* wayland = std::getenv("WAYLAND_DISPLAY");
  if ((!x11 || !*x11) && (!wayland || !*wayland))
    throw Error(std::string("castforge view: no display (DISPLAY and WAYLAND_DISPLAY are unset): ") + kNoDisplayHint);
  std::size_t field_index = scene.fieldIndex(options.field);
  glfwSetErrorCallback(onGlfwError);
  if (!glfwInit()) throw Error("castforge view: GLFW could not open the display (" + glfw_error + "): " + kNoDisplayHint);
  struct GlfwSession {
    GLFWwindow* window = nullptr;
    ~GlfwSession() {
      if (window) glfwDestroyWindow(window);
      glfwTerminate();
    }
  } glfw;
  if (!glfwVulkanSupported()) throw Error("castforge view: GLFW finds no Vulkan loader (install libvulkan1 and mesa-vulkan-drivers)");
  uint32_t extension_count = 0;
  const char** extensions = glfwGetRequiredInstanceExtensions(&extension_count);
  if (!extensions) throw Error("castforge view: GLFW cannot present Vulkan images on this display (" + glfw_error + ")");
  glfwWindowHint(GLFW_CLIENT_API, GLFW_NO_API);
  const std::string title = "castforge view - " + scene.source.string();
  glfw.window = glfwCreateWindow(options.width, options.height, title.c_str(), nullptr, nullptr);
  if (!glfw.window) throw Error("castforge view: GLFW could not create a window (" + glfw_error + ")");

  detail::RendererSetup setup;
  setup.device = options.device;
  setup.instance_extensions.assign(extensions, extensions + extension_count);
  setup.swapchain = true;
  setup.can_present = [](VkInstance instance, VkPhysicalDevice physical, uint32_t family) {
    return glfwGetPhysicalDevicePresentationSupport(instance, physical, family) == GLFW_TRUE;
  };
  detail::VulkanRenderer renderer(setup);
  VkSurfaceKHR raw_surface = VK_NULL_HANDLE;
  if (glfwCreateWindowSurface(*renderer.instance, glfw.window, nullptr, &raw_surface) != VK_SUCCESS)
    throw Error("castforge view: no Vulkan surface for the window (" + glfw_error + ")");
  vk::raii::SurfaceKHR surface(renderer.instance, raw_surface);
  if (!renderer.physical.getSurfaceSupportKHR(renderer.queue_family, *surface))
    throw Error("castforge view: " + renderer.device_name + " cannot present to this window");
  const auto formats = renderer.physical.getSurfaceFormatsKHR(*surface);
  vk::SurfaceFormatKHR format = formats.front();
  // UNORM first: the colour maps' bytes then reach the screen as they are in a screenshot.
  for (const vk::Format wanted : {vk::Format::eR8G8B8A8Unorm, vk::Format::eB8G8R8A8Unorm})
    for (const auto& f : formats)
      if (f.format == wanted) format = f;
  renderer.createPipelines(format.format);
  renderer.setScene(scene);
  Swapchain chain = makeSwapchain(renderer, surface, format, glfw.window, nullptr);

  IMGUI_CHECKVERSION();
  ImGui::CreateContext();
  struct ImGuiSession {
    ~ImGuiSession() {
      ImGui_ImplGlfw_Shutdown();
      ImGui::DestroyContext();
    }
  };
  ImGui::GetIO().IniFilename = nullptr;
  ImGui_ImplGlfw_InitForVulkan(glfw.window, true);
  ImGuiSession imgui_session;
  detail::ImGuiVulkanLayer imgui_layer(renderer, renderer.present_pass, uint32_t(chain.images.size()));

  vk::raii::CommandBuffers command_buffers(renderer.device, vk::CommandBufferAllocateInfo(*renderer.command_pool, vk::CommandBufferLevel::ePrimary, 1));
  vk::raii::Semaphore image_ready(renderer.device, vk::SemaphoreCreateInfo());
  // One "rendered" semaphore per swapchain image: the presentation of an image may still wait on its
  // semaphore when the next frame is submitted.
  std::vector<vk::raii::Semaphore> frame_done;
  auto makeFrameSemaphores = [&] {
    frame_done.clear();
    for (std::size_t i = 0; i < chain.images.size(); ++i) frame_done.emplace_back(renderer.device, vk::SemaphoreCreateInfo());
  };
  makeFrameSemaphores();
  vk::raii::Fence in_flight(renderer.device, vk::FenceCreateInfo(vk::FenceCreateFlagBits::eSignaled));

  ViewOptions state = options;
  detail::DrawSettings settings = detail::drawSettings(scene.fields[field_index], state);
  int width = 0, height = 0;
  glfwGetFramebufferSize(glfw.window, &width, &height);
  Camera camera = presetCamera(frameFor(scene, scene.fields[field_index]), state.view, std::max(width, 1), std::max(height, 1));
  std::optional<Pick> picked;
  bool dragging = false;
  double press_x = 0, press_y = 0, last_x = 0, last_y = 0;
  PatternSetup rerun = scene.pattern.value_or(PatternSetup{});
  // Leaving by an exception too: the worker stops first (run is destroyed first), then the GPU goes
  // idle before any of the Vulkan objects above is destroyed.
  struct IdleOnExit {
    const vk::raii::Device& device;
    ~IdleOnExit() { device.waitIdle(); }
  } idle_on_exit{renderer.device};
  PatternRun run;
  std::string run_summary;
  bool recreate = false;

  if (options.pattern_cells) rerun.cells = *options.pattern_cells;
  if (options.pattern_lambda) rerun.lambda = *options.pattern_lambda;
  if (options.pattern_r_mm) rerun.r_mm = *options.pattern_r_mm;
  if (options.run_pattern && !scene.pattern)
    throw InputError("--run-pattern: " + scene.source.string() + " has no scan with C (surface.ply of a design, pattern.ply of castforge pattern)");
  auto startRun = [&] {
    pattern::PatternOptions po;
    po.initial_cells = rerun.cells;
    po.band_width_mm = rerun.r_mm;
    po.lambda = rerun.lambda;
    po.seed = rerun.seed;
    po.max_iterations = rerun.max_iterations;
    // rho = 1: the first paper's uniform CVT density, as castforge design uses.
    run.start(scene.layers[scene.pattern->scan_layer].mesh, scene.pattern->C, std::vector<double>(scene.pattern->C.size(), 1.0), po);
    run_summary.clear();
  };
  int frames_counted = 0;
  bool waiting_for_run = options.run_pattern;

  auto selectField = [&](std::size_t index, bool reset_view) {
    field_index = index;
    ViewOptions defaults;
    defaults.colour_map = state.colour_map;
    settings = detail::drawSettings(scene.fields[index], defaults);
    settings.lighting = state.lighting;
    settings.deformation_scale = state.deformation_scale;
    picked.reset();
    if (reset_view) camera = presetCamera(frameFor(scene, scene.fields[index]), state.view, camera.width, camera.height);
  };

  // --window --screenshot: the last frame's swapchain image is copied here before it is presented.
  const bool capture = !state.window_capture.empty();
  if (capture && state.exit_after_frames <= 0) throw InputError("--window --screenshot needs --exit-after-frames N (the frame to capture)");
  if (capture && !(renderer.physical.getSurfaceCapabilitiesKHR(*surface).supportedUsageFlags & vk::ImageUsageFlagBits::eTransferSrc))
    throw Error("castforge view: this display's swapchain images cannot be read back (use --screenshot without --window)");
  detail::GpuBuffer capture_buffer;
  vk::Extent2D captured_extent;
  bool captured = false;

  for (int frame = 0; !glfwWindowShouldClose(glfw.window); ++frame) {
    if (frame == 0 && options.run_pattern) startRun();
    if (!waiting_for_run) ++frames_counted;
    if (state.exit_after_frames > 0 && frames_counted > state.exit_after_frames) break;
    glfwPollEvents();
    glfwGetFramebufferSize(glfw.window, &width, &height);
    if (width == 0 || height == 0) {
      glfwWaitEvents();
      continue;
    }
    if (recreate || uint32_t(width) != chain.extent.width || uint32_t(height) != chain.extent.height) {
      renderer.device.waitIdle();
      Swapchain next = makeSwapchain(renderer, surface, format, glfw.window, *chain.swapchain);
      chain = std::move(next);
      makeFrameSemaphores();
      recreate = false;
    }
    camera.width = int(chain.extent.width);
    camera.height = int(chain.extent.height);

    // A finished pattern run replaces the pattern field (and the comparison) with the new tessellation.
    if (!run.running && run.thread.joinable()) {
      run.finish();
      std::lock_guard lock(run.mutex);
      if (run.result) {
        std::vector<Eigen::Vector3d> generators;
        for (const auto& g : run.result->tessellation.generators) generators.push_back(g.point);
        setPatternField(scene, "pattern", run.result->tessellation.face_cell, run.result->tessellation.face_band, &generators);
        setCompareField(scene);
        renderer.setScene(scene);
        char s[256];
        std::snprintf(s, sizeof s, "%zu -> %zu cells, %d iterations (%s), A(P)/A(M) = %.4f, E_T = %.1f, %.1f s", run.result->cells_start,
                      run.result->cells_end, run.result->iterations, run.result->stop_reason.c_str(),
                      run.result->energies.coveredFraction(), run.result->energies.E_T, run.seconds);
        run_summary = s;
        selectField(scene.fieldIndex("pattern"), false);
      } else {
        run_summary = "pattern run stopped: " + run.error;
      }
      std::printf("pattern run (lambda %g, %zu cells, r %g mm, seed %llu): %s\n", rerun.lambda, rerun.cells, rerun.r_mm,
                  (unsigned long long)rerun.seed, run_summary.c_str());
      std::fflush(stdout);
      waiting_for_run = false;
    }

    ImGui_ImplVulkan_NewFrame();
    ImGui_ImplGlfw_NewFrame();
    ImGui::NewFrame();
    ImGuiIO& io = ImGui::GetIO();
    const Field& field = scene.fields[field_index];

    // Mouse: left drag orbits, right or middle drag pans, the wheel zooms, a left click picks.
    double mx = 0, my = 0;
    glfwGetCursorPos(glfw.window, &mx, &my);
    const double scale_x = double(width) / std::max(1, int(io.DisplaySize.x)), scale_y = double(height) / std::max(1, int(io.DisplaySize.y));
    mx *= scale_x;
    my *= scale_y;
    if (!io.WantCaptureMouse) {
      if (ImGui::IsMouseClicked(ImGuiMouseButton_Left) || ImGui::IsMouseClicked(ImGuiMouseButton_Right) ||
          ImGui::IsMouseClicked(ImGuiMouseButton_Middle)) {
        press_x = last_x = mx;
        press_y = last_y = my;
        dragging = true;
      }
      if (io.MouseWheel != 0) camera.zoom(std::pow(0.9, io.MouseWheel));
    }
    if (dragging) {
      const double dx = mx - last_x, dy = my - last_y;
      if (ImGui::IsMouseDown(ImGuiMouseButton_Left) && !io.KeyShift)
        camera.orbit(-dx * 0.008, dy * 0.008);
      else if (ImGui::IsMouseDown(ImGuiMouseButton_Right) || ImGui::IsMouseDown(ImGuiMouseButton_Middle) || io.KeyShift)
        camera.pan(dx, dy);
      last_x = mx;
      last_y = my;
      if (ImGui::IsMouseReleased(ImGuiMouseButton_Left) && std::hypot(mx - press_x, my - press_y) < 3) {
        Pick p = pickPoint(scene, field, camera, mx + 0.5, my + 0.5, field.deformable ? settings.deformation_scale : 0);
        picked = p.hit ? std::optional<Pick>(std::move(p)) : std::nullopt;
      }
      if (!ImGui::IsMouseDown(ImGuiMouseButton_Left) && !ImGui::IsMouseDown(ImGuiMouseButton_Right) &&
          !ImGui::IsMouseDown(ImGuiMouseButton_Middle))
        dragging = false;
    }

    ImGui::SetNextWindowPos(ImVec2(10, 10), ImGuiCond_FirstUseEver);
    ImGui::SetNextWindowSize(ImVec2(340, 0), ImGuiCond_FirstUseEver);
    ImGui::Begin("castforge view");
    ImGui::TextWrapped("%s", scene.source.string().c_str());
    ImGui::TextDisabled("%s", renderer.device_name.c_str());
    if (ImGui::BeginCombo("field", field.name.c_str())) {
      for (std::size_t i = 0; i < scene.fields.size(); ++i)
        if (ImGui::Selectable((scene.fields[i].name + "  (" + scene.fields[i].title + ")").c_str(), i == field_index)) selectField(i, true);
      ImGui::EndCombo();
    }
    ImGui::TextWrapped("%s", scene.fields[field_index].description.c_str());
    const Field& shown = scene.fields[field_index];
    if (shown.hasLegendBar()) {
      int map = settings.map == ColourMap::Viridis ? 1 : 0;
      if (ImGui::RadioButton("inferno", &map, 0)) settings.map = ColourMap::Inferno;
      ImGui::SameLine();
      if (ImGui::RadioButton("viridis", &map, 1)) settings.map = ColourMap::Viridis;
      float range[2] = {float(settings.range_min), float(settings.range_max)};
      const float speed = float(std::max(1e-6, (shown.max - shown.min) / 300));
      if (ImGui::DragFloat2("range", range, speed) && range[1] > range[0]) {
        settings.range_min = range[0];
        settings.range_max = range[1];
      }
      ImGui::SameLine();
      if (ImGui::SmallButton("reset")) {
        settings.range_min = shown.range_min;
        settings.range_max = shown.range_max;
      }
    }
    ImGui::Checkbox("headlight shading", &settings.lighting);
    if (shown.deformable) {
      // Up to the scale that moves the largest displacement by a fifth of the limb's radius.
      double peak = 0;
      for (const auto& part : shown.parts)
        for (const auto& d : scene.layers[part.layer].displacement_mm) peak = std::max(peak, double(d.norm()));
      const float top = float(peak > 0 ? 0.2 * scene.frame.radius_mm / peak : 1);
      float scale = float(settings.deformation_scale);
      if (ImGui::SliderFloat("deformation x", &scale, 0, top, "%.1f")) settings.deformation_scale = scale;
      ImGui::TextDisabled("peak displacement %.3f mm", peak);
    }
    if (ImGui::Button("reset view")) camera = presetCamera(frameFor(scene, shown), state.view, camera.width, camera.height);
    ImGui::SameLine();
    const char* views[] = {"front", "back", "left", "right", "iso"};
    for (int v = 0; v < 5; ++v) {
      if (v > 0) ImGui::SameLine();
      if (ImGui::Button(views[v])) {
        state.view = ViewPreset(v);
        camera = presetCamera(frameFor(scene, shown), state.view, camera.width, camera.height);
      }
    }
    ImGui::PushStyleColor(ImGuiCol_Text, ImGui::GetStyleColorVec4(ImGuiCol_TextDisabled));
    ImGui::TextWrapped("drag: orbit, right drag (or shift): pan, wheel: zoom, click: pick a point");
    ImGui::PopStyleColor();
    if (!scene.figures.empty() && ImGui::CollapsingHeader("figures (metrics.json)", ImGuiTreeNodeFlags_DefaultOpen))
      for (const auto& [label, value] : scene.figures) ImGui::Text("%-30s %s", label.c_str(), value.c_str());
    if (picked && ImGui::CollapsingHeader("picked point", ImGuiTreeNodeFlags_DefaultOpen)) {
      ImGui::Text("(%.1f, %.1f, %.1f) mm, %s face %u", picked->point.x(), picked->point.y(), picked->point.z(),
                  scene.layers[shown.parts[picked->part].layer].name.c_str(), picked->face);
      if (picked->value > kMissingValue)
        ImGui::Text("%s = %.4g %s", shown.name.c_str(), picked->value, shown.unit.c_str());
      else
        ImGui::Text("%s: no data here", shown.name.c_str());
      for (const auto& [name, value] : picked->properties) ImGui::Text("  %-22s %.4g", name.c_str(), value);
    }
    ImGui::End();

    if (scene.pattern) {
      ImGui::SetNextWindowPos(ImVec2(10, float(height) - 250), ImGuiCond_FirstUseEver);
      ImGui::SetNextWindowSize(ImVec2(340, 0), ImGuiCond_FirstUseEver);
      ImGui::Begin("pattern stage");
      int cells = int(rerun.cells), iterations = rerun.max_iterations, seed = int(rerun.seed);
      float lambda = float(rerun.lambda), r = float(rerun.r_mm);
      ImGui::BeginDisabled(run.running);
      if (ImGui::InputFloat("lambda", &lambda, 5, 25, "%.1f")) rerun.lambda = std::max(0.0f, lambda);
      if (ImGui::InputInt("cells", &cells, 50, 200)) rerun.cells = std::size_t(std::max(2, cells));
      if (ImGui::InputFloat("r (mm)", &r, 0.1f, 0.5f, "%.2f")) rerun.r_mm = std::max(0.1f, r);
      if (ImGui::InputInt("seed", &seed)) rerun.seed = uint64_t(std::max(0, seed));
      if (ImGui::InputInt("max iterations", &iterations)) rerun.max_iterations = std::max(1, iterations);
      if (ImGui::Button("run")) startRun();
      ImGui::EndDisabled();
      if (run.running) {
        std::string stage;
        {
          std::lock_guard lock(run.mutex);
          stage = run.stage;
        }
        ImGui::ProgressBar(float(run.fraction.load()), ImVec2(-1, 0), stage.c_str());
        if (ImGui::Button("cancel")) run.cancel = true;
      }
      if (!run_summary.empty()) ImGui::TextWrapped("%s", run_summary.c_str());
      ImGui::End();
    }

    // ImGui works in window coordinates (the framebuffer may be larger on HiDPI screens).
    detail::drawLegend(scene.fields[field_index], settings, int(io.DisplaySize.x), int(io.DisplaySize.y));
    if (picked) {
      const Eigen::Vector2d at = camera.project(picked->point);
      ImGui::GetForegroundDrawList()->AddCircle(ImVec2(float(at.x() / scale_x), float(at.y() / scale_y)), 6, IM_COL32(255, 255, 255, 255), 16, 2);
    }
    ImGui::Render();

    if (renderer.device.waitForFences(*in_flight, true, UINT64_MAX) != vk::Result::eSuccess) throw Error("castforge view: GPU wait failed");
    uint32_t image_index = 0;
    try {
      const auto [result, index] = chain.swapchain.acquireNextImage(UINT64_MAX, *image_ready);
      if (result == vk::Result::eSuboptimalKHR) recreate = true;
      image_index = index;
    } catch (const vk::OutOfDateKHRError&) {
      recreate = true;
      continue;
    }
    renderer.device.resetFences(*in_flight);
    const vk::raii::CommandBuffer& cmd = command_buffers.front();
    cmd.reset();
    cmd.begin(vk::CommandBufferBeginInfo(vk::CommandBufferUsageFlagBits::eOneTimeSubmit));
    const std::array<vk::ClearValue, 2> clears{
        vk::ClearColorValue(std::array<float, 4>{settings.background[0], settings.background[1], settings.background[2], 1.0f}),
        vk::ClearDepthStencilValue(1.0f, 0)};
    cmd.beginRenderPass(vk::RenderPassBeginInfo(*renderer.present_pass, *chain.framebuffers[image_index], vk::Rect2D({0, 0}, chain.extent), clears),
                        vk::SubpassContents::eInline);
    renderer.recordScene(cmd, scene, field_index, camera, settings, chain.extent);
    imgui_layer.record(cmd);
    cmd.endRenderPass();
    if (capture && frames_counted == state.exit_after_frames) {
      const vk::Image image = chain.images[image_index];
      captured_extent = chain.extent;
      capture_buffer = renderer.makeBuffer(vk::DeviceSize(chain.extent.width) * chain.extent.height * 4, vk::BufferUsageFlagBits::eTransferDst);
      const vk::ImageSubresourceRange colour_range(vk::ImageAspectFlagBits::eColor, 0, 1, 0, 1);
      vk::ImageMemoryBarrier to_copy(vk::AccessFlagBits::eColorAttachmentWrite, vk::AccessFlagBits::eTransferRead, vk::ImageLayout::ePresentSrcKHR,
                                     vk::ImageLayout::eTransferSrcOptimal, VK_QUEUE_FAMILY_IGNORED, VK_QUEUE_FAMILY_IGNORED, image, colour_range);
      cmd.pipelineBarrier(vk::PipelineStageFlagBits::eColorAttachmentOutput, vk::PipelineStageFlagBits::eTransfer, {}, {}, {}, to_copy);
      cmd.copyImageToBuffer(image, vk::ImageLayout::eTransferSrcOptimal, *capture_buffer.buffer,
                            vk::BufferImageCopy(0, 0, 0, vk::ImageSubresourceLayers(vk::ImageAspectFlagBits::eColor, 0, 0, 1), {0, 0, 0},
                                                vk::Extent3D(chain.extent, 1)));
      vk::ImageMemoryBarrier to_present(vk::AccessFlagBits::eTransferRead, {}, vk::ImageLayout::eTransferSrcOptimal, vk::ImageLayout::ePresentSrcKHR,
                                        VK_QUEUE_FAMILY_IGNORED, VK_QUEUE_FAMILY_IGNORED, image, colour_range);
      vk::BufferMemoryBarrier to_host(vk::AccessFlagBits::eTransferWrite, vk::AccessFlagBits::eHostRead, VK_QUEUE_FAMILY_IGNORED,
                                      VK_QUEUE_FAMILY_IGNORED, *capture_buffer.buffer, 0, VK_WHOLE_SIZE);
      cmd.pipelineBarrier(vk::PipelineStageFlagBits::eTransfer, vk::PipelineStageFlagBits::eBottomOfPipe | vk::PipelineStageFlagBits::eHost, {}, {},
                          to_host, to_present);
      captured = true;
    }
    cmd.end();
    const vk::PipelineStageFlags wait_stage = vk::PipelineStageFlagBits::eColorAttachmentOutput;
    renderer.queue.submit(vk::SubmitInfo(*image_ready, wait_stage, *cmd, *frame_done[image_index]), *in_flight);
    try {
      const vk::Result presented = renderer.queue.presentKHR(vk::PresentInfoKHR(*frame_done[image_index], *chain.swapchain, image_index));
      if (presented == vk::Result::eSuboptimalKHR) recreate = true;
    } catch (const vk::OutOfDateKHRError&) {
      recreate = true;
    }
  }
  run.cancel = true;
  run.finish();
  renderer.device.waitIdle();
  if (capture) {
    if (!captured) throw Error("castforge view: the window closed before frame " + std::to_string(state.exit_after_frames) + " was drawn");
    Screenshot shot;
    shot.width = int(captured_extent.width);
    shot.height = int(captured_extent.height);
    shot.camera = camera;
    shot.range_min = settings.range_min;
    shot.range_max = settings.range_max;
    shot.map = settings.map;
    shot.device = renderer.device_name;
    shot.rgba = detail::VulkanRenderer::readRgba(capture_buffer, format.format);
    writePng(state.window_capture, shot);
  }
}

}  // namespace castforge::viewer
