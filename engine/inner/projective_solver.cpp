#include "inner/projective_solver.h"

#include <Eigen/Eigenvalues>
#include <Eigen/Sparse>
#include <Eigen/SparseCholesky>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <complex>
#include <numbers>

#include "core/error.h"
#include "gpu/context.h"

namespace castforge::inner {

namespace detail {

void projectShape(const ShapeConstraint& c, std::span<const Eigen::Vector3d> x, std::array<Eigen::Vector3d, 3>& out) {
  out = {Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()};
  if (c.kind == ShapeKind::Edge) {
    const Eigen::Vector3d d = x[c.points[1]] - x[c.points[0]];
    const double len = d.norm();
    if (len > 0) out[1] = d * (0.5 * c.rest / len), out[0] = -out[1];
    return;
  }
  const Eigen::Vector3d mean = (x[c.points[0]] + x[c.points[1]] + x[c.points[2]]) / 3.0;
  std::array<Eigen::Vector3d, 3> d;
  for (int k = 0; k < 3; ++k) d[k] = x[c.points[k]] - mean;
  if (c.kind == ShapeKind::Equilateral) {
    const Eigen::Vector3d n = (d[1] - d[0]).cross(d[2] - d[0]);
    const Eigen::Vector3d a = d[0].norm() > 0 ? d[0] : d[1];
    if (!(n.norm() > 0) || !(a.norm() > 0)) return;
    const Eigen::Vector3d e1 = a.normalized(), e2 = n.normalized().cross(e1);
    std::complex<double> alpha = 0;
    for (int k = 0; k < 3; ++k)
      alpha += std::complex<double>(d[k].dot(e1), d[k].dot(e2)) * std::polar(1.0, -2 * std::numbers::pi * k / 3);
    alpha /= 3.0;
    for (int k = 0; k < 3; ++k) {
      const std::complex<double> z = alpha * std::polar(1.0, 2 * std::numbers::pi * k / 3);
      out[k] = z.real() * e1 + z.imag() * e2;
    }
    return;
  }
  Eigen::Matrix3d scatter = Eigen::Matrix3d::Zero();
  for (const auto& v : d) scatter += v * v.transpose();
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(scatter);
  const Eigen::Vector3d u = eig.eigenvectors().col(2);
  for (int k = 0; k < 3; ++k) out[k] = u * d[k].dot(u);
}

}  // namespace detail

struct ProjectiveSolver::Impl {
  std::size_t joints = 0;
  std::vector<detail::ShapeConstraint> shapes;
  std::vector<double> closeness;
  ProjectiveSolverOptions options;
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> global;
  std::shared_ptr<gpu::Context> context;
  std::unique_ptr<detail::LinkageProjectionVulkan> vulkan;
  double projection_ms = 0;
};

ProjectiveSolver::ProjectiveSolver(std::size_t joints, std::vector<detail::ShapeConstraint> shapes,
                                   std::vector<double> closeness_weights, const ProjectiveSolverOptions& options)
    : impl_(std::make_unique<Impl>()) {
  auto& m = *impl_;
  m.joints = joints;
  m.shapes = std::move(shapes);
  m.closeness = std::move(closeness_weights);
  m.options = options;
  if (m.closeness.size() != joints) throw Error("projective solver: one closeness weight per joint expected");
  std::vector<Eigen::Triplet<double>> entries;
  for (const auto& c : m.shapes) {
    const uint32_t n = c.count();
    for (uint32_t a = 0; a < n; ++a) {
      if (c.points[a] >= joints) throw Error("projective solver: constraint point out of range");
      for (uint32_t b = 0; b < n; ++b) entries.emplace_back(c.points[a], c.points[b], c.weight * ((a == b ? 1.0 : 0.0) - 1.0 / n));
    }
  }
  for (std::size_t j = 0; j < joints; ++j) entries.emplace_back(j, j, m.closeness[j]);
  Eigen::SparseMatrix<double> M(joints, joints);
  M.setFromTriplets(entries.begin(), entries.end());
  m.global.compute(M);
  if (m.global.info() != Eigen::Success)
    throw Error("projective solver: the global matrix is singular (a part of the linkage has no closeness constraint)");
  std::string why;
  if (options.backend != gpu::Backend::Cpu) m.context = gpu::sharedContext(&why);
  const gpu::Backend backend = gpu::resolveBackend(options.backend, m.context ? &m.context->device() : nullptr);
  if (backend == gpu::Backend::Gpu) m.vulkan = std::make_unique<detail::LinkageProjectionVulkan>(*m.context, m.shapes);
}

ProjectiveSolver::~ProjectiveSolver() = default;
ProjectiveSolver::ProjectiveSolver(ProjectiveSolver&&) noexcept = default;

const std::vector<detail::ShapeConstraint>& ProjectiveSolver::shapes() const { return impl_->shapes; }
std::string ProjectiveSolver::backendName() const { return impl_->vulkan ? "vulkan" : "native"; }

void ProjectiveSolver::projectShapes(std::span<const Eigen::Vector3d> x, std::vector<std::array<Eigen::Vector3d, 3>>& out) {
  auto& m = *impl_;
  const auto start = std::chrono::steady_clock::now();
  if (m.vulkan) {
    m.vulkan->project(x, out);
  } else {
    out.resize(m.shapes.size());
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, m.shapes.size(), 256), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t c = r.begin(); c < r.end(); ++c) detail::projectShape(m.shapes[c], x, out[c]);
    });
  }
  m.projection_ms += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
}

