#pragma once
// @brief The voxel FEA's inner loops as kernels, each a Vulkan shader with a native (TBB, SIMD) twin:
// matrix-free y = A x (shaders/fea_apply_stiffness.comp), the damped-Jacobi / Chebyshev smoothing
// step (shaders/fea_smooth.comp) and the vector operations of conjugate gradients
// (shaders/fea_vector_ops.comp). Layout, exactness and throughput: docs/fea-kernels.md.
//
//   HexLevel level = buildHexLevel(grid);
//   auto A = FeaApplyStiffness::finest(level, Material{}, load.fixed_mask);  // = E h unitHexStiffness(nu)
//   A.apply(x, y);                                 // y = A x; x, y: 3 #N floats (x, y, z per node)
//   FeaSmooth smoother(A);                         // 3x3 diagonal blocks of A, inverted once
//   smoother.jacobi(b, x, 0.6, 2);                 // two damped-Jacobi sweeps on A x = b
//   auto [lo, hi] = FeaSmooth::chebyshevInterval(smoother.estimateLargestEigenvalue());  // [0.1, 1.1] lambda
//   smoother.chebyshev(b, x, lo, hi, 3);           // or three Chebyshev steps
//
// The operator is that of fea::ElasticityOperator: A = M K M + (I - M), K = sum_e K_e, M = diag(1 on
// free DOFs, 0 on fixed ones); so y = K_ff x_f on free DOFs and y_c = x_c on fixed ones.
//   - finest level: K_e = level.element_scale[e] * element_matrix (element_matrix = E h K_unit);
//   - coarse level: K_e = the 24x24 matrix of element e (576 floats per element, row-major).
// Arithmetic is fp32 on both backends (the matrix rounded to float once); both agree with the
// assembled double matrix to < 1e-6 relative (norm-wise; tested to 1e-5), not bit for bit.
//
// Device-resident use (a GPU conjugate-gradient or multigrid cycle): nodal vectors live on the device
// as #N float4 (x, y, z, 0), `record*` methods add dispatches to a CommandRecorder, one submit runs them.

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>
#include <utility>
#include <vector>

#include "fea/voxel_grid.h"
#include "gpu/backend.h"
#include "gpu/buffer.h"
#include "gpu/types.h"

namespace castforge::gpu {
class CommandRecorder;
class Context;
struct SubmitResult;
}  // namespace castforge::gpu

namespace castforge::fea {

/// A nodal vector on the device: #N float4 (x, y, z, 0), one vec4 load per node in the shaders.
using DeviceNodalVector = gpu::DeviceArray<gpu::Float4>;

/// Uploads 3 #N floats (x, y, z per node) into `v` (#N float4, w = 0).
void uploadNodal(std::span<const float> xyz, DeviceNodalVector& v);
/// Downloads `v` into 3 #N floats.
void downloadNodal(const DeviceNodalVector& v, std::span<float> xyz);

struct StiffnessKernelOptions {
  gpu::Backend backend = gpu::Backend::Auto;
  /// Largest storage binding the Vulkan path makes, bytes; 0 = the device's maxStorageBufferRange.
  /// Arrays beyond it are bound in node ranges (one dispatch per range). Tests lower it.
  std::size_t max_binding_bytes = 0;
};

/// y = A x on one level, matrix-free. The level's data is copied (or moved) in: `level` need not
/// outlive the object. Not thread-safe: one call at a time per object (it reuses scratch vectors).
class FeaApplyStiffness {
 public:
  /// The finest level: K_e = level.element_scale[e] * element_matrix (symmetric, e.g. E h K_unit).
  /// `fixed_mask`: #N bits (bit d = DOF d of the node is held) or empty (all free). Throws
  /// InputError for sizes that do not match the level, non-finite or non-symmetric input.
  static FeaApplyStiffness finest(const HexLevel& level, const Eigen::Matrix<double, 24, 24>& element_matrix,
                                  std::span<const uint8_t> fixed_mask, const StiffnessKernelOptions& options = {});
  /// The finest level of `material`: element_matrix = E h unitHexStiffness(nu), h = level.element_size_mm.
  static FeaApplyStiffness finest(const HexLevel& level, const Material& material, std::span<const uint8_t> fixed_mask,
                                  const StiffnessKernelOptions& options = {});
  /// A coarse level: `element_matrices` #M x 576 floats, row-major 24x24 per element (symmetric).
  static FeaApplyStiffness coarse(const HexLevel& level, std::vector<float> element_matrices,
                                  std::span<const uint8_t> fixed_mask, const StiffnessKernelOptions& options = {});
  ~FeaApplyStiffness();
  FeaApplyStiffness(FeaApplyStiffness&&) noexcept;
  FeaApplyStiffness& operator=(FeaApplyStiffness&&) noexcept;

