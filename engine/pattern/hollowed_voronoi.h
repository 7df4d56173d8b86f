#pragma once
// @brief The Hollowed Voronoi Tessellation (HVT) of the thermal-comfort paper and its modified Lloyd
// optimization (Eqs. 3-7): cells of triangles around generators, the band P of points closer than r
// to a cell boundary (the cast's material), and the energies E_T (covered sensitivity), E_P (CVT)
// and E = E_P + lambda E_T.
//
//   castforge::pattern::PatternOptions options;      // n = 1000, r = 1.5 mm, lambda = 75
//   auto result = castforge::pattern::optimizePattern(region, C, rho, options);
//   // result.tessellation.face_cell[f], result.tessellation.face_band[f], result.energies.E
//
// Lengths are mm, integrals mm^2. The band is evaluated per triangle: a triangle is in P when a cell
// boundary (an edge between triangles of different cells, or an edge of the surface's own boundary,
// so the cut ends get a continuous rim) passes within r of its centroid, measured as the Euclidean
// distance to that edge segment (at r = 1.5 mm on a limb the geodesic and Euclidean distances differ
// by far less than a triangle). This local definition is what lets the reassignment step evaluate
// the exact change of E_T of a move.

#include <cstdint>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "core/progress.h"
#include "gpu/backend.h"
#include "mesh/triangle_mesh.h"
#include "pattern/geodesic_voronoi.h"

namespace castforge::pattern {

struct PatternOptions {
  std::size_t initial_cells = 1000;   ///< n: generators at the start (random, area-uniform, from the seed)
  double band_width_mm = 1.5;         ///< r (Eq. 3)
  double lambda = 75;                 ///< contrast coefficient of Eq. 7; 0 = the classic uniform CVT
  uint64_t seed = 0;
  /// Best-candidate sampling of the initial generators: each is the farthest from those already
  /// placed among this many random candidates (1 = plain area-uniform random).
  int initial_candidates = 8;
  int max_iterations = 60;            ///< cap on Lloyd iterations (retried ones included)
  /// A Lloyd step that raised E is retried from the previous state with half the generator moves,
  /// at most this many times in a row; then the lowest-E state is the result.
  int max_backtracks = 2;
  /// Converged when no generator moves more than this in an iteration (step 5), mm.
  double move_tolerance_mm = 0.05;
  /// Also converged when the lowest E of the last `stagnation_iterations` iterations is not lower
  /// than the lowest before them by more than energy_tolerance (relative); 0 = off.
  int stagnation_iterations = 5;
  double energy_tolerance = 1e-4;
  /// Energy-driven reassignment passes per iteration (step 2); each pass visits every cell-boundary
  /// triangle once and applies only moves that lower E.
  int reassignment_passes = 3;
  /// Also move groups of triangles (a cell dissolving into its neighbours, a boundary shifting by a
  /// triangle row) when that lowers E; single-triangle moves alone stall (docs/pattern.md).
  bool group_moves = true;
  int min_owned_neighbors = 2;
  gpu::Backend backend = gpu::Backend::Auto;
  Progress progress;
};

/// Throws InputError "<path>.<field> = <value> ..." for initial_cells < 1, a non-positive r, a negative
/// lambda, max_iterations < 1 and other out-of-range fields. The mesh-dependent limit (4 triangles
/// per cell) is checked by the run.
void validate(const PatternOptions& options, std::string_view path);

/// The field names a caller spells the cell count and r with (the job file says "cells" and "r_mm").
struct PatternFieldNames {
  std::string_view cells = "initial_cells";
  std::string_view band_width = "band_width_mm";
};
/// The options' fit to one surface, checked before any work (the run's time and memory grow with
/// the band r covers): n <= #F / 4 (four triangles per cell) and 2 r below the typical cell size
/// sqrt(A / n), since a band of half-width r fills a smaller cell and leaves no hole. InputError
/// names "<path>.<field> = <value>" and the limit.
void validateFit(const PatternOptions& options, const mesh::TriangleMesh& surface, std::string_view path,
                 const PatternFieldNames& names = {});

/// A tessellation: cells as sets of triangles.
struct Tessellation {
  std::vector<GeodesicSource> generators;  ///< one per cell
  std::vector<uint32_t> face_cell;         ///< #F, index into generators
  std::vector<uint8_t> face_band;          ///< #F, L (Eq. 3) at the centroid: 1 = covered (in P)
};

struct PatternEnergies {
  double E_T = 0;            ///< integral of C L, mm^2 (Eq. 4)
  double E_P = 0;            ///< sum over cells of the integral of rho d^2, mm^4 (Eq. 6, squared distance)
  double E = 0;              ///< E_P + lambda E_T (Eq. 7)
  double covered_area = 0;   ///< A(P), mm^2
  double total_area = 0;     ///< A(M), mm^2
  double coveredFraction() const { return total_area > 0 ? covered_area / total_area : 0; }
};

struct IterationRecord {
  int iteration = 0;
  std::size_t cells = 0;
  PatternEnergies energies;
  std::size_t reassigned_faces = 0;
  std::size_t removed_cells = 0;
  double max_move_mm = 0;
};

struct PatternResult {
  Tessellation tessellation;
  PatternEnergies energies;
  /// Record 0 is the starting geodesic Voronoi tessellation; record k > 0 is iteration k after its
  /// reassignment (step 2), with the cells left after its removal (step 4).
  std::vector<IterationRecord> history;
  std::size_t cells_start = 0, cells_end = 0;
  int iterations = 0;                    ///< accepted iterations (those in history)
  int backtracks = 0;                    ///< discarded steps that raised E, retried with half the moves
  /// The iteration whose tessellation is returned: the lowest E among those whose every cell can be
  /// hollowed (the last one if there is none).
  int result_iteration = 0;
  bool converged = false;
  /// "no generator moved", "energy stagnated", "energy stopped decreasing" (a step that raised E
  /// even with halved moves) or "iteration cap"
  std::string stop_reason;
  std::string backend;                   ///< of the geodesic kernel
  double membership_ms = 0, reassignment_ms = 0, centroid_ms = 0;
  double single_moves_ms = 0;  ///< the part of reassignment_ms spent on single-triangle moves
  double removal_ms = 0;       ///< step 4: the distance to the cell boundaries and the removal
  /// GPU timestamps of the kernels (0 on the cpu backend): geodesic membership, single-triangle moves
  double membership_gpu_ms = 0, reassignment_gpu_ms = 0;
};

/// Precomputed neighbourhoods of a mesh for the band: per face, the edges within r of its centroid.
class HollowedVoronoi {
 public:
  HollowedVoronoi(const mesh::TriangleMesh& mesh, double band_width_mm);
  ~HollowedVoronoi();
  /// L per face for a cell assignment.
  std::vector<uint8_t> band(const std::vector<uint32_t>& face_cell) const;
  /// E_T, E_P and E of a tessellation. `face_distance2` is the squared distance from each face's
  /// centroid to its own generator, mm^2; C and rho are per vertex.
  PatternEnergies energies(const Tessellation& t, const std::vector<double>& face_distance2, const std::vector<double>& C,
                           const std::vector<double>& rho, double lambda) const;

