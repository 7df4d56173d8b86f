// castforge design, run as a user would: the whole pipeline on a small forearm sample, and the job
// file's refusals (each before any work, naming the field).
#include <gtest/gtest.h>

#include <Eigen/Core>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <nlohmann/json.hpp>

#include "mesh/limb_axis.h"
#include "mesh/mesh_io.h"
#include "mesh/mesh_repair.h"
#include "mesh/three_mf.h"
#include "support/hand_scan.h"
#include "support/test_support.h"

using castforge::test::readFile;
using castforge::test::runCommand;
using castforge::test::scratchDir;
namespace fs = std::filesystem;
using namespace castforge;

namespace {
std::string exe() { return CASTFORGE_EXE; }

void expectClosedManifold(const mesh::TriangleMesh& m, const std::string& what) {
  mesh::InspectOptions options;
  options.self_intersections = false;  // checked by the split itself; the costly test is not repeated here
  const auto report = mesh::inspectMesh(m, options);
  EXPECT_TRUE(report.closed) << what << " is not closed";
  EXPECT_TRUE(report.manifold) << what << " is not manifold";
}

/// A design folder's cast leaves an opening of the region open (nothing of either half within 8 mm of
/// its centre) and rims it (its band P, pattern.ply, has a boundary loop of the opening's length,
/// within 15 %, centred within `centre_tolerance_mm` of it).
void expectOpenAndRimmed(const fs::path& out, const Eigen::Vector3d& centre, double length_mm, double centre_tolerance_mm,
                         const std::string& what) {
  const mesh::TriangleMesh a = mesh::readMesh(out / "half_a.stl"), b = mesh::readMesh(out / "half_b.stl");
  expectClosedManifold(a, what + " half_a");
  expectClosedManifold(b, what + " half_b");
  for (const auto* half : {&a, &b})
    for (const auto& p : half->positions) ASSERT_GT((p - centre).norm(), 8) << "the cast covers the " << what;
  const mesh::TriangleMesh pattern = mesh::readMesh(out / "pattern.ply");
  bool rimmed = false;
  for (const auto& loop : mesh::inspectMesh(pattern, {.self_intersections = false}).boundary_loops) {
    if (std::abs(loop.length - length_mm) > 0.15 * length_mm) continue;
    Eigen::Vector3d c = Eigen::Vector3d::Zero();
    for (const uint32_t v : loop.vertices) c += pattern.positions[v] / double(loop.vertexCount());
    rimmed = rimmed || (c - centre).norm() < centre_tolerance_mm;
  }
  EXPECT_TRUE(rimmed) << "no boundary of the band runs along the " << what;
}
/// The centre (vertex mean) and length of the shortest boundary loop of `region` (a thumb opening).
Eigen::Vector3d shortestLoopCentre(const mesh::TriangleMesh& region, double& length_mm) {
  const mesh::MeshReport report = mesh::inspectMesh(region, {.self_intersections = false});
  const mesh::BoundaryLoop* shortest = &report.boundary_loops.at(0);
  for (const auto& loop : report.boundary_loops)
    if (loop.length < shortest->length) shortest = &loop;
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  for (const uint32_t v : shortest->vertices) centre += region.positions[v] / double(shortest->vertexCount());
  length_mm = shortest->length;
  return centre;
}
}  // namespace

