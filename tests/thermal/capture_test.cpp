#include "thermal/capture.h"

#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include <cmath>
#include <fstream>
#include <functional>
#include <string>

#include "core/error.h"
#include "mesh/mesh_test_meshes.h"
#include "support/test_support.h"
#include "thermal/flir.h"

namespace castforge::thermal {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

ThermalImage field(int w, int h, float base) {
  ThermalImage img;
  img.width = w;
  img.height = h;
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) img.celsius.push_back(base + float(2 * std::sin(0.3 * x) + 0.05 * y));
  return img;
}

void expectSameCamera(const Camera& a, const Camera& b, double tol) {
  EXPECT_NEAR(a.intrinsics.fx, b.intrinsics.fx, tol);
  EXPECT_NEAR(a.intrinsics.fy, b.intrinsics.fy, tol);
  EXPECT_NEAR(a.intrinsics.cx, b.intrinsics.cx, tol);
  EXPECT_NEAR(a.intrinsics.cy, b.intrinsics.cy, tol);
  for (int i = 0; i < 5; ++i) EXPECT_NEAR(a.intrinsics.distortion[i], b.intrinsics.distortion[i], tol);
  EXPECT_EQ(a.intrinsics.width, b.intrinsics.width);
  EXPECT_EQ(a.intrinsics.height, b.intrinsics.height);
  EXPECT_LE((a.rotation - b.rotation).cwiseAbs().maxCoeff(), tol);
  EXPECT_LE((a.translation - b.translation).cwiseAbs().maxCoeff(), tol);
}

void expectSameImage(const ThermalImage& a, const ThermalImage& b, double tol) {
  ASSERT_EQ(a.width, b.width);
  ASSERT_EQ(a.height, b.height);
  for (std::size_t i = 0; i < a.celsius.size(); ++i) ASSERT_LE(std::abs(a.celsius[i] - b.celsius[i]), tol) << i;
}

// A forearm-like tube along z, two sets of two views each: per-view camera files (YAML and JSON)
// mixed with rig cameras, and PNG (with per-view scale/offset) mixed with CSV images.
class CaptureTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir = test::scratchDir(std::string("thermal_capture_") + ::testing::UnitTest::GetInstance()->current_test_info()->name());
    tube = mesh::testing::tube(40, 0, 300, 24, 8);
    front.name = "front";
    front.intrinsics = small;
    front.intrinsics.distortion = {-0.05, 0.01, 0.001, -0.002, 0};
    front.rotation << 1, 0, 0, 0, 0, -1, 0, 1, 0;  // looks along +y, image down = -z
    front.translation = {0, -150, 500};
    saveCamera(dir / "T_front.yml", front);
    saveCamera(dir / "tau_front.json", front);
    T_front = field(64, 48, 33);
    T_left = field(64, 48, 34);
    tau_front = field(64, 48, 31);
    tau_back = field(64, 48, 30);
    writeThermalImage(dir / "T_front.png", T_front, {.scale = 0.01, .offset = 0});
    writeThermalImage(dir / "T_left.png", T_left, {.scale = 0.02, .offset = -273.15});
    writeThermalImage(dir / "tau_front.png", tau_front, {.scale = 0.01, .offset = 0});
    writeThermalImage(dir / "tau_back.csv", tau_back);
    writeThermalImage(dir / "small.png", field(32, 24, 30), {.scale = 0.01});

    base = {
        {"format", "castforge-capture"},
        {"version", 1},
        {"body_part", "forearm"},
        {"ambient_celsius", 24.0},
        {"rig",
         {{"count", 4}, {"distance_mm", 500}, {"height_fraction", 0.5}, {"start_angle_deg", 0},
          {"camera", {{"fx", 60}, {"fy", 60}, {"cx", 31.5}, {"cy", 23.5}, {"distortion", {0, 0, 0, 0, 0}}, {"width", 64}, {"height", 48}}}}},
        {"T",
         {{"scale", 0.01},
          {"offset", 0.0},
          {"views",
           {{{"name", "front"}, {"image", "T_front.png"}, {"camera", "T_front.yml"}},
            {{"name", "left"}, {"image", "T_left.png"}, {"rig_index", 1}, {"scale", 0.02}, {"offset", -273.15}}}}}},
        {"tau",
         {{"scale", 0.01},
          {"views",
           {{{"name", "front"}, {"image", "tau_front.png"}, {"camera", "tau_front.json"}},
            {{"name", "back"}, {"image", "tau_back.csv"}, {"rig_index", 2}, {"scale", 1}, {"offset", 0}}}}}},
    };
  }

  fs::path write(const json& j, const std::string& name = "capture.json") {
    std::ofstream(dir / name) << j.dump(2);
    return dir / name;
  }

  std::string errorOf(const json& j) {
    const fs::path path = write(j, "bad.json");
    try {
      loadCapture(path, tube);
    } catch (const InputError& e) {
      return e.what();
    }
    return "(no error)";
  }

  fs::path dir;
  mesh::TriangleMesh tube;
  CameraIntrinsics small{.fx = 60, .fy = 60, .cx = 31.5, .cy = 23.5, .distortion = {}, .width = 64, .height = 48};
  Camera front;
  ThermalImage T_front, T_left, tau_front, tau_back;
  json base;
};

