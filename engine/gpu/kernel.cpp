#include "gpu/kernel.h"

#include <chrono>

#include "core/error.h"
#include "gpu/detail/vulkan_context.h"

namespace castforge::gpu {

struct ComputeKernel::Impl {
  Context* context = nullptr;
  KernelDesc desc;
  vk::raii::ShaderModule module{nullptr};
  vk::raii::DescriptorSetLayout set_layout{nullptr};
  vk::raii::PipelineLayout layout{nullptr};
  vk::raii::Pipeline pipeline{nullptr};
};

ComputeKernel::ComputeKernel(Context& context, KernelDesc desc) : impl_(std::make_unique<Impl>()) {
  auto& ctx = context.impl();
  impl_->context = &context;
  impl_->desc = std::move(desc);
  const auto& d = impl_->desc;
  if (d.spirv.empty()) throw Error("kernel " + d.name + ": empty SPIR-V");
  if (d.push_constant_bytes % 4 != 0 || d.push_constant_bytes > 128)
    throw Error("kernel " + d.name + ": push constants must be a multiple of 4 bytes and at most 128");
  if (!d.specialization.empty() && d.specialization[0] > ctx.info.max_compute_work_group_size[0])
    throw Error("kernel " + d.name + ": workgroup size " + std::to_string(d.specialization[0]) +
                " exceeds the device's maxComputeWorkGroupSize.x " + std::to_string(ctx.info.max_compute_work_group_size[0]));
  try {
    impl_->module = vk::raii::ShaderModule(ctx.device, vk::ShaderModuleCreateInfo({}, d.spirv.size_bytes(), d.spirv.data()));
    std::vector<vk::DescriptorSetLayoutBinding> bindings;
    for (uint32_t b = 0; b < d.bindings; ++b)
      bindings.emplace_back(b, vk::DescriptorType::eStorageBuffer, 1, vk::ShaderStageFlagBits::eCompute);
    impl_->set_layout = vk::raii::DescriptorSetLayout(ctx.device, vk::DescriptorSetLayoutCreateInfo({}, bindings));
    vk::PushConstantRange push(vk::ShaderStageFlagBits::eCompute, 0, d.push_constant_bytes);
    vk::DescriptorSetLayout raw_layout = *impl_->set_layout;
    vk::PipelineLayoutCreateInfo layout_info({}, raw_layout);
    if (d.push_constant_bytes) layout_info.setPushConstantRanges(push);
    impl_->layout = vk::raii::PipelineLayout(ctx.device, layout_info);

    std::vector<vk::SpecializationMapEntry> entries;
    for (uint32_t i = 0; i < d.specialization.size(); ++i) entries.emplace_back(i, i * 4, 4);
    vk::SpecializationInfo spec(entries, vk::ArrayProxyNoTemporaries<const uint32_t>(d.specialization));
    vk::PipelineShaderStageCreateInfo stage({}, vk::ShaderStageFlagBits::eCompute, *impl_->module, "main",
                                            d.specialization.empty() ? nullptr : &spec);
    impl_->pipeline = vk::raii::Pipeline(ctx.device, ctx.pipeline_cache, vk::ComputePipelineCreateInfo({}, stage, *impl_->layout));
  } catch (const vk::SystemError& e) {
    throw Error("kernel " + d.name + ": pipeline creation failed: " + e.what());
  }
}

ComputeKernel::~ComputeKernel() = default;
ComputeKernel::ComputeKernel(ComputeKernel&&) noexcept = default;
ComputeKernel& ComputeKernel::operator=(ComputeKernel&&) noexcept = default;
const KernelDesc& ComputeKernel::desc() const { return impl_->desc; }
uint32_t ComputeKernel::workgroupSize() const {
  return impl_->desc.specialization.empty() ? 1 : impl_->desc.specialization[0];
}

namespace {
constexpr uint32_t kSetsPerPool = 256;
constexpr uint32_t kQueriesPerPool = 512;
}  // namespace

struct CommandRecorder::Impl {
  Context* context = nullptr;
  vk::raii::CommandBuffers buffers{nullptr};
  vk::raii::CommandBuffer* cmd = nullptr;
  std::vector<vk::raii::DescriptorPool> pools;
  uint32_t sets_in_pool = kSetsPerPool;
  std::vector<vk::raii::QueryPool> query_pools;
  uint32_t queries_in_pool = kQueriesPerPool;
  struct Timed {
    std::string label;
    uint32_t pool, query;
  };
  std::vector<Timed> timed;
  bool recording = false;
  bool needs_barrier = false;