TEST(CliDesign, forearm_sample_gives_two_closed_halves_a_3mf_and_better_than_both_baselines) {
  const fs::path dir = scratchDir("cli_design_forearm");
  const fs::path out = dir / "out";
  // A coarser sample and pattern than the demo (same physical size), 2 mm FEA voxels, and a stress
  // criterion the 4 mm cast exceeds (peak 8.30 MPa outside the contact zones on the roller preset), so
  // that the thickness loop has to work (2 runs: 7.82 MPa at t up to 4.5 mm). Peaks at 2 mm voxels are
  // single voxels: well below the 4 mm peak, thickening can also create a new one (at 6.5 MPa the loop
  // ran into t_max on one voxel at 7.25).
  const auto r = runCommand(exe() + " design --sample forearm --triangles 24000 --cells 200 --fea-voxel 2 --sigma-bar 8 -o " +
                            out.string());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("optimized"), std::string::npos) << r.output;

  const nlohmann::json m = nlohmann::json::parse(readFile(out / "metrics.json"));
  for (const char* key : {"coverage", "E_T", "weight_g", "volume_mm3", "peak_von_mises_mpa", "stiffness_n_per_mm"})
    EXPECT_TRUE(m["optimized"].contains(key)) << key;
  for (const char* key : {"coverage", "E_T"}) EXPECT_TRUE(m["uniform_pattern"].contains(key)) << key;
  for (const char* key : {"weight_g", "volume_mm3", "peak_von_mises_mpa", "stiffness_n_per_mm"})
    EXPECT_TRUE(m["uniform_thickness"].contains(key)) << key;
  for (const char* key : {"thermal", "pattern", "uniform_pattern", "structural", "uniform_thickness", "split", "total"})
    EXPECT_TRUE(m["timings_s"].contains(key)) << key;

  // The pattern: lower E_T than the uniformly-sparse one at matched coverage (within 1 %).
  EXPECT_NEAR(m["uniform_pattern"]["coverage"].get<double>(), m["optimized"]["coverage"].get<double>(),
              0.01 * m["optimized"]["coverage"].get<double>());
  EXPECT_LT(m["optimized"]["E_T"].get<double>(), m["uniform_pattern"]["E_T"].get<double>());
  // The thickness: the loop ran at least twice and ended with R empty; at equal weight the uniform
  // cast has the higher peak stress.
  EXPECT_GE(m["structural"]["iterations"].get<int>(), 2);
  EXPECT_TRUE(m["structural"]["risky_set_empty"].get<bool>()) << m["structural"]["stop_reason"];
  EXPECT_LE(m["optimized"]["peak_von_mises_mpa"].get<double>(), 8.0);
  EXPECT_NEAR(m["uniform_thickness"]["weight_g"].get<double>(), m["optimized"]["weight_g"].get<double>(),
              0.005 * m["optimized"]["weight_g"].get<double>());
  EXPECT_LT(m["optimized"]["peak_von_mises_mpa"].get<double>(), m["uniform_thickness"]["peak_von_mises_mpa"].get<double>());
  EXPECT_GT(m["optimized"]["thickness_mm"]["max"].get<double>(), m["optimized"]["thickness_mm"]["min"].get<double>());

  // Two closed manifold halves, in STL and in one 3MF with two objects.
  const mesh::TriangleMesh a = mesh::readMesh(out / "half_a.stl"), b = mesh::readMesh(out / "half_b.stl");
  expectClosedManifold(a, "half_a.stl");
  expectClosedManifold(b, "half_b.stl");
  const auto objects = mesh::read3mf(out / "cast.3mf");
  ASSERT_EQ(objects.size(), 2u);
  EXPECT_EQ(objects[0].name, "half_a");
  EXPECT_EQ(objects[1].name, "half_b");
  EXPECT_EQ(objects[0].mesh.faceCount(), a.faceCount());
  EXPECT_GT(m["halves"]["pins"].get<int>(), 0);
  // The pattern PLY carries the fields the viewer shows.
  const mesh::TriangleMesh p = mesh::readMesh(out / "pattern.ply");
  for (const char* key : {"T", "tau", "C", "thickness_mm", "von_mises_mpa"}) EXPECT_TRUE(p.vertex_properties.count(key)) << key;
  EXPECT_TRUE(p.face_properties.count("cell"));
  EXPECT_TRUE(fs::exists(out / "stress.vdb"));
  EXPECT_TRUE(fs::exists(out / "solid.ply"));

  // The skin under the cast (issue 29): theta on the scan for both casts, the figures and the
  // histograms; the optimized cast keeps the sensitive half cooler than the uniform one.
  const mesh::TriangleMesh s = mesh::readMesh(out / "surface.ply");
  for (const char* key : {"theta", "theta_uniform", "sensation", "sensation_uniform", "covered_fraction", "covered_fraction_uniform"})
    EXPECT_TRUE(s.vertex_properties.count(key)) << key;
  const auto& theta = s.vertex_properties.at("theta");
  const auto& T = s.vertex_properties.at("T");
  const auto& tau = s.vertex_properties.at("tau");
  for (std::size_t i = 0; i < theta.size(); i += 101) {
    ASSERT_GE(theta[i], tau[i] - 1e-6);
    ASSERT_LE(theta[i], std::max(T[i], tau[i]) + 1e-6);
  }
  const auto& c = m["comfort"];
  EXPECT_EQ(c["conduction_length_mm"], 5.0);
  for (const char* cast : {"optimized", "uniform"})
    for (const char* part : {"sensitive", "all"})
      for (const char* key : {"mean", "p95", "above_1c_fraction"}) EXPECT_TRUE(c[cast][part].contains(key)) << cast << part << key;
  EXPECT_LT(c["optimized"]["sensitive"]["p95"].get<double>(), c["uniform"]["sensitive"]["p95"].get<double>());
  EXPECT_GT(c["optimized"]["sensitive"]["mean"].get<double>(), c["optimized"]["all"]["mean"].get<double>() - 1e-9)
      << "the sensitive skin is the skin that warms most";
  const std::string png = readFile(out / "comfort_histogram.png");
  EXPECT_EQ(png.substr(1, 3), "PNG");
}

