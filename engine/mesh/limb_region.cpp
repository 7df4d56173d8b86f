#include "mesh/limb_region.h"

#include <algorithm>
#include <sstream>

#include "core/checks.h"
#include "mesh/limb_axis.h"
#include "mesh/trim.h"

namespace castforge::mesh {

LimbRegion limbRegion(const TriangleMesh& scan, double margin_fraction) {
  if (!(margin_fraction >= 0 && margin_fraction < 0.4)) check::fail("", "region_margin_fraction", margin_fraction, "must be in [0, 0.4)");
  const LimbAxis limb = limbAxis(scan);
  const Eigen::Vector3d& axis = limb.direction;
  const Eigen::Vector3d& mean = limb.point;
  const double lo = limb.min_projection, hi = limb.max_projection;
  const double cut = margin_fraction * (hi - lo);
  std::vector<CuttingPlane> planes{{mean + (lo + cut) * axis, axis}, {mean + (hi - cut) * axis, -axis}};
  LimbRegion region;
  region.mesh = trimByPlanes(scan, planes, TrimCheck::kCastRegion);
  std::ostringstream s;
  s.precision(4);
  s << "region auto: axis (" << axis.x() << ", " << axis.y() << ", " << axis.z() << "), length " << hi - lo << " mm; cut " << cut
    << " mm off each end; kept " << region.mesh.faceCount() << " of " << scan.faceCount() << " triangles";
  region.report = s.str();
  return region;
}

}  // namespace castforge::mesh
