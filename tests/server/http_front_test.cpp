// The design server's HTTP front under attack (issue 30), on the real `castforge serve` binary over
// raw loopback sockets: a 100 MB request line, 100k headers, a chunked and a gzip body over the limit,
// an unauthenticated POST whose body is a second request, a slow loris, a forged log line; and
// tenants: one clinic's job is unknown to another's token, the metrics token only reads /metrics.
#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <chrono>
#include <fstream>
#include <regex>
#include <thread>

#include "core/error.h"
#include "server/http_front.h"
#include "server/multipart.h"
#include "server/server_support.h"
#include "server/tokens.h"
#include "support/test_support.h"

namespace castforge::server {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

// One raw TCP connection to 127.0.0.1:port.
struct Socket {
  int fd = -1;
  explicit Socket(int port) {
    fd = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_port = htons(uint16_t(port));
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) ::close(fd), fd = -1;
  }
  ~Socket() {
    if (fd >= 0) ::close(fd);
  }
  // Sends all of `data`; false once the server closed or reset the connection.
  bool send(const std::string& data) const {
    std::size_t sent = 0;
    while (sent < data.size()) {
      const ssize_t n = ::send(fd, data.data() + sent, data.size() - sent, MSG_NOSIGNAL);
      if (n <= 0) return false;
      sent += std::size_t(n);
    }
    return true;
  }
  // Everything the server sends until it closes the connection or `timeout_s` pass.
  std::string readAll(double timeout_s, bool* closed = nullptr) const {
    std::string out;
    const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
    if (closed) *closed = false;
    for (;;) {
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(until - std::chrono::steady_clock::now()).count();
      if (left <= 0) return out;
      pollfd p{fd, POLLIN, 0};
      if (::poll(&p, 1, int(left)) <= 0) return out;
      char buf[65536];
      const ssize_t n = ::recv(fd, buf, sizeof buf, 0);
      if (n <= 0) {
        if (closed) *closed = true;
        return out;
      }
      out.append(buf, std::size_t(n));
    }
  }
};

int statusOf(const std::string& response) {
  std::smatch m;
  static const std::regex status_line("^HTTP/1\\.[01] ([0-9]{3})");
  return std::regex_search(response, m, status_line) ? std::stoi(m[1]) : 0;
}
std::size_t count(const std::string& text, const std::string& what) {
  std::size_t n = 0;
  for (std::size_t at = text.find(what); at != std::string::npos; at = text.find(what, at + 1)) ++n;
  return n;
}

double rssMb(pid_t pid) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/status");
  std::string line;
  while (std::getline(in, line))
    if (line.rfind("VmRSS:", 0) == 0) return std::stod(line.substr(6)) / 1024.0;
  return 0;
}

struct Serve {
  fs::path dir, data;
  std::string token, other, admin, scraper;
  test::Child child;
  int port = 0;
  explicit Serve(const std::string& name, const std::string& flags) : dir(test::scratchDir(name)), data(dir / "data") {
    token = newToken(), other = newToken(), admin = newToken(), scraper = newToken();
    appendTokenEntry(dir / "tokens", tokenEntry(token, "clinic-a"));
    appendTokenEntry(dir / "tokens", tokenEntry(other, "clinic-b"));
    appendTokenEntry(dir / "tokens", tokenEntry(admin, "ops", TokenRole::Admin));
    appendTokenEntry(dir / "tokens", tokenEntry(scraper, "prometheus", TokenRole::Metrics));
    child = test::startCastforge("serve --listen 127.0.0.1:0 --data " + data.string() + " --token-file " + (dir / "tokens").string() +
                                     " --workers 1 --no-previews " + flags,
                                 dir / "serve.log");
    port = test::servePort(child);
  }
  ~Serve() {
    child.kill(SIGTERM);
    child.wait();
  }
  // One request on a fresh connection, asking the server to close it after the answer; the whole answer.
  std::string request(std::string raw, double timeout_s = 10) const {
    const std::size_t line_end = raw.find("\r\n");
    if (line_end != std::string::npos && raw.find("Connection:") == std::string::npos) raw.insert(line_end + 2, "Connection: close\r\n");
    Socket s(port);
    s.send(raw);
    return s.readAll(timeout_s);
  }
  std::size_t jobFolders() const {
    std::size_t n = 0;
    std::error_code ec;
    for (const auto& e : fs::directory_iterator(data / "jobs", ec)) n += e.is_directory();
    return n;
  }
  std::size_t spoolFiles() const {
    std::size_t n = 0;
    std::error_code ec;
    for (const auto& e : fs::directory_iterator(data / "spool", ec)) n += e.is_regular_file(), (void)e;
    return n;
  }
};

