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
  bool no_lighting = false, window = false;
  double deformation_scale = 0;
  int exit_after_frames = 0;
  bool run_pattern = false;
  std::optional<std::size_t> cells;
  std::optional<double> lambda, r;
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
    if (w < 64 || h < 64 || w > 8192 || h > 8192) throw InputError("--size " + text + ": each side must be 64 to 8192 px");
    return {w, h};
  } catch (const InputError&) {
    throw;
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
  cmd->add_flag("--window", args->window,
                "With --screenshot: open the window and write its frame number --exit-after-frames (panels included) instead");
  cmd->add_option("--range", args->range, "MIN,MAX of the colour map in the field's unit (default the field's range; stress: 0 to its 99.5th percentile)");
  cmd->add_option("--colour-map", args->colour_map, "inferno | viridis (default: per field)");
  cmd->add_flag("--no-lighting", args->no_lighting, "Flat colours (exactly the colour map's) instead of headlight shading");
  cmd->add_option("--deformation-scale", args->deformation_scale, "Draw the stress field's solid displaced by this times the FEA displacement")
      ->capture_default_str();
  cmd->add_option("--device", args->device, "Vulkan device index or name substring (default CASTFORGE_DEVICE, then automatic)");
  cmd->add_option("--exit-after-frames", args->exit_after_frames, "Close the window after this many frames (scripts and tests; 0 = stay open)");
  cmd->add_option("--lambda", args->lambda, "Pattern panel: lambda (Eq. 7) of a re-run (default: the folder's)");
  cmd->add_option("--cells", args->cells, "Pattern panel: initial cells of a re-run (default: the folder's)")->check(kNotNegative);
  cmd->add_option("--r", args->r, "Pattern panel: band half-width r of a re-run, mm (default: the folder's)");
  cmd->add_flag("--run-pattern", args->run_pattern,
                "Window: run the pattern stage at once with the panel's inputs (scripts; --exit-after-frames then counts from its end)");
  cmd->callback([args] {
#ifdef CASTFORGE_HAVE_VIEWER
    viewer::ViewOptions o;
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
    if (args->lambda && !(*args->lambda >= 0)) throw InputError("--lambda " + formatNumber(*args->lambda) + ": must be >= 0");
    if (args->cells && *args->cells < 2) throw InputError("--cells " + std::to_string(*args->cells) + ": must be at least 2");
    if (args->r && !(*args->r > 0)) throw InputError("--r " + formatNumber(*args->r) + ": must be positive");
    o.pattern_cells = args->cells;
    o.pattern_lambda = args->lambda;
    o.pattern_r_mm = args->r;
    o.run_pattern = args->run_pattern;
    if (o.run_pattern && !args->screenshot.empty() && !args->window)
      throw InputError("--run-pattern: runs in the window (add --window to capture it, or leave out --screenshot)");
    if (args->window && args->screenshot.empty()) throw InputError("--window: only with --screenshot (a window opens anyway without it)");
    // Options first (cheap), then the folder (a design's solid.ply takes a second or two to read).
    viewer::Scene scene = viewer::loadScene(args->input);
    o.field = args->field;
    if (o.field.empty()) {
      o.field = scene.fields.front().name;
      for (const auto& f : scene.fields)
        if (f.name == "C") o.field = "C";
    }
    scene.fieldIndex(o.field);  // an unknown field is bad input before any window or device
    if (args->window) o.window_capture = args->screenshot;
    if (args->window && args->exit_after_frames <= 0)
      throw InputError("--window --screenshot: needs --exit-after-frames N (the frame to capture)");
    if (o.run_pattern && !scene.pattern)
      throw InputError("--run-pattern: " + args->input + " has no scan with C (surface.ply of a design, pattern.ply of castforge pattern)");
    if (!args->screenshot.empty() && !args->window) {
      const viewer::Screenshot shot = viewer::renderScreenshot(scene, o);
      viewer::writePng(args->screenshot, shot);
      std::cout << "wrote " << args->screenshot << ": " << o.field << ", " << shot.width << "x" << shot.height << ", colour range "
                << formatNumber(shot.range_min) << " to " << formatNumber(shot.range_max) << " (" << shot.device << ")\n";
      return;
    }
    viewer::runWindow(scene, o);
    if (args->window) std::cout << "wrote " << args->screenshot << ": the window's frame " << o.exit_after_frames << "\n";
#else
    throw Error("this castforge was built without the viewer (CASTFORGE_BUILD_VIEWER=OFF)");
#endif
  });
}

}  // namespace castforge::cli
