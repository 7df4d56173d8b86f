#include "fea/fea_transfer.h"

#include <algorithm>
#include <cmath>
#include <optional>
#include <string>
#include <vector>

#include "core/error.h"
#include "fea/multigrid.h"
#include "gpu/context.h"
#include "gpu/kernel.h"
#include "shaders/fea_transfer_spv.h"

namespace castforge::fea {

namespace {

constexpr uint32_t kWorkgroupSize = 64;
/// Node ranges and window bases are multiples of this many entries, so every binding offset is a
/// multiple of 256 bytes (any minStorageBufferOffsetAlignment divides it), as in stiffness_kernels.cpp.
constexpr std::size_t kGrain = 64;

struct TransferPush {
  uint32_t node_begin;
  uint32_t node_count;
  uint32_t entry_base;
  uint32_t src_base;
};
static_assert(sizeof(TransferPush) == 16);

/// One dispatch of one direction: destination nodes [node_begin, +node_count), the CSR entries and
/// source nodes they read.
struct Range {
  uint32_t node_begin = 0, node_count = 0;
  uint32_t entry_base = 0, entry_count = 0;
  uint32_t src_base = 0, src_count = 0;
};

/// The CSR of one direction, copied.
struct Csr {
  std::vector<uint32_t> offsets, nodes;
  std::vector<float> weights;
};

std::size_t roundDown(std::size_t n, std::size_t m) { return n / m * m; }

Csr copyCsr(const char* what, std::span<const uint32_t> offsets, std::span<const uint32_t> nodes,
            std::span<const float> weights, std::size_t rows, std::size_t columns) {
  const std::string name = std::string("fea_transfer: ") + what;
  if (offsets.size() != rows + 1)
    throw InputError(name + " offsets has " + std::to_string(offsets.size()) + " entries, expected " +
                     std::to_string(rows + 1) + " (nodes + 1)");
  if (offsets[0] != 0 || offsets[rows] != nodes.size() || weights.size() != nodes.size())
    throw InputError(name + ": offsets[0] = " + std::to_string(offsets[0]) + ", offsets[last] = " +
                     std::to_string(offsets[rows]) + ", " + std::to_string(nodes.size()) + " nodes and " +
                     std::to_string(weights.size()) + " weights (expected 0, the entry count, equal counts)");
  for (std::size_t n = 0; n < rows; ++n)
    if (offsets[n + 1] < offsets[n]) throw InputError(name + " offsets decrease at node " + std::to_string(n));
  for (std::size_t k = 0; k < nodes.size(); ++k) {
    if (nodes[k] >= columns)
      throw InputError(name + " nodes[" + std::to_string(k) + "] = " + std::to_string(nodes[k]) + " is not below the " +
                       std::to_string(columns) + " nodes it indexes");
    if (!std::isfinite(weights[k])) throw InputError(name + " weights[" + std::to_string(k) + "] is not finite");
  }
  return Csr{{offsets.begin(), offsets.end()}, {nodes.begin(), nodes.end()}, {weights.begin(), weights.end()}};
}

std::vector<uint8_t> copyMask(const char* what, std::span<const uint8_t> mask, std::size_t N) {
  if (mask.empty()) return std::vector<uint8_t>(N, 0);
  if (mask.size() != N)
    throw InputError(std::string("fea_transfer: ") + what + " has " + std::to_string(mask.size()) +
                     " entries, expected " + std::to_string(N) + " (one per node, or none)");
  for (std::size_t n = 0; n < N; ++n)
    if (mask[n] > 7)
      throw InputError(std::string("fea_transfer: ") + what + "[" + std::to_string(n) +
                       "] = " + std::to_string(int(mask[n])) + " has bits beyond x, y, z (expected 0..7)");
  return {mask.begin(), mask.end()};
}

/// Greedy node ranges (multiples of kGrain destination nodes) whose windows fit `limit` bytes:
/// destination vec4 (16 B/node), the CSR entries (4 B each), the source window (16 B/node).
std::vector<Range> splitRanges(const Csr& csr, std::size_t limit, const char* what) {
  const std::size_t rows = csr.offsets.size() - 1;
  const std::size_t blocks = (rows + kGrain - 1) / kGrain;
  std::vector<uint32_t> lo(blocks, kNone), hi(blocks, 0);
  for (std::size_t b = 0; b < blocks; ++b)
    for (uint32_t k = csr.offsets[kGrain * b]; k < csr.offsets[std::min(rows, kGrain * (b + 1))]; ++k)
      lo[b] = std::min(lo[b], csr.nodes[k]), hi[b] = std::max(hi[b], csr.nodes[k]);
  std::vector<Range> out;
  std::size_t b = 0;
  while (b < blocks) {
    Range best;
    uint32_t src_lo = kNone, src_hi = 0;
    std::size_t e = b;
    for (; e < blocks; ++e) {
      const uint32_t l = std::min(src_lo, lo[e]), h = std::max(src_hi, hi[e]);
      Range r;
      r.node_begin = uint32_t(kGrain * b);
      r.node_count = uint32_t(std::min(rows, kGrain * (e + 1)) - kGrain * b);
      const std::size_t k0 = csr.offsets[r.node_begin], k1 = csr.offsets[r.node_begin + r.node_count];
      r.entry_base = uint32_t(roundDown(k0, kGrain));
      r.entry_count = uint32_t(k1 - r.entry_base);
      if (l != kNone) {
        r.src_base = uint32_t(roundDown(l, kGrain));
        r.src_count = h + 1 - r.src_base;
      }
      const bool fits = std::size_t(r.node_count) * 16 <= limit && std::size_t(r.entry_count) * 4 <= limit &&
                        std::size_t(r.src_count) * 16 <= limit;
      if (!fits) break;
      best = r, src_lo = l, src_hi = h;
    }
    if (e == b)
      throw Error(std::string("fea_transfer: ") + what + ": the windows of one block of " + std::to_string(kGrain) +
                  " nodes exceed " + std::to_string(limit) + " bytes (the binding limit); raise max_binding_bytes");
    out.push_back(best);
    b = e;
  }
  return out;
}

void checkSpan(std::size_t got, std::size_t expected, const char* what) {
  if (got != expected)
    throw InputError(std::string("fea_transfer: ") + what + " has " + std::to_string(got) + " floats, expected " +
                     std::to_string(expected) + " (3 per node)");
}

}  // namespace

struct FeaTransfer::Impl {
  std::size_t Nf = 0, Nc = 0;
  Csr prolong, restrict_;
  std::vector<uint8_t> fine_mask, coarse_mask;
  gpu::Backend backend = gpu::Backend::Cpu;
  // Vulkan
  std::shared_ptr<gpu::Context> context;
  std::optional<gpu::ComputeKernel> kernels[2];  // restriction, prolongation-add
  struct DeviceCsr {
    std::optional<gpu::DeviceArray<uint32_t>> offsets, nodes;
    std::optional<gpu::DeviceArray<float>> weights;
    std::vector<Range> ranges;
  } gpu_csr[2];
  std::optional<gpu::DeviceArray<uint32_t>> gpu_fine_mask, gpu_coarse_mask;
  mutable std::optional<DeviceNodalVector> vf, vc;  // host-array path

