#include "gpu/stream_compaction.h"

#include <tbb/parallel_for.h>

#include <cstdint>

#include "core/error.h"
#include "gpu/context.h"
#include "gpu/exclusive_scan.h"
#include "gpu/kernel.h"
#include "shaders/stream_compact_spv.h"

namespace castforge::gpu {

namespace {
constexpr uint32_t kWorkgroupSize = 128;
KernelDesc desc(uint32_t mode, uint32_t has_values) {
  return KernelDesc{.name = mode == 0 ? "stream_compact/mark" : "stream_compact/scatter",
                    .spirv = stream_compact_spv,
                    .bindings = 4,
                    .push_constant_bytes = 4,
                    .specialization = {kWorkgroupSize, mode, has_values}};
}
}  // namespace

struct StreamCompaction::Impl {
  Context* context;
  ComputeKernel mark, scatter_indices, scatter_values;
  ExclusiveScan scan;
  std::unique_ptr<DeviceArray<uint32_t>> positions;  // kept between calls
  explicit Impl(Context& c)
      : context(&c), mark(c, desc(0, 0)), scatter_indices(c, desc(1, 0)), scatter_values(c, desc(1, 1)), scan(c) {}
};

StreamCompaction::StreamCompaction(Context& context) : impl_(std::make_unique<Impl>(context)) {}
StreamCompaction::~StreamCompaction() = default;

uint32_t StreamCompaction::run(const DeviceArray<uint32_t>& flags, std::size_t count, DeviceArray<uint32_t>& out,
                               const DeviceArray<uint32_t>* values) {
  if (count == 0) return 0;
  if (count > flags.size() || count > out.size() || (values && count > values->size()))
    throw Error("stream compaction: count " + std::to_string(count) + " exceeds an input or output array");
  auto& impl = *impl_;
  if (!impl.positions || impl.positions->size() < count)
    impl.positions = std::make_unique<DeviceArray<uint32_t>>(*impl.context, count, "stream_compact/positions");
  const Buffer& value_buffer = values ? values->buffer() : flags.buffer();  // unused binding when null
  uint32_t push = uint32_t(count);
  CommandRecorder recorder(*impl.context);
  recorder.dispatchThreads(impl.mark, {{&flags.buffer()}, {&impl.positions->buffer()}, {&value_buffer}, {&out.buffer()}},
                           push, count, "stream_compact/mark");
  impl.scan.record(recorder, *impl.positions, count);
  recorder.dispatchThreads(values ? impl.scatter_values : impl.scatter_indices,
                           {{&flags.buffer()}, {&impl.positions->buffer()}, {&value_buffer}, {&out.buffer()}}, push, count,
                           "stream_compact/scatter");
  recorder.submitAndWait();
  auto [array, index] = impl.scan.totalLocation();
  return array->download(index, 1)[0];
}

std::vector<uint32_t> StreamCompaction::cpu(std::span<const uint32_t> flags, std::span<const uint32_t> values) {
  const std::size_t n = flags.size();
  if (!values.empty() && values.size() < n) throw Error("stream compaction: fewer values than flags");
  std::vector<uint32_t> positions(n);
  for (std::size_t i = 0; i < n; ++i) positions[i] = flags[i] != 0 ? 1u : 0u;
  uint32_t total = ExclusiveScan::cpu(positions, positions);
  std::vector<uint32_t> out(total);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 1 << 14), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t i = r.begin(); i < r.end(); ++i)
      if (flags[i] != 0) out[positions[i]] = values.empty() ? uint32_t(i) : values[i];
  });
  return out;
}

}  // namespace castforge::gpu
