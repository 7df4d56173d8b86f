// metrics.json of a design (designMetrics) and the pattern figures it shares with castforge pattern.
#include <algorithm>
#include <cctype>
#include <cmath>
#include <optional>
#include <nlohmann/json.hpp>

#include "design/design.h"
#include "design/design_folder.h"
#include "design/folder_format.h"

namespace castforge::design {

namespace {

using json = nlohmann::json;

json vec(const Eigen::Vector3d& v) { return {v.x(), v.y(), v.z()}; }

/// The figures of one cast; coverage and E_T where the cast has a pattern of its own (E_T is negative
/// where C is: C of Eq. 2 ranges from -2 to 4).
json castFigures(std::optional<double> coverage, std::optional<double> E_T, const solid::CastSolidResult& q, const solid::CastAnalysis& a) {
  json j;
  if (coverage) j["coverage"] = *coverage;
  if (E_T) j["E_T"] = *E_T;
  j["weight_g"] = q.weight_g;
  j["volume_mm3"] = q.volume_mm3;
  j["peak_von_mises_mpa"] = a.peak_von_mises_mpa;
  j["peak_von_mises_with_contact_mpa"] = a.peak_von_mises_all_mpa;
  j["p99_9_von_mises_mpa"] = a.p999_von_mises_mpa;
  j["peak_displacement_mm"] = a.peak_displacement_mm;
  j["stiffness_n_per_mm"] = a.stiffness_n_per_mm;
  j["fea"] = {{"voxels", a.voxels}, {"dropped_voxels", a.dropped_voxels}, {"dofs", a.dofs},
              {"iterations", a.fea_iterations}, {"final_relative_residual", a.final_residual},
              {"backend", a.backend}, {"voxelize_s", a.voxelize_ms / 1000}, {"solve_s", a.solve_ms / 1000},
              {"model", a.assembly ? "assembly" : "one-piece"}};
  if (a.assembly)
    j["fea"]["assembly"] = {{"pins_joined", a.pins_joined}, {"pins_missed", a.pins_missed}, {"gap_voxels", a.gap_voxels},
                            {"joint_voxels", a.joint_voxels}, {"joint_peak_von_mises_mpa", a.joint_peak_von_mises_mpa}};
  json directions = json::array();
  for (const auto& d : a.directions)
    directions.push_back({{"angle_deg", d.angle_deg},
                          {"load_direction", vec(d.load_direction)},
                          {"peak_von_mises_mpa", d.peak_von_mises_mpa}, {"stiffness_n_per_mm", d.stiffness_n_per_mm},
                          {"iterations", d.fea_iterations}, {"load_centroid_mm", vec(d.load_centroid_mm)},
                          {"support_centroids_mm", {vec(d.support_centroids_mm[0]), vec(d.support_centroids_mm[1])}}});
  j["fea"]["directions"] = directions;
  return j;
}

std::string lowerCase(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return char(std::tolower(c)); });
  return s;
}

json regionName(const Input& input) {
  const auto* scan = std::get_if<ScanInput>(&input);
  if (!scan) return "sample";
  if (std::holds_alternative<AutoRegion>(scan->region)) return "auto";
  if (std::holds_alternative<WholeScan>(scan->region)) return "none";
  if (std::holds_alternative<MaskRegion>(scan->region)) return "mask";
  return "planes";
}

}  // namespace

json inputMetrics(const Input& input, const mesh::TriangleMesh& region, const std::string& region_report,
                  std::size_t region_openings, const std::string& scan_units, const std::vector<std::string>& scan_preparation,
                  const ThermalSummary& thermal) {
  const auto* sample_input = std::get_if<SampleInput>(&input);
  const auto* scan_input = std::get_if<ScanInput>(&input);
  return {{"sample", sample_input ? json(std::string(sample::bodyPartName(sample_input->part))) : json(nullptr)},
          {"mesh", scan_input ? json(scan_input->mesh.string()) : json(nullptr)},
          {"body_part", std::string(sample::bodyPartName(bodyPart(input)))},
          {"alpha", thermal.alpha},
          {"region", region_report.empty() ? regionName(input) : json(region_report)},
          {"units", scan_units.empty() ? json(nullptr) : json(scan_units)},
          {"scan_preparation", scan_preparation},
          {"openings", region_openings},
          {"vertices", region.vertexCount()},
          {"triangles", region.faceCount()},
          {"thermal", scan_input && scan_input->capture ? "capture" : "synthetic"},
          {"thermal_backend", thermal.backend},
          {"coverage_T", thermal.coverage_T},
          {"coverage_tau", thermal.coverage_tau}};
}

