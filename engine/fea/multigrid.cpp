#include "fea/multigrid.h"

#include <tbb/parallel_for.h>

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <random>
#include <string>

#include "core/error.h"
#include "core/random.h"
#include "core/text.h"
#include "fea/hex_element.h"

namespace castforge::fea {

namespace {

constexpr std::size_t kMaxLevels = 16;
constexpr std::size_t kSerialBelow = 16384;  // vector loops shorter than this run on the calling thread

/// f(begin, end) over [0, n), in parallel for long ranges.
template <typename F>
void forChunks(std::size_t n, F&& f) {
  if (n < kSerialBelow) {
    f(std::size_t(0), n);
  } else {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 4096),
                      [&](const tbb::blocked_range<std::size_t>& r) { f(r.begin(), r.end()); });
  }
}

bool lessZyx(const IntCoord& a, const IntCoord& b) {
  if (a[2] != b[2]) return a[2] < b[2];
  if (a[1] != b[1]) return a[1] < b[1];
  return a[0] < b[0];
}

IntCoord half(const IntCoord& v) { return {v[0] >> 1, v[1] >> 1, v[2] >> 1}; }  // floor(v / 2)

/// The nonzero weights W[a][b] (fine corner a, coarse corner b) of one child's prolongation
/// P = W (x) I3: 27 of 64 on average.
struct ChildWeights {
  int count = 0;
  uint8_t a[64], b[64];
  double w[64];
};

/// out += scale P^T K P for a symmetric 24x24 K (row-major), in two passes of row updates over three
/// contiguous rows (72 doubles, vectorized): U = P^T K (U[3b + j] += w K[3a + j]), then
/// out += P^T U^T, since U^T = K P.
void addChildGalerkin(const double* K, const ChildWeights& W, double scale, double* out) {
  alignas(64) double U[576] = {}, Ut[576];
  for (int k = 0; k < W.count; ++k) {
    const double w = W.w[k];
    const double* src = K + 72 * W.a[k];
    double* dst = U + 72 * W.b[k];
    for (int i = 0; i < 72; ++i) dst[i] += w * src[i];
  }
  for (int i = 0; i < 24; ++i)
    for (int j = 0; j < 24; ++j) Ut[24 * j + i] = U[24 * i + j];
  for (int k = 0; k < W.count; ++k) {
    const double w = scale * W.w[k];
    const double* src = Ut + 72 * W.a[k];
    double* dst = out + 72 * W.b[k];
    for (int i = 0; i < 72; ++i) dst[i] += w * src[i];
  }
}

using RowMap24Base = Eigen::Map<Eigen::Matrix<double, 24, 24, Eigen::RowMajor>>;
/// A row-major 24x24 view of 576 doubles.
inline RowMap24Base RowMap24(double* p) { return RowMap24Base(p); }

}  // namespace

/// Work vectors of one level, 3 #N floats each.
struct Multigrid::Work {
  std::vector<float> b, x, r, d, t;
  explicit Work(std::size_t n) {
    for (auto* v : {&b, &x, &r, &d, &t}) detail::resizeLarge(*v, n);
  }
};

