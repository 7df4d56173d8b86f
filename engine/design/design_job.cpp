#include "design/design_job.h"

#include <algorithm>
#include <fstream>
#include <sstream>

#include "core/checks.h"
#include "core/json_fields.h"
#include "core/text.h"
#include "fea/load_case.h"
#include "mesh/mesh_io.h"

namespace castforge::design {

namespace fs = std::filesystem;
using nlohmann::json;

DesignJob::DesignJob() {
  // The halves' level sets: 0.25 mm (SplitOptions' default) quadruples the triangles and the time
  // for no visible gain at a printer's resolution.
  split.voxel_size_mm = 0.5;
}

bool parseAnalysisModel(const std::string& model, const std::string& field) {
  if (model == "assembly") return true;
  if (model == "one-piece") return false;
  throw InputError(field + " = \"" + model + "\" must be \"assembly\" (the two halves joined at the pins) or \"one-piece\"");
}

BodyPart bodyPart(const Input& input) {
  return std::visit([](const auto& in) { return in.part; }, input);
}
BodyPart bodyPart(const DesignJob& job) { return bodyPart(job.input); }

namespace {

void validateRegion(const Region& region) {
  if (const auto* a = std::get_if<AutoRegion>(&region)) {
    if (!(a->margin_fraction >= 0 && a->margin_fraction < 0.4))
      check::fail("input", "region_margin_fraction", a->margin_fraction, "must be in [0, 0.4)");
  } else if (const auto* p = std::get_if<PlaneRegion>(&region)) {
    if (p->planes.empty()) throw InputError("input.region needs at least one plane");
    for (std::size_t k = 0; k < p->planes.size(); ++k) {
      const auto& plane = p->planes[k];
      const std::string at = "input.region[" + std::to_string(k) + "]";
      if (!plane.point.allFinite()) throw InputError(at + ": the point must be finite");
      if (!(plane.normal.norm() > 0) || !plane.normal.allFinite()) throw InputError(at + ": the normal must be a finite non-zero vector");
    }
  } else if (const auto* m = std::get_if<MaskRegion>(&region)) {
    if (m->property.empty()) throw InputError("input.region.mask must name a vertex property");
  }
}

void validateJobFields(const DesignJob& job) {
  if (const auto* s = std::get_if<SampleInput>(&job.input)) {
    (void)s;  // the part is an enum; the triangle count is checked by the generator
  } else {
    const auto& scan = std::get<ScanInput>(job.input);
    if (scan.mesh.empty()) throw InputError("input.mesh must name a scan file");
    mesh::checkLimbUnits(scan.units, "input.units");
    mesh::validate(scan.preparation, "input");
    if (scan.capture && scan.capture->empty()) throw InputError("input.capture must name a capture.json");
    validateRegion(scan.region);
    if (!scan.capture && !scan.synthetic_thermal)
      throw InputError("input.mesh needs thermal input: input.capture (--capture capture.json: the patient's thermal "
                       "images) or input.thermal = synthetic (--thermal synthetic: invented temperatures, for trying the tool)");
    if (scan.capture && scan.synthetic_thermal)
      throw InputError("input.capture contradicts input.thermal = synthetic (give one of them)");
  }
  // The job file spells two of PatternOptions' fields its own way (cells, r_mm): checked under those
  // names first, so a message names the field the user wrote.
  check::atLeast((long long)std::min<std::size_t>(job.pattern.initial_cells, std::size_t(1) << 62), 1, "pattern", "cells");
  check::positive(job.pattern.band_width_mm, "pattern", "r_mm");
  pattern::validate(job.pattern, "pattern");
  fea::validate(job.material, "solid.material");
  solid::validate(job.structural.solid, "solid");
  solid::validate(job.structural.analysis, "fea");
  solid::validate(job.structural, "thickness");
  // A printer resolves about 0.5 mm: a coarser level set gives visibly faceted walls and rims.
  if (job.structural.solid.voxel_size_mm > 0.5 + 1e-12)
    check::fail("solid", "voxel_size_mm", job.structural.solid.voxel_size_mm, "must be at most 0.5 mm (printable resolution)");
  // The solid's level set must resolve the thinnest wall: two voxels across t_min.
  if (2 * job.structural.solid.voxel_size_mm > job.structural.t_min_mm)
    check::fail("solid", "voxel_size_mm", job.structural.solid.voxel_size_mm, "must be at most half of thickness.t_min_mm");
  solid::validate(job.split, "split");
  job.comfort.validate();
  if (job.output.empty()) throw InputError("output is required (-o DIR)");
}

/// [px, py, pz, nx, ny, nz] -> a plane with a unit normal.
mesh::CuttingPlane planeFrom(const json& p, const std::string& where, const JsonFields& fields) {
  if (!p.is_array() || p.size() != 6) fields.fail(where, "must be 6 numbers px, py, pz, nx, ny, nz (mm)");
  double v[6];
  for (std::size_t i = 0; i < 6; ++i) {
    if (!p[i].is_number()) fields.fail(where, "must hold numbers only");
    v[i] = p[i].get<double>();
  }
  mesh::CuttingPlane plane{{v[0], v[1], v[2]}, {v[3], v[4], v[5]}};
  if (!(plane.normal.norm() > 0) || !plane.normal.allFinite()) fields.fail(where, "needs a finite non-zero normal");
  plane.normal.normalize();
  return plane;
}

}  // namespace

void validate(const DesignJob& job) {
  try {
    validateJobFields(job);
  } catch (const InputError& e) {
    throw InputError(job.source + ": " + e.what());
  }
}

DesignJob parseDesignJob(const std::string& json_text, const std::string& source) {
  json doc;
  try {
    doc = json::parse(json_text);
  } catch (const json::parse_error& e) {
    throw InputError(source + ": not valid JSON: " + e.what());
  }
  DesignJob job;
  job.source = source;
  const std::string hint = "docs/design-job.md";
  JsonFields top(doc, "", source, hint);
  std::optional<double> yield_override;
  std::string material = std::string(fea::materialPresetName(fea::MaterialPreset::PLA));
  if (auto in = top.object("input")) {
    std::string sample, mesh, units = "auto", body_part, thermal, capture;
    SampleInput s;
    mesh::ScanPreparationOptions preparation;
    in->number("max_hole_perimeter_mm", preparation.max_hole_perimeter_mm);
    in->number("target_edge_mm", preparation.target_edge_mm);
    in->boolean("remesh", preparation.remesh);
    in->string("sample", sample);
    in->number("sample_seed", s.seed);
    in->number("sample_triangles", s.triangles);
    in->string("mesh", mesh);
    in->string("units", units);
    in->string("body_part", body_part);
    in->string("thermal", thermal);
    in->string("capture", capture);
    in->number("thermal_seed", job.thermal_seed);
    Region region = AutoRegion{};
    double margin = AutoRegion{}.margin_fraction;
    in->number("region_margin_fraction", margin);
    if (const json* r = in->value("region")) {
      if (r->is_string() && r->get<std::string>() == "auto") {
        region = AutoRegion{};
      } else if (r->is_string() && r->get<std::string>() == "none") {
        region = WholeScan{};
      } else if (r->is_object() && r->size() == 1 && r->contains("mask") && (*r)["mask"].is_string()) {
        region = MaskRegion{(*r)["mask"].get<std::string>()};
      } else if (r->is_array()) {
        PlaneRegion planes;
        for (std::size_t k = 0; k < r->size(); ++k)
          planes.planes.push_back(planeFrom((*r)[k], in->name("region") + "[" + std::to_string(k) + "]", *in));
        region = planes;
      } else {
        in->fail(in->name("region"), "must be \"auto\", \"none\", {\"mask\": \"PROPERTY\"} or an array of planes [px, py, pz, nx, ny, nz]");
      }
    }
    if (auto* a = std::get_if<AutoRegion>(&region)) a->margin_fraction = margin;
    in->finish();
    if (sample.empty() == mesh.empty())
      throw InputError(source + ": input needs exactly one of input.sample (--sample) and input.mesh (--mesh)");
    if (!sample.empty()) {
      s.part = sample::parseBodyPart(sample);
      // A sample brings its own body part, region and synthetic capture: a scan-only field given with it
      // would be silently unused, so it is refused.
      for (const char* scan_only : {"units", "body_part", "thermal", "capture", "region", "region_margin_fraction",
                                    "max_hole_perimeter_mm", "target_edge_mm", "remesh"})
        if (const json* v = in->value(scan_only))
          in->fail(in->name(scan_only), *v, "applies to input.mesh only (input.sample brings its own)");
      job.input = s;
    } else {
      ScanInput scan;
      scan.mesh = mesh;
      mesh::checkLimbUnits(units, source + ": input.units");
      scan.units = units;
      try {
        mesh::validate(preparation, "input");
      } catch (const InputError& e) {
        throw InputError(source + ": " + e.what());
      }
      scan.preparation = preparation;
      if (body_part.empty())
        throw InputError(source + ": input.body_part is required with input.mesh (forearm, lower-leg, neck or wrist: it sets alpha of Eq. 2)");
      scan.part = sample::parseBodyPart(body_part);
      if (!thermal.empty() && thermal != "synthetic" && thermal != "capture")
        throw InputError(source + ": input.thermal = " + thermal + " must be synthetic or capture");
      if (thermal == "capture" && capture.empty()) throw InputError(source + ": input.capture is required with input.thermal = capture");
      if (thermal == "synthetic" && !capture.empty())
        throw InputError(source + ": input.capture = " + capture + " contradicts input.thermal = synthetic (give one of them)");
      if (!capture.empty()) scan.capture = fs::path(capture);
      scan.synthetic_thermal = thermal == "synthetic";
      scan.region = region;
      job.input = scan;
    }
  }
  if (auto p = top.object("pattern")) {
    p->number("cells", job.pattern.initial_cells);
    p->number("r_mm", job.pattern.band_width_mm);
    p->number("lambda", job.pattern.lambda);
    p->number("seed", job.pattern.seed);
    p->number("max_iterations", job.pattern.max_iterations);
    p->finish();
  }
  auto& s = job.structural;
  if (auto t = top.object("thickness")) {
    t->number("t_min_mm", s.t_min_mm);
    t->number("t_max_mm", s.t_max_mm);
    t->number("delta_t_mm", s.delta_t_mm);
    t->optionalNumber("yield_stress_mpa", yield_override);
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
    q->string("material", material);
    q->finish();
  }
  job.material = fea::materialPreset(fea::parseMaterialPreset(material, source + ": solid.material"));
  if (yield_override) job.material.yield_stress_mpa = *yield_override;
  if (auto f = top.object("fea")) {
    f->number("voxel_size_mm", s.analysis.voxel_size_mm);
    f->number("load_n", s.analysis.three_point.load_n);
    f->string("side", s.analysis.three_point.side);
    f->number("support_fraction", s.analysis.three_point.support_fraction);
    f->number("patch_width_mm", s.analysis.three_point.patch_width_mm);
    f->number("support_width_mm", s.analysis.three_point.support_width_mm);
    f->number("contact_zone_mm", s.analysis.contact_zone_mm);
    f->number("direction_deg", s.analysis.three_point.direction_deg);
    f->number("load_directions", s.analysis.load_directions);
    std::string model;
    f->nonEmptyString("model", model);
    if (!model.empty()) job.analyse_assembly = parseAnalysisModel(model, source + ": " + f->name("model"));
    std::string load_case;
    f->nonEmptyString("load_case", load_case);
    if (!load_case.empty()) {
      // Read now: a bad file is refused before any work, naming its own field and value.
      s.analysis.load_case = fea::readLoadCase(load_case);
      for (const char* preset : {"load_n", "side", "support_fraction", "patch_width_mm", "support_width_mm", "direction_deg",
                                 "load_directions"})
        if (const json* v = f->value(preset))
          f->fail(f->name(preset), *v, "sets the 3-point preset, which fea.load_case replaces (give its three_point_bending there)");
    }
    f->finish();
  }
  if (auto sp = top.object("split")) {
    sp->number("angle_deg", job.split.angle_deg);
    sp->number("voxel_size_mm", job.split.voxel_size_mm);
    sp->number("seam_rim_mm", job.split.seam_rim_mm);
    sp->finish();
  }
  if (auto c = top.object("comfort")) {
    c->number("conduction_length_mm", job.comfort.conduction_length_mm);
    c->finish();
  }
  std::string output;
  top.string("output", output);
  job.output = output;
  top.finish();
  return job;
}

DesignJob readDesignJob(const fs::path& path) {
  if (fs::is_directory(path)) throw InputError(path.string() + ": is a folder, not a job file");
  std::ifstream in(path);
  if (!in) throw InputError(path.string() + ": cannot open the job file");
  std::stringstream text;
  text << in.rdbuf();
  return parseDesignJob(text.str(), path.string());
}

}  // namespace castforge::design
