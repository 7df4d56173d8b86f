#pragma once
// @brief The design server's client (`castforge submit`): a job file and the files it names sent as
// one multipart POST, its progress followed, its outputs downloaded into an all-or-nothing folder.
//
//   ServerClient client("http://127.0.0.1:8080", readClientToken("token"));
//   const Submission s = collectJobFiles("job.json", {});        // the scan, capture.json, its images
//   const std::string id = client.submit(s);
//   nlohmann::json state = client.wait(id, [](const nlohmann::json& job) { draw(job); return true; });
//   client.download(id, "out/cast");                             // every file of the result
//
// Errors name the server and carry its own message (400's field path): InputError for what the user
// gave (a job file naming a missing file; the server's 400, 401, 404, 413), Error for the rest (no
// answer, 409, 500).

#include <nlohmann/json.hpp>

#include <filesystem>
#include <functional>
#include <memory>
#include <string>
#include <utility>
#include <vector>

namespace castforge::server {

/// What one submission sends: the job JSON with its file fields rewritten to upload names, and each
/// file under its name.
struct Submission {
  std::string job_json;
  std::vector<std::pair<std::string, std::filesystem::path>> files;  ///< upload name, local file
};

/// Reads the job file (docs/design-job.md) and gathers the files it names: input.mesh as
/// "mesh/<file name>", input.capture as "capture/capture.json" with every image and camera file it
/// names beside it (their relative paths kept), fea.load_case as "load_case/<file name>"; paths in the
/// job resolve as `castforge design` resolves them (from the working directory), those in capture.json
/// from its folder. `extra` files go as their file names. The job's output is dropped (the server
/// decides where results go). InputError naming the field for a file that cannot be read.
Submission collectJobFiles(const std::filesystem::path& job_file, const std::vector<std::filesystem::path>& extra);

class ServerClient {
 public:
  /// `server`: http://HOST:PORT or https://HOST:PORT (a TLS proxy in front of serve, docs/server.md);
  /// `ca_file`: the PEM certificates that https trusts (empty: the system's). InputError naming the
  /// URL when it is not one.
  ServerClient(const std::string& server, std::string token, const std::filesystem::path& ca_file = {});
  ~ServerClient();
  /// How long a request keeps being retried while the server gives no answer or answers 502, 503 or
  /// 504 (a restart, a proxy without its upstream), with backoff from 0.5 s to 5 s; s (default 120).
  void setRetryDeadline(double seconds);
  /// POST /v1/jobs with a fresh Idempotency-Key, retried under the same key (so a retry whose first
  /// try did reach the server makes no second job); the job's id.
  std::string submit(const Submission& submission);
  /// GET /v1/jobs/{id}.
  nlohmann::json status(const std::string& id);
  /// Polls status every `interval_s` until the job is done, failed or cancelled; `on_update` sees each
  /// answer (false stops waiting: returns the last one).
  nlohmann::json wait(const std::string& id, const std::function<bool(const nlohmann::json&)>& on_update, double interval_s = 0.5);
  /// Every file of a done job into `folder` (staged, then swapped in: OutputFolder); returns the names.
  std::vector<std::string> download(const std::string& id, const std::filesystem::path& folder);
  /// DELETE /v1/jobs/{id}.
  nlohmann::json cancel(const std::string& id);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace castforge::server
