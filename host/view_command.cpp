// castforge view: the viewer (viewer/) on a design or pattern folder or one mesh file; --screenshot
// renders one frame off-screen instead of opening a window.
#include <iostream>
#include <memory>
#include <optional>
#include <string>

#include "commands.h"
#include "core/error.h"
#include "core/text.h"
#ifdef CASTFORGE_HAVE_VIEWER
#include "viewer/viewer.h"
#endif

namespace castforge::cli {
namespace {

struct ViewArgs {
  std::string input, field, view = "front", size, screenshot, range, colour_map, device;
  bool no_lighting = false;
  double deformation_scale = 0;
  int exit_after_frames = 0;
};

[[maybe_unused]] std::pair<int, int> parseSize(const std::string& text) {
  const auto x = text.find('x');
  try {
    if (x == std::string::npos) throw std::invalid_argument(text);
    std::size_t used = 0;
    const int w = std::stoi(text.substr(0, x), &used);
    if (used != x) throw std::invalid_argument(text);
    const int h = std::stoi(text.substr(x + 1), &used);
    if (used != text.size() - x - 1) throw std::invalid_argument(text);
    return {w, h};
  } catch (const std::exception&) {
    throw InputError("--size " + text + ": expected WIDTHxHEIGHT in pixels, e.g. 1200x900");
  }
}

[[maybe_unused]] std::pair<double, double> parseRange(const std::string& text) {
  const auto comma = text.find(',');
  try {
    if (comma == std::string::npos) throw std::invalid_argument(text);
    return {std::stod(text.substr(0, comma)), std::stod(text.substr(comma + 1))};
  } catch (const std::exception&) {
    throw InputError("--range " + text + ": expected MIN,MAX in the field's unit, e.g. 0,8");
  }
}

}  // namespace

void addViewCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "view",
      "Show a design or pattern output folder (or a mesh with per-vertex properties) in a Vulkan window: T, tau, T-tau, C, rho, "
      "the pattern and its uniform baseline, the band, the thickness and the von Mises stress with the deformed shape; re-run "
      "the pattern stage with other lambda, cells or r. --screenshot FILE.png renders one frame off-screen and exits (no "
      "display needed). See docs/viewer.md.");
  auto args = std::make_shared<ViewArgs>();
  cmd->add_option("PATH", args->input, "castforge design / pattern output folder, or a .ply / .stl / .obj / .off mesh")->required();
  cmd->add_option("--field", args->field, "Field shown first (default C, or the first one the input has); the list is in the error for a wrong name");
  cmd->add_option("--view", args->view, "front | back | left | right | iso (about the limb axis; front faces the loaded side)")->capture_default_str();
  cmd->add_option("--size", args->size, "WIDTHxHEIGHT in pixels of the screenshot or of the window (default 1000x800)");
  cmd->add_option("--screenshot", args->screenshot, "Write this PNG (field, legend) off-screen and exit");
  cmd->add_option("--range", args->range, "MIN,MAX of the colour map in the field's unit (default the field's range; stress: 0 to its 99.5th percentile)");
  cmd->add_option("--colour-map", args->colour_map, "inferno | viridis (default: per field)");
  cmd->add_flag("--no-lighting", args->no_lighting, "Flat colours (exactly the colour map's) instead of headlight shading");
  cmd->add_option("--deformation-scale", args->deformation_scale, "Draw the stress field's solid displaced by this times the FEA displacement")
      ->capture_default_str();
  cmd->add_option("--device", args->device, "Vulkan device index or name substring (default CASTFORGE_DEVICE, then automatic)");
  cmd->add_option("--exit-after-frames", args->exit_after_frames, "Close the window after this many frames (scripts and tests; 0 = stay open)");
  cmd->callback([args] {
#ifdef CASTFORGE_HAVE_VIEWER
    viewer::Scene scene = viewer::loadScene(args->input);
    viewer::ViewOptions o;
    o.field = args->field;
    if (o.field.empty()) {
      o.field = scene.fields.front().name;
      for (const auto& f : scene.fields)
        if (f.name == "C") o.field = "C";
    }
    scene.fieldIndex(o.field);  // an unknown field is bad input before any window or device
    o.view = viewer::parseViewPreset(args->view, "--view");
    if (!args->size.empty()) std::tie(o.width, o.height) = parseSize(args->size);
    if (!args->range.empty()) {
      const auto [lo, hi] = parseRange(args->range);
      if (!(hi > lo)) throw InputError("--range " + args->range + ": MAX must be above MIN");
      o.range_min = lo;
      o.range_max = hi;
    }
    if (!args->colour_map.empty()) o.colour_map = viewer::parseColourMap(args->colour_map, "--colour-map");
    o.lighting = !args->no_lighting;
    o.deformation_scale = args->deformation_scale;
    if (!args->device.empty()) o.device = args->device;
    if (args->exit_after_frames < 0) throw InputError("--exit-after-frames " + std::to_string(args->exit_after_frames) + ": must be >= 0");
    o.exit_after_frames = args->exit_after_frames;
    if (!args->screenshot.empty()) {
      const viewer::Screenshot shot = viewer::renderScreenshot(scene, o);
      viewer::writePng(args->screenshot, shot);
      std::cout << "wrote " << args->screenshot << ": " << o.field << ", " << shot.width << "x" << shot.height << ", colour range "
                << formatNumber(shot.range_min) << " to " << formatNumber(shot.range_max) << " (" << shot.device << ")\n";
      return;
    }
    viewer::runWindow(scene, o);
#else
    throw Error("this castforge was built without the viewer (CASTFORGE_BUILD_VIEWER=OFF)");
#endif
  });
}

}  // namespace castforge::cli
