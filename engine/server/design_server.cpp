#include "server/design_server.h"

#include <nlohmann/json.hpp>

#include <sys/statvfs.h>

#include <atomic>
#include <condition_variable>
#include <cmath>
#include <fstream>
#include <mutex>
#include <regex>
#include <unistd.h>
#include <set>
#include <thread>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/text.h"
#include "design/design_job.h"
#include "server/idempotency.h"
#include "server/multipart.h"
#include "server/prometheus.h"
#include "server/tokens.h"


namespace castforge::server {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

void reply(HttpResponse& res, int status, const json& body) {
  res.status = status;
  res.content_type = "application/json";
  // Replace, not throw, for invalid UTF-8 a client's name or id brought into a message.
  res.body = body.dump(2, ' ', false, json::error_handler_t::replace) + "\n";
}
void refuse(HttpResponse& res, int status, const std::string& why) { reply(res, status, json{{"error", why}}); }

// A refusal from deep inside a request's handling (a part of an upload over its limit).
struct Refusal : std::runtime_error {
  int status;
  Refusal(int s, const std::string& why) : std::runtime_error(why), status(s) {}
};

std::string contentType(const fs::path& file) {
  const std::string ext = file.extension().string();
  if (ext == ".json") return "application/json";
  if (ext == ".stl") return "model/stl";
  if (ext == ".3mf") return "model/3mf";
  if (ext == ".png") return "image/png";
  if (ext == ".csv") return "text/csv";
  if (ext == ".svg") return "image/svg+xml";
  if (ext == ".html") return "text/html; charset=utf-8";
  return "application/octet-stream";
}

std::pair<std::string, int> parseListen(const std::string& listen) {
  const auto colon = listen.rfind(':');
  if (colon == std::string::npos || colon == 0) throw InputError("--listen = " + listen + " must be HOST:PORT (e.g. 127.0.0.1:8080)");
  const std::string port = listen.substr(colon + 1);
  char* end = nullptr;
  const long p = std::strtol(port.c_str(), &end, 10);
  if (port.empty() || *end || p < 0 || p > 65535) throw InputError("--listen = " + listen + ": the port must be 0 to 65535");
  std::string host = listen.substr(0, colon);
  if (host.size() > 2 && host.front() == '[' && host.back() == ']') host = host.substr(1, host.size() - 2);
  return {host, int(p)};
}

std::vector<std::string> resultFiles(const fs::path& folder) {
  std::vector<std::string> out;
  std::error_code ec;
  if (!fs::is_directory(folder, ec)) return out;
  for (const auto& e : fs::recursive_directory_iterator(folder, ec))
    if (e.is_regular_file()) out.push_back(fs::relative(e.path(), folder).generic_string());
  std::sort(out.begin(), out.end());
  return out;
}

const TokenIdentity* identityOf(const HttpRequest& req) { return static_cast<const TokenIdentity*>(req.principal.get()); }

}  // namespace

void validate(const ServerOptions& o) {
  parseListen(o.listen);
  if (o.data_dir.empty()) throw InputError("--data is required: the folder of the job database, inputs and results");
  if (o.token_file.empty()) throw InputError("--token-file is required: the hashes of the accepted tokens (castforge token makes them)");
  if (o.queue != "local") {
    parseRedisUrl(o.queue, "--queue");
    if (!(o.redis.claim_idle_s > 0)) throw InputError("--claim-idle-s = " + formatNumber(o.redis.claim_idle_s) + " must be positive");
    if (o.redis.max_deliveries < 1) throw InputError("--max-deliveries = " + std::to_string(o.redis.max_deliveries) + " must be at least 1");
  }
  if (o.workers.workers > 0) validate(o.workers, "--workers");
  if (o.queue == "local" && o.workers.workers == 0)
    throw InputError("--workers 0 with the local queue: nothing would run its jobs (give 1 or more, or --queue redis://... with castforge worker nodes)");
  validate(o.limits, "--max-upload");
  if (!(o.retain_days >= 0) || !std::isfinite(o.retain_days)) throw InputError("--retain-days = " + formatNumber(o.retain_days) + " must be 0 (keep) or more");
  if (!(o.min_free_disk_gb >= 0) || !std::isfinite(o.min_free_disk_gb))
    throw InputError("--min-free-disk-gb = " + formatNumber(o.min_free_disk_gb) + " must be 0 or more");
  HttpFrontOptions h = o.http;
  h.spool_dir = o.data_dir / "spool";
  validate(h);
}

