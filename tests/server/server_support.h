#pragma once
// @brief What the design-server tests share: a small job (a 40 mm piece of the forearm sample, 40
// cells: ~3 s), child processes of the castforge binary, and waiting with a deadline.

#include <nlohmann/json.hpp>
#include <sys/types.h>

#include <chrono>
#include <filesystem>
#include <functional>
#include <string>

namespace castforge::test {

/// The forearm sample at ~20k triangles as a scan file, made once per test process, and its
/// synthetic thermal capture (capture.json beside 16 images and camera files; docs/capture-format.md).
const std::filesystem::path& forearmScan();
const std::filesystem::path& forearmCapture();
/// A job (docs/design-job.md) on forearmScan() cut to z in [z0, z0 + 40] mm, 40 cells, one FEA run:
/// ~3 s on this project's 2-core machine; thermal synthetic, or the capture file `capture` names.
/// `mesh` names the scan as the job should (a path, or the upload name).
nlohmann::json smallJob(const std::string& mesh, double z0 = 100, const std::string& capture = {});

/// A castforge child process (its own process; stdout and stderr into `log`).
struct Child {
  pid_t pid = -1;
  std::filesystem::path log;
  /// Sends `signal`; then wait() for the exit.
  void kill(int signal) const;
  int wait();
  bool alive() const;
  std::string output() const;
};
/// Starts `castforge <args>` (CASTFORGE_EXE).
Child startCastforge(const std::string& args, const std::filesystem::path& log);
/// The port a `castforge serve --listen 127.0.0.1:0` child listens on (from its log), waiting for it.
int servePort(const Child& serve, double timeout_s = 20);

/// Calls `done` until it is true or `timeout_s` passed; returns its last answer.
bool waitFor(const std::function<bool()>& done, double timeout_s, double interval_s = 0.1);

/// Every file of two result folders is byte-identical, metrics.json without its timings (keys ending
/// in _s or _ms, timings_s) and output paths, its input files by name; `why` names the first difference.
bool sameResults(const std::filesystem::path& a, const std::filesystem::path& b, std::string& why);

/// "127.0.0.1:PORT" of the Redis server castforge.sh test started (CASTFORGE_TEST_REDIS), or empty.
std::string testRedis();

}  // namespace castforge::test