Multigrid::Multigrid(HexLevel finest, const Material& material, const MultigridOptions& options,
                     const Progress& progress)
    : material_(material), options_(options) {
  if (!(material.youngs_modulus_mpa > 0) || !std::isfinite(material.youngs_modulus_mpa))
    throw InputError("material " + material.name + ": youngs_modulus_mpa = " + formatNumber(material.youngs_modulus_mpa) +
                     " is not a positive number");
  if (!(material.poisson_ratio > -1 && material.poisson_ratio < 0.5))
    throw InputError("material " + material.name + ": poisson_ratio = " + formatNumber(material.poisson_ratio) +
                     " is outside (-1, 0.5)");
  if (options.levels < 0 || options.levels > int(kMaxLevels))
    throw InputError("multigrid options: levels = " + std::to_string(options.levels) + " is outside 0 (auto) .. " +
                     std::to_string(kMaxLevels));
  if (options.smoothing_steps < 1)
    throw InputError("multigrid options: smoothing_steps = " + std::to_string(options.smoothing_steps) + " is below 1");
  if (!(options.chebyshev_lower > 0 && options.chebyshev_lower < options.chebyshev_upper))
    throw InputError("multigrid options: chebyshev interval [" + formatNumber(options.chebyshev_lower) + ", " +
                     formatNumber(options.chebyshev_upper) + "] is not 0 < lower < upper");
  if (!(options.jacobi_omega_factor > 0 && options.jacobi_omega_factor < 2))
    throw InputError("multigrid options: jacobi_omega_factor = " + formatNumber(options.jacobi_omega_factor) +
                     " is outside (0, 2)");
  if (options.cycle_index < 1 || options.cycle_index > 3)
    throw InputError("multigrid options: cycle_index = " + std::to_string(options.cycle_index) + " is outside 1 .. 3");
  if (options.lanczos_steps < 2)
    throw InputError("multigrid options: lanczos_steps = " + std::to_string(options.lanczos_steps) + " is below 2");
  if (options.coarsest_max_dofs < 1) throw InputError("multigrid options: coarsest_max_dofs is 0");

  levels_.push_back(std::make_unique<MultigridLevel>());
  levels_[0]->hex = std::move(finest);
  for (;;) {
    const std::size_t l = levels_.size() - 1;
    if (options.levels > 0 ? levels_.size() >= std::size_t(options.levels)
                           : levels_[l]->dofCount() <= options.coarsest_max_dofs)
      break;
    if (levels_.size() >= kMaxLevels) break;
    reportProgress(progress, "fea multigrid hierarchy", double(l) / double(l + 2));
    buildCoarseLevel(l);
    if (levels_.back()->dofCount() >= levels_[l]->dofCount()) {  // nothing left to coarsen
      levels_.pop_back();
      levels_[l]->prolong_offsets.clear(), levels_[l]->prolong_nodes.clear(), levels_[l]->prolong_weights.clear();
      break;
    }
  }
  for (const auto& level : levels_) work_.push_back(std::make_unique<Work>(level->dofCount()));
  reportProgress(progress, "fea multigrid hierarchy", 1.0);
}

Multigrid::~Multigrid() = default;

