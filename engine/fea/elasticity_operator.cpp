#include "fea/elasticity_operator.h"

#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <string>
#include <type_traits>

#ifdef __linux__
#include <sys/mman.h>
#endif

#include "core/error.h"
#include "core/text.h"
#include "fea/hex_element.h"

namespace castforge::fea {

namespace {

constexpr std::size_t kNodeGrain = 2048;      // nodes (or vector entries) per TBB task
constexpr std::size_t kSerialBelow = 4096;    // smaller loops run on the calling thread
constexpr int64_t kTargetSlabs = 64;          // slabs across the slab axis of the finest level (at most)

// ye = K ue for a symmetric 24x24 K (column j = row j), as 24 column updates of 24 accumulators held
// in vector registers (GCC/Clang vector extensions: 16 + 8 floats or 3 x 8 doubles). Four independent
// accumulator sets (columns j mod 4) hide the latency of the chained multiply-adds.
using V16f = float __attribute__((vector_size(64)));
using V8f = float __attribute__((vector_size(32)));
using V8d = double __attribute__((vector_size(64)));

template <typename V>
inline V loadVector(const void* p) {
  V v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

inline void elementProduct(const float* __restrict K, const float* __restrict ue, float* __restrict ye) {
  V16f a0[4] = {}, b0;
  V8f a1[4] = {}, b1;
  for (int j = 0; j < 24; j += 4)
    for (int k = 0; k < 4; ++k) {
      const float uj = ue[j + k];
      a0[k] += loadVector<V16f>(K + 24 * (j + k)) * uj;
      a1[k] += loadVector<V8f>(K + 24 * (j + k) + 16) * uj;
    }
  b0 = (a0[0] + a0[1]) + (a0[2] + a0[3]);
  b1 = (a1[0] + a1[1]) + (a1[2] + a1[3]);
  std::memcpy(ye, &b0, sizeof b0);
  std::memcpy(ye + 16, &b1, sizeof b1);
}

inline void elementProduct(const double* __restrict K, const double* __restrict ue, double* __restrict ye) {
  V8d a[4][3] = {};
  for (int j = 0; j < 24; j += 4)
    for (int k = 0; k < 4; ++k) {
      const double uj = ue[j + k];
      for (int r = 0; r < 3; ++r) a[k][r] += loadVector<V8d>(K + 24 * (j + k) + 8 * r) * uj;
    }
  for (int r = 0; r < 3; ++r) {
    const V8d b = (a[0][r] + a[1][r]) + (a[2][r] + a[3][r]);
    std::memcpy(ye + 8 * r, &b, sizeof b);
  }
}

/// Float matrix, double vectors (coarse levels applied in double: tests, references).
inline void elementProduct(const float* __restrict K, const double* __restrict ue, double* __restrict ye) {
  double acc[24] = {};
  for (int j = 0; j < 24; ++j)
    for (int i = 0; i < 24; ++i) acc[i] += double(K[24 * j + i]) * ue[j];
  std::memcpy(ye, acc, sizeof acc);
}

template <typename F>
void forRange(std::size_t n, F&& f, std::size_t grain) {
  if (n < kSerialBelow) {
    f(std::size_t(0), n);
  } else {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, grain),
                      [&](const tbb::blocked_range<std::size_t>& r) { f(r.begin(), r.end()); });
  }
}

}  // namespace

void detail::adviseHugePages(void* data, std::size_t bytes) {
#ifdef __linux__
  constexpr uintptr_t kHuge = uintptr_t(2) << 20;
  const uintptr_t begin = (reinterpret_cast<uintptr_t>(data) + kHuge - 1) & ~(kHuge - 1);
  const uintptr_t end = (reinterpret_cast<uintptr_t>(data) + bytes) & ~(kHuge - 1);
  if (end > begin) madvise(reinterpret_cast<void*>(begin), end - begin, MADV_HUGEPAGE);  // advice only
#else
  (void)data, (void)bytes;
#endif
}

