// The design job: the job file's strict reading, validate(job) built from the stages' validates, and
// the material rule (one preset sets E, nu, density and yield for every stage).
#include <gtest/gtest.h>

#include <chrono>
#include <string>

#include "core/error.h"
#include "design/design.h"
#include "design/design_job.h"
#include "fea/material.h"

using namespace castforge;
using namespace castforge::design;

namespace {

/// The message of the InputError that parsing and validating `json` throws ("" when none).
std::string refusal(const std::string& json) {
  try {
    validate(parseDesignJob(json, "job.json"));
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

}  // namespace

TEST(DesignJob, defaults_are_the_papers_and_validate) {
  DesignJob job;
  job.output = "out";
  EXPECT_NO_THROW(validate(job));
  EXPECT_EQ(job.pattern.initial_cells, 1000u);
  EXPECT_DOUBLE_EQ(job.pattern.band_width_mm, 1.5);
  EXPECT_DOUBLE_EQ(job.pattern.lambda, 75);
  EXPECT_DOUBLE_EQ(job.structural.t_min_mm, 4);
  EXPECT_DOUBLE_EQ(job.structural.t_max_mm, 6);
  EXPECT_DOUBLE_EQ(job.split.voxel_size_mm, 0.5);
  EXPECT_EQ(job.material.name, "PLA");
  EXPECT_DOUBLE_EQ(job.material.yield_stress_mpa, 25);  // paper 2, Eq. 4
}

TEST(DesignJob, a_bad_field_is_refused_with_its_path_and_value_before_any_work) {
  struct Case {
    const char* json;
    const char* expect;
  };
  const Case cases[] = {
      {R"({"input": {"sample": "forearm"}, "pattern": {"cels": 10}, "output": "o"})", "job.json: pattern.cels is not a known field"},
      {R"({"input": {"sample": "forearm"}, "thickness": {"t_min_mm": 7, "t_max_mm": 6}, "output": "o"})",
       "job.json: thickness.t_min_mm = 7 is above thickness.t_max_mm = 6"},
      {R"({"input": {"sample": "forearm"}, "pattern": {"lambda": -1}, "output": "o"})", "job.json: pattern.lambda = -1"},
      {R"({"input": {"sample": "forearm"}, "pattern": {"cells": -5}, "output": "o"})", "job.json: pattern.cells = -5 must be a non-negative whole number"},
      {R"({"input": {"sample": "forearm"}, "pattern": {"cells": 0}, "output": "o"})", "job.json: pattern.cells = 0 must be at least 1"},
      {R"({"input": {"sample": "forearm"}, "pattern": {"r_mm": 0}, "output": "o"})", "job.json: pattern.r_mm = 0 must be a positive number"},
      {R"({"input": {"sample": "forearm"}, "fea": {"side": "+w"}, "output": "o"})", "fea.side"},
      {R"({"input": {"sample": "forearm"}, "fea": {"load_n": 0}, "output": "o"})", "fea.load_n = 0"},
      {R"({"input": {"sample": "forearm"}, "fea": {"support_fraction": 0.6}, "output": "o"})", "fea.support_fraction = 0.6"},
      {R"({"input": {"sample": "forearm"}, "split": {"voxel_size_mm": 2}, "output": "o"})", "split.voxel_size_mm = 2"},
      {R"({"input": {"sample": "forearm"}, "solid": {"clearance_mm": -1}, "output": "o"})", "solid.clearance_mm = -1"},
      {R"({"input": {"sample": "forearm"}, "solid": {"material": "steel"}, "output": "o"})", "solid.material = steel"},
      {R"({"input": {"sample": "forearm"}, "thickness": {"safety_factor": 0}, "output": "o"})", "thickness.safety_factor = 0"},
      {R"({"input": {"sample": "forearm"}, "thickness": {"max_iterations": 0}, "output": "o"})", "thickness.max_iterations = 0"},
      {R"({"input": {"mesh": "x.stl", "body_part": "forearm", "region_margin_fraction": 0.6}, "output": "o"})",
       "input.region_margin_fraction = 0.6"},
      {R"({"input": {"mesh": "x.stl", "body_part": "forearm", "thermal": "synthetic", "capture": "c.json"}, "output": "o"})",
       "contradicts"},
      {R"({"input": {"sample": "forearm"}})", "output is required"},
      {R"({"input": {"mesh": "x.stl", "body_part": "forearm"}, "output": "o"})",
       "job.json: input.mesh needs thermal input: input.capture (--capture capture.json"},
  };
  for (const Case& c : cases) {
    const auto start = std::chrono::steady_clock::now();
    const std::string message = refusal(c.json);
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    EXPECT_NE(message.find(c.expect), std::string::npos) << c.json << "\n  gave: " << message;
    EXPECT_LT(seconds, 1.0) << c.json;
  }
}

TEST(DesignJob, the_job_file_maps_onto_the_stage_options) {
  const DesignJob job = parseDesignJob(R"({
    "input": {"mesh": "scan.stl", "units": "cm", "body_part": "lower-leg", "capture": "c/capture.json",
              "region": [[0, 0, 10, 0, 0, 2], [0, 0, 200, 0, 0, -1]]},
    "pattern": {"cells": 300, "r_mm": 2, "lambda": 10, "seed": 7, "max_iterations": 20},
    "thickness": {"t_min_mm": 3, "t_max_mm": 5, "safety_factor": 3},
    "solid": {"material": "petg", "voxel_size_mm": 0.4},
    "fea": {"voxel_size_mm": 2, "load_n": 150, "side": "-x"},
    "split": {"angle_deg": 30},
    "output": "out"})",
                                       "job.json");
  const auto& scan = std::get<ScanInput>(job.input);
  EXPECT_EQ(scan.mesh, "scan.stl");
  EXPECT_EQ(scan.units, "cm");
  EXPECT_EQ(scan.part, BodyPart::LowerLeg);
  ASSERT_TRUE(scan.capture);
  EXPECT_EQ(*scan.capture, "c/capture.json");
  const auto& planes = std::get<PlaneRegion>(scan.region).planes;
  ASSERT_EQ(planes.size(), 2u);
  EXPECT_DOUBLE_EQ(planes[0].normal.z(), 1);  // normalized
  EXPECT_EQ(job.pattern.initial_cells, 300u);
  EXPECT_DOUBLE_EQ(job.pattern.band_width_mm, 2);
  EXPECT_EQ(job.pattern.seed, 7u);
  EXPECT_DOUBLE_EQ(job.structural.t_min_mm, 3);
  EXPECT_DOUBLE_EQ(job.structural.safety_factor, 3);
  EXPECT_EQ(job.material.name, "PETG");
  EXPECT_DOUBLE_EQ(job.structural.analysis.three_point.load_n, 150);
  EXPECT_EQ(job.structural.analysis.three_point.side, "-x");
  EXPECT_DOUBLE_EQ(job.split.angle_deg, 30);
  EXPECT_NO_THROW(validate(job));

