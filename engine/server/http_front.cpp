#include "server/http_front.h"

#include <boost/asio.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <chrono>
#include <cstdio>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <random>
#include <thread>

#include "core/error.h"
#include "core/text.h"

namespace castforge::server {

namespace fs = std::filesystem;
namespace asio = boost::asio;
namespace beast = boost::beast;
namespace http = beast::http;
using tcp = asio::ip::tcp;

void validate(const HttpFrontOptions& o) {
  if (o.port < 0 || o.port > 65535) throw InputError("--listen: the port " + std::to_string(o.port) + " must be 0 to 65535");
  if (o.max_header_bytes < 1024) throw InputError("max_header_bytes = " + std::to_string(o.max_header_bytes) + " must be at least 1024");
  if (o.max_body_bytes < 1) throw InputError("--max-upload-mb must be positive");
  for (const auto& [name, value] : {std::pair{"--header-timeout-s", o.header_timeout_s}, {"--body-idle-timeout-s", o.body_idle_timeout_s}})
    if (!(value > 0) || !std::isfinite(value)) throw InputError(std::string(name) + " = " + formatNumber(value) + " must be positive");
  if (o.max_connections < 1) throw InputError("--max-connections must be at least 1");
  if (o.threads < 1) throw InputError("--http-threads must be at least 1");
  if (o.spool_dir.empty()) throw InputError("the HTTP front needs a spool folder");
}

std::string HttpRequest::header(const std::string& name) const {
  for (const auto& [key, value] : headers)
    if (key.size() == name.size() &&
        std::equal(key.begin(), key.end(), name.begin(), [](char a, char b) { return std::tolower((unsigned char)a) == std::tolower((unsigned char)b); }))
      return value;
  return {};
}

std::string percentDecode(const std::string& text) {
  std::string out;
  out.reserve(text.size());
  auto hex = [](char c) -> int {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
  };
  for (std::size_t i = 0; i < text.size(); ++i) {
    if (text[i] == '%' && i + 2 < text.size() && hex(text[i + 1]) >= 0 && hex(text[i + 2]) >= 0) {
      out += char(hex(text[i + 1]) * 16 + hex(text[i + 2]));
      i += 2;
    } else {
      out += text[i];
    }
  }
  return out;
}

std::string escapeForLog(const std::string& text) {
  std::string out;
  out.reserve(text.size());
  for (const char ch : text) {
    const auto c = (unsigned char)ch;
    if (c == '\n') out += "\\n";
    else if (c == '\r') out += "\\r";
    else if (c == '\t') out += "\\t";
    else if (c == '\\') out += "\\\\";
    else if (c == '"') out += "\\\"";
    else if (c < 0x20 || c == 0x7f) {
      char buf[8];
      std::snprintf(buf, sizeof buf, "\\x%02x", c);
      out += buf;
    } else out += ch;
  }
  return out;
}

namespace {

std::string jsonError(const std::string& why) {
  return nlohmann::json{{"error", why}}.dump(2, ' ', false, nlohmann::json::error_handler_t::replace) + "\n";
}

std::chrono::steady_clock::duration seconds(double s) {
  return std::chrono::duration_cast<std::chrono::steady_clock::duration>(std::chrono::duration<double>(s));
}

}  // namespace

struct HttpFront::Impl {
  HttpFrontOptions o;
  HttpHandlers h;
  std::atomic<std::size_t> connections{0};
  std::atomic<bool> stopped{false};
  std::atomic<std::uint64_t> requests{0};
  std::uint64_t id_salt = 0;
  int port = 0;
  // Last: destroying the io_context destroys the sessions its pending handlers hold, and they use the
  // members above.
  asio::io_context io;
  tcp::acceptor acceptor{io};

  std::string newRequestId() {
    // Unique per front (a counter) and unguessable across restarts (a random salt): for log lines.
    std::uint64_t x = id_salt ^ (requests.fetch_add(1) * 0x9E3779B97F4A7C15ull);
    x ^= x >> 31;
    x *= 0xBF58476D1CE4E5B9ull;
    x ^= x >> 29;
    char buf[17];
    std::snprintf(buf, sizeof buf, "%016llx", (unsigned long long)x);
    return buf;
  }
  void accept();
};

namespace {

class Session : public std::enable_shared_from_this<Session> {
 public:
  Session(HttpFront::Impl* front, tcp::socket socket) : front_(front), stream_(std::move(socket)) {
    beast::error_code ec;
    const auto endpoint = stream_.socket().remote_endpoint(ec);
    if (!ec) remote_ = endpoint.address().to_string();
  }
  ~Session() {
    removeSpool();
    --front_->connections;
  }
  void start() { readHead(); }

