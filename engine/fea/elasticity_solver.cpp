#include "fea/elasticity_solver.h"

#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>

#include <Eigen/Geometry>
#include <Eigen/SparseCholesky>
#include <map>
#include <unordered_map>

#include <bit>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <optional>
#include <string>

#include "core/machine.h"
#include "core/timer.h"
#include "core/text.h"
#include "fea/device_multigrid.h"
#include "fea/stiffness_kernels.h"
#include "gpu/context.h"
#include "gpu/kernel.h"

namespace castforge::fea {

/// The Vulkan backend's state: the device multigrid (rebuilt when the constraints change), the vector
/// operations and the conjugate-gradient vectors (#N float4 each).
struct ElasticitySolver::Device {
  std::unique_ptr<DeviceMultigrid> mg;
  std::optional<FeaVectorOps> ops;
  std::optional<DeviceNodalVector> r, z, p, q;
  std::vector<float> host;                         // 3 #N floats for uploads and downloads
};

/// The coarse space of ElasticitySolverOptions::element_body: each body cut into cubic blocks of
/// kBlockMm (its nodes binned by position), and the affine motions u = t + G (x - centre) / scale of
/// each block of each body (12: the rigid motions and the uniform strains), zero on fixed DOFs; a
/// node on two bodies (a joint) is in a block of each. The multigrid's coarse levels glue the
/// bodies; these piecewise-affine fields jump between them, so the correction Z E^-1 Z^T r
/// (E = Z^T A Z) adds what the cycle cannot represent: the bodies moving and deforming against each
/// other at the scale of a block. E is sparse (blocks couple with their neighbours only) and is
/// assembled element by element, E = sum_e Z_e^T K_e Z_e, then factorized once (SimplicialLDLT).
/// Z is never stored: Z^T v and v += Z c run over each block's nodes.
class ElasticitySolver::BodyModes {
 public:
  /// Block edge: 8 mm, and at least 4 voxels. Measured on a split tube and shell at 1 mm voxels (to
  /// 1e-4): blocks of 4 / 8 / 16 / 24 mm gave 16-30 / 29-46 / 52-76 / 70-94 iterations, 8 the fastest
  /// solve (smaller blocks make E costly); at 2 mm voxels 16 mm blocks left two reduced-size sample
  /// casts at 4e-6 after 200 iterations.
  static constexpr double kBlockMm = 8;
  static constexpr int kMinBlockVoxels = 4;
  static constexpr int kModes = 12;