struct DesignServer::Impl {
  ServerOptions o;
  TokenFile tokens;
  std::unique_ptr<JobQueue> queue;
  std::unique_ptr<WorkerPool> pool;
  std::unique_ptr<HttpFront> http;
  int port = 0;
  std::mutex stop_mutex, counts_mutex;
  std::atomic<bool> stopped{false};
  std::map<int, std::size_t> responses;
  std::thread sweeper;
  std::mutex sweep_mutex;
  std::condition_variable sweep_cv;
  bool stop_sweeping = false;

  explicit Impl(ServerOptions options) : o(std::move(options)), tokens(TokenFile::read(o.token_file)) {}
  void log(const std::string& line) const {
    if (o.log) o.log(line);
  }

  json describe(const JobRecord& j) const {
    json out = {{"id", j.id}, {"url", "/v1/jobs/" + j.id}, {"state", jobStateName(j.state)}, {"attempts", j.attempts},
                {"submitted_unix_s", j.submitted_s}};
    if (j.state == JobState::Running) {
      out["stage"] = j.stage;
      out["percent"] = std::round(1000 * j.fraction) / 10;
      out["worker"] = j.worker;
      out["running_s"] = std::max(0.0, std::round(10 * (unixNow() - j.started_s)) / 10);
    }
    if (!j.error.empty()) out["error"] = j.error;
    if (j.started_s > 0) out["queued_s"] = std::round(1000 * (j.started_s - j.submitted_s)) / 1000;
    if (j.finished_s > 0 && j.started_s > 0) out["run_s"] = std::round(1000 * (j.finished_s - j.started_s)) / 1000;
    if (j.state == JobState::Done) {
      if (!j.timings_json.empty()) out["timings_s"] = json::parse(j.timings_json, nullptr, false);
      const JobPaths paths = JobPaths::of(o.data_dir, j.id);
      std::vector<std::string> files = resultFiles(paths.result);
      for (const std::string& p : resultFiles(paths.previews)) files.push_back("previews/" + p);
      out["files"] = files;
    }
    return out;
  }
  static double unixNow() { return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count(); }

  // The job `id` as `who` may see it: another tenant's job is as unknown as a job that does not exist
  // (404, so ids cannot be probed); an admin token sees every job.
  std::optional<JobRecord> jobFor(const std::string& id, const TokenIdentity& who) const {
    if (!isJobId(id)) return std::nullopt;
    auto job = queue->get(id);
    if (!job) return std::nullopt;
    if (who.role != TokenRole::Admin && job->owner != who.tenant) return std::nullopt;
    return job;
  }

  // Free bytes on the data folder's file system (statvfs), or -1 when it cannot be asked.
  double freeDiskBytes() const {
    struct statvfs v {};
    if (::statvfs(o.data_dir.c_str(), &v) != 0) return -1;
    return double(v.f_bavail) * double(v.f_frsize);
  }

  // An ended job's record and then its folder: the API forgets it at once, and a folder left by a
  // crash in between is only files (the next sweep's orphan check removes it).
  bool deleteJob(const std::string& id, const std::string& why) {
    if (!queue->remove(id)) return false;
    std::error_code ec;
    fs::remove_all(JobPaths::of(o.data_dir, id).dir, ec);
    log("job " + id + " deleted (" + why + ")" + (ec ? ": its folder: " + ec.message() : std::string()));
    return true;
  }

