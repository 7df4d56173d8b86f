// castforge sample --thermal and castforge thermal, run as a user would.
#include <gtest/gtest.h>
#include <unistd.h>

#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>
#include <regex>
#include <sstream>

#include "mesh/mesh_io.h"
#include "thermal/camera.h"
#include "thermal/flir.h"
#include "thermal/thermal_image.h"
#include "support/test_support.h"

using castforge::test::runCommand;
using castforge::test::scratchDir;
namespace fs = std::filesystem;

namespace {
std::string exe() { return CASTFORGE_EXE; }

std::string slurp(const fs::path& p) { return castforge::test::readFile(p); }

/// A 20k-triangle forearm with a synthetic 4-view capture, made once for the tests below.
const fs::path& captureDir() {
  static const fs::path dir = [] {
    // One per test process: ctest runs the tests of this file in parallel processes.
    auto d = scratchDir("cli_thermal_capture_" + std::to_string(::getpid()));
    auto r = runCommand(exe() + " sample forearm --triangles 20000 -o " + (d / "arm.ply").string() + " --thermal " + (d / "cap").string());
    EXPECT_EQ(r.exit_code, 0) << r.output;
    return d;
  }();
  return dir;
}
}  // namespace

TEST(CliThermal, maps_a_synthetic_capture_and_writes_fields_previews_and_metrics) {
  const auto& d = captureDir();
  auto out = scratchDir("cli_thermal_out");
  auto r = runCommand(exe() + " thermal " + (d / "cap/forearm.ply").string() + " --capture " + (d / "cap/capture/capture.json").string() +
                      " -o " + out.string() + " --json 2>/dev/null");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  auto m = nlohmann::json::parse(r.output);
  EXPECT_EQ(m["body_part"], "forearm");  // from the capture
  EXPECT_DOUBLE_EQ(double(m["alpha"]), 0.7);
  EXPECT_GT(double(m["coverage"]["T"]), 0.9);
  EXPECT_GE(double(m["fields"]["tau_celsius"]["min"]), 30.9);
  EXPECT_LE(double(m["fields"]["tau_celsius"]["max"]), 34.1);
  EXPECT_GE(double(m["fields"]["C"]["min"]), -2.0);
  EXPECT_LE(double(m["fields"]["C"]["max"]), 4.0);
  EXPECT_EQ(m["input"]["views"].size(), 8u);
  EXPECT_EQ(m["previews"].size(), 5u * 4u);  // T, tau, T - tau, C, rho from each of 4 cameras
  for (const auto& p : m["previews"]) EXPECT_TRUE(fs::exists(p.get<std::string>()));
  EXPECT_TRUE(fs::exists(out / "metrics.json"));
  EXPECT_EQ(nlohmann::json::parse(slurp(out / "metrics.json"))["alpha"], m["alpha"]);
  // The mapped PLY carries the fields; its T matches the true T written by sample --thermal.
  auto mapped = castforge::mesh::readMesh(out / "thermal.ply");
  auto truth = castforge::mesh::readMesh(d / "cap/forearm.ply");
  ASSERT_EQ(mapped.vertexCount(), truth.vertexCount());
  for (const char* name : {"T", "tau", "C", "rho", "T_seen", "tau_seen"}) ASSERT_TRUE(mapped.vertex_properties.count(name)) << name;
  double sum = 0;
  std::size_t seen = 0;
  for (std::size_t i = 0; i < mapped.vertexCount(); ++i)
    if (mapped.vertex_properties["T_seen"][i] > 0.5) {
      const double e = mapped.vertex_properties["T"][i] - truth.vertex_properties["T"][i];
      sum += e * e;
      ++seen;
    }
  EXPECT_GT(seen, mapped.vertexCount() * 9 / 10);
  EXPECT_LT(std::sqrt(sum / double(seen)), 0.2);
}

TEST(CliThermal, per_vertex_properties_need_no_images) {
  const auto& d = captureDir();
  auto out = scratchDir("cli_thermal_props");
  auto r = runCommand(exe() + " thermal " + (d / "cap/forearm.ply").string() + " --body-part forearm -o " + out.string() +
                      " --no-previews --json 2>/dev/null");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  auto m = nlohmann::json::parse(r.output);
  EXPECT_EQ(m["input"]["mode"], "vertex properties");
  EXPECT_FALSE(fs::exists(out / "previews"));
}

