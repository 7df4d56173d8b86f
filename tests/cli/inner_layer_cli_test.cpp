// castforge inner-layer and design --cast two-layer, run as a user would: the folder, its metrics,
// the cutting files read back by independent readers, and the refusals (one line naming the field,
// exit code 2).
#include <gtest/gtest.h>

#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>

#include "mesh/mesh_io.h"
#include "mesh/mesh_repair.h"
#include "support/test_support.h"

using castforge::test::readFile;
using castforge::test::runCommand;
using castforge::test::scratchDir;
namespace fs = std::filesystem;
using namespace castforge;

namespace {
std::string exe() { return CASTFORGE_EXE; }
}  // namespace

TEST(CliInnerLayer, forearm_with_the_predicted_normal_shape_writes_a_sheet_in_tension_and_files_a_cutter_reads) {
  const fs::path out = scratchDir("cli_inner_forearm") / "out";
  const auto r = runCommand(exe() + " inner-layer --sample forearm --triangles 20000 --predict-normal --backend cpu -o " + out.string() + " 2>&1");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  for (const char* f : {"inner_layout.svg", "inner_layout.dxf", "inner_sheet.stl", "inner_swollen.ply", "inner_normal.ply", "inner_flat.ply",
                        "inner_normal_surface.ply", "metrics.json"})
    EXPECT_TRUE(fs::exists(out / f)) << f;
  const auto m = nlohmann::json::parse(readFile(out / "metrics.json"));
  EXPECT_EQ(m["kind"], "inner-layer");
  EXPECT_EQ(m["normal"]["source"], "predicted");
  const auto& in = m["inner"];
  for (const char* key : {"linkages", "openings", "expansion_ratio_swollen", "expansion_ratio_normal", "edge_length_error_max",
                          "layout_overlaps", "distance_to_swollen_mm", "distance_to_normal_mm", "timings_s"})
    EXPECT_TRUE(in.contains(key)) << key;
  EXPECT_TRUE(in["timings_s"].contains("inner"));
  EXPECT_GT(in["expansion_ratio_swollen"]["min"].get<double>(), 0);
  EXPECT_LT(in["expansion_ratio_swollen"]["max"].get<double>(), 1);
  EXPECT_GT(in["expansion_ratio_normal"]["min"].get<double>(), 0);
  EXPECT_LT(in["expansion_ratio_normal"]["max"].get<double>(), 1);
  EXPECT_LT(in["edge_length_error_max"].get<double>(), 1e-3);
  EXPECT_EQ(in["layout_overlaps"], 0);
  EXPECT_LT(in["distance_to_swollen_mm"]["mean"].get<double>(), 0.5);
  EXPECT_LT(in["distance_to_normal_mm"]["mean"].get<double>(), 0.5);
  EXPECT_EQ(in["sheet"]["parts"], 1);

  // The cutting files in independent readers: the same outlines, each within 0.01 mm of its length.
  // Debian's python3, where castforge.sh's python3-ezdxf goes (a pyenv python3 on PATH would not see it).
  const std::string python = fs::exists("/usr/bin/python3") ? "/usr/bin/python3" : "python3";
  const auto read = runCommand(python + " " + std::string(CASTFORGE_SOURCE_DIR) + "/tests/cli/read_layout.py " + (out / "inner_layout.svg").string() +
                               " " + (out / "inner_layout.dxf").string() + " 2>&1");
  ASSERT_EQ(read.exit_code, 0) << "the readers need python3-ezdxf (castforge.sh installs it): " << read.output;
  const auto files = nlohmann::json::parse(read.output);
  const auto& lengths = in["sheet"]["outline_lengths_mm"];
  ASSERT_EQ(files["svg"].size(), lengths.size());
  ASSERT_EQ(files["dxf"].size(), lengths.size());
  EXPECT_EQ(files["dxf_version"], "AC1009");  // R12
  double worst = 0;
  for (std::size_t i = 0; i < lengths.size(); ++i) {
    worst = std::max(worst, std::abs(files["svg"][i].get<double>() - lengths[i].get<double>()));
    worst = std::max(worst, std::abs(files["dxf"][i].get<double>() - lengths[i].get<double>()));
  }
  std::printf("  %zu outlines; SVG and DXF lengths within %.2e mm of castforge's\n", lengths.size(), worst);
  EXPECT_LT(worst, 0.01);
  EXPECT_NEAR(files["svg_viewbox"][2].get<double>(), in["sheet"]["size_mm"][0].get<double>(), 1e-3);

  const mesh::MeshReport sheet = mesh::inspectMesh(mesh::readMesh(out / "inner_sheet.stl"), {.self_intersections = false});
  EXPECT_TRUE(sheet.closed);
  EXPECT_TRUE(sheet.manifold);
  EXPECT_EQ(sheet.components, 1u);
  const mesh::TriangleMesh swollen = mesh::readMesh(out / "inner_swollen.ply");
  EXPECT_TRUE(swollen.face_properties.count("expansion_ratio"));
}

TEST(CliInnerLayer, refusals_name_the_field_and_exit_2) {
  const fs::path out = scratchDir("cli_inner_refusals") / "out";
  const std::string base = exe() + " inner-layer --sample forearm --triangles 5000 -o " + out.string();
  auto r = runCommand(base + " 2>&1");
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_NE(r.output.find("--normal SCAN"), std::string::npos) << r.output;
  r = runCommand(base + " --predict-normal --normal x.stl 2>&1");
  EXPECT_EQ(r.exit_code, 2) << r.output;
  r = runCommand(base + " --predict-normal --edge-mm 1 2>&1");
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_NE(r.output.find("inner.edge_mm = 1"), std::string::npos) << r.output;
  r = runCommand(base + " --predict-normal --swelling 0.9 2>&1");
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_NE(r.output.find("peak_fraction"), std::string::npos) << r.output;
  EXPECT_FALSE(fs::exists(out));
}

TEST(CliInnerLayer, design_two_layer_writes_both_layers_into_one_folder) {
  const fs::path out = scratchDir("cli_two_layer") / "out";
  const auto r = runCommand(exe() + " design --cast two-layer --sample forearm --triangles 20000 --predict-normal --no-uniform --backend cpu -o " +
                            out.string() + " 2>&1");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  for (const char* f : {"outer_a.stl", "outer_b.stl", "outer.3mf", "inner_layout.svg", "inner_layout.dxf", "inner_sheet.stl",
                        "inner_swollen.ply", "inner_normal.ply", "metrics.json"})
    EXPECT_TRUE(fs::exists(out / f)) << f;
  const auto m = nlohmann::json::parse(readFile(out / "metrics.json"));
  EXPECT_EQ(m["kind"], "two-layer");
  EXPECT_TRUE(m.contains("outer"));
  EXPECT_TRUE(m.contains("inner"));
  EXPECT_EQ(m["inner"]["seam"]["angle_deg"].get<double>(), m["outer"]["pieces"]["split_angle_deg"].get<double>());
  EXPECT_TRUE(m["inner"]["in_tension"].get<bool>());
}
