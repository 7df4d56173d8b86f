#pragma once
// @brief The cast solid Q (paper 1, "Solids with Variational Thickness"): the band surface P lying on
// the skin thickened outward by a per-vertex thickness t into a closed, manifold triangle mesh, via a
// sparse narrow-band level set (OpenVDB) and polygonization at the zero level.
//
//   castforge::mesh::TriangleMesh band = castforge::pattern::cutBandSurface(region, face_cell, d, 1.5);
//   std::vector<double> t(band.vertexCount(), 4.0);  // mm, e.g. the Eq. 8 harmonic field
//   castforge::solid::CastSolidResult q = castforge::solid::buildCastSolid(band, t, {.voxel_size_mm = 0.5});
//   // q.solid: closed, manifold, outward; q.volume_mm3, q.weight_g
//
//   castforge::solid::CastSolidBuilder builder(band, 6.0);  // many thickness fields on one band, t <= 6 mm
//   q = builder.build(t, {.analysis_voxel_size_mm = 1.0});  // q.analysis_grid: Q's 1 mm FEA voxels
//
// Shape: Q is the extrusion of P along its normals from clearance to clearance + t(x). The rim walls
// (hole rims and cut ends) follow the normal of P, so the holes keep the size they have on P (the
// paper: "extrusion ... along the surface normals ... can keep the dimension of holes"); their two
// edges are rounded with radius rim_radius_mm. Method, accuracy and limits: docs/cast-solid.md.

#include <cstddef>
#include <memory>
#include <span>
#include <string>
#include <string_view>

#include "core/progress.h"
#include "fea/voxel_grid.h"
#include "mesh/triangle_mesh.h"

