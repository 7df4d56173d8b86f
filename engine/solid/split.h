#pragma once
// @brief The closed cast solid Q split into two wearable halves (paper 1, "Fabrication": two
// interlocking halves closed by straps), by OpenVDB level-set CSG. See docs/cast-halves.md.
//
//   using namespace castforge;
//   solid::LimbAxis axis = solid::limbAxis(cast_region);          // the cast region (two end loops, any openings)
//   solid::SplitResult split = solid::splitCast(q, axis, {.voxel_size_mm = 0.25});
//   mesh::writeMesh("out/half_a.stl", split.half_a);
//   mesh::write3mf("out/cast.3mf", {{"half_a", &split.half_a}, {"half_b", &split.half_b}});
//   for (const std::string& w : split.warnings) std::puts(w.c_str());  // "seam 1 got no pin ..."
//
// The cutting plane contains the limb axis. It cuts the tube wall along two seams on opposite sides
// of the limb. Half A is the solid on the plane's positive side plus cylindrical pins that stick out
// of its cut face across the plane; half B is the solid on the negative side minus sockets (the pins
// grown by the fit clearance). Pins sit on the seams wherever the wall around them is solid enough
// (the band is web-like, so many seam points lie in holes). Rectangular slots through the wall near
// both ends of the cast, on each half next to each seam, take a strap or cable tie that closes the cast.
// Units: mm, degrees.

#include <Eigen/Core>
#include <array>
#include <string>
#include <string_view>
#include <vector>

#include "core/progress.h"
#include "mesh/limb_axis.h"
#include "mesh/triangle_mesh.h"
#include "solid/cast_solid.h"

namespace castforge::solid {

/// The limb's long axis (mesh/limb_axis.h): the split's plane contains it.
using LimbAxis = mesh::LimbAxis;
using mesh::limbAxis;

/// How the two halves are held together.
enum class SplitFixing {
  /// Paper 1: interlocking pins on the seams and strap slots near both ends.
  PinsAndStraps,
  /// The consistently-fitting paper's outer layer: a row of perforations along both side edges of each
  /// half, matched across the seam, for nylon cable ties.
  CableTies,
};

struct SplitOptions {
  SplitFixing fixing = SplitFixing::PinsAndStraps;
  /// Rotation of the cutting plane about the limb axis, right-handed about axis.direction. At 0 the
  /// plane's normal n is world +y made perpendicular to the axis (world +x if the axis is within 1 deg
  /// of y): the plane contains the axis and is perpendicular to the 3-point load of the FEA preset
  /// (side +y, docs/fea.md), so half A (n . (x - axis.point) >= 0) is the loaded front, half B the back.
  double angle_deg = 0;
  /// Resolution of the level sets, mm. Must be at most pin_diameter / 4, slot_height / 2 and a tenth
  /// of the solid's bounding-box diagonal. Triangles of each half grow as 1 / voxel_size^2.
  double voxel_size_mm = 0.25;
  double pin_diameter_mm = 2.5;  ///< interlocking pins on half A, mm
  double pin_length_mm = 4;      ///< how far a pin reaches across the plane into half B, mm
  /// Gap between pin and socket on every side (the socket is the pin grown by it), mm; >= 0 and less
  /// than the pin radius.
  double fit_clearance_mm = 0.2;
  /// Material kept around a socket beyond the clearance: a pin is placed only where the solid's
  /// signed distance along the whole pin axis is <= -(pin radius + clearance + this), mm; >= 0.
  double pin_wall_margin_mm = 0.3;
  /// Distance between neighbouring pin positions along a seam, mm. Where the wall at a position is
  /// not solid enough the position moves along the seam by up to a third of this to find solid wall.
  double pin_spacing_mm = 60;
  double slot_width_mm = 5;   ///< strap slots: size along the limb axis (the strap's width), mm
  double slot_height_mm = 2;  ///< size across it, around the limb (the strap's thickness), mm
  /// The slots' centres lie this far from each end of the solid along the axis; where the wall is not
  /// there, the slot moves towards the middle by up to slot_search_mm. Pins keep clear of the ends by
  /// slot_end_margin + slot_width.
  double slot_end_margin_mm = 10;
  double slot_seam_distance_mm = 5;  ///< slot centre to the cutting plane, mm (> slot_height / 2)
  double slot_search_mm = 15;        ///< see slot_end_margin_mm, mm; >= 0
  /// A slot needs solid wall (signed distance <= -voxel size) this far around its rim, mm; >= 0.
  double slot_rim_mm = 1;
  /// Width of the continuous solid rim along each seam (both halves together), mm; 0: none. The
  /// design keeps it solid in the pattern's band (seamLines), so each half has an unbroken edge along
  /// the cut: no piece of the web is cut loose by the split, and pins and slots find wall anywhere
  /// along it. The paper splits first and treats the seam as a boundary; this is that rim.
  double seam_rim_mm = 8;
  // SplitFixing::CableTies: round holes through the wall, along the local radial direction.
  double tie_hole_diameter_mm = 4.0;  ///< a nylon tie of up to 3.6 mm width passes
  double tie_spacing_mm = 25;         ///< between neighbouring holes along a seam
  /// Hole centre to the cutting plane, mm: more than radius + tie_border_mm (the hole stays on its half).
  double tie_edge_distance_mm = 5;
  /// Solid wall kept around each hole, mm: the hole is placed only where the wall is solid (signed
  /// distance <= -voxel size) this far around its rim; a pair moves along the seam by up to a third of
  /// the spacing to find such wall on both halves.
  double tie_border_mm = 1.5;
  double tie_end_margin_mm = 10;      ///< first and last hole centres this far from the ends
  /// Called as stage "split" with the completed fraction; returning false throws castforge::Cancelled.
  Progress progress = nullptr;

