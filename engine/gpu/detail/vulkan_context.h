#pragma once
// Internal: the Vulkan-Hpp RAII objects behind Context, Buffer and ComputeKernel. Only .cpp files of
// engine/gpu include this (vulkan_raii.hpp is a heavy header).

#include <functional>
#include <map>
#include <mutex>
#include <vulkan/vulkan_raii.hpp>

#include "gpu/buffer.h"
#include "gpu/context.h"

namespace castforge::gpu {

DeviceInfo describePhysicalDevice(const vk::raii::PhysicalDevice& physical, uint32_t index);

struct Context::Impl {
  ContextOptions options;
  DeviceInfo info;
  vk::raii::Context vk_context;
  vk::raii::Instance instance{nullptr};
  vk::raii::PhysicalDevice physical{nullptr};
  vk::raii::Device device{nullptr};
  vk::raii::Queue queue{nullptr};
  uint32_t queue_family = 0;
  uint32_t timestamp_valid_bits = 0;
  vk::raii::CommandPool command_pool{nullptr};
  vk::raii::PipelineCache pipeline_cache{nullptr};
  vk::PhysicalDeviceMemoryProperties memory_properties;
  std::mutex queue_mutex;  // one submit at a time on the shared queue

  // Reused staging memory: the first write into a fresh mapping is ~50x slower than later ones
  // (page faults, ../shared/VULKAN-NOTES.md), so staging grows but is never freed between copies.
  vk::raii::Buffer staging{nullptr};
  vk::raii::DeviceMemory staging_memory{nullptr};
  void* staging_mapped = nullptr;
  std::size_t staging_bytes = 0;
  std::mutex staging_mutex;

  uint32_t findMemoryType(uint32_t type_bits, vk::MemoryPropertyFlags required, vk::MemoryPropertyFlags preferred) const;
  void ensureStaging(std::size_t bytes);
  /// Records with `record`, submits, waits.
  void submitOnce(const std::function<void(vk::raii::CommandBuffer&)>& record);
};

struct Buffer::Impl {
  Context* context = nullptr;
  std::string name;
  std::size_t bytes = 0;
  vk::raii::Buffer buffer{nullptr};
  vk::raii::DeviceMemory memory{nullptr};
  void* mapped = nullptr;  // non-null when device memory is host-visible and staging is not forced
};

}  // namespace castforge::gpu
