// The design server's pieces without child processes: tokens, upload names, a job's files, the
// Prometheus text, the memory gate, and the HTTP API in process: every refusal the issue names, each
// answered while a real job still runs to the end.
#include <gtest/gtest.h>

#include <fstream>
#include <thread>

#include "core/error.h"
#include "server/design_server.h"
#include "server/job_files.h"
#include "server/prometheus.h"
#include "server/server_support.h"
#include "server/tokens.h"
#include "server/worker_pool.h"
#include "support/test_support.h"

#include <httplib.h>  // last: its system headers' macros clash with Eigen's

namespace castforge::server {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

TEST(Tokens, the_file_holds_hashes_and_accepts_only_its_tokens) {
  const fs::path dir = test::scratchDir("server_tokens");
  const std::string a = newToken(), b = newToken();
  EXPECT_EQ(a.size(), 3u + 64u);
  EXPECT_NE(a, b);
  EXPECT_EQ(sha256Hex("abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");  // FIPS 180-2
  appendTokenEntry(dir / "tokens", "# the clinic's tokens");
  appendTokenEntry(dir / "tokens", tokenEntry(a, "clinic-a"));
  appendTokenEntry(dir / "tokens", tokenEntry(b, ""));
  EXPECT_EQ(test::readFile(dir / "tokens").find(a), std::string::npos) << "a token itself never goes into the file";
  const TokenFile tokens = TokenFile::read(dir / "tokens");
  EXPECT_EQ(tokens.size(), 2u);
  ASSERT_TRUE(tokens.authenticate(a));
  EXPECT_EQ(tokens.authenticate(a)->name, "clinic-a");
  EXPECT_EQ(tokens.authenticate(a)->tenant, "clinic-a");
  EXPECT_EQ(tokens.authenticate(a)->role, TokenRole::Client);
  ASSERT_TRUE(tokens.authenticate(b));
  EXPECT_EQ(tokens.authenticate(b)->name, "");
  EXPECT_EQ(tokens.authenticate(b)->tenant, "sha256:" + sha256Hex(b).substr(0, 16)) << "an unnamed token is its own tenant";
  EXPECT_FALSE(tokens.authenticate(a.substr(0, 66)));
  EXPECT_FALSE(tokens.authenticate(""));
  EXPECT_FALSE(tokens.authenticate(tokenEntry(a, "")));  // the hash is not a token
  // A raw token in the server's file is refused with its line.
  appendTokenEntry(dir / "raw", a);
  try {
    TokenFile::read(dir / "raw");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("raw:1"), std::string::npos) << e.what();
  }
  appendTokenEntry(dir / "empty", "# nothing");
  EXPECT_THROW(TokenFile::read(dir / "empty"), InputError);
  // Roles: the last word role=...; a name is one word.
  const std::string admin = newToken(), scraper = newToken();
  appendTokenEntry(dir / "roles", tokenEntry(admin, "ops", TokenRole::Admin));
  appendTokenEntry(dir / "roles", tokenEntry(scraper, "prometheus", TokenRole::Metrics));
  EXPECT_NE(test::readFile(dir / "roles").find(" ops role=admin\n"), std::string::npos) << test::readFile(dir / "roles");
  const TokenFile roles = TokenFile::read(dir / "roles");
  EXPECT_EQ(roles.authenticate(admin)->role, TokenRole::Admin);
  EXPECT_EQ(roles.authenticate(admin)->name, "ops");
  EXPECT_EQ(roles.authenticate(scraper)->role, TokenRole::Metrics);
  EXPECT_THROW(tokenEntry(admin, "two words"), InputError);
  EXPECT_THROW(tokenEntry(admin, "role=admin"), InputError);
  appendTokenEntry(dir / "badrole", "sha256:" + sha256Hex(admin) + " ops role=root");
  try {
    TokenFile::read(dir / "badrole");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("badrole:1: role = root"), std::string::npos) << e.what();
  }
}

