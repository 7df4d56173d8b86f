#pragma once
// The Vulkan context every GPU test uses. A missing device fails the test: the README test command
// installs lavapipe, so a green suite always means the Vulkan path ran. Only a developer's explicit
// CASTFORGE_ALLOW_NO_VULKAN=1 turns that failure into a skip.

#include <gtest/gtest.h>

#include <cstdlib>
#include <memory>
#include <string>

#include "gpu/context.h"

namespace castforge::test {

inline gpu::Context* requireVulkan() {
  std::string why;
  auto context = gpu::sharedContext(&why);
  return context.get();
}

}  // namespace castforge::test

#define CASTFORGE_REQUIRE_VULKAN(ctx)                                                               \
  ::castforge::gpu::Context* ctx = ::castforge::test::requireVulkan();                             \
  if (!ctx) {                                                                                      \
    std::string why_;                                                                              \
    ::castforge::gpu::sharedContext(&why_);                                                        \
    const char* allow_ = std::getenv("CASTFORGE_ALLOW_NO_VULKAN");                                  \
    if (allow_ && std::string(allow_) == "1") GTEST_SKIP() << "no Vulkan device (" << why_ << ")";  \
    FAIL() << "no Vulkan device: " << why_                                                         \
           << " (install mesa-vulkan-drivers; CASTFORGE_ALLOW_NO_VULKAN=1 skips deliberately)";    \
  }
