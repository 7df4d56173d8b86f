#include "fea/stiffness_kernels.h"

// The facade of the FEA kernels: every input is checked here, once, and what both backends share is
// computed here (the element matrix in float and its neighbour sums, the diagonal blocks of A and
// their inverses, the Chebyshev coefficients); detail/stiffness_backend.h is the interface the
// native (stiffness_native.cpp) and Vulkan (stiffness_vulkan.cpp) backends implement.

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <random>
#include <string>

#include "core/error.h"
#include "core/random.h"
#include "core/text.h"
#include "fea/detail/stiffness_backend.h"
#include "gpu/context.h"

namespace castforge::fea {

using detail::kMatrixFloats;
using detail::kNodeGrain;
using detail::kPairs;
using detail::throwSizeMismatch;

namespace detail {

void throwSizeMismatch(const char* what, std::size_t got, std::size_t expected, const char* per) {
  throw InputError("fea kernels: " + std::string(what) + " has " + std::to_string(got) + " entries, expected " +
                   std::to_string(expected) + " (" + per + ")");
}

void StiffnessBackend::record(gpu::CommandRecorder&, const DeviceNodalVector&, DeviceNodalVector&,
                              const DeviceNodalVector*) const {
  throw Error("fea_apply_stiffness: record needs the Vulkan backend (this operator runs native)");
}
gpu::Context& StiffnessBackend::context() const {
  throw Error("fea_apply_stiffness: context needs the Vulkan backend (this operator runs native)");
}
void SmoothBackend::recordUpdate(gpu::CommandRecorder&, const DeviceNodalVector&, DeviceNodalVector&,
                                 DeviceNodalVector&, float, float) const {
  throw Error("fea_smooth: recordUpdate needs the Vulkan backend (this smoother runs native)");
}
void SmoothBackend::recordStep(gpu::CommandRecorder&, const DeviceNodalVector&, DeviceNodalVector&,
                               DeviceNodalVector&, DeviceNodalVector&, float, float) const {
  throw Error("fea_smooth: recordStep needs the Vulkan backend (this smoother runs native)");
}

}  // namespace detail

namespace {


void checkLevel(const HexLevel& level) {
  const std::size_t M = level.elementCount(), N = level.nodeCount();
  if (M == 0 || N == 0) throw InputError("fea kernels: the level has no elements");
  if (N >= kNone - kNodeGrain || M >= kNone) throw InputError("fea kernels: the level exceeds 32-bit indexing");
  if (level.element_nodes.size() != 8 * M)
    throwSizeMismatch("element_nodes", level.element_nodes.size(), 8 * M, "8 per element");
  if (level.node_elements.size() != 8 * N) throwSizeMismatch("node_elements", level.node_elements.size(), 8 * N, "8 per node");
  // The kernels gather through node_elements and rely on "node n is corner c of node_elements[8n + c]".
  for (std::size_t e = 0; e < M; ++e)
    for (int c = 0; c < 8; ++c) {
      const uint32_t n = level.element_nodes[8 * e + c];
      if (n >= N || level.node_elements[8 * std::size_t(n) + c] != e)
        throw InputError("fea kernels: element " + std::to_string(e) + " corner " + std::to_string(c) + " names node " +
                         std::to_string(n) + ", whose node_elements do not name it back");
    }
  for (std::size_t i = 0; i < 8 * N; ++i)
    if (level.node_elements[i] != kNone && level.node_elements[i] >= M)
      throw InputError("fea kernels: node_elements[" + std::to_string(i) +
                       "] = " + std::to_string(level.node_elements[i]) + " is not an element index");
}

std::vector<uint8_t> checkMask(std::span<const uint8_t> mask, std::size_t N) {
  if (mask.empty()) return std::vector<uint8_t>(N, 0);
  if (mask.size() != N) throwSizeMismatch("fixed_mask", mask.size(), N, "one per node, or none");
  std::vector<uint8_t> m(mask.begin(), mask.end());
  for (std::size_t n = 0; n < N; ++n)
    if (m[n] > 7)
      throw InputError("fea kernels: fixed_mask[" + std::to_string(n) + "] = " + std::to_string(int(m[n])) +
                       " has bits beyond x, y, z (expected 0..7)");
  return m;
}

void checkSymmetric(const float* k, const char* what, std::size_t index) {
  for (int i = 0; i < 24; ++i)
    for (int j = 0; j < 24; ++j) {
      const float a = k[24 * i + j], b = k[24 * j + i];
      if (!std::isfinite(a))
        throw InputError(std::string("fea kernels: ") + what + " " + std::to_string(index) +
                         " has a non-finite entry (" + std::to_string(i) + ", " + std::to_string(j) + ")");
      if (std::fabs(a - b) > 1e-5f * (std::fabs(a) + std::fabs(b)) + 1e-30f)
        throw InputError(std::string("fea kernels: ") + what + " " + std::to_string(index) + " is not symmetric: (" +
                         std::to_string(i) + ", " + std::to_string(j) + ") = " + formatNumber(a) + ", transposed " +
                         formatNumber(b));
    }
}

/// S27 from K: per neighbour t the sum of the 3x3 blocks K[c rows][d columns] of its (c, d) pairs.
void computeNeighborBlocks(detail::StiffnessData& data) {
  for (int t = 0; t < 27; ++t)
    for (int q = 0; q < kPairs.count[t]; ++q)
      for (int a = 0; a < 3; ++a)
        for (int c = 0; c < 3; ++c)
          data.S27[9 * t + 3 * a + c] += data.K[24 * (3 * kPairs.c[t][q] + a) + 3 * kPairs.d[t][q] + c];
}

/// The 3x3 diagonal blocks of A: per node the sum over its elements of the corner's block (element
/// matrix: the finest level's, scaled per element; else `matrices`, #M x 576), identity rows and
/// columns at fixed DOFs.
std::vector<float> diagonalBlocksOf(const HexLevel& level, const detail::StiffnessData& data,
                                    const Eigen::Matrix<double, 24, 24>* element_matrix,
                                    const std::vector<float>& matrices) {
  const std::size_t N = data.N;
  const bool coarse = data.coarse;
  const std::vector<uint8_t>& mask = data.mask;
  std::vector<float> diagonal(9 * N, 0.0f);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, N, 4096), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t n = r.begin(); n < r.end(); ++n) {
      Eigen::Matrix3d D = Eigen::Matrix3d::Zero();
      for (int c = 0; c < 8; ++c) {
        const uint32_t e = level.node_elements[8 * n + c];
        if (e == kNone) continue;
        for (int a = 0; a < 3; ++a)
          for (int b = 0; b < 3; ++b)
            D(a, b) += coarse ? double(matrices[kMatrixFloats * e + 24 * (3 * c + a) + 3 * c + b])
                              : double(level.element_scale[e]) * (*element_matrix)(3 * c + a, 3 * c + b);
      }
      for (int a = 0; a < 3; ++a)
        if (mask[n] >> a & 1) {
          D.row(a).setZero();
          D.col(a).setZero();
          D(a, a) = 1;
        }
      for (int a = 0; a < 3; ++a)
        for (int b = 0; b < 3; ++b) diagonal[9 * n + 3 * a + b] = float(D(a, b));
    }
  });
  return diagonal;
}