TEST(UploadNames, stay_inside_the_jobs_folder) {
  EXPECT_EQ(safeUploadPath("scan.stl"), fs::path("scan.stl"));
  EXPECT_EQ(safeUploadPath("capture/cameras/T_back.json"), fs::path("capture/cameras/T_back.json"));
  for (const char* bad : {"../x", "a/../../b", "/etc/passwd", "a/./b", "a//b", ".hidden", "a\\b", "", "..", "a/..", "x y"}) {
    try {
      safeUploadPath(bad);
      ADD_FAILURE() << bad << " was accepted";
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find(std::string("\"") + bad + "\""), std::string::npos) << e.what();
    }
  }
  EXPECT_THROW(safeUploadPath(std::string(300, 'a')), InputError);
}

TEST(JobFiles, file_fields_resolve_to_uploaded_files_and_the_server_sets_the_output) {
  const fs::path data = test::scratchDir("server_job_files");
  const JobPaths paths = JobPaths::of(data, newJobId());
  fs::create_directories(paths.input / "mesh");
  std::ofstream(paths.input / "mesh" / "arm.ply") << "ply";
  json job = test::smallJob("mesh/arm.ply");
  job["output"] = "/somewhere/else";
  const json resolved = json::parse(resolveJobFiles(job.dump(), paths));
  EXPECT_EQ(resolved["input"]["mesh"], (paths.input / "mesh" / "arm.ply").string());
  EXPECT_EQ(resolved["output"], paths.result.string());
  job["input"]["mesh"] = "mesh/missing.ply";
  try {
    resolveJobFiles(job.dump(), paths);
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("input.mesh = \"mesh/missing.ply\" names no uploaded file"), std::string::npos) << e.what();
  }
  job["input"]["mesh"] = "../../../etc/passwd";
  EXPECT_THROW(resolveJobFiles(job.dump(), paths), InputError);
  // A capture's images and cameras are held to the same rule, relative to capture.json.
  job["input"]["mesh"] = "mesh/arm.ply";
  job["input"].erase("thermal");
  job["input"]["capture"] = "capture/capture.json";
  fs::create_directories(paths.input / "capture");
  std::ofstream(paths.input / "capture" / "T.png") << "png";
  const auto captureNaming = [&](const std::string& image) {
    std::ofstream(paths.input / "capture" / "capture.json")
        << json{{"format", "castforge-capture"}, {"T", {{"views", {{{"name", "a"}, {"image", "T.png"}}, {{"name", "b"}, {"image", image}}}}}}}.dump();
  };
  captureNaming("T.png");
  EXPECT_NO_THROW(resolveJobFiles(job.dump(), paths));
  for (const std::string bad : {"../mesh/arm.ply", "/etc/passwd", "missing.png"}) {
    captureNaming(bad);
    try {
      resolveJobFiles(job.dump(), paths);
      ADD_FAILURE() << bad;
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find("capture.json: T.views[1].image = \"" + bad + "\""), std::string::npos) << e.what();
    }
  }
  EXPECT_THROW(resolveJobFiles("[1, 2]", paths), InputError);
  EXPECT_THROW(resolveJobFiles("{", paths), InputError);
}

TEST(Prometheus, histograms_are_cumulative_and_every_state_is_listed) {
  ServerMetrics m;
  for (int i = 0; i < 5; ++i) m.jobs[JobState(i)] = std::size_t(i);
  m.workers_alive = 2;
  m.timings_json = {R"({"pattern": 0.3, "total": 12})", R"({"pattern": 3, "total": 40})", "not json"};
  m.http_responses[202] = 7;
  const std::string text = prometheusText(m);
  for (const char* line : {"castforge_jobs{state=\"queued\"} 0\n", "castforge_jobs{state=\"cancelled\"} 4\n", "castforge_queue_depth 0\n",
                           "castforge_workers_alive 2\n", "castforge_stage_duration_seconds_bucket{stage=\"pattern\",le=\"0.5\"} 1\n",
                           "castforge_stage_duration_seconds_bucket{stage=\"pattern\",le=\"5\"} 2\n",
                           "castforge_stage_duration_seconds_bucket{stage=\"pattern\",le=\"+Inf\"} 2\n",
                           "castforge_stage_duration_seconds_sum{stage=\"pattern\"} 3.3\n",
                           "castforge_stage_duration_seconds_count{stage=\"total\"} 2\n", "castforge_http_responses_total{code=\"202\"} 7\n",
                           "# TYPE castforge_stage_duration_seconds histogram\n"})
    EXPECT_NE(text.find(line), std::string::npos) << line << "\n" << text;
}