void Multigrid::buildCoarseLevel(std::size_t fine_index) {
  MultigridLevel& fine = *levels_[fine_index];
  const HexLevel& fh = fine.hex;
  VoxelGrid grid;
  grid.origin_mm = fh.origin_mm;
  grid.voxel_size_mm = 2 * fh.element_size_mm;
  grid.voxels.resize(fh.elementCount());
  for (std::size_t e = 0; e < fh.elementCount(); ++e) grid.voxels[e] = half(fh.element_coords[e]);
  std::sort(grid.voxels.begin(), grid.voxels.end(), lessZyx);
  grid.voxels.erase(std::unique(grid.voxels.begin(), grid.voxels.end()), grid.voxels.end());

  auto coarse_ptr = std::make_unique<MultigridLevel>();
  MultigridLevel& coarse = *coarse_ptr;
  coarse.hex = buildHexLevel(grid);
  const HexLevel& ch = coarse.hex;

  // Children.
  coarse.children.assign(8 * ch.elementCount(), kNone);
  tbb::parallel_for(std::size_t(0), fh.elementCount(), [&](std::size_t e) {
    const IntCoord& v = fh.element_coords[e];
    const auto it = std::lower_bound(ch.element_coords.begin(), ch.element_coords.end(), half(v), lessZyx);
    CASTFORGE_ASSERT(it != ch.element_coords.end() && *it == half(v), "coarse voxel of a fine voxel is missing");
    const std::size_t E = std::size_t(it - ch.element_coords.begin());
    coarse.children[8 * E + ((v[0] & 1) | ((v[1] & 1) << 1) | ((v[2] & 1) << 2))] = uint32_t(e);
  });

  // Prolongation, CSR by fine node: per axis, an even fine coordinate 2m takes coarse m (weight 1), an
  // odd 2m + 1 takes m and m + 1 (1/2 each).
  const std::size_t Nf = fh.nodeCount(), Nc = ch.nodeCount();
  fine.prolong_offsets.assign(Nf + 1, 0);
  for (std::size_t n = 0; n < Nf; ++n) {
    const IntCoord& p = fh.node_coords[n];
    fine.prolong_offsets[n + 1] = fine.prolong_offsets[n] + (1u << ((p[0] & 1) + (p[1] & 1) + (p[2] & 1)));
  }
  detail::resizeLarge(fine.prolong_nodes, fine.prolong_offsets[Nf]);
  detail::resizeLarge(fine.prolong_weights, fine.prolong_offsets[Nf]);
  tbb::parallel_for(std::size_t(0), Nf, [&](std::size_t n) {
    const IntCoord& p = fh.node_coords[n];
    const int odd[3] = {p[0] & 1, p[1] & 1, p[2] & 1};
    uint32_t k = fine.prolong_offsets[n];
    for (int dz = 0; dz <= odd[2]; ++dz)
      for (int dy = 0; dy <= odd[1]; ++dy)
        for (int dx = 0; dx <= odd[0]; ++dx) {
          const IntCoord q = {(p[0] >> 1) + dx, (p[1] >> 1) + dy, (p[2] >> 1) + dz};
          const uint32_t m = findNode(ch, q);
          CASTFORGE_ASSERT(m != kNone, "coarse node of a fine node is missing");
          fine.prolong_nodes[k] = m;
          fine.prolong_weights[k] = 1.0f / float(1 << (odd[0] + odd[1] + odd[2]));
          ++k;
        }
  });

  // Restriction = transpose, CSR by coarse node (fine nodes in increasing order).
  coarse.restrict_offsets.assign(Nc + 1, 0);
  for (const uint32_t m : fine.prolong_nodes) ++coarse.restrict_offsets[m + 1];
  for (std::size_t m = 0; m < Nc; ++m) coarse.restrict_offsets[m + 1] += coarse.restrict_offsets[m];
  coarse.restrict_nodes.resize(fine.prolong_nodes.size());
  coarse.restrict_weights.resize(fine.prolong_nodes.size());
  std::vector<uint32_t> fill(coarse.restrict_offsets.begin(), coarse.restrict_offsets.end() - 1);
  for (std::size_t n = 0; n < Nf; ++n)
    for (uint32_t k = fine.prolong_offsets[n]; k < fine.prolong_offsets[n + 1]; ++k) {
      const uint32_t slot = fill[fine.prolong_nodes[k]]++;
      coarse.restrict_nodes[slot] = uint32_t(n);
      coarse.restrict_weights[slot] = fine.prolong_weights[k];
    }
  levels_.push_back(std::move(coarse_ptr));
}

void Multigrid::setConstraints(const std::vector<uint8_t>& fixed_mask, const Progress& progress) {
  MultigridLevel& finest = *levels_[0];
  if (fixed_mask.size() != finest.hex.nodeCount())
    throw InputError("load case: fixed_mask has " + std::to_string(fixed_mask.size()) + " entries for " +
                     std::to_string(finest.hex.nodeCount()) + " nodes");
  constraints_.clear();  // stays empty when this throws
  timings_ = {};
  using Clock = std::chrono::steady_clock;
  auto lap = [t = Clock::now()](double& total) mutable {
    const auto now = Clock::now();
    total += std::chrono::duration<double, std::milli>(now - t).count();
    t = now;
  };
  finest.op.emplace(ElasticityOperator::finest(finest.hex, material_, fixed_mask));
  lap(timings_.operators_ms);
  const std::size_t steps = 2 * levels_.size();
  for (std::size_t l = 0; l < levels_.size(); ++l) {
    reportProgress(progress, "fea multigrid operators", double(2 * l) / double(steps));
    if (l > 0) galerkin(l);
    MultigridLevel& level = *levels_[l];
    const std::vector<double> diag = level.op->diagonal();
    detail::resizeLarge(level.inverse_diagonal, diag.size());
    forChunks(diag.size(), [&](std::size_t b, std::size_t e) {
      for (std::size_t i = b; i < e; ++i) {
        CASTFORGE_ASSERT(diag[i] > 0, "non-positive diagonal of a free DOF");
        level.inverse_diagonal[i] = float(1.0 / diag[i]);
      }
    });
    lap(timings_.operators_ms);
    reportProgress(progress, "fea multigrid operators", double(2 * l + 1) / double(steps));
    if (l + 1 < levels_.size()) estimateLambdaMax(l);
    lap(timings_.lanczos_ms);
  }
  factorCoarsest();
  lap(timings_.coarsest_ms);
  constraints_ = fixed_mask;
  reportProgress(progress, "fea multigrid operators", 1.0);
}

