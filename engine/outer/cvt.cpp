#include "outer/cvt.h"

#include <tbb/parallel_for.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <deque>
#include <random>

#include "core/checks.h"
#include "core/error.h"
#include "core/random.h"
#include "mesh/closest_point.h"

namespace castforge::outer {

const char* cvtMethodName(CvtMethod method) { return method == CvtMethod::Lloyd ? "lloyd" : "lbfgs"; }

CvtMethod parseCvtMethod(std::string_view text, std::string_view what) {
  if (text == "lloyd") return CvtMethod::Lloyd;
  if (text == "lbfgs") return CvtMethod::Lbfgs;
  throw InputError(std::string(what) + " = " + std::string(text) + " (expected lloyd or lbfgs)");
}

void validate(const CvtOptions& o, std::string_view path) {
  check::atLeast(o.sites, 1, path, "sites");
  check::atLeast(o.max_iterations, 0, path, "max_iterations");
  check::nonNegative(o.relative_energy_tolerance, path, "relative_energy_tolerance");
  check::atLeast(o.lbfgs_memory, 1, path, "lbfgs_memory");
}

std::vector<Eigen::Vector3d> sampleSites(const mesh::TriangleMesh& surface, std::span<const double> density, int n,
                                         uint64_t seed) {
  std::vector<double> cumulative(surface.faceCount());
  double total = 0;
  for (std::size_t f = 0; f < surface.faceCount(); ++f) {
    const auto& t = surface.triangles[f];
    const auto& a = surface.positions[t[0]];
    const double area = 0.5 * (surface.positions[t[1]] - a).cross(surface.positions[t[2]] - a).norm();
    total += area * std::sqrt((density[t[0]] + density[t[1]] + density[t[2]]) / 3);
    cumulative[f] = total;
  }
  if (!(total > 0)) throw InputError("CVT: the surface has no area");
  std::mt19937_64 rng(seed);
  std::vector<Eigen::Vector3d> sites;
  sites.reserve(std::size_t(n));
  for (int i = 0; i < n; ++i) {
    const double u = unitInterval(rng) * total;
    const std::size_t f = std::min<std::size_t>(std::size_t(std::upper_bound(cumulative.begin(), cumulative.end(), u) -
                                                            cumulative.begin()),
                                                surface.faceCount() - 1);
    const auto& t = surface.triangles[f];
    const double r1 = std::sqrt(unitInterval(rng)), r2 = unitInterval(rng);
    sites.push_back((1 - r1) * surface.positions[t[0]] + r1 * (1 - r2) * surface.positions[t[1]] +
                    r1 * r2 * surface.positions[t[2]]);
  }
  return sites;
}

namespace {

void project(const mesh::ClosestPoint& onto, std::vector<Eigen::Vector3d>& sites) {
  tbb::parallel_for(std::size_t(0), sites.size(), [&](std::size_t i) { sites[i] = onto.closest(sites[i]).point; });
}

/// The mean decrease of E over the last kConvergenceWindow iterations below tolerance x E: one step
/// can stall (L-BFGS's backtracking, Lloyd's slow phases) while the run as a whole still descends.
constexpr std::size_t kConvergenceWindow = 5;
bool converged(const std::vector<double>& history, double tolerance) {
  if (history.size() <= kConvergenceWindow) return false;
  const double before = history[history.size() - 1 - kConvergenceWindow], after = history.back();
  return before - after <= tolerance * double(kConvergenceWindow) * std::abs(after);
}

}  // namespace

CvtResult restrictedCvt(RestrictedVoronoi& rvd, std::vector<Eigen::Vector3d> sites, const CvtOptions& o) {
  validate(o, "cvt");
  const auto start = std::chrono::steady_clock::now();
  const mesh::ClosestPoint onto(rvd.surface());
  CvtResult r;
  project(onto, sites);
  CellIntegrals cells = rvd.integrate(sites);
  r.energy_history.push_back(cells.total_energy);
  r.stop_reason = "max_iterations";
  const std::size_t n = sites.size();
  if (o.method == CvtMethod::Lloyd) {
    for (int it = 0; it < o.max_iterations; ++it) {
      reportProgress(o.progress, "outer CVT", double(it) / std::max(1, o.max_iterations));
      std::vector<Eigen::Vector3d> moved = cells.centroid;
      project(onto, moved);
      CellIntegrals next = rvd.integrate(moved);
      ++r.iterations;
      sites = std::move(moved);
      cells = std::move(next);
      r.energy_history.push_back(cells.total_energy);
      if (converged(r.energy_history, o.relative_energy_tolerance)) {
        r.stop_reason = "converged";
        break;
      }
    }
  } else {
    // L-BFGS (two-loop recursion) with H0 = diag(1 / (2 m_i)): the first step is Lloyd's. Armijo
    // backtracking from the full step.
    using Vec = Eigen::VectorXd;
    auto flatten = [&](const std::vector<Eigen::Vector3d>& x) {
      Vec v(3 * n);
      for (std::size_t i = 0; i < n; ++i) v.segment<3>(3 * i) = x[i];
      return v;
    };
    auto unflatten = [&](const Vec& v) {
      std::vector<Eigen::Vector3d> x(n);
      for (std::size_t i = 0; i < n; ++i) x[i] = v.segment<3>(3 * i);
      return x;
    };
    auto gradient = [&](const CellIntegrals& c, const std::vector<Eigen::Vector3d>& x) {
      Vec g(3 * n);
      for (std::size_t i = 0; i < n; ++i) g.segment<3>(3 * i) = c.gradient(i, x[i]);
      return g;
    };
    auto h0 = [&](const CellIntegrals& c) {
      Vec d(3 * n);
      for (std::size_t i = 0; i < n; ++i) d.segment<3>(3 * i).setConstant(c.mass[i] > 0 ? 0.5 / c.mass[i] : 0.0);
      return d;
    };
    Vec x = flatten(sites), g = gradient(cells, sites);
    std::deque<std::pair<Vec, Vec>> memory;
    for (int it = 0; it < o.max_iterations; ++it) {
      reportProgress(o.progress, "outer CVT", double(it) / std::max(1, o.max_iterations));
      const Vec diag = h0(cells);
      Vec q = g;
      std::vector<double> alpha(memory.size());
      for (std::size_t k = memory.size(); k-- > 0;) {
        const auto& [s, y] = memory[k];
        alpha[k] = s.dot(q) / y.dot(s);
        q -= alpha[k] * y;
      }
      Vec d = diag.cwiseProduct(q);
      for (std::size_t k = 0; k < memory.size(); ++k) {
        const auto& [s, y] = memory[k];
        const double beta = y.dot(d) / y.dot(s);
        d += (alpha[k] - beta) * s;
      }
      d = -d;
      double slope = g.dot(d);
      if (!(slope < 0)) {  // not a descent direction: restart from the Lloyd step
        memory.clear();
        d = -diag.cwiseProduct(g);
        slope = g.dot(d);
      }
      double step = 1;
      Vec x_new;
      std::vector<Eigen::Vector3d> trial;
      CellIntegrals trial_cells;
      bool accepted = false;
      for (int backtrack = 0; backtrack < 20; ++backtrack) {
        x_new = x + step * d;
        trial = unflatten(x_new);
        trial_cells = rvd.integrate(trial);
        if (trial_cells.total_energy <= cells.total_energy + 1e-4 * step * slope) {
          accepted = true;
          break;
        }
        step *= 0.5;
      }
      ++r.iterations;
      if (!accepted) {
        r.stop_reason = "converged";
        break;
      }
      const Vec g_new = gradient(trial_cells, trial);
      const Vec s = x_new - x, y = g_new - g;
      if (s.dot(y) > 1e-12 * s.norm() * y.norm()) {
        memory.emplace_back(s, y);
        if (int(memory.size()) > o.lbfgs_memory) memory.pop_front();
      }
      x = x_new;
      g = g_new;
      sites = std::move(trial);
      cells = std::move(trial_cells);
      r.energy_history.push_back(cells.total_energy);
      if (converged(r.energy_history, o.relative_energy_tolerance)) {
        r.stop_reason = "converged";
        break;
      }
    }
    project(onto, sites);
    cells = rvd.integrate(sites);
    r.energy_history.push_back(cells.total_energy);
  }
  r.sites = std::move(sites);
  r.cells = std::move(cells);
  r.ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  return r;
}

CvtResult restrictedCvt(const mesh::TriangleMesh& surface, std::span<const double> density, const CvtOptions& o) {
  validate(o, "cvt");
  RestrictedVoronoi rvd(surface, density, {.backend = o.backend});
  return restrictedCvt(rvd, sampleSites(surface, density, o.sites, o.seed), o);
}

}  // namespace castforge::outer
