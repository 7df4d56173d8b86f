#include "inner/deployment.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <numbers>
#include <tbb/parallel_for.h>

#include "core/checks.h"
#include "core/error.h"
#include "inner/detail/lbfgs.h"
#include "mesh/closest_point.h"

namespace castforge::inner {

void validate(const SwollenDeploymentOptions& o, std::string_view path) {
  check::nonNegative(o.expand_weight, path, "expand_weight");
  check::nonNegative(o.equi_weight, path, "equi_weight");
  check::positive(o.design_weight, path, "design_weight");
  check::nonNegative(o.boundary_weight, path, "boundary_weight");
  check::atLeast(o.solver.max_iterations, 1, path, "solver.max_iterations");
}
void validate(const NormalDeploymentOptions& o, std::string_view path) {
  check::positive(o.design_weight, path, "design_weight");
  check::positive(o.edge_weight, path, "edge_weight");
  check::nonNegative(o.boundary_weight, path, "boundary_weight");
  check::positive(o.rigid_penalty, path, "rigid_penalty");
  check::atLeast(o.rigid_outer_iterations, 0, path, "rigid_outer_iterations");
  check::inRange(o.rigid_tolerance, 1e-7, 0.01, path, "rigid_tolerance");
  check::atLeast(o.solver.max_iterations, 1, path, "solver.max_iterations");
}

EndLoops endLoops(const SeamCut& cut) {
  EndLoops ends;
  const std::size_t n = cut.boundary.size();
  for (std::size_t i = 0; i < n; ++i) {
    const BoundaryKind k = cut.boundary_kind[i];
    if (k != BoundaryKind::End0 && k != BoundaryKind::End1) continue;
    ends[k == BoundaryKind::End0 ? 0 : 1].push_back({cut.disk.positions[cut.boundary[i]], cut.disk.positions[cut.boundary[(i + 1) % n]]});
  }
  return ends;
}

namespace {

Eigen::Vector3d closestOnSegments(const Eigen::Vector3d& p, const std::vector<std::array<Eigen::Vector3d, 2>>& segments) {
  Eigen::Vector3d best = p;
  double best_d = std::numeric_limits<double>::infinity();
  for (const auto& s : segments) {
    const Eigen::Vector3d ab = s[1] - s[0];
    const double t = std::clamp((p - s[0]).dot(ab) / std::max(ab.squaredNorm(), 1e-300), 0.0, 1.0);
    const Eigen::Vector3d q = s[0] + t * ab;
    const double d = (q - p).squaredNorm();
    if (d < best_d) best_d = d, best = q;
  }
  return best;
}

void measure(Deployment& d, const Linkage& L, const mesh::ClosestPoint& onto, const EndLoops& ends) {
  double sum = 0;
  d.distance_max_mm = 0;
  for (const auto& p : d.joints) {
    const double dist = onto.closest(p).distance_mm;
    sum += dist;
    d.distance_max_mm = std::max(d.distance_max_mm, dist);
  }
  d.distance_mean_mm = d.joints.empty() ? 0 : sum / d.joints.size();
  d.edge_error_max = 0;
  if (!d.rest_lengths.empty())
    for (std::size_t t = 0; t < L.triangles.size(); ++t)
      for (int k = 0; k < 3; ++k) {
        const double len = (d.joints[L.triangles[t][(k + 1) % 3]] - d.joints[L.triangles[t][k]]).norm();
        d.edge_error_max = std::max(d.edge_error_max, std::abs(len - d.rest_lengths[3 * t + k]) / d.rest_lengths[3 * t + k]);
      }
  d.end_distance_max_mm = 0;
  for (int e = 0; e < 2; ++e)
    for (uint32_t j : L.end_joints[e])
      d.end_distance_max_mm = std::max(d.end_distance_max_mm, (closestOnSegments(d.joints[j], ends[e]) - d.joints[j]).norm());
}

// Closest points on the surface for every joint (weight w_design) and on the end loops for the end
// joints (w_boundary), in parallel.
ProjectiveSolver::ClosenessTargets closeness(const mesh::ClosestPoint& onto, const Linkage& L, const EndLoops& ends,
                                             double w_design, double w_boundary) {
  std::vector<int> end_of(L.joints.size(), -1);
  for (int e = 0; e < 2; ++e)
    for (uint32_t j : L.end_joints[e]) end_of[j] = e;
  return [&onto, &ends, end_of, w_design, w_boundary](std::span<const Eigen::Vector3d> x, std::vector<Eigen::Vector3d>& out) {
    std::vector<double> residual(x.size(), 0.0);
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, x.size(), 128), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t j = r.begin(); j < r.end(); ++j) {
        const Eigen::Vector3d q = onto.closest(x[j]).point;
        out[j] = w_design * q;
        residual[j] = w_design * (q - x[j]).squaredNorm();
        if (end_of[j] >= 0 && w_boundary > 0) {
          const Eigen::Vector3d b = closestOnSegments(x[j], ends[end_of[j]]);
          out[j] += w_boundary * b;
          residual[j] += w_boundary * (b - x[j]).squaredNorm();
        }
      }
    });
    double energy = 0;
    for (double e : residual) energy += e;
    return energy;
  };
}

}  // namespace

