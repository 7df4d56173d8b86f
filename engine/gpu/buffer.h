#pragma once
// @brief Device storage buffers: untyped `Buffer` and typed `DeviceArray<T>`.
//
//   castforge::gpu::DeviceArray<uint32_t> keys(*context, n, "keys");
//   keys.upload(host_keys);            // through staging where device memory is not host-visible
//   std::vector<uint32_t> back = keys.download();
//
// A buffer may be larger than the device's maxStorageBufferRange; binding more than that range at
// once is rejected with an error naming the limit (kernels split such arrays into ranges).

#include <cstddef>
#include <memory>
#include <span>
#include <string>
#include <type_traits>
#include <vector>

namespace castforge::gpu {

class Context;

class Buffer {
 public:
  /// Allocates `bytes` (> 0) of device storage. Throws castforge::Error naming `name` and the limit
  /// when the size exceeds maxMemoryAllocationSize.
  Buffer(Context& context, std::size_t bytes, std::string name);
  ~Buffer();
  Buffer(Buffer&&) noexcept;
  Buffer& operator=(Buffer&&) noexcept;

  std::size_t bytes() const;
  const std::string& name() const;
  Context& context() const;

  void upload(const void* data, std::size_t bytes, std::size_t offset = 0);
  void download(void* data, std::size_t bytes, std::size_t offset = 0) const;

  struct Impl;
  Impl& impl() const { return *impl_; }

 private:
  std::unique_ptr<Impl> impl_;
};

template <class T>
class DeviceArray {
  static_assert(std::is_trivially_copyable_v<T>, "device arrays hold plain GPU-layout types");

 public:
  DeviceArray(Context& context, std::size_t count, std::string name)
      : count_(count), buffer_(context, count ? count * sizeof(T) : sizeof(T), std::move(name)) {}

  std::size_t size() const { return count_; }
  Buffer& buffer() { return buffer_; }
  const Buffer& buffer() const { return buffer_; }

  void upload(std::span<const T> values, std::size_t first = 0) {
    checkRange(first, values.size());
    if (!values.empty()) buffer_.upload(values.data(), values.size_bytes(), first * sizeof(T));
  }
  std::vector<T> download(std::size_t first = 0, std::size_t count = ~std::size_t(0)) const {
    if (count == ~std::size_t(0)) count = count_ - first;
    checkRange(first, count);
    std::vector<T> out(count);
    if (count) buffer_.download(out.data(), count * sizeof(T), first * sizeof(T));
    return out;
  }

 private:
  void checkRange(std::size_t first, std::size_t count) const;
  std::size_t count_;
  Buffer buffer_;
};

namespace detail {
[[noreturn]] void throwRangeError(const std::string& name, std::size_t first, std::size_t count, std::size_t size);
}

template <class T>
void DeviceArray<T>::checkRange(std::size_t first, std::size_t count) const {
  if (first > count_ || count > count_ - first) detail::throwRangeError(buffer_.name(), first, count, count_);
}

}  // namespace castforge::gpu