TEST(HttpFront, a_huge_request_line_and_100k_headers_are_refused_with_the_memory_flat) {
  Serve serve("http_front_huge", "");
  ASSERT_GT(serve.port, 0) << serve.child.output();
  // Warm up (threads, allocator) before the baseline.
  EXPECT_EQ(statusOf(serve.request("GET /v1/health HTTP/1.1\r\nHost: x\r\n\r\n")), 200);
  const double before = rssMb(serve.child.pid);
  {
    // 100 MB of request line, no token: answered 431 and closed long before it ends.
    Socket s(serve.port);
    ASSERT_GE(s.fd, 0);
    std::string line = "GET /" + std::string(1 << 20, 'a');
    std::size_t sent = 0;
    bool open = s.send(line);
    const std::string piece(1 << 20, 'a');
    for (int i = 1; open && i < 100; ++i) open = s.send(piece), sent += piece.size();
    bool closed = false;
    const std::string answer = s.readAll(10, &closed);
    EXPECT_TRUE(closed || !open) << "the connection stays open after a 100 MB request line";
    if (!answer.empty()) EXPECT_EQ(statusOf(answer), 431) << answer.substr(0, 200);
  }
  {
    // 100k headers.
    Socket s(serve.port);
    std::string head = "GET /v1/health HTTP/1.1\r\nHost: x\r\n";
    for (int i = 0; i < 100000; ++i) head += "X-" + std::to_string(i) + ": v\r\n";
    const bool all = s.send(head + "\r\n");
    bool closed = false;
    const std::string answer = s.readAll(10, &closed);
    EXPECT_TRUE(closed || !all);
    if (!answer.empty()) EXPECT_EQ(statusOf(answer), 431) << answer.substr(0, 200);
  }
  const double after = rssMb(serve.child.pid);
  std::printf("serve's RSS: %.1f MB before, %.1f MB after a 100 MB request line and 100k headers\n", before, after);
  EXPECT_LT(after - before, 50.0);
  // Still serving.
  EXPECT_EQ(statusOf(serve.request("GET /v1/health HTTP/1.1\r\nHost: x\r\n\r\n")), 200);
}

TEST(HttpFront, chunked_and_compressed_bodies_over_the_limit_write_nothing) {
  Serve serve("http_front_bodies", "--max-upload-mb 1");
  ASSERT_GT(serve.port, 0) << serve.child.output();
  const std::string auth = "Authorization: Bearer " + serve.token + "\r\n";
  const std::string type = "Content-Type: multipart/form-data; boundary=XyZ\r\n";
  {
    // 3 MB in 64 KiB chunks against a 1 MB limit: 413 once the limit is crossed.
    Socket s(serve.port);
    bool open = s.send("POST /v1/jobs HTTP/1.1\r\nHost: x\r\n" + auth + type + "Transfer-Encoding: chunked\r\n\r\n");
    char size[16];
    std::snprintf(size, sizeof size, "%x\r\n", 65536);
    const std::string chunk = std::string(size) + std::string(65536, 'x') + "\r\n";
    for (int i = 0; open && i < 48; ++i) open = s.send(chunk);
    if (open) s.send("0\r\n\r\n");
    const std::string answer = s.readAll(10);
    EXPECT_EQ(statusOf(answer), 413) << answer.substr(0, 300);
  }
  {
    // A declared Content-Length over the limit: 413 before any byte of the body.
    const std::string answer =
        serve.request("POST /v1/jobs HTTP/1.1\r\nHost: x\r\n" + auth + type + "Content-Length: 5000000\r\n\r\n");
    EXPECT_EQ(statusOf(answer), 413) << answer.substr(0, 300);
  }
  {
    // gzip: refused whatever its size (the server takes no encoded bodies), so it is never unpacked.
    const std::string answer = serve.request("POST /v1/jobs HTTP/1.1\r\nHost: x\r\n" + auth + type +
                                             "Content-Encoding: gzip\r\nContent-Length: 20\r\n\r\n" + std::string(20, '\x1f'));
    EXPECT_EQ(statusOf(answer), 415) << answer.substr(0, 300);
    EXPECT_NE(answer.find("Content-Encoding gzip is not accepted"), std::string::npos) << answer;
    const std::string te = serve.request("POST /v1/jobs HTTP/1.1\r\nHost: x\r\n" + auth + type + "Transfer-Encoding: gzip, chunked\r\n\r\n0\r\n\r\n");
    EXPECT_EQ(statusOf(te), 501) << te.substr(0, 300);
  }
  EXPECT_EQ(serve.jobFolders(), 0u) << "a refused body leaves no job folder";
  EXPECT_TRUE(test::waitFor([&] { return serve.spoolFiles() == 0; }, 5)) << "a refused body leaves no spool file";
}

