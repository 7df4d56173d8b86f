#pragma once
// @brief multipart/form-data (RFC 7578) read from a file a piece at a time: the design server's
// uploads are split into their parts as they are read from the spool file, so no part is ever held
// in memory whole (http_front.h streams the body to disk).
//
//   const std::string boundary = multipartBoundary(request.header("Content-Type"));
//   splitMultipart(request.body_file, boundary, {.begin = ..., .data = ..., .end = ...});
#include <cstddef>
#include <filesystem>
#include <functional>
#include <string>

namespace castforge::server {

struct MultipartPart {
  std::string name;          ///< Content-Disposition's name
  std::string filename;      ///< Content-Disposition's filename ("" when absent)
  std::string content_type;  ///< the part's Content-Type ("" when absent)
};

struct MultipartSink {
  std::function<void(const MultipartPart&)> begin;
  std::function<void(const char* data, std::size_t size)> data;  ///< the part's bytes, in order, in pieces
  std::function<void()> end;
};

/// The boundary of a "multipart/form-data; boundary=..." Content-Type (quoted or not); InputError
/// naming the header when it is another type or has no valid boundary (1 to 70 characters).
std::string multipartBoundary(const std::string& content_type);

/// Reads `file` as a multipart body with `boundary` and calls the sink for each part. InputError
/// naming what is malformed (no first boundary, a part head over 16 KiB or without
/// Content-Disposition: form-data, a body that ends before its closing boundary). Exceptions from the
/// sink pass through.
void splitMultipart(const std::filesystem::path& file, const std::string& boundary, const MultipartSink& sink);

}  // namespace castforge::server
