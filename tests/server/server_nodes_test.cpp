// The design server as an operator runs it: castforge serve, castforge worker and castforge submit as
// processes. Kill -9 of a worker mid-job, 50 concurrent jobs on 2 workers, restarts of serve with
// queued and running jobs, submit --wait. The Redis tests need CASTFORGE_TEST_REDIS (castforge.sh test
// starts a private redis-server and sets it).
#include <gtest/gtest.h>
#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <signal.h>
#include <sys/file.h>
#include <unistd.h>

#include <atomic>
#include <fstream>
#include <regex>
#include <set>
#include <thread>

#include "server/client.h"
#include "server/job_store.h"
#include "server/server_support.h"
#include "server/tokens.h"
#include "support/test_support.h"

#include <httplib.h>

namespace castforge::server {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

/// A data folder, a token file and its client token for one test.
struct Node {
  fs::path dir, data, tokens, client;
  std::string token;
  explicit Node(const std::string& name) : dir(test::scratchDir(name)), data(dir / "data"), tokens(dir / "tokens"), client(dir / "client") {
    token = newToken();
    appendTokenEntry(tokens, tokenEntry(token, "tests"));
    appendTokenEntry(client, token);
  }
  /// A job file for smallJob(z0) naming the scan (and the capture) by their paths, as a user writes one.
  fs::path jobFile(double z0, const std::string& name, bool capture = false) const {
    const fs::path file = dir / (name + ".json");
    std::ofstream(file) << test::smallJob(test::forearmScan().string(), z0, capture ? test::forearmCapture().string() : "").dump(2);
    return file;
  }
  /// Without previews unless `flags` asks for them (they cost ~3 s a job on lavapipe); on a free port
  /// unless `port` names one.
  test::Child serve(const std::string& flags, const std::string& log, int port = 0) const {
    return test::startCastforge("serve --listen 127.0.0.1:" + std::to_string(port) + " --data " + data.string() + " --token-file " +
                                    tokens.string() + " --no-previews " + flags,
                                dir / log);
  }
  test::Child worker(const std::string& redis, const std::string& name, const std::string& flags) const {
    return test::startCastforge("worker --redis " + redis + " --data " + data.string() + " --name " + name + " --no-previews " + flags,
                                dir / (name + ".log"));
  }
};

/// The single-node result of smallJob(100) (with the capture: its images mapped, instead of a
/// synthetic one): castforge design on the same files, made once.
fs::path referenceDesign(bool capture = false) {
  static std::map<bool, fs::path> folders;
  if (!folders.count(capture)) folders[capture] = [capture] {
    const fs::path dir = test::scratchDir("server_reference_" + std::to_string(::getpid()) + (capture ? "_capture" : ""));
    json job = test::smallJob(test::forearmScan().string(), 100, capture ? test::forearmCapture().string() : "");
    job["output"] = (dir / "cast").string();
    std::ofstream(dir / "job.json") << job.dump(2);
    const auto r = test::runCommand(std::string(CASTFORGE_EXE) + " design " + (dir / "job.json").string() + " 2>&1");
    EXPECT_EQ(r.exit_code, 0) << r.output;
    return dir / "cast";
  }();
  return folders[capture];
}

json jobState(ServerClient& client, const std::string& id) {
  try {
    return client.status(id);
  } catch (const std::exception&) {
    return json::object();
  }
}

/// Only the job's input, job.json and complete result (plus OutputFolder's lock file) remain.
void expectNoLeftovers(const fs::path& job_dir) {
  for (const auto& e : fs::directory_iterator(job_dir)) {
    const std::string name = e.path().filename().string();
    EXPECT_TRUE(name == "input" || name == "job.json" || name == "result" || name == ".result.lock") << job_dir << ": " << name;
  }
  EXPECT_TRUE(fs::is_regular_file(job_dir / "result" / "metrics.json")) << job_dir;
}

std::string redisCli(const std::string& args) {
  const std::string r = test::testRedis();
  const auto colon = r.rfind(':');
  return test::runCommand("redis-cli -h " + r.substr(0, colon) + " -p " + r.substr(colon + 1) + " " + args + " 2>&1").output;
}

TEST(ServeCli, submit_wait_shows_progress_and_downloads_what_a_design_run_writes) {
  Node node("server_submit");
  test::Child serve = node.serve("--workers 1 --previews", "serve.log");
  const int port = test::servePort(serve);
  ASSERT_GT(port, 0) << serve.output();
  const std::string url = "http://127.0.0.1:" + std::to_string(port);
  const auto r = test::runCommand(std::string(CASTFORGE_EXE) + " submit --server " + url + " --token-file " + node.client.string() + " " +
                                  node.jobFile(100, "job", true).string() + " --wait -o " + (node.dir / "out").string() + " 2>&1");
  ASSERT_EQ(r.exit_code, 0) << r.output << serve.output();
  // The scan, capture.json and its 8 images and 8 camera files.
  EXPECT_NE(r.output.find("queued (18 file(s))"), std::string::npos) << r.output;
  EXPECT_TRUE(std::regex_search(r.output, std::regex(R"(\] pattern [0-9]+%)"))) << r.output;
  EXPECT_TRUE(std::regex_search(r.output, std::regex(R"(\] split [0-9]+%)"))) << r.output;
  EXPECT_NE(r.output.find("\ndone\n"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("file(s) in " + (node.dir / "out").string()), std::string::npos) << r.output;
  // The previews (the viewer's pictures of C and the stress) come with the files: PNGs of 800 x 640.
  for (const char* png : {"C.png", "stress.png"}) {
    const std::string image = test::readFile(node.dir / "out" / "previews" / png);
    ASSERT_GT(image.size(), 24u) << png << "\n" << serve.output();
    EXPECT_EQ(image.substr(1, 3), "PNG");
    EXPECT_EQ(uint8_t(image[18]) * 256 + uint8_t(image[19]), 800) << png;  // IHDR width
  }
  fs::remove_all(node.dir / "out" / "previews");
  std::string why;
  EXPECT_TRUE(test::sameResults(node.dir / "out", referenceDesign(true), why)) << why;
  EXPECT_EQ(nlohmann::json::parse(test::readFile(node.dir / "out" / "metrics.json"))["input"]["thermal"], "capture")
      << "the capture's images were mapped, not a synthetic capture";
  // Wrong token and a bad job: one line each, non-zero exit.
  const auto bad = test::runCommand("CASTFORGE_TOKEN=cf_wrong " + std::string(CASTFORGE_EXE) + " submit --server " + url + " " +
                                    node.jobFile(100, "job").string() + " 2>&1");
  EXPECT_EQ(bad.exit_code, 2) << bad.output;
  EXPECT_NE(bad.output.find("401 the token is not accepted"), std::string::npos) << bad.output;
  std::ofstream(node.dir / "bad.json") << R"({"input": {"sample": "forearm"}, "pattern": {"lambda": -1}})";
  const auto invalid = test::runCommand(std::string(CASTFORGE_EXE) + " submit --server " + url + " --token-file " + node.client.string() +
                                        " " + (node.dir / "bad.json").string() + " 2>&1");
  EXPECT_EQ(invalid.exit_code, 2) << invalid.output;
  EXPECT_NE(invalid.output.find("400 job.json: pattern.lambda"), std::string::npos) << invalid.output;
  serve.kill(SIGTERM);
  EXPECT_EQ(serve.wait(), 0) << serve.output();
}

TEST(ServeCli, restarts_with_queued_and_running_jobs_complete_them_all_and_submit_wait_rides_them_out) {
  Node node("server_restart");
  int fixed_port = 0;  // every restart on the first one's port, as systemd restarts it
  const auto start = [&](const std::string& log) {
    test::Child serve = node.serve("--workers 1 --shutdown-grace-s 0", log, fixed_port);
    const int port = test::servePort(serve);
    EXPECT_GT(port, 0) << serve.output();
    fixed_port = port;
    return std::make_pair(serve, "http://127.0.0.1:" + std::to_string(port));
  };
  auto [serve, url] = start("serve1.log");
  std::vector<std::string> ids;
  test::Child follower;
  {
    ServerClient client(url, node.token);
    for (int i = 0; i < 3; ++i) ids.push_back(client.submit(collectJobFiles(node.jobFile(100 + 10 * i, "job" + std::to_string(i)), {})));
    // castforge submit --attach follows the last job through both restarts below.
    follower = test::startCastforge("submit --attach " + ids[2] + " --wait --json --retry-s 120 --server " + url + " --token-file " +
                                        node.client.string(),
                                    node.dir / "follower.log");
    // kill -9 while the first runs: the database and the half-written result are all that is left.
    ASSERT_TRUE(test::waitFor([&] { return !jobState(client, ids[0]).value("stage", "").empty(); }, 60));
  }
  serve.kill(SIGKILL);
  EXPECT_EQ(serve.wait(), 128 + SIGKILL);
  // Restart: the running job is queued again; SIGTERM while one runs puts it back (grace 0).
  std::tie(serve, url) = start("serve2.log");
  {
    ServerClient client(url, node.token);
    ASSERT_TRUE(test::waitFor(
        [&] {
          for (const auto& id : ids)
            if (!jobState(client, id).value("stage", "").empty()) return true;
          return false;
        },
        60));
  }
  serve.kill(SIGTERM);
  EXPECT_EQ(serve.wait(), 0) << serve.output();
  EXPECT_NE(serve.output().find("back in the queue"), std::string::npos) << serve.output();
  // The last start finishes them all.
  std::tie(serve, url) = start("serve3.log");
  ServerClient client(url, node.token);
  for (const auto& id : ids) {
    json s;
    ASSERT_TRUE(test::waitFor(
        [&] {
          s = jobState(client, id);
          return s.value("state", "") == "done" || s.value("state", "") == "failed";
        },
        120))
        << id;
    EXPECT_EQ(s["state"], "done") << s.dump();
    expectNoLeftovers(node.data / "jobs" / id);
  }
  EXPECT_GE(jobState(client, ids[0])["attempts"].get<int>(), 2) << "the job running at the kill ran again";
  EXPECT_EQ(follower.wait(), 0) << follower.output();
  EXPECT_NE(follower.output().find("\"state\": \"done\""), std::string::npos) << follower.output();
  // Bad URLs and ids are the user's mistakes: exit 2 naming them, before any connection.
  for (const std::string& bad : {std::string("--server notaurl ") + node.jobFile(100, "bad").string(), std::string("--attach 123 --server ") + url})
  {
    const auto r = test::runCommand(std::string(CASTFORGE_EXE) + " submit " + bad + " --token-file " + node.client.string() + " 2>&1");
    EXPECT_EQ(r.exit_code, 2) << r.output;
    EXPECT_TRUE(r.output.find("notaurl") != std::string::npos || r.output.find("--attach = 123") != std::string::npos) << r.output;
  }
  std::string why;
  EXPECT_TRUE(test::sameResults(node.data / "jobs" / ids[0] / "result", referenceDesign(), why)) << why;
  serve.kill(SIGTERM);
  EXPECT_EQ(serve.wait(), 0);
}

TEST(ServeCli, a_job_that_stops_serve_at_every_start_is_dead_lettered_and_the_others_finish) {
  Node node("server_crash_loop");
  std::string url;
  test::Child serve;
  const auto start = [&](const std::string& log) {
    serve = node.serve("--workers 1 --max-deliveries 2", log);
    const int port = test::servePort(serve);
    EXPECT_GT(port, 0) << serve.output();
    url = "http://127.0.0.1:" + std::to_string(port);
  };
  start("serve1.log");
  std::string poison, other;
  {
    ServerClient client(url, node.token);
    poison = client.submit(collectJobFiles(node.jobFile(100, "poison"), {}));
    other = client.submit(collectJobFiles(node.jobFile(120, "other"), {}));
  }
  // The first job "crashes" serve as soon as it starts, twice (as a job that makes serve run out of
  // memory would, under systemd's Restart=on-failure).
  for (int run = 1; run <= 2; ++run) {
    ASSERT_TRUE(test::waitFor([&] { return serve.output().find("job " + poison + " started") != std::string::npos; }, 60)) << serve.output();
    serve.kill(SIGKILL);
    serve.wait();
    start("serve" + std::to_string(run + 1) + ".log");
  }
  // The third start does not run it again; the other job is done.
  ServerClient client(url, node.token);
  json s;
  ASSERT_TRUE(test::waitFor([&] { return (s = jobState(client, other)).value("state", "") == "done"; }, 120)) << s.dump();
  const json p = jobState(client, poison);
  EXPECT_EQ(p["state"], "failed") << p.dump();
  EXPECT_EQ(p["attempts"], 2) << p.dump();
  EXPECT_EQ(p.value("error", "").rfind("dead-lettered: started 2 times", 0), 0u) << p.dump();
  EXPECT_EQ(serve.output().find("job " + poison + " started"), std::string::npos) << serve.output();
  serve.kill(SIGTERM);
  EXPECT_EQ(serve.wait(), 0);
}

TEST(ServeCli, a_result_folder_another_process_holds_for_10_s_is_retried_until_the_job_is_done) {
  // Another process (a dead node's NFS lease, as seen from here) holds the job's result folder lock.
  Node node("server_held_lock");
  test::Child serve = node.serve("--workers 1 --retry-backoff-s 2 --max-deliveries 4", "serve.log");
  const int port = test::servePort(serve);
  ASSERT_GT(port, 0) << serve.output();
  ServerClient client("http://127.0.0.1:" + std::to_string(port), node.token);
  const std::string first = client.submit(collectJobFiles(node.jobFile(100, "first"), {}));  // keeps the worker busy
  const std::string held = client.submit(collectJobFiles(node.jobFile(120, "held"), {}));
  const fs::path lock = node.data / "jobs" / held / ".result.lock";
  const int fd = ::open(lock.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  ASSERT_GE(fd, 0);
  ASSERT_EQ(::flock(fd, LOCK_EX | LOCK_NB), 0) << "the job started before the test could take its lock";
  ASSERT_TRUE(test::waitFor([&] { return serve.output().find("job " + held + " failed on") != std::string::npos; }, 60)) << serve.output();
  std::this_thread::sleep_for(std::chrono::seconds(10));
  ::close(fd);  // releases the lock
  json s;
  ASSERT_TRUE(test::waitFor(
      [&] {
        s = jobState(client, held);
        return s.value("state", "") == "done" || s.value("state", "") == "failed";
      },
      60))
      << s.dump();
  EXPECT_EQ(s["state"], "done") << s.dump() << serve.output();
  EXPECT_GE(s["attempts"].get<int>(), 2) << s.dump();
  EXPECT_NE(serve.output().find("for a passing reason, runs again in 2 s (attempt 1 of 4): "), std::string::npos) << serve.output();
  EXPECT_EQ(jobState(client, first)["state"], "done");
  serve.kill(SIGTERM);
  EXPECT_EQ(serve.wait(), 0);
}

TEST(ServeCli, a_full_disk_during_the_result_is_retried_and_never_leaves_a_half_written_result) {
  // The data folder on a 4 MB tmpfs: the upload (~0.5 MB) fits, the result (~16 MB) does not.
  if (::geteuid() != 0) GTEST_SKIP() << "needs root to mount a small tmpfs for the data folder";
  Node node("server_full_disk");
  fs::create_directories(node.data);
  if (test::runCommand("mount -t tmpfs -o size=4m tmpfs " + node.data.string() + " 2>&1").exit_code != 0)
    GTEST_SKIP() << "this machine does not allow mounting a tmpfs (a container without CAP_SYS_ADMIN)";
  struct Unmount {
    fs::path where;
    ~Unmount() { test::runCommand("umount -l " + where.string() + " 2>&1"); }
  } unmount{node.data};
  test::Child serve = node.serve("--workers 1 --min-free-disk-gb 0 --retry-backoff-s 1 --max-deliveries 3", "serve.log");
  const int port = test::servePort(serve);
  ASSERT_GT(port, 0) << serve.output();
  ServerClient client("http://127.0.0.1:" + std::to_string(port), node.token);
  const std::string id = client.submit(collectJobFiles(node.jobFile(100, "job"), {}));
  ASSERT_TRUE(test::waitFor([&] { return serve.output().find("job " + id + " failed on") != std::string::npos; }, 90)) << serve.output();
  EXPECT_NE(serve.output().find("for a passing reason, runs again in 1 s (attempt 1 of 3): the data folder's disk is full while writing the result"),
            std::string::npos)
      << serve.output();
  // Nothing half-written: no result, no staging folder.
  for (const auto& e : fs::directory_iterator(node.data / "jobs" / id)) {
    const std::string name = e.path().filename().string();
    EXPECT_TRUE(name == "input" || name == "job.json" || name == ".result.lock") << name;
  }
  // Space comes back (an operator cleaned up): the retry finishes the job.
  ASSERT_EQ(test::runCommand("mount -o remount,size=256m " + node.data.string() + " 2>&1").exit_code, 0);
  json s;
  ASSERT_TRUE(test::waitFor(
      [&] {
        s = jobState(client, id);
        return s.value("state", "") == "done" || s.value("state", "") == "failed";
      },
      90))
      << s.dump();
  EXPECT_EQ(s["state"], "done") << s.dump() << serve.output();
  EXPECT_GE(s["attempts"].get<int>(), 2);
  EXPECT_TRUE(fs::exists(node.data / "jobs" / id / "result" / "metrics.json"));
  serve.kill(SIGTERM);
  EXPECT_EQ(serve.wait(), 0);
}

TEST(RedisWorkers, kill_9_of_a_worker_mid_job_another_finishes_it_byte_identical) {
  if (test::testRedis().empty()) GTEST_SKIP() << "CASTFORGE_TEST_REDIS is unset (castforge.sh test starts a redis-server and sets it)";
  Node node("server_redis_kill");
  const std::string stream = "castforge-test-" + std::to_string(::getpid()) + "-kill";
  const std::string redis = "redis://" + test::testRedis() + "/" + stream;
  test::Child serve = node.serve("--queue " + redis + " --workers 0", "serve.log");
  const int port = test::servePort(serve);
  ASSERT_GT(port, 0) << serve.output();
  std::map<std::string, test::Child> workers;
  for (const char* name : {"wa", "wb"}) workers[name] = node.worker(redis, name, "--claim-idle-s 2");
  ServerClient client("http://127.0.0.1:" + std::to_string(port), node.token);
  const std::string id = client.submit(collectJobFiles(node.jobFile(100, "job"), {}));
  std::string first;
  ASSERT_TRUE(test::waitFor(
      [&] {
        const json s = jobState(client, id);
        if (s.value("stage", "").empty()) return false;
        first = s.value("worker", "");
        return true;
      },
      60));
  const std::string victim = first.substr(0, first.find('/')), survivor = victim == "wa" ? "wb" : "wa";
  workers[victim].kill(SIGKILL);
  EXPECT_EQ(workers[victim].wait(), 128 + SIGKILL);
  json s;
  ASSERT_TRUE(test::waitFor(
      [&] {
        s = jobState(client, id);
        return s.value("state", "") == "done" || s.value("state", "") == "failed";
      },
      120))
      << s.dump();
  EXPECT_EQ(s["state"], "done") << s.dump();
  EXPECT_EQ(s["attempts"], 2);
  const std::string log = workers[survivor].output();
  EXPECT_NE(log.find("job " + id + " started on " + survivor + "/0 (attempt 2)"), std::string::npos) << log;
  std::string why;
  EXPECT_TRUE(test::sameResults(node.data / "jobs" / id / "result", referenceDesign(), why)) << why;
  expectNoLeftovers(node.data / "jobs" / id);
  EXPECT_NE(redisCli("XPENDING " + stream + " castforge-workers").rfind("0\n", 0), std::string::npos) << "nothing left pending";
  EXPECT_EQ(redisCli("SCARD " + stream + ":state:done"), "1\n");
  workers[survivor].kill(SIGTERM);
  EXPECT_EQ(workers[survivor].wait(), 0) << workers[survivor].output();
  serve.kill(SIGTERM);
  EXPECT_EQ(serve.wait(), 0);
}

TEST(RedisWorkers, a_job_whose_workers_keep_dying_goes_to_the_dead_letter_stream) {
  if (test::testRedis().empty()) GTEST_SKIP() << "CASTFORGE_TEST_REDIS is unset (castforge.sh test starts a redis-server and sets it)";
  Node node("server_redis_dead");
  const std::string stream = "castforge-test-" + std::to_string(::getpid()) + "-dead";
  const std::string redis = "redis://" + test::testRedis() + "/" + stream;
  test::Child serve = node.serve("--queue " + redis + " --workers 0", "serve.log");
  const int port = test::servePort(serve);
  ASSERT_GT(port, 0) << serve.output();
  ServerClient client("http://127.0.0.1:" + std::to_string(port), node.token);
  const std::string id = client.submit(collectJobFiles(node.jobFile(100, "job"), {}));
  test::Child first = node.worker(redis, "wa", "--claim-idle-s 1 --max-deliveries 1");
  ASSERT_TRUE(test::waitFor([&] { return !jobState(client, id).value("stage", "").empty(); }, 60));
  first.kill(SIGKILL);
  first.wait();
  test::Child second = node.worker(redis, "wb", "--claim-idle-s 1 --max-deliveries 1");
  json s;
  ASSERT_TRUE(test::waitFor([&] { return (s = jobState(client, id)).value("state", "") == "failed"; }, 30)) << s.dump();
  EXPECT_NE(s.value("error", "").find("delivered 2 times: its workers stopped while running it (last: wa/0 in stage"), std::string::npos)
      << s.dump();
  EXPECT_EQ(redisCli("XLEN " + stream + ":dead"), "1\n");
  EXPECT_NE(redisCli("XRANGE " + stream + ":dead - +").find(id), std::string::npos);
  second.kill(SIGTERM);
  EXPECT_EQ(second.wait(), 0);
  serve.kill(SIGTERM);
  EXPECT_EQ(serve.wait(), 0);
}

TEST(RedisWorkers, with_a_password_and_after_redis_lost_its_data_the_next_job_runs_and_readiness_tells) {
  // A Redis of this test's own, with a password (the shared test Redis has none).
  if (test::testRedis().empty()) GTEST_SKIP() << "CASTFORGE_TEST_REDIS is unset (castforge.sh test starts a redis-server and sets it)";
  Node node("server_redis_auth");
  const int redis_port = [] {
    const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    ::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a);
    socklen_t n = sizeof a;
    ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &n);
    ::close(fd);
    return int(ntohs(a.sin_port));
  }();
  const std::string password = newToken();
  std::ofstream(node.dir / "redis-password") << password << "\n";
  const std::string start = "redis-server --bind 127.0.0.1 --port " + std::to_string(redis_port) + " --requirepass " + password +
                            " --save '' --appendonly no --dir " + node.dir.string() + " --daemonize yes --pidfile " +
                            (node.dir / "redis.pid").string() + " --logfile " + (node.dir / "redis.log").string();
  ASSERT_EQ(test::runCommand(start + " 2>&1").exit_code, 0);
  const std::string cli = "redis-cli -h 127.0.0.1 -p " + std::to_string(redis_port) + " --no-auth-warning -a " + password + " ";
  ASSERT_TRUE(test::waitFor([&] { return test::runCommand(cli + "PING 2>&1").output == "PONG\n"; }, 10));
  struct Stop {
    std::string cli;
    ~Stop() { test::runCommand(cli + "SHUTDOWN NOSAVE >/dev/null 2>&1"); }
  } stop_redis{cli};
  const std::string redis = "redis://127.0.0.1:" + std::to_string(redis_port) + "/castforge-auth";
  const std::string auth = " --redis-password-file " + (node.dir / "redis-password").string();
  // Without the password: refused at once, naming AUTH.
  {
    test::Child anonymous = node.worker(redis, "anonymous", "");
    EXPECT_EQ(anonymous.wait(), 1) << anonymous.output();
    EXPECT_NE(anonymous.output().find("NOAUTH"), std::string::npos) << anonymous.output();
  }
  test::Child serve = node.serve("--queue " + redis + " --workers 0" + auth, "serve.log");
  const int port = test::servePort(serve);
  ASSERT_GT(port, 0) << serve.output();
  test::Child worker = node.worker(redis, "wa", "--claim-idle-s 2" + auth);
  ServerClient client("http://127.0.0.1:" + std::to_string(port), node.token);
  const auto ready = [&] {
    httplib::Client http("127.0.0.1", port);
    const auto r = http.Get("/v1/ready");
    return r ? std::to_string(r->status) + " " + r->body : std::string("no answer");
  };
  const auto waitDone = [&](const std::string& id) {
    json s;
    EXPECT_TRUE(test::waitFor([&] { return (s = jobState(client, id)).value("state", "") == "done"; }, 60)) << s.dump() << worker.output();
  };
  waitDone(client.submit(collectJobFiles(node.jobFile(100, "first"), {})));
  // Redis loses everything (a restart without persistence) while no worker runs: readiness says so.
  worker.kill(SIGTERM);
  EXPECT_EQ(worker.wait(), 0);
  EXPECT_EQ(test::runCommand(cli + "FLUSHALL 2>&1").output, "OK\n");
  const std::string lost = ready();
  EXPECT_EQ(lost.rfind("503 ", 0), 0u) << lost;
  EXPECT_NE(lost.find("is missing: Redis lost its data"), std::string::npos) << lost;
  EXPECT_EQ(lost.find(std::to_string(redis_port)), std::string::npos) << "readiness shows no internal address: " << lost;
  // A worker that starts makes the group again; one that runs when it is lost (NOGROUP) does too.
  worker = node.worker(redis, "wb", "--claim-idle-s 2" + auth);
  EXPECT_TRUE(test::waitFor([&] { return ready().rfind("200 ", 0) == 0; }, 20)) << ready();
  EXPECT_EQ(test::runCommand(cli + "FLUSHALL 2>&1").output, "OK\n");
  const std::string third = client.submit(collectJobFiles(node.jobFile(120, "third"), {}));
  waitDone(third);
  EXPECT_NE(worker.output().find("job " + third + " done"), std::string::npos) << worker.output();
  worker.kill(SIGTERM);
  EXPECT_EQ(worker.wait(), 0);
  serve.kill(SIGTERM);
  EXPECT_EQ(serve.wait(), 0);
}

TEST(RedisWorkers, fifty_concurrent_submissions_on_two_workers_are_all_done_once) {
  if (test::testRedis().empty()) GTEST_SKIP() << "CASTFORGE_TEST_REDIS is unset (castforge.sh test starts a redis-server and sets it)";
  Node node("server_redis_fifty");
  const std::string stream = "castforge-test-" + std::to_string(::getpid()) + "-fifty";
  const std::string redis = "redis://" + test::testRedis() + "/" + stream;
  test::Child serve = node.serve("--queue " + redis + " --workers 0", "serve.log");
  const int port = test::servePort(serve);
  ASSERT_GT(port, 0) << serve.output();
  const std::string url = "http://127.0.0.1:" + std::to_string(port);
  test::Child wa = node.worker(redis, "wa", ""), wb = node.worker(redis, "wb", "");
  constexpr int kJobs = 50;
  std::vector<Submission> submissions;
  for (int i = 0; i < kJobs; ++i) submissions.push_back(collectJobFiles(node.jobFile(90 + 5 * (i % 5), "job" + std::to_string(i)), {}));
  std::vector<std::string> ids(kJobs);
  const auto start = std::chrono::steady_clock::now();
  {
    std::vector<std::thread> clients;
    for (int i = 0; i < kJobs; ++i)
      clients.emplace_back([&, i] {
        ServerClient client(url, node.token);
        ids[i] = client.submit(submissions[i]);
      });
    for (auto& t : clients) t.join();
  }
  EXPECT_EQ(std::set<std::string>(ids.begin(), ids.end()).size(), std::size_t(kJobs));
  ServerClient client(url, node.token);
  ASSERT_TRUE(test::waitFor([&] { return redisCli("SCARD " + stream + ":state:done") == std::to_string(kJobs) + "\n"; }, 900, 1))
      << redisCli("SCARD " + stream + ":state:done");
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::map<std::string, int> done_lines;
  const std::string logs = wa.output() + wb.output();
  static const std::regex done_line("job ([0-9a-f]{32}) done on (w[ab])/0");
  for (auto it = std::sregex_iterator(logs.begin(), logs.end(), done_line); it != std::sregex_iterator(); ++it) ++done_lines[(*it)[1]];
  for (const std::string& id : ids) {
    const json s = jobState(client, id);
    EXPECT_EQ(s["state"], "done") << s.dump();
    EXPECT_EQ(s["attempts"], 1) << id;
    EXPECT_EQ(done_lines[id], 1) << id << " ran " << done_lines[id] << " times";
    EXPECT_TRUE(fs::is_regular_file(node.data / "jobs" / id / "result" / "metrics.json")) << id;
  }
  EXPECT_NE(wa.output().find(" done on wa/0"), std::string::npos) << "both workers took jobs";
  EXPECT_NE(wb.output().find(" done on wb/0"), std::string::npos);
  EXPECT_NE(redisCli("XPENDING " + stream + " castforge-workers").rfind("0\n", 0), std::string::npos);
  std::printf("50 jobs on 2 workers (one machine, 2 cores): %.1f s, %.1f jobs/min\n", seconds, 60 * kJobs / seconds);
  for (test::Child* w : {&wa, &wb}) {
    w->kill(SIGTERM);
    EXPECT_EQ(w->wait(), 0);
  }
  serve.kill(SIGTERM);
  EXPECT_EQ(serve.wait(), 0);
}

}  // namespace
}  // namespace castforge::server