  void buildGpu(std::size_t max_binding_bytes) {
    const std::size_t device = std::size_t(context->device().max_storage_buffer_range);
    const std::size_t limit = max_binding_bytes ? std::min(max_binding_bytes, device) : device;
    const char* names[2] = {"fea_transfer/restrict", "fea_transfer/prolong_add"};
    for (uint32_t mode = 0; mode < 2; ++mode) {
      kernels[mode].emplace(*context, gpu::KernelDesc{.name = names[mode],
                                                      .spirv = fea_transfer_spv,
                                                      .bindings = 7,
                                                      .push_constant_bytes = sizeof(TransferPush),
                                                      .specialization = {kWorkgroupSize, mode}});
      const Csr& c = mode == 0 ? restrict_ : prolong;
      DeviceCsr& d = gpu_csr[mode];
      d.offsets.emplace(*context, c.offsets.size(), std::string(names[mode]) + "/offsets");
      d.offsets->upload(c.offsets);
      d.nodes.emplace(*context, c.nodes.size(), std::string(names[mode]) + "/nodes");
      d.nodes->upload(c.nodes);
      d.weights.emplace(*context, c.weights.size(), std::string(names[mode]) + "/weights");
      d.weights->upload(c.weights);
      d.ranges = splitRanges(c, limit, names[mode]);
    }
    auto uploadMask = [&](const std::vector<uint8_t>& m, const char* name) {
      gpu::DeviceArray<uint32_t> a(*context, m.size(), name);
      a.upload(std::vector<uint32_t>(m.begin(), m.end()));
      return a;
    };
    gpu_fine_mask.emplace(uploadMask(fine_mask, "fea_transfer/fine_mask"));
    gpu_coarse_mask.emplace(uploadMask(coarse_mask, "fea_transfer/coarse_mask"));
  }

