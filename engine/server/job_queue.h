#pragma once
// @brief Where `castforge serve` puts jobs and its workers take them: one interface, two queues.
//
//   std::unique_ptr<JobQueue> q = openJobQueue("local", data_dir);            // SQLite, one node
//   std::unique_ptr<JobQueue> q = openJobQueue("redis://10.0.0.5:6379/castforge:jobs", data_dir);
//   q->submit(id, job_json);                                 // serve
//   if (auto job = q->claim("node-1/0", 1.0)) { ...; q->finish(job->id, JobState::Done, "", timings); }
//
// Delivery is at least once on both: a job whose worker died is run again (local: at the next start
// of serve; Redis: another worker claims it after `claim_idle_s`), so running a job must be idempotent
// (job_runner.h: one result folder per id, swapped in whole).

#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "server/job_store.h"

namespace castforge::server {

class JobQueue {
 public:
  virtual ~JobQueue() = default;
  /// "local" or the redis URL (logs, /v1/health).
  virtual std::string name() const = 0;

  // The API's side.
  /// Queues a job under its id for `owner` (the submitting token's tenant; idempotent: a second
  /// submit of an id changes nothing).
  virtual void submit(const std::string& id, const std::string& job_json, const std::string& owner) = 0;
  virtual std::optional<JobRecord> get(const std::string& id) = 0;
  /// As JobStore::cancel: a queued job at once, a running one through its worker's progress callback.
  virtual bool cancel(const std::string& id) = 0;
  /// Forgets an ended job (done, failed, cancelled): its record, its state, its dead letter; false for
  /// an unknown job or one not ended. The job's files are the caller's (DesignServer removes them).
  virtual bool remove(const std::string& id) = 0;
  /// Ended jobs that ended before `unix_s`, at most `limit` (retention).
  virtual std::vector<std::string> endedBefore(double unix_s, std::size_t limit) = 0;
  /// Jobs per state (every state present).
  virtual std::map<JobState, std::size_t> counts() = 0;
  /// What is wrong with the queue now, for /v1/ready ("" when nothing; Redis: its consumer group lost).
  virtual std::string problem() { return {}; }
  /// Workers that sent a heartbeat within the last `within_s` seconds.
  virtual std::size_t workersAlive(double within_s) = 0;
  /// The timings_s of done jobs (for the stage-duration histograms), oldest first.
  virtual std::vector<std::string> finishedTimings() = 0;

  // A worker's side.
  /// The next job, now running for `worker`, waiting up to `wait_s` for one; none when none came.
  virtual std::optional<JobRecord> claim(const std::string& worker, double wait_s) = 0;
  virtual void progress(const std::string& id, const std::string& stage, double fraction) = 0;
  virtual bool cancelRequested(const std::string& id) = 0;
  /// Ends a running job (Done, Failed, Cancelled) and acknowledges its delivery.
  virtual void finish(const std::string& id, JobState state, const std::string& error, const std::string& timings_json) = 0;
  /// Gives a running job back to the queue unfinished (graceful shutdown).
  virtual void release(const std::string& id) = 0;
  /// Gives a running job back to run again no sooner than `delay_s` from now, keeping `error` as why
  /// (an infrastructure failure: worker_pool.h retryableFailure); its attempts keep counting.
  virtual void retry(const std::string& id, const std::string& error, double delay_s) = 0;
  /// Ends a running job as failed with `error` and records it as a dead letter (Redis: the stream
  /// "<stream>:dead"; local: the failed state with that error).
  virtual void deadLetter(const std::string& id, const std::string& error) = 0;
  /// "This worker is alive, and so is its running job" (Redis: keeps the job from being claimed by
  /// another worker). Called every few seconds by each worker.
  virtual void heartbeat(const std::string& worker) = 0;
};

/// Redis-queue settings (`castforge worker` / `serve --queue redis://...`).
struct RedisQueueOptions {
  std::string host = "127.0.0.1";
  int port = 6379;
  std::string stream = "castforge:jobs";  ///< the jobs' stream; its keys share this prefix
  std::string group = "castforge-workers";
  /// A job pending this long without its worker's heartbeat is taken over (XAUTOCLAIM), s.
  double claim_idle_s = 30;
  /// Deliveries after which a job goes to the dead-letter stream "<stream>:dead" instead, with its
  /// last error.
  int max_deliveries = 3;
  /// Sent with AUTH on every connection when not empty (`--redis-password-file`).
  std::string password;
};
/// redis://HOST[:PORT][/STREAM]; InputError naming `field` and the value otherwise.
RedisQueueOptions parseRedisUrl(const std::string& url, const std::string& field);

/// "local": the SQLite queue DATA/jobs.sqlite (jobs a stopped server was running are queued again
/// here: requeueRunning; locked for this process: InputError when another serve holds it). "redis://...": Redis Streams (redis_queue.cpp), `redis` the rest of the
/// settings. InputError for another value; Error when the queue cannot be reached.
std::unique_ptr<JobQueue> openJobQueue(const std::string& queue, const std::filesystem::path& data_dir,
                                       const RedisQueueOptions& redis = {});
/// `max_deliveries`: a job that was running when the server stopped and had that many runs already is
/// failed (dead-lettered) instead of queued again.
std::unique_ptr<JobQueue> openLocalQueue(const std::filesystem::path& database, int max_deliveries = 3);
std::unique_ptr<JobQueue> openRedisQueue(const RedisQueueOptions& options);

}  // namespace castforge::server