  // Past max_connections: one canned answer, no parsing.
  void refuseBusy() {
    req_ = {};
    req_.remote = remote_;
    req_.request_id = front_->newRequestId();
    refuse(503, "the server has " + std::to_string(front_->o.max_connections) + " connections open: try again shortly");
  }

 private:
  HttpFront::Impl* front_;  // outlives the session: ~Impl destroys the io_context, and with it every session
  beast::tcp_stream stream_;
  beast::flat_buffer buffer_;
  std::optional<http::request_parser<http::file_body>> parser_;
  HttpRequest req_;
  HttpResponse res_;
  std::string remote_;
  std::shared_ptr<void> response_;  // the message being written, alive until written
  std::shared_ptr<void> serializer_;
  std::array<char, 64 * 1024> discard_{};
  std::chrono::steady_clock::time_point linger_until_;

  const HttpFrontOptions& o() const { return front_->o; }

  void removeSpool() {
    if (req_.body_file.empty()) return;
    if (parser_) {
      beast::error_code ec;
      parser_->get().body().close();
    }
    std::error_code ec;
    fs::remove(req_.body_file, ec);
    req_.body_file.clear();
  }

  void readHead() {
    removeSpool();
    req_ = {};
    res_ = {};
    parser_.emplace();
    parser_->header_limit(std::uint32_t(std::min<std::size_t>(o().max_header_bytes, 0xffffffffu)));
    parser_->body_limit(o().max_body_bytes);
    stream_.expires_after(seconds(o().header_timeout_s));
    http::async_read_header(stream_, buffer_, *parser_, [self = shared_from_this()](beast::error_code ec, std::size_t) { self->onHead(ec); });
  }

  void onHead(beast::error_code ec) {
    req_.remote = remote_;
    req_.request_id = front_->newRequestId();
    if (ec == http::error::end_of_stream || ec == asio::error::eof || ec == asio::error::connection_reset ||
        ec == asio::error::operation_aborted)
      return close();
    if (ec == beast::error::timeout) {
      // Nothing or too little came in time (an idle kept-alive connection, or a slow loris).
      if (buffer_.size() == 0 && parser_->got_some() == false) return close();
      return refuse(408, "the request's head did not arrive within " + formatNumber(o().header_timeout_s) + " s");
    }
    if (ec == http::error::header_limit)
      return refuse(431, "the request line and headers exceed " + std::to_string(o().max_header_bytes) + " bytes");
    if (ec == http::error::body_limit)
      return refuse(413, "the body is larger than " + std::to_string(o().max_body_bytes) + " bytes (--max-upload-mb)");
    if (ec) return refuse(400, "malformed request: " + ec.message());

    const auto& head = parser_->get();
    req_.method = std::string(head.method_string());
    req_.target = std::string(head.target());
    const auto q = req_.target.find('?');
    req_.path = percentDecode(req_.target.substr(0, q));
    if (q != std::string::npos) req_.query = req_.target.substr(q + 1);
    for (const auto& field : head) req_.headers.emplace_back(std::string(field.name_string()), std::string(field.value()));

    const std::string encoding = req_.header("Content-Encoding");
    if (!encoding.empty() && !beast::iequals(encoding, "identity"))
      return refuse(415, "Content-Encoding " + encoding + " is not accepted: send the body uncompressed");
    const std::string transfer = req_.header("Transfer-Encoding");
    if (!transfer.empty() && !beast::iequals(transfer, "chunked"))
      return refuse(501, "Transfer-Encoding " + transfer + " is not supported (only chunked)");
    const bool has_body = parser_->chunked() || (parser_->content_length() && *parser_->content_length() > 0);
    const bool body_allowed = head.method() == http::verb::post || head.method() == http::verb::put;
    if (has_body && !body_allowed) return refuse(400, req_.method + " requests have no body");

    if (front_->h.authorize && !front_->h.authorize(req_, res_)) return answer(false);

    if (!has_body) {
      if (!parser_->is_done()) return refuse(400, "malformed request: the body's framing");
      return handle();
    }
    req_.body_file = o().spool_dir / (req_.request_id + ".body");
    parser_->get().body().open(req_.body_file.string().c_str(), beast::file_mode::write_new, ec);
    if (ec) {
      req_.body_file.clear();
      return refuse(500, "the spool folder cannot hold the body: " + ec.message());
    }
    if (beast::iequals(req_.header("Expect"), "100-continue")) {
      auto cont = std::make_shared<http::response<http::empty_body>>(http::status::continue_, head.version());
      response_ = cont;
      stream_.expires_after(seconds(o().body_idle_timeout_s));
      http::async_write(stream_, *cont, [self = shared_from_this()](beast::error_code e, std::size_t) {
        if (e) return self->close();
        self->readBody();
      });
      return;
    }
    readBody();
  }

