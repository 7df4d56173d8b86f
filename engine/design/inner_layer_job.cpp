// The inner-layer job: the swollen limb's cast region (prepareRegionGeometry), S_n, the stage
// inner::buildInnerLayer, and the inner-layer folder with its metrics.json.
#include "design/inner_layer_job.h"

#include <tbb/parallel_invoke.h>

#include <algorithm>
#include <cmath>
#include <nlohmann/json.hpp>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/text.h"
#include "core/timer.h"
#include "design/folder_format.h"
#include "inner/layout_files.h"
#include "mesh/limb_axis.h"
#include "mesh/mesh_io.h"
#include "mesh/scan_preparation.h"

namespace castforge::design {

namespace fs = std::filesystem;
using json = nlohmann::json;

void validate(const InnerLayerJob& job) {
  try {
    inner::validate(job.inner, "inner");
    inner::validate(job.normal.profile, "normal.profile");
    inner::validate(job.normal.registration, "normal.registration");
    if (job.normal.scan) mesh::checkLimbUnits(job.normal.units, "normal.units");
  } catch (const InputError& e) {
    throw InputError(job.source + ": " + e.what());
  }
}

InnerLayerDesign runInnerLayer(const InnerLayerJob& job, const Progress& progress) {
  validate(job);
  return runInnerLayer(job, prepareRegionGeometry(job.input, progress), progress);
}

InnerLayerDesign runInnerLayer(const InnerLayerJob& job, PreparedRegion prepared, const Progress& progress) {
  const Timer total;
  validate(job);
  InnerLayerDesign d;
  d.job = job;
  d.prepared = std::move(prepared);
  d.warnings = d.prepared.warnings;
  d.timings.input_s = d.prepared.input_s;
  const mesh::TriangleMesh& region = d.prepared.region;
  const mesh::LimbAxis axis = mesh::limbAxis(region);
  Timer lap;
  reportProgress(progress, "normal shape", 0);
  if (job.normal.scan) {
    const std::string name = job.normal.scan->string();
    mesh::LimbUnits units;
    mesh::TriangleMesh scan = mesh::readLimbMesh(*job.normal.scan, job.normal.units, "normal.units", &units);
    if (units.guessed) d.warnings.push_back("normal scan units: " + units.warning);
    // Repaired (orientation, fragments, holes) but not remeshed: S_n is only a target for closest points.
    mesh::ScanPreparationOptions preparation;
    preparation.remesh = false;
    preparation.progress = progress;
    mesh::prepareScan(scan, preparation, name);
    d.registration = inner::registerNormalScan(region, axis, std::move(scan), job.normal.registration);
    d.normal_surface = d.registration->normal;
    if (d.registration->anchor_rms_mm > 2.0)
      d.warnings.push_back("normal scan: the cast ends register only within " + formatNumber(d.registration->anchor_rms_mm) +
                           " mm RMS (is it the same patient's limb, and the counterpart side unless --normal-same-side?)");
  } else {
    d.normal_surface = inner::swellAlongNormals(region, axis, job.normal.profile, -1.0);
    d.warnings.push_back("normal shape: predicted from the swollen scan (" + formatNumber(100 * job.normal.profile.peak_fraction) +
                         " % less circumference at " + formatNumber(job.normal.profile.peak_position) +
                         " of the length, fading to the ends), not measured");
  }
  d.timings.normal_s = lap.lap();
  inner::InnerLayerOptions options = job.inner;
  options.progress = progress;
  d.layer = inner::buildInnerLayer(region, axis, d.normal_surface, options);
  for (const std::string& w : d.layer.warnings) d.warnings.push_back(w);
  d.timings.inner_s = lap.lap();
  d.timings.total_s = total.seconds();
  return d;
}

std::vector<std::string> innerLayerFolderFiles() {
  return {files::kInnerLayoutSvg, files::kInnerLayoutDxf, files::kInnerSheet,         files::kInnerSwollen,
          files::kInnerNormal,    files::kInnerFlat,      files::kInnerNormalSurface, files::kMetrics};
}

void writeInnerLayerFolder(InnerLayerDesign& d, const fs::path& folder) {
  OutputFolder out(folder);
  writeInnerLayerFolder(d, out);
}

void writeInnerLayerFolder(InnerLayerDesign& d, OutputFolder& out) {
  writeInnerLayerFiles(d, out);
  const std::string text = innerLayerMetrics(d, out.target()).dump(2);
  writeFileAtomically(out.staging() / files::kMetrics, [&](std::ostream& os) { os << text << "\n"; });
  out.commit();
}

void writeInnerLayerFiles(InnerLayerDesign& d, OutputFolder& folder) {
  const Timer timer;
  const fs::path& out = folder.staging();
  const inner::InnerLayer& l = d.layer;
  const mesh::TriangleMesh swollen = inner::deployedMesh(l.linkage, l.on_swollen.joints, l.expansion_swollen);
  const mesh::TriangleMesh normal = inner::deployedMesh(l.linkage, l.on_normal.joints, l.expansion_normal);
  std::vector<Eigen::Vector3d> flat_joints(l.planar.joints.size());
  for (std::size_t j = 0; j < flat_joints.size(); ++j) flat_joints[j] = {l.planar.joints[j].x(), l.planar.joints[j].y(), 0.0};
  // The flat sheet's linkage: its rigid triangles only (the openings are what is cut away).
  mesh::TriangleMesh flat;
  flat.positions = flat_joints;
  flat.triangles = l.linkage.triangles;
  tbb::parallel_invoke([&] { inner::writeLayoutSvg(l.sheet, out / files::kInnerLayoutSvg); },
                       [&] { inner::writeLayoutDxf(l.sheet, out / files::kInnerLayoutDxf); },
                       [&] { mesh::writeMesh(out / files::kInnerSheet, l.sheet.solid); },
                       [&] {
                         mesh::writeMesh(out / files::kInnerSwollen, swollen);
                         mesh::writeMesh(out / files::kInnerNormal, normal);
                         mesh::writeMesh(out / files::kInnerFlat, flat);
                         mesh::writeMesh(out / files::kInnerNormalSurface, d.normal_surface);
                       });
  d.timings.write_s = timer.seconds();
  d.timings.total_s += d.timings.write_s;
}

namespace {
// Each outline's length in the order the SVG and DXF list them, to 1e-4 mm (what a reader checks).
json outlineLengths(const inner::Sheet& sheet) {
  json lengths = json::array();
  for (const auto& o : sheet.outlines) lengths.push_back(std::round(o.length_mm * 1e4) / 1e4);
  return lengths;
}
}  // namespace

json innerLayerJson(const InnerLayerDesign& d) {
  const inner::InnerLayer& l = d.layer;
  const inner::InnerLayerOptions& o = d.job.inner;
  json j;
  j["linkages"] = l.linkage.triangles.size();
  j["resolution"] = {{"columns", l.linkage.columns}, {"rows", l.linkage.rows}};
  j["joints"] = l.linkage.joints.size();
  j["openings"] = l.linkage.openings.size();
  j["edge_mm"] = o.linkage.edge_mm;
  j["lattice_edge_mm"] = {{"min", l.linkage.min_edge_mm}, {"max", l.linkage.max_edge_mm}, {"planar", l.linkage.planar_edge_mm}};
  j["expansion_ratio_swollen"] = {{"min", l.expansion_swollen_range.min}, {"max", l.expansion_swollen_range.max}};
  j["expansion_ratio_normal"] = {{"min", l.expansion_normal_range.min}, {"max", l.expansion_normal_range.max}};
  j["in_tension"] = l.in_tension;
  j["edge_length_error_max"] = l.edge_length_error_max;
  j["edge_length_error"] = {{"swollen", l.on_swollen.edge_error_max}, {"normal", l.on_normal.edge_error_max}, {"flat", l.planar.edge_error_max}};
  j["layout_overlaps"] = l.planar.overlaps;
  j["distance_to_swollen_mm"] = {{"mean", l.on_swollen.distance_mean_mm}, {"max", l.on_swollen.distance_max_mm}};
  j["distance_to_normal_mm"] = {{"mean", l.on_normal.distance_mean_mm}, {"max", l.on_normal.distance_max_mm}};
  j["end_joints_off_the_ends_mm"] = {{"swollen", l.on_swollen.end_distance_max_mm}, {"normal", l.on_normal.end_distance_max_mm}};
  j["flattening"] = {{"method", "boundary first flattening, free boundary (u = 0 on it)"},
                     {"angle_distortion_mean_deg", l.flattening.angle_distortion_mean_deg},
                     {"angle_distortion_max_deg", l.flattening.angle_distortion_max_deg},
                     {"scale", {{"min", l.flattening.scale_min}, {"max", l.flattening.scale_max}}},
                     {"flipped_faces", l.flattening.flipped_faces},
                     {"seam_length_mismatch_mm", l.flattening.seam_length_mismatch_mm}};
  j["seam"] = {{"seam", o.seam.seam}, {"angle_deg", o.seam.angle_deg}, {"length_mm", l.cut.seam_length_mm},
               {"max_plane_distance_mm", l.cut.seam_max_plane_distance_mm}, {"openings_passed", l.cut.openings}};
  j["weights"] = {{"swollen", {{"expand", o.swollen.expand_weight}, {"equi", o.swollen.equi_weight}, {"design", o.swollen.design_weight},
                               {"boundary", o.swollen.boundary_weight}}},
                  {"normal", {{"design", o.normal.design_weight}, {"edge", o.normal.edge_weight}}}};
  json solves = json::array();
  for (const auto* dep : {&l.on_swollen, &l.on_normal})
    for (const auto& s : dep->solves)
      solves.push_back({{"iterations", s.iterations}, {"last_move_mm", s.last_move_mm}, {"backend", s.backend}, {"s", s.ms / 1000},
                        {"projection_s", s.projection_ms / 1000}});
  j["solves"] = solves;
  j["normal_rigid_solve"] = {{"iterations", l.on_normal.rigid_iterations}, {"final_penalty", l.on_normal.rigid_penalty},
                        {"edge_error_before", l.on_normal.edge_error_after_solve}};
  j["planar"] = {{"method", l.planar.method},          {"feasible", l.planar.feasible},
                 {"min_angle_deg", l.planar.min_angle_deg_used}, {"angle_reductions", l.planar.angle_reductions},
                 {"max_violation", l.planar.max_violation}, {"iterations", l.planar.iterations},
                 {"min_expansion_ratio", o.planar.min_expansion_ratio}};
  j["sheet"] = {{"parts", l.sheet.parts},
                {"outlines", l.sheet.outlines.size()},
                {"stitch_holes", l.sheet.stitch_holes},
                {"area_mm2", l.sheet.area_mm2},
                {"size_mm", {l.sheet.max.x() - l.sheet.min.x(), l.sheet.max.y() - l.sheet.min.y()}},
                {"thickness_mm", o.sheet.thickness_mm},
                {"joint_disk_radius_mm", o.sheet.joint_disk_radius_mm},
                {"border_width_mm", o.sheet.border_width_mm},
                {"outline_lengths_mm", outlineLengths(l.sheet)}};
  j["timings_s"] = {{"inner", l.timings.total_s},      {"cut", l.timings.cut_s},       {"flatten", l.timings.flatten_s},
                    {"linkage", l.timings.linkage_s},  {"swollen", l.timings.swollen_s}, {"normal", l.timings.normal_s},
                    {"planar", l.timings.planar_s},    {"sheet", l.timings.sheet_s}};
  return j;
}

json innerLayerMetrics(const InnerLayerDesign& d, const fs::path& folder) {
  json m;
  m["format"] = kFolderFormat;
  m["kind"] = "inner-layer";
  const PreparedRegion& p = d.prepared;
  json input = inputMetrics(d.job.input, p.region, p.region_report, p.region_openings, p.scan_units, p.scan_preparation, p.thermal);
  for (const char* thermal_key : {"alpha", "thermal", "thermal_backend", "coverage_T", "coverage_tau"}) input.erase(thermal_key);
  m["input"] = input;  // the inner layer uses no thermal fields
  json normal;
  if (d.registration) {
    normal = {{"source", "scan"},
              {"scan", d.job.normal.scan->string()},
              {"mirrored", d.registration->mirrored},
              {"registration", {{"method", "ICP on the cast ends"}, {"anchor_rms_mm", d.registration->anchor_rms_mm},
                                {"anchor_max_mm", d.registration->anchor_max_mm}, {"anchors", d.registration->anchors},
                                {"iterations", d.registration->iterations}, {"start", d.registration->start},
                                {"anchor_mm", d.job.normal.registration.anchor_mm}}}};
  } else {
    normal = {{"source", "predicted"},
              {"profile", {{"peak_fraction", d.job.normal.profile.peak_fraction}, {"peak_position", d.job.normal.profile.peak_position}}}};
  }
  m["normal"] = normal;
  m["inner"] = innerLayerJson(d);
  m["timings_s"] = {{"input", d.timings.input_s}, {"normal", d.timings.normal_s}, {"inner", d.timings.inner_s},
                    {"write", d.timings.write_s}, {"total", d.timings.total_s}};
  m["warnings"] = d.warnings;
  json outputs = json::array();
  for (const auto& f : innerLayerFolderFiles()) outputs.push_back((folder / f).string());
  m["outputs"] = outputs;
  return m;
}

}  // namespace castforge::design
