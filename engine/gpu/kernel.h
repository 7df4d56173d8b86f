#pragma once
// @brief A compute pipeline built once from embedded SPIR-V, and the recorder that batches its
// dispatches into one submit.
//
//   #include <cstdint>
//   #include "shaders/exclusive_scan_spv.h"
//   ComputeKernel scan(*context, {.name = "exclusive_scan", .spirv = exclusive_scan_spv,
//                                 .bindings = 2, .push_constant_bytes = 8,
//                                 .specialization = {256, 0}});
//   CommandRecorder rec(*context);
//   rec.dispatchThreads(scan, {{&data.buffer()}, {&sums.buffer()}}, push, n / 4, "scan blocks");
//   auto timings = rec.submitAndWait();  // one submit, one fence; GPU time of each dispatch
//
// Sizes (workgroup size, items per thread, modes) are specialization constants 0, 1, 2, ... in
// the order given; per-dispatch scalars are push constants.

#include <cstddef>
#include <cstdint>
#include <initializer_list>
#include <memory>
#include <span>
#include <string>
#include <vector>

namespace castforge::gpu {

class Context;
class Buffer;

struct KernelDesc {
  std::string name;
  std::span<const uint32_t> spirv;
  uint32_t bindings = 1;                     ///< storage buffers at set 0, bindings 0..n-1
  uint32_t push_constant_bytes = 0;          ///< multiple of 4, at most 128
  std::vector<uint32_t> specialization;      ///< constant_id 0.. (id 0 is local_size_x by convention)
};

class ComputeKernel {
 public:
  ComputeKernel(Context& context, KernelDesc desc);
  ~ComputeKernel();
  ComputeKernel(ComputeKernel&&) noexcept;
  ComputeKernel& operator=(ComputeKernel&&) noexcept;

  const KernelDesc& desc() const;
  /// Threads per workgroup: specialization constant 0 (1 if none is given).
  uint32_t workgroupSize() const;

  struct Impl;
  Impl& impl() const { return *impl_; }

 private:
  std::unique_ptr<Impl> impl_;
};

/// One storage-buffer binding: a whole buffer, or [offset, offset + range) bytes of it.
struct Binding {
  const Buffer* buffer = nullptr;
  std::size_t offset = 0;
  std::size_t range = 0;  ///< 0 = to the end of the buffer
};

struct DispatchTiming {
  std::string label;
  double milliseconds = 0;  ///< GPU timestamp difference; 0 where the queue has no timestamps
};

struct SubmitResult {
  std::vector<DispatchTiming> dispatches;
  double total_gpu_ms = 0;     ///< first timestamp to last
  double wall_ms = 0;          ///< host time from submit to fence signalled
};

/// Records operations into one command buffer. Between consecutive operations it inserts a
/// compute+transfer -> compute+transfer memory barrier, so every operation sees the writes of the
/// ones recorded before it (the right barrier for the dependent chains castforge's kernels form).
/// Dispatch counts above maxComputeWorkGroupCount.x are spread over y; shaders get the flat index
/// through shaders/common.glsl's globalIndex().
class CommandRecorder {
 public:
  explicit CommandRecorder(Context& context);
  ~CommandRecorder();
  CommandRecorder(const CommandRecorder&) = delete;
  CommandRecorder& operator=(const CommandRecorder&) = delete;

  /// Dispatches `groups` workgroups (flattened; spread over x and y as needed).
  void dispatch(const ComputeKernel& kernel, std::initializer_list<Binding> bindings, const void* push,
                std::size_t push_bytes, uint64_t groups, std::string label);
  template <class Push>
  void dispatch(const ComputeKernel& kernel, std::initializer_list<Binding> bindings, const Push& push,
                uint64_t groups, std::string label) {
    dispatch(kernel, bindings, &push, sizeof(Push), groups, std::move(label));
  }
  /// Enough workgroups for `threads` invocations of the kernel's workgroup size.
  template <class Push>
  void dispatchThreads(const ComputeKernel& kernel, std::initializer_list<Binding> bindings, const Push& push,
                       uint64_t threads, std::string label) {
    uint64_t wg = kernel.workgroupSize();
    dispatch(kernel, bindings, &push, sizeof(Push), (threads + wg - 1) / wg, std::move(label));
  }
  /// Sets `bytes` bytes (multiple of 4) from `offset` to the 32-bit `value`; 0 = whole buffer.
  void fill(Buffer& buffer, uint32_t value, std::size_t offset = 0, std::size_t bytes = 0);
  void copy(const Buffer& source, Buffer& destination, std::size_t bytes, std::size_t source_offset = 0,
            std::size_t destination_offset = 0);

  /// Submits everything recorded, waits for the fence, and returns the GPU time of each dispatch.
  /// The recorder is empty afterwards and can be reused.
  SubmitResult submitAndWait();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace castforge::gpu