  // Retention: ended jobs past --retain-days, folders without a record (a crash between the two
  // steps above, or a refused submission's) older than a day, idempotency records past the retention.
  void sweep() {
    if (o.retain_days <= 0) return;
    const double retain_s = o.retain_days * 86400;
    const double now = unixNow();
    for (const std::string& id : queue->endedBefore(now - retain_s, 1000)) deleteJob(id, "retained " + formatNumber(o.retain_days) + " days");
    std::error_code ec;
    const auto old = [&](const fs::path& p, double age_s) {
      std::error_code e;
      const auto t = fs::last_write_time(p, e);
      if (e) return false;
      const auto age = fs::file_time_type::clock::now() - t;
      return std::chrono::duration<double>(age).count() > age_s;
    };
    for (const auto& e : fs::directory_iterator(o.data_dir / "jobs", ec)) {
      const std::string id = e.path().filename().string();
      if (e.is_directory() && isJobId(id) && old(e.path(), std::max(86400.0, retain_s)) && !queue->get(id)) {
        std::error_code r;
        fs::remove_all(e.path(), r);
        log("job folder " + id + " removed: no job has it");
      }
    }
    for (const auto& e : fs::directory_iterator(o.data_dir / "idempotency", ec))
      if (e.is_regular_file() && old(e.path(), retain_s)) {
        std::error_code r;
        fs::remove(e.path(), r);
      }
  }
  void sweepLoop() {
    // Often enough that a job is gone within a quarter of its retention past it, at most hourly.
    const double interval_s = std::clamp(o.retain_days * 86400 / 4, 0.5, 3600.0);
    std::unique_lock lock(sweep_mutex);
    while (!stop_sweeping) {
      lock.unlock();
      try {
        sweep();
      } catch (const std::exception& e) {
        log(std::string("retention sweep failed: ") + e.what());
      }
      lock.lock();
      sweep_cv.wait_for(lock, std::chrono::duration<double>(interval_s), [&] { return stop_sweeping; });
    }
  }

  // Before the body: the token, and whether its role may make this request at all.
  bool authorize(HttpRequest& req, HttpResponse& res) const {
    if (req.path == "/v1/health" || req.path == "/v1/ready") return true;
    const std::string header = req.header("Authorization");
    const std::string prefix = "Bearer ";
    std::optional<TokenIdentity> who;
    if (header.rfind(prefix, 0) == 0) who = tokens.authenticate(header.substr(prefix.size()));
    if (!who) {
      res.headers.emplace_back("WWW-Authenticate", "Bearer realm=\"castforge\"");
      refuse(res, 401, header.empty() ? "this request needs \"Authorization: Bearer <token>\"" : "the token is not accepted");
      return false;
    }
    const bool metrics = req.path == "/metrics";
    if (who->role == TokenRole::Metrics && !(metrics && req.method == "GET")) {
      refuse(res, 403, "a metrics token reads GET /metrics only");
      return false;
    }
    if (metrics && who->role == TokenRole::Client) {
      refuse(res, 403, "/metrics needs a metrics or an admin token");
      return false;
    }
    req.principal = std::make_shared<const TokenIdentity>(*who);
    if (req.method == "POST" && req.path == "/v1/jobs" && stopped) {
      res.headers.emplace_back("Retry-After", "10");
      refuse(res, 503, "the server is stopping (its running jobs are finishing): submit again shortly");
      return false;
    }
    if (req.method == "POST" && req.path == "/v1/jobs") {
      // Refused before the upload is read while the data folder is nearly full, so that no job's
      // files or result are ever cut short by a full disk.
      const double free_bytes = freeDiskBytes(), floor_bytes = o.min_free_disk_gb * 1e9;
      const double declared = std::atof(req.header("Content-Length").c_str());
      if (free_bytes >= 0 && free_bytes - declared < floor_bytes) {
        refuse(res, 507, "the data folder has " + formatNumber(std::round(free_bytes / 1e7) / 100) + " GB free" +
                             (declared > 0 ? " for an upload of " + formatNumber(std::round(declared / 1e7) / 100) + " GB" : std::string()) +
                             ", below --min-free-disk-gb " + formatNumber(o.min_free_disk_gb) + ": new jobs wait until space is freed");
        return false;
      }
    }
    return true;
  }

