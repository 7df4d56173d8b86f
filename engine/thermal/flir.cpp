#include "thermal/flir.h"

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iterator>
#include <limits>
#include <map>
#include <optional>

#include "core/error.h"
#include "core/text.h"

namespace castforge::thermal {

namespace {

constexpr double kKelvin = 273.15;
constexpr std::size_t kHeaderBytes = 0x40, kEntryBytes = 32, kRecordHeaderBytes = 32;
constexpr uint16_t kRawData = 0x01, kEmbeddedImage = 0x0e, kCameraInfo = 0x20;
// The camera-info fields castforge reads (byte offsets inside the record, exiftool's FLIR::CameraInfo).
constexpr std::size_t kCameraInfoMinBytes = 0x310;  // through PlanckR2

enum class Order { Big, Little };
Order other(Order o) { return o == Order::Big ? Order::Little : Order::Big; }

// A bounds-checked view of a byte range: every read names the field it was reading when it would
// leave the range, so a truncated or corrupted file ends in an InputError, never a crash.
class Bytes {
 public:
  Bytes(std::string_view data, std::string context) : data_(data), context_(std::move(context)) {}
  std::size_t size() const { return data_.size(); }
  std::string_view data() const { return data_; }
  const std::string& context() const { return context_; }

  void need(std::size_t offset, std::size_t count, const std::string& field) const {
    if (offset > data_.size() || count > data_.size() - offset)
      throw InputError(context_ + ": " + field + " at byte " + std::to_string(offset) + " (+" + std::to_string(count) +
                       ") lies past the end of the " + std::to_string(data_.size()) + "-byte data (truncated file?)");
  }
  uint16_t u16(std::size_t offset, Order order, const std::string& field) const {
    need(offset, 2, field);
    const auto* p = reinterpret_cast<const unsigned char*>(data_.data() + offset);
    return order == Order::Big ? uint16_t(p[0] << 8 | p[1]) : uint16_t(p[1] << 8 | p[0]);
  }
  uint32_t u32(std::size_t offset, Order order, const std::string& field) const {
    need(offset, 4, field);
    const auto* p = reinterpret_cast<const unsigned char*>(data_.data() + offset);
    return order == Order::Big ? uint32_t(p[0]) << 24 | uint32_t(p[1]) << 16 | uint32_t(p[2]) << 8 | p[3]
                               : uint32_t(p[3]) << 24 | uint32_t(p[2]) << 16 | uint32_t(p[1]) << 8 | p[0];
  }
  int32_t i32(std::size_t offset, Order order, const std::string& field) const { return int32_t(u32(offset, order, field)); }
  double f32(std::size_t offset, Order order, const std::string& field) const {
    const uint32_t bits = u32(offset, order, field);
    float v;
    std::memcpy(&v, &bits, 4);
    return double(v);
  }
  std::string text(std::size_t offset, std::size_t count, const std::string& field) const {
    need(offset, count, field);
    std::string s(data_.substr(offset, count));
    s.erase(std::find(s.begin(), s.end(), '\0'), s.end());
    // Only printable ASCII goes into messages and JSON.
    for (char& c : s)
      if (static_cast<unsigned char>(c) < 0x20 || static_cast<unsigned char>(c) > 0x7e) c = '?';
    while (!s.empty() && s.back() == ' ') s.pop_back();
    return s;
  }