ElasticityOperator::ElasticityOperator(const HexLevel& level, std::vector<uint8_t> fixed_mask) : level_(&level) {
  const std::size_t N = level.nodeCount(), M = level.elementCount();
  CASTFORGE_ASSERT(level.element_nodes.size() == 8 * M, "HexLevel element_nodes size");
  if (fixed_mask.empty()) fixed_mask.assign(N, 0);
  if (fixed_mask.size() != N)
    throw InputError("load case: fixed_mask has " + std::to_string(fixed_mask.size()) + " entries for " +
                     std::to_string(N) + " nodes");
  for (std::size_t n = 0; n < N; ++n) {
    if (fixed_mask[n] & ~7u)
      throw InputError("load case: fixed_mask[" + std::to_string(n) + "] = " + std::to_string(int(fixed_mask[n])) +
                       " has bits other than 0-2 (x, y, z)");
    if (fixed_mask[n]) fixed_nodes_.push_back(uint32_t(n));
  }
  fixed_mask_ = std::move(fixed_mask);
  element_fixed_.assign(M, 0);
  for (std::size_t e = 0; e < M; ++e) {
    uint32_t bits = 0;
    for (int c = 0; c < 8; ++c) bits |= uint32_t(fixed_mask_[level.element_nodes[8 * e + c]]) << (3 * c);
    element_fixed_[e] = bits;
    for (int p = 0; p < 4; ++p)  // the finest level's gather relies on it (HexLevel numbering)
      CASTFORGE_ASSERT(level.element_nodes[8 * e + 2 * p + 1] == level.element_nodes[8 * e + 2 * p] + 1,
                       "corners 2p and 2p + 1 are not consecutive nodes");
  }
}

void ElasticityOperator::buildSlabs() {
  // Slabs of `thickness` element layers across one axis; slabs s and s + 2 share no node, so the even
  // slabs run in parallel, then the odd ones. Within a slab, elements in their order. The axis: the
  // slowest of the (k, j, i) order (z, then y) that spans enough layers for 16 slabs, since slabs
  // across it are contiguous runs of the sorted elements (cache-friendly); else the longest axis.
  const HexLevel& level = *level_;
  const std::size_t M = level.elementCount();
  IntCoord lo = level.element_coords[0], hi = lo;
  for (const auto& v : level.element_coords)
    for (int d = 0; d < 3; ++d) lo[d] = std::min(lo[d], v[d]), hi[d] = std::max(hi[d], v[d]);
  int axis = 0;
  for (int d = 1; d < 3; ++d)
    if (hi[d] - lo[d] > hi[axis] - lo[axis]) axis = d;
  for (const int d : {1, 2})
    if (int64_t(hi[d]) - lo[d] + 1 >= 16) axis = d;
  const int64_t extent = int64_t(hi[axis]) - lo[axis] + 1;
  const int64_t thickness = std::max<int64_t>(1, (extent + kTargetSlabs - 1) / kTargetSlabs);
  const std::size_t slabs = std::size_t((extent + thickness - 1) / thickness);
  std::vector<uint32_t> count(slabs + 1, 0);
  auto slabOf = [&](std::size_t e) { return std::size_t((int64_t(level.element_coords[e][axis]) - lo[axis]) / thickness); };
  for (std::size_t e = 0; e < M; ++e) ++count[slabOf(e) + 1];
  for (int pass = 0; pass < 2; ++pass) {
    auto& offsets = slab_offsets_[pass];
    auto& elements = slab_elements_[pass];
    offsets.assign(1, 0);
    for (std::size_t s = std::size_t(pass); s < slabs; s += 2) offsets.push_back(offsets.back() + count[s + 1]);
    elements.resize(offsets.back());
    std::vector<uint32_t> fill(offsets.begin(), offsets.end() - 1);
    for (std::size_t e = 0; e < M; ++e) {
      const std::size_t sl = slabOf(e);
      if (sl % 2 == std::size_t(pass)) elements[fill[sl / 2]++] = uint32_t(e);
    }
  }
}