ProjectiveSolveReport ProjectiveSolver::solve(std::vector<Eigen::Vector3d>& x, const ClosenessTargets& targets) {
  auto& m = *impl_;
  if (x.size() != m.joints) throw Error("projective solver: wrong number of positions");
  const auto start = std::chrono::steady_clock::now();
  m.projection_ms = 0;
  ProjectiveSolveReport report;
  report.backend = backendName();
  std::vector<std::array<Eigen::Vector3d, 3>> projected;
  std::vector<Eigen::Vector3d> weighted_targets(m.joints);
  Eigen::MatrixXd rhs(m.joints, 3), solution;
  for (int it = 0; it < m.options.max_iterations; ++it) {
    projectShapes(x, projected);
    std::fill(weighted_targets.begin(), weighted_targets.end(), Eigen::Vector3d::Zero());
    double energy = targets(x, weighted_targets);
    for (std::size_t j = 0; j < m.joints; ++j) rhs.row(j) = weighted_targets[j].transpose();
    for (std::size_t c = 0; c < m.shapes.size(); ++c) {
      const auto& s = m.shapes[c];
      const uint32_t n = s.count();
      Eigen::Vector3d mean = Eigen::Vector3d::Zero();
      for (uint32_t k = 0; k < n; ++k) mean += x[s.points[k]];
      mean /= n;
      for (uint32_t k = 0; k < n; ++k) {
        rhs.row(s.points[k]) += s.weight * projected[c][k].transpose();
        energy += s.weight * (x[s.points[k]] - mean - projected[c][k]).squaredNorm();
      }
    }
    report.energy = energy;
    solution = m.global.solve(rhs);
    double move = 0;
    for (std::size_t j = 0; j < m.joints; ++j) {
      const Eigen::Vector3d next = solution.row(j).transpose();
      move = std::max(move, (next - x[j]).norm());
      x[j] = next;
    }
    report.iterations = it + 1;
    report.last_move_mm = move;
    if (m.options.progress) reportProgress(m.options.progress, m.options.stage, double(it + 1) / m.options.max_iterations);
    if (move < m.options.tolerance_mm) break;
  }
  report.ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  report.projection_ms = m.projection_ms;
  return report;
}

}  // namespace castforge::inner
