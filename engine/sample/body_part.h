#pragma once
// @brief Deterministic sample body parts (forearm, lower leg, neck, wrist): anatomically proportioned
// open tubes meshed with near-equilateral triangles, for tests, benchmarks and demos without a 3D scan.
//
//   using namespace castforge::sample;
//   mesh::TriangleMesh arm = generateSample(BodyPart::Forearm, {});            // nominal, ~120k faces
//   mesh::TriangleMesh leg = generateSample(parseBodyPart("lower-leg"),
//                                           {.target_triangles = 20000, .seed = 7});  // an individual
//
// The tube runs along +z from z = 0 (distal end: wrist, ankle, base of the neck) to z = length_mm.
// +x is the width axis (radio-ulnar, medio-lateral), +y the depth axis pointing dorsal (forearm) or
// anterior (leg, neck). Both ends are open: the mesh has two boundary loops in the planes z = 0 and
// z = length_mm, and the wrist a third, its thumb opening (BodyPartShape::opening). Dimensions and
// meshing are documented in docs/samples.md.

#include "mesh/triangle_mesh.h"

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <string_view>
#include <vector>

namespace castforge::sample {

enum class BodyPart { Forearm, LowerLeg, Neck, Wrist };

/// "forearm", "lower-leg", "neck" or "wrist"; anything else throws InputError naming the value.
BodyPart parseBodyPart(std::string_view name);
/// The name parseBodyPart accepts.
std::string_view bodyPartName(BodyPart part);

struct SampleOptions {
  /// Approximate face count (default 120,000); the mesh lands within 3 % of it. Valid: [500, 20'000'000].
  std::size_t target_triangles = 120000;
  /// 0 (default) = the nominal shape; any other value a deterministic individual variation of it
  /// (lengths and cross-section axes within +-6 %, muscle bulge shifted and scaled).
  uint64_t seed = 0;
};

/// Full axes of the base cross-section (an ellipse, flattened near the distal end) at one height.
struct ShapeStation {
  double height_fraction;  ///< z / length_mm, in [0, 1]
  double width_mm;         ///< extent along x
  double depth_mm;         ///< extent along y, before the bulge is added
};

/// A smooth muscle (or larynx) bump, pushed out along the surface normal of the base cross-section.
struct ShapeBulge {
  double center_fraction;       ///< height of the maximum, z / length_mm
  double half_length_fraction;  ///< the bump is zero beyond center +- this, in units of length_mm
  double amplitude_mm;          ///< outward displacement at the maximum, >= 0
  double direction_rad;         ///< cross-section parameter angle of the maximum (-pi/2 = -y side)
  double half_width_rad;        ///< zero beyond direction +- this, in (0, pi/2]
};

/// An opening through the wall (the wrist's thumb hole): the faces whose centroids lie inside the
/// ellipse of these half axes around the surface point at (center_fraction, direction_rad), measured
/// along z and across it in the cross-section's plane, are left out.
struct ShapeOpening {
  bool present = false;
  double center_fraction = 0;  ///< z / length_mm of its centre, in (0, 1)
  double direction_rad = 0;    ///< cross-section parameter angle of its centre (0 = +x side)
  double half_length_mm = 0;   ///< along z, > 0
  double half_width_mm = 0;    ///< across z, > 0
};

/// An analytic tube: cross-sections interpolated between stations (monotone cubic, so the profile is
/// smooth and never overshoots the stations), an optional distal flattening and one bulge.
struct BodyPartShape {
  BodyPart part = BodyPart::Forearm;
  double length_mm = 0;                ///< z range of the tube, > 0
  std::vector<ShapeStation> stations;  ///< >= 2, increasing height, first at 0 and last at 1
  /// Flattening of the +-y faces at z = 0, in [0, 0.5]: 0 = ellipse, 0.5 = zero curvature at +-y.
  /// The extents stay width x depth; the flattening fades out smoothly by flattening_fraction.
  double flattening = 0;
  double flattening_fraction = 0.3;    ///< z / length_mm where the flattening has vanished, > 0
  ShapeBulge bulge{};
  ShapeOpening opening{};              ///< none but on the wrist
};

/// The documented nominal shape of a body part (table in docs/samples.md).
BodyPartShape nominalShape(BodyPart part);

/// The shape generateSample uses for a seed: nominalShape for seed 0, otherwise a deterministic
/// variation drawn with std::mt19937_64, bit-identical on every platform.
BodyPartShape individualShape(BodyPart part, uint64_t seed);

/// The surface point at height z (mm, in [0, length_mm]) and cross-section parameter angle phi (rad).
/// phi = 0 is the +x side, pi/2 the +y side; phi runs counter-clockwise seen from +z.
Eigen::Vector3d surfacePoint(const BodyPartShape& shape, double z, double phi);

/// Measures of the cross-section at height z, in mm.
struct SectionSize {
  double width_mm;      ///< max x - min x
  double depth_mm;      ///< max y - min y, bulge included
  double perimeter_mm;  ///< circumference
};
SectionSize sectionSize(const BodyPartShape& shape, double z);

/// The sample mesh of a body part; throws InputError for options out of range.
mesh::TriangleMesh generateSample(BodyPart part, const SampleOptions& options);

/// Meshes any valid shape; throws InputError naming the first invalid field or target_triangles.
mesh::TriangleMesh generateSample(const BodyPartShape& shape, std::size_t target_triangles);

}  // namespace castforge::sample