  void begin() {
    if (recording) return;
    cmd->reset();
    cmd->begin(vk::CommandBufferBeginInfo(vk::CommandBufferUsageFlagBits::eOneTimeSubmit));
    recording = true;
    needs_barrier = false;
  }
  void barrierIfNeeded() {
    if (needs_barrier) {
      vk::MemoryBarrier barrier(vk::AccessFlagBits::eShaderWrite | vk::AccessFlagBits::eTransferWrite,
                                vk::AccessFlagBits::eShaderRead | vk::AccessFlagBits::eShaderWrite |
                                    vk::AccessFlagBits::eTransferRead | vk::AccessFlagBits::eTransferWrite);
      const auto stages = vk::PipelineStageFlagBits::eComputeShader | vk::PipelineStageFlagBits::eTransfer;
      cmd->pipelineBarrier(stages, stages, {}, barrier, {}, {});
    }
    needs_barrier = true;
  }
  vk::DescriptorSet allocateSet(const vk::DescriptorSetLayout& layout) {
    auto& ctx = context->impl();
    if (sets_in_pool == kSetsPerPool) {
      vk::DescriptorPoolSize size(vk::DescriptorType::eStorageBuffer, kSetsPerPool * 16);
      pools.emplace_back(ctx.device, vk::DescriptorPoolCreateInfo(vk::DescriptorPoolCreateFlagBits::eFreeDescriptorSet,
                                                                  kSetsPerPool, size));
      sets_in_pool = 0;
    }
    ++sets_in_pool;
    vk::DescriptorSetAllocateInfo info(*pools.back(), layout);
    vk::DescriptorSet set;
    vk::Result r = (*ctx.device).allocateDescriptorSets(&info, &set);
    if (r != vk::Result::eSuccess) throw Error("Vulkan: descriptor set allocation failed: " + vk::to_string(r));
    return set;
  }
  std::pair<uint32_t, uint32_t> allocateQueries() {
    auto& ctx = context->impl();
    if (queries_in_pool + 2 > kQueriesPerPool) {
      query_pools.emplace_back(ctx.device, vk::QueryPoolCreateInfo({}, vk::QueryType::eTimestamp, kQueriesPerPool));
      cmd->resetQueryPool(*query_pools.back(), 0, kQueriesPerPool);
      queries_in_pool = 0;
    }
    uint32_t q = queries_in_pool;
    queries_in_pool += 2;
    return {uint32_t(query_pools.size() - 1), q};
  }
};

CommandRecorder::CommandRecorder(Context& context) : impl_(std::make_unique<Impl>()) {
  auto& ctx = context.impl();
  impl_->context = &context;
  impl_->buffers = vk::raii::CommandBuffers(
      ctx.device, vk::CommandBufferAllocateInfo(*ctx.command_pool, vk::CommandBufferLevel::ePrimary, 1));
  impl_->cmd = &impl_->buffers[0];
}

CommandRecorder::~CommandRecorder() = default;

void CommandRecorder::dispatch(const ComputeKernel& kernel, std::initializer_list<Binding> bindings, const void* push,
                               std::size_t push_bytes, uint64_t groups, std::string label) {
  auto& ctx = impl_->context->impl();
  const auto& k = kernel.impl();
  const auto& info = ctx.info;
  if (bindings.size() != k.desc.bindings)
    throw Error("kernel " + k.desc.name + ": " + std::to_string(bindings.size()) + " buffers bound, " +
                std::to_string(k.desc.bindings) + " expected");
  if (push_bytes != k.desc.push_constant_bytes)
    throw Error("kernel " + k.desc.name + ": " + std::to_string(push_bytes) + " bytes of push constants, " +
                std::to_string(k.desc.push_constant_bytes) + " expected");
  impl_->begin();

  std::vector<vk::DescriptorBufferInfo> infos;
  infos.reserve(bindings.size());
  for (const Binding& b : bindings) {
    CASTFORGE_ASSERT(b.buffer != nullptr, "kernel " + k.desc.name + ": null buffer binding");
    const auto& buf = b.buffer->impl();
    std::size_t range = b.range ? b.range : buf.bytes - b.offset;
    if (b.offset + range > buf.bytes)
      throw Error("kernel " + k.desc.name + ": binding of '" + buf.name + "' runs past its end");
    if (range > info.max_storage_buffer_range)
      throw Error("kernel " + k.desc.name + ": binding " + std::to_string(range) + " bytes of '" + buf.name +
                  "' exceeds this device's maxStorageBufferRange of " + std::to_string(info.max_storage_buffer_range) +
                  " bytes (" + info.name + "); the array must be split into ranges");
    if (b.offset % info.min_storage_buffer_offset_alignment != 0)
      throw Error("kernel " + k.desc.name + ": offset " + std::to_string(b.offset) + " into '" + buf.name +
                  "' is not a multiple of minStorageBufferOffsetAlignment " +
                  std::to_string(info.min_storage_buffer_offset_alignment));
    infos.emplace_back(*buf.buffer, b.offset, range);
  }
  vk::DescriptorSet set = impl_->allocateSet(*k.set_layout);
  std::vector<vk::WriteDescriptorSet> writes;
  for (uint32_t i = 0; i < infos.size(); ++i)
    writes.emplace_back(set, i, 0, 1, vk::DescriptorType::eStorageBuffer, nullptr, &infos[i]);
  ctx.device.updateDescriptorSets(writes, {});

  if (groups == 0) return;  // nothing to run; bindings were still validated
  uint64_t max_x = info.max_compute_work_group_count[0];
  uint64_t gx = std::min(groups, max_x);
  uint64_t gy = (groups + gx - 1) / gx;
  if (gy > info.max_compute_work_group_count[1])
    throw Error("kernel " + k.desc.name + ": " + std::to_string(groups) + " workgroups exceed the device's dispatch limits");

  impl_->barrierIfNeeded();
  auto& cmd = *impl_->cmd;
  cmd.bindPipeline(vk::PipelineBindPoint::eCompute, *k.pipeline);
  cmd.bindDescriptorSets(vk::PipelineBindPoint::eCompute, *k.layout, 0, set, {});
  if (push_bytes) (*cmd).pushConstants(*k.layout, vk::ShaderStageFlagBits::eCompute, 0, uint32_t(push_bytes), push);
  if (info.timestamps) {
    auto [pool, query] = impl_->allocateQueries();
    cmd.writeTimestamp(vk::PipelineStageFlagBits::eComputeShader, *impl_->query_pools[pool], query);
    cmd.dispatch(uint32_t(gx), uint32_t(gy), 1);
    cmd.writeTimestamp(vk::PipelineStageFlagBits::eComputeShader, *impl_->query_pools[pool], query + 1);
    impl_->timed.push_back({std::move(label), pool, query});
  } else {
    cmd.dispatch(uint32_t(gx), uint32_t(gy), 1);
    impl_->timed.push_back({std::move(label), UINT32_MAX, 0});
  }
}

void CommandRecorder::fill(Buffer& buffer, uint32_t value, std::size_t offset, std::size_t bytes) {
  impl_->begin();
  impl_->barrierIfNeeded();
  std::size_t size = bytes ? bytes : buffer.bytes() - offset;
  if (size % 4 != 0 || offset % 4 != 0) throw Error("fill of '" + buffer.name() + "': offset and size must be multiples of 4");
  impl_->cmd->fillBuffer(*buffer.impl().buffer, offset, size, value);
}

void CommandRecorder::copy(const Buffer& source, Buffer& destination, std::size_t bytes, std::size_t source_offset,
                           std::size_t destination_offset) {
  if (source_offset + bytes > source.bytes() || destination_offset + bytes > destination.bytes())
    throw Error("copy from '" + source.name() + "' to '" + destination.name() + "' runs past a buffer's end");
  impl_->begin();
  impl_->barrierIfNeeded();
  impl_->cmd->copyBuffer(*source.impl().buffer, *destination.impl().buffer,
                         vk::BufferCopy(source_offset, destination_offset, bytes));
}

SubmitResult CommandRecorder::submitAndWait() {
  SubmitResult result;
  if (!impl_->recording) return result;
  auto& ctx = impl_->context->impl();
  auto& cmd = *impl_->cmd;
  cmd.end();
  impl_->recording = false;
  vk::raii::Fence fence(ctx.device, vk::FenceCreateInfo());
  vk::CommandBuffer raw = *cmd;
  auto start = std::chrono::steady_clock::now();
  {
    std::lock_guard lock(ctx.queue_mutex);
    ctx.queue.submit(vk::SubmitInfo({}, {}, raw), *fence);
  }
  if (ctx.device.waitForFences(*fence, VK_TRUE, UINT64_MAX) != vk::Result::eSuccess)
    throw Error("Vulkan: waiting for the compute submit failed");
  result.wall_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();

  const uint64_t mask = ctx.timestamp_valid_bits >= 64 ? ~uint64_t(0) : ((uint64_t(1) << ctx.timestamp_valid_bits) - 1);
  uint64_t first = UINT64_MAX, last = 0;
  for (auto& t : impl_->timed) {
    DispatchTiming timing{std::move(t.label), 0.0};
    if (t.pool != UINT32_MAX) {
      auto [r, stamps] = impl_->query_pools[t.pool].getResults<uint64_t>(
          t.query, 2, 2 * sizeof(uint64_t), sizeof(uint64_t), vk::QueryResultFlagBits::e64 | vk::QueryResultFlagBits::eWait);
      if (r == vk::Result::eSuccess) {
        uint64_t a = stamps[0] & mask, b = stamps[1] & mask;
        timing.milliseconds = double(b - a) * ctx.info.timestamp_period_ns * 1e-6;
        first = std::min(first, a);
        last = std::max(last, b);
      }
    }
    result.dispatches.push_back(std::move(timing));
  }
  if (last > first) result.total_gpu_ms = double(last - first) * ctx.info.timestamp_period_ns * 1e-6;
  impl_->timed.clear();
  impl_->pools.clear();
  impl_->sets_in_pool = kSetsPerPool;
  impl_->query_pools.clear();
  impl_->queries_in_pool = kQueriesPerPool;
  return result;
}

}  // namespace castforge::gpu
