#include "fea/stiffness_kernels.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_sort.h>

#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <cstring>
#include <optional>
#include <random>
#include <string>

#if defined(__AVX512F__) || defined(__AVX2__)
#include <immintrin.h>
#endif

#include "core/error.h"
#include "core/random.h"
#include "core/text.h"
#include "gpu/context.h"
#include "gpu/kernel.h"
#include "shaders/fea_apply_stiffness_spv.h"
#include "shaders/fea_smooth_spv.h"
#include "shaders/fea_vector_ops_spv.h"

// The native kernels let the compiler fuse a * b + c into FMAs (GCC's default, -ffp-contract=fast; the
// shaders use fma() / dot()): both backends are fp32 and agree to float rounding, not bit for bit
// (docs/fea-kernels.md).

namespace castforge::fea {

namespace {

constexpr uint32_t kWorkgroupSize = 64;
/// GPU node ranges start at multiples of this many nodes, so every per-node binding offset is a
/// multiple of 64 * 16 bytes (any minStorageBufferOffsetAlignment, at most 256, divides it).
constexpr std::size_t kNodeGrain = 64;
constexpr std::size_t kMatrixFloats = 576;
constexpr std::size_t kRecordWords = 32;  // GPU node record: 27 neighbours, 3 free-bit words, own mask, pad
constexpr uint32_t kDotWorkgroup = 256;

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
constexpr PairTable kPairs = makePairs();

// ---- SIMD lanes for the native finest-level kernel (GCC vector extensions) ----
#if defined(__AVX512F__)
constexpr int kLanes = 16;
#elif defined(__AVX__)
constexpr int kLanes = 8;
#else
constexpr int kLanes = 4;
#endif
typedef float VecF __attribute__((vector_size(kLanes * sizeof(float))));
typedef int32_t VecI __attribute__((vector_size(kLanes * sizeof(int32_t))));

inline VecF loadF(const float* p) {
  VecF v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
inline VecI loadI(const uint32_t* p) {
  VecI v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
inline VecF gather(const float* base, VecI index) {
#if defined(__AVX512F__)
  // The masked forms with a zero source: the plain ones start from an undefined register, which GCC 12
  // reports as use of an uninitialized value.
  return (VecF)_mm512_mask_i32gather_ps(_mm512_setzero_ps(), __mmask16(0xFFFF), (__m512i)index, base, 4);
#elif defined(__AVX2__)
  return (VecF)_mm256_mask_i32gather_ps(_mm256_setzero_ps(), base, (__m256i)index,
                                        _mm256_castsi256_ps(_mm256_set1_epi32(-1)), 4);
#else
  VecF v;
  for (int l = 0; l < kLanes; ++l) v[l] = base[index[l]];
  return v;
#endif
}
/// True when index[l] = index[0] + l for every lane: the neighbours of the block's nodes are
/// consecutive nodes, so plain loads replace the gathers (x-runs of the grid).
inline bool consecutive(VecI index) {
  VecI iota;
  for (int l = 0; l < kLanes; ++l) iota[l] = l;
  const VecI diff = index - (index[0] + iota);
#if defined(__AVX512F__)
  return _mm512_test_epi32_mask((__m512i)diff, (__m512i)diff) == 0;
#else
  int32_t any = 0;
  for (int l = 0; l < kLanes; ++l) any |= diff[l];
  return any == 0;
#endif
}

// ---- Input checks ----

[[noreturn]] void throwSize(const char* what, std::size_t got, std::size_t expected, const char* per) {
  throw InputError("fea kernels: " + std::string(what) + " has " + std::to_string(got) + " entries, expected " +
                   std::to_string(expected) + " (" + per + ")");
}

void checkLevel(const HexLevel& level) {
  const std::size_t M = level.elementCount(), N = level.nodeCount();
  if (M == 0 || N == 0) throw InputError("fea kernels: the level has no elements");
  if (N >= kNone - kNodeGrain || M >= kNone) throw InputError("fea kernels: the level exceeds 32-bit indexing");
  if (level.element_nodes.size() != 8 * M)
    throwSize("element_nodes", level.element_nodes.size(), 8 * M, "8 per element");
  if (level.node_elements.size() != 8 * N) throwSize("node_elements", level.node_elements.size(), 8 * N, "8 per node");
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
  if (mask.size() != N) throwSize("fixed_mask", mask.size(), N, "one per node, or none");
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

std::size_t roundUp(std::size_t n, std::size_t m) { return (n + m - 1) / m * m; }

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

}  // namespace

void uploadNodal(std::span<const float> xyz, DeviceNodalVector& v) {
  if (xyz.size() != 3 * v.size()) throwSize("nodal vector", xyz.size(), 3 * v.size(), "3 per node");
  v.upload(toFloat4(xyz));
}

void downloadNodal(const DeviceNodalVector& v, std::span<float> xyz) {
  if (xyz.size() != 3 * v.size()) throwSize("nodal vector", xyz.size(), 3 * v.size(), "3 per node");
  const std::vector<gpu::Float4> h = v.download();
  for (std::size_t n = 0; n < h.size(); ++n) {
    xyz[3 * n] = h[n].x;
    xyz[3 * n + 1] = h[n].y;
    xyz[3 * n + 2] = h[n].z;
  }
}

// =====================================================================================================
// FeaApplyStiffness
// =====================================================================================================

struct FeaApplyStiffness::Impl {
  std::size_t N = 0, M = 0;
  bool coarse = false;
  gpu::Backend backend = gpu::Backend::Cpu;
  std::vector<uint8_t> mask;    // #N
  std::vector<float> diagonal;  // #N x 9
  // Native layout: the nodes in "slots", runs of nodes along the lane axis (the axis of the longest
  // runs) each padded to a multiple of kLanes, so a SIMD block is kLanes consecutive nodes of one run
  // and its neighbours t are mostly kLanes consecutive slots too (plain loads instead of gathers).
  std::size_t S = 0;        // slots (multiple of kLanes)
  std::size_t xstride = 0;  // S + 2 kLanes: per component in xm; slots >= S hold 0
  int lane_axis = 0;
  std::vector<uint32_t> slot_node;          // #S: the node in each slot, kNone for padding
  std::vector<uint32_t> neighbors;          // 27 x S (SoA): the slot of neighbour t, S (a zero) where none
  std::vector<int32_t> block_base;          // #blocks x 27: slot of lane 0's neighbour t when the lanes'
                                            // neighbours are consecutive slots (missing ones excepted), else -1
  std::vector<uint8_t> block_uniform;       // finest, #blocks: every node has 8 elements of one scale
  std::vector<uint8_t> block_corners;       // #blocks: bit c = some node of the block has an element at corner c
  std::vector<float> slot_scale;            // finest: 8 x S, the scale of the element at corner c (0: none)
  std::vector<float> matrices;              // coarse: #M x 576 (the Vulkan path uploads it, the native one
                                            // moves it into slot_matrices)
  std::vector<float> slot_matrices;         // native coarse: per block, corner c, row a (3), column j (24),
                                            // lane: row 3c + a of the element at corner c of the lane's node
                                            // (0 where none), so a row entry of all lanes is one vector load
  alignas(64) float K[kMatrixFloats] = {};  // finest: element_matrix in float, row-major
  alignas(64) float S27[27 * 9] = {};       // finest: per neighbour t, sum of K's 3x3 blocks over its (c, d) pairs
  mutable std::vector<float> xm;            // scratch: x with fixed DOFs zeroed, by slot, 3 x xstride
  // The vectorized copy into xm (AVX-512): per slot its node (0 for padding) and free bits (0 for
  // padding); per block whether it may read 4 floats per node (not for a block with node N - 1).
  std::vector<uint32_t> copy_source;
  std::vector<uint8_t> copy_free, copy_simd;

  // Vulkan
  gpu::Context* context = nullptr;
  std::size_t limit = 0;
  std::optional<gpu::ComputeKernel> apply_kernel;
  mutable std::optional<gpu::ComputeKernel> residual_kernel;  // created on first use
  std::optional<gpu::DeviceArray<uint32_t>> records, corners, node_lists;
  std::optional<gpu::DeviceArray<gpu::Float4>> gpu_matrices;
  std::vector<Chunk> chunks;
  mutable std::optional<DeviceNodalVector> vx, vy, vb;  // host-array path

  /// nb[t] = the node of neighbour t of node n that some element couples it to (kNone otherwise).
  static void neighborsOf(const HexLevel& level, std::size_t n, uint32_t* nb) {
    std::fill(nb, nb + 27, kNone);
    for (int c = 0; c < 8; ++c) {
      const uint32_t e = level.node_elements[8 * n + c];
      if (e == kNone) continue;
      for (int d = 0; d < 8; ++d) nb[delta(c, d)] = level.element_nodes[8 * std::size_t(e) + d];
    }
  }
  template <class F>
  void forNeighbors(const HexLevel& level, F&& f) const {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, N, 4096), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t n = r.begin(); n < r.end(); ++n) {
        uint32_t nb[27];
        neighborsOf(level, n, nb);
        f(n, nb);
      }
    });
  }

