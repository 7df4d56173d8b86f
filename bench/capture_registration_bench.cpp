// Issue 29: camera poses found from the thermal images. For each sample body part: the synthetic
// capture (known poses), the poses removed, hints off by up to 20 degrees in angle and 80 mm in
// distance; every view registered; the errors against the known poses and the time per view.
//
//   build/bench/castforge_bench_capture_registration [--triangles 40000] [--noise 0.1] [--clutter]
#include <chrono>
#include <cstdio>
#include <cstring>
#include <random>
#include <string>

#include "sample/body_part.h"
#include "thermal/camera_registration.h"
#include "thermal/synthetic_capture.h"
#include "thermal/thermal_mapping.h"

using namespace castforge;

int main(int argc, char** argv) {
  std::size_t triangles = 40000;
  double noise = 0;
  bool clutter = false, refine = true;
  std::string only;
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--triangles") && i + 1 < argc) triangles = std::stoul(argv[++i]);
    else if (!std::strcmp(argv[i], "--noise") && i + 1 < argc) noise = std::stod(argv[++i]);
    else if (!std::strcmp(argv[i], "--clutter")) clutter = true;
    else if (!std::strcmp(argv[i], "--only") && i + 1 < argc) only = argv[++i];
    else if (!std::strcmp(argv[i], "--no-temperature")) refine = false;
  }
  std::mt19937_64 rng(29);
  std::uniform_real_distribution<double> unit(-1, 1);
  std::printf("| part | view | rotation error deg | angle error deg | centre error mm | reprojection px | uncertainty deg | turned deg | flagged | IoU | time s |\n|---|---|---|---|---|---|---|---|---|---|---|\n");
  for (const auto part : {sample::BodyPart::Forearm, sample::BodyPart::LowerLeg, sample::BodyPart::Neck, sample::BodyPart::Wrist}) {
    if (!only.empty() && only != sample::bodyPartName(part)) continue;
    const mesh::TriangleMesh scan = sample::generateSample(part, {.target_triangles = triangles, .seed = 0});
    const thermal::ThermalFields fields = thermal::syntheticThermalFields(scan, {.part = part});
    thermal::SyntheticCaptureOptions so;
    so.noise_celsius = noise;
    thermal::Capture known = thermal::renderSyntheticCapture(scan, fields, so);
    thermal::Capture capture = known;
    const double distance = known.T[0].camera.center().norm();  // not exact: only for the hint's scale
    (void)distance;
    const thermal::RigFrame frame = thermal::rigFrame(scan);
    for (auto* set : {&capture.T, &capture.tau})
      for (std::size_t i = 0; i < set->size(); ++i) {
        auto& v = (*set)[i];
        const Eigen::Vector3d c = v.camera.center() - frame.point;
        const Eigen::Vector3d radial = c - c.dot(frame.direction) * frame.direction;
        const double angle = std::atan2(radial.dot(frame.e1), radial.dot(frame.e0)) * 180 / 3.14159265358979323846;
        v.hint = thermal::PoseHint{angle + 20 * unit(rng), radial.norm() + 80 * unit(rng), 0.5};
        v.posed = false;
        if (clutter) thermal::addThermalClutter(v.image);  // a warm table edge and a hand-sized blob touching the limb
      }
    const auto t0 = std::chrono::steady_clock::now();
    thermal::RegistrationOptions ro;
    ro.refine_with_temperature = refine;
    const thermal::CaptureRegistration r = thermal::registerCapture(scan, capture, ro);
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::size_t k = 0;
    for (const auto* set : {&known.T, &known.tau})
      for (const auto& kv : *set) {
        const auto& reg = r.views[k++];
        const thermal::PoseError e = thermal::poseError(scan, kv.camera, reg.camera);
        auto angleOf = [&](const thermal::Camera& c) {
          const Eigen::Vector3d d = c.center() - frame.point;
          const Eigen::Vector3d radial = d - d.dot(frame.direction) * frame.direction;
          return std::atan2(radial.dot(frame.e1), radial.dot(frame.e0)) * 180 / 3.14159265358979323846;
        };
        double angle_error = angleOf(reg.camera) - angleOf(kv.camera);
        angle_error = std::remainder(angle_error, 360.0);
        std::printf("| %s | %s | %.2f | %+.2f | %.1f | %.2f | %.1f | %+.2f | %s | %.3f | %.2f |\n", std::string(sample::bodyPartName(part)).c_str(),
                    kv.name.c_str(), e.rotation_deg, angle_error, e.centre_mm, e.mean_reprojection_px, reg.angle_uncertainty_deg,
                    reg.temperature_shift_deg, reg.uncertain ? "yes" : "no", reg.iou, reg.seconds);
      }
    std::printf("| %s | all %zu views | | | | | | | %.2f total |\n", std::string(sample::bodyPartName(part)).c_str(), r.views.size(), seconds);
    std::fflush(stdout);
  }
}
