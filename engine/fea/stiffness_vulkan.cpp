// The Vulkan backend of fea/stiffness_kernels.h: shaders/fea_apply_stiffness.comp (K application and
// residual), fea_smooth.comp (the smoothing update) and fea_vector_ops.comp (conjugate-gradient vector
// operations), with arrays bound in node ranges where they exceed the device's storage binding limit.

#include <algorithm>
#include <cstring>
#include <optional>
#include <string>

#include "core/error.h"
#include "fea/detail/stiffness_backend.h"
#include "gpu/context.h"
#include "gpu/kernel.h"
#include "shaders/fea_apply_stiffness_spv.h"
#include "shaders/fea_smooth_spv.h"
#include "shaders/fea_vector_ops_spv.h"

namespace castforge::fea {

using detail::kMatrixFloats;
using detail::kNodeGrain;
using detail::forNeighbors;
using detail::roundUp;
using detail::uniformNode;
using detail::throwSizeMismatch;

namespace {

constexpr uint32_t kWorkgroupSize = 64;
constexpr std::size_t kRecordWords = 32;  // GPU node record: 27 neighbours, 3 free-bit words, own mask, pad
constexpr uint32_t kDotWorkgroup = 256;

// ---- GPU layouts (std430) ----
struct ApplyPush {
  uint32_t node_begin;    // first node of the range (multiple of kNodeGrain); per-node bindings start here
  uint32_t node_count;    // list entries to process
  uint32_t x_base;        // first node of the x binding
  uint32_t element_base;  // first element of the matrix binding (coarse)
  uint32_t list_begin;    // first list entry, within the range's list binding
  uint32_t uniform_path;  // 1: the listed nodes have 8 elements of one scale (finest)
};
static_assert(sizeof(ApplyPush) == 24);
struct SmoothPush {
  uint32_t node_count;
  float omega;
  float beta;
};
static_assert(sizeof(SmoothPush) == 12);
struct VectorPush {
  uint32_t node_count;
  float a;
  uint32_t partial_base;
};
static_assert(sizeof(VectorPush) == 12);

enum VectorOp : uint32_t { kAxpy = 0, kXpay = 1, kBlockMultiply = 2, kDot = 3 };

/// A node range of the Vulkan path and the windows of the arrays it binds.
struct Chunk {
  uint32_t node_begin, node_count;
  uint32_t x_base, x_count;               // neighbour reads
  uint32_t element_base, element_count;   // coarse matrices
  uint32_t list_offset;                   // first entry of the range's node list (multiple of kNodeGrain)
  uint32_t uniform_count, general_count;  // the list: uniform nodes, then the others
};

/// Element-wise kernels: node ranges of multiples of kNodeGrain whose largest array fits `limit`.
std::vector<std::pair<uint32_t, uint32_t>> elementwiseRanges(std::size_t N, std::size_t bytes_per_node,
                                                             std::size_t limit) {
  const std::size_t per = std::max<std::size_t>(kNodeGrain, limit / bytes_per_node / kNodeGrain * kNodeGrain);
  std::vector<std::pair<uint32_t, uint32_t>> ranges;
  for (std::size_t n = 0; n < N; n += per) ranges.emplace_back(uint32_t(n), uint32_t(std::min(per, N - n)));
  return ranges;
}

std::size_t bindingLimit(const gpu::Context& context, std::size_t requested) {
  const std::size_t device = std::size_t(context.device().max_storage_buffer_range);
  return requested ? std::min(requested, device) : device;
}

std::vector<gpu::Float4> toFloat4(std::span<const float> xyz) {
  std::vector<gpu::Float4> v(xyz.size() / 3);
  for (std::size_t n = 0; n < v.size(); ++n) v[n] = {xyz[3 * n], xyz[3 * n + 1], xyz[3 * n + 2], 0.0f};
  return v;
}

class VulkanStiffness final : public detail::StiffnessBackend {
 public:
  VulkanStiffness(const HexLevel& level, const detail::StiffnessData& data, std::vector<float> element_matrices,
                  gpu::Context& ctx, std::size_t max_binding_bytes)
      : N(data.N), M(data.M), coarse(data.coarse), mask(data.mask), matrices(std::move(element_matrices)) {
    std::copy_n(data.K, kMatrixFloats, K);
    std::copy_n(data.S27, 27 * 9, S27);
    build(level, ctx, max_binding_bytes);
  }