void Multigrid::galerkin(std::size_t c) {
  const MultigridLevel& fine = *levels_[c - 1];
  MultigridLevel& coarse = *levels_[c];
  const ElasticityOperator& fop = *fine.op;
  const std::size_t Mc = coarse.hex.elementCount();
  ChildWeights W[8];
  std::vector<double> Q(8 * 576, 0.0);  // Q_c = P_c^T K_unit P_c, for unconstrained finest-level children
  {
    double unit[576];
    RowMap24(unit) = unitHexStiffness(material_.poisson_ratio);
    for (int ch = 0; ch < 8; ++ch) {
      const Eigen::Matrix<double, 24, 24> P = childProlongation(ch);
      for (int a = 0; a < 8; ++a)
        for (int b = 0; b < 8; ++b)
          if (P(3 * a, 3 * b) != 0) {
            W[ch].a[W[ch].count] = uint8_t(a), W[ch].b[W[ch].count] = uint8_t(b), W[ch].w[W[ch].count] = P(3 * a, 3 * b);
            ++W[ch].count;
          }
      addChildGalerkin(unit, W[ch], 1.0, &Q[576 * ch]);
    }
  }
  std::vector<float> mats;
  detail::resizeLarge(mats, 576 * Mc);
  // The coarsest level also keeps its matrices in double for the direct solve: float rounding can make
  // a semi-definite operator slightly indefinite.
  const bool coarsest = c + 1 == levels_.size();
  coarsest_matrices_.assign(coarsest ? 576 * Mc : 0, 0.0);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, Mc, 64), [&](const tbb::blocked_range<std::size_t>& range) {
    double KE[576], Kc[576];
    for (std::size_t E = range.begin(); E < range.end(); ++E) {
      std::fill(KE, KE + 576, 0.0);
      for (int ch = 0; ch < 8; ++ch) {
        const uint32_t e = coarse.children[8 * E + ch];
        if (e == kNone) continue;
        const uint32_t fixed = fop.elementFixedBits(e);
        if (!fop.hasElementMatrices() && fixed == 0) {
          const double s = fop.elementFactor(e);
          const double* q = &Q[576 * ch];
          for (int k = 0; k < 576; ++k) KE[k] += s * q[k];
          continue;
        }
        if (fop.hasElementMatrices()) {
          const float* src = &fop.elementMatrices()[576 * std::size_t(e)];
          for (int k = 0; k < 576; ++k) Kc[k] = double(src[k]);
        } else {
          RowMap24(Kc) = fop.elementMatrix(e);
        }
        if (fixed)
          for (int i = 0; i < 24; ++i)
            for (int j = 0; j < 24; ++j)
              if ((fixed >> i | fixed >> j) & 1) Kc[24 * i + j] = 0;
        addChildGalerkin(Kc, W[ch], 1.0, KE);
      }
      float* out = &mats[576 * E];
      for (int i = 0; i < 24; ++i)
        for (int j = 0; j < 24; ++j) {
          const double v = 0.5 * (KE[24 * i + j] + KE[24 * j + i]);
          out[24 * i + j] = float(v);
          if (coarsest) coarsest_matrices_[576 * E + 24 * i + j] = v;
        }
    }
  });
  // A coarse DOF is fixed when no free fine DOF depends on it: its diagonal (and row) is exactly 0.
  const std::size_t Nc = coarse.hex.nodeCount();
  std::vector<double> diag(3 * Nc, 0.0);
  for (std::size_t E = 0; E < Mc; ++E)
    for (int k = 0; k < 24; ++k) diag[3 * std::size_t(coarse.hex.element_nodes[8 * E + k / 3]) + k % 3] += mats[576 * E + 25 * k];
  std::vector<uint8_t> fixed(Nc, 0);
  for (std::size_t n = 0; n < Nc; ++n)
    for (int d = 0; d < 3; ++d)
      if (!(diag[3 * n + d] > 0)) fixed[n] |= uint8_t(1u << d);
  coarse.op.emplace(ElasticityOperator::withElementMatrices(coarse.hex, std::move(mats), std::move(fixed)));
}

