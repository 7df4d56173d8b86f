#include "thermal/thermal_image.h"

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <fstream>
#include <iterator>
#include <limits>
#include <sstream>
#include <string>
#include <string_view>
#include <vector>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/text.h"
#include "thermal/flir.h"

namespace castforge::thermal {

namespace {

constexpr double kMinCelsius = -50, kMaxCelsius = 150;

std::string readBytes(const std::filesystem::path& path) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) throw InputError(path.string() + ": image file does not exist");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path.string() + ": cannot open image file");
  std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (in.bad()) throw InputError(path.string() + ": cannot read image file");
  return bytes;
}

std::string_view trim(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t' || s.front() == '\r')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t' || s.back() == '\r')) s.remove_suffix(1);
  return s;
}

struct Cell {
  enum Kind { kNumber, kEmpty, kNan, kText } kind;
  double value;
};

// Cells may be quoted, and with ';' or tab as the separator a ',' is a decimal comma (the export of
// thermal tools in many locales).
Cell parseCell(std::string_view text, bool decimal_comma) {
  std::string_view s = trim(text);
  if (s.size() >= 2 && s.front() == '"' && s.back() == '"') s = trim(s.substr(1, s.size() - 2));
  if (s.empty()) return {Cell::kEmpty, std::numeric_limits<double>::quiet_NaN()};
  if (s.size() <= 4) {
    std::string lower(s);
    std::transform(lower.begin(), lower.end(), lower.begin(), [](unsigned char c) { return char(std::tolower(c)); });
    if (lower == "nan" || lower == "-nan" || lower == "+nan") return {Cell::kNan, std::numeric_limits<double>::quiet_NaN()};
  }
  std::string t(s);
  if (decimal_comma) std::replace(t.begin(), t.end(), ',', '.');
  const char* begin = t.data();
  if (*begin == '+') ++begin;
  double v = 0;
  const auto [end, ec] = std::from_chars(begin, t.data() + t.size(), v);
  if (ec != std::errc() || end != t.data() + t.size()) return {Cell::kText, 0};
  return {Cell::kNumber, v};
}

std::vector<std::string_view> splitCells(std::string_view line, char delimiter) {
  std::vector<std::string_view> cells;
  if (delimiter == 0) {
    cells.push_back(line);
    return cells;
  }
  std::size_t start = 0;
  while (true) {
    const std::size_t pos = line.find(delimiter, start);
    if (pos == std::string_view::npos) {
      cells.push_back(line.substr(start));
      break;
    }
    cells.push_back(line.substr(start, pos - start));
    start = pos + 1;
  }
  return cells;
}

ThermalImage readCsv(const std::filesystem::path& path) {
  const std::string file = path.string();
  std::string text = readBytes(path);
  if (text.starts_with("\xEF\xBB\xBF")) text.erase(0, 3);  // UTF-8 byte-order mark from spreadsheet tools

  std::vector<std::string_view> lines;
  std::string_view rest(text);
  while (!rest.empty()) {
    const std::size_t nl = rest.find('\n');
    lines.push_back(nl == std::string_view::npos ? rest : rest.substr(0, nl));
    if (nl == std::string_view::npos) break;
    rest.remove_prefix(nl + 1);
  }
  for (auto& l : lines)
    if (!l.empty() && l.back() == '\r') l.remove_suffix(1);
  while (!lines.empty() && trim(lines.back()).empty()) lines.pop_back();
  if (lines.empty()) throw InputError(file + ": CSV file has no rows");

  // The last line is always data, so it decides the separator even when the header uses another one.
  const std::string_view probe = lines.back();
  const char delimiter = probe.find('\t') != std::string_view::npos   ? '\t'
                         : probe.find(';') != std::string_view::npos ? ';'
                         : probe.find(',') != std::string_view::npos ? ','
                                                                     : char(0);
  const bool decimal_comma = delimiter == '\t' || delimiter == ';';

  std::vector<std::vector<Cell>> rows;
  std::vector<std::size_t> row_line;
  for (std::size_t i = 0; i < lines.size(); ++i) {
    const auto texts = splitCells(lines[i], delimiter);
    std::vector<Cell> cells;
    cells.reserve(texts.size());
    bool header = false;
    for (std::size_t c = 0; c < texts.size(); ++c) {
      Cell cell = parseCell(texts[c], decimal_comma);
      if (cell.kind == Cell::kText) {
        if (i == 0) {
          header = true;
          break;
        }
        throw InputError(file + ": line " + std::to_string(i + 1) + ", column " + std::to_string(c + 1) + ": '" +
                         std::string(trim(texts[c]).substr(0, 40)) + "' is not a number (nor empty or nan)");
      }
      cells.push_back(cell);
    }
    if (header) continue;
    if (!rows.empty() && cells.size() != rows.front().size())
      throw InputError(file + ": line " + std::to_string(i + 1) + " has " + std::to_string(cells.size()) +
                       " values but line " + std::to_string(row_line.front() + 1) + " has " +
                       std::to_string(rows.front().size()) + " (ragged rows)");
    rows.push_back(std::move(cells));
    row_line.push_back(i);
  }
  if (rows.empty()) throw InputError(file + ": CSV file has a header line but no data rows");

  std::size_t width = rows.front().size();
  // Many exporters end every row with a separator; a last column empty on every row is that, not data.
  if (width > 1 && std::all_of(rows.begin(), rows.end(), [](const auto& r) { return r.back().kind == Cell::kEmpty; }))
    --width;

  ThermalImage image;
  image.width = int(width);
  image.height = int(rows.size());
  image.celsius.reserve(width * rows.size());
  for (const auto& r : rows)
    for (std::size_t c = 0; c < width; ++c) image.celsius.push_back(float(r[c].value));
  return image;
}

