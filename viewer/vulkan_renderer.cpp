#include "detail/vulkan_renderer.h"

#include <backends/imgui_impl_vulkan.h>
#include <imgui.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>

#include "colour_map.h"
#include "core/error.h"
#include "gpu/detail/vulkan_context.h"  // describePhysicalDevice: the engine's device rules
#include "gpu/device.h"
#include "legend.h"

// clang-format off
#include <cstdint>
#include "shaders/surface_vert_spv.h"
#include "shaders/surface_frag_spv.h"
// clang-format on

namespace castforge::viewer::detail {
namespace {

// Mirrors SurfacePush in viewer/shaders/surface_push.glsl (std430 push-constant layout).
struct SurfacePush {
  float view_projection[16];
  float eye[4];
  float range[4];
  float offset[4];
  int32_t mode[4];
};
static_assert(sizeof(SurfacePush) == 128, "push constants: the 128 bytes every Vulkan device offers");

struct Vertex {
  float position[3];
  float displacement[3];
};

}  // namespace

VulkanRenderer::VulkanRenderer(const RendererSetup& setup) {
  try {
    vk::ApplicationInfo app("castforge view", 1, "castforge", 1, VK_API_VERSION_1_2);
    std::vector<const char*> extensions;
    for (const auto& e : setup.instance_extensions) extensions.push_back(e.c_str());
    instance = vk::raii::Instance(context, vk::InstanceCreateInfo({}, &app, {}, extensions));
    vk::raii::PhysicalDevices physicals(instance);
    // The engine's selection (CASTFORGE_DEVICE, discrete first) over every device, with those that
    // cannot draw here marked unusable: indices stay those of `castforge devices`.
    std::vector<gpu::DeviceInfo> infos;
    std::vector<uint32_t> families;
    for (uint32_t i = 0; i < physicals.size(); ++i) {
      gpu::DeviceInfo info = gpu::describePhysicalDevice(physicals[i], i);
      const auto props = physicals[i].getQueueFamilyProperties();
      uint32_t family = UINT32_MAX;
      bool graphics = false;
      for (uint32_t f = 0; f < props.size() && family == UINT32_MAX; ++f) {
        if (!(props[f].queueFlags & vk::QueueFlagBits::eGraphics)) continue;
        graphics = true;
        if (setup.can_present && !setup.can_present(*instance, *physicals[i], f)) continue;
        family = f;
      }
      info.usable = family != UINT32_MAX && physicals[i].getFeatures().geometryShader;
      if (!graphics)
        info.unusable_reason = "no graphics queue";
      else if (family == UINT32_MAX)
        info.unusable_reason = "cannot present to this display";
      else if (!info.usable)
        info.unusable_reason = "no geometryShader feature (the viewer's fragment shader reads gl_PrimitiveID)";
      else
        info.unusable_reason.clear();
      infos.push_back(info);
      families.push_back(family);
    }
    std::optional<std::string> spec = setup.device;
    if (!spec)
      if (const char* env = std::getenv("CASTFORGE_DEVICE"); env && *env) spec = std::string(env);
    const gpu::DeviceInfo& chosen = gpu::selectDevice(infos, spec);
    if (!chosen.usable) throw Error("castforge view: " + chosen.name + " cannot draw the viewer: " + chosen.unusable_reason);
    physical = std::move(physicals[chosen.index]);
    queue_family = families[chosen.index];
    device_name = chosen.name;

    const vk::PhysicalDeviceFeatures available = physical.getFeatures();
    max_point_size_ = available.largePoints ? std::min(64.0f, physical.getProperties().limits.pointSizeRange[1]) : 1.0f;
    vk::PhysicalDeviceFeatures features;
    features.geometryShader = VK_TRUE;
    features.largePoints = available.largePoints;
    float priority = 1.0f;
    vk::DeviceQueueCreateInfo queue_info({}, queue_family, 1, &priority);
    std::vector<const char*> device_extensions;
    if (setup.swapchain) device_extensions.push_back(VK_KHR_SWAPCHAIN_EXTENSION_NAME);
    device = vk::raii::Device(physical, vk::DeviceCreateInfo({}, queue_info, {}, device_extensions, &features));
    queue = vk::raii::Queue(device, queue_family, 0);
    command_pool = vk::raii::CommandPool(device, vk::CommandPoolCreateInfo(vk::CommandPoolCreateFlagBits::eResetCommandBuffer, queue_family));
    const std::array<vk::DescriptorPoolSize, 3> sizes{vk::DescriptorPoolSize(vk::DescriptorType::eUniformBuffer, 512),
                                                      vk::DescriptorPoolSize(vk::DescriptorType::eStorageBuffer, 1024),
                                                      vk::DescriptorPoolSize(vk::DescriptorType::eCombinedImageSampler, 16)};
    descriptor_pool = vk::raii::DescriptorPool(
        device, vk::DescriptorPoolCreateInfo(vk::DescriptorPoolCreateFlagBits::eFreeDescriptorSet, 528, sizes));
    pipeline_cache = vk::raii::PipelineCache(device, vk::PipelineCacheCreateInfo());
    memory_properties = physical.getMemoryProperties();

    // Inferno then viridis, 256 vec4 each: the shader's ColourMaps block.
    std::vector<float> maps(512 * 4);
    for (int m = 0; m < 2; ++m) {
      const auto& table = colourTable(m == 0 ? ColourMap::Inferno : ColourMap::Viridis);
      for (int i = 0; i < 256; ++i)
        for (int c = 0; c < 3; ++c) maps[(m * 256 + i) * 4 + c] = float(table[i][c]) / 255.0f;
    }
    colour_maps_ = makeBuffer(maps.size() * sizeof(float), vk::BufferUsageFlagBits::eUniformBuffer, maps.data());
  } catch (const vk::SystemError& e) {
    throw Error(std::string("castforge view: Vulkan initialisation failed: ") + e.what());
  }
}

VulkanRenderer::~VulkanRenderer() {
  if (*device) device.waitIdle();
}

uint32_t VulkanRenderer::findMemoryType(uint32_t bits, vk::MemoryPropertyFlags flags) const {
  for (uint32_t i = 0; i < memory_properties.memoryTypeCount; ++i)
    if ((bits & (1u << i)) && (memory_properties.memoryTypes[i].propertyFlags & flags) == flags) return i;
  throw Error("castforge view: no Vulkan memory type with the needed properties");
}

GpuBuffer VulkanRenderer::makeBuffer(vk::DeviceSize bytes, vk::BufferUsageFlags usage, const void* data) {
  // Host-visible memory for everything: a viewer uploads once per field, and lavapipe's memory is
  // all host-visible anyway.
  GpuBuffer b;
  b.bytes = std::max<vk::DeviceSize>(bytes, 16);
  b.buffer = vk::raii::Buffer(device, vk::BufferCreateInfo({}, b.bytes, usage));
  const auto req = b.buffer.getMemoryRequirements();
  b.memory = vk::raii::DeviceMemory(
      device, vk::MemoryAllocateInfo(req.size, findMemoryType(req.memoryTypeBits, vk::MemoryPropertyFlagBits::eHostVisible |
                                                                                    vk::MemoryPropertyFlagBits::eHostCoherent)));
  b.buffer.bindMemory(*b.memory, 0);
  void* mapped = b.memory.mapMemory(0, b.bytes);
  if (data && bytes > 0)
    std::memcpy(mapped, data, bytes);
  else
    std::memset(mapped, 0, b.bytes);
  b.memory.unmapMemory();
  return b;
}

VulkanRenderer::ImageWithMemory VulkanRenderer::makeImage(vk::Extent2D extent, vk::Format format, vk::ImageUsageFlags usage,
                                                          vk::ImageAspectFlags aspect) {
  ImageWithMemory im;
  im.image = vk::raii::Image(device, vk::ImageCreateInfo({}, vk::ImageType::e2D, format, vk::Extent3D(extent, 1), 1, 1,
                                                         vk::SampleCountFlagBits::e1, vk::ImageTiling::eOptimal, usage));
  const auto req = im.image.getMemoryRequirements();
  im.memory = vk::raii::DeviceMemory(device, vk::MemoryAllocateInfo(req.size, findMemoryType(req.memoryTypeBits, vk::MemoryPropertyFlagBits::eDeviceLocal)));
  im.image.bindMemory(*im.memory, 0);
  im.view = vk::raii::ImageView(device, vk::ImageViewCreateInfo({}, *im.image, vk::ImageViewType::e2D, format, {},
                                                                vk::ImageSubresourceRange(aspect, 0, 1, 0, 1)));
  return im;
}

void VulkanRenderer::createPipelines(vk::Format colour_format) {
  colour_format_ = colour_format;
  auto makePass = [&](vk::ImageLayout final_layout) {
    const std::array<vk::AttachmentDescription, 2> attachments{
        vk::AttachmentDescription({}, colour_format, vk::SampleCountFlagBits::e1, vk::AttachmentLoadOp::eClear,
                                  vk::AttachmentStoreOp::eStore, vk::AttachmentLoadOp::eDontCare, vk::AttachmentStoreOp::eDontCare,
                                  vk::ImageLayout::eUndefined, final_layout),
        vk::AttachmentDescription({}, kDepthFormat, vk::SampleCountFlagBits::e1, vk::AttachmentLoadOp::eClear,
                                  vk::AttachmentStoreOp::eDontCare, vk::AttachmentLoadOp::eDontCare, vk::AttachmentStoreOp::eDontCare,
                                  vk::ImageLayout::eUndefined, vk::ImageLayout::eDepthStencilAttachmentOptimal)};
    vk::AttachmentReference colour_ref(0, vk::ImageLayout::eColorAttachmentOptimal);
    vk::AttachmentReference depth_ref(1, vk::ImageLayout::eDepthStencilAttachmentOptimal);
    vk::SubpassDescription subpass({}, vk::PipelineBindPoint::eGraphics, {}, colour_ref, {}, &depth_ref);
    // The previous frame's writes to the attachments (the depth image is shared by all frames; a
    // swapchain acquire) finish before this pass clears and writes them.
    const std::array<vk::SubpassDependency, 2> dependencies{
        vk::SubpassDependency(VK_SUBPASS_EXTERNAL, 0,
                              vk::PipelineStageFlagBits::eColorAttachmentOutput | vk::PipelineStageFlagBits::eEarlyFragmentTests |
                                  vk::PipelineStageFlagBits::eLateFragmentTests,
                              vk::PipelineStageFlagBits::eColorAttachmentOutput | vk::PipelineStageFlagBits::eEarlyFragmentTests |
                                  vk::PipelineStageFlagBits::eLateFragmentTests,
                              vk::AccessFlagBits::eColorAttachmentWrite | vk::AccessFlagBits::eDepthStencilAttachmentWrite,
                              vk::AccessFlagBits::eColorAttachmentWrite | vk::AccessFlagBits::eDepthStencilAttachmentRead |
                                  vk::AccessFlagBits::eDepthStencilAttachmentWrite),
        // Off-screen: the copy to the read-back buffer waits for the colour writes.
        vk::SubpassDependency(0, VK_SUBPASS_EXTERNAL, vk::PipelineStageFlagBits::eColorAttachmentOutput,
                              vk::PipelineStageFlagBits::eTransfer, vk::AccessFlagBits::eColorAttachmentWrite,
                              vk::AccessFlagBits::eTransferRead)};
    return vk::raii::RenderPass(device, vk::RenderPassCreateInfo({}, attachments, subpass, dependencies));
  };
  offscreen_pass = makePass(vk::ImageLayout::eTransferSrcOptimal);
  present_pass = makePass(vk::ImageLayout::ePresentSrcKHR);

  const std::array<vk::DescriptorSetLayoutBinding, 3> bindings{
      vk::DescriptorSetLayoutBinding(0, vk::DescriptorType::eUniformBuffer, 1, vk::ShaderStageFlagBits::eFragment),
      vk::DescriptorSetLayoutBinding(1, vk::DescriptorType::eStorageBuffer, 1, vk::ShaderStageFlagBits::eFragment),
      vk::DescriptorSetLayoutBinding(2, vk::DescriptorType::eStorageBuffer, 1, vk::ShaderStageFlagBits::eFragment)};
  set_layout_ = vk::raii::DescriptorSetLayout(device, vk::DescriptorSetLayoutCreateInfo({}, bindings));
  vk::PushConstantRange push(vk::ShaderStageFlagBits::eVertex | vk::ShaderStageFlagBits::eFragment, 0, sizeof(SurfacePush));
  pipeline_layout_ = vk::raii::PipelineLayout(device, vk::PipelineLayoutCreateInfo({}, *set_layout_, push));

  vk::raii::ShaderModule vert(device, vk::ShaderModuleCreateInfo({}, sizeof(surface_vert_spv), surface_vert_spv));
  vk::raii::ShaderModule frag(device, vk::ShaderModuleCreateInfo({}, sizeof(surface_frag_spv), surface_frag_spv));
  const std::array<vk::PipelineShaderStageCreateInfo, 2> stages{
      vk::PipelineShaderStageCreateInfo({}, vk::ShaderStageFlagBits::eVertex, *vert, "main"),
      vk::PipelineShaderStageCreateInfo({}, vk::ShaderStageFlagBits::eFragment, *frag, "main")};
  const std::array<vk::VertexInputBindingDescription, 2> vertex_bindings{
      vk::VertexInputBindingDescription(0, sizeof(Vertex), vk::VertexInputRate::eVertex),
      vk::VertexInputBindingDescription(1, 2 * sizeof(float), vk::VertexInputRate::eVertex)};
  const std::array<vk::VertexInputAttributeDescription, 3> attributes{
      vk::VertexInputAttributeDescription(0, 0, vk::Format::eR32G32B32Sfloat, offsetof(Vertex, position)),
      vk::VertexInputAttributeDescription(1, 0, vk::Format::eR32G32B32Sfloat, offsetof(Vertex, displacement)),
      vk::VertexInputAttributeDescription(2, 1, vk::Format::eR32G32Sfloat, 0)};
  vk::PipelineVertexInputStateCreateInfo vertex_input({}, vertex_bindings, attributes);
  vk::PipelineViewportStateCreateInfo viewport({}, 1, nullptr, 1, nullptr);
  vk::PipelineRasterizationStateCreateInfo raster({}, false, false, vk::PolygonMode::eFill, vk::CullModeFlagBits::eNone,
                                                  vk::FrontFace::eCounterClockwise, false, 0, 0, 0, 1.0f);
  vk::PipelineMultisampleStateCreateInfo multisample({}, vk::SampleCountFlagBits::e1);
  vk::PipelineDepthStencilStateCreateInfo depth({}, true, true, vk::CompareOp::eLessOrEqual);
  vk::PipelineColorBlendAttachmentState blend_attachment(false);
  blend_attachment.colorWriteMask = vk::ColorComponentFlagBits::eR | vk::ColorComponentFlagBits::eG | vk::ColorComponentFlagBits::eB |
                                    vk::ColorComponentFlagBits::eA;
  vk::PipelineColorBlendStateCreateInfo blend({}, false, vk::LogicOp::eCopy, blend_attachment);
  const std::array<vk::DynamicState, 2> dynamic_states{vk::DynamicState::eViewport, vk::DynamicState::eScissor};
  vk::PipelineDynamicStateCreateInfo dynamic({}, dynamic_states);
  auto makePipeline = [&](vk::PrimitiveTopology topology, vk::CullModeFlags cull) {
    vk::PipelineInputAssemblyStateCreateInfo assembly({}, topology);
    raster.cullMode = cull;
    vk::GraphicsPipelineCreateInfo info({}, stages, &vertex_input, &assembly, nullptr, &viewport, &raster, &multisample, &depth, &blend,
                                        &dynamic, *pipeline_layout_, *offscreen_pass, 0);
    return vk::raii::Pipeline(device, pipeline_cache, info);
  };
  triangles_ = makePipeline(vk::PrimitiveTopology::eTriangleList, vk::CullModeFlagBits::eNone);
  // Triangles are counter-clockwise seen from outside; the projection's flipped y and Vulkan's
  // downward framebuffer y cancel, so they stay counter-clockwise (the culling test checks it).
  culled_triangles_ = makePipeline(vk::PrimitiveTopology::eTriangleList, vk::CullModeFlagBits::eBack);
  points_ = makePipeline(vk::PrimitiveTopology::ePointList, vk::CullModeFlagBits::eNone);
}

void VulkanRenderer::setScene(const Scene& scene) {
  device.waitIdle();
  parts_.clear();
  layers_.clear();
  for (const Layer& layer : scene.layers) {
    LayerGpu g;
    std::vector<Vertex> vertices(layer.mesh.vertexCount());
    for (std::size_t v = 0; v < vertices.size(); ++v) {
      for (int c = 0; c < 3; ++c) {
        vertices[v].position[c] = float(layer.mesh.positions[v][c]);
        vertices[v].displacement[c] = layer.displacement_mm.empty() ? 0.0f : layer.displacement_mm[v][c];
      }
    }
    g.vertex_count = uint32_t(vertices.size());
    g.vertices = makeBuffer(vertices.size() * sizeof(Vertex), vk::BufferUsageFlagBits::eVertexBuffer, vertices.data());
    g.index_count = uint32_t(3 * layer.mesh.faceCount());
    g.indices = makeBuffer(layer.mesh.faceCount() * sizeof(std::array<uint32_t, 3>), vk::BufferUsageFlagBits::eIndexBuffer,
                           layer.mesh.triangles.data());
    layers_.push_back(std::move(g));
  }
}

void VulkanRenderer::invalidateField(std::size_t field_index) {
  device.waitIdle();
  for (auto it = parts_.begin(); it != parts_.end();)
    it = it->first.first == field_index ? parts_.erase(it) : std::next(it);
}

VulkanRenderer::PartGpu& VulkanRenderer::partGpu(const Scene& scene, std::size_t field_index, std::size_t part_index) {
  const auto key = std::make_pair(field_index, part_index);
  if (auto it = parts_.find(key); it != parts_.end()) return it->second;
  const FieldPart& part = scene.fields[field_index].parts[part_index];
  const Layer& layer = scene.layers[part.layer];
  PartGpu g;
  const vk::BufferUsageFlags vertex = vk::BufferUsageFlagBits::eVertexBuffer;
  const vk::BufferUsageFlags storage = vk::BufferUsageFlagBits::eStorageBuffer;
  // Per vertex: (value, 1) where there is data, (0, 0) where not, so the flag interpolates below 1
  // in every triangle touching a vertex without data.
  std::vector<float> pairs(2 * layer.mesh.vertexCount(), 0.0f);
  if (!part.per_face)
    for (std::size_t v = 0; v < part.values.size(); ++v)
      if (part.values[v] > kMissingValue) {
        pairs[2 * v] = part.values[v];
        pairs[2 * v + 1] = 1.0f;
      }
  g.values = makeBuffer(pairs.size() * sizeof(float), vertex, pairs.data());
  g.faces = part.per_face ? makeBuffer(part.values.size() * sizeof(float), storage, part.values.data()) : makeBuffer(sizeof(float), storage);
  g.band = part.band_flag.empty() ? makeBuffer(sizeof(float), storage) : makeBuffer(part.band_flag.size() * sizeof(float), storage, part.band_flag.data());
  vk::raii::DescriptorSets sets(device, vk::DescriptorSetAllocateInfo(*descriptor_pool, *set_layout_));
  g.set = std::move(sets.front());
  vk::DescriptorBufferInfo maps(*colour_maps_.buffer, 0, colour_maps_.bytes);
  vk::DescriptorBufferInfo faces(*g.faces.buffer, 0, g.faces.bytes);
  vk::DescriptorBufferInfo band(*g.band.buffer, 0, g.band.bytes);
  const std::array<vk::WriteDescriptorSet, 3> writes{
      vk::WriteDescriptorSet(*g.set, 0, 0, vk::DescriptorType::eUniformBuffer, {}, maps),
      vk::WriteDescriptorSet(*g.set, 1, 0, vk::DescriptorType::eStorageBuffer, {}, faces),
      vk::WriteDescriptorSet(*g.set, 2, 0, vk::DescriptorType::eStorageBuffer, {}, band)};
  device.updateDescriptorSets(writes, {});
  return parts_.emplace(key, std::move(g)).first->second;
}

void VulkanRenderer::recordScene(const vk::raii::CommandBuffer& cmd, const Scene& scene, std::size_t field_index, const Camera& camera,
                                 const DrawSettings& settings, vk::Extent2D extent) {
  const Field& field = scene.fields[field_index];
  cmd.setViewport(0, vk::Viewport(0, 0, float(extent.width), float(extent.height), 0, 1));
  cmd.setScissor(0, vk::Rect2D({0, 0}, extent));
  const Eigen::Matrix4f vp = camera.viewProjection().cast<float>();
  const Eigen::Vector3d eye = camera.eye();
  for (std::size_t pi = 0; pi < field.parts.size(); ++pi) {
    const FieldPart& part = field.parts[pi];
    const Layer& layer = scene.layers[part.layer];
    const LayerGpu& lg = layers_.at(part.layer);
    PartGpu& pg = partGpu(scene, field_index, pi);
    SurfacePush push{};
    std::memcpy(push.view_projection, vp.data(), sizeof(push.view_projection));  // column-major, as GLSL
    push.eye[0] = float(eye.x());
    push.eye[1] = float(eye.y());
    push.eye[2] = float(eye.z());
    push.eye[3] = layer.points ? std::min(settings.point_size_px, max_point_size_) : 1.0f;
    push.range[0] = float(settings.range_min);
    push.range[1] = float(settings.range_max);
    push.range[2] = field.deformable ? float(settings.deformation_scale) : 0.0f;
    for (int c = 0; c < 3; ++c) push.offset[c] = float(part.offset_mm[c]);
    const ColourMap map = part.plain ? ColourMap::Plain : (field.hasLegendBar() ? settings.map : field.map);
    push.mode[0] = int32_t(map);
    push.mode[1] = part.per_face ? 1 : 0;
    push.mode[2] = settings.lighting && !layer.points ? 1 : 0;
    push.mode[3] = part.band_flag.empty() ? 0 : 1;
    const bool cull = layer.closed && settings.cull_closed_back_faces;
    cmd.bindPipeline(vk::PipelineBindPoint::eGraphics, layer.points ? *points_ : (cull ? *culled_triangles_ : *triangles_));
    cmd.bindDescriptorSets(vk::PipelineBindPoint::eGraphics, *pipeline_layout_, 0, *pg.set, {});
    cmd.pushConstants<SurfacePush>(*pipeline_layout_, vk::ShaderStageFlagBits::eVertex | vk::ShaderStageFlagBits::eFragment, 0, push);
    const std::array<vk::Buffer, 2> buffers{*lg.vertices.buffer, *pg.values.buffer};
    const std::array<vk::DeviceSize, 2> offsets{0, 0};
    cmd.bindVertexBuffers(0, buffers, offsets);
    if (layer.points) {
      cmd.draw(lg.vertex_count, 1, 0, 0);
    } else {
      cmd.bindIndexBuffer(*lg.indices.buffer, 0, vk::IndexType::eUint32);
      cmd.drawIndexed(lg.index_count, 1, 0, 0, 0);
    }
  }
}

void VulkanRenderer::submitAndWait(const std::function<void(const vk::raii::CommandBuffer&)>& record) {
  vk::raii::CommandBuffers buffers(device, vk::CommandBufferAllocateInfo(*command_pool, vk::CommandBufferLevel::ePrimary, 1));
  const vk::raii::CommandBuffer& cmd = buffers.front();
  cmd.begin(vk::CommandBufferBeginInfo(vk::CommandBufferUsageFlagBits::eOneTimeSubmit));
  record(cmd);
  cmd.end();
  vk::raii::Fence fence(device, vk::FenceCreateInfo());
  queue.submit(vk::SubmitInfo({}, {}, *cmd), *fence);
  if (device.waitForFences(*fence, true, UINT64_MAX) != vk::Result::eSuccess) throw Error("castforge view: waiting for the GPU failed");
}

std::vector<uint8_t> VulkanRenderer::renderImage(const Scene& scene, std::size_t field_index, const Camera& camera,
                                                 const DrawSettings& settings, int width, int height,
                                                 const std::function<void(const vk::raii::CommandBuffer&)>& overlay) {
  const vk::Extent2D extent{uint32_t(width), uint32_t(height)};
  ImageWithMemory colour = makeImage(extent, colour_format_, vk::ImageUsageFlagBits::eColorAttachment | vk::ImageUsageFlagBits::eTransferSrc,
                                     vk::ImageAspectFlagBits::eColor);
  ImageWithMemory depth = makeImage(extent, kDepthFormat, vk::ImageUsageFlagBits::eDepthStencilAttachment, vk::ImageAspectFlagBits::eDepth);
  const std::array<vk::ImageView, 2> views{*colour.view, *depth.view};
  vk::raii::Framebuffer framebuffer(device, vk::FramebufferCreateInfo({}, *offscreen_pass, views, extent.width, extent.height, 1));
  const vk::DeviceSize bytes = vk::DeviceSize(width) * vk::DeviceSize(height) * 4;
  GpuBuffer readback = makeBuffer(bytes, vk::BufferUsageFlagBits::eTransferDst);
  submitAndWait([&](const vk::raii::CommandBuffer& cmd) {
    const std::array<vk::ClearValue, 2> clears{
        vk::ClearColorValue(std::array<float, 4>{settings.background[0], settings.background[1], settings.background[2], 1.0f}),
        vk::ClearDepthStencilValue(1.0f, 0)};
    cmd.beginRenderPass(vk::RenderPassBeginInfo(*offscreen_pass, *framebuffer, vk::Rect2D({0, 0}, extent), clears), vk::SubpassContents::eInline);
    recordScene(cmd, scene, field_index, camera, settings, extent);
    if (overlay) overlay(cmd);
    cmd.endRenderPass();
    // The pass leaves the image in TRANSFER_SRC and its dependency orders the copy after the writes.
    cmd.copyImageToBuffer(*colour.image, vk::ImageLayout::eTransferSrcOptimal, *readback.buffer,
                          vk::BufferImageCopy(0, 0, 0, vk::ImageSubresourceLayers(vk::ImageAspectFlagBits::eColor, 0, 0, 1), {0, 0, 0},
                                              vk::Extent3D(extent, 1)));
    vk::BufferMemoryBarrier to_host(vk::AccessFlagBits::eTransferWrite, vk::AccessFlagBits::eHostRead, VK_QUEUE_FAMILY_IGNORED,
                                    VK_QUEUE_FAMILY_IGNORED, *readback.buffer, 0, VK_WHOLE_SIZE);
    cmd.pipelineBarrier(vk::PipelineStageFlagBits::eTransfer, vk::PipelineStageFlagBits::eHost, {}, {}, to_host, {});
  });
  return readRgba(readback, colour_format_);
}

std::vector<uint8_t> VulkanRenderer::readRgba(const GpuBuffer& readback, vk::Format format) {
  std::vector<uint8_t> rgba(readback.bytes);
  const auto* mapped = static_cast<const uint8_t*>(readback.memory.mapMemory(0, readback.bytes));
  const bool bgra = format == vk::Format::eB8G8R8A8Unorm || format == vk::Format::eB8G8R8A8Srgb;
  for (vk::DeviceSize i = 0; i < readback.bytes; i += 4) {
    rgba[i + 0] = mapped[i + (bgra ? 2 : 0)];
    rgba[i + 1] = mapped[i + 1];
    rgba[i + 2] = mapped[i + (bgra ? 0 : 2)];
    rgba[i + 3] = 255;  // opaque: a swapchain's alpha is undefined for presentation
  }
  readback.memory.unmapMemory();
  return rgba;
}

// ---- Dear ImGui --------------------------------------------------------------------------------

namespace {
void checkVk(VkResult r) {
  if (r != VK_SUCCESS) std::fprintf(stderr, "castforge view: ImGui Vulkan call returned %d\n", int(r));
}
}  // namespace

ImGuiVulkanLayer::ImGuiVulkanLayer(VulkanRenderer& renderer, const vk::raii::RenderPass& pass, uint32_t image_count) {
  ImGui_ImplVulkan_InitInfo info{};
  info.Instance = *renderer.instance;
  info.PhysicalDevice = *renderer.physical;
  info.Device = *renderer.device;
  info.QueueFamily = renderer.queue_family;
  info.Queue = *renderer.queue;
  info.PipelineCache = *renderer.pipeline_cache;
  info.DescriptorPool = *renderer.descriptor_pool;
  info.Subpass = 0;
  info.MinImageCount = std::max<uint32_t>(2, image_count);
  info.ImageCount = std::max<uint32_t>(2, image_count);
  info.MSAASamples = VK_SAMPLE_COUNT_1_BIT;
  info.CheckVkResultFn = checkVk;
  if (!ImGui_ImplVulkan_Init(&info, *pass)) throw Error("castforge view: ImGui's Vulkan back end failed to start");
  renderer.submitAndWait([](const vk::raii::CommandBuffer& cmd) { ImGui_ImplVulkan_CreateFontsTexture(*cmd); });
  ImGui_ImplVulkan_DestroyFontUploadObjects();
}

ImGuiVulkanLayer::~ImGuiVulkanLayer() { ImGui_ImplVulkan_Shutdown(); }

void ImGuiVulkanLayer::record(const vk::raii::CommandBuffer& cmd) {
  if (ImDrawData* data = ImGui::GetDrawData()) ImGui_ImplVulkan_RenderDrawData(data, *cmd);
}

namespace {
std::string formatValue(double v) {
  char s[32];
  const double a = std::abs(v);
  if (a != 0 && (a < 0.01 || a >= 1e5))
    std::snprintf(s, sizeof s, "%.3g", v);
  else
    std::snprintf(s, sizeof s, a >= 100 ? "%.1f" : (a >= 10 ? "%.2f" : "%.3f"), v);
  return s;
}
ImU32 packColour(const Rgb& c) { return IM_COL32(c[0], c[1], c[2], 255); }
}  // namespace

void drawLegend(const Field& field, const DrawSettings& settings, int width, int height) {
  ImDrawList* list = ImGui::GetForegroundDrawList();
  const LegendLayout l = legendLayout(width, height);
  const ImU32 text = IM_COL32(235, 235, 235, 255);
  const float line = ImGui::GetTextLineHeight();
  auto rightAligned = [&](const std::string& s, float right, float y) {
    const ImVec2 size = ImGui::CalcTextSize(s.c_str());
    list->AddText(ImVec2(right - size.x, y), text, s.c_str());
  };
  std::string title = field.title;
  if (!field.unit.empty()) title += " (" + field.unit + ")";
  rightAligned(title, float(width - 12), float(l.title_y));
  if (field.map == ColourMap::Plain) return;  // one colour: nothing to read off
  if (!field.hasLegendBar()) {
    if (field.name == "pattern" || field.name == "uniform-pattern" || field.name == "compare")
      rightAligned(std::to_string(int(field.max)) + " cells", float(width - 12), float(l.title_y) + line + 4);
    else
      rightAligned("ids " + formatValue(field.min) + " to " + formatValue(field.max), float(width - 12), float(l.title_y) + line + 4);
    return;
  }
  // One rectangle per pixel row, each the table entry of its fraction: the bar is exact, not interpolated.
  for (int y = l.bar_y0; y < l.bar_y1; ++y)
    list->AddRectFilled(ImVec2(float(l.bar_x0), float(y)), ImVec2(float(l.bar_x1), float(y + 1)),
                        packColour(mapColour(settings.map, legendFraction(l, y))));
  list->AddRect(ImVec2(float(l.bar_x0) - 1, float(l.bar_y0) - 1), ImVec2(float(l.bar_x1) + 1, float(l.bar_y1) + 1), text);
  const double lo = settings.range_min, hi = settings.range_max;
  for (int k = 0; k <= 4; ++k) {
    const double f = k / 4.0;
    const float y = float(l.bar_y1 - 1) - float(f) * float(l.bar_y1 - 1 - l.bar_y0);
    list->AddLine(ImVec2(float(l.bar_x0) - 5, y), ImVec2(float(l.bar_x0), y), text);
    rightAligned(formatValue(lo + f * (hi - lo)), float(l.text_right), y - 0.5f * line);
  }
  char extent[96];
  std::snprintf(extent, sizeof extent, "min %s  max %s", formatValue(field.min).c_str(), formatValue(field.max).c_str());
  rightAligned(extent, float(width - 12), float(l.bar_y1) + 10);
}

}  // namespace castforge::viewer::detail