void Multigrid::estimateLambdaMax(std::size_t l) {
  // Jacobi-preconditioned CG on A x = r0 with a random r0; its coefficients give the Lanczos
  // tridiagonal matrix of D^-1 A, whose largest eigenvalue approaches lambda_max from below. The
  // level's V-cycle work vectors serve as r, z, p, q.
  MultigridLevel& level = *levels_[l];
  Work& w = *work_[l];
  const std::size_t n = level.dofCount();
  const auto& mask = level.op->fixedMask();
  const float* dinv = level.inverse_diagonal.data();
  float *r = w.r.data(), *z = w.b.data(), *p = w.d.data(), *q = w.t.data();
  std::mt19937_64 rng(options_.seed + l);
  for (std::size_t i = 0; i < n; ++i) r[i] = (mask[i / 3] >> (i % 3) & 1) ? 0.0f : float(2 * unitInterval(rng) - 1);
  auto sum = [&](auto&& term) {  // deterministic: fixed chunks, combined in order
    const std::size_t chunks = (n + 16383) / 16384;
    std::vector<double> part(chunks, 0.0);
    tbb::parallel_for(std::size_t(0), chunks, [&](std::size_t c) {
      double s = 0;
      for (std::size_t i = 16384 * c; i < std::min(n, 16384 * (c + 1)); ++i) s += term(i);
      part[c] = s;
    });
    double s = 0;
    for (const double v : part) s += v;
    return s;
  };
  forChunks(n, [&](std::size_t b, std::size_t e) {
    for (std::size_t i = b; i < e; ++i) z[i] = dinv[i] * r[i], p[i] = z[i];
  });
  double rz = sum([&](std::size_t i) { return double(r[i]) * double(z[i]); });
  std::vector<double> alpha, beta;
  for (int k = 0; k < options_.lanczos_steps && rz > 0; ++k) {
    level.op->apply(p, q);
    const double pq = sum([&](std::size_t i) { return double(p[i]) * double(q[i]); });
    if (!(pq > 0)) break;
    const double a = rz / pq;
    forChunks(n, [&](std::size_t b, std::size_t e) {
      for (std::size_t i = b; i < e; ++i) r[i] -= float(a) * q[i], z[i] = dinv[i] * r[i];
    });
    const double rz_new = sum([&](std::size_t i) { return double(r[i]) * double(z[i]); });
    const double bk = rz_new / rz;
    alpha.push_back(a), beta.push_back(bk);
    forChunks(n, [&](std::size_t b, std::size_t e) {
      for (std::size_t i = b; i < e; ++i) p[i] = z[i] + float(bk) * p[i];
    });
    rz = rz_new;
  }
  CASTFORGE_ASSERT(!alpha.empty(), "lambda_max estimate: no Lanczos step");
  const int m = int(alpha.size());
  Eigen::VectorXd diag(m), sub(std::max(m - 1, 1));
  sub.setZero();
  for (int k = 0; k < m; ++k) {
    diag[k] = 1 / alpha[k] + (k > 0 ? beta[k - 1] / alpha[k - 1] : 0.0);
    if (k + 1 < m) sub[k] = std::sqrt(std::max(beta[k], 0.0)) / alpha[k];
  }
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig;
  eig.computeFromTridiagonal(diag, sub.head(std::max(m - 1, 0)), Eigen::EigenvaluesOnly);
  level.lambda_max = 0;
  for (int k = 0; k < m; ++k) level.lambda_max = std::max(level.lambda_max, eig.eigenvalues()[k]);
  CASTFORGE_ASSERT(level.lambda_max > 0 && std::isfinite(level.lambda_max), "lambda_max estimate is not positive");
}