  gpu::Backend backend() const;
  bool isCoarse() const;
  std::size_t nodeCount() const;
  std::size_t dofCount() const { return 3 * nodeCount(); }
  const std::vector<uint8_t>& fixedMask() const;

  /// y = A x; x and y hold dofCount() floats and must not overlap. On the Vulkan backend this
  /// uploads x, runs and downloads y (device vectors kept between calls).
  void apply(std::span<const float> x, std::span<float> y) const;
  /// r = b - A x (r may alias b, not x).
  void residual(std::span<const float> b, std::span<const float> x, std::span<float> r) const;
  /// #N x 9: the 3x3 diagonal block of A at each node, row-major (identity rows/columns at fixed DOFs).
  const std::vector<float>& diagonalBlocks() const;
  /// Vulkan backend only: records y = A x, or y = b - A x when `b` is given, into `rec`. All vectors
  /// have nodeCount() entries; y must differ from x and b.
  void record(gpu::CommandRecorder& rec, const DeviceNodalVector& x, DeviceNodalVector& y,
              const DeviceNodalVector* b = nullptr) const;
  /// Vulkan backend only: the context the device vectors must belong to.
  gpu::Context& context() const;
  /// Vulkan backend: node ranges per application (1 unless an array exceeds the binding limit; one
  /// dispatch per range and path). 0 on the native backend.
  std::size_t dispatchRanges() const;

  struct Impl;
  const Impl& impl() const { return *impl_; }

