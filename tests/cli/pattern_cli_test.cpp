// castforge pattern, run as a user would: on the thermal.ply that castforge sample --thermal and
// castforge thermal produce for a small forearm.
#include <gtest/gtest.h>
#include <unistd.h>

#include <Eigen/Geometry>
#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "mesh/mesh_io.h"
#include "support/test_support.h"

using castforge::test::runCommand;
using castforge::test::scratchDir;
namespace fs = std::filesystem;

namespace {
std::string exe() { return CASTFORGE_EXE; }

std::string slurp(const fs::path& p) { return castforge::test::readFile(p); }

double area(const castforge::mesh::TriangleMesh& m, std::size_t f) {
  const auto& t = m.triangles[f];
  return 0.5 * (m.positions[t[1]] - m.positions[t[0]]).cross(m.positions[t[2]] - m.positions[t[0]]).norm();
}

/// A 12k-triangle forearm with T, tau, C and rho per vertex (castforge thermal's output), made once
/// per test process (ctest runs the tests of this file in parallel processes).
const fs::path& thermalPly() {
  static const fs::path path = [] {
    auto d = scratchDir("cli_pattern_input_" + std::to_string(::getpid()));
    auto r = runCommand(exe() + " sample forearm --triangles 12000 -o " + (d / "arm.ply").string() + " --views 1 --thermal " +
                        (d / "cap").string());
    EXPECT_EQ(r.exit_code, 0) << r.output;
    r = runCommand(exe() + " thermal " + (d / "cap/forearm.ply").string() + " --body-part forearm --no-previews -o " +
                   (d / "thermal").string());
    EXPECT_EQ(r.exit_code, 0) << r.output;
    return d / "thermal/thermal.ply";
  }();
  return path;
}
}  // namespace