Deployment deployOnSwollen(const Linkage& L, const mesh::TriangleMesh& swollen, const EndLoops& ends,
                           const SwollenDeploymentOptions& options) {
  validate(options, "inner.swollen");
  std::vector<detail::ShapeConstraint> shapes;
  if (options.equi_weight > 0)
    for (const auto& t : L.triangles) shapes.push_back({detail::ShapeKind::Equilateral, t, 0, options.equi_weight});
  if (options.expand_weight > 0)
    for (const auto& s : L.straight_lines) shapes.push_back({detail::ShapeKind::Line, s, 0, options.expand_weight});
  std::vector<double> weights(L.joints.size(), options.design_weight);
  for (int e = 0; e < 2; ++e)
    for (uint32_t j : L.end_joints[e]) weights[j] += options.boundary_weight;
  ProjectiveSolverOptions solver_options = options.solver;
  if (solver_options.stage == "inner linkage") solver_options.stage = "inner linkage on S";
  ProjectiveSolver solver(L.joints.size(), std::move(shapes), weights, solver_options);
  const mesh::ClosestPoint onto(swollen);
  Deployment d;
  d.joints = L.joints;
  d.solves.push_back(solver.solve(d.joints, closeness(onto, L, ends, options.design_weight, options.boundary_weight)));
  d.rest_lengths.resize(3 * L.triangles.size());
  for (std::size_t t = 0; t < L.triangles.size(); ++t)
    for (int k = 0; k < 3; ++k) d.rest_lengths[3 * t + k] = (d.joints[L.triangles[t][(k + 1) % 3]] - d.joints[L.triangles[t][k]]).norm();
  measure(d, L, onto, ends);
  return d;
}

