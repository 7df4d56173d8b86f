// castforge sample: the embedded sample body parts (docs/samples.md).
#include <filesystem>
#include <optional>
#include <sstream>

#include "commands.h"
#include "core/error.h"
#include "core/output_folder.h"
#include "mesh/mesh_io.h"
#include "mesh/mesh_repair.h"
#include "sample/body_part.h"
#include "thermal/capture.h"
#include "thermal/synthetic_capture.h"

namespace castforge::cli {

void addSampleCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand("sample", "Write a deterministic, anatomically proportioned sample body part (an open tube "
                                           "along +z, mm) for demos and tests; dimensions in docs/samples.md");
  struct Args {
    std::string part, output;
    std::size_t triangles = 120000;
    uint64_t seed = 0;
    bool json = false;
    std::string thermal_dir;
    int views = 4;
    double noise_celsius = 0;
  };
  auto args = std::make_shared<Args>();
  cmd->add_option("PART", args->part, "forearm, lower-leg, neck or wrist")->required();
  cmd->add_option("-o,--output", args->output, "Output mesh (.ply, .stl or .obj)")->required();
  cmd->add_option("--triangles", args->triangles, "Approximate number of triangles (within 3%), 500 to 20,000,000")
      ->capture_default_str()->check(kNotNegative);
  cmd->add_option("--seed", args->seed, "0 = the nominal shape; other values a deterministic individual variation")
      ->capture_default_str()
      ->check(kNotNegative);
  cmd->add_option("--thermal", args->thermal_dir,
                  "Also write a synthetic thermal capture into this folder: <part>.ply with the true per-vertex T and tau "
                  "(degC), and capture/ with capture.json, 16-bit radiometric PNGs (0.01 degC per unit) and camera files "
                  "for the T and tau sets (docs/synthetic-capture.md)");
  cmd->add_option("--views", args->views, "Cameras of the synthetic rig, 1 to 8")->capture_default_str();
  cmd->add_option("--noise", args->noise_celsius, "Per-pixel sensor noise of the synthetic images, degC (standard deviation)")
      ->capture_default_str();
  cmd->add_flag("--json", args->json, "Print a JSON object of the figures");
  cmd->callback([args] {
    auto part = sample::parseBodyPart(args->part);
    // The capture folder is written all or nothing, and known writable before the work.
    std::optional<OutputFolder> capture_folder;
    if (!args->thermal_dir.empty()) capture_folder.emplace(args->thermal_dir, std::vector<std::string>{"capture/capture.json"});
    auto m = sample::generateSample(part, {.target_triangles = args->triangles, .seed = args->seed});
    std::optional<thermal::Capture> capture;
    if (!args->thermal_dir.empty()) {
      auto fields = thermal::syntheticThermalFields(m, {.part = part, .seed = args->seed});
      thermal::SyntheticCaptureOptions options;
      options.rig.count = args->views;
      options.noise_celsius = args->noise_celsius;
      options.seed = args->seed;
      options.body_part = std::string(sample::bodyPartName(part));
      capture = thermal::renderSyntheticCapture(m, fields, options);
      m.vertex_properties["T"] = fields.T;
      m.vertex_properties["tau"] = fields.tau;
    }
    // The capture first (it checks every image before writing any), the meshes last.
    if (capture) {
      const std::filesystem::path& dir = capture_folder->staging();
      // Offset -100 degC: 16-bit PNGs at 0.01 degC per unit then hold -100 to 555 degC, noise included.
      thermal::writeCapture(dir / "capture", *capture, {.scale = 0.01, .offset = -100.0, .float_tiff = false});
      mesh::writeMesh(dir / (std::string(sample::bodyPartName(part)) + ".ply"), m);
      capture_folder->commit();
    }
    mesh::writeMesh(args->output, m);
    auto report = mesh::inspectMesh(m, {.self_intersections = false});
    Eigen::Vector3d size = report.bbox_max - report.bbox_min;
    nlohmann::json j{{"part", args->part},     {"seed", args->seed},         {"output", args->output},
                     {"triangles", report.faces}, {"vertices", report.vertices}, {"area_mm2", report.area},
                     {"bbox_size_mm", {size.x(), size.y(), size.z()}},        {"boundary_loops", report.boundaryLoopCount()}};
    std::ostringstream text;
    text.setf(std::ios::fixed);
    text.precision(1);
    text << "wrote " << args->output << ": " << args->part << " (seed " << args->seed << "), " << report.faces
         << " triangles, " << size.x() << " x " << size.y() << " x " << size.z() << " mm, area " << report.area << " mm^2\n";
    printResult(args->json, j, text.str());
  });
}

}  // namespace castforge::cli