TEST(HttpFront, a_smuggled_request_gets_no_answer_and_a_slow_loris_is_cut_off) {
  Serve serve("http_front_smuggle", "--header-timeout-s 2");
  ASSERT_GT(serve.port, 0) << serve.child.output();
  const std::string second = "GET /v1/health HTTP/1.1\r\nHost: x\r\n\r\n";
  {
    // Unauthenticated: 401, and the body (a complete second request) is never read as one.
    const std::string answer = serve.request("POST /v1/jobs HTTP/1.1\r\nHost: x\r\nContent-Length: " + std::to_string(second.size()) +
                                             "\r\n\r\n" + second);
    EXPECT_EQ(count(answer, "HTTP/1.1 "), 1u) << answer;
    EXPECT_EQ(statusOf(answer), 401);
    EXPECT_NE(answer.find("Connection: close"), std::string::npos) << answer;
  }
  {
    // Content-Length and chunked together (the classic desynchronisation): 400, one answer.
    const std::string answer = serve.request("POST /v1/jobs HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer " + serve.token +
                                             "\r\nContent-Length: 4\r\nTransfer-Encoding: chunked\r\n\r\n0\r\n\r\n" + second);
    EXPECT_EQ(count(answer, "HTTP/1.1 "), 1u) << answer;
    EXPECT_EQ(statusOf(answer), 400) << answer;
  }
  {
    // A GET with a body and a kept-alive connection: refused and closed, the "body" never answered.
    const std::string answer = serve.request("GET /v1/health HTTP/1.1\r\nHost: x\r\nContent-Length: " + std::to_string(second.size()) +
                                             "\r\n\r\n" + second);
    EXPECT_EQ(count(answer, "HTTP/1.1 "), 1u) << answer;
  }
  {
    // A slow loris: a header byte every 0.5 s; cut off at the 2 s deadline for the whole head.
    Socket s(serve.port);
    const auto start = std::chrono::steady_clock::now();
    bool open = s.send("GET /v1/health HTTP/1.1\r\nHost: x\r\n");
    for (int i = 0; open && i < 20; ++i) {
      std::this_thread::sleep_for(std::chrono::milliseconds(500));
      pollfd p{s.fd, POLLIN, 0};
      if (::poll(&p, 1, 0) > 0) break;  // the server answered or closed
      open = s.send("X");
    }
    bool closed = false;
    const std::string answer = s.readAll(5, &closed);
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    EXPECT_TRUE(closed) << "the slow connection is still open after " << seconds << " s";
    EXPECT_LT(seconds, 6.0);
    if (!answer.empty()) EXPECT_EQ(statusOf(answer), 408) << answer;
  }
  // An encoded newline in the path cannot forge a log line; the token's name is logged.
  EXPECT_EQ(statusOf(serve.request("GET /v1/jobs/x%0A2026-12-25T00:00:00Z%20castforge%20serve:%20forged HTTP/1.1\r\nHost: x\r\n"
                                   "Authorization: Bearer " +
                                   serve.token + "\r\n\r\n")),
            404);
  ASSERT_TRUE(test::waitFor([&] { return serve.child.output().find("%0A2026") != std::string::npos; }, 5)) << serve.child.output();
  const std::string log = serve.child.output();
  EXPECT_EQ(log.find("\n2026-12-25T00:00:00Z castforge serve: forged"), std::string::npos) << log;
  EXPECT_NE(log.find(" clinic-a GET /v1/jobs/"), std::string::npos) << log;
  EXPECT_NE(log.find(" - POST /v1/jobs 401 request "), std::string::npos) << log;
}

