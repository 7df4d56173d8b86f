#pragma once
// @brief FLIR radiometric files: the FFF record (bare `.fff`, or split across the APP1 "FLIR"
// segments of a radiometric JPEG), its raw thermal image, the camera's calibration and the scene
// parameters, and the standard radiometric model that turns raw values into degrees Celsius.
//
//   castforge::thermal::FlirFile f = castforge::thermal::readFlirFile("IR_0042.jpg");
//   castforge::thermal::ThermalImage img = castforge::thermal::flirCelsius(f, {.emissivity = 0.98});
//
// The layout is the one exiftool documents (Image::ExifTool::FLIR): a 64-byte header ("FFF\0" or
// "AFF\0", creator, version 100..199 in the file's byte order, directory offset and entry count),
// 32-byte directory entries (type, subtype, version, id, offset, length), and records whose first
// int16 tells their own byte order (a value >= 0x100 means the other order). Types read: 0x01 raw
// data (16-bit pixels, or a PNG / TIFF), 0x20 camera info, 0x0e embedded visible image. A 16-bit PNG
// inside the record is stored byte-swapped by most cameras; castforge decides per file (see
// FlirRawImage::byte_swapped). See docs/thermal.md, "FLIR radiometric files".

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "thermal/thermal_image.h"

namespace castforge::thermal {

/// The camera-info record's constants (exiftool's names; temperatures converted to degC).
struct FlirConstants {
  double planck_r1 = 0, planck_r2 = 0, planck_b = 0, planck_f = 0, planck_o = 0;
  double emissivity = 0;
  double object_distance_m = 0;
  double reflected_celsius = 0;    ///< reflected apparent temperature
  double atmospheric_celsius = 0;
  double ir_window_celsius = 0;
  double ir_window_transmission = 1;
  double relative_humidity = 0;    ///< fraction 0..1 (the record stores a fraction; > 2 is read as percent)
  double atmospheric_alpha1 = 0, atmospheric_alpha2 = 0, atmospheric_beta1 = 0, atmospheric_beta2 = 0, atmospheric_x = 0;
  double camera_range_min_celsius = 0, camera_range_max_celsius = 0;
};

struct FlirRawImage {
  int width = 0, height = 0;
  std::vector<uint16_t> values;  ///< width * height raw counts, row-major from the top-left pixel
  std::string encoding;          ///< "raw16", "png" or "tiff": how the record stored the pixels
  /// PNG only: the pixels were byte-swapped against the PNG standard. Decided by the smoother of the
  /// two readings (total variation between neighbours: a swapped reading moves the noisy low byte
  /// into the high one), ties broken by the record's RawValueMedian, then swapped (most cameras).
  bool byte_swapped = false;
};

struct FlirFile {
  std::string source;              ///< the file name, for messages
  std::string container;           ///< "fff" or "jpeg" (radiometric JPEG)
  std::string creator_software;    ///< the FFF header's creator field, e.g. "FLIR", "ResearchIR"
  std::string camera_model, camera_serial, lens_model;
  FlirConstants constants;
  double field_of_view_deg = 0;    ///< horizontal field of view of the thermal image; 0 = not recorded
  int raw_value_median = 0;        ///< the camera's RawValueMedian / RawValueRange fields (0 = absent)
  int raw_value_range = 0;
  FlirRawImage raw;
  /// The embedded visible-light image (record 0x0e) as stored (JPEG or PNG bytes), empty when absent.
  std::string visible_image;
  int visible_width = 0, visible_height = 0;
};

/// True when the bytes start like an FFF record or a JPEG holding an APP1 "FLIR" segment.
bool looksLikeFlir(std::string_view bytes);
/// True when the file's first bytes do (false for unreadable files).
bool isFlirFile(const std::filesystem::path& path);

/// Parses a bare FFF record or a radiometric JPEG. Throws InputError naming `source` and the field
/// for every defect: wrong magic, truncated or overlapping records, a missing raw image or camera-info
/// record, segments of a JPEG missing or repeated, an image size that disagrees with the header,
/// non-finite or impossible constants (PlanckR2 = 0, PlanckB <= 0, emissivity outside (0, 1]).
FlirFile parseFlir(std::string_view bytes, const std::string& source);
FlirFile readFlirFile(const std::filesystem::path& path);

/// The standard radiometric model (as FLIR's tools, exiftool's forum formula and the Thermimage
/// package evaluate it): the atmosphere's transmission over half the object distance on each side of
/// the IR window, from the humidity's water content; the reflected, atmospheric and window radiance
/// removed from the raw signal; then inverse Planck:
///   T = B / ln(R1 / (R2 (raw_obj + O)) + F) - 273.15.
class RadiometricModel {
 public:
  /// Throws InputError (naming `source` and the constant) for constants the model cannot use.
  RadiometricModel(const FlirConstants& constants, const std::string& source);
  /// degC of one raw count; NaN where the logarithm's argument is not > 1 (no physical temperature).
  double celsius(double raw) const;
  /// The raw count an object at `celsius` gives (the model's inverse): for tests and synthetic files.
  double raw(double celsius) const;
  /// Atmospheric transmission over the whole object distance (tau1 * tau2).
  double transmission() const { return tau1_ * tau2_; }

 private:
  double radiance(double celsius) const;  // Planck raw units
  FlirConstants c_;
  double tau1_ = 1, tau2_ = 1;
  double subtracted_ = 0;  // the reflected, atmospheric and window terms, raw units
  double gain_ = 1;        // 1 / (E tau1 IRT tau2)
};

/// The constants with the overrides applied (each checked: emissivity in (0, 1], distance >= 0 and
/// finite, reflected temperature in [-100, 500] degC); InputError names `source` and the field.
FlirConstants applyOverrides(FlirConstants constants, const RadiometricOverrides& overrides, const std::string& source);

/// The raw image in degC by RadiometricModel. A pixel whose raw value has no physical temperature is
/// an InputError naming the file, the pixel and the raw value.
ThermalImage flirCelsius(const FlirFile& file, const RadiometricOverrides& overrides = {});

/// What `castforge thermal-info` prints beside the constants: the raw image's range and median and
/// the temperatures' range and mean (over every pixel).
struct FlirStatistics {
  int raw_min = 0, raw_median = 0, raw_max = 0;
  double celsius_min = 0, celsius_mean = 0, celsius_max = 0;
};
FlirStatistics flirStatistics(const FlirFile& file, const ThermalImage& celsius);

/// Writes a bare FFF record (big-endian header, little-endian records as the Duo Pro R writes them)
/// with the raw image as 16-bit pixels or, with `png`, as a byte-swapped 16-bit PNG, and the camera
/// info: for synthetic FLIR captures and tests.
struct FlirWriteOptions {
  bool png = false;
  std::string camera_model = "castforge synthetic";
  std::string visible_image;  ///< an encoded JPEG or PNG stored as the embedded visible image (record 0x0e); empty: none
  int visible_width = 0, visible_height = 0;
};
std::string encodeFff(const FlirRawImage& raw, const FlirConstants& constants, double field_of_view_deg,
                      const FlirWriteOptions& options = {});
/// Wraps an FFF record into a radiometric JPEG: `jpeg` (any baseline JPEG, e.g. the visible picture)
/// with the record split across APP1 "FLIR" segments of at most `segment_bytes` each.
std::string wrapFffInJpeg(std::string_view fff, std::string_view jpeg, std::size_t segment_bytes = 65000);

}  // namespace castforge::thermal
