#include "server/job_files.h"

#include <nlohmann/json.hpp>

#include <cctype>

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
  if (job.contains("input")) resolve(job["input"], "capture", "input.capture");
  if (job.contains("fea")) resolve(job["fea"], "load_case", "fea.load_case");
  job["output"] = paths.result.string();
  return job.dump();
}

}  // namespace castforge::server