  void handle(HttpRequest& req, HttpResponse& res) {
    static const std::regex job_path(R"(/v1/jobs/([^/]+))"), file_path(R"(/v1/jobs/([^/]+)/files/(.+))");
    std::smatch m;
    const TokenIdentity* who = identityOf(req);
    const auto method = [&](std::initializer_list<const char*> allowed) {
      for (const char* a : allowed)
        if (req.method == a) return true;
      std::string list;
      for (const char* a : allowed) list += (list.empty() ? "" : ", ") + std::string(a);
      res.headers.emplace_back("Allow", list);
      refuse(res, 405, req.method + " is not allowed on " + req.path + " (" + list + ")");
      return false;
    };
    if (req.path == "/v1/health") {
      if (method({"GET"})) reply(res, 200, json{{"status", "ok"}});
    } else if (req.path == "/v1/ready") {
      if (method({"GET"})) ready(res);
    } else if (req.path == "/metrics") {
      if (method({"GET"})) metrics(res);
    } else if (req.path == "/v1/jobs") {
      if (method({"POST"})) submit(req, res, *who);
    } else if (std::regex_match(req.path, m, file_path)) {
      if (method({"GET"})) download(m[1], m[2], res, *who);
    } else if (std::regex_match(req.path, m, job_path)) {
      if (!method({"GET", "DELETE"})) return;
      const std::string id = m[1];
      const auto job = jobFor(id, *who);
      if (!job) return refuse(res, 404, "no job " + id);
      if (req.method == "GET") return reply(res, 200, describe(*job));
      const bool ended = job->state == JobState::Done || job->state == JobState::Failed || job->state == JobState::Cancelled;
      if (ended) {
        if (!deleteJob(id, "asked by " + (who->name.empty() ? who->tenant : who->name))) return refuse(res, 404, "no job " + id);
        return reply(res, 200, json{{"id", id}, {"state", "deleted"}});
      }
      if (!queue->cancel(id)) return refuse(res, 409, "job " + id + " is " + jobStateName(job->state) + " already");
      log("job " + id + ": cancellation asked by " + (who->name.empty() ? who->tenant : who->name));
      reply(res, 202, describe(*queue->get(id)));
    } else {
      refuse(res, 404, "no such resource: " + req.path);
    }
  }

  void ready(HttpResponse& res) {
    json checks = json::object();
    bool ok = true;
    try {
      queue->counts();
      const std::string problem = queue->problem();
      checks["queue"] = problem.empty() ? "ok" : problem;
      ok = ok && problem.empty();
    } catch (const std::exception& e) {
      checks["queue"] = "unreachable";
      ok = false;
    }
    {
      const fs::path probe = o.data_dir / ("ready-probe-" + std::to_string(::getpid()));
      std::ofstream out(probe);
      const bool writable = bool(out << "ok") && bool(out.flush());
      out.close();
      std::error_code ec;
      fs::remove(probe, ec);
      checks["data"] = writable ? "ok" : "not writable";
      ok = ok && writable;
    }
    {
      const double free_bytes = freeDiskBytes();
      const bool enough = free_bytes < 0 || free_bytes >= o.min_free_disk_gb * 1e9;
      checks["disk"] = enough ? "ok" : "below --min-free-disk-gb";
      ok = ok && enough;
    }
    checks["accepting"] = !stopped.load();
    ok = ok && !stopped;
    reply(res, ok ? 200 : 503, json{{"status", ok ? "ready" : "not ready"}, {"checks", checks}});
  }

