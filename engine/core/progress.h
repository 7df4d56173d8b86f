#pragma once
// @brief Progress reporting and cancellation for long pipeline stages (the OpenVDB interrupter idea).
//
//   castforge::Progress progress = [](std::string_view stage, double fraction) {
//     std::fprintf(stderr, "%s %.0f%%\n", std::string(stage).c_str(), 100 * fraction);
//     return true;  // false cancels: the stage throws castforge::Cancelled
//   };

#include <functional>
#include <string_view>

#include "core/error.h"

namespace castforge {

/// Called with the stage name and its completed fraction in [0, 1]; returns false to cancel.
using Progress = std::function<bool(std::string_view stage, double fraction)>;

/// Reports progress and throws Cancelled when the callback asks to stop. An empty callback is a no-op.
inline void reportProgress(const Progress& progress, std::string_view stage, double fraction) {
  if (progress && !progress(stage, fraction)) throw Cancelled(std::string(stage));
}

}  // namespace castforge
