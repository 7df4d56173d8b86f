#pragma once
// @brief The thermal-comfort paper's comparison pattern, the "uniformly-sparse cast": the classic
// geodesic CVT (lambda = 0 in Eq. 7) whose covered area A(P) equals that of the optimized pattern, so
// both casts expose the same skin area ("Thermal Verification"). The number of initial cells n is
// searched until A(P) is within a relative tolerance of the target.
//
//   castforge::pattern::PatternOptions options;  // r, seed, iterations as for the optimized pattern
//   auto optimized = castforge::pattern::optimizePattern(region, C, rho, options);
//   auto uniform = castforge::pattern::uniformBaseline(region, C, rho, options, optimized.energies.covered_area);
//   // uniform.pattern.energies.covered_area within 1 % of the target when uniform.tolerance_met
//
// A(P) is PatternEnergies::covered_area (the per-triangle band of Eq. 3, mm^2), the figure the
// optimization itself reports. It grows roughly like sqrt(n) (the band's length grows like the total
// cell perimeter), so the search runs the secant method on sqrt(n), then bracketing and bisection on
// integer n. Every trial is an optimizePattern run with the same seed: first short ones
// (search_iterations Lloyd iterations: A(P) is within about a percent of its final value by then,
// and above it) aimed at the upper half of the tolerance band, then full-length ones from the n they
// found (usually one); only a full-length trial is returned.

#include <cstddef>
#include <string>
#include <vector>

#include "core/error.h"
#include "mesh/triangle_mesh.h"
#include "pattern/hollowed_voronoi.h"

namespace castforge::pattern {

struct UniformBaselineTrial {
  std::size_t cells = 0;          ///< initial cells n of the trial
  double covered_area_mm2 = 0;    ///< its A(P), mm^2; NaN when n cells left no hollowable cell
  int max_iterations = 0;         ///< Lloyd iterations it ran at most (short search trial or full length)
};

struct UniformBaselineResult {
  PatternResult pattern;                     ///< the trial returned: lambda = 0, options.initial_cells = cells
  double band_width_mm = 0;                  ///< the r it used (wider than asked when uniformBaselineAnyWidth widened it)
  std::size_t cells = 0;                     ///< its initial cells n
  double target_covered_area_mm2 = 0;        ///< what was asked, mm^2
  std::vector<UniformBaselineTrial> history; ///< every trial, in the order run
  /// |A(P) - target| <= tolerance x target. False: no integer n met it (or the trial budget ran out);
  /// `pattern` is then the trial closest to the target.
  bool tolerance_met = false;
  double relativeError() const {
    return target_covered_area_mm2 > 0 ? (pattern.energies.covered_area - target_covered_area_mm2) / target_covered_area_mm2 : 0;
  }
};

/// The target is above what any cell count reaches at the band width tried (a finely resolved scan
/// whose optimized pattern covers more than every uniform CVT of that r): `most_covered_mm2` is the
/// largest A(P) a trial reached.
class BaselineOutOfReach : public InputError {
 public:
  BaselineOutOfReach(const std::string& message, double most_covered_mm2)
      : InputError(message), most_covered_mm2(most_covered_mm2) {}
  double most_covered_mm2;
};

/// Searches the initial cell count n in 1..F/4, starting from options.initial_cells (clamped to that
/// range), with options.lambda set to 0; the other options (r, seed, iterations, backend, progress)
/// are used as given. At most 24 trials per phase.
/// @param C, rho                  #V per-vertex sensitivity and density, as for optimizePattern
/// @param target_covered_area_mm2 A(P) to reach, mm^2
/// @param tolerance               relative, > 0
/// @param search_iterations       Lloyd iterations of the short search trials, >= 0; 0 or at least
///                                options.max_iterations: full-length trials only
/// Throws InputError for a non-positive target or tolerance, a target not below A(M), or one outside
/// what 1..F/4 cells reach (A(P) of one cell is above it, or that of the most cells that still leave
/// hollowable cells is below it), and whatever optimizePattern throws for its inputs.
UniformBaselineResult uniformBaseline(const mesh::TriangleMesh& mesh, const std::vector<double>& C, const std::vector<double>& rho,
                                      PatternOptions options, double target_covered_area_mm2, double tolerance = 0.01,
                                      int search_iterations = 12);
/// The same on a prepared optimizer (its mesh, C, rho, r and backend; options.band_width_mm and
/// options.backend must match it): every trial reuses its preparation.
UniformBaselineResult uniformBaseline(PatternOptimizer& optimizer, PatternOptions options, double target_covered_area_mm2,
                                      double tolerance = 0.01, int search_iterations = 12);

/// uniformBaseline on `optimizer` (prepared for options.band_width_mm), and, when the target is out of
/// reach there (BaselineOutOfReach), again with the band widened by the shortfall (r x 1.05 target /
/// most covered, each width with its own preparation) up to `max_widenings` times, so that the
/// comparison at equal covered area exists on every input; `band_width_mm` of the result says which r
/// it took. A cell band of half-width r and its uniform twin of half-width r' then expose the same
/// skin area; the optimized pattern keeps its r.
UniformBaselineResult uniformBaselineAnyWidth(PatternOptimizer& optimizer, const std::vector<double>& C,
                                              const std::vector<double>& rho, PatternOptions options,
                                              double target_covered_area_mm2, double tolerance = 0.01,
                                              int search_iterations = 12, int max_widenings = 3);

}  // namespace castforge::pattern
