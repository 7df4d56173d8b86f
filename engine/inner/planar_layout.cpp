#include "inner/planar_layout.h"

#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/intersections.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <map>
#include <numbers>

#include "core/checks.h"
#include "core/error.h"
#include "inner/detail/lbfgs.h"

namespace castforge::inner {

void validate(const PlanarLayoutOptions& o, std::string_view path) {
  check::inRange(o.min_expansion_ratio, 0.0, 0.5, path, "min_expansion_ratio", true);
  check::inRange(o.min_angle_deg, 0.0, 90.0, path, "min_angle_deg", true);
  check::inRange(o.min_angle_floor_deg, 0.0, o.min_angle_deg, path, "min_angle_floor_deg");
  check::atLeast(o.outer_iterations, 1, path, "outer_iterations");
  check::atLeast(o.inner_iterations, 1, path, "inner_iterations");
  check::positive(o.feasibility_tolerance, path, "feasibility_tolerance");
  check::inRange(o.rigid_tolerance, 1e-7, 0.01, path, "rigid_tolerance");
}

namespace {
// The edge objective's weight, per mm^2: Eq. 9's objective is scaled so that its curvature stays
// comparable with the penalty's (mu up to 1e6 on constraints normalized by A_max); the minimizer is the
// same, the L-BFGS solves converge on the edges instead of stalling on the constraints.
constexpr double kEdgeWeight = 100;
// A partial opening at the boundary keeps at least this fraction of its fully open (lattice) area:
// enough to keep its two free triangles from swinging into each other, little enough to let it
// close with its neighbours.
constexpr double kPartialOpenFraction = 0.05;
double cross2(const Eigen::Vector2d& a, const Eigen::Vector2d& b) { return a.x() * b.y() - a.y() * b.x(); }
Eigen::Vector2d at(const Eigen::VectorXd& x, uint32_t j) { return {x[2 * j], x[2 * j + 1]}; }
}  // namespace

std::size_t countOverlaps(const Linkage& L, const std::vector<Eigen::Vector2d>& u) {
  using K = CGAL::Exact_predicates_inexact_constructions_kernel;
  struct Edge {
    uint32_t a, b;
  };
  std::vector<Edge> edges;
  double longest = 0;
  for (const auto& t : L.triangles)
    for (int k = 0; k < 3; ++k) {
      edges.push_back({t[k], t[(k + 1) % 3]});
      longest = std::max(longest, (u[t[k]] - u[t[(k + 1) % 3]]).norm());
    }
  if (edges.empty()) return 0;
  const double cell = std::max(longest, 1e-6);
  std::map<std::pair<long, long>, std::vector<uint32_t>> grid;
  for (uint32_t e = 0; e < edges.size(); ++e) {
    const Eigen::Vector2d lo = u[edges[e].a].cwiseMin(u[edges[e].b]), hi = u[edges[e].a].cwiseMax(u[edges[e].b]);
    for (long j = long(std::floor(lo.y() / cell)); j <= long(std::floor(hi.y() / cell)); ++j)
      for (long i = long(std::floor(lo.x() / cell)); i <= long(std::floor(hi.x() / cell)); ++i) grid[{i, j}].push_back(e);
  }
  std::size_t count = 0;
  std::vector<std::pair<uint32_t, uint32_t>> seen;
  for (const auto& [key, list] : grid)
    for (std::size_t p = 0; p < list.size(); ++p)
      for (std::size_t q = p + 1; q < list.size(); ++q) {
        const Edge &e = edges[list[p]], &f = edges[list[q]];
        if (e.a == f.a || e.a == f.b || e.b == f.a || e.b == f.b) continue;  // meet at a joint
        const K::Segment_2 s(K::Point_2(u[e.a].x(), u[e.a].y()), K::Point_2(u[e.b].x(), u[e.b].y()));
        const K::Segment_2 t(K::Point_2(u[f.a].x(), u[f.a].y()), K::Point_2(u[f.b].x(), u[f.b].y()));
        if (CGAL::do_intersect(s, t)) seen.push_back({std::min(list[p], list[q]), std::max(list[p], list[q])});
      }
  std::sort(seen.begin(), seen.end());
  count = std::size_t(std::unique(seen.begin(), seen.end()) - seen.begin());
  return count;
}

namespace {

// The start: the planar lattice (fully open) contracted by the linkage's own mechanism, every triangle
// turned by phi about its centroid (neighbours the other way) and the centroids scaled by cos phi.
// The regular linkage's opening then has A(phi) = (8 cos^2 phi - 2) A_triangle of its 6 A_triangle
// when open; phi is chosen so the openings start at the most closed bound's fraction of A_max (at least
// 10 %). The optimization must close the whole sheet this much anyway: a global motion that the
// local constraints alone find slowly.
Eigen::VectorXd contractedLattice(const Linkage& L, const std::vector<double>& upper, const std::vector<double>& max_area) {
  const std::size_t J = L.joints.size(), T = L.triangles.size();
  double fraction = 1.0;
  for (std::size_t h = 0; h < upper.size(); ++h) fraction = std::min(fraction, upper[h] / max_area[h]);
  fraction = std::clamp(fraction, 0.1, 1.0);
  const double c = std::sqrt((6 * fraction + 2) / 8), phi = std::acos(c);
  // Two-colour the triangles across the joints (each joint joins one of each colour).
  std::vector<std::vector<uint32_t>> at_joint(J);
  for (uint32_t t = 0; t < T; ++t)
    for (uint32_t j : L.triangles[t]) at_joint[j].push_back(t);
  std::vector<int> colour(T, -1);
  for (uint32_t seed = 0; seed < T; ++seed) {
    if (colour[seed] >= 0) continue;
    colour[seed] = 0;
    std::vector<uint32_t> stack{seed};
    while (!stack.empty()) {
      const uint32_t t = stack.back();
      stack.pop_back();
      for (uint32_t j : L.triangles[t])
        for (uint32_t n : at_joint[j])
          if (colour[n] < 0) colour[n] = 1 - colour[t], stack.push_back(n);
    }
  }
  Eigen::VectorXd x = Eigen::VectorXd::Zero(2 * J);
  std::vector<int> count(J, 0);
  for (uint32_t t = 0; t < T; ++t) {
    const auto& tri = L.triangles[t];
    const Eigen::Vector2d centre = (L.planar_joints[tri[0]] + L.planar_joints[tri[1]] + L.planar_joints[tri[2]]) / 3;
    const Eigen::Rotation2Dd turn(colour[t] == 0 ? phi : -phi);
    for (uint32_t j : tri) {
      x.segment<2>(2 * j) += c * centre + turn * (L.planar_joints[j] - centre);
      ++count[j];
    }
  }
  for (std::size_t j = 0; j < J; ++j)
    if (count[j] > 0) x.segment<2>(2 * j) /= count[j];
  return x;
}

}  // namespace

PlanarLayout planarLayout(const Linkage& L, const std::vector<double>& rest, const std::vector<double>& area_bound,
                          const std::vector<double>& max_area, const PlanarLayoutOptions& o) {
  validate(o, "inner.planar");
  const std::size_t J = L.joints.size(), T = L.triangles.size(), H = L.openings.size();
  if (rest.size() != 3 * T || area_bound.size() != H || max_area.size() != H)
    throw InputError("planar layout: rest lengths, area bounds and maximal areas must match the linkage");
  const auto start = std::chrono::steady_clock::now();
  const double r = o.min_expansion_ratio;
  std::vector<double> upper(H);
  for (std::size_t h = 0; h < H; ++h) upper[h] = (area_bound[h] - r * max_area[h]) / (1 - r);

  Eigen::VectorXd x = contractedLattice(L, upper, max_area);
  // The gaps between the two triangles at each joint (both sides): the counter-clockwise angle from
  // one triangle's edge to the other's, which must stay >= the minimal angle (inside an opening the
  // gap is the opening's angle there; at a boundary joint it keeps the triangles from folding over).
  struct Gap {
    uint32_t centre, from, to;
  };
  std::vector<Gap> gaps;
  {
    std::vector<std::vector<std::array<uint32_t, 3>>> corners(J);  // (joint, next, previous) CCW per triangle
    for (const auto& t : L.triangles)
      for (int k = 0; k < 3; ++k) corners[t[k]].push_back({t[k], t[(k + 1) % 3], t[(k + 2) % 3]});
    for (std::size_t j = 0; j < J; ++j) {
      if (corners[j].size() != 2) continue;
      const auto& f = corners[j][0];
      const auto& g = corners[j][1];
      gaps.push_back({uint32_t(j), f[2], g[1]});  // from f's last edge to g's first
      gaps.push_back({uint32_t(j), g[2], f[1]});
    }
  }
  // Partial openings at the boundary keep kPartialOpenFraction of their fully open (lattice) area.
  const std::size_t P = L.partial_openings.size();
  const auto polygonArea = [&](const Eigen::VectorXd& v, const std::vector<uint32_t>& ring) {
    double a = 0;
    for (std::size_t k = 0; k < ring.size(); ++k) a += 0.5 * cross2(at(v, ring[k]), at(v, ring[(k + 1) % ring.size()]));
    return a;
  };
  std::vector<double> partial_lower(P);
  {
    Eigen::VectorXd lattice(2 * J);
    for (std::size_t j = 0; j < J; ++j) lattice[2 * j] = L.planar_joints[j].x(), lattice[2 * j + 1] = L.planar_joints[j].y();
    for (std::size_t i = 0; i < P; ++i) partial_lower[i] = std::abs(polygonArea(lattice, L.partial_openings[i])) * kPartialOpenFraction;
  }
  std::vector<double> lambda_partial(P, 0.0);
  std::vector<double> lambda_area(H, 0.0), lambda_angle(gaps.size(), 0.0), lambda_edge(3 * T, 0.0);
  double mu = 10;
  double theta_min = o.min_angle_deg * std::numbers::pi / 180;

  // Constraint values (normalized: areas by A_max, angles in radians), g <= 0 wanted.
  const auto area = [&](const Eigen::VectorXd& v, std::size_t h) {
    double a = 0;
    for (int k = 0; k < 6; ++k) a += 0.5 * cross2(at(v, L.openings[h][k]), at(v, L.openings[h][(k + 1) % 6]));
    return a;
  };
  // The counter-clockwise angle of gap i, in [0, 2 pi).
  const auto angle = [&](const Eigen::VectorXd& v, std::size_t i) {
    const Eigen::Vector2d c = at(v, gaps[i].centre);
    const Eigen::Vector2d q = at(v, gaps[i].from) - c, p = at(v, gaps[i].to) - c;
    double t = std::atan2(cross2(q, p), q.dot(p));
    if (t < 0) t += 2 * std::numbers::pi;
    return t;
  };
  const auto violation = [&](const Eigen::VectorXd& v) {
    double worst = 0;
    for (std::size_t h = 0; h < H; ++h) {
      worst = std::max(worst, (area(v, h) - upper[h]) / max_area[h]);
    }
    for (std::size_t i = 0; i < gaps.size(); ++i) worst = std::max(worst, theta_min - angle(v, i));
    for (std::size_t i = 0; i < P; ++i) worst = std::max(worst, (partial_lower[i] - polygonArea(v, L.partial_openings[i])) / partial_lower[i]);
    return worst;
  };
  const auto lagrangian = [&](const Eigen::VectorXd& v, Eigen::VectorXd& grad) {
    grad.setZero(v.size());
    double value = 0;
    for (std::size_t t = 0; t < T; ++t)
      for (int k = 0; k < 3; ++k) {
        const uint32_t a = L.triangles[t][k], b = L.triangles[t][(k + 1) % 3];
        const Eigen::Vector2d d = at(v, b) - at(v, a);
        const double len = d.norm(), e = len - rest[3 * t + k];
        // Eq. 9's objective, and the edge as an equality constraint h = e / l = 0 (multiplier and
        // penalty): rigidity is then enforced like the tension, not only traded against it.
        const double l = rest[3 * t + k], h = e / l, le = lambda_edge[3 * t + k];
        value += kEdgeWeight * e * e + le * h + 0.5 * mu * h * h;
        if (len > 0) {
          const Eigen::Vector2d g = (2 * kEdgeWeight * e + (le + mu * h) / l) * d / len;
          grad.segment<2>(2 * b) += g;
          grad.segment<2>(2 * a) -= g;
        }
      }
    for (std::size_t h = 0; h < H; ++h) {
      const auto& o6 = L.openings[h];
      const double g = (area(v, h) - upper[h]) / max_area[h];
      const double m = std::max(0.0, lambda_area[h] + mu * g);
      value += (m * m - lambda_area[h] * lambda_area[h]) / (2 * mu);
      if (m > 0)
        for (int k = 0; k < 6; ++k) {
          const Eigen::Vector2d prev = at(v, o6[(k + 5) % 6]), next = at(v, o6[(k + 1) % 6]);
          grad.segment<2>(2 * o6[k]) += m / max_area[h] * 0.5 * Eigen::Vector2d(next.y() - prev.y(), prev.x() - next.x());
        }
    }
    for (std::size_t i = 0; i < P; ++i) {
      const auto& ring = L.partial_openings[i];
      const double g = (partial_lower[i] - polygonArea(v, ring)) / partial_lower[i];
      const double m = std::max(0.0, lambda_partial[i] + mu * g);
      value += (m * m - lambda_partial[i] * lambda_partial[i]) / (2 * mu);
      if (m <= 0) continue;
      const std::size_t n = ring.size();
      for (std::size_t k = 0; k < n; ++k) {
        const Eigen::Vector2d prev = at(v, ring[(k + n - 1) % n]), next = at(v, ring[(k + 1) % n]);
        grad.segment<2>(2 * ring[k]) -= m / partial_lower[i] * 0.5 * Eigen::Vector2d(next.y() - prev.y(), prev.x() - next.x());
      }
    }
    for (std::size_t i = 0; i < gaps.size(); ++i) {
      const double ga = theta_min - angle(v, i);
      const double la = lambda_angle[i];
      const double ma = std::max(0.0, la + mu * ga);
      value += (ma * ma - la * la) / (2 * mu);
      if (ma <= 0) continue;
      const Eigen::Vector2d c = at(v, gaps[i].centre);
      const Eigen::Vector2d q = at(v, gaps[i].from) - c, p = at(v, gaps[i].to) - c;
      const double cr = cross2(q, p), dt = q.dot(p), n2 = cr * cr + dt * dt;
      if (!(n2 > 0)) continue;
      // theta = atan2(cr, dt): d theta = (dt d cr - cr d dt) / n2; the constraint is -theta.
      const Eigen::Vector2d dcr_dp(-q.y(), q.x()), dcr_dq(p.y(), -p.x());
      const Eigen::Vector2d dth_dp = (dt * dcr_dp - cr * q) / n2, dth_dq = (dt * dcr_dq - cr * p) / n2;
      grad.segment<2>(2 * gaps[i].to) -= ma * dth_dp;
      grad.segment<2>(2 * gaps[i].from) -= ma * dth_dq;
      grad.segment<2>(2 * gaps[i].centre) += ma * (dth_dp + dth_dq);
    }
    return value;
  };

  const auto edgeError = [&](const Eigen::VectorXd& v) {
    double worst = 0;
    for (std::size_t t = 0; t < T; ++t)
      for (int k = 0; k < 3; ++k) {
        const double len = (at(v, L.triangles[t][(k + 1) % 3]) - at(v, L.triangles[t][k])).norm();
        worst = std::max(worst, std::abs(len - rest[3 * t + k]) / rest[3 * t + k]);
      }
    return worst;
  };
  PlanarLayout out;
  while (true) {
    double previous = std::numeric_limits<double>::infinity();
    bool feasible = false;
    double best_edges = std::numeric_limits<double>::infinity();
    int stalled = 0;
    for (int outer = 0; outer < o.outer_iterations; ++outer) {
      out.iterations += detail::minimizeLbfgs(x, lagrangian, o.inner_iterations, 1e-9);
      for (std::size_t h = 0; h < H; ++h) {
        lambda_area[h] = std::max(0.0, lambda_area[h] + mu * (area(x, h) - upper[h]) / max_area[h]);
      }
      for (std::size_t i = 0; i < gaps.size(); ++i) lambda_angle[i] = std::max(0.0, lambda_angle[i] + mu * (theta_min - angle(x, i)));
      for (std::size_t i = 0; i < P; ++i)
        lambda_partial[i] = std::max(0.0, lambda_partial[i] + mu * (partial_lower[i] - polygonArea(x, L.partial_openings[i])) / partial_lower[i]);
      for (std::size_t t = 0; t < T; ++t)
        for (int k = 0; k < 3; ++k) {
          const double len = (at(x, L.triangles[t][(k + 1) % 3]) - at(x, L.triangles[t][k])).norm();
          lambda_edge[3 * t + k] += mu * (len - rest[3 * t + k]) / rest[3 * t + k];
        }
      const double now = violation(x);
      const double edges = edgeError(x);
      if (now <= o.feasibility_tolerance && outer > 0 && edges <= o.rigid_tolerance) {
        feasible = true;
        break;
      }
      // The constraints hold but the triangles stay stretched: when four more updates do not shrink
      // the worst edge error by a tenth, the minimal angle is what binds (lowered below).
      if (now <= o.feasibility_tolerance) {
        stalled = edges > 0.9 * best_edges ? stalled + 1 : 0;
        best_edges = std::min(best_edges, edges);
        if (stalled >= 4) break;
      }
      // A stalled violation (the inequalities, or the edges against their tolerance) raises the
      // penalty, capped where L-BFGS would lose the objective.
      const double combined = std::max(now / o.feasibility_tolerance, edges / o.rigid_tolerance);
      if (combined > 1 && combined > 0.25 * previous) mu = std::min(mu * 4, 1e7);
      previous = combined;
    }
    out.max_violation = violation(x);
    out.feasible = feasible;
    if (feasible || theta_min <= o.min_angle_floor_deg * std::numbers::pi / 180 + 1e-12) break;
    theta_min = std::max(o.min_angle_floor_deg * std::numbers::pi / 180, theta_min - 5 * std::numbers::pi / 180);
    ++out.angle_reductions;
  }
  out.min_angle_deg_used = theta_min * 180 / std::numbers::pi;
  out.joints.resize(J);
  for (std::size_t j = 0; j < J; ++j) out.joints[j] = at(x, uint32_t(j));
  out.opening_areas.resize(H);
  for (std::size_t h = 0; h < H; ++h) out.opening_areas[h] = area(x, h);
  for (std::size_t t = 0; t < T; ++t)
    for (int k = 0; k < 3; ++k) {
      const double len = (out.joints[L.triangles[t][(k + 1) % 3]] - out.joints[L.triangles[t][k]]).norm();
      out.edge_error_max = std::max(out.edge_error_max, std::abs(len - rest[3 * t + k]) / rest[3 * t + k]);
    }
  out.overlaps = countOverlaps(L, out.joints);
  out.ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  return out;
}

}  // namespace castforge::inner
