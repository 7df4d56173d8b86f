// castforge capture: camera poses found from the thermal images themselves (a handheld camera's
// views with rough hints), written as a capture that castforge design reads unchanged.
#include <iomanip>
#include <iostream>
#include <sstream>

#include "commands.h"
#include "core/error.h"
#include "mesh/limb_axis.h"
#include "mesh/mesh_io.h"
#include "thermal/camera_registration.h"

namespace castforge::cli {

namespace {

struct CaptureArgs {
  std::string scan, capture, output, units = "auto", intrinsics, body_part;
  std::vector<std::string> T, tau;
  double distance_mm = 500, height_fraction = 0.5, start_angle_deg = 0;
  std::optional<double> emissivity;
  bool estimate_focal = false, no_temperature = false, json = false;
};

void runCapture(const CaptureArgs& a) {
  mesh::LimbUnits units;
  const mesh::TriangleMesh scan = mesh::readLimbMesh(a.scan, a.units, "--units", &units);
  if (units.guessed) std::cerr << "castforge capture: warning: " << units.warning << "\n";
  thermal::Capture capture;
  if (!a.capture.empty()) {
    capture = thermal::loadCapture(a.capture, scan);
  } else {
    thermal::ImageSetOptions o;
    o.distance_mm = a.distance_mm;
    o.height_fraction = a.height_fraction;
    o.start_angle_deg = a.start_angle_deg;
    if (!a.intrinsics.empty()) o.intrinsics_file = a.intrinsics;
    o.radiometric.emissivity = a.emissivity;
    capture = thermal::captureFromImages({a.T.begin(), a.T.end()}, {a.tau.begin(), a.tau.end()}, o);
  }
  if (!a.body_part.empty()) capture.body_part = a.body_part;
  const thermal::Capture original = capture;
  thermal::RegistrationOptions ro;
  ro.estimate_focal = a.estimate_focal;
  ro.refine_with_temperature = !a.no_temperature;
  const thermal::CaptureRegistration r = thermal::registerCapture(scan, capture, ro);
  thermal::writeRegisteredCapture(a.output, scan, original, capture, r);

  nlohmann::json j = nlohmann::json::array();
  std::ostringstream t;
  t << "wrote " << a.output << ": capture.json, registration.json, overlays/\n";
  t << "  view          IoU    contour px  angle +-deg  turned deg  start                           time s\n";
  for (const auto& v : r.views) {
    j.push_back({{"view", v.view}, {"registered", v.registered}, {"shows_limb", v.shows_limb}, {"iou", v.iou},
                 {"contour_distance_px", v.contour_distance_px}, {"angle_uncertainty_deg", v.angle_uncertainty_deg},
                 {"uncertain", v.uncertain}, {"seconds", v.seconds}});
    t << "  " << std::left << std::setw(12) << v.view << std::right << std::fixed;
    if (!v.registered) {
      t << "  (posed in the input: kept)\n";
      continue;
    }
    if (!v.shows_limb) {
      t << "  left out: " << v.note << "\n";
      continue;
    }
    t << std::setprecision(3) << std::setw(7) << v.iou << std::setprecision(2) << std::setw(12) << v.contour_distance_px
      << std::setprecision(1) << std::setw(13) << v.angle_uncertainty_deg << std::setw(12) << v.temperature_shift_deg << "  "
      << std::left << std::setw(32) << v.winning_start_text << std::right << std::setprecision(2) << v.seconds
      << (v.uncertain ? "  uncertain" : "") << "\n";
  }
  for (const auto& w : r.warnings) std::cerr << "castforge capture: warning: " << w << "\n";
  printResult(a.json, nlohmann::json{{"output", a.output}, {"views", j}, {"warnings", r.warnings}}, t.str());
}

}  // namespace

void addCaptureCommand(CLI::App& app) {
  auto a = std::make_shared<CaptureArgs>();
  auto* cmd = app.add_subcommand(
      "capture",
      "Find the camera poses of thermal views from the images themselves (the limb's silhouette against the scan's, then "
      "agreement in temperature between overlapping views): a handheld camera's FLIR files with rough hints become a capture "
      "castforge design reads (docs/capture-format.md, \"Views without a pose\")");
  cmd->add_option("--scan", a->scan, "The limb's scan (STL, OBJ, PLY, OFF) the cameras are placed around")->required();
  auto* capture = cmd->add_option("--capture", a->capture, "capture.json whose views have a \"hint\" (and intrinsics-only camera files or FLIR images)");
  auto* T = cmd->add_option("--T", a->T, "T images (or a folder of FLIR files), in order around the limb")->expected(1, 8);
  auto* tau = cmd->add_option("--tau", a->tau, "tau images (or a folder of FLIR files), in order around the limb")->expected(1, 8);
  capture->excludes(T)->excludes(tau);
  T->needs(tau);
  tau->needs(T);
  cmd->add_option("-o,--output", a->output, "Output folder: capture.json, the camera files, the images, overlays/, registration.json")->required();
  cmd->add_option("--units", a->units, "Units of the scan: auto, mm, cm, m or in")->capture_default_str();
  cmd->add_option("--distance-mm", a->distance_mm, "With --T/--tau: the hint's distance from the limb axis, mm")->capture_default_str();
  cmd->add_option("--height-fraction", a->height_fraction, "With --T/--tau: the hint's height along the limb, 0 to 1")->capture_default_str();
  cmd->add_option("--start-angle-deg", a->start_angle_deg, "With --T/--tau: the first view's hint angle in the rig's convention")->capture_default_str();
  cmd->add_option("--intrinsics", a->intrinsics, "With --T/--tau: a camera file with the intrinsics of every view (default: each FLIR file's field of view)");
  cmd->add_option("--emissivity", a->emissivity, "With --T/--tau: the skin's emissivity for every FLIR file (clinical: 0.98)");
  cmd->add_option("--body-part", a->body_part, "The body part written into capture.json (forearm, lower-leg, neck, wrist)");
  cmd->add_flag("--estimate-focal", a->estimate_focal, "Fit the focal length too (an uncalibrated camera)");
  cmd->add_flag("--no-temperature-refinement", a->no_temperature, "Silhouettes only: do not turn overlapping views to agree in temperature");
  cmd->add_flag("--json", a->json, "Print the registration as JSON");
  cmd->callback([a] {
    if (a->capture.empty() && a->T.empty()) throw InputError("castforge capture needs --capture IN.json or --T ... --tau ...");
    runCapture(*a);
  });
}

}  // namespace castforge::cli