  BodyModes(const HexLevel& hex, const std::vector<uint32_t>& element_body, const ElasticityOperator& A)
      : hex_(hex), mask_(A.fixedMask()) {
    const std::size_t M = hex.elementCount(), N = hex.nodeCount();
    uint32_t bodies = 0;
    for (const uint32_t b : element_body) bodies = std::max(bodies, b + 1);
    // Each node's block in each body it is on (kNone where it is not on that body).
    block_of_.assign(std::size_t(bodies), std::vector<uint32_t>(N, kNone));
    const double H = std::max(kBlockMm, kMinBlockVoxels * hex.element_size_mm);
    std::unordered_map<uint64_t, uint32_t> index;
    auto key = [&](uint32_t b, uint32_t n) {
      const Eigen::Vector3d p = position(n) / H;
      const auto cell = [](double x) { return uint64_t(int64_t(std::floor(x)) + (int64_t(1) << 19)) & 0xFFFFF; };
      return (uint64_t(b) << 60) | (cell(p.x()) << 40) | (cell(p.y()) << 20) | cell(p.z());
    };
    for (std::size_t e = 0; e < M; ++e) {
      const uint32_t b = element_body[e];
      for (int c = 0; c < 8; ++c) {
        const uint32_t n = hex.element_nodes[8 * e + std::size_t(c)];
        if (block_of_[b][n] != kNone) continue;
        const auto [it, fresh] = index.try_emplace(key(b, n), uint32_t(blocks_.size()));
        if (fresh) blocks_.push_back(Block{{}, b});
        block_of_[b][n] = it->second;
      }
    }
    for (uint32_t b = 0; b < bodies; ++b)
      for (std::size_t n = 0; n < N; ++n)
        if (block_of_[b][n] != kNone) blocks_[block_of_[b][n]].nodes.push_back(uint32_t(n));
    for (Block& block : blocks_) {
      Eigen::Vector3d sum = Eigen::Vector3d::Zero();
      for (const uint32_t n : block.nodes) sum += position(n);
      block.centre = sum / double(block.nodes.size());
      double r2 = 0;
      for (const uint32_t n : block.nodes) r2 += (position(n) - block.centre).squaredNorm();
      block.scale = std::max(std::sqrt(r2 / double(block.nodes.size())), hex.element_size_mm);
    }
    // E element by element: an element's corners lie in one block of each body they are on, so
    // most elements touch one block, those on a block's or the joint's border a few. Deterministic:
    // each element belongs to the first block it touches, each block sums its elements in order, and
    // the blocks' sums are added in block order.
    using Block12 = Eigen::Matrix<double, kModes, kModes>;
    auto touchedBlocks = [&](std::size_t e, std::vector<uint32_t>& touched) {
      touched.clear();
      for (int c = 0; c < 8; ++c)
        for (uint32_t b = 0; b < bodies; ++b)
          if (const uint32_t g = block_of_[b][hex.element_nodes[8 * e + std::size_t(c)]]; g != kNone) touched.push_back(g);
      std::sort(touched.begin(), touched.end());
      touched.erase(std::unique(touched.begin(), touched.end()), touched.end());
    };
    std::vector<uint32_t> owner_offsets(blocks_.size() + 1, 0), owned(M);
    {
      std::vector<uint32_t> owner(M), touched;
      for (std::size_t e = 0; e < M; ++e) {
        touchedBlocks(e, touched);
        owner[e] = touched.front();
        ++owner_offsets[owner[e] + 1];
      }
      for (std::size_t g = 0; g < blocks_.size(); ++g) owner_offsets[g + 1] += owner_offsets[g];
      std::vector<uint32_t> fill(owner_offsets.begin(), owner_offsets.end() - 1);
      for (std::size_t e = 0; e < M; ++e) owned[fill[owner[e]]++] = uint32_t(e);
    }
    std::vector<std::map<uint64_t, Block12>> per_owner(blocks_.size());
    tbb::parallel_for(std::size_t(0), blocks_.size(), [&](std::size_t owner) {
      auto& blocks = per_owner[owner];
      std::vector<uint32_t> touched;
      Eigen::MatrixXd Z, KZ;
      for (uint32_t k = owner_offsets[owner]; k < owner_offsets[owner + 1]; ++k) {
        const std::size_t e = owned[k];
        touchedBlocks(e, touched);
        Z.setZero(24, Eigen::Index(kModes * touched.size()));
        for (int c = 0; c < 8; ++c) {
          const uint32_t n = hex.element_nodes[8 * e + std::size_t(c)];
          for (std::size_t t = 0; t < touched.size(); ++t) {
            const Block& block = blocks_[touched[t]];
            if (block_of_[block.body][n] != touched[t]) continue;
            const Eigen::Vector3d d = (position(n) - block.centre) / block.scale;
            for (int a = 0; a < 3; ++a) {
              if (mask_[n] >> a & 1) continue;
              const Eigen::Index row = 3 * c + a, col = Eigen::Index(kModes * t);
              Z(row, col + a) = 1;
              for (int j = 0; j < 3; ++j) Z(row, col + 3 + 3 * a + j) = d[j];
            }
          }
        }
        KZ = A.elementMatrix(e) * Z;
        const Eigen::MatrixXd Ee = Z.transpose() * KZ;
        for (std::size_t i = 0; i < touched.size(); ++i)
          for (std::size_t j = 0; j < touched.size(); ++j) {
            const uint64_t pair = (uint64_t(touched[i]) << 32) | touched[j];
            auto [it, fresh] = blocks.try_emplace(pair, Block12::Zero());
            it->second += Ee.block<kModes, kModes>(Eigen::Index(kModes * i), Eigen::Index(kModes * j));
          }
      }
    });
    std::map<uint64_t, Block12> sum;
    for (const auto& blocks : per_owner)
      for (const auto& [pair, m] : blocks) {
        auto [it, fresh] = sum.try_emplace(pair, Block12::Zero());
        it->second += m;
      }
    const Eigen::Index k = Eigen::Index(size());
    std::vector<Eigen::Triplet<double>> triplets;
    Eigen::VectorXd diagonal = Eigen::VectorXd::Zero(k);
    for (const auto& [pair, m] : sum) {
      const Eigen::Index gi = Eigen::Index(pair >> 32), gj = Eigen::Index(pair & 0xFFFFFFFFu);
      for (int r = 0; r < kModes; ++r)
        for (int c = 0; c < kModes; ++c)
          if (m(r, c) != 0) triplets.emplace_back(kModes * gi + r, kModes * gj + c, m(r, c));
      if (gi == gj) diagonal.segment<kModes>(kModes * gi) = m.diagonal();
    }
    // Modes that vanish (fixed DOFs, a flat block's gradient across itself) get an identity row;
    // the rest a relative 1e-10 shift against near-dependent columns.
    const double largest = std::max(diagonal.maxCoeff(), 1e-300);
    for (Eigen::Index i = 0; i < k; ++i)
      triplets.emplace_back(i, i, diagonal[i] <= 1e-12 * largest ? 1.0 : 1e-10 * diagonal[i]);
    Eigen::SparseMatrix<double> E(k, k);
    E.setFromTriplets(triplets.begin(), triplets.end());
    factor_.compute(E);
    if (factor_.info() != Eigen::Success) throw Error("fea solve: the bodies' coarse matrix could not be factorized");
  }

