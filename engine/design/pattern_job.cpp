#include "design/pattern_job.h"

#include <cmath>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/text.h"
#include "core/timer.h"
#include "design/design.h"
#include "design/folder_format.h"
#include "mesh/limb_axis.h"
#include "mesh/mesh_io.h"
#include "pattern/geodesic_voronoi.h"

namespace castforge::design {

namespace fs = std::filesystem;

void validate(const PatternJob& job) {
  pattern::validate(job.pattern, "pattern");
  if (job.output.empty()) throw InputError("output: the pattern folder is required");
}

namespace {

/// A finite per-vertex property of the job's mesh.
const std::vector<double>& vertexProperty(const PatternJob& job, const mesh::TriangleMesh& surface,
                                          const std::string& name, const std::string& hint) {
  const auto it = surface.vertex_properties.find(name);
  if (it == surface.vertex_properties.end())
    throw InputError(job.mesh.string() + ": no vertex property '" + name + "' (" + hint + ")");
  for (std::size_t v = 0; v < surface.vertexCount(); ++v)
    if (!std::isfinite(it->second[v]))
      throw InputError(job.mesh.string() + ": vertex property '" + name + "' is " + formatNumber(it->second[v]) +
                       " at vertex " + std::to_string(v));
  return it->second;
}

}  // namespace

PatternJobResult runPatternJob(const PatternJob& job, const Progress& progress) {
  validate(job);
  if (fs::exists(job.output) && !fs::is_directory(job.output))
    throw InputError(job.output.string() + ": the output exists and is not a folder");
  PatternJobResult r;
  Timer t;
  mesh::LimbUnits units;
  r.surface = mesh::readLimbMesh(job.mesh, job.units, "--units", &units);
  if (units.guessed) r.warnings.push_back(units.warning);
  r.read_ms = t.milliseconds();
  mesh::TriangleMesh& surface = r.surface;
  const std::size_t V = surface.vertexCount();
  pattern::validateFit(job.pattern, surface, "pattern");
  const std::vector<double> C = vertexProperty(
      job, surface, job.C_name, "the thermal-comfort sensitivity: run castforge thermal first, or name it with --C-name");
  std::vector<double> rho(V, 1.0);
  if (job.density == PatternDensity::Thermal) {
    rho = vertexProperty(job, surface, "rho", "--density thermal reads the CVT density written by castforge thermal");
    for (std::size_t v = 0; v < V; ++v)
      if (rho[v] < 0)
        throw InputError(job.mesh.string() + ": vertex property 'rho' is " + formatNumber(rho[v]) + " < 0 at vertex " +
                         std::to_string(v));
  }
  surface.vertex_properties[keys::kSensitivity] = C;
  surface.vertex_properties[keys::kDensity] = rho;

  pattern::PatternOptions options = job.pattern;
  options.progress = progress;
  t = Timer();
  r.optimized = pattern::optimizePattern(surface, C, rho, options);
  r.pattern_ms = t.milliseconds();
  pattern::GeodesicVoronoiOptions geodesic;
  geodesic.backend = options.backend;
  pattern::GeodesicVoronoiSolver solver(surface, geodesic);
  r.band = pattern::makeCellBand(solver, surface, r.optimized.tessellation, options.band_width_mm);

  if (job.baseline) {
    t = Timer();
    try {
      pattern::PatternOptimizer optimizer(surface, C, rho, options.band_width_mm, options.backend);
      r.baseline = pattern::uniformBaselineAnyWidth(optimizer, C, rho, options, r.optimized.energies.covered_area);
      if (r.baseline->band_width_mm != options.band_width_mm)
        r.warnings.push_back("uniform baseline: no cell count reaches A(P) at r = " + formatNumber(options.band_width_mm) +
                             " mm; it uses r = " + formatNumber(r.baseline->band_width_mm) + " mm to cover the same area");
    } catch (const InputError& e) {
      // The optimized pattern stands on its own; say why there is nothing to compare it with.
      r.baseline_error = e.what();
      r.warnings.push_back(std::string("no uniform baseline: ") + e.what());
    }
    r.search_ms = t.milliseconds();
    if (r.baseline) {
      r.uniform_band = pattern::makeCellBand(solver, surface, r.baseline->pattern.tessellation, r.baseline->band_width_mm);
      r.baseline_ms = r.search_ms + r.uniform_band->ms;
      if (!r.baseline->tolerance_met)
        r.warnings.push_back("uniform baseline: no cell count matched A(P) within 1 %; the closest (" +
                             std::to_string(r.baseline->cells) + " cells) is off by " +
                             formatNumber(100 * r.baseline->relativeError()) + " %");
    }
  }
  return r;
}

nlohmann::json patternJobMetrics(const PatternJob& job, const PatternJobResult& r) {
  using nlohmann::json;
  json uniform = nullptr;
  if (r.baseline_error) uniform = {{"error", *r.baseline_error}};
  if (r.baseline) {
    uniform = patternMetrics(r.baseline->pattern, *r.uniform_band, job.pattern.lambda);
    json search = json::array();
    for (const auto& trial : r.baseline->history)
      search.push_back({{"cells", trial.cells},
                        {"max_iterations", trial.max_iterations},
                        {"covered_area_mm2", std::isnan(trial.covered_area_mm2) ? json(nullptr) : json(trial.covered_area_mm2)}});
    uniform["lambda"] = 0;
    uniform["band_width_mm"] = r.baseline->band_width_mm;
    uniform["target_covered_area_mm2"] = r.baseline->target_covered_area_mm2;
    uniform["relative_error"] = r.baseline->relativeError();
    uniform["tolerance"] = 0.01;
    uniform["tolerance_met"] = r.baseline->tolerance_met;
    uniform["search"] = search;
    uniform["time_ms"]["search"] = r.search_ms;
  }
  json metrics = patternMetrics(r.optimized, r.band, job.pattern.lambda);
  metrics["mesh"] = {{"file", job.mesh.string()},
                     {"vertices", r.surface.vertexCount()},
                     {"triangles", r.surface.faceCount()},
                     {"area_mm2", r.optimized.energies.total_area}};
  metrics["options"] = {{"cells", job.pattern.initial_cells},
                        {"r_mm", job.pattern.band_width_mm},
                        {"lambda", job.pattern.lambda},
                        {"seed", job.pattern.seed},
                        {"max_iterations", job.pattern.max_iterations},
                        {"density", job.density == PatternDensity::Thermal ? "thermal" : "uniform"},
                        {"C_name", job.C_name}};
  metrics["time_ms"]["read"] = r.read_ms;
  metrics["time_ms"]["pattern"] = r.pattern_ms;
  metrics["time_ms"]["baseline"] = r.baseline_ms;
  metrics["uniform_pattern"] = uniform;
  metrics["format"] = kFolderFormat;
  metrics["kind"] = "pattern";
  return metrics;
}

std::vector<std::string> patternFolderFiles(const PatternJobResult& r) {
  std::vector<std::string> files{files::kPattern, files::kBand, files::kBandObj, files::kGenerators};
  if (r.baseline) files.push_back(files::kUniformBand);
  files.push_back(files::kMetrics);
  return files;
}

nlohmann::json writePatternFolder(const PatternJob& job, const PatternJobResult& r, OutputFolder& folder,
                                  const Timer& started) {
  nlohmann::json metrics = patternJobMetrics(job, r);
  // pattern.ply: the surface with both tessellations.
  const mesh::TriangleMesh patterned =
      tessellatedSurface(r.surface, r.band, r.optimized.tessellation, r.uniform_band ? &*r.uniform_band : nullptr,
                         r.baseline ? &r.baseline->pattern.tessellation : nullptr);
  const std::string generators = generatorsCsv(r.surface, r.optimized.tessellation, r.band.cells);
  const fs::path& out = folder.staging();
  nlohmann::json outputs = nlohmann::json::array();
  for (const auto& f : patternFolderFiles(r)) outputs.push_back((folder.target() / f).string());
  metrics["outputs"] = outputs;
  metrics["warnings"] = r.warnings;

  mesh::writeMesh(out / files::kPattern, patterned);
  mesh::writeMesh(out / files::kBand, r.band.surface);
  mesh::writeMesh(out / files::kBandObj, r.band.surface);
  writeFileAtomically(out / files::kGenerators, [&](std::ostream& os) { os << generators; });
  if (r.baseline) mesh::writeMesh(out / files::kUniformBand, r.uniform_band->surface);
  metrics["time_ms"]["total"] = started.milliseconds();
  const std::string text = metrics.dump(2);
  writeFileAtomically(out / files::kMetrics, [&](std::ostream& os) { os << text << "\n"; });
  folder.commit();
  return metrics;
}

}  // namespace castforge::design
