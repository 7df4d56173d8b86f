#include "gpu/device.h"

#include <algorithm>
#include <cctype>
#include <sstream>

#include "core/error.h"
#include "gpu/detail/vulkan_context.h"

namespace castforge::gpu {

const char* deviceTypeName(DeviceType type) {
  switch (type) {
    case DeviceType::Discrete: return "discrete-gpu";
    case DeviceType::Integrated: return "integrated-gpu";
    case DeviceType::Virtual: return "virtual-gpu";
    case DeviceType::Cpu: return "cpu";
    case DeviceType::Other: return "other";
  }
  return "other";
}

namespace {

DeviceType toDeviceType(vk::PhysicalDeviceType t) {
  switch (t) {
    case vk::PhysicalDeviceType::eDiscreteGpu: return DeviceType::Discrete;
    case vk::PhysicalDeviceType::eIntegratedGpu: return DeviceType::Integrated;
    case vk::PhysicalDeviceType::eVirtualGpu: return DeviceType::Virtual;
    case vk::PhysicalDeviceType::eCpu: return DeviceType::Cpu;
    default: return DeviceType::Other;
  }
}

std::string versionString(uint32_t v) {
  return std::to_string(VK_API_VERSION_MAJOR(v)) + "." + std::to_string(VK_API_VERSION_MINOR(v)) + "." +
         std::to_string(VK_API_VERSION_PATCH(v));
}

bool hasExtension(const vk::raii::PhysicalDevice& pd, const char* name) {
  for (const auto& e : pd.enumerateDeviceExtensionProperties())
    if (std::string_view(e.extensionName.data()) == name) return true;
  return false;
}

std::string lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return char(std::tolower(c)); });
  return s;
}

}  // namespace

DeviceInfo describePhysicalDevice(const vk::raii::PhysicalDevice& pd, uint32_t index) {
  DeviceInfo info;
  info.index = index;
  auto props = pd.getProperties2<vk::PhysicalDeviceProperties2, vk::PhysicalDeviceSubgroupProperties,
                                 vk::PhysicalDeviceDriverProperties, vk::PhysicalDeviceMaintenance3Properties>();
  const auto& p = props.get<vk::PhysicalDeviceProperties2>().properties;
  info.name = p.deviceName.data();
  info.type = toDeviceType(p.deviceType);
  info.api_version = versionString(p.apiVersion);
  info.driver_name = props.get<vk::PhysicalDeviceDriverProperties>().driverName.data();
  info.driver_info = props.get<vk::PhysicalDeviceDriverProperties>().driverInfo.data();
  info.subgroup_size = props.get<vk::PhysicalDeviceSubgroupProperties>().subgroupSize;
  info.max_memory_allocation_size = props.get<vk::PhysicalDeviceMaintenance3Properties>().maxMemoryAllocationSize;
  info.max_storage_buffer_range = p.limits.maxStorageBufferRange;
  info.min_storage_buffer_offset_alignment = p.limits.minStorageBufferOffsetAlignment;
  for (int i = 0; i < 3; ++i) {
    info.max_compute_work_group_size[i] = p.limits.maxComputeWorkGroupSize[i];
    info.max_compute_work_group_count[i] = p.limits.maxComputeWorkGroupCount[i];
  }
  info.max_compute_work_group_invocations = p.limits.maxComputeWorkGroupInvocations;
  info.max_compute_shared_memory_bytes = p.limits.maxComputeSharedMemorySize;
  info.timestamp_period_ns = p.limits.timestampPeriod;

  const auto features = pd.getFeatures();
  info.shader_float64 = features.shaderFloat64;
  info.shader_int64 = features.shaderInt64;
  if (hasExtension(pd, VK_EXT_SHADER_ATOMIC_FLOAT_EXTENSION_NAME)) {
    auto f = pd.getFeatures2<vk::PhysicalDeviceFeatures2, vk::PhysicalDeviceShaderAtomicFloatFeaturesEXT>();
    info.atomic_float32_add = f.get<vk::PhysicalDeviceShaderAtomicFloatFeaturesEXT>().shaderBufferFloat32AtomicAdd;
  }

  bool compute_queue = false;
  for (const auto& q : pd.getQueueFamilyProperties()) {
    if (q.queueFlags & vk::QueueFlagBits::eCompute) {
      compute_queue = true;
      info.timestamps = q.timestampValidBits > 0 && p.limits.timestampPeriod > 0;
      break;
    }
  }
  std::ostringstream why;
  if (!compute_queue) why << "no compute queue; ";
  if (p.apiVersion < VK_API_VERSION_1_2) why << "Vulkan " << info.api_version << " < 1.2; ";
  if (!info.shader_int64) why << "no shaderInt64 (the segmented reduction needs 64-bit integers); ";
  info.unusable_reason = why.str();
  if (!info.unusable_reason.empty()) info.unusable_reason.resize(info.unusable_reason.size() - 2);
  info.usable = info.unusable_reason.empty();
  return info;
}