 private:
  std::string_view data_;
  std::string context_;
};

// A record's own byte order: its first int16 is a small number (2) in the right order.
Order recordOrder(const Bytes& record, Order file_order, const std::string& field) {
  return record.u16(0, file_order, field + " byte-order word") >= 0x100 ? other(file_order) : file_order;
}

double finiteConstant(double v, const std::string& context, const char* field) {
  if (!std::isfinite(v)) throw InputError(context + ": camera info " + field + " = " + formatNumber(v) + " is not finite");
  return v;
}

void readCameraInfo(const Bytes& rec, Order file_order, FlirFile& out) {
  const std::string& ctx = rec.context();
  if (rec.size() < kCameraInfoMinBytes)
    throw InputError(ctx + ": camera info record has " + std::to_string(rec.size()) + " bytes, fewer than the " +
                     std::to_string(kCameraInfoMinBytes) + " that hold the Planck constants (truncated record)");
  const Order o = recordOrder(rec, file_order, "camera info");
  FlirConstants& c = out.constants;
  auto f = [&](std::size_t offset, const char* name) { return finiteConstant(rec.f32(offset, o, name), ctx, name); };
  c.emissivity = f(0x20, "Emissivity");
  c.object_distance_m = f(0x24, "ObjectDistance");
  c.reflected_celsius = f(0x28, "ReflectedApparentTemperature") - kKelvin;
  c.atmospheric_celsius = f(0x2c, "AtmosphericTemperature") - kKelvin;
  c.ir_window_celsius = f(0x30, "IRWindowTemperature") - kKelvin;
  c.ir_window_transmission = f(0x34, "IRWindowTransmission");
  c.relative_humidity = f(0x3c, "RelativeHumidity");
  if (c.relative_humidity > 2) c.relative_humidity /= 100;  // some cameras store percent (as exiftool reads it)
  c.planck_r1 = f(0x58, "PlanckR1");
  c.planck_b = f(0x5c, "PlanckB");
  c.planck_f = f(0x60, "PlanckF");
  c.atmospheric_alpha1 = f(0x70, "AtmosphericTransAlpha1");
  c.atmospheric_alpha2 = f(0x74, "AtmosphericTransAlpha2");
  c.atmospheric_beta1 = f(0x78, "AtmosphericTransBeta1");
  c.atmospheric_beta2 = f(0x7c, "AtmosphericTransBeta2");
  c.atmospheric_x = f(0x80, "AtmosphericTransX");
  c.camera_range_max_celsius = f(0x90, "CameraTemperatureRangeMax") - kKelvin;
  c.camera_range_min_celsius = f(0x94, "CameraTemperatureRangeMin") - kKelvin;
  out.camera_model = rec.text(0xd4, 32, "CameraModel");
  out.camera_serial = rec.text(0x104, 16, "CameraSerialNumber");
  if (rec.size() >= 0x190) out.lens_model = rec.text(0x170, 32, "LensModel");
  out.field_of_view_deg = f(0x1b4, "FieldOfView");
  c.planck_o = double(rec.i32(0x308, o, "PlanckO"));
  c.planck_r2 = f(0x30c, "PlanckR2");
  if (rec.size() >= 0x33e) {
    out.raw_value_median = rec.u16(0x338, o, "RawValueMedian");
    out.raw_value_range = rec.u16(0x33c, o, "RawValueRange");
  }
}

bool startsWith(std::string_view data, std::string_view prefix) { return data.size() >= prefix.size() && data.substr(0, prefix.size()) == prefix; }
constexpr std::string_view kPngSignature("\x89PNG\r\n\x1a\n", 8);

// Sum of |difference| between horizontal neighbours: low for a thermal scene, high for a reading
// whose bytes are in the wrong order (the noisy low byte then moves the value by multiples of 256).
double totalVariation(const std::vector<uint16_t>& v, int width, int height) {
  double sum = 0;
  for (int y = 0; y < height; ++y)
    for (int x = 1; x < width; ++x) {
      const std::size_t i = std::size_t(y) * std::size_t(width) + std::size_t(x);
      sum += std::abs(double(v[i]) - double(v[i - 1]));
    }
  return sum;
}

uint16_t swapped(uint16_t v) { return uint16_t(v << 8 | v >> 8); }

uint16_t medianOf(std::vector<uint16_t> v) {
  if (v.empty()) return 0;
  auto mid = v.begin() + std::ptrdiff_t(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  return *mid;
}

void decodeEmbeddedRaster(std::string_view data, FlirRawImage& raw, const std::string& ctx, const std::string& kind, int median_hint) {
  if (kind == "png") {
    // The PNG's own size (IHDR) is checked before decoding, so a corrupted size cannot make OpenCV
    // allocate an image larger than the header said.
    const Bytes png(data, ctx);
    if (png.size() < 24 || data.substr(12, 4) != "IHDR") throw InputError(ctx + ": raw thermal PNG has no IHDR chunk");
    const uint32_t w = png.u32(16, Order::Big, "raw thermal PNG width"), h = png.u32(20, Order::Big, "raw thermal PNG height");
    if (w != uint32_t(raw.width) || h != uint32_t(raw.height))
      throw InputError(ctx + ": raw thermal PNG is " + std::to_string(w) + "x" + std::to_string(h) + " but the raw data header says " +
                       std::to_string(raw.width) + "x" + std::to_string(raw.height));
  }
  cv::Mat image;
  try {
    image = cv::imdecode(cv::Mat(1, int(data.size()), CV_8U, const_cast<char*>(data.data())), cv::IMREAD_UNCHANGED);
  } catch (const cv::Exception& e) {
    throw InputError(ctx + ": raw thermal " + kind + " cannot be decoded: " + e.err);
  }
  if (image.empty()) throw InputError(ctx + ": raw thermal " + kind + " cannot be decoded (corrupt image data)");
  if (image.channels() != 1 || image.depth() != CV_16U)
    throw InputError(ctx + ": raw thermal " + kind + " has " + std::to_string(image.channels()) + " channel(s) of " +
                     (image.depth() == CV_8U ? "8" : "non-16") + "-bit values; a raw thermal image is one 16-bit channel");
  if (image.cols != raw.width || image.rows != raw.height)
    throw InputError(ctx + ": raw thermal " + kind + " is " + std::to_string(image.cols) + "x" + std::to_string(image.rows) +
                     " but the raw data header says " + std::to_string(raw.width) + "x" + std::to_string(raw.height));
  raw.values.resize(std::size_t(raw.width) * std::size_t(raw.height));
  for (int y = 0; y < image.rows; ++y) std::memcpy(raw.values.data() + std::size_t(y) * std::size_t(raw.width), image.ptr<uint16_t>(y), std::size_t(raw.width) * 2);
  if (kind != "png") return;
  std::vector<uint16_t> other_order(raw.values.size());
  std::transform(raw.values.begin(), raw.values.end(), other_order.begin(), swapped);
  const double tv_standard = totalVariation(raw.values, raw.width, raw.height);
  const double tv_swapped = totalVariation(other_order, raw.width, raw.height);
  bool use_swapped;
  if (tv_swapped != tv_standard) {
    use_swapped = tv_swapped < tv_standard;
  } else if (median_hint > 0) {
    use_swapped = std::abs(int(medianOf(other_order)) - median_hint) <= std::abs(int(medianOf(raw.values)) - median_hint);
  } else {
    use_swapped = true;
  }
  if (use_swapped) raw.values.swap(other_order);
  raw.byte_swapped = use_swapped;
}

void readRawData(const Bytes& rec, Order file_order, FlirFile& out) {
  const std::string& ctx = rec.context();
  rec.need(0, kRecordHeaderBytes, "raw data header");
  const Order o = recordOrder(rec, file_order, "raw data");
  FlirRawImage& raw = out.raw;
  raw.width = rec.u16(2, o, "RawThermalImageWidth");
  raw.height = rec.u16(4, o, "RawThermalImageHeight");
  if (raw.width == 0 || raw.height == 0)
    throw InputError(ctx + ": raw thermal image size " + std::to_string(raw.width) + "x" + std::to_string(raw.height) + " is empty");
  const std::string_view data = rec.data().substr(kRecordHeaderBytes);
  if (startsWith(data, kPngSignature)) {
    raw.encoding = "png";
    decodeEmbeddedRaster(data, raw, ctx, "png", out.raw_value_median);
  } else if (startsWith(data, std::string_view("II*\0", 4)) || startsWith(data, std::string_view("MM\0*", 4))) {
    raw.encoding = "tiff";
    decodeEmbeddedRaster(data, raw, ctx, "tiff", out.raw_value_median);
  } else {
    raw.encoding = "raw16";
    const std::size_t expected = std::size_t(raw.width) * std::size_t(raw.height) * 2;
    if (data.size() != expected)
      throw InputError(ctx + ": raw thermal image is " + std::to_string(raw.width) + "x" + std::to_string(raw.height) + " (" +
                       std::to_string(expected) + " bytes of 16-bit pixels) but the record holds " + std::to_string(data.size()) +
                       " bytes after its header");
    const Bytes pixels(data, ctx);
    raw.values.resize(std::size_t(raw.width) * std::size_t(raw.height));
    for (std::size_t i = 0; i < raw.values.size(); ++i) raw.values[i] = pixels.u16(2 * i, o, "raw pixel");
  }
}

void readEmbeddedImage(const Bytes& rec, Order file_order, FlirFile& out) {
  if (rec.size() <= kRecordHeaderBytes) return;
  const Order o = recordOrder(rec, file_order, "embedded image");
  const std::string_view data = rec.data().substr(kRecordHeaderBytes);
  // Only an encoded picture is kept (JPEG or PNG); the raw YCbCr variants some cameras store are not.
  if (!startsWith(data, std::string_view("\xff\xd8", 2)) && !startsWith(data, kPngSignature)) return;
  out.visible_image = std::string(data);
  out.visible_width = rec.u16(2, o, "EmbeddedImageWidth");
  out.visible_height = rec.u16(4, o, "EmbeddedImageHeight");
}

FlirFile parseFff(std::string_view bytes, const std::string& source, const std::string& container) {
  const Bytes file(bytes, source);
  if (!startsWith(bytes, std::string_view("FFF\0", 4)) && !startsWith(bytes, std::string_view("AFF\0", 4)))
    throw InputError(source + ": not a FLIR FFF record nor a radiometric JPEG (the first bytes are not \"FFF\\0\", \"AFF\\0\" or a JPEG's)");
  file.need(0, kHeaderBytes, "FFF header");
  FlirFile out;
  out.source = source;
  out.container = container;
  out.creator_software = file.text(4, 16, "creator software");
  Order order = Order::Big;
  uint32_t version = file.u32(0x14, order, "FFF version");
  if (version < 100 || version >= 200) {
    order = Order::Little;
    version = file.u32(0x14, order, "FFF version");
  }
  if (version < 100 || version >= 200)
    throw InputError(source + ": FFF header version " + std::to_string(file.u32(0x14, Order::Big, "FFF version")) +
                     " is neither 100..199 big-endian nor little-endian (corrupt header)");
  const uint32_t directory = file.u32(0x18, order, "FFF directory offset");
  const uint32_t entries = file.u32(0x1c, order, "FFF directory entry count");
  if (directory < kHeaderBytes) throw InputError(source + ": FFF directory offset " + std::to_string(directory) + " lies inside the header");
  if (entries == 0) throw InputError(source + ": FFF directory has no entries");
  if (std::size_t(entries) > (file.size() - std::min<std::size_t>(file.size(), directory)) / kEntryBytes)
    throw InputError(source + ": FFF directory of " + std::to_string(entries) + " entries at byte " + std::to_string(directory) +
                     " does not fit the " + std::to_string(file.size()) + "-byte file (truncated or corrupt)");

  struct Found {
    std::size_t offset, length;
  };
  std::optional<Found> raw_rec, info_rec, image_rec;
  for (uint32_t i = 0; i < entries; ++i) {
    const std::size_t e = std::size_t(directory) + std::size_t(i) * kEntryBytes;
    const std::string entry = "FFF directory entry " + std::to_string(i);
    const uint16_t type = file.u16(e, order, entry + " type");
    if (type == 0) continue;  // unused slot
    const uint32_t offset = file.u32(e + 12, order, entry + " offset"), length = file.u32(e + 16, order, entry + " length");
    if (std::size_t(offset) > file.size() || std::size_t(length) > file.size() - std::size_t(offset))
      throw InputError(source + ": " + entry + " (record type 0x" + [&] {
        char b[8];
        std::snprintf(b, sizeof b, "%02x", unsigned(type));
        return std::string(b);
      }() + ") spans bytes " + std::to_string(offset) + "..+" + std::to_string(length) + ", past the end of the " +
                       std::to_string(file.size()) + "-byte file (truncated or corrupt)");
    const Found found{offset, length};
    auto once = [&](std::optional<Found>& slot, const char* what) {
      if (slot) throw InputError(source + ": " + entry + " is a second " + what + " record");
      slot = found;
    };
    if (type == kRawData) once(raw_rec, "raw data");
    if (type == kCameraInfo) once(info_rec, "camera info");
    if (type == kEmbeddedImage && !image_rec) image_rec = found;
  }
  if (!info_rec) throw InputError(source + ": no camera info record (type 0x20): the file holds no calibration to convert raw values");
  if (!raw_rec) throw InputError(source + ": no raw data record (type 0x01): the file holds no thermal image");
  // Camera info first: the PNG byte-order decision may use its RawValueMedian.
  readCameraInfo(Bytes(bytes.substr(info_rec->offset, info_rec->length), source + ": camera info"), order, out);
  readRawData(Bytes(bytes.substr(raw_rec->offset, raw_rec->length), source + ": raw data"), order, out);
  if (image_rec) readEmbeddedImage(Bytes(bytes.substr(image_rec->offset, image_rec->length), source + ": embedded image"), order, out);
  return out;
}

// The FFF record of a radiometric JPEG: the payloads of its APP1 segments that start with "FLIR\0",
// each "FLIR\0" 0x01 <index> <last index> <data>, joined in index order.
std::string fffFromJpeg(std::string_view bytes, const std::string& source) {
  const Bytes file(bytes, source);
  std::map<int, std::string_view> parts;
  int last = -1;
  std::size_t pos = 2;
  while (pos < bytes.size()) {
    if (static_cast<unsigned char>(bytes[pos]) != 0xff)
      throw InputError(source + ": JPEG marker expected at byte " + std::to_string(pos) + " (corrupt JPEG segment structure)");
    std::size_t m = pos + 1;
    while (m < bytes.size() && static_cast<unsigned char>(bytes[m]) == 0xff) ++m;  // fill bytes
    if (m >= bytes.size()) break;
    const unsigned marker = static_cast<unsigned char>(bytes[m]);
    if (marker == 0xd9 || marker == 0xda) break;  // end of image / start of scan: no metadata after
    if (marker == 0x01 || (marker >= 0xd0 && marker <= 0xd7)) {
      pos = m + 1;
      continue;
    }
    const uint16_t length = file.u16(m + 1, Order::Big, "JPEG segment length");
    if (length < 2) throw InputError(source + ": JPEG segment at byte " + std::to_string(m - 1) + " has length " + std::to_string(length));
    file.need(m + 1, length, "JPEG segment");
    const std::string_view payload = bytes.substr(m + 3, length - 2u);
    if (marker == 0xe1 && startsWith(payload, std::string_view("FLIR\0", 5))) {
      if (payload.size() < 8) throw InputError(source + ": APP1 FLIR segment at byte " + std::to_string(m - 1) + " has no segment numbers");
      const int index = static_cast<unsigned char>(payload[6]), segment_last = static_cast<unsigned char>(payload[7]);
      if (last >= 0 && segment_last != last)
        throw InputError(source + ": APP1 FLIR segment " + std::to_string(index) + " says the last segment is " + std::to_string(segment_last) +
                         ", an earlier one said " + std::to_string(last));
      last = segment_last;
      if (index > last) throw InputError(source + ": APP1 FLIR segment " + std::to_string(index) + " is past the last one, " + std::to_string(last));
      if (!parts.emplace(index, payload.substr(8)).second)
        throw InputError(source + ": APP1 FLIR segment " + std::to_string(index) + " appears twice");
    }
    pos = m + 1 + length;
  }
  if (parts.empty()) throw InputError(source + ": a JPEG without APP1 \"FLIR\" segments (an ordinary photo, not a radiometric JPEG)");
  for (int i = 0; i <= last; ++i)
    if (!parts.count(i))
      throw InputError(source + ": APP1 FLIR segment " + std::to_string(i) + " of 0.." + std::to_string(last) + " is missing (truncated file?)");
  std::string fff;
  for (const auto& [index, data] : parts) fff.append(data);
  return fff;
}

}  // namespace

bool looksLikeFlir(std::string_view bytes) {
  if (startsWith(bytes, std::string_view("FFF\0", 4)) || startsWith(bytes, std::string_view("AFF\0", 4))) return true;
  if (!startsWith(bytes, std::string_view("\xff\xd8", 2))) return false;
  // A JPEG: look for the APP1 FLIR header among the segments before the image data.
  return bytes.substr(0, std::min<std::size_t>(bytes.size(), 1 << 20)).find(std::string_view("FLIR\0\x01", 6)) != std::string_view::npos;
}

bool isFlirFile(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return false;
  std::string head(1 << 16, '\0');
  in.read(head.data(), std::streamsize(head.size()));
  head.resize(std::size_t(in.gcount()));
  return looksLikeFlir(head);
}

FlirFile parseFlir(std::string_view bytes, const std::string& source) {
  if (startsWith(bytes, std::string_view("\xff\xd8", 2))) {
    const std::string fff = fffFromJpeg(bytes, source);
    return parseFff(fff, source + ": FFF record in the APP1 FLIR segments", "jpeg");
  }
  FlirFile file = parseFff(bytes, source, "fff");
  return file;
}

FlirFile readFlirFile(const std::filesystem::path& path) {
  const std::string name = path.string();
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) throw InputError(name + ": FLIR file does not exist");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(name + ": cannot open FLIR file");
  const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (in.bad()) throw InputError(name + ": cannot read FLIR file");
  FlirFile file = parseFlir(bytes, name);
  file.source = name;
  return file;
}

RadiometricModel::RadiometricModel(const FlirConstants& c, const std::string& source) : c_(c) {
  auto fail = [&](const char* field, double v, const std::string& why) {
    throw InputError(source + ": " + field + " = " + formatNumber(v) + " " + why);
  };
  const std::pair<const char*, double> all[] = {
      {"PlanckR1", c.planck_r1}, {"PlanckR2", c.planck_r2}, {"PlanckB", c.planck_b}, {"PlanckF", c.planck_f}, {"PlanckO", c.planck_o},
      {"Emissivity", c.emissivity}, {"ObjectDistance", c.object_distance_m}, {"ReflectedApparentTemperature", c.reflected_celsius},
      {"AtmosphericTemperature", c.atmospheric_celsius}, {"IRWindowTemperature", c.ir_window_celsius},
      {"IRWindowTransmission", c.ir_window_transmission}, {"RelativeHumidity", c.relative_humidity},
      {"AtmosphericTransAlpha1", c.atmospheric_alpha1}, {"AtmosphericTransAlpha2", c.atmospheric_alpha2},
      {"AtmosphericTransBeta1", c.atmospheric_beta1}, {"AtmosphericTransBeta2", c.atmospheric_beta2}, {"AtmosphericTransX", c.atmospheric_x}};
  for (const auto& [name, v] : all)
    if (!std::isfinite(v)) fail(name, v, "is not finite");
  if (c.planck_r2 == 0) fail("PlanckR2", c.planck_r2, "must not be 0 (the Planck curve divides by it)");
  if (c.planck_r1 == 0) fail("PlanckR1", c.planck_r1, "must not be 0");
  if (!(c.planck_b > 0)) fail("PlanckB", c.planck_b, "must be positive");
  if (!(c.emissivity > 0 && c.emissivity <= 1)) fail("Emissivity", c.emissivity, "must be in (0, 1]");
  if (!(c.ir_window_transmission > 0 && c.ir_window_transmission <= 1)) fail("IRWindowTransmission", c.ir_window_transmission, "must be in (0, 1]");
  if (c.object_distance_m < 0) fail("ObjectDistance", c.object_distance_m, "m must not be negative");
  if (c.relative_humidity < 0 || c.relative_humidity > 1) fail("RelativeHumidity", c.relative_humidity, "must be a fraction in [0, 1]");
  for (const auto& [name, v] : {std::pair{"ReflectedApparentTemperature", c.reflected_celsius}, std::pair{"AtmosphericTemperature", c.atmospheric_celsius},
                                std::pair{"IRWindowTemperature", c.ir_window_celsius}})
    if (v < -kKelvin + 1 || v > 1000) fail(name, v, "degC is not a plausible scene temperature");

  // Water vapour content of the air from humidity and temperature, then the two-band transmission
  // over each half of the path (the IR window sits between them).
  const double t = c.atmospheric_celsius;
  const double h2o = c.relative_humidity * std::exp(1.5587 + 0.06939 * t - 0.00027816 * t * t + 0.00000068455 * t * t * t);
  const double half = std::sqrt(c.object_distance_m / 2);
  const double tau = c.atmospheric_x * std::exp(-half * (c.atmospheric_alpha1 + c.atmospheric_beta1 * std::sqrt(h2o))) +
                     (1 - c.atmospheric_x) * std::exp(-half * (c.atmospheric_alpha2 + c.atmospheric_beta2 * std::sqrt(h2o)));
  if (!(tau > 0) || !std::isfinite(tau)) fail("atmospheric transmission", tau, "must be positive (check the AtmosphericTrans constants)");
  tau1_ = tau2_ = tau;
  const double e = c.emissivity, irt = c.ir_window_transmission;
  const double reflected = radiance(c.reflected_celsius), atmosphere = radiance(c.atmospheric_celsius), window = radiance(c.ir_window_celsius);
  for (const auto& [name, v] : {std::pair{"reflected radiance", reflected}, std::pair{"atmospheric radiance", atmosphere}, std::pair{"window radiance", window}})
    if (!std::isfinite(v)) fail(name, v, "is not finite (Planck constants and scene temperatures disagree)");
  const double reflected1 = (1 - e) / e * reflected;
  const double atmosphere1 = (1 - tau1_) / e / tau1_ * atmosphere;
  const double window_term = (1 - irt) / e / tau1_ / irt * window;
  const double reflected2 = 0.0;  // the window reflects nothing (its reflectance is not recorded)
  const double atmosphere2 = (1 - tau2_) / e / tau1_ / irt / tau2_ * atmosphere;
  subtracted_ = atmosphere1 + atmosphere2 + window_term + reflected1 + reflected2;
  gain_ = 1 / (e * tau1_ * irt * tau2_);
}

double RadiometricModel::radiance(double celsius) const {
  return c_.planck_r1 / (c_.planck_r2 * (std::exp(c_.planck_b / (celsius + kKelvin)) - c_.planck_f)) - c_.planck_o;
}

double RadiometricModel::celsius(double raw) const {
  const double object = raw * gain_ - subtracted_;
  const double argument = c_.planck_r1 / (c_.planck_r2 * (object + c_.planck_o)) + c_.planck_f;
  if (!(argument > 1) || !std::isfinite(argument)) return std::numeric_limits<double>::quiet_NaN();
  return c_.planck_b / std::log(argument) - kKelvin;
}

double RadiometricModel::raw(double celsius) const { return (radiance(celsius) + subtracted_) / gain_; }

FlirConstants applyOverrides(FlirConstants c, const RadiometricOverrides& o, const std::string& source) {
  if (o.emissivity) {
    if (!(std::isfinite(*o.emissivity) && *o.emissivity > 0 && *o.emissivity <= 1))
      throw InputError(source + ": emissivity = " + formatNumber(*o.emissivity) + " must be in (0, 1] (skin: 0.98)");
    c.emissivity = *o.emissivity;
  }
  if (o.distance_mm) {
    if (!(std::isfinite(*o.distance_mm) && *o.distance_mm >= 0 && *o.distance_mm <= 1e6))
      throw InputError(source + ": distance_mm = " + formatNumber(*o.distance_mm) + " must be in [0, 1e6] mm");
    c.object_distance_m = *o.distance_mm / 1000;
  }
  if (o.reflected_celsius) {
    if (!(std::isfinite(*o.reflected_celsius) && *o.reflected_celsius >= -100 && *o.reflected_celsius <= 500))
      throw InputError(source + ": reflected_celsius = " + formatNumber(*o.reflected_celsius) + " must be in [-100, 500] degC");
    c.reflected_celsius = *o.reflected_celsius;
  }
  return c;
}

ThermalImage flirCelsius(const FlirFile& file, const RadiometricOverrides& overrides) {
  const RadiometricModel model(applyOverrides(file.constants, overrides, file.source), file.source);
  ThermalImage image;
  image.width = file.raw.width;
  image.height = file.raw.height;
  image.celsius.resize(file.raw.values.size());
  // One evaluation per distinct raw count (a 16-bit image has few of them).
  std::vector<float> table(65536);
  std::vector<uint8_t> done(65536, 0);
  for (std::size_t i = 0; i < file.raw.values.size(); ++i) {
    const uint16_t raw = file.raw.values[i];
    if (!done[raw]) {
      const double c = model.celsius(raw);
      if (!std::isfinite(c))
        throw InputError(file.source + ": raw value " + std::to_string(raw) + " at pixel (" + std::to_string(i % std::size_t(image.width)) + ", " +
                         std::to_string(i / std::size_t(image.width)) +
                         ") has no temperature: the inverse Planck logarithm's argument is not > 1 (constants or raw data corrupt)");
      table[raw] = float(c);
      done[raw] = 1;
    }
    image.celsius[i] = table[raw];
  }
  return image;
}

FlirStatistics flirStatistics(const FlirFile& file, const ThermalImage& celsius) {
  FlirStatistics s;
  if (file.raw.values.empty()) return s;
  const auto [lo, hi] = std::minmax_element(file.raw.values.begin(), file.raw.values.end());
  s.raw_min = *lo;
  s.raw_max = *hi;
  s.raw_median = medianOf(file.raw.values);
  double sum = 0;
  std::size_t n = 0;
  s.celsius_min = std::numeric_limits<double>::infinity();
  s.celsius_max = -s.celsius_min;
  for (float v : celsius.celsius) {
    if (std::isnan(v)) continue;
    s.celsius_min = std::min(s.celsius_min, double(v));
    s.celsius_max = std::max(s.celsius_max, double(v));
    sum += v;
    ++n;
  }
  s.celsius_mean = n ? sum / double(n) : std::numeric_limits<double>::quiet_NaN();
  return s;
}

namespace {

void put16(std::string& s, std::size_t at, uint16_t v, Order o) {
  if (o == Order::Big) {
    s[at] = char(v >> 8);
    s[at + 1] = char(v & 0xff);
  } else {
    s[at] = char(v & 0xff);
    s[at + 1] = char(v >> 8);
  }
}
void put32(std::string& s, std::size_t at, uint32_t v, Order o) {
  for (int k = 0; k < 4; ++k) s[at + std::size_t(k)] = char((o == Order::Big ? v >> (24 - 8 * k) : v >> (8 * k)) & 0xff);
}
void putFloat(std::string& s, std::size_t at, double v, Order o) {
  const float f = float(v);
  uint32_t bits;
  std::memcpy(&bits, &f, 4);
  put32(s, at, bits, o);
}

}  // namespace

std::string encodeFff(const FlirRawImage& raw, const FlirConstants& c, double field_of_view_deg, const FlirWriteOptions& options) {
  if (raw.width <= 0 || raw.height <= 0 || raw.width > 65535 || raw.height > 65535 ||
      raw.values.size() != std::size_t(raw.width) * std::size_t(raw.height))
    throw InputError("encodeFff: raw image " + std::to_string(raw.width) + "x" + std::to_string(raw.height) + " with " +
                     std::to_string(raw.values.size()) + " values");
  const Order rec = Order::Little;
  std::string raw_record(kRecordHeaderBytes, '\0');
  put16(raw_record, 0, 2, rec);
  put16(raw_record, 2, uint16_t(raw.width), rec);
  put16(raw_record, 4, uint16_t(raw.height), rec);
  if (options.png) {
    cv::Mat image(raw.height, raw.width, CV_16U);
    for (std::size_t i = 0; i < raw.values.size(); ++i) image.at<uint16_t>(int(i / std::size_t(raw.width)), int(i % std::size_t(raw.width))) = swapped(raw.values[i]);
    std::vector<uchar> png;
    if (!cv::imencode(".png", image, png)) throw Error("encodeFff: PNG encoder failed");
    raw_record.append(reinterpret_cast<const char*>(png.data()), png.size());
  } else {
    std::string pixels(raw.values.size() * 2, '\0');
    for (std::size_t i = 0; i < raw.values.size(); ++i) put16(pixels, 2 * i, raw.values[i], rec);
    raw_record += pixels;
  }
  std::string info(0x480, '\0');
  put16(info, 0, 2, rec);
  putFloat(info, 0x20, c.emissivity, rec);
  putFloat(info, 0x24, c.object_distance_m, rec);
  putFloat(info, 0x28, c.reflected_celsius + kKelvin, rec);
  putFloat(info, 0x2c, c.atmospheric_celsius + kKelvin, rec);
  putFloat(info, 0x30, c.ir_window_celsius + kKelvin, rec);
  putFloat(info, 0x34, c.ir_window_transmission, rec);
  putFloat(info, 0x3c, c.relative_humidity, rec);
  putFloat(info, 0x58, c.planck_r1, rec);
  putFloat(info, 0x5c, c.planck_b, rec);
  putFloat(info, 0x60, c.planck_f, rec);
  putFloat(info, 0x70, c.atmospheric_alpha1, rec);
  putFloat(info, 0x74, c.atmospheric_alpha2, rec);
  putFloat(info, 0x78, c.atmospheric_beta1, rec);
  putFloat(info, 0x7c, c.atmospheric_beta2, rec);
  putFloat(info, 0x80, c.atmospheric_x, rec);
  putFloat(info, 0x90, c.camera_range_max_celsius + kKelvin, rec);
  putFloat(info, 0x94, c.camera_range_min_celsius + kKelvin, rec);
  const std::string model = options.camera_model.substr(0, 31);
  std::copy(model.begin(), model.end(), info.begin() + 0xd4);
  putFloat(info, 0x1b4, field_of_view_deg, rec);
  put32(info, 0x308, uint32_t(int32_t(std::lround(c.planck_o))), rec);
  putFloat(info, 0x30c, c.planck_r2, rec);
  std::vector<uint16_t> sorted = raw.values;
  const uint16_t median = medianOf(sorted);
  const auto [lo, hi] = std::minmax_element(raw.values.begin(), raw.values.end());
  put16(info, 0x338, median, rec);
  put16(info, 0x33c, uint16_t(*hi - *lo), rec);

  std::string visible_record;
  if (!options.visible_image.empty()) {
    visible_record.assign(kRecordHeaderBytes, '\0');
    put16(visible_record, 0, 2, rec);
    put16(visible_record, 2, uint16_t(options.visible_width), rec);
    put16(visible_record, 4, uint16_t(options.visible_height), rec);
    visible_record += options.visible_image;
  }
  const uint32_t entries = visible_record.empty() ? 2 : 3;
  const Order file = Order::Big;
  std::string out(kHeaderBytes + entries * kEntryBytes, '\0');
  std::memcpy(out.data(), "FFF\0castforge", 13);
  put32(out, 0x14, 100, file);
  put32(out, 0x18, uint32_t(kHeaderBytes), file);
  put32(out, 0x1c, entries, file);
  const std::size_t raw_at = out.size(), info_at = raw_at + raw_record.size(), visible_at = info_at + info.size();
  auto entry = [&](std::size_t e, uint16_t type, std::size_t at, std::size_t length) {
    put16(out, e, type, file);
    put16(out, e + 2, type == kRawData ? 2 : 1, file);
    put32(out, e + 4, 100, file);
    put32(out, e + 8, 1, file);
    put32(out, e + 12, uint32_t(at), file);
    put32(out, e + 16, uint32_t(length), file);
  };
  entry(kHeaderBytes, kRawData, raw_at, raw_record.size());
  entry(kHeaderBytes + kEntryBytes, kCameraInfo, info_at, info.size());
  if (!visible_record.empty()) entry(kHeaderBytes + 2 * kEntryBytes, kEmbeddedImage, visible_at, visible_record.size());
  out += raw_record;
  out += info;
  out += visible_record;
  return out;
}

std::string wrapFffInJpeg(std::string_view fff, std::string_view jpeg, std::size_t segment_bytes) {
  if (!startsWith(jpeg, std::string_view("\xff\xd8", 2))) throw InputError("wrapFffInJpeg: the picture is not a JPEG");
  segment_bytes = std::clamp<std::size_t>(segment_bytes, 1, 65535 - 2 - 8);
  const std::size_t count = std::max<std::size_t>(1, (fff.size() + segment_bytes - 1) / segment_bytes);
  if (count > 256) throw InputError("wrapFffInJpeg: the record needs " + std::to_string(count) + " segments, more than 256");
  std::string out("\xff\xd8", 2);
  for (std::size_t i = 0; i < count; ++i) {
    const std::string_view part = fff.substr(std::min(fff.size(), i * segment_bytes), segment_bytes);
    std::string seg("\xff\xe1\0\0FLIR\0\x01", 10);
    put16(seg, 2, uint16_t(2 + 8 + part.size()), Order::Big);
    seg += char(i);
    seg += char(count - 1);
    seg.append(part);
    out += seg;
  }
  out.append(jpeg.substr(2));
  return out;
}

}  // namespace castforge::thermal
