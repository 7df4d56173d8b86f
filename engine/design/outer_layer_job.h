#pragma once
// @brief The rigid outer layer of the consistently-fitting paper as one job: input -> cast region ->
// thermal capture -> C, rho -> outer::buildOuterLayer -> the outer-layer folder.
//
//   OuterLayerJob job;                                  // forearm sample, PLA, 150 sites, r 3 mm
//   job.output = "out/outer";
//   OuterLayerDesign d = runOuterLayer(job, progress);
//   writeOuterLayerFolder(d, job.output);                // outer_a.stl, outer_b.stl, outer.3mf, ...
//
// The folder (docs/outer-layer.md): outer_a.stl and outer_b.stl (the two pieces, perforated for cable
// ties), outer.3mf (both), outer_surface.ply (S_h with rho, cell, thickness_mm, von_mises_mpa per
// vertex), outer_region.ply (S_o with T, tau, C, rho and the CVT cell of each face), cells.csv (one
// row per site) and metrics.json (kind "outer-layer", its object "outer").

#include <nlohmann/json_fwd.hpp>

#include <filesystem>
#include <string>
#include <vector>

#include "core/output_folder.h"
#include "core/progress.h"
#include "design/design.h"
#include "design/design_job.h"
#include "fea/material.h"
#include "outer/outer_layer.h"

namespace castforge::design {

struct OuterLayerJob {
  std::string source = "command line";
  Input input = SampleInput{};
  uint64_t thermal_seed = 0;            ///< of the synthetic capture, where one is rendered
  /// E, nu for the FEA, density for the weight, the yield as chi of Eq. 4 (runOuterLayer puts them
  /// into `outer`).
  fea::Material material = fea::materialPreset(fea::MaterialPreset::PLA);
  outer::OuterLayerOptions outer = outer::outerLayerOptions(material);
  std::filesystem::path output;
};

/// Every check that needs no mesh; throws InputError "<source>: outer.<field> = <value> ...".
void validate(const OuterLayerJob& job);
/// The job's outer-layer options with the material's constants in place.
outer::OuterLayerOptions outerLayerOptions(const OuterLayerJob& job, const Progress& progress = {});

struct OuterLayerDesign {
  OuterLayerJob job;
  PreparedRegion prepared;              ///< the cast region with T, tau, C, rho
  outer::OuterLayer layer;
  std::vector<std::string> warnings;    ///< "stage: what happened", also in metrics.json
  struct Timings {
    double input_s = 0, thermal_s = 0, outer_surface_s = 0, outer_thickness_s = 0, uniform_s = 0, split_s = 0;
    double write_s = 0, total_s = 0;
  } timings;
};

/// Runs the job. Throws InputError for bad input, Error for failures, Cancelled from `progress`.
OuterLayerDesign runOuterLayer(const OuterLayerJob& job, const Progress& progress = {});

/// The files writeOuterLayerFolder writes, metrics.json last.
std::vector<std::string> outerLayerFolderFiles();
void writeOuterLayerFolder(OuterLayerDesign& design, const std::filesystem::path& folder);
void writeOuterLayerFolder(OuterLayerDesign& design, OutputFolder& folder);
/// The outer layer's files into `folder`'s staging directory, without metrics.json or the commit
/// (design --cast two-layer writes the inner layer's beside them).
void writeOuterLayerFiles(OuterLayerDesign& design, OutputFolder& folder);

/// metrics.json: {"format", "kind": "outer-layer", "input", "material", "outer", "timings_s", "warnings", "outputs"}.
nlohmann::json outerLayerMetrics(const OuterLayerDesign& design, const std::filesystem::path& folder);

}  // namespace castforge::design
