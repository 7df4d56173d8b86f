#pragma once
// @brief Small text helpers for error messages and file dispatch.
//
//   throw InputError("scale = " + castforge::formatNumber(scale) + " is not positive");
//   if (castforge::lowerExtension(path) == ".ply") ...

#include <algorithm>
#include <cctype>
#include <filesystem>
#include <sstream>
#include <string>

namespace castforge {

/// A number as a message shows it: 10 significant digits, no trailing zeros.
inline std::string formatNumber(double v) {
  std::ostringstream os;
  os.precision(10);
  os << v;
  return os.str();
}

/// The file's extension with its dot, lower-cased (".STL" -> ".stl"; "" when there is none).
inline std::string lowerExtension(const std::filesystem::path& path) {
  std::string ext = path.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return char(std::tolower(c)); });
  return ext;
}

}  // namespace castforge