namespace {
/// min D_i / max |D_i| of an LDL^T factorization (plain loop: Eigen's vectorized reductions trip
/// GCC 12's -Wmaybe-uninitialized with AVX-512).
double minPivotRatio(const Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>>& ldlt) {
  const auto& D = ldlt.vectorD();
  double lo = std::numeric_limits<double>::infinity(), hi = 0;
  for (Eigen::Index i = 0; i < D.size(); ++i) lo = std::min(lo, D[i]), hi = std::max(hi, std::abs(D[i]));
  return hi > 0 ? lo / hi : 0.0;
}
}  // namespace

void Multigrid::factorCoarsest() {
  const MultigridLevel& level = *levels_.back();
  Eigen::SparseMatrix<double> A;
  if (levels_.size() == 1) {
    A = assembleStiffness(*level.op);
  } else {
    std::vector<Eigen::Triplet<double>> t;
    t.reserve(576 * level.hex.elementCount() + level.dofCount());
    const auto& mask = level.op->fixedMask();
    auto isFixed = [&](uint32_t node, int d) { return (mask[node] >> d & 1) != 0; };
    for (std::size_t e = 0; e < level.hex.elementCount(); ++e) {
      const uint32_t* nodes = &level.hex.element_nodes[8 * e];
      for (int a = 0; a < 24; ++a) {
        if (isFixed(nodes[a / 3], a % 3)) continue;
        for (int b = 0; b < 24; ++b)
          if (!isFixed(nodes[b / 3], b % 3))
            t.emplace_back(int(3 * nodes[a / 3] + a % 3), int(3 * nodes[b / 3] + b % 3), coarsest_matrices_[576 * e + 24 * a + b]);
      }
    }
    for (std::size_t n = 0; n < level.hex.nodeCount(); ++n)
      for (int d = 0; d < 3; ++d)
        if (isFixed(uint32_t(n), d)) t.emplace_back(int(3 * n + d), int(3 * n + d), 1.0);
    A.resize(int(level.dofCount()), int(level.dofCount()));
    A.setFromTriplets(t.begin(), t.end());
  }
  coarsest_.compute(A);
  // A zero or tiny pivot means a (near-)singular coarsest operator: a rigid-body motion the fixed
  // DOFs leave free, or dependent masked prolongation columns (harmless: P~ maps them to 0), with
  // float rounding of the intermediate levels on top (~1e-7 relative). Shift the diagonal by 1e-6
  // relative, which keeps the preconditioner positive definite and changes it negligibly; a real
  // mechanism then shows as non-convergence of the outer iterations (ElasticitySolver names it).
  coarsest_singular_ = coarsest_.info() != Eigen::Success || !(minPivotRatio(coarsest_) > 1e-12);
  if (coarsest_singular_) {
    Eigen::SparseMatrix<double> shifted = A;
    for (int i = 0; i < shifted.rows(); ++i) shifted.coeffRef(i, i) *= 1 + 1e-6;
    coarsest_.compute(shifted);
    if (coarsest_.info() != Eigen::Success || !(minPivotRatio(coarsest_) > 0))
      throw Error("fea multigrid: the coarsest operator (" + std::to_string(A.rows()) +
                  " DOFs) is indefinite even after a diagonal shift");
  }
}

