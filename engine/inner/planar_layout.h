#pragma once
// @brief The inner layer's planar rest state (the consistently-fitting paper's section 5.3, Eq. 9):
// the 2D linkage whose triangles have their lengths in L3D(S) and whose every opening is more
// closed than on both the swollen and the normal limb, so that the sheet is in tension in both.
//
//   PlanarLayout flat = planarLayout(linkage, on_s.rest_lengths, bound_mm2, {});
//   flat.joints;            // mm, the sheet as cut or printed
//
// minimize sum_edges (|u_i - u_j| - l_ij)^2 subject to, for every opening H,
//   A_flat(H) <= (A(H) - r A_max(H)) / (1 - r) with A(H) = min(A(H on S), A(H on S_n))
// (i.e. the expansion ratio (A - A_flat) / (A_max - A_flat) >= r on both; r = min_expansion_ratio),
// and at every joint the two gaps between its two triangles >= the minimal angle (inside an opening
// these are its angles; at the boundary they keep the triangles from folding over each other).
// Solved by an augmented Lagrangian (PHR, multipliers and penalty updated between L-BFGS solves) from
// the lattice's planar positions: the constraints are smooth inequalities on a smooth objective, so
// the method needs only gradients (no Hessians, no extra dependency such as Ipopt) and starts from
// the infeasible fully open lattice. Each edge is also an equality constraint (|u_i - u_j| - l) / l = 0
// with its own multiplier: a soft objective alone leaves the triangles ~0.2 % stretched where the
// tension constraints bind, the multipliers bring them within rigid_tolerance. Where it cannot meet them, the minimal angle is lowered (by 5
// degrees, down to min_angle_floor_deg), as CF does; the layout counts as feasible when the
// constraints hold within feasibility_tolerance and no edge is off by more than rigid_tolerance. The result is checked for overlaps with an exact
// segment intersection test (CGAL's exact predicates) over all triangle edges.

#include <Eigen/Core>
#include <string>
#include <string_view>
#include <vector>

#include "inner/linkage.h"

namespace castforge::inner {

struct PlanarLayoutOptions {
  double min_expansion_ratio = 0.05;   ///< r: the tension margin on the limb, in (0, 0.5)
  double min_angle_deg = 20;           ///< openings' least angle in the flat sheet
  double min_angle_floor_deg = 2;      ///< lowered down to this where infeasible
  int outer_iterations = 40;           ///< multiplier updates per minimal angle
  int inner_iterations = 400;          ///< L-BFGS iterations per update
  double feasibility_tolerance = 1e-5; ///< areas / A_max and angles (rad)
  /// Feasible also means rigid: no triangle edge off its rest length by more than this (relative).
  double rigid_tolerance = 5e-4;
};
void validate(const PlanarLayoutOptions& options, std::string_view path);

struct PlanarLayout {
  std::vector<Eigen::Vector2d> joints;   ///< mm
  std::vector<double> opening_areas;     ///< A_flat per opening, mm^2
  double edge_error_max = 0;             ///< relative, against the rest lengths
  double max_violation = 0;              ///< of the constraints at the end (normalized)
  double min_angle_deg_used = 0;
  int angle_reductions = 0;
  bool feasible = false;
  std::size_t overlaps = 0;              ///< pairs of triangle edges crossing (exact test)
  int iterations = 0;                    ///< L-BFGS iterations in all
  double ms = 0;
  std::string method = "augmented Lagrangian (PHR) with L-BFGS";
};

/// `area_bound`: per opening, min(A on S, A on S_n); `max_area`: per opening, A_max. Throws InputError
/// for invalid options or mismatched sizes.
PlanarLayout planarLayout(const Linkage& linkage, const std::vector<double>& rest_lengths, const std::vector<double>& area_bound,
                          const std::vector<double>& max_area, const PlanarLayoutOptions& options = {});

/// Pairs of triangle edges of a planar linkage that cross or touch other than at a shared joint
/// (CGAL exact predicates; a uniform grid of the edges).
std::size_t countOverlaps(const Linkage& linkage, const std::vector<Eigen::Vector2d>& joints);

}  // namespace castforge::inner
