// Throughput of one design-server node (issue 19): N jobs submitted at once over HTTP to an in-process
// `castforge serve` (local SQLite queue), run with 1 worker (the baseline) and then with 2, in the
// same run. Each job is the issue's small job: the forearm sample at ~20k triangles, 200 cells, every
// other field at its default. Prints jobs per minute for both and their ratio.
//
//   castforge_bench_server [--jobs 10] [--workers-max 2]
//
// On a machine with 2 cores the jobs already use both through TBB, so a second worker mostly overlaps
// one job's serial stages with the other's parallel ones: the point of the figure is what an operator
// can expect, not a speed-up.
#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <unistd.h>
#include <string>
#include <thread>
#include <vector>

#include "server/client.h"
#include "server/design_server.h"
#include "server/tokens.h"

namespace fs = std::filesystem;
using namespace castforge::server;

double runJobs(std::size_t workers, int jobs) {
  const fs::path dir = fs::temp_directory_path() / ("castforge-server-bench-" + std::to_string(::getpid()) + "-" + std::to_string(workers));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const std::string token = newToken();
  appendTokenEntry(dir / "tokens", tokenEntry(token, "bench"));
  ServerOptions o;
  o.listen = "127.0.0.1:0";
  o.data_dir = dir / "data";
  o.token_file = dir / "tokens";
  o.workers.workers = workers;
  DesignServer server(o);
  std::thread serving([&] { server.run(); });
  const std::string url = "http://127.0.0.1:" + std::to_string(server.port());
  Submission job;
  job.job_json = R"({"input": {"sample": "forearm", "sample_triangles": 20000}, "pattern": {"cells": 200}})";
  const auto start = std::chrono::steady_clock::now();
  std::vector<std::string> ids(static_cast<std::size_t>(jobs));
  {
    std::vector<std::thread> clients;
    for (int i = 0; i < jobs; ++i)
      clients.emplace_back([&, i] { ids[std::size_t(i)] = ServerClient(url, token).submit(job); });
    for (auto& t : clients) t.join();
  }
  ServerClient client(url, token);
  for (const auto& id : ids) {
    const auto s = client.wait(id, {}, 0.5);
    if (s.value("state", "") != "done") std::fprintf(stderr, "job %s: %s\n", id.c_str(), s.dump().c_str());
  }
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  server.stop();
  serving.join();
  fs::remove_all(dir);
  return seconds;
}

int main(int argc, char** argv) {
  int jobs = 10;
  std::size_t workers_max = 2;
  for (int i = 1; i + 1 < argc; i += 2) {
    if (!std::strcmp(argv[i], "--jobs")) jobs = std::atoi(argv[i + 1]);
    if (!std::strcmp(argv[i], "--workers-max")) workers_max = std::size_t(std::atoi(argv[i + 1]));
  }
  std::printf("%d jobs (forearm sample, ~20k triangles, 200 cells), one node with %u hardware threads\n", jobs,
              std::thread::hardware_concurrency());
  double baseline = 0;
  for (std::size_t w = 1; w <= workers_max; ++w) {
    const double s = runJobs(w, jobs);
    const double per_minute = 60.0 * jobs / s;
    if (w == 1) baseline = per_minute;
    std::printf("workers %zu: %.1f s for %d jobs, %.2f jobs/min, %.2fx the 1-worker throughput\n", w, s, jobs, per_minute,
                per_minute / baseline);
    std::fflush(stdout);
  }
}
