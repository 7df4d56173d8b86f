#include "thermal/capture.h"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <initializer_list>
#include <iterator>
#include <limits>
#include <map>
#include <optional>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/text.h"

namespace castforge::thermal {

namespace {

using nlohmann::json;

constexpr const char* kFormat = "castforge-capture";
constexpr int kVersion = 1;
constexpr std::size_t kMaxViews = 8;

// A JSON value as it appears in the file, cut so that a stray array does not flood the message.
std::string show(const json& v) {
  std::string s = v.dump();
  if (s.size() > 60) s = s.substr(0, 57) + "...";
  return s;
}

std::string sizeText(int w, int h) { return std::to_string(w) + "x" + std::to_string(h); }

std::string join(const std::string& parent, const std::string& key) { return parent.empty() ? key : parent + "." + key; }

// Everything the loader reports goes through one place, so every message starts with the file and
// the field path.
class CaptureReader {
 public:
  CaptureReader(std::filesystem::path json_path, const mesh::TriangleMesh& mesh)
      : path_(std::move(json_path)), file_(path_.string()), folder_(path_.parent_path()), mesh_(mesh) {}

  Capture read() {
    std::error_code ec;
    if (!std::filesystem::is_regular_file(path_, ec)) throw InputError(file_ + ": capture file does not exist");
    std::ifstream in(path_, std::ios::binary);
    if (!in) throw InputError(file_ + ": cannot open capture file");
    const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    json root;
    try {
      root = json::parse(text);
    } catch (const json::parse_error& e) {
      throw InputError(file_ + ": not valid JSON: " + e.what());
    }
    if (!root.is_object()) throw InputError(file_ + ": expected a JSON object at the top level, got " + show(root));
    checkFields(root, "", {"format", "version", "body_part", "ambient_celsius", "rig", "T", "tau"});

    const json& format = required(root, "", "format");
    if (!format.is_string() || format.get<std::string>() != kFormat)
      fail("format", "expected \"" + std::string(kFormat) + "\", got " + show(format));
    const json& version = required(root, "", "version");
    if (!version.is_number_integer() || version.get<long long>() != kVersion)
      fail("version", "expected " + std::to_string(kVersion) + ", got " + show(version));

    Capture capture;
    if (root.contains("body_part")) {
      const json& v = root["body_part"];
      if (!v.is_string() || v.get<std::string>().empty()) fail("body_part", "expected a non-empty string, got " + show(v));
      capture.body_part = v.get<std::string>();
    }
    if (root.contains("ambient_celsius"))
      capture.ambient_celsius = number(root, "", "ambient_celsius", std::nullopt, -50, 150);
    if (root.contains("rig")) readRig(root["rig"]);
    capture.T = readSet(root, "T");
    capture.tau = readSet(root, "tau");
    return capture;
  }

 private:
  [[noreturn]] void fail(const std::string& field, const std::string& why) const {
    throw InputError(file_ + ": " + field + ": " + why);
  }

  void checkFields(const json& object, const std::string& parent, std::initializer_list<const char*> allowed) const {
    for (const auto& item : object.items()) {
      if (std::any_of(allowed.begin(), allowed.end(), [&](const char* a) { return item.key() == a; })) continue;
      std::string list;
      for (const char* a : allowed) list += std::string(list.empty() ? "" : ", ") + a;
      fail(join(parent, item.key()), "unknown field (expected one of: " + list + ")");
    }
  }

  const json& required(const json& object, const std::string& parent, const char* key) const {
    if (!object.contains(key)) fail(join(parent, key), "missing");
    return object[key];
  }

  const json& object(const json& v, const std::string& field) const {
    if (!v.is_object()) fail(field, "expected a JSON object, got " + show(v));
    return v;
  }

