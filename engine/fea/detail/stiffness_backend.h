#pragma once
// Internal: the two backends of fea/stiffness_kernels.h behind one interface. Not part of the public API.
//
// The facade (stiffness_kernels.cpp) checks every input once, computes what both backends share (the
// element matrix in float, its neighbour sums S27, the diagonal blocks of A, D^-1) and hands a
// StiffnessData to one of
//   - stiffness_native.cpp: TBB + SIMD (AVX-512 / AVX2 / generic vector extensions), nodes in
//     lane-axis "slots" so neighbours are mostly plain vector loads;
//   - stiffness_vulkan.cpp: shaders/fea_apply_stiffness.comp, fea_smooth.comp, fea_vector_ops.comp,
//     with node ranges when an array exceeds the storage binding limit.
// The backends trust their input; they only build their layouts and run.

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>
#include <utility>
#include <vector>

#include "fea/stiffness_kernels.h"
#include "fea/voxel_grid.h"

namespace castforge::gpu {
class CommandRecorder;
class Context;
}  // namespace castforge::gpu

namespace castforge::fea::detail {

constexpr std::size_t kMatrixFloats = 576;
/// GPU node ranges start at multiples of this many nodes, so every per-node binding offset is a
/// multiple of 64 * 16 bytes (any minStorageBufferOffsetAlignment, at most 256, divides it); the
/// facade keeps node indices this far below kNone.
constexpr std::size_t kNodeGrain = 64;

/// Throws InputError: "fea kernels: <what> has <got> entries, expected <expected> (<per>)".
[[noreturn]] void throwSizeMismatch(const char* what, std::size_t got, std::size_t expected, const char* per);

// ---- The 27-neighbourhood ----
// Neighbour t in 0..26 of node n sits at offset (t % 3 - 1, (t / 3) % 3 - 1, t / 9 - 1). Corner d of the
// element at local corner c of n is neighbour delta(c, d); for fixed c it increases with d.
constexpr int delta(int c, int d) {
  return ((d & 1) - (c & 1) + 1) + 3 * (((d >> 1) & 1) - ((c >> 1) & 1) + 1) +
         9 * (((d >> 2) & 1) - ((c >> 2) & 1) + 1);
}
struct PairTable {
  int count[27] = {};
  int c[27][8] = {};
  int d[27][8] = {};
};
constexpr PairTable makePairs() {
  PairTable p;
  for (int c = 0; c < 8; ++c)
    for (int d = 0; d < 8; ++d) {
      const int t = delta(c, d);
      p.c[t][p.count[t]] = c;
      p.d[t][p.count[t]] = d;
      ++p.count[t];
    }
  return p;
}
/// For each neighbour t, the (c, d) pairs that couple node n to it (8 for t = 13, n itself; 1 for corners).
inline constexpr PairTable kPairs = makePairs();

/// nb[t] = the node of neighbour t of node n that some element couples it to (kNone otherwise).
inline void neighborsOf(const HexLevel& level, std::size_t n, uint32_t* nb) {
  for (int t = 0; t < 27; ++t) nb[t] = kNone;
  for (int c = 0; c < 8; ++c) {
    const uint32_t e = level.node_elements[8 * n + c];
    if (e == kNone) continue;
    for (int d = 0; d < 8; ++d) nb[delta(c, d)] = level.element_nodes[8 * std::size_t(e) + d];
  }
}
/// f(n, nb) for every node n of `level` (in parallel), nb as neighborsOf gives it.
template <class F>
void forNeighbors(const HexLevel& level, F&& f) {
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, level.nodeCount(), 4096),
                    [&](const tbb::blocked_range<std::size_t>& r) {
                      for (std::size_t n = r.begin(); n < r.end(); ++n) {
                        uint32_t nb[27];
                        neighborsOf(level, n, nb);
                        f(n, nb);
                      }
                    });
}

/// Finest level: all 8 elements of node n exist and have one scale (the uniform path applies).
inline bool uniformNode(const HexLevel& level, std::size_t n) {
  const uint32_t e0 = level.node_elements[8 * n];
  for (int c = 0; c < 8; ++c) {
    const uint32_t e = level.node_elements[8 * n + c];
    if (e == kNone || level.element_scale[e] != level.element_scale[e0]) return false;
  }
  return true;
}

inline std::size_t roundUp(std::size_t n, std::size_t m) { return (n + m - 1) / m * m; }

/// The checked operator both backends start from (owned by the facade; it outlives the backend).
struct StiffnessData {
  std::size_t N = 0, M = 0;
  bool coarse = false;
  std::vector<uint8_t> mask;                // #N fixed bits
  alignas(64) float K[kMatrixFloats] = {};  // finest: the element matrix in float, row-major
  alignas(64) float S27[27 * 9] = {};       // finest: per neighbour t, sum of K's 3x3 blocks over its (c, d) pairs
};

/// One smoother's backend: runs the steps of FeaSmooth on host arrays, or records them (Vulkan).
class SmoothBackend {
 public:
  virtual ~SmoothBackend() = default;
  /// The steps (omega_k, beta_k) on host arrays of 3 #N floats.
  virtual void run(const float* b, float* x, float* p, std::span<const std::pair<float, float>> steps) const = 0;
  /// Vulkan only: p = omega D^-1 r + beta p, x += p.
  virtual void recordUpdate(gpu::CommandRecorder& rec, const DeviceNodalVector& r, DeviceNodalVector& x,
                            DeviceNodalVector& p, float omega, float beta) const;
  /// Vulkan only: r = b - A x, then recordUpdate.
  virtual void recordStep(gpu::CommandRecorder& rec, const DeviceNodalVector& b, DeviceNodalVector& x,
                          DeviceNodalVector& p, DeviceNodalVector& r, float omega, float beta) const;
};

/// One level's K application. The Vulkan-only calls throw Error on the native backend.
class StiffnessBackend {
 public:
  virtual ~StiffnessBackend() = default;
  /// y = A x on host arrays of 3 #N floats.
  virtual void apply(const float* x, float* y) const = 0;
  /// r = b - A x (r may alias b, not x).
  virtual void residual(const float* b, const float* x, float* r) const = 0;
  /// The smoother's backend for D^-1 = `dinv` (#N x 9, row-major).
  virtual std::unique_ptr<SmoothBackend> makeSmoother(std::span<const float> dinv) const = 0;

  virtual void record(gpu::CommandRecorder& rec, const DeviceNodalVector& x, DeviceNodalVector& y,
                      const DeviceNodalVector* b) const;
  virtual gpu::Context& context() const;
  /// Node ranges per application (0 on the native backend).
  virtual std::size_t dispatchRanges() const { return 0; }
};

/// The native backend (stiffness_native.cpp). `matrices`: coarse only, #M x 576.
std::unique_ptr<StiffnessBackend> makeNativeStiffness(const HexLevel& level, const StiffnessData& data,
                                                      std::vector<float> matrices);
/// The Vulkan backend (stiffness_vulkan.cpp) on `context`.
std::unique_ptr<StiffnessBackend> makeVulkanStiffness(const HexLevel& level, const StiffnessData& data,
                                                      std::vector<float> matrices, gpu::Context& context,
                                                      std::size_t max_binding_bytes);

}  // namespace castforge::fea::detail