void Multigrid::vcycle(const float* b, float* x) {
  CASTFORGE_ASSERT(levels_[0]->op, "Multigrid::vcycle before setConstraints");
  Work& w = *work_[0];
  const auto& mask = levels_[0]->op->fixedMask();
  const std::size_t n = w.b.size();
  forChunks(n, [&](std::size_t b0, std::size_t e0) {
    for (std::size_t i = b0; i < e0; ++i) w.b[i] = (mask[i / 3] >> (i % 3) & 1) ? 0.0f : b[i];
  });
  cycle(0);
  std::copy(w.x.begin(), w.x.end(), x);
}

void Multigrid::cycle(std::size_t l) {
  Work& w = *work_[l];
  const MultigridLevel& level = *levels_[l];
  const std::size_t n = w.b.size();
  if (l + 1 == levels_.size()) {
    solveCoarsest(w.b.data(), w.x.data());
    return;
  }
  forChunks(n, [&](std::size_t b, std::size_t e) {
    std::fill(w.x.begin() + b, w.x.begin() + e, 0.0f);
    std::copy(w.b.begin() + b, w.b.begin() + e, w.r.begin() + b);
  });
  smooth(l, true);
  const int corrections = l == 0 ? 1 : options_.cycle_index;
  for (int k = 0; k < corrections; ++k) {
    restrictTo(l + 1);
    cycle(l + 1);
    prolongFrom(l + 1);  // d = P~ x_{l+1}
    level.op->apply(w.d.data(), w.t.data());
    forChunks(n, [&](std::size_t b, std::size_t e) {
      for (std::size_t i = b; i < e; ++i) w.x[i] += w.d[i], w.r[i] -= w.t[i];
    });
  }
  smooth(l, false);
}

void Multigrid::solveCoarsest(const float* b, float* x) const {
  CASTFORGE_ASSERT(levels_.back()->op, "Multigrid::solveCoarsest before setConstraints");
  const std::size_t n = levels_.back()->dofCount();
  Eigen::VectorXd rhs(n);
  for (std::size_t i = 0; i < n; ++i) rhs[i] = b[i];
  const Eigen::VectorXd sol = coarsest_.solve(rhs);
  const auto& mask = levels_.back()->op->fixedMask();
  for (std::size_t i = 0; i < n; ++i) x[i] = (mask[i / 3] >> (i % 3) & 1) ? 0.0f : float(sol[i]);
}

void Multigrid::smooth(std::size_t l, bool keep_residual) {
  Work& w = *work_[l];
  const MultigridLevel& level = *levels_[l];
  const std::size_t n = w.b.size();
  const float* dinv = level.inverse_diagonal.data();
  const int steps = options_.smoothing_steps;
  const double lo = options_.chebyshev_lower * level.lambda_max, hi = options_.chebyshev_upper * level.lambda_max;
  const double theta = 0.5 * (hi + lo), delta = 0.5 * (hi - lo), sigma = theta / delta;
  double rho = 1 / sigma;
  for (int k = 0; k < steps; ++k) {
    float cd = 0, cz;  // d = cd d + cz D^-1 r
    if (options_.smoother == Smoother::DampedJacobi) {
      cz = float(options_.jacobi_omega_factor / level.lambda_max);
    } else if (k == 0) {
      cz = float(1 / theta);
    } else {
      const double rho_new = 1 / (2 * sigma - rho);
      cd = float(rho_new * rho), cz = float(2 * rho_new / delta);
      rho = rho_new;
    }
    forChunks(n, [&](std::size_t b, std::size_t e) {
      for (std::size_t i = b; i < e; ++i) {
        w.d[i] = (cd != 0 ? cd * w.d[i] : 0.0f) + cz * dinv[i] * w.r[i];
        w.x[i] += w.d[i];
      }
    });
    if (k + 1 < steps || keep_residual) {
      level.op->apply(w.d.data(), w.t.data());
      forChunks(n, [&](std::size_t b, std::size_t e) {
        for (std::size_t i = b; i < e; ++i) w.r[i] -= w.t[i];
      });
    }
  }
}

