// The native backend of fea/stiffness_kernels.h: TBB over blocks of kLanes nodes, one node per SIMD
// lane (GCC vector extensions; AVX-512 gathers and transposes where the build has them).
//
// The native kernels let the compiler fuse a * b + c into FMAs (GCC's default, -ffp-contract=fast; the
// shaders use fma() / dot()): both backends are fp32 and agree to float rounding, not bit for bit
// (docs/fea-kernels.md).

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_sort.h>

#include <algorithm>
#include <cstring>

#if defined(__AVX512F__) || defined(__AVX2__)
#include <immintrin.h>
#endif

#include "fea/detail/stiffness_backend.h"

namespace castforge::fea::detail {

namespace {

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
class NativeStiffness final : public StiffnessBackend {
 public:
  NativeStiffness(const HexLevel& level, const StiffnessData& data, std::vector<float> element_matrices)
      : N(data.N), coarse(data.coarse), mask(data.mask), matrices(std::move(element_matrices)) {
    std::copy_n(data.K, kMatrixFloats, K);
    std::copy_n(data.S27, 27 * 9, S27);
    buildNative(level);
  }

  void apply(const float* xs, float* ys) const override {
    const uint8_t* m = mask.data();
    runNative(xs, [=](std::size_t n, std::size_t, float v0, float v1, float v2) {
      const uint8_t f = m[n];
      ys[3 * n] = (f & 1) ? xs[3 * n] : v0;
      ys[3 * n + 1] = (f & 2) ? xs[3 * n + 1] : v1;
      ys[3 * n + 2] = (f & 4) ? xs[3 * n + 2] : v2;
    });
  }
  void residual(const float* bs, const float* xs, float* rs) const override {
    const uint8_t* m = mask.data();
    runNative(xs, [=](std::size_t n, std::size_t, float v0, float v1, float v2) {
      const uint8_t f = m[n];
      rs[3 * n] = bs[3 * n] - ((f & 1) ? xs[3 * n] : v0);
      rs[3 * n + 1] = bs[3 * n + 1] - ((f & 2) ? xs[3 * n + 1] : v1);
      rs[3 * n + 2] = bs[3 * n + 2] - ((f & 4) ? xs[3 * n + 2] : v2);
    });
  }
  std::unique_ptr<SmoothBackend> makeSmoother(std::span<const float> dinv) const override;

  const std::size_t N;
  const bool coarse;
  const std::vector<uint8_t>& mask;  // #N (the facade's)
  // Copies, not pointers into the facade: members the compiler can see are kept out of aliasing.
  alignas(64) float K[kMatrixFloats] = {};  // finest: the element matrix, row-major
  alignas(64) float S27[27 * 9] = {};       // finest: per neighbour t, the summed K blocks
  // The nodes in "slots", runs of nodes along the lane axis (the axis of the longest runs) each padded
  // to a multiple of kLanes, so a SIMD block is kLanes consecutive nodes of one run and its neighbours
  // t are mostly kLanes consecutive slots too (plain loads instead of gathers).
  std::size_t S = 0;        // slots (multiple of kLanes)
  std::size_t xstride = 0;  // S + 2 kLanes: per component in xm; slots >= S hold 0
  int lane_axis = 0;
  std::vector<uint32_t> slot_node;     // #S: the node in each slot, kNone for padding
  std::vector<uint32_t> neighbors;     // 27 x S (SoA): the slot of neighbour t, S (a zero) where none
  std::vector<int32_t> block_base;     // #blocks x 27: slot of lane 0's neighbour t when the lanes'
                                       // neighbours are consecutive slots (missing ones excepted), else -1
  std::vector<uint8_t> block_uniform;  // finest, #blocks: every node has 8 elements of one scale
  std::vector<uint8_t> block_corners;  // #blocks: bit c = some node of the block has an element at corner c
  std::vector<float> slot_scale;       // finest: 8 x S, the scale of the element at corner c (0: none)
  std::vector<float> matrices;         // coarse: #M x 576 until moved into slot_matrices
  std::vector<float> slot_matrices;    // coarse: per block, corner c, row a (3), column j (24), lane: row
                                       // 3c + a of the element at corner c of the lane's node (0 where
                                       // none), so a row entry of all lanes is one vector load
  mutable std::vector<float> xm;       // scratch: x with fixed DOFs zeroed, by slot, 3 x xstride
  // The vectorized copy into xm (AVX-512): per slot its node (0 for padding) and free bits (0 for
  // padding); per block whether it may read 4 floats per node (not for a block with node N - 1).
  std::vector<uint32_t> copy_source;
  std::vector<uint8_t> copy_free, copy_simd;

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
};

/// The smoothing step fused into the stencil pass: the stencil reads the masked copy of x, so x is
/// updated in place.
class NativeSmooth final : public SmoothBackend {
 public:
  NativeSmooth(const NativeStiffness& op, std::span<const float> dinv) : op_(op), slot_dinv_(9 * op.S, 0.0f) {
    for (std::size_t s = 0; s < op.S; ++s)
      if (op.slot_node[s] != kNone) std::copy_n(&dinv[9 * std::size_t(op.slot_node[s])], 9, &slot_dinv_[9 * s]);
  }
  void run(const float* bs, float* xs, float* ps, std::span<const std::pair<float, float>> steps) const override {
    const float* Di = slot_dinv_.data();
    const uint8_t* mask = op_.mask.data();
    for (auto [omega, beta] : steps) {
      op_.runNative(xs, [=](std::size_t n, std::size_t slot, float v0, float v1, float v2) {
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

 private:
  const NativeStiffness& op_;
  std::vector<float> slot_dinv_;  // D^-1 by slot (the stencil's order), contiguous per block
};

std::unique_ptr<SmoothBackend> NativeStiffness::makeSmoother(std::span<const float> dinv) const {
  return std::make_unique<NativeSmooth>(*this, dinv);
}

}  // namespace

std::unique_ptr<StiffnessBackend> makeNativeStiffness(const HexLevel& level, const StiffnessData& data,
                                                      std::vector<float> matrices) {
  return std::make_unique<NativeStiffness>(level, data, std::move(matrices));
}

}  // namespace castforge::fea::detail
