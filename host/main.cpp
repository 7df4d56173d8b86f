// castforge: designs personalized 3D-printed orthopedic casts. See README.md.
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iostream>

#include "commands.h"
#include "core/error.h"
#include "core/output_folder.h"
#include "gpu/backend.h"

namespace castforge::cli {

void printResult(bool json, const nlohmann::json& figures, const std::string& text) {
  if (json)
    std::cout << figures.dump(2) << "\n";
  else
    std::cout << text;
}

}  // namespace castforge::cli

int main(int argc, char** argv) {
  CLI::App app{"castforge: personalized 3D-printed orthopedic casts from a body scan and skin temperatures.\n"
               "Lengths are millimetres, forces newtons, stresses MPa, temperatures degrees Celsius."};
  app.require_subcommand(1);
  app.set_version_flag("--version", "castforge 0.1.0");
  std::string backend;
  app.add_option("--backend", backend,
                 "Kernel backend: auto (Vulkan on a real GPU, native C++ when the only Vulkan device is a CPU driver), "
                 "gpu or cpu; the same as CASTFORGE_BACKEND")
      ->each([](const std::string& value) {
        castforge::gpu::parseBackend(value);  // validates: InputError names the value
        ::setenv("CASTFORGE_BACKEND", value.c_str(), 1);
      });
  castforge::cli::addDevicesCommand(app);
  castforge::cli::addInfoCommand(app);
  castforge::cli::addSampleCommand(app);
  castforge::cli::addTrimCommand(app);
  castforge::cli::addThermalCommand(app);
  castforge::cli::addThermalInfoCommand(app);
  castforge::cli::addCaptureCommand(app);
  castforge::cli::addPatternCommand(app);
  castforge::cli::addFeaCommand(app);
  castforge::cli::addDesignCommand(app);
  castforge::cli::addOuterLayerCommand(app);
  castforge::cli::addInnerLayerCommand(app);
  castforge::cli::addSwellCommand(app);
  castforge::cli::addServerCommands(app);
  castforge::cli::addViewCommand(app);
  castforge::installInterruptHandlers();  // Ctrl-C cancels through the pipeline (core/output_folder.h)
  try {
    std::vector<std::string> names;
    for (const auto* sub : app.get_subcommands({})) names.push_back(sub->get_name());
    if (argc > 1 && argv[1][0] != '-' && std::find(names.begin(), names.end(), argv[1]) == names.end()) {
      std::string list;
      for (const auto& n : names) list += (list.empty() ? "" : ", ") + n;
      throw castforge::InputError(std::string("unknown command '") + argv[1] + "' (expected " + list + "; see castforge --help)");
    }
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    if (e.get_exit_code() == 0) return app.exit(e);
    std::cerr << "castforge: " << e.what() << " (see castforge --help)\n";
    return 2;
  } catch (const castforge::InputError& e) {
    std::cerr << "castforge: " << e.what() << "\n";
    return 2;
  } catch (const castforge::Cancelled& e) {
    std::cerr << "castforge: " << e.what() << " (interrupted: the output folder was left as it was)\n";
    return 130;  // the shell's code for a run ended by SIGINT
  } catch (const std::filesystem::filesystem_error& e) {
    // A path the user gave cannot be created or read (a file where a folder is expected, no permission).
    std::cerr << "castforge: " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "castforge: error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
