#pragma once
// @brief Geometric multigrid for the voxel elasticity operator: a hierarchy by 2x2x2 coarsening of the
// active voxels, per-element Galerkin coarse operators, Chebyshev (or damped Jacobi) smoothing with
// lambda_max(D^-1 A) estimated per level, a sparse direct solve (Eigen SimplicialLDLT) on the coarsest
// level, and the cycle that preconditions the conjugate gradients of ElasticitySolver (docs/fea-solver.md).
//
//   Multigrid mg(buildHexLevel(grid), Material{});   // numbering and transfers of all levels
//   mg.setConstraints(load.fixed_mask);              // Galerkin operators, smoothers, coarsest factorization
//   mg.vcycle(b.data(), x.data());                   // x ~= A^-1 b (float, 3 #N values of level 0)
//
// Levels. Level 0 is the given HexLevel; level l + 1 has the voxels floor(v / 2) of level l (edge
// doubled, same origin), numbered by buildHexLevel. Coarsening stops when a level has at most
// coarsest_max_dofs DOFs (or after `levels` levels when that is set).
//
// Transfers. P_l: level l+1 -> level l is trilinear interpolation of the coarse nodal values at the
// fine nodes (weights 1, 1/2, 1/4, 1/8; every fine node lies in the closure of its elements' coarse
// voxels, so it only needs their corners). The cycle uses the masked prolongation P~ = M_l P_l
// (fixed fine DOFs receive no correction) and the restriction P~^T.
//
// Coarse operators and Dirichlet conditions. With A_l = M_l K_l M_l + (I - M_l) (identity rows at
// fixed DOFs, see elasticity_operator.h), the Galerkin operator P~^T A_l P~ = P^T M_l K_l M_l P is
// computed element by element on the regular grid: K_E = sum over the <= 8 children c of coarse
// element E of P_c^T (M_c K_c M_c) P_c, with P_c = childProlongation(c) and M_c the child's fixed
// DOFs zeroed (exact: the sum over coarse elements is the assembled triple product). A coarse DOF
// is fixed when no free fine DOF depends on it, i.e. when its row of K_E is zero (its diagonal is
// exactly 0); it then gets an identity row like the fine fixed DOFs. Coarse element matrices are
// accumulated in double and stored as floats (576 per element, row-major: the GPU path uploads them;
// the native operator sums them into 3x3 block rows). The coarsest level keeps them in double too:
// it is assembled and factorized by SimplicialLDLT, with a 1e-6 relative diagonal shift when a pivot
// is below 1e-12 of the largest (coarsestWasSingular()).
//
// Smoothing. Chebyshev of degree smoothing_steps on D^-1 A over [chebyshev_lower, chebyshev_upper] *
// lambda_max, or smoothing_steps damped Jacobi sweeps with omega = jacobi_omega_factor / lambda_max
// (4 / (3 lambda_max)); lambda_max from lanczos_steps of Jacobi-preconditioned Lanczos (CG) from a
// seeded random vector. The same smoother runs before and after the coarse corrections, so the
// cycle is a symmetric operator (up to float rounding).
//
// Cycle. The finest level smooths, does one coarse correction and smooths again; every coarser level
// does cycle_index (2) coarse corrections: a W-cycle below the finest level. Thin shells coarsened
// beyond their wall thickness lose low-energy modes with one correction per level (forearm 3 mm shell:
// 46 iterations as a V-cycle, 27 with this at 1 mm voxels); the extra visits are cheap because each
// level is 4-5x smaller than the one above. cycle_index = 1 is the plain V-cycle.
//
// The cycle works in float (operators, vectors); reductions in double. Not thread-safe: one cycle at
// a time per object (it owns its work vectors).

#include <Eigen/SparseCholesky>
#include <Eigen/SparseCore>
#include <cstdint>
#include <memory>
#include <optional>
#include <span>
#include <vector>

#include "core/progress.h"
#include "fea/elasticity_operator.h"
#include "fea/voxel_grid.h"

