#pragma once
// @brief `castforge view`: the scene of a design or pattern folder drawn with Vulkan, in a GLFW window
// with Dear ImGui panels, or one frame off-screen into a PNG (docs/viewer.md).
//
//   using namespace castforge::viewer;
//   Scene scene = loadScene("out/demo/cast");
//   ViewOptions o;  o.field = "stress";  o.view = ViewPreset::Iso;
//   Screenshot shot = renderScreenshot(scene, o);   // no display needed
//   writePng("stress.png", shot);
//   runWindow(scene, o);                             // needs a display (X11 / Wayland, or xvfb-run)

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "camera.h"
#include "colour_map.h"
#include "scene.h"

namespace castforge::viewer {

struct ViewOptions {
  std::string field = "C";                    ///< see Scene::fieldNames()
  ViewPreset view = ViewPreset::Front;
  int width = 1000, height = 800;             ///< px: the screenshot, or the window's first size
  bool lighting = true;                       ///< headlight shading (off: the colour map's exact colours)
  double deformation_scale = 0;               ///< the FEA displacement times this is added (stress field)
  std::optional<double> range_min, range_max; ///< colour range; default the field's (stress: 0 to p99.5)
  std::optional<ColourMap> colour_map;        ///< of scalar fields; default the field's (inferno / viridis)
  std::optional<std::string> device;          ///< Vulkan device index or name, as --device
  int exit_after_frames = 0;                  ///< window: close after this many frames (0: when closed)
  /// Window: the pattern panel's inputs (default: the folder's metrics.json options).
  std::optional<std::size_t> pattern_cells;
  std::optional<double> pattern_lambda, pattern_r_mm;
  /// Window: press the pattern panel's "run" at the first frame; --exit-after-frames then counts from
  /// the end of the run. Each finished run prints one line on stdout.
  bool run_pattern = false;
  /// Window: write its last frame (panels included) to this PNG when it closes; empty: none.
  std::filesystem::path window_capture;
};

struct Screenshot {
  int width = 0, height = 0;
  std::vector<uint8_t> rgba;   ///< rows top first
  Camera camera;               ///< the one it was drawn with
  double range_min = 0, range_max = 1;
  ColourMap map = ColourMap::Inferno;
  std::string device;          ///< the Vulkan device that drew it
};

/// One frame off-screen: the field, its legend, no panels. Throws InputError for an unknown field or
/// a bad size, Error when no Vulkan device can draw.
Screenshot renderScreenshot(const Scene& scene, const ViewOptions& options);
/// PNG through a temporary name and a rename.
void writePng(const std::filesystem::path& path, const Screenshot& shot);

/// The interactive window; returns when it is closed. Throws Error (with how to run it instead) when
/// there is no display or GLFW cannot open a Vulkan window.
void runWindow(Scene& scene, const ViewOptions& options);

}  // namespace castforge::viewer
