// castforge view as a user runs it, on the forearm sample's design folder (CTest fixture
// viewer_design_folder: castforge design --sample forearm, small settings), under Xvfb on lavapipe:
// screenshots of C and of the stress field checked pixel by pixel against the colour map, the legend,
// the window path with its panels, and the interactive pattern re-run.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <numeric>
#include <opencv2/imgcodecs.hpp>
#include <regex>
#include <set>

#include "pattern/hollowed_voronoi.h"
#include "support/test_support.h"
#include "viewer/colour_map.h"
#include "viewer/legend.h"
#include "viewer/scene.h"

namespace castforge::viewer {
namespace {
namespace fs = std::filesystem;

const fs::path kDesign = CASTFORGE_VIEWER_DESIGN_DIR;
const std::string kExe = CASTFORGE_EXE;
const Rgb kBackground{33, 36, 41};  // DrawSettings::background (0.13, 0.14, 0.16)

/// `xvfb-run -a` from its own server number: ctest -j runs tests side by side, and two xvfb-runs
/// starting at the same number can race for it.
std::string xvfb(int server) { return "xvfb-run -a -n " + std::to_string(server) + " "; }

bool designReady() { return fs::exists(kDesign / "metrics.json"); }
bool haveXvfb() { return test::runCommand("command -v xvfb-run >/dev/null").exit_code == 0; }

#define REQUIRE_DESIGN_AND_XVFB()                                                                              \
  ASSERT_TRUE(designReady()) << kDesign << " is missing: the CTest fixture viewer_design_folder makes it (run ctest, not the binary alone)"; \
  if (!haveXvfb()) {                                                                                          \
    if (std::getenv("CASTFORGE_ALLOW_NO_XVFB")) GTEST_SKIP() << "xvfb-run is not installed (CASTFORGE_ALLOW_NO_XVFB=1)"; \
    FAIL() << "xvfb-run is not installed: apt install xvfb xauth (castforge.sh does; CASTFORGE_ALLOW_NO_XVFB=1 skips)";  \
  }                                                                                                            \
  static_assert(true)

struct Image {
  cv::Mat bgr;
  int width() const { return bgr.cols; }
  int height() const { return bgr.rows; }
  Rgb at(int x, int y) const {
    const cv::Vec3b p = bgr.at<cv::Vec3b>(y, x);
    return {p[2], p[1], p[0]};
  }
};

Image readPng(const fs::path& path) {
  Image im{cv::imread(path.string(), cv::IMREAD_COLOR)};
  EXPECT_FALSE(im.bgr.empty()) << path;
  return im;
}

int channelDistance(const Rgb& a, const Rgb& b) {
  int d = 0;
  for (int c = 0; c < 3; ++c) d = std::max(d, std::abs(int(a[c]) - int(b[c])));
  return d;
}

void expectNotBlank(const Image& im) {
  std::size_t drawn = 0;
  std::set<uint32_t> colours;
  for (int y = 0; y < im.height(); ++y)
    for (int x = 0; x < im.width(); ++x) {
      const Rgb c = im.at(x, y);
      if (channelDistance(c, kBackground) > 3) ++drawn;
      colours.insert(uint32_t(c[0]) << 16 | uint32_t(c[1]) << 8 | c[2]);
    }
  EXPECT_GT(double(drawn) / double(im.width() * im.height()), 0.08) << "almost only background";
  EXPECT_GT(colours.size(), 200u) << "too few colours for a colour-mapped field";
}

void expectLegend(const Image& im, ColourMap map) {
  const LegendLayout l = legendLayout(im.width(), im.height());
  int rows = 0;
  for (int y = l.bar_y0; y < l.bar_y1; y += 7, ++rows)
    EXPECT_LE(channelDistance(im.at((l.bar_x0 + l.bar_x1) / 2, y), mapColour(map, legendFraction(l, y))), 1) << "legend bar row " << y;
  EXPECT_GT(rows, 50);
  // The labels: light text pixels left of the bar and on the title line.
  auto light = [&](int x0, int x1, int y0, int y1) {
    int n = 0;
    for (int y = std::max(0, y0); y < std::min(im.height(), y1); ++y)
      for (int x = std::max(0, x0); x < std::min(im.width(), x1); ++x)
        if (im.at(x, y)[0] > 200 && im.at(x, y)[1] > 200 && im.at(x, y)[2] > 200) ++n;
    return n;
  };
  EXPECT_GT(light(l.text_right - 60, l.text_right + 1, l.bar_y0 - 10, l.bar_y1 + 10), 100) << "no value labels";
  EXPECT_GT(light(im.width() / 2, im.width(), l.title_y, l.title_y + 16), 40) << "no title";
}

/// The hottest visible points of the field (under the range's top): the pixel under each must have the colour map's colour of
/// the value there (picked on the CPU from the same camera). Returns how many were checked.
int expectHotRegionColours(const Image& im, const std::string& field_name, ColourMap map) {
  const Scene scene = loadScene(kDesign);
  const Field& field = scene.field(field_name);
  const Camera camera = presetCamera(frameFor(scene, field), ViewPreset::Front, im.width(), im.height());
  const FieldPart& part = field.parts.front();
  const auto& positions = scene.layers[part.layer].mesh.positions;
  std::vector<std::size_t> order(part.values.size());
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return part.values[a] > part.values[b]; });
  int checked = 0, matched = 0;
  for (std::size_t k = 0; k < order.size() && checked < 12; ++k) {
    const Eigen::Vector2d px = camera.project(positions[order[k]]);
    const int x = int(std::floor(px.x())), y = int(std::floor(px.y()));
    if (x < 1 || y < 1 || x >= im.width() - 1 || y >= im.height() - 1) continue;
    const Pick pick = pickPoint(scene, field, camera, x + 0.5, y + 0.5, 0);
    // Visible: the first surface under the pixel is this vertex's neighbourhood.
    if (!pick.hit || (pick.point - positions[order[k]]).norm() > 1.5 || pick.value <= kMissingValue) continue;
    const double t = (pick.value - field.range_min) / (field.range_max - field.range_min);
    // A hot region: the top of the colour map, but not above the range (the stress range stops at its
    // 99.5th percentile, and a clamped value would only test the clamp).
    if (t < 0.85 || t > 0.99) continue;
    ++checked;
    const Rgb want = mapColour(map, t);
    const int d = channelDistance(im.at(x, y), want);
    if (d <= 6) ++matched;
    else ADD_FAILURE() << field_name << ": pixel " << x << "," << y << " value " << pick.value << " has (" << int(im.at(x, y)[0]) << ","
                       << int(im.at(x, y)[1]) << "," << int(im.at(x, y)[2]) << "), the map (" << int(want[0]) << "," << int(want[1]) << ","
                       << int(want[2]) << ")";
  }
  EXPECT_GE(checked, 3) << field_name << ": too few visible hot points in the front view";
  return matched;
}

