// castforge design: the whole thermal-comfort pipeline of paper 1 in one command. Scan (or sample) ->
// cast region -> thermal capture mapped -> C, rho -> optimized pattern and uniform baseline -> band
// surface P -> structural enhancement (solid Q, FEA, Eq. 8) -> uniform-thickness comparison -> two
// halves -> STL, 3MF, PLY, VDB, metrics.json. The job file's schema: docs/design-job.md.
#include <unistd.h>

#include <Eigen/Eigenvalues>
#include <tbb/parallel_invoke.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <optional>
#include <set>
#include <sstream>

#include "commands.h"
#include "core/atomic_file.h"
#include "core/error.h"
#include "core/text.h"
#include "fea/fea_output.h"
#include "gpu/backend.h"
#include "mesh/mesh_io.h"
#include "mesh/mesh_repair.h"
#include "mesh/mesh_topology.h"
#include "mesh/three_mf.h"
#include "mesh/trim.h"
#include "pattern/band_surface.h"
#include "pattern/hollowed_voronoi.h"
#include "pattern/uniform_baseline.h"
#include "pattern_stage.h"
#include "sample/body_part.h"
#include "solid/split.h"
#include "solid/structural.h"
#include "thermal/capture.h"
#include "thermal/sensitivity.h"
#include "thermal/synthetic_capture.h"
#include "thermal/thermal_mapping.h"