  std::size_t size() const { return kModes * blocks_.size(); }
  const std::vector<uint8_t>& mask() const { return mask_; }
  /// c = E^-1 s.
  Eigen::VectorXd solve(const Eigen::VectorXd& s) const { return factor_.solve(s); }

  /// Z^T v (v: 3 #N), deterministic (each block summed in order).
  Eigen::VectorXd project(const double* v) const {
    Eigen::VectorXd out = Eigen::VectorXd::Zero(Eigen::Index(size()));
    tbb::parallel_for(std::size_t(0), blocks_.size(), [&](std::size_t g) {
      const Block& block = blocks_[g];
      Eigen::Matrix<double, kModes, 1> acc = Eigen::Matrix<double, kModes, 1>::Zero();
      for (const uint32_t n : block.nodes) {
        const Eigen::Vector3d f = free(n, Eigen::Vector3d(v[3 * n], v[3 * n + 1], v[3 * n + 2]));
        const Eigen::Vector3d d = (position(n) - block.centre) / block.scale;
        acc.head<3>() += f;
        for (int a = 0; a < 3; ++a) acc.segment<3>(3 + 3 * a) += f[a] * d;  // mode u_a = d_j
      }
      out.segment<kModes>(Eigen::Index(kModes * g)) = acc;
    });
    return out;
  }

  /// v += Z c (body by body: a joint node is in one block of each).
  void add(const Eigen::VectorXd& c, double* v) const {
    for (uint32_t b = 0; b < block_of_.size(); ++b)
      tbb::parallel_for(std::size_t(0), blocks_.size(), [&](std::size_t g) {
        const Block& block = blocks_[g];
        if (block.body != b) return;
        const Eigen::Vector3d t = c.segment<3>(Eigen::Index(kModes * g));
        Eigen::Matrix3d G;  // row a: the gradient of u_a
        for (int a = 0; a < 3; ++a) G.row(a) = c.segment<3>(Eigen::Index(kModes * g + 3 + 3 * std::size_t(a))).transpose();
        for (const uint32_t n : block.nodes) {
          const Eigen::Vector3d d = free(n, t + G * ((position(n) - block.centre) / block.scale));
          for (int a = 0; a < 3; ++a) v[3 * n + std::size_t(a)] += d[a];
        }
      });
  }

 private:
  struct Block {  // one block of one body
    std::vector<uint32_t> nodes;
    uint32_t body = 0;
    Eigen::Vector3d centre = Eigen::Vector3d::Zero();
    double scale = 1;
  };
  Eigen::Vector3d position(uint32_t n) const {
    const auto& c = hex_.node_coords[n];
    return hex_.element_size_mm * Eigen::Vector3d(c[0], c[1], c[2]);  // relative to the origin: Z only needs differences
  }
  Eigen::Vector3d free(uint32_t n, Eigen::Vector3d x) const {
    const uint8_t m = mask_.empty() ? 0 : mask_[n];
    for (int a = 0; a < 3; ++a)
      if (m >> a & 1) x[a] = 0;
    return x;
  }
  const HexLevel& hex_;
  std::vector<uint8_t> mask_;
  std::vector<std::vector<uint32_t>> block_of_;  ///< [body][node]: its block, kNone off the body
  std::vector<Block> blocks_;
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> factor_;
};

namespace {

constexpr std::size_t kChunk = 8192;

/// f(begin, end) over [0, n) in fixed chunks, in parallel.
template <typename F>
void forChunks(std::size_t n, F&& f) {
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, kChunk),
                    [&](const tbb::blocked_range<std::size_t>& r) { f(r.begin(), r.end()); });
}

/// Sum over [0, n) of term(i), deterministic (fixed chunks, fixed combination order).
template <typename F>
double sumOf(std::size_t n, F&& term) {
  return tbb::parallel_deterministic_reduce(
      tbb::blocked_range<std::size_t>(0, n, kChunk), 0.0,
      [&](const tbb::blocked_range<std::size_t>& r, double s) {
        for (std::size_t i = r.begin(); i < r.end(); ++i) s += term(i);
        return s;
      },
      [](double a, double b) { return a + b; });
}

std::string historyText(const std::vector<double>& history) {
  std::string s;
  char buf[32];
  for (std::size_t i = 0; i < history.size(); ++i) {
    std::snprintf(buf, sizeof buf, "%s%.3g", i ? " " : "", history[i]);
    s += buf;
  }
  return s;
}

