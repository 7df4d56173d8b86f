// castforge: designs personalized 3D-printed orthopedic casts. See README.md.
#include <cstdio>
#include <iostream>

#include "commands.h"
#include "core/error.h"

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
  castforge::cli::addDevicesCommand(app);
  castforge::cli::addInfoCommand(app);
  castforge::cli::addSampleCommand(app);
  castforge::cli::addTrimCommand(app);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    if (e.get_exit_code() == 0) return app.exit(e);
    std::cerr << "castforge: " << e.what() << " (see castforge --help)\n";
    return 2;
  } catch (const castforge::InputError& e) {
    std::cerr << "castforge: " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "castforge: error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