  void metrics(HttpResponse& res) {
    ServerMetrics s;
    s.jobs = queue->counts();
    s.workers_alive = queue->workersAlive(3 * o.workers.heartbeat_s + 5);
    s.jobs_running_here = pool ? pool->running() : 0;
    s.memory_reserved_bytes = pool ? pool->gate().reservedBytes() : 0;
    s.memory_budget_bytes = pool ? pool->gate().budgetBytes() : 0;
    s.timings_json = queue->finishedTimings();
    {
      std::lock_guard lock(counts_mutex);
      s.http_responses = responses;
    }
    res.status = 200;
    res.content_type = "text/plain; version=0.0.4";
    res.body = prometheusText(s);
  }

  void download(const std::string& id, const std::string& name, HttpResponse& res, const TokenIdentity& who) {
    fs::path relative;
    try {
      relative = safeUploadPath(name);
    } catch (const InputError& e) {
      return refuse(res, 400, e.what());
    }
    const auto job = jobFor(id, who);
    if (!job) return refuse(res, 404, "no job " + id);
    if (job->state != JobState::Done) return refuse(res, 409, "job " + id + " is " + jobStateName(job->state) + ": it has no results yet");
    const JobPaths paths = JobPaths::of(o.data_dir, id);
    const bool preview = *relative.begin() == "previews";
    const fs::path file = preview ? paths.previews / relative.lexically_relative("previews") : paths.result / relative;
    std::error_code ec;
    if (!fs::is_regular_file(file, ec)) return refuse(res, 404, "job " + id + " has no file " + name);
    res.status = 200;
    res.content_type = contentType(file);
    res.file = file;  // streamed from disk by the front
  }

