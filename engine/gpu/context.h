#pragma once
// @brief A Vulkan device, its compute queue and what every kernel shares (staging memory,
// pipeline cache). Create one per process and pass it to kernels.
//
//   auto context = castforge::gpu::Context::create();          // honours CASTFORGE_DEVICE
//   std::printf("%s\n", context->device().name.c_str());

#include <memory>
#include <optional>
#include <string>

#include "gpu/device.h"

namespace castforge::gpu {

struct ContextOptions {
  /// Index or name substring; empty means CASTFORGE_DEVICE, then automatic selection.
  std::optional<std::string> device;
  /// Always copy through a staging buffer, even when device memory is host-visible (as on lavapipe);
  /// used by tests to exercise the path discrete GPUs take.
  bool force_staging = false;
  /// Enable VK_LAYER_KHRONOS_validation when it is installed.
  bool validation = false;
};

class Context {
 public:
  /// Throws castforge::Error when no usable Vulkan device exists (the message says how to install lavapipe).
  static std::shared_ptr<Context> create(const ContextOptions& options = {});
  ~Context();
  Context(const Context&) = delete;
  Context& operator=(const Context&) = delete;

  const DeviceInfo& device() const;
  const ContextOptions& options() const;

  struct Impl;
  Impl& impl() { return *impl_; }
  const Impl& impl() const { return *impl_; }

 private:
  explicit Context(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

/// A process-wide context created on first use (tests and the CLI share it); null when no device.
/// The reason is kept in `*why` when given.
std::shared_ptr<Context> sharedContext(std::string* why = nullptr);

}  // namespace castforge::gpu