ThermalImage readRaster(const std::filesystem::path& path, double scale, double offset) {
  const std::string file = path.string();
  const std::string bytes = readBytes(path);
  cv::Mat raw;
  try {
    raw = cv::imdecode(cv::Mat(1, int(bytes.size()), CV_8U, const_cast<char*>(bytes.data())), cv::IMREAD_UNCHANGED);
  } catch (const cv::Exception& e) {
    throw InputError(file + ": cannot decode image: " + e.err);
  }
  if (raw.empty()) throw InputError(file + ": not a readable PNG or TIFF image");
  if (raw.channels() != 1)
    throw InputError(file + ": colour image (" + std::to_string(raw.channels()) +
                     " channels); a radiometric image has one channel of raw values or degC");
  if (raw.dims != 2 || raw.rows <= 0 || raw.cols <= 0) throw InputError(file + ": image has no pixels");
  cv::Mat values;
  raw.convertTo(values, CV_64F);
  ThermalImage image;
  image.width = values.cols;
  image.height = values.rows;
  image.celsius.resize(std::size_t(image.width) * std::size_t(image.height));
  for (int y = 0; y < values.rows; ++y) {
    const double* row = values.ptr<double>(y);
    float* out = image.celsius.data() + std::size_t(y) * std::size_t(image.width);
    for (int x = 0; x < values.cols; ++x) out[x] = float(row[x] * scale + offset);
  }
  return image;
}

}  // namespace

std::size_t ThermalImage::invalidPixels() const {
  return std::size_t(std::count_if(celsius.begin(), celsius.end(), [](float v) { return std::isnan(v); }));
}

ThermalImage readThermalImage(const ImageSource& source) {
  const std::string file = source.file.string();
  if (!std::isfinite(source.scale) || source.scale == 0)
    throw InputError(file + ": scale = " + formatNumber(source.scale) + " must be finite and non-zero");
  if (!std::isfinite(source.offset)) throw InputError(file + ": offset = " + formatNumber(source.offset) + " is not finite");
  const std::string ext = lowerExtension(source.file);
  const bool flir = ext == ".fff" || ext == ".jpg" || ext == ".jpeg" || (ext != ".csv" && isFlirFile(source.file));
  if (!flir && source.radiometric.any())
    throw InputError(file + ": emissivity, distance_mm and reflected_celsius apply to FLIR radiometric files only");
  ThermalImage image;
  if (flir) {
    if (source.scale != 1 || source.offset != 0)
      throw InputError(file + ": a FLIR radiometric file is converted by its own calibration; scale = " + formatNumber(source.scale) +
                       " and offset = " + formatNumber(source.offset) + " must not be given for it");
    image = flirCelsius(readFlirFile(source.file), source.radiometric);
  } else if (ext == ".csv") {
    image = readCsv(source.file);
    if (source.scale != 1 || source.offset != 0)
      for (float& v : image.celsius) v = float(double(v) * source.scale + source.offset);
  } else if (ext == ".png" || ext == ".tif" || ext == ".tiff") {
    image = readRaster(source.file, source.scale, source.offset);
  } else {
    throw InputError(file + ": unsupported image format '" + source.file.extension().string() +
                     "' (expected .png, .tif, .tiff, .csv, or a FLIR .jpg / .fff)");
  }

  double lo = std::numeric_limits<double>::infinity(), hi = -lo;
  std::size_t valid = 0;
  for (float v : image.celsius) {
    if (std::isnan(v)) continue;
    lo = std::min(lo, double(v));
    hi = std::max(hi, double(v));
    ++valid;
  }
  if (valid > 0 && (lo < kMinCelsius || hi > kMaxCelsius))
    throw InputError(file + ": temperatures span " + formatNumber(lo) + " to " + formatNumber(hi) + " degC after scale " +
                     formatNumber(source.scale) + " and offset " + formatNumber(source.offset) + ", outside [" +
                     formatNumber(kMinCelsius) + ", " + formatNumber(kMaxCelsius) + "] degC (wrong scale or offset?)");
  return image;
}

