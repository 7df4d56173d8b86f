// castforge fea: voxel finite-element analysis of a cast (thermal-comfort paper, "Structural
// Enhancement"): voxelize the solid (or a shell grown from an open surface), apply a load case (JSON
// or the 3-point bending preset), solve with the multigrid-preconditioned conjugate gradients, and
// write stress.vdb, surface.ply and metrics.json (docs/fea.md).
#include <chrono>
#include <cmath>
#include <filesystem>
#include <optional>
#include <sstream>

#include "commands.h"
#include "design/folder_format.h"
#include "core/timer.h"
#include "core/atomic_file.h"
#include "core/checks.h"
#include "core/error.h"
#include "core/text.h"
#include "fea/elasticity_solver.h"
#include "fea/fea_output.h"
#include "fea/load_case.h"
#include "fea/voxelize.h"
#include "gpu/backend.h"
#include "mesh/limb_axis.h"
#include "mesh/mesh_io.h"

namespace castforge::cli {

namespace {

namespace fs = std::filesystem;
using Vec3 = Eigen::Vector3d;

nlohmann::json vec(const Vec3& v) { return nlohmann::json::array({v.x(), v.y(), v.z()}); }

/// Distance (mm) within which voxels count as the contact zone of a patch in metrics.json.
constexpr double kContactZoneMm = 5.0;

nlohmann::json supportFigures(const fea::SupportCheck& check, bool dropped) {
  nlohmann::json list = nlohmann::json::array();
  for (const auto& c : check.unsupported)
    list.push_back({{"voxels", c.voxels},
                    {"volume_mm3", c.volume_mm3},
                    {"bbox_min_mm", vec(c.bbox_min_mm)},
                    {"bbox_max_mm", vec(c.bbox_max_mm)},
                    {"held_dofs", c.held_dofs},
                    {"free_modes", c.free_modes},
                    {"free", c.free_description},
                    {"force_n", vec(c.force_n)},
                    {"dropped", dropped}});
  return list;
}

}  // namespace

void addFeaCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "fea",
      "Voxel finite-element analysis of a cast: voxelize the closed solid SOLID (or, with --shell, the shell of that "
      "thickness "
      "grown outward from an open surface), apply supports and loads on contact patches (--load-case JSON, or "
      "--three-point: "
      "the paper's 3-point bending), solve linear elasticity with multigrid-preconditioned conjugate gradients. Writes "
      "OUT/stress.vdb (OpenVDB grids von_mises_mpa and displacement_mm), OUT/surface.ply (per-vertex von_mises_mpa and "
      "displacement) and OUT/metrics.json (docs/fea.md)");
  struct Args {
    std::string mesh, output, load_case, side = "+y", material = "pla", backend = "auto", units = "auto";
    double voxel_mm = 1.0, load_n = 200, tolerance = 1e-6, direction_deg = 0;
    std::optional<double> shell_mm;
    int max_iterations = 200, max_dimension = 0;
    bool three_point = false, drop_unsupported = false, json = false;
  };
  auto args = std::make_shared<Args>();
  cmd->add_option("SOLID", args->mesh,
                  "The cast (mm): a closed solid (STL, PLY, OBJ, OFF), or an open surface with --shell")
      ->required();
  cmd->add_option("-o,--out,--output", args->output, "Output folder (created if missing)")->required();
  cmd->add_option("--units", args->units, "Units of the mesh: auto (mm unless only cm, m or in make it a limb of 50-1500 mm; a warning names the choice), mm, cm, m or in")->capture_default_str();
  cmd->add_option("--voxel", args->voxel_mm,
                  "Voxel size, mm (finer than 1 allowed; at most --max-dimension voxels per axis)")
      ->capture_default_str();
  auto* load_case =
      cmd->add_option("--load-case", args->load_case, "Load-case JSON: supports and loads on regions (docs/fea.md)");
  auto* three_point =
      cmd->add_flag("--three-point", args->three_point,
                    "The 3-point bending preset: supports at 15 % of the length from each end on the side opposite "
                    "the load, the load at mid-length, 10 mm contact patches");
  load_case->excludes(three_point);
  three_point->excludes(load_case);
  cmd->add_option("--load-n", args->load_n, "--three-point: total load, N")->capture_default_str()->needs(three_point);
  cmd->add_option("--direction-deg", args->direction_deg,
                  "--three-point: the rig turned about the limb axis from --side by this angle, degrees (off the grid "
                  "axes the supports hold both components across the limb; docs/fea.md)")
      ->capture_default_str()
      ->needs(three_point);
  cmd->add_option("--side", args->side,
                  "--three-point: the loaded side (+y, -y, +x, -x, +z, -z); the load pushes towards -side")
      ->capture_default_str()
      ->needs(three_point);
  cmd->add_option("--shell", args->shell_mm,
                  "Treat SOLID as an open surface and analyse the shell of this thickness (mm) "
                  "grown along its outward normals");
  cmd->add_option("--material", args->material, "pla, pp, petg or pa12 (E, nu; docs/materials.md)")
      ->capture_default_str();
  cmd->add_option("--tolerance", args->tolerance, "Relative residual at which the conjugate gradients stop")
      ->capture_default_str();
  cmd->add_option("--max-iterations", args->max_iterations, "Cap on conjugate-gradient iterations")
      ->capture_default_str();
  cmd->add_option("--max-dimension", args->max_dimension,
                  "Most voxels along an axis, 0: no limit (the solve's memory is checked before it starts)")->capture_default_str();
  cmd->add_option("--backend", args->backend,
                  "Where the solver iterates: auto (Vulkan on a real GPU, native C++ when the only Vulkan device is a "
                  "CPU driver such as lavapipe; CASTFORGE_BACKEND decides first), gpu (Vulkan) or cpu (native)")
      ->capture_default_str();
  cmd->add_flag("--drop-unsupported", args->drop_unsupported,
                "Remove connected parts that no support holds and no load touches (e.g. loose voxel islands) instead "
                "of refusing");
  cmd->add_flag("--json", args->json, "Print metrics.json to stdout too");
  cmd->callback([args] {
    const Timer start;
    // Options first: a bad value fails before the mesh is read.
    if (!(args->voxel_mm > 0) || !std::isfinite(args->voxel_mm))
      throw InputError("--voxel " + formatNumber(args->voxel_mm) + ": the voxel size must be a positive number of mm");
    check::voxelSize(args->voxel_mm, "", "--voxel");
    if (args->shell_mm && (!(*args->shell_mm > 0) || !std::isfinite(*args->shell_mm)))
      throw InputError("--shell " + formatNumber(*args->shell_mm) +
                       ": the shell thickness must be a positive number of mm");
    if (!(args->tolerance > 0 && args->tolerance < 1))
      throw InputError("--tolerance " + formatNumber(args->tolerance) + ": must be in (0, 1)");
    if (args->max_iterations < 1)
      throw InputError("--max-iterations " + std::to_string(args->max_iterations) + ": must be at least 1");
    if (args->max_dimension < 0)
      throw InputError("--max-dimension " + std::to_string(args->max_dimension) + ": must be 0 (no limit) or more");
    const fea::Material material = fea::materialPreset(fea::parseMaterialPreset(args->material, "--material"));
    const gpu::Backend backend = gpu::parseBackend(args->backend, "--backend");
    fea::LoadCaseSpec spec;
    if (args->three_point) {
      if (!(args->load_n > 0) || !std::isfinite(args->load_n))
        throw InputError("--load-n " + formatNumber(args->load_n) + ": the load must be a positive number of N");
      fea::parseSide(args->side, "--side");
      spec.source = "--three-point";
      spec.three_point = fea::ThreePointBending{.load_n = args->load_n, .side = args->side, .limb_direction = {},
                                                .direction_deg = args->direction_deg};
    } else if (!args->load_case.empty()) {
      spec = fea::readLoadCase(args->load_case);
    } else {
      throw InputError("fea: give --load-case FILE.json or --three-point");
    }
    const fs::path out = args->output;
    if (fs::exists(out) && !fs::is_directory(out))
      throw InputError("--out " + out.string() + ": exists and is not a folder");

    Timer t;
    mesh::LimbUnits units;
    mesh::TriangleMesh surface = mesh::readLimbMesh(args->mesh, args->units, "--units", &units);  // a cast part is limb-sized
    if (units.guessed) std::cerr << "castforge fea: warning: " << units.warning << "\n";
    const double read_ms = t.milliseconds();

    t = Timer();
    fea::VoxelGrid grid;
    try {
      grid = args->shell_mm ? fea::voxelizeShell(surface, *args->shell_mm, args->voxel_mm, args->max_dimension)
                            : fea::voxelizeSolid(surface, args->voxel_mm, args->max_dimension);
    } catch (const InputError& e) {
      const bool open = !args->shell_mm && std::string(e.what()).find("not closed") != std::string::npos;
      const std::string hint =
          open ? "; give --shell MM to analyse the shell of thickness MM grown outward from it" : "";
      throw InputError(args->mesh + ": " + e.what() + hint);
    }
    const double voxelize_ms = t.milliseconds();
    fea::checkSolveMemory(grid.voxels.size(), args->voxel_mm, args->mesh);  // before the hierarchy and the solve

    // Load case and support check on the grid's numbering (the solver numbers it the same way).
    t = Timer();
    fea::HexLevel level = fea::buildHexLevel(grid);
    fea::LoadCaseReport report;
    fea::LoadCase loads = fea::buildLoadCase(level, spec, &surface, &report);
    fea::SupportCheck check = fea::findUnsupportedComponents(level, loads);
    nlohmann::json unsupported = nlohmann::json::array();
    if (!check.ok()) {
      bool droppable = args->drop_unsupported && check.unsupported.size() < check.components;
      for (const auto& c : check.unsupported) droppable = droppable && c.force_n.squaredNorm() == 0 && c.held_dofs == 0;
      if (!droppable)
        throw InputError(
            args->mesh + ": " + check.message() +
            (args->drop_unsupported ? "" : "; add supports, or --drop-unsupported to remove parts that carry no load"));
      unsupported = supportFigures(check, true);
      grid = fea::withoutUnsupported(grid, check);
      level = fea::buildHexLevel(grid);
      loads = fea::buildLoadCase(level, spec, &surface, &report);
      check = fea::findUnsupportedComponents(level, loads);
      if (!check.ok()) throw InputError(args->mesh + ": " + check.message());
    }
    const double load_case_ms = t.milliseconds();

    t = Timer();
    fea::ElasticitySolverOptions options;
    options.tolerance = args->tolerance;
    options.max_iterations = args->max_iterations;
    options.backend = backend;
    fea::ElasticitySolver solver(grid, material, options);
    CASTFORGE_ASSERT(
        solver.level().nodeCount() == level.nodeCount() && solver.level().elementCount() == level.elementCount(),
        "the solver numbers the grid as buildHexLevel does");
    const fea::ElasticityResult result = solver.solve(loads);
    const double solve_total_ms = t.milliseconds();

    // Every output is computed before anything is written.
    t = Timer();
    const fea::SurfaceSample sample =
        fea::sampleToSurface(level, result.von_mises_mpa, result.displacement_mm, surface);
    std::vector<double> magnitude(surface.vertexCount()), ux(surface.vertexCount()), uy(surface.vertexCount()),
        uz(surface.vertexCount());
    for (std::size_t v = 0; v < surface.vertexCount(); ++v) {
      magnitude[v] = sample.displacement_mm[v].norm();
      ux[v] = sample.displacement_mm[v].x();
      uy[v] = sample.displacement_mm[v].y();
      uz[v] = sample.displacement_mm[v].z();
    }
    surface.vertex_properties["von_mises_mpa"] = sample.von_mises_mpa;
    surface.vertex_properties["displacement_mm"] = magnitude;
    surface.vertex_properties["displacement_x_mm"] = ux;
    surface.vertex_properties["displacement_y_mm"] = uy;
    surface.vertex_properties["displacement_z_mm"] = uz;
    const fea::StressPercentiles all = fea::stressPercentiles(result.von_mises_mpa);
    const std::vector<char> near = fea::patchNeighbourhood(level, loads, kContactZoneMm);
    std::vector<double> away;
    for (std::size_t e = 0; e < level.elementCount(); ++e)
      if (!near[e]) away.push_back(result.von_mises_mpa[e]);
    std::size_t peak_element = 0;
    for (std::size_t e = 1; e < level.elementCount(); ++e)
      if (result.von_mises_mpa[e] > result.von_mises_mpa[peak_element]) peak_element = e;
    const double h = grid.voxel_size_mm;
    auto elementCentre = [&](std::size_t e) {
      const fea::IntCoord& c = level.element_coords[e];
      return Vec3(level.origin_mm + h * (Vec3(c[0], c[1], c[2]) + Vec3::Constant(0.5)));
    };
    Vec3 peak_node_mm = Vec3::Zero();
    if (result.peak_node != fea::kNone) {
      const fea::IntCoord& c = level.node_coords[result.peak_node];
      peak_node_mm = level.origin_mm + h * Vec3(c[0], c[1], c[2]);
    }
    fea::IntCoord extent{0, 0, 0};
    for (const auto& c : grid.voxels)
      for (int a = 0; a < 3; ++a) extent[a] = std::max(extent[a], c[a] + 1);
    const double sample_ms = t.milliseconds();

    std::vector<std::string> warnings = report.warnings;
    if (sample.unsampled)
      warnings.push_back(std::to_string(sample.unsampled) +
                         " surface vertices have no voxel within 2 voxels; their stress is 0");

    nlohmann::json regions = nlohmann::json::array();
    for (const auto& r : report.regions)
      regions.push_back({{"label", r.label},
                         {"kind", r.kind},
                         {"faces", r.faces},
                         {"nodes", r.nodes},
                         {"area_mm2", r.area_mm2},
                         {"centroid_mm", vec(r.centroid_mm)},
                         {"force_n", vec(r.force_n)}});
    nlohmann::json load_figures = {{"source", spec.source}, {"regions", regions}};
    if (report.three_point) {
      const auto& tp = *report.three_point;
      const char* axes = "xyz";
      load_figures["three_point_bending"] = {{"load_n", spec.three_point->load_n},
                                             {"side", std::string(tp.side_sign > 0 ? "+" : "-") + axes[tp.side_axis]},
                                             {"direction_deg", spec.three_point->direction_deg},
                                             {"direction", vec(tp.direction)},
                                             {"grid_aligned", tp.grid_aligned},
                                             {"support_fraction", spec.three_point->support_fraction},
                                             {"patch_width_mm", spec.three_point->patch_width_mm},
                                             {"support_width_mm", spec.three_point->support_width_mm},
                                             {"axis", vec(tp.axis)},
                                             {"centroid_mm", vec(tp.centroid_mm)},
                                             {"length_mm", tp.length()},
                                             {"support_s_mm", {tp.support_s_mm[0], tp.support_s_mm[1]}},
                                             {"load_s_mm", tp.load_s_mm},
                                             {"span_mm", tp.support_s_mm[1] - tp.support_s_mm[0]},
                                             {"pins", {{{"at_mm", vec(tp.pin_node_mm[0])}, {"held", tp.pin_held[0]}},
                                                       {{"at_mm", vec(tp.pin_node_mm[1])}, {"held", tp.pin_held[1]}}}}};
    }
    nlohmann::json metrics;
    metrics["input"] = {
        {"mesh", args->mesh},
        {"vertices", surface.vertexCount()},
        {"triangles", surface.faceCount()},
        {"mode", args->shell_mm ? "shell" : "solid"},
        {"shell_thickness_mm", args->shell_mm ? nlohmann::json(*args->shell_mm) : nlohmann::json(nullptr)}};
    metrics["voxels"] = {{"size_mm", h},
                         {"count", grid.voxels.size()},
                         {"volume_mm3", double(grid.voxels.size()) * h * h * h},
                         {"dimensions", {extent[0], extent[1], extent[2]}},
                         {"origin_mm", vec(grid.origin_mm)}};
    metrics["material"] = {{"name", material.name},
                           {"youngs_modulus_mpa", material.youngs_modulus_mpa},
                           {"poisson_ratio", material.poisson_ratio}};
    metrics["load_case"] = load_figures;
    metrics["unsupported_components"] = unsupported;
    metrics["backend"] = result.backend;
    metrics["solver"] = {{"backend", result.backend},
                         {"dofs", result.dofs},
                         {"levels", result.levels},
                         {"level_dofs", result.level_dofs},
                         {"iterations", result.iterations},
                         {"converged", result.converged},
                         {"tolerance", args->tolerance},
                         {"final_relative_residual", result.final_residual},
                         {"residual_history", result.residual_history},
                         {"time_ms",
                          {{"setup", result.timings.setup_ms},
                           {"solve", result.timings.solve_ms},
                           {"per_vcycle", result.timings.ms_per_vcycle},
                           {"stress", result.timings.stress_ms},
                           {"gpu", result.timings.gpu_ms}}}};
    metrics["results"] = {
        {"compliance_nmm", result.compliance_nmm},
        {"peak_displacement_mm", result.peak_displacement_mm},
        {"peak_displacement_at_mm", vec(peak_node_mm)},
        {"von_mises_mpa",
         {{"p50", all.p50},
          {"p99", all.p99},
          {"p99_9", all.p999},
          {"max", all.max},
          {"max_at_mm", vec(elementCentre(peak_element))},
          {"contact_zone_mm", kContactZoneMm},
          {"contact_zone_voxels", level.elementCount() - away.size()},
          {"max_outside_contact_zone",
           away.empty() ? nlohmann::json(nullptr) : nlohmann::json(*std::max_element(away.begin(), away.end()))},
          {"p99_9_outside_contact_zone",
           away.empty() ? nlohmann::json(nullptr) : nlohmann::json(fea::quantile(away, 0.999))}}},
        {"surface",
         {{"max_von_mises_mpa", *std::max_element(sample.von_mises_mpa.begin(), sample.von_mises_mpa.end())},
          {"unsampled_vertices", sample.unsampled}}}};
    metrics["outputs"] = {(out / design::files::kStressVdb).string(), (out / design::files::kFeaSurface).string(),
                          (out / design::files::kMetrics).string()};
    metrics["warnings"] = warnings;
    metrics["time_ms"] = {{"read", read_ms},
                          {"voxelize", voxelize_ms},
                          {"load_case", load_case_ms},
                          {"solve", solve_total_ms},
                          {"sample", sample_ms}};

    t = Timer();
    fs::create_directories(out);
    fea::writeFieldsVdb(out / design::files::kStressVdb, level, result.von_mises_mpa, result.displacement_mm);
    mesh::writeMesh(out / design::files::kFeaSurface, surface);
    metrics["time_ms"]["write"] = t.milliseconds();
    metrics["time_ms"]["total"] = start.milliseconds();
    const std::string text = metrics.dump(2);
    // Written last: a metrics.json on disk means every other output is complete.
    writeFileAtomically(out / design::files::kMetrics, [&](std::ostream& os) { os << text << "\n"; });

    for (const auto& w : warnings) std::cerr << "castforge: warning: " << w << "\n";
    std::ostringstream summary;
    summary.precision(4);
    summary << "wrote " << out.string() << ": stress.vdb, surface.ply, metrics.json\n"
            << "  " << grid.voxels.size() << " voxels of " << h << " mm, " << result.dofs << " DOFs, " << result.levels
            << " levels, " << result.iterations << " iterations to relative residual " << result.final_residual << " ("
            << result.timings.solve_ms / 1000 << " s, " << result.timings.ms_per_vcycle << " ms per V-cycle)\n"
            << "  von Mises p50 " << all.p50 << ", p99 " << all.p99 << ", p99.9 " << all.p999 << ", max " << all.max
            << " MPa (max " << (away.empty() ? 0.0 : *std::max_element(away.begin(), away.end())) << " MPa beyond "
            << kContactZoneMm << " mm of the patches); peak displacement " << result.peak_displacement_mm
            << " mm, compliance " << result.compliance_nmm << " N mm\n";
    printResult(args->json, metrics, summary.str());
  });
}

}  // namespace castforge::cli
