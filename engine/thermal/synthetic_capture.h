#pragma once
// @brief Synthetic thermal captures: smooth, seed-controlled skin-temperature fields tau (neutral nude
// skin) and T (right after 30 min under plastic film, T >= tau) on a body-part mesh, and radiometric
// images of them rendered by CPU ray casting (CGAL AABB tree) through the distorted camera model. A
// code path independent of the thermal-mapping rasterizer, so the mapping can be tested against
// known fields. Model, renderer and measured times: docs/synthetic-capture.md.
//
//   using namespace castforge::thermal;
//   mesh::TriangleMesh arm = sample::generateSample(sample::BodyPart::Forearm, {});
//   ThermalFields fields = syntheticThermalFields(arm, {.seed = 3});           // degC per vertex
//   Capture capture = renderSyntheticCapture(arm, fields, {.body_part = "forearm"});  // 4 views x {T, tau}
//   ThermalImage img = renderThermalImage(arm, fields.T, capture.T[0].camera, 24.0);

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "core/progress.h"
#include "mesh/triangle_mesh.h"
#include "sample/body_part.h"
#include "thermal/camera.h"
#include "thermal/capture.h"
#include "thermal/thermal_image.h"

namespace castforge::thermal {

/// Per-vertex skin temperatures, degC, each of size #V; T[v] >= tau[v].
struct ThermalFields {
  std::vector<double> T;    ///< after 30 min under plastic film
  std::vector<double> tau;  ///< neutral nude skin
};

struct SyntheticFieldOptions {
  /// Selects the axial tau profile and the warm-region widths (table in docs/synthetic-capture.md).
  sample::BodyPart part = sample::BodyPart::Forearm;
  uint64_t seed = 0;            ///< any value; the same seed gives bit-identical fields
  int warm_regions = 3;         ///< smooth warm bumps of T - tau, 0 to 16
  double tau_min_celsius = 31;  ///< tau stays in [tau_min, tau_max]
  double tau_max_celsius = 34;
  double max_rise_celsius = 4;  ///< T - tau stays in [0, max_rise]; the strongest region reaches ~max_rise
};

/// tau: smooth ramp along the limb axis (the line through the centres of a tube's two end loops,
/// else the principal axis) plus gentle axial and circumferential waves; T = tau + rise, rise = a
/// small smooth base plus `warm_regions` warm regions (rounded cones in 3D distance from seed-chosen
/// surface points, radii 5.5-9 cm by part) combined as a soft union. Throws InputError for an empty
/// mesh or options out of range (naming the field and value).
ThermalFields syntheticThermalFields(const mesh::TriangleMesh& mesh, const SyntheticFieldOptions& options);

/// A ray-cast hit: the first surface point along a pixel's ray.
struct RayHit {
  uint32_t face = 0;            ///< index into mesh.triangles
  Eigen::Vector3d point;        ///< world frame, mm
  Eigen::Vector3d barycentric;  ///< weights of the face's vertices 0, 1, 2 (sum 1)
  double distance_mm = 0;       ///< from the camera centre
};

/// Normalized, undistorted image coordinates (x/z, y/z in the camera frame) of a distorted pixel:
/// the inverse of Camera::projectDistorted, by cv::undistortPoints' fixed-point iteration run to
/// convergence and polished by Newton steps.
Eigen::Vector2d undistortPixel(const CameraIntrinsics& intrinsics, const Eigen::Vector2d& pixel);

/// Stateful renderer: builds the AABB tree of the mesh's non-degenerate triangles once and casts rays
/// for any number of images (rows in parallel with TBB). The mesh must outlive the caster.
class ThermalRayCaster {
 public:
  explicit ThermalRayCaster(const mesh::TriangleMesh& mesh);
  ~ThermalRayCaster();
  ThermalRayCaster(ThermalRayCaster&&) noexcept;
  ThermalRayCaster& operator=(ThermalRayCaster&&) noexcept;

  /// The first hit of the ray through pixel (u, v) (distorted image, (0, 0) = centre of the top-left
  /// pixel), or nullopt when the ray misses the mesh.
  std::optional<RayHit> castPixel(const Camera& camera, const Eigen::Vector2d& pixel) const;

  /// An image of the camera's size: each pixel = barycentric interpolation of `vertex_celsius` (#V)
  /// at its ray's first hit, `ambient_celsius` where the ray misses. `progress` is called from the
  /// calling thread between bands of rows (stage "synthetic capture: ray casting", fraction of rows
  /// done scaled into [progress_begin, progress_end]); returning false throws Cancelled.
  ThermalImage render(const std::vector<double>& vertex_celsius, const Camera& camera, double ambient_celsius,
                      const Progress& progress = {}, double progress_begin = 0, double progress_end = 1) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// One image without keeping the tree (builds a ThermalRayCaster).
ThermalImage renderThermalImage(const mesh::TriangleMesh& mesh, const std::vector<double>& vertex_celsius,
                                const Camera& camera, double ambient_celsius, const Progress& progress = {});

/// Smallest rig distance (mm from the limb axis) at which every vertex, seen by every rig camera
/// through the ideal pinhole, lies inside the image shrunk by `margin_fraction` of each half-size
/// around the principal point: the limb's length fits the image height and its width the image
/// width. Exact for the pinhole (the rig cameras move along their optical axes as the distance
/// changes); lens distortion is not taken into account.
double rigDistanceToFit(const mesh::TriangleMesh& mesh, const RigOptions& rig, double margin_fraction = 0.1);

struct SyntheticCaptureOptions {
  /// 4 views with the default intrinsics (640 x 480, fx = fy = 600). distance_mm = 0 (default) means
  /// rigDistanceToFit(mesh, rig, fit_margin_fraction); a positive value is used as given.
  RigOptions rig{.count = 4, .distance_mm = 0};
  double fit_margin_fraction = 0.1;  ///< in [0, 0.9)
  double ambient_celsius = 24;       ///< value of pixels whose ray misses the limb
  /// Standard deviation of per-pixel sensor noise, degC (0 = none), added to every pixel: a sum of 4
  /// uniform variates from the seed (approximately Gaussian, bounded by +-2 sqrt(3) sigma).
  double noise_celsius = 0;
  uint64_t seed = 0;      ///< noise seed
  std::string body_part;  ///< copied into Capture::body_part when non-empty
  Progress progress;      ///< stage "synthetic capture: ray casting", over all 2 x count images
};

/// What a clinic's picture has besides the limb, for tests of the camera registration: a warm strip
/// along the bottom rows (a table edge) and a warm disc (a hand holding the limb) just touching the
/// limb's right side at mid-height. Pixels warmer than limb_above_celsius are the limb and stay.
struct ThermalClutter {
  int strip_rows = 25;
  double strip_celsius = 33;
  int blob_radius_px = 35;
  double blob_celsius = 34;
  double limb_above_celsius = 28;
};
void addThermalClutter(ThermalImage& image, const ThermalClutter& clutter = {});

/// The T and tau sets of one rig (same cameras for both): views named "T/view<i>" and "tau/view<i>",
/// cameras "view<i>", images rendered by ThermalRayCaster, ambient and body part filled in. Throws
/// InputError for fields whose sizes differ from #V or options out of range.
Capture renderSyntheticCapture(const mesh::TriangleMesh& mesh, const ThermalFields& fields,
                               const SyntheticCaptureOptions& options);

}  // namespace castforge::thermal