json patternMetrics(const pattern::PatternResult& r, const pattern::CellBand& band, double lambda) {
  const auto& e = r.energies;
  json history = json::array();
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
           {{"area_mm2", band.area_mm2},
            {"fraction", e.total_area > 0 ? band.area_mm2 / e.total_area : 0.0},
            {"vertices", band.surface.vertexCount()},
            {"triangles", band.surface.faceCount()},
            {"boundary_loops", band.boundary_loops},
            {"islands_dropped", band.islands_dropped},
            {"islands_area_mm2", band.islands_area_mm2}}},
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

namespace {

json warmingJson(const thermal::WarmingStats& s) {
  return {{"mean", s.mean}, {"p95", s.p95}, {"above_1c_fraction", s.above_1c_fraction}, {"area_mm2", s.area_mm2}};
}
json comfortFiguresJson(const thermal::ComfortFigures& f) {
  return {{"sensitive", warmingJson(f.sensitive)}, {"all", warmingJson(f.all)}};
}

}  // namespace

json comfortMetrics(const DesignResult::Comfort& c, const thermal::SkinUnderCastOptions& options) {
  json j{{"quantity", "theta - tau, degC (the predicted skin temperature under the cast above the neutral skin)"},
         {"conduction_length_mm", options.conduction_length_mm},
         {"optimized", comfortFiguresJson(c.optimized_figures)},
         {"uniform", c.uniform_figures ? comfortFiguresJson(*c.uniform_figures) : json(nullptr)}};
  return j;
}