std::shared_ptr<gpu::Context> resolve(gpu::Backend requested, gpu::Backend& resolved) {
  std::shared_ptr<gpu::Context> context;
  if (requested != gpu::Backend::Cpu) context = gpu::sharedContext();
  resolved = gpu::resolveBackend(requested, context ? &context->device() : nullptr);
  return resolved == gpu::Backend::Gpu ? context : nullptr;
}

void checkSpan(std::size_t got, std::size_t dofs, const char* what) {
  if (got != dofs) throwSizeMismatch(what, got, dofs, "3 per node");
}

void checkDeviceVectors(std::size_t N, const char* kernel, std::initializer_list<const DeviceNodalVector*> vectors) {
  for (const DeviceNodalVector* v : vectors)
    if (v && v->size() != N)
      throw InputError(std::string(kernel) + ": device vectors must have " + std::to_string(N) +
                       " entries (one per node)");
}

}  // namespace

// =====================================================================================================
// FeaApplyStiffness
// =====================================================================================================

struct FeaApplyStiffness::Impl {
  detail::StiffnessData data;
  gpu::Backend backend = gpu::Backend::Cpu;
  std::vector<float> diagonal;  // #N x 9
  std::unique_ptr<detail::StiffnessBackend> kernels;

  /// The backend `options` asks for, built on `level` (the checked data and diagonal at hand).
  void build(const HexLevel& level, std::vector<float> matrices, const StiffnessKernelOptions& options) {
    auto context = resolve(options.backend, backend);
    kernels = context ? detail::makeVulkanStiffness(level, data, std::move(matrices), *context, options.max_binding_bytes)
                      : detail::makeNativeStiffness(level, data, std::move(matrices));
  }
};

