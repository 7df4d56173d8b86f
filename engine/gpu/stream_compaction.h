#pragma once
// @brief Stable stream compaction: the indices (or values) of the flagged elements, in order.
// Vulkan kernel shaders/stream_compact.comp (mark, exclusive scan, scatter) and the native reference.
//
//   castforge::gpu::StreamCompaction compact(*context);
//   uint32_t kept = compact.run(flags, n, out);            // out[0..kept) = i with flags[i] != 0
//   std::vector<uint32_t> same = StreamCompaction::cpu(host_flags);
//
// Results are integers: both backends agree bit for bit.

#include <cstdint>
#include <memory>
#include <span>
#include <vector>

#include "gpu/buffer.h"

namespace castforge::gpu {

class StreamCompaction {
 public:
  explicit StreamCompaction(Context& context);
  ~StreamCompaction();

  /// Writes, in increasing i, `values[i]` (or i itself when `values` is null) for each i < count with
  /// flags[i] != 0 into `out`, which must hold `count` elements; returns how many were written.
  uint32_t run(const DeviceArray<uint32_t>& flags, std::size_t count, DeviceArray<uint32_t>& out,
               const DeviceArray<uint32_t>* values = nullptr);

  /// Native reference with the same contract (`values` empty = indices).
  static std::vector<uint32_t> cpu(std::span<const uint32_t> flags, std::span<const uint32_t> values = {});

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace castforge::gpu