TEST(HttpFront, a_clinics_jobs_are_unknown_to_another_clinics_token_and_a_retried_post_is_one_job) {
  Serve serve("http_front_tenants", "");
  ASSERT_GT(serve.port, 0) << serve.child.output();
  // A's job (a real one: validated, queued and run).
  const std::string job = test::smallJob("arm.ply").dump();
  const std::string scan = test::readFile(test::forearmScan());
  const auto post = [&](const std::string& token, const std::string& key = {}, const std::string& boundary = "XyZ",
                        const std::string& extra = {}) {
    const std::string body = "--" + boundary + "\r\nContent-Disposition: form-data; name=\"job\"; filename=\"job.json\"\r\n\r\n" + job +
                             extra + "\r\n--" + boundary + "\r\nContent-Disposition: form-data; name=\"file\"; filename=\"arm.ply\"\r\n"
                             "Content-Type: application/octet-stream\r\n\r\n" + scan + "\r\n--" + boundary + "--\r\n";
    return serve.request("POST /v1/jobs HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer " + token +
                         (key.empty() ? "" : "\r\nIdempotency-Key: " + key) + "\r\nContent-Type: multipart/form-data; boundary=" + boundary +
                         "\r\nContent-Length: " + std::to_string(body.size()) + "\r\n\r\n" + body);
  };
  const auto idOf = [](const std::string& answer) {
    const json j = json::parse(answer.substr(answer.find("\r\n\r\n") + 4), nullptr, false);
    return j.is_object() ? j.value("id", "") : "";
  };
  const std::string answer = post(serve.token, "retry-7");
  ASSERT_EQ(statusOf(answer), 202) << answer;
  const std::string id = idOf(answer);
  // A retried POST (a new boundary, as every client draws one) with the same key: the same job.
  const std::string again = post(serve.token, "retry-7", "Another-Boundary-42");
  EXPECT_EQ(statusOf(again), 202) << again;
  EXPECT_EQ(idOf(again), id);
  EXPECT_NE(again.find("Idempotent-Replayed: true"), std::string::npos) << again;
  // The same key with other content: 422; the same key from another clinic: its own job.
  const std::string other_body = post(serve.token, "retry-7", "XyZ", " ");
  EXPECT_EQ(statusOf(other_body), 422) << other_body;
  EXPECT_NE(other_body.find(id), std::string::npos) << other_body;
  const std::string b_answer = post(serve.other, "retry-7");
  EXPECT_EQ(statusOf(b_answer), 202) << b_answer;
  const std::string b_id = idOf(b_answer);
  EXPECT_NE(b_id, id);
  EXPECT_EQ(statusOf(post(serve.token, "bad key")), 400);
  EXPECT_EQ(serve.jobFolders(), 2u) << "one job per key and tenant, nothing left of the repeats";
  EXPECT_EQ(test::readFile(serve.data / "jobs" / id / "input" / "arm.ply"), scan) << "the upload streamed to its place byte for byte";
  const auto get = [&](const std::string& method, const std::string& path, const std::string& token) {
    return statusOf(serve.request(method + " " + path + " HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer " + token + "\r\n\r\n"));
  };
  EXPECT_EQ(get("GET", "/v1/jobs/" + id, serve.token), 200);
  EXPECT_EQ(get("GET", "/v1/jobs/" + id, serve.other), 404) << "token B reads token A's job";
  EXPECT_EQ(get("GET", "/v1/jobs/" + id + "/files/metrics.json", serve.other), 404);
  EXPECT_EQ(get("DELETE", "/v1/jobs/" + id, serve.other), 404) << "token B cancels token A's job";
  EXPECT_EQ(get("GET", "/v1/jobs/" + id, serve.admin), 200) << "an admin token sees every job";
  EXPECT_EQ(get("GET", "/metrics", serve.scraper), 200);
  EXPECT_EQ(get("GET", "/metrics", serve.token), 403);
  EXPECT_EQ(get("GET", "/v1/jobs/" + id, serve.scraper), 403);
  EXPECT_EQ(statusOf(post(serve.scraper)), 403) << "the metrics token cannot POST";
  // Health and readiness: no token, no internal addresses.
  const std::string health = serve.request("GET /v1/health HTTP/1.1\r\nHost: x\r\n\r\n");
  EXPECT_EQ(statusOf(health), 200);
  EXPECT_EQ(health.find("queue"), std::string::npos) << health;
  const std::string ready = serve.request("GET /v1/ready HTTP/1.1\r\nHost: x\r\n\r\n");
  EXPECT_EQ(statusOf(ready), 200) << ready;
  EXPECT_NE(ready.find("\"data\": \"ok\""), std::string::npos) << ready;
  // Each cancels its own job.
  EXPECT_EQ(get("DELETE", "/v1/jobs/" + id, serve.token), 202);
  EXPECT_EQ(get("DELETE", "/v1/jobs/" + b_id, serve.other), 202);
}