/// The vectors of one solve, in double on the host: the finest operator A, b, the iterate u, the
/// residual r, the preconditioned residual z, the direction p and q = A p.
struct PcgProblem {
  const ElasticityOperator& A;
  std::vector<double>&b, &u, &r, &z, &p, &q;
  double b_norm;
  std::size_t size() const { return b.size(); }
  /// r = b - A u (A u through q); |r| / |b|.
  double trueResidual() {
    const std::size_t n = size();
    A.apply(u.data(), q.data());
    forChunks(n, [&](std::size_t i0, std::size_t i1) {
      for (std::size_t i = i0; i < i1; ++i) r[i] = b[i] - q[i];
    });
    return std::sqrt(sumOf(n, [&](std::size_t i) { return r[i] * r[i]; })) / b_norm;
  }
};

struct PcgCounters {
  double vcycle_ms = 0;
  int vcycles = 0;
};

/// The native backend's vector work: the V-cycle on float copies of r and z, the rest in double.
class NativePcgVectors {
 public:
  /// The recursion is in double: the true residual is needed only to confirm convergence.
  static constexpr double kReliableDrop = 0;
  /// direction() updates the host's p in place (p = z + beta p).
  static constexpr bool kDirectionOnHost = true;

  NativePcgVectors(PcgProblem& pb, Multigrid& mg, std::vector<float>& rf, std::vector<float>& zf, PcgCounters& counters)
      : pb_(pb), mg_(mg), rf_(rf), zf_(zf), counters_(counters) {}

  /// r = b.
  void start() { std::copy(pb_.b.begin(), pb_.b.end(), pb_.r.begin()); }
  /// z = M r (one V-cycle); returns r . z and, when asked, q . z.
  std::pair<double, double> precondition(bool with_qz) {
    const std::size_t n = pb_.size();
    const Timer t;
    forChunks(n, [&](std::size_t i0, std::size_t i1) {
      for (std::size_t i = i0; i < i1; ++i) rf_[i] = float(pb_.r[i]);
    });
    mg_.vcycle(rf_.data(), zf_.data());
    forChunks(n, [&](std::size_t i0, std::size_t i1) {
      for (std::size_t i = i0; i < i1; ++i) pb_.z[i] = double(zf_[i]);
    });
    counters_.vcycle_ms += t.milliseconds();
    ++counters_.vcycles;
    const double rz = sumOf(n, [&](std::size_t i) { return pb_.r[i] * pb_.z[i]; });
    const double qz = with_qz ? sumOf(n, [&](std::size_t i) { return pb_.q[i] * pb_.z[i]; }) : 0.0;
    return {rz, qz};
  }
  /// p = z, or p = z + beta p.
  void direction(std::optional<double> beta) {
    if (!beta) {
      std::copy(pb_.z.begin(), pb_.z.end(), pb_.p.begin());
      return;
    }
    const double bt = *beta;
    forChunks(pb_.size(), [&](std::size_t i0, std::size_t i1) {
      for (std::size_t i = i0; i < i1; ++i) pb_.p[i] = pb_.z[i] + bt * pb_.p[i];
    });
  }
  /// u += alpha p, r -= alpha q; returns |r| / |b|.
  double step(double alpha) {
    forChunks(pb_.size(), [&](std::size_t i0, std::size_t i1) {
      for (std::size_t i = i0; i < i1; ++i) pb_.u[i] += alpha * pb_.p[i], pb_.r[i] -= alpha * pb_.q[i];
    });
    return std::sqrt(sumOf(pb_.size(), [&](std::size_t i) { return pb_.r[i] * pb_.r[i]; })) / pb_.b_norm;
  }
  double trueResidual() { return pb_.trueResidual(); }

 private:
  PcgProblem& pb_;
  Multigrid& mg_;
  std::vector<float>&rf_, &zf_;
  PcgCounters& counters_;
};

/// The Vulkan backend's vector work: the cycle, the direction update, r -= alpha q and the dots on
/// fp32 device vectors. q = A p is computed on the host with the double finest operator (the native
/// PCG's): p is downloaded, q uploaded. A float stiffness cannot do it: its stencil sums cancel on
/// smooth fields, ~1e-7 ||K|| ||p|| absolute error, which on a slender cantilever is a large fraction
/// of ||A p|| and made the recursion diverge. u is accumulated on the host in double (u += alpha p).
class VulkanPcgVectors {
 public:
  /// "Reliable updates": whenever the float recursive residual has dropped by this factor since the
  /// last true residual, the host recomputes r = b - A u in double and uploads it (the float
  /// recursion drifts by rounding).
  static constexpr double kReliableDrop = 0.1;
  /// direction() updates the device's p and overwrites the host's p with it.
  static constexpr bool kDirectionOnHost = false;

  /// The device vectors r, z, p, q (#N each) and a 3 #N host staging array.
  struct DeviceVectors {
    DeviceNodalVector &r, &z, &p, &q;
    std::vector<float>& host;
  };
  VulkanPcgVectors(PcgProblem& pb, DeviceMultigrid& dmg, const FeaVectorOps& ops, DeviceVectors dev,
                   PcgCounters& counters)
      : pb_(pb), dev_(dev), dmg_(dmg), ops_(ops), counters_(counters) {
    dev_.host.resize(pb_.size());
  }

