#pragma once
// @brief The castforge subcommands. Each add*Command registers its options and its callback on the
// app; the callback throws castforge::InputError / castforge::Error, which main() turns into one
// line on stderr and exit code 2 / 1.

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>
#include <string>

#include "mesh/trim.h"

namespace castforge::cli {

void addDevicesCommand(CLI::App& app);
void addInfoCommand(CLI::App& app);
void addSampleCommand(CLI::App& app);
void addTrimCommand(CLI::App& app);
void addThermalCommand(CLI::App& app);
/// `castforge thermal-info FILE`: a FLIR radiometric file's calibration and temperatures.
void addThermalInfoCommand(CLI::App& app);
/// `castforge capture`: camera poses from the thermal images (thermal/camera_registration.h).
void addCaptureCommand(CLI::App& app);
void addPatternCommand(CLI::App& app);
void addFeaCommand(CLI::App& app);
void addDesignCommand(CLI::App& app);
/// `castforge outer-layer`: the second paper's rigid outer layer (design_command.cpp, with design's input flags).
void addOuterLayerCommand(CLI::App& app);
void addInnerLayerCommand(CLI::App& app);
void addSwellCommand(CLI::App& app);
/// `castforge serve`, `worker`, `token`, `submit`: the design server (server_commands.cpp, docs/server.md).
void addServerCommands(CLI::App& app);
/// `castforge view` (a one-line error when the build has no viewer).
void addViewCommand(CLI::App& app);

/// "px,py,pz,nx,ny,nz" (mm) -> a cutting plane keeping the side the normal points to (normalized);
/// InputError naming the text for anything else.
mesh::CuttingPlane parsePlane(const std::string& text);

/// For options held in an unsigned type: "-5" is refused as negative (CLI11 would wrap it to
/// 18446744073709551611). A validator runs on the text before the conversion.
inline const CLI::Validator kNotNegative(
    [](std::string& text) {
      const auto first = text.find_first_not_of(" \t");
      return first != std::string::npos && text[first] == '-' ? std::string("must not be negative (got " + text + ")")
                                                             : std::string();
    },
    "NOT NEGATIVE");

/// Prints `figures` as one JSON object when --json was given, else the human-readable `text`.
void printResult(bool json, const nlohmann::json& figures, const std::string& text);

}  // namespace castforge::cli
