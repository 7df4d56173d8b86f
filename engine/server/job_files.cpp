#include "server/job_files.h"

#include <nlohmann/json.hpp>

#include <cctype>
#include <fstream>

#include "core/error.h"

namespace castforge::server {

namespace fs = std::filesystem;
using nlohmann::json;

JobPaths JobPaths::of(const fs::path& data_dir, const std::string& id) {
  JobPaths p;
  p.dir = data_dir / "jobs" / id;
  p.input = p.dir / "input";
  p.job_file = p.dir / "job.json";
  p.result = p.dir / "result";
  p.previews = p.dir / "previews";
  return p;
}

void validate(const UploadLimits& limits, const std::string& path) {
  if (limits.max_total_bytes == 0) throw InputError(path + ".max_total_bytes = 0 must be positive");
  if (limits.max_files == 0) throw InputError(path + ".max_files = 0 must be positive");
  if (limits.max_file_bytes == 0) throw InputError(path + ".max_file_bytes = 0 must be positive");
}

fs::path safeUploadPath(std::string_view name) {
  const auto refuse = [&](const std::string& why) -> fs::path {
    throw InputError("file name \"" + std::string(name) + "\": " + why);
  };
  if (name.empty()) return refuse("is empty");
  if (name.size() > 255) return refuse("is longer than 255 characters");
  fs::path out;
  std::size_t depth = 0, start = 0;
  while (start <= name.size()) {
    const std::size_t end = std::min(name.find('/', start), name.size());
    const std::string_view part = name.substr(start, end - start);
    if (part.empty()) return refuse(start == 0 ? "is absolute (names are relative to the job's folder)" : "has an empty component");
    if (part == "." || part == "..") return refuse("has a '" + std::string(part) + "' component (names stay inside the job's folder)");
    if (part[0] == '.') return refuse("has a component starting with '.'");
    for (char c : part)
      if (!std::isalnum(static_cast<unsigned char>(c)) && c != '.' && c != '_' && c != '-')
        return refuse("may hold only letters, digits, '.', '_', '-' and '/'");
    if (++depth > 8) return refuse("is more than 8 folders deep");
    out /= std::string(part);
    start = end + 1;
  }
  return out;
}

namespace {

// The images and camera files a capture.json names are read from its folder (thermal/capture.h): each
// must be a safe relative name of an uploaded file, so a capture cannot reach outside the job's folder.
void checkCaptureFiles(const std::string& capture_file) {
  std::ifstream in(capture_file);
  const json capture = json::parse(in, nullptr, false);
  if (!capture.is_object()) return;  // the capture reader names what is wrong with it
  const fs::path folder = fs::path(capture_file).parent_path();
  for (const char* set : {"T", "tau"}) {
    if (!capture.contains(set) || !capture[set].is_object() || !capture[set].contains("views") || !capture[set]["views"].is_array()) continue;
    std::size_t index = 0;
    for (const json& view : capture[set]["views"]) {
      for (const char* key : {"image", "camera"}) {
        if (!view.is_object() || !view.contains(key) || !view[key].is_string()) continue;
        const std::string name = view[key].get<std::string>();
        const std::string field = std::string("capture.json: ") + set + ".views[" + std::to_string(index) + "]." + key;
        try {
          const fs::path file = folder / safeUploadPath(name);
          std::error_code ec;
          if (!fs::is_regular_file(file, ec))
            throw InputError("names no uploaded file (send it beside capture.json, under the name capture.json gives it)");
        } catch (const InputError& e) {
          throw InputError(field + " = \"" + name + "\": " + e.what());
        }
      }
      ++index;
    }
  }
}

}  // namespace

std::string resolveJobFiles(const std::string& job_json, const JobPaths& paths) {
  json job;
  try {
    job = json::parse(job_json);
  } catch (const json::parse_error& e) {
    throw InputError(std::string("job.json: not JSON: ") + e.what());
  }
  if (!job.is_object()) throw InputError("job.json: the job must be a JSON object (docs/design-job.md)");
  const auto resolve = [&](json& object, const char* key, const std::string& field) {
    if (!object.is_object() || !object.contains(key) || object[key].is_null()) return;
    if (!object[key].is_string()) return;  // parseDesignJob names the wrong type
    const std::string name = object[key].get<std::string>();
    fs::path relative;
    try {
      relative = safeUploadPath(name);
    } catch (const InputError& e) {
      throw InputError("job.json: " + field + ": " + e.what());
    }
    const fs::path file = paths.input / relative;
    std::error_code ec;
    if (!fs::is_regular_file(file, ec))
      throw InputError("job.json: " + field + " = \"" + name + "\" names no uploaded file (send it in the same request)");
    object[key] = file.string();
  };
  if (job.contains("input")) resolve(job["input"], "mesh", "input.mesh");
  if (job.contains("input")) {
    resolve(job["input"], "capture", "input.capture");
    if (job["input"].is_object() && job["input"].contains("capture") && job["input"]["capture"].is_string())
      checkCaptureFiles(job["input"]["capture"].get<std::string>());
  }
  if (job.contains("fea")) resolve(job["fea"], "load_case", "fea.load_case");
  job["output"] = paths.result.string();
  return job.dump();
}

}  // namespace castforge::server
