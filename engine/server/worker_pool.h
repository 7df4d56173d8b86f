#pragma once
// @brief The workers of a design-server node: threads that claim jobs from a JobQueue and run them
// with engine/design's runDesign into the job's result folder on the data store (job_files.h).
//
//   WorkerPool pool(queue, data_dir, {.workers = 2, .time_limit_s = 1800});
//   ...                                   // jobs run; queue.heartbeat() every heartbeat_s
//   pool.stop();                          // graceful: running jobs get shutdown_grace_s to finish,
//                                         // then stop at their next progress call and go back to the queue
//
// A node runs as many jobs at once as its memory allows: each job's estimate (design::
// estimateResources, from its cast region and voxel sizes) is reserved in one MemoryGate before its
// heavy stages, and a job waits there while the others' reservations leave too little; one that could
// never fit the budget fails at once, naming both figures. A job that runs past time_limit_s fails.
// Running a job twice gives one result: a complete result folder is kept as it is, and the folder is
// written into a staging folder and swapped in whole (OutputFolder).

#include <atomic>
#include <condition_variable>
#include <filesystem>
#include <functional>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "server/job_queue.h"

namespace castforge::server {

/// Reservations of estimated peak memory among the jobs of one process.
class MemoryGate {
 public:
  /// `budget_bytes` 0: 90 % of this machine's physical memory.
  explicit MemoryGate(double budget_bytes = 0);
  double budgetBytes() const { return budget_; }
  double reservedBytes() const;
  /// Waits until `bytes` fit beside the current reservations (a job alone is always admitted when it
  /// fits the budget), asking `keep_waiting` every 0.2 s; false when it said stop. The caller checks
  /// bytes <= budgetBytes() first.
  bool acquire(double bytes, const std::function<bool()>& keep_waiting);
  void release(double bytes);

 private:
  double budget_;
  double reserved_ = 0;
  mutable std::mutex mutex_;
  std::condition_variable freed_;
};

using PreviewRenderer = std::function<void(const std::filesystem::path& result, const std::filesystem::path& previews)>;

struct WorkerPoolOptions {
  std::string name = "worker";      ///< workers are "<name>/0", "<name>/1", ... in logs and the queue
  std::size_t workers = 1;          ///< jobs at most at once
  double time_limit_s = 3600;       ///< a job running longer fails ("time limit of ... s")
  double memory_budget_bytes = 0;   ///< 0: 90 % of physical memory
  double heartbeat_s = 2;           ///< JobQueue::heartbeat period
  double shutdown_grace_s = 30;     ///< stop(): running jobs may finish within this, then are requeued
  double progress_interval_s = 0.5; ///< stage and percent written to the queue at most this often
  /// A job failing for a retryable reason runs again after retry_backoff_s, doubling each time (at
  /// most 300 s), until it has had max_attempts runs; then it is dead-lettered with its last error.
  double retry_backoff_s = 5;
  int max_attempts = 3;
  std::function<void(const std::string&)> log;  ///< one line per job event (ids in every line)
  /// Pictures of a done job's result folder (first argument) into a folder (second): the previews
  /// GET /v1/jobs/{id}/files/previews/<name> serves. host/ gives the viewer's screenshots; none: no
  /// previews. A failure is logged and the job stays done.
  PreviewRenderer render_previews;
};
/// InputError naming `path`.<field> and the value.
void validate(const WorkerPoolOptions& options, const std::string& path);

/// The end of one run.
struct JobOutcome {
  JobState state = JobState::Failed;  ///< Done, Failed, Cancelled; Queued when stopped by a shutdown
  std::string error;
  std::string timings_json;           ///< metrics.json's timings_s when done
  bool reused = false;                ///< the result folder was complete already (a second delivery)
  /// Failed for a passing reason of the machine or the store (a held folder lock, a full disk, a
  /// stale handle, I/O, memory): worth running again later (retryableFailure), not the job's fault.
  bool retryable = false;
  std::vector<std::string> warnings;  ///< what did not stop the job (previews that could not be drawn)
};

/// Control of one run, from the worker.
struct JobControl {
  std::function<void(const std::string& stage, double fraction)> progress;  ///< throttled by the caller
  std::function<bool()> cancel_requested;   ///< DELETE /v1/jobs/{id}
  std::function<bool()> stopping;           ///< shutdown past its grace: requeue
  double time_limit_s = 3600;
  MemoryGate* gate = nullptr;               ///< none: the default check against this machine
  PreviewRenderer render_previews;          ///< WorkerPoolOptions::render_previews
};

/// Runs one job: its stored JSON resolved against DATA/jobs/<id>/input, runDesign, the folder written
/// into DATA/jobs/<id>/result. Never throws for the job's own errors (they are the outcome's).
JobOutcome runServerJob(const std::filesystem::path& data_dir, const JobRecord& job, const JobControl& control);

/// Whether an exception from running a job is the machine's or the store's, for now (TransientError,
/// FolderBusyError, std::bad_alloc, a system or filesystem error whose errno isTransientErrno), not
/// the job's (InputError and every other Error: the pipeline is deterministic, a second run fails the
/// same way).
bool retryableFailure(std::exception_ptr error);

class WorkerPool {
 public:
  WorkerPool(JobQueue& queue, std::filesystem::path data_dir, WorkerPoolOptions options);
  ~WorkerPool();
  WorkerPool(const WorkerPool&) = delete;
  WorkerPool& operator=(const WorkerPool&) = delete;
  /// Graceful stop (see above); returns once every worker thread ended.
  void stop();
  std::size_t running() const { return running_.load(); }
  const MemoryGate& gate() const { return gate_; }

 private:
  void work(std::size_t index);
  JobQueue& queue_;
  std::filesystem::path data_;
  WorkerPoolOptions o_;
  MemoryGate gate_;
  std::atomic<bool> stop_claims_{false}, stop_jobs_{false}, stop_heartbeat_{false};
  std::atomic<std::size_t> running_{0};
  std::vector<std::thread> threads_;
  std::thread heartbeat_;
  std::mutex stop_mutex_;
  std::condition_variable stop_cv_;
};

}  // namespace castforge::server
