#include "mesh/limb_region.h"

#include <algorithm>
#include <cmath>
#include <sstream>

#include "core/checks.h"
#include "core/error.h"
#include "mesh/limb_axis.h"
#include "mesh/mesh_repair.h"
#include "mesh/mesh_topology.h"
#include "mesh/trim.h"

namespace castforge::mesh {
namespace {

constexpr double kStepFraction = 0.02;  // of the length, each move of a plane
constexpr double kMaxCutFraction = 0.4;

// What one plane left: its loops (most of their length in the plane) and how many of them are the
// limb's cross-section (at least half the longest loop of either plane).
struct PlaneLoops {
  std::vector<double> lengths_mm;
  std::size_t limb_loops = 0;
};

// Length of `loop` whose edges lie in the plane (both ends within `tolerance`).
double lengthInPlane(const TriangleMesh& m, const BoundaryLoop& loop, const CuttingPlane& plane, double tolerance) {
  double in_plane = 0;
  const std::size_t n = loop.vertices.size();
  for (std::size_t i = 0; i < n; ++i) {
    const Eigen::Vector3d& a = m.positions[loop.vertices[i]];
    const Eigen::Vector3d& b = m.positions[loop.vertices[(i + 1) % n]];
    if (std::abs(plane.normal.dot(a - plane.point)) <= tolerance && std::abs(plane.normal.dot(b - plane.point)) <= tolerance)
      in_plane += (b - a).norm();
  }
  return in_plane;
}

std::string describe(const PlaneLoops& p) {
  std::ostringstream s;
  s.precision(3);
  s << p.lengths_mm.size() << " loop(s)";
  if (!p.lengths_mm.empty()) {
    s << " of";
    for (std::size_t i = 0; i < p.lengths_mm.size(); ++i) s << (i ? ", " : " ") << p.lengths_mm[i];
    s << " mm";
  }
  return s.str();
}

}  // namespace

LimbRegion limbRegion(const TriangleMesh& scan, double margin_fraction) {
  if (!(margin_fraction >= 0 && margin_fraction < kMaxCutFraction))
    check::fail("", "region_margin_fraction", margin_fraction, "must be in [0, 0.4)");
  const LimbAxis limb = limbAxis(scan);
  const Eigen::Vector3d& axis = limb.direction;
  const Eigen::Vector3d& mean = limb.point;
  const double lo = limb.min_projection, hi = limb.max_projection;
  const double length = hi - lo;
  // trimByPlanes snaps to within 1e-6 x the diagonal and puts its cut vertices on the plane.
  const double tolerance = 1e-5 * boundingBox(scan).diagonal();

  double cut[2] = {margin_fraction, margin_fraction};
  std::string moved[2];
  TriangleMesh region;
  std::size_t all_loops = 0;
  for (;;) {
    const CuttingPlane planes[2] = {{mean + (lo + cut[0] * length) * axis, axis}, {mean + (hi - cut[1] * length) * axis, -axis}};
    region = trimByPlanes(scan, {planes[0], planes[1]}, TrimCheck::kNone);
    const MeshReport report = inspectMesh(region, {.self_intersections = false});
    all_loops = report.boundary_loops.size();
    PlaneLoops found[2];
    double longest = 0;
    for (const BoundaryLoop& loop : report.boundary_loops)
      for (int end = 0; end < 2; ++end)
        if (lengthInPlane(region, loop, planes[end], tolerance) > 0.5 * loop.length) {
          found[end].lengths_mm.push_back(loop.length);
          longest = std::max(longest, loop.length);
        }
    bool done = true;
    for (int end = 0; end < 2; ++end) {
      for (double l : found[end].lengths_mm) found[end].limb_loops += l >= 0.5 * longest;
      if (found[end].limb_loops == 1) continue;
      done = false;
      if (moved[end].empty()) {
        std::ostringstream s;
        s.precision(3);
        s << "at " << 100 * cut[end] << " % it left " << describe(found[end]) << ", not one limb cross-section";
        moved[end] = s.str();
      }
      cut[end] += kStepFraction;
      if (cut[end] > kMaxCutFraction + 1e-12 || cut[0] + cut[1] > 1 - kStepFraction) {
        std::ostringstream s;
        s << "automatic cast region: no plane across the limb within " << 100 * kMaxCutFraction << " % of the length ("
          << length << " mm) from its " << (end == 0 ? "first" : "second")
          << " end cuts it in one place (" << moved[end] << "; the last at " << 100 * (cut[end] - kStepFraction)
          << " % left " << describe(found[end]) << "); give the cast region as cutting planes (input.region)";
        throw InputError(s.str());
      }
    }
    if (done) break;
  }
  requireCastRegion(region, "automatic cast region");

  LimbRegion result;
  result.mesh = std::move(region);
  result.first_cut_fraction = cut[0];
  result.second_cut_fraction = cut[1];
  result.openings = all_loops >= 2 ? all_loops - 2 : 0;
  std::ostringstream s;
  s.precision(4);
  s << "region auto: axis (" << axis.x() << ", " << axis.y() << ", " << axis.z() << "), length " << length << " mm; cut ";
  if (cut[0] == cut[1])
    s << cut[0] * length << " mm off each end";
  else
    s << cut[0] * length << " and " << cut[1] * length << " mm off the ends";
  for (int end = 0; end < 2; ++end)
    if (!moved[end].empty())
      s << " (the " << (end == 0 ? "first" : "second") << " end's plane moved to " << 100 * cut[end] << " %: " << moved[end] << ")";
  s << "; kept " << result.mesh.faceCount() << " of " << scan.faceCount() << " triangles";
  result.report = s.str();
  return result;
}

}  // namespace castforge::mesh