TEST(CliDesign, bad_job_fields_are_rejected_before_any_work_naming_the_field) {
  const fs::path dir = scratchDir("cli_design_bad_jobs");
  struct Case {
    const char* job;
    const char* expect;
  };
  const Case cases[] = {
      {R"({"input": {"sample": "forearm"}, "pattern": {"cels": 10}})", "pattern.cels"},
      {R"({"input": {"sample": "forearm"}, "pattern": {"lambda": "high"}})", "pattern.lambda = \"high\" must be a number"},
      {R"({"input": {"sample": "forearm"}, "pattern": {"lambda": -1}})", "pattern.lambda"},
      {R"({"input": {"sample": "forearm"}, "thickness": {"t_min_mm": 7, "t_max_mm": 6}})", "thickness.t_min_mm"},
      {R"({"input": {"sample": "forearm"}, "pattern": {"r_mm": 6}})", "pattern.r_mm"},
      {R"({"input": {"sample": "elbow"}})", "elbow"},
      {R"({"input": {"mesh": "x.stl"}})", "input.body_part"},
      {R"({"input": {"sample": "forearm"}, "solid": {"voxel_size_mm": 1}})", "solid.voxel_size_mm"},
      {R"([1, 2])", "the document = [1,2] must be a JSON object"},
  };
  int k = 0;
  for (const Case& c : cases) {
    const fs::path job = dir / ("job" + std::to_string(k) + ".json");
    const fs::path out = dir / ("out" + std::to_string(k++));
    std::ofstream(job) << c.job;
    const auto r = runCommand(exe() + " design " + job.string() + " -o " + out.string());
    EXPECT_EQ(r.exit_code, 2) << c.job << "\n" << r.output;
    EXPECT_NE(r.output.find(c.expect), std::string::npos) << c.job << "\n" << r.output;
    EXPECT_FALSE(fs::exists(out)) << c.job;  // nothing written
  }
  // A flag overrides the job file (here: makes it valid up to the output folder check).
  const auto r = runCommand(exe() + " design --sample forearm --t-min 5 --t-max 4 -o " + (dir / "o").string());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.output.find("thickness.t_min_mm"), std::string::npos) << r.output;
}

TEST(CliDesign, a_real_lower_leg_scan_with_a_synthetic_capture_gives_a_cast) {
  CASTFORGE_SKIP_WITHOUT_SHARED_DATA();
  const fs::path scan = CASTFORGE_SHARED_MESH("lower-leg-ampscan.stl");  // scan noise, closed at one end
  const fs::path out = scratchDir("cli_design_ampscan") / "out";
  const auto r = runCommand(exe() + " design --mesh " + scan.string() +
                            " --body-part lower-leg --thermal synthetic --cells 300 --fea-voxel 2 -o " + out.string());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("region auto"), std::string::npos) << r.output;  // says what it cut
  // Invented temperatures are said so: on stderr, in the table and in metrics.json.
  EXPECT_NE(r.output.find("warning: thermal: the temperatures are synthetic"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("temperatures        synthetic (--thermal synthetic): not measured on this patient"),
            std::string::npos)
      << r.output;
  const nlohmann::json m = nlohmann::json::parse(readFile(out / "metrics.json"));
  EXPECT_EQ(m["input"]["thermal"], "synthetic");
  bool said = false;
  for (const auto& w : m["warnings"]) said = said || w.get<std::string>().find("temperatures are synthetic") != std::string::npos;
  EXPECT_TRUE(said) << m["warnings"].dump();
  EXPECT_EQ(m["input"]["body_part"], "lower-leg");
  EXPECT_GT(m["input"]["triangles"].get<int>(), 10000);  // the auto region keeps most of the 15k-triangle scan
  EXPECT_GT(m["optimized"]["weight_g"].get<double>(), 0);
  const auto objects = mesh::read3mf(out / "cast.3mf");
  ASSERT_EQ(objects.size(), 2u);
  expectClosedManifold(objects[0].mesh, "half_a of the scan");
  expectClosedManifold(objects[1].mesh, "half_b of the scan");
}

