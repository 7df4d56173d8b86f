#include "gpu/buffer.h"

#include <algorithm>
#include <cstring>

#include "core/error.h"
#include "gpu/detail/vulkan_context.h"

namespace castforge::gpu {

namespace {
std::string mib(std::size_t bytes) {
  char text[32];
  std::snprintf(text, sizeof text, "%.1f MiB", double(bytes) / (1024.0 * 1024.0));
  return text;
}
// Bounds the staging allocation: large arrays are copied in pieces of this size.
constexpr std::size_t kStagingChunkBytes = std::size_t(64) << 20;
}  // namespace

namespace detail {
void throwRangeError(const std::string& name, std::size_t first, std::size_t count, std::size_t size) {
  throw Error("device array '" + name + "': elements [" + std::to_string(first) + ", " + std::to_string(first + count) +
              ") are outside its " + std::to_string(size) + " elements");
}
}  // namespace detail

Buffer::Buffer(Context& context, std::size_t bytes, std::string name) : impl_(std::make_unique<Impl>()) {
  auto& ctx = context.impl();
  impl_->context = &context;
  impl_->name = std::move(name);
  impl_->bytes = bytes;
  if (bytes == 0) throw Error("device buffer '" + impl_->name + "': size 0");
  if (bytes > ctx.info.max_memory_allocation_size)
    throw Error("device buffer '" + impl_->name + "' of " + mib(bytes) + " exceeds maxMemoryAllocationSize (" +
                mib(ctx.info.max_memory_allocation_size) + ") of " + ctx.info.name);
  try {
    impl_->buffer = vk::raii::Buffer(
        ctx.device, vk::BufferCreateInfo({}, bytes,
                                         vk::BufferUsageFlagBits::eStorageBuffer | vk::BufferUsageFlagBits::eTransferSrc |
                                             vk::BufferUsageFlagBits::eTransferDst));
    auto req = impl_->buffer.getMemoryRequirements();
    uint32_t type = ctx.findMemoryType(req.memoryTypeBits, vk::MemoryPropertyFlagBits::eDeviceLocal, {});
    impl_->memory = vk::raii::DeviceMemory(ctx.device, vk::MemoryAllocateInfo(req.size, type));
    impl_->buffer.bindMemory(*impl_->memory, 0);
    auto flags = ctx.memory_properties.memoryTypes[type].propertyFlags;
    const auto host = vk::MemoryPropertyFlagBits::eHostVisible | vk::MemoryPropertyFlagBits::eHostCoherent;
    // Unified memory (lavapipe, integrated GPUs): map once and copy directly, no staging round trip.
    if ((flags & host) == host && !ctx.options.force_staging) impl_->mapped = impl_->memory.mapMemory(0, VK_WHOLE_SIZE);
  } catch (const vk::SystemError& e) {
    throw Error("device buffer '" + impl_->name + "' of " + mib(bytes) + ": " + e.what());
  }
}

Buffer::~Buffer() = default;
Buffer::Buffer(Buffer&&) noexcept = default;
Buffer& Buffer::operator=(Buffer&&) noexcept = default;
std::size_t Buffer::bytes() const { return impl_->bytes; }
const std::string& Buffer::name() const { return impl_->name; }
Context& Buffer::context() const { return *impl_->context; }

void Buffer::upload(const void* data, std::size_t bytes, std::size_t offset) {
  if (offset > impl_->bytes || bytes > impl_->bytes - offset)
    throw Error("upload to '" + impl_->name + "': " + std::to_string(bytes) + " bytes at offset " + std::to_string(offset) +
                " do not fit its " + std::to_string(impl_->bytes) + " bytes");
  if (impl_->mapped) {
    std::memcpy(static_cast<char*>(impl_->mapped) + offset, data, bytes);
    return;
  }
  auto& ctx = impl_->context->impl();
  std::lock_guard lock(ctx.staging_mutex);
  for (std::size_t done = 0; done < bytes;) {
    std::size_t piece = std::min(kStagingChunkBytes, bytes - done);
    ctx.ensureStaging(piece);
    std::memcpy(ctx.staging_mapped, static_cast<const char*>(data) + done, piece);
    ctx.submitOnce([&](vk::raii::CommandBuffer& cmd) {
      cmd.copyBuffer(*ctx.staging, *impl_->buffer, vk::BufferCopy(0, offset + done, piece));
    });
    done += piece;
  }
}

void Buffer::download(void* data, std::size_t bytes, std::size_t offset) const {
  if (offset > impl_->bytes || bytes > impl_->bytes - offset)
    throw Error("download from '" + impl_->name + "': " + std::to_string(bytes) + " bytes at offset " +
                std::to_string(offset) + " exceed its " + std::to_string(impl_->bytes) + " bytes");
  if (impl_->mapped) {
    std::memcpy(data, static_cast<const char*>(impl_->mapped) + offset, bytes);
    return;
  }
  auto& ctx = impl_->context->impl();
  std::lock_guard lock(ctx.staging_mutex);
  for (std::size_t done = 0; done < bytes;) {
    std::size_t piece = std::min(kStagingChunkBytes, bytes - done);
    ctx.ensureStaging(piece);
    ctx.submitOnce([&](vk::raii::CommandBuffer& cmd) {
      cmd.copyBuffer(*impl_->buffer, *ctx.staging, vk::BufferCopy(offset + done, 0, piece));
    });
    std::memcpy(static_cast<char*>(data) + done, ctx.staging_mapped, piece);
    done += piece;
  }
}

}  // namespace castforge::gpu
