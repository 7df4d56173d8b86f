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
#include "core/json_fields.h"
#include "core/text.h"
#include "thermal/flir.h"

namespace castforge::thermal {

namespace {

using nlohmann::json;

constexpr const char* kFormat = "castforge-capture";
constexpr int kVersion = 1;
constexpr std::size_t kMaxViews = 8;

std::string sizeText(int w, int h) { return std::to_string(w) + "x" + std::to_string(h); }

// Everything the loader reports goes through core/json_fields.h, so every message starts with the
// file and the field path ("capture.json: rig.camera.fx = 0 must be a positive number").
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
    JsonFields top(root, "", file_);
    top.allow({"format", "version", "body_part", "ambient_celsius", "rig", "T", "tau"});
    top.finish();

    const json& format = top.required("format", std::string("\"") + kFormat + "\"");
    if (!format.is_string() || format.get<std::string>() != kFormat)
      top.fail("format", format, std::string("must be \"") + kFormat + "\"");
    const json& version = top.required("version", std::to_string(kVersion));
    if (!version.is_number_integer() || version.get<long long>() != kVersion)
      top.fail("version", version, "must be " + std::to_string(kVersion));

    Capture capture;
    if (top.has("body_part")) {
      std::string body_part;
      top.nonEmptyString("body_part", body_part);
      capture.body_part = body_part;
    }
    if (top.has("ambient_celsius")) {
      double ambient = 0;
      top.numberIn("ambient_celsius", ambient, -50, 150);
      capture.ambient_celsius = ambient;
    }
    if (auto rig = top.object("rig")) readRig(*rig);
    capture.T = readSet(top, "T");
    capture.tau = readSet(top, "tau");
    return capture;
  }

 private:
  void readRig(JsonFields& rig) {
    rig.allow({"count", "distance_mm", "height_fraction", "start_angle_deg", "camera"});
    rig.finish();
    RigOptions options;
    rig.required("count", "the number of cameras around the limb");
    rig.numberIn("count", options.count, 1, double(kMaxViews), false, /*whole_floats=*/true);
    rig.required("distance_mm", "camera distance from the limb axis");
    rig.positive("distance_mm", options.distance_mm);
    options.height_fraction = 0.5;
    rig.numberIn("height_fraction", options.height_fraction, 0, 1);
    options.start_angle_deg = 0.0;
    rig.number("start_angle_deg", options.start_angle_deg);
    rig.required("camera", "the intrinsics every rig camera shares");
    JsonFields camera = *rig.object("camera");
    camera.allow({"fx", "fy", "cx", "cy", "distortion", "width", "height"});
    camera.finish();
    auto& in = options.intrinsics;
    for (const char* key : {"fx", "fy", "cx", "cy", "width", "height"}) camera.required(key);
    camera.positive("fx", in.fx);
    camera.positive("fy", in.fy);
    camera.number("cx", in.cx);
    camera.number("cy", in.cy);
    camera.numberIn("width", in.width, 1, 1000000, false, /*whole_floats=*/true);
    camera.numberIn("height", in.height, 1, 1000000, false, /*whole_floats=*/true);
    in.distortion = {};
    if (const json* d = camera.array("distortion")) {
      if (d->size() < 4 || d->size() > 5) camera.fail(camera.name("distortion"), *d, "must be 4 or 5 numbers (k1 k2 p1 p2 [k3])");
      for (std::size_t i = 0; i < d->size(); ++i)
        in.distortion[i] = camera.numberValue<double>((*d)[i], camera.name("distortion") + "[" + std::to_string(i) + "]");
    }
    rig_ = options;
  }

  PoseHint readHint(JsonFields& v) {
    JsonFields h = *v.object("hint");
    h.allow({"angle_deg", "distance_mm", "height_fraction"});
    h.finish();
    PoseHint hint;
    h.required("angle_deg", "the view's angle around the limb in the rig's convention");
    h.number("angle_deg", hint.angle_deg);
    h.required("distance_mm", "roughly how far the camera was from the limb axis");
    h.positive("distance_mm", hint.distance_mm);
    h.numberIn("height_fraction", hint.height_fraction, 0, 1);
    return hint;
  }

  const std::vector<Camera>& rigCamerasOnce() {
    if (!rig_cameras_) {
      try {
        rig_cameras_ = rigCameras(mesh_, *rig_);
      } catch (const InputError& e) {
        throw InputError(file_ + ": rig: " + e.what());
      }
    }
    return *rig_cameras_;
  }

