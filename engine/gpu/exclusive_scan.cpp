#include "gpu/exclusive_scan.h"

#include <tbb/parallel_scan.h>

#include <cstdint>

#include "core/error.h"
#include "gpu/context.h"
#include "gpu/kernel.h"
#include "shaders/exclusive_scan_spv.h"

namespace castforge::gpu {

struct ExclusiveScan::Impl {
  Context* context;
  ComputeKernel scan_blocks;
  ComputeKernel add_offsets;
  // Block sums of each recursion level, kept between calls so repeated scans allocate nothing.
  std::vector<std::unique_ptr<DeviceArray<uint32_t>>> levels;
  std::pair<const DeviceArray<uint32_t>*, std::size_t> total{nullptr, 0};

  static KernelDesc desc(uint32_t mode) {
    return KernelDesc{.name = mode == 0 ? "exclusive_scan/blocks" : "exclusive_scan/add",
                      .spirv = exclusive_scan_spv,
                      .bindings = 2,
                      .push_constant_bytes = 4,
                      .specialization = {kWorkgroupSize, kItemsPerThread, mode}};
  }
  explicit Impl(Context& c) : context(&c), scan_blocks(c, desc(0)), add_offsets(c, desc(1)) {}

  DeviceArray<uint32_t>& level(std::size_t depth, std::size_t count) {
    if (levels.size() <= depth) levels.resize(depth + 1);
    if (!levels[depth] || levels[depth]->size() < count)
      levels[depth] = std::make_unique<DeviceArray<uint32_t>>(*context, count, "exclusive_scan/block_sums");
    return *levels[depth];
  }
};

ExclusiveScan::ExclusiveScan(Context& context) : impl_(std::make_unique<Impl>(context)) {}
ExclusiveScan::~ExclusiveScan() = default;

std::pair<const DeviceArray<uint32_t>*, std::size_t> ExclusiveScan::totalLocation() const { return impl_->total; }

void ExclusiveScan::record(CommandRecorder& recorder, DeviceArray<uint32_t>& data, std::size_t count) {
  const auto& info = impl_->context->device();
  if (count > data.size()) throw Error("exclusive scan: count " + std::to_string(count) + " exceeds the array's size");
  if (count * sizeof(uint32_t) > info.max_storage_buffer_range)
    throw Error("exclusive scan of " + std::to_string(count) + " elements exceeds this device's maxStorageBufferRange (" +
                std::to_string(info.max_storage_buffer_range) + " bytes)");
  // Downsweep order: scan each level's blocks, recurse on the block sums, then add them back.
  std::vector<std::pair<DeviceArray<uint32_t>*, std::size_t>> chain{{&data, count}};
  for (std::size_t depth = 0;; ++depth) {
    auto [array, n] = chain.back();
    std::size_t blocks = (n + kBlock - 1) / kBlock;
    DeviceArray<uint32_t>& sums = impl_->level(depth, std::max<std::size_t>(blocks, 1));
    uint32_t push = uint32_t(n);
    recorder.dispatch(impl_->scan_blocks, {{&array->buffer()}, {&sums.buffer()}}, push, blocks, "exclusive_scan/blocks");
    if (blocks <= 1) {
      impl_->total = {&sums, 0};
      break;
    }
    chain.push_back({&sums, blocks});
  }
  for (std::size_t depth = chain.size() - 1; depth-- > 0;) {
    auto [array, n] = chain[depth];
    auto* sums = chain[depth + 1].first;
    std::size_t blocks = (n + kBlock - 1) / kBlock;
    uint32_t push = uint32_t(n);
    recorder.dispatch(impl_->add_offsets, {{&array->buffer()}, {&sums->buffer()}}, push, blocks, "exclusive_scan/add");
  }
}

uint32_t ExclusiveScan::run(DeviceArray<uint32_t>& data, std::size_t count) {
  if (count == 0) return 0;
  CommandRecorder recorder(*impl_->context);
  record(recorder, data, count);
  recorder.submitAndWait();
  auto [array, index] = impl_->total;
  return array->download(index, 1)[0];
}

uint32_t ExclusiveScan::cpu(std::span<const uint32_t> in, std::span<uint32_t> out) {
  CASTFORGE_ASSERT(out.size() >= in.size(), "exclusive scan: output smaller than input");
  const std::size_t n = in.size();
  return tbb::parallel_scan(
      tbb::blocked_range<std::size_t>(0, n, 1 << 14), uint32_t(0),
      [&](const tbb::blocked_range<std::size_t>& r, uint32_t running, bool is_final) {
        for (std::size_t i = r.begin(); i < r.end(); ++i) {
          uint32_t v = in[i];
          if (is_final) out[i] = running;
          running += v;
        }
        return running;
      },
      [](uint32_t a, uint32_t b) { return a + b; });
}

}  // namespace castforge::gpu