TEST(CliThermal, bad_inputs_are_one_line_errors_and_leave_no_output) {
  const auto& d = captureDir();
  const std::string mesh = (d / "cap/forearm.ply").string();
  // A camera file whose image size differs from its image.
  auto bad_cap = scratchDir("cli_thermal_bad_capture");
  fs::copy(d / "cap/capture", bad_cap / "capture", fs::copy_options::recursive);
  fs::copy(d / "cap/capture", bad_cap / "other", fs::copy_options::recursive);
  {
    std::string yml = slurp(bad_cap / "capture/T_view0.yml");
    yml = std::regex_replace(yml, std::regex("image_width: *640"), "image_width: 320");
    std::ofstream(bad_cap / "capture/T_view0.yml") << yml;
  }
  {
    // A tau view whose camera is turned around (rotation rows 0 and 2 negated: still a rotation).
    auto camera = castforge::thermal::loadCamera(d / "cap/capture/tau_view1.yml");
    const Eigen::Vector3d centre = camera.center();
    camera.rotation = Eigen::Vector3d(-1, 1, -1).asDiagonal() * camera.rotation;
    camera.translation = -camera.rotation * centre;
    castforge::thermal::saveCamera(bad_cap / "other/tau_view1_away.yml", camera);
    auto cam = nlohmann::json::parse(slurp(d / "cap/capture/capture.json"));
    cam["tau"]["views"][1]["camera"] = "tau_view1_away.yml";
    std::ofstream(bad_cap / "other/away.json") << cam.dump(2);
    // A T view whose image is all NaN: a CSV matrix of "nan".
    std::ofstream nan_csv(bad_cap / "other/nan.csv");
    for (int y = 0; y < 480; ++y) {
      for (int x = 0; x < 640; ++x) nan_csv << (x ? ",nan" : "nan");
      nan_csv << "\n";
    }
    auto nan = nlohmann::json::parse(slurp(d / "cap/capture/capture.json"));
    nan["T"]["views"][2]["image"] = "nan.csv";
    nan["T"]["views"][2]["scale"] = 1.0;
    nan["T"]["views"][2]["offset"] = 0.0;
    std::ofstream(bad_cap / "other/nan.json") << nan.dump(2);
  }
  struct Case {
    std::string args, expect;
  } cases[] = {
      {mesh + " --capture " + (d / "cap/capture/capture.json").string() + " --body-part elbow", "elbow"},
      {mesh + " --T-name tau --tau-name T --body-part forearm", "swapped"},
      {mesh + " --T-name temperature --body-part forearm", "temperature"},
      {mesh + " --capture " + (bad_cap / "capture/capture.json").string(), "320"},
      {mesh + " --alpha -1", "alpha"},
      {mesh + " --capture " + (bad_cap / "other/away.json").string(), "looking away"},
      {mesh + " --capture " + (bad_cap / "other/nan.json").string(), "NaN"},
  };
  for (const auto& c : cases) {
    auto out = scratchDir("cli_thermal_error_" + std::to_string(::getpid()));
    fs::remove_all(out);
    auto r = runCommand(exe() + " thermal " + c.args + " -o " + out.string());
    EXPECT_EQ(r.exit_code, 2) << c.args << "\n" << r.output;
    EXPECT_EQ(std::count(r.output.begin(), r.output.end(), '\n'), 1) << c.args << "\n" << r.output;
    EXPECT_NE(r.output.find(c.expect), std::string::npos) << c.args << "\n" << r.output;
    EXPECT_FALSE(fs::exists(out)) << c.args;
  }
}

TEST(CliThermal, csv_temperatures_give_the_same_fields_as_ply_properties) {
  const auto& d = captureDir();
  auto arm = castforge::mesh::readMesh(d / "cap/forearm.ply");
  auto dir = scratchDir("cli_thermal_csv_" + std::to_string(::getpid()));
  for (const char* name : {"T", "tau"}) {
    std::ofstream csv(dir / (std::string(name) + ".csv"));
    csv << "vertex_index,celsius\n";
    csv.precision(17);
    const auto& values = arm.vertex_properties.at(name);
    for (std::size_t i = 0; i < values.size(); ++i) csv << i << "," << values[i] << "\n";
  }
  auto from_csv = runCommand(exe() + " thermal " + (d / "cap/forearm.ply").string() + " --T-csv " + (dir / "T.csv").string() +
                             " --tau-csv " + (dir / "tau.csv").string() + " --body-part forearm --no-previews -o " +
                             (dir / "a").string() + " --json 2>/dev/null");
  auto from_ply = runCommand(exe() + " thermal " + (d / "cap/forearm.ply").string() + " --body-part forearm --no-previews -o " +
                             (dir / "b").string() + " --json 2>/dev/null");
  ASSERT_EQ(from_csv.exit_code, 0) << from_csv.output;
  ASSERT_EQ(from_ply.exit_code, 0) << from_ply.output;
  auto a = nlohmann::json::parse(from_csv.output), b = nlohmann::json::parse(from_ply.output);
  EXPECT_EQ(a["input"]["mode"], "csv");
  for (const char* field : {"T_celsius", "tau_celsius", "C", "rho"})
    for (const char* stat : {"min", "mean_area_weighted", "max"})
      EXPECT_NEAR(double(a["fields"][field][stat]), double(b["fields"][field][stat]), 1e-5) << field << " " << stat;
}

