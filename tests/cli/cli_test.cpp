// Runs the real castforge binary: exit codes, one-line errors, --json figures, no partial outputs.
#include <gtest/gtest.h>

#include <fstream>
#include <nlohmann/json.hpp>

#include "mesh/mesh_io.h"
#include "support/test_support.h"

using castforge::test::runCommand;
using castforge::test::scratchDir;

namespace {
std::string exe() { return CASTFORGE_EXE; }

nlohmann::json runJson(const std::string& args) {
  auto r = runCommand(exe() + " " + args + " 2>/dev/null");
  EXPECT_EQ(r.exit_code, 0) << r.output;
  return nlohmann::json::parse(r.output);
}

std::size_t lineCount(const std::string& s) {
  std::size_t n = 0;
  for (char c : s) n += c == '\n';
  return n;
}
}  // namespace

TEST(Cli, devices_lists_the_vulkan_device_and_the_auto_backend) {
  auto j = runJson("devices --json");
  ASSERT_FALSE(j["devices"].empty()) << "no Vulkan device (install mesa-vulkan-drivers)";
  EXPECT_TRUE(j["devices"][0].contains("max_storage_buffer_range_bytes"));
  EXPECT_TRUE(j["devices"][0].contains("subgroup_size"));
  ASSERT_FALSE(j["selected"].is_null());
  std::string type = j["devices"][int(j["selected"])]["type"];
  EXPECT_EQ(j["backend"], type == "cpu" ? "cpu" : "gpu");
}

TEST(Cli, sample_then_info_reports_an_open_tube) {
  auto dir = scratchDir("cli_sample");
  auto out = (dir / "arm.ply").string();
  auto s = runJson("sample forearm -o " + out + " --triangles 20000 --json");
  EXPECT_NEAR(double(s["triangles"]), 20000, 600);
  auto j = runJson("info " + out + " --json");
  EXPECT_EQ(j["triangles"], s["triangles"]);
  EXPECT_EQ(j["boundary_loops"], 2);
  EXPECT_EQ(j["components"], 1);
  EXPECT_EQ(j["closed"], false);
  EXPECT_EQ(j["manifold"], true);
  EXPECT_EQ(j["genus"], 0);
  EXPECT_EQ(j["self_intersecting_pairs"], 0);
  EXPECT_NEAR(double(j["bbox_size_mm"][2]), 250.0, 20.0);
  EXPECT_NEAR(double(j["area_mm2"]), double(s["area_mm2"]), 1e-6 * double(s["area_mm2"]));
}

TEST(Cli, trim_cuts_between_two_planes) {
  auto dir = scratchDir("cli_trim");
  auto arm = (dir / "arm.ply").string(), cut = (dir / "cut.ply").string();
  runJson("sample forearm -o " + arm + " --triangles 20000 --json");
  auto j = runJson("trim " + arm + " --plane 0,0,50,0,0,1 --plane 0,0,150,0,0,-1 -o " + cut + " --json");
  EXPECT_EQ(j["boundary_loops"], 2);
  EXPECT_NEAR(double(j["bbox_min_mm"][2]), 50.0, 1e-4);
  EXPECT_NEAR(double(j["bbox_max_mm"][2]), 150.0, 1e-4);
  auto m = castforge::mesh::readMesh(cut);
  EXPECT_GT(m.faceCount(), 5000u);
}

