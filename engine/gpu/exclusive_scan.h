#pragma once
// @brief Exclusive prefix sum of uint32 values (wrapping arithmetic), Vulkan kernel
// shaders/exclusive_scan.comp and its native C++ reference.
//
//   castforge::gpu::ExclusiveScan scan(*context);
//   uint32_t total = scan.run(counts, n);          // counts[i] <- sum of counts[0..i), on the GPU
//   uint32_t same = ExclusiveScan::cpu(in, out);   // native reference, parallel with TBB
//
// Results are integers: both backends agree bit for bit.

#include <cstdint>
#include <memory>
#include <span>
#include <vector>

#include "gpu/buffer.h"

namespace castforge::gpu {

class CommandRecorder;

class ExclusiveScan {
 public:
  explicit ExclusiveScan(Context& context);
  ~ExclusiveScan();

  /// Scans the first `count` elements of `data` in place and returns their total.
  /// Throws castforge::Error when `count` elements exceed maxStorageBufferRange.
  uint32_t run(DeviceArray<uint32_t>& data, std::size_t count);
  /// Records the scan into `recorder` (no submit). The total is left in `totalLocation()` after submit.
  void record(CommandRecorder& recorder, DeviceArray<uint32_t>& data, std::size_t count);
  /// The device array and element that hold the total of the last recorded scan.
  std::pair<const DeviceArray<uint32_t>*, std::size_t> totalLocation() const;

  /// Native reference: out[i] = in[0] + ... + in[i-1]; returns the total. `out` may alias `in`.
  static uint32_t cpu(std::span<const uint32_t> in, std::span<uint32_t> out);

  static constexpr uint32_t kWorkgroupSize = 256;
  static constexpr uint32_t kItemsPerThread = 4;
  static constexpr uint32_t kBlock = kWorkgroupSize * kItemsPerThread;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace castforge::gpu
