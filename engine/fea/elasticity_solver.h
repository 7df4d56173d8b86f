#pragma once
// @brief Linear elasticity on a voxel grid: multigrid-preconditioned conjugate gradients on the
// matrix-free stiffness of 8-node hexahedra, then strain, stress and von Mises stress per voxel.
// Units: mm, N, MPa (N/mm^2). See docs/fea-solver.md.
//
//   fea::ElasticitySolver solver(grid, fea::Material{});        // PLA by default
//   fea::LoadCase load;                                         // per node of solver.level()
//   load.fixed_mask.assign(solver.level().nodeCount(), 0);
//   load.nodal_force_n.assign(solver.level().nodeCount(), Eigen::Vector3d::Zero());
//   ... set fixed nodes (bits 0/1/2 = x/y/z) and forces (N) ...
//   fea::ElasticityResult r = solver.solve(load);               // throws NonConvergence on failure
//   double peak = r.peak_displacement_mm, s = r.von_mises_mpa[e];
//
// The solver is stateful: the multigrid hierarchy (levels, transfers) is built by the constructor
// and kept; the operators that depend on the constraints (Galerkin coarse matrices, smoother
// bounds, coarsest factorization) are rebuilt only when a solve's fixed_mask differs from the last
// one, so further load cases with the same supports cost only the iterations.
//
// The system is A u = M f with A = M K M + (I - M) (elasticity_operator.h): fixed DOFs are held at 0
// and forces on them are ignored (they are reactions). Convergence: ||M f - A u|| / ||M f|| <=
// tolerance, with the true residual recomputed in double at the end.
//
// Backends (ElasticitySolverOptions::backend): native (TBB), or Vulkan (device_multigrid.h: the same
// cycle and PCG vectors on the device in fp32; q = A p, u and the residual checks in double on the
// host), the same semantics on both; ElasticityResult::backend says which ran.

#include <Eigen/Core>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "core/error.h"
#include "core/progress.h"
#include "fea/hex_element.h"
#include "fea/multigrid.h"
#include "fea/voxel_grid.h"
#include "gpu/backend.h"

namespace castforge::fea {

struct ElasticitySolverOptions {
  double tolerance = 1e-6;      ///< relative residual ||M f - A u|| / ||M f||
  int max_iterations = 200;     ///< conjugate-gradient iterations (one V-cycle each)
  MultigridOptions multigrid;   ///< levels (0 = auto), smoother, coarsest size, ...
  /// true: a solve that does not converge throws NonConvergence; false: it returns the last iterate
  /// with converged = false (for diagnostics and benchmarks only).
  bool throw_if_not_converged = true;
  /// Where the iterations run. Auto (default): Vulkan on a real GPU, native where the only Vulkan
  /// device is a CPU driver such as lavapipe (~20x slower there) or there is none; CASTFORGE_BACKEND
  /// decides first (gpu/backend.h). Gpu: the multigrid cycle and the conjugate-gradient vectors on the
  /// device in fp32; q = A p, u and the true residual in double on the host (docs/fea-solver.md,
  /// "Vulkan backend"); the constructor throws Error when there is no Vulkan device. Cpu: native (TBB).
  gpu::Backend backend = gpu::Backend::Auto;
  /// Per voxel of the grid (its order), the body it belongs to (0, 1, ...); empty: one body. For a
  /// model of bodies joined only at small patches (the two halves of a cast joined at pins,
  /// solid/assembly.h): the geometric multigrid's coarse cells span the gap between the bodies and
  /// glue them, so its cycle cannot represent their motions against each other, and the iterations
  /// stall (a 250 mm tube split in two and joined at 6 pins: 2e-5 after 200 iterations). The
  /// preconditioner then adds the coarse correction Z E^-1 Z^T r (additive two-level: Z = the affine
  /// motions of 8-voxel blocks of each body, zero on fixed DOFs, E = Z^T A Z): 42 iterations there,
  /// on both backends (docs/fea-solver.md "Bodies").
  std::vector<uint32_t> element_body;
  Progress progress;            ///< stages "fea multigrid hierarchy", "fea multigrid operators", "fea solve"
};

struct ElasticityTimings {
  /// Operators built during this solve (0 when reused), plus the constructor's hierarchy on the first solve.
  double setup_ms = 0;
  double solve_ms = 0;       ///< the conjugate gradients
  double ms_per_vcycle = 0;  ///< mean over this solve's V-cycles
  double stress_ms = 0;      ///< strain, stress, von Mises, compliance
  /// Vulkan backend: GPU timestamps summed over this solve's submits (0 on the native backend or
  /// where the queue has no timestamps), and the submits' count.
  double gpu_ms = 0;
  std::size_t gpu_submits = 0;
};

struct ElasticityResult {
  std::vector<Eigen::Vector3d> displacement_mm;  ///< #N, per node of the solver's level
  std::vector<Vector6d> stress_mpa;              ///< #M, at the element centre, Voigt (xx, yy, zz, xy, yz, xz)
  std::vector<double> von_mises_mpa;             ///< #M
  double compliance_nmm = 0;                     ///< f . u (N mm)
  double peak_displacement_mm = 0;               ///< max over nodes of |u|
  uint32_t peak_node = kNone;                    ///< the node of the peak (kNone when u = 0)
  int iterations = 0;                            ///< conjugate-gradient iterations
  /// Relative residual before the first iteration (1) and after each iteration.
  std::vector<double> residual_history;
  double final_residual = 0;                     ///< true relative residual of the returned u
  bool converged = false;
  ElasticityTimings timings;
  std::size_t dofs = 0;                          ///< 3 #N
  std::vector<std::size_t> level_dofs;           ///< DOFs per multigrid level, finest first
  int levels = 0;
  std::string backend;                           ///< "native" or "vulkan": where the iterations ran
};

/// The conjugate gradients did not reach the tolerance (or broke down); what() shows the residual history.
class NonConvergence : public Error {
 public:
  NonConvergence(const std::string& message, std::vector<double> residual_history)
      : Error(message), residual_history(std::move(residual_history)) {}
  std::vector<double> residual_history;
};

class ElasticitySolver {
 public:
  /// Numbers the grid (buildHexLevel: throws InputError for an invalid grid), checks the material and
  /// options (InputError) and builds the multigrid hierarchy.
  ElasticitySolver(const VoxelGrid& grid, const Material& material = {}, const ElasticitySolverOptions& options = {});
  ~ElasticitySolver();
  ElasticitySolver(const ElasticitySolver&) = delete;
  ElasticitySolver& operator=(const ElasticitySolver&) = delete;

