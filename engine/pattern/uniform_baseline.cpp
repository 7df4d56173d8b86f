#include "pattern/uniform_baseline.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <optional>

#include "core/error.h"
#include "core/text.h"
#include "mesh/mesh_topology.h"

namespace castforge::pattern {

namespace {

constexpr int kMaxTrials = 24;  // per search (short trials, then full-length ones)

std::string area(double a) { return formatNumber(a) + " mm^2"; }

}  // namespace

UniformBaselineResult uniformBaseline(const mesh::TriangleMesh& mesh, const std::vector<double>& C, const std::vector<double>& rho,
                                      PatternOptions options, double target_covered_area_mm2, double tolerance,
                                      int search_iterations) {
  PatternOptimizer optimizer(mesh, C, rho, options.band_width_mm, options.backend);
  return uniformBaseline(optimizer, options, target_covered_area_mm2, tolerance, search_iterations);
}

UniformBaselineResult uniformBaseline(PatternOptimizer& optimizer, PatternOptions options, double target_covered_area_mm2,
                                      double tolerance, int search_iterations) {
  const mesh::TriangleMesh& mesh = optimizer.mesh();
  const double target = target_covered_area_mm2;
  if (!(target > 0) || !std::isfinite(target))
    throw InputError("uniform baseline: target A(P) = " + formatNumber(target) + " mm^2: must be positive");
  if (search_iterations < 0)
    throw InputError("uniform baseline: search_iterations = " + std::to_string(search_iterations) + ": must be >= 0 (0: full-length trials only)");
  if (!(tolerance > 0) || !std::isfinite(tolerance))
    throw InputError("uniform baseline: tolerance = " + formatNumber(tolerance) + ": must be positive");
  const double total = mesh::totalArea(mesh);
  if (!(target < total))
    throw InputError("uniform baseline: target A(P) = " + area(target) + " is not below the surface's area A(M) = " + area(total));
  const std::size_t max_cells = mesh.faceCount() / 4;
  if (max_cells < 1) throw InputError("uniform baseline: " + std::to_string(mesh.faceCount()) + " triangles hold no cell of 4");
  options.lambda = 0;

  UniformBaselineResult result;
  result.target_covered_area_mm2 = target;
  std::optional<PatternResult> best;  // of the full-length trials
  std::size_t best_cells = 0;
  std::size_t infeasible_from = max_cells + 1;  // smallest n that left no hollowable cell
  const int full_iterations = options.max_iterations;

  // One search for the n whose A(P) is within `tol` (relative to the target) of `aim`, trials of
  // `iterations` Lloyd iterations, from n0; returns the n of the trial closest to `aim`. Only
  // full-length trials can become the result.
  auto search = [&](std::size_t n0, int iterations, double aim, double tol, bool explore) -> std::size_t {
    std::map<std::size_t, double> tried;  // n -> A(P) - aim (NaN: no hollowable cell left)
    std::size_t closest = 0;
    // Runs one trial; true when it meets the tolerance.
    auto run = [&](std::size_t n) {
      options.initial_cells = n;
      options.max_iterations = iterations;
      double f = std::numeric_limits<double>::quiet_NaN();
      try {
        PatternResult r = optimizer.run(options);
        f = r.energies.covered_area - aim;
        if (!closest || std::abs(f) < std::abs(tried[closest])) closest = n;
        if (iterations == full_iterations && (!best || std::abs(f) < std::abs(best->energies.covered_area - target))) {
          best = std::move(r);
          best_cells = n;
        }
      } catch (const InputError&) {
        // The inputs were accepted by an earlier trial; what n changes is whether any cell can still be
        // hollowed ("every cell was removed").
        if (result.history.empty()) throw;
        infeasible_from = std::min(infeasible_from, n);
      }
      tried[n] = f;
      result.history.push_back({n, std::isnan(f) ? f : f + aim, iterations});
      return !std::isnan(f) && std::abs(f) <= tol * target;
    };

    // Bracket from all trials: hi = the fewest cells covering more than the target, lo = the most cells
    // below hi covering less (A(P) is noisy in n, so the trials need not be monotone).
    auto bracket = [&](std::optional<std::size_t>& lo, std::optional<std::size_t>& hi) {
      lo.reset();
      hi.reset();
      for (const auto& [n, f] : tried)
        if (f > 0) {
          hi = n;
          break;
        }
      for (const auto& [n, f] : tried)
        if (f < 0 && (!hi || n < *hi)) lo = n;
    };
    auto toCells = [&](double s) {
      const double n = std::round(s * s);
      return std::size_t(std::clamp(n, 1.0, double(max_cells)));
    };

    bool met = run(n0);
    std::size_t last = n0, previous = 0;
    while (!met && int(tried.size()) < kMaxTrials) {
      std::optional<std::size_t> lo, hi;
      bracket(lo, hi);
      // The secant through the last two feasible trials, on s = sqrt(n).
      std::optional<double> secant;
      if (previous && !std::isnan(tried[last]) && !std::isnan(tried[previous]) && tried[last] != tried[previous]) {
        const double s1 = std::sqrt(double(last)), s0 = std::sqrt(double(previous));
        secant = s1 - tried[last] * (s1 - s0) / (tried[last] - tried[previous]);
      }
      std::size_t next = 0;
      if (lo && hi) {
        if (*hi - *lo <= 1) break;  // no integer in between: the closest trial it is
        auto inside = [&](std::size_t n) { return n > *lo && n < *hi && !tried.count(n); };
        if (secant && inside(toCells(*secant))) {
          next = toCells(*secant);
        } else {
          const double slo = std::sqrt(double(*lo)), shi = std::sqrt(double(*hi));
          const double falsi = slo - tried[*lo] * (shi - slo) / (tried[*hi] - tried[*lo]);
          next = inside(toCells(falsi)) ? toCells(falsi) : (*lo + *hi) / 2;
        }
        // Bisection of an untried interval always finds a new n; skip ones that failed (NaN) before.
        for (std::size_t k = 0; tried.count(next) && k < *hi - *lo; ++k) next = *lo + 1 + (next - *lo) % (*hi - *lo - 1);
        if (tried.count(next)) break;
      } else if (lo) {  // every feasible trial covers too little: more cells
        // A(P) peaks where the cells become too small to hollow and are removed: past the peak (a trial
        // with more cells covering clearly less) or at the last n that leaves a hollowable cell, no more
        // cells will help.
        std::size_t peak = 0;
        for (const auto& [n, f] : tried)
          if (!std::isnan(f) && (!peak || f > tried[peak])) peak = n;
        bool past_peak = false;
        for (const auto& [n, f] : tried)
          past_peak |= n > peak && !std::isnan(f) && f + aim < 0.9 * (tried[peak] + aim);
        const std::size_t limit = infeasible_from - 1;
        if (*lo >= limit || past_peak)
          throw BaselineOutOfReach(
              "uniform baseline: target A(P) = " + area(target) + " is above what 1.." + std::to_string(max_cells) +
                  " cells reach: the most any of " + std::to_string(result.history.size()) + " trials covered is " +
                  area(tried[peak] + aim) + " (" + std::to_string(peak) + " cells)" +
                  (infeasible_from <= max_cells ? "; from " + std::to_string(infeasible_from) + " cells on none can be hollowed" : ""),
              tried[peak] + aim);
        const double grow = std::sqrt(double(*lo)) * aim / (tried[*lo] + aim);  // A ~ sqrt(n) through 0
        double s = secant && *secant > std::sqrt(double(*lo)) ? *secant : grow;
        s = std::min(s, 2 * std::sqrt(double(*lo)));  // at most 4x the cells per step
        next = std::max(toCells(s), *lo + 1);
        if (next > limit) next = infeasible_from <= max_cells ? (*lo + infeasible_from) / 2 : limit;
        next = std::clamp(next, *lo + 1, limit);
      } else if (hi) {  // every trial covers too much: fewer cells
        if (*hi == 1)
          throw InputError("uniform baseline: target A(P) = " + area(target) + " is below what a single cell covers (" +
                           area(tried[1] + aim) + ")");
        const double shrink = std::sqrt(double(*hi)) * aim / (tried[*hi] + aim);
        double s = secant && *secant < std::sqrt(double(*hi)) ? *secant : shrink;
        s = std::max(s, 0.5 * std::sqrt(double(*hi)));
        next = std::clamp<std::size_t>(std::min(toCells(s), *hi - 1), 1, *hi - 1);
      } else {  // only infeasible trials after the first: cannot happen (the first trial is feasible or threw)
        break;
      }
      met = run(next);
      if (!std::isnan(tried[next])) previous = last, last = next;
    }
    if (!met && explore) {
      // Bracketed but no integer left between: A(P) is noisy in n (one cell more or less moves it by
      // a few percent when cells are few), so an untried n next to the closest trial may still meet
      // the tolerance where the bracket's ends do not.
      std::optional<std::size_t> lo, hi;
      bracket(lo, hi);
      const std::size_t centre = closest;
      for (std::size_t k = 1; lo && hi && k <= 3 && !met && int(tried.size()) < kMaxTrials; ++k)
        for (const std::size_t n : {centre + k, centre - k}) {
          if (n < 1 || n > max_cells || n >= infeasible_from || tried.count(n)) continue;
          if ((met = run(n))) break;
        }
    }
    if (!met) {  // the trial budget ran out on one side of the target: nothing suggests it is reachable
      std::optional<std::size_t> lo, hi;
      bracket(lo, hi);
      const std::string trials = " (" + std::to_string(result.history.size()) + " trials; the closest: " + std::to_string(closest) +
                                 " cells give " + area(tried[closest] + aim) + ")";
      if (!hi)
        throw BaselineOutOfReach("uniform baseline: target A(P) = " + area(target) + " is above what 1.." +
                                     std::to_string(max_cells) + " cells reach" + trials,
                                 tried[closest] + aim);
      if (!lo) throw InputError("uniform baseline: target A(P) = " + area(target) + " is below what 1.." + std::to_string(max_cells) + " cells reach" + trials);
    }
    return closest;
  };

  const std::size_t n0 = std::clamp<std::size_t>(options.initial_cells, 1, max_cells);
  std::size_t n = n0;
  if (search_iterations > 0 && search_iterations < full_iterations) {
    // Short trials find n at a fifth of the cost: after a dozen Lloyd iterations A(P) is within about
    // a percent of where the full run ends, and always above it -- the iterations make the cells
    // rounder, which shortens their boundaries and with them the band (1.26 % on the forearm demo).
    // So they aim at the upper half of the tolerance band, target (1 + tolerance / 2) within
    // tolerance / 2: a full run drifting down by up to the tolerance still lands inside it.
    n = search(n0, search_iterations, target * (1 + 0.5 * tolerance), 0.5 * tolerance, false);
  }
  // Full-length trials from there: the first usually meets the tolerance; if not, the same search
  // goes on with full runs.
  search(n, full_iterations, target, tolerance, true);
  CASTFORGE_ASSERT(best.has_value(), "uniform baseline: no feasible trial");
  result.pattern = std::move(*best);
  result.cells = best_cells;
  result.band_width_mm = options.band_width_mm;
  result.tolerance_met = std::abs(result.pattern.energies.covered_area - target) <= tolerance * target;
  return result;
}

UniformBaselineResult uniformBaselineAnyWidth(PatternOptimizer& optimizer, const std::vector<double>& C,
                                              const std::vector<double>& rho, PatternOptions options,
                                              double target_covered_area_mm2, double tolerance, int search_iterations,
                                              int max_widenings) {
  try {
    return uniformBaseline(optimizer, options, target_covered_area_mm2, tolerance, search_iterations);
  } catch (const BaselineOutOfReach& first) {
    double most = first.most_covered_mm2;
    std::string last = first.what();
    for (int k = 0; k < max_widenings && most > 0; ++k) {
      // A(P) grows about linearly with r at a fixed cell count (the band is ~2 r wide along the
      // boundaries): widen by the shortfall, 5 % over so that the search can bracket the target.
      options.band_width_mm *= 1.05 * target_covered_area_mm2 / most;
      PatternOptimizer wider(optimizer.mesh(), C, rho, options.band_width_mm, options.backend);
      try {
        return uniformBaseline(wider, options, target_covered_area_mm2, tolerance, search_iterations);
      } catch (const BaselineOutOfReach& again) {
        most = again.most_covered_mm2;
        last = again.what();
      }
    }
    throw BaselineOutOfReach(last + " (also with the band widened to r = " + formatNumber(options.band_width_mm) + " mm)", most);
  }
}

}  // namespace castforge::pattern