  void readBody() {
    stream_.expires_after(seconds(o().body_idle_timeout_s));
    http::async_read_some(stream_, buffer_, *parser_, [self = shared_from_this()](beast::error_code ec, std::size_t) { self->onBody(ec); });
  }

  void onBody(beast::error_code ec) {
    if (ec == http::error::body_limit)
      return refuse(413, "the body is larger than " + std::to_string(o().max_body_bytes) + " bytes (--max-upload-mb)");
    if (ec == beast::error::timeout) return refuse(408, "the body sent nothing for " + formatNumber(o().body_idle_timeout_s) + " s");
    if (ec == http::error::end_of_stream || ec == asio::error::eof || ec == asio::error::connection_reset ||
        ec == asio::error::operation_aborted)
      return close();
    if (ec) return refuse(400, "malformed body: " + ec.message());
    if (!parser_->is_done()) return readBody();
    parser_->get().body().close();
    std::error_code size_ec;
    req_.body_bytes = fs::file_size(req_.body_file, size_ec);
    handle();
  }

  void handle() {
    try {
      front_->h.handle(req_, res_);
    } catch (const std::exception& e) {
      res_ = {};
      res_.status = 500;
      res_.body = jsonError(e.what());
    }
    answer(parser_->keep_alive());
  }

  void refuse(int status, const std::string& why) {
    res_ = {};
    res_.status = status;
    res_.body = jsonError(why);
    answer(false);
  }

  template <class Body>
  void writeMessage(std::shared_ptr<http::response<Body>> message, bool keep_alive) {
    response_ = message;
    auto serializer = std::make_shared<http::response_serializer<Body>>(*message);
    serializer_ = serializer;
    writeSome(serializer, keep_alive);
  }

  // The answer a piece at a time, each piece within the idle timeout: a client that stops reading
  // cannot hold the connection (and a file) forever.
  template <class Serializer>
  void writeSome(std::shared_ptr<Serializer> serializer, bool keep_alive) {
    stream_.expires_after(seconds(o().body_idle_timeout_s));
    http::async_write_some(stream_, *serializer, [self = shared_from_this(), serializer, keep_alive](beast::error_code ec, std::size_t) {
      if (ec) return self->close();
      if (!serializer->is_done()) return self->writeSome(serializer, keep_alive);
      self->response_.reset();
      self->serializer_.reset();
      if (self->front_->h.answered) self->front_->h.answered(self->req_, self->res_);
      if (keep_alive && !self->front_->stopped) return self->readHead();
      self->lingerAndClose();
    });
  }