  void computeDiagonal(const HexLevel& level, const Eigen::Matrix<double, 24, 24>* element_matrix) {
    diagonal.assign(9 * N, 0.0f);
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
  }

  void buildNative(const HexLevel& level) {
    // The lane axis: the one with the most coupled neighbour pairs. (Neighbours are recomputed from
    // the elements where needed rather than stored: fresh memory costs more than the recomputation.)
    std::vector<uint8_t> continues_along(N);  // bit a: node n's -a neighbour is coupled to it
    std::size_t pairs[3] = {0, 0, 0};
    forNeighbors(level, [&](std::size_t n, const uint32_t* nb) {
      continues_along[n] = uint8_t((nb[13 - 1] != kNone) | (nb[13 - 3] != kNone) << 1 | (nb[13 - 9] != kNone) << 2);
    });
    for (std::size_t n = 0; n < N; ++n)
      for (int a = 0; a < 3; ++a) pairs[a] += continues_along[n] >> a & 1;
    lane_axis = int(std::max_element(pairs, pairs + 3) - pairs);
    // Nodes ordered with the lane axis fastest (the other two as in the level: higher axis slower).
    const int A = lane_axis, o1 = A == 2 ? 1 : 2, o2 = A == 0 ? 1 : 0;
    std::vector<uint32_t> order(N);
    for (std::size_t n = 0; n < N; ++n) order[n] = uint32_t(n);
    if (A != 0)
      tbb::parallel_sort(order.begin(), order.end(), [&](uint32_t p, uint32_t q) {
        const IntCoord& u = level.node_coords[p];
        const IntCoord& v = level.node_coords[q];
        if (u[o1] != v[o1]) return u[o1] < v[o1];
        if (u[o2] != v[o2]) return u[o2] < v[o2];
        return u[A] < v[A];
      });
    // Runs: a node continues the run of the previous one when it is that node's +A coupled neighbour.
    std::vector<uint32_t> node_slot(N);
    std::size_t slot = 0;
    for (std::size_t r = 0; r < N; ++r) {
      const uint32_t n = order[r];
      bool continues = false;
      if (r > 0 && (continues_along[n] >> A & 1)) {
        const IntCoord& u = level.node_coords[n];
        const IntCoord& v = level.node_coords[order[r - 1]];
        continues = u[o1] == v[o1] && u[o2] == v[o2] && u[A] == v[A] + 1;
      }
      if (!continues) slot = roundUp(slot, kLanes);
      node_slot[n] = uint32_t(slot++);
    }
    S = roundUp(slot, kLanes);
    xstride = S + 2 * kLanes;
    slot_node.assign(S, kNone);
    for (std::size_t n = 0; n < N; ++n) slot_node[node_slot[n]] = uint32_t(n);
    neighbors.assign(27 * S, uint32_t(S));
    const std::size_t blocks = S / kLanes;
    block_base.assign(27 * blocks, -1);
    block_corners.assign(blocks, 0);
    if (!coarse) {
      slot_scale.assign(8 * S, 0.0f);
      block_uniform.assign(blocks, 0);
    } else {
      slot_matrices.assign(blocks * 8 * 72 * kLanes, 0.0f);
    }
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, blocks, 256), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t b = r.begin(); b < r.end(); ++b) {
        bool uniform = true;
        uint8_t corners = 0;
        for (std::size_t s = b * kLanes; s < (b + 1) * kLanes; ++s) {
          const uint32_t n = slot_node[s];
          if (n == kNone) continue;
          uint32_t nb[27];
          neighborsOf(level, n, nb);
          for (int t = 0; t < 27; ++t)
            if (nb[t] != kNone) neighbors[t * S + s] = node_slot[nb[t]];
          const std::size_t l = s - b * kLanes;
          for (int c = 0; c < 8; ++c) {
            const uint32_t e = level.node_elements[8 * std::size_t(n) + c];
            if (e != kNone) corners = uint8_t(corners | 1u << c);
            if (!coarse)
              slot_scale[c * S + s] = e == kNone ? 0.0f : level.element_scale[e];
            else if (e != kNone)
              for (int j = 0; j < 72; ++j)
                slot_matrices[((b * 8 + c) * 72 + j) * kLanes + l] = matrices[kMatrixFloats * e + 72 * c + j];
          }
          if (!coarse) uniform = uniform && uniformNode(level, n);
        }
        block_corners[b] = corners;
        if (!coarse) block_uniform[b] = uniform;
        // Plain loads serve neighbour t when every lane that has one finds it at base + lane. Lanes
        // without it read any (finite) value: only elements absent at that lane's node (scale 0, or no
        // matrix) would use it.
        for (int t = 0; t < 27; ++t) {
          int64_t base = -1;
          bool ok = true;
          for (std::size_t l = 0; l < std::size_t(kLanes) && ok; ++l) {
            const uint32_t m = neighbors[t * S + b * kLanes + l];
            if (m == S) continue;
            if (base < 0) base = int64_t(m) - int64_t(l);
            ok = base >= 0 && int64_t(m) == base + int64_t(l);
          }
          block_base[27 * b + t] = !ok ? -1 : int32_t(std::max<int64_t>(base, 0));
        }
      }
    });
    std::vector<float>().swap(matrices);
    xm.assign(3 * xstride, 0.0f);
    copy_source.assign(S, 0);
    copy_free.assign(S, 0);
    copy_simd.assign(blocks, 1);
    for (std::size_t s = 0; s < S; ++s) {
      const uint32_t n = slot_node[s];
      if (n == kNone) continue;
      copy_source[s] = n;
      copy_free[s] = uint8_t(~mask[n] & 7u);
      if (n == N - 1) copy_simd[s / kLanes] = 0;
    }
  }

  /// S27 from K: per neighbour t the sum of the 3x3 blocks K[c rows][d columns] of its (c, d) pairs.
  void computeNeighborBlocks() {
    for (int t = 0; t < 27; ++t)
      for (int q = 0; q < kPairs.count[t]; ++q)
        for (int a = 0; a < 3; ++a)
          for (int c = 0; c < 3; ++c)
            S27[9 * t + 3 * a + c] += K[24 * (3 * kPairs.c[t][q] + a) + 3 * kPairs.d[t][q] + c];
  }
  /// Finest level: all 8 elements of node n exist and have one scale (the uniform path applies).
  static bool uniformNode(const HexLevel& level, std::size_t n) {
    const uint32_t e0 = level.node_elements[8 * n];
    for (int c = 0; c < 8; ++c) {
      const uint32_t e = level.node_elements[8 * n + c];
      if (e == kNone || level.element_scale[e] != level.element_scale[e0]) return false;
    }
    return true;
  }

  void buildGpu(const HexLevel& level, gpu::Context& ctx, std::size_t max_binding_bytes);

  // ---- native ----

  /// xm = x with fixed DOFs zeroed, by slot (padding slots and those >= S stay 0). Block by block: with
  /// AVX-512 a block's 16 nodes are read as 16 (x, y, z, next) quads and transposed in registers.
  void maskedCopy(const float* x) const {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, S / kLanes, 512),
                      [&](const tbb::blocked_range<std::size_t>& r) {
                        for (std::size_t b = r.begin(); b < r.end(); ++b) {
#if defined(__AVX512F__) && defined(__AVX512BW__) && defined(__AVX512VL__)
                          if (copy_simd[b]) {
                            copyBlockSimd(x, b);
                            continue;
                          }
#endif
                          copyBlock(x, b);
                        }
                      });
  }
  void copyBlock(const float* __restrict x, std::size_t b) const {
    // Locals: through the members GCC would reload every pointer after each store.
    const uint32_t* __restrict sn = slot_node.data();
    const uint8_t* __restrict mk = mask.data();
    float* __restrict o0 = xm.data();
    float* __restrict o1 = o0 + xstride;
    float* __restrict o2 = o1 + xstride;
    for (std::size_t s = b * kLanes; s < (b + 1) * kLanes; ++s) {
      const uint32_t n = sn[s];
      if (n == kNone) continue;
      const unsigned m = mk[n];
      const float* p = x + 3 * std::size_t(n);
      const float u = p[0], v = p[1], w = p[2];
      o0[s] = (m & 1) ? 0.0f : u;
      o1[s] = (m & 2) ? 0.0f : v;
      o2[s] = (m & 4) ? 0.0f : w;
    }
  }
