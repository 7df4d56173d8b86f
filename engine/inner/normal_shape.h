#pragma once
// @brief The limb's normal (healed) shape S_n for the inner layer (the consistently-fitting paper's
// section 5.1): a scan of the healthy counterpart limb, mirrored and rigidly registered onto the
// swollen one by ICP on the cast's two ends (where the limb does not swell), or, without one, a
// prediction: the swollen surface moved inward along its normals by a swelling profile (CF names
// this prediction as future work). The same profile outward makes a swollen test shape from a
// normal scan.
//
//   mesh::TriangleMesh normal = swellAlongNormals(region, axis, {}, -1.0);  // predicted S_n
//   NormalRegistration reg = registerNormalScan(region, axis, healthy_scan, {});
//
// Profile: the circumference changes by peak_fraction at peak_position (0 = end 0, 1 = end 1, along
// the axis between the end loops) and by sin^2-shaped less towards both ends, 0 on the end loops and
// beyond. A vertex moves by peak_fraction x w(s) x r(t) (r(t): the section's mean radius about the
// axis at its axial position): a closed convex section offset by d gains 2 pi d of circumference.

#include <string>
#include <string_view>
#include <vector>

#include "mesh/limb_axis.h"
#include "mesh/triangle_mesh.h"

namespace castforge::inner {

struct SwellingProfile {
  double peak_fraction = 0.08;   ///< circumference change at the peak (8 %: a swollen fracture site)
  double peak_position = 0.5;    ///< where along the cast, 0 (end 0) to 1 (end 1)
};
void validate(const SwellingProfile& profile, std::string_view path);

/// The profile's weight w(s) in [0, 1] at the relative position s along the cast.
double swellingWeight(const SwellingProfile& profile, double s);

/// `region` moved along its outward vertex normals by sign x the profile (sign -1: shrink, the
/// predicted normal shape; +1: inflate). The triangles and properties are kept. Throws InputError for
/// a region without two end loops or an invalid profile.
mesh::TriangleMesh swellAlongNormals(const mesh::TriangleMesh& region, const mesh::LimbAxis& axis, const SwellingProfile& profile,
                                     double sign);

struct RegistrationOptions {
  bool mirror = true;            ///< the scan is of the counterpart limb (left for right)
  double anchor_mm = 20;         ///< the ends' bands, axial distance from each end loop, used by ICP
  int max_iterations = 60;
};
void validate(const RegistrationOptions& options, std::string_view path);

struct NormalRegistration {
  mesh::TriangleMesh normal;       ///< the scan moved onto the swollen region (all of it)
  double anchor_rms_mm = 0, anchor_max_mm = 0;  ///< the anchors' distances to it after ICP
  std::size_t anchors = 0;
  int iterations = 0;
  bool mirrored = false;
  std::string start;               ///< which initial alignment won ("as given", "principal axes, turn 90 deg", ...)
};

/// Throws InputError for an invalid scan or options; Error when ICP finds no alignment with anchors.
NormalRegistration registerNormalScan(const mesh::TriangleMesh& swollen_region, const mesh::LimbAxis& axis,
                                      mesh::TriangleMesh scan, const RegistrationOptions& options = {});

}  // namespace castforge::inner