TEST(CliThermal, sample_thermal_into_a_file_path_fails_before_writing_anything) {
  auto dir = scratchDir("cli_sample_thermal_bad_" + std::to_string(::getpid()));
  std::ofstream(dir / "occupied") << "not a folder";
  auto r = runCommand(exe() + " sample forearm --triangles 5000 -o " + (dir / "arm.ply").string() + " --thermal " +
                      (dir / "occupied").string());
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_NE(r.output.find("occupied"), std::string::npos) << r.output;
  EXPECT_FALSE(fs::exists(dir / "arm.ply"));
}

// castforge thermal-info on the shared FLIR frame: the figures exiftool reads, one line and exit 2
// for a file that is not radiometric.
TEST(CliThermal, thermal_info_prints_a_flir_files_calibration_and_temperatures) {
  const auto dir = castforge::test::sharedDataDir();
  if (!dir || !fs::exists(*dir / "flir" / "frame_000000.fff")) GTEST_SKIP() << "../shared/data/flir is absent; skipping";
  const std::string frame = (*dir / "flir" / "frame_000000.fff").string();
  const auto r = runCommand(exe() + " thermal-info " + frame + " --json 2>&1");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const nlohmann::json j = nlohmann::json::parse(r.output);
  EXPECT_EQ(j["width"], 640);
  EXPECT_EQ(j["height"], 512);
  EXPECT_EQ(j["raw"]["median"], 2681);
  EXPECT_EQ(j["raw"]["range"], 116);
  EXPECT_EQ(j["constants"]["planck_r1"], 364058);
  EXPECT_EQ(j["constants"]["planck_o"], -228);
  EXPECT_NEAR(j["constants"]["emissivity"].get<double>(), 0.94, 1e-3);
  EXPECT_NEAR(j["constants"]["object_distance_m"].get<double>(), 50, 1e-9);
  EXPECT_NEAR(j["constants"]["relative_humidity"].get<double>(), 0.3, 1e-6);
  for (const char* key : {"planck_r2", "planck_b", "planck_f", "reflected_celsius", "atmospheric_celsius"})
    EXPECT_TRUE(j["constants"].contains(key)) << key;
  const double lo = j["celsius"]["min"], mean = j["celsius"]["mean"], hi = j["celsius"]["max"];
  EXPECT_LT(lo, mean);
  EXPECT_LT(mean, hi);
  EXPECT_GT(lo, 0);  // an outdoor scene at about 12 degC
  EXPECT_LT(hi, 20);
  // The skin's emissivity given on the command line replaces the camera's.
  const auto e = runCommand(exe() + " thermal-info " + frame + " --json --emissivity 0.98 2>&1");
  ASSERT_EQ(e.exit_code, 0) << e.output;
  EXPECT_NEAR(nlohmann::json::parse(e.output)["constants"]["emissivity"].get<double>(), 0.98, 1e-12);
  const auto text = runCommand(exe() + " thermal-info " + frame + " 2>&1");
  EXPECT_NE(text.output.find("camera median 2681, range 116"), std::string::npos) << text.output;

  const fs::path bad = scratchDir("cli_thermal_info_bad") / "photo.jpg";
  std::ofstream(bad, std::ios::binary) << std::string("\xff\xd8\xff\xd9", 4);
  const auto b = runCommand(exe() + " thermal-info " + bad.string() + " 2>&1");
  EXPECT_EQ(b.exit_code, 2) << b.output;
  EXPECT_NE(b.output.find("photo.jpg: a JPEG without APP1 \"FLIR\" segments"), std::string::npos) << b.output;
  EXPECT_EQ(std::count(b.output.begin(), b.output.end(), '\n'), 1) << b.output;
}

