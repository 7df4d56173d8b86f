#pragma once
// @brief Per-label sums of float4 values (e.g. area-weighted centroid sums per Voronoi cell).
// Vulkan kernel shaders/segmented_reduce.comp and its native C++ reference.
//
//   castforge::gpu::SegmentedReduction reduce(*context);
//   std::vector<Double4> sums = reduce.run(labels, values, n, cell_count);
//   std::vector<Double4> same = SegmentedReduction::cpu(host_labels, host_values, cell_count);
//
// Deterministic and backend-independent: each value is converted to 64-bit fixed point with a
// common power-of-two scale 2^k, the largest with n * max|v| * 2^k <= 2^62, and summed in integers,
// so the result does not depend on the order of the additions and both backends agree bit for bit.
// Each value is truncated to a multiple of 2^-k, which only affects values far below max|v| (those
// under 2^-15 max|v| at n = 10M); the sum is otherwise exact. Subnormal inputs count as zero. Labels >= segment_count are skipped (e.g. kInvalidIndex for
// "unassigned"). NaN or Inf values are rejected with castforge::Error.
// Arrays beyond maxStorageBufferRange (10M float4 = 160 MB on lavapipe's 128 MiB) are processed in
// ranges bound one at a time.

#include <cstdint>
#include <memory>
#include <span>
#include <vector>

#include "gpu/buffer.h"
#include "gpu/types.h"

namespace castforge::gpu {

class SegmentedReduction {
 public:
  explicit SegmentedReduction(Context& context);
  ~SegmentedReduction();

  /// sums[s] = sum of values[i] over i < count with labels[i] == s, for s < segment_count.
  std::vector<Double4> run(const DeviceArray<uint32_t>& labels, const DeviceArray<Float4>& values, std::size_t count,
                           std::size_t segment_count);

  static std::vector<Double4> cpu(std::span<const uint32_t> labels, std::span<const Float4> values,
                                  std::size_t segment_count);

  /// The fixed-point exponent k used for `count` values of largest magnitude `max_abs`.
  static int fixedPointExponent(std::size_t count, float max_abs);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace castforge::gpu
