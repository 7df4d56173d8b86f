// castforge thermal: skin temperatures on the scan (from a thermal capture or per-vertex data),
// thermal-comfort sensitivity C(x) and CVT density rho(x), with previews and metrics.json.
#include <chrono>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>

#include "commands.h"
#include "core/atomic_file.h"
#include "core/error.h"
#include "core/output_folder.h"
#include "mesh/limb_axis.h"
#include "mesh/mesh_io.h"
#include "sample/body_part.h"
#include "thermal/capture.h"
#include "thermal/field_preview.h"
#include "thermal/sensitivity.h"
#include "thermal/synthetic_capture.h"
#include "thermal/thermal_mapping.h"

namespace castforge::cli {

namespace {

namespace fs = std::filesystem;

/// "vertex_index,celsius" per line (an optional header line); every index once.
std::pair<std::vector<double>, std::vector<uint8_t>> readVertexCsv(const fs::path& path, std::size_t vertex_count) {
  std::ifstream in(path);
  if (!in) throw InputError(path.string() + ": cannot open");
  std::vector<double> values(vertex_count, 0.0);
  std::vector<uint8_t> known(vertex_count, 0);
  std::string line;
  std::size_t line_number = 0, rows = 0;
  while (std::getline(in, line)) {
    ++line_number;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.find_first_not_of(" \t") == std::string::npos) continue;
    std::replace(line.begin(), line.end(), ';', ',');
    std::stringstream s(line);
    std::string a, b, extra;
    std::getline(s, a, ',');
    std::getline(s, b, ',');
    if (std::getline(s, extra, ',') && extra.find_first_not_of(" \t") != std::string::npos)
      throw InputError(path.string() + ":" + std::to_string(line_number) + ": expected 2 columns vertex_index,celsius");
    char* end = nullptr;
    const long long index = std::strtoll(a.c_str(), &end, 10);
    const bool index_ok = end != a.c_str() && std::string(end).find_first_not_of(" \t") == std::string::npos;
    const double value = std::strtod(b.c_str(), &end);
    const bool value_ok = end != b.c_str() && std::string(end).find_first_not_of(" \t") == std::string::npos;
    if (!index_ok || !value_ok) {
      if (rows == 0 && line_number == 1) continue;  // header
      throw InputError(path.string() + ":" + std::to_string(line_number) + ": '" + line + "' is not vertex_index,celsius");
    }
    if (index < 0 || std::size_t(index) >= vertex_count)
      throw InputError(path.string() + ":" + std::to_string(line_number) + ": vertex index " + std::to_string(index) +
                       " outside the mesh's 0.." + std::to_string(vertex_count - 1));
    if (!std::isfinite(value) || value < -50 || value > 150)
      throw InputError(path.string() + ":" + std::to_string(line_number) + ": temperature " + b + " degC is not plausible");
    if (known[index]) throw InputError(path.string() + ":" + std::to_string(line_number) + ": vertex " + std::to_string(index) + " given twice");
    values[index] = value;
    known[index] = 1;
    ++rows;
  }
  if (rows == 0) throw InputError(path.string() + ": no vertex_index,celsius rows");
  return {values, known};
}

struct FieldStats {
  double min = 0, mean = 0, max = 0;
};
FieldStats stats(const std::vector<double>& v, const std::vector<double>& areas) {
  FieldStats s{v[0], 0, v[0]};
  double total = 0;
  for (std::size_t i = 0; i < v.size(); ++i) {
    s.min = std::min(s.min, v[i]);
    s.max = std::max(s.max, v[i]);
    s.mean += v[i] * areas[i];
    total += areas[i];
  }
  s.mean /= total;
  return s;
}

}  // namespace

void addThermalCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "thermal",
      "Map skin temperatures onto a scan and compute thermal-comfort sensitivity C = 12/(1+exp(-alpha(T-tau)))-8 and CVT "
      "density rho = ((4-C)/6)^2. Temperatures come from a thermal capture (--capture, docs/capture-format.md), from CSV "
      "files (--T-csv/--tau-csv: vertex_index,celsius), or from the mesh's own PLY vertex properties (--T-name/--tau-name). "
      "Writes OUT/thermal.ply (T, tau, C, rho per vertex, degC), OUT/previews/*.png and OUT/metrics.json");
  struct Args {
    std::string mesh, output, capture, T_csv, tau_csv, T_name = "T", tau_name = "tau", body_part, units = "auto";
    std::optional<double> alpha;
    double tolerance_mm = 1.0, min_cosine = 0.1, border_ramp_px = 16;
    bool json = false, no_previews = false;
  };
  auto args = std::make_shared<Args>();
  cmd->add_option("MESH", args->mesh, "The scan (mm), e.g. the trimmed cast region")->required();
  cmd->add_option("-o,--output", args->output, "Output folder (created if missing)")->required();
  cmd->add_option("--units", args->units, "Units of the mesh: auto (mm unless only cm, m or in make it a limb of 50-1500 mm; a warning names the choice), mm, cm, m or in")->capture_default_str();
  auto* capture = cmd->add_option("--capture", args->capture, "Capture JSON: T and tau views with images and cameras");
  auto* tcsv = cmd->add_option("--T-csv", args->T_csv, "CSV vertex_index,celsius of T (skin after 30 min under plastic film)");
  auto* taucsv = cmd->add_option("--tau-csv", args->tau_csv, "CSV vertex_index,celsius of tau (neutral nude skin)");
  capture->excludes(tcsv)->excludes(taucsv);
  tcsv->needs(taucsv);
  taucsv->needs(tcsv);
  cmd->add_option("--T-name", args->T_name, "PLY vertex property holding T, degC")->capture_default_str();
  cmd->add_option("--tau-name", args->tau_name, "PLY vertex property holding tau, degC")->capture_default_str();
  cmd->add_option("--body-part", args->body_part, "forearm, neck or lower-leg: chooses alpha (default: the capture's body_part)");
  cmd->add_option("--alpha", args->alpha, "Sensitivity coefficient alpha, 1/degC (overrides the body part's)");
  cmd->add_option("--visibility-tolerance", args->tolerance_mm, "Depth-test tolerance, mm (plus a slope term)")->capture_default_str();
  cmd->add_option("--min-cosine", args->min_cosine, "Views meeting the surface at a cosine below this give nothing")->capture_default_str();
  cmd->add_option("--border-ramp", args->border_ramp_px, "Weight ramp width at the image border, pixels")->capture_default_str();
  cmd->add_flag("--no-previews", args->no_previews, "Do not write the PNG previews");
  cmd->add_flag("--json", args->json, "Print metrics.json to stdout too");
  cmd->callback([args] {
    auto start = std::chrono::steady_clock::now();
    OutputFolder folder(args->output);  // locked and known writable before the work; all or nothing after it
    mesh::LimbUnits units;
    mesh::TriangleMesh scan = mesh::readLimbMesh(args->mesh, args->units, "--units", &units);  // before any work
    if (units.guessed) std::cerr << "castforge thermal: warning: " << units.warning << "\n";
    const auto areas = thermal::vertexAreas(scan);
    std::vector<std::string> warnings;
    nlohmann::json metrics;
    std::vector<double> T, tau;
    std::vector<thermal::Camera> preview_cameras;
    std::string body_part = args->body_part;

    if (!args->capture.empty()) {
      thermal::Capture cap = thermal::loadCapture(args->capture, scan);
      if (body_part.empty() && cap.body_part) body_part = *cap.body_part;
      thermal::MappingOptions options;
      options.projection = {.tolerance_mm = args->tolerance_mm, .min_cosine = args->min_cosine, .border_ramp_px = args->border_ramp_px};
      // Backend auto: --backend / CASTFORGE_BACKEND decide inside resolveBackend.
      auto mapped = thermal::mapCapture(scan, cap, options);
      T = mapped.T.celsius;
      tau = mapped.tau.celsius;
      warnings.insert(warnings.end(), mapped.warnings.begin(), mapped.warnings.end());
      scan.vertex_properties["T_seen"].assign(mapped.T.seen.begin(), mapped.T.seen.end());
      scan.vertex_properties["tau_seen"].assign(mapped.tau.seen.begin(), mapped.tau.seen.end());
      nlohmann::json views = nlohmann::json::array();
      for (auto [set, map] : {std::pair{&cap.T, &mapped.T}, std::pair{&cap.tau, &mapped.tau}})
        for (std::size_t v = 0; v < set->size(); ++v)
          views.push_back({{"name", (*set)[v].name}, {"vertices_seen", map->vertices_seen_per_view[v]},
                           {"nan_pixels", (*set)[v].image.invalidPixels()}});
      metrics["input"] = {{"mode", "capture"}, {"capture", args->capture}, {"views", views}};
      metrics["coverage"] = {{"T", mapped.T.coverage}, {"tau", mapped.tau.coverage}};
      metrics["filled_vertices"] = {{"T", mapped.T.filled_vertices}, {"tau", mapped.tau.filled_vertices}};
      metrics["backend"] = mapped.backend;
      metrics["device"] = mapped.device;
      metrics["time_ms"] = {{"projection", mapped.projection_ms}, {"harmonic_fill", mapped.fill_ms}};
      // Each distinct camera of both sets, named after the first view taken with it.
      for (const auto* set : {&cap.T, &cap.tau})
        for (const auto& view : *set) {
          auto same = [&](const thermal::Camera& c) {
            const auto &a = c.intrinsics, &b = view.camera.intrinsics;
            return c.rotation == view.camera.rotation && c.translation == view.camera.translation && a.fx == b.fx && a.fy == b.fy &&
                   a.cx == b.cx && a.cy == b.cy && a.distortion == b.distortion && a.width == b.width && a.height == b.height;
          };
          if (std::none_of(preview_cameras.begin(), preview_cameras.end(), same)) {
            preview_cameras.push_back(view.camera);
            preview_cameras.back().name = view.name;
          }
        }
    } else {
      std::vector<uint8_t> T_known, tau_known;
      if (!args->T_csv.empty()) {
        std::tie(T, T_known) = readVertexCsv(args->T_csv, scan.vertexCount());
        std::tie(tau, tau_known) = readVertexCsv(args->tau_csv, scan.vertexCount());
        metrics["input"] = {{"mode", "csv"}, {"T", args->T_csv}, {"tau", args->tau_csv}};
      } else {
        for (const auto* name : {&args->T_name, &args->tau_name})
          if (!scan.vertex_properties.count(*name))
            throw InputError(args->mesh + ": no vertex property '" + *name + "' (give --capture, --T-csv/--tau-csv, or --T-name/--tau-name)");
        T = scan.vertex_properties.at(args->T_name);
        tau = scan.vertex_properties.at(args->tau_name);
        T_known.assign(T.size(), 1);
        tau_known.assign(tau.size(), 1);
        metrics["input"] = {{"mode", "vertex properties"}, {"T", args->T_name}, {"tau", args->tau_name}};
      }
      for (auto [values, known, name] : {std::tuple{&T, &T_known, "T"}, std::tuple{&tau, &tau_known, "tau"}}) {
        std::size_t missing = std::count(known->begin(), known->end(), uint8_t(0));
        if (missing) {
          warnings.push_back(std::to_string(missing) + " vertices have no " + name + " value; they are filled harmonically");
          *values = thermal::harmonicFill(scan, *values, *known, &warnings);
        }
      }
      metrics["backend"] = "cpu";
      metrics["device"] = "native C++ (TBB)";
      thermal::RigOptions rig;
      rig.distance_mm = thermal::rigDistanceToFit(scan, rig);
      preview_cameras = thermal::rigCameras(scan, rig);
    }

    double alpha = 0;
    if (args->alpha) {
      alpha = *args->alpha;
    } else {
      if (body_part.empty()) throw InputError("thermal: give --body-part (forearm, neck, lower-leg) or --alpha");
      alpha = thermal::alphaForBodyPart(body_part);
    }
    auto sensitivity = thermal::computeSensitivity(scan, T, tau, alpha);
    warnings.insert(warnings.end(), sensitivity.warnings.begin(), sensitivity.warnings.end());
    std::vector<double> rise(T.size());
    for (std::size_t i = 0; i < T.size(); ++i) rise[i] = T[i] - tau[i];

    scan.vertex_properties["T"] = T;
    scan.vertex_properties["tau"] = tau;
    scan.vertex_properties["C"] = sensitivity.C;
    scan.vertex_properties["rho"] = sensitivity.rho;
    metrics["body_part"] = body_part.empty() ? nlohmann::json(nullptr) : nlohmann::json(body_part);
    metrics["alpha"] = alpha;
    metrics["mesh"] = {{"file", args->mesh}, {"vertices", scan.vertexCount()}, {"triangles", scan.faceCount()}};
    for (auto [name, values] : {std::pair{"T_celsius", &T}, std::pair{"tau_celsius", &tau}, std::pair{"T_minus_tau_celsius", &rise},
                                std::pair{"C", &sensitivity.C}, std::pair{"rho", &sensitivity.rho}}) {
      auto s = stats(*values, areas);
      metrics["fields"][name] = {{"min", s.min}, {"mean_area_weighted", s.mean}, {"max", s.max}};
    }
    metrics["clamped"] = {{"vertices", sensitivity.clamped_vertices},
                          {"area_mm2", sensitivity.clamped_area_mm2},
                          {"area_fraction", sensitivity.clamped_area_fraction}};
    metrics["warnings"] = warnings;

    // Render every preview to memory first: a failure then leaves no output at all.
    std::vector<std::pair<fs::path, std::vector<uint8_t>>> pngs;
    const fs::path out = args->output;
    if (!args->no_previews) {
      auto T_range = std::minmax({stats(T, areas).min, stats(tau, areas).min, stats(T, areas).max, stats(tau, areas).max});
      struct Field {
        const char* file;
        const std::vector<double>* values;
        thermal::PreviewOptions options;
      };
      std::vector<Field> fields{
          {"T", &T, {.title = "T: skin after 30 min under film", .unit = "degC", .color_map = thermal::ColorMap::Inferno, .min = T_range.first, .max = T_range.second}},
          {"tau", &tau, {.title = "tau: neutral nude skin", .unit = "degC", .color_map = thermal::ColorMap::Inferno, .min = T_range.first, .max = T_range.second}},
          {"T_minus_tau", &rise, {.title = "T - tau", .unit = "degC", .color_map = thermal::ColorMap::Inferno, .min = {}, .max = {}}},
          {"C", &sensitivity.C, {.title = "C: thermal-comfort sensitivity", .unit = "", .color_map = thermal::ColorMap::Inferno, .min = -2.0, .max = 4.0}},
          {"rho", &sensitivity.rho, {.title = "rho: CVT density", .unit = "", .color_map = thermal::ColorMap::Viridis, .min = 0.0, .max = 1.0}}};
      nlohmann::json previews = nlohmann::json::array();
      for (const auto& f : fields)
        for (const auto& camera : preview_cameras) {
          std::string cam = camera.name;
          std::replace(cam.begin(), cam.end(), '/', '_');
          fs::path file = out / "previews" / (std::string(f.file) + "_" + cam + ".png");
          pngs.emplace_back(file, thermal::renderFieldPreview(scan, *f.values, camera, f.options));
          previews.push_back(file.string());
        }
      metrics["previews"] = previews;
    }
    // Into the staging folder; metrics.json names the target's files.
    const fs::path& staging = folder.staging();
    if (!pngs.empty()) fs::create_directories(staging / "previews");
    for (const auto& [file, png] : pngs)
      writeFileAtomically(staging / fs::relative(file, out),
                          [&](std::ostream& os) { os.write(reinterpret_cast<const char*>(png.data()), std::streamsize(png.size())); });
    mesh::writeMesh(staging / "thermal.ply", scan);
    metrics["time_ms"]["total"] = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
    const std::string text = metrics.dump(2);
    // Written last: a metrics.json on disk means every other output is complete.
    writeFileAtomically(staging / "metrics.json", [&](std::ostream& os) { os << text << "\n"; });
    folder.commit();
    for (const auto& w : warnings) std::cerr << "castforge: warning: " << w << "\n";
    std::ostringstream summary;
    summary.setf(std::ios::fixed);
    summary.precision(2);
    summary << "wrote " << (out / "thermal.ply").string() << " and " << (out / "metrics.json").string() << "\n"
            << "  T " << metrics["fields"]["T_celsius"]["min"].get<double>() << ".." << metrics["fields"]["T_celsius"]["max"].get<double>()
            << " degC, tau " << metrics["fields"]["tau_celsius"]["min"].get<double>() << ".."
            << metrics["fields"]["tau_celsius"]["max"].get<double>() << " degC, C " << metrics["fields"]["C"]["min"].get<double>()
            << ".." << metrics["fields"]["C"]["max"].get<double>() << " (alpha " << alpha << ")\n";
    if (metrics.contains("coverage"))
      summary << "  coverage T " << 100 * metrics["coverage"]["T"].get<double>() << "%, tau "
              << 100 * metrics["coverage"]["tau"].get<double>() << "%, backend " << metrics["backend"].get<std::string>() << " ("
              << metrics["device"].get<std::string>() << ")\n";
    printResult(args->json, metrics, summary.str());
  });
}

}  // namespace castforge::cli
