// castforge design: parses the job (file and flags) into an engine DesignJob, runs
// design::runDesign with a progress line, writes the design folder and prints the summary table.
// The pipeline, its rules and the folder format live in engine/design (docs/design-job.md).
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <optional>
#include <sstream>

#include "commands.h"
#include "core/error.h"
#include "core/output_folder.h"
#include "design/design.h"
#include "design/design_folder.h"
#include "design/design_job.h"
#include "design/inner_layer_job.h"
#include "design/outer_layer_job.h"
#include "design/two_layer_job.h"
#include "gpu/backend.h"
#include "fea/load_case.h"
#include "fea/material.h"
#include "inner/normal_shape.h"
#include "mesh/limb_axis.h"
#include "mesh/mesh_io.h"
#include "sample/body_part.h"

namespace castforge::cli {

namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

/// Stage name, percentage and elapsed time: one rewritten line on a terminal, a plain line per stage
/// (and per quarter) otherwise.
class ProgressPrinter {
 public:
  explicit ProgressPrinter(std::string command = "design")
      : command_(std::move(command)), terminal_(isatty(STDERR_FILENO) != 0), start_(Clock::now()) {}
  ~ProgressPrinter() { finishLine(); }
  Progress callback() {
    return [this](std::string_view stage, double fraction) {
      report(stage, fraction);
      return !interruptRequested();  // Ctrl-C / SIGTERM: the stage throws Cancelled, the folder stays
    };
  }
  void report(std::string_view stage, double fraction) {
    const int percent = int(std::clamp(fraction, 0.0, 1.0) * 100);
    char line[160];
    std::snprintf(line, sizeof line, "castforge %s: %-28.*s %3d%%  %6.1f s", command_.c_str(), int(stage.size()), stage.data(), percent,
                  std::chrono::duration<double>(Clock::now() - start_).count());
    if (terminal_) {
      std::fprintf(stderr, "\r%s", line);
      std::fflush(stderr);
      open_ = true;
    } else if (stage != last_stage_ || percent / 25 != last_quarter_) {
      std::fprintf(stderr, "%s\n", line);
    }
    last_stage_ = std::string(stage);
    last_quarter_ = percent / 25;
  }
  void finishLine() {
    if (open_) std::fprintf(stderr, "\n");
    open_ = false;
  }