// The neck sample is shorter (100 mm) than wide (120 mm): the direction of largest variance lies
// across it, and a split or a load case along that direction gave halves without pins or slots. The
// one limb axis (mesh::limbAxis, through the end loops) runs along the neck.
TEST(CliDesign, the_neck_sample_gives_two_closed_halves_with_pins_and_slots_on_each_half) {
  const fs::path out = scratchDir("cli_design_neck") / "out";
  const auto r = runCommand(exe() + " design --sample neck --triangles 30000 --cells 250 --fea-voxel 2 -o " + out.string());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const nlohmann::json m = nlohmann::json::parse(readFile(out / "metrics.json"));
  EXPECT_GE(m["halves"]["pins"].get<int>(), 4) << m["halves"].dump();
  EXPECT_GE(m["halves"]["slots_a"].get<int>(), 2) << m["halves"].dump();
  EXPECT_GE(m["halves"]["slots_b"].get<int>(), 2) << m["halves"].dump();
  // The cut plane contains the neck's axis (+z): its normal is across it.
  EXPECT_NEAR(m["halves"]["plane_normal"][2].get<double>(), 0.0, 1e-6);
  expectClosedManifold(mesh::readMesh(out / "half_a.stl"), "neck half_a.stl");
  expectClosedManifold(mesh::readMesh(out / "half_b.stl"), "neck half_b.stl");
}

TEST(CliDesign, a_scan_in_metres_is_read_in_metres_by_units_auto_and_an_ambiguous_one_is_refused) {
  const fs::path dir = scratchDir("cli_design_units");
  auto r = runCommand(exe() + " sample forearm --triangles 6000 -o " + (dir / "arm.obj").string());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  // the same forearm in metres, and in a unit that could be cm (250 mm) or inches (635 mm)
  castforge::test::writeScaledObj(dir / "arm.obj", dir / "arm_m.obj", 1.0 / 1000);
  castforge::test::writeScaledObj(dir / "arm.obj", dir / "arm_x.obj", 1.0 / 10);

  const std::string scan = " design --mesh " + (dir / "arm_m.obj").string() + " --body-part forearm --thermal synthetic";
  // --units auto (the default) reads it as the forearm it is: the region is cut, and a cell count too
  // large for it is then refused (before any thermal or pattern work), naming the region's triangles.
  for (const char* units : {"", " --units auto", " --units m"}) {
    r = runCommand(exe() + scan + units + " --cells 100000 -o " + (dir / "o2").string() + " 2>&1");
    EXPECT_EQ(r.exit_code, 2) << r.output;
    EXPECT_NE(r.output.find("pattern.cells = 100000 must be at most"), std::string::npos) << units << ": " << r.output;
  }
  // Read as millimetres it is no limb, and the advice names a flag design has.
  r = runCommand(exe() + scan + " --units mm -o " + (dir / "o1").string() + " 2>&1");
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_NE(r.output.find("--units m"), std::string::npos) << r.output;
  r = runCommand(exe() + " design --mesh " + (dir / "arm_x.obj").string() + " --body-part forearm --thermal synthetic -o " +
                 (dir / "o4").string() + " 2>&1");
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_NE(r.output.find("a limb in cm (250 mm) or in (635 mm); say which with input.units"), std::string::npos) << r.output;
  r = runCommand(exe() + " design --sample forearm --units m -o " + (dir / "o3").string() + " 2>&1");
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_NE(r.output.find("are for --mesh"), std::string::npos) << r.output;
}