std::string viewCommand(const std::string& field, const fs::path& png, const std::string& extra = "") {
  return kExe + " view " + kDesign.string() + " --field " + field + " --no-lighting --size 900x900 --screenshot " + png.string() + " " + extra;
}

TEST(ViewCli, screenshot_of_the_C_field_shows_the_map_the_legend_and_the_hot_region) {
  REQUIRE_DESIGN_AND_XVFB();
  const fs::path png = test::scratchDir("view_cli_C") / "C.png";
  const auto r = test::runCommand(xvfb(120) + viewCommand("C", png));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("wrote " + png.string()), std::string::npos) << r.output;
  const Image im = readPng(png);
  ASSERT_EQ(im.width(), 900);
  expectNotBlank(im);
  expectLegend(im, ColourMap::Inferno);
  EXPECT_GE(expectHotRegionColours(im, "C", ColourMap::Inferno), 3);
}

TEST(ViewCli, screenshot_of_the_stress_field_shows_the_map_the_legend_and_the_hot_region) {
  REQUIRE_DESIGN_AND_XVFB();
  const fs::path png = test::scratchDir("view_cli_stress") / "stress.png";
  const auto r = test::runCommand(xvfb(130) + viewCommand("stress", png));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const Image im = readPng(png);
  expectNotBlank(im);
  expectLegend(im, ColourMap::Inferno);
  EXPECT_GE(expectHotRegionColours(im, "stress", ColourMap::Inferno), 3);
}

TEST(ViewCli, screenshot_needs_no_display_and_is_deterministic) {
  REQUIRE_DESIGN_AND_XVFB();
  const fs::path dir = test::scratchDir("view_cli_headless");
  const auto a = test::runCommand(xvfb(140) + viewCommand("thickness", dir / "xvfb.png", "--colour-map inferno"));
  const auto b = test::runCommand("env -u DISPLAY -u WAYLAND_DISPLAY " + viewCommand("thickness", dir / "headless.png", "--colour-map inferno"));
  ASSERT_EQ(a.exit_code, 0) << a.output;
  ASSERT_EQ(b.exit_code, 0) << b.output;
  EXPECT_EQ(test::readFile(dir / "xvfb.png"), test::readFile(dir / "headless.png"));
  expectLegend(readPng(dir / "headless.png"), ColourMap::Inferno);
}