TEST(Cli, bad_input_is_one_line_and_exit_code_2_and_writes_nothing) {
  auto dir = scratchDir("cli_errors");
  {
    std::ofstream f(dir / "empty.stl");
  }
  {
    std::ofstream f(dir / "garbage.stl", std::ios::binary);
    for (int i = 0; i < 300; ++i) f.put(char(i * 37));
  }
  struct Case {
    std::string args, expect;
  } cases[] = {
      {"info " + (dir / "missing.stl").string(), "missing.stl"},
      {"info " + (dir / "empty.stl").string(), "empty.stl"},
      {"info " + (dir / "garbage.stl").string(), "garbage.stl"},
      {"sample elbow -o " + (dir / "x.ply").string(), "elbow"},
      {"sample forearm --triangles 10 -o " + (dir / "x.ply").string(), "10"},
      {"info " + (dir / "x.ply").string() + " --units furlong", "furlong"},
      {"trim " + (dir / "missing.stl").string() + " -o " + (dir / "y.ply").string() + " --plane 1,2,3", "missing.stl"},
      {"frobnicate", "frobnicate"},
  };
  for (const auto& c : cases) {
    auto r = runCommand(exe() + " " + c.args);
    EXPECT_EQ(r.exit_code, 2) << c.args << "\n" << r.output;
    EXPECT_EQ(lineCount(r.output), 1u) << c.args << "\n" << r.output;
    EXPECT_NE(r.output.find(c.expect), std::string::npos) << c.args << "\n" << r.output;
  }
  EXPECT_FALSE(std::filesystem::exists(dir / "x.ply"));
  EXPECT_FALSE(std::filesystem::exists(dir / "y.ply"));
}

TEST(Cli, trim_that_does_not_leave_a_tube_fails_cleanly) {
  auto dir = scratchDir("cli_trim_bad");
  auto arm = (dir / "arm.ply").string(), cut = (dir / "cut.ply").string();
  runJson("sample forearm -o " + arm + " --triangles 5000 --json");
  // A plane beyond the elbow end keeps nothing: no tube is left.
  auto r = runCommand(exe() + " trim " + arm + " --plane 0,0,400,0,0,1 -o " + cut);
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_FALSE(std::filesystem::exists(cut));
}

TEST(Cli, help_names_units) {
  auto r = runCommand(exe() + " trim --help");
  EXPECT_EQ(r.exit_code, 0);
  EXPECT_NE(r.output.find("mm"), std::string::npos);
}

TEST(Cli, backend_option_forces_a_backend_and_rejects_unknown_names) {
  auto j = runJson("--backend gpu devices --json");
  EXPECT_EQ(j["backend"], "gpu");
  j = runJson("--backend cpu devices --json");
  EXPECT_EQ(j["backend"], "cpu");
  auto r = runCommand(exe() + " --backend fast devices");
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_NE(r.output.find("fast"), std::string::npos) << r.output;
}

TEST(Cli, info_repair_fixes_the_real_skin_scans_orientation) {
  CASTFORGE_SKIP_WITHOUT_SHARED_DATA();
  auto path = CASTFORGE_SHARED_MESH("lower-leg-openlimb-mean-skin.stl");
  auto j = runJson("info " + path.string() + " --repair --json");
  EXPECT_EQ(j["triangles"], 19161);
  EXPECT_EQ(j["inconsistent_edges"], 26);
  EXPECT_EQ(j["after_repair"]["inconsistent_edges"], 0);
  EXPECT_EQ(j["after_repair"]["boundary_loops"], 1);
  EXPECT_EQ(j["after_repair"]["manifold"], true);
}

TEST(Cli, trims_the_real_ampscan_to_a_tube) {
  CASTFORGE_SKIP_WITHOUT_SHARED_DATA();
  auto path = CASTFORGE_SHARED_MESH("lower-leg-ampscan.stl");
  auto dir = scratchDir("cli_trim_ampscan");
  auto info = runJson("info " + path.string() + " --json --no-self-intersections");
  double z0 = info["bbox_min_mm"][2], z1 = info["bbox_max_mm"][2];
  double a = z0 + 0.2 * (z1 - z0), b = z0 + 0.8 * (z1 - z0);
  auto out = (dir / "region.ply").string();
  auto j = runJson("trim " + path.string() + " --plane 0,0," + std::to_string(a) + ",0,0,1 --plane 0,0," + std::to_string(b) +
                   ",0,0,-1 -o " + out + " --json");
  EXPECT_EQ(j["boundary_loops"], 2);
  EXPECT_EQ(j["components"], 1);
  EXPECT_NEAR(double(j["bbox_size_mm"][2]), b - a, 1e-3);
}
