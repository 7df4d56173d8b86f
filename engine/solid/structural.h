#pragma once
// @brief Structural enhancement of the thermal-comfort paper (Eq. 8): the cast solid Q is analysed by
// the voxel FEA under the 3-point bending preset, the points of P under over-stressed voxels form the
// risky set R, and the thickness t(x) on P is updated as a harmonic field that rises by delta_t on R
// and stays t_min at the cut ends of the cast, until R is empty or t_max cannot carry the load.
//
//   using namespace castforge::solid;
//   StructuralResult s = enhanceStructure(band);                     // t_min 4, t_max 6, delta_t 0.5 mm
//   s.thickness_mm;       // per band vertex; s.solid.solid is the final Q, s.analysis its FEA
//   UniformThicknessCast u = uniformThicknessAtWeight(band, s.solid.weight_g, {});  // Fig. 7b / Fig. 17
//   CastSolidBuilder builder(band, 6.0);  // or both on one builder: the rim walls are computed once
//   s = enhanceStructure(builder); u = uniformThicknessAtWeight(builder, s.solid.weight_g);
//
// Units: mm, N, MPa, g. Method, choices and limits: docs/structural.md.

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "core/progress.h"
#include "fea/elasticity_solver.h"
#include "fea/load_case.h"
#include "fea/voxel_grid.h"
#include "mesh/triangle_mesh.h"
#include "solid/assembly.h"
#include "solid/cast_solid.h"

namespace castforge::solid {

/// How one solid is analysed: voxelized, loaded by the 3-point bending preset, solved.
struct CastAnalysisOptions {
  fea::Material material;                  ///< PLA (E 3500 MPa, nu 0.36) by default
  fea::ThreePointBending three_point;      ///< 200 N at mid-length on +y, supports at 15 % from the ends
  /// A load case of regions in the solid's coordinates (castforge fea's JSON, docs/fea.md: boxes and
  /// spheres; the design's are the scan's coordinates), analysed instead of the preset; none: the
  /// preset. Its three_point_bending, when it has one, is the preset with its own parameters.
  std::optional<fea::LoadCaseSpec> load_case;
  double voxel_size_mm = 1.0;              ///< FEA voxels (the paper: 1 mm in a 256^3 grid)
  /// Most voxels along an axis; 0 (default): none. The grid is sparse (memory follows the shell's
  /// active voxels), units are checked on the scan (mesh::checkLimbExtent), and the limit that
  /// matters is the solve's memory (fea::checkSolveMemory, before the solve).
  int max_dimension = 0;
  /// Voxels within this distance of a support or load patch are left out of the peak stress and of R:
  /// the contact stress there grows without bound as the voxels get finer (docs/fea.md).
  double contact_zone_mm = 5.0;
  /// The printed cast: the two halves of the split as separate bodies joined only at the pins
  /// (separateHalves, solid/assembly.h); the zone of contact_zone_mm around each pin's bonded patch
  /// is left out of the peak and of R like the rig's patches. None: the one-piece solid.
  std::optional<AssemblySeam> assembly;
  /// Tolerance 1e-6, backend auto; at most 500 iterations (the solver's default is 200): the cast's web
  /// at 2 mm voxels takes 150-200 in one piece and as two halves (reduced-size robustness rows,
  /// 2026-12-23), and a limit is a safety net, not a stopping rule.
  fea::ElasticitySolverOptions solver = make500IterationSolver();
  /// The 3-point preset applied from this many directions about the limb axis, 180 / n degrees apart
  /// from three_point.direction_deg (4: 0, 45, 90 and 135 degrees; 180 degrees on is the same rig
  /// upside down), on one grid and one solver hierarchy; the analysis is their envelope (per voxel
  /// the largest von Mises stress outside that direction's contact zone; the stiffness the smallest).
  /// 1 (default): the preset's own direction. Only with the preset (not with load_case).
  int load_directions = 1;