  void record(gpu::CommandRecorder& rec, uint32_t mode, const DeviceNodalVector& src, DeviceNodalVector& dst) const {
    if (backend != gpu::Backend::Gpu)
      throw Error("fea_transfer: record needs the Vulkan backend (this transfer runs native)");
    const std::size_t ns = mode == 0 ? Nf : Nc, nd = mode == 0 ? Nc : Nf;
    if (src.size() != ns || dst.size() != nd)
      throw InputError("fea_transfer: device vectors of " + std::to_string(src.size()) + " and " +
                       std::to_string(dst.size()) + " nodes, expected " + std::to_string(ns) + " and " +
                       std::to_string(nd));
    if (&src.buffer() == &dst.buffer()) throw InputError("fea_transfer: source and destination are the same vector");
    const DeviceCsr& d = gpu_csr[mode];
    const gpu::Buffer& src_mask = (mode == 0 ? gpu_fine_mask : gpu_coarse_mask)->buffer();
    const gpu::Buffer& dst_mask = (mode == 0 ? gpu_coarse_mask : gpu_fine_mask)->buffer();
    for (const Range& r : d.ranges) {
      const TransferPush push{r.node_begin, r.node_count, r.entry_base, r.src_base};
      // Empty windows (no entries: a range of nodes without transfer weights) still bind one element.
      const std::size_t entries = std::max<uint32_t>(r.entry_count, 1), srcs = std::max<uint32_t>(r.src_count, 1);
      const std::size_t e0 = r.entry_count ? r.entry_base : 0, s0 = r.src_count ? r.src_base : 0;
      rec.dispatchThreads(*kernels[mode],
                          {{&d.offsets->buffer(), std::size_t(r.node_begin) * 4, (std::size_t(r.node_count) + 1) * 4},
                           {&d.nodes->buffer(), e0 * 4, entries * 4},
                           {&d.weights->buffer(), e0 * 4, entries * 4},
                           {&src.buffer(), s0 * 16, srcs * 16},
                           {&src_mask, s0 * 4, srcs * 4},
                           {&dst_mask, std::size_t(r.node_begin) * 4, std::size_t(r.node_count) * 4},
                           {&dst.buffer(), std::size_t(r.node_begin) * 16, std::size_t(r.node_count) * 16}},
                          push, r.node_count, mode == 0 ? "fea_transfer/restrict" : "fea_transfer/prolong_add");
    }
  }

