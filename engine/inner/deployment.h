#pragma once
// @brief The linkage's deployed states on the limb (the consistently-fitting paper's section 5.2):
// on the swollen surface S by Eq. 5, w1 E_expand + w2 E_equi + w3 E_design + w4 E_boundary with
// (2, 100, 100, 100), and on the normal surface S_n by Eq. 7, lambda1 E_design + lambda2 E_edge
// with (1, 1), starting from L3D(S) projected onto S_n. Both on the projective solver.
//
//   Deployment on_s = deployOnSwollen(linkage, swollen, ends, {});
//   Deployment on_n = deployOnNormal(linkage, on_s, normal, {});
//
// E_expand: at every joint between two triangles the two pairs of edges that are straight when the
// linkage is fully expanded are projected onto their lines (a small weight: the openings stay partly
// open, with room to expand); E_equi: each triangle onto the nearest equilateral triangle of any size;
// E_design: each joint onto its closest point on the surface; E_boundary: the joints on the end
// loops onto the loops (the cast's ends, where the inner layer is held with the outer one); E_edge:
// each triangle edge at its length in L3D(S). The triangles must stay rigid between the states:
// where the (1, 1) solve leaves an edge more than `rigid_tolerance` off its L3D(S) length, a rigid
// solve follows: E_design subject to the edge lengths, by an augmented Lagrangian.

#include <Eigen/Core>
#include <array>
#include <string_view>
#include <vector>

#include "inner/linkage.h"
#include "inner/projective_solver.h"
#include "mesh/triangle_mesh.h"

namespace castforge::inner {

struct SwollenDeploymentOptions {
  double expand_weight = 2, equi_weight = 100, design_weight = 100, boundary_weight = 100;  ///< CF Eq. 5
  ProjectiveSolverOptions solver;
};
struct NormalDeploymentOptions {
  double design_weight = 1, edge_weight = 1;  ///< CF Eq. 7
  /// E_boundary on S_n too (0: CF Eq. 7 as published; the auxetic sheet contracts along the limb as
  /// well as around it, so held ends and rigid triangles conflict and the ends slide ~2 mm instead).
  double boundary_weight = 0;
  double rigid_tolerance = 5e-4;              ///< relative edge-length change allowed against L3D(S)
  /// Past the tolerance after the (1, 1) solve, the rigid solve: E_design (+ E_boundary) subject to
  /// every edge at its L3D(S) length, by an augmented Lagrangian from this penalty (per unit relative
  /// edge change squared), at most rigid_outer_iterations multiplier updates of 200 L-BFGS iterations.
  double rigid_penalty = 100;
  int rigid_outer_iterations = 30;
  ProjectiveSolverOptions solver;
};
void validate(const SwollenDeploymentOptions& options, std::string_view path);
void validate(const NormalDeploymentOptions& options, std::string_view path);

/// The end loops as 3D segments (the cut's boundary edges of kind End0 and End1).
using EndLoops = std::array<std::vector<std::array<Eigen::Vector3d, 2>>, 2>;
EndLoops endLoops(const SeamCut& cut);

struct Deployment {
  std::vector<Eigen::Vector3d> joints;  ///< mm
  std::vector<double> rest_lengths;     ///< per triangle edge (3 t + k: joint k -> k+1), mm: of L3D(S)
  std::vector<ProjectiveSolveReport> solves;
  double distance_mean_mm = 0, distance_max_mm = 0;  ///< joints to the surface
  double edge_error_max = 0;            ///< largest relative edge-length change against rest_lengths
  double end_distance_max_mm = 0;       ///< end joints to their loop
  double edge_error_after_solve = 0;    ///< S_n: after the (1, 1) solve, before the rigid solve
  int rigid_iterations = 0;             ///< S_n: L-BFGS iterations of the rigid solve (0: none ran)
  double rigid_penalty = 0;             ///< the rigid solve's final penalty (0: none ran)
};

Deployment deployOnSwollen(const Linkage& linkage, const mesh::TriangleMesh& swollen, const EndLoops& ends,
                           const SwollenDeploymentOptions& options = {});
Deployment deployOnNormal(const Linkage& linkage, const Deployment& swollen, const mesh::TriangleMesh& normal, const EndLoops& ends,
                          const NormalDeploymentOptions& options = {});

/// Vector area of each opening's (skew) hexagon, mm^2.
std::vector<double> openingAreas(const Linkage& linkage, const std::vector<Eigen::Vector3d>& joints);
/// The largest area each opening can reach with its six sides at their rest lengths: the cyclic
/// hexagon's, mm^2 (A_max of CF Fig. 7).
std::vector<double> maxOpeningAreas(const Linkage& linkage, const std::vector<double>& rest_lengths);

}  // namespace castforge::inner