// castforge capture on a synthetic capture whose cameras hold only intrinsics and whose views carry
// rough hints: the poses found, overlays and registration.json written, and castforge thermal maps
// the result as it maps the known-pose capture.
TEST(CliThermal, capture_finds_the_poses_of_hinted_views_and_thermal_maps_the_result) {
  const fs::path dir = scratchDir("cli_capture_hints");
  const fs::path cap = captureDir() / "cap" / "capture";
  nlohmann::json j = nlohmann::json::parse(slurp(cap / "capture.json"));
  const double hint_errors[4][2] = {{12, 60}, {-15, -70}, {8, 40}, {-18, 75}};
  for (const char* set : {"T", "tau"}) {
    auto& views = j[set]["views"];
    views.erase(views.begin() + 2, views.end());  // two views per set keep the test short
    for (std::size_t i = 0; i < views.size(); ++i) {
      const castforge::thermal::Camera known = castforge::thermal::loadCamera(cap / views[i]["camera"].get<std::string>());
      // The camera file's intrinsics only, and a hint off by the amounts above.
      std::string text = slurp(cap / views[i]["camera"].get<std::string>());
      text = text.substr(0, text.find("rotation_matrix"));
      const std::string name = std::string("intrinsics_") + set + std::to_string(i) + ".yml";
      std::ofstream(dir / name) << text;
      views[i]["camera"] = (dir / name).string();
      views[i]["image"] = (cap / views[i]["image"].get<std::string>()).string();
      const Eigen::Vector3d c = known.center();
      const double angle = std::atan2(c.y(), c.x()) * 180 / M_PI;  // the forearm sample lies along z
      views[i]["hint"] = {{"angle_deg", angle + hint_errors[i][0]}, {"distance_mm", std::hypot(c.x(), c.y()) + hint_errors[i][1]}};
    }
  }
  std::ofstream(dir / "unposed.json") << j.dump(2);
  const std::string scan = (captureDir() / "arm.ply").string();
  const auto r = runCommand(exe() + " capture --scan " + scan + " --capture " + (dir / "unposed.json").string() + " -o " +
                            (dir / "posed").string() + " --json 2>&1");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  for (const char* f : {"capture.json", "registration.json", "overlays/T_view0.png", "overlays/tau_view1.png", "T_view0.yml", "T_view0.png"})
    EXPECT_TRUE(fs::exists(dir / "posed" / f)) << f;
  const nlohmann::json reg = nlohmann::json::parse(slurp(dir / "posed" / "registration.json"));
  ASSERT_EQ(reg["views"].size(), 4u);
  for (const auto& v : reg["views"]) {
    EXPECT_TRUE(v["registered"].get<bool>());
    EXPECT_GT(v["iou"].get<double>(), 0.98) << v.dump();
    EXPECT_LT(v["seconds"].get<double>(), 30.0);  // a runaway only: the < 5 s per view is the bench's (idle machine)
  }
  // Each found camera within 3 degrees and 15 mm of the known one.
  for (const char* set : {"T", "tau"})
    for (int i = 0; i < 2; ++i) {
      const auto known = castforge::thermal::loadCamera(cap / (std::string(set) + "_view" + std::to_string(i) + ".yml"));
      const auto found = castforge::thermal::loadCamera(dir / "posed" / (std::string(set) + "_view" + std::to_string(i) + ".yml"));
      const Eigen::AngleAxisd relative(found.rotation * known.rotation.transpose());
      EXPECT_LT(relative.angle() * 180 / M_PI, 3.0) << set << i;
      EXPECT_LT((found.center() - known.center()).norm(), 15.0) << set << i;
    }
  // castforge thermal reads the registered capture; the unposed one is refused naming the view.
  const auto t = runCommand(exe() + " thermal " + scan + " --capture " + (dir / "posed" / "capture.json").string() + " -o " +
                            (dir / "thermal").string() + " --no-previews 2>&1");
  EXPECT_EQ(t.exit_code, 0) << t.output;
  const auto u = runCommand(exe() + " thermal " + scan + " --capture " + (dir / "unposed.json").string() + " -o " +
                            (dir / "thermal2").string() + " 2>&1");
  EXPECT_EQ(u.exit_code, 2) << u.output;
  EXPECT_NE(u.output.find("view T/view0 has no camera pose"), std::string::npos) << u.output;
}