TEST_F(CaptureTest, LoadsMixedCameraFilesAndRigViews) {
  const Capture c = loadCapture(write(base), tube);
  EXPECT_EQ(c.body_part, "forearm");
  ASSERT_TRUE(c.ambient_celsius.has_value());
  EXPECT_EQ(*c.ambient_celsius, 24.0);
  ASSERT_EQ(c.T.size(), 2u);
  ASSERT_EQ(c.tau.size(), 2u);
  EXPECT_EQ(c.T[0].name, "T/front");
  EXPECT_EQ(c.T[1].name, "T/left");
  EXPECT_EQ(c.tau[0].name, "tau/front");
  EXPECT_EQ(c.tau[1].name, "tau/back");

  const auto rig = rigCameras(tube, {.count = 4, .distance_mm = 500, .height_fraction = 0.5, .start_angle_deg = 0, .intrinsics = small});
  expectSameCamera(c.T[0].camera, front, 0);
  expectSameCamera(c.tau[0].camera, front, 0);
  expectSameCamera(c.T[1].camera, rig[1], 0);
  expectSameCamera(c.tau[1].camera, rig[2], 0);
  // Rig camera 1 sits at +y (90 degrees from +x) at half height and sees the axis at the image centre.
  EXPECT_NEAR(c.T[1].camera.center().y(), 500, 1e-9);
  const Eigen::Vector2d px = c.T[1].camera.projectDistorted(c.T[1].camera.toCamera({0, 0, 150}));
  EXPECT_NEAR(px.x(), 31.5, 1e-9);
  EXPECT_NEAR(px.y(), 23.5, 1e-9);

  expectSameImage(c.T[0].image, T_front, 0.005 + 1e-5);
  expectSameImage(c.T[1].image, T_left, 0.01 + 1e-4);  // the view's own scale 0.02 and kelvin offset
  expectSameImage(c.tau[0].image, tau_front, 0.005 + 1e-5);
  expectSameImage(c.tau[1].image, tau_back, 0);  // CSV is exact
}

TEST_F(CaptureTest, OptionalFieldsMayBeLeftOut) {
  json j = base;
  j.erase("body_part");
  j.erase("ambient_celsius");
  j.erase("rig");
  j["T"]["views"] = {{{"name", "front"}, {"image", "T_front.png"}, {"camera", "T_front.yml"}}};
  j["tau"] = {{"views", {{{"name", "back"}, {"image", "tau_back.csv"}, {"camera", "tau_front.json"}}}}};  // scale 1, offset 0
  const Capture c = loadCapture(write(j), tube);
  EXPECT_FALSE(c.body_part.has_value());
  EXPECT_FALSE(c.ambient_celsius.has_value());
  ASSERT_EQ(c.tau.size(), 1u);
  expectSameImage(c.tau[0].image, tau_back, 0);
}