TEST(CliPattern, writes_the_pattern_its_band_surface_generators_baseline_and_metrics) {
  const auto out = scratchDir("cli_pattern_out");
  auto r = runCommand(exe() + " pattern " + thermalPly().string() + " --cells 120 --max-iterations 20 --out " + out.string() +
                      " --json 2>/dev/null");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const auto m = nlohmann::json::parse(r.output);
  EXPECT_EQ(nlohmann::json::parse(slurp(out / "metrics.json")), m);
  EXPECT_EQ(m["cells_start"], 120);
  const int cells = m["cells_end"];
  EXPECT_GT(cells, 0);
  EXPECT_LE(cells, 120);
  EXPECT_GE(int(m["iterations"]), 1);
  const double fraction = m["covered_fraction"];
  EXPECT_GT(fraction, 0.05);
  EXPECT_LT(fraction, 0.95);
  EXPECT_NEAR(double(m["E"]), double(m["E_P"]) + 75 * double(m["E_T"]), 1e-9 * std::abs(double(m["E"])));
  for (const char* stage : {"read", "membership", "reassignment", "centroid", "removal", "pattern", "band_surface", "baseline", "total"})
    EXPECT_TRUE(m["time_ms"].contains(stage)) << stage;
  EXPECT_TRUE(m["backend"] == "cpu" || m["backend"] == "gpu");
  EXPECT_EQ(m["options"]["r_mm"], 1.5);
  EXPECT_EQ(m["options"]["density"], "uniform");

  // The uniformly-sparse cast: lambda = 0, the same A(P) within 1 %.
  const auto& u = m["uniform_pattern"];
  ASSERT_TRUE(u.is_object()) << u;
  EXPECT_EQ(u["lambda"], 0);
  EXPECT_TRUE(bool(u["tolerance_met"])) << u["search"];
  EXPECT_NEAR(double(u["covered_area_mm2"]), double(m["covered_area_mm2"]), 0.01 * double(m["covered_area_mm2"]));
  EXPECT_EQ(double(u["E"]), double(u["E_P"]));
  EXPECT_FALSE(u["search"].empty());
  EXPECT_EQ(u["search"].back()["cells"].is_number(), true);

  // pattern.ply: the surface with cells, band and the distance to the cell boundary.
  const auto pattern = castforge::mesh::readMesh(out / "pattern.ply");
  for (const char* name : {"C", "rho", "boundary_distance", "uniform_boundary_distance", "T", "tau"})
    EXPECT_TRUE(pattern.vertex_properties.count(name)) << name;
  for (const char* name : {"cell", "band", "uniform_cell", "uniform_band"}) ASSERT_TRUE(pattern.face_properties.count(name)) << name;
  for (double rho : pattern.vertex_properties.at("rho")) ASSERT_EQ(rho, 1.0);  // --density uniform
  std::vector<int> used(cells, 0);
  double total = 0, covered = 0;
  for (std::size_t f = 0; f < pattern.faceCount(); ++f) {
    const double c = pattern.face_properties.at("cell")[f], b = pattern.face_properties.at("band")[f];
    ASSERT_TRUE(c >= 0 && c < cells && c == std::floor(c)) << c;
    ASSERT_TRUE(b == 0 || b == 1) << b;
    used[int(c)] = 1;
    total += area(pattern, f);
    covered += b * area(pattern, f);
  }
  EXPECT_EQ(std::count(used.begin(), used.end(), 0), 0) << "cell ids are 0..cells_end-1, each used";
  EXPECT_NEAR(covered / total, fraction, 1e-4);

  // band.ply / band.obj: the cut band surface.
  const auto band = castforge::mesh::readMesh(out / "band.ply");
  ASSERT_TRUE(band.vertex_properties.count("distance"));
  ASSERT_TRUE(band.vertex_properties.count("C"));
  ASSERT_TRUE(band.face_properties.count("cell"));
  for (double d : band.vertex_properties.at("distance")) ASSERT_LE(d, 1.5 + 1e-5);
  double band_area = 0;
  for (std::size_t f = 0; f < band.faceCount(); ++f) band_area += area(band, f);
  EXPECT_NEAR(band_area, double(m["band_surface"]["area_mm2"]), 1e-4 * band_area);
  EXPECT_EQ(castforge::mesh::readMesh(out / "band.obj").faceCount(), band.faceCount());
  EXPECT_TRUE(fs::exists(out / "uniform_band.ply"));

  // generators.csv: one row per cell, ids in order, the triangles and areas add up.
  std::ifstream csv(out / "generators.csv");
  std::string line;
  std::getline(csv, line);
  EXPECT_EQ(line, "cell,x_mm,y_mm,z_mm,face,triangles,area_mm2,covered_area_mm2");
  int rows = 0;
  std::size_t triangles = 0;
  double cell_area = 0;
  while (std::getline(csv, line)) {
    std::stringstream s(line);
    std::string item;
    std::vector<double> v;
    while (std::getline(s, item, ',')) v.push_back(std::stod(item));
    ASSERT_EQ(v.size(), 8u) << line;
    EXPECT_EQ(v[0], rows);
    triangles += std::size_t(v[5]);
    cell_area += v[6];
    ++rows;
  }
  EXPECT_EQ(rows, cells);
  EXPECT_EQ(triangles, pattern.faceCount());
  EXPECT_NEAR(cell_area, total, 1e-3 * total);
  for (const auto& p : m["outputs"]) EXPECT_TRUE(fs::exists(p.get<std::string>())) << p;
}

TEST(CliPattern, thermal_density_another_C_name_and_no_baseline) {
  auto dir = scratchDir("cli_pattern_named_" + std::to_string(::getpid()));
  auto mesh = castforge::mesh::readMesh(thermalPly());
  mesh.vertex_properties["sensitivity"] = mesh.vertex_properties.at("C");
  mesh.vertex_properties.erase("C");
  castforge::mesh::writeMesh(dir / "renamed.ply", mesh);
  auto r = runCommand(exe() + " pattern " + (dir / "renamed.ply").string() + " --C-name sensitivity --density thermal --cells 80 " +
                      "--lambda 15 --max-iterations 10 --no-baseline --out " + (dir / "out").string() + " --json 2>/dev/null");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const auto m = nlohmann::json::parse(r.output);
  EXPECT_TRUE(m["uniform_pattern"].is_null());
  EXPECT_EQ(m["options"]["density"], "thermal");
  EXPECT_EQ(m["options"]["C_name"], "sensitivity");
  EXPECT_NEAR(double(m["E"]), double(m["E_P"]) + 15 * double(m["E_T"]), 1e-9 * std::abs(double(m["E"])));
  EXPECT_FALSE(fs::exists(dir / "out/uniform_band.ply"));
  const auto pattern = castforge::mesh::readMesh(dir / "out/pattern.ply");
  EXPECT_FALSE(pattern.face_properties.count("uniform_cell"));
  ASSERT_TRUE(pattern.vertex_properties.count("C"));
  const auto& C = pattern.vertex_properties.at("C");
  const auto& rho = pattern.vertex_properties.at("rho");
  for (std::size_t v = 0; v < mesh.vertexCount(); ++v) {
    ASSERT_NEAR(C[v], mesh.vertex_properties.at("sensitivity")[v], 1e-5);
    ASSERT_NEAR(rho[v], mesh.vertex_properties.at("rho")[v], 1e-6);  // the thermal density, not 1
  }
}