TEST(MemoryGate, a_job_waits_while_the_others_reservations_leave_too_little) {
  MemoryGate gate(10e9);
  ASSERT_TRUE(gate.acquire(6e9, {}));
  std::atomic<bool> admitted{false};
  std::thread second([&] { admitted = gate.acquire(6e9, [] { return true; }); });
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  EXPECT_FALSE(admitted) << "6 + 6 GB over a 10 GB budget";
  gate.release(6e9);
  second.join();
  EXPECT_TRUE(admitted);
  EXPECT_DOUBLE_EQ(gate.reservedBytes(), 6e9);
  EXPECT_FALSE(gate.acquire(6e9, [] { return false; })) << "the caller stops waiting";
  gate.release(6e9);
  EXPECT_TRUE(gate.acquire(20e9, {})) << "alone, a job is admitted (the caller checks the budget first)";
}

TEST(ServerJob, over_the_memory_budget_or_the_time_limit_it_fails_naming_the_figures) {
  const fs::path data = test::scratchDir("server_job_limits");
  JobRecord record;
  record.id = newJobId();
  const JobPaths paths = JobPaths::of(data, record.id);
  fs::create_directories(paths.input);
  fs::copy_file(test::forearmScan(), paths.input / "arm.ply");
  record.job_json = test::smallJob("arm.ply").dump();
  MemoryGate small(50e6);
  JobControl control;
  control.gate = &small;
  JobOutcome o = runServerJob(data, record, control);
  EXPECT_EQ(o.state, JobState::Failed);
  EXPECT_NE(o.error.find("this job needs about"), std::string::npos) << o.error;
  EXPECT_NE(o.error.find("over the 0.1 GB"), std::string::npos) << o.error;
  MemoryGate enough(0);
  control.gate = &enough;
  control.time_limit_s = 0.3;  // under the solid's own estimate (~1 s): refused before the heavy stages
  o = runServerJob(data, record, control);
  EXPECT_EQ(o.state, JobState::Failed);
  EXPECT_NE(o.error.find("its solid alone needs about"), std::string::npos) << o.error;
  EXPECT_NE(o.error.find("over the server's time limit of 0.3 s"), std::string::npos) << o.error;
  control.time_limit_s = 1.5;  // the job takes ~3 s: stopped by the limit while it runs
  o = runServerJob(data, record, control);
  EXPECT_EQ(o.state, JobState::Failed);
  EXPECT_EQ(o.error.rfind("time limit of 1.5 s exceeded during ", 0), 0u) << o.error;
  EXPECT_DOUBLE_EQ(enough.reservedBytes(), 0) << "the reservation ends with the job";
  EXPECT_FALSE(fs::exists(paths.result));
  // Within the limits it runs; a second delivery keeps the complete result.
  control.time_limit_s = 600;
  o = runServerJob(data, record, control);
  ASSERT_EQ(o.state, JobState::Done) << o.error;
  EXPECT_FALSE(o.reused);
  const std::string half = test::readFile(paths.result / "half_a.stl");
  o = runServerJob(data, record, control);
  EXPECT_EQ(o.state, JobState::Done);
  EXPECT_TRUE(o.reused);
  EXPECT_EQ(test::readFile(paths.result / "half_a.stl"), half);
}

