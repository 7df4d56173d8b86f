#pragma once
// @brief The inner-layer job (castforge inner-layer, and the inner half of design --cast two-layer):
// the swollen limb's cast region (prepareRegionGeometry), its normal shape (a second scan mirrored and
// registered, or predicted by a swelling profile), inner::buildInnerLayer, and the folder with the
// cutting files, the deployed states and metrics.json's "inner" object.
//
//   InnerLayerJob job;                       // the forearm sample, predicted normal shape
//   InnerLayerDesign d = runInnerLayer(job);
//   writeInnerLayerFolder(d, "out/inner");   // inner_layout.svg/.dxf, inner_sheet.stl, inner_*.ply, metrics.json

#include <filesystem>
#include <nlohmann/json_fwd.hpp>
#include <string>
#include <vector>

#include "core/output_folder.h"
#include "core/progress.h"
#include "design/design.h"
#include "design/design_job.h"
#include "inner/inner_layer.h"
#include "inner/normal_shape.h"

namespace castforge::design {

/// Where S_n comes from.
struct NormalShape {
  /// A scan of the normal limb (STL, OBJ, PLY, OFF), or none: predicted from the swollen one.
  std::optional<std::filesystem::path> scan;
  std::string units = "auto";
  inner::SwellingProfile profile;             ///< the prediction's (8 % at mid-length)
  inner::RegistrationOptions registration;    ///< mirrored (the counterpart limb), ICP on 20 mm at each end
};

struct InnerLayerJob {
  std::string source = "command line";
  Input input = SampleInput{};                ///< the swollen limb
  NormalShape normal;
  inner::InnerLayerOptions inner;
  std::filesystem::path output;
};

/// Every check that needs no mesh; throws InputError "<source>: inner.<field> = <value> ...".
void validate(const InnerLayerJob& job);

struct InnerLayerDesign {
  InnerLayerJob job;
  PreparedRegion prepared;                    ///< the swollen limb's cast region
  mesh::TriangleMesh normal_surface;          ///< S_n as used
  std::optional<inner::NormalRegistration> registration;  ///< with --normal SCAN
  inner::InnerLayer layer;
  std::vector<std::string> warnings;
  struct Timings {
    double input_s = 0, normal_s = 0, inner_s = 0, write_s = 0, total_s = 0;
  } timings;
};

/// Throws InputError for bad input, Error for failures, Cancelled from `progress`.
InnerLayerDesign runInnerLayer(const InnerLayerJob& job, const Progress& progress = {});
/// The same on a region already prepared from job.input (design --cast two-layer shares the outer
/// layer's).
InnerLayerDesign runInnerLayer(const InnerLayerJob& job, PreparedRegion prepared, const Progress& progress = {});

/// The files writeInnerLayerFolder writes, metrics.json last.
std::vector<std::string> innerLayerFolderFiles();
void writeInnerLayerFolder(InnerLayerDesign& design, const std::filesystem::path& folder);
void writeInnerLayerFolder(InnerLayerDesign& design, OutputFolder& folder);
/// Writes the inner layer's files into `folder`'s staging directory (no metrics.json, no commit):
/// what design --cast two-layer puts beside the outer layer's.
void writeInnerLayerFiles(InnerLayerDesign& design, OutputFolder& folder);

/// metrics.json's "inner" object: linkages, openings, expansion ratios, errors, distances, timings.
nlohmann::json innerLayerJson(const InnerLayerDesign& design);
/// metrics.json: {"format", "kind": "inner-layer", "input", "normal", "inner", "timings_s", "warnings", "outputs"}.
nlohmann::json innerLayerMetrics(const InnerLayerDesign& design, const std::filesystem::path& folder);

}  // namespace castforge::design