void Multigrid::restrictTo(std::size_t c) { restrictVector(c, work_[c - 1]->r.data(), work_[c]->b.data()); }

void Multigrid::restrictVector(std::size_t c, const float* r, float* b) const {
  CASTFORGE_ASSERT(c >= 1 && c < levels_.size() && levels_[c]->op, "Multigrid::restrictVector: level or setup");
  restrictMasked(transferOperators(*levels_[c - 1], *levels_[c]), r, b);
}

void Multigrid::prolongFrom(std::size_t c) { prolongVector(c, work_[c]->x.data(), work_[c - 1]->d.data()); }

void Multigrid::prolongVector(std::size_t c, const float* xc, float* d) const {
  CASTFORGE_ASSERT(c >= 1 && c < levels_.size() && levels_[c]->op, "Multigrid::prolongVector: level or setup");
  prolongMasked(transferOperators(*levels_[c - 1], *levels_[c]), xc, d, ProlongWrite::Overwrite);
}

TransferOperators transferOperators(const MultigridLevel& fine, const MultigridLevel& coarse) {
  TransferOperators t;
  t.fine_nodes = fine.hex.nodeCount();
  t.coarse_nodes = coarse.hex.nodeCount();
  t.prolong_offsets = fine.prolong_offsets;
  t.prolong_nodes = fine.prolong_nodes;
  t.prolong_weights = fine.prolong_weights;
  t.restrict_offsets = coarse.restrict_offsets;
  t.restrict_nodes = coarse.restrict_nodes;
  t.restrict_weights = coarse.restrict_weights;
  if (fine.op) t.fine_mask = fine.op->fixedMask();
  if (coarse.op) t.coarse_mask = coarse.op->fixedMask();
  return t;
}

void restrictMasked(const TransferOperators& t, const float* r, float* b) {
  const std::span<const uint8_t> fine_mask = t.fine_mask, coarse_mask = t.coarse_mask;
  forChunks(t.coarse_nodes, [&](std::size_t m0, std::size_t m1) {
    for (std::size_t m = m0; m < m1; ++m) {
      float s[3] = {0, 0, 0};
      for (uint32_t k = t.restrict_offsets[m]; k < t.restrict_offsets[m + 1]; ++k) {
        const uint32_t nf = t.restrict_nodes[k];
        const float wgt = t.restrict_weights[k];
        const uint8_t fm = fine_mask.empty() ? 0 : fine_mask[nf];
        for (int d = 0; d < 3; ++d)
          if (!(fm >> d & 1)) s[d] += wgt * r[3 * std::size_t(nf) + d];
      }
      const uint8_t cm = coarse_mask.empty() ? 0 : coarse_mask[m];
      for (int d = 0; d < 3; ++d) b[3 * m + d] = (cm >> d & 1) ? 0.0f : s[d];
    }
  });
}

void prolongMasked(const TransferOperators& t, const float* xc, float* xf, ProlongWrite write) {
  const std::span<const uint8_t> fine_mask = t.fine_mask;
  forChunks(t.fine_nodes, [&](std::size_t n0, std::size_t n1) {
    for (std::size_t n = n0; n < n1; ++n) {
      float s[3] = {0, 0, 0};
      for (uint32_t k = t.prolong_offsets[n]; k < t.prolong_offsets[n + 1]; ++k) {
        const float* v = xc + 3 * std::size_t(t.prolong_nodes[k]);
        const float wgt = t.prolong_weights[k];
        s[0] += wgt * v[0], s[1] += wgt * v[1], s[2] += wgt * v[2];
      }
      const uint8_t fm = fine_mask.empty() ? 0 : fine_mask[n];
      for (int d = 0; d < 3; ++d) {
        if (write == ProlongWrite::Overwrite)
          xf[3 * n + d] = (fm >> d & 1) ? 0.0f : s[d];
        else if (!(fm >> d & 1))
          xf[3 * n + d] += s[d];
      }
    }
  });
}

}  // namespace castforge::fea
