#include "pattern/cell_band.h"

#include <algorithm>
#include <limits>

#include "core/error.h"
#include "core/text.h"
#include "core/timer.h"
#include "mesh/mesh_repair.h"
#include "mesh/mesh_topology.h"
#include "pattern/band_surface.h"

namespace castforge::pattern {

CompactCells compactCells(const Tessellation& t) {
  std::vector<uint32_t> remap(t.generators.size(), mesh::kInvalid);
  for (uint32_t k : t.face_cell) remap[k] = 0;
  CompactCells c;
  for (uint32_t k = 0; k < remap.size(); ++k)
    if (remap[k] == 0) {
      remap[k] = uint32_t(c.old_id.size());
      c.old_id.push_back(k);
    }
  c.face_cell.resize(t.face_cell.size());
  for (std::size_t f = 0; f < t.face_cell.size(); ++f) c.face_cell[f] = remap[t.face_cell[f]];
  return c;
}

CellBand makeCellBand(GeodesicVoronoiSolver& solver, const mesh::TriangleMesh& surface, const Tessellation& t, double r,
                      const std::vector<SolidDisc>& solid_discs, const std::vector<SolidStrip>& solid_strips) {
  const Timer timer;
  CellBand b;
  b.cells = compactCells(t);
  b.distance = cellBoundaryDistance(solver, surface, b.cells.face_cell);
  // A smooth minimum (polynomial, blend width k = r) instead of min: where a patch's rim meets a strut
  // of the band the union gets a fillet instead of a notch, whose stress concentration the FEA would
  // see. `a` is the patch's own distance-like field: r s / R for a point s from its core, R its radius.
  const double k = r;
  const auto blend = [&](std::size_t v, double a) {
    const double d = b.distance[v];
    if (a >= d + k) return;
    const double h = std::clamp(0.5 + 0.5 * (d - a) / k, 0.0, 1.0);
    b.distance[v] = float(std::max(0.0, d * (1 - h) + a * h - k * h * (1 - h)));
  };
  for (const SolidDisc& disc : solid_discs) {
    if (!(disc.radius_mm > 0) || !disc.centre.allFinite() || !(disc.half_length_mm >= 0) || !disc.direction.allFinite())
      throw InputError("makeCellBand: a solid disc needs a finite centre and a positive radius, not " + formatNumber(disc.radius_mm) + " mm");
    for (std::size_t v = 0; v < surface.vertexCount(); ++v) {
      const Eigen::Vector3d w = surface.positions[v] - disc.centre;
      const double along = std::clamp(w.dot(disc.direction), -disc.half_length_mm, disc.half_length_mm);
      blend(v, r * (w - along * disc.direction).norm() / disc.radius_mm);
    }
  }
  for (const SolidStrip& strip : solid_strips) {
    if (strip.polyline.size() < 2 || !(strip.half_width_mm > 0))
      throw InputError("makeCellBand: a solid strip needs 2 or more points and a positive half width, not " +
                       formatNumber(strip.half_width_mm) + " mm");
    const double reach = strip.half_width_mm * (1 + 2 * k / r);  // beyond it the blend changes nothing
    for (std::size_t v = 0; v < surface.vertexCount(); ++v) {
      const Eigen::Vector3d& p = surface.positions[v];
      double s = std::numeric_limits<double>::infinity();
      for (std::size_t i = 0; i + 1 < strip.polyline.size(); ++i) {
        const Eigen::Vector3d& a = strip.polyline[i];
        const Eigen::Vector3d ab = strip.polyline[i + 1] - a;
        const double u = std::clamp((p - a).dot(ab) / std::max(ab.squaredNorm(), 1e-300), 0.0, 1.0);
        s = std::min(s, (p - a - u * ab).norm());
      }
      if (s < reach) blend(v, r * s / strip.half_width_mm);
    }
  }
  b.surface = cutBandSurface(surface, b.cells.face_cell, b.distance, r);
  const double area_with_islands = mesh::totalArea(b.surface);
  b.islands_dropped = mesh::keepLargestComponent(b.surface);
  b.area_mm2 = mesh::totalArea(b.surface);
  b.islands_area_mm2 = b.islands_dropped ? area_with_islands - b.area_mm2 : 0.0;
  mesh::InspectOptions inspect;
  inspect.self_intersections = false;
  b.boundary_loops = mesh::inspectMesh(b.surface, inspect).boundaryLoopCount();
  b.ms = timer.milliseconds();
  return b;
}

}  // namespace castforge::pattern