FeaApplyStiffness::FeaApplyStiffness(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
FeaApplyStiffness::~FeaApplyStiffness() = default;
FeaApplyStiffness::FeaApplyStiffness(FeaApplyStiffness&&) noexcept = default;
FeaApplyStiffness& FeaApplyStiffness::operator=(FeaApplyStiffness&&) noexcept = default;

FeaApplyStiffness FeaApplyStiffness::finest(const HexLevel& level, const Eigen::Matrix<double, 24, 24>& element_matrix,
                                            std::span<const uint8_t> fixed_mask,
                                            const StiffnessKernelOptions& options) {
  checkLevel(level);
  auto impl = std::make_unique<Impl>();
  detail::StiffnessData& d = impl->data;
  d.N = level.nodeCount();
  d.M = level.elementCount();
  d.coarse = false;
  d.mask = checkMask(fixed_mask, d.N);
  if (level.element_scale.size() != d.M)
    throwSizeMismatch("element_scale", level.element_scale.size(), d.M, "one per element");
  for (std::size_t e = 0; e < d.M; ++e)
    if (!(level.element_scale[e] > 0) || !std::isfinite(level.element_scale[e]))
      throw InputError("fea kernels: element_scale[" + std::to_string(e) +
                       "] = " + formatNumber(level.element_scale[e]) + " is not a positive number");
  for (int i = 0; i < 24; ++i)
    for (int j = 0; j < 24; ++j) d.K[24 * i + j] = float(element_matrix(i, j));
  checkSymmetric(d.K, "element_matrix", 0);
  computeNeighborBlocks(d);
  impl->diagonal = diagonalBlocksOf(level, d, &element_matrix, {});
  impl->build(level, {}, options);
  return FeaApplyStiffness(std::move(impl));
}

FeaApplyStiffness FeaApplyStiffness::finest(const HexLevel& level, const Material& material,
                                            std::span<const uint8_t> fixed_mask,
                                            const StiffnessKernelOptions& options) {
  if (!(material.youngs_modulus_mpa > 0) || !std::isfinite(material.youngs_modulus_mpa) ||
      !(material.poisson_ratio > -1 && material.poisson_ratio < 0.5))
    throw InputError("fea kernels: material " + material.name +
                     " has E = " + formatNumber(material.youngs_modulus_mpa) +
                     " MPa and nu = " + formatNumber(material.poisson_ratio) + " (expected E > 0, -1 < nu < 0.5)");
  if (!(level.element_size_mm > 0) || !std::isfinite(level.element_size_mm))
    throw InputError("fea kernels: element_size_mm = " + formatNumber(level.element_size_mm) +
                     " is not a positive number");
  const Eigen::Matrix<double, 24, 24> Ke =
      material.youngs_modulus_mpa * level.element_size_mm * unitHexStiffness(material.poisson_ratio);
  return finest(level, Ke, fixed_mask, options);
}

FeaApplyStiffness FeaApplyStiffness::coarse(const HexLevel& level, std::vector<float> element_matrices,
                                            std::span<const uint8_t> fixed_mask,
                                            const StiffnessKernelOptions& options) {
  checkLevel(level);
  auto impl = std::make_unique<Impl>();
  detail::StiffnessData& d = impl->data;
  d.N = level.nodeCount();
  d.M = level.elementCount();
  d.coarse = true;
  d.mask = checkMask(fixed_mask, d.N);
  if (element_matrices.size() != kMatrixFloats * d.M)
    throwSizeMismatch("element_matrices", element_matrices.size(), kMatrixFloats * d.M, "576 per element");
  for (std::size_t e = 0; e < d.M; ++e) checkSymmetric(&element_matrices[kMatrixFloats * e], "element matrix", e);
  impl->diagonal = diagonalBlocksOf(level, d, nullptr, element_matrices);
  impl->build(level, std::move(element_matrices), options);
  return FeaApplyStiffness(std::move(impl));
}

gpu::Backend FeaApplyStiffness::backend() const { return impl_->backend; }
bool FeaApplyStiffness::isCoarse() const { return impl_->data.coarse; }
std::size_t FeaApplyStiffness::nodeCount() const { return impl_->data.N; }
const std::vector<uint8_t>& FeaApplyStiffness::fixedMask() const { return impl_->data.mask; }
const std::vector<float>& FeaApplyStiffness::diagonalBlocks() const { return impl_->diagonal; }
gpu::Context& FeaApplyStiffness::context() const { return impl_->kernels->context(); }
std::size_t FeaApplyStiffness::dispatchRanges() const { return impl_->kernels->dispatchRanges(); }

void FeaApplyStiffness::record(gpu::CommandRecorder& rec, const DeviceNodalVector& x, DeviceNodalVector& y,
                               const DeviceNodalVector* b) const {
  if (impl_->backend != gpu::Backend::Gpu) impl_->kernels->record(rec, x, y, b);  // throws: native
  checkDeviceVectors(nodeCount(), "fea_apply_stiffness", {&x, &y, b});
  if (&x.buffer() == &y.buffer() || (b && &b->buffer() == &y.buffer()))
    throw InputError("fea_apply_stiffness: y must be a different vector from x and b");
  impl_->kernels->record(rec, x, y, b);
}

void FeaApplyStiffness::apply(std::span<const float> x, std::span<float> y) const {
  checkSpan(x.size(), dofCount(), "x");
  checkSpan(y.size(), dofCount(), "y");
  impl_->kernels->apply(x.data(), y.data());
}

void FeaApplyStiffness::residual(std::span<const float> b, std::span<const float> x, std::span<float> r) const {
  checkSpan(b.size(), dofCount(), "b");
  checkSpan(x.size(), dofCount(), "x");
  checkSpan(r.size(), dofCount(), "r");
  impl_->kernels->residual(b.data(), x.data(), r.data());
}

// =====================================================================================================
// FeaSmooth
// =====================================================================================================

struct FeaSmooth::Impl {
  const FeaApplyStiffness* op = nullptr;
  SmootherDiagonal diagonal = SmootherDiagonal::Block;
  std::size_t N = 0;
  std::vector<float> dinv;  // #N x 9
  std::unique_ptr<detail::SmoothBackend> kernels;
  mutable std::vector<float> scratch_p;  // p of jacobi() / chebyshev(): kept, fresh memory is slow to touch

  /// Runs the steps (omega_k, beta_k) on host arrays.
  void run(std::span<const float> b, std::span<float> x, std::span<float> p,
           const std::vector<std::pair<float, float>>& steps) const {
    const std::size_t dofs = 3 * N;
    checkSpan(b.size(), dofs, "b");
    checkSpan(x.size(), dofs, "x");
    checkSpan(p.size(), dofs, "p");
    if (steps.empty()) return;
    kernels->run(b.data(), x.data(), p.data(), steps);
  }
};

FeaSmooth::FeaSmooth(const FeaApplyStiffness& op, SmootherDiagonal diagonal) : impl_(std::make_unique<Impl>()) {
  auto& m = *impl_;
  m.op = &op;
  m.diagonal = diagonal;
  m.N = op.nodeCount();
  const std::vector<float>& D = op.diagonalBlocks();
  m.dinv.resize(9 * m.N);
  for (std::size_t n = 0; n < m.N; ++n) {
    Eigen::Matrix3d d;
    for (int a = 0; a < 3; ++a)
      for (int c = 0; c < 3; ++c)
        d(a, c) = diagonal == SmootherDiagonal::Block || a == c ? double(D[9 * n + 3 * a + c]) : 0.0;
    Eigen::Matrix3d inv;
    bool invertible = false;
    double det = 0;
    d.computeInverseAndDetWithCheck(inv, det, invertible, 1e-300);
    if (!invertible || !inv.allFinite() || !(det > 0))
      throw Error("fea_smooth: the diagonal block of node " + std::to_string(n) + " has determinant " +
                  formatNumber(det) + " (expected a positive definite block)");
    for (int a = 0; a < 3; ++a)
      for (int c = 0; c < 3; ++c) m.dinv[9 * n + 3 * a + c] = float(inv(a, c));
  }
  m.kernels = op.impl().kernels->makeSmoother(m.dinv);
}

FeaSmooth::~FeaSmooth() = default;

const std::vector<float>& FeaSmooth::inverseDiagonalBlocks() const { return impl_->dinv; }

void FeaSmooth::step(std::span<const float> b, std::span<float> x, std::span<float> p, float omega, float beta) const {
  impl_->run(b, x, p, {{omega, beta}});
}

void FeaSmooth::jacobi(std::span<const float> b, std::span<float> x, float omega, int steps) const {
  if (steps < 0) throw InputError("fea_smooth: steps = " + std::to_string(steps) + " must be >= 0");
  impl_->scratch_p.resize(3 * impl_->N);  // beta = 0: not read
  impl_->run(b, x, impl_->scratch_p, std::vector<std::pair<float, float>>(std::size_t(steps), {omega, 0.0f}));
}

void FeaSmooth::chebyshev(std::span<const float> b, std::span<float> x, double lambda_min, double lambda_max,
                          int steps) const {
  impl_->scratch_p.resize(3 * impl_->N);  // step 0 has beta = 0: not read
  impl_->run(b, x, impl_->scratch_p, chebyshevCoefficients(lambda_min, lambda_max, steps));
}

std::vector<std::pair<float, float>> FeaSmooth::chebyshevCoefficients(double lambda_min, double lambda_max, int steps) {
  if (!(lambda_min > 0) || !(lambda_max > lambda_min) || !std::isfinite(lambda_max))
    throw InputError("fea_smooth: the Chebyshev interval [" + formatNumber(lambda_min) + ", " +
                     formatNumber(lambda_max) + "] must satisfy 0 < min < max");
  if (steps < 0) throw InputError("fea_smooth: steps = " + std::to_string(steps) + " must be >= 0");
  const double theta = 0.5 * (lambda_max + lambda_min), delta = 0.5 * (lambda_max - lambda_min);
  const double sigma = theta / delta;
  double rho = 1.0 / sigma;
  std::vector<std::pair<float, float>> c;
  for (int k = 0; k < steps; ++k) {
    if (k == 0) {
      c.emplace_back(float(1.0 / theta), 0.0f);
    } else {
      const double next = 1.0 / (2.0 * sigma - rho);
      c.emplace_back(float(2.0 * next / delta), float(next * rho));
      rho = next;
    }
  }
  return c;
}

std::pair<double, double> FeaSmooth::chebyshevInterval(double lambda_max_estimate, double lower, double upper) {
  if (!(lambda_max_estimate > 0) || !(lower > 0) || !(upper > lower) || !std::isfinite(upper * lambda_max_estimate))
    throw InputError("fea_smooth: need a positive eigenvalue estimate and 0 < lower < upper (got " +
                     formatNumber(lambda_max_estimate) + ", " + formatNumber(lower) + ", " + formatNumber(upper) + ")");
  return {lower * lambda_max_estimate, upper * lambda_max_estimate};
}

double FeaSmooth::estimateLargestEigenvalue(int iterations, uint64_t seed) const {
  if (iterations < 1) throw InputError("fea_smooth: iterations = " + std::to_string(iterations) + " must be >= 1");
  const auto& m = *impl_;
  const std::size_t dofs = 3 * m.N;
  std::mt19937_64 rng(seed);
  std::vector<float> v(dofs), w(dofs);
  for (float& e : v) e = float(unitInterval(rng) - 0.5);
  double lambda = 0;
  for (int it = 0; it < iterations; ++it) {
    m.op->apply(v, w);
    // Rayleigh quotient of D^-1 A in the D inner product: (v . A v) / (v . D v).
    const std::vector<float>& D = m.op->diagonalBlocks();
    double vav = 0, vdv = 0, norm = 0;
    for (std::size_t n = 0; n < m.N; ++n)
      for (int a = 0; a < 3; ++a) {
        double dv = 0;
        for (int c = 0; c < 3; ++c)
          if (m.diagonal == SmootherDiagonal::Block || c == a) dv += double(D[9 * n + 3 * a + c]) * v[3 * n + c];
        vav += double(v[3 * n + a]) * w[3 * n + a];
        vdv += double(v[3 * n + a]) * dv;
      }
    lambda = vav / vdv;
    // v = D^-1 A v, normalized.
    for (std::size_t n = 0; n < m.N; ++n)
      for (int a = 0; a < 3; ++a) {
        double z = 0;
        for (int c = 0; c < 3; ++c) z += double(m.dinv[9 * n + 3 * a + c]) * w[3 * n + c];
        v[3 * n + a] = float(z);
        norm += z * z;
      }
    const double s = 1.0 / std::sqrt(norm);
    for (float& e : v) e = float(e * s);
  }
  return lambda;
}

void FeaSmooth::recordStep(gpu::CommandRecorder& rec, const DeviceNodalVector& b, DeviceNodalVector& x,
                           DeviceNodalVector& p, DeviceNodalVector& r, float omega, float beta) const {
  const auto& m = *impl_;
  if (m.op->backend() != gpu::Backend::Gpu) m.kernels->recordStep(rec, b, x, p, r, omega, beta);  // throws: native
  checkDeviceVectors(m.N, "fea_smooth", {&b, &x, &p, &r});
  m.kernels->recordStep(rec, b, x, p, r, omega, beta);
}

void FeaSmooth::recordUpdate(gpu::CommandRecorder& rec, const DeviceNodalVector& r, DeviceNodalVector& x,
                             DeviceNodalVector& p, float omega, float beta) const {
  const auto& m = *impl_;
  if (m.op->backend() != gpu::Backend::Gpu) m.kernels->recordUpdate(rec, r, x, p, omega, beta);  // throws: native
  checkDeviceVectors(m.N, "fea_smooth", {&r, &x, &p});
  if (&r.buffer() == &x.buffer() || &r.buffer() == &p.buffer() || &x.buffer() == &p.buffer())
    throw InputError("fea_smooth: recordUpdate needs three different vectors r, x, p");
  m.kernels->recordUpdate(rec, r, x, p, omega, beta);
}

}  // namespace castforge::fea