 private:
  explicit FeaApplyStiffness(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

/// Which D the smoother divides by: the 3x3 diagonal block of A at each node (block Jacobi) or A's
/// scalar diagonal (point Jacobi, what fea::Multigrid's native smoothers use).
enum class SmootherDiagonal { Block, Scalar };

/// One smoothing step of A x = b:
///   r = b - A x,   p = omega D^-1 r + beta p   (beta = 0: p = omega D^-1 r, p's old value unread),
///   x = x + p.
/// Damped Jacobi is beta = 0 with a fixed omega; Chebyshev takes omega_k, beta_k from
/// chebyshevCoefficients. On fixed DOFs D^-1 is 1 (A's identity rows). The native backend fuses the
/// step into one pass; the Vulkan one runs fea_apply_stiffness (residual mode) then fea_smooth.
class FeaSmooth {
 public:
  /// Inverts D of `op` (in double, rounded to float). `op` must outlive the smoother and its backend
  /// is used. Throws Error when a block (or diagonal entry) is not positive definite.
  explicit FeaSmooth(const FeaApplyStiffness& op, SmootherDiagonal diagonal = SmootherDiagonal::Block);
  ~FeaSmooth();

  /// #N x 9: D^-1 per node, row-major (diagonal for SmootherDiagonal::Scalar).
  const std::vector<float>& inverseDiagonalBlocks() const;

  /// One step (the update above) on host arrays: b, x, p hold dofCount() floats.
  void step(std::span<const float> b, std::span<float> x, std::span<float> p, float omega, float beta) const;
  /// `steps` damped-Jacobi steps (beta = 0).
  void jacobi(std::span<const float> b, std::span<float> x, float omega, int steps) const;
  /// `steps` Chebyshev steps for the eigenvalues of D^-1 A in [lambda_min, lambda_max].
  void chebyshev(std::span<const float> b, std::span<float> x, double lambda_min, double lambda_max, int steps) const;

  /// (omega_k, beta_k), k = 0..steps-1, of Chebyshev smoothing on [lambda_min, lambda_max]
  /// (0 < lambda_min < lambda_max): theta = (max + min) / 2, delta = (max - min) / 2, sigma = theta /
  /// delta, rho_0 = 1 / sigma; step 0: omega = 1 / theta, beta = 0; step k: rho_k = 1 / (2 sigma -
  /// rho_{k-1}), omega = 2 rho_k / delta, beta = rho_k rho_{k-1}.
  static std::vector<std::pair<float, float>> chebyshevCoefficients(double lambda_min, double lambda_max, int steps);
  /// The smoothing interval for a largest-eigenvalue estimate l: [lower l, upper l] (the defaults are
  /// fea::MultigridOptions' chebyshev_lower / chebyshev_upper).
  static std::pair<double, double> chebyshevInterval(double lambda_max_estimate, double lower = 0.1,
                                                     double upper = 1.1);
  /// Largest eigenvalue of D^-1 A by power iteration from a fixed pseudo-random start (seeded), on
  /// this backend. A lower estimate (within a few % after ~20 iterations).
  double estimateLargestEigenvalue(int iterations = 20, uint64_t seed = 1) const;

  /// Vulkan backend only: records one step; `r` is scratch (nodeCount() entries).
  void recordStep(gpu::CommandRecorder& rec, const DeviceNodalVector& b, DeviceNodalVector& x, DeviceNodalVector& p,
                  DeviceNodalVector& r, float omega, float beta) const;
  /// Vulkan backend only: records the step's update alone for a residual `r` already at hand
  /// (p = omega D^-1 r + beta p, x += p; no K application). With x = 0, r = b it is the first step
  /// from a zero guess (a multigrid cycle's pre-smoothing); `r` may be `b` then.
  void recordUpdate(gpu::CommandRecorder& rec, const DeviceNodalVector& r, DeviceNodalVector& x, DeviceNodalVector& p,
                    float omega, float beta) const;

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

/// The vector operations of a conjugate-gradient loop on device nodal vectors (Vulkan).
class FeaVectorOps {
 public:
  explicit FeaVectorOps(gpu::Context& context);
  ~FeaVectorOps();

  /// y = a x + y.
  void recordAxpy(gpu::CommandRecorder& rec, float a, const DeviceNodalVector& x, DeviceNodalVector& y) const;
  /// y = x + a y.
  void recordXpay(gpu::CommandRecorder& rec, const DeviceNodalVector& x, float a, DeviceNodalVector& y) const;
  /// y = B x with #N 3x3 blocks B uploaded by `uploadBlocks` (e.g. D^-1: block-Jacobi preconditioning).
  void recordBlockMultiply(gpu::CommandRecorder& rec, const gpu::DeviceArray<gpu::Float4>& blocks,
                           const DeviceNodalVector& x, DeviceNodalVector& y) const;
  /// #N x 9 row-major blocks -> the device layout recordBlockMultiply reads (3 float4 rows per node).
  gpu::DeviceArray<gpu::Float4> uploadBlocks(std::span<const float> blocks) const;
  /// sum over nodes of dot(a.xyz, b.xyz): float partial sums per workgroup, added in double on the
  /// host. Submits what `rec` holds, then the dot, and waits.
  double dot(gpu::CommandRecorder& rec, const DeviceNodalVector& a, const DeviceNodalVector& b) const;
  /// Several dots in one submit (what `rec` holds, then one dot dispatch per pair). `submit`, when
  /// given, receives the submit's timings.
  std::vector<double> dots(gpu::CommandRecorder& rec,
                           std::span<const std::pair<const DeviceNodalVector*, const DeviceNodalVector*>> pairs,
                           gpu::SubmitResult* submit = nullptr) const;

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

}  // namespace castforge::fea
