#include "thermal/thermal_image.h"

#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <cstdint>
#include <fstream>
#include <limits>
#include <string>
#include <vector>

#include "core/error.h"
#include "support/test_support.h"

namespace castforge::thermal {
namespace {

namespace fs = std::filesystem;
constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

void writeBytes(const fs::path& path, const std::string& bytes) { std::ofstream(path, std::ios::binary) << bytes; }

std::string errorOf(const ImageSource& source) {
  try {
    readThermalImage(source);
  } catch (const InputError& e) {
    return e.what();
  }
  return "(no error)";
}

// A skin-like temperature field, 28 to 36 degC, different in every pixel.
ThermalImage skinImage(int w, int h) {
  ThermalImage img;
  img.width = w;
  img.height = h;
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) img.celsius.push_back(float(32 + 4 * std::sin(0.37 * x + 0.11 * y) + 0.001 * x));
  return img;
}

// A minimal PNG writer (stored deflate blocks), so the tests can make 8-bit grey and colour PNGs
// without an image library: the engine must read the former and refuse the latter.
uint32_t crc32(const std::string& data) {
  uint32_t crc = 0xFFFFFFFFu;
  for (unsigned char c : data) {
    crc ^= c;
    for (int k = 0; k < 8; ++k) crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));
  }
  return ~crc;
}
std::string bigEndian(uint32_t v) {
  return {char(v >> 24), char((v >> 16) & 0xFF), char((v >> 8) & 0xFF), char(v & 0xFF)};
}
std::string chunk(const std::string& type, const std::string& data) {
  return bigEndian(uint32_t(data.size())) + type + data + bigEndian(crc32(type + data));
}
std::string png8(int w, int h, int channels, const std::vector<uint8_t>& pixels) {
  std::string raw;
  for (int y = 0; y < h; ++y) {
    raw += char(0);  // filter: none
    raw.append(reinterpret_cast<const char*>(pixels.data()) + std::size_t(y) * std::size_t(w * channels), std::size_t(w * channels));
  }
  uint32_t a = 1, b = 0;
  for (unsigned char c : raw) {
    a = (a + c) % 65521;
    b = (b + a) % 65521;
  }
  std::string z = "\x78\x01";
  for (std::size_t pos = 0; pos < raw.size() || pos == 0; pos += 65535) {
    const std::size_t n = std::min<std::size_t>(65535, raw.size() - pos);
    const bool last = pos + n >= raw.size();
    z += char(last ? 1 : 0);
    z += char(n & 0xFF);
    z += char(n >> 8);
    z += char(~n & 0xFF);
    z += char((~n >> 8) & 0xFF);
    z += raw.substr(pos, n);
    if (last) break;
  }
  z += bigEndian((b << 16) | a);
  std::string ihdr = bigEndian(uint32_t(w)) + bigEndian(uint32_t(h));
  ihdr += char(8);                          // bit depth
  ihdr += char(channels == 1 ? 0 : 2);      // grey or RGB
  ihdr += std::string("\0\0\0", 3);         // compression, filter, interlace
  return std::string("\x89PNG\r\n\x1a\n", 8) + chunk("IHDR", ihdr) + chunk("IDAT", z) + chunk("IEND", "");
}

TEST(ThermalImage, SixteenBitPngRoundTripsWithinHalfAStep) {
  const fs::path dir = test::scratchDir("thermal_image_png16");
  const ThermalImage img = skinImage(37, 23);
  writeThermalImage(dir / "t.png", img, {.scale = 0.01, .offset = 0});
  const ThermalImage back = readThermalImage({.file = dir / "t.png", .scale = 0.01, .offset = 0});
  ASSERT_EQ(back.width, 37);
  ASSERT_EQ(back.height, 23);
  ASSERT_EQ(back.celsius.size(), img.celsius.size());
  for (std::size_t i = 0; i < img.celsius.size(); ++i) EXPECT_LE(std::abs(back.celsius[i] - img.celsius[i]), 0.005 + 1e-5) << i;
  EXPECT_EQ(back.invalidPixels(), 0u);
  // The file holds raw counts round(celsius / 0.01): another scale reads the same counts.
  const ThermalImage raw = readThermalImage({.file = dir / "t.png", .scale = 0.001, .offset = 0});
  EXPECT_NEAR(raw.at(5, 7), std::round(img.at(5, 7) / 0.01) * 0.001, 1e-6);
}