TEST_F(CaptureTest, WriteThenLoadGivesTheSameCapture) {
  const Capture original = loadCapture(write(base), tube);
  const fs::path out = dir / "out";
  writeCapture(out, original, {.scale = 0.01, .offset = 0});
  for (const char* f : {"capture.json", "T_front.yml", "T_front.png", "T_left.yml", "T_left.png", "tau_front.yml",
                        "tau_front.png", "tau_back.yml", "tau_back.png"})
    EXPECT_TRUE(fs::is_regular_file(out / f)) << f;
  json written = json::parse(std::ifstream(out / "capture.json"));
  EXPECT_EQ(written["format"], "castforge-capture");
  EXPECT_EQ(written["version"], 1);
  EXPECT_EQ(written["T"]["views"][1]["camera"], "T_left.yml");
  EXPECT_EQ(written["T"]["scale"], 0.01);

  const Capture back = loadCapture(out / "capture.json", tube);
  EXPECT_EQ(back.body_part, original.body_part);
  EXPECT_EQ(back.ambient_celsius, original.ambient_celsius);
  const std::pair<const std::vector<ThermalView>*, const std::vector<ThermalView>*> sets[] = {{&original.T, &back.T},
                                                                                              {&original.tau, &back.tau}};
  for (const auto& [a, b] : sets) {
    ASSERT_EQ(a->size(), b->size());
    for (std::size_t i = 0; i < a->size(); ++i) {
      SCOPED_TRACE((*a)[i].name);
      EXPECT_EQ((*b)[i].name, (*a)[i].name);
      expectSameCamera((*b)[i].camera, (*a)[i].camera, 1e-9);
      expectSameImage((*b)[i].image, (*a)[i].image, 0.005 + 1e-5);
    }
  }
}

TEST_F(CaptureTest, WriteRefusesInconsistentCaptures) {
  Capture c = loadCapture(write(base), tube);
  auto message = [&](const Capture& capture) {
    try {
      writeCapture(dir / "w", capture);
    } catch (const InputError& e) {
      return std::string(e.what());
    }
    return std::string("(no error)");
  };
  Capture bad = c;
  bad.T[1].image = field(32, 24, 30);
  EXPECT_NE(message(bad).find("T.views[1]: image is 32x24 but its camera expects 64x48"), std::string::npos) << message(bad);
  bad = c;
  bad.tau[1].name = "tau/front";
  EXPECT_NE(message(bad).find("tau.views[1].name: duplicate view name 'front'"), std::string::npos) << message(bad);
  bad = c;
  bad.T[0].name = "T/a/b";
  EXPECT_NE(message(bad).find("T.views[0].name"), std::string::npos);
  bad = c;
  bad.tau.clear();
  EXPECT_NE(message(bad).find("tau: 0 views, expected 1 to 8"), std::string::npos);
}