Deployment deployOnNormal(const Linkage& L, const Deployment& swollen, const mesh::TriangleMesh& normal, const EndLoops& ends,
                          const NormalDeploymentOptions& options) {
  validate(options, "inner.normal");
  const mesh::ClosestPoint onto(normal);
  Deployment d;
  d.rest_lengths = swollen.rest_lengths;
  d.joints.resize(swollen.joints.size());
  for (std::size_t j = 0; j < d.joints.size(); ++j) d.joints[j] = onto.closest(swollen.joints[j]).point;
  ProjectiveSolverOptions solver_options = options.solver;
  if (solver_options.stage == "inner linkage") solver_options.stage = "inner linkage on S_n";
  std::vector<detail::ShapeConstraint> shapes;
  for (std::size_t t = 0; t < L.triangles.size(); ++t)
    for (int k = 0; k < 3; ++k)
      shapes.push_back({detail::ShapeKind::Edge, {L.triangles[t][k], L.triangles[t][(k + 1) % 3], 0}, d.rest_lengths[3 * t + k], options.edge_weight});
  std::vector<double> weights(L.joints.size(), options.design_weight);
  for (int e = 0; e < 2; ++e)
    for (uint32_t j : L.end_joints[e]) weights[j] += options.boundary_weight;
  ProjectiveSolver solver(L.joints.size(), std::move(shapes), weights, solver_options);
  d.solves.push_back(solver.solve(d.joints, closeness(onto, L, ends, options.design_weight, options.boundary_weight)));
  measure(d, L, onto, ends);
  d.edge_error_after_solve = d.edge_error_max;
  if (d.edge_error_max > options.rigid_tolerance) {
    // The rigid solve: minimize lambda1 sum dist(x_j, S_n)^2 (+ E_boundary) subject to every triangle
    // edge at its L3D(S) length, h_e = (|e| - l) / l = 0, by an augmented Lagrangian (multipliers and
    // penalty between L-BFGS solves) from the (1, 1) solution. Raising E_edge's weight instead
    // converges slowly and trades the fit for the rigidity; the multipliers make the edges exact and
    // leave the linkage as close to S_n as rigid triangles can be.
    std::vector<int> end_of(L.joints.size(), -1);
    for (int e = 0; e < 2; ++e)
      for (uint32_t j : L.end_joints[e]) end_of[j] = e;
    const double wd = options.design_weight, wb = options.boundary_weight;
    const std::size_t J = d.joints.size(), E = d.rest_lengths.size();
    std::vector<double> lambda(E, 0.0);
    double mu = options.rigid_penalty;
    const auto edgeResidual = [&](const Eigen::VectorXd& v, std::size_t t, int k, Eigen::Vector3d& e) {
      const uint32_t a = L.triangles[t][k], b = L.triangles[t][(k + 1) % 3];
      e = v.segment<3>(3 * b) - v.segment<3>(3 * a);
      return (e.norm() - d.rest_lengths[3 * t + k]) / d.rest_lengths[3 * t + k];
    };
    const auto energy = [&](const Eigen::VectorXd& v, Eigen::VectorXd& grad) {
      grad.setZero(v.size());
      std::vector<double> parts(J, 0.0);
      tbb::parallel_for(tbb::blocked_range<std::size_t>(0, J, 128), [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t j = r.begin(); j < r.end(); ++j) {
          const Eigen::Vector3d x = v.segment<3>(3 * j);
          const Eigen::Vector3d q = onto.closest(x).point;
          parts[j] = wd * (x - q).squaredNorm();
          grad.segment<3>(3 * j) = 2 * wd * (x - q);
          if (end_of[j] >= 0 && wb > 0) {
            const Eigen::Vector3d b = closestOnSegments(x, ends[end_of[j]]);
            parts[j] += wb * (x - b).squaredNorm();
            grad.segment<3>(3 * j) += 2 * wb * (x - b);
          }
        }
      });
      double value = 0;
      for (double p : parts) value += p;
      for (std::size_t t = 0; t < L.triangles.size(); ++t)
        for (int k = 0; k < 3; ++k) {
          Eigen::Vector3d e;
          const double h = edgeResidual(v, t, k, e), len = e.norm(), l = d.rest_lengths[3 * t + k];
          value += lambda[3 * t + k] * h + 0.5 * mu * h * h;
          if (len > 0) {
            const Eigen::Vector3d g = (lambda[3 * t + k] + mu * h) / l * e / len;
            grad.segment<3>(3 * L.triangles[t][(k + 1) % 3]) += g;
            grad.segment<3>(3 * L.triangles[t][k]) -= g;
          }
        }
      return value;
    };
    Eigen::VectorXd v(3 * J);
    for (std::size_t j = 0; j < J; ++j) v.segment<3>(3 * j) = d.joints[j];
    double previous = std::numeric_limits<double>::infinity();
    for (int outer = 0; outer < options.rigid_outer_iterations; ++outer) {
      d.rigid_iterations += detail::minimizeLbfgs(v, energy, 200, 1e-10, 10);
      double worst = 0;
      for (std::size_t t = 0; t < L.triangles.size(); ++t)
        for (int k = 0; k < 3; ++k) {
          Eigen::Vector3d e;
          const double h = edgeResidual(v, t, k, e);
          lambda[3 * t + k] += mu * h;
          worst = std::max(worst, std::abs(h));
        }
      if (worst <= 0.5 * options.rigid_tolerance) break;
      if (worst > 0.25 * previous) mu *= 4;
      previous = worst;
    }
    d.rigid_penalty = mu;
    for (std::size_t j = 0; j < J; ++j) d.joints[j] = v.segment<3>(3 * j);
    measure(d, L, onto, ends);
  }
  return d;
}

