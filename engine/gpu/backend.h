#pragma once
// @brief Which implementation of a kernel runs: the Vulkan shader or the native C++ (TBB) one.
//
// `auto` (the default) takes the Vulkan path on a real GPU and the native path when the only Vulkan
// device is a CPU driver such as lavapipe (measured ~20x slower than native code on the same cores,
// see ../shared/VULKAN-NOTES.md). `--backend gpu|cpu` or CASTFORGE_BACKEND=gpu|cpu force one.
//
//   auto backend = castforge::gpu::resolveBackend(castforge::gpu::parseBackend("auto"), &device);

#include <string>
#include <string_view>

#include "gpu/device.h"

namespace castforge::gpu {

enum class Backend { Auto, Gpu, Cpu };

const char* backendName(Backend backend);
/// Parses "auto", "gpu" or "cpu"; throws InputError naming `what` (e.g. "--backend") and the value.
Backend parseBackend(std::string_view text, std::string_view what = "--backend");

/// Turns Auto into Gpu or Cpu. When `requested` is Auto, CASTFORGE_BACKEND (if set) decides first.
/// `device` may be null (no Vulkan device): Auto then gives Cpu and Gpu throws castforge::Error.
Backend resolveBackend(Backend requested, const DeviceInfo* device);

}  // namespace castforge::gpu