TEST(ThermalImage, KelvinOffsetIsAppliedAfterScaling) {
  const fs::path dir = test::scratchDir("thermal_image_kelvin");
  const ThermalImage img = skinImage(8, 5);
  writeThermalImage(dir / "k.png", img, {.scale = 0.04, .offset = -273.15});
  const ThermalImage back = readThermalImage({.file = dir / "k.png", .scale = 0.04, .offset = -273.15});
  for (std::size_t i = 0; i < img.celsius.size(); ++i) EXPECT_LE(std::abs(back.celsius[i] - img.celsius[i]), 0.02 + 1e-4);
}

TEST(ThermalImage, SixteenBitTiffRoundTrips) {
  const fs::path dir = test::scratchDir("thermal_image_tiff16");
  const ThermalImage img = skinImage(19, 11);
  for (const char* name : {"t.tif", "t.TIFF"}) {
    writeThermalImage(dir / name, img, {.scale = 0.01, .offset = -10});
    const ThermalImage back = readThermalImage({.file = dir / name, .scale = 0.01, .offset = -10});
    ASSERT_EQ(back.width, 19);
    ASSERT_EQ(back.height, 11);
    for (std::size_t i = 0; i < img.celsius.size(); ++i) EXPECT_LE(std::abs(back.celsius[i] - img.celsius[i]), 0.005 + 1e-5);
  }
}

TEST(ThermalImage, FloatTiffRoundTripsExactlyWithNaN) {
  const fs::path dir = test::scratchDir("thermal_image_float_tiff");
  ThermalImage img = skinImage(13, 9);
  img.celsius[3] = kNaN;
  img.celsius[50] = kNaN;
  img.celsius[7] = -49.5f;
  writeThermalImage(dir / "f.tiff", img, {.float_tiff = true});
  const ThermalImage back = readThermalImage({.file = dir / "f.tiff"});
  ASSERT_EQ(back.width, 13);
  ASSERT_EQ(back.height, 9);
  EXPECT_EQ(back.invalidPixels(), 2u);
  for (std::size_t i = 0; i < img.celsius.size(); ++i) {
    if (std::isnan(img.celsius[i]))
      EXPECT_TRUE(std::isnan(back.celsius[i])) << i;
    else
      EXPECT_EQ(back.celsius[i], img.celsius[i]) << i;
  }
  // Scale and offset apply to float images too (here degrees Fahrenheit-ish nonsense is out of range).
  const std::string what = errorOf({.file = dir / "f.tiff", .scale = 10});
  EXPECT_NE(what.find("outside [-50, 150]"), std::string::npos) << what;
  EXPECT_THROW(writeThermalImage(dir / "f.png", img, {.float_tiff = true}), InputError);
}

TEST(ThermalImage, CsvRoundTripsExactly) {
  const fs::path dir = test::scratchDir("thermal_image_csv_round_trip");
  ThermalImage img = skinImage(17, 6);
  img.celsius[0] = kNaN;
  img.celsius[20] = 1e-7f;
  img.celsius[21] = -0.0f;
  writeThermalImage(dir / "t.csv", img);
  const ThermalImage back = readThermalImage({.file = dir / "t.csv"});
  ASSERT_EQ(back.width, 17);
  ASSERT_EQ(back.height, 6);
  EXPECT_EQ(back.invalidPixels(), 1u);
  EXPECT_TRUE(std::isnan(back.celsius[0]));
  for (std::size_t i = 1; i < img.celsius.size(); ++i) EXPECT_EQ(back.celsius[i], img.celsius[i]) << i;
}