namespace castforge::cli {

namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;
using Clock = std::chrono::steady_clock;
double secondsSince(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

/// Everything a design run needs; defaults are the paper's (docs/design-job.md).
struct DesignJob {
  std::string source = "command line";  ///< the job file, for messages
  // input
  std::string sample;                   ///< forearm | lower-leg | neck (or empty: a scan)
  uint64_t sample_seed = 0;
  std::size_t sample_triangles = 120000;
  std::string mesh, body_part, capture;
  std::string thermal = "synthetic";    ///< "synthetic" or "capture"
  uint64_t thermal_seed = 0;
  std::string region = "auto";          ///< "auto", "none" (the scan is the cast region already) or planes
  std::vector<std::string> region_planes;  ///< "px,py,pz,nx,ny,nz" each, when region is "planes"
  double region_margin_fraction = 0.08; ///< auto: cut this fraction of the length off each end
  std::string units = "mm";
  // pattern
  std::size_t cells = 1000;
  double r_mm = 1.5, lambda = 75;
  uint64_t seed = 0;
  int pattern_max_iterations = 60;
  // thickness (Eq. 8)
  solid::StructuralOptions structural;
  // material
  std::string material = "pla";
  // split
  double split_angle_deg = 0;
  double split_voxel_mm = 0.5;   ///< the halves' level sets (0.25 mm quadruples the triangles and the time)
  // output
  std::string output;
};

// ---- job file -----------------------------------------------------------------------------------

/// Reads the fields of one JSON object, rejecting unknown keys and wrong types with the field's path.
class Fields {
 public:
  Fields(const json& object, std::string path, const std::string& source) : object_(object), path_(std::move(path)), source_(source) {
    if (!object.is_object()) fail(path_, "must be an object");
  }
  /// After reading every field: rejects the keys no reader asked for (a typo must not be ignored).
  void finish() const {
    for (const auto& [key, value] : object_.items())
      if (!known_.count(key)) fail(path_.empty() ? key : path_ + "." + key, "is not a known field (docs/design-job.md)");
  }
  template <class T>
  void number(const char* key, T& out) {
    known_.insert(key);
    const auto it = object_.find(key);
    if (it == object_.end() || it->is_null()) return;
    if (!it->is_number()) fail(name(key), "must be a number, not " + std::string(it->type_name()));
    if constexpr (std::is_integral_v<T>) {
      if (!it->is_number_integer() || (std::is_unsigned_v<T> && it->get<long long>() < 0))
        fail(name(key), "must be a " + std::string(std::is_unsigned_v<T> ? "non-negative " : "") + "whole number, not " + it->dump());
      out = it->get<T>();
    } else {
      out = it->get<T>();
    }
  }
  void optionalNumber(const char* key, std::optional<double>& out) {
    known_.insert(key);
    const auto it = object_.find(key);
    if (it == object_.end() || it->is_null()) return;
    if (!it->is_number()) fail(name(key), "must be a number or null, not " + std::string(it->type_name()));
    out = it->get<double>();
  }
  void string(const char* key, std::string& out) {
    known_.insert(key);
    const auto it = object_.find(key);
    if (it == object_.end() || it->is_null()) return;
    if (!it->is_string()) fail(name(key), "must be a string, not " + std::string(it->type_name()));
    out = it->get<std::string>();
  }
  /// "auto" | "none" | [[px, py, pz, nx, ny, nz], ...] (the last as region = "planes").
  void region(std::string& mode, std::vector<std::string>& planes) {
    known_.insert("region");
    const auto it = object_.find("region");
    if (it == object_.end() || it->is_null()) return;
    if (it->is_string()) {
      mode = it->get<std::string>();
      return;
    }
    if (!it->is_array()) fail(name("region"), "must be \"auto\", \"none\" or an array of planes [px, py, pz, nx, ny, nz]");
    mode = "planes";
    planes.clear();
    for (std::size_t k = 0; k < it->size(); ++k) {
      const json& p = (*it)[k];
      if (!p.is_array() || p.size() != 6)
        fail(name("region") + "[" + std::to_string(k) + "]", "must be 6 numbers px, py, pz, nx, ny, nz (mm)");
      std::string text;
      for (std::size_t i = 0; i < 6; ++i) {
        if (!p[i].is_number()) fail(name("region") + "[" + std::to_string(k) + "]", "must hold numbers only");
        text += (i ? "," : "") + formatNumber(p[i].get<double>());
      }
      planes.push_back(text);
    }
  }
  std::optional<Fields> object(const char* key) {
    known_.insert(key);
    const auto it = object_.find(key);
    if (it == object_.end() || it->is_null()) return std::nullopt;
    return Fields(*it, name(key), source_);
  }
  [[noreturn]] void fail(const std::string& field, const std::string& why) const {
    throw InputError(source_ + ": " + field + " " + why);
  }

 private:
  std::string name(const char* key) const { return path_.empty() ? key : path_ + "." + key; }
  const json& object_;
  std::string path_;
  const std::string& source_;
  std::set<std::string> known_;
};

void readJobFile(const fs::path& path, DesignJob& job) {
  std::ifstream in(path);
  if (!in) throw InputError(path.string() + ": cannot open the job file");
  json doc;
  try {
    doc = json::parse(in);
  } catch (const json::parse_error& e) {
    throw InputError(path.string() + ": not valid JSON: " + e.what());
  }
  job.source = path.string();
  Fields top(doc, "", job.source);
  if (auto in_fields = top.object("input")) {
    in_fields->string("sample", job.sample);
    in_fields->number("sample_seed", job.sample_seed);
    in_fields->number("sample_triangles", job.sample_triangles);
    in_fields->string("mesh", job.mesh);
    in_fields->string("units", job.units);
    in_fields->string("body_part", job.body_part);
    in_fields->string("thermal", job.thermal);
    in_fields->string("capture", job.capture);
    in_fields->number("thermal_seed", job.thermal_seed);
    in_fields->region(job.region, job.region_planes);
    in_fields->number("region_margin_fraction", job.region_margin_fraction);
    in_fields->finish();
  }
  if (auto p = top.object("pattern")) {
    p->number("cells", job.cells);
    p->number("r_mm", job.r_mm);
    p->number("lambda", job.lambda);
    p->number("seed", job.seed);
    p->number("max_iterations", job.pattern_max_iterations);
    p->finish();
  }
  auto& s = job.structural;
  if (auto t = top.object("thickness")) {
    t->number("t_min_mm", s.t_min_mm);
    t->number("t_max_mm", s.t_max_mm);
    t->number("delta_t_mm", s.delta_t_mm);
    t->number("yield_stress_mpa", s.yield_stress_mpa);
    t->number("safety_factor", s.safety_factor);
    t->optionalNumber("sigma_bar_mpa", s.sigma_bar_mpa);
    t->number("max_iterations", s.max_iterations);
    t->number("risk_radius_mm", s.risk_radius_mm);
    t->finish();
  }
  if (auto q = top.object("solid")) {
    q->number("voxel_size_mm", s.solid.voxel_size_mm);
    q->number("clearance_mm", s.solid.clearance_mm);
    q->number("rim_radius_mm", s.solid.rim_radius_mm);
    q->string("material", job.material);
    q->finish();
  }
  if (auto f = top.object("fea")) {
    f->number("voxel_size_mm", s.analysis.voxel_size_mm);
    f->number("load_n", s.analysis.three_point.load_n);
    f->string("side", s.analysis.three_point.side);
    f->number("support_fraction", s.analysis.three_point.support_fraction);
    f->number("patch_width_mm", s.analysis.three_point.patch_width_mm);
    f->number("contact_zone_mm", s.analysis.contact_zone_mm);
    f->finish();
  }
  if (auto sp = top.object("split")) {
    sp->number("angle_deg", job.split_angle_deg);
    sp->number("voxel_size_mm", job.split_voxel_mm);
    sp->finish();
  }
  top.string("output", job.output);
  top.finish();
}

/// Every check that needs no mesh, before any work.
void validateJob(const DesignJob& job) {
  auto fail = [&](const std::string& field, const std::string& why) { throw InputError(job.source + ": " + field + " " + why); };
  auto positive = [&](double v, const std::string& field) {
    if (!(v > 0) || !std::isfinite(v)) fail(field, "= " + formatNumber(v) + " must be a positive number");
  };
  if (job.sample.empty() == job.mesh.empty()) fail("input", "needs exactly one of input.sample (--sample) and input.mesh (--mesh)");
  if (!job.sample.empty()) sample::parseBodyPart(job.sample);
  if (!job.mesh.empty()) {
    if (job.body_part.empty()) fail("input.body_part", "is required with input.mesh (forearm, lower-leg or neck: it sets alpha of Eq. 2)");
    thermal::alphaForBodyPart(job.body_part);
    if (job.thermal != "synthetic" && job.thermal != "capture") fail("input.thermal", "= " + job.thermal + " must be synthetic or capture");
    if (job.thermal == "capture" && job.capture.empty()) fail("input.capture", "is required with input.thermal = capture");
    if (job.region != "auto" && job.region != "none" && job.region != "planes")
      fail("input.region", "= " + job.region + " must be auto, none or a list of planes");
    if (job.region == "planes" && job.region_planes.empty()) fail("input.region", "needs at least one plane");
    for (const auto& p : job.region_planes) parsePlane(p);
    if (!(job.region_margin_fraction >= 0 && job.region_margin_fraction < 0.4))
      fail("input.region_margin_fraction", "= " + formatNumber(job.region_margin_fraction) + " must be in [0, 0.4)");
  }
  if (job.cells < 1) fail("pattern.cells", "= 0 must be at least 1");
  positive(job.r_mm, "pattern.r_mm");
  if (!(job.lambda >= 0) || !std::isfinite(job.lambda)) fail("pattern.lambda", "= " + formatNumber(job.lambda) + " must be >= 0");
  if (job.pattern_max_iterations < 1) fail("pattern.max_iterations", "must be at least 1");
  const auto& s = job.structural;
  positive(s.t_min_mm, "thickness.t_min_mm");
  positive(s.t_max_mm, "thickness.t_max_mm");
  if (s.t_min_mm > s.t_max_mm)
    fail("thickness.t_min_mm", "= " + formatNumber(s.t_min_mm) + " is above thickness.t_max_mm = " + formatNumber(s.t_max_mm));
  positive(s.delta_t_mm, "thickness.delta_t_mm");
  positive(s.yield_stress_mpa, "thickness.yield_stress_mpa");
  positive(s.safety_factor, "thickness.safety_factor");
  if (s.sigma_bar_mpa) positive(*s.sigma_bar_mpa, "thickness.sigma_bar_mpa");
  if (s.max_iterations < 1) fail("thickness.max_iterations", "must be at least 1");
  if (!(s.risk_radius_mm >= 0) || !std::isfinite(s.risk_radius_mm))
    fail("thickness.risk_radius_mm", "= " + formatNumber(s.risk_radius_mm) + " must be >= 0");
  positive(s.solid.voxel_size_mm, "solid.voxel_size_mm");
  if (s.solid.voxel_size_mm > 0.5 + 1e-12)
    fail("solid.voxel_size_mm", "= " + formatNumber(s.solid.voxel_size_mm) + " must be at most 0.5 mm (printable resolution)");
  if (2 * s.solid.voxel_size_mm > s.t_min_mm)
    fail("solid.voxel_size_mm", "= " + formatNumber(s.solid.voxel_size_mm) + " must be at most half of thickness.t_min_mm");
  if (!(s.solid.clearance_mm >= 0)) fail("solid.clearance_mm", "= " + formatNumber(s.solid.clearance_mm) + " must be >= 0");
  if (!(s.solid.rim_radius_mm >= 0)) fail("solid.rim_radius_mm", "= " + formatNumber(s.solid.rim_radius_mm) + " must be >= 0");
  if (job.material != "pla" && job.material != "pp") fail("solid.material", "= " + job.material + " must be pla or pp");
  positive(s.analysis.voxel_size_mm, "fea.voxel_size_mm");
  positive(s.analysis.three_point.load_n, "fea.load_n");
  fea::parseSide(s.analysis.three_point.side, job.source + ": fea.side");
  if (!(s.analysis.three_point.support_fraction > 0 && s.analysis.three_point.support_fraction < 0.5))
    fail("fea.support_fraction", "= " + formatNumber(s.analysis.three_point.support_fraction) + " must be in (0, 0.5)");
  positive(s.analysis.three_point.patch_width_mm, "fea.patch_width_mm");
  if (!(s.analysis.contact_zone_mm >= 0)) fail("fea.contact_zone_mm", "must be >= 0");
  if (!std::isfinite(job.split_angle_deg)) fail("split.angle_deg", "must be a finite number");
  positive(job.split_voxel_mm, "split.voxel_size_mm");
  if (job.output.empty()) fail("output", "is required (-o DIR)");
}

// ---- progress on the terminal ---------------------------------------------------------------------

/// Stage name, percentage and elapsed time: one rewritten line on a terminal, a plain line per stage
/// (and per quarter) otherwise.
class ProgressPrinter {
 public:
  ProgressPrinter() : terminal_(isatty(STDERR_FILENO) != 0), start_(Clock::now()) {}
  ~ProgressPrinter() { finishLine(); }
  Progress callback() {
    return [this](std::string_view stage, double fraction) {
      report(stage, fraction);
      return true;
    };
  }
  void report(std::string_view stage, double fraction) {
    const int percent = int(std::clamp(fraction, 0.0, 1.0) * 100);
    char line[160];
    std::snprintf(line, sizeof line, "castforge design: %-28.*s %3d%%  %6.1f s", int(stage.size()), stage.data(), percent,
                  secondsSince(start_));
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
  bool terminal_, open_ = false;
  Clock::time_point start_;
  std::string last_stage_;
  int last_quarter_ = -1;
};

// ---- the cast region -----------------------------------------------------------------------------

/// Region auto: the principal axis of the scan (area-weighted face centroids), and two cuts
/// perpendicular to it that drop `margin` of the length at each end: closed ends (a foot, a stump)
/// and ragged scan borders go, a tube with two boundary loops stays.
mesh::TriangleMesh autoRegion(const mesh::TriangleMesh& scan, double margin, std::string& report) {
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  double area = 0;
  for (std::size_t f = 0; f < scan.faceCount(); ++f) {
    const double a = mesh::faceArea(scan, f);
    const auto& t = scan.triangles[f];
    mean += a * (scan.positions[t[0]] + scan.positions[t[1]] + scan.positions[t[2]]) / 3;
    area += a;
  }
  mean /= area;
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (std::size_t f = 0; f < scan.faceCount(); ++f) {
    const auto& t = scan.triangles[f];
    const Eigen::Vector3d c = (scan.positions[t[0]] + scan.positions[t[1]] + scan.positions[t[2]]) / 3 - mean;
    cov += mesh::faceArea(scan, f) * c * c.transpose();
  }
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(cov);
  Eigen::Vector3d axis = eig.eigenvectors().col(2);
  if (axis[axis.cwiseAbs().maxCoeff() == std::abs(axis.x()) ? 0 : axis.cwiseAbs().maxCoeff() == std::abs(axis.y()) ? 1 : 2] < 0)
    axis = -axis;
  double lo = 1e300, hi = -1e300;
  for (const auto& p : scan.positions) lo = std::min(lo, axis.dot(p - mean)), hi = std::max(hi, axis.dot(p - mean));
  const double cut = margin * (hi - lo);
  std::vector<mesh::CuttingPlane> planes{{mean + (lo + cut) * axis, axis}, {mean + (hi - cut) * axis, -axis}};
  mesh::TriangleMesh region = mesh::trimByPlanes(scan, planes, mesh::TrimCheck::kOpenTube);
  std::ostringstream s;
  s.precision(4);
  s << "region auto: axis (" << axis.x() << ", " << axis.y() << ", " << axis.z() << "), length " << hi - lo << " mm; cut "
    << cut << " mm off each end; kept " << region.faceCount() << " of " << scan.faceCount() << " triangles";
  report = s.str();
  return region;
}

json vec(const Eigen::Vector3d& v) { return {v.x(), v.y(), v.z()}; }

json castFigures(double coverage, double E_T, const solid::CastSolidResult& q, const solid::CastAnalysis& a) {
  json j;
  if (coverage >= 0) j["coverage"] = coverage;
  if (E_T >= 0) j["E_T"] = E_T;
  j["weight_g"] = q.weight_g;
  j["volume_mm3"] = q.volume_mm3;
  j["peak_von_mises_mpa"] = a.peak_von_mises_mpa;
  j["peak_von_mises_with_contact_mpa"] = a.peak_von_mises_all_mpa;
  j["p99_9_von_mises_mpa"] = a.p999_von_mises_mpa;
  j["peak_displacement_mm"] = a.peak_displacement_mm;
  j["stiffness_n_per_mm"] = a.stiffness_n_per_mm;
  j["fea"] = {{"voxels", a.voxels}, {"dropped_voxels", a.dropped_voxels}, {"dofs", a.dofs},
              {"iterations", a.fea_iterations}, {"final_relative_residual", a.final_residual},
              {"backend", a.backend}, {"voxelize_s", a.voxelize_ms / 1000}, {"solve_s", a.solve_ms / 1000}};
  return j;
}

// ---- the run -------------------------------------------------------------------------------------

void runDesign(const DesignJob& job) {
  const auto start = Clock::now();
  validateJob(job);
  const fs::path out = job.output;
  if (fs::exists(out) && !fs::is_directory(out)) throw InputError("--out " + out.string() + ": exists and is not a folder");
  ProgressPrinter printer;
  const Progress progress = printer.callback();
  json timings, warnings = json::array();
  auto lap = [t = Clock::now(), &timings](const char* stage) mutable {
    timings[stage] = secondsSince(t);
    t = Clock::now();
  };

  // 1. Scan and cast region, thermal fields, C and rho.
  mesh::TriangleMesh region;
  std::string body_part = job.body_part, region_report;
  thermal::Capture capture;
  if (!job.sample.empty()) {
    printer.report("sample", 0);
    const sample::BodyPart part = sample::parseBodyPart(job.sample);
    region = sample::generateSample(part, {.target_triangles = job.sample_triangles, .seed = job.sample_seed});
    body_part = job.sample;
    lap("input");
  } else {
    printer.report("read scan", 0);
    mesh::ReadOptions read;
    read.scale = job.units == "mm" ? 1.0 : job.units == "cm" ? 10.0 : job.units == "m" ? 1000.0 : job.units == "in" ? 25.4 : -1.0;
    if (read.scale < 0) throw InputError(job.source + ": input.units = " + job.units + " must be mm, cm, m or in");
    mesh::TriangleMesh scan = mesh::readMesh(job.mesh, read);
    // Scans come with flipped faces, duplicates and loose fragments: repaired before cutting, as
    // castforge trim does, so the region's orientation and components are those of the limb.
    mesh::repairMesh(scan, {.keep_largest_component = true});
    if (job.region == "auto") {
      region = autoRegion(scan, job.region_margin_fraction, region_report);
    } else if (job.region == "planes") {
      std::vector<mesh::CuttingPlane> planes;
      for (const auto& p : job.region_planes) planes.push_back(parsePlane(p));
      region = mesh::trimByPlanes(scan, planes, mesh::TrimCheck::kOpenTube);
      region_report = "region: " + std::to_string(planes.size()) + " planes; kept " + std::to_string(region.faceCount()) +
                      " of " + std::to_string(scan.faceCount()) + " triangles";
    } else {
      region = std::move(scan);
      mesh::requireOpenTube(region, job.mesh + " (input.region = none)");
    }
    lap("input");
    if (job.thermal == "capture") capture = thermal::loadCapture(job.capture, region);
  }
  if (!region_report.empty()) std::fprintf(stderr, "castforge design: %s\n", region_report.c_str());
  // What depends on the region's size is checked before the thermal and pattern work starts.
  if (job.cells * 4 > region.faceCount())
    throw InputError(job.source + ": pattern.cells = " + std::to_string(job.cells) + " must be at most " +
                     std::to_string(region.faceCount() / 4) + " (" + std::to_string(region.faceCount()) + " triangles, 4 per cell)");
  {
    // A band of half-width r fills a cell whose typical size sqrt(A / n) is at most 2 r: no hole left.
    const double cell_mm = std::sqrt(mesh::totalArea(region) / double(job.cells));
    if (2 * job.r_mm >= cell_mm)
      throw InputError(job.source + ": pattern.r_mm = " + formatNumber(job.r_mm) + " is too large for " +
                       std::to_string(job.cells) + " cells on " + formatNumber(mesh::totalArea(region)) +
                       " mm^2: cells are about " + formatNumber(cell_mm) + " mm across, so 2 r must stay below that");
  }
  if (!job.sample.empty() || job.thermal == "synthetic") {
    printer.report("synthetic capture", 0);
    const thermal::ThermalFields truth =
        thermal::syntheticThermalFields(region, {.part = sample::parseBodyPart(body_part), .seed = job.thermal_seed});
    capture = thermal::renderSyntheticCapture(region, truth, {.seed = job.thermal_seed, .body_part = body_part, .progress = progress});
  }
  printer.report("thermal mapping", 0);
  thermal::MappingOptions mapping;
  mapping.progress = progress;
  const thermal::MappingResult mapped = thermal::mapCapture(region, capture, mapping);
  for (const auto& w : mapped.warnings) warnings.push_back("thermal mapping: " + w);
  const double alpha = thermal::alphaForBodyPart(body_part);
  const thermal::SensitivityResult sensitivity = thermal::computeSensitivity(region, mapped.T.celsius, mapped.tau.celsius, alpha);
  for (const auto& w : sensitivity.warnings) warnings.push_back("sensitivity: " + w);
  region.vertex_properties["T"] = mapped.T.celsius;
  region.vertex_properties["tau"] = mapped.tau.celsius;
  region.vertex_properties["C"] = sensitivity.C;
  region.vertex_properties["rho"] = sensitivity.rho;
  lap("thermal");

  // 2. Pattern and the uniformly-sparse baseline.
  pattern::PatternOptions po;
  po.initial_cells = job.cells;
  po.band_width_mm = job.r_mm;
  po.lambda = job.lambda;
  po.seed = job.seed;
  po.max_iterations = job.pattern_max_iterations;
  po.progress = progress;
  const std::vector<double> uniform_rho(region.vertexCount(), 1.0);  // paper 1: uniform CVT density
  // One preparation (band neighbourhoods, geodesic solver, colouring) for the optimized pattern and
  // every trial of the baseline's search.
  pattern::PatternOptimizer optimizer(region, sensitivity.C, uniform_rho, po.band_width_mm, po.backend);
  const pattern::PatternResult optimized = optimizer.run(po);
  pattern::GeodesicVoronoiOptions geodesic;
  pattern::GeodesicVoronoiSolver solver(region, geodesic);
  Band band = makeBand(solver, region, optimized.tessellation, job.r_mm);
  lap("pattern");

  printer.report("uniform pattern", 0);
  std::optional<pattern::UniformBaselineResult> baseline;
  try {
    baseline = pattern::uniformBaseline(optimizer, po, optimized.energies.covered_area);
  } catch (const InputError& e) {
    warnings.push_back(std::string("no uniform pattern baseline: ") + e.what());
  }
  lap("uniform_pattern");

  // 3. Structural enhancement (Eq. 8) and the uniform-thickness cast of the same weight; 4. the halves.
  solid::StructuralOptions so = job.structural;
  so.solid.density_g_per_cm3 = job.material == "pla" ? 1.25 : 0.946;
  so.analysis.material = job.material == "pla" ? fea::Material{3500, 0.36, "PLA"} : fea::Material{1500, 0.42, "PP"};
  so.progress = progress;
  so.solid.progress = nullptr;
  so.solid.keep_level_set = true;  // the split cuts the halves from Q's own level set
  // One builder for both: the rim walls of P, about half of every solid build, are computed once.
  solid::CastSolidBuilder builder(band.surface, so.t_max_mm);
  // The final solid's checks (closed, manifold, and CGAL's self-intersection test, mostly serial,
  // ~3-4 s on the demo) run beside the uniform-thickness comparison instead of at the end of the loop.
  so.verify_final_solid = false;
  solid::StructuralResult structural;
  std::optional<solid::UniformThicknessCast> uniform_cast;
  std::optional<solid::SplitResult> halves_result;
  double self_intersection_s = 0;
  {
    structural = solid::enhanceStructure(builder, so);
    if (!structural.risky_set_empty) warnings.push_back("structural enhancement: " + structural.stop_reason);
    lap("structural");
    printer.report("uniform thickness", 0);
    double mean_thickness = 0;
    for (const double t : structural.thickness_mm) mean_thickness += t / double(structural.thickness_mm.size());
    tbb::parallel_invoke(
        [&] {
          const auto clock = Clock::now();
          solid::verifyCastSolid(structural.solid, so.solid.check_self_intersections);
          self_intersection_s = secondsSince(clock);
        },
        [&] { uniform_cast = solid::uniformThicknessAtWeight(builder, structural.solid.weight_g, so, mean_thickness); });
    if (structural.solid.self_intersecting)
      warnings.push_back("cast solid: the final solid has self-intersecting faces (a slicer may repair them; see docs/cast-solid.md)");
    lap("uniform_thickness");
    timings["solid_check"] = self_intersection_s;  // within uniform_thickness's wall time

    printer.report("split", 0);
    solid::SplitOptions split;
    split.angle_deg = job.split_angle_deg;
    split.voxel_size_mm = job.split_voxel_mm;
    split.progress = progress;
    halves_result = solid::splitCast(structural.solid, solid::limbAxis(region), split);
    for (const auto& w : halves_result->warnings) warnings.push_back("split: " + w);
    lap("split");
  }
  const solid::UniformThicknessCast& uniform = *uniform_cast;
  const solid::SplitResult& halves = *halves_result;
  printer.finishLine();

  // 5. Outputs: computed first, then written (temporary names + renames), metrics.json last.
  mesh::TriangleMesh pattern_surface = band.surface;
  pattern_surface.vertex_properties["thickness_mm"] = structural.thickness_mm;
  pattern_surface.vertex_properties["von_mises_mpa"] = structural.surface_von_mises_mpa;
  // surface.ply: the cast region with the thermal fields and both tessellations (castforge pattern's
  // pattern.ply); solid.ply: Q with the final FEA's stress and displacement on its vertices. The viewer
  // (docs/viewer.md) shows these; neither is needed to print.
  mesh::TriangleMesh scan_surface;
  std::optional<Band> uniform_band;
  mesh::TriangleMesh solid_fields = structural.solid.solid;
  tbb::parallel_invoke(
      [&] {
        if (baseline) uniform_band = makeBand(solver, region, baseline->pattern.tessellation, job.r_mm);
        scan_surface = tessellatedSurface(region, band, optimized.tessellation, uniform_band ? &*uniform_band : nullptr,
                                          baseline ? &baseline->pattern.tessellation : nullptr);
      },
      [&] {
        const fea::SurfaceSample sampled = fea::sampleToSurface(structural.analysis.level, structural.analysis.von_mises_mpa,
                                                                structural.analysis.displacement_mm, solid_fields);
        solid_fields.vertex_properties["von_mises_mpa"] = sampled.von_mises_mpa;
        const char* axes[3] = {"displacement_x_mm", "displacement_y_mm", "displacement_z_mm"};
        for (int c = 0; c < 3; ++c) {
          std::vector<double> d(sampled.displacement_mm.size());
          for (std::size_t v = 0; v < d.size(); ++v) d[v] = sampled.displacement_mm[v][c];
          solid_fields.vertex_properties[axes[c]] = std::move(d);
        }
      });
  const std::string generators = generatorsCsv(region, optimized.tessellation, band.cells);
  const double coverage = optimized.energies.coveredFraction();
  json metrics;
  metrics["input"] = {{"sample", job.sample.empty() ? json(nullptr) : json(job.sample)},
                      {"mesh", job.mesh.empty() ? json(nullptr) : json(job.mesh)},
                      {"body_part", body_part},
                      {"alpha", alpha},
                      {"region", region_report.empty() ? json(job.sample.empty() ? job.region : "sample") : json(region_report)},
                      {"vertices", region.vertexCount()},
                      {"triangles", region.faceCount()},
                      {"thermal", job.sample.empty() ? job.thermal : "synthetic"},
                      {"thermal_backend", mapped.backend},
                      {"coverage_T", mapped.T.coverage},
                      {"coverage_tau", mapped.tau.coverage}};
  metrics["options"] = {{"cells", job.cells}, {"r_mm", job.r_mm}, {"lambda", job.lambda}, {"seed", job.seed},
                        {"t_min_mm", so.t_min_mm}, {"t_max_mm", so.t_max_mm}, {"delta_t_mm", so.delta_t_mm},
                        {"sigma_bar_mpa", so.sigmaBar()}, {"risk_radius_mm", so.risk_radius_mm}, {"material", job.material},
                        {"solid_voxel_mm", so.solid.voxel_size_mm}, {"fea_voxel_mm", so.analysis.voxel_size_mm},
                        {"load_n", so.analysis.three_point.load_n}, {"side", so.analysis.three_point.side},
                        {"split_angle_deg", job.split_angle_deg}};
  metrics["optimized"] = castFigures(coverage, optimized.energies.E_T, structural.solid, structural.analysis);
  metrics["optimized"]["cells"] = optimized.cells_end;
  metrics["optimized"]["solid"] = {{"closed", structural.solid.closed}, {"manifold", structural.solid.manifold},
                                   {"self_intersections_checked", structural.solid.self_intersections_checked},
                                   {"self_intersecting", structural.solid.self_intersecting},
                                   {"genus", structural.solid.genus}, {"triangles", structural.solid.solid.faceCount()}};
  metrics["optimized"]["thickness_mm"] = {
      {"min", *std::min_element(structural.thickness_mm.begin(), structural.thickness_mm.end())},
      {"max", *std::max_element(structural.thickness_mm.begin(), structural.thickness_mm.end())}};
  json baseline_trials = json::array();
  if (baseline)
    for (const auto& trial : baseline->history)
      baseline_trials.push_back({{"cells", trial.cells}, {"max_iterations", trial.max_iterations},
                                 {"covered_area_mm2", std::isnan(trial.covered_area_mm2) ? json(nullptr) : json(trial.covered_area_mm2)}});
  metrics["uniform_pattern"] = baseline ? json{{"coverage", baseline->pattern.energies.coveredFraction()},
                                               {"E_T", baseline->pattern.energies.E_T},
                                               {"cells", baseline->pattern.cells_end},
                                               {"initial_cells", baseline->cells},
                                               {"lambda", 0},
                                               {"tolerance_met", baseline->tolerance_met},
                                               {"trials", baseline_trials}}
                                        : json(nullptr);
  metrics["uniform_thickness"] = castFigures(-1, -1, uniform.solid, uniform.analysis);
  metrics["uniform_thickness"]["thickness_mm"] = uniform.thickness_mm;
  metrics["uniform_thickness"]["weight_error"] = uniform.weight_error;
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
  metrics["pattern"] = patternFigures(optimized, band, job.lambda);
  metrics["halves"] = {{"pins", halves.pins}, {"pins_per_seam", {halves.pins_per_seam[0], halves.pins_per_seam[1]}},
                       {"slots", halves.slots}, {"volume_a_mm3", halves.volume_a}, {"volume_b_mm3", halves.volume_b},
                       {"triangles_a", halves.half_a.faceCount()}, {"triangles_b", halves.half_b.faceCount()},
                       {"plane_normal", vec(halves.plane_normal)}};
  metrics["backend"] = optimized.backend;
  metrics["device"] = mapped.device;
  std::vector<std::string> files{"half_a.stl", "half_b.stl", "cast.3mf", "solid.ply", "pattern.ply", "surface.ply", "generators.csv", "stress.vdb"};
  if (uniform_band) files.push_back("uniform_band.ply");
  files.push_back("metrics.json");
  json outputs = json::array();
  for (const auto& f : files) outputs.push_back((out / f).string());
  metrics["outputs"] = outputs;
  metrics["warnings"] = warnings;

  const auto write_start = Clock::now();
  fs::create_directories(out);
  // Independent files, each written to a temporary name and renamed: side by side.
  tbb::parallel_invoke([&] { mesh::writeMesh(out / "half_a.stl", halves.half_a); },
                       [&] { mesh::writeMesh(out / "half_b.stl", halves.half_b); },
                       [&] { mesh::write3mf(out / "cast.3mf", {{"half_a", &halves.half_a}, {"half_b", &halves.half_b}}); },
                       [&] { mesh::writeMesh(out / "solid.ply", solid_fields); },
                       [&] { mesh::writeMesh(out / "pattern.ply", pattern_surface); },
                       [&] {
                         mesh::writeMesh(out / "surface.ply", scan_surface);
                         writeFileAtomically(out / "generators.csv", [&](std::ostream& os) { os << generators; });
                         if (uniform_band) mesh::writeMesh(out / "uniform_band.ply", uniform_band->surface);
                       },
                       [&] {
                         fea::writeFieldsVdb(out / "stress.vdb", structural.analysis.level, structural.analysis.von_mises_mpa,
                                             structural.analysis.displacement_mm);
                       });
  timings["write"] = secondsSince(write_start);
  timings["total"] = secondsSince(start);
  metrics["timings_s"] = timings;
  const std::string text = metrics.dump(2);
  writeFileAtomically(out / "metrics.json", [&](std::ostream& os) { os << text << "\n"; });

  for (const auto& w : warnings) std::cerr << "castforge: warning: " << w.get<std::string>() << "\n";
  char line[512];
  std::ostringstream s;
  s << "wrote " << out.string() << ": half_a.stl, half_b.stl, cast.3mf, solid.ply, pattern.ply, surface.ply, generators.csv, stress.vdb"
    << (uniform_band ? ", uniform_band.ply" : "") << ", metrics.json\n";
  s << "                      coverage      E_T   weight g  peak MPa  stiffness N/mm\n";
  std::snprintf(line, sizeof line, "  optimized           %8.3f %8.0f %10.1f %9.2f %15.0f\n", coverage, optimized.energies.E_T,
                structural.solid.weight_g, structural.analysis.peak_von_mises_mpa, structural.analysis.stiffness_n_per_mm);
  s << line;
  if (baseline) {
    std::snprintf(line, sizeof line, "  uniform pattern     %8.3f %8.0f\n", baseline->pattern.energies.coveredFraction(),
                  baseline->pattern.energies.E_T);
    s << line;
  }
  std::snprintf(line, sizeof line, "  uniform thickness   %8s %8s %10.1f %9.2f %15.0f   (t = %.2f mm)\n", "", "", uniform.solid.weight_g,
                uniform.analysis.peak_von_mises_mpa, uniform.analysis.stiffness_n_per_mm, uniform.thickness_mm);
  s << line;
  std::snprintf(line, sizeof line, "  thickness %.2f..%.2f mm after %zu FEA runs (%s); %d pins, %d strap slots; %.1f s\n",
                metrics["optimized"]["thickness_mm"]["min"].get<double>(), metrics["optimized"]["thickness_mm"]["max"].get<double>(),
                structural.history.size(), structural.stop_reason.c_str(), halves.pins, halves.slots, secondsSince(start));
  s << line;
  printResult(false, metrics, s.str());
}

}  // namespace

void addDesignCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "design",
      "Design a two-piece thermal-comfort cast end to end (paper 1): cast region, thermal capture, sensitivity C, optimized "
      "Hollowed Voronoi pattern and uniform baseline, solid with FEA-driven thickness (Eq. 8), uniform-thickness comparison, "
      "two interlocking halves. Writes OUT/half_a.stl, half_b.stl, cast.3mf, solid.ply, pattern.ply, surface.ply, generators.csv, "
      "stress.vdb, uniform_band.ply, metrics.json "
      "(docs/design-job.md)");
  struct Args {
    std::string job_file;
    DesignJob job;
    std::optional<std::string> sample, mesh, body_part, capture, thermal, region, output, material, side;
    std::optional<std::size_t> cells, triangles;
    std::optional<double> r, lambda, t_min, t_max, delta_t, sigma_bar, safety_factor, load_n, split_angle, solid_voxel, fea_voxel;
    std::optional<uint64_t> seed;
    std::optional<int> structural_iterations;
  };
  auto args = std::make_shared<Args>();
  cmd->add_option("JOB", args->job_file, "Job file (JSON, docs/design-job.md); flags override its fields");
  cmd->add_option("--sample", args->sample, "A generated sample with its synthetic capture: forearm, lower-leg or neck");
  cmd->add_option("--triangles", args->triangles, "--sample: triangles of the sample (default 120000)");
  cmd->add_option("--mesh", args->mesh, "A scan (STL, OBJ, PLY, OFF; mm)");
  cmd->add_option("--body-part", args->body_part, "--mesh: forearm, lower-leg or neck (alpha of Eq. 2)");
  cmd->add_option("--capture", args->capture, "--mesh: capture.json of the thermal images (docs/capture-format.md)");
  cmd->add_option("--thermal", args->thermal, "--mesh: 'synthetic' to generate a plausible capture instead of --capture");
  cmd->add_option("--region", args->region,
                  "--mesh: auto (trim to the tube along the principal axis, cutting input.region_margin_fraction of the "
                  "length off each end), none, or cutting planes 'px,py,pz,nx,ny,nz;px,py,pz,nx,ny,nz' (mm, the side the "
                  "normal points to is kept)");
  cmd->add_option("-o,--out,--output", args->output, "Output folder (created if missing)");
  cmd->add_option("--cells", args->cells, "pattern.cells: generators at the start (default 1000)");
  cmd->add_option("-r,--r", args->r, "pattern.r_mm: band half-width, mm (default 1.5)");
  cmd->add_option("--lambda", args->lambda, "pattern.lambda: contrast coefficient (default 75)");
  cmd->add_option("--seed", args->seed, "pattern.seed (default 0)");
  cmd->add_option("--t-min", args->t_min, "thickness.t_min_mm (default 4)");
  cmd->add_option("--t-max", args->t_max, "thickness.t_max_mm (default 6)");
  cmd->add_option("--delta-t", args->delta_t, "thickness.delta_t_mm (default 0.5)");
  cmd->add_option("--sigma-bar", args->sigma_bar, "thickness.sigma_bar_mpa (default yield 25 / safety factor 2)");
  cmd->add_option("--safety-factor", args->safety_factor, "thickness.safety_factor (default 2)");
  cmd->add_option("--structural-iterations", args->structural_iterations, "thickness.max_iterations (default 10)");
  cmd->add_option("--material", args->material, "solid.material: pla (1.25 g/cm^3) or pp (0.946 g/cm^3)");
  cmd->add_option("--solid-voxel", args->solid_voxel, "solid.voxel_size_mm (default 0.5, at most 0.5)");
  cmd->add_option("--fea-voxel", args->fea_voxel, "fea.voxel_size_mm (default 1)");
  cmd->add_option("--load-n", args->load_n, "fea.load_n: 3-point bending load, N (default 200)");
  cmd->add_option("--side", args->side, "fea.side: loaded side, +x -x +y -y +z -z (default +y)");
  cmd->add_option("--split-angle", args->split_angle, "split.angle_deg: cutting plane about the limb axis (default 0)");
  cmd->callback([args] {
    DesignJob job;
    if (!args->job_file.empty()) readJobFile(args->job_file, job);
    auto set = [](auto& field, const auto& flag) {
      if (flag) field = *flag;
    };
    if (args->sample) job.sample = *args->sample, job.mesh.clear();
    if (args->mesh) job.mesh = *args->mesh, job.sample.clear();
    set(job.sample_triangles, args->triangles);
    set(job.body_part, args->body_part);
    if (args->capture) job.capture = *args->capture, job.thermal = "capture";
    set(job.thermal, args->thermal);
    if (args->region) {
      job.region_planes.clear();
      if (*args->region == "auto" || *args->region == "none") {
        job.region = *args->region;
      } else {
        job.region = "planes";
        std::stringstream list(*args->region);
        std::string plane;
        while (std::getline(list, plane, ';'))
          if (!plane.empty()) job.region_planes.push_back(plane);
      }
    }
    set(job.output, args->output);
    set(job.cells, args->cells);
    set(job.r_mm, args->r);
    set(job.lambda, args->lambda);
    set(job.seed, args->seed);
    set(job.structural.t_min_mm, args->t_min);
    set(job.structural.t_max_mm, args->t_max);
    set(job.structural.delta_t_mm, args->delta_t);
    if (args->sigma_bar) job.structural.sigma_bar_mpa = *args->sigma_bar;
    set(job.structural.safety_factor, args->safety_factor);
    set(job.structural.max_iterations, args->structural_iterations);
    set(job.material, args->material);
    set(job.structural.solid.voxel_size_mm, args->solid_voxel);
    set(job.structural.analysis.voxel_size_mm, args->fea_voxel);
    set(job.structural.analysis.three_point.load_n, args->load_n);
    set(job.structural.analysis.three_point.side, args->side);
    set(job.split_angle_deg, args->split_angle);
    runDesign(job);
  });
}

}  // namespace castforge::cli
