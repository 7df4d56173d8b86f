// castforge pattern: the Hollowed Voronoi Tessellation of the thermal-comfort paper (modified Lloyd
// method), its band surface P, and the uniformly-sparse comparison pattern (docs/pattern.md).
#include <cmath>
#include <filesystem>
#include <sstream>

#include "commands.h"
#include "core/error.h"
#include "core/output_folder.h"
#include "core/text.h"
#include "core/timer.h"
#include "design/pattern_job.h"

namespace castforge::cli {

namespace {

namespace fs = std::filesystem;

}  // namespace

void addPatternCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "pattern",
      "Optimize the Hollowed Voronoi Tessellation pattern of a thermal-comfort cast (paper 1, Eqs. 3-7: minimize E_P + lambda E_T "
      "by the modified Lloyd method) on a mesh with per-vertex sensitivity C (e.g. the thermal.ply of castforge thermal), cut "
      "its band surface P (points closer than r to a cell boundary), and compute the uniformly-sparse comparison pattern "
      "(lambda = 0, same A(P)). Writes OUT/pattern.ply, band.ply, band.obj, generators.csv, uniform_band.ply and metrics.json "
      "(docs/pattern.md)");
  struct Args {
    std::string mesh, output, C_name = "C", density = "uniform", units = "auto";
    long long cells = 1000;
    double r = 1.5, lambda = 75;
    uint64_t seed = 0;
    int max_iterations = 60;
    bool no_baseline = false, json = false;
  };
  auto args = std::make_shared<Args>();
  cmd->add_option("MESH", args->mesh, "The cast region (mm) with a per-vertex sensitivity property")->required();
  cmd->add_option("-o,--out,--output", args->output, "Output folder (created if missing)")->required();
  cmd->add_option("--units", args->units, "Units of the mesh: auto (mm unless only cm, m or in make it a limb of 50-1500 mm; a warning names the choice), mm, cm, m or in")->capture_default_str();
  cmd->add_option("--cells", args->cells, "Generators at the start, n (1 to #triangles / 4)")->capture_default_str();
  cmd->add_option("-r,--r", args->r, "Band half-width r of Eq. 3, mm: material within r of a cell boundary")->capture_default_str();
  cmd->add_option("--lambda", args->lambda, "Contrast coefficient of Eq. 7 (0 = uniform CVT)")->capture_default_str();
  cmd->add_option("--seed", args->seed, "Seed of the initial generators")->capture_default_str()->check(kNotNegative);
  cmd->add_option("--max-iterations", args->max_iterations, "Cap on Lloyd iterations")->capture_default_str();
  cmd->add_option("--density", args->density,
                  "CVT density rho of Eqs. 5-6: uniform (rho = 1, paper 1) or thermal (the mesh's 'rho' vertex property, "
                  "((4 - C) / 6)^2 from castforge thermal)")
      ->capture_default_str();
  cmd->add_option("--C-name", args->C_name, "Vertex property holding the sensitivity C")->capture_default_str();
  cmd->add_flag("--no-baseline", args->no_baseline, "Skip the uniformly-sparse comparison pattern");
  cmd->add_flag("--json", args->json, "Print metrics.json to stdout too");
  cmd->callback([args] {
    const Timer start;
    // Flags first: a bad value fails before the mesh is read.
    if (!(args->r > 0) || !std::isfinite(args->r))
      throw InputError("--r " + formatNumber(args->r) + ": the band half-width must be a positive number of mm");
    if (!(args->lambda >= 0) || !std::isfinite(args->lambda))
      throw InputError("--lambda " + formatNumber(args->lambda) + ": the contrast coefficient must be >= 0");
    if (args->max_iterations < 1)
      throw InputError("--max-iterations " + std::to_string(args->max_iterations) + ": must be at least 1");
    if (args->density != "uniform" && args->density != "thermal")
      throw InputError("--density " + args->density + ": expected uniform or thermal");
    if (args->cells < 1) throw InputError("--cells " + std::to_string(args->cells) + ": must be at least 1");

    design::PatternJob job;
    job.mesh = args->mesh;
    job.units = args->units;
    job.output = args->output;
    job.C_name = args->C_name;
    job.density = args->density == "thermal" ? design::PatternDensity::Thermal : design::PatternDensity::Uniform;
    job.baseline = !args->no_baseline;
    job.pattern.initial_cells = std::size_t(args->cells);
    job.pattern.band_width_mm = args->r;
    job.pattern.lambda = args->lambda;
    job.pattern.seed = args->seed;
    job.pattern.max_iterations = args->max_iterations;
    // Backend auto: --backend / CASTFORGE_BACKEND decide inside resolveBackend.
    OutputFolder folder(job.output);  // locked and known writable before the work
    const design::PatternJobResult r =
        design::runPatternJob(job, [](std::string_view, double) { return !interruptRequested(); });
    const nlohmann::json metrics = design::writePatternFolder(job, r, folder, start);
    const auto& result = r.optimized;
    const auto& band = r.band;
    const auto& baseline = r.baseline;
    const auto& warnings = r.warnings;
    const fs::path out = job.output;

    for (const auto& w : warnings) std::cerr << "castforge: warning: " << w << "\n";
    std::ostringstream summary;
    summary.setf(std::ios::fixed);
    summary.precision(3);
    summary << "wrote " << out.string() << ": pattern.ply, band.ply, band.obj, generators.csv" << (baseline ? ", uniform_band.ply" : "")
            << ", metrics.json\n"
            << "  " << result.cells_start << " -> " << result.cells_end << " cells in " << result.iterations << " iterations ("
            << (result.converged ? "converged" : "not converged") << "), A(P)/A(M) = " << result.energies.coveredFraction()
            << " (band surface " << band.area_mm2 / result.energies.total_area << "), E_T = " << result.energies.E_T
            << " mm^2, E_P = " << result.energies.E_P << " mm^4, E = " << result.energies.E << "\n";
    if (baseline)
      summary << "  uniform baseline (lambda = 0): " << baseline->cells << " -> " << baseline->pattern.cells_end
              << " cells, A(P)/A(M) = " << baseline->pattern.energies.coveredFraction() << " (" << std::showpos
              << 100 * baseline->relativeError() << std::noshowpos << " % from the target, " << baseline->history.size()
              << " trials), E_T = " << baseline->pattern.energies.E_T << " mm^2\n";
    printResult(args->json, metrics, summary.str());
  });
}

}  // namespace castforge::cli
