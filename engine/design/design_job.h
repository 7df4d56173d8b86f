#pragma once
// @brief A design job: everything one run of the thermal-comfort pipeline (paper 1) needs, typed.
//
//   using namespace castforge::design;
//   DesignJob job;                                       // the paper's defaults
//   job.input = SampleInput{.part = BodyPart::Forearm};
//   job.structural.safety_factor = 4;
//   job.output = "out/cast";
//   validate(job);                                       // InputError naming the field, before any work
//   DesignJob from_file = readDesignJob("job.json");     // the JSON schema of docs/design-job.md
//
// The job file's fields map one to one onto the stages' Options structs; validate(job) is built from
// each stage's public validate(options, path), so a bad field is refused with its job-file path
// ("job.json: thickness.t_min_mm = 7 is above thickness.t_max_mm = 6").

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <variant>
#include <vector>

#include "fea/material.h"
#include "mesh/scan_preparation.h"
#include "mesh/trim.h"
#include "pattern/hollowed_voronoi.h"
#include "sample/body_part.h"
#include "thermal/skin_under_cast.h"
#include "solid/split.h"
#include "solid/structural.h"

namespace castforge::design {

/// One body-part enum for the sample generator, alpha of Eq. 2 and the synthetic capture.
using BodyPart = sample::BodyPart;

/// The cast region of a scan: what part of it the cast covers.
struct AutoRegion {
  /// Cut this fraction of the limb's length off each end, perpendicular to the limb axis
  /// (mesh::limbRegion): closed ends (a foot, a stump) and ragged scan borders go. In [0, 0.4).
  double margin_fraction = 0.08;
};
/// The scan is the cast region already (two end loops and any openings: mesh::requireCastRegion).
struct WholeScan {};
/// Cutting planes, each keeping the side its normal points to.
struct PlaneRegion {
  std::vector<mesh::CuttingPlane> planes;
};
/// The vertices where a per-vertex property is non-zero (mesh::trimByMask).
struct MaskRegion {
  std::string property;
};
using Region = std::variant<AutoRegion, WholeScan, PlaneRegion, MaskRegion>;

/// An embedded sample body part with its synthetic thermal capture.
struct SampleInput {
  BodyPart part = BodyPart::Forearm;
  uint64_t seed = 0;                  ///< 0: the nominal shape (docs/samples.md)
  std::size_t triangles = 120000;     ///< approximate face count
};

/// A scan of the patient.
struct ScanInput {
  std::filesystem::path mesh;         ///< STL, OBJ, PLY or OFF
  /// The file's unit: auto (default: mm unless the scan is a limb only in cm, m or in, which is then
  /// used with a warning; mesh::resolveLimbUnits), mm, cm, m or in.
  std::string units = "auto";
  /// Repair, hole filling and remeshing of the scan before the region is cut (mesh::prepareScan):
  /// input.max_hole_perimeter_mm (40), input.target_edge_mm (1.5), input.remesh (true).
  mesh::ScanPreparationOptions preparation;
  BodyPart part = BodyPart::Forearm;  ///< sets alpha of Eq. 2 and the synthetic capture's anatomy
  Region region = AutoRegion{};
  /// The thermal capture (capture.json, docs/capture-format.md).
  std::optional<std::filesystem::path> capture;
  /// input.thermal = synthetic (--thermal synthetic): a synthetic capture is rendered for the scan
  /// (for trying the tool without a thermal camera), and every output says so. A scan needs this or
  /// a capture: temperatures are never invented silently.
  bool synthetic_thermal = false;
};

using Input = std::variant<SampleInput, ScanInput>;

struct DesignJob {
  std::string source = "command line";  ///< the job file, named in messages
  Input input = SampleInput{};
  uint64_t thermal_seed = 0;            ///< of the synthetic capture, where one is rendered
  /// Pattern stage (Eqs. 3-7): initial_cells 1000, band_width_mm (r) 1.5, lambda 75, seed 0,
  /// max_iterations 60. Its progress and backend are set by runDesign.
  pattern::PatternOptions pattern;
  /// The printing material: stiffness and Poisson ratio for the FEA, density for the weight, yield
  /// stress for sigma_bar = yield / safety_factor (unless structural.sigma_bar_mpa is set).
  fea::Material material = fea::materialPreset(fea::MaterialPreset::PLA);
  /// Thickness loop (Eq. 8), the solid Q (structural.solid) and its FEA (structural.analysis).
  /// structural.yield_stress_mpa, structural.solid.density_g_per_cm3 and structural.analysis.material
  /// are taken from `material` by runDesign.
  solid::StructuralOptions structural;
  solid::SplitOptions split;            ///< angle_deg 0; voxel_size_mm 0.5 for the design
  /// The skin temperature under the cast (comfort.conduction_length_mm, default 5 mm; the body part
  /// is the input's): theta, the local sensation and metrics.json "comfort".
  thermal::SkinUnderCastOptions comfort;
  /// fea.model: "assembly" (default, true): the FEA of the thickness loop and of the reports is the
  /// two halves joined only at the pins (solid/assembly.h), the one-piece solid is analysed once more
  /// for comparison; "one-piece" (false): the solid Q as one body, as the paper does.
  bool analyse_assembly = true;
  std::filesystem::path output;         ///< the design folder (created if missing)

  DesignJob();
};

/// fea.model / --fea-model: "assembly" -> true, "one-piece" -> false; anything else throws
/// InputError naming `field` and the value.
bool parseAnalysisModel(const std::string& model, const std::string& field);

/// The body part of either input.
BodyPart bodyPart(const Input& input);
BodyPart bodyPart(const DesignJob& job);

/// Every check that needs no mesh, before any work; throws InputError "<source>: <path> = <value> ...".
/// Checks that depend on the cast region (cells per triangle, r against the cell size) run in
/// runDesign right after the region is known, before the thermal stage.
void validate(const DesignJob& job);

/// The job file (docs/design-job.md): strict JSON, every key known, every value of its type.
DesignJob readDesignJob(const std::filesystem::path& path);
/// The same from JSON text; `source` names it in messages.
DesignJob parseDesignJob(const std::string& json_text, const std::string& source);


}  // namespace castforge::design
