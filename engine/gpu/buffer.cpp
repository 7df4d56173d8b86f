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

namespace {
enum class Direction { ToDevice, ToHost };

// One copy between host memory and a buffer: a memcpy when the buffer is mapped, otherwise through
// the context's staging buffer in pieces of kStagingChunkBytes.
void transfer(Buffer::Impl& buffer, Direction direction, char* host, std::size_t bytes, std::size_t offset) {
  if (offset > buffer.bytes || bytes > buffer.bytes - offset)
    throw Error(std::string(direction == Direction::ToDevice ? "upload to '" : "download from '") + buffer.name + "': " +
                std::to_string(bytes) + " bytes at offset " + std::to_string(offset) + " do not fit its " +
                std::to_string(buffer.bytes) + " bytes");
  if (buffer.mapped) {
    char* device = static_cast<char*>(buffer.mapped) + offset;
    direction == Direction::ToDevice ? std::memcpy(device, host, bytes) : std::memcpy(host, device, bytes);
    return;
  }
  auto& ctx = buffer.context->impl();
  std::lock_guard lock(ctx.staging_mutex);
  for (std::size_t done = 0; done < bytes;) {
    std::size_t piece = std::min(kStagingChunkBytes, bytes - done);
    ctx.ensureStaging(piece);
    if (direction == Direction::ToDevice) std::memcpy(ctx.staging_mapped, host + done, piece);
    ctx.submitOnce([&](vk::raii::CommandBuffer& cmd) {
      if (direction == Direction::ToDevice)
        cmd.copyBuffer(*ctx.staging, *buffer.buffer, vk::BufferCopy(0, offset + done, piece));
      else
        cmd.copyBuffer(*buffer.buffer, *ctx.staging, vk::BufferCopy(offset + done, 0, piece));
    });
    if (direction == Direction::ToHost) std::memcpy(host + done, ctx.staging_mapped, piece);
    done += piece;
  }
}
}  // namespace

void Buffer::upload(const void* data, std::size_t bytes, std::size_t offset) {
  // The source is only read (ToDevice); transfer takes one pointer type for both directions.
  transfer(*impl_, Direction::ToDevice, const_cast<char*>(static_cast<const char*>(data)), bytes, offset);
}

void Buffer::download(void* data, std::size_t bytes, std::size_t offset) const {
  transfer(*impl_, Direction::ToHost, static_cast<char*>(data), bytes, offset);
}

}  // namespace castforge::gpu