TEST(HttpFront, ended_jobs_go_after_their_retention_and_a_nearly_full_disk_refuses_new_ones) {
  // Retention of 0.00003 days (2.6 s): a cancelled job's folder and record are gone within seconds.
  Serve serve("http_front_retention", "--retain-days 0.00003");
  ASSERT_GT(serve.port, 0) << serve.child.output();
  const std::string job = test::smallJob("arm.ply").dump();
  const std::string body = "--B\r\nContent-Disposition: form-data; name=\"job\"\r\n\r\n" + job +
                           "\r\n--B\r\nContent-Disposition: form-data; name=\"file\"; filename=\"arm.ply\"\r\n\r\n" +
                           test::readFile(test::forearmScan()) + "\r\n--B--\r\n";
  const std::string post = "POST /v1/jobs HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer " + serve.token +
                           "\r\nContent-Type: multipart/form-data; boundary=B\r\nContent-Length: " + std::to_string(body.size()) +
                           "\r\n\r\n" + body;
  const std::string answer = serve.request(post);
  ASSERT_EQ(statusOf(answer), 202) << answer;
  const std::string id = json::parse(answer.substr(answer.find("\r\n\r\n") + 4))["id"];
  const std::string auth = "Authorization: Bearer " + serve.token + "\r\n";
  EXPECT_EQ(statusOf(serve.request("DELETE /v1/jobs/" + id + " HTTP/1.1\r\nHost: x\r\n" + auth + "\r\n")), 202) << "cancelled";
  const auto start = std::chrono::steady_clock::now();
  EXPECT_TRUE(test::waitFor([&] { return !fs::exists(serve.data / "jobs" / id); }, 30)) << serve.child.output();
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::printf("the cancelled job's folder went %.1f s after its cancel (retention 2.6 s)\n", seconds);
  EXPECT_GT(seconds, 1.5) << "deleted long before its retention";
  EXPECT_EQ(statusOf(serve.request("GET /v1/jobs/" + id + " HTTP/1.1\r\nHost: x\r\n" + auth + "\r\n")), 404);
  EXPECT_NE(serve.child.output().find("job " + id + " deleted (retained"), std::string::npos) << serve.child.output();

  // A floor no disk has: POST refused with 507 before the upload is read, readiness says why.
  Serve full("http_front_full_disk", "--min-free-disk-gb 1000000000");
  ASSERT_GT(full.port, 0) << full.child.output();
  std::string refused = post;
  refused.replace(refused.find(serve.token), serve.token.size(), full.token);
  const std::string no_room = full.request(refused);
  EXPECT_EQ(statusOf(no_room), 507) << no_room;
  EXPECT_NE(no_room.find("below --min-free-disk-gb"), std::string::npos) << no_room;
  EXPECT_EQ(full.jobFolders(), 0u);
  const std::string ready = full.request("GET /v1/ready HTTP/1.1\r\nHost: x\r\n\r\n");
  EXPECT_EQ(statusOf(ready), 503) << ready;
  EXPECT_NE(ready.find("\"disk\": \"below --min-free-disk-gb\""), std::string::npos) << ready;
}