// What a scanner leaves, repaired and designed: a loose part beside the limb, a 3-triangle hole and a
// stray triangle hanging on one vertex (mesh::prepareScan, docs/scan-preparation.md).
TEST(CliDesign, a_scan_with_a_loose_part_a_hole_and_a_non_manifold_vertex_is_repaired_and_designed) {
  const fs::path dir = scratchDir("cli_design_damaged");
  auto r = runCommand(exe() + " sample forearm --triangles 40000 -o " + (dir / "arm.obj").string());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  mesh::TriangleMesh scan = mesh::readMesh(dir / "arm.obj");
  const mesh::MeshReport intact = mesh::inspectMesh(scan, {.self_intersections = false});
  // The hole: three faces around the face nearest the middle of the arm.
  Eigen::Vector3d middle = 0.5 * (intact.bbox_min + intact.bbox_max);
  middle.x() = intact.bbox_max.x();
  std::size_t nearest = 0;
  double best = 1e300;
  for (std::size_t f = 0; f < scan.faceCount(); ++f) {
    const double d = (scan.positions[scan.triangles[f][0]] - middle).squaredNorm();
    if (d < best) best = d, nearest = f;
  }
  // That face and its neighbours across its edges (v0, v1) and (v1, v2): a fan of three around v1.
  const auto& t = scan.triangles[nearest];
  std::vector<char> keep(scan.faceCount(), 1);
  keep[nearest] = 0;
  const auto shares = [&](std::size_t f, uint32_t a, uint32_t b) {
    const auto& g = scan.triangles[f];
    const auto has = [&](uint32_t v) { return g[0] == v || g[1] == v || g[2] == v; };
    return has(a) && has(b);
  };
  for (std::size_t f = 0; f < scan.faceCount(); ++f)
    if (f != nearest && (shares(f, t[0], t[1]) || shares(f, t[1], t[2]))) keep[f] = 0;
  ASSERT_EQ(std::count(keep.begin(), keep.end(), 0), 3);
  mesh::keepFaces(scan, keep);
  // A loose 20 mm block beside the arm, and a stray triangle on one vertex of the arm.
  const uint32_t base = uint32_t(scan.positions.size());
  const Eigen::Vector3d b = intact.bbox_max + Eigen::Vector3d(30, 0, -100);
  for (int c = 0; c < 8; ++c) scan.positions.push_back(b + 20 * Eigen::Vector3d(c & 1, (c >> 1) & 1, (c >> 2) & 1));
  const int box[12][3] = {{0, 2, 3}, {0, 3, 1}, {4, 5, 7}, {4, 7, 6}, {0, 1, 5}, {0, 5, 4},
                          {2, 6, 7}, {2, 7, 3}, {0, 4, 6}, {0, 6, 2}, {1, 3, 7}, {1, 7, 5}};
  for (const auto& t : box) scan.triangles.push_back({base + t[0], base + t[1], base + t[2]});
  const uint32_t shared = scan.triangles[scan.faceCount() / 3][0];
  const uint32_t s0 = uint32_t(scan.positions.size());
  scan.positions.push_back(scan.positions[shared] + Eigen::Vector3d(8, 0, 4));
  scan.positions.push_back(scan.positions[shared] + Eigen::Vector3d(8, 0, -4));
  scan.triangles.push_back({shared, s0, s0 + 1});
  mesh::writeMesh(dir / "damaged.obj", scan);
  const mesh::MeshReport damaged = mesh::inspectMesh(scan, {.self_intersections = false});
  ASSERT_FALSE(damaged.manifold);
  ASSERT_EQ(damaged.boundary_loops.size(), intact.boundary_loops.size() + 2);  // the hole and the stray triangle

  const fs::path out = dir / "out";
  r = runCommand(exe() + " design --mesh " + (dir / "damaged.obj").string() +
                 " --body-part forearm --thermal synthetic --cells 120 --fea-voxel 2 --sigma-bar 40 -o " + out.string() + " 2>&1");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("scan: kept the skin, the largest part"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("scan: filled 1 hole of the scan"), std::string::npos) << r.output;
  const nlohmann::json m = nlohmann::json::parse(readFile(out / "metrics.json"));
  EXPECT_EQ(m["input"]["units"], "mm");
  EXPECT_GE(m["input"]["scan_preparation"].size(), 2u) << m["input"].dump();
  expectClosedManifold(mesh::readMesh(out / "half_a.stl"), "half_a of the repaired scan");
  expectClosedManifold(mesh::readMesh(out / "half_b.stl"), "half_b of the repaired scan");
}