  void start() { upload(pb_.b, dev_.r); }
  std::pair<double, double> precondition(bool with_qz) {
    rec_.emplace(dmg_.context());
    const Timer t;
    dmg_.recordCycle(*rec_, dev_.r, dev_.z);
    std::pair<double, double> d{0.0, 0.0};
    if (with_qz) {
      const std::vector<double> v = dots({{&dev_.r, &dev_.z}, {&dev_.q, &dev_.z}});
      d = {v[0], v[1]};
    } else {
      d.first = dots({{&dev_.r, &dev_.z}})[0];
    }
    counters_.vcycle_ms += t.milliseconds();
    ++counters_.vcycles;
    return d;
  }
  /// p = z, or p = z + beta p, on the device; then p downloaded into the host's double p.
  void direction(std::optional<double> beta) {
    if (!beta)
      rec_->copy(dev_.z.buffer(), dev_.p.buffer(), dev_.z.buffer().bytes());
    else
      ops_.recordXpay(*rec_, dev_.z, float(*beta), dev_.p);
    dmg_.submit(*rec_);
    downloadNodal(dev_.p, dev_.host);
    forChunks(pb_.size(), [&](std::size_t i0, std::size_t i1) {
      for (std::size_t i = i0; i < i1; ++i) pb_.p[i] = double(dev_.host[i]);
    });
  }
  /// u += alpha p on the host; q uploaded, r -= alpha q on the device; returns the float |r| / |b|.
  double step(double alpha) {
    upload(pb_.q, dev_.q);
    forChunks(pb_.size(), [&](std::size_t i0, std::size_t i1) {
      for (std::size_t i = i0; i < i1; ++i) pb_.u[i] += alpha * pb_.p[i];
    });
    ops_.recordAxpy(*rec_, float(-alpha), dev_.q, dev_.r);
    return std::sqrt(std::max(dots({{&dev_.r, &dev_.r}})[0], 0.0)) / pb_.b_norm;
  }
  /// r = b - A u in double on the host, uploaded.
  double trueResidual() {
    const double rel = pb_.trueResidual();
    upload(pb_.r, dev_.r);
    return rel;
  }

 private:
  void upload(const std::vector<double>& v, DeviceNodalVector& d) {
    forChunks(pb_.size(), [&](std::size_t i0, std::size_t i1) {
      for (std::size_t i = i0; i < i1; ++i) dev_.host[i] = float(v[i]);
    });
    uploadNodal(dev_.host, d);
  }
  std::vector<double> dots(std::initializer_list<std::pair<const DeviceNodalVector*, const DeviceNodalVector*>> pairs) {
    gpu::SubmitResult sr;
    std::vector<double> v = ops_.dots(*rec_, std::span(pairs.begin(), pairs.size()), &sr);
    dmg_.account(sr);
    return v;
  }

  PcgProblem& pb_;
  DeviceVectors dev_;
  DeviceMultigrid& dmg_;
  const FeaVectorOps& ops_;
  PcgCounters& counters_;
  std::optional<gpu::CommandRecorder> rec_;  // this iteration's
};