TEST(HttpFront, while_serve_drains_new_jobs_get_503_and_the_rest_still_answers) {
  Serve serve("http_front_drain", "--shutdown-grace-s 4");
  ASSERT_GT(serve.port, 0) << serve.child.output();
  const std::string job = test::smallJob("arm.ply").dump();
  const std::string body = "--B\r\nContent-Disposition: form-data; name=\"job\"\r\n\r\n" + job +
                           "\r\n--B\r\nContent-Disposition: form-data; name=\"file\"; filename=\"arm.ply\"\r\n\r\n" +
                           test::readFile(test::forearmScan()) + "\r\n--B--\r\n";
  const std::string post = "POST /v1/jobs HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer " + serve.token +
                           "\r\nContent-Type: multipart/form-data; boundary=B\r\nContent-Length: " + std::to_string(body.size()) +
                           "\r\n\r\n" + body;
  const std::string answer = serve.request(post);
  ASSERT_EQ(statusOf(answer), 202) << answer;
  const std::string id = json::parse(answer.substr(answer.find("\r\n\r\n") + 4))["id"];
  ASSERT_TRUE(test::waitFor([&] { return serve.child.output().find("job " + id + " started") != std::string::npos; }, 30));
  serve.child.kill(SIGTERM);
  ASSERT_TRUE(test::waitFor([&] { return serve.child.output().find("SIGTERM: stopping") != std::string::npos; }, 5));
  const std::string auth = "Authorization: Bearer " + serve.token + "\r\n";
  const std::string refused = serve.request(post);
  EXPECT_EQ(statusOf(refused), 503) << refused;
  EXPECT_NE(refused.find("Retry-After: 10"), std::string::npos) << refused;
  EXPECT_EQ(statusOf(serve.request("GET /v1/ready HTTP/1.1\r\nHost: x\r\n\r\n")), 503);
  EXPECT_EQ(statusOf(serve.request("GET /v1/health HTTP/1.1\r\nHost: x\r\n\r\n")), 200);
  EXPECT_EQ(statusOf(serve.request("GET /v1/jobs/" + id + " HTTP/1.1\r\nHost: x\r\n" + auth + "\r\n")), 200);
  EXPECT_EQ(serve.child.wait(), 0) << serve.child.output();
  EXPECT_EQ(serve.jobFolders(), 1u) << "the refused submission left nothing";
}

TEST(Multipart, parts_split_across_reads_are_whole_and_malformed_bodies_named) {
  const fs::path dir = test::scratchDir("multipart");
  // A part larger than the reader's piece, with a near-boundary inside it.
  std::string big(700 * 1024, 'a');
  big.replace(300000, 12, "\r\n--boundar");
  const std::string body = "preamble\r\n--boundary\r\nContent-Disposition: form-data; name=\"job\"\r\n\r\n{}\r\n--boundary  \r\n"
                           "Content-Disposition: form-data; name=\"file\"; filename=\"a b\\\".ply\"\r\nContent-Type: x/y\r\n\r\n" +
                           big + "\r\n--boundary--\r\nepilogue";
  std::ofstream(dir / "body", std::ios::binary) << body;
  std::vector<MultipartPart> parts;
  std::vector<std::string> contents;
  splitMultipart(dir / "body", "boundary",
                 {[&](const MultipartPart& p) { parts.push_back(p), contents.emplace_back(); },
                  [&](const char* d, std::size_t n) { contents.back().append(d, n); }, [] {}});
  ASSERT_EQ(parts.size(), 2u);
  EXPECT_EQ(parts[0].name, "job");
  EXPECT_EQ(contents[0], "{}");
  EXPECT_EQ(parts[1].filename, "a b\".ply");
  EXPECT_EQ(parts[1].content_type, "x/y");
  EXPECT_EQ(contents[1], big);
  EXPECT_EQ(multipartBoundary("multipart/form-data; boundary=\"q r\""), "q r");
  EXPECT_THROW(multipartBoundary("application/json"), InputError);
  EXPECT_THROW(multipartBoundary("multipart/form-data"), InputError);
  for (const std::string bad : std::vector<std::string>{"no boundary at all", "--boundary\r\nContent-Disposition: form-data; name=\"x\"\r\n\r\nunfinished",
                                "--boundary\r\nX: y\r\n\r\nno disposition\r\n--boundary--"}) {
    std::ofstream(dir / "bad", std::ios::binary | std::ios::trunc) << bad;
    EXPECT_THROW(splitMultipart(dir / "bad", "boundary", {}), InputError) << bad;
  }
  EXPECT_EQ(percentDecode("a%2Fb%zz%4"), "a/b%zz%4");
  EXPECT_EQ(escapeForLog("a\nb\x01\"c\\"), "a\\nb\\x01\\\"c\\\\");
}

}  // namespace
}  // namespace castforge::server