void ElasticityOperator::buildBlockRows() {
  // Row n holds the 3x3 blocks of A coupling node n with each node of its elements (at most 27),
  // summed over the elements; fixed DOFs get zero rows and columns and a 1 on the diagonal.
  const HexLevel& level = *level_;
  const std::size_t N = level.nodeCount();
  row_offsets_.assign(N + 1, 0);
  // The nodes of node n's elements, in increasing index (= slot) order.
  auto neighboursOf = [&](std::size_t n, std::array<uint32_t, 27>& out) {
    int k = 0;
    const IntCoord& p = level.node_coords[n];
    std::array<uint32_t, 27> slot;
    slot.fill(kNone);
    for (int c = 0; c < 8; ++c) {
      const uint32_t e = level.node_elements[8 * n + c];
      if (e == kNone) continue;
      for (int c2 = 0; c2 < 8; ++c2) {
        const uint32_t m = level.element_nodes[8 * std::size_t(e) + c2];
        const IntCoord& q = level.node_coords[m];
        slot[(q[0] - p[0] + 1) + 3 * (q[1] - p[1] + 1) + 9 * (q[2] - p[2] + 1)] = m;
      }
    }
    for (const uint32_t m : slot)
      if (m != kNone) out[k++] = m;
    return k;
  };
  tbb::parallel_for(std::size_t(0), N, [&](std::size_t n) {
    std::array<uint32_t, 27> tmp;
    row_offsets_[n + 1] = uint32_t(neighboursOf(n, tmp));
  });
  for (std::size_t n = 0; n < N; ++n) row_offsets_[n + 1] += row_offsets_[n];
  detail::resizeLarge(block_cols_, row_offsets_[N]);
  detail::resizeLarge(blocks_, 9 * std::size_t(row_offsets_[N]));
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, N, 256), [&](const tbb::blocked_range<std::size_t>& range) {
    std::array<uint32_t, 27> cols;
    double acc[27][9];
    for (std::size_t n = range.begin(); n < range.end(); ++n) {
      const int k = neighboursOf(n, cols);
      std::copy(cols.begin(), cols.begin() + k, block_cols_.begin() + row_offsets_[n]);
      for (int j = 0; j < k; ++j) std::fill(acc[j], acc[j] + 9, 0.0);
      for (int c = 0; c < 8; ++c) {
        const uint32_t e = level.node_elements[8 * n + c];
        if (e == kNone) continue;
        const float* Ke = &element_matrices_[576 * std::size_t(e)];
        for (int c2 = 0; c2 < 8; ++c2) {
          const uint32_t m = level.element_nodes[8 * std::size_t(e) + c2];
          const int j = int(std::lower_bound(cols.begin(), cols.begin() + k, m) - cols.begin());
          for (int a = 0; a < 3; ++a)
            for (int b = 0; b < 3; ++b) acc[j][3 * a + b] += double(Ke[24 * (3 * c + a) + 3 * c2 + b]);
        }
      }
      const uint8_t fn = fixed_mask_[n];
      for (int j = 0; j < k; ++j) {
        const uint8_t fm = fixed_mask_[cols[j]];
        float* out = &blocks_[9 * (std::size_t(row_offsets_[n]) + j)];
        for (int a = 0; a < 3; ++a)
          for (int b = 0; b < 3; ++b) {
            const bool fixed = (fn >> a & 1) || (fm >> b & 1);
            out[3 * a + b] = fixed ? ((cols[j] == n && a == b) ? 1.0f : 0.0f) : float(acc[j][3 * a + b]);
          }
      }
    }
  });
}