  double number(const json& object, const std::string& parent, const char* key, std::optional<double> fallback,
                double lo = -std::numeric_limits<double>::infinity(), double hi = std::numeric_limits<double>::infinity()) const {
    const std::string field = join(parent, key);
    if (!object.contains(key)) {
      if (!fallback) fail(field, "missing");
      return *fallback;
    }
    const json& v = object[key];
    if (!v.is_number()) fail(field, "expected a number, got " + show(v));
    const double d = v.get<double>();
    if (!std::isfinite(d) || d < lo || d > hi)
      fail(field, formatNumber(d) + " is outside [" + formatNumber(lo) + ", " + formatNumber(hi) + "]");
    return d;
  }

  long long integer(const json& object, const std::string& parent, const char* key, long long lo, long long hi) const {
    const std::string field = join(parent, key);
    const json& v = required(object, parent, key);
    // 4.0 is accepted: some JSON writers emit every number as floating point.
    if (!v.is_number() || (v.is_number_float() && v.get<double>() != std::floor(v.get<double>())))
      fail(field, "expected a whole number, got " + show(v));
    const double d = v.get<double>();
    if (d < double(lo) || d > double(hi))
      fail(field, show(v) + " is outside " + std::to_string(lo) + " to " + std::to_string(hi));
    return (long long)d;
  }

  std::string string(const json& object, const std::string& parent, const char* key) const {
    const std::string field = join(parent, key);
    const json& v = required(object, parent, key);
    if (!v.is_string() || v.get<std::string>().empty()) fail(field, "expected a non-empty string, got " + show(v));
    return v.get<std::string>();
  }

  void readRig(const json& rig) {
    object(rig, "rig");
    checkFields(rig, "rig", {"count", "distance_mm", "height_fraction", "start_angle_deg", "camera"});
    RigOptions options;
    options.count = int(integer(rig, "rig", "count", 1, long(kMaxViews)));
    options.distance_mm = number(rig, "rig", "distance_mm", std::nullopt, 0);
    if (options.distance_mm <= 0) fail("rig.distance_mm", formatNumber(options.distance_mm) + " is not positive");
    options.height_fraction = number(rig, "rig", "height_fraction", 0.5, 0, 1);
    options.start_angle_deg = number(rig, "rig", "start_angle_deg", 0.0);
    const json& camera = object(required(rig, "rig", "camera"), "rig.camera");
    const std::string cam = "rig.camera";
    checkFields(camera, cam, {"fx", "fy", "cx", "cy", "distortion", "width", "height"});
    auto& in = options.intrinsics;
    in.fx = number(camera, cam, "fx", std::nullopt, 0);
    in.fy = number(camera, cam, "fy", std::nullopt, 0);
    if (in.fx <= 0) fail(cam + ".fx", "focal length " + formatNumber(in.fx) + " is not positive");
    if (in.fy <= 0) fail(cam + ".fy", "focal length " + formatNumber(in.fy) + " is not positive");
    in.cx = number(camera, cam, "cx", std::nullopt);
    in.cy = number(camera, cam, "cy", std::nullopt);
    in.width = int(integer(camera, cam, "width", 1, 1000000));
    in.height = int(integer(camera, cam, "height", 1, 1000000));
    in.distortion = {};
    if (camera.contains("distortion")) {
      const json& d = camera["distortion"];
      if (!d.is_array() || d.size() < 4 || d.size() > 5)
        fail(cam + ".distortion", "expected 4 or 5 numbers (k1 k2 p1 p2 [k3]), got " + show(d));
      for (std::size_t i = 0; i < d.size(); ++i) {
        if (!d[i].is_number() || !std::isfinite(d[i].get<double>()))
          fail(cam + ".distortion[" + std::to_string(i) + "]", "expected a finite number, got " + show(d[i]));
        in.distortion[i] = d[i].get<double>();
      }
    }
    rig_ = options;
  }

  const std::vector<Camera>& rigCamerasOnce() {
    if (!rig_cameras_) {
      try {
        rig_cameras_ = rigCameras(mesh_, *rig_);
      } catch (const InputError& e) {
        fail("rig", e.what());
      }
    }
    return *rig_cameras_;
  }

