// castforge fea, run as a user would: the 3-point preset on the forearm shell, a JSON cantilever
// against beam theory, and the refusals (unsupported parts, open surfaces, bad load cases).
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <fstream>
#include <string>
#include <nlohmann/json.hpp>

#include "mesh/mesh_io.h"
#include "support/test_support.h"

using castforge::test::runCommand;
using castforge::test::scratchDir;
namespace fs = std::filesystem;

namespace {
std::string exe() { return CASTFORGE_EXE; }

/// The command with its stderr (warnings) discarded, so that stdout is the --json document alone
/// (runCommand adds 2>&1 after the command).
std::string quiet(const std::string& command) { return "(" + command + " 2>/dev/null)"; }

/// Appends the box [lo, hi] (closed, outward) to an OBJ text.
void objBox(std::ostream& os, int& base, const std::array<double, 3>& lo, const std::array<double, 3>& hi) {
  for (int c = 0; c < 8; ++c) {
    const int i = c & 1, j = (c >> 1) & 1, k = (c >> 2) & 1;
    os << "v " << (i ? hi[0] : lo[0]) << " " << (j ? hi[1] : lo[1]) << " " << (k ? hi[2] : lo[2]) << "\n";
  }
  // Corner c = i + 2 j + 4 k; two triangles per side, counter-clockwise seen from outside.
  const int faces[12][3] = {{0, 2, 3}, {0, 3, 1}, {4, 5, 7}, {4, 7, 6}, {0, 1, 5}, {0, 5, 4},
                            {2, 6, 7}, {2, 7, 3}, {0, 4, 6}, {0, 6, 2}, {1, 3, 7}, {1, 7, 5}};
  for (const auto& f : faces) os << "f " << base + f[0] + 1 << " " << base + f[1] + 1 << " " << base + f[2] + 1 << "\n";
  base += 8;
}

/// A 100 x 10 x 10 mm beam along x (voxel centres at 1..100, 1..10, 1..10 at 1 mm), optionally with a
/// separate 30 x 5 x 5 block beside it.
fs::path beamObj(const fs::path& dir, bool with_loose_block) {
  const fs::path path = dir / (with_loose_block ? "two.obj" : "beam.obj");
  std::ofstream os(path);
  int base = 0;
  objBox(os, base, {0.2, 0.3, 0.1}, {100.2, 10.3, 10.1});
  if (with_loose_block) objBox(os, base, {0.2, 20.3, 0.1}, {30.2, 25.3, 5.1});
  return path;
}

/// Cantilever: the x = 0 end fixed, 10 N down (-z) on the x = 100 end.
fs::path cantileverJson(const fs::path& dir) {
  const fs::path path = dir / "cantilever.json";
  std::ofstream(path) << R"({"regions": [
    {"name": "wall", "shape": "box", "min_mm": [-1, -1, -1], "max_mm": [0.5, 12, 12], "support": "fixed"},
    {"name": "tip", "shape": "box", "min_mm": [100.4, -1, -1], "max_mm": [101, 12, 12], "load_n": [0, 0, -10]}
  ]})";
  return path;
}