  /// The element and node numbering that LoadCase and the result refer to.
  const HexLevel& level() const;
  const Material& material() const { return material_; }
  const ElasticitySolverOptions& options() const { return options_; }
  const Multigrid& multigrid() const { return *multigrid_; }
  /// The resolved backend (Gpu or Cpu) the solves run on.
  gpu::Backend backend() const { return backend_; }

  /// Solves for one load case. Throws InputError when sizes do not match the level, a force is not
  /// finite, a fixed_mask has bits beyond 0-2, or no DOF is fixed (the problem is singular); throws
  /// NonConvergence when the iterations do not reach the tolerance (unless throw_if_not_converged is false).
  ElasticityResult solve(const LoadCase& load);

  class BodyModes;  ///< the bodies' rigid motions of options.element_body (elasticity_solver.cpp)

 private:
  Material material_;
  ElasticitySolverOptions options_;
  std::unique_ptr<Multigrid> multigrid_;
  struct Work {  // conjugate-gradient vectors, 3 #N each
    std::vector<double> b, u, r, z, p, q;
    std::vector<float> rf, zf;
  } work_;
  double hierarchy_ms_ = 0;  ///< the constructor's, reported by the first solve
  bool first_solve_ = true;
  gpu::Backend backend_ = gpu::Backend::Cpu;
  struct Device;                    ///< Vulkan backend: the device multigrid and vectors (elasticity_solver.cpp)
  std::unique_ptr<Device> device_;
  std::unique_ptr<BodyModes> body_modes_;  ///< options.element_body: built for the last solve's constraints
};

/// One-call form: builds a solver for `grid` and solves `load`.
ElasticityResult solveElasticity(const VoxelGrid& grid, const Material& material, const LoadCase& load,
                                 const ElasticitySolverOptions& options = {});

/// Strain at element centres -> stress (MPa), von Mises, compliance f . u and peak |u|, into `result`
/// (whose displacement_mm is set). `force` = the load's nodal forces.
void computeStress(const HexLevel& level, const Material& material, const std::vector<Eigen::Vector3d>& force,
                   ElasticityResult& result);

/// Memory per active voxel of a solve (the hierarchy's levels and Galerkin blocks, the PCG vectors,
/// the stress): peak RSS of castforge fea --three-point on 2 cores, 2026-12-23, grew by 1.24 KB per
/// voxel on a solid rod (178k -> 811k voxels: 0.39 -> 1.18 GB) and 1.50 KB on the 3 mm forearm
/// shell (164k -> 763k: 0.46 -> 1.35 GB), from about 0.2 GB. The larger figure is used.
inline constexpr double kSolveBytesPerElement = 1536;
/// The memory a solve of `elements` active voxels needs, bytes: 0.2 GB + kSolveBytesPerElement each.
double solveMemoryBytes(double elements);
/// Refuses (InputError: "<what>: the FEA of N voxels at h mm needs about X GB, over the Y GB ...")
/// a solve whose estimate exceeds `available_bytes` (default: 90 % of physical memory) before any
/// of its work: the limit of the FEA's size, where a fixed number of voxels per axis was before.
void checkSolveMemory(std::size_t elements, double voxel_size_mm, const std::string& what, double available_bytes = 0);

}  // namespace castforge::fea