#if defined(__AVX512F__) && defined(__AVX512BW__) && defined(__AVX512VL__)
  void copyBlockSimd(const float* __restrict x, std::size_t b) const {
    const std::size_t s0 = b * kLanes;
    const uint32_t* sn = &copy_source[s0];
    __m512 q[4];
    for (int g = 0; g < 4; ++g) {
      __m512 z = _mm512_insertf32x4(_mm512_setzero_ps(), _mm_loadu_ps(x + 3 * std::size_t(sn[4 * g])), 0);
      z = _mm512_insertf32x4(z, _mm_loadu_ps(x + 3 * std::size_t(sn[4 * g + 1])), 1);
      z = _mm512_insertf32x4(z, _mm_loadu_ps(x + 3 * std::size_t(sn[4 * g + 2])), 2);
      q[g] = _mm512_insertf32x4(z, _mm_loadu_ps(x + 3 * std::size_t(sn[4 * g + 3])), 3);
    }
    // (Masked forms of the shuffles: the plain ones start from an undefined register, see gather.)
    // q[g] = nodes 4g..4g+3 as (x, y, z, -). xy: lanes 0-7 the x of 8 nodes, 8-15 their y; zz: their z.
    const __m512i xy = _mm512_setr_epi32(0, 4, 8, 12, 16, 20, 24, 28, 1, 5, 9, 13, 17, 21, 25, 29);
    const __m512i zz = _mm512_setr_epi32(2, 6, 10, 14, 18, 22, 26, 30, 2, 6, 10, 14, 18, 22, 26, 30);
    const __m512 lo_xy = _mm512_permutex2var_ps(q[0], xy, q[1]), hi_xy = _mm512_permutex2var_ps(q[2], xy, q[3]);
    const __m512 lo_z = _mm512_permutex2var_ps(q[0], zz, q[1]), hi_z = _mm512_permutex2var_ps(q[2], zz, q[3]);
    const __m512 X = _mm512_maskz_shuffle_f32x4(__mmask16(0xFFFF), lo_xy, hi_xy, 0x44),
                 Y = _mm512_maskz_shuffle_f32x4(__mmask16(0xFFFF), lo_xy, hi_xy, 0xEE);
    const __m512 Z = _mm512_maskz_shuffle_f32x4(__mmask16(0xFFFF), lo_z, hi_z, 0x44);
    const __m128i free_bits = _mm_loadu_si128(reinterpret_cast<const __m128i*>(&copy_free[s0]));
    float* o = xm.data() + s0;
    _mm512_storeu_ps(o, _mm512_maskz_mov_ps(_mm_test_epi8_mask(free_bits, _mm_set1_epi8(1)), X));
    _mm512_storeu_ps(o + xstride, _mm512_maskz_mov_ps(_mm_test_epi8_mask(free_bits, _mm_set1_epi8(2)), Y));
    _mm512_storeu_ps(o + 2 * xstride, _mm512_maskz_mov_ps(_mm_test_epi8_mask(free_bits, _mm_set1_epi8(4)), Z));
  }
