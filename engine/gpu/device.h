#pragma once
// @brief What castforge knows about a Vulkan device, and how it picks one.
//
//   for (const auto& d : castforge::gpu::enumerateDevices()) std::puts(d.name.c_str());
//   // CASTFORGE_DEVICE=<index|name substring> overrides the automatic choice.

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace castforge::gpu {

enum class DeviceType { Discrete, Integrated, Virtual, Cpu, Other };
const char* deviceTypeName(DeviceType type);

struct DeviceInfo {
  uint32_t index = 0;                 ///< position in vkEnumeratePhysicalDevices
  std::string name;                   ///< e.g. "llvmpipe (LLVM 15.0.6, 256 bits)"
  DeviceType type = DeviceType::Other;
  std::string driver_name;            ///< e.g. "llvmpipe"
  std::string driver_info;            ///< e.g. "Mesa 22.3.6 (LLVM 15.0.6)"
  std::string api_version;            ///< "1.3.230"
  uint64_t max_storage_buffer_range = 0;     ///< bytes one storage-buffer binding may span
  uint64_t max_memory_allocation_size = 0;   ///< bytes
  uint64_t min_storage_buffer_offset_alignment = 0;
  std::array<uint32_t, 3> max_compute_work_group_size{};
  std::array<uint32_t, 3> max_compute_work_group_count{};
  uint32_t max_compute_work_group_invocations = 0;
  uint32_t max_compute_shared_memory_bytes = 0;
  uint32_t subgroup_size = 0;
  bool shader_float64 = false;
  bool shader_int64 = false;
  bool atomic_float32_add = false;    ///< VK_EXT_shader_atomic_float shaderBufferFloat32AtomicAdd
  bool timestamps = false;            ///< compute queue supports timestamp queries
  double timestamp_period_ns = 0;
  bool usable = false;                ///< has a compute queue and the features castforge requires
  std::string unusable_reason;        ///< why not, when !usable

  bool isCpuDriver() const { return type == DeviceType::Cpu; }
};

/// Every physical device the Vulkan loader reports. Throws castforge::Error if Vulkan itself
/// cannot be initialized (no loader); returns an empty list when no driver is installed.
std::vector<DeviceInfo> enumerateDevices();

/// Picks a device: `override_spec` (an index, or a case-insensitive substring of the name) wins;
/// otherwise the first usable discrete GPU, then integrated, virtual, other, and a CPU driver last.
/// Throws castforge::Error naming the devices seen and why each was rejected.
const DeviceInfo& selectDevice(const std::vector<DeviceInfo>& devices, const std::optional<std::string>& override_spec);

}  // namespace castforge::gpu