namespace castforge::fea {

enum class Smoother { Chebyshev, DampedJacobi };

struct MultigridOptions {
  int levels = 0;                        ///< levels including the finest; 0 = auto (see coarsest_max_dofs)
  std::size_t coarsest_max_dofs = 6000;  ///< auto: coarsen until a level has at most this many DOFs
  Smoother smoother = Smoother::Chebyshev;
  int smoothing_steps = 2;               ///< Chebyshev degree or Jacobi sweeps, before and after the correction
  /// Coarse corrections per visit of each level below the finest (the cycle index): 1 = V-cycle,
  /// 2 = W-cycle below the finest level (the default: see "Cycle" above).
  int cycle_index = 2;
  double chebyshev_lower = 0.1;          ///< smoothed interval, as fractions of the lambda_max estimate
  double chebyshev_upper = 1.1;
  double jacobi_omega_factor = 4.0 / 3.0;  ///< omega = factor / lambda_max
  int lanczos_steps = 12;                ///< per level, for the lambda_max estimate
  uint64_t seed = 1;                     ///< of the Lanczos start vector
};

/// One level of the hierarchy (public so that a GPU path can upload it).
struct MultigridLevel {
  HexLevel hex;
  /// The operator A_l (fixed DOFs, element matrices on coarse levels); set by setConstraints.
  std::optional<ElasticityOperator> op;
  /// Coarse levels: #M x 8, the element of the next finer level at child position c (offset
  /// ((c & 1), (c >> 1) & 1, (c >> 2) & 1) inside the coarse voxel), kNone where that voxel is inactive.
  std::vector<uint32_t> children;
  /// All but the coarsest level: the prolongation from level l + 1, CSR by node of this level: node n
  /// takes weight prolong_weights[k] of coarse node prolong_nodes[k], k in [prolong_offsets[n],
  /// prolong_offsets[n + 1]) (the same weight for x, y, z).
  std::vector<uint32_t> prolong_offsets, prolong_nodes;
  std::vector<float> prolong_weights;
  /// Coarse levels: the transpose of the finer level's prolongation, CSR by node of this level.
  std::vector<uint32_t> restrict_offsets, restrict_nodes;
  std::vector<float> restrict_weights;
  std::vector<float> inverse_diagonal;   ///< 3 #N: 1 / A_ii
  double lambda_max = 0;                 ///< estimate of the largest eigenvalue of D^-1 A_l

  std::size_t dofCount() const { return 3 * hex.nodeCount(); }
};

/// The CSR transfers between a fine level and the next coarser one, and their fixed masks (views).
struct TransferOperators {
  std::size_t fine_nodes = 0, coarse_nodes = 0;
  /// By fine node: fine_nodes + 1 offsets into prolong_nodes / prolong_weights (coarse nodes).
  std::span<const uint32_t> prolong_offsets, prolong_nodes;
  std::span<const float> prolong_weights;
  /// By coarse node: coarse_nodes + 1 offsets into restrict_nodes / restrict_weights (fine nodes).
  std::span<const uint32_t> restrict_offsets, restrict_nodes;
  std::span<const float> restrict_weights;
  std::span<const uint8_t> fine_mask, coarse_mask;  ///< #N LoadCase bits each (empty = all free)
};

/// The transfers between level `fine` and the next coarser level `coarse` (views into both; the masks
/// of their operators, empty before setConstraints).
TransferOperators transferOperators(const MultigridLevel& fine, const MultigridLevel& coarse);

/// Restriction b_c = P~^T r_f: b_c[m] = Mc_m sum_k w_k Mf_{n_k} r_f[n_k], k over CSR row m, sums in
/// CSR order (3 floats per node; b_c overwritten). The loop both Multigrid's cycle and FeaTransfer's
/// native backend run; the arrays are trusted (FeaTransfer::create checks them).
void restrictMasked(const TransferOperators& t, const float* r_fine, float* b_coarse);
/// How prolongMasked writes the fine vector.
enum class ProlongWrite { Overwrite, Add };
/// Prolongation P~ x_c: per fine node n, s = sum_k w_k x_c[m_k] over CSR row n, then x_f[n] = Mf_n s
/// (Overwrite: 0 at fixed DOFs) or x_f[n] += Mf_n s (Add: fixed DOFs untouched).
void prolongMasked(const TransferOperators& t, const float* x_coarse, float* x_fine, ProlongWrite write);

class Multigrid {
 public:
  /// Builds the levels, children and transfers (no operators yet). Throws InputError for an invalid
  /// material or options.
  Multigrid(HexLevel finest, const Material& material, const MultigridOptions& options = {},
            const Progress& progress = {});
  ~Multigrid();
  Multigrid(const Multigrid&) = delete;
  Multigrid& operator=(const Multigrid&) = delete;

