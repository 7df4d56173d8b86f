#pragma once
// @brief The grid transfers of the multigrid cycle as a kernel (shaders/fea_transfer.comp) with a native
// TBB twin: restriction b_c = P~^T r_f and prolongation-add x_f += P~ x_c, P~ = M_f P the masked
// trilinear prolongation of fea::Multigrid (multigrid.h, "Transfers"). docs/fea-kernels.md.
//
//   Multigrid mg(buildHexLevel(grid), Material{});
//   mg.setConstraints(load.fixed_mask);
//   FeaTransfer t = FeaTransfer::between(mg.level(0), mg.level(1));   // copies the CSR and the masks
//   t.restrictResidual(r_fine, b_coarse);     // host arrays, 3 #N floats (x, y, z per node)
//   t.prolongAdd(x_coarse, x_fine);
//   // device-resident (Vulkan backend), vectors #N float4:
//   t.recordRestrict(rec, r_f, b_c);  t.recordProlongAdd(rec, x_c, x_f);
//
// Definitions (the same float arithmetic as Multigrid's own cycle, sums in CSR order):
//   restriction  b_c[m] = Mc_m sum_k w_k Mf_{n_k} r_f[n_k],  k over the restriction CSR row of coarse node m
//   prolongation x_f[n] += Mf_n sum_k w_k x_c[m_k],           k over the prolongation CSR row of fine node n
// Mf, Mc zero the fixed components (LoadCase bits) of the fine / coarse node.

#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>

#include "fea/multigrid.h"  // TransferOperators
#include "fea/stiffness_kernels.h"

namespace castforge::fea {

class FeaTransfer {
 public:
  /// Copies the arrays (the views need not outlive the object). Throws InputError for sizes,
  /// offsets or node indices that do not fit the node counts, or non-finite weights.
  static FeaTransfer create(const TransferOperators& ops, const StiffnessKernelOptions& options = {});
  /// Between level l (`fine`) and l + 1 (`coarse`) of a Multigrid after setConstraints (masks of their
  /// operators). Throws InputError when a level has no operator yet or is not the next coarser one.
  static FeaTransfer between(const MultigridLevel& fine, const MultigridLevel& coarse,
                             const StiffnessKernelOptions& options = {});
  ~FeaTransfer();
  FeaTransfer(FeaTransfer&&) noexcept;
  FeaTransfer& operator=(FeaTransfer&&) noexcept;

  gpu::Backend backend() const;
  std::size_t fineNodes() const;
  std::size_t coarseNodes() const;

  /// b_c = P~^T r_f: r_f 3 fineNodes() floats, b_c 3 coarseNodes() floats (overwritten).
  void restrictResidual(std::span<const float> r_fine, std::span<float> b_coarse) const;
  /// x_f += P~ x_c.
  void prolongAdd(std::span<const float> x_coarse, std::span<float> x_fine) const;

  /// Vulkan backend only: record the same on device nodal vectors (of the context of
  /// gpu::sharedContext(), which the stiffness kernels use too).
  void recordRestrict(gpu::CommandRecorder& rec, const DeviceNodalVector& r_fine, DeviceNodalVector& b_coarse) const;
  void recordProlongAdd(gpu::CommandRecorder& rec, const DeviceNodalVector& x_coarse, DeviceNodalVector& x_fine) const;
  /// Vulkan backend: node ranges of the restriction and of the prolongation (1 each unless an array
  /// exceeds the binding limit). 0 on the native backend.
  std::size_t dispatchRanges() const;

  struct Impl;

 private:
  explicit FeaTransfer(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace castforge::fea