TEST(ViewCli, without_a_display_the_window_says_how_to_run_it) {
  ASSERT_TRUE(designReady());
  const auto r = test::runCommand("env -u DISPLAY -u WAYLAND_DISPLAY " + kExe + " view " + kDesign.string());
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_NE(r.output.find("no display"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("xvfb-run -a"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("--screenshot FILE.png"), std::string::npos) << r.output;
}

TEST(ViewCli, bad_input_is_one_line_and_exit_code_2) {
  ASSERT_TRUE(designReady());
  const fs::path png = test::scratchDir("view_cli_bad") / "x.png";
  for (const std::string args : {" --field nope", " --view top", " --size 10x", " --range 5,1", " --colour-map jet"}) {
    const auto r = test::runCommand(kExe + " view " + kDesign.string() + args + " --screenshot " + png.string());
    EXPECT_EQ(r.exit_code, 2) << args << ": " << r.output;
    EXPECT_EQ(std::count(r.output.begin(), r.output.end(), '\n'), 1) << r.output;
    EXPECT_FALSE(fs::exists(png)) << args;
  }
  const auto r = test::runCommand(kExe + " view " + kDesign.string() + " --field nope --screenshot " + png.string());
  EXPECT_NE(r.output.find("it has: T, tau, T-tau, theta, theta-uniform, theta-gain, sensation, C, rho, pattern, uniform-pattern, compare"), std::string::npos) << r.output;
}

TEST(ViewCli, the_window_under_xvfb_draws_the_field_the_legend_and_the_panels) {
  REQUIRE_DESIGN_AND_XVFB();
  const fs::path png = test::scratchDir("view_cli_window") / "window.png";
  const auto r = test::runCommand(xvfb(190) + "-s '-screen 0 1280x1024x24' " + kExe + " view " + kDesign.string() +
                                  " --field C --no-lighting --size 1000x800 --window --screenshot " + png.string() + " --exit-after-frames 3");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const Image im = readPng(png);
  ASSERT_EQ(im.width(), 1000);
  ASSERT_EQ(im.height(), 800);
  expectNotBlank(im);
  expectLegend(im, ColourMap::Inferno);
  // Dear ImGui's main panel at the top left: its title bar in the dark theme's TitleBg or TitleBgActive.
  const Rgb title = im.at(150, 19);
  EXPECT_TRUE(channelDistance(title, {10, 10, 10}) <= 3 || channelDistance(title, {41, 74, 122}) <= 3)
      << int(title[0]) << "," << int(title[1]) << "," << int(title[2]);
}

TEST(ViewCli, the_pattern_re_run_in_the_window_is_the_pattern_stage) {
  REQUIRE_DESIGN_AND_XVFB();
  const fs::path png = test::scratchDir("view_cli_rerun") / "rerun.png";
  const auto r = test::runCommand(xvfb(150) + kExe + " view " + kDesign.string() +
                                  " --field C --window --screenshot " + png.string() + " --exit-after-frames 2 --run-pattern --lambda 0 --cells 150");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  std::smatch m;
  ASSERT_TRUE(std::regex_search(r.output, m, std::regex(R"(pattern run \(lambda 0, 150 cells, r 1.5 mm, seed 0\): 150 -> (\d+) cells, (\d+) iterations.*A\(P\)/A\(M\) = ([0-9.]+), E_T = ([0-9.]+))")))
      << r.output;
  // The same run in this process: the viewer runs the real pattern stage on the folder's scan and C.
  const Scene scene = loadScene(kDesign);
  ASSERT_TRUE(scene.pattern);
  pattern::PatternOptions po;
  po.initial_cells = 150;
  po.lambda = 0;
  po.band_width_mm = 1.5;
  po.seed = 0;
  po.max_iterations = scene.pattern->max_iterations;
  const pattern::PatternResult direct = pattern::optimizePattern(scene.layers[scene.pattern->scan_layer].mesh, scene.pattern->C,
                                                                 std::vector<double>(scene.pattern->C.size(), 1.0), po);
  EXPECT_EQ(std::stoul(m[1].str()), direct.cells_end);
  EXPECT_EQ(std::stoi(m[2].str()), direct.iterations);
  EXPECT_NEAR(std::stod(m[3].str()), direct.energies.coveredFraction(), 1e-4);
  EXPECT_NEAR(std::stod(m[4].str()), direct.energies.E_T, 0.1);
  // The window kept drawing through the run and after it.
  expectNotBlank(readPng(png));
}

}  // namespace
}  // namespace castforge::viewer