TEST(CliDesign, the_openlimb_skin_gets_a_uniform_baseline_of_the_same_covered_area) {
  // Its optimized pattern covers more than any uniform CVT at r = 1.5 mm reaches: the baseline widens
  // its band (pattern::uniformBaselineAnyWidth) rather than leaving the comparison out.
  CASTFORGE_SKIP_WITHOUT_SHARED_DATA();
  const fs::path scan = CASTFORGE_SHARED_MESH("lower-leg-openlimb-mean-skin.stl");
  const fs::path out = scratchDir("cli_design_openlimb") / "out";
  const auto r = runCommand(exe() + " design --mesh " + scan.string() +
                            " --body-part lower-leg --thermal synthetic --fea-voxel 2 --sigma-bar 40 -o " + out.string() + " 2>&1");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const nlohmann::json m = nlohmann::json::parse(readFile(out / "metrics.json"));
  ASSERT_FALSE(m["uniform_pattern"].is_null()) << m["warnings"].dump();
  EXPECT_TRUE(m["uniform_pattern"]["tolerance_met"].get<bool>());
  EXPECT_NEAR(m["uniform_pattern"]["coverage"].get<double>(), m["optimized"]["coverage"].get<double>(),
              0.01 * m["optimized"]["coverage"].get<double>());
  EXPECT_GE(m["uniform_pattern"]["band_width_mm"].get<double>(), 1.5);
  // The paper's claim on a real scan: less covered sensitivity than the uniform pattern of equal area.
  EXPECT_LT(m["optimized"]["E_T"].get<double>(), m["uniform_pattern"]["E_T"].get<double>());
}

// design --load-case: castforge fea's load-case JSON in the scan's coordinates, analysed instead of
// the preset (a cantilever here: the elbow end held, the wrist end pushed down).
TEST(CliDesign, a_load_case_file_replaces_the_preset_in_the_thickness_loop) {
  const fs::path dir = scratchDir("cli_design_load_case");
  auto r = runCommand(exe() + " sample forearm --triangles 12000 -o " + (dir / "arm.obj").string());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const mesh::MeshReport arm = mesh::inspectMesh(mesh::readMesh(dir / "arm.obj"), {.self_intersections = false});
  const Eigen::Vector3d lo = arm.bbox_min - Eigen::Vector3d::Constant(10), hi = arm.bbox_max + Eigen::Vector3d::Constant(10);
  const double z0 = arm.bbox_min.z(), z1 = arm.bbox_max.z();
  nlohmann::json load_case = {
      {"regions",
       {{{"name", "elbow"}, {"shape", "box"}, {"min_mm", {lo.x(), lo.y(), lo.z()}}, {"max_mm", {hi.x(), hi.y(), z0 + 15}},
         {"support", "fixed"}},
        {{"name", "wrist"}, {"shape", "box"}, {"min_mm", {lo.x(), lo.y(), z1 - 15}}, {"max_mm", {hi.x(), hi.y(), hi.z()}},
         {"load_n", {0, -60, 0}}}}}};
  std::ofstream(dir / "cantilever.json") << load_case.dump(2);
  const std::string design = exe() + " design --mesh " + (dir / "arm.obj").string() +
                             " --region none --body-part forearm --thermal synthetic --cells 120 --fea-voxel 2 --sigma-bar 40";
  const fs::path out = dir / "out";
  r = runCommand(design + " --load-case " + (dir / "cantilever.json").string() + " -o " + out.string() + " 2>&1");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const nlohmann::json m = nlohmann::json::parse(readFile(out / "metrics.json"));
  EXPECT_EQ(m["options"]["load_case"], (dir / "cantilever.json").string());
  const double peak = m["optimized"]["peak_von_mises_mpa"].get<double>(), stiffness = m["optimized"]["stiffness_n_per_mm"].get<double>();
  EXPECT_GT(peak, 0);
  // A cantilever of the whole arm is far softer than the same arm on two supports 70 % of its length apart.
  r = runCommand(design + " -o " + (dir / "preset").string() + " 2>&1");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const nlohmann::json p = nlohmann::json::parse(readFile(dir / "preset" / "metrics.json"));
  EXPECT_LT(stiffness, 0.5 * p["optimized"]["stiffness_n_per_mm"].get<double>());
  // Refusals, before any work: a vertex region, and preset flags beside the file.
  std::ofstream(dir / "vertices.json") << R"({"regions": [{"shape": "vertices", "vertices": [1, 2], "support": "fixed"}]})";
  r = runCommand(design + " --load-case " + (dir / "vertices.json").string() + " -o " + (dir / "v").string() + " 2>&1");
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_NE(r.output.find("vertex regions need the surface the file numbers"), std::string::npos) << r.output;
  for (const char* preset_flag : {" --load-n 300", " --load-directions 4"}) {
    r = runCommand(design + " --load-case " + (dir / "cantilever.json").string() + preset_flag + " -o " + (dir / "w").string() +
                   " 2>&1");
    EXPECT_EQ(r.exit_code, 2) << r.output;
    EXPECT_NE(r.output.find("--load-n, --side and --load-directions set the 3-point preset, which --load-case replaces"),
              std::string::npos)
        << r.output;
  }
}