std::vector<double> openingAreas(const Linkage& L, const std::vector<Eigen::Vector3d>& x) {
  std::vector<double> out(L.openings.size());
  for (std::size_t h = 0; h < L.openings.size(); ++h) {
    Eigen::Vector3d area = Eigen::Vector3d::Zero();
    const auto& o = L.openings[h];
    for (int k = 0; k < 6; ++k) area += 0.5 * x[o[k]].cross(x[o[(k + 1) % 6]]);
    out[h] = area.norm();
  }
  return out;
}

namespace {
// Area of the cyclic polygon with these sides (the largest area they can enclose).
double cyclicArea(const std::array<double, 6>& sides) {
  const double longest = *std::max_element(sides.begin(), sides.end());
  const auto angleSum = [&](double R, bool skip_longest) {
    double s = 0;
    bool skipped = false;
    for (double l : sides) {
      if (skip_longest && !skipped && l == longest) {
        skipped = true;
        continue;
      }
      s += 2 * std::asin(std::min(1.0, l / (2 * R)));
    }
    return s;
  };
  const double R0 = longest / 2;
  const bool centre_inside = angleSum(R0, false) >= 2 * std::numbers::pi;
  double lo = R0, hi = R0;
  while (true) {  // bracket
    hi *= 2;
    const double s = centre_inside ? angleSum(hi, false) - 2 * std::numbers::pi
                                   : angleSum(hi, true) - 2 * std::asin(std::min(1.0, longest / (2 * hi)));
    if (centre_inside ? s < 0 : s > 0) break;
    if (hi > 1e6 * R0) break;
  }
  for (int it = 0; it < 100; ++it) {
    const double R = 0.5 * (lo + hi);
    const double s = centre_inside ? angleSum(R, false) - 2 * std::numbers::pi
                                   : angleSum(R, true) - 2 * std::asin(std::min(1.0, longest / (2 * R)));
    if (centre_inside ? s > 0 : s < 0) lo = R;
    else hi = R;
  }
  const double R = 0.5 * (lo + hi);
  double area = 0;
  bool skipped = false;
  for (double l : sides) {
    const double h = std::sqrt(std::max(0.0, R * R - l * l / 4));
    if (!centre_inside && !skipped && l == longest) {
      skipped = true;
      area -= 0.5 * l * h;
    } else {
      area += 0.5 * l * h;
    }
  }
  return area;
}
}  // namespace

std::vector<double> maxOpeningAreas(const Linkage& L, const std::vector<double>& rest) {
  // Each side of an opening is an edge of one triangle: find it by its two joints.
  std::vector<double> out(L.openings.size());
  std::map<std::pair<uint32_t, uint32_t>, double> edge_length;
  for (std::size_t t = 0; t < L.triangles.size(); ++t)
    for (int k = 0; k < 3; ++k) {
      const uint32_t a = L.triangles[t][k], b = L.triangles[t][(k + 1) % 3];
      edge_length[{std::min(a, b), std::max(a, b)}] = rest[3 * t + k];
    }
  for (std::size_t h = 0; h < L.openings.size(); ++h) {
    std::array<double, 6> sides;
    for (int k = 0; k < 6; ++k) {
      const uint32_t a = L.openings[h][k], b = L.openings[h][(k + 1) % 6];
      sides[k] = edge_length.at({std::min(a, b), std::max(a, b)});
    }
    out[h] = cyclicArea(sides);
  }
  return out;
}

}  // namespace castforge::inner