TEST(CliPattern, bad_inputs_are_one_line_errors_and_leave_no_output) {
  const std::string ply = thermalPly().string();
  const auto dir = thermalPly().parent_path().parent_path();
  struct Case {
    std::string args, expect;
  } cases[] = {
      {(dir / "arm.ply").string(), "'C'"},  // the bare sample has no sensitivity
      {ply + " --C-name sens", "'sens'"},
      {ply + " --r 0", "--r 0"},
      {ply + " --r -1.5", "--r -1.5"},
      {ply + " --lambda -1", "--lambda -1"},
      {ply + " --cells 0", "--cells 0"},
      {ply + " --cells 100000", "initial_cells = 100000 must be at most"},
      {ply + " --max-iterations 0", "--max-iterations 0"},
      {ply + " --density rho", "--density rho"},
      {ply + " --cells many", "--cells"},
  };
  for (const auto& c : cases) {
    auto out = scratchDir("cli_pattern_error_" + std::to_string(::getpid()));
    fs::remove_all(out);
    auto r = runCommand(exe() + " pattern " + c.args + " --out " + out.string());
    EXPECT_EQ(r.exit_code, 2) << c.args << "\n" << r.output;
    EXPECT_EQ(std::count(r.output.begin(), r.output.end(), '\n'), 1) << c.args << "\n" << r.output;
    EXPECT_NE(r.output.find(c.expect), std::string::npos) << c.args << "\n" << r.output;
    EXPECT_FALSE(fs::exists(out)) << c.args;
  }
  // --density thermal on a mesh with C but no rho.
  auto no_rho = scratchDir("cli_pattern_no_rho_" + std::to_string(::getpid()));
  auto mesh = castforge::mesh::readMesh(thermalPly());
  mesh.vertex_properties.erase("rho");
  castforge::mesh::writeMesh(no_rho / "no_rho.ply", mesh);
  auto r = runCommand(exe() + " pattern " + (no_rho / "no_rho.ply").string() + " --density thermal --out " + (no_rho / "out").string());
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_NE(r.output.find("'rho'"), std::string::npos) << r.output;
  EXPECT_FALSE(fs::exists(no_rho / "out"));
  // An output path that is a file.
  std::ofstream(no_rho / "occupied") << "not a folder";
  r = runCommand(exe() + " pattern " + thermalPly().string() + " --cells 50 --out " + (no_rho / "occupied").string());
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_NE(r.output.find("occupied"), std::string::npos) << r.output;
}

// Must show (determinism): the same inputs and --seed give byte-identical outputs; another seed does not.
TEST(CliPattern, the_same_seed_gives_identical_outputs) {
  const auto a = scratchDir("cli_pattern_seed_a"), b = scratchDir("cli_pattern_seed_b"), c = scratchDir("cli_pattern_seed_c");
  const std::string args = " pattern " + thermalPly().string() + " --cells 120 --max-iterations 20 --no-baseline --out ";
  for (const auto& [dir, seed] : {std::pair{a, 4}, std::pair{b, 4}, std::pair{c, 5}}) {
    const auto r = runCommand(exe() + args + dir.string() + " --seed " + std::to_string(seed) + " 2>&1");
    ASSERT_EQ(r.exit_code, 0) << r.output;
  }
  for (const char* file : {"pattern.ply", "band.ply", "band.obj", "generators.csv"}) {
    EXPECT_EQ(slurp(a / file), slurp(b / file)) << file;
    EXPECT_NE(slurp(a / file), slurp(c / file)) << file;
  }
}