  void apply(const float* x, float* y) const override {
    ensureVectors();
    uploadNodal(std::span(x, 3 * N), *vx);
    gpu::CommandRecorder rec(*ctx_);
    record(rec, *vx, *vy, nullptr);
    rec.submitAndWait();
    downloadNodal(*vy, std::span(y, 3 * N));
  }
  void residual(const float* b, const float* x, float* r) const override {
    ensureVectors();
    if (!vb) vb.emplace(*ctx_, N, "fea_apply_stiffness/b");
    uploadNodal(std::span(x, 3 * N), *vx);
    uploadNodal(std::span(b, 3 * N), *vb);
    gpu::CommandRecorder rec(*ctx_);
    record(rec, *vx, *vy, &*vb);
    rec.submitAndWait();
    downloadNodal(*vy, std::span(r, 3 * N));
  }
  std::unique_ptr<detail::SmoothBackend> makeSmoother(std::span<const float> dinv) const override;
  void record(gpu::CommandRecorder& rec, const DeviceNodalVector& x, DeviceNodalVector& y,
              const DeviceNodalVector* b) const override;
  gpu::Context& context() const override { return *ctx_; }
  std::size_t dispatchRanges() const override { return chunks.size(); }
  std::size_t bindingBytes() const { return limit; }

 private:
  void build(const HexLevel& level, gpu::Context& ctx, std::size_t max_binding_bytes);
  void ensureVectors() const {
    if (!vx) vx.emplace(*ctx_, N, "fea_apply_stiffness/x"), vy.emplace(*ctx_, N, "fea_apply_stiffness/y");
  }
  const gpu::ComputeKernel& kernel(bool residual) const {
    if (!residual) return *apply_kernel;
    if (!residual_kernel) residual_kernel.emplace(*ctx_, desc(true));
    return *residual_kernel;
  }
  /// Specialization constants: workgroup size, COARSE, RESIDUAL, then (finest) K (576) and S27 (243)
  /// as float bits: compile-time constants for the driver.
  gpu::KernelDesc desc(bool residual) const {
    std::vector<uint32_t> spec = {kWorkgroupSize, coarse ? 1u : 0u, residual ? 1u : 0u};
    if (!coarse) {
      spec.resize(3 + kMatrixFloats + 27 * 9);
      std::memcpy(&spec[3], K, sizeof K);
      std::memcpy(&spec[3 + kMatrixFloats], S27, sizeof S27);
    }
    return gpu::KernelDesc{.name = residual ? "fea_apply_stiffness/residual" : "fea_apply_stiffness/apply",
                           .spirv = fea_apply_stiffness_spv,
                           .bindings = 7,
                           .push_constant_bytes = sizeof(ApplyPush),
                           .specialization = std::move(spec)};
  }

