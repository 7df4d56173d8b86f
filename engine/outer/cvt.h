#pragma once
// @brief The density-driven restricted centroidal Voronoi tessellation (CVT) of the outer layer (the
// consistently-fitting paper's section 4.1, Eq. 3): n sites on a surface minimizing
// E(X) = sum_i integral over cell_i of rho(x) |x - x_i|^2, by Lloyd's method (each site moved to its
// cell's density-weighted centroid, projected back onto the surface) or by L-BFGS on E (geogram's
// Newton CVT: the sites move freely in 3D along quasi-Newton steps with the exact gradient
// 2 m_i (x_i - c_i), and are projected onto the surface at the end).
//
//   castforge::outer::CvtOptions o;                   // 150 sites, Lloyd, seed 1
//   castforge::outer::CvtResult cvt = castforge::outer::restrictedCvt(surface, rho, o);
//   cvt.sites;             // on the surface, mm;   cvt.cells: areas, masses, centroids, energies
//
// The cells of an optimal CVT have areas ~ rho^(-1/2) (2D: site density ~ rho^(d/(d+2))): where the
// skin is sensitive (C high, rho low) the cells and so the holes are large. Method: docs/outer-layer.md.

#include <Eigen/Core>
#include <cstdint>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "core/progress.h"
#include "gpu/backend.h"
#include "mesh/triangle_mesh.h"
#include "outer/restricted_voronoi.h"

namespace castforge::outer {

enum class CvtMethod { Lloyd, Lbfgs };
const char* cvtMethodName(CvtMethod method);
/// "lloyd" or "lbfgs"; throws InputError naming `what` and the value otherwise.
CvtMethod parseCvtMethod(std::string_view text, std::string_view what = "--cvt");

struct CvtOptions {
  int sites = 150;                      ///< the paper: 100-200 (more sites, denser pattern, more material)
  /// L-BFGS by default: on the forearm sample (28.6k facets, 150 sites) it reaches in 20 iterations
  /// the energy Lloyd's method (the paper's, CvtMethod::Lloyd) has after 100, and 1.3 % below it after 50.
  CvtMethod method = CvtMethod::Lbfgs;
  int max_iterations = 50;              ///< Lloyd steps or L-BFGS iterations
  /// Stop when the last 5 iterations lowered E by less than this fraction of E per iteration on average.
  double relative_energy_tolerance = 1e-4;
  int lbfgs_memory = 7;                 ///< L-BFGS: correction pairs kept
  uint64_t seed = 1;                    ///< initial sites: sampled with probability ~ rho^(1/2) x area
  gpu::Backend backend = gpu::Backend::Auto;  ///< of the clipping kernel (outer/restricted_voronoi.h)
  Progress progress = nullptr;          ///< stage "outer CVT", fraction = iteration / max_iterations
};

/// Throws InputError "<path>.<field> = <value> ..." for fewer than 1 site, a negative iteration count,
/// a negative or non-finite tolerance or an L-BFGS memory below 1.
void validate(const CvtOptions& options, std::string_view path);

struct CvtResult {
  std::vector<Eigen::Vector3d> sites;   ///< on the surface, mm
  CellIntegrals cells;                  ///< of the final (projected) sites
  int iterations = 0;
  std::vector<double> energy_history;   ///< E before the first and after each iteration, mm^4
  std::string stop_reason;              ///< "converged", "max_iterations"
  double ms = 0;
};

/// Runs the CVT on `surface` (mm) with per-vertex density rho (> 0). Throws InputError for invalid
/// options or inputs, Cancelled from the progress callback.
CvtResult restrictedCvt(const mesh::TriangleMesh& surface, std::span<const double> density, const CvtOptions& options);
/// The same on an existing RVD object (its surface, density and backend), from given initial sites.
CvtResult restrictedCvt(RestrictedVoronoi& rvd, std::vector<Eigen::Vector3d> initial_sites, const CvtOptions& options);

/// n points sampled on the surface with probability proportional to rho^(1/2) x area (the face by the
/// cumulative weights, the point uniform in it), from `seed`: the CVT's initial sites. rho^(1/2) is
/// the optimal CVT's site density on a surface, so the sites start with the right count in each region
/// (Lloyd and L-BFGS move sites across a density step only slowly).
std::vector<Eigen::Vector3d> sampleSites(const mesh::TriangleMesh& surface, std::span<const double> density, int n,
                                         uint64_t seed);

}  // namespace castforge::outer
