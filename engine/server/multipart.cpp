#include "server/multipart.h"

#include <algorithm>
#include <cctype>
#include <fstream>
#include <string_view>
#include <vector>

#include "core/error.h"

namespace castforge::server {

namespace {

std::string lower(std::string s) {
  for (char& c : s) c = char(std::tolower((unsigned char)c));
  return s;
}
std::string trim(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t')) s.remove_suffix(1);
  return std::string(s);
}

// `value; key=v; key="quoted \" value"` -> the first value and the parameters (keys lowercased).
std::pair<std::string, std::vector<std::pair<std::string, std::string>>> parseParameters(const std::string& header) {
  std::vector<std::pair<std::string, std::string>> params;
  std::size_t i = header.find(';');
  std::string first = trim(std::string_view(header).substr(0, i));
  while (i != std::string::npos && i < header.size()) {
    ++i;
    while (i < header.size() && (header[i] == ' ' || header[i] == '\t')) ++i;
    const std::size_t eq = header.find_first_of("=;", i);
    if (eq == std::string::npos || header[eq] == ';') {
      i = eq;
      continue;
    }
    const std::string key = lower(trim(std::string_view(header).substr(i, eq - i)));
    std::string value;
    std::size_t j = eq + 1;
    if (j < header.size() && header[j] == '"') {
      for (++j; j < header.size() && header[j] != '"'; ++j) {
        if (header[j] == '\\' && j + 1 < header.size()) ++j;
        value += header[j];
      }
      i = header.find(';', j);
    } else {
      i = header.find(';', j);
      value = trim(std::string_view(header).substr(j, i == std::string::npos ? std::string::npos : i - j));
    }
    params.emplace_back(key, value);
  }
  return {lower(first), params};
}

}  // namespace

std::string multipartBoundary(const std::string& content_type) {
  const auto [type, params] = parseParameters(content_type);
  if (type != "multipart/form-data") throw InputError("Content-Type = " + content_type + ": expected multipart/form-data");
  for (const auto& [key, value] : params)
    if (key == "boundary") {
      if (value.empty() || value.size() > 70) throw InputError("Content-Type = " + content_type + ": the boundary must have 1 to 70 characters");
      return value;
    }
  throw InputError("Content-Type = " + content_type + ": multipart/form-data without a boundary");
}

void splitMultipart(const std::filesystem::path& file, const std::string& boundary, const MultipartSink& sink) {
  std::ifstream in(file, std::ios::binary);
  if (!in) throw Error("the request body " + file.string() + " cannot be read");
  constexpr std::size_t piece = 256 * 1024, max_head = 16 * 1024;
  // The body starts with "--boundary"; every later delimiter is "\r\n--boundary". Prepending "\r\n"
  // makes both the same.
  std::string buffer = "\r\n";
  const std::string delimiter = "\r\n--" + boundary;
  bool eof = false;
  auto fill = [&] {
    if (eof) return false;
    const std::size_t old = buffer.size();
    buffer.resize(old + piece);
    in.read(buffer.data() + old, std::streamsize(piece));
    buffer.resize(old + std::size_t(in.gcount()));
    if (in.gcount() == 0) eof = true;
    return !eof;
  };
  enum class State { Preamble, AfterDelimiter, Head, Body } state = State::Preamble;
  std::size_t pos = 0;  // start of what is not yet consumed
  auto compact = [&] {
    if (pos > 0) buffer.erase(0, pos), pos = 0;
  };
  for (;;) {
    if (state == State::Preamble) {
      const std::size_t at = buffer.find(delimiter, pos);
      if (at == std::string::npos) {
        if (buffer.size() - pos > delimiter.size()) pos = buffer.size() - delimiter.size();
        compact();
        if (!fill()) throw InputError("the multipart body has no boundary \"" + boundary + "\"");
        continue;
      }
      pos = at + delimiter.size();
      state = State::AfterDelimiter;
    } else if (state == State::AfterDelimiter) {
      // Transport padding (spaces, tabs) may follow a delimiter; then "--" ends the body, CRLF a part.
      while (pos < buffer.size() && (buffer[pos] == ' ' || buffer[pos] == '\t')) ++pos;
      if (buffer.size() - pos < 2) {
        compact();
        if (!fill()) throw InputError("the multipart body ends inside a boundary");
        continue;
      }
      if (buffer.compare(pos, 2, "--") == 0) return;
      if (buffer.compare(pos, 2, "\r\n") != 0) throw InputError("the multipart body has a boundary not followed by a line end");
      pos += 2;
      state = State::Head;
    } else if (state == State::Head) {
      const std::size_t at = buffer.find("\r\n\r\n", pos);
      if (at == std::string::npos) {
        if (buffer.size() - pos > max_head) throw InputError("a multipart part's head exceeds 16 KiB");
        compact();
        if (!fill()) throw InputError("the multipart body ends inside a part's head");
        continue;
      }
      if (at - pos > max_head) throw InputError("a multipart part's head exceeds 16 KiB");
      MultipartPart part;
      bool disposition = false;
      std::size_t line = pos;
      while (line < at) {
        std::size_t next = buffer.find("\r\n", line);
        if (next == std::string::npos || next > at) next = at;
        const std::string text = buffer.substr(line, next - line);
        const std::size_t colon = text.find(':');
        if (colon != std::string::npos) {
          const std::string key = lower(trim(std::string_view(text).substr(0, colon)));
          const std::string value = trim(std::string_view(text).substr(colon + 1));
          if (key == "content-disposition") {
            const auto [kind, params] = parseParameters(value);
            if (kind != "form-data") throw InputError("a multipart part's Content-Disposition is " + kind + ", not form-data");
            disposition = true;
            for (const auto& [k, v] : params) {
              if (k == "name") part.name = v;
              if (k == "filename") part.filename = v;
            }
          } else if (key == "content-type") {
            part.content_type = value;
          }
        }
        line = next + 2;
      }
      if (!disposition) throw InputError("a multipart part has no Content-Disposition");
      pos = at + 4;
      if (sink.begin) sink.begin(part);
      state = State::Body;
    } else {  // Body: everything up to the next delimiter
      const std::size_t at = buffer.find(delimiter, pos);
      if (at == std::string::npos) {
        // All but the last delimiter-1 bytes are the part's for sure.
        const std::size_t keep = delimiter.size() - 1;
        if (buffer.size() - pos > keep) {
          const std::size_t n = buffer.size() - pos - keep;
          if (sink.data) sink.data(buffer.data() + pos, n);
          pos += n;
        }
        compact();
        if (!fill()) throw InputError("the multipart body ends before its closing boundary");
        continue;
      }
      if (at > pos && sink.data) sink.data(buffer.data() + pos, at - pos);
      if (sink.end) sink.end();
      pos = at + delimiter.size();
      state = State::AfterDelimiter;
    }
  }
}

}  // namespace castforge::server
