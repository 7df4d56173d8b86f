#pragma once
// @brief `castforge serve`: the design server's HTTP API (http_front.h, Boost.Beast) over a JobQueue,
// with the node's own workers (docs/server.md).
//
//   DesignServer server({.listen = "127.0.0.1:8080", .data_dir = "data", .token_file = "tokens"});
//   std::thread t([&] { server.run(); });     // serves until stop()
//   server.stop();                             // stops listening, then the workers gracefully
//
//   POST   /v1/jobs                  multipart: "job" (docs/design-job.md JSON) + files -> 202 {id, url}
//   GET    /v1/jobs/{id}             state, stage, percent, error, timings, files when done
//   GET    /v1/jobs/{id}/files/{name}  one output file
//   DELETE /v1/jobs/{id}             cancel a queued or running job; delete an ended one (files and record)
//   GET    /v1/health                {"status": "ok"} (alive; no token needed)
//   GET    /v1/ready                 200 / 503 with the checks (queue, data folder, accepting; no token)
//   GET    /metrics                  Prometheus text (a metrics or admin token)
// Every other request needs "Authorization: Bearer <token>" whose hash is in the token file (401),
// and sees only its tenant's jobs (tokens.h; an admin token sees all).

#include <filesystem>
#include <functional>
#include <memory>
#include <string>

#include "server/http_front.h"
#include "server/job_files.h"
#include "server/job_queue.h"
#include "server/worker_pool.h"

namespace castforge::server {

struct ServerOptions {
  /// HOST:PORT to listen on; loopback by default (a node serving other machines names its address;
  /// put TLS in front of it: docs/server.md). Port 0 picks a free one (port()).
  std::string listen = "127.0.0.1:8080";
  std::filesystem::path data_dir;    ///< the data store: jobs.sqlite (local queue), jobs/<id>/...
  std::filesystem::path token_file;  ///< hashes of the accepted tokens (tokens.h)
  /// "local" (SQLite in data_dir) or "redis://HOST:PORT/STREAM" (castforge worker nodes run the jobs).
  std::string queue = "local";
  RedisQueueOptions redis;           ///< group, claim_idle_s, max_deliveries of a Redis queue
  /// This node's workers (workers.workers 0: none, the Redis queue's workers run elsewhere).
  WorkerPoolOptions workers;
  UploadLimits limits;
  /// Ended jobs (done, failed, cancelled) are deleted, files and record, this long after they ended;
  /// days, 0 keeps them (default 30).
  double retain_days = 30;
  /// New jobs are refused (507) while the data folder has less free space than this, GB (default 2).
  double min_free_disk_gb = 2;
  /// The HTTP front's limits and deadlines (host, port, max_body_bytes and spool_dir are set from
  /// listen, limits and data_dir).
  HttpFrontOptions http;
  std::function<void(const std::string&)> log;  ///< one line per request and per job event
};
/// InputError naming the option (as --flag) and the value.
void validate(const ServerOptions& options);

class DesignServer {
 public:
  /// Reads the token file, opens the queue (the local one requeues jobs a stopped server was running),
  /// binds the port and starts the workers. InputError / Error naming what failed.
  explicit DesignServer(ServerOptions options);
  ~DesignServer();
  DesignServer(const DesignServer&) = delete;
  DesignServer& operator=(const DesignServer&) = delete;
  int port() const;
  /// Serves until stop(); returns then.
  void run();
  /// Drains, then stops: new jobs are refused (503) and readiness fails while the workers stop
  /// (WorkerPool::stop: running jobs finish within the grace period or go back to the queue); the
  /// rest of the API answers meanwhile; then HTTP stops. Safe from any thread, more than once.
  void stop();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace castforge::server
