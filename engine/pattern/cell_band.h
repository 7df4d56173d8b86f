#pragma once
// @brief One tessellation's band surface P with what the outputs need: compact cell ids, the
// per-vertex distance to the cell boundary, P itself cut at r, its area and rim count. Used by the
// design pipeline for the optimized pattern and the uniform baseline, and by `castforge pattern`.
//
//   GeodesicVoronoiSolver solver(region, {});
//   CellBand band = makeCellBand(solver, region, result.tessellation, 1.5);   // band.surface is P

#include <cstddef>
#include <cstdint>
#include <Eigen/Core>
#include <vector>

#include "mesh/triangle_mesh.h"
#include "pattern/geodesic_voronoi.h"
#include "pattern/hollowed_voronoi.h"

namespace castforge::pattern {

/// Cell ids renumbered 0..k-1 over the cells that own a triangle, in the order of the old ids.
struct CompactCells {
  std::vector<uint32_t> face_cell;  ///< #F
  std::vector<uint32_t> old_id;     ///< #k: the generator index of each compact cell
};
CompactCells compactCells(const Tessellation& t);

struct CellBand {
  CompactCells cells;
  std::vector<float> distance;    ///< #V of the surface, mm to the cell boundary
  mesh::TriangleMesh surface;     ///< P (cutBandSurface)
  double area_mm2 = 0;
  std::size_t boundary_loops = 0; ///< rims of P: hole rims plus the two cut ends
  /// Islands of P dropped: pieces not joined to the web (where three cells' bands nearly meet), which
  /// would print as loose chips inside a hole. P keeps its largest part, the web with its rims.
  std::size_t islands_dropped = 0;
  double islands_area_mm2 = 0;
  double ms = 0;                  ///< time to make it
};
/// A patch of the surface that the band covers whatever the tessellation (e.g. where the cast's halves
/// need solid wall for a pin or a strap slot): the vertices within radius_mm (straight-line distance)
/// of the segment centre +- half_length_mm * direction, a disc when half_length_mm is 0, a capsule
/// otherwise.
struct SolidDisc {
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  double radius_mm = 0;
  Eigen::Vector3d direction = Eigen::Vector3d::UnitX();  ///< unit, for a capsule
  double half_length_mm = 0;
};

/// A strip of the surface the band covers whatever the tessellation: the vertices within half_width_mm
/// (straight-line distance) of a polyline on the surface, e.g. the solid rim along a seam where the
/// cast is split.
struct SolidStrip {
  std::vector<Eigen::Vector3d> polyline;  ///< at least 2 points, mm
  double half_width_mm = 0;
};

/// Distance (cellBoundaryDistance) and P (cutBandSurface at r) of the tessellation on `surface`. With
/// solid discs, a vertex at straight-line distance s < R from a disc's centre segment has its distance
/// lowered towards r s / R (a smooth minimum, so the union has fillets, not notches): P covers the
/// patch, its rim at distance R. P keeps only its largest part (islands_dropped). A strip is one such patch with s the distance to its polyline (one
/// smooth minimum per strip, so its rim stays straight where the segments meet).
CellBand makeCellBand(GeodesicVoronoiSolver& solver, const mesh::TriangleMesh& surface, const Tessellation& t, double r,
                      const std::vector<SolidDisc>& solid_discs = {}, const std::vector<SolidStrip>& solid_strips = {});

}  // namespace castforge::pattern
