#include "server/design_server.h"

#include <nlohmann/json.hpp>

#include <cmath>
#include <fstream>
#include <mutex>
#include <set>
#include <thread>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/text.h"
#include "design/design_job.h"
#include "server/prometheus.h"
#include "server/tokens.h"

// Last: httplib.h's system headers define macros that break Eigen's (through design_job.h).
#include <httplib.h>

namespace castforge::server {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

void reply(httplib::Response& res, int status, const json& body) {
  res.status = status;
  // Replace, not throw, for invalid UTF-8 a client's name or id brought into a message.
  res.set_content(body.dump(2, ' ', false, json::error_handler_t::replace) + "\n", "application/json");
}
void refuse(httplib::Response& res, int status, const std::string& why) { reply(res, status, json{{"error", why}}); }

std::string contentType(const fs::path& file) {
  const std::string ext = file.extension().string();
  if (ext == ".json") return "application/json";
  if (ext == ".stl") return "model/stl";
  if (ext == ".3mf") return "model/3mf";
  if (ext == ".png") return "image/png";
  if (ext == ".csv") return "text/csv";
  if (ext == ".svg") return "image/svg+xml";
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
}

struct DesignServer::Impl {
  ServerOptions o;
  TokenFile tokens;
  std::unique_ptr<JobQueue> queue;
  std::unique_ptr<WorkerPool> pool;
  httplib::Server http;
  int port = 0;
  std::mutex stop_mutex, counts_mutex;
  bool stopped = false, listening = false;
  std::map<int, std::size_t> responses;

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

