#include "server/client.h"

#include <httplib.h>

#include <chrono>
#include <cmath>
#include <regex>
#include <fstream>
#include <thread>

#include "core/error.h"
#include "core/output_folder.h"
#include "server/job_files.h"
#include "server/tokens.h"

namespace castforge::server {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

std::string readFile(const fs::path& file, const std::string& what) {
  std::ifstream in(file, std::ios::binary);
  if (!in) throw InputError(what + " = " + file.string() + " cannot be read");
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

// The server's refusal as an exception: InputError (exit 2 at the command line) for what the user
// sent (400 a bad job, 401 a token, 404 an id, 413 too large), Error for the rest.
[[noreturn]] void fail(const httplib::Result& r, const std::string& server, const std::string& what) {
  if (!r && r.error() == httplib::Error::SSLServerVerification)
    throw Error(server + ": " + what + ": the server's certificate is not trusted (give its CA with --ca-file)");
  if (!r) throw Error(server + ": " + what + ": no answer (" + httplib::to_string(r.error()) + ")");
  std::string message = r->body;
  const json body = json::parse(r->body, nullptr, false);
  if (body.is_object() && body.contains("error") && body["error"].is_string()) message = body["error"].get<std::string>();
  const std::string text = server + ": " + what + ": " + std::to_string(r->status) + " " + message;
  if (r->status == 400 || r->status == 401 || r->status == 403 || r->status == 404 || r->status == 405 || r->status == 413 ||
      r->status == 415 || r->status == 422 || r->status == 431)
    throw InputError(text);
  throw Error(text);
}

}  // namespace

Submission collectJobFiles(const fs::path& job_file, const std::vector<fs::path>& extra) {
  Submission s;
  json job;
  try {
    job = json::parse(readFile(job_file, "the job file"));
  } catch (const json::parse_error& e) {
    throw InputError(job_file.string() + ": not JSON: " + e.what());
  }
  if (!job.is_object()) throw InputError(job_file.string() + ": the job must be a JSON object (docs/design-job.md)");
  const auto field = [&](const char* object, const char* key) -> json* {
    if (!job.contains(object) || !job[object].is_object()) return nullptr;
    json& o = job[object];
    if (!o.contains(key) || !o[key].is_string()) return nullptr;
    return &o[key];
  };
  const auto add = [&](const std::string& name, const fs::path& file, const std::string& what) {
    std::error_code ec;
    if (!fs::is_regular_file(file, ec)) throw InputError(job_file.string() + ": " + what + " = " + file.string() + " is not a file");
    s.files.emplace_back(name, file);
  };
  if (json* mesh = field("input", "mesh")) {
    const fs::path file = mesh->get<std::string>();
    add("mesh/" + file.filename().string(), file, "input.mesh");
    *mesh = "mesh/" + file.filename().string();
  }
  if (json* capture = field("input", "capture")) {
    const fs::path file = capture->get<std::string>();
    add("capture/capture.json", file, "input.capture");
    *capture = "capture/capture.json";
    // The images and camera files capture.json names, relative to its folder (docs/capture-format.md).
    json c = json::parse(readFile(file, "input.capture"), nullptr, false);
    for (const char* set : {"T", "tau"}) {
      if (!c.is_object() || !c.contains(set) || !c[set].is_object() || !c[set].contains("views")) continue;
      for (const json& view : c[set]["views"])
        for (const char* key : {"image", "camera"})
          if (view.is_object() && view.contains(key) && view[key].is_string()) {
            const std::string ref = view[key].get<std::string>();
            if (fs::path(ref).is_absolute() || ref.find("..") != std::string::npos)
              throw InputError(file.string() + ": " + set + ".views." + key + " = " + ref +
                               ": a capture sent to a server names its files relative to its folder, inside it");
            bool seen = false;
            for (const auto& f : s.files) seen |= f.first == "capture/" + ref;
            if (!seen) add("capture/" + ref, file.parent_path() / ref, std::string("capture ") + set + " " + key);
          }
    }
  }
  if (json* load_case = field("fea", "load_case")) {
    const fs::path file = load_case->get<std::string>();
    add("load_case/" + file.filename().string(), file, "fea.load_case");
    *load_case = "load_case/" + file.filename().string();
  }
  for (const fs::path& file : extra) add(file.filename().string(), file, "file");
  job.erase("output");
  s.job_json = job.dump(2);
  return s;
}

// http://HOST[:PORT] (a trailing / allowed); InputError naming the value otherwise, before any
// connection is tried (httplib would take "notaurl" for a host name and report "no answer").
const std::string& checkedUrl(const std::string& url) {
  static const std::regex form(R"(^(https?)://([A-Za-z0-9.-]+|\[[0-9A-Fa-f:.]+\])(:[0-9]{1,5})?/?$)");
  std::smatch m;
  if (!std::regex_match(url, m, form)) throw InputError("--server = " + url + " is not a server URL (http://HOST:PORT)");
  if (m[3].matched && std::stoi(m[3].str().substr(1)) > 65535) throw InputError("--server = " + url + ": the port must be 0 to 65535");
  return url;
}

struct ServerClient::Impl {
  std::string server;
  httplib::Client http;
  double retry_s = 120;

