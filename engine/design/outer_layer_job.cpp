// The outer-layer job: the input's cast region and thermal fields (prepareRegion, shared with the
// thermal-comfort design), outer::buildOuterLayer, and the outer-layer folder with its metrics.json.
#include "design/outer_layer_job.h"

#include <tbb/parallel_invoke.h>

#include <algorithm>
#include <nlohmann/json.hpp>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/timer.h"
#include "design/folder_format.h"
#include "mesh/mesh_io.h"
#include "mesh/three_mf.h"

namespace castforge::design {

namespace fs = std::filesystem;
using json = nlohmann::json;

outer::OuterLayerOptions outerLayerOptions(const OuterLayerJob& job, const Progress& progress) {
  outer::OuterLayerOptions o = job.outer;
  o.thickness.yield_stress_mpa = job.material.yield_stress_mpa;
  o.thickness.solid.density_g_per_cm3 = job.material.density_g_per_cm3;
  o.thickness.analysis.material = job.material;
  o.progress = progress;
  return o;
}

void validate(const OuterLayerJob& job) {
  try {
    validate(job.material, "material");
    outer::validate(outerLayerOptions(job), "outer");
  } catch (const InputError& e) {
    throw InputError(job.source + ": " + e.what());
  }
}

OuterLayerDesign runOuterLayer(const OuterLayerJob& job, const Progress& progress) {
  const Timer total;
  validate(job);
  OuterLayerDesign d;
  d.job = job;
  d.prepared = prepareRegion(job.input, job.thermal_seed, progress);
  d.warnings = d.prepared.warnings;
  d.timings.input_s = d.prepared.input_s;
  d.timings.thermal_s = d.prepared.thermal_s;
  const mesh::TriangleMesh& region = d.prepared.region;
  // One limb axis for the load case, the seams and the split: the cast region's.
  const mesh::LimbAxis axis = mesh::limbAxis(region);
  d.layer = outer::buildOuterLayer(region, axis, outerLayerOptions(job, progress));
  for (const std::string& w : d.layer.warnings) d.warnings.push_back(w);
  d.timings.outer_surface_s = d.layer.surface_s;
  d.timings.outer_thickness_s = d.layer.thickness_s;
  d.timings.uniform_s = d.layer.uniform_s;
  d.timings.split_s = d.layer.split_s;
  d.timings.total_s = total.seconds();
  return d;
}

std::vector<std::string> outerLayerFolderFiles() {
  return {files::kOuterA,      files::kOuterB,     files::kOuter3mf, files::kOuterSurface,
          files::kOuterRegion, files::kOuterCells, files::kMetrics};
}

void writeOuterLayerFolder(OuterLayerDesign& d, const fs::path& folder) {
  OutputFolder out(folder);
  writeOuterLayerFolder(d, out);
}

void writeOuterLayerFolder(OuterLayerDesign& d, OutputFolder& folder) {
  writeOuterLayerFiles(d, folder);
  const std::string text = outerLayerMetrics(d, folder.target()).dump(2);
  writeFileAtomically(folder.staging() / files::kMetrics, [&](std::ostream& os) { os << text << "\n"; });
  folder.commit();
}

void writeOuterLayerFiles(OuterLayerDesign& d, OutputFolder& folder) {
  const Timer timer;
  const fs::path& out = folder.staging();
  const auto& pieces = d.layer.pieces;
  mesh::TriangleMesh region = d.layer.offset.surface;  // S_o with the thermal fields
  std::vector<double> cell(region.faceCount());
  for (std::size_t f = 0; f < cell.size(); ++f) cell[f] = d.layer.diagram.face_site[f];
  region.face_properties[keys::kCell] = std::move(cell);
  const std::string cells_csv = outer::outerCellsCsv(d.layer);
  tbb::parallel_invoke([&] { mesh::writeMesh(out / files::kOuterA, pieces.half_a); },
                       [&] { mesh::writeMesh(out / files::kOuterB, pieces.half_b); },
                       [&] { mesh::write3mf(out / files::kOuter3mf, {{"outer_a", &pieces.half_a}, {"outer_b", &pieces.half_b}}); },
                       [&] { mesh::writeMesh(out / files::kOuterSurface, d.layer.hollowed.surface); },
                       [&] {
                         mesh::writeMesh(out / files::kOuterRegion, region);
                         writeFileAtomically(out / files::kOuterCells, [&](std::ostream& os) { os << cells_csv; });
                       });
  d.timings.write_s = timer.seconds();
  d.timings.total_s += d.timings.write_s;
}

namespace {

json iterationJson(const solid::StructuralIteration& h) {
  return {{"iteration", h.iteration},         {"t_min_mm", h.t_min_mm},
          {"t_max_mm", h.t_max_mm},           {"t_mean_mm", h.t_mean_mm},
          {"volume_mm3", h.volume_mm3},       {"weight_g", h.weight_g},
          {"peak_von_mises_mpa", h.peak_von_mises_mpa}, {"stiffness_n_per_mm", h.stiffness_n_per_mm},
          {"risky_voxels", h.risky_voxels},   {"risky_vertices", h.risky_vertices},
          {"risky_at_t_max", h.risky_at_t_max}, {"fea_iterations", h.fea_iterations},
          {"solid_s", h.solid_ms / 1000},     {"fea_s", h.fea_ms / 1000}};
}

}  // namespace

json outerLayerMetrics(const OuterLayerDesign& d, const fs::path& folder) {
  const outer::OuterLayer& l = d.layer;
  const auto& t = l.thickness;
  const outer::OuterLayerOptions o = outerLayerOptions(d.job);
  json m;
  m["format"] = kFolderFormat;
  m["kind"] = "outer-layer";
  const PreparedRegion& p = d.prepared;
  m["input"] = inputMetrics(d.job.input, p.region, p.region_report, p.region_openings, p.scan_units, p.scan_preparation, p.thermal);
  m["material"] = {{"name", d.job.material.name}, {"youngs_modulus_mpa", d.job.material.youngs_modulus_mpa},
                   {"poisson_ratio", d.job.material.poisson_ratio}, {"density_g_per_cm3", d.job.material.density_g_per_cm3},
                   {"yield_stress_mpa", d.job.material.yield_stress_mpa}};
  json history = json::array();
  for (const auto& h : t.history) history.push_back(iterationJson(h));
  const auto tmin = std::min_element(t.thickness_mm.begin(), t.thickness_mm.end());
  const auto tmax = std::max_element(t.thickness_mm.begin(), t.thickness_mm.end());
  const auto& a = t.analysis;
  json& j = m["outer"];
  j["sites"] = l.cvt.sites.size();
  j["cells_with_holes"] = l.hollowed.holes;
  j["solid_cells"] = l.hollowed.solid_cells;  // too small for a min_hole_mm hole (after the seams' keep-out)
  j["cvt_method"] = outer::cvtMethodName(o.cvt.method);
  j["cvt_iterations"] = l.cvt.iterations;
  j["cvt_energy"] = l.cvt.cells.total_energy;
  j["cvt_stop"] = l.cvt.stop_reason;
  j["cvt_backend"] = l.cvt.cells.backend;
  j["border_mm"] = o.hollowing.border_mm;
  j["min_border_distance_mm"] = l.hollowed.min_border_distance_mm;
  j["surface"] = {{"offset_mm", o.surface.offset_mm}, {"faces", l.offset.surface.faceCount()},
                  {"remeshed", l.offset.remeshed}, {"min_distance_mm", l.offset.min_distance_mm},
                  {"max_distance_mm", l.offset.max_distance_mm}, {"hollowed_faces", l.hollowed.surface.faceCount()}};
  j["thickness_mm"] = {{"min", tmin == t.thickness_mm.end() ? 0.0 : *tmin}, {"max", tmax == t.thickness_mm.end() ? 0.0 : *tmax}};
  j["chi_mpa"] = t.sigma_bar_mpa;
  j["fea_runs"] = t.history.size();
  j["stop_reason"] = t.stop_reason;
  j["below_chi"] = t.risky_set_empty;
  j["peak_von_mises_mpa"] = a.peak_von_mises_mpa;
  j["peak_von_mises_with_contact_mpa"] = a.peak_von_mises_all_mpa;
  j["stiffness_n_per_mm"] = a.stiffness_n_per_mm;
  j["volume_mm3"] = t.solid.volume_mm3;
  j["weight_g"] = t.solid.weight_g;
  j["history"] = history;
  j["load"] = o.thickness.analysis.load_case ? json{{"load_case", o.thickness.analysis.load_case->source}}
                                             : json{{"three_point_n", o.thickness.analysis.three_point.load_n},
                                                    {"side", o.thickness.analysis.three_point.side}};
  j["fea_voxel_mm"] = o.thickness.analysis.voxel_size_mm;
  j["solid_voxel_mm"] = o.thickness.solid.voxel_size_mm;
  j["fea_backend"] = a.backend;
  if (l.uniform)
    j["uniform_same_peak"] = {{"thickness_mm", l.uniform->thickness_mm}, {"weight_g", l.uniform->solid.weight_g},
                              {"volume_mm3", l.uniform->solid.volume_mm3},
                              {"peak_von_mises_mpa", l.uniform->analysis.peak_von_mises_mpa},
                              {"fea_runs", l.uniform->solid_builds},
                              {"weight_saved", 1 - t.solid.weight_g / l.uniform->solid.weight_g}};
  const auto& s = l.pieces;
  j["pieces"] = {{"volume_a_mm3", s.volume_a}, {"volume_b_mm3", s.volume_b},
                 {"components_a", s.components_a}, {"components_b", s.components_b},
                 {"tie_hole_pairs", {s.tie_pairs_per_seam[0], s.tie_pairs_per_seam[1]}},
                 {"tie_hole_diameter_mm", o.split.tie_hole_diameter_mm}, {"tie_spacing_mm", o.split.tie_spacing_mm},
                 {"tie_edge_distance_mm", o.split.tie_edge_distance_mm}, {"split_angle_deg", o.split.angle_deg}};
  j["timings_s"] = {{"outer_surface", d.timings.outer_surface_s}, {"outer_thickness", d.timings.outer_thickness_s},
                    {"uniform_comparison", d.timings.uniform_s}, {"pieces", d.timings.split_s}};
  m["timings_s"] = {{"input", d.timings.input_s}, {"thermal", d.timings.thermal_s}, {"outer_surface", d.timings.outer_surface_s},
                    {"outer_thickness", d.timings.outer_thickness_s}, {"uniform_comparison", d.timings.uniform_s},
                    {"pieces", d.timings.split_s}, {"write", d.timings.write_s}, {"total", d.timings.total_s}};
  m["warnings"] = d.warnings;
  json outputs = json::array();
  for (const auto& f : outerLayerFolderFiles()) outputs.push_back((folder / f).string());
  m["outputs"] = outputs;
  return m;
}

}  // namespace castforge::design
