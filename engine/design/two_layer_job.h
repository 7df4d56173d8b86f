#pragma once
// @brief The two-layer cast of the consistently-fitting paper (design --cast two-layer): the rigid
// outer layer (OuterLayerJob) and the flexible inner layer (InnerLayerJob) of one limb, in one folder.
// The two share the cast region (prepared once), its ends, and the seam plane: the inner layer is cut
// and stitched on the outer layer's split plane (inner.seam.angle_deg = outer.split.angle_deg), and
// S_o, where the outer layer lies, is the region 1 mm out, the inner layer's thickness.
//
//   TwoLayerDesign d = runTwoLayer(outer_job, inner_job);
//   writeTwoLayerFolder(d, "out/cast");   // outer_a/b.stl, outer.3mf, ..., inner_layout.svg, ..., metrics.json

#include <filesystem>
#include <nlohmann/json_fwd.hpp>
#include <string>
#include <vector>

#include "design/inner_layer_job.h"
#include "design/outer_layer_job.h"

namespace castforge::design {

struct TwoLayerDesign {
  OuterLayerDesign outer;
  InnerLayerDesign inner;
  std::vector<std::string> warnings;
  double total_s = 0;
};

/// inner_job.input is replaced by outer_job.input and its seam angle by the split's. Throws what the
/// two jobs throw.
TwoLayerDesign runTwoLayer(const OuterLayerJob& outer_job, InnerLayerJob inner_job, const Progress& progress = {});

std::vector<std::string> twoLayerFolderFiles();
void writeTwoLayerFolder(TwoLayerDesign& design, const std::filesystem::path& folder);
void writeTwoLayerFolder(TwoLayerDesign& design, OutputFolder& folder);

/// metrics.json: {"format", "kind": "two-layer", "input", "material", "normal", "outer", "inner",
/// "timings_s", "warnings", "outputs"}.
nlohmann::json twoLayerMetrics(const TwoLayerDesign& design, const std::filesystem::path& folder);

}  // namespace castforge::design
