#pragma once
// @brief Radiometric thermal images: a grid of temperatures in degrees Celsius, as thermal cameras'
// desktop tools export them.
//
//   auto img = castforge::thermal::readThermalImage({.file = "front_T.png", .scale = 0.01, .offset = -273.15});
//   float t = img.at(320, 240);  // degC; NaN where the image has no data
//
// Formats: 16-bit (or 8-bit) PNG / TIFF with celsius = raw * scale + offset; 32-bit float TIFF in
// degC (scale and offset applied too, default 1 and 0); CSV: one image row per line, values in degC
// separated by commas, semicolons or tabs (a non-numeric first line is taken as a header and
// skipped; empty cells and "nan" are no data; with semicolons or tabs a ',' is a decimal comma;
// scale and offset applied too); FLIR radiometric JPEG (.jpg/.jpeg) and FFF (.fff) files, converted
// by the camera's own calibration (thermal/flir.h; scale and offset not used). See
// docs/capture-format.md.

#include <cmath>
#include <cstddef>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

namespace castforge::thermal {

struct ThermalImage {
  int width = 0, height = 0;
  std::vector<float> celsius;  ///< width * height, row-major from the top-left pixel; NaN = no data

  float at(int x, int y) const { return celsius[std::size_t(y) * std::size_t(width) + std::size_t(x)]; }
  std::size_t invalidPixels() const;  ///< NaN count
};

/// Per-view overrides of the scene parameters a FLIR camera stored (capture.json's `emissivity`,
/// `distance_mm`, `reflected_celsius`). Skin's clinical emissivity is 0.98; many cameras keep 0.95.
struct RadiometricOverrides {
  std::optional<double> emissivity{};
  std::optional<double> distance_mm{};
  std::optional<double> reflected_celsius{};
  bool any() const { return emissivity || distance_mm || reflected_celsius; }
};

struct ImageSource {
  std::filesystem::path file;
  double scale = 1.0;   ///< degC per raw unit (integer images); also applied to float images
  double offset = 0.0;  ///< degC added after scaling (e.g. -273.15 for images in kelvin)
  /// FLIR radiometric files only (scale and offset do not apply to them): thermal/flir.h.
  RadiometricOverrides radiometric{};
};

/// Throws InputError naming the file: missing, unreadable, not an image/CSV, colour (3-channel)
/// image, ragged CSV rows, non-finite scale/offset. Values outside [-50, 150] degC after scaling are
/// an InputError too (a wrong scale/offset), naming the range found.
ThermalImage readThermalImage(const ImageSource& source);

/// Writes a 16-bit PNG or TIFF with raw = round((celsius - offset) / scale) (every pixel must be
/// finite and in range, else InputError), a 32-bit float TIFF (.tif/.tiff with float_tiff = true; NaN
/// kept), or CSV (.csv; NaN written as "nan"), through writeFileAtomically.
struct ImageWriteOptions {
  double scale = 0.01;   ///< for 16-bit output
  double offset = 0.0;
  bool float_tiff = false;
};
void writeThermalImage(const std::filesystem::path& path, const ThermalImage& image, const ImageWriteOptions& options = {});

}  // namespace castforge::thermal
