#include "core/atomic_file.h"

#include <signal.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <fstream>
#include <string>

#include "core/error.h"

namespace castforge {

bool processIsGone(long pid) { return pid > 0 && ::kill(pid_t(pid), 0) != 0 && errno == ESRCH; }

namespace {

/// Removes "<path>.tmp-<pid>" files of processes that are gone (a run killed while writing `path`).
void removeStaleTemporaries(const std::filesystem::path& path) {
  namespace fs = std::filesystem;
  const fs::path folder = path.has_parent_path() ? path.parent_path() : fs::path(".");
  const std::string prefix = path.filename().string() + ".tmp-";
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(folder, ec)) {
    const std::string name = entry.path().filename().string();
    if (name.rfind(prefix, 0) != 0) continue;
    const std::string pid = name.substr(prefix.size());
    if (pid.empty() || pid.size() > 9 || pid.find_first_not_of("0123456789") != std::string::npos) continue;
    const pid_t owner = pid_t(std::stol(pid));
    if (owner != ::getpid() && processIsGone(owner)) fs::remove(entry.path(), ec);
  }
}

}  // namespace

void writeFileAtomically(const std::filesystem::path& path, const std::function<void(std::ostream&)>& write) {
  namespace fs = std::filesystem;
  if (path.has_parent_path() && !fs::exists(path.parent_path()))
    throw InputError(path.string() + ": output folder " + path.parent_path().string() + " does not exist");
  removeStaleTemporaries(path);
  fs::path tmp = path;
  tmp += ".tmp-" + std::to_string(::getpid());
  try {
    {
      errno = 0;
      std::ofstream os(tmp, std::ios::binary | std::ios::trunc);
      const auto fail = [&](const std::string& what) {
        const int e = errno;
        const std::string message = path.string() + ": " + what + (e ? std::string(": ") + std::strerror(e) : std::string(" (disk full?)"));
        if (isTransientErrno(e)) throw TransientError(message);
        throw Error(message);
      };
      if (!os) fail("cannot open " + tmp.string() + " for writing");
      write(os);
      os.flush();
      if (!os) fail("write failed");
    }
    fs::rename(tmp, path);
  } catch (...) {
    std::error_code ec;
    fs::remove(tmp, ec);
    throw;
  }
}

}  // namespace castforge