 private:
  std::string command_;
  bool terminal_, open_ = false;
  Clock::time_point start_;
  std::string last_stage_;
  int last_quarter_ = -1;
};

std::string summary(const design::DesignResult& r, const fs::path& out) {
  std::ostringstream s;
  const auto files = design::designFolderFiles(r);
  s << "wrote " << out.string() << ": ";
  for (std::size_t i = 0; i < files.size(); ++i) s << (i ? ", " : "") << files[i];
  s << "\n";
  char line[512];
  s << "                      coverage      E_T   weight g  peak MPa  stiffness N/mm"
    << (r.structural.analysis.assembly ? "   (FEA: the two halves joined at the pins)" : "   (FEA: one piece)") << "\n";
  std::snprintf(line, sizeof line, "  optimized           %8.3f %8.0f %10.1f %9.2f %15.0f\n", r.optimized.energies.coveredFraction(),
                r.optimized.energies.E_T, r.structural.solid.weight_g, r.structural.analysis.peak_von_mises_mpa,
                r.structural.analysis.stiffness_n_per_mm);
  s << line;
  if (r.baseline) {
    std::snprintf(line, sizeof line, "  uniform pattern     %8.3f %8.0f\n", r.baseline->pattern.energies.coveredFraction(),
                  r.baseline->pattern.energies.E_T);
    s << line;
  }
  std::snprintf(line, sizeof line, "  uniform thickness   %8s %8s %10.1f %9.2f %15.0f   (t = %.2f mm)\n", "", "", r.uniform.solid.weight_g,
                r.uniform.analysis.peak_von_mises_mpa, r.uniform.analysis.stiffness_n_per_mm, r.uniform.thickness_mm);
  s << line;
  if (const auto& one = r.structural.one_piece) {
    std::snprintf(line, sizeof line, "  optimized, 1 piece  %8s %8s %10s %9.2f %15.0f   (the halves as one body, for comparison)\n", "", "", "",
                  one->peak_von_mises_mpa, one->stiffness_n_per_mm);
    s << line;
  }
  if (const auto& dirs = r.structural.analysis.directions; dirs.size() > 1) {
    // The envelope's parts: each rig direction about the limb axis, the optimized cast.
    s << "  load directions    ";
    for (const auto& d : dirs) {
      std::snprintf(line, sizeof line, " %g deg: %.2f MPa, %.0f N/mm;", d.angle_deg, d.peak_von_mises_mpa, d.stiffness_n_per_mm);
      s << line;
    }
    s << " (peak and stiffness above: the envelope)\n";
  }
  if (const auto* scan = std::get_if<design::ScanInput>(&r.job.input); scan && scan->synthetic_thermal)
    s << "  temperatures        synthetic (--thermal synthetic): not measured on this patient\n";
  const auto& t = r.structural.thickness_mm;
  std::snprintf(line, sizeof line, "  thickness %.2f..%.2f mm after %zu FEA runs (%s); %d pins, %d strap slots; %.1f s\n",
                *std::min_element(t.begin(), t.end()), *std::max_element(t.begin(), t.end()), r.structural.history.size(),
                r.structural.stop_reason.c_str(), r.halves.pins, r.halves.slots, r.timings.total_s);
  s << line;
  return s.str();
}

/// The command line's flags; each one given overrides the job file's field.
struct Flags {
  std::string job_file;
  std::optional<std::string> sample, mesh, units, body_part, capture, thermal, region, output, material, side, load_case, fea_model;
  std::optional<std::size_t> cells, triangles;
  std::optional<double> r, lambda, t_min, t_max, delta_t, sigma_bar, safety_factor, load_n, split_angle, solid_voxel, fea_voxel;
  std::optional<uint64_t> seed;
  std::optional<int> structural_iterations, load_directions;
  std::optional<std::string> cast;
  // castforge outer-layer (and design --cast two-layer)
  std::optional<int> sites, cvt_iterations;
  std::optional<std::string> cvt, backend;
  std::optional<std::size_t> faces;
  std::optional<double> offset, tie_spacing, tie_diameter;
  bool no_uniform = false;
  // castforge inner-layer (and design --cast two-layer)
  std::optional<std::string> normal, normal_units;
  bool predict_normal = false, normal_same_side = false;
  std::optional<double> edge_mm, swelling, swelling_at, tension_margin;
  std::optional<int> seam;
};

design::Region regionFlag(const std::string& text) {
  if (text == "auto") return design::AutoRegion{};
  if (text == "none") return design::WholeScan{};
  design::PlaneRegion planes;
  std::stringstream list(text);
  std::string plane;
  while (std::getline(list, plane, ';'))
    if (!plane.empty()) planes.planes.push_back(parsePlane(plane));
  return planes;
}

/// The input flags (--sample, --triangles, --mesh, --body-part, --units, --capture, --thermal,
/// --region) applied to an input (a job file's, or the default sample).
void applyInputFlags(const Flags& f, design::Input& input) {
  auto set = [](auto& field, const auto& flag) {
    if (flag) field = *flag;
  };
  if (f.sample) input = design::SampleInput{.part = sample::parseBodyPart(*f.sample)};
  if (f.mesh) {
    design::ScanInput scan;
    if (const auto* from_file = std::get_if<design::ScanInput>(&input)) scan = *from_file;
    scan.mesh = *f.mesh;
    input = scan;
  }
  if (auto* s = std::get_if<design::SampleInput>(&input)) {
    set(s->triangles, f.triangles);
    if (f.body_part || f.capture || f.thermal || f.region || f.units)
      throw InputError("--body-part, --units, --capture, --thermal and --region are for --mesh; a sample brings its own");
  } else if (auto* scan = std::get_if<design::ScanInput>(&input)) {
    if (f.triangles) throw InputError("--triangles is for --sample");
    if (f.body_part) scan->part = sample::parseBodyPart(*f.body_part);
    if (f.units) {
      mesh::checkLimbUnits(*f.units, "--units");
      scan->units = *f.units;
    }
    if (f.capture && f.thermal && *f.thermal == "synthetic")
      throw InputError("--capture " + *f.capture + " contradicts --thermal synthetic (give one of them)");
    if (f.thermal && *f.thermal != "synthetic" && *f.thermal != "capture")
      throw InputError("--thermal " + *f.thermal + ": must be synthetic or capture");
    if (f.thermal && *f.thermal == "synthetic") scan->capture.reset(), scan->synthetic_thermal = true;
    if (f.capture) scan->capture = fs::path(*f.capture), scan->synthetic_thermal = false;
    if (f.thermal && *f.thermal == "capture" && !scan->capture) throw InputError("--thermal capture needs --capture capture.json");
    if (f.region) scan->region = regionFlag(*f.region);
  }
}

design::DesignJob jobFrom(const Flags& f) {
  design::DesignJob job = f.job_file.empty() ? design::DesignJob{} : design::readDesignJob(f.job_file);
  auto set = [](auto& field, const auto& flag) {
    if (flag) field = *flag;
  };
  applyInputFlags(f, job.input);
  if (f.output) job.output = *f.output;
  set(job.pattern.initial_cells, f.cells);
  set(job.pattern.band_width_mm, f.r);
  set(job.pattern.lambda, f.lambda);
  set(job.pattern.seed, f.seed);
  auto& s = job.structural;
  set(s.t_min_mm, f.t_min);
  set(s.t_max_mm, f.t_max);
  set(s.delta_t_mm, f.delta_t);
  if (f.sigma_bar) s.sigma_bar_mpa = *f.sigma_bar;
  set(s.safety_factor, f.safety_factor);
  set(s.max_iterations, f.structural_iterations);
  if (f.material) job.material = fea::materialPreset(fea::parseMaterialPreset(*f.material, "--material"));
  set(s.solid.voxel_size_mm, f.solid_voxel);
  set(s.analysis.voxel_size_mm, f.fea_voxel);
  set(s.analysis.three_point.load_n, f.load_n);
  set(s.analysis.three_point.side, f.side);
  set(s.analysis.load_directions, f.load_directions);
  if (f.load_case) {
    if (f.load_n || f.side || f.load_directions)
      throw InputError("--load-n, --side and --load-directions set the 3-point preset, which --load-case replaces");
    s.analysis.load_case = fea::readLoadCase(*f.load_case);
  }
  set(job.split.angle_deg, f.split_angle);
  if (f.fea_model) job.analyse_assembly = design::parseAnalysisModel(*f.fea_model, "--fea-model");
  return job;
}

/// The outer-layer job of the flags (castforge outer-layer, design --cast two-layer).
design::OuterLayerJob outerJobFrom(const Flags& f) {
  design::OuterLayerJob job;
  applyInputFlags(f, job.input);
  auto set = [](auto& field, const auto& flag) {
    if (flag) field = *flag;
  };
  if (f.material) job.material = fea::materialPreset(fea::parseMaterialPreset(*f.material, "--material"));
  job.outer = outer::outerLayerOptions(job.material);
  auto& o = job.outer;
  if (f.output) job.output = *f.output;
  set(o.cvt.sites, f.sites);
  set(o.cvt.max_iterations, f.cvt_iterations);
  if (f.cvt) o.cvt.method = outer::parseCvtMethod(*f.cvt, "--cvt");
  if (f.backend) o.cvt.backend = gpu::parseBackend(*f.backend, "--backend");
  set(o.cvt.seed, f.seed);
  set(o.hollowing.border_mm, f.r);
  set(o.surface.offset_mm, f.offset);
  set(o.surface.target_faces, f.faces);
  set(o.thickness.t_max_mm, f.t_max);
  set(o.thickness.t_min_mm, f.t_min);
  set(o.thickness.delta_t_mm, f.delta_t);
  if (f.sigma_bar) o.thickness.sigma_bar_mpa = *f.sigma_bar;
  set(o.thickness.safety_factor, f.safety_factor);
  set(o.thickness.max_iterations, f.structural_iterations);
  set(o.thickness.solid.voxel_size_mm, f.solid_voxel);
  set(o.thickness.analysis.voxel_size_mm, f.fea_voxel);
  set(o.thickness.analysis.three_point.load_n, f.load_n);
  set(o.thickness.analysis.three_point.side, f.side);
  if (f.load_case) {
    if (f.load_n || f.side) throw InputError("--load-n and --side set the 3-point preset, which --load-case replaces");
    o.thickness.analysis.load_case = fea::readLoadCase(*f.load_case);
  }
  if (f.load_directions) throw InputError("--load-directions is for castforge design (the outer layer takes one rig or a load case)");
  set(o.split.angle_deg, f.split_angle);
  set(o.split.tie_spacing_mm, f.tie_spacing);
  set(o.split.tie_hole_diameter_mm, f.tie_diameter);
  o.compare_uniform = !f.no_uniform;
  if (f.cells || f.lambda || f.fea_model)
    throw InputError("--cells, --lambda and --fea-model are paper 1's pattern and assembly options; the outer layer takes --sites, --r");
  return job;
}

std::string outerSummary(const design::OuterLayerDesign& d, const fs::path& out) {
  std::ostringstream s;
  const auto& l = d.layer;
  const auto& t = l.thickness;
  s << "wrote " << out.string() << ": ";
  const auto files = design::outerLayerFolderFiles();
  for (std::size_t i = 0; i < files.size(); ++i) s << (i ? ", " : "") << files[i];
  s << "\n";
  char line[512];
  std::snprintf(line, sizeof line, "  surface   %zu sites, %d CVT iterations (%s), %zu holes, %zu cells left solid; S_o %zu faces; %.1f s\n",
                l.cvt.sites.size(), l.cvt.iterations, l.cvt.stop_reason.c_str(), l.hollowed.holes, l.hollowed.solid_cells,
                l.offset.surface.faceCount(), d.timings.outer_surface_s);
  s << line;
  s << "                      thickness mm   weight g  peak MPa  stiffness N/mm\n";
  const auto [lo, hi] = std::minmax_element(t.thickness_mm.begin(), t.thickness_mm.end());
  std::snprintf(line, sizeof line, "  optimized           %5.2f..%5.2f %10.1f %9.2f %15.0f   (%zu FEA runs: %s; chi %.0f MPa)\n", *lo, *hi,
                t.solid.weight_g, t.analysis.peak_von_mises_mpa, t.analysis.stiffness_n_per_mm, t.history.size(),
                t.stop_reason.c_str(), t.sigma_bar_mpa);
  s << line;
  if (l.uniform) {
    std::snprintf(line, sizeof line, "  uniform, same peak  %12.2f %10.1f %9.2f %15.0f\n", l.uniform->thickness_mm, l.uniform->solid.weight_g,
                  l.uniform->analysis.peak_von_mises_mpa, l.uniform->analysis.stiffness_n_per_mm);
    s << line;
  }
  if (const auto* scan = std::get_if<design::ScanInput>(&d.job.input); scan && scan->synthetic_thermal)
    s << "  temperatures        synthetic (--thermal synthetic): not measured on this patient\n";
  std::snprintf(line, sizeof line, "  pieces    %d + %d cable-tie hole pairs along the two seams; %.1f s in all\n",
                l.pieces.tie_pairs_per_seam[0], l.pieces.tie_pairs_per_seam[1], d.timings.total_s);
  s << line;
  return s.str();
}

/// The inner-layer job of the flags (castforge inner-layer, design --cast two-layer).
design::InnerLayerJob innerJobFrom(const Flags& f) {
  design::InnerLayerJob job;
  applyInputFlags(f, job.input);
  auto set = [](auto& field, const auto& flag) {
    if (flag) field = *flag;
  };
  if (f.output) job.output = *f.output;
  if (f.normal && f.predict_normal) throw InputError("--normal " + *f.normal + " and --predict-normal: give one of them");
  if (!f.normal && !f.predict_normal)
    throw InputError("the inner layer needs the normal shape: --normal SCAN (the healthy limb) or --predict-normal");
  if (f.normal) job.normal.scan = fs::path(*f.normal);
  if ((f.normal_units || f.normal_same_side) && !f.normal) throw InputError("--normal-units and --normal-same-side are for --normal SCAN");
  if ((f.swelling || f.swelling_at) && !f.predict_normal) throw InputError("--swelling and --swelling-at shape --predict-normal");
  set(job.normal.units, f.normal_units);
  job.normal.registration.mirror = !f.normal_same_side;
  set(job.normal.profile.peak_fraction, f.swelling);
  set(job.normal.profile.peak_position, f.swelling_at);
  set(job.inner.linkage.edge_mm, f.edge_mm);
  set(job.inner.seam.seam, f.seam);
  set(job.inner.seam.angle_deg, f.split_angle);
  set(job.inner.planar.min_expansion_ratio, f.tension_margin);
  if (f.backend) job.inner.backend = gpu::parseBackend(*f.backend, "--backend");
  return job;
}

std::string innerSummary(const design::InnerLayerDesign& d) {
  std::ostringstream s;
  const auto& l = d.layer;
  char line[512];
  if (d.registration) {
    std::snprintf(line, sizeof line, "  normal    %s, %sregistered on the cast ends: %.2f mm RMS, %.2f mm max over %zu points\n",
                  d.job.normal.scan->string().c_str(), d.registration->mirrored ? "mirrored, " : "", d.registration->anchor_rms_mm,
                  d.registration->anchor_max_mm, d.registration->anchors);
  } else {
    std::snprintf(line, sizeof line, "  normal    predicted: %.0f %% less circumference at %.2f of the length, fading to both ends\n",
                  100 * d.job.normal.profile.peak_fraction, d.job.normal.profile.peak_position);
  }
  s << line;
  std::snprintf(line, sizeof line,
                "  linkage   %d x %d lattice (edges %.1f..%.1f mm on the limb), %zu triangles, %zu openings; BFF angle distortion %.2f deg mean\n",
                l.linkage.columns, l.linkage.rows, l.linkage.min_edge_mm, l.linkage.max_edge_mm, l.linkage.triangles.size(),
                l.linkage.openings.size(), l.flattening.angle_distortion_mean_deg);
  s << line;
  std::snprintf(line, sizeof line, "  tension   expansion ratio on the swollen limb %.4f..%.4f, on the normal one %.4f..%.4f: %s\n",
                l.expansion_swollen_range.min, l.expansion_swollen_range.max, l.expansion_normal_range.min, l.expansion_normal_range.max,
                l.in_tension ? "every opening in tension on both" : "NOT in tension everywhere");
  s << line;
  std::snprintf(line, sizeof line,
                "  accuracy  triangle edges within %.3f %% of L3D(S); %zu overlaps in the sheet; %.3f / %.3f mm mean distance to S / S_n\n",
                100 * l.edge_length_error_max, l.planar.overlaps, l.on_swollen.distance_mean_mm, l.on_normal.distance_mean_mm);
  s << line;
  std::snprintf(line, sizeof line, "  sheet     %zu part(s), %zu outlines, %zu stitch holes, %.0f x %.0f mm, %.1f mm thick; %.1f s\n", l.sheet.parts,
                l.sheet.outlines.size(), l.sheet.stitch_holes, l.sheet.max.x() - l.sheet.min.x(), l.sheet.max.y() - l.sheet.min.y(),
                d.job.inner.sheet.thickness_mm, l.timings.total_s);
  s << line;
  return s.str();
}

void runInnerLayerCommand(const Flags& f) {
  design::InnerLayerJob job = innerJobFrom(f);
  design::validate(job);
  if (job.output.empty()) throw InputError("-o OUT: the output folder is required");
  OutputFolder folder(job.output);
  design::InnerLayerDesign d;
  {
    ProgressPrinter printer("inner-layer");
    d = design::runInnerLayer(job, printer.callback());
  }
  for (const auto& line : d.prepared.scan_preparation) std::cerr << "castforge inner-layer: scan: " << line << "\n";
  if (!d.prepared.region_report.empty()) std::cerr << "castforge inner-layer: " << d.prepared.region_report << "\n";
  design::writeInnerLayerFolder(d, folder);
  for (const auto& w : d.warnings) std::cerr << "castforge: warning: " << w << "\n";
  std::ostringstream s;
  s << "wrote " << job.output.string() << ": ";
  const auto files = design::innerLayerFolderFiles();
  for (std::size_t i = 0; i < files.size(); ++i) s << (i ? ", " : "") << files[i];
  s << "\n" << innerSummary(d);
  std::cout << s.str();
}

void runTwoLayerCommand(const Flags& f) {
  const design::OuterLayerJob outer_job = outerJobFrom(f);
  const design::InnerLayerJob inner_job = innerJobFrom(f);
  design::validate(outer_job);
  design::validate(inner_job);
  if (outer_job.output.empty()) throw InputError("-o OUT: the output folder is required");
  OutputFolder folder(outer_job.output);
  design::TwoLayerDesign d;
  {
    ProgressPrinter printer("design");
    d = design::runTwoLayer(outer_job, inner_job, printer.callback());
  }
  for (const auto& line : d.outer.prepared.scan_preparation) std::cerr << "castforge design: scan: " << line << "\n";
  if (!d.outer.prepared.region_report.empty()) std::cerr << "castforge design: " << d.outer.prepared.region_report << "\n";
  design::writeTwoLayerFolder(d, folder);
  for (const auto& w : d.warnings) std::cerr << "castforge: warning: " << w << "\n";
  std::string outer = outerSummary(d.outer, outer_job.output);
  outer = outer.substr(outer.find('\n') + 1);  // the file list once, below
  std::ostringstream s;
  s << "wrote " << outer_job.output.string() << ": ";
  const auto files = design::twoLayerFolderFiles();
  for (std::size_t i = 0; i < files.size(); ++i) s << (i ? ", " : "") << files[i];
  s << "\n" << "outer layer\n" << outer << "inner layer\n" << innerSummary(d.inner);
  std::cout << s.str();
}

void runOuterLayerCommand(const Flags& f, const std::string& command, const std::string& note) {
  design::OuterLayerJob job = outerJobFrom(f);
  design::validate(job);
  if (job.output.empty()) throw InputError("-o OUT: the output folder is required");
  OutputFolder folder(job.output);
  design::OuterLayerDesign d;
  {
    ProgressPrinter printer(command);
    d = design::runOuterLayer(job, printer.callback());
  }
  if (!note.empty()) d.warnings.push_back(note);
  for (const auto& line : d.prepared.scan_preparation) std::cerr << "castforge " << command << ": scan: " << line << "\n";
  if (!d.prepared.region_report.empty()) std::cerr << "castforge " << command << ": " << d.prepared.region_report << "\n";
  design::writeOuterLayerFolder(d, folder);
  for (const auto& w : d.warnings) std::cerr << "castforge: warning: " << w << "\n";
  std::cout << outerSummary(d, job.output);
}

void addInputOptions(CLI::App* cmd, Flags& f) {
  cmd->add_option("--sample", f.sample, "A generated sample with its synthetic capture: forearm, lower-leg, neck or wrist");
  cmd->add_option("--triangles", f.triangles, "--sample: triangles of the sample (default 120000)")->check(kNotNegative);
  cmd->add_option("--body-part", f.body_part, "--mesh: forearm, lower-leg, neck or wrist (alpha of Eq. 2)");
  cmd->add_option("--units", f.units, "input.units: the scan's unit, auto (default: mm unless only cm, m or in make it a limb), mm, cm, m or in");
  cmd->add_option("--capture", f.capture, "--mesh: capture.json of the thermal images (docs/capture-format.md)");
  cmd->add_option("--thermal", f.thermal, "--mesh: 'synthetic' to invent a plausible capture (for trying the tool; every output says so); a scan needs this or --capture");
  cmd->add_option("--region", f.region,
                  "--mesh: auto (trim to the tube along the limb axis, cutting input.region_margin_fraction of the "
                  "length off each end; an end's plane moves inward where it does not cut the limb in one place, e.g. "
                  "across the fingers), none, or cutting planes 'px,py,pz,nx,ny,nz;px,py,pz,nx,ny,nz' (mm, the side the "
                  "normal points to is kept)");
  cmd->add_option("-o,--out,--output", f.output, "Output folder (created if missing)");
}

void addOuterOptions(CLI::App* cmd, Flags& f) {
  cmd->add_option("--sites", f.sites, "outer.cvt.sites: CVT sites (default 150; the paper: 100-200)");
  cmd->add_option("--cvt", f.cvt, "outer.cvt.method: lbfgs (default: quasi-Newton on Eq. 3) or lloyd (the paper's)");
  cmd->add_option("--cvt-iterations", f.cvt_iterations, "outer.cvt.max_iterations (default 50)");
  cmd->add_option("--backend", f.backend, "the restricted Voronoi kernel: auto (default), gpu or cpu");
  cmd->add_option("--faces", f.faces, "outer.surface.target_faces: remesh S_o to about this many triangles (default: keep the region's)")
      ->check(kNotNegative);
  cmd->add_option("--offset", f.offset, "outer.surface.offset_mm: the inner layer's thickness (default 1)");
  cmd->add_option("--tie-spacing", f.tie_spacing, "outer.split.tie_spacing_mm: cable-tie holes along a seam (default 25)");
  cmd->add_option("--tie-diameter", f.tie_diameter, "outer.split.tie_hole_diameter_mm (default 4)");
  cmd->add_flag("--no-uniform", f.no_uniform, "skip the uniform layer of the same peak stress (the weight comparison; several FEA runs)");
}

void addInnerOptions(CLI::App* cmd, Flags& f) {
  cmd->add_option("--normal", f.normal, "the normal (healthy counterpart) limb's scan: mirrored and registered on the cast ends by ICP");
  cmd->add_flag("--normal-same-side", f.normal_same_side, "--normal is the same limb (healed, or the swelling simulated), not mirrored");
  cmd->add_option("--normal-units", f.normal_units, "--normal's unit: auto (default), mm, cm, m or in");
  cmd->add_flag("--predict-normal", f.predict_normal, "no normal scan: predict S_n by shrinking the swollen limb along its normals");
  cmd->add_option("--swelling", f.swelling, "normal.profile.peak_fraction: the predicted circumference change at the peak (default 0.08)");
  cmd->add_option("--swelling-at", f.swelling_at, "normal.profile.peak_position: the peak along the cast, 0 to 1 (default 0.5)");
  cmd->add_option("--edge-mm", f.edge_mm, "inner.edge_mm: the lattice's least edge on the limb (default 8, the paper's FDM limit)");
  cmd->add_option("--seam", f.seam, "inner.seam.seam: stitch along seam 0 or 1 of the split plane (default 0)");
  cmd->add_option("--tension-margin", f.tension_margin, "inner.planar.min_expansion_ratio: least expansion ratio on both shapes (default 0.05)");
}

}  // namespace

void addInnerLayerCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "inner-layer",
      "Design the flexible inner layer of a two-layer cast (consistently-fitting paper, section 5): the region cut along the "
      "stitching seam, Boundary First Flattening, an equilateral lattice (edges >= 8 mm) and its auxetic linkage deployed on "
      "the swollen limb (Eq. 5) and the normal one (Eq. 7), the flat sheet in tension on both (Eq. 9). Writes "
      "OUT/inner_layout.svg, inner_layout.dxf, inner_sheet.stl, inner_swollen.ply, inner_normal.ply, inner_flat.ply, "
      "inner_normal_surface.ply, metrics.json (docs/inner-layer.md)");
  auto f = std::make_shared<Flags>();
  cmd->add_option("SWOLLEN", f->mesh, "The swollen limb's scan (STL, OBJ, PLY, OFF); or --sample PART");
  addInputOptions(cmd, *f);
  addInnerOptions(cmd, *f);
  cmd->add_option("--split-angle", f->split_angle, "inner.seam.angle_deg: the seam's plane about the limb axis (the outer layer's split; default 0)");
  cmd->add_option("--backend", f->backend, "the projective solver's projection kernel: auto (default), gpu or cpu");
  cmd->callback([f] { runInnerLayerCommand(*f); });
}

void addSwellCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "swell",
      "Simulate swelling (or healing, --shrink) of a limb: its cast region moved along the normals by a swelling profile "
      "(--swelling of the circumference at --swelling-at along the cast, fading to 0 at both ends; docs/inner-layer.md). "
      "Writes the region as OUT (PLY, STL, OBJ): a swollen test shape from a normal scan, for castforge inner-layer");
  auto f = std::make_shared<Flags>();
  cmd->add_option("MESH", f->mesh, "A scan (STL, OBJ, PLY, OFF); or --sample PART");
  cmd->add_option("--sample", f->sample, "A generated sample: forearm, lower-leg, neck or wrist");
  cmd->add_option("--triangles", f->triangles, "--sample: triangles of the sample (default 120000)")->check(kNotNegative);
  cmd->add_option("--units", f->units, "the scan's unit: auto (default), mm, cm, m or in");
  cmd->add_option("--region", f->region, "auto (default), none, or cutting planes (as castforge design --region)");
  cmd->add_option("-o,--out,--output", f->output, "Output mesh")->required();
  cmd->add_option("--swelling", f->swelling, "the circumference change at the peak (default 0.08)");
  cmd->add_option("--swelling-at", f->swelling_at, "the peak along the cast, 0 to 1 (default 0.5)");
  auto shrink = std::make_shared<bool>(false);
  cmd->add_flag("--shrink", *shrink, "move inward (a predicted healed shape) instead of outward");
  cmd->callback([f, shrink] {
    design::Input input = design::SampleInput{};
    applyInputFlags(*f, input);
    inner::SwellingProfile profile;
    if (f->swelling) profile.peak_fraction = *f->swelling;
    if (f->swelling_at) profile.peak_position = *f->swelling_at;
    inner::validate(profile, "--swelling");
    const design::PreparedRegion prepared = design::prepareRegionGeometry(input, {});
    const mesh::TriangleMesh out =
        inner::swellAlongNormals(prepared.region, mesh::limbAxis(prepared.region), profile, *shrink ? -1.0 : 1.0);
    mesh::writeMesh(*f->output, out);
    std::cout << "wrote " << *f->output << ": the cast region (" << out.faceCount() << " triangles) " << (*shrink ? "shrunk" : "swollen")
              << " by " << 100 * profile.peak_fraction << " % of the circumference at " << profile.peak_position
              << " of its length, fading to its ends\n";
  });
}

void addOuterLayerCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "outer-layer",
      "Design the rigid outer layer of a two-layer cast (consistently-fitting paper, section 4): S_o (the region 1 mm out), "
      "density rho = ((4 - C) / 6)^2, restricted CVT, B-spline holes, thickness from the FEA (Eq. 4: 2 mm, raised where "
      "von Mises > chi, up to 7 mm), two pieces perforated for cable ties. Writes OUT/outer_a.stl, outer_b.stl, outer.3mf, "
      "outer_surface.ply, outer_region.ply, cells.csv, metrics.json (docs/outer-layer.md)");
  auto f = std::make_shared<Flags>();
  cmd->add_option("MESH", f->mesh, "A scan (STL, OBJ, PLY, OFF); or --sample PART");
  addInputOptions(cmd, *f);
  addOuterOptions(cmd, *f);
  cmd->add_option("--seed", f->seed, "outer.cvt.seed: the initial sites (default 1)")->check(kNotNegative);
  cmd->add_option("-r,--r", f->r, "outer.hollowing.border_mm: the solid border around each hole (default 3)");
  cmd->add_option("--material", f->material, "pla (default), pp, petg or pa12: E, nu, density and the yield chi");
  cmd->add_option("--t-min", f->t_min, "outer.thickness.t_min_mm: the starting thickness (default 2)");
  cmd->add_option("--t-max", f->t_max, "outer.thickness.t_max_mm (default 7)");
  cmd->add_option("--delta-t", f->delta_t, "outer.thickness.delta_t_mm: the rise per iteration (default 1)");
  cmd->add_option("--sigma-bar", f->sigma_bar, "the stress criterion, MPa (default chi = the material's yield)");
  cmd->add_option("--structural-iterations", f->structural_iterations, "outer.thickness.max_iterations (default 8)");
  cmd->add_option("--solid-voxel", f->solid_voxel, "outer.thickness.solid.voxel_size_mm (default 0.5)");
  cmd->add_option("--fea-voxel", f->fea_voxel, "outer.thickness.analysis.voxel_size_mm (default t_min / 3)");
  cmd->add_option("--load-n", f->load_n, "3-point bending load, N (default 200)");
  cmd->add_option("--side", f->side, "loaded side, +x -x +y -y +z -z (default +y)");
  cmd->add_option("--load-case", f->load_case, "supports and loads (castforge fea's load-case JSON, docs/fea.md) instead of the preset");
  cmd->add_option("--split-angle", f->split_angle, "the seams' plane about the limb axis (default 0)");
  cmd->callback([f] { runOuterLayerCommand(*f, "outer-layer", ""); });
}

void addDesignCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "design",
      "Design a two-piece thermal-comfort cast end to end (paper 1): cast region, thermal capture, sensitivity C, optimized "
      "Hollowed Voronoi pattern and uniform baseline, solid with FEA-driven thickness (Eq. 8), uniform-thickness comparison, "
      "two interlocking halves. Writes OUT/half_a.stl, half_b.stl, cast.3mf, solid.ply, pattern.ply, surface.ply, generators.csv, "
      "stress.vdb, uniform_band.ply, metrics.json "
      "(docs/design-job.md)");
  auto f = std::make_shared<Flags>();
  cmd->add_option("JOB", f->job_file, "Job file (JSON, docs/design-job.md); flags override its fields");
  cmd->add_option("--sample", f->sample, "A generated sample with its synthetic capture: forearm, lower-leg, neck or wrist");
  cmd->add_option("--triangles", f->triangles, "--sample: triangles of the sample (default 120000)")->check(kNotNegative);
  cmd->add_option("--mesh", f->mesh, "A scan (STL, OBJ, PLY, OFF; mm)");
  cmd->add_option("--body-part", f->body_part, "--mesh: forearm, lower-leg, neck or wrist (alpha of Eq. 2)");
  cmd->add_option("--units", f->units, "input.units: the scan's unit, auto (default: mm unless only cm, m or in make it a limb), mm, cm, m or in");
  cmd->add_option("--capture", f->capture, "--mesh: capture.json of the thermal images (docs/capture-format.md)");
  cmd->add_option("--thermal", f->thermal, "--mesh: 'synthetic' to invent a plausible capture (for trying the tool; every output says so); a scan needs this or --capture");
  cmd->add_option("--region", f->region,
                  "--mesh: auto (trim to the tube along the limb axis, cutting input.region_margin_fraction of the "
                  "length off each end; an end's plane moves inward where it does not cut the limb in one place, e.g. "
                  "across the fingers), none, or cutting planes 'px,py,pz,nx,ny,nz;px,py,pz,nx,ny,nz' (mm, the side the "
                  "normal points to is kept)");
  cmd->add_option("-o,--out,--output", f->output, "Output folder (created if missing)");
  cmd->add_option("--cells", f->cells, "pattern.cells: generators at the start (default 1000)")->check(kNotNegative);
  cmd->add_option("-r,--r", f->r, "pattern.r_mm: band half-width, mm (default 1.5)");
  cmd->add_option("--lambda", f->lambda, "pattern.lambda: contrast coefficient (default 75)");
  cmd->add_option("--seed", f->seed, "pattern.seed (default 0)")->check(kNotNegative);
  cmd->add_option("--t-min", f->t_min, "thickness.t_min_mm (default 4)");
  cmd->add_option("--t-max", f->t_max, "thickness.t_max_mm (default 6)");
  cmd->add_option("--delta-t", f->delta_t, "thickness.delta_t_mm (default 0.5)");
  cmd->add_option("--sigma-bar", f->sigma_bar, "thickness.sigma_bar_mpa (default the material's yield / safety factor)");
  cmd->add_option("--safety-factor", f->safety_factor, "thickness.safety_factor (default 2)");
  cmd->add_option("--structural-iterations", f->structural_iterations, "thickness.max_iterations (default 10)");
  cmd->add_option("--material", f->material,
                  "solid.material: pla, pp, petg or pa12 (stiffness, density and yield together; docs/materials.md)");
  cmd->add_option("--solid-voxel", f->solid_voxel, "solid.voxel_size_mm (default 0.5, at most 0.5)");
  cmd->add_option("--fea-voxel", f->fea_voxel, "fea.voxel_size_mm (default 1)");
  cmd->add_option("--load-n", f->load_n, "fea.load_n: 3-point bending load, N (default 200)");
  cmd->add_option("--side", f->side, "fea.side: loaded side, +x -x +y -y +z -z (default +y)");
  cmd->add_option("--load-directions", f->load_directions,
                  "fea.load_directions: the 3-point rig from this many directions about the limb axis, 180/n degrees "
                  "apart (4: 0, 45, 90, 135); the thickness loop and the reports use their envelope (default 1)");
  cmd->add_option("--load-case", f->load_case,
                  "fea.load_case: supports and loads (castforge fea's load-case JSON, docs/fea.md; boxes and spheres in the "
                  "scan's coordinates, mm) analysed instead of the 3-point preset");
  cmd->add_option("--fea-model", f->fea_model,
                  "fea.model: assembly (default: the two halves joined only at the pins, as printed) or one-piece");
  cmd->add_option("--split-angle", f->split_angle, "split.angle_deg: cutting plane about the limb axis (default 0)");
  cmd->add_option("--cast", f->cast,
                  "thermal-comfort (default: paper 1's two-piece cast) or two-layer (the consistently-fitting paper: the "
                  "rigid outer layer, as castforge outer-layer, and the flexible inner layer, as castforge inner-layer, "
                  "on one region and seam plane; needs --normal SCAN or --predict-normal)");
  addOuterOptions(cmd, *f);
  addInnerOptions(cmd, *f);
  cmd->callback([f] {
    if (f->cast && *f->cast != "thermal-comfort" && *f->cast != "two-layer")
      throw InputError("--cast " + *f->cast + ": must be thermal-comfort or two-layer");
    if (f->cast && *f->cast == "two-layer") {
      if (!f->job_file.empty()) throw InputError("--cast two-layer takes flags, not a job file (" + f->job_file + ")");
      runTwoLayerCommand(*f);
      return;
    }
    if (f->sites || f->cvt || f->cvt_iterations || f->backend || f->faces || f->offset || f->tie_spacing || f->tie_diameter || f->no_uniform ||
        f->normal || f->predict_normal || f->edge_mm || f->seam || f->swelling || f->swelling_at || f->tension_margin)
      throw InputError("--sites, --cvt, --cvt-iterations, --backend, --faces, --offset, --tie-spacing, --tie-diameter, "
                       "--no-uniform, --normal, --predict-normal, --edge-mm, --seam, --swelling, --swelling-at and "
                       "--tension-margin are for --cast two-layer");
    const design::DesignJob job = jobFrom(*f);
    design::validate(job);
    const fs::path out = job.output;
    // Locked and known writable before the work; written all or nothing after it.
    OutputFolder folder(out);
    design::DesignResult result;
    {
      ProgressPrinter printer;
      result = design::runDesign(job, printer.callback());
    }
    for (const auto& line : result.scan_preparation) std::cerr << "castforge design: scan: " << line << "\n";
    if (!result.region_report.empty()) std::cerr << "castforge design: " << result.region_report << "\n";
    design::writeDesignFolder(result, folder);
    for (const auto& w : result.warnings) std::cerr << "castforge: warning: " << w << "\n";
    std::cout << summary(result, out);
  });
}

}  // namespace castforge::cli
