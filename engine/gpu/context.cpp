#include "gpu/context.h"

#include <cstdlib>
#include <cstring>
#include <exception>

#include "core/error.h"
#include "gpu/detail/vulkan_context.h"

namespace castforge::gpu {

Context::Context(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
Context::~Context() = default;
const DeviceInfo& Context::device() const { return impl_->info; }
const ContextOptions& Context::options() const { return impl_->options; }

std::shared_ptr<Context> Context::create(const ContextOptions& options) {
  auto impl = std::make_unique<Impl>();
  impl->options = options;
  std::optional<std::string> spec = options.device;
  if (!spec) {
    if (const char* env = std::getenv("CASTFORGE_DEVICE"); env && *env) spec = std::string(env);
  }
  try {
    vk::ApplicationInfo app("castforge", 1, "castforge", 1, VK_API_VERSION_1_2);
    std::vector<const char*> layers;
    if (options.validation) {
      for (const auto& l : impl->vk_context.enumerateInstanceLayerProperties())
        if (std::strcmp(l.layerName.data(), "VK_LAYER_KHRONOS_validation") == 0) layers.push_back("VK_LAYER_KHRONOS_validation");
    }
    impl->instance = vk::raii::Instance(impl->vk_context, vk::InstanceCreateInfo({}, &app, layers, {}));
    vk::raii::PhysicalDevices physicals(impl->instance);
    std::vector<DeviceInfo> infos;
    for (uint32_t i = 0; i < physicals.size(); ++i) infos.push_back(describePhysicalDevice(physicals[i], i));
    const DeviceInfo& chosen = selectDevice(infos, spec);
    impl->info = chosen;
    impl->physical = std::move(physicals[chosen.index]);

    auto families = impl->physical.getQueueFamilyProperties();
    // A compute-only family is preferred: on discrete GPUs it runs beside graphics work.
    uint32_t family = UINT32_MAX;
    for (uint32_t i = 0; i < families.size(); ++i)
      if ((families[i].queueFlags & vk::QueueFlagBits::eCompute) && !(families[i].queueFlags & vk::QueueFlagBits::eGraphics)) {
        family = i;
        break;
      }
    if (family == UINT32_MAX)
      for (uint32_t i = 0; i < families.size(); ++i)
        if (families[i].queueFlags & vk::QueueFlagBits::eCompute) {
          family = i;
          break;
        }
    CASTFORGE_ASSERT(family != UINT32_MAX, "selectDevice returned a device without a compute queue");
    impl->queue_family = family;
    impl->timestamp_valid_bits = families[family].timestampValidBits;
    impl->info.timestamps = impl->timestamp_valid_bits > 0 && impl->info.timestamp_period_ns > 0;

    float priority = 1.0f;
    vk::DeviceQueueCreateInfo queue_info({}, family, 1, &priority);
    vk::PhysicalDeviceFeatures features;
    features.shaderInt64 = VK_TRUE;
    features.shaderFloat64 = chosen.shader_float64 ? VK_TRUE : VK_FALSE;
    vk::PhysicalDeviceShaderAtomicFloatFeaturesEXT atomic_float;
    atomic_float.shaderBufferFloat32AtomicAdd = VK_TRUE;
    std::vector<const char*> extensions;
    vk::DeviceCreateInfo device_info({}, queue_info, {}, {}, &features);
    if (chosen.atomic_float32_add) {
      extensions.push_back(VK_EXT_SHADER_ATOMIC_FLOAT_EXTENSION_NAME);
      device_info.setPNext(&atomic_float);
    }
    device_info.setPEnabledExtensionNames(extensions);
    impl->device = vk::raii::Device(impl->physical, device_info);
    impl->queue = vk::raii::Queue(impl->device, family, 0);
    impl->command_pool = vk::raii::CommandPool(
        impl->device, vk::CommandPoolCreateInfo(vk::CommandPoolCreateFlagBits::eResetCommandBuffer, family));
    impl->pipeline_cache = vk::raii::PipelineCache(impl->device, vk::PipelineCacheCreateInfo());
    impl->memory_properties = impl->physical.getMemoryProperties();
  } catch (const vk::SystemError& e) {
    throw Error(std::string("Vulkan initialisation failed: ") + e.what());
  }
  return std::shared_ptr<Context>(new Context(std::move(impl)));
}

uint32_t Context::Impl::findMemoryType(uint32_t type_bits, vk::MemoryPropertyFlags required,
                                       vk::MemoryPropertyFlags preferred) const {
  for (auto flags : {required | preferred, required})
    for (uint32_t i = 0; i < memory_properties.memoryTypeCount; ++i)
      if ((type_bits & (1u << i)) && (memory_properties.memoryTypes[i].propertyFlags & flags) == flags) return i;
  throw Error("Vulkan device " + info.name + ": no memory type with the required properties " + vk::to_string(required));
}

void Context::Impl::ensureStaging(std::size_t bytes) {
  if (bytes <= staging_bytes) return;
  std::size_t size = std::max<std::size_t>(bytes, std::size_t(1) << 20);
  staging_mapped = nullptr;
  staging = vk::raii::Buffer(nullptr);  // the buffer goes before the memory it is bound to
  staging_memory = vk::raii::DeviceMemory(nullptr);
  staging = vk::raii::Buffer(device, vk::BufferCreateInfo({}, size,
                                                           vk::BufferUsageFlagBits::eTransferSrc |
                                                               vk::BufferUsageFlagBits::eTransferDst));
  auto req = staging.getMemoryRequirements();
  uint32_t type = findMemoryType(req.memoryTypeBits,
                                 vk::MemoryPropertyFlagBits::eHostVisible | vk::MemoryPropertyFlagBits::eHostCoherent,
                                 vk::MemoryPropertyFlagBits::eHostCached);
  staging_memory = vk::raii::DeviceMemory(device, vk::MemoryAllocateInfo(req.size, type));
  staging.bindMemory(*staging_memory, 0);
  staging_mapped = staging_memory.mapMemory(0, VK_WHOLE_SIZE);
  staging_bytes = size;
}

void Context::Impl::submitOnce(const std::function<void(vk::raii::CommandBuffer&)>& record) {
  vk::raii::CommandBuffers buffers(device, vk::CommandBufferAllocateInfo(*command_pool, vk::CommandBufferLevel::ePrimary, 1));
  vk::raii::CommandBuffer& cmd = buffers[0];
  cmd.begin(vk::CommandBufferBeginInfo(vk::CommandBufferUsageFlagBits::eOneTimeSubmit));
  record(cmd);
  cmd.end();
  vk::raii::Fence fence(device, vk::FenceCreateInfo());
  vk::CommandBuffer raw = *cmd;
  {
    std::lock_guard lock(queue_mutex);
    queue.submit(vk::SubmitInfo({}, {}, raw), *fence);
  }
  if (device.waitForFences(*fence, VK_TRUE, UINT64_MAX) != vk::Result::eSuccess)
    throw Error("Vulkan: waiting for a transfer failed");
}

std::shared_ptr<Context> sharedContext(std::string* why) {
  static std::mutex mutex;
  static std::shared_ptr<Context> context;
  static std::string failure;
  static std::exception_ptr bad_selection;
  static bool tried = false;
  std::lock_guard lock(mutex);
  if (!tried) {
    tried = true;
    try {
      context = Context::create();
    } catch (const InputError&) {
      // CASTFORGE_DEVICE names no usable device: the user's setting is wrong, which "no Vulkan
      // device is available" would hide (lavapipe may well be there). Refused on every call.
      bad_selection = std::current_exception();
    } catch (const std::exception& e) {
      failure = e.what();
    }
  }
  if (bad_selection) std::rethrow_exception(bad_selection);
  if (why) *why = failure;
  return context;
}

}  // namespace castforge::gpu