  const std::size_t N, M;
  const bool coarse;
  const std::vector<uint8_t>& mask;  // #N (the facade's)
  alignas(64) float K[kMatrixFloats] = {};  // finest: the element matrix (specialization constants)
  alignas(64) float S27[27 * 9] = {};       // finest: per neighbour t, the summed K blocks
  std::vector<float> matrices;              // coarse: #M x 576 until uploaded
  gpu::Context* ctx_ = nullptr;
  std::size_t limit = 0;
  std::optional<gpu::ComputeKernel> apply_kernel;
  mutable std::optional<gpu::ComputeKernel> residual_kernel;  // created on first use
  std::optional<gpu::DeviceArray<uint32_t>> records, corners, node_lists;
  std::optional<gpu::DeviceArray<gpu::Float4>> gpu_matrices;
  std::vector<Chunk> chunks;
  mutable std::optional<DeviceNodalVector> vx, vy, vb;  // host-array path
};

void VulkanStiffness::build(const HexLevel& level, gpu::Context& ctx, std::size_t max_binding_bytes) {
  ctx_ = &ctx;
  limit = bindingLimit(ctx, max_binding_bytes);
  // Node records: 27 neighbours (kNone = none), 3 words of "neighbour t's component b is free" bits
  // (bit 3 (t % 10) + b of word t / 10), the node's own fixed bits, padding.
  std::vector<uint32_t> rec(kRecordWords * N, 0);
  std::vector<uint32_t> corner(8 * N);
  // Per 64-node block: the lowest and highest neighbour and element it touches.
  const std::size_t blocks = (N + kNodeGrain - 1) / kNodeGrain;
  std::vector<uint32_t> lo_node(blocks, kNone), hi_node(blocks, 0), lo_elem(blocks, kNone), hi_elem(blocks, 0);
  forNeighbors(level, [&](std::size_t n, const uint32_t* nb) {
    uint32_t* r = &rec[kRecordWords * n];
    for (int t = 0; t < 27; ++t) {
      r[t] = nb[t];
      if (nb[t] != kNone) r[27 + t / 10] |= (~uint32_t(mask[nb[t]]) & 7u) << (3 * (t % 10));
    }
    r[30] = mask[n];
    for (int c = 0; c < 8; ++c) {
      const uint32_t e = level.node_elements[8 * n + c];
      if (coarse)
        corner[8 * n + c] = e;
      else {
        const float s = e == kNone ? 0.0f : level.element_scale[e];
        std::memcpy(&corner[8 * n + c], &s, 4);
      }
    }
  });
  for (std::size_t blk = 0; blk < blocks; ++blk)
    for (std::size_t n = blk * kNodeGrain; n < std::min(N, (blk + 1) * kNodeGrain); ++n) {
      for (int t = 0; t < 27; ++t) {
        const uint32_t m = rec[kRecordWords * n + t];
        if (m == kNone) continue;
        lo_node[blk] = std::min(lo_node[blk], m);
        hi_node[blk] = std::max(hi_node[blk], m);
      }
      for (int c = 0; c < 8; ++c) {
        const uint32_t e = level.node_elements[8 * n + c];
        if (e == kNone) continue;
        lo_elem[blk] = std::min(lo_elem[blk], e);
        hi_elem[blk] = std::max(hi_elem[blk], e);
      }
    }
  // Greedy node ranges: extend while every window fits the binding limit.
  const std::size_t record_bytes = kRecordWords * 4, matrix_bytes = kMatrixFloats * 4, vec_bytes = 16;
  auto fits = [&](std::size_t b0, std::size_t b1, uint32_t xl, uint32_t xh, uint32_t el, uint32_t eh) {
    const std::size_t nodes = std::min(N, b1 * kNodeGrain) - b0 * kNodeGrain;
    const std::size_t x_base = xl / kNodeGrain * kNodeGrain;
    return nodes * record_bytes <= limit && (std::size_t(xh) + 1 - x_base) * vec_bytes <= limit &&
           (!coarse || (std::size_t(eh) + 1 - el) * matrix_bytes <= limit);
  };
  for (std::size_t b0 = 0; b0 < blocks;) {
    uint32_t xl = lo_node[b0], xh = hi_node[b0], el = lo_elem[b0], eh = hi_elem[b0];
    if (!fits(b0, b0 + 1, xl, xh, el, eh))
      throw Error("fea_apply_stiffness: nodes " + std::to_string(b0 * kNodeGrain) + ".. need a storage binding over " +
                  std::to_string(limit) + " bytes (the binding limit); raise max_binding_bytes");
    std::size_t b1 = b0 + 1;
    while (b1 < blocks) {
      const uint32_t nxl = std::min(xl, lo_node[b1]), nxh = std::max(xh, hi_node[b1]);
      const uint32_t nel = std::min(el, lo_elem[b1]), neh = std::max(eh, hi_elem[b1]);
      if (!fits(b0, b1 + 1, nxl, nxh, nel, neh)) break;
      xl = nxl, xh = nxh, el = nel, eh = neh;
      ++b1;
    }
    Chunk ch;
    ch.node_begin = uint32_t(b0 * kNodeGrain);
    ch.node_count = uint32_t(std::min(N, b1 * kNodeGrain) - b0 * kNodeGrain);
    ch.x_base = uint32_t(xl / kNodeGrain * kNodeGrain);
    ch.x_count = xh + 1 - ch.x_base;
    ch.element_base = coarse ? el : 0;
    ch.element_count = coarse ? eh + 1 - el : 0;
    chunks.push_back(ch);
    b0 = b1;
  }
  // Per range a node list: the uniform nodes (finest), then the others; a dispatch per part, so the
  // two paths never diverge within a subgroup. Each range's list starts at a multiple of kNodeGrain.
  std::vector<uint32_t> lists;
  for (Chunk& ch : chunks) {
    lists.resize(roundUp(lists.size(), kNodeGrain));
    ch.list_offset = uint32_t(lists.size());
    for (int part = 0; part < 2; ++part)
      for (uint32_t n = ch.node_begin; n < ch.node_begin + ch.node_count; ++n) {
        const bool uniform = !coarse && uniformNode(level, n);
        if (uniform == (part == 0)) lists.push_back(n);
      }
    ch.uniform_count = 0;
    for (std::size_t q = ch.list_offset; q < lists.size(); ++q)
      ch.uniform_count += !coarse && uniformNode(level, lists[q]);
    ch.general_count = ch.node_count - ch.uniform_count;
  }
  node_lists.emplace(ctx, lists.size(), "fea_apply_stiffness/node_lists");
  node_lists->upload(lists);

  apply_kernel.emplace(ctx, desc(false));
  records.emplace(ctx, rec.size(), "fea_apply_stiffness/records");
  records->upload(rec);
  corners.emplace(ctx, corner.size(), "fea_apply_stiffness/corners");
  corners->upload(corner);
  const std::size_t matrix_count = coarse ? M : 1;
  if (matrix_count * matrix_bytes > ctx.device().max_memory_allocation_size)
    throw Error("fea_apply_stiffness: " + std::to_string(M) + " element matrices need " +
                std::to_string(matrix_count * matrix_bytes) + " bytes, over this device's maxMemoryAllocationSize (" +
                ctx.device().name + "); use the cpu backend");
  // Finest: K is in the pipeline (specialization constants); the binding gets a placeholder.
  gpu_matrices.emplace(ctx, matrix_count * kMatrixFloats / 4, "fea_apply_stiffness/matrices");
  if (coarse) {
    gpu_matrices->buffer().upload(matrices.data(), matrices.size() * sizeof(float));
    std::vector<float>().swap(matrices);  // the device holds them now
  } else {
    gpu_matrices->buffer().upload(K, sizeof K);
  }
}

void VulkanStiffness::record(gpu::CommandRecorder& rec, const DeviceNodalVector& x, DeviceNodalVector& y,
                             const DeviceNodalVector* b) const {
  const gpu::ComputeKernel& k = kernel(b != nullptr);
  const DeviceNodalVector& bb = b ? *b : x;
  for (const Chunk& ch : chunks) {
    const std::size_t n0 = ch.node_begin, cnt = ch.node_count;
    const gpu::Binding matrix_binding =
        coarse ? gpu::Binding{&gpu_matrices->buffer(), std::size_t(ch.element_base) * kMatrixFloats * 4,
                              std::size_t(ch.element_count) * kMatrixFloats * 4}
               : gpu::Binding{&gpu_matrices->buffer()};
    const gpu::Binding x_binding{&x.buffer(), std::size_t(ch.x_base) * 16, std::size_t(ch.x_count) * 16};
    const gpu::Binding b_binding = b ? gpu::Binding{&bb.buffer(), n0 * 16, cnt * 16} : x_binding;
    for (int part = 0; part < 2; ++part) {
      const uint32_t count = part == 0 ? ch.uniform_count : ch.general_count;
      if (count == 0) continue;
      const ApplyPush push{ch.node_begin,      count, ch.x_base, ch.element_base, part == 0 ? 0u : ch.uniform_count,
                           part == 0 ? 1u : 0u};
      rec.dispatchThreads(k,
                          {{&records->buffer(), n0 * kRecordWords * 4, cnt * kRecordWords * 4},
                           {&corners->buffer(), n0 * 32, cnt * 32},
                           matrix_binding,
                           x_binding,
                           b_binding,
                           {&y.buffer(), n0 * 16, cnt * 16},
                           {&node_lists->buffer(), std::size_t(ch.list_offset) * 4, cnt * 4}},
                          push, count,
                          std::string(b ? "fea_apply_stiffness/residual" : "fea_apply_stiffness/apply") +
                              (part == 0 ? "/uniform" : "/general"));
    }
  }
}

/// The smoothing update (fea_smooth.comp) after the residual (fea_apply_stiffness.comp, residual mode).
class VulkanSmooth final : public detail::SmoothBackend {
 public:
  VulkanSmooth(const VulkanStiffness& op, std::span<const float> dinv) : op_(op), N_(dinv.size() / 9) {
    gpu::Context& ctx = op.context();
    kernel_.emplace(ctx, gpu::KernelDesc{.name = "fea_smooth",
                                         .spirv = fea_smooth_spv,
                                         .bindings = 4,
                                         .push_constant_bytes = sizeof(SmoothPush),
                                         .specialization = {kWorkgroupSize}});
    std::vector<gpu::Float4> rows(3 * N_);
    for (std::size_t n = 0; n < N_; ++n)
      for (int a = 0; a < 3; ++a)
        rows[3 * n + a] = {dinv[9 * n + 3 * a], dinv[9 * n + 3 * a + 1], dinv[9 * n + 3 * a + 2], 0.0f};
    dinv_.emplace(ctx, rows.size(), "fea_smooth/dinv");
    dinv_->upload(rows);
    ranges_ = elementwiseRanges(N_, 48, bindingLimit(ctx, op.bindingBytes()));
  }