  void submit(const httplib::Request& req, httplib::Response& res) {
    if (!req.is_multipart_form_data())
      return refuse(res, 400, "POST /v1/jobs takes multipart/form-data: a part named job (the job JSON, docs/design-job.md) and a part per file it names");
    if (!req.has_file("job")) return refuse(res, 400, "the multipart part \"job\" (the job JSON) is missing");
    const std::string job_json = req.get_file_value("job").content;
    std::vector<std::pair<fs::path, const std::string*>> files;
    std::set<fs::path> names;
    std::size_t count = 0, bytes = 0;
    for (const auto& [part, file] : req.files) {
      if (part == "job") continue;
      if (file.filename.empty()) return refuse(res, 400, "multipart part \"" + part + "\" has no file name");
      if (++count > o.limits.max_files)
        return refuse(res, 413, "more than " + std::to_string(o.limits.max_files) + " files in one job (--max-files)");
      if (file.content.size() > o.limits.max_file_bytes)
        return refuse(res, 413, "file \"" + file.filename + "\" has " + std::to_string(file.content.size()) + " bytes, over the " +
                                    std::to_string(o.limits.max_file_bytes) + " of --max-file-mb");
      fs::path relative;
      try {
        relative = safeUploadPath(file.filename);
      } catch (const InputError& e) {
        return refuse(res, 400, e.what());
      }
      if (!names.insert(relative).second) return refuse(res, 400, "file \"" + file.filename + "\" is sent twice");
      files.emplace_back(relative, &file.content);
      bytes += file.content.size();
    }
    const std::string id = newJobId();
    const JobPaths paths = JobPaths::of(o.data_dir, id);
    try {
      fs::create_directories(paths.input);
      for (const auto& [relative, content] : files) {
        fs::create_directories((paths.input / relative).parent_path());
        writeFileAtomically(paths.input / relative, [&](std::ostream& os) { os.write(content->data(), std::streamsize(content->size())); });
      }
      writeFileAtomically(paths.job_file, [&](std::ostream& os) { os << job_json; });
      const design::DesignJob job = design::parseDesignJob(resolveJobFiles(job_json, paths), "job.json");
      design::validate(job);
    } catch (const InputError& e) {
      std::error_code ec;
      fs::remove_all(paths.dir, ec);
      return refuse(res, 400, e.what());
    } catch (const fs::filesystem_error& e) {
      // e.g. a file "mesh" beside a file "mesh/arm.ply": the names cannot both be paths.
      std::error_code ec;
      fs::remove_all(paths.dir, ec);
      return refuse(res, 400, std::string("the file names cannot be stored together: ") + e.what());
    } catch (...) {
      std::error_code ec;
      fs::remove_all(paths.dir, ec);
      throw;
    }
    try {
      queue->submit(id, job_json);
    } catch (...) {
      std::error_code ec;
      fs::remove_all(paths.dir, ec);
      throw;
    }
    log("job " + id + " queued (" + std::to_string(files.size()) + " file(s), " + std::to_string(bytes) + " bytes)");
    res.set_header("Location", "/v1/jobs/" + id);
    reply(res, 202, json{{"id", id}, {"url", "/v1/jobs/" + id}, {"state", "queued"}});
  }
};

DesignServer::DesignServer(ServerOptions options) : impl_(std::make_unique<Impl>(std::move(options))) {
  Impl& m = *impl_;
  validate(m.o);
  fs::create_directories(m.o.data_dir / "jobs");
  m.queue = openJobQueue(m.o.queue, m.o.data_dir, m.o.redis);
  const auto [host, port] = parseListen(m.o.listen);

  m.http.set_payload_max_length(m.o.limits.max_total_bytes);
  m.http.set_pre_routing_handler([&m](const httplib::Request& req, httplib::Response& res) {
    if (req.path == "/v1/health") return httplib::Server::HandlerResponse::Unhandled;
    const std::string header = req.get_header_value("Authorization");
    const std::string prefix = "Bearer ";
    if (header.rfind(prefix, 0) != 0 || !m.tokens.authenticate(header.substr(prefix.size()))) {
      res.set_header("WWW-Authenticate", "Bearer realm=\"castforge\"");
      refuse(res, 401, header.empty() ? "this request needs \"Authorization: Bearer <token>\"" : "the token is not accepted");
      return httplib::Server::HandlerResponse::Handled;
    }
    return httplib::Server::HandlerResponse::Unhandled;
  });
  m.http.set_logger([&m](const httplib::Request& req, const httplib::Response& res) {
    {
      std::lock_guard lock(m.counts_mutex);
      ++m.responses[res.status];
    }
    m.log(req.remote_addr + " " + req.method + " " + req.path + " " + std::to_string(res.status));
  });
  m.http.set_exception_handler([&m](const httplib::Request& req, httplib::Response& res, std::exception_ptr ep) {
    std::string what = "unknown error";
    try {
      std::rethrow_exception(ep);
    } catch (const std::exception& e) {
      what = e.what();
    } catch (...) {
    }
    m.log(req.method + " " + req.path + ": internal error: " + what);
    refuse(res, 500, what);
  });
  m.http.set_error_handler([](const httplib::Request&, httplib::Response& res) {
    if (res.body.empty()) {
      const int status = res.status;
      refuse(res, status, status == 413 ? "the request is larger than --max-upload-mb" : status == 404 ? "no such resource" : "request refused");
      res.status = status;
    }
  });

  m.http.Post("/v1/jobs", [&m](const httplib::Request& req, httplib::Response& res) { m.submit(req, res); });
  m.http.Get(R"(/v1/jobs/([^/]+))", [&m](const httplib::Request& req, httplib::Response& res) {
    const std::string id = req.matches[1];
    const auto job = isJobId(id) ? m.queue->get(id) : std::nullopt;
    if (!job) return refuse(res, 404, "no job " + id);
    reply(res, 200, m.describe(*job));
  });
  m.http.Get(R"(/v1/jobs/([^/]+)/files/(.+))", [&m](const httplib::Request& req, httplib::Response& res) {
    const std::string id = req.matches[1], name = req.matches[2];
    fs::path relative;
    try {
      relative = safeUploadPath(name);
    } catch (const InputError& e) {
      return refuse(res, 400, e.what());
    }
    const auto job = isJobId(id) ? m.queue->get(id) : std::nullopt;
    if (!job) return refuse(res, 404, "no job " + id);
    if (job->state != JobState::Done) return refuse(res, 409, "job " + id + " is " + jobStateName(job->state) + ": it has no results yet");
    const JobPaths paths = JobPaths::of(m.o.data_dir, id);
    const bool preview = *relative.begin() == "previews";
    const fs::path file = preview ? paths.previews / relative.lexically_relative("previews") : paths.result / relative;
    std::ifstream in(file, std::ios::binary);
    if (!in || !fs::is_regular_file(file)) return refuse(res, 404, "job " + id + " has no file " + name);
    std::string content((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    res.status = 200;
    res.set_content(std::move(content), contentType(file).c_str());
  });
  m.http.Delete(R"(/v1/jobs/([^/]+))", [&m](const httplib::Request& req, httplib::Response& res) {
    const std::string id = req.matches[1];
    const auto job = isJobId(id) ? m.queue->get(id) : std::nullopt;
    if (!job) return refuse(res, 404, "no job " + id);
    if (!m.queue->cancel(id)) return refuse(res, 409, "job " + id + " is " + jobStateName(job->state) + " already");
    m.log("job " + id + ": cancellation asked");
    reply(res, 202, m.describe(*m.queue->get(id)));
  });
  m.http.Get("/v1/health", [&m](const httplib::Request&, httplib::Response& res) {
    reply(res, 200, json{{"status", "ok"}, {"queue", m.queue->name()}, {"workers", m.o.workers.workers}});
  });
  m.http.Get("/metrics", [&m](const httplib::Request&, httplib::Response& res) {
    ServerMetrics s;
    s.jobs = m.queue->counts();
    s.workers_alive = m.queue->workersAlive(3 * m.o.workers.heartbeat_s + 5);
    s.jobs_running_here = m.pool ? m.pool->running() : 0;
    s.memory_reserved_bytes = m.pool ? m.pool->gate().reservedBytes() : 0;
    s.memory_budget_bytes = m.pool ? m.pool->gate().budgetBytes() : 0;
    s.timings_json = m.queue->finishedTimings();
    {
      std::lock_guard lock(m.counts_mutex);
      s.http_responses = m.responses;
    }
    res.status = 200;
    res.set_content(prometheusText(s), "text/plain; version=0.0.4");
  });

  if (port == 0) {
    m.port = m.http.bind_to_any_port(host);
    if (m.port < 0) throw Error("--listen " + m.o.listen + ": cannot bind");
  } else {
    if (!m.http.bind_to_port(host, port)) throw Error("--listen " + m.o.listen + ": cannot bind (in use, or not this machine's address)");
    m.port = port;
  }
  if (m.o.workers.workers > 0) {
    WorkerPoolOptions w = m.o.workers;
    if (!w.log) w.log = m.o.log;
    m.pool = std::make_unique<WorkerPool>(*m.queue, m.o.data_dir, w);
  }
  m.log("listening on " + host + ":" + std::to_string(m.port) + ", queue " + m.queue->name() + ", " +
        std::to_string(m.o.workers.workers) + " worker(s), data " + m.o.data_dir.string());
}

DesignServer::~DesignServer() { stop(); }

int DesignServer::port() const { return impl_->port; }

void DesignServer::run() {
  {
    std::lock_guard lock(impl_->stop_mutex);
    if (impl_->stopped) return;  // a SIGTERM before the first request
    impl_->listening = true;
  }
  impl_->http.listen_after_bind();
}

void DesignServer::stop() {
  std::lock_guard lock(impl_->stop_mutex);
  if (impl_->stopped) return;
  impl_->stopped = true;
  // httplib's stop() does nothing before listen_after_bind has started: wait for it (briefly).
  for (int i = 0; impl_->listening && !impl_->http.is_running() && i < 200; ++i) std::this_thread::sleep_for(std::chrono::milliseconds(10));
  impl_->http.stop();
  if (impl_->pool) impl_->pool->stop();
}

}  // namespace castforge::server