  /// How far from the seam the cable-tie holes and their borders reach, mm: what the pattern keeps solid.
  double tieReachMm() const { return tie_edge_distance_mm + tie_hole_diameter_mm / 2 + tie_border_mm; }
};

/// A strap slot: a box through the wall.
struct StrapSlot {
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();  ///< on the wall's mid-surface, mm
  Eigen::Vector3d through = Eigen::Vector3d::Zero();  ///< unit, the box axis through the wall (outward)
  char half = 'A';  ///< the half it is cut into: 'A' or 'B'
  int seam = 0;     ///< next to seam 0 or 1
  int end = 0;      ///< near end 0 (low axial coordinate) or 1
};

/// A cable-tie hole: a cylinder through the wall of one half.
struct CableTieHole {
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();   ///< on the wall's mid-surface, mm
  Eigen::Vector3d through = Eigen::Vector3d::Zero();  ///< unit, the hole's axis (outward)
  char half = 'A';
  int seam = 0;
  double axial_mm = 0;  ///< along the limb axis from axis.point; the other half's hole of the pair has the same
};

/// Throws InputError "<path>.<field> = <value> ..." for non-finite or non-positive sizes, a fit
/// clearance not below the pin radius, a voxel too coarse for the pins or slots, or slots that would
/// cross the cut.
void validate(const SplitOptions& options, std::string_view path);

/// The split's plane about an axis: its normal n (world +y made perpendicular to the axis, or +x for
/// an axis within 1 degree of y, turned by angle_deg about the axis) and the seam direction
/// e = axis x n (seam 0 lies along e from the axis, seam 1 along -e).
struct SplitFrame {
  Eigen::Vector3d normal = Eigen::Vector3d::UnitY();
  Eigen::Vector3d seam_direction = Eigen::Vector3d::UnitX();
};
SplitFrame splitFrame(const LimbAxis& axis, double angle_deg);

/// Where along the axis (t, mm from axis.point) splitCast first looks for its fixings, for a solid
/// spanning [t_min, t_max]: the strap slots at slot_end_margin_mm from each end, the pins (on each
/// seam) spaced pin_spacing_mm apart and centred between the slot zones.
struct FixingPlan {
  std::array<double, 2> slot_t = {0, 0};  ///< end 0 (low t) and end 1
  std::vector<double> pin_t;              ///< the same on both seams; empty when the cast is too short
};
FixingPlan fixingPlan(double t_min, double t_max, const SplitOptions& options);

/// A place on the skin where the cast must stay solid for a fixing: a disc of `radius_mm` around
/// `centre` (where the fixing's ray from the axis meets the surface).
struct FixingSite {
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  double radius_mm = 0;
  /// A pin's patch is a capsule across the seam: the segment centre +- half_length_mm * direction
  /// (the plane normal) grown by radius_mm; a slot's is a disc (half_length_mm 0).
  Eigen::Vector3d direction = Eigen::Vector3d::UnitY();
  double half_length_mm = 0;
  enum class Kind { Pin, Slot };
  Kind kind = Kind::Pin;
  /// Pins: the wall thickness a straight pin along the plane normal needs here, mm. The pin and its
  /// socket must stay pin radius + clearance + wall margin inside the wall over their whole length,
  /// but where the wall crosses the plane at an angle theta to the normal (a real leg's section is
  /// not centred on the axis through its end loops) the pin's axis drifts across the wall by
  /// length x sin(theta): 2 (r + c + margin) + (length + clearance + 2 voxels) sin(theta) + one voxel.
  /// 4.0 mm on a wall parallel to the normal with the defaults; 0 for slots.
  double min_thickness_mm = 0;
};
/// The nominal places of splitCast's pins and slots on a surface around `axis` (the cast region,
/// before the pattern is cut): each pin's seam point with a capsule across the seam that holds its
/// socket (radius: pin radius + fit_clearance + pin_wall_margin + 1.5 mm = 3.25 mm; reaching
/// pin_length + 2 fit_clearance + that radius = 7.45 mm to either side of the plane by default), and
/// each slot's centre (slot_seam_distance_mm off the plane on its half) with a disc that holds its box
/// and rim (half the rim's diagonal + 1.5 mm: 5.53 mm). The 1.5 mm cover the rounded rims and the
/// voxel of depth splitCast's tests ask for. The design keeps these discs solid
/// in the pattern's band, so that a web-like pattern does not leave the seams without interlocks
/// (the neck sample's cells are smaller than a pin's socket), and at least min_thickness_mm thick
/// (fixingThickness). Throws InputError for invalid options.
std::vector<FixingSite> fixingSites(const mesh::TriangleMesh& surface, const LimbAxis& axis, const SplitOptions& options);

/// The two seams on a surface around `axis` (the cast region): for seam 0 and 1, the points where the
/// wall meets the plane (the surface vertex nearest the seam ray at every step_mm along the axis),
/// from one end to the other. What the design's seam rims follow.
std::array<std::vector<Eigen::Vector3d>, 2> seamLines(const mesh::TriangleMesh& surface, const LimbAxis& axis,
                                                      const SplitOptions& options, double step_mm = 2.0);

/// Per vertex of `band` (mm): the least thickness the fixing sites need, min_thickness_mm on each pin
/// site's capsule falling linearly to 0 over falloff_mm beyond it (a boss, not a step the FEA would
/// see as a stress raiser); 0 away from the sites and where no site needs more than `base_mm`.
std::vector<double> fixingThickness(const mesh::TriangleMesh& band, const std::vector<FixingSite>& sites, double base_mm,
                                    double falloff_mm = 4.0);

struct SplitResult {
  mesh::TriangleMesh half_a;  ///< closed, manifold, outward; positive side of the plane plus pins
  mesh::TriangleMesh half_b;  ///< closed, manifold, outward; negative side minus sockets
  int pins = 0;               ///< pins placed (each with its socket)
  std::array<int, 2> pins_per_seam = {0, 0};
  int slots = 0;              ///< strap slots cut, in both halves together (at most 8)
  /// Where each pin's axis crosses the cutting plane (the middle of the wall at the seam), mm. The
  /// pin runs from there along -plane_normal for pin_length.
  std::vector<Eigen::Vector3d> pin_centres;
  std::vector<int> pin_seams;     ///< the seam (0 or 1) of each pin
  std::vector<StrapSlot> strap_slots;
  /// SplitFixing::CableTies: the holes of both halves, in pairs (A then B) matched across the seam.
  std::vector<CableTieHole> tie_holes;
  std::array<int, 2> tie_pairs_per_seam = {0, 0};
  Eigen::Vector3d plane_normal = Eigen::Vector3d::UnitY();  ///< unit; the plane contains the axis
  /// Seam 0 lies along axis.direction x plane_normal from the axis, seam 1 opposite.
  Eigen::Vector3d seam_direction = Eigen::Vector3d::UnitX();
  double volume_solid = 0, volume_a = 0, volume_b = 0;  ///< mm^3 (input solid, the two halves)
  std::size_t components_a = 0, components_b = 0;       ///< vertex-connected pieces of each half
  /// Pieces the plane cut off from their half's body and that went to the other half, which they
  /// meet across the plane (a sliver of a thumb's sleeve rising across it); 0 on a plain tube.
  std::size_t moved_pieces = 0;
  /// Self-intersecting face pairs the polygonization left (where the cut meets another sharp edge,
  /// e.g. the cast's end rims) and that were unfolded by local smoothing (docs/cast-halves.md).
  std::size_t unfolded_pairs = 0;
  /// Closed specks of less than one voxel's volume the polygonization left, removed from the halves.
  std::size_t dropped_specks = 0;
  /// One line per placement that fell short: a seam without pins, an end of a seam without a slot,
  /// a half in several pieces.
  std::vector<std::string> warnings;
  double build_ms = 0;  ///< wall time of splitCast
};

/// Splits the closed solid `solid` (mm; e.g. the cast solid Q) by the plane through `axis` (see
/// SplitOptions::angle_deg). Memory grows with the solid's narrow band and the voxels near the cut,
/// pins and slots: interior regions of Q stay tiles, nothing is dense over the bounding box.
/// Throws InputError naming the field and value for a non-finite, non-positive or inconsistent
/// option, for an invalid or non-closed solid, or an axis with a zero direction; Error when a half
/// comes out empty, not closed, not manifold, self-intersecting or inside out (a bug or a resolution
/// too coarse for the solid's features); Cancelled from the progress callback.
SplitResult splitCast(const mesh::TriangleMesh& solid, const LimbAxis& axis, const SplitOptions& options = {});

/// The same for a cast solid from buildCastSolid / CastSolidBuilder: when it kept its level set
/// (CastSolidOptions::keep_level_set) at options.voxel_size_mm, the halves are cut from that field
/// (no second distance field of the 10^6-triangle mesh, and the halves follow the very field Q was
/// polygonized from); otherwise from q.solid as above.
SplitResult splitCast(const CastSolidResult& q, const LimbAxis& axis, const SplitOptions& options = {});

}  // namespace castforge::solid