TEST_F(CaptureTest, EveryProblemNamesTheFileTheFieldAndTheValue) {
  struct Case {
    const char* label;
    std::function<void(json&)> mutate;
    std::string expected;
  };
  auto nine = [](json& j) {
    json views = json::array();
    for (char name = 'a'; name < 'a' + 9; ++name)
      views.push_back({{"name", std::string(1, name)}, {"image", "T_front.png"}, {"camera", "T_front.yml"}});
    j["T"]["views"] = views;
  };
  const Case cases[] = {
      {"unknown top-level field", [](json& j) { j["colour"] = "red"; }, "bad.json: colour is not a known field (expected one of: format, version,"},
      {"wrong format", [](json& j) { j["format"] = "flir"; }, "bad.json: format = \"flir\" must be \"castforge-capture\""},
      {"missing format", [](json& j) { j.erase("format"); }, "bad.json: format is missing"},
      {"wrong version", [](json& j) { j["version"] = 2; }, "bad.json: version = 2 must be 1"},
      {"no views", [](json& j) { j["T"]["views"] = json::array(); }, "bad.json: T.views has 0 views, expected 1 to 8"},
      {"nine views", nine, "bad.json: T.views has 9 views, expected 1 to 8"},
      {"missing set", [](json& j) { j.erase("tau"); }, "bad.json: tau is missing"},
      {"image size", [](json& j) { j["T"]["views"][0]["image"] = "small.png"; },
       "bad.json: T.views[0] has image small.png of 32x24 pixels, but camera T_front.yml expects 64x48"},
      {"image size, rig camera", [](json& j) { j["tau"]["views"][1]["image"] = "small.png"; j["tau"]["views"][1]["scale"] = 0.01; },
       "bad.json: tau.views[1] has image small.png of 32x24 pixels, but rig camera 2 expects 64x48"},
      {"rig missing", [](json& j) { j.erase("rig"); }, "bad.json: T.views[1].rig_index = 1 is given but the file has no 'rig' block"},
      {"rig index out of range", [](json& j) { j["T"]["views"][1]["rig_index"] = 4; }, "bad.json: T.views[1].rig_index = 4 must be in [0, 3]"},
      {"duplicate names", [](json& j) { j["T"]["views"][1]["name"] = "front"; },
       "bad.json: T.views[1].name = \"front\" is a duplicate view name (also T.views[0])"},
      {"camera and rig_index", [](json& j) { j["T"]["views"][0]["rig_index"] = 0; }, "bad.json: T.views[0] gives both 'camera' and 'rig_index'"},
      {"neither camera nor rig_index", [](json& j) { j["T"]["views"][0].erase("camera"); }, "bad.json: T.views[0] needs 'camera'"},
      {"unknown view field", [](json& j) { j["tau"]["views"][0]["imgae"] = "x.png"; }, "bad.json: tau.views[0].imgae is not a known field"},
      {"missing image file", [](json& j) { j["T"]["views"][1]["image"] = "gone.png"; }, "bad.json: T.views[1].image cannot be read: "},
      {"missing camera file", [](json& j) { j["T"]["views"][0]["camera"] = "gone.yml"; }, "gone.yml: camera file does not exist"},
      {"bad camera file", [](json& j) { j["T"]["views"][0]["camera"] = "T_front.png"; }, "bad.json: T.views[0].camera cannot be read: "},
      {"range", [](json& j) { j["T"]["scale"] = 1; }, "bad.json: T.views[0].image cannot be read: "},
      {"scale type", [](json& j) { j["T"]["scale"] = "0.01"; }, "bad.json: T.scale = \"0.01\" must be a number"},
      {"zero scale", [](json& j) { j["tau"]["views"][1]["scale"] = 0; }, "bad.json: tau.views[1].scale = 0 must not be 0"},
      {"views not array", [](json& j) { j["T"]["views"] = "front"; }, "bad.json: T.views = \"front\" must be an array"},
      {"view name type", [](json& j) { j["T"]["views"][0]["name"] = 3; }, "bad.json: T.views[0].name = 3 must be a non-empty string"},
      {"name with slash", [](json& j) { j["T"]["views"][0]["name"] = "a/b"; }, "bad.json: T.views[0].name = \"a/b\" must not contain"},
      {"rig count", [](json& j) { j["rig"]["count"] = 9; }, "bad.json: rig.count = 9 must be in [1, 8]"},
      {"rig distance", [](json& j) { j["rig"]["distance_mm"] = -5; }, "bad.json: rig.distance_mm = -5 must be a positive number"},
      {"rig camera field", [](json& j) { j["rig"]["camera"].erase("fx"); }, "bad.json: rig.camera.fx is missing"},
      {"rig camera width", [](json& j) { j["rig"]["camera"]["width"] = 64.5; }, "bad.json: rig.camera.width = 64.5 must be a whole number"},
      {"rig distortion", [](json& j) { j["rig"]["camera"]["distortion"] = {0, 0}; }, "bad.json: rig.camera.distortion = [0,0] must be 4 or 5 numbers"},
      {"unknown rig field", [](json& j) { j["rig"]["fov"] = 30; }, "bad.json: rig.fov is not a known field"},
      {"ambient range", [](json& j) { j["ambient_celsius"] = 300; }, "bad.json: ambient_celsius = 300 must be in [-50, 150]"},
      {"body part type", [](json& j) { j["body_part"] = json::array(); }, "bad.json: body_part = [] must be a non-empty string"},
      {"not an object", [](json& j) { j = json::array({1, 2}); }, "bad.json: the document = [1,2] must be a JSON object"},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.label);
    json j = base;
    c.mutate(j);
    const std::string what = errorOf(j);
    EXPECT_NE(what.find(c.expected), std::string::npos) << what;
  }
}