namespace castforge::solid {

struct SolidLevelSet;  // OpenVDB's grid, opaque here (solid/detail/solid_level_set.h)

struct CastSolidOptions {
  /// Level-set resolution, mm (the issue asks for at most 0.5). The thinnest t must span 2 voxels.
  double voxel_size_mm = 0.5;
  /// Gap between the skin (P) and the inner face of the cast, mm, >= 0.
  double clearance_mm = 0.0;
  /// Radius of the rounding of the rim edges (where a rim wall meets the inner and the outer face),
  /// mm, >= 0. Where t/2 is smaller it is t/2: fully half-round rims, still inside P's rim line.
  /// Roundings below about a voxel are only roughly resolved.
  double rim_radius_mm = 1.0;
  /// Printing material, g/cm^3 (fea::Material::density_g_per_cm3; PLA 1.25).
  double density_g_per_cm3 = 1.25;
  /// Inspect the polygonized solid (verifyCastSolid: closed, manifold, components, genus; ~1 s on
  /// the forearm demo's 1.3 M triangles). The structural loop and the uniform-thickness search turn
  /// it off for the solids they only weigh and verify the one they return.
  bool verify_mesh = true;
  /// With verify_mesh: also run the CGAL self-intersection test (the costliest check).
  bool check_self_intersections = true;
  /// Also return Q as FEA voxels of this size, mm (0: none): the voxels whose centres (the world
  /// lattice voxel size x integers, as fea::voxelizeSolid) have the level set below zero, sampled
  /// trilinearly from the field itself instead of voxelizing the polygonized mesh again.
  double analysis_voxel_size_mm = 0;
  int analysis_max_dimension = 0;  ///< most FEA voxels along an axis, 0: none (CastAnalysisOptions::max_dimension)
  /// Keep the level set in the result (CastSolidResult::level_set) so splitCast can cut the halves
  /// from it instead of computing Q's distance field again from the mesh.
  bool keep_level_set = false;
  /// Called as stage "cast solid" with the fraction done; returning false throws castforge::Cancelled.
  Progress progress = nullptr;
};

/// Throws InputError "<path>.<field> = <value> ..." for a non-positive voxel size or density, a
/// negative clearance or rim radius, or a negative analysis voxel size.
void validate(const CastSolidOptions& options, std::string_view path);

struct CastSolidResult {
  mesh::TriangleMesh solid;   ///< closed, manifold, outward-oriented (CCW seen from outside), mm
  double volume_mm3 = 0;      ///< enclosed volume (divergence theorem)
  double weight_g = 0;        ///< volume * density
  bool inspected = false;     ///< closed, manifold, components and genus below are known (verifyCastSolid ran)
  bool closed = false, manifold = false;
  bool self_intersections_checked = false;
  bool self_intersecting = false;  ///< meaningful when self_intersections_checked
  std::size_t components = 0;      ///< vertex-connected components of the solid
  long genus = 0;                  ///< summed over components (closed manifold: V - E + F = 2c - 2g)
  double thickness_min_mm = 0, thickness_max_mm = 0;  ///< range of the input thickness
  double rim_radius_mm = 0;        ///< min(options.rim_radius_mm, thickness_max_mm / 2)
  /// Components below 8 voxels of volume, removed: what the level set makes of parts of P thinner than a
  /// voxel (slivers where a hole's rim nearly touches another rim or a cut end).
  std::size_t dropped_crumbs = 0;
  double dropped_crumb_volume_mm3 = 0;
  std::size_t active_voxels = 0;   ///< voxels of the narrow band the level set was evaluated on
  /// With options.analysis_voxel_size_mm > 0: Q's FEA voxels, less face-and-corner-connected pieces
  /// of fewer than 8 voxels (the FEA-size crumbs, as the mesh drops its own).
  fea::VoxelGrid analysis_grid;
  std::size_t analysis_crumb_voxels = 0;  ///< FEA voxels of those pieces, left out
  /// With options.keep_level_set: Q's level set (shared, read-only; splitCast uses it).
  std::shared_ptr<const SolidLevelSet> level_set;
  bool walls_reused = false;       ///< the rim-wall field came from an earlier build of the same builder
  double level_set_ms = 0;         ///< distance fields and the thickness-scaled field, in all
  double distance_ms = 0;          ///< of which: the distance to the mid-surface (OpenVDB meshToVolume)
  double walls_ms = 0;             ///< of which: the signed distance to the extruded rim walls (0 when reused)
  double sampling_ms = 0;          ///< FEA voxels from the level set (analysis_voxel_size_mm > 0)
  double meshing_ms = 0;           ///< polygonization and orientation
  double inspect_ms = 0;           ///< inspectMesh (closed, manifold, self-intersections)
  double build_ms = 0;             ///< total wall time of buildCastSolid
  /// One line for logs: counts, topology, checks, volume, weight, thickness range, voxels, timings.
  std::string summary() const;
};

/// Builds Q from P and t.
/// @param band          the band surface P on the skin: #V positions (mm), #F triangles CCW seen from
///                      outside (outward normals), open (its boundary loops are the hole rims and the
///                      cut ends); properties are ignored
/// @param thickness_mm  #V thickness per vertex of `band`, mm, finite, >= 2 voxels
/// Throws InputError naming the field and value for a wrong thickness size, a non-finite or too
/// small thickness, a non-positive voxel size or density, a negative clearance or rim radius, or an
/// empty/invalid band; Error when the polygonized solid is not closed and manifold (it is, by
/// construction, for any input, so that is a bug); Cancelled from the progress callback.
CastSolidResult buildCastSolid(const mesh::TriangleMesh& band, std::span<const double> thickness_mm,
                               const CastSolidOptions& options = {});

/// Inspects q.solid (closed, manifold, components, genus, and with `self_intersections` the CGAL
/// self-intersection test) and fills those fields; throws Error when it is not a closed manifold
/// (a bug: the polygonization makes one by construction). buildCastSolid runs it unless
/// options.verify_mesh is false.
void verifyCastSolid(CastSolidResult& q, bool self_intersections);

/// Builds Q from many thickness fields on one band P (the structural loop, the uniform-thickness
/// search): keeps what does not depend on t -- P's topology and normals, and the signed distance to
/// the rim walls, which lie on P's rim lines swept along the normals whatever t is, so one field
/// extruded to the largest thickness serves every t below it. That field is about half of a build.
/// build(t, options) gives the same solid as buildCastSolid(band, t, options) (the walls' extent
/// differs, their shape does not); it recomputes the walls when t exceeds the thickness they cover
/// or the voxel size, clearance or rim radius changed. Not thread-safe: one build at a time.
class CastSolidBuilder {
 public:
  /// @param band                as for buildCastSolid; kept by reference: it must outlive the builder
  /// @param thickness_bound_mm  the largest thickness the wall field is built for (0: that of the first build)
  explicit CastSolidBuilder(const mesh::TriangleMesh& band, double thickness_bound_mm = 0);
  ~CastSolidBuilder();
  CastSolidBuilder(CastSolidBuilder&&) noexcept;
  CastSolidBuilder& operator=(CastSolidBuilder&&) noexcept;

  /// Throws as buildCastSolid.
  CastSolidResult build(std::span<const double> thickness_mm, const CastSolidOptions& options = {});
  const mesh::TriangleMesh& band() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace castforge::solid