  /// Galerkin operators, fixed coarse DOFs, diagonals, lambda_max and the coarsest factorization for
  /// the finest level's fixed DOFs (#N LoadCase bits).
  void setConstraints(const std::vector<uint8_t>& fixed_mask, const Progress& progress = {});
  /// True when the coarsest operator was (near-)singular and factorized with a 1e-6 relative diagonal
  /// shift: the fixed DOFs may leave a rigid-body motion free.
  bool coarsestWasSingular() const { return coarsest_singular_; }
  /// The fixed_mask of the last setConstraints (empty before).
  const std::vector<uint8_t>& constraints() const { return constraints_; }

  /// One cycle from a zero initial guess: x = B b, with b and x 3 #N floats of level 0 (fixed DOFs
  /// of b are ignored, those of x are 0).
  void vcycle(const float* b, float* x);

  /// The cycle's pieces, for a device implementation of the same cycle (device_multigrid.h) and its
  /// tests. Restriction to level `coarse` (>= 1): b_c = P~^T r_f, r_f of level coarse - 1, fixed DOFs of
  /// both levels masked (3 #N floats each).
  void restrictVector(std::size_t coarse, const float* r_fine, float* b_coarse) const;
  /// Prolongation from level `coarse`: d_f = P~ x_c (overwritten; 0 at the fine fixed DOFs).
  void prolongVector(std::size_t coarse, const float* x_coarse, float* d_fine) const;
  /// The coarsest level's direct solve: x = A^-1 b (SimplicialLDLT in double, x 0 at fixed DOFs).
  void solveCoarsest(const float* b, float* x) const;

  std::size_t levelCount() const { return levels_.size(); }
  const MultigridLevel& level(std::size_t l) const { return *levels_[l]; }
  const MultigridOptions& options() const { return options_; }

  /// Wall times of the last setConstraints (ms).
  struct SetupTimings {
    double operators_ms = 0;  ///< finest operator, Galerkin coarse matrices, block rows, diagonals
    double lanczos_ms = 0;    ///< lambda_max estimates
    double coarsest_ms = 0;   ///< assembly and factorization of the coarsest level
  };
  const SetupTimings& setupTimings() const { return timings_; }
  const Material& material() const { return material_; }

 private:
  struct Work;
  void buildCoarseLevel(std::size_t fine);
  void galerkin(std::size_t coarse);
  void estimateLambdaMax(std::size_t l);
  void factorCoarsest();
  void cycle(std::size_t l);
  void smooth(std::size_t l, bool keep_residual);
  void restrictTo(std::size_t coarse);
  void prolongFrom(std::size_t coarse);

  Material material_;
  MultigridOptions options_;
  std::vector<std::unique_ptr<MultigridLevel>> levels_;
  std::vector<std::unique_ptr<Work>> work_;
  std::vector<uint8_t> constraints_;
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> coarsest_;
  bool coarsest_singular_ = false;
  SetupTimings timings_;
  std::vector<double> coarsest_matrices_;  ///< the coarsest level's element matrices in double (576 each)
};

}  // namespace castforge::fea