  void run(const float* b, float* x, float* p, std::span<const std::pair<float, float>> steps) const override {
    gpu::Context& ctx = op_.context();
    if (!vb_) {
      vb_.emplace(ctx, N_, "fea_smooth/b");
      vx_.emplace(ctx, N_, "fea_smooth/x");
      vp_.emplace(ctx, N_, "fea_smooth/p");
      vr_.emplace(ctx, N_, "fea_smooth/r");
    }
    uploadNodal(std::span(b, 3 * N_), *vb_);
    uploadNodal(std::span(x, 3 * N_), *vx_);
    uploadNodal(std::span(p, 3 * N_), *vp_);
    gpu::CommandRecorder rec(ctx);
    for (auto [omega, beta] : steps) recordStep(rec, *vb_, *vx_, *vp_, *vr_, omega, beta);
    rec.submitAndWait();
    downloadNodal(*vx_, std::span(x, 3 * N_));
    downloadNodal(*vp_, std::span(p, 3 * N_));
  }
  void recordStep(gpu::CommandRecorder& rec, const DeviceNodalVector& b, DeviceNodalVector& x, DeviceNodalVector& p,
                  DeviceNodalVector& r, float omega, float beta) const override {
    op_.record(rec, x, r, &b);
    recordUpdate(rec, r, x, p, omega, beta);
  }
  void recordUpdate(gpu::CommandRecorder& rec, const DeviceNodalVector& r, DeviceNodalVector& x, DeviceNodalVector& p,
                    float omega, float beta) const override {
    for (auto [n0, cnt] : ranges_) {
      const SmoothPush push{cnt, omega, beta};
      rec.dispatchThreads(*kernel_,
                          {{&dinv_->buffer(), std::size_t(n0) * 48, std::size_t(cnt) * 48},
                           {&r.buffer(), std::size_t(n0) * 16, std::size_t(cnt) * 16},
                           {&p.buffer(), std::size_t(n0) * 16, std::size_t(cnt) * 16},
                           {&x.buffer(), std::size_t(n0) * 16, std::size_t(cnt) * 16}},
                          push, cnt, "fea_smooth");
    }
  }