TEST(ThermalImage, CsvReadsHeaderNaNAndEverySeparator) {
  const fs::path dir = test::scratchDir("thermal_image_csv_read");
  writeBytes(dir / "comma.csv", "x0,x1,x2\r\n30.5,nan,31\r\n,32.25,NaN\r\n\r\n");
  const ThermalImage a = readThermalImage({.file = dir / "comma.csv"});
  ASSERT_EQ(a.width, 3);
  ASSERT_EQ(a.height, 2);
  EXPECT_EQ(a.at(0, 0), 30.5f);
  EXPECT_TRUE(std::isnan(a.at(1, 0)));
  EXPECT_EQ(a.at(2, 0), 31.0f);
  EXPECT_TRUE(std::isnan(a.at(0, 1)));
  EXPECT_EQ(a.at(1, 1), 32.25f);
  EXPECT_EQ(a.invalidPixels(), 3u);

  // Semicolons with decimal commas and a byte-order mark, as spreadsheet tools in many locales export.
  writeBytes(dir / "semi.csv", "\xEF\xBB\xBF" "34,5; 35,25 ;36\n\"33,0\";+20;-1,5\n");
  const ThermalImage b = readThermalImage({.file = dir / "semi.csv"});
  ASSERT_EQ(b.width, 3);
  ASSERT_EQ(b.height, 2);
  EXPECT_EQ(b.at(0, 0), 34.5f);
  EXPECT_EQ(b.at(1, 0), 35.25f);
  EXPECT_EQ(b.at(0, 1), 33.0f);
  EXPECT_EQ(b.at(1, 1), 20.0f);
  EXPECT_EQ(b.at(2, 1), -1.5f);

  // Tabs, and a trailing separator on every row (no extra column).
  writeBytes(dir / "tab.csv", "1\t2\t\n3\t4\t\n");
  const ThermalImage c = readThermalImage({.file = dir / "tab.csv"});
  ASSERT_EQ(c.width, 2);
  ASSERT_EQ(c.height, 2);
  EXPECT_EQ(c.at(1, 1), 4.0f);
  EXPECT_EQ(c.invalidPixels(), 0u);

  // Scale and offset apply to CSV values too.
  const ThermalImage k = readThermalImage({.file = dir / "tab.csv", .scale = 2, .offset = 10});
  EXPECT_EQ(k.at(1, 1), 18.0f);
}

TEST(ThermalImage, CsvErrorsNameTheLine) {
  const fs::path dir = test::scratchDir("thermal_image_csv_errors");
  writeBytes(dir / "ragged.csv", "a,b,c\n1,2,3\n4,5,6\n7,8\n");
  std::string what = errorOf({.file = dir / "ragged.csv"});
  EXPECT_NE(what.find("ragged.csv: line 4 has 2 values but line 2 has 3"), std::string::npos) << what;
  writeBytes(dir / "text.csv", "1,2\n3,warm\n");
  what = errorOf({.file = dir / "text.csv"});
  EXPECT_NE(what.find("text.csv: line 2, column 2: 'warm' is not a number"), std::string::npos) << what;
  writeBytes(dir / "empty.csv", "\n\n");
  EXPECT_NE(errorOf({.file = dir / "empty.csv"}).find("no rows"), std::string::npos);
  writeBytes(dir / "header_only.csv", "a,b\n");
  EXPECT_NE(errorOf({.file = dir / "header_only.csv"}).find("no data rows"), std::string::npos);
}

TEST(ThermalImage, WrongScaleIsARangeError) {
  const fs::path dir = test::scratchDir("thermal_image_range");
  writeThermalImage(dir / "t.png", skinImage(10, 10), {.scale = 0.01});
  const std::string what = errorOf({.file = dir / "t.png", .scale = 1});  // raw 2800..3600 read as degC
  EXPECT_NE(what.find("t.png: temperatures span 28"), std::string::npos) << what;
  EXPECT_NE(what.find("outside [-50, 150] degC"), std::string::npos) << what;
  EXPECT_NE(errorOf({.file = dir / "t.png", .scale = 0.01, .offset = -273.15}).find("temperatures span -24"), std::string::npos);
  EXPECT_NE(errorOf({.file = dir / "t.png", .scale = std::nan("")}).find("scale = nan must be finite"), std::string::npos);
  EXPECT_NE(errorOf({.file = dir / "t.png", .scale = 0}).find("scale = 0"), std::string::npos);
  EXPECT_NE(errorOf({.file = dir / "t.png", .scale = 0.01, .offset = INFINITY}).find("offset = inf"), std::string::npos);
}