  const DesignJob masked = parseDesignJob(R"({"input": {"mesh": "s.ply", "body_part": "neck", "thermal": "synthetic", "region": {"mask": "keep"}}, "output": "o"})", "j");
  EXPECT_EQ(std::get<MaskRegion>(std::get<ScanInput>(masked.input).region).property, "keep");
  const DesignJob whole = parseDesignJob(R"({"input": {"mesh": "s.ply", "body_part": "neck", "thermal": "synthetic", "region": "none"}, "output": "o"})", "j");
  EXPECT_TRUE(std::holds_alternative<WholeScan>(std::get<ScanInput>(whole.input).region));
}

TEST(DesignJob, the_material_sets_stiffness_density_and_yield_for_every_stage) {
  DesignJob job = parseDesignJob(R"({"input": {"sample": "forearm"}, "solid": {"material": "pp"}, "output": "o"})", "job.json");
  const fea::Material pp = fea::materialPreset(fea::MaterialPreset::PP);
  EXPECT_EQ(job.material.name, "PP");
  const solid::StructuralOptions so = structuralOptions(job);
  EXPECT_DOUBLE_EQ(so.yield_stress_mpa, pp.yield_stress_mpa);
  EXPECT_DOUBLE_EQ(so.yield_stress_mpa, 20);                 // not PLA's 25 MPa
  EXPECT_DOUBLE_EQ(so.sigmaBar(), 20 / job.structural.safety_factor);
  EXPECT_DOUBLE_EQ(so.solid.density_g_per_cm3, pp.density_g_per_cm3);
  EXPECT_DOUBLE_EQ(so.analysis.material.youngs_modulus_mpa, 1500);
  EXPECT_DOUBLE_EQ(so.analysis.material.poisson_ratio, pp.poisson_ratio);

  // thickness.yield_stress_mpa overrides the preset's yield; sigma_bar_mpa overrides both.
  job = parseDesignJob(R"({"input": {"sample": "forearm"}, "solid": {"material": "pp"}, "thickness": {"yield_stress_mpa": 30}, "output": "o"})", "j");
  EXPECT_DOUBLE_EQ(structuralOptions(job).yield_stress_mpa, 30);
  job = parseDesignJob(R"({"input": {"sample": "forearm"}, "thickness": {"sigma_bar_mpa": 7}, "output": "o"})", "j");
  EXPECT_DOUBLE_EQ(structuralOptions(job).sigmaBar(), 7);

  for (const char* name : {"pla", "pp", "petg", "pa12", "nylon", "PLA"}) {
    const fea::Material m = fea::materialPreset(fea::parseMaterialPreset(name, "--material"));
    EXPECT_NO_THROW(fea::validate(m, "material")) << name;
    EXPECT_GT(m.yield_stress_mpa, 0) << name;
  }
  EXPECT_THROW(fea::parseMaterialPreset("steel", "--material"), InputError);
}

