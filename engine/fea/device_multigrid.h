#pragma once
// @brief The multigrid cycle of fea::Multigrid, device-resident on Vulkan: per level FeaApplyStiffness
// (finest: the material; coarse: the Galerkin element matrices), FeaSmooth with the scalar diagonal and
// the same Chebyshev / damped-Jacobi coefficients, FeaTransfer for restriction and prolongation, the
// coarsest level solved on the host by the Multigrid's own factorization. ElasticitySolver's Vulkan
// backend runs its conjugate gradients around it (docs/fea-solver.md, "Vulkan backend").
//
//   Multigrid mg(buildHexLevel(grid), Material{});
//   mg.setConstraints(load.fixed_mask);
//   DeviceMultigrid dmg(mg);                         // uploads every level (needs a Vulkan device)
//   gpu::CommandRecorder rec(dmg.context());
//   dmg.recordCycle(rec, r, z);                      // z = B r on device nodal vectors (#N float4)
//   dmg.submit(rec);                                 // (the cycle itself submits at each coarsest visit)
//   dmg.cycle(b.data(), x.data());                   // or on host arrays (3 #N floats), like Multigrid::vcycle
//
// The cycle is Multigrid::vcycle's, operation for operation (smoothing steps, corrections per level,
// cycle_index), in fp32. Two differences in how residuals are formed, equal in exact arithmetic:
//   - the native cycle updates r -= A d after each smoothing step and correction; here each smoothing
//     step recomputes r = b - A x (FeaSmooth's step), the first pre-smoothing step from x = 0 uses
//     r = b, and after a correction r = b - A x is recomputed only when another correction follows
//     (the post-smoothing recomputes it anyway): the same number of K applications per level visit;
//   - D^-1 comes from FeaSmooth (the float diagonal blocks' diagonal inverted in double), the native
//     cycle's from ElasticityOperator::diagonal(): they agree to float rounding.
// Sync points: one submit + fence per visit of the coarsest level (download b, LDL^T solve in double on
// the host, upload x), 2^(levels - 2) per cycle with cycle_index 2; everything else stays on the device.
//
// The Multigrid must outlive the object and keep its constraints (rebuild after setConstraints). Not
// thread-safe: one cycle at a time (work vectors are members).

#include <cstddef>
#include <memory>

#include "fea/stiffness_kernels.h"

namespace castforge::gpu {
struct SubmitResult;
}

namespace castforge::fea {

class Multigrid;

struct DeviceMultigridOptions {
  /// Largest storage binding, bytes; 0 = the device's maxStorageBufferRange (tests lower it to
  /// exercise the node ranges of every kernel).
  std::size_t max_binding_bytes = 0;
};

class DeviceMultigrid {
 public:
  /// Uploads every level of `mg` (after setConstraints) to the shared Vulkan context. Throws Error when
  /// there is no Vulkan device or setConstraints was not called.
  explicit DeviceMultigrid(const Multigrid& mg, const DeviceMultigridOptions& options = {});
  ~DeviceMultigrid();
  DeviceMultigrid(const DeviceMultigrid&) = delete;
  DeviceMultigrid& operator=(const DeviceMultigrid&) = delete;

  gpu::Context& context() const;
  std::size_t nodeCount() const;  ///< of the finest level
  /// The finest level's operator on the device (y = A x for the conjugate gradients).
  const FeaApplyStiffness& finestOperator() const;

  /// Records x = B b (one cycle from x = 0) for finest-level device vectors; b's fixed DOFs must be 0
  /// (a conjugate-gradient residual is). b and x must differ. Submits what `rec` holds at each visit of
  /// the coarsest level (the host solve), so the commands recorded before this call run then too.
  void recordCycle(gpu::CommandRecorder& rec, const DeviceNodalVector& b, DeviceNodalVector& x);
  /// One cycle on host arrays (3 #N floats), as Multigrid::vcycle: fixed DOFs of b are ignored.
  void cycle(const float* b, float* x);

  /// Submits `rec` and adds its GPU and wall time to the totals below.
  gpu::SubmitResult submit(gpu::CommandRecorder& rec);
  /// Adds the timings of a submit made elsewhere (FeaVectorOps::dots) to the totals.
  void account(const gpu::SubmitResult& result);
  /// Since construction: summed GPU timestamps of the submits (0 where the queue has none), their
  /// count, and the coarsest-level host work (download, LDL^T solve, upload), ms.
  double gpuMilliseconds() const;
  std::size_t submits() const;
  double coarsestMilliseconds() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace castforge::fea