/// Preconditioned conjugate gradients, flexible (Polak-Ribiere beta: the float cycle is symmetric
/// only up to rounding), once for both backends; `Vectors` (NativePcgVectors, VulkanPcgVectors) does
/// the vector work, q = A p is always the host's double operator. beta = z_new . (r_new - r_old) /
/// (z_old . r_old) with r_new - r_old = -alpha q, so q (still A p of the last step) stands in for
/// r_old. Convergence is judged on the true residual b - A u: when the recursive residual reaches the
/// tolerance (or has dropped by Vectors::kReliableDrop since the last true residual) it is
/// recomputed and replaces the recursion's value in the history; the search direction is kept across
/// a reliable update, and the iteration restarts from the true residual when the recursion claimed
/// convergence that the true residual does not confirm. Returns whether it converged; `rel` is the
/// last (true, where the loop stopped early) relative residual.
///
/// With `modes` (ElasticitySolverOptions::element_body), the preconditioner is z = cycle(r) + Z c
/// with c = E^+ Z^T r. The backends never see Z c: s = Z^T r is kept on the host by the same
/// recursion as r (s -= alpha Z^T q, reset from the true residual), r . z and q . z get s . c and
/// (Z^T q) . c, and the host's p gets Z c (native: p is the host's, and p = z + beta p already holds
/// the earlier corrections) or Z gamma with gamma = c + beta gamma (Vulkan: the device's p, which
/// lacks them, is downloaded into the host's every iteration).
template <class Vectors, class Fail>
bool flexibleConjugateGradients(Vectors& v, PcgProblem& pb, const ElasticitySolverOptions& options,
                                ElasticityResult& result, double& rel, const Fail& fail,
                                const ElasticitySolver::BodyModes* modes = nullptr) {
  const std::size_t n = pb.size();
  v.start();
  bool restart = true, converged = false;
  double rz = 0, alpha = 0, rel_updated = 1;
  Eigen::VectorXd s, zq, c, gamma;
  if (modes) {
    s = modes->project(pb.b.data());
    zq = Eigen::VectorXd::Zero(Eigen::Index(modes->size()));
    gamma = zq;
  }
  while (result.iterations < options.max_iterations) {
    auto [rz_new, qz] = v.precondition(!restart);
    if (modes) {
      c = modes->solve(s);
      rz_new += s.dot(c);
      qz += zq.dot(c);
    }
    std::optional<double> beta;
    if (!restart) beta = -alpha * qz / rz;
    rz = rz_new;
    restart = false;
    if (!(rz > 0) || !std::isfinite(rz)) {
      if (!options.throw_if_not_converged) break;
      fail("the multigrid preconditioner is not positive definite (r.z = " + formatNumber(rz) + ")");
    }
    v.direction(beta);
    if (modes) {
      if constexpr (Vectors::kDirectionOnHost) {
        modes->add(c, pb.p.data());
      } else {
        gamma = beta ? Eigen::VectorXd(c + *beta * gamma) : c;
        modes->add(gamma, pb.p.data());
      }
    }
    pb.A.apply(pb.p.data(), pb.q.data());
    const double pq = sumOf(n, [&](std::size_t i) { return pb.p[i] * pb.q[i]; });
    if (!(pq > 0) || !std::isfinite(pq)) {
      if (!options.throw_if_not_converged) break;
      fail("conjugate-gradient breakdown, p.Ap = " + formatNumber(pq) + " (singular or indefinite stiffness)");
    }
    alpha = rz / pq;
    rel = v.step(alpha);
    if (modes) {
      zq = modes->project(pb.q.data());
      s -= alpha * zq;
    }
    ++result.iterations;
    result.residual_history.push_back(rel);
    if (!std::isfinite(rel) || rel > 1e6) {
      if (!options.throw_if_not_converged) break;
      fail("the conjugate gradients diverged after " + std::to_string(result.iterations) + " iterations");
    }
    reportProgress(options.progress, "fea solve", std::clamp(std::log(rel) / std::log(options.tolerance), 0.0, 1.0));
    if (rel <= options.tolerance || rel <= Vectors::kReliableDrop * rel_updated) {
      const bool claimed = rel <= options.tolerance;
      rel = rel_updated = v.trueResidual();
      if (modes) s = modes->project(pb.r.data());
      result.residual_history.back() = rel;
      if (rel <= options.tolerance) {
        converged = true;
        break;
      }
      if (claimed) restart = true;
    }
  }
  if (!converged && result.iterations > 0) {  // stopped early: the true residual of the returned u
    rel = v.trueResidual();
    result.residual_history.back() = rel;
  }
  return converged;
}

}  // namespace

ElasticitySolver::ElasticitySolver(const VoxelGrid& grid, const Material& material, const ElasticitySolverOptions& options)
    : material_(material), options_(options) {
  if (!(options.tolerance > 0 && options.tolerance < 1))
    throw InputError("elasticity solver options: tolerance = " + formatNumber(options.tolerance) + " is outside (0, 1)");
  if (options.max_iterations < 1)
    throw InputError("elasticity solver options: max_iterations = " + std::to_string(options.max_iterations) +
                     " is below 1");
  if (!options.element_body.empty() && options.element_body.size() != grid.voxels.size())
    throw InputError("elasticity solver options: element_body has " + std::to_string(options.element_body.size()) +
                     " entries for " + std::to_string(grid.voxels.size()) + " voxels");
  std::shared_ptr<gpu::Context> context;
  if (options.backend != gpu::Backend::Cpu) context = gpu::sharedContext();
  backend_ = gpu::resolveBackend(options.backend, context ? &context->device() : nullptr);
  if (backend_ == gpu::Backend::Gpu) device_ = std::make_unique<Device>();
  const Timer t0;
  multigrid_ = std::make_unique<Multigrid>(buildHexLevel(grid), material, options.multigrid, options.progress);
  hierarchy_ms_ = t0.milliseconds();
}

ElasticitySolver::~ElasticitySolver() = default;

const HexLevel& ElasticitySolver::level() const { return multigrid_->level(0).hex; }