  void answer(bool keep_alive) {
    // A refusal ends the connection: whatever the client sent after it is never read as a request.
    keep_alive = keep_alive && res_.status < 400;
    removeSpool();
    const unsigned version = parser_ && parser_->is_header_done() ? parser_->get().version() : 11;
    auto fill = [&](auto& message) {
      message.result(unsigned(res_.status));
      message.version(version);
      message.set(http::field::content_type, res_.content_type);
      message.set("X-Request-Id", req_.request_id);
      for (const auto& [k, v] : res_.headers) message.set(k, v);
      message.keep_alive(keep_alive);
    };
    if (!res_.file.empty()) {
      auto message = std::make_shared<http::response<http::file_body>>();
      beast::error_code ec;
      message->body().open(res_.file.string().c_str(), beast::file_mode::scan, ec);
      if (!ec) {
        fill(*message);
        message->prepare_payload();
        return writeMessage(message, keep_alive);
      }
      res_ = {};
      res_.status = 500;
      res_.body = jsonError("the file cannot be read: " + ec.message());
      keep_alive = false;
    }
    auto message = std::make_shared<http::response<http::string_body>>();
    fill(*message);
    message->body() = res_.body;
    message->prepare_payload();
    writeMessage(message, keep_alive);
  }

  // Closing a socket with unread bytes makes the kernel send a reset, which can destroy the answer
  // before the client reads it (e.g. a 413 while the client still sends its body). So: end our side,
  // then read and drop what still comes for a short while, then close.
  void lingerAndClose() {
    beast::error_code ec;
    stream_.socket().shutdown(tcp::socket::shutdown_send, ec);
    if (ec) return close();
    linger_until_ = std::chrono::steady_clock::now() + std::chrono::seconds(3);
    drain();
  }
  void drain() {
    const auto left = linger_until_ - std::chrono::steady_clock::now();
    if (left <= std::chrono::steady_clock::duration::zero()) return close();
    stream_.expires_after(left);
    stream_.async_read_some(asio::buffer(discard_), [self = shared_from_this()](beast::error_code ec, std::size_t) {
      if (ec) return self->close();
      self->drain();
    });
  }

  void close() {
    removeSpool();
    beast::error_code ec;
    stream_.socket().shutdown(tcp::socket::shutdown_both, ec);
    stream_.socket().close(ec);
  }
};

}  // namespace

void HttpFront::Impl::accept() {
  acceptor.async_accept(asio::make_strand(io), [self = this](beast::error_code ec, tcp::socket socket) {
    if (self->stopped) return;
    if (!ec) {
      const bool busy = ++self->connections > self->o.max_connections;
      auto session = std::make_shared<Session>(self, std::move(socket));
      if (busy) session->refuseBusy();
      else session->start();
    }
    self->accept();
  });
}

HttpFront::HttpFront(HttpFrontOptions options, HttpHandlers handlers) : impl_(std::make_unique<Impl>()) {
  validate(options);
  Impl& m = *impl_;
  m.o = std::move(options);
  m.h = std::move(handlers);
  std::random_device rd;
  m.id_salt = (std::uint64_t(rd()) << 32) ^ rd();
  std::error_code fec;
  fs::remove_all(m.o.spool_dir, fec);
  fs::create_directories(m.o.spool_dir);
  const std::string where = m.o.host + ":" + std::to_string(m.o.port);
  beast::error_code ec;
  const auto address = asio::ip::make_address(m.o.host, ec);
  if (ec) throw InputError("--listen = " + where + ": " + m.o.host + " is not an IP address");
  const tcp::endpoint endpoint(address, (unsigned short)m.o.port);
  m.acceptor.open(endpoint.protocol(), ec);
  if (!ec) m.acceptor.set_option(asio::socket_base::reuse_address(true), ec);
  if (!ec) m.acceptor.bind(endpoint, ec);
  if (!ec) m.acceptor.listen(asio::socket_base::max_listen_connections, ec);
  if (ec) throw Error("--listen " + where + ": cannot bind (" + ec.message() + ": in use, or not this machine's address)");
  m.port = m.acceptor.local_endpoint().port();
}

HttpFront::~HttpFront() { stop(); }

int HttpFront::port() const { return impl_->port; }

void HttpFront::run() {
  Impl& m = *impl_;
  if (m.stopped) return;
  m.accept();
  std::vector<std::thread> threads;
  for (std::size_t i = 1; i < m.o.threads; ++i) threads.emplace_back([&m] { m.io.run(); });
  m.io.run();
  for (auto& t : threads) t.join();
}

void HttpFront::stop() {
  Impl& m = *impl_;
  if (m.stopped.exchange(true)) return;
  asio::post(m.io, [&m] {
    beast::error_code ec;
    m.acceptor.close(ec);
  });
  m.io.stop();
}

}  // namespace castforge::server
