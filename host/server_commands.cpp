// castforge serve | worker | submit | token: the design server (engine/server, docs/server.md). These
// only parse flags, print, and turn SIGTERM / SIGINT into a graceful stop.
#include <pthread.h>
#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <fstream>
#include <iostream>
#include <mutex>
#include <thread>

#include "commands.h"
#include "core/error.h"
#include "server/client.h"
#include "server/design_server.h"
#include "server/job_store.h"
#include "server/tokens.h"
#ifdef CASTFORGE_HAVE_VIEWER
#include "viewer/viewer.h"
#endif

namespace castforge::cli {

namespace {

/// "2026-12-24T10:20:30Z castforge serve: <line>" on stderr, one line at a time.
std::function<void(const std::string&)> logger(const std::string& who) {
  auto mutex = std::make_shared<std::mutex>();
  return [mutex, who](const std::string& line) {
    char stamp[32];
    const std::time_t now = std::time(nullptr);
    std::tm tm{};
    gmtime_r(&now, &tm);
    std::strftime(stamp, sizeof stamp, "%Y-%m-%dT%H:%M:%SZ", &tm);
    std::lock_guard lock(*mutex);
    std::fprintf(stderr, "%s castforge %s: %s\n", stamp, who.c_str(), line.c_str());
    std::fflush(stderr);
  };
}

/// Blocks SIGTERM and SIGINT in this thread and the ones it starts from now on, so they reach only
/// waitForStopSignal (not castforge's interrupt flag, which would fail running jobs' commits).
sigset_t blockStopSignals() {
  sigset_t set;
  sigemptyset(&set);
  sigaddset(&set, SIGTERM);
  sigaddset(&set, SIGINT);
  pthread_sigmask(SIG_BLOCK, &set, nullptr);
  return set;
}
int waitForStopSignal(const sigset_t& set) {
  int signal = 0;
  sigwait(&set, &signal);
  return signal;
}

std::string defaultWorkerName() {
  char host[256] = "node";
  gethostname(host, sizeof host - 1);
  return std::string(host) + ":" + std::to_string(getpid());
}

/// The previews of a done job: the viewer's off-screen pictures of C (front) and of the stress (iso),
/// as `castforge view DIR --field C|stress --screenshot` draws them; one at a time per process (one
/// Vulkan device). None in a build without the viewer.
server::PreviewRenderer previewRenderer(bool wanted) {
#ifdef CASTFORGE_HAVE_VIEWER
  if (!wanted) return {};
  auto mutex = std::make_shared<std::mutex>();
  return [mutex](const std::filesystem::path& result, const std::filesystem::path& previews) {
    std::lock_guard lock(*mutex);
    const viewer::Scene scene = viewer::loadScene(result);
    for (const auto& [field, view] : {std::pair{"C", viewer::ViewPreset::Front}, std::pair{"stress", viewer::ViewPreset::Iso}}) {
      viewer::ViewOptions o;
      o.field = field;
      o.view = view;
      o.width = 800;
      o.height = 640;
      viewer::writePng(previews / (std::string(field) + ".png"), viewer::renderScreenshot(scene, o));
    }
  };
#else
  if (wanted) throw InputError("--previews: this build has no viewer (CASTFORGE_BUILD_VIEWER=OFF); give --no-previews");
  return {};
#endif
}

struct NodeFlags {
  bool previews = true;
  double time_limit_s = 3600;
  double memory_gb = 0;
  double shutdown_grace_s = 30;
  double claim_idle_s = 30;
  int max_deliveries = 3;
  double retry_backoff_s = 5;
  std::string redis_password_file;
};

// The Redis password: the file's first line that is not blank (trimmed); the file should be mode 0600.
std::string readRedisPassword(const std::string& file) {
  if (file.empty()) return {};
  std::ifstream in(file);
  if (!in) throw InputError("--redis-password-file = " + file + " cannot be read");
  std::string line;
  while (std::getline(in, line)) {
    const auto b = line.find_first_not_of(" \t\r");
    if (b == std::string::npos) continue;
    return line.substr(b, line.find_last_not_of(" \t\r") - b + 1);
  }
  throw InputError("--redis-password-file = " + file + " holds no password");
}
void addNodeFlags(CLI::App* cmd, NodeFlags& f) {
  cmd->add_option("--job-time-limit-s", f.time_limit_s, "a job running longer fails (default 3600)");
  cmd->add_option("--memory-gb", f.memory_gb, "estimated peak memory the node's jobs may use together (default 0: 90 % of physical memory)");
  cmd->add_option("--shutdown-grace-s", f.shutdown_grace_s, "on SIGTERM, running jobs may finish within this, then go back to the queue (default 30)");
  cmd->add_option("--retry-backoff-s", f.retry_backoff_s, "a job that failed for a passing reason (a held folder lock, a full disk, "
                                                         "a stale NFS handle, I/O) runs again after this, doubled each time, up to "
                                                         "--max-deliveries runs (default 5)");
  cmd->add_option("--redis-password-file", f.redis_password_file, "Redis: a file holding the password sent with AUTH (requirepass or an ACL user's)");
  cmd->add_option("--claim-idle-s", f.claim_idle_s, "Redis: a job whose worker sent no heartbeat for this long is taken over (default 30)");
  cmd->add_option("--max-deliveries", f.max_deliveries, "a job whose runs were cut off this often (its workers or serve died in it) is not run again but dead-lettered: Redis's dead-letter stream, or failed on the local queue (default 3)");
  cmd->add_flag("--previews,!--no-previews", f.previews,
                "pictures of each done job's C and stress fields, previews/C.png and previews/stress.png (default on; ~3 s a job on lavapipe)");
}
server::WorkerPoolOptions poolOptions(const NodeFlags& f, std::size_t workers, const std::string& name) {
  server::WorkerPoolOptions w;
  w.name = name;
  w.workers = workers;
  w.time_limit_s = f.time_limit_s;
  w.memory_budget_bytes = f.memory_gb * 1e9;
  w.shutdown_grace_s = f.shutdown_grace_s;
  w.heartbeat_s = std::clamp(f.claim_idle_s / 4, 0.2, 5.0);  // several heartbeats within the idle time
  w.render_previews = previewRenderer(f.previews);
  w.retry_backoff_s = f.retry_backoff_s;
  w.max_attempts = f.max_deliveries;
  return w;
}

}  // namespace

void addServerCommands(CLI::App& app) {
  // castforge serve
  {
    struct Flags {
      std::string listen = "127.0.0.1:8080", data, token_file, queue = "local";
      int workers = -1;
      double max_upload_mb = 1024, max_file_mb = 512;
      std::size_t max_files = 64;
      server::HttpFrontOptions http;
      double retain_days = 30, min_free_disk_gb = 2;
      NodeFlags node;
    };
    auto f = std::make_shared<Flags>();
    auto* cmd = app.add_subcommand("serve", "Run the design server: an HTTP API that queues design jobs (docs/design-job.md) and "
                                            "runs them on this node's workers, or on castforge worker nodes over Redis (docs/server.md)");
    cmd->add_option("--listen", f->listen, "HOST:PORT (default 127.0.0.1:8080, loopback only)");
    cmd->add_option("--data", f->data, "the data folder: job database, inputs and results (shared with the workers on Redis)")->required();
    cmd->add_option("--token-file", f->token_file, "the accepted tokens' hashes (castforge token makes them)")->required();
    cmd->add_option("--queue", f->queue, "local (SQLite in --data, default) or redis://HOST:PORT/STREAM");
    cmd->add_option("--workers", f->workers, "jobs this node runs at once, memory allowing (default 2 with the local queue, 0 with Redis)")
        ->check(CLI::Range(0, 256));
    cmd->add_option("--max-upload-mb", f->max_upload_mb, "largest request body (default 1024)");
    cmd->add_option("--max-file-mb", f->max_file_mb, "largest file in a job (default 512)");
    cmd->add_option("--max-files", f->max_files, "most files in a job (default 64)")->check(kNotNegative);
    cmd->add_option("--max-header-bytes", f->http.max_header_bytes, "request line and headers together (default 65536; past it 431)");
    cmd->add_option("--header-timeout-s", f->http.header_timeout_s, "a request's head must arrive within this (default 10)");
    cmd->add_option("--body-idle-timeout-s", f->http.body_idle_timeout_s, "a body or an answer that moves no byte this long is dropped (default 30)");
    cmd->add_option("--max-connections", f->http.max_connections, "connections at once; more get 503 (default 256)");
    cmd->add_option("--retain-days", f->retain_days, "ended jobs are deleted, files and record, this long after they ended; 0 keeps them (default 30)");
    cmd->add_option("--min-free-disk-gb", f->min_free_disk_gb, "new jobs are refused (507) while --data has less free space (default 2)");
    addNodeFlags(cmd, f->node);
    cmd->callback([f] {
      const sigset_t signals = blockStopSignals();
      server::ServerOptions o;
      o.listen = f->listen;
      o.data_dir = f->data;
      o.token_file = f->token_file;
      o.queue = f->queue;
      o.redis.claim_idle_s = f->node.claim_idle_s;
      o.redis.max_deliveries = f->node.max_deliveries;
      o.redis.password = readRedisPassword(f->node.redis_password_file);
      const int workers = f->workers >= 0 ? f->workers : (f->queue == "local" ? 2 : 0);
      o.workers = poolOptions(f->node, std::size_t(workers), defaultWorkerName());
      if (!(f->max_upload_mb > 0) || !(f->max_file_mb > 0)) throw InputError("--max-upload-mb and --max-file-mb must be positive");
      o.limits.max_total_bytes = std::size_t(f->max_upload_mb * 1024 * 1024);
      o.limits.max_file_bytes = std::size_t(f->max_file_mb * 1024 * 1024);
      o.limits.max_files = f->max_files;
      o.http = f->http;
      o.retain_days = f->retain_days;
      o.min_free_disk_gb = f->min_free_disk_gb;
      o.log = logger("serve");
      server::DesignServer server(o);
      std::thread([&server, signals, log = o.log] {
        const int s = waitForStopSignal(signals);
        log(std::string(s == SIGINT ? "SIGINT" : "SIGTERM") + ": stopping (running jobs finish or go back to the queue)");
        server.stop();
      }).detach();
      server.run();
      server.stop();  // waits for a stop the signal thread began
      o.log("stopped");
    });
  }
  // castforge worker
  {
    struct Flags {
      std::string redis, data, name;
      int workers = 1;
      NodeFlags node;
    };
    auto f = std::make_shared<Flags>();
    auto* cmd = app.add_subcommand("worker", "Run design jobs from a Redis stream that castforge serve --queue redis://... fills; "
                                             "inputs and results on the shared --data folder (docs/server.md)");
    cmd->add_option("--redis", f->redis, "redis://HOST:PORT/STREAM (the stream serve writes)")->required();
    cmd->add_option("--data", f->data, "the shared data folder (the same store serve uses)")->required();
    cmd->add_option("--workers", f->workers, "jobs at once, memory allowing (default 1)")->check(CLI::Range(1, 256));
    cmd->add_option("--name", f->name, "this worker's consumer name (default HOST:PID)");
    addNodeFlags(cmd, f->node);
    cmd->callback([f] {
      const sigset_t signals = blockStopSignals();
      server::RedisQueueOptions r = server::parseRedisUrl(f->redis, "--redis");
      r.claim_idle_s = f->node.claim_idle_s;
      r.max_deliveries = f->node.max_deliveries;
      r.password = readRedisPassword(f->node.redis_password_file);
      if (!(r.claim_idle_s > 0)) throw InputError("--claim-idle-s must be positive");
      if (r.max_deliveries < 1) throw InputError("--max-deliveries must be at least 1");
      auto queue = server::openRedisQueue(r);
      server::WorkerPoolOptions w = poolOptions(f->node, std::size_t(f->workers), f->name.empty() ? defaultWorkerName() : f->name);
      w.log = logger("worker");
      w.log("reading " + queue->name() + " as " + w.name + ", " + std::to_string(w.workers) + " job(s) at once, data " + f->data);
      server::WorkerPool pool(*queue, f->data, w);
      const int s = waitForStopSignal(signals);
      w.log(std::string(s == SIGINT ? "SIGINT" : "SIGTERM") + ": stopping (running jobs finish or go back to the queue)");
      pool.stop();
      w.log("stopped");
    });
  }
  // castforge token
  {
    struct Flags {
      std::string token_file, name, client_file, role = "client";
    };
    auto f = std::make_shared<Flags>();
    auto* cmd = app.add_subcommand("token", "Make an API token: its hash goes into the server's token file, the token itself is "
                                            "printed once (and written to --client-file for castforge submit)");
    cmd->add_option("--token-file", f->token_file, "the server's token file (created with mode 0600)")->required();
    cmd->add_option("--name", f->name, "who the token is for: its tenant (a clinic's tokens share its jobs) and the name in the logs");
    cmd->add_option("--role", f->role, "client (default: submits and sees its tenant's jobs), admin (sees every job), "
                                       "metrics (reads GET /metrics only, for the Prometheus scraper)");
    cmd->add_option("--client-file", f->client_file, "also write the token here (mode 0600, replacing the file), for castforge submit --token-file");
    cmd->callback([f] {
      const server::TokenRole role = server::parseTokenRole(f->role, "--role");
      const std::string token = server::newToken();
      server::appendTokenEntry(f->token_file, server::tokenEntry(token, f->name, role));
      if (!f->client_file.empty()) server::writeClientToken(f->client_file, token);
      std::cout << token << "\n";
    });
  }
  // castforge submit
  {
    struct Flags {
      std::string server = "http://127.0.0.1:8080", token_file, job, output, ca_file, attach;
      double retry_s = 120;
      std::vector<std::string> files;
      bool wait = false, json = false;
    };
    auto f = std::make_shared<Flags>();
    auto* cmd = app.add_subcommand("submit", "Send a design job (docs/design-job.md) and the files it names to castforge serve; "
                                             "--wait follows its progress, -o downloads the outputs");
    cmd->add_option("JOB", f->job, "the job file (or --attach ID)");
    cmd->add_option("FILES", f->files, "more files to send (the scan, capture and load case the job names go by themselves)");
    cmd->add_option("--server", f->server, "the server's URL (default http://127.0.0.1:8080)");
    cmd->add_option("--token-file", f->token_file, "a file holding the token (castforge token --client-file); or CASTFORGE_TOKEN");
    cmd->add_option("--ca-file", f->ca_file, "PEM certificates to trust for an https:// --server (default: the system's)");
    cmd->add_flag("--wait", f->wait, "wait for the job to end, showing its stage and percent");
    cmd->add_option("--attach", f->attach, "follow (with --wait / -o) a job submitted before, by its id, instead of submitting one");
    cmd->add_option("--retry-s", f->retry_s, "keep retrying while the server does not answer or answers 502-504 (a restart), s (default 120)");
    cmd->add_option("-o,--output", f->output, "download the outputs into this folder (implies --wait)");
    cmd->add_flag("--json", f->json, "print the job's last state as JSON");
    cmd->callback([f] {
      std::string token;
      if (!f->token_file.empty()) token = server::readClientToken(f->token_file);
      else if (const char* t = std::getenv("CASTFORGE_TOKEN")) token = t;
      else throw InputError("--token-file or CASTFORGE_TOKEN is required (castforge token --client-file makes one)");
      if (f->job.empty() == f->attach.empty()) throw InputError("give a job file or --attach ID (one of them)");
      if (!f->attach.empty() && !server::isJobId(f->attach))
        throw InputError("--attach = " + f->attach + " is not a job id (32 hex digits, as castforge submit prints)");
      server::ServerClient client(f->server, token, f->ca_file);
      client.setRetryDeadline(f->retry_s);
      std::string id = f->attach;
      if (id.empty()) {
        std::vector<std::filesystem::path> extra(f->files.begin(), f->files.end());
        const server::Submission submission = server::collectJobFiles(f->job, extra);
        id = client.submit(submission);
        std::fprintf(stderr, "job %s queued (%zu file(s))\n", id.c_str(), submission.files.size());
      }
      nlohmann::json last = client.status(id);
      if (f->wait || !f->output.empty()) {
        const bool tty = isatty(STDERR_FILENO);
        std::string shown_step;  // off a terminal: a line per state or stage, and per 10 % within one
        double shown_percent = -100;
        last = client.wait(id, [&](const nlohmann::json& s) {
          const std::string state = s.value("state", "?"), stage = s.value("stage", std::string());
          const double percent = s.value("percent", 0.0);
          std::string line = state;
          if (state == "running") {
            const int filled = std::clamp(int(std::round(percent / 5)), 0, 20);
            line = "[" + std::string(std::size_t(filled), '#') + std::string(std::size_t(20 - filled), '.') + "] " + stage + " " +
                   std::to_string(int(std::round(percent))) + "%  " + std::to_string(int(std::round(s.value("running_s", 0.0)))) + " s";
          }
          if (tty) {
            std::fprintf(stderr, "\r%-78s", line.c_str());
          } else if (state + stage != shown_step || percent >= shown_percent + 10) {
            std::fprintf(stderr, "%s\n", line.c_str());
            shown_step = state + stage;
            shown_percent = percent;
          }
          return true;
        });
        if (tty) std::fprintf(stderr, "\n");
        const std::string state = last.value("state", "?");
        if (state != "done") {
          if (f->json) std::cout << last.dump(2) << "\n";
          throw Error("job " + id + " " + state + (last.contains("error") ? ": " + last["error"].get<std::string>() : std::string()));
        }
        if (!f->output.empty()) {
          const auto names = client.download(id, f->output);
          std::fprintf(stderr, "%zu file(s) in %s\n", names.size(), f->output.c_str());
        }
      }
      if (f->json) std::cout << last.dump(2) << "\n";
      else std::cout << id << "\n";
    });
  }
}

}  // namespace castforge::cli
