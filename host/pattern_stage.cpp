// Shared by castforge pattern and castforge design (pattern_stage.h).
#include "pattern_stage.h"

#include <chrono>
#include <sstream>

#include "mesh/mesh_repair.h"
#include "mesh/mesh_topology.h"
#include "pattern/band_surface.h"

namespace castforge::cli {

namespace {
using Clock = std::chrono::steady_clock;
double msSince(Clock::time_point t) { return std::chrono::duration<double, std::milli>(Clock::now() - t).count(); }
}  // namespace

CompactCells compactCells(const pattern::Tessellation& t) {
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

Band makeBand(pattern::GeodesicVoronoiSolver& solver, const mesh::TriangleMesh& surface, const pattern::Tessellation& t, double r) {
  const auto start = Clock::now();
  Band b;
  b.cells = compactCells(t);
  b.distance = pattern::cellBoundaryDistance(solver, surface, b.cells.face_cell);
  b.surface = pattern::cutBandSurface(surface, b.cells.face_cell, b.distance, r);
  b.area = mesh::totalArea(b.surface);
  mesh::InspectOptions inspect;
  inspect.self_intersections = false;
  b.boundary_loops = mesh::inspectMesh(b.surface, inspect).boundaryLoopCount();
  b.ms = msSince(start);
  return b;
}

nlohmann::json patternFigures(const pattern::PatternResult& r, const Band& band, double lambda) {
  const auto& e = r.energies;
  nlohmann::json history = nlohmann::json::array();
  for (const auto& h : r.history)
    history.push_back({{"iteration", h.iteration},
                       {"cells", h.cells},
                       {"covered_fraction", h.energies.coveredFraction()},
                       {"E_T", h.energies.E_T},
                       {"E_P", h.energies.E_P},
                       {"E", h.energies.E},
                       {"reassigned_faces", h.reassigned_faces},
                       {"removed_cells", h.removed_cells},
                       {"max_move_mm", h.max_move_mm}});
  return {{"cells_start", r.cells_start},
          {"cells_end", r.cells_end},
          {"iterations", r.iterations},
          {"converged", r.converged},
          {"stop_reason", r.stop_reason},
          {"covered_area_mm2", e.covered_area},
          {"covered_fraction", e.coveredFraction()},
          {"E_T", e.E_T},
          {"E_P", e.E_P},
          {"E", e.E},
          {"E_at_lambda", e.E_P + lambda * e.E_T},
          {"band_surface",
           {{"area_mm2", band.area},
            {"fraction", e.total_area > 0 ? band.area / e.total_area : 0.0},
            {"vertices", band.surface.vertexCount()},
            {"triangles", band.surface.faceCount()},
            {"boundary_loops", band.boundary_loops}}},
          {"backend", r.backend},
          {"time_ms",
           {{"membership", r.membership_ms},
            {"reassignment", r.reassignment_ms},
            {"centroid", r.centroid_ms},
            {"removal", r.removal_ms},
            {"membership_gpu", r.membership_gpu_ms},
            {"reassignment_gpu", r.reassignment_gpu_ms},
            {"band_surface", band.ms}}},
          {"history", history}};
}

mesh::TriangleMesh tessellatedSurface(const mesh::TriangleMesh& surface, const Band& band, const pattern::Tessellation& t,
                                      const Band* uniform_band, const pattern::Tessellation* uniform) {
  mesh::TriangleMesh m = surface;
  m.vertex_properties["boundary_distance"] = toDouble(band.distance);
  m.face_properties["cell"] = toDouble(band.cells.face_cell);
  m.face_properties["band"] = toDouble(t.face_band);
  if (uniform_band && uniform) {
    m.vertex_properties["uniform_boundary_distance"] = toDouble(uniform_band->distance);
    m.face_properties["uniform_cell"] = toDouble(uniform_band->cells.face_cell);
    m.face_properties["uniform_band"] = toDouble(uniform->face_band);
  }
  return m;
}

std::string generatorsCsv(const mesh::TriangleMesh& m, const pattern::Tessellation& t, const CompactCells& cells) {
  const std::size_t k = cells.old_id.size();
  std::vector<std::size_t> triangles(k, 0);
  std::vector<double> area(k, 0.0), covered(k, 0.0);
  for (std::size_t f = 0; f < m.faceCount(); ++f) {
    const uint32_t c = cells.face_cell[f];
    const double a = mesh::faceArea(m, f);
    ++triangles[c];
    area[c] += a;
    if (t.face_band[f]) covered[c] += a;
  }
  std::ostringstream s;
  s.precision(10);
  s << "cell,x_mm,y_mm,z_mm,face,triangles,area_mm2,covered_area_mm2\n";
  for (std::size_t c = 0; c < k; ++c) {
    const auto& g = t.generators[cells.old_id[c]];
    s << c << "," << g.point.x() << "," << g.point.y() << "," << g.point.z() << "," << g.face << "," << triangles[c] << "," << area[c]
      << "," << covered[c] << "\n";
  }
  return s.str();
}

std::vector<double> toDouble(const std::vector<float>& v) { return {v.begin(), v.end()}; }
std::vector<double> toDouble(const std::vector<uint32_t>& v) { return {v.begin(), v.end()}; }
std::vector<double> toDouble(const std::vector<uint8_t>& v) { return {v.begin(), v.end()}; }

}  // namespace castforge::cli