namespace castforge::design {
namespace {

TEST(DesignResources, the_estimate_refuses_what_cannot_fit_before_any_work) {
  DesignJob job;
  job.input = SampleInput{};
  job.output = "o";
  // The measurement behind the constants: the 24k-triangle forearm region, 52,600 mm^2, t_max 4 mm,
  // h = 0.5 mm peaked at 0.78 GB and h = 0.3 mm at 1.80 GB (docs/reliability.md).
  job.structural.t_max_mm = 4;
  job.structural.solid.voxel_size_mm = 0.5;
  ResourceEstimate e = estimateResources(job, 52600);
  EXPECT_NEAR(e.peak_memory_bytes / 1e9, 0.78, 0.1);
  job.structural.solid.voxel_size_mm = 0.3;
  e = estimateResources(job, 52600);
  EXPECT_NEAR(e.peak_memory_bytes / 1e9, 1.80, 0.15);
  // The defaults fit 8 GB; a 0.1 mm solid on the same region (~350 M voxels) does not, and the
  // message names the field and both figures.
  job.structural.t_max_mm = 6;
  job.structural.solid.voxel_size_mm = 0.5;
  EXPECT_NO_THROW(checkResources(job, 52600, 8e9));
  job.structural.solid.voxel_size_mm = 0.1;
  try {
    checkResources(job, 52600, 8e9);
    FAIL() << "a 0.1 mm solid should not fit 8 GB";
  } catch (const InputError& error) {
    const std::string what = error.what();
    EXPECT_NE(what.find("solid.voxel_size_mm = 0.1"), std::string::npos) << what;
    EXPECT_NE(what.find("over the 8 GB"), std::string::npos) << what;
  }
  EXPECT_GT(physicalMemoryBytes(), 1e9);
}

}  // namespace
}  // namespace castforge::design
