#pragma once
// @brief The restricted Voronoi diagram (RVD) of sites on a triangle surface with a density linear
// over each triangle (the consistently-fitting paper's section 4.1; Yan et al. 2009): each triangle
// clipped by the bisector planes of the sites near it, and the exact integrals of the density over
// each clipped piece. Vulkan kernel shaders/restricted_voronoi.comp and its native twin.
//
//   castforge::outer::RestrictedVoronoi rvd(surface, rho, {});      // keeps the surface (and device buffers)
//   castforge::outer::CellIntegrals cells = rvd.integrate(sites);  // per site: area, mass, centroid, energy
//   Eigen::Vector3d lloyd_step = cells.centroid[i];                // density-weighted centroid of cell i
//   castforge::outer::RestrictedVoronoiDiagram d = rvd.diagram(sites);  // the pieces with their edges (native)
//
// Distances are Euclidean in 3D (the paper's d(x, x_i)). Cell i is {x on S : |x - x_i| <= |x - x_j|
// for all j}; ties go to both cells (a set of measure zero). Per triangle the candidates are the sites
// within d(g) + 2 r of its centroid g (d(g): distance to the nearest site, r: the farthest corner from
// g), found in a uniform grid over the sites: for a point p of the triangle the nearest site lies
// within d(p) <= d(g) + r of p, so any site owning part of the triangle is among them. The density rho is given per vertex and
// is linear over each triangle; mass, first moment and the CVT energy term of each piece are exact
// polynomial integrals over the fan of the clipped polygon.
//
// Backends: the native one clips and integrates in double; the Vulkan one in float (site-relative
// coordinates), summed per site in double on the host in a fixed order. They agree to the tolerance
// docs/outer-layer.md states and tests/outer/restricted_voronoi_test.cpp checks (masses 2e-5 relative
// of the cell, centroids 2e-4 mm). Triangles with more candidates than the shader's polygon can hold
// are integrated by the native code on either backend.

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "gpu/backend.h"
#include "mesh/triangle_mesh.h"

namespace castforge::outer {

/// An edge of an RVD piece that is not a bisector: part of a triangle edge.
inline constexpr uint32_t kTriangleEdge = 0xFFFFFFFEu;
/// Part of a triangle edge on the surface's boundary (an open end or an opening).
inline constexpr uint32_t kSurfaceBoundary = 0xFFFFFFFFu;

struct RestrictedVoronoiOptions {
  gpu::Backend backend = gpu::Backend::Auto;
};

/// Per site, the integrals over its restricted Voronoi cell.
struct CellIntegrals {
  std::vector<double> area_mm2;              ///< #sites, mm^2
  std::vector<double> mass;                  ///< #sites, integral of rho, mm^2 (rho is dimensionless)
  std::vector<Eigen::Vector3d> centroid;     ///< #sites, integral of rho x / mass, mm (the site itself where mass is 0)
  std::vector<double> energy;                ///< #sites, integral of rho |x - x_i|^2, mm^4
  double total_energy = 0;                   ///< sum of energy: the CVT energy of Eq. 3 (squared distances)
  double total_area_mm2 = 0;
  std::size_t pieces = 0;                    ///< non-empty (triangle, site) pieces
  std::size_t native_fallback_faces = 0;     ///< Vulkan backend: triangles the native code integrated
  std::string backend;                       ///< "gpu" or "cpu"
  double gpu_ms = 0;                         ///< GPU timestamps of the integration (0 on cpu)
  /// The gradient of total_energy with respect to site i: 2 (mass_i x_i - integral of rho x).
  Eigen::Vector3d gradient(std::size_t i, const Eigen::Vector3d& site) const {
    return 2.0 * mass[i] * (site - centroid[i]);
  }
};

/// One vertex of an RVD piece with what made it: a triangle corner, a bisector crossing a triangle
/// edge, or two bisectors meeting inside the triangle (a Voronoi vertex on the surface).
struct RvdVertex {
  Eigen::Vector3d position = Eigen::Vector3d::Zero();
  double density = 0;
  /// A key equal for the same point computed in neighbouring pieces: kind 0 corner (a = vertex),
  /// kind 1 edge crossing (a = edge index, b = the other site of the bisector, c = 0), kind 2 interior
  /// (a = face, b < c = the two other sites).
  uint32_t kind = 0, a = 0, b = 0, c = 0;
};

/// The piece of one triangle in one cell: a convex polygon, counter-clockwise as the triangle.
/// edge_label[k] is the edge from vertex k to k + 1: the other site of a bisector, kTriangleEdge or
/// kSurfaceBoundary.
struct RvdPiece {
  uint32_t face = 0, site = 0;
  std::vector<RvdVertex> vertices;
  std::vector<uint32_t> edge_label;
};

struct RestrictedVoronoiDiagram {
  std::vector<RvdPiece> pieces;     ///< ordered by face, then site
  CellIntegrals integrals;          ///< from the same pieces (native, double)
  /// #sites: indices into pieces of each cell's pieces, ascending.
  std::vector<std::vector<uint32_t>> cell_pieces;
  /// #sites: the other sites each cell shares a bisector edge of positive length with, ascending.
  std::vector<std::vector<uint32_t>> neighbours;
  /// #F: the site owning the largest part of each triangle (ties to the lower index).
  std::vector<uint32_t> face_site;
};

class RestrictedVoronoi {
 public:
  /// @param surface  a valid triangle mesh (mm), kept by reference: it must outlive this object
  /// @param density  #V, > 0 and finite: rho at each vertex (linear over each triangle)
  /// Throws InputError naming the vertex and value for a wrong size or a non-positive density.
  RestrictedVoronoi(const mesh::TriangleMesh& surface, std::span<const double> density,
                    const RestrictedVoronoiOptions& options = {});
  ~RestrictedVoronoi();
  RestrictedVoronoi(RestrictedVoronoi&&) noexcept;
  RestrictedVoronoi& operator=(RestrictedVoronoi&&) noexcept;

  /// The integrals of every cell for these sites (at least 1, finite; they need not lie on the
  /// surface) on the options' backend. Throws InputError for no site or a non-finite one.
  CellIntegrals integrate(std::span<const Eigen::Vector3d> sites);
  /// The whole diagram (native, double), with the integrals of the same pieces.
  RestrictedVoronoiDiagram diagram(std::span<const Eigen::Vector3d> sites) const;

  gpu::Backend backend() const;
  const mesh::TriangleMesh& surface() const;
  std::span<const double> density() const;

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

/// The exact integrals of a density linear over the triangle (a, b, c) with values (ra, rb, rc):
/// out[0] area, out[1] mass, out[2..4] first moment about `origin`, out[5] integral of rho |x - origin|^2.
/// The formula both backends use for each triangle of a piece's fan.
void integrateLinearDensity(const Eigen::Vector3d& a, const Eigen::Vector3d& b, const Eigen::Vector3d& c, double ra,
                            double rb, double rc, const Eigen::Vector3d& origin, double out[6]);

}  // namespace castforge::outer