// The clinic's path: a handheld FLIR camera's radiometric files (no camera files, no poses), given to
// castforge capture as folders in order around the limb, with the skin's emissivity; castforge
// thermal then maps the same temperatures as the known-pose capture.
TEST(CliThermal, capture_from_folders_of_flir_files_maps_the_known_temperatures) {
  namespace th = castforge::thermal;
  const fs::path dir = scratchDir("cli_capture_flir");
  const fs::path cap = captureDir() / "cap" / "capture";
  const nlohmann::json j = nlohmann::json::parse(slurp(cap / "capture.json"));
  th::FlirConstants c;  // the Duo Pro R's calibration, as the camera left it (emissivity 0.95)
  c.planck_r1 = 364058, c.planck_r2 = 1, c.planck_b = 1428, c.planck_f = 1, c.planck_o = -228;
  c.emissivity = 0.95, c.object_distance_m = 0.4, c.reflected_celsius = 24, c.atmospheric_celsius = 24, c.ir_window_celsius = 24;
  c.ir_window_transmission = 1, c.relative_humidity = 0.4, c.atmospheric_x = 1.9;
  c.atmospheric_alpha1 = 0.006569, c.atmospheric_alpha2 = 0.01262, c.atmospheric_beta1 = -0.002276, c.atmospheric_beta2 = -0.00667;
  th::FlirConstants scene = c;  // what the skin really emits: emissivity 0.98
  scene.emissivity = 0.98;
  const th::RadiometricModel model(scene, "scene");
  for (const char* set : {"T", "tau"}) {
    fs::create_directories(dir / set);
    for (int i : {0, 2}) {  // two views, opposite each other: hints 0 and 180 degrees in order
      const auto& v = j[set]["views"][i];
      const th::ThermalImage img = th::readThermalImage(
          {.file = cap / v["image"].get<std::string>(), .scale = j[set]["scale"].get<double>(), .offset = j[set]["offset"].get<double>()});
      th::FlirRawImage raw{.width = img.width, .height = img.height, .values = {}, .encoding = "raw16", .byte_swapped = false};
      for (float t : img.celsius) raw.values.push_back(uint16_t(std::lround(model.raw(t))));
      const double fov = 2 * std::atan(320.0 / 600.0) * 180 / M_PI;  // the synthetic rig's fx = 600 on 640 pixels
      std::ofstream(dir / set / ("IR_" + std::to_string(i) + ".fff"), std::ios::binary) << th::encodeFff(raw, c, fov);
    }
  }
  const std::string scan = (captureDir() / "arm.ply").string();
  const auto r = runCommand(exe() + " capture --scan " + scan + " --T " + (dir / "T").string() + " --tau " + (dir / "tau").string() +
                            " --distance-mm 450 --emissivity 0.98 --body-part forearm -o " + (dir / "posed").string() + " 2>&1");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const nlohmann::json posed = nlohmann::json::parse(slurp(dir / "posed" / "capture.json"));
  EXPECT_EQ(posed["T"]["views"][0]["image"], "T_view0.fff");
  EXPECT_EQ(posed["T"]["views"][0]["emissivity"], 0.98);
  // Mapped with the found poses and with the known ones (the same two views): the same temperatures.
  nlohmann::json known = j;
  for (const char* set : {"T", "tau"}) {
    auto& views = known[set]["views"];
    views = nlohmann::json::array({views[0], views[2]});
    for (auto& v : views) {
      v["image"] = (cap / v["image"].get<std::string>()).string();
      v["camera"] = (cap / v["camera"].get<std::string>()).string();
    }
  }
  std::ofstream(dir / "known.json") << known.dump(2);
  const auto a = runCommand(exe() + " thermal " + scan + " --capture " + (dir / "known.json").string() + " -o " + (dir / "ta").string() +
                            " --no-previews 2>&1");
  const auto b = runCommand(exe() + " thermal " + scan + " --capture " + (dir / "posed" / "capture.json").string() + " -o " +
                            (dir / "tb").string() + " --no-previews 2>&1");
  ASSERT_EQ(a.exit_code, 0) << a.output;
  ASSERT_EQ(b.exit_code, 0) << b.output;
  const auto ma = nlohmann::json::parse(slurp(dir / "ta" / "metrics.json")), mb = nlohmann::json::parse(slurp(dir / "tb" / "metrics.json"));
  for (const char* field : {"T_celsius", "tau_celsius"}) {
    EXPECT_NEAR(ma["fields"][field]["mean_area_weighted"].get<double>(), mb["fields"][field]["mean_area_weighted"].get<double>(), 0.1) << field;
    EXPECT_NEAR(ma["fields"][field]["max"].get<double>(), mb["fields"][field]["max"].get<double>(), 0.3) << field;
  }
}
