// castforge outer-layer (and design --cast two-layer), run as a user would: the folder, its metrics and
// the refusals, each one line naming the field, exit code 2.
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

TEST(CliOuterLayer, wrist_sample_gives_two_closed_perforated_pieces_and_the_metrics_the_issue_names) {
  const fs::path out = scratchDir("cli_outer_wrist") / "out";
  const auto r = runCommand(exe() + " outer-layer --sample wrist --triangles 20000 --no-uniform -o " + out.string() + " 2>&1");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  for (const char* f : {"outer_a.stl", "outer_b.stl", "outer.3mf", "outer_surface.ply", "outer_region.ply", "cells.csv", "metrics.json"})
    EXPECT_TRUE(fs::exists(out / f)) << f;
  const auto m = nlohmann::json::parse(readFile(out / "metrics.json"));
  EXPECT_EQ(m["kind"], "outer-layer");
  const auto& o = m["outer"];
  for (const char* key : {"sites", "cells_with_holes", "cvt_iterations", "cvt_energy", "thickness_mm", "fea_runs",
                          "peak_von_mises_mpa", "volume_mm3", "weight_g", "timings_s"})
    EXPECT_TRUE(o.contains(key)) << key;
  EXPECT_TRUE(o["timings_s"].contains("outer_surface"));
  EXPECT_TRUE(o["timings_s"].contains("outer_thickness"));
  EXPECT_EQ(o["sites"], 150);
  EXPECT_GT(o["cells_with_holes"].get<int>(), 80);
  EXPECT_GE(o["thickness_mm"]["min"].get<double>(), 2.0);
  EXPECT_LE(o["thickness_mm"]["max"].get<double>(), 7.0);
  EXPECT_EQ(o["fea_runs"].get<std::size_t>(), o["history"].size());
  EXPECT_GE(o["min_border_distance_mm"].get<double>(), 3.0 - 1e-9);
  for (const char* piece : {"outer_a.stl", "outer_b.stl"}) {
    const mesh::MeshReport rep = mesh::inspectMesh(mesh::readMesh(out / piece), {.self_intersections = false});
    EXPECT_TRUE(rep.closed) << piece;
    EXPECT_TRUE(rep.manifold) << piece;
    EXPECT_EQ(rep.components, 1u) << piece;
  }
  EXPECT_GE(o["pieces"]["tie_hole_pairs"][0].get<int>(), 2);
  EXPECT_GE(o["pieces"]["tie_hole_pairs"][1].get<int>(), 2);
  // S_h carries rho, cell, thickness and stress per vertex.
  const mesh::TriangleMesh s_h = mesh::readMesh(out / "outer_surface.ply");
  for (const char* key : {"rho", "cell", "thickness_mm", "von_mises_mpa"})
    EXPECT_EQ(s_h.vertex_properties.count(key), 1u) << key;
  // cells.csv: a header and one row per site.
  const std::string csv = readFile(out / "cells.csv");
  EXPECT_EQ(std::count(csv.begin(), csv.end(), '\n'), 151);
}

TEST(CliOuterLayer, refuses_bad_options_naming_the_field) {
  const fs::path out = scratchDir("cli_outer_refusals") / "out";
  struct Case {
    std::string args, expected;
  } cases[] = {
      {"--sample forearm --sites 0", "outer.cvt.sites"},
      {"--sample forearm -r -1", "outer.hollowing.border_mm"},
      // Issue 30: refused before anything grows with them (1e9 sites held 11.5 GB and grew; r = 1e6
      // wrote a layer without holes).
      {"--sample forearm --sites 1000000000", "triangles hold at most"},
      {"--sample forearm -r 1e6", "outer.hollowing.border_mm = 1000000 leaves no hole"},
      {"--sample forearm --cvt newton", "--cvt"},
      {"--sample forearm --t-min 8", "t_min_mm"},
      {"--sample forearm --cells 300", "--cells"},
      {"--sample forearm --thermal synthetic", "for --mesh"},
  };
  for (const auto& c : cases) {
    const auto r = runCommand(exe() + " outer-layer " + c.args + " -o " + out.string() + " 2>&1");
    EXPECT_EQ(r.exit_code, 2) << c.args << ": " << r.output;
    EXPECT_NE(r.output.find(c.expected), std::string::npos) << c.args << ": " << r.output;
    EXPECT_FALSE(fs::exists(out)) << c.args;
  }
  const auto r = runCommand(exe() + " design --cast three-layer --sample forearm -o " + out.string() + " 2>&1");
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_NE(r.output.find("--cast three-layer"), std::string::npos) << r.output;
}
