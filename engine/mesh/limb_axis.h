#pragma once
// @brief The limb axis: the one definition of "along the limb" that every stage uses (the thermal
// rig and mapping, the automatic cast region, the 3-point bending preset, the thickness loop's cut
// ends, the split into two halves, the viewer's camera).
//
//   mesh::LimbAxis axis = mesh::limbAxis(region);   // region: open around the limb (two end loops)
//   double s = axis.direction.dot(p - axis.point);   // position along the limb, mm
//
// For a surface with two or more boundary loops (a trimmed scan, a sample body part, a wrist region
// with a thumb opening) the axis joins the centres of the two end loops: of the loops at least half
// as long as the longest, the two whose centres lie farthest apart (the others are openings). The
// direction of largest variance alone is not enough: on a short, wide part such as the neck (100 mm
// long, 120 mm across) it lies across the tube. Anything else (a closed solid, a scan open at one
// end) gets the principal axis of its surface (exact area-weighted second moment).

#include <Eigen/Core>
#include <filesystem>
#include <string>
#include <vector>

#include "mesh/triangle_mesh.h"

namespace castforge::mesh {

struct ReadReport;  // mesh/mesh_io.h

struct LimbAxis {
  Eigen::Vector3d point = Eigen::Vector3d::Zero();      ///< on the axis: midpoint of the end-loop centres, or the centroid
  Eigen::Vector3d direction = Eigen::Vector3d::UnitZ();  ///< unit; its largest-magnitude component is positive
  double min_projection = 0, max_projection = 0;        ///< extent of the vertices along it, mm from `point`
};

/// The limb axis of a surface (see above). Throws InputError for a mesh without area, with vertex
/// indices out of range, or (principal-axis case) one whose two largest principal variances are
/// equal within 1e-9 (a sphere or a cube has no long axis).
LimbAxis limbAxis(const TriangleMesh& mesh);

/// Refuses a mesh whose largest bounding-box extent is outside [check::kMinLimbMm, kMaxLimbMm] (50 to
/// 1500 mm): a scan in metres, inches or micrometres, before any work. InputError names `source`.
void checkLimbExtent(const TriangleMesh& mesh, const std::string& source);

/// The unit of a limb scan's coordinates, as decided by resolveLimbUnits.
struct LimbUnits {
  std::string unit = "mm";   ///< mm, cm, m or in
  double scale_to_mm = 1;    ///< 1, 10, 1000 or 25.4
  bool guessed = false;      ///< chosen by "auto" as another unit than mm
  std::string warning;       ///< set when guessed: names the unit and the size it gives
};

/// The unit of `mesh_in_file_units` (coordinates as read, unscaled) for `units` = mm, cm, m, in or
/// auto. auto: mm when the scan's largest extent is a limb's in millimetres (50 to 1500 mm, the
/// convention of STL and of every scanner we know), else the one of cm, m and in that makes it so, with
/// a warning naming it; InputError naming `field` and the extent when none does, or when several do
/// (say the unit then). An explicit unit is returned as is (checkLimbExtent refuses a wrong one).
LimbUnits resolveLimbUnits(const TriangleMesh& mesh_in_file_units, const std::string& units, const std::string& source,
                           const std::string& field);

/// Refuses (InputError "<field> = <units> must be auto, mm, cm, m or in") anything but a unit
/// readLimbMesh accepts; for checking a job or a command line before any file is read.
void checkLimbUnits(const std::string& units, const std::string& field);

/// `mesh` scaled in place by `units.scale_to_mm` (positions only).
void scaleToMm(TriangleMesh& mesh, const LimbUnits& units);

/// The one way a command reads a limb mesh: readMesh, the unit resolved (`units`: auto, mm, cm, m or
/// in; `field` names the option in messages), scaled to mm, and checkLimbExtent. `used` (optional)
/// receives the unit, with its warning when auto chose cm, m or in.
///
/// `check_extent` false: no limb size check after the unit (castforge info and trim on any mesh);
/// `report`: readMesh's report of the file.
TriangleMesh readLimbMesh(const std::filesystem::path& path, const std::string& units, const std::string& field,
                          LimbUnits* used = nullptr, ReadReport* report = nullptr, bool check_extent = true);

/// The principal axis of the surface (the eigenvector of the largest eigenvalue of its exact,
/// area-weighted second moment), whatever its boundary. Same sign rule and errors as limbAxis.
LimbAxis principalAxis(const TriangleMesh& mesh);

/// The principal axis of weighted points (e.g. voxel centres, weights all 1 when empty). Same sign
/// rule; throws InputError for fewer than two points or no long axis.
LimbAxis principalAxisOfPoints(const std::vector<Eigen::Vector3d>& points, const std::vector<double>& weights = {});

/// The centres (length-weighted edge midpoints) of the two end loops (see above), ordered along the
/// axis' direction; false when the mesh has fewer than two boundary loops.
bool tubeEndCentres(const TriangleMesh& mesh, Eigen::Vector3d& first, Eigen::Vector3d& second);

}  // namespace castforge::mesh
