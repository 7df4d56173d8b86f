#pragma once
// @brief The design server's persistent job queue on one node (issue 19): jobs, their state, progress
// and errors in one SQLite database (WAL journal, so readers do not block the writer and a crash loses
// no committed change), shared by the HTTP threads and the workers of a `castforge serve` process.
//
//   JobStore store("data/jobs.sqlite");
//   store.requeueRunning();                       // at start: jobs a stopped server was running run again
//   const std::string id = store.enqueue(job_json);
//   if (auto job = store.claim("worker-1")) { ...; store.finish(job->id, JobState::Done); }
//
// Every change is one transaction; claim() takes the oldest queued job with BEGIN IMMEDIATE, so two
// workers (threads or processes on the same file) never claim the same job.

#include <cstdint>
#include <filesystem>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace castforge::server {

/// A fresh random job id: 32 lowercase hex digits (128 bits).
std::string newJobId();
/// True for what newJobId makes (ids from clients are checked with it before any lookup).
bool isJobId(std::string_view text);

enum class JobState { Queued, Running, Done, Failed, Cancelled };
const char* jobStateName(JobState state);
/// "queued", "running", "done", "failed" or "cancelled"; throws InputError naming the value otherwise.
JobState parseJobState(std::string_view text);

struct JobRecord {
  std::string id;
  JobState state = JobState::Queued;
  std::string job_json;           ///< the job as submitted (docs/design-job.md)
  std::string stage;              ///< the pipeline's current stage while running
  double fraction = 0;            ///< of that stage, 0 to 1
  std::string error;              ///< why it failed (one line), or why it was cancelled
  std::string worker;             ///< who runs or ran it
  int attempts = 0;               ///< claims so far (a job run again after a restart counts twice)
  bool cancel_requested = false;  ///< DELETE arrived while it was running: the worker's progress callback stops it
  double submitted_s = 0, started_s = 0, finished_s = 0;  ///< Unix time, s (0: not yet)
  std::string timings_json;       ///< a done job's stage durations, {"stage": seconds, ...} (metrics.json timings_s)
  std::string owner;              ///< the tenant that submitted it (tokens.h TokenIdentity::tenant); "" for jobs from before tenants
};

class JobStore {
 public:
  /// Opens (creating the file and its schema if needed) the database. Throws Error naming the file
  /// when it cannot be opened or is not a castforge job database.
  explicit JobStore(const std::filesystem::path& database);
  ~JobStore();
  JobStore(const JobStore&) = delete;
  JobStore& operator=(const JobStore&) = delete;

  /// A new queued job with a fresh random id (32 hex digits); returns the id.
  std::string enqueue(const std::string& job_json);
  /// The same with the caller's id (idempotent: a second enqueue of the same id changes nothing and
  /// returns false).
  bool enqueue(const std::string& id, const std::string& job_json, const std::string& owner = {});
  /// The oldest queued job, now running for `worker` (attempts + 1), or none.
  std::optional<JobRecord> claim(const std::string& worker);
  void progress(const std::string& id, const std::string& stage, double fraction);
  /// Ends a running job: Done, Failed (with the error) or Cancelled; `timings_json` is kept for the
  /// stage-duration histograms. Returns false for a job that is not running (already finished, or
  /// cancelled while queued).
  bool finish(const std::string& id, JobState state, const std::string& error = {}, const std::string& timings_json = {});
  /// A running job goes back to the queue in its place (a worker that stops before finishing it).
  bool release(const std::string& id);
  /// A running job queued again, claimable no sooner than `delay_s` from now, `error` kept.
  bool retry(const std::string& id, const std::string& error, double delay_s);
  /// The timings of the latest 10000 done jobs, in submission order.
  std::vector<std::string> finishedTimings();
  /// A queued job is cancelled at once; a running one is marked (cancelRequested) for its worker to
  /// stop. Returns false for an unknown or finished job.
  bool cancel(const std::string& id);
  bool cancelRequested(const std::string& id);
  /// Puts every running job back in the queue (a restart after the server stopped); returns how many.
  /// A running job that already had `max_attempts` runs is not run again (its runs keep stopping the
  /// server: a crash loop under Restart=on-failure): it is failed, dead-lettered, with that error.
  std::size_t requeueRunning(int max_attempts = 1 << 30);
  std::optional<JobRecord> get(const std::string& id);
  /// Jobs per state (every state present, 0 where none).
  std::map<JobState, std::size_t> counts();
  /// Ids in submission order.
  std::vector<std::string> ids();
  /// Deletes an ended job's row; false for an unknown or unfinished one.
  bool remove(const std::string& id);
  /// Ended jobs that finished before `unix_s`, oldest first, at most `limit`.
  std::vector<std::string> endedBefore(double unix_s, std::size_t limit);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace castforge::server
