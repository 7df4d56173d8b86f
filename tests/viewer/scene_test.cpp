// Scenes from files, picking, and the renderer's pixels against the CPU colour map (lavapipe).
#include "viewer/scene.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <fstream>

#include "core/error.h"
#include "mesh/mesh_io.h"
#include "support/test_support.h"
#include "viewer/legend.h"
#include "viewer/viewer.h"

namespace castforge::viewer {
namespace {
namespace fs = std::filesystem;

// A flat strip in the plane y = 0 facing +y: 60 mm across (x), 200 mm long (z, the "limb axis"),
// with thickness_mm = 4 + x / 30 (linear, so interpolation is exact) and a cell id per 10 mm column.
fs::path writeStrip(const fs::path& dir) {
  mesh::TriangleMesh m;
  const int nx = 12, nz = 40;
  for (int k = 0; k <= nz; ++k)
    for (int i = 0; i <= nx; ++i) m.positions.emplace_back(-30.0 + 60.0 * i / nx, 0.0, 200.0 * k / nz);
  for (int k = 0; k < nz; ++k)
    for (int i = 0; i < nx; ++i) {
      const uint32_t a = uint32_t(k * (nx + 1) + i), b = a + 1, c = a + uint32_t(nx + 1), d = c + 1;
      m.triangles.push_back({a, b, d});
      m.triangles.push_back({a, d, c});
      m.face_properties["cell"].push_back(double(i / 2));
      m.face_properties["cell"].push_back(double(i / 2));
    }
  for (const auto& p : m.positions) m.vertex_properties["thickness_mm"].push_back(4.0 + p.x() / 30.0);
  const fs::path path = dir / "strip.ply";
  mesh::writeMesh(path, m);
  return path;
}

TEST(Scene, a_mesh_file_gives_one_field_per_property_with_units) {
  const Scene s = loadScene(writeStrip(test::scratchDir("viewer_scene_fields")));
  ASSERT_EQ(s.layers.size(), 1u);
  const Field& t = s.field("thickness_mm");
  EXPECT_EQ(t.unit, "mm");
  EXPECT_NEAR(t.min, 3.0, 1e-6);
  EXPECT_NEAR(t.max, 5.0, 1e-6);
  const Field& cell = s.field("cell");
  EXPECT_EQ(cell.map, ColourMap::Categorical);
  EXPECT_TRUE(cell.parts.front().per_face);
  // The frame: the strip's long side is the axis, the front is +y.
  EXPECT_GT(std::abs(s.frame.axis.dot(Eigen::Vector3d::UnitZ())), 0.999);
  EXPECT_GT(std::abs(s.frame.front.dot(Eigen::Vector3d::UnitY())), 0.999);
  try {
    s.field("stress");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("it has: thickness_mm, cell"), std::string::npos) << e.what();
  }
}

// An outer-layer folder (castforge outer-layer): S_o with the thermal fields and each face's CVT cell,
// S_h with thickness and stress, the sites in cells.csv.
TEST(Scene, an_outer_layer_folder_shows_cells_rho_thickness_and_stress) {
  const fs::path dir = test::scratchDir("viewer_scene_outer");
  mesh::TriangleMesh s_o = mesh::readMesh(writeStrip(dir));
  for (const auto& p : s_o.positions) {
    s_o.vertex_properties["rho"].push_back(0.2 + p.z() / 400);
    s_o.vertex_properties["C"].push_back(1.0);
  }
  mesh::TriangleMesh s_h = s_o;
  s_h.vertex_properties["thickness_mm"] = s_o.vertex_properties["thickness_mm"];
  s_h.vertex_properties["von_mises_mpa"].assign(s_h.vertexCount(), 12.5);
  s_o.vertex_properties.erase("thickness_mm");
  mesh::writeMesh(dir / "outer_region.ply", s_o);
  mesh::writeMesh(dir / "outer_surface.ply", s_h);
  fs::remove(dir / "strip.ply");
  std::ofstream(dir / "cells.csv") << "cell,x_mm,y_mm,z_mm,area_mm2\n0,-25,0,100,1\n1,-15,0,100,1\n";
  std::ofstream(dir / "metrics.json") << R"({"format": 1, "kind": "outer-layer"})";
  const Scene s = loadScene(dir);
  const Field& cells = s.field("cells");
  EXPECT_EQ(cells.map, ColourMap::Categorical);
  ASSERT_EQ(cells.parts.size(), 2u);  // the cells and the sites
  EXPECT_EQ(s.layers[cells.parts[1].layer].mesh.vertexCount(), 2u);
  EXPECT_NEAR(s.field("rho").max, 0.7, 1e-6);
  EXPECT_NEAR(s.field("thickness").max, 5.0, 1e-6);
  EXPECT_NEAR(s.field("band-stress").max, 12.5, 1e-6);
  EXPECT_NEAR(s.field("outer-rho").min, 0.2, 1e-6);
  EXPECT_FALSE(s.pattern.has_value());  // no pattern re-run panel: that is paper 1's stage
}

// An inner-layer folder (castforge inner-layer): the linkage deployed on S and S_n with each opening's
// expansion ratio, and the flat sheet's linkage beside it.
TEST(Scene, an_inner_layer_folder_shows_both_deployed_states_by_expansion_ratio_and_the_flat_layout) {
  const fs::path dir = test::scratchDir("viewer_scene_inner");
  mesh::TriangleMesh swollen = mesh::readMesh(writeStrip(dir));
  fs::remove(dir / "strip.ply");
  swollen.vertex_properties.clear();
  std::vector<double> ratio(swollen.faceCount());
  for (std::size_t f = 0; f < ratio.size(); ++f) ratio[f] = 0.1 + 0.8 * double(f) / double(ratio.size() - 1);
  swollen.face_properties["expansion_ratio"] = ratio;
  mesh::TriangleMesh normal = swollen;
  for (double& r : normal.face_properties["expansion_ratio"]) r *= 0.5;
  mesh::TriangleMesh flat = swollen;
  flat.face_properties.clear();
  mesh::writeMesh(dir / "inner_swollen.ply", swollen);
  mesh::writeMesh(dir / "inner_normal.ply", normal);
  mesh::writeMesh(dir / "inner_flat.ply", flat);
  std::ofstream(dir / "metrics.json") << R"({"format": 1, "kind": "inner-layer"})";
  const Scene s = loadScene(dir);
  EXPECT_NEAR(s.field("inner-swollen").min, 0.1, 1e-6);
  EXPECT_NEAR(s.field("inner-swollen").max, 0.9, 1e-6);
  EXPECT_NEAR(s.field("inner-normal").max, 0.45, 1e-6);
  EXPECT_TRUE(s.field("inner-swollen").parts[0].per_face);
  const Field& sheet = s.field("inner-flat");
  // Laid beside the limb, not over it.
  const Layer& limb = s.layers[s.field("inner-swollen").parts[0].layer];
  const Layer& laid = s.layers[sheet.parts[0].layer];
  Eigen::Vector3d limb_centre = Eigen::Vector3d::Zero(), sheet_centre = Eigen::Vector3d::Zero();
  for (const auto& p : limb.mesh.positions) limb_centre += p / double(limb.mesh.vertexCount());
  for (const auto& p : laid.mesh.positions) sheet_centre += p / double(laid.mesh.vertexCount());
  double limb_reach = 0;
  for (const auto& p : limb.mesh.positions) limb_reach = std::max(limb_reach, (p - limb_centre).norm());
  EXPECT_GT((sheet_centre - limb_centre).norm(), limb_reach);
}

TEST(Scene, refuses_a_folder_without_castforge_outputs) {
  const fs::path dir = test::scratchDir("viewer_scene_empty");
  std::ofstream(dir / "metrics.json") << "{}";
  EXPECT_THROW(loadScene(dir), InputError);
  EXPECT_THROW(loadScene(dir / "missing.ply"), InputError);
}

TEST(Scene, a_pick_reads_the_interpolated_value_under_the_pixel) {
  const Scene s = loadScene(writeStrip(test::scratchDir("viewer_scene_pick")));
  const Field& t = s.field("thickness_mm");
  const Camera c = presetCamera(frameFor(s, t), ViewPreset::Front, 500, 700);
  for (const Eigen::Vector3d& p : {Eigen::Vector3d(-21.3, 0, 47.9), Eigen::Vector3d(0, 0, 100), Eigen::Vector3d(17.4, 0, 180.2)}) {
    const Eigen::Vector2d px = c.project(p);
    const Pick pick = pickPoint(s, t, c, px.x(), px.y(), 0);
    ASSERT_TRUE(pick.hit);
    EXPECT_NEAR((pick.point - p).norm(), 0, 1e-6);
    EXPECT_NEAR(pick.value, 4.0 + p.x() / 30.0, 1e-5);
  }
  EXPECT_FALSE(pickPoint(s, t, c, 2, 2, 0).hit);  // the corner shows the background
}

TEST(ScreenshotConformance, the_gpu_colours_are_the_colour_map_of_the_cpu_values) {
  // The shader (viewer/shaders/surface.frag) against colour_map.cpp at picked points, on lavapipe.
  const Scene s = loadScene(writeStrip(test::scratchDir("viewer_scene_render")));
  ViewOptions o;
  o.field = "thickness_mm";
  o.width = 500;
  o.height = 700;
  o.lighting = false;
  Screenshot shot;
  try {
    shot = renderScreenshot(s, o);
  } catch (const Error& e) {
    if (std::getenv("CASTFORGE_ALLOW_NO_VULKAN")) GTEST_SKIP() << e.what();
    throw;
  }
  ASSERT_EQ(shot.rgba.size(), std::size_t(500 * 700 * 4));
  auto pixel = [&](int x, int y) {
    const uint8_t* p = &shot.rgba[(std::size_t(y) * 500 + std::size_t(x)) * 4];
    return Rgb{p[0], p[1], p[2]};
  };
  int checked = 0;
  for (int y = 120; y < 600; y += 37)
    for (int x = 150; x < 350; x += 23) {
      const Pick pick = pickPoint(s, s.field(o.field), shot.camera, x + 0.5, y + 0.5, 0);
      if (!pick.hit) continue;
      const Rgb want = mapValue(ColourMap::Inferno, pick.value, shot.range_min, shot.range_max);
      const Rgb got = pixel(x, y);
      for (int ch = 0; ch < 3; ++ch) EXPECT_LE(std::abs(int(got[ch]) - int(want[ch])), 4) << "pixel " << x << "," << y;
      ++checked;
    }
  EXPECT_GT(checked, 40);
  // The legend bar: each row is the table entry of its fraction.
  const LegendLayout l = legendLayout(500, 700);
  for (int y = l.bar_y0; y < l.bar_y1; y += 11) {
    const Rgb want = mapColour(ColourMap::Inferno, legendFraction(l, y));
    const Rgb got = pixel((l.bar_x0 + l.bar_x1) / 2, y);
    for (int ch = 0; ch < 3; ++ch) EXPECT_LE(std::abs(int(got[ch]) - int(want[ch])), 1) << "legend row " << y;
  }
  // Per-face ids: the categorical palette.
  o.field = "cell";
  const Screenshot cells = renderScreenshot(s, o);
  // The middle of cell 3 (x in [0, 10] mm), away from the boundaries between cells.
  const Eigen::Vector2d centre = cells.camera.project(Eigen::Vector3d(5, 0, 100));
  const int cx = int(centre.x()), cy = int(centre.y());
  const Pick pick = pickPoint(s, s.field("cell"), cells.camera, cx + 0.5, cy + 0.5, 0);
  ASSERT_TRUE(pick.hit);
  EXPECT_EQ(pick.value, 3.0f);
  const uint8_t* p = &cells.rgba[(std::size_t(cy) * 500 + std::size_t(cx)) * 4];
  const Rgb want = categoricalColour(uint32_t(pick.value));
  for (int ch = 0; ch < 3; ++ch) EXPECT_LE(std::abs(int(p[ch]) - int(want[ch])), 2);
}

}  // namespace
}  // namespace castforge::viewer

#include "sample/body_part.h"

namespace castforge::viewer {
namespace {

TEST(Scene, the_limb_axis_stands_upright_even_on_the_short_wide_neck) {
  // The neck sample is 100 mm long and 120 mm across: its largest variance lies across the tube, so
  // the frame takes the engine's limb axis (through the end loops); the samples are built along z.
  for (const char* part : {"neck", "forearm"}) {
    const fs::path dir = test::scratchDir(std::string("viewer_scene_axis_") + part);
    mesh::writeMesh(dir / "part.ply", sample::generateSample(sample::parseBodyPart(part), {.target_triangles = 8000}));
    const Scene s = loadScene(dir / "part.ply");
    EXPECT_GT(s.frame.axis.dot(Eigen::Vector3d::UnitZ()), 0.99) << part;
    EXPECT_NEAR(s.frame.front.dot(s.frame.axis), 0, 1e-12) << part;
  }
}

}  // namespace
}  // namespace castforge::viewer