  /// The arrays as TransferOperators: the native twin runs Multigrid's own loops on them.
  TransferOperators view() const {
    return TransferOperators{.fine_nodes = Nf,
                             .coarse_nodes = Nc,
                             .prolong_offsets = prolong.offsets,
                             .prolong_nodes = prolong.nodes,
                             .prolong_weights = prolong.weights,
                             .restrict_offsets = restrict_.offsets,
                             .restrict_nodes = restrict_.nodes,
                             .restrict_weights = restrict_.weights,
                             .fine_mask = fine_mask,
                             .coarse_mask = coarse_mask};
  }
};

FeaTransfer::FeaTransfer(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
FeaTransfer::~FeaTransfer() = default;
FeaTransfer::FeaTransfer(FeaTransfer&&) noexcept = default;
FeaTransfer& FeaTransfer::operator=(FeaTransfer&&) noexcept = default;

FeaTransfer FeaTransfer::create(const TransferOperators& ops, const StiffnessKernelOptions& options) {
  if (ops.fine_nodes == 0 || ops.coarse_nodes == 0)
    throw InputError("fea_transfer: fine_nodes = " + std::to_string(ops.fine_nodes) +
                     ", coarse_nodes = " + std::to_string(ops.coarse_nodes) + " (both must be positive)");
  if (ops.fine_nodes >= kNone - kGrain || ops.coarse_nodes >= kNone - kGrain)
    throw InputError("fea_transfer: the levels exceed 32-bit indexing");
  auto impl = std::make_unique<Impl>();
  impl->Nf = ops.fine_nodes;
  impl->Nc = ops.coarse_nodes;
  impl->prolong =
      copyCsr("prolongation", ops.prolong_offsets, ops.prolong_nodes, ops.prolong_weights, impl->Nf, impl->Nc);
  impl->restrict_ =
      copyCsr("restriction", ops.restrict_offsets, ops.restrict_nodes, ops.restrict_weights, impl->Nc, impl->Nf);
  impl->fine_mask = copyMask("fine_mask", ops.fine_mask, impl->Nf);
  impl->coarse_mask = copyMask("coarse_mask", ops.coarse_mask, impl->Nc);
  std::shared_ptr<gpu::Context> context;
  if (options.backend != gpu::Backend::Cpu) context = gpu::sharedContext();
  impl->backend = gpu::resolveBackend(options.backend, context ? &context->device() : nullptr);
  if (impl->backend == gpu::Backend::Gpu) {
    impl->context = std::move(context);
    impl->buildGpu(options.max_binding_bytes);
  }
  return FeaTransfer(std::move(impl));
}

FeaTransfer FeaTransfer::between(const MultigridLevel& fine, const MultigridLevel& coarse,
                                 const StiffnessKernelOptions& options) {
  if (!fine.op || !coarse.op)
    throw InputError("fea_transfer: the levels have no operators yet (call Multigrid::setConstraints first)");
  if (fine.prolong_offsets.size() != fine.hex.nodeCount() + 1 ||
      coarse.restrict_offsets.size() != coarse.hex.nodeCount() + 1)
    throw InputError("fea_transfer: `coarse` is not the level below `fine` (their transfers do not match)");
  const TransferOperators ops = transferOperators(fine, coarse);
  return create(ops, options);
}

gpu::Backend FeaTransfer::backend() const { return impl_->backend; }
std::size_t FeaTransfer::fineNodes() const { return impl_->Nf; }
std::size_t FeaTransfer::coarseNodes() const { return impl_->Nc; }
std::size_t FeaTransfer::dispatchRanges() const {
  return impl_->backend == gpu::Backend::Gpu ? impl_->gpu_csr[0].ranges.size() + impl_->gpu_csr[1].ranges.size() : 0;
}

void FeaTransfer::restrictResidual(std::span<const float> r_fine, std::span<float> b_coarse) const {
  const Impl& m = *impl_;
  checkSpan(r_fine.size(), 3 * m.Nf, "r_fine");
  checkSpan(b_coarse.size(), 3 * m.Nc, "b_coarse");
  if (m.backend == gpu::Backend::Cpu) return restrictMasked(m.view(), r_fine.data(), b_coarse.data());
  if (!m.vf) m.vf.emplace(*m.context, m.Nf, "fea_transfer/fine"), m.vc.emplace(*m.context, m.Nc, "fea_transfer/coarse");
  uploadNodal(r_fine, *m.vf);
  gpu::CommandRecorder rec(*m.context);
  m.record(rec, 0, *m.vf, *m.vc);
  rec.submitAndWait();
  downloadNodal(*m.vc, b_coarse);
}

void FeaTransfer::prolongAdd(std::span<const float> x_coarse, std::span<float> x_fine) const {
  const Impl& m = *impl_;
  checkSpan(x_coarse.size(), 3 * m.Nc, "x_coarse");
  checkSpan(x_fine.size(), 3 * m.Nf, "x_fine");
  if (m.backend == gpu::Backend::Cpu) return prolongMasked(m.view(), x_coarse.data(), x_fine.data(), ProlongWrite::Add);
  if (!m.vf) m.vf.emplace(*m.context, m.Nf, "fea_transfer/fine"), m.vc.emplace(*m.context, m.Nc, "fea_transfer/coarse");
  uploadNodal(x_coarse, *m.vc);
  uploadNodal(x_fine, *m.vf);
  gpu::CommandRecorder rec(*m.context);
  m.record(rec, 1, *m.vc, *m.vf);
  rec.submitAndWait();
  downloadNodal(*m.vf, x_fine);
}

void FeaTransfer::recordRestrict(gpu::CommandRecorder& rec, const DeviceNodalVector& r_fine,
                                 DeviceNodalVector& b_coarse) const {
  impl_->record(rec, 0, r_fine, b_coarse);
}

void FeaTransfer::recordProlongAdd(gpu::CommandRecorder& rec, const DeviceNodalVector& x_coarse,
                                   DeviceNodalVector& x_fine) const {
  impl_->record(rec, 1, x_coarse, x_fine);
}

}  // namespace castforge::fea