  // `attempt` until it gets an answer other than 502/503/504 or the retry deadline passes.
  template <class Attempt>
  httplib::Result retried(Attempt attempt) {
    const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(retry_s);
    double pause = 0.5;
    for (;;) {
      httplib::Result r = attempt();
      const bool transient = !r || r->status == 502 || r->status == 503 || r->status == 504;
      if (!transient || std::chrono::steady_clock::now() + std::chrono::duration<double>(pause) > until) return r;
      std::this_thread::sleep_for(std::chrono::duration<double>(pause));
      pause = std::min(5.0, pause * 2);
    }
  }
  Impl(const std::string& url, const std::string& token, const fs::path& ca_file) : server(checkedUrl(url)), http(url) {
    if (!http.is_valid()) throw InputError("--server = " + url + " is not a server URL (http://HOST:PORT)");
    if (!ca_file.empty()) {
      std::error_code ec;
      if (!fs::is_regular_file(ca_file, ec)) throw InputError("--ca-file = " + ca_file.string() + " is not a file");
      if (url.rfind("https://", 0) != 0) throw InputError("--ca-file = " + ca_file.string() + " needs an https:// --server");
      http.set_ca_cert_path(ca_file.string().c_str());
    }
    http.enable_server_certificate_verification(true);
    http.set_bearer_token_auth(token);
    http.set_connection_timeout(10);
    http.set_read_timeout(300);
    http.set_write_timeout(300);
  }
  json get(const std::string& path, const std::string& what) {
    auto r = retried([&] { return http.Get(path); });
    if (!r || r->status != 200) fail(r, server, what);
    return json::parse(r->body);
  }
};

ServerClient::ServerClient(const std::string& server, std::string token, const fs::path& ca_file)
    : impl_(std::make_unique<Impl>(server, token, ca_file)) {}
ServerClient::~ServerClient() = default;

void ServerClient::setRetryDeadline(double seconds) {
  if (!(seconds >= 0) || !std::isfinite(seconds)) throw InputError("--retry-s = " + std::to_string(seconds) + " must be 0 or more");
  impl_->retry_s = seconds;
}

std::string ServerClient::submit(const Submission& s) {
  httplib::MultipartFormDataItems items;
  items.push_back({"job", s.job_json, "job.json", "application/json"});
  for (const auto& [name, file] : s.files) items.push_back({"file", readFile(file, name), name, "application/octet-stream"});
  const httplib::Headers headers = {{"Idempotency-Key", "submit-" + newToken().substr(3)}};
  auto r = impl_->retried([&] { return impl_->http.Post("/v1/jobs", headers, items); });
  if (!r || r->status != 202) fail(r, impl_->server, "submitting the job");
  return json::parse(r->body).at("id").get<std::string>();
}

json ServerClient::status(const std::string& id) { return impl_->get("/v1/jobs/" + id, "job " + id); }

json ServerClient::wait(const std::string& id, const std::function<bool(const json&)>& on_update, double interval_s) {
  for (;;) {
    json s = status(id);
    if (on_update && !on_update(s)) return s;
    const std::string state = s.value("state", "");
    if (state == "done" || state == "failed" || state == "cancelled") return s;
    std::this_thread::sleep_for(std::chrono::duration<double>(interval_s));
  }
}

std::vector<std::string> ServerClient::download(const std::string& id, const fs::path& folder) {
  const json s = status(id);
  if (s.value("state", "") != "done") throw InputError("job " + id + " is " + s.value("state", "?") + ": it has no results to download");
  std::vector<std::string> names = s.value("files", std::vector<std::string>{});
  OutputFolder out(folder);
  for (const std::string& name : names) {
    fs::path relative;
    try {
      relative = safeUploadPath(name);  // the server's names, too, stay inside the folder
    } catch (const InputError& e) {
      throw Error(impl_->server + ": job " + id + " lists a file outside its folder: " + e.what());
    }
    auto r = impl_->retried([&] { return impl_->http.Get("/v1/jobs/" + id + "/files/" + name); });
    if (!r || r->status != 200) fail(r, impl_->server, "downloading " + name);
    const fs::path file = out.staging() / relative;
    fs::create_directories(file.parent_path());
    std::ofstream os(file, std::ios::binary);
    os.write(r->body.data(), std::streamsize(r->body.size()));
    if (!os.flush()) throw Error(file.string() + ": cannot be written");
  }
  out.commit();
  return names;
}

json ServerClient::cancel(const std::string& id) {
  auto r = impl_->retried([&] { return impl_->http.Delete("/v1/jobs/" + id); });
  if (!r || r->status != 202) fail(r, impl_->server, "cancelling job " + id);
  return json::parse(r->body);
}

}  // namespace castforge::server