ElasticityOperator ElasticityOperator::finest(const HexLevel& level, const Material& material,
                                              std::vector<uint8_t> fixed_mask) {
  if (!(material.youngs_modulus_mpa > 0) || !std::isfinite(material.youngs_modulus_mpa))
    throw InputError("material " + material.name + ": youngs_modulus_mpa = " + formatNumber(material.youngs_modulus_mpa) +
                     " is not a positive number");
  ElasticityOperator op(level, std::move(fixed_mask));
  op.unit_double_ = unitHexStiffness(material.poisson_ratio);
  op.unit_float_ = op.unit_double_.cast<float>();
  const std::size_t M = level.elementCount();
  CASTFORGE_ASSERT(level.element_scale.size() == M, "HexLevel element_scale size");
  op.scale_.resize(M);
  const double eh = material.youngs_modulus_mpa * level.element_size_mm;
  for (std::size_t e = 0; e < M; ++e) op.scale_[e] = float(eh * level.element_scale[e]);
  op.buildSlabs();
  return op;
}

ElasticityOperator ElasticityOperator::withElementMatrices(const HexLevel& level, std::vector<float> element_matrices,
                                                           std::vector<uint8_t> fixed_mask) {
  CASTFORGE_ASSERT(element_matrices.size() == 576 * level.elementCount(), "element_matrices size");
  ElasticityOperator op(level, std::move(fixed_mask));
  op.element_matrices_ = std::move(element_matrices);
  op.buildBlockRows();
  return op;
}

Eigen::Matrix<double, 24, 24> ElasticityOperator::elementMatrix(std::size_t e) const {
  if (!hasElementMatrices()) return double(scale_[e]) * unit_double_;
  return Eigen::Map<const Eigen::Matrix<float, 24, 24, Eigen::RowMajor>>(&element_matrices_[576 * e]).cast<double>();
}

template <typename T>
void ElasticityOperator::applyImpl(const T* u, T* y) const {
  if (hasElementMatrices()) {
    // Coarse level: y_n = sum over the row's blocks B_nm u_m (fixed DOFs are inside the blocks).
    const std::size_t N = level_->nodeCount();
    forRange(N, [&](std::size_t b, std::size_t end) {
      for (std::size_t n = b; n < end; ++n) {
        T s0 = 0, s1 = 0, s2 = 0;
        for (uint32_t k = row_offsets_[n]; k < row_offsets_[n + 1]; ++k) {
          const float* B = &blocks_[9 * std::size_t(k)];
          const T* um = u + 3 * std::size_t(block_cols_[k]);
          const T u0 = um[0], u1 = um[1], u2 = um[2];
          s0 += T(B[0]) * u0 + T(B[1]) * u1 + T(B[2]) * u2;
          s1 += T(B[3]) * u0 + T(B[4]) * u1 + T(B[5]) * u2;
          s2 += T(B[6]) * u0 + T(B[7]) * u1 + T(B[8]) * u2;
        }
        y[3 * n] = s0, y[3 * n + 1] = s1, y[3 * n + 2] = s2;
      }
    }, kNodeGrain);
    return;
  }
  // Finest level: element by element, E h s_e K_unit u_e scattered to the nodes, in two passes of
  // node-disjoint slabs.
  const std::size_t n3 = dofCount();
  const uint32_t* en = level_->element_nodes.data();
  forRange(n3, [&](std::size_t b, std::size_t end) { std::fill(y + b, y + end, T(0)); }, kNodeGrain);
  const T* unit = nullptr;
  if constexpr (std::is_same_v<T, float>) unit = unit_float_.data();
  else unit = unit_double_.data();
  for (int pass = 0; pass < 2; ++pass) {
    const auto& offsets = slab_offsets_[pass];
    const auto& elements = slab_elements_[pass];
    auto slab = [&](std::size_t s) {
      alignas(64) T ue[24], ye[24];
      for (uint32_t i = offsets[s]; i < offsets[s + 1]; ++i) {
        const uint32_t e = elements[i];
        const uint32_t* nodes = en + 8 * std::size_t(e);
        // Corners 2p and 2p + 1 differ by +1 in x: consecutive nodes in the (k, j, i) order, so
        // each pair is 6 contiguous values.
        for (int p = 0; p < 4; ++p) std::memcpy(ue + 6 * p, u + 3 * std::size_t(nodes[2 * p]), 6 * sizeof(T));
        const uint32_t fixed = element_fixed_[e];
        if (fixed)
          for (int k = 0; k < 24; ++k)
            if (fixed >> k & 1) ue[k] = 0;
        elementProduct(unit, ue, ye);
        const T s_e = T(scale_[e]);
        if (fixed)
          for (int k = 0; k < 24; ++k)
            if (fixed >> k & 1) ye[k] = 0;
        for (int p = 0; p < 4; ++p) {
          T* yn = y + 3 * std::size_t(nodes[2 * p]);
          for (int k = 0; k < 6; ++k) yn[k] += s_e * ye[6 * p + k];
        }
      }
    };
    const std::size_t slabs = offsets.size() - 1;
    if (elements.size() < kSerialBelow) {
      for (std::size_t s = 0; s < slabs; ++s) slab(s);
    } else {
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, slabs, 1), [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t s = r.begin(); s < r.end(); ++s) slab(s);
      });
    }
  }
  for (const uint32_t n : fixed_nodes_)
    for (int d = 0; d < 3; ++d)
      if (fixed_mask_[n] >> d & 1) y[3 * std::size_t(n) + d] = u[3 * std::size_t(n) + d];
}

