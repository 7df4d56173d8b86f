#include "thermal/flir.h"

#include <gtest/gtest.h>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <fstream>
#include <map>
#include <random>
#include <regex>
#include <sstream>
#include <string>

#include "core/error.h"
#include "support/test_support.h"

namespace castforge::thermal {
namespace {

namespace fs = std::filesystem;

std::string sharedFlir(const char* name) {
  auto dir = test::sharedDataDir();
  return dir ? (*dir / "flir" / name).string() : std::string();
}

#define SKIP_WITHOUT_FLIR()                                                                                        \
  CASTFORGE_SKIP_WITHOUT_SHARED_DATA();                                                                            \
  if (!fs::exists(sharedFlir("frame_000000.fff"))) GTEST_SKIP() << "../shared/data/flir is absent; skipping"

std::string errorOf(std::string_view bytes) {
  try {
    parseFlir(bytes, "test.fff");
  } catch (const InputError& e) {
    return e.what();
  }
  return "(no error)";
}

// exiftool's reading of the shared frame (frame_000000.txt): "Name   : value unit" per line.
std::map<std::string, std::string> exiftoolText(const std::string& path) {
  std::map<std::string, std::string> out;
  std::ifstream in(path);
  std::string line;
  while (std::getline(in, line)) {
    const auto colon = line.find(':');
    if (colon == std::string::npos) continue;
    std::string key = line.substr(0, colon), value = line.substr(colon + 1);
    while (!key.empty() && key.back() == ' ') key.pop_back();
    while (!value.empty() && value.front() == ' ') value.erase(0, 1);
    out[key] = value;
  }
  return out;
}
double leadingNumber(const std::string& s) { return std::stod(s); }

// The standard raw-to-temperature formula written out independently of the engine, in long double,
// as the Thermimage package's raw2temp states it (ATemp, RTemp, IRWTemp in degC, RH in percent, OD in m).
long double raw2temp(long double raw, const FlirConstants& c) {
  const long double E = c.emissivity, OD = c.object_distance_m, RTemp = c.reflected_celsius, ATemp = c.atmospheric_celsius,
                    IRWTemp = c.ir_window_celsius, IRT = c.ir_window_transmission, RH = c.relative_humidity * 100, PR1 = c.planck_r1,
                    PB = c.planck_b, PF = c.planck_f, PO = c.planck_o, PR2 = c.planck_r2, ATA1 = c.atmospheric_alpha1,
                    ATA2 = c.atmospheric_alpha2, ATB1 = c.atmospheric_beta1, ATB2 = c.atmospheric_beta2, ATX = c.atmospheric_x;
  const long double emiss_wind = 1 - IRT, refl_wind = 0;
  const long double h2o = (RH / 100) * expl(1.5587L + 0.06939L * ATemp - 0.00027816L * ATemp * ATemp + 0.00000068455L * ATemp * ATemp * ATemp);
  const long double tau1 = ATX * expl(-sqrtl(OD / 2) * (ATA1 + ATB1 * sqrtl(h2o))) + (1 - ATX) * expl(-sqrtl(OD / 2) * (ATA2 + ATB2 * sqrtl(h2o)));
  const long double tau2 = tau1;
  const long double raw_refl1 = PR1 / (PR2 * (expl(PB / (RTemp + 273.15L)) - PF)) - PO;
  const long double raw_refl1_attn = (1 - E) / E * raw_refl1;
  const long double raw_atm1 = PR1 / (PR2 * (expl(PB / (ATemp + 273.15L)) - PF)) - PO;
  const long double raw_atm1_attn = (1 - tau1) / E / tau1 * raw_atm1;
  const long double raw_wind = PR1 / (PR2 * (expl(PB / (IRWTemp + 273.15L)) - PF)) - PO;
  const long double raw_wind_attn = emiss_wind / E / tau1 / IRT * raw_wind;
  const long double raw_refl2 = raw_refl1;
  const long double raw_refl2_attn = refl_wind / E / tau1 / IRT / tau2 * raw_refl2;
  const long double raw_atm2 = raw_atm1;
  const long double raw_atm2_attn = (1 - tau2) / E / tau1 / IRT / tau2 * raw_atm2;
  const long double raw_obj = raw / E / tau1 / IRT / tau2 - raw_atm1_attn - raw_atm2_attn - raw_wind_attn - raw_refl1_attn - raw_refl2_attn;
  return PB / logl(PR1 / (PR2 * (raw_obj + PO)) + PF) - 273.15L;
}

std::string smallJpeg() {
  cv::Mat picture(24, 32, CV_8UC3, cv::Scalar(40, 120, 200));
  std::vector<uchar> bytes;
  cv::imencode(".jpg", picture, bytes);
  return std::string(bytes.begin(), bytes.end());
}

TEST(FlirFile, reads_every_constant_of_the_shared_frame_as_exiftool_does) {
  SKIP_WITHOUT_FLIR();
  const FlirFile f = readFlirFile(sharedFlir("frame_000000.fff"));
  const auto ex = exiftoolText(sharedFlir("frame_000000.txt"));
  const FlirConstants& c = f.constants;
  EXPECT_EQ(f.container, "fff");
  EXPECT_EQ(f.creator_software, ex.at("Creator Software"));
  EXPECT_EQ(f.camera_model, ex.at("Camera Model"));
  EXPECT_EQ(f.camera_serial, ex.at("Camera Serial Number"));
  EXPECT_EQ(f.raw.width, std::stoi(ex.at("Raw Thermal Image Width")));
  EXPECT_EQ(f.raw.height, std::stoi(ex.at("Raw Thermal Image Height")));
  EXPECT_EQ(f.raw.encoding, "raw16");  // exiftool calls a bare 16-bit raster "TIFF" (it wraps one around it)
  // exiftool prints each value to its own precision; compare to that precision.
  EXPECT_NEAR(c.emissivity, leadingNumber(ex.at("Emissivity")), 0.005);
  EXPECT_NEAR(c.object_distance_m, leadingNumber(ex.at("Object Distance")), 0.005);
  EXPECT_NEAR(c.reflected_celsius, leadingNumber(ex.at("Reflected Apparent Temperature")), 0.05);
  EXPECT_NEAR(c.atmospheric_celsius, leadingNumber(ex.at("Atmospheric Temperature")), 0.05);
  EXPECT_NEAR(c.ir_window_celsius, leadingNumber(ex.at("IR Window Temperature")), 0.05);
  EXPECT_NEAR(c.ir_window_transmission, leadingNumber(ex.at("IR Window Transmission")), 0.005);
  EXPECT_NEAR(c.relative_humidity * 100, leadingNumber(ex.at("Relative Humidity")), 0.05);
  EXPECT_NEAR(c.planck_r1, leadingNumber(ex.at("Planck R1")), 0.5);
  EXPECT_NEAR(c.planck_r2, leadingNumber(ex.at("Planck R2")), 1e-6);
  EXPECT_NEAR(c.planck_b, leadingNumber(ex.at("Planck B")), 0.5);
  EXPECT_NEAR(c.planck_f, leadingNumber(ex.at("Planck F")), 1e-6);
  EXPECT_EQ(c.planck_o, leadingNumber(ex.at("Planck O")));
  EXPECT_NEAR(c.atmospheric_alpha1, leadingNumber(ex.at("Atmospheric Trans Alpha 1")), 5e-7);
  EXPECT_NEAR(c.atmospheric_alpha2, leadingNumber(ex.at("Atmospheric Trans Alpha 2")), 5e-7);
  EXPECT_NEAR(c.atmospheric_beta1, leadingNumber(ex.at("Atmospheric Trans Beta 1")), 5e-7);
  EXPECT_NEAR(c.atmospheric_beta2, leadingNumber(ex.at("Atmospheric Trans Beta 2")), 5e-7);
  EXPECT_NEAR(c.atmospheric_x, leadingNumber(ex.at("Atmospheric Trans X")), 5e-7);
  EXPECT_NEAR(c.camera_range_max_celsius, leadingNumber(ex.at("Camera Temperature Range Max")), 0.05);
  EXPECT_NEAR(c.camera_range_min_celsius, leadingNumber(ex.at("Camera Temperature Range Min")), 0.05);
  EXPECT_NEAR(f.field_of_view_deg, leadingNumber(ex.at("Field Of View")), 0.05);
  EXPECT_EQ(f.raw_value_median, 2681);
  EXPECT_EQ(f.raw_value_range, 116);
  EXPECT_EQ(f.raw_value_median, std::stoi(ex.at("Raw Value Median")));
  EXPECT_EQ(f.raw_value_range, std::stoi(ex.at("Raw Value Range")));
  EXPECT_TRUE(f.visible_image.empty());
}

TEST(FlirFile, temperatures_equal_an_independent_evaluation_of_the_radiometric_formula) {
  SKIP_WITHOUT_FLIR();
  for (const char* name : {"frame_000000.fff", "frame_000000_le.fff"}) {
    SCOPED_TRACE(name);
    const FlirFile f = readFlirFile(sharedFlir(name));
    for (const RadiometricOverrides& o : {RadiometricOverrides{}, RadiometricOverrides{0.98, 450.0, 23.0}}) {
      const ThermalImage img = flirCelsius(f, o);
      const FlirConstants c = applyOverrides(f.constants, o, name);
      ASSERT_EQ(img.celsius.size(), f.raw.values.size());
      double worst = 0;
      for (std::size_t i = 0; i < img.celsius.size(); i += 7)
        worst = std::max(worst, double(std::fabs((long double)img.celsius[i] - raw2temp(f.raw.values[i], c))));
      EXPECT_LT(worst, 0.01);
      // The model's inverse gives the raw count back.
      const RadiometricModel model(c, name);
      EXPECT_NEAR(model.raw(model.celsius(f.raw.values[0])), f.raw.values[0], 1e-6);
    }
  }
  // Skin at the clinical emissivity reads warmer than at the camera's default 0.94 (less reflection assumed).
  const FlirFile f = readFlirFile(sharedFlir("frame_000000.fff"));
  const double at_default = flirCelsius(f).celsius[1000], at_skin = flirCelsius(f, {.emissivity = 0.98}).celsius[1000];
  // This outdoor scene (12 degC) is colder than its 20 degC surroundings: at a higher emissivity less
  // of the signal is taken for reflected warmth, so the object reads warmer.
  EXPECT_GT(at_skin, at_default);
}

TEST(FlirFile, reads_the_little_endian_variant_and_byte_swapped_png_raw_data_alike) {
  SKIP_WITHOUT_FLIR();
  const FlirFile le = readFlirFile(sharedFlir("frame_000000_le.fff"));
  EXPECT_EQ(le.creator_software, "ResearchIR");
  EXPECT_EQ(le.raw.width, 320);
  EXPECT_EQ(le.raw.height, 240);
  EXPECT_EQ(le.camera_model, "FLIR T420 (with SC");
  EXPECT_NEAR(le.constants.planck_r1, 16125.788, 1e-3);
  EXPECT_NEAR(le.constants.planck_r2, 0.0109034, 1e-6);
  EXPECT_EQ(le.constants.planck_o, -5588);
  EXPECT_NEAR(le.constants.emissivity, 0.95, 1e-6);
  EXPECT_EQ(le.raw_value_median, 18044);
  const FlirStatistics s = flirStatistics(le, flirCelsius(le));
  EXPECT_GT(s.celsius_min, 15);  // an indoor scene
  EXPECT_LT(s.celsius_max, 45);

  // The same pixels as a byte-swapped 16-bit PNG (as cameras store it) and as a standard one: both read alike.
  const FlirFile f = readFlirFile(sharedFlir("frame_000000.fff"));
  const FlirFile from_png = parseFlir(encodeFff(f.raw, f.constants, f.field_of_view_deg, {.png = true}), "swapped.fff");
  EXPECT_EQ(from_png.raw.encoding, "png");
  EXPECT_TRUE(from_png.raw.byte_swapped);
  EXPECT_EQ(from_png.raw.values, f.raw.values);
  // A standard-order PNG: swap the pixels first so that the writer's swap undoes it.
  FlirRawImage pre_swapped = f.raw;
  for (auto& v : pre_swapped.values) v = uint16_t(v << 8 | v >> 8);
  const FlirFile standard = parseFlir(encodeFff(pre_swapped, f.constants, f.field_of_view_deg, {.png = true}), "standard.fff");
  EXPECT_FALSE(standard.raw.byte_swapped);
  EXPECT_EQ(standard.raw.values, f.raw.values);
  EXPECT_EQ(flirCelsius(from_png).celsius, flirCelsius(f).celsius);
}

TEST(FlirFile, a_radiometric_jpeg_reassembles_its_app1_segments_in_order) {
  SKIP_WITHOUT_FLIR();
  const std::string fff = test::readFile(sharedFlir("frame_000000.fff"));
  const FlirFile direct = parseFlir(fff, "frame.fff");
  const std::string jpeg = wrapFffInJpeg(fff, smallJpeg(), 60000);  // 11 segments
  EXPECT_TRUE(looksLikeFlir(jpeg));
  const FlirFile f = parseFlir(jpeg, "frame.jpg");
  EXPECT_EQ(f.container, "jpeg");
  EXPECT_EQ(f.raw.values, direct.raw.values);
  EXPECT_EQ(f.constants.planck_r1, direct.constants.planck_r1);
  EXPECT_EQ(f.raw_value_median, 2681);

  // An embedded visible-light picture (record 0x0e) is kept with its size.
  const std::string picture = smallJpeg();
  const FlirFile with_visible = parseFlir(
      wrapFffInJpeg(encodeFff(direct.raw, direct.constants, 45, {.png = false, .camera_model = "x", .visible_image = picture,
                                                                 .visible_width = 32, .visible_height = 24}),
                    smallJpeg()),
      "visible.jpg");
  EXPECT_EQ(with_visible.visible_image, picture);
  EXPECT_EQ(with_visible.visible_width, 32);
  EXPECT_EQ(with_visible.visible_height, 24);
  EXPECT_EQ(with_visible.raw.values, direct.raw.values);
  EXPECT_NEAR(with_visible.field_of_view_deg, 45, 1e-9);

  // Segments stored out of order are put back in order by their index.
  std::vector<std::string> segments;
  std::size_t pos = 2;
  while (pos + 4 < jpeg.size() && uint8_t(jpeg[pos + 1]) == 0xe1) {
    const std::size_t len = std::size_t(uint8_t(jpeg[pos + 2])) << 8 | uint8_t(jpeg[pos + 3]);
    segments.push_back(jpeg.substr(pos, len + 2));
    pos += len + 2;
  }
  ASSERT_EQ(segments.size(), 11u);
  const std::string rest = jpeg.substr(pos);
  std::string shuffled = "\xff\xd8";
  for (std::size_t i = segments.size(); i-- > 0;) shuffled += segments[i];
  EXPECT_EQ(parseFlir(shuffled + rest, "reversed.jpg").raw.values, direct.raw.values);
  // One missing: named.
  std::string missing = "\xff\xd8";
  for (std::size_t i = 0; i < segments.size(); ++i)
    if (i != 4) missing += segments[i];
  EXPECT_NE(errorOf(missing + rest).find("APP1 FLIR segment 4 of 0..10 is missing"), std::string::npos) << errorOf(missing + rest);
  EXPECT_NE(errorOf(smallJpeg()).find("ordinary photo"), std::string::npos);
}

TEST(FlirFile, bad_files_are_input_errors_naming_the_file_and_the_field) {
  SKIP_WITHOUT_FLIR();
  const std::string fff = test::readFile(sharedFlir("frame_000000.fff"));
  EXPECT_NE(errorOf("GIF89a....").find("test.fff: not a FLIR FFF record nor a radiometric JPEG"), std::string::npos);
  EXPECT_NE(errorOf(fff.substr(0, 50)).find("FFF header"), std::string::npos) << errorOf(fff.substr(0, 50));
  EXPECT_NE(errorOf(fff.substr(0, 300000)).find("past the end"), std::string::npos) << errorOf(fff.substr(0, 300000));

  // Directory entry 1 (the camera info) blanked: no calibration.
  std::string no_info = fff;
  std::fill(no_info.begin() + 0x60, no_info.begin() + 0x80, '\0');
  EXPECT_NE(errorOf(no_info).find("no camera info record"), std::string::npos) << errorOf(no_info);

  // PlanckR2 = 0 (float at camera info + 0x30c, little-endian record).
  const std::size_t info = 0xa0220;
  std::string r2 = fff;
  std::fill(r2.begin() + std::ptrdiff_t(info + 0x30c), r2.begin() + std::ptrdiff_t(info + 0x310), '\0');
  const FlirFile bad_r2 = parseFlir(r2, "r2.fff");
  try {
    flirCelsius(bad_r2);
    ADD_FAILURE() << "PlanckR2 = 0 accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("r2.fff: PlanckR2 = 0 must not be 0"), std::string::npos) << e.what();
  }

  // A raw value whose logarithm's argument is not > 1: pixel (3, 0) set to 0 counts (PlanckO = -228).
  std::string dead = fff;
  dead[0x220 + 6] = 0;
  dead[0x220 + 7] = 0;
  try {
    flirCelsius(parseFlir(dead, "dead.fff"));
    ADD_FAILURE() << "raw value 0 accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("raw value 0 at pixel (3, 0) has no temperature"), std::string::npos) << e.what();
  }

  // The raw header says 641 pixels wide: the record's size disagrees.
  std::string wide = fff;
  wide[0x200 + 2] = char(0x81);
  EXPECT_NE(errorOf(wide).find("raw thermal image is 641x512"), std::string::npos) << errorOf(wide);
}

// Issue 29's fuzz test: 1000 mutations of the shared frame (bytes flipped, truncated at random
// offsets, record lengths enlarged); each must end in a result or an InputError within 1 s.
TEST(FlirFile, a_thousand_mutations_of_the_shared_frame_never_crash_or_hang) {
  SKIP_WITHOUT_FLIR();
  const std::string fff = test::readFile(sharedFlir("frame_000000.fff"));
  // Half the runs mutate the FFF, half a radiometric JPEG holding it with its raw data as PNG.
  const FlirFile original = parseFlir(fff, "frame.fff");
  const std::string png_jpeg = wrapFffInJpeg(encodeFff(original.raw, original.constants, 45, {.png = true}), smallJpeg());
  std::mt19937_64 rng(29);
  int parsed = 0, refused = 0;
  double slowest = 0;
  for (int run = 0; run < 1000; ++run) {
    std::string bytes = run % 2 ? png_jpeg : fff;
    const int kind = int(rng() % 3);
    if (kind == 0) {  // flip 1 to 16 bytes, half of them in the first 4 KB where the headers are
      const int flips = 1 + int(rng() % 16);
      for (int k = 0; k < flips; ++k) {
        const std::size_t at = (k % 2 ? rng() % 4096 : rng()) % bytes.size();
        bytes[at] = char(bytes[at] ^ char(1 + rng() % 255));
      }
    } else if (kind == 1) {  // truncated at a random offset
      bytes.resize(rng() % bytes.size());
    } else {  // a length field enlarged: a directory entry's (FFF) or a segment's (JPEG)
      if (run % 2 == 0) {
        const std::size_t entry = 0x40 + 32 * (rng() % 3) + 16;
        const uint32_t grow = uint32_t(1 + rng() % 0x7fffffff);
        for (int b = 0; b < 4; ++b) bytes[entry + std::size_t(b)] = char(grow >> (24 - 8 * b));
      } else {
        const std::size_t segment = 2 + (rng() % 3) * (65000 + 12);
        if (segment + 4 < bytes.size()) bytes[segment + 2] = char(0xff), bytes[segment + 3] = char(rng() % 256);
      }
    }
    const auto t0 = std::chrono::steady_clock::now();
    try {
      const FlirFile f = parseFlir(bytes, "fuzz");
      const ThermalImage img = flirCelsius(f);
      EXPECT_EQ(img.celsius.size(), std::size_t(f.raw.width) * std::size_t(f.raw.height));
      ++parsed;
    } catch (const InputError&) {
      ++refused;
    }
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    slowest = std::max(slowest, s);
    ASSERT_LT(s, 1.0) << "run " << run << " took " << s << " s";
  }
  std::printf("1000 mutations: %d read, %d refused with an InputError; slowest %.3f s\n", parsed, refused, slowest);
  EXPECT_EQ(parsed + refused, 1000);
  EXPECT_GT(refused, 100);
  EXPECT_GT(parsed, 100);  // flipped pixel bytes still read
}

}  // namespace
}  // namespace castforge::thermal
