#pragma once
// @brief Matrix-free stiffness operator of one level of the voxel FEA, with constrained DOFs as
// identity rows, and its assembled Eigen matrix (the CPU reference and the coarsest direct solve).
//
//   HexLevel level = buildHexLevel(grid);
//   ElasticityOperator A = ElasticityOperator::finest(level, Material{}, load.fixed_mask);
//   A.apply(u.data(), y.data());                       // y = A u, 3 #N values (x, y, z per node)
//   Eigen::SparseMatrix<double> K = assembleStiffness(A);  // the same A, assembled
//
// The operator is A = M K M + (I - M): K = sum_e K_e over the elements, M = diag(1 on free DOFs, 0 on
// fixed ones), so a fixed DOF has an identity row and column and the system A u = M f has u = 0 there.
//   - finest level: K_e = E h s_e K_unit(nu) (unitHexStiffness, E = material modulus, h = element size,
//     s_e = level.element_scale[e]);
//   - coarse level (multigrid.h): K_e = the 24x24 matrix given per element (576 floats, row-major).
// apply() exists in double and in float. On the finest level the double one is exact to rounding (the
// outer conjugate gradients; agrees with the assembled matrix to ~1e-15) and the float one has float
// entries and sums (the smoothers, ~1e-7 relative). On a coarse level both use the float block rows
// (each block entry the sum of element entries rounded once to float, ~1e-7 relative).
//   - finest level: matrix-free, element by element (gather u_e, E h s_e K_unit u_e, scatter), in two
//     passes over slabs of element layers across the longest axis (slabs s and s + 2 share no node),
//     the slabs of a pass in parallel with TBB, so no two threads write the same node;
//   - coarse level: the element matrices summed once into 3x3 block rows (CSR by node, at most 27
//     blocks per row, floats; fixed DOFs folded in), applied row by row: streaming the blocks costs
//     less memory traffic than re-reading 576 floats per element.

#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <array>
#include <cstdint>
#include <vector>

#include "fea/voxel_grid.h"

namespace castforge::fea {

class ElasticityOperator {
 public:
  /// The finest level. `fixed_mask`: #N LoadCase bits (bit d = DOF d of the node fixed) or empty (all
  /// free). `level` is referenced, not copied: it must outlive the operator. Throws InputError for a
  /// fixed_mask of the wrong size or an invalid material.
  static ElasticityOperator finest(const HexLevel& level, const Material& material, std::vector<uint8_t> fixed_mask);
  /// A level with explicit element matrices: `element_matrices` #M x 576 floats, row-major, symmetric.
  static ElasticityOperator withElementMatrices(const HexLevel& level, std::vector<float> element_matrices,
                                                std::vector<uint8_t> fixed_mask);

  std::size_t dofCount() const { return 3 * level_->nodeCount(); }
  const HexLevel& level() const { return *level_; }
  const std::vector<uint8_t>& fixedMask() const { return fixed_mask_; }
  /// True when the level uses explicit element matrices (coarse level), false for E h s_e K_unit.
  bool hasElementMatrices() const { return !element_matrices_.empty(); }
  /// #M x 576 floats (empty on the finest level).
  const std::vector<float>& elementMatrices() const { return element_matrices_; }
  /// The unconstrained K_e of element e (double; from the floats on a coarse level).
  Eigen::Matrix<double, 24, 24> elementMatrix(std::size_t e) const;
  /// Finest level: the factor E h s_e of element e on unitHexStiffness (1 on a coarse level).
  double elementFactor(std::size_t e) const { return hasElementMatrices() ? 1.0 : double(scale_[e]); }
  /// Bit 3c + d set = DOF d of local corner c of element e is fixed.
  uint32_t elementFixedBits(std::size_t e) const { return element_fixed_[e]; }

  /// y = A u; u and y hold dofCount() values and must not overlap.
  void apply(const double* u, double* y) const;
  void apply(const float* u, float* y) const;
  /// The diagonal of A (1 at fixed DOFs), dofCount() values.
  std::vector<double> diagonal() const;

 private:
  ElasticityOperator(const HexLevel& level, std::vector<uint8_t> fixed_mask);
  template <typename T>
  void applyImpl(const T* u, T* y) const;
  void buildSlabs();
  void buildBlockRows();

  const HexLevel* level_ = nullptr;
  std::vector<uint8_t> fixed_mask_;          ///< #N bits (all zero when none fixed)
  std::vector<uint32_t> fixed_nodes_;        ///< nodes with a nonzero fixed_mask_
  std::vector<uint32_t> element_fixed_;      ///< #M: bit 3c + d = local DOF fixed
  // finest level: elements in slabs across the longest axis, per pass (even / odd slabs), CSR
  std::array<std::vector<uint32_t>, 2> slab_offsets_, slab_elements_;
  // finest level
  Eigen::Matrix<double, 24, 24> unit_double_;
  Eigen::Matrix<float, 24, 24> unit_float_;
  std::vector<float> scale_;                 ///< #M: E h s_e
  // coarse level: the element matrices, and A assembled as 3x3 block rows (CSR by node) for apply()
  std::vector<float> element_matrices_;
  std::vector<uint32_t> row_offsets_, block_cols_;
  std::vector<float> blocks_;                ///< 9 per block, row-major
};

namespace detail {
/// Advises the 2 MB-aligned part of [data, data + bytes) as transparent huge pages (Linux madvise;
/// a no-op elsewhere). First-touch page faults cost ~3 ms per MB in the virtual machines castforge
/// was measured on (docs/fea-solver.md), 512x fewer with 2 MB pages.
void adviseHugePages(void* data, std::size_t bytes);
/// Resizes v to n value-initialized elements; a large fresh allocation is advised first.
template <typename T>
void resizeLarge(std::vector<T>& v, std::size_t n) {
  if (n * sizeof(T) >= (std::size_t(4) << 20) && v.capacity() < n) {
    std::vector<T>().swap(v);
    v.reserve(n);
    adviseHugePages(v.data(), n * sizeof(T));
  }
  v.resize(n);
}
}  // namespace detail

/// The assembled A of `op` (identity rows and columns at fixed DOFs), dofCount() square, double.
Eigen::SparseMatrix<double> assembleStiffness(const ElasticityOperator& op);
/// The assembled A of the finest level of `level` for `material` and `fixed_mask` (empty = all free: K).
Eigen::SparseMatrix<double> assembleStiffness(const HexLevel& level, const Material& material,
                                              const std::vector<uint8_t>& fixed_mask = {});

}  // namespace castforge::fea
