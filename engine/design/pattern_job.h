#pragma once
// @brief The pattern stage on its own, as `castforge pattern` runs it: a surface with a per-vertex
// sensitivity C (castforge thermal's thermal.ply, say) -> the optimized Hollowed Voronoi pattern (paper
// 1, Eqs. 3-7), its band surface P, the uniformly-sparse baseline (lambda = 0, the same A(P)) and its
// band -> a pattern folder (pattern.ply, band.ply, band.obj, generators.csv, uniform_band.ply,
// metrics.json; docs/pattern.md). The viewer reads the folder back with readDesignFolder.
//
//   PatternJob job{.mesh = "thermal.ply", .output = "out/pattern"};
//   job.pattern.initial_cells = 400;
//   OutputFolder out(job.output);                           // locked, writable: before the work
//   PatternJobResult r = runPatternJob(job, progress);
//   nlohmann::json m = writePatternFolder(job, r, out, started);   // all or nothing; returns what it wrote

#include <nlohmann/json.hpp>

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "core/output_folder.h"
#include "core/progress.h"
#include "core/timer.h"
#include "mesh/triangle_mesh.h"
#include "pattern/cell_band.h"
#include "pattern/hollowed_voronoi.h"
#include "pattern/uniform_baseline.h"

namespace castforge::design {

/// The CVT density rho of Eqs. 5-6 the pattern is optimized with.
enum class PatternDensity {
  Uniform,  ///< rho = 1 (paper 1)
  Thermal,  ///< the mesh's "rho" vertex property, ((4 - C) / 6)^2 from castforge thermal
};

struct PatternJob {
  std::filesystem::path mesh;          ///< the cast region with per-vertex C
  std::string units = "auto";          ///< its unit: auto, mm, cm, m or in (mesh::readLimbMesh)
  std::string C_name = "C";            ///< the vertex property holding C
  PatternDensity density = PatternDensity::Uniform;
  pattern::PatternOptions pattern;     ///< cells, r (band_width_mm), lambda, seed, iterations, backend
  bool baseline = true;                ///< compute the uniformly-sparse comparison pattern
  std::filesystem::path output;        ///< the pattern folder
};

/// The job's options (PatternOptions' validate under "pattern"), before any mesh is read. InputError
/// names the field.
void validate(const PatternJob& job);

struct PatternJobResult {
  mesh::TriangleMesh surface;          ///< the mesh as read, with C and rho under folder_format.h's keys
  pattern::PatternResult optimized;
  pattern::CellBand band;              ///< P of the optimized pattern
  std::optional<pattern::UniformBaselineResult> baseline;  ///< none when not asked for or not found
  std::optional<pattern::CellBand> uniform_band;
  std::optional<std::string> baseline_error;  ///< why there is no baseline, when it was asked for
  std::vector<std::string> warnings;   ///< "no uniform baseline: ...", "uniform baseline: ..." (off by > 1 %)
  double read_ms = 0, pattern_ms = 0;  ///< reading the mesh; the optimization
  double search_ms = 0;                ///< the baseline's cell-count search
  double baseline_ms = 0;              ///< the search and the baseline's band
};

/// Reads the mesh, checks C (and rho for PatternDensity::Thermal: finite, rho >= 0) and the cell
/// count against the mesh, and runs the stage. Throws InputError naming the file and property.
PatternJobResult runPatternJob(const PatternJob& job, const Progress& progress = {});

/// metrics.json of a pattern folder ("format", "kind": "pattern", the pattern figures, the mesh, the
/// options, "uniform_pattern" with the search or its error, "warnings", "time_ms").
nlohmann::json patternJobMetrics(const PatternJob& job, const PatternJobResult& result);

/// The files writePatternFolder writes, in order (metrics.json last).
std::vector<std::string> patternFolderFiles(const PatternJobResult& result);

/// Writes the pattern folder into `out`'s staging folder (metrics.json last) and commits it (core/
/// output_folder.h: all or nothing); returns the metrics written (with "outputs" under the target
/// and time_ms.total: the time since `started`, when the job began). `out` is opened on job.output
/// before runPatternJob, so that an unwritable or busy folder is refused before the work.
nlohmann::json writePatternFolder(const PatternJob& job, const PatternJobResult& result, OutputFolder& out,
                                  const Timer& started);

}  // namespace castforge::design