  void submit(const HttpRequest& req, HttpResponse& res, const TokenIdentity& who) {
    std::string boundary;
    try {
      boundary = multipartBoundary(req.header("Content-Type"));
    } catch (const InputError&) {
      return refuse(res, 400, "POST /v1/jobs takes multipart/form-data: a part named job (the job JSON, docs/design-job.md) and a part per file it names");
    }
    if (req.body_file.empty()) return refuse(res, 400, "POST /v1/jobs has no body");
    const std::string key = req.header("Idempotency-Key");
    if (!key.empty()) {
      try {
        validateIdempotencyKey(key);
      } catch (const InputError& e) {
        return refuse(res, 400, e.what());
      }
    }
    const std::string id = newJobId();
    const JobPaths paths = JobPaths::of(o.data_dir, id);
    const auto discard = [&] {
      std::error_code ec;
      fs::remove_all(paths.dir, ec);
    };
    // Each part straight from the spool file to its place in the job's folder, its limits checked as
    // it streams: no part is held in memory (but the job JSON, at most 1 MiB).
    constexpr std::size_t max_job_bytes = 1 << 20;
    std::string job_json;
    bool have_job = false;
    std::set<fs::path> names;
    std::size_t count = 0, bytes = 0;
    struct Current {
      enum { None, Job, File } kind = None;
      std::string filename;
      fs::path target, staging;
      std::ofstream out;
      std::size_t size = 0;
    } current;
    // What was submitted, whatever the boundary: the parts' names, file names and bytes.
    Sha256Stream fingerprint;
    MultipartSink sink;
    sink.begin = [&](const MultipartPart& part) {
      current.size = 0;
      fingerprint.update(std::string("part") + '\0' + part.name + '\0' + part.filename + '\0');
      if (part.name == "job") {
        if (have_job) throw Refusal(400, "the multipart part \"job\" is sent twice");
        current.kind = Current::Job;
        return;
      }
      current.kind = Current::File;
      if (part.filename.empty()) throw Refusal(400, "multipart part \"" + part.name + "\" has no file name");
      if (++count > o.limits.max_files) throw Refusal(413, "more than " + std::to_string(o.limits.max_files) + " files in one job (--max-files)");
      fs::path relative;
      try {
        relative = safeUploadPath(part.filename);
      } catch (const InputError& e) {
        throw Refusal(400, e.what());
      }
      if (!names.insert(relative).second) throw Refusal(400, "file \"" + part.filename + "\" is sent twice");
      current.filename = part.filename;
      current.target = paths.input / relative;
      current.staging = current.target;
      current.staging += ".part";
      try {
        fs::create_directories(current.target.parent_path());
      } catch (const fs::filesystem_error& e) {
        // e.g. a file "mesh" beside a file "mesh/arm.ply": the names cannot both be paths.
        throw Refusal(400, std::string("the file names cannot be stored together: ") + e.what());
      }
      current.out = std::ofstream(current.staging, std::ios::binary | std::ios::trunc);
      if (!current.out) throw Refusal(400, "the file names cannot be stored together: " + part.filename);
    };
    sink.data = [&](const char* data, std::size_t n) {
      current.size += n;
      fingerprint.update(data, n);
      if (current.kind == Current::Job) {
        if (current.size > max_job_bytes) throw Refusal(413, "the job JSON is larger than 1 MiB");
        job_json.append(data, n);
      } else {
        if (current.size > o.limits.max_file_bytes)
          throw Refusal(413, "file \"" + current.filename + "\" has more than " + std::to_string(o.limits.max_file_bytes) +
                                 " bytes, the limit of --max-file-mb");
        current.out.write(data, std::streamsize(n));
      }
    };
    sink.end = [&] {
      if (current.kind == Current::Job) {
        have_job = true;
      } else if (current.kind == Current::File) {
        current.out.close();
        if (!current.out) throw Error("writing " + current.staging.string() + " failed");
        fs::rename(current.staging, current.target);
        bytes += current.size;
      }
      current.kind = Current::None;
    };
    try {
      fs::create_directories(paths.input);
      splitMultipart(req.body_file, boundary, sink);
      if (!have_job) throw Refusal(400, "the multipart part \"job\" (the job JSON) is missing");
      writeFileAtomically(paths.job_file, [&](std::ostream& os) { os << job_json; });
      const design::DesignJob job = design::parseDesignJob(resolveJobFiles(job_json, paths), "job.json");
      design::validate(job);
    } catch (const Refusal& e) {
      discard();
      return refuse(res, e.status, e.what());
    } catch (const InputError& e) {
      discard();
      return refuse(res, 400, e.what());
    } catch (const fs::filesystem_error& e) {
      discard();
      return refuse(res, 400, std::string("the file names cannot be stored together: ") + e.what());
    } catch (...) {
      discard();
      throw;
    }
    const std::string who_name = who.name.empty() ? who.tenant : who.name;
    if (!key.empty()) {
      const std::string submitted = fingerprint.hex();
      IdempotencyRecord r;
      try {
        r = recordIdempotencyKey(o.data_dir, who.tenant, key, submitted, id);
      } catch (...) {
        discard();
        throw;
      }
      if (!r.fresh) {
        discard();
        if (r.fingerprint != submitted)
          return refuse(res, 422, "Idempotency-Key " + key + " was used for a different submission (job " + r.job_id + ")");
        // The first submission's job; queued again in case its serve stopped between recording the key
        // and queueing it (queueing an id twice changes nothing).
        const JobPaths first = JobPaths::of(o.data_dir, r.job_id);
        std::ifstream in(first.job_file, std::ios::binary);
        if (in) queue->submit(r.job_id, std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>()), who.tenant);
        log("job " + r.job_id + ": submitted again by " + who_name + " with its Idempotency-Key: the same job");
        const auto job = queue->get(r.job_id);
        res.headers.emplace_back("Location", "/v1/jobs/" + r.job_id);
        res.headers.emplace_back("Idempotent-Replayed", "true");
        return reply(res, 202, json{{"id", r.job_id}, {"url", "/v1/jobs/" + r.job_id}, {"state", job ? jobStateName(job->state) : "queued"}});
      }
    }
    try {
      queue->submit(id, job_json, who.tenant);
    } catch (...) {
      if (!key.empty()) forgetIdempotencyKey(o.data_dir, who.tenant, key);
      discard();
      throw;
    }
    log("job " + id + " queued for " + who_name + " (" + std::to_string(names.size()) +
        " file(s), " + std::to_string(bytes) + " bytes)");
    res.headers.emplace_back("Location", "/v1/jobs/" + id);
    reply(res, 202, json{{"id", id}, {"url", "/v1/jobs/" + id}, {"state", "queued"}});
  }

  void answered(const HttpRequest& req, const HttpResponse& res) {
    {
      std::lock_guard lock(counts_mutex);
      ++responses[res.status];
    }
    const TokenIdentity* who = identityOf(req);
    const std::string token = who ? (who->name.empty() ? who->tenant : who->name) : "-";
    log(escapeForLog(req.remote) + " " + escapeForLog(token) + " " + escapeForLog(req.method.empty() ? "-" : req.method) + " " +
        escapeForLog(req.target.empty() ? "-" : req.target.size() > 2048 ? req.target.substr(0, 2048) + "..." : req.target) + " " +
        std::to_string(res.status) + " request " + req.request_id);
  }
};