  std::vector<ThermalView> readSet(const json& root, const char* set) {
    const std::string key = set;
    const json& block = object(required(root, "", set), key);
    checkFields(block, key, {"scale", "offset", "views"});
    const double set_scale = number(block, key, "scale", 1.0);
    const double set_offset = number(block, key, "offset", 0.0);
    if (set_scale == 0) fail(key + ".scale", "must not be 0");
    const json& views = required(block, key, "views");
    if (!views.is_array()) fail(key + ".views", "expected an array of views, got " + show(views));
    if (views.empty() || views.size() > kMaxViews)
      fail(key + ".views", std::to_string(views.size()) + " views, expected 1 to " + std::to_string(kMaxViews));

    std::vector<ThermalView> result;
    std::map<std::string, std::size_t> seen;
    for (std::size_t i = 0; i < views.size(); ++i) {
      const std::string vpath = key + ".views[" + std::to_string(i) + "]";
      const json& v = object(views[i], vpath);
      checkFields(v, vpath, {"name", "image", "camera", "rig_index", "scale", "offset"});
      const std::string name = string(v, vpath, "name");
      if (name.find_first_of("/\\") != std::string::npos) fail(vpath + ".name", "'" + name + "' must not contain '/' or '\\'");
      if (auto [it, inserted] = seen.emplace(name, i); !inserted)
        fail(vpath + ".name", "duplicate view name '" + name + "' (also " + key + ".views[" + std::to_string(it->second) + "])");
      const std::string image_file = string(v, vpath, "image");
      const bool has_camera = v.contains("camera"), has_rig = v.contains("rig_index");
      if (has_camera == has_rig) fail(vpath, has_camera ? "give either 'camera' or 'rig_index', not both" : "missing 'camera' (a camera file) or 'rig_index'");

      ThermalView view;
      view.name = key + "/" + name;
      std::string camera_label;
      if (has_camera) {
        const std::string camera_file = string(v, vpath, "camera");
        try {
          view.camera = loadCamera(folder_ / camera_file);
        } catch (const InputError& e) {
          fail(vpath + ".camera", e.what());
        }
        camera_label = "camera " + camera_file;
      } else {
        if (!rig_) fail(vpath + ".rig_index", show(v["rig_index"]) + " given but the file has no 'rig' block");
        const long long index = integer(v, vpath, "rig_index", 0, rig_->count - 1);
        view.camera = rigCamerasOnce()[std::size_t(index)];
        camera_label = "rig camera " + std::to_string(index);
      }

      ImageSource source;
      source.file = folder_ / image_file;
      source.scale = number(v, vpath, "scale", set_scale);
      source.offset = number(v, vpath, "offset", set_offset);
      if (source.scale == 0) fail(vpath + ".scale", "must not be 0");
      try {
        view.image = readThermalImage(source);
      } catch (const InputError& e) {
        fail(vpath + ".image", e.what());
      }
      const auto& in = view.camera.intrinsics;
      if (view.image.width != in.width || view.image.height != in.height)
        fail(vpath, "image " + image_file + " is " + sizeText(view.image.width, view.image.height) + " but " + camera_label +
                        " expects " + sizeText(in.width, in.height));
      result.push_back(std::move(view));
    }
    return result;
  }

