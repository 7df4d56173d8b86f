// The TLS front docs/server.md describes, for real: Debian's nginx with a self-signed certificate in
// front of `castforge serve` on loopback, and `castforge submit --server https://... --ca-file` running
// a job through it (issue 30). Skips, saying so, where nginx or openssl is not installed
// (castforge.sh installs both).
#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <fstream>

#include "server/server_support.h"
#include "server/tokens.h"
#include "support/test_support.h"

namespace castforge::server {
namespace {

namespace fs = std::filesystem;

std::string which(const std::string& program) {
  for (const char* dir : {"/usr/sbin", "/usr/bin", "/sbin", "/bin"})
    if (::access((fs::path(dir) / program).c_str(), X_OK) == 0) return (fs::path(dir) / program).string();
  return {};
}

int freePort() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a);
  socklen_t n = sizeof a;
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &n);
  ::close(fd);
  return ntohs(a.sin_port);
}

TEST(TlsProxy, submit_runs_a_job_through_nginx_with_a_self_signed_certificate) {
  const std::string nginx = which("nginx"), openssl = which("openssl");
  if (nginx.empty() || openssl.empty()) GTEST_SKIP() << "nginx or openssl is not installed (castforge.sh test installs nginx-light and openssl)";
  const fs::path dir = test::scratchDir("server_tls_proxy");
  // The certificate, for localhost and 127.0.0.1.
  const auto cert = test::runCommand(openssl + " req -x509 -newkey rsa:2048 -nodes -days 2 -subj /CN=localhost -addext "
                                               "subjectAltName=DNS:localhost,IP:127.0.0.1 -keyout " + (dir / "key.pem").string() +
                                     " -out " + (dir / "cert.pem").string() + " 2>&1");
  ASSERT_EQ(cert.exit_code, 0) << cert.output;
  const std::string token = newToken();
  appendTokenEntry(dir / "tokens", tokenEntry(token, "clinic-a"));
  writeClientToken(dir / "client", token);
  test::Child serve = test::startCastforge("serve --listen 127.0.0.1:0 --data " + (dir / "data").string() + " --token-file " +
                                               (dir / "tokens").string() + " --workers 1 --no-previews",
                                           dir / "serve.log");
  const int serve_port = test::servePort(serve);
  ASSERT_GT(serve_port, 0) << serve.output();
  // nginx on loopback only, everything under the test's folder.
  const int tls_port = freePort();
  for (const char* sub : {"body", "proxy", "fastcgi", "uwsgi", "scgi"}) fs::create_directories(dir / "nginx" / sub);
  const std::string d = (dir / "nginx").string();
  std::ofstream(dir / "nginx.conf") << (::geteuid() == 0 ? "user root;\n" : "") << "daemon off;\nworker_processes 1;\npid " << d
                                    << "/nginx.pid;\nerror_log " << d << "/error.log;\nevents { worker_connections 64; }\nhttp {\n"
                                    << "  access_log " << d << "/access.log;\n  client_body_temp_path " << d << "/body;\n  proxy_temp_path " << d
                                    << "/proxy;\n  fastcgi_temp_path " << d << "/fastcgi;\n  uwsgi_temp_path " << d << "/uwsgi;\n  scgi_temp_path "
                                    << d << "/scgi;\n  server {\n    listen 127.0.0.1:" << tls_port << " ssl;\n    ssl_certificate "
                                    << (dir / "cert.pem").string() << ";\n    ssl_certificate_key " << (dir / "key.pem").string()
                                    << ";\n    client_max_body_size 1g;\n    location / {\n      proxy_pass http://127.0.0.1:" << serve_port
                                    << ";\n      proxy_http_version 1.1;\n      proxy_request_buffering off;\n      proxy_set_header Host $host;\n"
                                    << "      proxy_set_header X-Forwarded-For $remote_addr;\n    }\n  }\n}\n";
  const std::string nginx_command = "exec " + nginx + " -p " + d + " -e " + d + "/error.log -c " + (dir / "nginx.conf").string() + " >" + d +
                                    "/stdout.log 2>&1";
  const pid_t proxy = ::fork();
  if (proxy == 0) {
    ::execl("/bin/sh", "sh", "-c", nginx_command.c_str(), static_cast<char*>(nullptr));
    ::_exit(127);
  }
  test::Child nginx_child;
  nginx_child.pid = proxy;
  nginx_child.log = dir / "nginx" / "error.log";
  const std::string url = "https://localhost:" + std::to_string(tls_port);
  const std::string client = " --token-file " + (dir / "client").string();
  // Up when its port takes connections.
  ASSERT_TRUE(test::waitFor(
      [&] {
        const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
        sockaddr_in a{};
        a.sin_family = AF_INET;
        a.sin_port = htons(uint16_t(tls_port));
        a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
        const bool up = ::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0;
        ::close(fd);
        return up;
      },
      20))
      << nginx_child.output();
  std::ofstream(dir / "job.json") << test::smallJob(test::forearmScan().string()).dump(2);
  // Without the certificate the client refuses the proxy (exit 1: no trusted answer) and sends nothing.
  const auto untrusted = test::runCommand(std::string(CASTFORGE_EXE) + " submit " + (dir / "job.json").string() + " --server " + url +
                                          client + " --retry-s 0 2>&1");
  EXPECT_EQ(untrusted.exit_code, 1) << untrusted.output;
  EXPECT_NE(untrusted.output.find("certificate is not trusted"), std::string::npos) << untrusted.output;
  // With it, the job runs through the proxy and its files come back.
  const auto run = test::runCommand(std::string(CASTFORGE_EXE) + " submit " + (dir / "job.json").string() + " --server " + url + " --ca-file " +
                                    (dir / "cert.pem").string() + client + " -o " + (dir / "out").string() + " 2>&1");
  EXPECT_EQ(run.exit_code, 0) << run.output << "\n" << nginx_child.output();
  EXPECT_TRUE(fs::exists(dir / "out" / "half_a.stl")) << run.output;
  EXPECT_TRUE(fs::exists(dir / "out" / "metrics.json"));
  EXPECT_NE(test::readFile(dir / "nginx" / "access.log").find("POST /v1/jobs"), std::string::npos) << "the job went through nginx";
  nginx_child.kill(SIGTERM);
  nginx_child.wait();
  serve.kill(SIGTERM);
  EXPECT_EQ(serve.wait(), 0);
}

}  // namespace
}  // namespace castforge::server