// One HTTP client call; `auth` false sends no Authorization header.
struct Api {
  httplib::Client http;
  explicit Api(int port, const std::string& token) : http("127.0.0.1", port) {
    if (!token.empty()) http.set_bearer_token_auth(token);
    http.set_read_timeout(60);
  }
};

httplib::MultipartFormDataItems jobParts(const json& job, const std::string& mesh_name) {
  return {{"job", job.dump(), "job.json", "application/json"},
          {"file", test::readFile(test::forearmScan()), mesh_name, "application/octet-stream"}};
}

TEST(DesignServerApi, refuses_bad_requests_with_their_codes_and_keeps_serving) {
  const fs::path dir = test::scratchDir("server_api");
  const std::string token = newToken(), scraper = newToken();
  appendTokenEntry(dir / "tokens", tokenEntry(token, "tests"));
  appendTokenEntry(dir / "tokens", tokenEntry(scraper, "prometheus", TokenRole::Metrics));
  ServerOptions o;
  o.listen = "127.0.0.1:0";
  o.data_dir = dir / "data";
  o.token_file = dir / "tokens";
  o.workers.workers = 1;
  o.workers.shutdown_grace_s = 0;
  o.limits.max_total_bytes = 8 << 20;
  o.limits.max_file_bytes = 4 << 20;
  o.limits.max_files = 3;
  DesignServer server(o);
  std::thread serving([&] { server.run(); });
  const int port = server.port();
  Api api(port, token), anonymous(port, ""), wrong(port, newToken());
  // One serve per data folder with the local queue; and a local queue needs workers.
  try {
    DesignServer second(o);
    ADD_FAILURE() << "a second serve on the same data folder started";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("is in use by another castforge serve"), std::string::npos) << e.what();
  }
  ServerOptions idle = o;
  idle.data_dir = dir / "other";
  idle.workers.workers = 0;
  EXPECT_THROW(DesignServer{idle}, InputError);

  // The health check needs no token; everything else does.
  auto health = anonymous.http.Get("/v1/health");
  ASSERT_TRUE(health);
  EXPECT_EQ(health->status, 200);
  EXPECT_EQ(json::parse(health->body)["status"], "ok");
  for (Api* who : {&anonymous, &wrong}) {
    auto r = who->http.Get("/metrics");
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 401);
    EXPECT_EQ(r->get_header_value("WWW-Authenticate").rfind("Bearer", 0), 0u);
    auto p = who->http.Post("/v1/jobs", jobParts(test::smallJob("mesh.ply"), "mesh.ply"));
    ASSERT_TRUE(p);
    EXPECT_EQ(p->status, 401);
  }
  // A good job, queued while the refusals go on.
  auto good = api.http.Post("/v1/jobs", jobParts(test::smallJob("mesh/arm.ply"), "mesh/arm.ply"));
  ASSERT_TRUE(good);
  ASSERT_EQ(good->status, 202) << good->body;
  const std::string id = json::parse(good->body)["id"];
  EXPECT_EQ(good->get_header_value("Location"), "/v1/jobs/" + id);

  // 413: the body, one file, the file count.
  {
    auto r = api.http.Post("/v1/jobs", httplib::MultipartFormDataItems{{"job", "{}", "job.json", "application/json"},
                                                                      {"file", std::string(9 << 20, 'x'), "big.ply", ""}});
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 413);
  }
  {
    auto r = api.http.Post("/v1/jobs", httplib::MultipartFormDataItems{{"job", "{}", "job.json", "application/json"},
                                                                      {"file", std::string(5 << 20, 'x'), "big.ply", ""}});
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 413);
    EXPECT_NE(r->body.find("big.ply"), std::string::npos) << r->body;
  }
  {
    httplib::MultipartFormDataItems parts{{"job", "{}", "job.json", "application/json"}};
    for (int i = 0; i < 4; ++i) parts.push_back({"file", "x", "f" + std::to_string(i), ""});
    auto r = api.http.Post("/v1/jobs", parts);
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 413);
  }
  // 400: a malformed job names the field's path; a traversing file name; no job part; not multipart.
  {
    json bad = test::smallJob("mesh.ply");
    bad["pattern"]["lambda"] = "x";
    auto r = api.http.Post("/v1/jobs", jobParts(bad, "mesh.ply"));
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 400);
    EXPECT_NE(json::parse(r->body)["error"].get<std::string>().find("pattern.lambda"), std::string::npos) << r->body;
    bad = test::smallJob("mesh.ply");
    bad["thickness"]["t_min_mm"] = 7;
    r = api.http.Post("/v1/jobs", jobParts(bad, "mesh.ply"));
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 400);
    EXPECT_NE(r->body.find("thickness.t_min_mm = 7"), std::string::npos) << r->body;
    r = api.http.Post("/v1/jobs", jobParts(test::smallJob("other.ply"), "mesh.ply"));
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 400);
    EXPECT_NE(r->body.find("input.mesh"), std::string::npos) << r->body;
  }
  {
    auto r = api.http.Post("/v1/jobs", jobParts(test::smallJob("../mesh.ply"), "../mesh.ply"));
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 400);
    EXPECT_NE(r->body.find("../mesh.ply"), std::string::npos) << r->body;
    EXPECT_FALSE(fs::exists(dir / "data" / "jobs" / "mesh.ply"));
  }
  {
    // Two names that cannot both be paths: a file "mesh" and a file "mesh/arm.ply".
    auto parts = jobParts(test::smallJob("mesh/arm.ply"), "mesh/arm.ply");
    parts.insert(parts.begin() + 1, {"file", "x", "mesh", ""});
    auto r = api.http.Post("/v1/jobs", parts);
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 400) << r->body;
  }
  {
    auto r = api.http.Post("/v1/jobs", httplib::MultipartFormDataItems{{"file", "x", "a.ply", ""}});
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 400);
    r = api.http.Post("/v1/jobs", "{}", "application/json");
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 400);
  }
  // 404: an unknown id, an id that is not one, a file of an unknown job; 400: a traversing file name.
  for (const std::string& path : {"/v1/jobs/" + newJobId(), std::string("/v1/jobs/..%2F..%2Fetc"), "/v1/jobs/" + newJobId() + "/files/metrics.json"}) {
    auto r = api.http.Get(path.c_str());
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 404) << path;
  }
  {
    auto r = api.http.Get(("/v1/jobs/" + id + "/files/../job.json").c_str());
    ASSERT_TRUE(r);
    EXPECT_TRUE(r->status == 400 || r->status == 404) << r->status;
    EXPECT_NE(r->status, 200);
    auto d = api.http.Delete(("/v1/jobs/" + newJobId()).c_str());
    ASSERT_TRUE(d);
    EXPECT_EQ(d->status, 404);
  }
  // A second job, cancelled while it waits behind the first.
  auto second = api.http.Post("/v1/jobs", jobParts(test::smallJob("arm.ply"), "arm.ply"));
  ASSERT_TRUE(second);
  ASSERT_EQ(second->status, 202);
  const std::string second_id = json::parse(second->body)["id"];
  auto cancelled = api.http.Delete(("/v1/jobs/" + second_id).c_str());
  ASSERT_TRUE(cancelled);
  EXPECT_EQ(cancelled->status, 202);

  // The good job still ran to the end, and its outputs download.
  json state;
  ASSERT_TRUE(test::waitFor(
      [&] {
        auto r = api.http.Get(("/v1/jobs/" + id).c_str());
        state = r && r->status == 200 ? json::parse(r->body) : json{};
        return state.value("state", "") == "done" || state.value("state", "") == "failed";
      },
      120))
      << state.dump();
  ASSERT_EQ(state["state"], "done") << state.dump();
  EXPECT_EQ(state["attempts"], 1);
  EXPECT_GT(state["timings_s"]["total"].get<double>(), 0);
  const auto files = state["files"].get<std::vector<std::string>>();
  for (const char* name : {"half_a.stl", "half_b.stl", "cast.3mf", "metrics.json", "stress.vdb"})
    EXPECT_NE(std::find(files.begin(), files.end(), name), files.end()) << name;
  auto half = api.http.Get(("/v1/jobs/" + id + "/files/half_a.stl").c_str());
  ASSERT_TRUE(half);
  EXPECT_EQ(half->status, 200);
  EXPECT_EQ(half->body, test::readFile(dir / "data" / "jobs" / id / "result" / "half_a.stl"));
  EXPECT_EQ(json::parse(api.http.Get(("/v1/jobs/" + second_id).c_str())->body)["state"], "cancelled");

  // A running job cancelled: it stops within its stage.
  auto third = api.http.Post("/v1/jobs", jobParts(test::smallJob("arm.ply"), "arm.ply"));
  ASSERT_TRUE(third);
  ASSERT_EQ(third->status, 202);
  const std::string third_id = json::parse(third->body)["id"];
  ASSERT_TRUE(test::waitFor([&] { return !json::parse(api.http.Get(("/v1/jobs/" + third_id).c_str())->body).value("stage", "").empty(); }, 60));
  auto stop = api.http.Delete(("/v1/jobs/" + third_id).c_str());
  ASSERT_TRUE(stop);
  EXPECT_EQ(stop->status, 202);
  json third_state;
  ASSERT_TRUE(test::waitFor([&] { return (third_state = json::parse(api.http.Get(("/v1/jobs/" + third_id).c_str())->body))["state"] != "running"; }, 30));
  EXPECT_EQ(third_state["state"], "cancelled") << third_state.dump();
  EXPECT_EQ(third_state.value("error", "").rfind("cancelled during ", 0), 0u) << third_state.dump();
  EXPECT_FALSE(fs::exists(dir / "data" / "jobs" / third_id / "result"));

  EXPECT_EQ(api.http.Get("/metrics")->status, 403) << "a client token does not read the node's metrics";
  Api prometheus(port, scraper);
  auto metrics = prometheus.http.Get("/metrics");
  ASSERT_TRUE(metrics);
  EXPECT_EQ(metrics->status, 200);
  EXPECT_NE(metrics->body.find("castforge_jobs{state=\"done\"} 1\n"), std::string::npos) << metrics->body;
  EXPECT_NE(metrics->body.find("castforge_jobs{state=\"cancelled\"} 2\n"), std::string::npos);
  EXPECT_NE(metrics->body.find("castforge_stage_duration_seconds_count{stage=\"structural\"} 1\n"), std::string::npos);
  EXPECT_NE(metrics->body.find("castforge_http_responses_total{code=\"401\"} 4\n"), std::string::npos) << metrics->body;
  EXPECT_NE(metrics->body.find("castforge_workers_alive 1\n"), std::string::npos);
  // Refused submissions leave nothing behind: only the three queued jobs have folders.
  std::size_t folders = 0;
  for (const auto& e : fs::directory_iterator(dir / "data" / "jobs")) folders += e.is_directory();
  EXPECT_EQ(folders, 3u);
  // DELETE of an ended job removes its files and its record.
  auto deleted_done = api.http.Delete(("/v1/jobs/" + id).c_str());
  ASSERT_TRUE(deleted_done);
  EXPECT_EQ(deleted_done->status, 200) << deleted_done->body;
  EXPECT_FALSE(fs::exists(dir / "data" / "jobs" / id));
  EXPECT_EQ(api.http.Get(("/v1/jobs/" + id).c_str())->status, 404);
  EXPECT_EQ(api.http.Delete(("/v1/jobs/" + id).c_str())->status, 404);
  server.stop();
  serving.join();
}

}  // namespace
}  // namespace castforge::server
