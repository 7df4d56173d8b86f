#pragma once
// @brief Camera poses found from the thermal images themselves: a handheld camera's view, known only
// roughly ("about 90 degrees around the limb, half a metre away"), registered to the scan by its
// silhouette (the warm limb against the cooler room) and refined so that overlapping views agree in
// temperature.
//
//   castforge::thermal::RegistrationOptions o;
//   auto r = castforge::thermal::registerCapture(scan, capture, o);   // fills every unposed view's camera
//   for (const auto& v : r.views) std::printf("%s IoU %.3f, +-%.1f deg\n", v.view.c_str(), v.iou, v.angle_uncertainty_deg);
//
// Method (docs/capture-format.md, "Views without a pose"):
// 1. The limb's silhouette in the image: Otsu's threshold of the temperatures, opened, its largest
//    connected part (a warm table edge apart from the limb drops out), undistorted to the pinhole.
// 2. The pose in the limb's cylindrical frame (mesh::limbAxis): angle around the axis, height along
//    it, distance from it, and the camera's yaw, pitch and roll against looking at the axis (plus the
//    focal length when estimate_focal); the hint in the rig's convention is the first guess.
// 3. The cost: the symmetric contour distance between the scan's rendered silhouette and the
//    image's (each contour pixel's distance to the other contour, truncated at
//    contour_truncation_px so that a hand holding the limb or a warm blob costs a constant, not a
//    pull), in full-resolution pixels. Nelder-Mead from every start (the hint turned by
//    start_angles_deg and scaled by start_distance_factors) on a quarter-size image, the best three
//    again at half size, the best at full size.
// 4. The rotation about a near-cylindrical limb's axis changes its silhouette only to second order,
//    so castforge measures how well it is fixed: the cost profile over angles around the found one
//    (each angle with the other five parameters re-fitted); angle_uncertainty_deg is the half-width
//    where the cost stays within uncertainty_cost_px of its minimum. A view whose uncertainty exceeds
//    uncertain_angle_deg is flagged as uncertain.
// 5. Views of one set that overlap are then turned about the axis together so that they agree in
//    temperature on the skin both see (the mean squared difference of their samples), within each
//    view's silhouette-allowed range: the angles between views come from the skin's thermal pattern,
//    the common angle from the silhouettes.
// A view whose silhouette is too small or never fits (IoU below min_iou) does not show the limb: it
// is reported and left out.

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "core/progress.h"
#include "mesh/triangle_mesh.h"
#include "thermal/camera.h"
#include "thermal/capture.h"

