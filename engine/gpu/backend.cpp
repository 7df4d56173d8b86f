#include "gpu/backend.h"

#include <cstdlib>

#include "core/error.h"

namespace castforge::gpu {

const char* backendName(Backend backend) {
  switch (backend) {
    case Backend::Auto: return "auto";
    case Backend::Gpu: return "gpu";
    case Backend::Cpu: return "cpu";
  }
  return "auto";
}

Backend parseBackend(std::string_view text, std::string_view what) {
  if (text == "auto") return Backend::Auto;
  if (text == "gpu" || text == "vulkan") return Backend::Gpu;
  if (text == "cpu" || text == "native") return Backend::Cpu;
  throw InputError(std::string(what) + ": unknown backend '" + std::string(text) + "' (expected auto, gpu or cpu)");
}

Backend resolveBackend(Backend requested, const DeviceInfo* device) {
  if (requested == Backend::Auto) {
    if (const char* env = std::getenv("CASTFORGE_BACKEND"); env && *env) requested = parseBackend(env, "CASTFORGE_BACKEND");
  }
  if (requested == Backend::Gpu && !device) throw Error("backend gpu requested but no Vulkan device is available");
  if (requested != Backend::Auto) return requested;
  return (device && !device->isCpuDriver()) ? Backend::Gpu : Backend::Cpu;
}

}  // namespace castforge::gpu