TEST(ThermalImage, EightBitGreyIsReadAndColourIsRefused) {
  const fs::path dir = test::scratchDir("thermal_image_8bit");
  std::vector<uint8_t> grey = {0, 10, 200, 255, 1, 2};
  writeBytes(dir / "grey.png", png8(3, 2, 1, grey));
  const ThermalImage g = readThermalImage({.file = dir / "grey.png", .scale = 0.5, .offset = 20});
  ASSERT_EQ(g.width, 3);
  ASSERT_EQ(g.height, 2);
  EXPECT_EQ(g.at(0, 0), 20.0f);
  EXPECT_EQ(g.at(2, 0), 120.0f);
  EXPECT_EQ(g.at(0, 1), 147.5f);
  EXPECT_EQ(g.at(2, 1), 21.0f);

  std::vector<uint8_t> rgb(3 * 2 * 3, 100);
  writeBytes(dir / "colour.png", png8(3, 2, 3, rgb));
  const std::string what = errorOf({.file = dir / "colour.png", .scale = 0.1});
  EXPECT_NE(what.find("colour.png: colour image (3 channels)"), std::string::npos) << what;
}

TEST(ThermalImage, ReadRefusesMissingAndUnknownFiles) {
  const fs::path dir = test::scratchDir("thermal_image_missing");
  EXPECT_NE(errorOf({.file = dir / "none.png"}).find("none.png: image file does not exist"), std::string::npos);
  writeBytes(dir / "t.bmp", "xx");
  EXPECT_NE(errorOf({.file = dir / "t.bmp"}).find("unsupported image format '.bmp'"), std::string::npos);
  // .jpg and .fff are FLIR radiometric files (thermal/flir.h).
  writeBytes(dir / "t.jpg", "xx");
  EXPECT_NE(errorOf({.file = dir / "t.jpg"}).find("t.jpg: not a FLIR FFF record nor a radiometric JPEG"), std::string::npos)
      << errorOf({.file = dir / "t.jpg"});
  writeBytes(dir / "junk.png", "this is not a png");
  EXPECT_NE(errorOf({.file = dir / "junk.png"}).find("junk.png: not a readable PNG or TIFF image"), std::string::npos);
}

TEST(ThermalImage, WriteRefusesWhatSixteenBitsCannotHold) {
  const fs::path dir = test::scratchDir("thermal_image_write_errors");
  ThermalImage img = skinImage(4, 3);
  img.celsius[5] = kNaN;
  auto message = [&](const fs::path& p, const ThermalImage& i, const ImageWriteOptions& o) {
    try {
      writeThermalImage(p, i, o);
    } catch (const InputError& e) {
      return std::string(e.what());
    }
    return std::string("(no error)");
  };
  EXPECT_NE(message(dir / "nan.png", img, {}).find("pixel (1, 1) is nan"), std::string::npos);
  EXPECT_FALSE(fs::exists(dir / "nan.png"));
  img.celsius[5] = 30;
  EXPECT_NE(message(dir / "neg.png", img, {.scale = 0.01, .offset = 40}).find("outside 0..65535"), std::string::npos);
  EXPECT_NE(message(dir / "big.png", img, {.scale = 0.0001}).find("outside 0..65535"), std::string::npos);
  ThermalImage wrong = img;
  wrong.celsius.pop_back();
  EXPECT_NE(message(dir / "w.png", wrong, {}).find("is 4x3 but has 11 values"), std::string::npos);
  EXPECT_NE(message(dir / "w.bmp", img, {}).find("unsupported image format '.bmp'"), std::string::npos);
}

}  // namespace
}  // namespace castforge::thermal