#endif

  /// Calls out(n, slot of n, (K x_masked)_n) for every node: the products before the identity rows of
  /// fixed DOFs.
  template <class Out>
  void runNative(const float* x, const Out& out) const {
    maskedCopy(x);
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, S / kLanes, 32),
                      [&](const tbb::blocked_range<std::size_t>& r) {
                        for (std::size_t b = r.begin(); b < r.end(); ++b) {
                          if (coarse)
                            block<true, false>(b, out);
                          else if (block_uniform[b])
                            block<false, true>(b, out);
                          else
                            block<false, false>(b, out);
                        }
                      });
  }

  /// x of neighbour t for the kLanes nodes of block b.
  [[gnu::always_inline]] inline void loadNeighbor(std::size_t b, int t, VecF& v0, VecF& v1, VecF& v2) const {
    const float* x0 = xm.data();
    const int32_t base = block_base[27 * b + t];
    if (base >= 0) {
      v0 = loadF(x0 + base);
      v1 = loadF(x0 + xstride + base);
      v2 = loadF(x0 + 2 * xstride + base);
    } else {
      const VecI index = loadI(&neighbors[t * S + b * kLanes]);
      v0 = gather(x0, index);
      v1 = gather(x0 + xstride, index);
      v2 = gather(x0 + 2 * xstride, index);
    }
  }

  // Per element (any scales): t_c += K[c rows][d columns] x_t over the (c, d) pairs of neighbour t; for
  // fixed c the pairs come in d order. always_inline: the accumulators must stay a local of
  // finestBlock (registers); passed into a separate function they would live in memory.
  // Corners without an element in any lane are skipped (a branch taken alike by a run's blocks).
  // Coarse: the matrix entries are per lane (slot_matrices), one vector load each.
  template <bool Coarse, int T>
  [[gnu::always_inline]] inline void elementNeighbor(std::size_t b, VecF (&acc)[8][3], unsigned corners) const {
    VecF v0, v1, v2;
    loadNeighbor(b, T, v0, v1, v2);
#pragma GCC unroll 8
    for (int q = 0; q < kPairs.count[T]; ++q) {
      const int c = kPairs.c[T][q], d = kPairs.d[T][q];
      if (!(corners >> c & 1u)) continue;
#pragma GCC unroll 3
      for (int a = 0; a < 3; ++a) {
        if constexpr (Coarse) {
          const float* k = &slot_matrices[((b * 8 + c) * 72 + 24 * a + 3 * d) * kLanes];
          acc[c][a] = acc[c][a] + loadF(k) * v0;
          acc[c][a] = acc[c][a] + loadF(k + kLanes) * v1;
          acc[c][a] = acc[c][a] + loadF(k + 2 * kLanes) * v2;
        } else {
          const float* k = &K[24 * (3 * c + a) + 3 * d];
          acc[c][a] = acc[c][a] + k[0] * v0;
          acc[c][a] = acc[c][a] + k[1] * v1;
          acc[c][a] = acc[c][a] + k[2] * v2;
        }
      }
    }
  }
  // One scale for all 8 elements: acc[a][c] += S27[t][a][c] x_t[c] (9 independent sums).
  template <int T>
  [[gnu::always_inline]] inline void uniformNeighbor(std::size_t b, VecF (&acc)[8][3]) const {
    VecF v[3];
    loadNeighbor(b, T, v[0], v[1], v[2]);
#pragma GCC unroll 3
    for (int a = 0; a < 3; ++a)
#pragma GCC unroll 3
      for (int c = 0; c < 3; ++c) acc[a][c] = acc[a][c] + S27[9 * T + 3 * a + c] * v[c];
  }
  template <bool Coarse, bool Uniform, int... T>
  [[gnu::always_inline]] inline void neighbors27(std::size_t b, VecF (&acc)[8][3],
                                                 std::integer_sequence<int, T...>) const {
    if constexpr (Uniform)
      (uniformNeighbor<T>(b, acc), ...);
    else
      (elementNeighbor<Coarse, T>(b, acc, block_corners[b]), ...);
  }

  /// The kLanes nodes of block b, one per SIMD lane. Per element: y = sum_c s_c (sum_d K[c rows][d
  /// columns] x_{delta(c, d)}), sums in c, then d, then column order (coarse: K_e's rows, s_c = 1).
  /// Uniform blocks (finest; all 8 elements of each node present with one scale s): y = s sum_t S_t x_t,
  /// S_t the summed K blocks of neighbour t.
  template <bool Coarse, bool Uniform, class Out>
  void block(std::size_t b, const Out& out) const {
    const std::size_t s0 = b * kLanes;
    VecF acc[8][3];
    for (int c = 0; c < 8; ++c)
      for (int a = 0; a < 3; ++a) acc[c][a] = VecF{};
    neighbors27<Coarse, Uniform>(b, acc, std::make_integer_sequence<int, 27>{});
    VecF y[3] = {VecF{}, VecF{}, VecF{}};
    if constexpr (Uniform) {
      const VecF s = loadF(&slot_scale[s0]);
      for (int a = 0; a < 3; ++a) y[a] = s * ((acc[a][0] + acc[a][1]) + acc[a][2]);
    } else {
#pragma GCC unroll 8
      for (int c = 0; c < 8; ++c) {
        if constexpr (Coarse) {
          for (int a = 0; a < 3; ++a) y[a] = y[a] + acc[c][a];
        } else {
          const VecF s = loadF(&slot_scale[c * S + s0]);
          for (int a = 0; a < 3; ++a) y[a] = y[a] + s * acc[c][a];
        }
      }
    }
    for (std::size_t l = 0; l < std::size_t(kLanes); ++l) {
      const uint32_t n = slot_node[s0 + l];
      if (n != kNone) out(n, s0 + l, y[0][l], y[1][l], y[2][l]);
    }
  }

  // ---- Vulkan ----
  const gpu::ComputeKernel& kernel(bool residual) const {
    if (!residual) return *apply_kernel;
    if (!residual_kernel) residual_kernel.emplace(*context, desc(true));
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
  void record(gpu::CommandRecorder& rec, const DeviceNodalVector& x, DeviceNodalVector& y,
              const DeviceNodalVector* b) const;
  void checkGpu(const char* what) const {
    if (backend != gpu::Backend::Gpu)
      throw Error(std::string("fea_apply_stiffness: ") + what +
                  " needs the Vulkan backend (this operator runs native)");
  }
};