 private:
  const VulkanStiffness& op_;
  std::size_t N_;
  std::optional<gpu::ComputeKernel> kernel_;
  std::optional<gpu::DeviceArray<gpu::Float4>> dinv_;  // 3 rows per node
  std::vector<std::pair<uint32_t, uint32_t>> ranges_;
  mutable std::optional<DeviceNodalVector> vb_, vx_, vp_, vr_;  // host-array path
};

std::unique_ptr<detail::SmoothBackend> VulkanStiffness::makeSmoother(std::span<const float> dinv) const {
  return std::make_unique<VulkanSmooth>(*this, dinv);
}

}  // namespace

namespace detail {
std::unique_ptr<StiffnessBackend> makeVulkanStiffness(const HexLevel& level, const StiffnessData& data,
                                                      std::vector<float> matrices, gpu::Context& context,
                                                      std::size_t max_binding_bytes) {
  return std::make_unique<VulkanStiffness>(level, data, std::move(matrices), context, max_binding_bytes);
}
}  // namespace detail

void uploadNodal(std::span<const float> xyz, DeviceNodalVector& v) {
  if (xyz.size() != 3 * v.size()) throwSizeMismatch("nodal vector", xyz.size(), 3 * v.size(), "3 per node");
  v.upload(toFloat4(xyz));
}

void downloadNodal(const DeviceNodalVector& v, std::span<float> xyz) {
  if (xyz.size() != 3 * v.size()) throwSizeMismatch("nodal vector", xyz.size(), 3 * v.size(), "3 per node");
  const std::vector<gpu::Float4> h = v.download();
  for (std::size_t n = 0; n < h.size(); ++n) {
    xyz[3 * n] = h[n].x;
    xyz[3 * n + 1] = h[n].y;
    xyz[3 * n + 2] = h[n].z;
  }
}

// =====================================================================================================
// FeaVectorOps
// =====================================================================================================

struct FeaVectorOps::Impl {
  gpu::Context* context = nullptr;
  std::optional<gpu::ComputeKernel> kernels[4];
  mutable std::optional<gpu::DeviceArray<gpu::Float4>> partials;

