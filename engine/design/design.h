#pragma once
// @brief The whole thermal-comfort pipeline of paper 1 as one library call:
// scan (or sample) -> cast region -> thermal capture mapped -> C, rho -> optimized pattern and the
// uniform baseline -> band surface P -> structural enhancement (Q, FEA, Eq. 8) -> uniform-thickness
// comparison -> two halves, plus the fields the outputs carry.
//
//   using namespace castforge::design;
//   DesignJob job = readDesignJob("job.json");
//   DesignResult r = runDesign(job, progress);   // progress may cancel (throws Cancelled)
//   writeDesignFolder(r, job.output);            // design_folder.h: STL, 3MF, PLY, VDB, metrics.json
//   nlohmann::json m = designMetrics(r);         // the figures of metrics.json
//
// The stage order, the overlaps (stages that run side by side), the rules that join stages (rho = 1
// for paper 1's CVT, the material's constants, the limb axis) live here and nowhere else.

#include <nlohmann/json_fwd.hpp>

#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "core/machine.h"
#include "core/progress.h"
#include "design/design_job.h"
#include "mesh/triangle_mesh.h"
#include "pattern/cell_band.h"
#include "pattern/hollowed_voronoi.h"
#include "pattern/uniform_baseline.h"
#include "solid/split.h"
#include "solid/structural.h"
#include "thermal/skin_under_cast.h"

