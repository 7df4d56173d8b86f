// castforge thermal-info: what a FLIR radiometric file holds (calibration, scene parameters, raw
// image) and the temperatures it gives.
#include <iomanip>
#include <iostream>
#include <sstream>

#include "commands.h"
#include "core/error.h"
#include "thermal/flir.h"

namespace castforge::cli {

namespace {

struct ThermalInfoArgs {
  std::string file;
  bool json = false;
  std::optional<double> emissivity, distance_mm, reflected_celsius;
};

void runThermalInfo(const ThermalInfoArgs& a) {
  const thermal::FlirFile f = thermal::readFlirFile(a.file);
  const thermal::RadiometricOverrides overrides{a.emissivity, a.distance_mm, a.reflected_celsius};
  const thermal::ThermalImage image = thermal::flirCelsius(f, overrides);
  const thermal::FlirConstants c = thermal::applyOverrides(f.constants, overrides, f.source);
  const thermal::FlirStatistics s = thermal::flirStatistics(f, image);

  nlohmann::ordered_json j;
  j["file"] = a.file;
  j["container"] = f.container;
  j["creator_software"] = f.creator_software;
  j["camera_model"] = f.camera_model;
  j["camera_serial"] = f.camera_serial;
  j["lens_model"] = f.lens_model;
  j["width"] = f.raw.width;
  j["height"] = f.raw.height;
  j["raw_encoding"] = f.raw.encoding;
  j["raw_byte_swapped"] = f.raw.byte_swapped;
  j["field_of_view_deg"] = f.field_of_view_deg;
  j["raw"] = {{"median", f.raw_value_median}, {"range", f.raw_value_range},
              {"image", {{"min", s.raw_min}, {"median", s.raw_median}, {"max", s.raw_max}}}};
  j["celsius"] = {{"min", s.celsius_min}, {"mean", s.celsius_mean}, {"max", s.celsius_max}};
  j["constants"] = {{"planck_r1", c.planck_r1},
                    {"planck_r2", c.planck_r2},
                    {"planck_b", c.planck_b},
                    {"planck_f", c.planck_f},
                    {"planck_o", c.planck_o},
                    {"emissivity", c.emissivity},
                    {"object_distance_m", c.object_distance_m},
                    {"reflected_celsius", c.reflected_celsius},
                    {"atmospheric_celsius", c.atmospheric_celsius},
                    {"ir_window_celsius", c.ir_window_celsius},
                    {"ir_window_transmission", c.ir_window_transmission},
                    {"relative_humidity", c.relative_humidity},
                    {"atmospheric_trans_alpha1", c.atmospheric_alpha1},
                    {"atmospheric_trans_alpha2", c.atmospheric_alpha2},
                    {"atmospheric_trans_beta1", c.atmospheric_beta1},
                    {"atmospheric_trans_beta2", c.atmospheric_beta2},
                    {"atmospheric_trans_x", c.atmospheric_x},
                    {"camera_range_min_celsius", c.camera_range_min_celsius},
                    {"camera_range_max_celsius", c.camera_range_max_celsius}};
  j["atmospheric_transmission"] = thermal::RadiometricModel(c, f.source).transmission();
  j["visible_image"] = f.visible_image.empty() ? nlohmann::ordered_json(nullptr)
                                               : nlohmann::ordered_json{{"width", f.visible_width}, {"height", f.visible_height},
                                                                        {"bytes", f.visible_image.size()}};

  std::ostringstream t;
  t << std::setprecision(6);
  t << a.file << ": FLIR " << (f.container == "jpeg" ? "radiometric JPEG" : "FFF record") << " from " << f.creator_software
    << (f.camera_model.empty() ? "" : ", camera " + f.camera_model) << "\n";
  t << "  raw thermal image   " << f.raw.width << " x " << f.raw.height << " " << f.raw.encoding
    << (f.raw.encoding == "png" ? (f.raw.byte_swapped ? " (byte-swapped)" : " (standard byte order)") : "") << ", field of view "
    << f.field_of_view_deg << " deg\n";
  t << "  raw values          camera median " << f.raw_value_median << ", range " << f.raw_value_range << "; image " << s.raw_min
    << " .. " << s.raw_max << ", median " << s.raw_median << "\n";
  t << "  temperature         " << std::fixed << std::setprecision(2) << s.celsius_min << " .. " << s.celsius_max << " degC, mean "
    << s.celsius_mean << "\n"
    << std::defaultfloat << std::setprecision(6);
  t << "  Planck              R1 " << c.planck_r1 << ", R2 " << c.planck_r2 << ", B " << c.planck_b << ", F " << c.planck_f << ", O "
    << c.planck_o << "\n";
  t << "  scene               emissivity " << c.emissivity << ", object distance " << c.object_distance_m << " m, reflected "
    << c.reflected_celsius << " degC, atmosphere " << c.atmospheric_celsius << " degC at " << c.relative_humidity * 100
    << " % humidity (transmission " << thermal::RadiometricModel(c, f.source).transmission() << ")\n";
  t << "  IR window           " << c.ir_window_celsius << " degC, transmission " << c.ir_window_transmission << "\n";
  t << "  atmosphere model    alpha1 " << c.atmospheric_alpha1 << ", alpha2 " << c.atmospheric_alpha2 << ", beta1 " << c.atmospheric_beta1
    << ", beta2 " << c.atmospheric_beta2 << ", X " << c.atmospheric_x << "\n";
  if (!f.visible_image.empty())
    t << "  visible image       " << f.visible_width << " x " << f.visible_height << " (" << f.visible_image.size() << " bytes)\n";
  printResult(a.json, j, t.str());
}

}  // namespace

void addThermalInfoCommand(CLI::App& app) {
  auto args = std::make_shared<ThermalInfoArgs>();
  auto* cmd = app.add_subcommand("thermal-info",
                                 "What a FLIR radiometric file (R-JPEG or .fff) holds: the camera's calibration (Planck R1, R2, B, F, O), the "
                                 "scene parameters, the raw image's size, median and range, and the temperatures it gives (docs/thermal.md)");
  cmd->add_option("file", args->file, "FLIR radiometric JPEG or FFF file")->required();
  cmd->add_flag("--json", args->json, "Print one JSON object instead of the table");
  cmd->add_option("--emissivity", args->emissivity, "Override the camera's emissivity (skin: 0.98)");
  cmd->add_option("--distance-mm", args->distance_mm, "Override the object distance, mm");
  cmd->add_option("--reflected-celsius", args->reflected_celsius, "Override the reflected apparent temperature, degC");
  cmd->callback([args] { runThermalInfo(*args); });
}

}  // namespace castforge::cli