ElasticityResult ElasticitySolver::solve(const LoadCase& load) {
  const HexLevel& hex = level();
  const std::size_t N = hex.nodeCount(), n = 3 * N;
  if (load.fixed_mask.size() != N)
    throw InputError("load case: fixed_mask has " + std::to_string(load.fixed_mask.size()) + " entries for " +
                     std::to_string(N) + " nodes");
  if (load.nodal_force_n.size() != N)
    throw InputError("load case: nodal_force_n has " + std::to_string(load.nodal_force_n.size()) + " entries for " +
                     std::to_string(N) + " nodes");
  std::size_t fixed_dofs = 0;
  for (std::size_t i = 0; i < N; ++i) {
    if (load.fixed_mask[i] & ~7u)
      throw InputError("load case: fixed_mask[" + std::to_string(i) + "] = " + std::to_string(int(load.fixed_mask[i])) +
                       " has bits other than 0-2 (x, y, z)");
    fixed_dofs += std::size_t(std::popcount(load.fixed_mask[i]));
    if (!load.nodal_force_n[i].allFinite())
      throw InputError("load case: nodal_force_n[" + std::to_string(i) + "] is not finite");
  }
  if (fixed_dofs == 0)
    throw InputError("load case: no DOF is fixed (" + std::to_string(N) +
                     " nodes, all free): the model can move as a rigid body, so the problem is singular");

  ElasticityResult result;
  result.backend = backend_ == gpu::Backend::Gpu ? "vulkan" : "native";
  result.dofs = n;
  result.levels = int(multigrid_->levelCount());
  for (std::size_t l = 0; l < multigrid_->levelCount(); ++l) result.level_dofs.push_back(multigrid_->level(l).dofCount());

  const auto& mask = load.fixed_mask;
  auto isFree = [&](std::size_t i) { return !(mask[i / 3] >> (i % 3) & 1); };
  // Work vectors are members: reused by later solves (fresh memory costs page faults).
  std::vector<double>&b = work_.b, &u = work_.u, &r = work_.r, &z = work_.z, &p = work_.p, &q = work_.q;
  std::vector<float>&rf = work_.rf, &zf = work_.zf;
  for (auto* v : {&b, &u}) detail::resizeLarge(*v, n);
  std::fill(u.begin(), u.end(), 0.0);
  forChunks(n, [&](std::size_t i0, std::size_t i1) {
    for (std::size_t i = i0; i < i1; ++i) b[i] = isFree(i) ? load.nodal_force_n[i / 3][i % 3] : 0.0;
  });
  const double b_norm = std::sqrt(sumOf(n, [&](std::size_t i) { return b[i] * b[i]; }));
  result.residual_history.push_back(b_norm > 0 ? 1.0 : 0.0);

  // Setup: the constraint-dependent operators, unless the last solve had the same fixed DOFs (or
  // there is no load: u = 0).
  const Timer t_setup;
  if (b_norm > 0 && multigrid_->constraints() != load.fixed_mask) {
    if (device_) device_->mg.reset();  // its levels are those of the old constraints
    multigrid_->setConstraints(load.fixed_mask, options_.progress);
  }
  if (device_ && b_norm > 0 && !device_->mg) {
    device_->mg = std::make_unique<DeviceMultigrid>(*multigrid_);
    gpu::Context& ctx = device_->mg->context();
    if (!device_->ops) device_->ops.emplace(ctx);
    if (!device_->r || device_->r->size() != N) {
      device_->r.emplace(ctx, N, "fea_solve/r"), device_->z.emplace(ctx, N, "fea_solve/z");
      device_->p.emplace(ctx, N, "fea_solve/p"), device_->q.emplace(ctx, N, "fea_solve/q");
    }
  }
  if (b_norm > 0 && !options_.element_body.empty() && (!body_modes_ || body_modes_->mask() != load.fixed_mask))
    body_modes_ = std::make_unique<BodyModes>(hex, options_.element_body, *multigrid_->level(0).op);
  result.timings.setup_ms = t_setup.milliseconds() + (first_solve_ ? hierarchy_ms_ : 0.0);
  first_solve_ = false;

  const Timer t_solve;
  if (b_norm > 0) {
    for (auto* v : {&r, &z, &p, &q}) detail::resizeLarge(*v, n);
    for (auto* v : {&rf, &zf}) detail::resizeLarge(*v, n);
  }
  PcgProblem problem{*multigrid_->level(0).op, b, u, r, z, p, q, b_norm};
  auto fail = [&](const std::string& why) {
    std::string msg = "fea solve: " + why + " (" + std::to_string(n) + " DOFs, " + std::to_string(result.levels) +
                      " multigrid levels, tolerance " + formatNumber(options_.tolerance) + ")";
    if (multigrid_->coarsestWasSingular())
      msg += "; the stiffness looks singular (its coarsest multigrid level has a zero pivot): do the fixed DOFs "
             "hold every part of the model against rigid-body motion?";
    msg += "; relative residual history: " + historyText(result.residual_history);
    throw NonConvergence(msg, result.residual_history);
  };

  bool converged = b_norm == 0;
  double rel = 0;
  PcgCounters counters;
  if (!converged && device_) {
    DeviceMultigrid& dmg = *device_->mg;
    const double gpu_ms0 = dmg.gpuMilliseconds();
    const std::size_t submits0 = dmg.submits();
    Device& dev = *device_;
    VulkanPcgVectors vectors(problem, dmg, *dev.ops, {*dev.r, *dev.z, *dev.p, *dev.q, dev.host}, counters);
    converged = flexibleConjugateGradients(vectors, problem, options_, result, rel, fail, body_modes_.get());
    result.timings.gpu_ms = dmg.gpuMilliseconds() - gpu_ms0;
    result.timings.gpu_submits = dmg.submits() - submits0;
  } else if (!converged) {
    NativePcgVectors vectors(problem, *multigrid_, rf, zf, counters);
    converged = flexibleConjugateGradients(vectors, problem, options_, result, rel, fail, body_modes_.get());
  }
  const double vcycle_ms = counters.vcycle_ms;
  const int vcycles = counters.vcycles;
  result.final_residual = rel;
  result.converged = converged;
  result.timings.solve_ms = t_solve.milliseconds();
  result.timings.ms_per_vcycle = vcycles ? vcycle_ms / vcycles : 0.0;
  if (!converged && options_.throw_if_not_converged)
    fail("the conjugate gradients did not reach the tolerance in " + std::to_string(result.iterations) +
         " iterations (last relative residual " + formatNumber(rel) + ")");

  result.displacement_mm.resize(N);
  for (std::size_t i = 0; i < N; ++i) result.displacement_mm[i] = Eigen::Vector3d(u[3 * i], u[3 * i + 1], u[3 * i + 2]);
  const Timer t_stress;
  computeStress(hex, material_, load.nodal_force_n, result);
  result.timings.stress_ms = t_stress.milliseconds();
  return result;
}