  std::vector<ThermalView> readSet(JsonFields& top, const char* set) {
    const std::string key = set;
    top.required(set, "an object with \"views\"");
    JsonFields block = *top.object(set);
    block.allow({"scale", "offset", "views"});
    block.finish();
    double set_scale = 1.0, set_offset = 0.0;
    block.number("scale", set_scale);
    block.number("offset", set_offset);
    if (set_scale == 0) block.fail(block.name("scale"), *block.value("scale"), "must not be 0");
    block.required("views", "an array of views");
    const json& views = *block.array("views");
    if (views.empty() || views.size() > kMaxViews)
      block.fail(block.name("views"), "has " + std::to_string(views.size()) + " views, expected 1 to " + std::to_string(kMaxViews));

    std::vector<ThermalView> result;
    std::map<std::string, std::size_t> seen;
    for (std::size_t i = 0; i < views.size(); ++i) {
      JsonFields v = block.element(views, "views", i);
      const std::string& vpath = v.path();
      v.allow({"name", "image", "camera", "rig_index", "hint", "scale", "offset", "emissivity", "distance_mm", "reflected_celsius"});
      v.finish();
      std::string name, image_file;
      v.required("name", "the view's name");
      v.nonEmptyString("name", name);
      if (name.find_first_of("/\\") != std::string::npos)
        v.fail(v.name("name"), json(name), "must not contain '/' or '\\'");
      if (auto [it, inserted] = seen.emplace(name, i); !inserted)
        v.fail(v.name("name"), json(name), "is a duplicate view name (also " + block.name("views") + "[" + std::to_string(it->second) + "])");
      v.required("image", "the image file");
      v.nonEmptyString("image", image_file);
      const bool has_camera = v.has("camera"), has_rig = v.has("rig_index"), has_hint = v.has("hint");
      if (has_camera && has_rig) v.fail(vpath, "gives both 'camera' and 'rig_index' (give one)");
      if (has_rig && has_hint) v.fail(vpath, "gives both 'rig_index' and 'hint' (a rig camera's pose is known)");
      if (!has_camera && !has_rig && !has_hint)
        v.fail(vpath, "needs 'camera' (a camera file), 'rig_index', or a 'hint' to find its pose from the image");

      ThermalView view;
      view.name = key + "/" + name;
      if (has_hint) view.hint = readHint(v);
      std::string camera_label;
      if (has_camera) {
        std::string camera_file;
        v.nonEmptyString("camera", camera_file);
        bool has_pose = true;
        try {
          view.camera = loadCamera(folder_ / camera_file, has_hint ? &has_pose : nullptr);
        } catch (const InputError& e) {
          v.fail(v.name("camera"), std::string("cannot be read: ") + e.what());
        }
        view.posed = has_pose;
        camera_label = "camera " + camera_file;
      } else if (has_hint) {
        view.posed = false;  // intrinsics from the FLIR file's field of view, below
      } else {
        if (!rig_) v.fail(v.name("rig_index"), *v.value("rig_index"), "is given but the file has no 'rig' block");
        int index = 0;
        v.numberIn("rig_index", index, 0, double(rig_->count - 1), false, /*whole_floats=*/true);
        view.camera = rigCamerasOnce()[std::size_t(index)];
        camera_label = "rig camera " + std::to_string(index);
      }

      ImageSource source;
      source.file = folder_ / image_file;
      // A FLIR radiometric file carries its own calibration: the set's scale and offset do not apply
      // to it, and a view's own would be a mistake; its scene parameters may be overridden instead.
      const std::string ext = lowerExtension(source.file);
      const bool flir = ext == ".fff" || ext == ".jpg" || ext == ".jpeg" || (ext != ".csv" && isFlirFile(source.file));
      if (flir) {
        for (const char* key : {"scale", "offset"})
          if (v.has(key)) v.fail(v.name(key), *v.value(key), "does not apply to the FLIR radiometric file " + image_file + " (it carries its calibration)");
        if (v.has("emissivity")) {
          double e = 0;
          v.numberIn("emissivity", e, 0, 1, /*open=*/false);
          if (!(e > 0)) v.fail(v.name("emissivity"), *v.value("emissivity"), "must be in (0, 1] (skin: 0.98)");
          source.radiometric.emissivity = e;
        }
        if (v.has("distance_mm")) {
          double d = 0;
          v.numberIn("distance_mm", d, 0, 1e6);
          source.radiometric.distance_mm = d;
        }
        if (v.has("reflected_celsius")) {
          double r = 0;
          v.numberIn("reflected_celsius", r, -100, 500);
          source.radiometric.reflected_celsius = r;
        }
      } else {
        for (const char* key : {"emissivity", "distance_mm", "reflected_celsius"})
          if (v.has(key)) v.fail(v.name(key), *v.value(key), "applies to FLIR radiometric files only, not " + image_file);
        source.scale = set_scale;
        source.offset = set_offset;
        v.number("scale", source.scale);
        v.number("offset", source.offset);
        if (source.scale == 0) v.fail(v.name("scale"), *v.value("scale"), "must not be 0");  // set scales are checked above
      }
      try {
        view.image = readThermalImage(source);
      } catch (const InputError& e) {
        v.fail(v.name("image"), std::string("cannot be read: ") + e.what());
      }
      view.source = source;
      if (!has_camera && has_hint) {
        // No camera file: a FLIR file's own field of view gives an ideal pinhole.
        if (!flir)
          v.fail(vpath, "has a hint but no 'camera' (its intrinsics): only a FLIR file records its field of view; give a camera file");
        try {
          view.camera.name = name;
          view.camera.intrinsics = intrinsicsFromFieldOfView(view.image.width, view.image.height,
                                                             readFlirFile(source.file).field_of_view_deg, image_file);
        } catch (const InputError& e) {
          v.fail(v.name("image"), e.what());
        }
        camera_label = "the field of view of " + image_file;
      }
      const auto& in = view.camera.intrinsics;
      if (view.image.width != in.width || view.image.height != in.height)
        v.fail(vpath, "has image " + image_file + " of " + sizeText(view.image.width, view.image.height) + " pixels, but " +
                          camera_label + " expects " + sizeText(in.width, in.height));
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