void writeThermalImage(const std::filesystem::path& path, const ThermalImage& image, const ImageWriteOptions& options) {
  const std::string file = path.string();
  if (image.width <= 0 || image.height <= 0)
    throw InputError(file + ": image size " + std::to_string(image.width) + "x" + std::to_string(image.height) + " is empty");
  if (image.celsius.size() != std::size_t(image.width) * std::size_t(image.height))
    throw InputError(file + ": image is " + std::to_string(image.width) + "x" + std::to_string(image.height) + " but has " +
                     std::to_string(image.celsius.size()) + " values");
  const std::string ext = lowerExtension(path);
  const bool raster = ext == ".png" || ext == ".tif" || ext == ".tiff";

  if (ext == ".csv") {
    if (options.float_tiff) throw InputError(file + ": float_tiff output needs a .tif or .tiff file name");
    writeFileAtomically(path, [&](std::ostream& os) {
      // Shortest representation that reads back to the same float, so CSV round trips are exact.
      char buffer[32];
      std::string line;
      for (int y = 0; y < image.height; ++y) {
        line.clear();
        for (int x = 0; x < image.width; ++x) {
          if (x) line += ',';
          const float v = image.at(x, y);
          if (std::isnan(v)) {
            line += "nan";
          } else {
            const auto r = std::to_chars(buffer, buffer + sizeof(buffer), v);
            line.append(buffer, r.ptr);
          }
        }
        line += '\n';
        os << line;
      }
    });
    return;
  }
  if (!raster) throw InputError(file + ": unsupported image format '" + path.extension().string() + "' (expected .png, .tif, .tiff or .csv)");

  cv::Mat mat;
  if (options.float_tiff) {
    if (ext == ".png") throw InputError(file + ": float_tiff output needs a .tif or .tiff file name, not .png");
    mat = cv::Mat(image.height, image.width, CV_32F);
    std::copy(image.celsius.begin(), image.celsius.end(), mat.ptr<float>());
  } else {
    if (!std::isfinite(options.scale) || options.scale == 0)
      throw InputError(file + ": scale = " + formatNumber(options.scale) + " must be finite and non-zero");
    if (!std::isfinite(options.offset)) throw InputError(file + ": offset = " + formatNumber(options.offset) + " is not finite");
    mat = cv::Mat(image.height, image.width, CV_16U);
    for (int y = 0; y < image.height; ++y) {
      uint16_t* row = mat.ptr<uint16_t>(y);
      for (int x = 0; x < image.width; ++x) {
        const float v = image.at(x, y);
        auto pixel = [&] { return "pixel (" + std::to_string(x) + ", " + std::to_string(y) + ")"; };
        if (!std::isfinite(v))
          throw InputError(file + ": " + pixel() + " is " + formatNumber(v) +
                           "; a 16-bit image cannot store missing data (write a float TIFF or CSV instead)");
        const double raw = std::round((double(v) - options.offset) / options.scale);
        if (raw < 0 || raw > 65535)
          throw InputError(file + ": " + pixel() + " = " + formatNumber(v) + " degC gives raw value " + formatNumber(raw) +
                           " with scale " + formatNumber(options.scale) + " and offset " + formatNumber(options.offset) +
                           ", outside 0..65535");
        row[x] = uint16_t(raw);
      }
    }
  }
  std::vector<uchar> bytes;
  try {
    if (!cv::imencode(ext, mat, bytes)) throw Error(file + ": image encoder failed");
  } catch (const cv::Exception& e) {
    throw Error(file + ": cannot encode image: " + e.err);
  }
  writeFileAtomically(path, [&](std::ostream& os) { os.write(reinterpret_cast<const char*>(bytes.data()), std::streamsize(bytes.size())); });
}

}  // namespace castforge::thermal