TEST(CliDesign, a_forearm_scan_with_a_window_gets_a_cast_that_keeps_it_open_with_a_rim) {
  // A round window (24 mm across, 75 mm around: larger than the scan holes prepareScan fills) on the
  // front of a forearm at 65 % of its length: the region has two end loops and one opening.
  const fs::path dir = scratchDir("cli_design_window");
  auto r = runCommand(exe() + " sample forearm --triangles 40000 -o " + (dir / "arm.obj").string());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  mesh::TriangleMesh scan = mesh::readMesh(dir / "arm.obj");
  const mesh::LimbAxis axis = mesh::limbAxis(scan);
  const double s_window = axis.min_projection + 0.65 * (axis.max_projection - axis.min_projection);
  Eigen::Vector3d centre = axis.point;
  for (const auto& p : scan.positions)
    if (std::abs(axis.direction.dot(p - axis.point) - s_window) < 3 && p.y() > centre.y()) centre = p;
  std::vector<char> keep(scan.faceCount(), 1);
  for (std::size_t f = 0; f < scan.faceCount(); ++f) {
    const auto& t = scan.triangles[f];
    const Eigen::Vector3d c = (scan.positions[t[0]] + scan.positions[t[1]] + scan.positions[t[2]]) / 3;
    if ((c - centre).norm() < 12) keep[f] = 0;
  }
  mesh::keepFaces(scan, keep);
  mesh::writeMesh(dir / "window.obj", scan);
  const mesh::MeshReport before = mesh::inspectMesh(scan, {.self_intersections = false});
  ASSERT_EQ(before.boundary_loops.size(), 3u);
  double window_length = 1e300;
  for (const auto& loop : before.boundary_loops) window_length = std::min(window_length, loop.length);
  ASSERT_GT(window_length, 40) << "the window must not be one of the holes prepareScan fills";

  const fs::path out = dir / "out";
  r = runCommand(exe() + " design --mesh " + (dir / "window.obj").string() +
                 " --body-part forearm --thermal synthetic --cells 120 --fea-voxel 2 --sigma-bar 40 -o " + out.string() + " 2>&1");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("1 opening besides the two ends"), std::string::npos) << r.output;
  const nlohmann::json m = nlohmann::json::parse(readFile(out / "metrics.json"));
  EXPECT_EQ(m["input"]["openings"], 1);
  EXPECT_GE(m["halves"]["pins_per_seam"][0].get<int>(), 2);
  EXPECT_GE(m["halves"]["pins_per_seam"][1].get<int>(), 2);
  expectOpenAndRimmed(out, centre, window_length, 6, "window");
}

TEST(CliDesign, the_wrist_sample_gets_a_cast_with_a_rimmed_thumb_opening) {
  // The wrist sample (docs/samples.md): palm to mid-forearm with the thumb's opening on the radial
  // side, on a seam of the default split.
  const fs::path out = scratchDir("cli_design_wrist") / "out";
  const auto r = runCommand(exe() + " design --sample wrist --triangles 40000 --cells 150 --fea-voxel 2 --sigma-bar 40 -o " +
                            out.string() + " 2>&1");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const nlohmann::json m = nlohmann::json::parse(readFile(out / "metrics.json"));
  EXPECT_EQ(m["input"]["openings"], 1);
  EXPECT_GE(m["halves"]["pins_per_seam"][0].get<int>(), 2);
  EXPECT_GE(m["halves"]["pins_per_seam"][1].get<int>(), 2);
  EXPECT_EQ(m["halves"]["slots"], 8);
  // The thumb opening: the shortest loop of the region.
  const mesh::TriangleMesh region = mesh::readMesh(out / "surface.ply");
  ASSERT_EQ(mesh::inspectMesh(region, {.self_intersections = false}).boundary_loops.size(), 3u);
  double thumb_length = 0;
  const Eigen::Vector3d centre = shortestLoopCentre(region, thumb_length);
  expectOpenAndRimmed(out, centre, thumb_length, 4, "thumb opening");
}

