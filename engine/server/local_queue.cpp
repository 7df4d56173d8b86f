// The embedded queue of one node: the SQLite JobStore behind the JobQueue interface. Its workers are
// threads of the serve process itself, so "alive" is the heartbeats this process received.

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <chrono>
#include <mutex>
#include <thread>

#include "core/error.h"
#include "server/job_queue.h"

namespace castforge::server {

namespace {

double now() { return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count(); }

// One serve per database: a second one would requeue the first one's running jobs at its start.
int lockDatabase(const std::filesystem::path& database) {
  const std::string lock = database.string() + ".lock";
  const int fd = ::open(lock.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0600);
  if (fd < 0) throw InputError(lock + ": cannot be created (is the data folder writable?)");
  if (::flock(fd, LOCK_EX | LOCK_NB) != 0) {
    ::close(fd);
    throw InputError(database.string() + " is in use by another castforge serve (one serve per data folder with the local queue; "
                     "use --queue redis://... for several nodes)");
  }
  return fd;
}

class LocalQueue final : public JobQueue {
 public:
  explicit LocalQueue(const std::filesystem::path& database) : lock_fd_(lockDatabase(database)), store_(database) {}
  ~LocalQueue() override { ::close(lock_fd_); }
  std::string name() const override { return "local"; }
  void submit(const std::string& id, const std::string& job_json, const std::string& owner) override {
    store_.enqueue(id, job_json, owner);
  }
  std::optional<JobRecord> get(const std::string& id) override { return store_.get(id); }
  bool cancel(const std::string& id) override { return store_.cancel(id); }
  std::map<JobState, std::size_t> counts() override { return store_.counts(); }
  std::size_t workersAlive(double within_s) override {
    std::lock_guard lock(mutex_);
    std::size_t n = 0;
    for (const auto& [worker, t] : heartbeats_) n += now() - t <= within_s;
    return n;
  }
  std::vector<std::string> finishedTimings() override { return store_.finishedTimings(); }
  bool remove(const std::string& id) override { return store_.remove(id); }
  std::vector<std::string> endedBefore(double unix_s, std::size_t limit) override { return store_.endedBefore(unix_s, limit); }
  std::optional<JobRecord> claim(const std::string& worker, double wait_s) override {
    // SQLite has no blocking read: poll, briefly.
    const double until = now() + wait_s;
    for (;;) {
      if (auto job = store_.claim(worker)) return job;
      if (now() >= until) return std::nullopt;
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
  }
  void progress(const std::string& id, const std::string& stage, double fraction) override { store_.progress(id, stage, fraction); }
  bool cancelRequested(const std::string& id) override { return store_.cancelRequested(id); }
  void finish(const std::string& id, JobState state, const std::string& error, const std::string& timings_json) override {
    store_.finish(id, state, error, timings_json);
  }
  void release(const std::string& id) override { store_.release(id); }
  void retry(const std::string& id, const std::string& error, double delay_s) override { store_.retry(id, error, delay_s); }
  void deadLetter(const std::string& id, const std::string& error) override { store_.finish(id, JobState::Failed, error, ""); }
  void heartbeat(const std::string& worker) override {
    std::lock_guard lock(mutex_);
    heartbeats_[worker] = now();
  }

  int lock_fd_;
  JobStore store_;

 private:
  std::mutex mutex_;
  std::map<std::string, double> heartbeats_;
};

}  // namespace

std::unique_ptr<JobQueue> openLocalQueue(const std::filesystem::path& database, int max_deliveries) {
  auto q = std::make_unique<LocalQueue>(database);
  q->store_.requeueRunning(max_deliveries);
  return q;
}

RedisQueueOptions parseRedisUrl(const std::string& url, const std::string& field) {
  RedisQueueOptions o;
  const std::string scheme = "redis://";
  if (url.rfind(scheme, 0) != 0) throw InputError(field + " = " + url + " must be local or redis://HOST[:PORT][/STREAM]");
  std::string rest = url.substr(scheme.size());
  const auto slash = rest.find('/');
  if (slash != std::string::npos) {
    if (slash + 1 < rest.size()) o.stream = rest.substr(slash + 1);
    rest = rest.substr(0, slash);
  }
  const auto colon = rest.rfind(':');
  if (colon != std::string::npos) {
    const std::string port = rest.substr(colon + 1);
    char* end = nullptr;
    const long p = std::strtol(port.c_str(), &end, 10);
    if (port.empty() || *end || p < 1 || p > 65535) throw InputError(field + " = " + url + ": the port must be 1 to 65535");
    o.port = int(p);
    rest = rest.substr(0, colon);
  }
  if (rest.empty()) throw InputError(field + " = " + url + " names no host");
  o.host = rest;
  return o;
}

std::unique_ptr<JobQueue> openJobQueue(const std::string& queue, const std::filesystem::path& data_dir,
                                       const RedisQueueOptions& redis) {
  if (queue == "local") return openLocalQueue(data_dir / "jobs.sqlite", redis.max_deliveries);
  RedisQueueOptions o = parseRedisUrl(queue, "--queue");
  o.group = redis.group;
  o.claim_idle_s = redis.claim_idle_s;
  o.max_deliveries = redis.max_deliveries;
  o.password = redis.password;
  return openRedisQueue(o);
}

}  // namespace castforge::server
