#pragma once
// @brief Shared helpers for the castforge test suites.

#include <gtest/gtest.h>

#include <filesystem>
#include <optional>
#include <string>

namespace castforge::test {

/// ../shared/data next to the source tree, or nullopt when absent (a user's clone has no ../shared).
std::optional<std::filesystem::path> sharedDataDir();

/// Path of a real mesh in ../shared/data; the calling test is skipped with a clear message when the
/// folder is absent. Use as: auto path = CASTFORGE_SHARED_MESH("lower-leg-ampscan.stl");
#define CASTFORGE_SHARED_MESH(name)                                                              \
  ([&]() -> std::filesystem::path {                                                              \
    auto dir = ::castforge::test::sharedDataDir();                                               \
    if (!dir) return {};                                                                         \
    return *dir / (name);                                                                        \
  }())
#define CASTFORGE_SKIP_WITHOUT_SHARED_DATA()                                                      \
  if (!::castforge::test::sharedDataDir())                                                       \
  GTEST_SKIP() << "../shared/data is absent (a user's clone has no shared test meshes); skipping"

/// A fresh empty folder under the build tree for one test's outputs.
std::filesystem::path scratchDir(const std::string& test_name);

/// Runs a shell command, returns its exit code and captures stdout+stderr.
struct CommandResult {
  int exit_code;
  std::string output;
};
CommandResult runCommand(const std::string& command);

/// Copies the OBJ `in` to `out` with every vertex coordinate multiplied by `factor` (a scan in other
/// units: 1 / 1000 for metres, 40 for a unit mistake).
void writeScaledObj(const std::filesystem::path& in, const std::filesystem::path& out, double factor);

/// The whole content of a file (empty when it cannot be read).
std::string readFile(const std::filesystem::path& path);

}  // namespace castforge::test
