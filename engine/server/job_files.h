#pragma once
// @brief Where a server job's files live on the data store, and the rules that keep a client's file
// names inside it (docs/server.md):
//
//   DATA/jobs/<id>/input/<name>   the uploaded files, under the names the client gave (checked here)
//   DATA/jobs/<id>/job.json       the job as submitted, its file fields naming uploaded files
//   DATA/jobs/<id>/result/        the design folder, complete or absent (OutputFolder's swap)
//   DATA/jobs/<id>/previews/      pictures of the result (C.png, stress.png), complete or absent
//
//   const JobPaths paths = JobPaths::of(data, id);
//   std::filesystem::path p = paths.input / safeUploadPath("capture/T_front.png");   // InputError on "../x"
//   std::string runnable = resolveJobFiles(job_json, paths);   // input.mesh etc. made absolute, output set
//
// The stored job keeps the client's relative names, so a worker on another machine that mounts the
// same store elsewhere resolves them against its own DATA.

#include <cstddef>
#include <filesystem>
#include <string>
#include <string_view>

namespace castforge::server {

struct JobPaths {
  std::filesystem::path dir, input, job_file, result, previews;
  static JobPaths of(const std::filesystem::path& data_dir, const std::string& id);
};

/// Limits on one submission (413 past them). Defaults suit scans of a limb (tens of MB) and a capture
/// of up to 16 images.
struct UploadLimits {
  std::size_t max_total_bytes = std::size_t(1) << 30;  ///< the whole request body, 1 GiB
  std::size_t max_files = 64;                          ///< files in one submission
  std::size_t max_file_bytes = std::size_t(512) << 20; ///< one file, 512 MiB
};
/// InputError naming `path` ("serve.max_upload_mb") and the value for a zero limit.
void validate(const UploadLimits& limits, const std::string& path);

/// A client's file name as a relative path inside the job's input folder: components of letters,
/// digits, '.', '_', '-', none empty, "." or "..", none starting with '.', at most 8 deep and 255
/// characters. InputError "file name \"../x\": ..." otherwise (never a path outside the folder).
std::filesystem::path safeUploadPath(std::string_view name);

/// The submitted job (docs/design-job.md) with its file fields (input.mesh, input.capture,
/// fea.load_case) resolved against `paths.input` (each must be a safe name of a file there, and so
/// must every image and camera file the capture names, relative to it: InputError naming the field) and `output` set to paths.result (a client's own output is ignored:
/// the server decides where results go). Throws InputError for JSON that is not an object.
std::string resolveJobFiles(const std::string& job_json, const JobPaths& paths);

}  // namespace castforge::server
