#pragma once
// Internal to castforge_viewer: the Vulkan objects that draw a Scene (headless into an image, or into a
// window's swapchain images) and the Dear ImGui layer on top. Only viewer .cpp files include this
// (vulkan_raii.hpp is a heavy header).

#include <functional>
#include <map>
#include <optional>
#include <string>
#include <vector>
#include <vulkan/vulkan_raii.hpp>

#include "viewer/camera.h"
#include "viewer/scene.h"
#include "viewer/viewer.h"

namespace castforge::viewer::detail {

struct DrawSettings {
  bool lighting = true;
  double deformation_scale = 0;
  double range_min = 0, range_max = 1;
  ColourMap map = ColourMap::Inferno;  ///< of scalar fields (categorical ones keep theirs)
  float point_size_px = 4;
  bool cull_closed_back_faces = true;  ///< skip the back faces of closed layers (they are never seen)
  std::array<float, 3> background{0.13f, 0.14f, 0.16f};
};

struct GpuBuffer {
  vk::raii::Buffer buffer{nullptr};
  vk::raii::DeviceMemory memory{nullptr};
  vk::DeviceSize bytes = 0;
};

struct RendererSetup {
  std::optional<std::string> device;               ///< as --device / CASTFORGE_DEVICE
  std::vector<std::string> instance_extensions;    ///< GLFW's, for a window
  bool swapchain = false;                          ///< enable VK_KHR_swapchain
  /// True when queue family `family` of `physical` can present (a window); empty: no presentation.
  std::function<bool(VkInstance, VkPhysicalDevice, uint32_t family)> can_present;
};

class VulkanRenderer {
 public:
  explicit VulkanRenderer(const RendererSetup& setup);
  ~VulkanRenderer();

  /// The render passes and pipelines for a colour format (B8G8R8A8_UNORM off-screen). `present` adds
  /// the pass whose final layout is PRESENT_SRC (compatible with the off-screen one).
  void createPipelines(vk::Format colour_format);
  vk::Format colourFormat() const { return colour_format_; }
  static constexpr vk::Format kDepthFormat = vk::Format::eD32Sfloat;

  /// Uploads every layer of the scene (call again after layers change); drops cached fields.
  void setScene(const Scene& scene);
  /// Forget the GPU values of one field (after its values changed).
  void invalidateField(std::size_t field_index);
  /// Draws inside a begun render pass of this renderer's format.
  void recordScene(const vk::raii::CommandBuffer& cmd, const Scene& scene, std::size_t field_index, const Camera& camera,
                   const DrawSettings& settings, vk::Extent2D extent);

  /// Renders off-screen and reads back RGBA8 rows (top row first). `overlay` records ImGui into the pass.
  std::vector<uint8_t> renderImage(const Scene& scene, std::size_t field_index, const Camera& camera, const DrawSettings& settings,
                                   int width, int height, const std::function<void(const vk::raii::CommandBuffer&)>& overlay);

  void submitAndWait(const std::function<void(const vk::raii::CommandBuffer&)>& record);
  /// RGBA8 rows from a buffer an image of `format` (RGBA8 or BGRA8) was copied into.
  static std::vector<uint8_t> readRgba(const GpuBuffer& readback, vk::Format format);

  vk::raii::Context context;
  vk::raii::Instance instance{nullptr};
  vk::raii::PhysicalDevice physical{nullptr};
  vk::raii::Device device{nullptr};
  vk::raii::Queue queue{nullptr};
  uint32_t queue_family = 0;
  std::string device_name;
  vk::raii::CommandPool command_pool{nullptr};
  vk::raii::DescriptorPool descriptor_pool{nullptr};
  vk::raii::PipelineCache pipeline_cache{nullptr};
  vk::raii::RenderPass offscreen_pass{nullptr};  ///< final layout TRANSFER_SRC
  vk::raii::RenderPass present_pass{nullptr};    ///< final layout PRESENT_SRC
  vk::PhysicalDeviceMemoryProperties memory_properties;

  GpuBuffer makeBuffer(vk::DeviceSize bytes, vk::BufferUsageFlags usage, const void* data = nullptr);
  struct ImageWithMemory {
    vk::raii::Image image{nullptr};
    vk::raii::DeviceMemory memory{nullptr};
    vk::raii::ImageView view{nullptr};
  };
  ImageWithMemory makeImage(vk::Extent2D extent, vk::Format format, vk::ImageUsageFlags usage, vk::ImageAspectFlags aspect);

 private:
  struct LayerGpu {
    GpuBuffer vertices;  // position (3 float) + displacement (3 float)
    GpuBuffer indices;
    uint32_t index_count = 0, vertex_count = 0;
  };
  struct PartGpu {
    GpuBuffer values, faces, band;
    vk::raii::DescriptorSet set{nullptr};
  };
  uint32_t findMemoryType(uint32_t bits, vk::MemoryPropertyFlags flags) const;
  PartGpu& partGpu(const Scene& scene, std::size_t field_index, std::size_t part_index);

  vk::Format colour_format_ = vk::Format::eUndefined;
  float max_point_size_ = 1;  ///< px: 1 without the largePoints feature
  vk::raii::DescriptorSetLayout set_layout_{nullptr};
  vk::raii::PipelineLayout pipeline_layout_{nullptr};
  vk::raii::Pipeline triangles_{nullptr}, culled_triangles_{nullptr}, points_{nullptr};
  GpuBuffer colour_maps_;
  std::vector<LayerGpu> layers_;
  std::map<std::pair<std::size_t, std::size_t>, PartGpu> parts_;
};

/// Dear ImGui on a VulkanRenderer's render pass (the ImGui context must exist).
class ImGuiVulkanLayer {
 public:
  ImGuiVulkanLayer(VulkanRenderer& renderer, const vk::raii::RenderPass& pass, uint32_t image_count);
  ~ImGuiVulkanLayer();
  /// Records the current ImGui draw data.
  void record(const vk::raii::CommandBuffer& cmd);
};

/// The draw settings of `field` under `options` (range and map: the options', else the field's).
DrawSettings drawSettings(const Field& field, const ViewOptions& options);

/// Draws the legend of `field` (bar, labels, title) on ImGui's foreground list for an image of this size.
void drawLegend(const Field& field, const DrawSettings& settings, int width, int height);

}  // namespace castforge::viewer::detail
