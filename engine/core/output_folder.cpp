#include "core/output_folder.h"

#include <fcntl.h>
#include <signal.h>
#include <stdio.h>
#include <sys/file.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <string>

#include "core/atomic_file.h"
#include "core/error.h"

namespace castforge {

namespace fs = std::filesystem;

namespace {

std::atomic<bool> g_interrupted{false};
std::atomic<unsigned> g_staging_counter{0};

extern "C" void onInterrupt(int) { g_interrupted.store(true); }

/// ".<name><suffix>" (appended step by step: GCC 12 warns falsely on "." + string).
std::string hiddenName(const fs::path& target, const char* suffix) {
  std::string s(1, '.');
  s += target.filename().string();
  s += suffix;
  return s;
}

/// ".<name>.tmp-" : the prefix of the target's staging folders.
std::string stagingPrefix(const fs::path& target) { return hiddenName(target, ".tmp-"); }

/// The pid in "<prefix><pid>-<n>", or 0 when the name is not one of ours.
pid_t stagingPid(const std::string& name, const std::string& prefix) {
  if (name.rfind(prefix, 0) != 0) return 0;
  const std::string rest = name.substr(prefix.size());
  const std::size_t dash = rest.find('-');
  if (dash == 0 || dash == std::string::npos) return 0;
  for (std::size_t i = 0; i < dash; ++i)
    if (rest[i] < '0' || rest[i] > '9') return 0;
  return pid_t(std::stol(rest.substr(0, dash)));
}

}  // namespace

void installInterruptHandlers() {
  struct sigaction action {};
  action.sa_handler = onInterrupt;
  sigemptyset(&action.sa_mask);
  action.sa_flags = 0;
  ::sigaction(SIGINT, &action, nullptr);
  ::sigaction(SIGTERM, &action, nullptr);
}

bool interruptRequested() { return g_interrupted.load(); }
void requestInterrupt() { g_interrupted.store(true); }
void throwIfInterrupted() {
  if (interruptRequested()) throw Cancelled("the run (SIGINT or SIGTERM)");
}

OutputFolder::OutputFolder(fs::path target, std::vector<std::string> markers) : target_(std::move(target)) {
  if (target_.empty()) throw InputError("the output folder is empty");
  if (target_.filename().empty()) target_ = target_.parent_path();  // "out/" -> "out"
  const fs::path normal = fs::absolute(target_).lexically_normal();
  if (normal.filename().empty() || normal.filename() == "." || normal.filename() == ".." || normal == normal.root_path())
    throw InputError(target_.string() + ": the output needs a folder of its own (it is replaced as a whole)");
  std::error_code ec;
  if (fs::exists(target_, ec) && !fs::is_directory(target_, ec))
    throw InputError(target_.string() + ": the output exists and is not a folder");
  if (fs::is_directory(target_, ec) && !fs::is_empty(target_, ec)) {
    bool ours = false;
    for (const std::string& m : markers) ours = ours || fs::exists(target_ / m, ec);
    if (!ours)
      throw InputError(target_.string() + ": the folder exists and holds files castforge did not write (no " +
                       (markers.empty() ? std::string("marker") : markers.front()) +
                       "); the output replaces its folder as a whole, so choose a new or empty one");
  }
  const fs::path parent = target_.has_parent_path() ? target_.parent_path() : fs::path(".");
  fs::create_directories(parent, ec);
  if (ec || !fs::is_directory(parent))
    throw InputError(target_.string() + ": cannot create the folder it goes in (" + parent.string() + "): " +
                     (ec ? ec.message() : std::string("not a folder")));
  if (::access(parent.c_str(), W_OK | X_OK) != 0)
    throw InputError(target_.string() + ": the folder it goes in (" + parent.string() + ") is not writable: " +
                     std::strerror(errno));

  // One run per target: an advisory lock beside it (it outlives the folder swap).
  lock_path_ = parent / hiddenName(target_, ".lock");
  lock_fd_ = ::open(lock_path_.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (lock_fd_ < 0)
    throw InputError(target_.string() + ": cannot create the lock file " + lock_path_.string() + ": " + std::strerror(errno));
  if (::flock(lock_fd_, LOCK_EX | LOCK_NB) != 0) {
    std::string holder;
    std::ifstream(lock_path_) >> holder;
    ::close(lock_fd_);
    lock_fd_ = -1;
    throw FolderBusyError(target_.string() + ": another castforge run is writing this folder" +
                     (holder.empty() ? std::string() : " (pid " + holder + ")") + "; wait for it or choose another --out");
  }
  const std::string pid = std::to_string(::getpid()) + "\n";
  if (::ftruncate(lock_fd_, 0) == 0) (void)!::write(lock_fd_, pid.data(), pid.size());

  // Leftovers of runs that were killed (SIGKILL, power loss): their staging folders.
  const std::string prefix = stagingPrefix(target_);
  for (const auto& entry : fs::directory_iterator(parent, ec)) {
    const pid_t owner = stagingPid(entry.path().filename().string(), prefix);
    if (owner > 0 && (owner == ::getpid() || processIsGone(owner))) fs::remove_all(entry.path(), ec);
  }

  staging_ = parent / (prefix + std::to_string(::getpid()) + "-" + std::to_string(g_staging_counter++));
  fs::create_directory(staging_, ec);
  if (ec) {
    ::close(lock_fd_);
    lock_fd_ = -1;
    throw InputError(target_.string() + ": cannot create the staging folder " + staging_.string() + ": " + ec.message());
  }
}

OutputFolder::~OutputFolder() {
  std::error_code ec;
  if (!committed_) fs::remove_all(staging_, ec);
  if (lock_fd_ >= 0) ::close(lock_fd_);  // releases the flock
}

void OutputFolder::commit() {
  throwIfInterrupted();
  std::error_code ec;
  if (fs::exists(target_, ec)) {
    // Atomic swap: the target becomes the new folder, the staging path holds the previous one.
    if (::renameat2(AT_FDCWD, staging_.c_str(), AT_FDCWD, target_.c_str(), RENAME_EXCHANGE) != 0)
      throw Error(target_.string() + ": cannot put the new folder in place: " + std::strerror(errno));
    committed_ = true;
    fs::remove_all(staging_, ec);  // the previous folder; a failure here leaves a stale staging folder the next run removes
  } else {
    fs::rename(staging_, target_, ec);
    if (ec) throw Error(target_.string() + ": cannot put the new folder in place: " + ec.message());
    committed_ = true;
  }
}

}  // namespace castforge