namespace castforge::design {

/// Wall-clock seconds of each stage (metrics.json "timings_s").
struct Timings {
  double input_s = 0;              ///< sample generation, or reading, repairing and trimming the scan
  double thermal_s = 0;            ///< capture (synthetic or loaded), mapping, C and rho
  double pattern_s = 0;            ///< optimized pattern and its band surface P
  double uniform_pattern_s = 0;    ///< the baseline's cell-count search
  double structural_s = 0;         ///< Eq. 8 loop
  double uniform_thickness_s = 0;  ///< equal-weight uniform cast (beside the final solid's checks)
  double solid_check_s = 0;        ///< closed / manifold / self-intersection checks, within uniform_thickness_s
  double split_s = 0;              ///< the two halves
  double fields_s = 0;             ///< the output fields (uniform band, tessellated surface, stress on Q)
  double comfort_s = 0;            ///< the skin temperature under both casts (within fields_s)
  double write_s = 0;              ///< writeDesignFolder
  double total_s = 0;              ///< runDesign and, once written, the write
};

/// What the thermal stage reports.
struct ThermalSummary {
  double alpha = 0;                ///< of Eq. 2, from the body part
  std::string backend, device;     ///< of the mapping kernels
  double coverage_T = 0, coverage_tau = 0;  ///< fraction of vertices seen by a camera
};

/// Step 1 of every cast design (runDesign, runOuterLayer): the input cut to its cast region, the
/// thermal capture (loaded, or synthetic for a sample or --thermal synthetic) mapped onto it, and C and
/// rho per vertex of the region (keys T, tau, C, rho).
struct PreparedRegion {
  mesh::TriangleMesh region;
  std::string region_report;
  std::size_t region_openings = 0;
  std::string scan_units;
  std::vector<std::string> scan_preparation;
  ThermalSummary thermal;
  std::vector<std::string> warnings;
  double input_s = 0, thermal_s = 0;
};
/// The cast region alone (read, prepared and cut, or the sample), without the thermal fields: what
/// the inner layer needs. prepareRegion is this and then the thermal stage.
PreparedRegion prepareRegionGeometry(const Input& input, const Progress& progress);
/// `check_region` runs once the region is known, before the thermal work (a job's size checks).
/// Throws what reading, preparing, cutting and mapping throw; Cancelled from the progress callback.
PreparedRegion prepareRegion(const Input& input, uint64_t thermal_seed, const Progress& progress,
                             const std::function<void(const mesh::TriangleMesh&)>& check_region = {});

struct DesignResult {
  DesignJob job;                              ///< as run (validated)
  /// The cast region with per-vertex T, tau, C, rho.
  mesh::TriangleMesh region;
  /// "region auto: axis (...), ..." or "region: 2 planes; ...": how the scan was cut (empty for a sample).
  std::string region_report;
  /// Boundary loops of the region besides its two end loops: openings the cast keeps open, each with
  /// a rim (a thumb hole, a window; mesh::requireCastRegion).
  std::size_t region_openings = 0;
  /// A scan's unit as read (mm, cm, m or in; empty for a sample) and what its preparation changed
  /// (mesh::ScanPreparation::lines: dropped parts, filled holes, remeshing).
  std::string scan_units;
  std::vector<std::string> scan_preparation;
  ThermalSummary thermal;
  pattern::PatternResult optimized;
  /// Where the split's pins and strap slots go (solid::fixingSites on the region): P is solid there.
  std::vector<solid::FixingSite> fixing_sites;
  /// Per band vertex, the bosses' thickness at tilted pin sites (solid::fixingThickness), 0 elsewhere.
  std::vector<double> fixing_thickness_mm;
  pattern::CellBand band;                     ///< P of the optimized pattern
  std::optional<pattern::UniformBaselineResult> baseline;  ///< none when no cell count could match A(P)
  std::optional<pattern::CellBand> uniform_band;
  solid::StructuralResult structural;         ///< Q, its FEA, the thickness and the loop's history
  solid::UniformThicknessCast uniform;        ///< the equal-weight uniform-thickness comparison
  solid::SplitResult halves;
  // The output fields.
  mesh::TriangleMesh surface;                 ///< region + both tessellations (surface.ply)
  mesh::TriangleMesh pattern_surface;         ///< P + thickness_mm and von_mises_mpa (pattern.ply)
  mesh::TriangleMesh solid_fields;            ///< Q + von_mises_mpa and displacement (solid.ply)
  std::string generators_csv;                 ///< generators.csv
  /// The skin under the printed cast (thermal/skin_under_cast.h): theta, f and the local sensation
  /// per region vertex under the optimized cast (its band P, fixings and seam rims included) and, when
  /// the baseline exists, under the uniform cast of the same coverage; metrics.json "comfort".
  struct Comfort {
    thermal::SkinUnderCast optimized;
    std::optional<thermal::SkinUnderCast> uniform;
    thermal::ComfortFigures optimized_figures;
    std::optional<thermal::ComfortFigures> uniform_figures;
    std::string histogram_png;  ///< comfort_histogram.png; empty without the baseline
  };
  Comfort comfort;
  std::vector<std::string> warnings;          ///< "stage: what happened", also in metrics.json
  Timings timings;
};

/// What a job's grids will need, estimated from the cast region's area before any heavy work. The
/// peak is the solid stage's narrow-band level sets or the FEA's multigrid, whichever is larger, over
/// a base; the constants were measured on this project's forearm designs (docs/reliability.md):
///   solid voxels = A (t_max + 6 h) / h^3 (the shell and OpenVDB's 3-voxel bands on both sides),
///                  ~122 bytes each at the peak, ~1.9 us each on 2 cores;
///   FEA elements = A t_max / h_fea^3 (an upper bound: the band P covers part of the region), ~1 KB each;
///   base ~0.4 GB.
struct ResourceEstimate {
  double solid_voxels = 0;
  double fea_elements = 0;
  double peak_memory_bytes = 0;
  double solid_seconds = 0;  ///< the level-set work of one solid build, on this project's 2-core machine
};
ResourceEstimate estimateResources(const DesignJob& job, double region_area_mm2);
using castforge::physicalMemoryBytes;  // core/machine.h
/// Refuses (InputError naming the fields and both figures) a job whose estimated peak exceeds
/// `available_bytes` (default: 90 % of this machine's physical memory). runDesign calls it once the
/// region is known, before the thermal, pattern and solid work.
void checkResources(const DesignJob& job, double region_area_mm2, double available_bytes = 0);

/// The structural options runDesign uses: the job's, with the material's constants in place (its
/// yield for sigma_bar, its density for the weight, E and nu for the FEA), the level set kept for the
/// split and the final solid's checks left to runDesign (beside the uniform comparison).
solid::StructuralOptions structuralOptions(const DesignJob& job, const Progress& progress = {});

/// A run's admission once its cast region is known, before the thermal, pattern and solid work: called
/// with the job's estimate and the region's area in place of the default check against this
/// machine's memory (checkResources). A design server's gate waits there until the memory is free
/// beside its other running jobs, or throws (InputError) for a job that can never fit.
using ResourceGate = std::function<void(const ResourceEstimate& estimate, double region_area_mm2)>;

/// Runs the pipeline. Validates the job first (InputError naming the field), then checks what depends
/// on the region (pattern cells and r against the region's size, then `gate` or checkResources) before
/// the thermal stage. Throws Cancelled when `progress` returns false, InputError for bad input, Error
/// for failures.
DesignResult runDesign(const DesignJob& job, const Progress& progress = {}, const ResourceGate& gate = {});

/// metrics.json of a design: {"format": 1, "input", "options", "optimized", "uniform_pattern",
/// "uniform_thickness", "structural", "pattern", "halves", "timings_s", "warnings", ...}
/// (docs/design-job.md). `outputs` lists the files as written into `folder`.
nlohmann::json designMetrics(const DesignResult& result, const std::filesystem::path& folder);

/// metrics.json's "input" object: the input, its cast region and the thermal stage (every design kind).
nlohmann::json inputMetrics(const Input& input, const mesh::TriangleMesh& region, const std::string& region_report,
                            std::size_t region_openings, const std::string& scan_units,
                            const std::vector<std::string>& scan_preparation, const ThermalSummary& thermal);

/// metrics.json's "comfort": {conduction_length_mm, optimized, uniform}, each {sensitive, all}, each
/// {mean, p95, above_1c_fraction, area_mm2} of theta - tau (uniform null without the baseline).
nlohmann::json comfortMetrics(const DesignResult::Comfort& comfort, const thermal::SkinUnderCastOptions& options);

/// The pattern figures of metrics.json ("pattern" of a design; the top level of a pattern folder).
nlohmann::json patternMetrics(const pattern::PatternResult& result, const pattern::CellBand& band, double lambda);

/// The surface with both tessellations, what the viewer's scan layer reads (surface.ply of a design,
/// pattern.ply of a pattern folder): per-vertex boundary_distance, per-face cell and band, and the
/// uniform baseline's uniform_boundary_distance, uniform_cell, uniform_band when given.
mesh::TriangleMesh tessellatedSurface(const mesh::TriangleMesh& surface, const pattern::CellBand& band,
                                      const pattern::Tessellation& t, const pattern::CellBand* uniform_band = nullptr,
                                      const pattern::Tessellation* uniform = nullptr);

/// generators.csv: "cell,x_mm,y_mm,z_mm,face,triangles,area_mm2,covered_area_mm2", one row per cell
/// that owns a triangle.
std::string generatorsCsv(const mesh::TriangleMesh& surface, const pattern::Tessellation& t, const pattern::CompactCells& cells);

}  // namespace castforge::design