  static fea::ElasticitySolverOptions make500IterationSolver() {
    fea::ElasticitySolverOptions o;
    o.max_iterations = 500;
    return o;
  }
};

/// Throws InputError "<path>.<field> = <value> ..." for an invalid material, 3-point preset, voxel
/// size, max_dimension, contact zone or load_directions (1 to 12; 1 with a load_case).
void validate(const CastAnalysisOptions& options, std::string_view path);

struct CastAnalysis {
  std::size_t voxels = 0;           ///< active voxels analysed
  std::size_t dropped_voxels = 0;   ///< voxels of loose pieces no support holds and no load touches (removed)
  std::size_t dofs = 0;
  int fea_iterations = 0;
  double final_residual = 0;
  double peak_von_mises_mpa = 0;        ///< max outside the contact zone: the figure R and the reports use
  double peak_von_mises_all_mpa = 0;    ///< max over all voxels (contact patches included)
  double p999_von_mises_mpa = 0;        ///< 99.9th percentile outside the contact zone
  double peak_displacement_mm = 0;
  double stiffness_n_per_mm = 0;        ///< load / peak displacement
  double compliance_nmm = 0;
  fea::HexLevel level;                  ///< the voxels' numbering
  std::vector<double> von_mises_mpa;    ///< #M
  std::vector<Eigen::Vector3d> displacement_mm;  ///< #N
  std::vector<char> contact_zone;       ///< #M: within contact_zone_mm of a patch (or of a pin's joint)
  /// With options.assembly: what separateHalves did, and the largest stress near the pins' bonded
  /// patches (left out of peak_von_mises_mpa: like a contact patch's, it grows as the voxels shrink).
  bool assembly = false;
  std::size_t gap_voxels = 0, joint_voxels = 0, pins_joined = 0, pins_missed = 0;
  double joint_peak_von_mises_mpa = 0;
  std::string backend;                  ///< of the solve: "native" or "vulkan"
  double voxelize_ms = 0, solve_ms = 0;
  /// Each direction of CastAnalysisOptions::load_directions (one entry for a single one): the rig's
  /// angle about the limb axis and its own figures. The fields above are their envelope: von_mises_mpa
  /// and the peaks the largest, stiffness the smallest, fea_iterations the sum; displacement_mm and
  /// compliance are the first direction's.
  struct Direction {
    double angle_deg = 0;
    Eigen::Vector3d load_direction = Eigen::Vector3d::UnitY();  ///< unit, the loaded side (the load pushes along -it)
    double peak_von_mises_mpa = 0;  ///< outside its contact zone
    double stiffness_n_per_mm = 0;
    int fea_iterations = 0;
    /// Where the rig touches (the patches' face centroids, mm; the preset only): the load and the two
    /// supports, for the viewer's arrows.
    Eigen::Vector3d load_centroid_mm = Eigen::Vector3d::Zero();
    Eigen::Vector3d support_centroids_mm[2] = {Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()};
  };
  std::vector<Direction> directions;
};

/// Voxelizes the closed solid, applies the 3-point preset, drops loose unloaded pieces, solves. Throws
/// InputError when the solid is not closed or a loaded / held part is not held against rigid motion,
/// fea::NonConvergence when the solver fails.
CastAnalysis analyzeCast(const mesh::TriangleMesh& solid, const CastAnalysisOptions& options = {});
/// The same on voxels already made (e.g. CastSolidResult::analysis_grid, sampled from Q's level set at
/// options.voxel_size_mm); voxelize_ms is then the load case and the support check only.
CastAnalysis analyzeCast(fea::VoxelGrid grid, const CastAnalysisOptions& options = {});

/// How the risky set R raises the thickness between iterations.
enum class ThicknessUpdate {
  /// Paper 1, Eq. 8: the harmonic field with t + delta_t on R (accumulated), t_min on the cut ends.
  Harmonic,
  /// The consistently-fitting paper, Eq. 4: t += delta_t * max over u in R of
  /// exp(-|x - x_u|^2 / (2 sigma^2)) (a Gaussian spread of each risky point's rise, cut at 3 sigma),
  /// clamped to t_max: thickness rises where the stress exceeded the criterion and its surroundings.
  Gaussian,
};

struct StructuralOptions {
  double t_min_mm = 4.0;        ///< starting and smallest thickness (the paper: 4 mm)
  double t_max_mm = 6.0;        ///< largest thickness (the paper: 6 mm)
  double delta_t_mm = 0.5;      ///< rise per iteration on R (the paper: 0.5 mm)
  double yield_stress_mpa = 25; ///< PLA (fea::Material::yield_stress_mpa; the design takes it from its material)
  double safety_factor = 2;     ///< sigma_bar = yield_stress / safety_factor unless sigma_bar_mpa is set
  std::optional<double> sigma_bar_mpa;  ///< the stress criterion, MPa (overrides yield / safety)
  /// R is the band vertices within this distance of the closest points of the over-stressed voxels,
  /// mm (0: those closest points alone). A harmonic field pinned at isolated points is a spike one
  /// edge wide (a point has no capacity in 2D), far below the voxel size, so a thickening that the
  /// FEA can see needs R to be a patch; 5 mm is half the width of the rig's contact patches.
  double risk_radius_mm = 5.0;
  int max_iterations = 10;      ///< FEA runs at most (each: build Q, voxelize, solve)
  ThicknessUpdate update = ThicknessUpdate::Harmonic;
  double gaussian_sigma_mm = 5.0;  ///< ThicknessUpdate::Gaussian: the kernel's width sigma, mm
  /// Verify the returned solid (verifyCastSolid, with the self-intersection test when
  /// solid.check_self_intersections); false leaves that to the caller (castforge design runs it
  /// beside the uniform-thickness comparison). The solids in between are never inspected.
  bool verify_final_solid = true;
  /// Per band vertex, the least thickness the cast's fixings need (solid::fixingThickness: bosses
  /// where a pin crosses a tilted wall), mm, 0 where none; empty: none. The loop's t is never below
  /// it, and may exceed t_max there (the builder must reach it).
  std::vector<double> fixing_thickness_mm;
  CastSolidOptions solid;       ///< level-set resolution 0.5 mm, clearance, density, ...
  CastAnalysisOptions analysis;
  Progress progress;            ///< stage "structural enhancement", fraction = iteration / max_iterations