/// A closed straight tube along z (outer radius r_out, inner r_in; r_in = 0: a solid rod), `length`
/// long from z = 0, with `segments` facets around: an OBJ, outward oriented.
fs::path tubeObj(const fs::path& dir, const std::string& name, double r_out, double r_in, double length,
                 int segments = 96) {
  const fs::path path = dir / name;
  std::ofstream os(path);
  os.precision(12);
  const double pi = std::acos(-1.0);
  const bool hollow = r_in > 0;
  // Vertices: outer ring at z = 0 and z = length, then inner rings (hollow) or the two cap centres.
  for (double r : {r_out, r_in}) {
    if (r <= 0) break;
    for (double z : {0.0, length})
      for (int i = 0; i < segments; ++i)
        os << "v " << r * std::cos(2 * pi * i / segments) << " " << r * std::sin(2 * pi * i / segments) << " " << z << "\n";
  }
  const int n = segments;
  auto outer = [&](int end, int i) { return 1 + end * n + (i % n); };
  auto inner = [&](int end, int i) { return 1 + 2 * n + end * n + (i % n); };
  if (!hollow) os << "v 0 0 0\nv 0 0 " << length << "\n";
  for (int i = 0; i < n; ++i) {
    // Outer wall, counter-clockwise seen from outside.
    os << "f " << outer(0, i) << " " << outer(0, i + 1) << " " << outer(1, i + 1) << "\n";
    os << "f " << outer(0, i) << " " << outer(1, i + 1) << " " << outer(1, i) << "\n";
    if (hollow) {
      os << "f " << inner(0, i) << " " << inner(1, i + 1) << " " << inner(0, i + 1) << "\n";
      os << "f " << inner(0, i) << " " << inner(1, i) << " " << inner(1, i + 1) << "\n";
      // End rings: z = 0 faces -z, z = length faces +z.
      os << "f " << outer(0, i) << " " << inner(0, i + 1) << " " << outer(0, i + 1) << "\n";
      os << "f " << outer(0, i) << " " << inner(0, i) << " " << inner(0, i + 1) << "\n";
      os << "f " << outer(1, i) << " " << outer(1, i + 1) << " " << inner(1, i + 1) << "\n";
      os << "f " << outer(1, i) << " " << inner(1, i + 1) << " " << inner(1, i) << "\n";
    } else {
      os << "f " << 2 * n + 1 << " " << outer(0, i + 1) << " " << outer(0, i) << "\n";
      os << "f " << 2 * n + 2 << " " << outer(1, i) << " " << outer(1, i + 1) << "\n";
    }
  }
  return path;
}

/// Deflection under the load of a simply supported beam of span L with a central load F, bending
/// plus shear (Timoshenko): F L^3 / (48 E I) + F L / (4 kappa G A), for a circular tube (r_in = 0:
/// a rod), kappa after Cowper (1966).
double simplySupportedDeflection(double F, double L, double r_out, double r_in, double E, double nu) {
  const double pi = std::acos(-1.0), m = r_in / r_out, m2 = m * m;
  const double I = pi * (std::pow(r_out, 4) - std::pow(r_in, 4)) / 4, A = pi * (r_out * r_out - r_in * r_in);
  const double G = E / (2 * (1 + nu));
  const double kappa = 6 * (1 + nu) * (1 + m2) * (1 + m2) / ((7 + 6 * nu) * (1 + m2) * (1 + m2) + (20 + 12 * nu) * m2);
  return F * L * L * L / (48 * E * I) + F * L / (4 * kappa * G * A);
}
}  // namespace

