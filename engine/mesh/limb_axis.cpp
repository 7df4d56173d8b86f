#include "mesh/limb_axis.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include "core/checks.h"
#include "core/error.h"
#include "core/text.h"
#include "mesh/detail/disjoint_sets.h"
#include "mesh/mesh_io.h"
#include "mesh/mesh_topology.h"

namespace castforge::mesh {

namespace {

/// The sign rule: the largest-magnitude component positive (ties to the first), so the result is
/// deterministic.
Eigen::Vector3d oriented(Eigen::Vector3d d) {
  d.normalize();
  int k = 0;
  for (int i = 1; i < 3; ++i)
    if (std::abs(d[i]) > std::abs(d[k])) k = i;
  return d[k] < 0 ? Eigen::Vector3d(-d) : d;
}

void measure(LimbAxis& axis, const std::vector<Eigen::Vector3d>& positions) {
  axis.min_projection = 0;
  axis.max_projection = 0;
  bool first = true;
  for (const auto& p : positions) {
    const double s = (p - axis.point).dot(axis.direction);
    axis.min_projection = first ? s : std::min(axis.min_projection, s);
    axis.max_projection = first ? s : std::max(axis.max_projection, s);
    first = false;
  }
}

/// The extent along the axis of the vertices that faces use.
void measureUsed(LimbAxis& axis, const TriangleMesh& mesh) {
  axis.min_projection = std::numeric_limits<double>::infinity();
  axis.max_projection = -std::numeric_limits<double>::infinity();
  for (const auto& t : mesh.triangles)
    for (uint32_t v : t) {
      const double p = (mesh.positions[v] - axis.point).dot(axis.direction);
      axis.min_projection = std::min(axis.min_projection, p);
      axis.max_projection = std::max(axis.max_projection, p);
    }
}

LimbAxis fromCovariance(const Eigen::Vector3d& mean, const Eigen::Matrix3d& cov, const char* what) {
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(cov);  // eigenvalues ascending
  const Eigen::Vector3d values = eig.eigenvalues();
  if (!(values[2] - values[1] > 1e-9 * std::max(values[2], 1e-300)))
    throw InputError(std::string(what) + ": no long axis (largest principal variances " + formatNumber(values[2]) + " and " +
                     formatNumber(values[1]) + " mm^2 are equal)");
  LimbAxis axis;
  axis.point = mean;
  axis.direction = oriented(eig.eigenvectors().col(2));
  return axis;
}

}  // namespace

bool tubeEndCentres(const TriangleMesh& mesh, Eigen::Vector3d& first, Eigen::Vector3d& second) {
  const MeshTopology topo = buildTopology(mesh);
  const std::size_t B = topo.boundary_edges.size() / 2;
  if (B == 0) return false;
  detail::DisjointSets loops(mesh.vertexCount());
  for (std::size_t e = 0; e < B; ++e) loops.unite(topo.boundary_edges[2 * e], topo.boundary_edges[2 * e + 1]);
  std::vector<uint32_t> roots;
  std::vector<Eigen::Vector3d> sums;
  std::vector<double> lengths;
  for (std::size_t e = 0; e < B; ++e) {
    const Eigen::Vector3d& a = mesh.positions[topo.boundary_edges[2 * e]];
    const Eigen::Vector3d& b = mesh.positions[topo.boundary_edges[2 * e + 1]];
    const uint32_t root = loops.find(topo.boundary_edges[2 * e]);
    const std::size_t k = std::size_t(std::find(roots.begin(), roots.end(), root) - roots.begin());
    if (k == roots.size()) {
      roots.push_back(root);
      sums.push_back(Eigen::Vector3d::Zero());
      lengths.push_back(0);
    }
    const double len = (b - a).norm();
    sums[k] += 0.5 * len * (a + b);
    lengths[k] += len;
  }
  // The end loops (the limb's cut ends): of the loops at least half as long as the longest, the two
  // whose centres lie farthest apart; every other loop is an opening between them (a thumb hole, a
  // window over a wound, a hole of the band), shorter than the limb's girth or nearer the middle.
  if (roots.size() < 2) return false;
  const double longest = *std::max_element(lengths.begin(), lengths.end());
  std::size_t end0 = 0, end1 = 1;
  double farthest = -1;
  for (std::size_t i = 0; i < roots.size(); ++i)
    for (std::size_t j = i + 1; j < roots.size(); ++j) {
      if (!(lengths[i] >= 0.5 * longest) || !(lengths[j] >= 0.5 * longest) || !(lengths[i] > 0) || !(lengths[j] > 0)) continue;
      const double d = (sums[i] / lengths[i] - sums[j] / lengths[j]).norm();
      if (d > farthest) farthest = d, end0 = i, end1 = j;
    }
  if (!(farthest > 0)) return false;
  Eigen::Vector3d c0 = sums[end0] / lengths[end0], c1 = sums[end1] / lengths[end1];
  if ((c1 - c0).dot(oriented(c1 - c0)) < 0) std::swap(c0, c1);
  first = c0;
  second = c1;
  return true;
}

LimbAxis principalAxis(const TriangleMesh& mesh) {
  const std::size_t V = mesh.vertexCount();
  // The exact second moment of the surface (each triangle integrated, not its corners lumped): the
  // axis does not depend on how densely or how symmetrically each region is tessellated.
  double total = 0;
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  for (std::size_t f = 0; f < mesh.faceCount(); ++f) {
    const auto& tri = mesh.triangles[f];
    for (uint32_t v : tri)
      if (v >= V) throw InputError("limb axis: face " + std::to_string(f) + " has vertex index " + std::to_string(v) + " out of range");
    const double a = faceArea(mesh, f);
    total += a;
    sum += a * (mesh.positions[tri[0]] + mesh.positions[tri[1]] + mesh.positions[tri[2]]) / 3;
  }
  if (!(total > 0) || !std::isfinite(total)) throw InputError("limb axis: the mesh has no surface area");
  const Eigen::Vector3d mean = sum / total;
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (std::size_t f = 0; f < mesh.faceCount(); ++f) {
    const auto& tri = mesh.triangles[f];
    const Eigen::Vector3d a = mesh.positions[tri[0]] - mean, b = mesh.positions[tri[1]] - mean, c = mesh.positions[tri[2]] - mean;
    const Eigen::Vector3d s3 = a + b + c;
    cov += faceArea(mesh, f) / 12 * (a * a.transpose() + b * b.transpose() + c * c.transpose() + s3 * s3.transpose());
  }
  LimbAxis axis = fromCovariance(mean, cov / total, "limb axis");
  measureUsed(axis, mesh);
  return axis;
}

LimbAxis limbAxis(const TriangleMesh& mesh) {
  Eigen::Vector3d a, b;
  if (!tubeEndCentres(mesh, a, b)) return principalAxis(mesh);
  LimbAxis axis;
  axis.point = 0.5 * (a + b);
  axis.direction = oriented(b - a);
  measureUsed(axis, mesh);
  return axis;
}

LimbAxis principalAxisOfPoints(const std::vector<Eigen::Vector3d>& points, const std::vector<double>& weights) {
  if (points.size() < 2) throw InputError("limb axis: needs at least two points, got " + std::to_string(points.size()));
  if (!weights.empty() && weights.size() != points.size())
    throw InputError("limb axis: " + std::to_string(weights.size()) + " weights for " + std::to_string(points.size()) + " points");
  double total = 0;
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  for (std::size_t i = 0; i < points.size(); ++i) {
    const double w = weights.empty() ? 1.0 : weights[i];
    total += w;
    sum += w * points[i];
  }
  if (!(total > 0)) throw InputError("limb axis: the weights sum to " + formatNumber(total));
  const Eigen::Vector3d mean = sum / total;
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (std::size_t i = 0; i < points.size(); ++i) {
    const Eigen::Vector3d d = points[i] - mean;
    cov += (weights.empty() ? 1.0 : weights[i]) * d * d.transpose();
  }
  LimbAxis axis = fromCovariance(mean, cov / total, "limb axis");
  measure(axis, points);
  return axis;
}

void checkLimbExtent(const TriangleMesh& mesh, const std::string& source) {
  if (mesh.positions.empty()) throw InputError(source + ": the mesh has no vertices");
  Eigen::Vector3d lo = mesh.positions[0], hi = mesh.positions[0];
  for (const auto& p : mesh.positions) lo = lo.cwiseMin(p), hi = hi.cwiseMax(p);
  const Eigen::Vector3d size = hi - lo;
  const double extent = size.maxCoeff();
  if (!(extent >= check::kMinLimbMm && extent <= check::kMaxLimbMm))
    throw InputError(source + ": the mesh spans " + formatNumber(extent) + " mm (bounding box " + formatNumber(size.x()) +
                     " x " + formatNumber(size.y()) + " x " + formatNumber(size.z()) + " mm); a limb is " +
                     formatNumber(check::kMinLimbMm) + " to " + formatNumber(check::kMaxLimbMm) +
                     " mm long: is it in metres or inches? (castforge reads millimetres)");
}

namespace {
double largestExtent(const TriangleMesh& mesh) {
  Eigen::Vector3d lo = mesh.positions[0], hi = mesh.positions[0];
  for (const auto& p : mesh.positions) lo = lo.cwiseMin(p), hi = hi.cwiseMax(p);
  return (hi - lo).maxCoeff();
}
}  // namespace

LimbUnits resolveLimbUnits(const TriangleMesh& mesh, const std::string& units, const std::string& source,
                           const std::string& field) {
  if (units != "auto") {
    LimbUnits u;
    u.unit = units;
    u.scale_to_mm = unitScaleToMm(units, field);
    return u;
  }
  if (mesh.positions.empty()) throw InputError(source + ": the mesh has no vertices");
  const double extent = largestExtent(mesh);
  const auto fits = [](double mm) { return mm >= check::kMinLimbMm && mm <= check::kMaxLimbMm; };
  if (fits(extent)) return LimbUnits{};
  std::vector<LimbUnits> candidates;
  for (const char* unit : {"cm", "m", "in"}) {
    const double scale = unitScaleToMm(unit, field);
    if (fits(extent * scale)) candidates.push_back(LimbUnits{unit, scale, true, {}});
  }
  const std::string span = "its largest extent is " + formatNumber(extent) + " in the file's units";
  if (candidates.empty())
    throw InputError(source + ": " + field + " = auto: " + span + ", which is no limb in mm, cm, m or in (a limb is " +
                     formatNumber(check::kMinLimbMm) + " to " + formatNumber(check::kMaxLimbMm) + " mm long)");
  if (candidates.size() > 1) {
    std::string list;
    for (const auto& c : candidates)
      list += (list.empty() ? "" : " or ") + c.unit + " (" + formatNumber(std::round(extent * c.scale_to_mm)) + " mm)";
    throw InputError(source + ": " + field + " = auto: " + span + ", a limb in " + list + "; say which with " + field);
  }
  LimbUnits u = candidates.front();
  u.warning = source + ": read as " + u.unit + " (" + field + " = auto): the scan spans " + formatNumber(extent) + " " + u.unit +
              " = " + formatNumber(std::round(extent * u.scale_to_mm)) + " mm; give " + field + " if that is wrong";
  return u;
}

void scaleToMm(TriangleMesh& mesh, const LimbUnits& units) {
  if (units.scale_to_mm == 1) return;
  for (auto& p : mesh.positions) p *= units.scale_to_mm;
}

void checkLimbUnits(const std::string& units, const std::string& field) {
  if (units == "auto") return;
  if (units != "mm" && units != "cm" && units != "m" && units != "in")
    throw InputError(field + " = " + units + " must be auto, mm, cm, m or in");
}

TriangleMesh readLimbMesh(const std::filesystem::path& path, const std::string& units, const std::string& field,
                          LimbUnits* used, ReadReport* report, bool check_extent) {
  const std::string name = path.string();
  checkLimbUnits(units, field);  // a misspelt unit is refused before the file is read
  ReadOptions read;
  if (units == "auto") read.refuse_tiny = false;  // decided below; a wrong unit is refused by checkLimbExtent
  else read.scale = unitScaleToMm(units, field);
  TriangleMesh mesh = readMesh(path, read, report);
  if (units != "auto") {
    if (check_extent) checkLimbExtent(mesh, name);
    if (used) *used = LimbUnits{units, read.scale, false, {}};
    return mesh;
  }
  const LimbUnits u = resolveLimbUnits(mesh, units, name, field);
  scaleToMm(mesh, u);
  if (check_extent) checkLimbExtent(mesh, name);  // a unit mistake is refused here, not minutes into the work
  if (used) *used = u;
  return mesh;
}

}  // namespace castforge::mesh