void ElasticityOperator::apply(const double* u, double* y) const { applyImpl(u, y); }
void ElasticityOperator::apply(const float* u, float* y) const { applyImpl(u, y); }

std::vector<double> ElasticityOperator::diagonal() const {
  const std::size_t N = level_->nodeCount();
  std::vector<double> diag;
  detail::resizeLarge(diag, 3 * N);
  forRange(N, [&](std::size_t n0, std::size_t n1) {
    for (std::size_t n = n0; n < n1; ++n)
      for (int d = 0; d < 3; ++d) {
        double s = 0;
        for (int c = 0; c < 8; ++c) {
          const uint32_t e = level_->node_elements[8 * n + c];
          if (e == kNone) continue;
          const int k = 3 * c + d;
          s += hasElementMatrices() ? double(element_matrices_[576 * std::size_t(e) + 25 * k])
                                    : double(scale_[e]) * unit_double_(k, k);
        }
        diag[3 * n + d] = (fixed_mask_[n] >> d & 1) ? 1.0 : s;
      }
  }, kNodeGrain);
  return diag;
}

Eigen::SparseMatrix<double> assembleStiffness(const ElasticityOperator& op) {
  const HexLevel& level = op.level();
  const std::size_t M = level.elementCount();
  const auto& mask = op.fixedMask();
  auto isFixed = [&](uint32_t node, int d) { return (mask[node] >> d & 1) != 0; };
  std::vector<Eigen::Triplet<double, int>> triplets;
  triplets.reserve(M * 576 + op.dofCount());
  for (std::size_t e = 0; e < M; ++e) {
    const Eigen::Matrix<double, 24, 24> K = op.elementMatrix(e);
    const uint32_t* nodes = &level.element_nodes[8 * e];
    for (int a = 0; a < 24; ++a) {
      if (isFixed(nodes[a / 3], a % 3)) continue;
      for (int b = 0; b < 24; ++b) {
        if (isFixed(nodes[b / 3], b % 3)) continue;
        triplets.emplace_back(int(3 * nodes[a / 3] + a % 3), int(3 * nodes[b / 3] + b % 3), K(a, b));
      }
    }
  }
  for (std::size_t n = 0; n < level.nodeCount(); ++n)
    for (int d = 0; d < 3; ++d)
      if (isFixed(uint32_t(n), d)) triplets.emplace_back(int(3 * n + d), int(3 * n + d), 1.0);
  Eigen::SparseMatrix<double> A(int(op.dofCount()), int(op.dofCount()));
  A.setFromTriplets(triplets.begin(), triplets.end());
  return A;
}

Eigen::SparseMatrix<double> assembleStiffness(const HexLevel& level, const Material& material,
                                              const std::vector<uint8_t>& fixed_mask) {
  return assembleStiffness(ElasticityOperator::finest(level, material, fixed_mask));
}

}  // namespace castforge::fea