namespace castforge::viewer {
namespace {

TEST(ViewScene, a_design_folder_has_every_field_and_the_solid_carries_the_thickness) {
  ASSERT_TRUE(designReady()) << kDesign << " is missing: the CTest fixture viewer_design_folder makes it";
  const Scene scene = loadScene(kDesign);
  for (const char* name : {"T", "tau", "T-tau", "C", "rho", "pattern", "uniform-pattern", "compare", "band", "thickness", "band-stress",
                           "uniform-band", "solid-thickness", "stress"})
    EXPECT_NO_THROW(scene.field(name)) << name;
  // Every solid vertex lies within t_max + rim of the band, so each gets the thickness of a band
  // vertex: the same range as the band's thickness.
  const Field& band_t = scene.field("thickness");
  const Field& solid_t = scene.field("solid-thickness");
  std::size_t missing = 0;
  for (const float v : solid_t.parts.front().values) missing += v <= kMissingValue;
  EXPECT_EQ(missing, 0u);
  EXPECT_NEAR(solid_t.min, band_t.min, 1e-6);
  EXPECT_NEAR(solid_t.max, band_t.max, 1e-6);
  // The stress field moves with the FEA displacement; its colour range stops at the 99.5th percentile.
  const Field& stress = scene.field("stress");
  EXPECT_TRUE(stress.deformable);
  EXPECT_EQ(stress.range_min, 0);
  EXPECT_LT(stress.range_max, stress.max);
  EXPECT_GT(stress.range_max, 0.3 * stress.max);
  ASSERT_TRUE(scene.pattern);
  EXPECT_EQ(scene.pattern->cells, 200u);
  // The loaded direction: the rig's arrows (one direction, the preset's: the load on +y at mid-length,
  // the supports under it), a plain part of the stress field with their own layer.
  ASSERT_EQ(stress.parts.size(), 2u);
  const FieldPart& arrows = stress.parts[1];
  EXPECT_TRUE(arrows.plain);
  const Layer& rig = scene.layers.at(arrows.layer);
  EXPECT_EQ(rig.name, "rig");
  ASSERT_EQ(rig.mesh.vertexCount(), 3u * (2 + 3 * 16));  // three arrows of 16 sides
  const Eigen::Vector3d load_tip = rig.mesh.positions[0];
  const Eigen::Vector3d support_tip = rig.mesh.positions[2 + 3 * 16];
  const Eigen::Vector3d load_tail = rig.mesh.positions[1 + 3 * 16];
  EXPECT_GT(load_tip.y(), support_tip.y() + 30);   // pressing on the front, the supports under the back
  EXPECT_GT(load_tail.y(), load_tip.y() + 40);     // the arrow comes from +y
  EXPECT_NEAR(load_tail.x(), load_tip.x(), 1e-9);
}

}  // namespace
}  // namespace castforge::viewer

#include "viewer/detail/vulkan_renderer.h"

namespace castforge::viewer {
namespace {

TEST(ViewScene, culling_the_closed_solids_back_faces_changes_no_pixel) {
  // The solid is drawn with back-face culling (half the triangles on lavapipe); if the front-face
  // winding were wrong, the culled picture would show the shell's inside instead.
  ASSERT_TRUE(designReady()) << kDesign << " is missing: the CTest fixture viewer_design_folder makes it";
  const Scene scene = loadScene(kDesign);
  const std::size_t index = scene.fieldIndex("stress");
  const Field& field = scene.fields[index];
  ASSERT_TRUE(scene.layers[field.parts.front().layer].closed);
  detail::VulkanRenderer renderer({});
  renderer.createPipelines(vk::Format::eB8G8R8A8Unorm);
  renderer.setScene(scene);
  detail::DrawSettings settings;
  settings.range_min = field.range_min;
  settings.range_max = field.range_max;
  for (const ViewPreset preset : {ViewPreset::Front, ViewPreset::Iso}) {
    const Camera camera = presetCamera(frameFor(scene, field), preset, 400, 400);
    settings.cull_closed_back_faces = true;
    const std::vector<uint8_t> culled = renderer.renderImage(scene, index, camera, settings, 400, 400, {});
    settings.cull_closed_back_faces = false;
    const std::vector<uint8_t> all = renderer.renderImage(scene, index, camera, settings, 400, 400, {});
    std::size_t differ = 0, drawn = 0;
    for (std::size_t i = 0; i < culled.size(); i += 4) {
      differ += culled[i] != all[i] || culled[i + 1] != all[i + 1] || culled[i + 2] != all[i + 2];
      drawn += culled[i] != kBackground[0] || culled[i + 1] != kBackground[1];  // RGBA
    }
    EXPECT_GT(drawn, 400u * 400u / 20) << "the solid is missing";
    EXPECT_LE(differ, 400u * 400u / 2000) << differ << " pixels differ";  // at most 0.05 % (edge-on silhouettes)
  }
}

}  // namespace
}  // namespace castforge::viewer
