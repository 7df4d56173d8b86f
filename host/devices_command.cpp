// castforge devices: what Vulkan sees, and which device and backend castforge would use.
#include <sstream>

#include "commands.h"
#include "core/error.h"
#include "gpu/backend.h"
#include "gpu/device.h"

namespace castforge::cli {

void addDevicesCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand("devices", "List the Vulkan devices, their compute limits, and the one castforge picks "
                                            "(CASTFORGE_DEVICE=<index|name> overrides; CASTFORGE_BACKEND=auto|gpu|cpu)");
  auto json = std::make_shared<bool>(false);
  cmd->add_flag("--json", *json, "Print a JSON object");
  cmd->callback([json] {
    auto devices = gpu::enumerateDevices();
    nlohmann::json out;
    out["devices"] = nlohmann::json::array();
    std::ostringstream text;
    for (const auto& d : devices) {
      nlohmann::json j{{"index", d.index},
                       {"name", d.name},
                       {"type", gpu::deviceTypeName(d.type)},
                       {"driver", d.driver_name},
                       {"driver_info", d.driver_info},
                       {"api_version", d.api_version},
                       {"max_storage_buffer_range_bytes", d.max_storage_buffer_range},
                       {"max_memory_allocation_bytes", d.max_memory_allocation_size},
                       {"max_compute_work_group_size", d.max_compute_work_group_size},
                       {"max_compute_work_group_invocations", d.max_compute_work_group_invocations},
                       {"max_compute_shared_memory_bytes", d.max_compute_shared_memory_bytes},
                       {"subgroup_size", d.subgroup_size},
                       {"shader_float64", d.shader_float64},
                       {"shader_int64", d.shader_int64},
                       {"atomic_float32_add", d.atomic_float32_add},
                       {"timestamps", d.timestamps},
                       {"usable", d.usable}};
      if (!d.usable) j["unusable_reason"] = d.unusable_reason;
      out["devices"].push_back(j);
      text << "[" << d.index << "] " << d.name << "\n"
           << "    type " << gpu::deviceTypeName(d.type) << ", driver " << d.driver_name << " (" << d.driver_info << "), Vulkan "
           << d.api_version << "\n"
           << "    maxStorageBufferRange " << d.max_storage_buffer_range / (1024 * 1024) << " MiB, maxMemoryAllocationSize "
           << d.max_memory_allocation_size / (1024 * 1024) << " MiB\n"
           << "    maxComputeWorkGroupSize " << d.max_compute_work_group_size[0] << " x " << d.max_compute_work_group_size[1]
           << " x " << d.max_compute_work_group_size[2] << ", invocations " << d.max_compute_work_group_invocations
           << ", shared memory " << d.max_compute_shared_memory_bytes / 1024 << " KiB, subgroup " << d.subgroup_size << "\n"
           << "    float64 " << (d.shader_float64 ? "yes" : "no") << ", int64 " << (d.shader_int64 ? "yes" : "no")
           << ", atomic float32 add " << (d.atomic_float32_add ? "yes" : "no") << ", timestamps "
           << (d.timestamps ? "yes" : "no") << (d.usable ? "" : "\n    unusable: " + d.unusable_reason) << "\n";
    }
    const char* spec = std::getenv("CASTFORGE_DEVICE");
    try {
      const auto& chosen = gpu::selectDevice(devices, spec ? std::optional<std::string>(spec) : std::nullopt);
      auto backend = gpu::resolveBackend(gpu::Backend::Auto, &chosen);
      out["selected"] = chosen.index;
      out["backend"] = gpu::backendName(backend);
      text << "selected: [" << chosen.index << "] " << chosen.name << "; backend for --backend auto: "
           << gpu::backendName(backend)
           << (backend == gpu::Backend::Cpu ? " (native C++: the only Vulkan device is a CPU driver)" : " (Vulkan)") << "\n";
    } catch (const InputError&) {
      throw;
    } catch (const Error& e) {
      out["selected"] = nullptr;
      out["backend"] = "cpu";
      text << "no usable device: " << e.what() << "\n";
    }
    printResult(*json, out, text.str());
  });
}

}  // namespace castforge::cli