TEST(CliFea, three_point_bending_of_the_forearm_shell_writes_vdb_ply_and_metrics) {
  const auto dir = scratchDir("cli_fea_forearm_" + std::to_string(::getpid()));
  auto r = runCommand(exe() + " sample forearm --triangles 20000 -o " + (dir / "arm.ply").string());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const auto out = dir / "out";
  r = runCommand(quiet(exe() + " fea " + (dir / "arm.ply").string() + " --shell 3 --voxel 2 --three-point --json -o " +
                       out.string()));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const auto m = nlohmann::json::parse(r.output);
  EXPECT_EQ(nlohmann::json::parse(castforge::test::readFile(out / "metrics.json")), m);
  EXPECT_EQ(m["input"]["mode"], "shell");
  EXPECT_EQ(m["material"]["name"], "PLA");
  EXPECT_TRUE(m["solver"]["converged"].get<bool>());
  EXPECT_LE(m["solver"]["final_relative_residual"].get<double>(), 1e-6);
  EXPECT_EQ(m["solver"]["residual_history"].size(), m["solver"]["iterations"].get<std::size_t>() + 1);
  EXPECT_EQ(m["solver"]["dofs"].get<std::size_t>(), m["solver"]["level_dofs"][0].get<std::size_t>());
  EXPECT_GE(m["solver"]["levels"].get<int>(), 2);
  EXPECT_GT(m["solver"]["time_ms"]["per_vcycle"].get<double>(), 0);
  // The preset as documented: limb axis z, 200 N towards -y on the +y side, supports 15 % from the ends.
  const auto& tp = m["load_case"]["three_point_bending"];
  EXPECT_NEAR(tp["axis"][2].get<double>(), 1.0, 1e-3);
  EXPECT_EQ(tp["side"], "+y");
  ASSERT_EQ(m["load_case"]["regions"].size(), 3u);
  EXPECT_DOUBLE_EQ(m["load_case"]["regions"][2]["force_n"][1].get<double>(), -200);
  EXPECT_GT(m["load_case"]["regions"][2]["centroid_mm"][1].get<double>(), 0);  // on the +y side
  EXPECT_LT(m["load_case"]["regions"][0]["centroid_mm"][1].get<double>(), 0);  // supports underneath
  const auto& vm = m["results"]["von_mises_mpa"];
  EXPECT_GT(vm["p50"].get<double>(), 0);
  EXPECT_LE(vm["p99"].get<double>(), vm["p99_9"].get<double>());
  EXPECT_LE(vm["p99_9"].get<double>(), vm["max"].get<double>());
  EXPECT_LE(vm["max_outside_contact_zone"].get<double>(), vm["max"].get<double>());
  EXPECT_GT(m["results"]["peak_displacement_mm"].get<double>(), 0.05);
  EXPECT_LT(m["results"]["peak_displacement_mm"].get<double>(), 2.0);
  EXPECT_GT(m["results"]["compliance_nmm"].get<double>(), 0);
  EXPECT_TRUE(m["unsupported_components"].empty());
  // surface.ply: the input surface with the sampled fields; stress.vdb exists.
  const auto surface = castforge::mesh::readMesh(out / "surface.ply");
  const auto arm = castforge::mesh::readMesh(dir / "arm.ply");
  EXPECT_EQ(surface.vertexCount(), arm.vertexCount());
  for (const char* name :
       {"von_mises_mpa", "displacement_mm", "displacement_x_mm", "displacement_y_mm", "displacement_z_mm"})
    ASSERT_TRUE(surface.vertex_properties.count(name)) << name;
  double surface_max = 0;
  for (double s : surface.vertex_properties.at("von_mises_mpa")) surface_max = std::max(surface_max, s);
  EXPECT_NEAR(surface_max, m["results"]["surface"]["max_von_mises_mpa"].get<double>(), 1e-4 * surface_max);
  EXPECT_LE(surface_max, vm["max"].get<double>() * (1 + 1e-6));
  EXPECT_GT(fs::file_size(out / "stress.vdb"), 1000u);
  EXPECT_EQ(castforge::test::readFile(out / "stress.vdb").substr(0, 4),
            std::string("\x20\x42\x44\x56", 4));  // VDB magic
}

// The preset itself, as a user runs it: the deflection under the load (compliance / F: the mean of
// the displacement over the uniformly loaded patch) against a simply supported beam over the
// preset's own span. Rollers, not a clamp: the old pinned patch deflected the rod less than half.
//
// Turned about the limb axis by direction_deg (45: off the grid axes), the rig's supports hold both
// components across the limb on their lines; turning about a line still moves it only along the limb,
// so the beam is still simply supported.
void expectPresetMatchesBeamTheory(const std::string& name, double r_out, double r_in, double direction_deg = 0) {
  const auto dir = scratchDir("cli_fea_preset_" + name + "_" + std::to_string(::getpid()));
  const auto mesh = tubeObj(dir, name + ".obj", r_out, r_in, 250);
  const auto r = runCommand(quiet(exe() + " fea " + mesh.string() + " --three-point --direction-deg " +
                                  std::to_string(direction_deg) + " --voxel 1 --tolerance 1e-8 --json -o " +
                                  (dir / "out").string()));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const auto m = nlohmann::json::parse(r.output);
  const auto& tp = m["load_case"]["three_point_bending"];
  const double F = tp["load_n"].get<double>(), L = tp["span_mm"].get<double>();
  EXPECT_NEAR(L, 0.7 * 250, 1.5);  // 15 % of the length from each end
  const double E = m["material"]["youngs_modulus_mpa"].get<double>(), nu = m["material"]["poisson_ratio"].get<double>();
  const double theory = simplySupportedDeflection(F, L, r_out, r_in, E, nu);
  const double fe = m["results"]["compliance_nmm"].get<double>() / F;
  std::printf("%s r = %g/%g mm, rig at %g deg, span %.1f mm, %g N: beam theory %.5f mm, FE %.5f mm (%+.2f %%)\n",
              name.c_str(), r_out, r_in, direction_deg, L, F, theory, fe, 100 * (fe / theory - 1));
  EXPECT_NEAR(fe / theory, 1.0, 0.05);
  if (direction_deg == 45) {
    // The load along -(0.707, 0.707)... rotated from +y about +z by 45 degrees: (-0.707, 0.707, 0).
    EXPECT_FALSE(tp["grid_aligned"].get<bool>());
    EXPECT_NEAR(tp["direction"][0].get<double>(), -std::sqrt(0.5), 1e-9);
    EXPECT_NEAR(tp["direction"][1].get<double>(), std::sqrt(0.5), 1e-9);
    EXPECT_NEAR(m["load_case"]["regions"][2]["force_n"][0].get<double>(), F * std::sqrt(0.5), 1e-9);
    EXPECT_EQ(tp["pins"][0]["held"], "z");
    EXPECT_EQ(m["load_case"]["regions"][0]["kind"], "held xy");
    EXPECT_EQ(m["load_case"]["regions"][1]["kind"], "held xy");
    return;
  }
  // The extra constraints are single nodes on the supports' lowest line, holding what rollers leave free.
  EXPECT_EQ(tp["pins"][0]["held"], "xz");
  EXPECT_EQ(tp["pins"][1]["held"], "x");
  EXPECT_EQ(m["load_case"]["regions"][0]["kind"], "roller y");
  EXPECT_EQ(m["load_case"]["regions"][1]["kind"], "roller y");
}

