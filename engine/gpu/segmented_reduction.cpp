#include "gpu/segmented_reduction.h"

#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>

#include <bit>
#include <cmath>
#include <cstdint>
#include <cstring>

#include "core/error.h"
#include "gpu/context.h"
#include "gpu/kernel.h"
#include "shaders/segmented_reduce_spv.h"

namespace castforge::gpu {

namespace {

constexpr uint32_t kWorkgroupSize = 128;
constexpr uint32_t kFloatExponentBits = 0x7F800000u;
constexpr uint32_t kSmallestNormalBits = 0x00800000u;

struct Push {
  uint32_t count;
  uint32_t segment_count;
  float scale;
};

KernelDesc desc(uint32_t mode) {
  return KernelDesc{.name = mode == 0 ? "segmented_reduce/range" : "segmented_reduce/accumulate",
                    .spirv = segmented_reduce_spv,
                    .bindings = 3,
                    .push_constant_bytes = sizeof(Push),
                    .specialization = {kWorkgroupSize, mode}};
}

uint32_t magnitudeBits(float x) {
  uint32_t bits = std::bit_cast<uint32_t>(std::fabs(x));
  return bits < kSmallestNormalBits ? 0u : bits;
}

void requireFinite(uint32_t max_bits) {
  if (max_bits >= kFloatExponentBits) throw Error("segmented reduction: the values contain NaN or Inf");
}

// The conversion both backends use; x * scale is exact because scale is a power of two.
inline uint64_t toFixed(float x, float scale) {
  if (std::fabs(x) < std::bit_cast<float>(kSmallestNormalBits)) return 0;
  return uint64_t(int64_t(x * scale));
}

Double4 fromFixed(const uint64_t* q, int k) {
  auto f = [&](uint64_t v) { return std::ldexp(double(int64_t(v)), -k); };
  return {f(q[0]), f(q[1]), f(q[2]), f(q[3])};
}

}  // namespace

int SegmentedReduction::fixedPointExponent(std::size_t count, float max_abs) {
  if (!(max_abs > 0) || count == 0) return 0;
  int e = 0;
  std::frexp(max_abs, &e);  // max_abs < 2^e
  int c = 0;
  while ((std::size_t(1) << c) < count) ++c;  // count <= 2^c
  return std::clamp(62 - c - e, -126, 127);
}

struct SegmentedReduction::Impl {
  Context* context;
  ComputeKernel range, accumulate;
  std::unique_ptr<DeviceArray<uint32_t>> sums;  // kept between calls
  DeviceArray<uint32_t> max_bits;
  explicit Impl(Context& c) : context(&c), range(c, desc(0)), accumulate(c, desc(1)), max_bits(c, 1, "segmented_reduce/max") {}
};

SegmentedReduction::SegmentedReduction(Context& context) : impl_(std::make_unique<Impl>(context)) {}
SegmentedReduction::~SegmentedReduction() = default;

std::vector<Double4> SegmentedReduction::run(const DeviceArray<uint32_t>& labels, const DeviceArray<Float4>& values,
                                             std::size_t count, std::size_t segment_count) {
  auto& impl = *impl_;
  const auto& info = impl.context->device();
  if (count > labels.size() || count > values.size())
    throw Error("segmented reduction: count " + std::to_string(count) + " exceeds the labels or values array");
  if (segment_count == 0) return {};
  const std::size_t sum_bytes = segment_count * 8 * sizeof(uint32_t);
  if (sum_bytes > info.max_storage_buffer_range)
    throw Error("segmented reduction: " + std::to_string(segment_count) + " segments need " + std::to_string(sum_bytes) +
                " bytes of sums, more than this device's maxStorageBufferRange (" +
                std::to_string(info.max_storage_buffer_range) + " bytes)");
  if (count > UINT32_MAX) throw Error("segmented reduction: more than 2^32 values");
  if (!impl.sums || impl.sums->size() < segment_count * 8)
    impl.sums = std::make_unique<DeviceArray<uint32_t>>(*impl.context, segment_count * 8, "segmented_reduce/sums");

  // Bind at most maxStorageBufferRange of values at a time; ranges start at multiples of 1024
  // elements so every offset meets minStorageBufferOffsetAlignment.
  std::size_t range_elements = (info.max_storage_buffer_range / sizeof(Float4)) / 1024 * 1024;
  auto forEachRange = [&](auto&& body) {
    for (std::size_t start = 0; start < count; start += range_elements) body(start, std::min(range_elements, count - start));
  };

  uint32_t max_bits = 0;
  if (count > 0) {
    CommandRecorder recorder(*impl.context);
    recorder.fill(impl.max_bits.buffer(), 0);
    forEachRange([&](std::size_t start, std::size_t n) {
      Push push{uint32_t(n), uint32_t(segment_count), 1.0f};
      recorder.dispatchThreads(impl.range,
                               {{&labels.buffer(), start * 4, n * 4}, {&values.buffer(), start * 16, n * 16}, {&impl.max_bits.buffer()}},
                               push, n, "segmented_reduce/range");
    });
    recorder.submitAndWait();
    max_bits = impl.max_bits.download()[0];
    requireFinite(max_bits);
  }
  const int k = fixedPointExponent(count, std::bit_cast<float>(max_bits));
  const float scale = std::ldexp(1.0f, k);

  CommandRecorder recorder(*impl.context);
  recorder.fill(impl.sums->buffer(), 0, 0, sum_bytes);
  forEachRange([&](std::size_t start, std::size_t n) {
    Push push{uint32_t(n), uint32_t(segment_count), scale};
    recorder.dispatchThreads(impl.accumulate,
                             {{&labels.buffer(), start * 4, n * 4}, {&values.buffer(), start * 16, n * 16}, {&impl.sums->buffer(), 0, sum_bytes}},
                             push, n, "segmented_reduce/accumulate");
  });
  recorder.submitAndWait();
  std::vector<uint32_t> words = impl.sums->download(0, segment_count * 8);
  std::vector<Double4> result(segment_count);
  for (std::size_t s = 0; s < segment_count; ++s) {
    uint64_t q[4];
    for (int c = 0; c < 4; ++c) q[c] = uint64_t(words[s * 8 + c * 2]) | (uint64_t(words[s * 8 + c * 2 + 1]) << 32);
    result[s] = fromFixed(q, k);
  }
  return result;
}

std::vector<Double4> SegmentedReduction::cpu(std::span<const uint32_t> labels, std::span<const Float4> values,
                                             std::size_t segment_count) {
  if (labels.size() != values.size()) throw Error("segmented reduction: labels and values differ in size");
  const std::size_t n = values.size();
  using Range = tbb::blocked_range<std::size_t>;
  uint32_t max_bits = tbb::parallel_reduce(
      Range(0, n, 1 << 14), 0u,
      [&](const Range& r, uint32_t m) {
        for (std::size_t i = r.begin(); i < r.end(); ++i) {
          const Float4& v = values[i];
          m = std::max({m, magnitudeBits(v.x), magnitudeBits(v.y), magnitudeBits(v.z), magnitudeBits(v.w)});
        }
        return m;
      },
      [](uint32_t a, uint32_t b) { return std::max(a, b); });
  requireFinite(max_bits);
  const int k = fixedPointExponent(n, std::bit_cast<float>(max_bits));
  const float scale = std::ldexp(1.0f, k);

  // Unsigned 64-bit sums wrap like the GPU's carry-chained 32-bit words; integer addition commutes,
  // so the per-thread partial sums combine to the same bits in any order.
  tbb::enumerable_thread_specific<std::vector<uint64_t>> partial([&] { return std::vector<uint64_t>(segment_count * 4, 0); });
  tbb::parallel_for(Range(0, n, 1 << 14), [&](const Range& r) {
    auto& acc = partial.local();
    for (std::size_t i = r.begin(); i < r.end(); ++i) {
      uint32_t s = labels[i];
      if (s >= segment_count) continue;
      const Float4& v = values[i];
      acc[s * 4 + 0] += toFixed(v.x, scale);
      acc[s * 4 + 1] += toFixed(v.y, scale);
      acc[s * 4 + 2] += toFixed(v.z, scale);
      acc[s * 4 + 3] += toFixed(v.w, scale);
    }
  });
  std::vector<uint64_t> total(segment_count * 4, 0);
  for (const auto& acc : partial)
    for (std::size_t j = 0; j < total.size(); ++j) total[j] += acc[j];
  std::vector<Double4> result(segment_count);
  for (std::size_t s = 0; s < segment_count; ++s) result[s] = fromFixed(&total[s * 4], k);
  return result;
}

}  // namespace castforge::gpu