TEST(CliDesign, a_closed_hand_wrist_forearm_scan_gets_an_automatic_region_with_a_rimmed_thumb_opening) {
  // A scanner's closed skin of hand, wrist and forearm (test::closedHandScan): the automatic region's
  // plane at the hand moves off the fingers to the palm, where the thumb leaves the opening; the cast
  // closes around it and keeps the thumb free with a rim.
  const fs::path dir = scratchDir("cli_design_closed_hand");
  mesh::writeMesh(dir / "hand.stl", test::closedHandScan());
  const fs::path out = dir / "out";
  const auto r = runCommand(exe() + " design --mesh " + (dir / "hand.stl").string() +
                            " --body-part wrist --thermal synthetic --cells 150 --fea-voxel 2 --sigma-bar 40 -o " +
                            out.string() + " 2>&1");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("plane moved to"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("1 opening besides the two ends"), std::string::npos) << r.output;
  const nlohmann::json m = nlohmann::json::parse(readFile(out / "metrics.json"));
  EXPECT_EQ(m["input"]["openings"], 1);
  EXPECT_GE(m["halves"]["pins_per_seam"][0].get<int>(), 2);
  EXPECT_GE(m["halves"]["pins_per_seam"][1].get<int>(), 2);
  EXPECT_EQ(m["halves"]["slots"], 8);
  // Each half in one piece: the millimetre of the thumb's sleeve that rises across the split's plane
  // joins the half it was cut from (halves.moved_pieces).
  EXPECT_EQ(m["halves"]["components_a"], 1);
  EXPECT_EQ(m["halves"]["components_b"], 1);
  EXPECT_EQ(r.output.find("pieces"), std::string::npos) << r.output;
  const mesh::TriangleMesh region = mesh::readMesh(out / "surface.ply");
  ASSERT_EQ(mesh::inspectMesh(region, {.self_intersections = false}).boundary_loops.size(), 3u);
  double thumb_length = 0;
  const Eigen::Vector3d centre = shortestLoopCentre(region, thumb_length);
  EXPECT_GT(centre.x(), 45) << "the shortest loop is the thumb's, on the radial side";
  expectOpenAndRimmed(out, centre, thumb_length, 4, "thumb opening");
}

TEST(CliDesign, the_rig_from_four_directions_drives_the_thickness_by_their_envelope) {
  // --load-directions 4: the 3-point rig at 0, 45, 90 and 135 degrees about the limb axis on one FEA
  // hierarchy; the loop, the optimized and the uniform-thickness figures use the envelope.
  const fs::path out = scratchDir("cli_design_directions") / "out";
  const auto r = runCommand(exe() + " design --sample forearm --triangles 24000 --cells 200 --fea-voxel 2 --sigma-bar 8 "
                                    "--load-directions 4 -o " + out.string() + " 2>&1");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("load directions     0 deg:"), std::string::npos) << r.output;
  const nlohmann::json m = nlohmann::json::parse(readFile(out / "metrics.json"));
  EXPECT_EQ(m["options"]["load_directions"], 4);
  for (const char* part : {"optimized", "uniform_thickness"}) {
    const nlohmann::json& figures = m[part];
    const nlohmann::json& directions = figures["fea"]["directions"];
    ASSERT_EQ(directions.size(), 4u) << part;
    double peak = 0, weakest = 1e300;
    for (std::size_t k = 0; k < 4; ++k) {
      EXPECT_DOUBLE_EQ(directions[k]["angle_deg"].get<double>(), 45.0 * double(k)) << part;
      peak = std::max(peak, directions[k]["peak_von_mises_mpa"].get<double>());
      weakest = std::min(weakest, directions[k]["stiffness_n_per_mm"].get<double>());
    }
    EXPECT_DOUBLE_EQ(figures["peak_von_mises_mpa"].get<double>(), peak) << part;
    EXPECT_DOUBLE_EQ(figures["stiffness_n_per_mm"].get<double>(), weakest) << part;
  }
  // The loop stopped on the envelope: no direction is above sigma_bar outside the contact zones.
  EXPECT_TRUE(m["structural"]["risky_set_empty"].get<bool>());
  EXPECT_LE(m["optimized"]["peak_von_mises_mpa"].get<double>(), 8.0);
  EXPECT_GE(m["halves"]["pins_per_seam"][0].get<int>(), 2);
  EXPECT_GE(m["halves"]["pins_per_seam"][1].get<int>(), 2);
}