json designMetrics(const DesignResult& r, const std::filesystem::path& folder) {
  const DesignJob& job = r.job;
  const solid::StructuralResult& structural = r.structural;
  const solid::StructuralOptions& so = job.structural;
  json metrics;
  metrics["format"] = kFolderFormat;
  metrics["kind"] = "design";
  metrics["input"] = inputMetrics(job.input, r.region, r.region_report, r.region_openings, r.scan_units, r.scan_preparation, r.thermal);
  metrics["options"] = {{"cells", job.pattern.initial_cells}, {"r_mm", job.pattern.band_width_mm}, {"lambda", job.pattern.lambda},
                        {"seed", job.pattern.seed}, {"t_min_mm", so.t_min_mm}, {"t_max_mm", so.t_max_mm},
                        {"delta_t_mm", so.delta_t_mm}, {"sigma_bar_mpa", structuralOptions(job).sigmaBar()},
                        {"risk_radius_mm", so.risk_radius_mm}, {"material", lowerCase(job.material.name)},
                        {"solid_voxel_mm", so.solid.voxel_size_mm}, {"fea_voxel_mm", so.analysis.voxel_size_mm},
                        {"load_n", so.analysis.three_point.load_n}, {"side", so.analysis.three_point.side},
                        {"direction_deg", so.analysis.three_point.direction_deg}, {"load_directions", so.analysis.load_directions},
                        {"load_case", so.analysis.load_case ? json(so.analysis.load_case->source) : json(nullptr)},
                        {"split_angle_deg", job.split.angle_deg}, {"seam_rim_mm", job.split.seam_rim_mm}};
  metrics["material"] = {{"name", job.material.name}, {"youngs_modulus_mpa", job.material.youngs_modulus_mpa},
                         {"poisson_ratio", job.material.poisson_ratio}, {"density_g_per_cm3", job.material.density_g_per_cm3},
                         {"yield_stress_mpa", job.material.yield_stress_mpa}};
  metrics["optimized"] = castFigures(r.optimized.energies.coveredFraction(), r.optimized.energies.E_T, structural.solid, structural.analysis);
  metrics["optimized"]["cells"] = r.optimized.cells_end;
  if (structural.one_piece)  // the same Q as one body: what the paper's analysis reports
    metrics["optimized"]["one_piece"] = {{"peak_von_mises_mpa", structural.one_piece->peak_von_mises_mpa},
                                         {"stiffness_n_per_mm", structural.one_piece->stiffness_n_per_mm},
                                         {"peak_displacement_mm", structural.one_piece->peak_displacement_mm},
                                         {"iterations", structural.one_piece->fea_iterations},
                                         {"solve_s", structural.one_piece->solve_ms / 1000}};
  metrics["optimized"]["solid"] = {{"closed", structural.solid.closed}, {"manifold", structural.solid.manifold},
                                   {"self_intersections_checked", structural.solid.self_intersections_checked},
                                   {"self_intersecting", structural.solid.self_intersecting},
                                   {"genus", structural.solid.genus}, {"triangles", structural.solid.solid.faceCount()}};
  metrics["optimized"]["thickness_mm"] = {{"min", *std::min_element(structural.thickness_mm.begin(), structural.thickness_mm.end())},
                                          {"max", *std::max_element(structural.thickness_mm.begin(), structural.thickness_mm.end())}};
  json baseline_trials = json::array();
  if (r.baseline)
    for (const auto& trial : r.baseline->history)
      baseline_trials.push_back({{"cells", trial.cells}, {"max_iterations", trial.max_iterations},
                                 {"covered_area_mm2", std::isnan(trial.covered_area_mm2) ? json(nullptr) : json(trial.covered_area_mm2)}});
  metrics["uniform_pattern"] = r.baseline ? json{{"coverage", r.baseline->pattern.energies.coveredFraction()},
                                                 {"E_T", r.baseline->pattern.energies.E_T},
                                                 {"cells", r.baseline->pattern.cells_end},
                                                 {"initial_cells", r.baseline->cells},
                                                 {"band_width_mm", r.baseline->band_width_mm},
                                                 {"lambda", 0},
                                                 {"tolerance_met", r.baseline->tolerance_met},
                                                 {"trials", baseline_trials}}
                                          : json(nullptr);
  metrics["uniform_thickness"] = castFigures(std::nullopt, std::nullopt, r.uniform.solid, r.uniform.analysis);
  metrics["uniform_thickness"]["thickness_mm"] = r.uniform.thickness_mm;
  metrics["uniform_thickness"]["weight_error"] = r.uniform.weight_error;
  json history = json::array();
  for (const auto& h : structural.history)
    history.push_back({{"iteration", h.iteration}, {"t_min_mm", h.t_min_mm}, {"t_max_mm", h.t_max_mm}, {"t_mean_mm", h.t_mean_mm},
                       {"weight_g", h.weight_g}, {"peak_von_mises_mpa", h.peak_von_mises_mpa},
                       {"stiffness_n_per_mm", h.stiffness_n_per_mm}, {"risky_vertices", h.risky_vertices},
                       {"risky_voxels", h.risky_voxels}, {"fea_iterations", h.fea_iterations},
                       {"solid_s", h.solid_ms / 1000}, {"fea_s", h.fea_ms / 1000}});
  metrics["structural"] = {{"iterations", structural.history.size()},
                           {"risky_set_empty", structural.risky_set_empty},
                           {"stop_reason", structural.stop_reason},
                           {"sigma_bar_mpa", structural.sigma_bar_mpa},
                           {"history", history}};
  metrics["pattern"] = patternMetrics(r.optimized, r.band, job.pattern.lambda);
  metrics["comfort"] = comfortMetrics(r.comfort, job.comfort);
  const auto& halves = r.halves;
  int slots_a = 0, slots_b = 0;
  json slot_places = json::array();
  for (const auto& slot : halves.strap_slots) {
    (slot.half == 'A' ? slots_a : slots_b) += 1;
    slot_places.push_back({{"half", std::string(1, slot.half)}, {"seam", slot.seam}, {"end", slot.end}});
  }
  double boss_max = 0;
  std::size_t boss_vertices = 0;
  for (const double t : r.fixing_thickness_mm)
    if (t > 0) boss_max = std::max(boss_max, t), ++boss_vertices;
  metrics["halves"] = {{"pins", halves.pins}, {"pins_per_seam", {halves.pins_per_seam[0], halves.pins_per_seam[1]}},
                       {"slots", halves.slots}, {"slots_a", slots_a}, {"slots_b", slots_b}, {"fixing_sites", r.fixing_sites.size()}, {"volume_a_mm3", halves.volume_a}, {"volume_b_mm3", halves.volume_b},
                       {"triangles_a", halves.half_a.faceCount()}, {"triangles_b", halves.half_b.faceCount()},
                       {"plane_normal", vec(halves.plane_normal)}, {"strap_slots", slot_places},
                       {"components_a", halves.components_a}, {"components_b", halves.components_b}, {"moved_pieces", halves.moved_pieces},
                       {"pin_bosses", {{"band_vertices", boss_vertices}, {"max_thickness_mm", boss_max}}}};
  metrics["backend"] = r.optimized.backend;
  metrics["device"] = r.thermal.device;
  json outputs = json::array();
  for (const auto& f : designFolderFiles(r)) outputs.push_back((folder / f).string());
  metrics["outputs"] = outputs;
  metrics["warnings"] = r.warnings;
  const Timings& t = r.timings;
  metrics["timings_s"] = {{"input", t.input_s}, {"thermal", t.thermal_s}, {"pattern", t.pattern_s},
                          {"uniform_pattern", t.uniform_pattern_s}, {"structural", t.structural_s},
                          {"uniform_thickness", t.uniform_thickness_s}, {"solid_check", t.solid_check_s},
                          {"split", t.split_s}, {"fields", t.fields_s}, {"comfort", t.comfort_s}, {"write", t.write_s}, {"total", t.total_s}};
  return metrics;
}

}  // namespace castforge::design