TEST(CliFea, three_point_preset_on_a_solid_rod_deflects_as_a_simply_supported_beam) {
  expectPresetMatchesBeamTheory("rod", 15, 0);
}

TEST(CliFea, three_point_preset_on_a_thick_tube_deflects_as_a_simply_supported_beam) {
  expectPresetMatchesBeamTheory("tube", 20, 13);
}

TEST(CliFea, three_point_preset_turned_off_the_grid_axes_still_deflects_as_a_simply_supported_beam) {
  expectPresetMatchesBeamTheory("rod45", 15, 0, 45);
  expectPresetMatchesBeamTheory("tube45", 20, 13, 45);
}

TEST(CliFea, json_cantilever_deflects_as_a_timoshenko_beam) {
  const auto dir = scratchDir("cli_fea_cantilever");
  const auto out = dir / "out";
  auto r = runCommand(quiet(exe() + " fea " + beamObj(dir, false).string() + " --load-case " +
                            cantileverJson(dir).string() + " -o " + out.string() + " --json"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const auto m = nlohmann::json::parse(r.output);
  EXPECT_EQ(m["voxels"]["count"], 100 * 10 * 10);
  EXPECT_EQ(m["input"]["mode"], "solid");
  // Tip deflection F L^3 / (3 E I) + F L / (kappa G A): L = 100, b = h = 10 mm, E = 3500 MPa, nu = 0.36.
  const double E = 3500, nu = 0.36, F = 10, L = 100, I = 10.0 * 1000 / 12, A = 100, G = E / (2 * (1 + nu)),
               kappa = 5.0 / 6;
  const double expected = F * L * L * L / (3 * E * I) + F * L / (kappa * G * A);
  EXPECT_NEAR(m["results"]["peak_displacement_mm"].get<double>() / expected, 1.0, 0.05);
  // The loads of the file: the end faces of the tip (100 voxel faces), the exact 10 N.
  EXPECT_EQ(m["load_case"]["regions"][1]["faces"], 100);
  EXPECT_DOUBLE_EQ(m["load_case"]["regions"][1]["force_n"][2].get<double>(), -10);
}

TEST(CliFea, backend_gpu_solves_on_vulkan_as_the_native_backend_does) {
  const auto dir = scratchDir("cli_fea_backend");
  nlohmann::json m[2];
  const char* backends[2] = {"cpu", "gpu"};
  for (int k = 0; k < 2; ++k) {
    auto r = runCommand(quiet(exe() + " fea " + beamObj(dir, false).string() + " --load-case " +
                              cantileverJson(dir).string() + " -o " + (dir / backends[k]).string() +
                              " --tolerance 1e-8 --json --backend " + backends[k]));
    if (k == 1 && r.exit_code != 0 && r.output.find("no Vulkan device") != std::string::npos) {
      const char* allow = std::getenv("CASTFORGE_ALLOW_NO_VULKAN");
      if (allow && std::string(allow) == "1") GTEST_SKIP() << "no Vulkan device";
    }
    ASSERT_EQ(r.exit_code, 0) << r.output;
    m[k] = nlohmann::json::parse(r.output);
  }
  EXPECT_EQ(m[0]["backend"], "native");
  EXPECT_EQ(m[1]["backend"], "vulkan");
  EXPECT_EQ(m[1]["solver"]["backend"], "vulkan");
  const double native = m[0]["results"]["peak_displacement_mm"].get<double>();
  const double vulkan = m[1]["results"]["peak_displacement_mm"].get<double>();
  EXPECT_NEAR(vulkan / native, 1.0, 1e-5);
  EXPECT_LE(m[1]["solver"]["final_relative_residual"].get<double>(), 1e-8);
  EXPECT_LE(std::abs(m[1]["solver"]["iterations"].get<int>() - m[0]["solver"]["iterations"].get<int>()), 2);
  auto r = runCommand(exe() + " fea " + beamObj(dir, false).string() + " --three-point --backend tpu -o " +
                      (dir / "bad").string());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.output.find("--backend: unknown backend 'tpu'"), std::string::npos) << r.output;
}

TEST(CliFea, refuses_parts_no_support_holds_and_names_them) {
  const auto dir = scratchDir("cli_fea_unsupported");
  const auto out = dir / "out";
  const std::string command = exe() + " fea " + beamObj(dir, true).string() + " --load-case " +
                              cantileverJson(dir).string() + " -o " + out.string();
  auto r = runCommand(command);
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_NE(r.output.find("1 of 2 connected parts of the solid is not held by the supports"), std::string::npos)
      << r.output;
  EXPECT_NE(r.output.find("750 voxels (750 mm^3) from (0.5, 20.5, 0.5) to (30.5, 25.5, 5.5) mm, no support"),
            std::string::npos)
      << r.output;
  EXPECT_FALSE(fs::exists(out / "metrics.json"));
  r = runCommand(quiet(command + " --drop-unsupported --json"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const auto m = nlohmann::json::parse(r.output);
  ASSERT_EQ(m["unsupported_components"].size(), 1u);
  EXPECT_EQ(m["unsupported_components"][0]["voxels"], 750);
  EXPECT_TRUE(m["unsupported_components"][0]["dropped"].get<bool>());
  EXPECT_EQ(m["voxels"]["count"], 10000);  // the beam alone
}

TEST(CliFea, input_errors_exit_2_and_name_the_problem) {
  const auto dir = scratchDir("cli_fea_errors");
  const auto beam = beamObj(dir, false).string();
  auto r = runCommand(exe() + " fea " + beam + " -o " + (dir / "out").string());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.output.find("give --load-case FILE.json or --three-point"), std::string::npos) << r.output;
  std::ofstream(dir / "bad.json")
      << R"({"regions": [{"shape": "sphere", "center_mm": [0, 0, 0], "radius_mm": -1, "support": "fixed"}]})";
  r = runCommand(exe() + " fea " + beam + " --load-case " + (dir / "bad.json").string() + " -o " +
                 (dir / "out").string());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.output.find("bad.json: regions[0].radius_mm = -1 must be a positive number"), std::string::npos) << r.output;
  r = runCommand(exe() + " fea " + beam + " --three-point --voxel 0 -o " + (dir / "out").string());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.output.find("--voxel 0"), std::string::npos) << r.output;
  r = runCommand(exe() + " fea " + beam + " --three-point --side +x -o " + (dir / "out").string());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.output.find("the load must act across the limb axis"), std::string::npos) << r.output;
  r = runCommand(exe() + " fea " + beam + " --three-point --material steel -o " + (dir / "out").string());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.output.find("--material = steel must be one of pla, pp, petg, pa12"), std::string::npos) << r.output;
  // An open surface needs --shell.
  r = runCommand(exe() + " sample forearm --triangles 2000 -o " + (dir / "arm.ply").string());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  r = runCommand(exe() + " fea " + (dir / "arm.ply").string() + " --three-point -o " + (dir / "out").string());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.output.find("not closed"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("give --shell MM"), std::string::npos) << r.output;
  EXPECT_FALSE(fs::exists(dir / "out"));
}