TEST_F(CaptureTest, UnreadableFilesAreInputErrors) {
  std::ofstream(dir / "broken.json") << "{ \"format\": ";
  try {
    loadCapture(dir / "broken.json", tube);
    FAIL() << "no error";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("broken.json: not valid JSON"), std::string::npos) << e.what();
  }
  EXPECT_THROW(loadCapture(dir / "absent.json", tube), InputError);
  // A rig view on a mesh without area cannot place its camera.
  try {
    loadCapture(write(base), mesh::TriangleMesh{});
    FAIL() << "no error";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("capture.json: rig: limb axis"), std::string::npos) << e.what();
  }
}


// A FLIR radiometric file as a view's image: no scale or offset, the camera's calibration converts
// it, and the view may override emissivity, distance and reflected temperature.
TEST_F(CaptureTest, AViewMayNameAFlirFileWithItsSceneOverrides) {
  FlirConstants c;  // the Duo Pro R's calibration (../shared/data/flir/frame_000000.txt)
  c.planck_r1 = 364058, c.planck_r2 = 1, c.planck_b = 1428, c.planck_f = 1, c.planck_o = -228;
  c.emissivity = 0.95, c.object_distance_m = 1, c.reflected_celsius = 20, c.atmospheric_celsius = 20, c.ir_window_celsius = 20;
  c.ir_window_transmission = 1, c.relative_humidity = 0.5;
  c.atmospheric_alpha1 = 0.006569, c.atmospheric_alpha2 = 0.01262, c.atmospheric_beta1 = -0.002276, c.atmospheric_beta2 = -0.00667;
  c.atmospheric_x = 1.9;
  c.camera_range_min_celsius = -25, c.camera_range_max_celsius = 135;
  // The skin field T_front as the camera would record it at emissivity 0.98 and 0.5 m.
  FlirConstants scene = c;
  scene.emissivity = 0.98, scene.object_distance_m = 0.5, scene.reflected_celsius = 23;
  const RadiometricModel model(scene, "scene");
  FlirRawImage raw{.width = 64, .height = 48, .values = {}, .encoding = "raw16", .byte_swapped = false};
  for (float t : T_front.celsius) raw.values.push_back(uint16_t(std::lround(model.raw(t))));
  {
    std::ofstream(dir / "T_front.fff", std::ios::binary) << encodeFff(raw, c, 24.0);
  }
  json j = base;
  j["T"]["views"][0] = {{"name", "front"}, {"image", "T_front.fff"}, {"camera", "T_front.yml"},
                        {"emissivity", 0.98}, {"distance_mm", 500}, {"reflected_celsius", 23}};
  const Capture capture = loadCapture(write(j), tube);
  const ThermalImage expected = flirCelsius(readFlirFile(dir / "T_front.fff"), {0.98, 500.0, 23.0});
  expectSameImage(capture.T[0].image, expected, 0);
  expectSameImage(capture.T[0].image, T_front, 0.1);  // a raw count is ~0.05 degC here

  json scaled = j;
  scaled["T"]["views"][0]["scale"] = 0.01;
  EXPECT_NE(errorOf(scaled).find("T.views[0].scale = 0.01 does not apply to the FLIR radiometric file T_front.fff"), std::string::npos)
      << errorOf(scaled);
  json png_emissivity = base;
  png_emissivity["T"]["views"][0]["emissivity"] = 0.98;
  EXPECT_NE(errorOf(png_emissivity).find("T.views[0].emissivity = 0.98 applies to FLIR radiometric files only"), std::string::npos)
      << errorOf(png_emissivity);
  json bad_emissivity = j;
  bad_emissivity["T"]["views"][0]["emissivity"] = 1.5;
  EXPECT_NE(errorOf(bad_emissivity).find("T.views[0].emissivity = 1.5 must be in [0, 1]"), std::string::npos) << errorOf(bad_emissivity);
}

}  // namespace
}  // namespace castforge::thermal