void FeaApplyStiffness::Impl::buildGpu(const HexLevel& level, gpu::Context& ctx, std::size_t max_binding_bytes) {
  context = &ctx;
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

void FeaApplyStiffness::Impl::record(gpu::CommandRecorder& rec, const DeviceNodalVector& x, DeviceNodalVector& y,
                                     const DeviceNodalVector* b) const {
  checkGpu("record");
  if (x.size() != N || y.size() != N || (b && b->size() != N))
    throw InputError("fea_apply_stiffness: device vectors must have " + std::to_string(N) + " entries (one per node)");
  if (&x.buffer() == &y.buffer() || (b && &b->buffer() == &y.buffer()))
    throw InputError("fea_apply_stiffness: y must be a different vector from x and b");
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

FeaApplyStiffness::FeaApplyStiffness(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
FeaApplyStiffness::~FeaApplyStiffness() = default;
FeaApplyStiffness::FeaApplyStiffness(FeaApplyStiffness&&) noexcept = default;
FeaApplyStiffness& FeaApplyStiffness::operator=(FeaApplyStiffness&&) noexcept = default;

namespace {
std::shared_ptr<gpu::Context> resolve(gpu::Backend requested, gpu::Backend& resolved) {
  std::shared_ptr<gpu::Context> context;
  if (requested != gpu::Backend::Cpu) context = gpu::sharedContext();
  resolved = gpu::resolveBackend(requested, context ? &context->device() : nullptr);
  return resolved == gpu::Backend::Gpu ? context : nullptr;
}
}  // namespace

FeaApplyStiffness FeaApplyStiffness::finest(const HexLevel& level, const Eigen::Matrix<double, 24, 24>& element_matrix,
                                            std::span<const uint8_t> fixed_mask,
                                            const StiffnessKernelOptions& options) {
  checkLevel(level);
  auto impl = std::make_unique<Impl>();
  impl->N = level.nodeCount();
  impl->M = level.elementCount();
  impl->coarse = false;
  impl->mask = checkMask(fixed_mask, impl->N);
  if (level.element_scale.size() != impl->M)
    throwSize("element_scale", level.element_scale.size(), impl->M, "one per element");
  for (std::size_t e = 0; e < impl->M; ++e)
    if (!(level.element_scale[e] > 0) || !std::isfinite(level.element_scale[e]))
      throw InputError("fea kernels: element_scale[" + std::to_string(e) +
                       "] = " + formatNumber(level.element_scale[e]) + " is not a positive number");
  for (int i = 0; i < 24; ++i)
    for (int j = 0; j < 24; ++j) impl->K[24 * i + j] = float(element_matrix(i, j));
  checkSymmetric(impl->K, "element_matrix", 0);
  impl->computeNeighborBlocks();
  impl->computeDiagonal(level, &element_matrix);
  auto context = resolve(options.backend, impl->backend);
  if (context)
    impl->buildGpu(level, *context, options.max_binding_bytes);
  else
    impl->buildNative(level);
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
  impl->N = level.nodeCount();
  impl->M = level.elementCount();
  impl->coarse = true;
  impl->mask = checkMask(fixed_mask, impl->N);
  if (element_matrices.size() != kMatrixFloats * impl->M)
    throwSize("element_matrices", element_matrices.size(), kMatrixFloats * impl->M, "576 per element");
  for (std::size_t e = 0; e < impl->M; ++e) checkSymmetric(&element_matrices[kMatrixFloats * e], "element matrix", e);
  impl->matrices = std::move(element_matrices);
  impl->computeDiagonal(level, nullptr);
  auto context = resolve(options.backend, impl->backend);
  if (context)
    impl->buildGpu(level, *context, options.max_binding_bytes);
  else
    impl->buildNative(level);
  return FeaApplyStiffness(std::move(impl));
}

gpu::Backend FeaApplyStiffness::backend() const { return impl_->backend; }
bool FeaApplyStiffness::isCoarse() const { return impl_->coarse; }
std::size_t FeaApplyStiffness::nodeCount() const { return impl_->N; }
const std::vector<uint8_t>& FeaApplyStiffness::fixedMask() const { return impl_->mask; }
const std::vector<float>& FeaApplyStiffness::diagonalBlocks() const { return impl_->diagonal; }
gpu::Context& FeaApplyStiffness::context() const {
  impl_->checkGpu("context");
  return *impl_->context;
}

std::size_t FeaApplyStiffness::dispatchRanges() const { return impl_->chunks.size(); }

void FeaApplyStiffness::record(gpu::CommandRecorder& rec, const DeviceNodalVector& x, DeviceNodalVector& y,
                               const DeviceNodalVector* b) const {
  impl_->record(rec, x, y, b);
}

namespace {
void checkSpan(std::size_t got, std::size_t dofs, const char* what) {
  if (got != dofs) throwSize(what, got, dofs, "3 per node");
}
}  // namespace

void FeaApplyStiffness::apply(std::span<const float> x, std::span<float> y) const {
  const auto& m = *impl_;
  checkSpan(x.size(), dofCount(), "x");
  checkSpan(y.size(), dofCount(), "y");
  if (m.backend == gpu::Backend::Gpu) {
    if (!m.vx)
      m.vx.emplace(*m.context, m.N, "fea_apply_stiffness/x"), m.vy.emplace(*m.context, m.N, "fea_apply_stiffness/y");
    uploadNodal(x, *m.vx);
    gpu::CommandRecorder rec(*m.context);
    m.record(rec, *m.vx, *m.vy, nullptr);
    rec.submitAndWait();
    downloadNodal(*m.vy, y);
    return;
  }
  const float* xs = x.data();
  float* ys = y.data();
  const uint8_t* mask = m.mask.data();
  m.runNative(xs, [=](std::size_t n, std::size_t, float v0, float v1, float v2) {
    const uint8_t f = mask[n];
    ys[3 * n] = (f & 1) ? xs[3 * n] : v0;
    ys[3 * n + 1] = (f & 2) ? xs[3 * n + 1] : v1;
    ys[3 * n + 2] = (f & 4) ? xs[3 * n + 2] : v2;
  });
}

void FeaApplyStiffness::residual(std::span<const float> b, std::span<const float> x, std::span<float> r) const {
  const auto& m = *impl_;
  checkSpan(b.size(), dofCount(), "b");
  checkSpan(x.size(), dofCount(), "x");
  checkSpan(r.size(), dofCount(), "r");
  if (m.backend == gpu::Backend::Gpu) {
    if (!m.vx)
      m.vx.emplace(*m.context, m.N, "fea_apply_stiffness/x"), m.vy.emplace(*m.context, m.N, "fea_apply_stiffness/y");
    if (!m.vb) m.vb.emplace(*m.context, m.N, "fea_apply_stiffness/b");
    uploadNodal(x, *m.vx);
    uploadNodal(b, *m.vb);
    gpu::CommandRecorder rec(*m.context);
    m.record(rec, *m.vx, *m.vy, &*m.vb);
    rec.submitAndWait();
    downloadNodal(*m.vy, r);
    return;
  }
  const float* xs = x.data();
  const float* bs = b.data();
  float* rs = r.data();
  const uint8_t* mask = m.mask.data();
  m.runNative(xs, [=](std::size_t n, std::size_t, float v0, float v1, float v2) {
    const uint8_t f = mask[n];
    rs[3 * n] = bs[3 * n] - ((f & 1) ? xs[3 * n] : v0);
    rs[3 * n + 1] = bs[3 * n + 1] - ((f & 2) ? xs[3 * n + 1] : v1);
    rs[3 * n + 2] = bs[3 * n + 2] - ((f & 4) ? xs[3 * n + 2] : v2);
  });
}

// =====================================================================================================
// FeaSmooth
// =====================================================================================================

struct FeaSmooth::Impl {
  const FeaApplyStiffness* op = nullptr;
  SmootherDiagonal diagonal = SmootherDiagonal::Block;
  std::size_t N = 0;
  std::vector<float> dinv;       // #N x 9
  std::vector<float> slot_dinv;  // native: the same by slot (the stencil's order), contiguous per block
  // Vulkan
  gpu::Context* context = nullptr;
  std::optional<gpu::ComputeKernel> kernel;
  std::optional<gpu::DeviceArray<gpu::Float4>> gpu_dinv;  // 3 rows per node
  std::vector<std::pair<uint32_t, uint32_t>> ranges;
  mutable std::optional<DeviceNodalVector> vb, vx, vp, vr;
  mutable std::vector<float> scratch_p;  // p of jacobi() / chebyshev(): kept, fresh memory is slow to touch

  void ensureVectors() const {
    if (vb) return;
    vb.emplace(*context, N, "fea_smooth/b");
    vx.emplace(*context, N, "fea_smooth/x");
    vp.emplace(*context, N, "fea_smooth/p");
    vr.emplace(*context, N, "fea_smooth/r");
  }
  void recordStep(gpu::CommandRecorder& rec, const DeviceNodalVector& b, DeviceNodalVector& x, DeviceNodalVector& p,
                  DeviceNodalVector& r, float omega, float beta) const {
    op->record(rec, x, r, &b);
    recordUpdate(rec, r, x, p, omega, beta);
  }
  void recordUpdate(gpu::CommandRecorder& rec, const DeviceNodalVector& r, DeviceNodalVector& x, DeviceNodalVector& p,
                    float omega, float beta) const {
    for (auto [n0, cnt] : ranges) {
      const SmoothPush push{cnt, omega, beta};
      rec.dispatchThreads(*kernel,
                          {{&gpu_dinv->buffer(), std::size_t(n0) * 48, std::size_t(cnt) * 48},
                           {&r.buffer(), std::size_t(n0) * 16, std::size_t(cnt) * 16},
                           {&p.buffer(), std::size_t(n0) * 16, std::size_t(cnt) * 16},
                           {&x.buffer(), std::size_t(n0) * 16, std::size_t(cnt) * 16}},
                          push, cnt, "fea_smooth");
    }
  }
  /// Runs the steps (omega_k, beta_k) on host arrays.
  void run(std::span<const float> b, std::span<float> x, std::span<float> p,
           const std::vector<std::pair<float, float>>& steps) const;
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
  if (op.backend() == gpu::Backend::Cpu) {
    const auto& a = op.impl();
    m.slot_dinv.assign(9 * a.S, 0.0f);
    for (std::size_t s = 0; s < a.S; ++s)
      if (a.slot_node[s] != kNone) std::copy_n(&m.dinv[9 * std::size_t(a.slot_node[s])], 9, &m.slot_dinv[9 * s]);
  }
  if (op.backend() == gpu::Backend::Gpu) {
    m.context = &op.context();
    m.kernel.emplace(*m.context, gpu::KernelDesc{.name = "fea_smooth",
                                                 .spirv = fea_smooth_spv,
                                                 .bindings = 4,
                                                 .push_constant_bytes = sizeof(SmoothPush),
                                                 .specialization = {kWorkgroupSize}});
    std::vector<gpu::Float4> rows(3 * m.N);
    for (std::size_t n = 0; n < m.N; ++n)
      for (int a = 0; a < 3; ++a)
        rows[3 * n + a] = {m.dinv[9 * n + 3 * a], m.dinv[9 * n + 3 * a + 1], m.dinv[9 * n + 3 * a + 2], 0.0f};
    m.gpu_dinv.emplace(*m.context, rows.size(), "fea_smooth/dinv");
    m.gpu_dinv->upload(rows);
    m.ranges = elementwiseRanges(m.N, 48, bindingLimit(*m.context, op.impl().limit));
  }
}

FeaSmooth::~FeaSmooth() = default;

const std::vector<float>& FeaSmooth::inverseDiagonalBlocks() const { return impl_->dinv; }

void FeaSmooth::Impl::run(std::span<const float> b, std::span<float> x, std::span<float> p,
                          const std::vector<std::pair<float, float>>& steps) const {
  const std::size_t dofs = 3 * N;
  checkSpan(b.size(), dofs, "b");
  checkSpan(x.size(), dofs, "x");
  checkSpan(p.size(), dofs, "p");
  if (steps.empty()) return;
  if (op->backend() == gpu::Backend::Gpu) {
    ensureVectors();
    uploadNodal(b, *vb);
    uploadNodal(x, *vx);
    uploadNodal(p, *vp);
    gpu::CommandRecorder rec(*context);
    for (auto [omega, beta] : steps) recordStep(rec, *vb, *vx, *vp, *vr, omega, beta);
    rec.submitAndWait();
    downloadNodal(*vx, x);
    downloadNodal(*vp, p);
    return;
  }
  const auto& a = op->impl();
  const float* bs = b.data();
  float* xs = x.data();
  float* ps = p.data();
  const float* Di = slot_dinv.data();
  const uint8_t* mask = a.mask.data();
  for (auto [omega, beta] : steps) {
    // The native step is one pass: the stencil reads the masked copy of x, so x is updated in place.
    a.runNative(xs, [=](std::size_t n, std::size_t slot, float v0, float v1, float v2) {
      const uint8_t f = mask[n];
      const float r0 = bs[3 * n] - ((f & 1) ? xs[3 * n] : v0);
      const float r1 = bs[3 * n + 1] - ((f & 2) ? xs[3 * n + 1] : v1);
      const float r2 = bs[3 * n + 2] - ((f & 4) ? xs[3 * n + 2] : v2);
      const float* d = Di + 9 * slot;
      for (int k = 0; k < 3; ++k) {
        const float z = d[3 * k] * r0 + d[3 * k + 1] * r1 + d[3 * k + 2] * r2;
        const float pk = beta == 0.0f ? omega * z : omega * z + beta * ps[3 * n + k];
        ps[3 * n + k] = pk;
        xs[3 * n + k] = xs[3 * n + k] + pk;
      }
    });
  }
}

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
  if (!impl_->kernel) throw Error("fea_smooth: recordStep needs the Vulkan backend (this smoother runs native)");
  const std::size_t N = impl_->N;
  if (b.size() != N || x.size() != N || p.size() != N || r.size() != N)
    throw InputError("fea_smooth: device vectors must have " + std::to_string(N) + " entries (one per node)");
  impl_->recordStep(rec, b, x, p, r, omega, beta);
}

void FeaSmooth::recordUpdate(gpu::CommandRecorder& rec, const DeviceNodalVector& r, DeviceNodalVector& x,
                             DeviceNodalVector& p, float omega, float beta) const {
  if (!impl_->kernel) throw Error("fea_smooth: recordUpdate needs the Vulkan backend (this smoother runs native)");
  const std::size_t N = impl_->N;
  if (r.size() != N || x.size() != N || p.size() != N)
    throw InputError("fea_smooth: device vectors must have " + std::to_string(N) + " entries (one per node)");
  if (&r.buffer() == &x.buffer() || &r.buffer() == &p.buffer() || &x.buffer() == &p.buffer())
    throw InputError("fea_smooth: recordUpdate needs three different vectors r, x, p");
  impl_->recordUpdate(rec, r, x, p, omega, beta);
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