  void run(gpu::CommandRecorder& rec, VectorOp op, const gpu::Buffer& in0, std::size_t in0_stride,
           const gpu::Buffer& in1, gpu::Buffer& out, std::size_t N, float a, uint32_t partial_base = 0) const {
    const std::size_t limit = bindingLimit(*context, 0);
    for (auto [n0, cnt] : elementwiseRanges(N, std::max<std::size_t>(in0_stride, 16), limit)) {
      const VectorPush push{cnt, a, partial_base};
      const gpu::Binding out_binding =
          op == kDot ? gpu::Binding{&out} : gpu::Binding{&out, std::size_t(n0) * 16, std::size_t(cnt) * 16};
      rec.dispatchThreads(*kernels[op],
                          {{&in0, std::size_t(n0) * in0_stride, std::size_t(cnt) * in0_stride},
                           {&in1, std::size_t(n0) * 16, std::size_t(cnt) * 16},
                           out_binding},
                          push, cnt, "fea_vector_ops");
      partial_base += (cnt + kDotWorkgroup - 1) / kDotWorkgroup;
    }
  }
};

FeaVectorOps::FeaVectorOps(gpu::Context& context) : impl_(std::make_unique<Impl>()) {
  impl_->context = &context;
  const char* names[4] = {"fea_vector_ops/axpy", "fea_vector_ops/xpay", "fea_vector_ops/block_multiply",
                          "fea_vector_ops/dot"};
  for (uint32_t op = 0; op < 4; ++op)
    impl_->kernels[op].emplace(context, gpu::KernelDesc{.name = names[op],
                                                        .spirv = fea_vector_ops_spv,
                                                        .bindings = 3,
                                                        .push_constant_bytes = sizeof(VectorPush),
                                                        .specialization = {kDotWorkgroup, op}});
}

FeaVectorOps::~FeaVectorOps() = default;

namespace {
void checkSameSize(const DeviceNodalVector& a, const DeviceNodalVector& b) {
  if (a.size() != b.size())
    throw InputError("fea_vector_ops: vectors of " + std::to_string(a.size()) + " and " + std::to_string(b.size()) +
                     " nodes");
}
}  // namespace

void FeaVectorOps::recordAxpy(gpu::CommandRecorder& rec, float a, const DeviceNodalVector& x,
                              DeviceNodalVector& y) const {
  checkSameSize(x, y);
  impl_->run(rec, kAxpy, x.buffer(), 16, x.buffer(), y.buffer(), x.size(), a);
}

void FeaVectorOps::recordXpay(gpu::CommandRecorder& rec, const DeviceNodalVector& x, float a,
                              DeviceNodalVector& y) const {
  checkSameSize(x, y);
  impl_->run(rec, kXpay, x.buffer(), 16, x.buffer(), y.buffer(), x.size(), a);
}

void FeaVectorOps::recordBlockMultiply(gpu::CommandRecorder& rec, const gpu::DeviceArray<gpu::Float4>& blocks,
                                       const DeviceNodalVector& x, DeviceNodalVector& y) const {
  checkSameSize(x, y);
  if (blocks.size() != 3 * x.size())
    throw InputError("fea_vector_ops: " + std::to_string(blocks.size()) + " block rows for " +
                     std::to_string(x.size()) + " nodes (expected 3 per node)");
  impl_->run(rec, kBlockMultiply, blocks.buffer(), 48, x.buffer(), y.buffer(), x.size(), 0.0f);
}

gpu::DeviceArray<gpu::Float4> FeaVectorOps::uploadBlocks(std::span<const float> blocks) const {
  if (blocks.size() % 9 != 0) throw InputError("fea_vector_ops: blocks must hold 9 floats per node");
  const std::size_t N = blocks.size() / 9;
  std::vector<gpu::Float4> rows(3 * N);
  for (std::size_t n = 0; n < N; ++n)
    for (int a = 0; a < 3; ++a)
      rows[3 * n + a] = {blocks[9 * n + 3 * a], blocks[9 * n + 3 * a + 1], blocks[9 * n + 3 * a + 2], 0.0f};
  gpu::DeviceArray<gpu::Float4> out(*impl_->context, rows.size(), "fea_vector_ops/blocks");
  out.upload(rows);
  return out;
}

double FeaVectorOps::dot(gpu::CommandRecorder& rec, const DeviceNodalVector& a, const DeviceNodalVector& b) const {
  const std::pair<const DeviceNodalVector*, const DeviceNodalVector*> pair{&a, &b};
  return dots(rec, std::span(&pair, 1))[0];
}

std::vector<double> FeaVectorOps::dots(
    gpu::CommandRecorder& rec, std::span<const std::pair<const DeviceNodalVector*, const DeviceNodalVector*>> pairs,
    gpu::SubmitResult* submit) const {
  auto& m = *impl_;
  // Each pair's partial sums go to its own slice of one partials buffer: one submit for all.
  std::vector<std::size_t> first(pairs.size() + 1, 0);
  for (std::size_t i = 0; i < pairs.size(); ++i) {
    checkSameSize(*pairs[i].first, *pairs[i].second);
    std::size_t groups = 0;
    for (auto [n0, cnt] : elementwiseRanges(pairs[i].first->size(), 16, bindingLimit(*m.context, 0)))
      groups += (cnt + kDotWorkgroup - 1) / kDotWorkgroup, (void)n0;
    first[i + 1] = first[i] + groups;
  }
  const std::size_t total = first.back();
  if (!m.partials || m.partials->size() < total) m.partials.emplace(*m.context, total, "fea_vector_ops/partials");
  for (std::size_t i = 0; i < pairs.size(); ++i)
    m.run(rec, kDot, pairs[i].first->buffer(), 16, pairs[i].second->buffer(), m.partials->buffer(),
          pairs[i].first->size(), 0.0f, uint32_t(first[i]));
  gpu::SubmitResult result = rec.submitAndWait();
  if (submit) *submit = std::move(result);
  const std::vector<gpu::Float4> p = m.partials->download(0, total);
  std::vector<double> sums(pairs.size(), 0.0);
  for (std::size_t i = 0; i < pairs.size(); ++i)
    for (std::size_t g = first[i]; g < first[i + 1]; ++g) sums[i] += double(p[g].x);
  return sums;
}

}  // namespace castforge::fea