void computeStress(const HexLevel& level, const Material& material, const std::vector<Eigen::Vector3d>& force,
                   ElasticityResult& result) {
  const std::size_t M = level.elementCount(), N = level.nodeCount();
  CASTFORGE_ASSERT(result.displacement_mm.size() == N && force.size() == N, "computeStress sizes");
  const Eigen::Matrix<double, 6, 24> DB =
      isotropicElasticity(material.youngs_modulus_mpa, material.poisson_ratio) * unitHexCentreStrain() /
      level.element_size_mm;
  result.stress_mpa.resize(M);
  result.von_mises_mpa.resize(M);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, M, 1024), [&](const tbb::blocked_range<std::size_t>& range) {
    Eigen::Matrix<double, 24, 1> ue;
    for (std::size_t e = range.begin(); e < range.end(); ++e) {
      for (int c = 0; c < 8; ++c) ue.segment<3>(3 * c) = result.displacement_mm[level.element_nodes[8 * e + c]];
      const Vector6d s = double(level.element_scale[e]) * (DB * ue);
      result.stress_mpa[e] = s;
      result.von_mises_mpa[e] = vonMises(s);
    }
  });
  double compliance = 0, peak = 0;
  uint32_t peak_node = kNone;
  for (std::size_t i = 0; i < N; ++i) {
    compliance += force[i].dot(result.displacement_mm[i]);
    const double d = result.displacement_mm[i].norm();
    if (d > peak) peak = d, peak_node = uint32_t(i);
  }
  result.compliance_nmm = compliance;
  result.peak_displacement_mm = peak;
  result.peak_node = peak_node;
}

ElasticityResult solveElasticity(const VoxelGrid& grid, const Material& material, const LoadCase& load,
                                 const ElasticitySolverOptions& options) {
  ElasticitySolver solver(grid, material, options);
  return solver.solve(load);
}

double solveMemoryBytes(double elements) {
  constexpr double kBaseBytes = 0.2e9;  // the process and its Vulkan / TBB set-up (see kSolveBytesPerElement)
  return kBaseBytes + kSolveBytesPerElement * elements;
}

void checkSolveMemory(std::size_t elements, double voxel_size_mm, const std::string& what, double available_bytes) {
  if (available_bytes <= 0) available_bytes = 0.9 * physicalMemoryBytes();
  if (available_bytes <= 0) return;  // unknown: nothing to compare with
  const double need = solveMemoryBytes(double(elements));
  if (need <= available_bytes) return;
  const auto gb = [](double bytes) { return formatNumber(std::round(bytes / 1e8) / 10) + " GB"; };
  throw InputError(what + ": the FEA of " + std::to_string(elements) + " voxels at " + formatNumber(voxel_size_mm) +
                   " mm needs about " + gb(need) + ", over the " + gb(available_bytes) +
                   " this machine can give it: use coarser FEA voxels (the count falls with their cube)");
}

}  // namespace castforge::fea