  double sigmaBar() const { return sigma_bar_mpa ? *sigma_bar_mpa : yield_stress_mpa / safety_factor; }
};

/// Throws InputError "<path>.<field> = <value> ..." for a non-positive thickness, step, yield, safety
/// factor, sigma_bar or Gaussian width, t_min above t_max, max_iterations below 1 or a negative risk radius, and
/// what validate(solid) / validate(analysis) throw (as <path>.solid.* / <path>.analysis.*).
void validate(const StructuralOptions& options, std::string_view path);

struct StructuralIteration {
  int iteration = 0;             ///< 1, 2, ...
  double t_min_mm = 0, t_max_mm = 0, t_mean_mm = 0;  ///< of the thickness analysed in this iteration
  double weight_g = 0, volume_mm3 = 0;
  double peak_von_mises_mpa = 0;   ///< outside the contact zone
  double stiffness_n_per_mm = 0;
  std::size_t risky_voxels = 0;    ///< voxels above sigma_bar outside the contact zone
  std::size_t risky_vertices = 0;  ///< |R|: band vertices within risk_radius_mm of their closest band vertices
  std::size_t risky_at_t_max = 0;  ///< of those, vertices already at t_max (cannot rise)
  int fea_iterations = 0;
  double solid_ms = 0, fea_ms = 0, harmonic_ms = 0;
};

struct StructuralResult {
  std::vector<double> thickness_mm;  ///< #V of the band: the thickness of the returned solid
  CastSolidResult solid;             ///< Q of the last iteration
  CastAnalysis analysis;             ///< its FEA (the assembly when analysis.assembly is set)
  /// With analysis.assembly: the last Q analysed as one piece, for comparison (one more solve).
  std::optional<CastAnalysis> one_piece;
  std::vector<double> surface_von_mises_mpa;  ///< #V of the band: max von Mises of the voxels whose closest band vertex it is (0 where none)
  std::vector<StructuralIteration> history;
  /// #V of the band: 1 where the vertex was in R in some iteration (the thickness rose from there).
  std::vector<uint8_t> ever_risky;
  double sigma_bar_mpa = 0;
  bool risky_set_empty = false;      ///< true: every voxel outside the contact zone is below sigma_bar
  /// "risky set empty", "t_max reached: ... still above sigma_bar", or "max_iterations reached".
  std::string stop_reason;
};

/// Runs the loop from t = t_min. Throws InputError naming the field for invalid options (t_min > t_max,
/// non-positive delta_t, sigma_bar or safety factor, ...) and what buildCastSolid / analyzeCast throw.
/// Ending at t_max with stress above sigma_bar is a result (risky_set_empty = false, stop_reason says
/// so), not an error: the caller reports it.
StructuralResult enhanceStructure(const mesh::TriangleMesh& band, const StructuralOptions& options = {});
/// The same with a builder of Q over the band (its rim walls reused by every iteration and by a later
/// uniformThicknessAtWeight on the same builder). The FEA voxels come from each Q's level set.
StructuralResult enhanceStructure(CastSolidBuilder& builder, const StructuralOptions& options = {});

/// Eq. 8: the harmonic field (cotangent Laplacian of the band, Neumann at the hole rims) with t =
/// `values` at the vertices where `constrained` is non-zero, clamped to [lo, hi]. Vertices of a part of
/// the band without a constraint get `lo`. #V inputs and output.
std::vector<double> harmonicThickness(const mesh::TriangleMesh& band, const std::vector<double>& values,
                                      const std::vector<uint8_t>& constrained, double lo, double hi);

/// The band vertices on the cut ends of the cast (the boundary of the scan region, dM in Eq. 8), as
/// opposed to the hole rims: boundary vertices whose "distance" property (cutBandSurface: geodesic
/// distance to the cell boundary, 0 on the mesh boundary) is below 1e-6 of its largest value; without
/// that property, boundary vertices within 1 mm of either end along the band's limb axis (mesh::limbAxis).
std::vector<uint8_t> castEndVertices(const mesh::TriangleMesh& band);

/// The comparison of Fig. 7b / Fig. 17: a cast of uniform thickness with the same weight.
struct UniformThicknessCast {
  double thickness_mm = 0;
  CastSolidResult solid;
  CastAnalysis analysis;
  int solid_builds = 0;            ///< builds the weight search needed
  double weight_error = 0;         ///< (weight - target) / target
};
/// Searches the uniform thickness whose solid weighs `target_weight_g` (from `initial_thickness_mm`,
/// 0 = (t_min + t_max) / 2: a proportional step, then secant steps, until within 0.5 % or 5 builds),
/// then analyses it like the loop does. The search skips the self-intersection test of its solids.
UniformThicknessCast uniformThicknessAtWeight(const mesh::TriangleMesh& band, double target_weight_g,
                                              const StructuralOptions& options = {}, double initial_thickness_mm = 0);
UniformThicknessCast uniformThicknessAtWeight(CastSolidBuilder& builder, double target_weight_g,
                                              const StructuralOptions& options = {}, double initial_thickness_mm = 0);

/// The other comparison (the consistently-fitting paper's Eq. 4: the lightest cast under the stress
/// bound): the uniform thickness whose peak stress (outside the contact zone) is at most
/// `target_peak_mpa`, to within 2 % or 0.05 mm of thickness, searched in [t_min, t_max] by secant steps
/// on log(peak) against log(t) (a shell's bending stress goes as 1 / t^2), bracketed, at most 7 FEA
/// runs. `peak_at_t_min` (> 0) is the peak already known at t_min (the loop's first iteration), which
/// saves a run. At t_max with a peak still above the target, that is returned (analysis says so).
UniformThicknessCast uniformThicknessAtPeak(CastSolidBuilder& builder, double target_peak_mpa,
                                            const StructuralOptions& options = {}, double peak_at_t_min = 0);

}  // namespace castforge::solid
