#pragma once
// @brief The projective local-global solver of the inner layer's linkage (ShapeOp, Deuss et al. 2015;
// Bouaziz et al. 2014): minimizes sum_c w_c |A_c x - P_c(x)|^2 over the joints x by alternating the
// constraints' projections P_c (the local step, every constraint in parallel: native or the Vulkan
// kernel shaders/linkage_projection.comp) with one sparse linear solve (the global step, its matrix
// sum_c w_c A_c^T A_c factored once, Eigen SimplicialLDLT, for the three coordinates).
//
//   ProjectiveSolver solver(joint_count, shapes, closeness_weights, {.backend = gpu::Backend::Cpu});
//   solver.solve(x, [&](auto x, auto targets) { /* closest points on the surface */ });
//
// Shape constraints (equilateral triangles, lines, edges at a rest length) act on points relative to
// their mean (A_c is the centring matrix); closeness constraints pull single joints to targets that a
// callback recomputes from the current positions each iteration (the closest point on the limb for
// E_design, on an end loop for E_boundary): they run on the host, where the surface's AABB tree is.

#include <Eigen/Core>
#include <functional>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "core/progress.h"
#include "gpu/backend.h"
#include "inner/detail/linkage_projection_backend.h"

namespace castforge::inner {

struct ProjectiveSolverOptions {
  int max_iterations = 400;
  /// Stop when no joint moved more than this in an iteration, mm.
  double tolerance_mm = 1e-4;
  gpu::Backend backend = gpu::Backend::Auto;  ///< of the local step
  Progress progress = nullptr;
  std::string stage = "inner linkage";
};

struct ProjectiveSolveReport {
  int iterations = 0;
  double last_move_mm = 0;
  double energy = 0;             ///< sum_c w_c |A_c x - P_c(x)|^2 at the end (shape and closeness)
  std::string backend = "native";
  double ms = 0, projection_ms = 0;
};

class ProjectiveSolver {
 public:
  /// closeness_weights: per joint, the summed weight of its closeness constraints (0: none). The global
  /// matrix must be positive definite: at least one joint of every connected part needs closeness.
  ProjectiveSolver(std::size_t joints, std::vector<detail::ShapeConstraint> shapes, std::vector<double> closeness_weights,
                   const ProjectiveSolverOptions& options = {});
  ~ProjectiveSolver();
  ProjectiveSolver(ProjectiveSolver&&) noexcept;

  /// targets(x, out): out[j] = sum over joint j's closeness constraints of weight * target (zero where
  /// it has none); and adds their squared residuals' weighted sum to the returned energy.
  using ClosenessTargets = std::function<double(std::span<const Eigen::Vector3d> x, std::vector<Eigen::Vector3d>& weighted_targets)>;
  ProjectiveSolveReport solve(std::vector<Eigen::Vector3d>& x, const ClosenessTargets& targets);

  /// One local step on the chosen backend (the conformance test compares the backends with it).
  void projectShapes(std::span<const Eigen::Vector3d> x, std::vector<std::array<Eigen::Vector3d, 3>>& out);
  const std::vector<detail::ShapeConstraint>& shapes() const;
  std::string backendName() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace castforge::inner
