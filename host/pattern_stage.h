#pragma once
// @brief Host-side helpers shared by `castforge pattern` and `castforge design`: the band surface of a
// tessellation (compact cell ids, boundary distance, P cut at r) and the figures metrics.json reports.

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "mesh/triangle_mesh.h"
#include "pattern/geodesic_voronoi.h"
#include "pattern/hollowed_voronoi.h"

namespace castforge::cli {

/// Cell ids renumbered 0..k-1 over the cells that own a triangle, in the order of the old ids.
struct CompactCells {
  std::vector<uint32_t> face_cell;  ///< #F
  std::vector<uint32_t> old_id;     ///< #k
};
CompactCells compactCells(const pattern::Tessellation& t);

/// The band surface of one tessellation and what metrics.json says about it.
struct Band {
  CompactCells cells;
  std::vector<float> distance;  ///< #V, mm to the cell boundary
  mesh::TriangleMesh surface;
  double area = 0;
  std::size_t boundary_loops = 0;
  double ms = 0;
};
Band makeBand(pattern::GeodesicVoronoiSolver& solver, const mesh::TriangleMesh& surface, const pattern::Tessellation& t,
              double r);

/// The surface with both tessellations, what the viewer's scan layer reads (`castforge pattern`'s
/// pattern.ply, `castforge design`'s surface.ply): per-vertex boundary_distance, per-face cell and band,
/// and the uniform baseline's uniform_boundary_distance, uniform_cell, uniform_band when given.
mesh::TriangleMesh tessellatedSurface(const mesh::TriangleMesh& surface, const Band& band, const pattern::Tessellation& t,
                                      const Band* uniform_band = nullptr, const pattern::Tessellation* uniform = nullptr);

nlohmann::json patternFigures(const pattern::PatternResult& r, const Band& band, double lambda);

/// "cell,x_mm,y_mm,z_mm,face,triangles,area_mm2,covered_area_mm2", one row per cell that owns a triangle.
std::string generatorsCsv(const mesh::TriangleMesh& m, const pattern::Tessellation& t, const CompactCells& cells);

std::vector<double> toDouble(const std::vector<float>& v);
std::vector<double> toDouble(const std::vector<uint32_t>& v);
std::vector<double> toDouble(const std::vector<uint8_t>& v);

}  // namespace castforge::cli
