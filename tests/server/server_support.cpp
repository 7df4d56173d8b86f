#include "server/server_support.h"

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <fstream>
#include <regex>
#include <thread>

#include "support/test_support.h"

namespace castforge::test {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {
const fs::path& scanDir() {
  static const fs::path dir = [] {
    const fs::path d = scratchDir("server_forearm_scan_" + std::to_string(::getpid()));
    const auto r = runCommand(std::string(CASTFORGE_EXE) + " sample forearm --triangles 20000 -o " + (d / "forearm20k.ply").string() +
                              " --thermal " + (d / "thermal").string() + " 2>&1");
    EXPECT_EQ(r.exit_code, 0) << r.output;
    return d;
  }();
  return dir;
}
}  // namespace

const fs::path& forearmScan() {
  static const fs::path scan = scanDir() / "forearm20k.ply";
  return scan;
}
const fs::path& forearmCapture() {
  static const fs::path capture = scanDir() / "thermal" / "capture" / "capture.json";
  return capture;
}

nlohmann::json smallJob(const std::string& mesh, double z0, const std::string& capture) {
  nlohmann::json job = {{"input",
                         {{"mesh", mesh},
                          {"body_part", "forearm"},
                          {"remesh", false},
                          {"region", {{0, 0, z0, 0, 0, 1}, {0, 0, z0 + 40, 0, 0, -1}}}}},
                        {"pattern", {{"cells", 40}, {"max_iterations", 15}}},
                        {"thickness", {{"sigma_bar_mpa", 100}, {"max_iterations", 1}}},
                        {"fea", {{"voxel_size_mm", 3}}}};
  if (capture.empty())
    job["input"]["thermal"] = "synthetic";
  else
    job["input"]["capture"] = capture;
  return job;
}

void Child::kill(int signal) const {
  if (pid > 0) ::kill(pid, signal);
}
int Child::wait() {
  if (pid <= 0) return -1;
  int status = 0;
  ::waitpid(pid, &status, 0);
  pid = -1;
  return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
}
bool Child::alive() const { return pid > 0 && ::waitpid(pid, nullptr, WNOHANG) == 0; }
std::string Child::output() const { return readFile(log); }

Child startCastforge(const std::string& args, const fs::path& log) {
  Child c;
  c.log = log;
  const std::string command = "exec " + std::string(CASTFORGE_EXE) + " " + args + " >" + log.string() + " 2>&1";
  c.pid = ::fork();
  if (c.pid == 0) {
    ::execl("/bin/sh", "sh", "-c", command.c_str(), static_cast<char*>(nullptr));
    ::_exit(127);
  }
  return c;
}

int servePort(const Child& serve, double timeout_s) {
  int port = 0;
  waitFor(
      [&] {
        std::smatch m;
        const std::string log = serve.output();
        static const std::regex listening("listening on [0-9.]+:([0-9]+)");
        if (std::regex_search(log, m, listening)) port = std::stoi(m[1]);
        return port > 0 || !serve.alive();
      },
      timeout_s);
  return port;
}

bool waitFor(const std::function<bool()>& done, double timeout_s, double interval_s) {
  const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  for (;;) {
    if (done()) return true;
    if (std::chrono::steady_clock::now() > until) return false;
    std::this_thread::sleep_for(std::chrono::duration<double>(interval_s));
  }
}

namespace {
nlohmann::json withoutTimings(const nlohmann::json& v) {
  if (v.is_object()) {
    nlohmann::json out = nlohmann::json::object();
    for (const auto& [k, x] : v.items()) {
      const bool timing = k == "timings_s" || k == "outputs" || (k.size() > 2 && (k.ends_with("_s") || k.ends_with("_ms")));
      // Input files are compared by name: the server reads them from its store, the reference run
      // from where they were made.
      if (!timing) out[k] = (k == "mesh" || k == "capture") && x.is_string() ? json(fs::path(x.get<std::string>()).filename().string()) : withoutTimings(x);
    }
    return out;
  }
  if (v.is_array()) {
    nlohmann::json out = nlohmann::json::array();
    for (const auto& x : v) out.push_back(withoutTimings(x));
    return out;
  }
  return v;
}
}  // namespace

bool sameResults(const fs::path& a, const fs::path& b, std::string& why) {
  std::vector<std::string> names_a, names_b;
  for (const auto& e : fs::directory_iterator(a)) names_a.push_back(e.path().filename().string());
  for (const auto& e : fs::directory_iterator(b)) names_b.push_back(e.path().filename().string());
  std::sort(names_a.begin(), names_a.end());
  std::sort(names_b.begin(), names_b.end());
  if (names_a != names_b) {
    why = "the folders hold different files";
    return false;
  }
  for (const std::string& name : names_a) {
    if (name == "metrics.json") {
      if (withoutTimings(nlohmann::json::parse(readFile(a / name))) != withoutTimings(nlohmann::json::parse(readFile(b / name)))) {
        why = "metrics.json differs beyond its timings";
        return false;
      }
    } else if (readFile(a / name) != readFile(b / name)) {
      why = name + " differs";
      return false;
    }
  }
  return !names_a.empty() || (why = "both folders are empty", false);
}

std::string testRedis() {
  const char* r = std::getenv("CASTFORGE_TEST_REDIS");
  return r ? r : "";
}

}  // namespace castforge::test