namespace castforge::thermal {

struct RegistrationOptions {
  std::vector<double> start_angles_deg{-20, -10, 0, 10, 20};  ///< starts around the hint's angle
  std::vector<double> start_distance_factors{0.92, 1.0, 1.08};  ///< around the distance that matches the silhouette's size
  double contour_truncation_px = 20;   ///< a contour pixel farther than this from the other contour costs this
  double uncertainty_cost_px = 0.15;   ///< the cost rise that bounds the angle's uncertainty interval, px
  double uncertainty_range_deg = 12;   ///< the profile is searched this far on each side
  double uncertain_angle_deg = 3;      ///< a larger uncertainty flags the view
  double min_silhouette_fraction = 0.005;  ///< of the image's pixels: a smaller warm region shows no limb
  double min_iou = 0.6;                ///< a fit below it shows no limb (or the wrong body)
  double certain_iou = 0.97;           ///< a fit below it is flagged uncertain (something warm touches the limb)
  double min_coverage = 0.6;           ///< when views are left out, the rest must see this area share of the scan
  bool estimate_focal = false;         ///< fit the focal length too (cameras without calibration)
  bool refine_with_temperature = true; ///< step 5
  Progress progress;
  /// InputError naming the field for an empty start list, non-positive factors or tolerances.
  void validate() const;
};

struct ViewRegistration {
  std::string view;                 ///< "T/front"
  Camera camera;                    ///< the pose found (the input camera when the view was posed)
  bool registered = false;          ///< false: the view had a pose and was left as it was
  bool shows_limb = true;           ///< false: left out of the capture (note says why)
  bool converged = false;           ///< the final Nelder-Mead stage met its tolerance
  bool uncertain = false;           ///< angle_uncertainty_deg > uncertain_angle_deg
  double iou = 0;                   ///< overlap of the scan's silhouette and the image's
  double contour_distance_px = 0;   ///< the symmetric truncated contour distance, full-size pixels
  int winning_start = -1;           ///< index into the starts (angle-major)
  std::string winning_start_text;   ///< "angle +10 deg, distance x1.00"
  double angle_uncertainty_deg = 0; ///< about the limb axis: two standard errors of step 4's estimate, then of step 5's common angle
  double valley_half_width_deg = 0; ///< where the silhouette cost stays within uncertainty_cost_px of its minimum
  double centre_uncertainty_mm = 0; ///< the camera centre's arc for that angle at its distance
  double temperature_shift_deg = 0; ///< the turn step 5 added
  double silhouette_threshold_celsius = 0;
  double seconds = 0;
  std::string note;
};

struct CaptureRegistration {
  std::vector<ViewRegistration> views;  ///< T views, then tau views, in the capture's order
  std::vector<std::string> warnings;
};

/// The warm limb's mask (1 = limb) of a thermal image in its own (distorted) pixels, and the
/// temperature threshold used.
std::vector<uint8_t> limbSilhouette(const ThermalImage& image, double* threshold_celsius = nullptr);

/// Registers every view of `capture` whose `hint` is set and whose pose is unknown (ThermalView::posed
/// false), writing the found camera into the view. Views that show no limb are removed from their set
/// and reported. Throws InputError naming the views when a set is left without any view, or with views
/// that together see less than min_coverage of the scan.
CaptureRegistration registerCapture(const mesh::TriangleMesh& scan, Capture& capture, const RegistrationOptions& options = {});

/// One view from its hint (for tests and tools); `posed` views are registered from their own pose
/// taken as the hint's place.
ViewRegistration registerView(const mesh::TriangleMesh& scan, const ThermalView& view, const PoseHint& hint,
                              const RegistrationOptions& options = {});

/// An overlay picture of a view: its thermal image (inferno) with the scan's silhouette contour under
/// `camera` drawn over it (green) and, when given, under `hint_camera` (grey). PNG bytes.
std::string registrationOverlayPng(const mesh::TriangleMesh& scan, const ThermalView& view, const Camera& camera,
                                   const Camera* hint_camera = nullptr);

/// How far a found pose lies from a known one: the rotation between them, the distance between their
/// centres, and the mean distance between the pixels the two put each vertex the known camera sees
/// (depth-tested) at: the error that matters, ~1-2 mm on the skin per 2 px at 400 mm.
struct PoseError {
  double rotation_deg = 0;
  double centre_mm = 0;
  double mean_reprojection_px = 0;
  std::size_t vertices = 0;  ///< seen by the known camera
};
PoseError poseError(const mesh::TriangleMesh& scan, const Camera& known, const Camera& found);

/// A capture of views without poses from image files in the order they were taken around the limb:
/// view i of n gets the hint angle start_angle_deg + i * 360 / n, `distance_mm`, `height_fraction`.
/// A path that is a folder stands for its FLIR files (.jpg, .jpeg, .fff) in name order. Each FLIR
/// file's intrinsics come from its field of view unless `intrinsics_file` (an OpenCV camera file with
/// intrinsics only, for every view) is given; other images need it. InputError names the file.
struct ImageSetOptions {
  double distance_mm = 500;
  double height_fraction = 0.5;
  double start_angle_deg = 0;
  std::optional<std::filesystem::path> intrinsics_file;
  RadiometricOverrides radiometric;  ///< for every FLIR file (e.g. emissivity 0.98)
};
Capture captureFromImages(const std::vector<std::filesystem::path>& T_paths, const std::vector<std::filesystem::path>& tau_paths,
                          const ImageSetOptions& options);

/// Writes a registered capture into `folder` (all or nothing, core/output_folder.h): capture.json
/// whose views name a camera file each with the pose found (<set>_<view>.yml, as writeCapture writes
/// them) and the view's own image file copied beside it (a FLIR file stays a FLIR file, with its
/// overrides); overlays/<set>_<view>.png (registrationOverlayPng, the hint's silhouette in grey);
/// registration.json (per view: registered, shows_limb, iou, contour_distance_px, winning_start,
/// angle_uncertainty_deg, centre_uncertainty_mm, temperature_shift_deg, converged, uncertain, note,
/// seconds; and the warnings). `original` is the capture before registration (for the hints'
/// overlays and the views left out).
void writeRegisteredCapture(const std::filesystem::path& folder, const mesh::TriangleMesh& scan, const Capture& original,
                            const Capture& registered, const CaptureRegistration& registration);

/// The camera a hint describes, in the rig's convention (rigCameras with one camera).
Camera hintCamera(const mesh::TriangleMesh& scan, const CameraIntrinsics& intrinsics, const PoseHint& hint);

}  // namespace castforge::thermal