DesignServer::DesignServer(ServerOptions options) : impl_(std::make_unique<Impl>(std::move(options))) {
  Impl& m = *impl_;
  validate(m.o);
  fs::create_directories(m.o.data_dir / "jobs");
  m.queue = openJobQueue(m.o.queue, m.o.data_dir, m.o.redis);
  const auto [host, port] = parseListen(m.o.listen);
  HttpFrontOptions h = m.o.http;
  h.host = host;
  h.port = port;
  h.max_body_bytes = m.o.limits.max_total_bytes;
  h.spool_dir = m.o.data_dir / "spool";
  HttpHandlers handlers;
  handlers.authorize = [&m](HttpRequest& req, HttpResponse& res) { return m.authorize(req, res); };
  handlers.handle = [&m](HttpRequest& req, HttpResponse& res) {
    try {
      m.handle(req, res);
    } catch (const std::exception& e) {
      m.log(escapeForLog(req.method + " " + req.path) + ": internal error: " + escapeForLog(e.what()) + " (request " + req.request_id + ")");
      refuse(res, 500, std::string("internal error (request ") + req.request_id + "): " + e.what());
    }
  };
  handlers.answered = [&m](const HttpRequest& req, const HttpResponse& res) { m.answered(req, res); };
  m.http = std::make_unique<HttpFront>(h, std::move(handlers));
  m.port = m.http->port();
  if (m.o.workers.workers > 0) {
    WorkerPoolOptions w = m.o.workers;
    if (!w.log) w.log = m.o.log;
    m.pool = std::make_unique<WorkerPool>(*m.queue, m.o.data_dir, w);
  }
  if (m.o.retain_days > 0) m.sweeper = std::thread([&m] { m.sweepLoop(); });
  m.log("listening on " + host + ":" + std::to_string(m.port) + ", queue " + m.queue->name() + ", " +
        std::to_string(m.o.workers.workers) + " worker(s), data " + m.o.data_dir.string());
}

DesignServer::~DesignServer() { stop(); }

int DesignServer::port() const { return impl_->port; }

void DesignServer::run() {
  if (impl_->stopped) return;  // a SIGTERM before the first request
  impl_->http->run();
}

void DesignServer::stop() {
  // Held throughout: a second stop() (the main thread after run() returned, while the signal thread's
  // is still waiting for the workers) returns only once the first has finished.
  std::lock_guard lock(impl_->stop_mutex);
  if (impl_->stopped) return;
  // Draining: new jobs get 503 and readiness 503 (a load balancer moves on), while the API still
  // answers state and downloads during the running jobs' grace period; then HTTP stops.
  impl_->stopped = true;
  if (impl_->pool) impl_->pool->stop();
  impl_->http->stop();
  {
    std::lock_guard sweep_lock(impl_->sweep_mutex);
    impl_->stop_sweeping = true;
  }
  impl_->sweep_cv.notify_all();
  if (impl_->sweeper.joinable()) impl_->sweeper.join();
}

}  // namespace castforge::server