  struct Impl;
  const Impl& impl() const { return *impl_; }

 private:
  std::unique_ptr<Impl> impl_;
};

/// The modified Lloyd method (steps 1-5 of the paper): step 1 (geodesic Voronoi membership) once,
/// then steps 2-5 repeated. Throws InputError for C or rho of the wrong size, non-positive r, or
/// fewer than 4 triangles per cell.
/// Status: with lambda = 0 this is the uniform geodesic CVT (tested: honeycomb on a flat patch).
/// With lambda > 0 and C < 0 (uncovered-insensitive skin, C in [-2, 0)), E_T rewards covering, and
/// per-triangle reassignment then grows the band by roughening cell boundaries; the behaviour of the
/// paper's Fig. 5 is not reached yet (see the pattern issue's note).
PatternResult optimizePattern(const mesh::TriangleMesh& mesh, const std::vector<double>& C, const std::vector<double>& rho,
                              const PatternOptions& options);

/// optimizePattern's preparation kept for many runs on one mesh, C, rho and r (the uniform baseline's
/// trials, the optimized pattern and its baseline in `castforge design`, a designer re-running with
/// another lambda or n): the band neighbourhoods (HollowedVoronoi), the geodesic solver and the
/// reassignment's face colouring, about 0.9 s of every run on the 120k forearm. Runs do not affect
/// each other: run(options) gives what optimizePattern(mesh, C, rho, options) gives.
class PatternOptimizer {
 public:
  /// `mesh` must outlive the optimizer. Throws InputError for C or rho of the wrong size or r <= 0.
  PatternOptimizer(const mesh::TriangleMesh& mesh, const std::vector<double>& C, const std::vector<double>& rho,
                   double band_width_mm, gpu::Backend backend = gpu::Backend::Auto);
  ~PatternOptimizer();
  /// Throws InputError when options.band_width_mm or options.backend differ from the constructor's,
  /// and as optimizePattern.
  PatternResult run(const PatternOptions& options);
  const mesh::TriangleMesh& mesh() const;
  double bandWidth() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace castforge::pattern