std::vector<DeviceInfo> enumerateDevices() {
  std::vector<DeviceInfo> result;
  try {
    vk::raii::Context context;
    vk::ApplicationInfo app("castforge", 1, "castforge", 1, VK_API_VERSION_1_2);
    vk::raii::Instance instance(context, vk::InstanceCreateInfo({}, &app));
    vk::raii::PhysicalDevices devices(instance);
    for (uint32_t i = 0; i < devices.size(); ++i) result.push_back(describePhysicalDevice(devices[i], i));
  } catch (const vk::IncompatibleDriverError&) {
    return {};  // a loader without any driver: no device, not an error
  } catch (const vk::SystemError& e) {
    throw Error(std::string("Vulkan: cannot create an instance: ") + e.what());
  } catch (const std::runtime_error& e) {
    throw Error(std::string("Vulkan loader not found (install libvulkan1 and mesa-vulkan-drivers): ") + e.what());
  }
  return result;
}

const DeviceInfo& selectDevice(const std::vector<DeviceInfo>& devices, const std::optional<std::string>& override_spec) {
  auto listing = [&] {
    std::ostringstream s;
    for (const auto& d : devices)
      s << " [" << d.index << "] " << d.name << " (" << deviceTypeName(d.type) << (d.usable ? "" : ", unusable: " + d.unusable_reason) << ")";
    return s.str();
  };
  if (devices.empty())
    throw Error("no Vulkan device found; install Mesa's CPU driver lavapipe (apt-get install mesa-vulkan-drivers)");
  if (override_spec && !override_spec->empty()) {
    const std::string& spec = *override_spec;
    const DeviceInfo* chosen = nullptr;
    if (std::all_of(spec.begin(), spec.end(), [](unsigned char c) { return std::isdigit(c); })) {
      unsigned long index = std::stoul(spec);
      if (index >= devices.size())
        throw InputError("CASTFORGE_DEVICE=" + spec + ": no device with that index; devices:" + listing());
      chosen = &devices[index];
    } else {
      for (const auto& d : devices)
        if (lower(d.name).find(lower(spec)) != std::string::npos) {
          chosen = &d;
          break;
        }
      if (!chosen) throw InputError("CASTFORGE_DEVICE=" + spec + ": no device name contains it; devices:" + listing());
    }
    if (!chosen->usable)
      throw InputError("CASTFORGE_DEVICE=" + spec + ": device " + chosen->name + " is unusable: " + chosen->unusable_reason);
    return *chosen;
  }
  for (DeviceType preferred : {DeviceType::Discrete, DeviceType::Integrated, DeviceType::Virtual, DeviceType::Other,
                               DeviceType::Cpu})
    for (const auto& d : devices)
      if (d.usable && d.type == preferred) return d;
  throw Error("no usable Vulkan device; devices:" + listing());
}

}  // namespace castforge::gpu
