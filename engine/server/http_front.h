#pragma once
// @brief The design server's HTTP/1.1 front (Boost.Beast, docs/server.md "The HTTP front"): a parser
// that enforces its limits before it buffers anything, bodies streamed to a spool file on disk, every
// refusal answered with `Connection: close`, and deadlines against slow clients.
//
//   HttpFront front(options, {.authorize = ..., .handle = ...});
//   std::thread t([&] { front.run(); });      // serves until stop()
//   front.stop();
//
// A request goes through three steps: its head (request line and headers, at most
// `max_header_bytes`, within `header_timeout_s`) is read and checked (method, encodings, the body's
// declared size), then `authorize` sees the head alone, before any byte of the body is read: a refusal
// there is answered and the connection closed, so an unauthenticated body is never read (nor taken
// for a second request). Only then is the body read, to a spool file (chunked bodies decoded, at most
// `max_body_bytes` whatever the framing), and `handle` answers.
#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <string>
#include <utility>
#include <vector>

namespace castforge::server {

struct HttpFrontOptions {
  std::string host = "127.0.0.1";
  int port = 8080;  ///< 0 picks a free one (HttpFront::port())
  /// The request line and all headers together, bytes; past it: 431 and the connection closed.
  std::size_t max_header_bytes = 64 * 1024;
  /// A body, bytes, Content-Length or chunked alike; past it: 413 before (declared) or as soon as
  /// (chunked) the limit is crossed, and the connection closed.
  std::uint64_t max_body_bytes = std::uint64_t(1024) << 20;
  /// The whole head must arrive within this (slow-loris: a client trickling header bytes), s.
  double header_timeout_s = 10;
  /// A body that sends nothing for this long is abandoned, s.
  double body_idle_timeout_s = 30;
  /// A kept-alive connection with no new request for this long is closed, s.
  double keep_alive_timeout_s = 30;
  /// Connections served at once; one more is answered 503 and closed.
  std::size_t max_connections = 256;
  /// Threads that parse and answer (the handlers run on them).
  std::size_t threads = 8;
  /// Folder of the spool files that hold bodies while they are handled (created; emptied at start).
  std::filesystem::path spool_dir;
};
/// InputError naming the option and the value.
void validate(const HttpFrontOptions& options);

struct HttpRequest {
  std::string method;    ///< "GET", "POST", ...
  std::string target;    ///< as sent
  std::string path;      ///< the target's path, percent-decoded
  std::string query;     ///< after '?', as sent
  std::string remote;    ///< the client's address
  std::string request_id;  ///< 16 hex digits, unique per request (logs, X-Request-Id)
  std::vector<std::pair<std::string, std::string>> headers;
  /// The body on disk (absent when the request had none); removed after the answer.
  std::filesystem::path body_file;
  std::uint64_t body_bytes = 0;
  /// What authorize() attached (the token's identity), for handle().
  std::shared_ptr<const void> principal;
  /// The value of a header (case-insensitive name), "" when absent.
  std::string header(const std::string& name) const;
};

struct HttpResponse {
  int status = 200;
  std::string content_type = "application/json";
  std::string body;
  /// When set, the answer is this file, streamed from disk (body ignored).
  std::filesystem::path file;
  std::vector<std::pair<std::string, std::string>> headers;
};

struct HttpHandlers {
  /// Sees the head before the body is read; returns false with `response` filled to refuse.
  std::function<bool(HttpRequest&, HttpResponse&)> authorize;
  /// Answers a request whose body (if any) is in body_file. An exception becomes a 500.
  std::function<void(HttpRequest&, HttpResponse&)> handle;
  /// After each answer (also the front's own refusals): one log line's worth.
  std::function<void(const HttpRequest&, const HttpResponse&)> answered;
};

class HttpFront {
 public:
  /// Binds the port (Error naming host:port when it cannot) and empties the spool folder.
  HttpFront(HttpFrontOptions options, HttpHandlers handlers);
  ~HttpFront();
  HttpFront(const HttpFront&) = delete;
  HttpFront& operator=(const HttpFront&) = delete;
  int port() const;
  /// Serves until stop(); returns then.
  void run();
  /// Stops accepting and closes every connection; run() returns. Safe from any thread, more than once.
  void stop();

  struct Impl;  // http_front.cpp (public only so that its connections can name it)

 private:
  std::unique_ptr<Impl> impl_;
};

/// "%41" -> "A"; a malformed escape is kept as sent.
std::string percentDecode(const std::string& text);
/// `text` with control characters (and backslash and '"') escaped as \n, \t, \xNN: one log line stays one.
std::string escapeForLog(const std::string& text);

}  // namespace castforge::server
