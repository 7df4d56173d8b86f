#include "support/test_support.h"

#include <sys/wait.h>

#include <array>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>

namespace castforge::test {

std::optional<std::filesystem::path> sharedDataDir() {
  auto dir = std::filesystem::path(CASTFORGE_SOURCE_DIR).parent_path() / "shared" / "data";
  if (std::filesystem::is_directory(dir)) return dir;
  return std::nullopt;
}

std::filesystem::path scratchDir(const std::string& test_name) {
  auto dir = std::filesystem::path(CASTFORGE_BINARY_DIR) / "test-scratch" / test_name;
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir;
}

CommandResult runCommand(const std::string& command) {
  CommandResult result{-1, {}};
  FILE* pipe = ::popen((command + " 2>&1").c_str(), "r");
  if (!pipe) return result;
  std::array<char, 4096> buffer;
  while (std::size_t n = std::fread(buffer.data(), 1, buffer.size(), pipe)) result.output.append(buffer.data(), n);
  int status = ::pclose(pipe);
  result.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return result;
}

std::string readFile(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

void writeScaledObj(const std::filesystem::path& in_path, const std::filesystem::path& out_path, double factor) {
  std::ifstream in(in_path);
  std::ofstream out(out_path);
  out.precision(12);
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("v ", 0) == 0) {
      std::istringstream s(line.substr(2));
      double x, y, z;
      s >> x >> y >> z;
      out << "v " << factor * x << " " << factor * y << " " << factor * z << "\n";
    } else {
      out << line << "\n";
    }
  }
}

}  // namespace castforge::test