  std::filesystem::path path_;
  std::string file_;
  std::filesystem::path folder_;
  const mesh::TriangleMesh& mesh_;
  std::optional<RigOptions> rig_;
  std::optional<std::vector<Camera>> rig_cameras_;
};

// The view's own name without the "<set>/" prefix that loadCapture adds; it becomes part of file names.
std::string plainViewName(const ThermalView& view, const std::string& set, const std::string& context) {
  std::string name = view.name;
  if (name.starts_with(set + "/")) name.erase(0, set.size() + 1);
  if (name.empty() || name == "." || name == ".." || name.find_first_of("/\\") != std::string::npos ||
      std::any_of(name.begin(), name.end(), [](unsigned char c) { return c < 0x20; }))
    throw InputError(context + ".name: '" + view.name + "' cannot be used in a file name");
  return name;
}

}  // namespace

Capture loadCapture(const std::filesystem::path& json_path, const mesh::TriangleMesh& mesh) {
  return CaptureReader(json_path, mesh).read();
}

void writeCapture(const std::filesystem::path& folder, const Capture& capture, const ImageWriteOptions& image_options) {
  const std::string where = folder.string();
  std::error_code ec;
  std::filesystem::create_directories(folder, ec);
  if (ec || !std::filesystem::is_directory(folder)) throw InputError(where + ": cannot create capture folder: " + ec.message());
  if (image_options.float_tiff) throw InputError(where + ": capture images are 16-bit PNG; float_tiff is not available here");

  // Check every image before writing anything, so a capture that cannot be stored leaves no files.
  for (const auto* set : {&capture.T, &capture.tau})
    for (const ThermalView& view : *set)
      for (std::size_t p = 0; p < view.image.celsius.size(); ++p) {
        const double raw = std::round((double(view.image.celsius[p]) - image_options.offset) / image_options.scale);
        if (!(raw >= 0 && raw <= 65535))
          throw InputError(where + ": view " + view.name + ": pixel " + std::to_string(p) + " (" +
                           std::to_string(view.image.celsius[p]) + " degC) does not fit a 16-bit PNG with scale " +
                           std::to_string(image_options.scale) + " and offset " + std::to_string(image_options.offset));
      }

  nlohmann::ordered_json root;
  root["format"] = kFormat;
  root["version"] = kVersion;
  if (capture.body_part) root["body_part"] = *capture.body_part;
  if (capture.ambient_celsius) {
    if (!std::isfinite(*capture.ambient_celsius)) throw InputError(where + ": ambient_celsius is not finite");
    root["ambient_celsius"] = *capture.ambient_celsius;
  }
  const std::pair<const char*, const std::vector<ThermalView>*> sets[] = {{"T", &capture.T}, {"tau", &capture.tau}};
  for (const auto& [set, views] : sets) {
    const std::string key = set;
    if (views->empty() || views->size() > kMaxViews)
      throw InputError(where + ": " + key + ": " + std::to_string(views->size()) + " views, expected 1 to " + std::to_string(kMaxViews));
    nlohmann::ordered_json block;
    block["scale"] = image_options.scale;
    block["offset"] = image_options.offset;
    block["views"] = nlohmann::ordered_json::array();
    std::map<std::string, std::size_t> seen;
    for (std::size_t i = 0; i < views->size(); ++i) {
      const ThermalView& view = (*views)[i];
      const std::string context = where + ": " + key + ".views[" + std::to_string(i) + "]";
      const std::string name = plainViewName(view, key, context);
      if (auto [it, inserted] = seen.emplace(name, i); !inserted)
        throw InputError(context + ".name: duplicate view name '" + name + "' (also " + key + ".views[" + std::to_string(it->second) + "])");
      validateCamera(view.camera, context + ".camera");
      const auto& in = view.camera.intrinsics;
      if (view.image.width != in.width || view.image.height != in.height)
        throw InputError(context + ": image is " + sizeText(view.image.width, view.image.height) + " but its camera expects " +
                         sizeText(in.width, in.height));
      const std::string stem = key + "_" + name;
      saveCamera(folder / (stem + ".yml"), view.camera);
      writeThermalImage(folder / (stem + ".png"), view.image, image_options);
      block["views"].push_back({{"name", name}, {"image", stem + ".png"}, {"camera", stem + ".yml"}});
    }
    root[key] = std::move(block);
  }
  // Written last: a capture.json on disk always refers to files that exist.
  writeFileAtomically(folder / "capture.json", [&](std::ostream& os) { os << root.dump(2) << '\n'; });
}

}  // namespace castforge::thermal
