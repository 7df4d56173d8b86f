#include "inner/normal_shape.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

#include "core/checks.h"
#include "core/error.h"
#include "mesh/closest_point.h"
#include "inner/seam_cut.h"
#include "mesh/mesh_repair.h"

namespace castforge::inner {

void validate(const SwellingProfile& p, std::string_view path) {
  check::inRange(p.peak_fraction, 0.0, 0.3, path, "peak_fraction");
  check::inRange(p.peak_position, 0.0, 1.0, path, "peak_position", true);
}
void validate(const RegistrationOptions& o, std::string_view path) {
  check::positive(o.anchor_mm, path, "anchor_mm");
  check::atLeast(o.max_iterations, 1, path, "max_iterations");
}

double swellingWeight(const SwellingProfile& p, double s) {
  if (!(s > 0) || !(s < 1)) return 0;
  const double x = s <= p.peak_position ? s / p.peak_position : (1 - s) / (1 - p.peak_position);
  const double w = std::sin(0.5 * std::numbers::pi * x);
  return w * w;
}

namespace {

struct EndBands {
  double t0 = 0, t1 = 0;  // innermost axial positions of end loops 0 and 1
  std::vector<char> on_end;
};

EndBands endBands(const mesh::TriangleMesh& region, const mesh::LimbAxis& axis) {
  const mesh::MeshReport r = mesh::inspectMesh(region, {.self_intersections = false});
  if (r.boundary_loops.size() < 2) throw InputError("swelling: the region needs two end loops (" + r.summary() + ")");
  const RegionLoops loops = regionLoops(region, r, axis);
  const auto t = [&](const Eigen::Vector3d& p) { return axis.direction.dot(p - axis.point); };
  EndBands e;
  e.on_end.assign(region.vertexCount(), 0);
  e.t0 = -std::numeric_limits<double>::infinity();
  e.t1 = std::numeric_limits<double>::infinity();
  for (uint32_t v : loops.loops[loops.end0].vertices) e.t0 = std::max(e.t0, t(region.positions[v])), e.on_end[v] = 1;
  for (uint32_t v : loops.loops[loops.end1].vertices) e.t1 = std::min(e.t1, t(region.positions[v])), e.on_end[v] = 1;
  if (!(e.t1 > e.t0)) throw InputError("swelling: the region's end loops overlap along the axis");
  return e;
}

std::vector<Eigen::Vector3d> vertexNormals(const mesh::TriangleMesh& m) {
  std::vector<Eigen::Vector3d> n(m.vertexCount(), Eigen::Vector3d::Zero());
  for (const auto& t : m.triangles) {
    const Eigen::Vector3d a = (m.positions[t[1]] - m.positions[t[0]]).cross(m.positions[t[2]] - m.positions[t[0]]);
    for (uint32_t v : t) n[v] += a;
  }
  for (auto& v : n)
    if (v.norm() > 0) v.normalize();
  return n;
}

}  // namespace

mesh::TriangleMesh swellAlongNormals(const mesh::TriangleMesh& region, const mesh::LimbAxis& axis, const SwellingProfile& profile,
                                     double sign) {
  validate(profile, "swelling");
  mesh::requireValidMesh(region, "swelling: region");
  const EndBands ends = endBands(region, axis);
  // Mean radius about the axis per 2 mm slab.
  const double lo = axis.min_projection, hi = axis.max_projection, slab = 2.0;
  const int bins = std::max(1, int(std::ceil((hi - lo) / slab)) + 1);
  std::vector<double> sum(bins, 0), count(bins, 0);
  const auto tOf = [&](const Eigen::Vector3d& p) { return axis.direction.dot(p - axis.point); };
  const auto binOf = [&](double t) { return std::clamp(int((t - lo) / slab), 0, bins - 1); };
  for (const auto& p : region.positions) {
    const double t = tOf(p);
    const Eigen::Vector3d radial = p - axis.point - t * axis.direction;
    sum[binOf(t)] += radial.norm();
    count[binOf(t)] += 1;
  }
  const std::vector<Eigen::Vector3d> normals = vertexNormals(region);
  mesh::TriangleMesh out = region;
  for (std::size_t v = 0; v < region.vertexCount(); ++v) {
    if (ends.on_end[v]) continue;
    const double t = tOf(region.positions[v]);
    const double s = (t - ends.t0) / (ends.t1 - ends.t0);
    const double w = swellingWeight(profile, s);
    if (w <= 0) continue;
    // The slab's mean radius, from the nearest non-empty slabs around.
    const int b = binOf(t);
    double r = 0, n = 0;
    for (int k = std::max(0, b - 1); k <= std::min(bins - 1, b + 1); ++k) r += sum[k], n += count[k];
    r = n > 0 ? r / n : 0;
    out.positions[v] = region.positions[v] + sign * profile.peak_fraction * w * r * normals[v];
  }
  return out;
}

NormalRegistration registerNormalScan(const mesh::TriangleMesh& swollen, const mesh::LimbAxis& axis, mesh::TriangleMesh scan,
                                      const RegistrationOptions& options) {
  validate(options, "normal");
  mesh::requireValidMesh(scan, "normal scan");
  if (scan.empty()) throw InputError("normal scan: no triangles");
  NormalRegistration out;
  if (options.mirror) {
    // A reflection across the plane x = centroid.x; the triangles turn round to stay outward.
    Eigen::Vector3d c = Eigen::Vector3d::Zero();
    for (const auto& p : scan.positions) c += p;
    c /= double(scan.vertexCount());
    for (auto& p : scan.positions) p.x() = 2 * c.x() - p.x();
    for (auto& t : scan.triangles) std::swap(t[1], t[2]);
    out.mirrored = true;
  }
  const EndBands ends = endBands(swollen, axis);
  std::vector<Eigen::Vector3d> anchors;
  for (const auto& p : swollen.positions) {
    const double t = axis.direction.dot(p - axis.point);
    if (t <= ends.t0 + options.anchor_mm || t >= ends.t1 - options.anchor_mm) anchors.push_back(p);
  }
  if (anchors.size() < 10) throw InputError("normal scan: the swollen region has too few vertices near its ends to register on");
  out.anchors = anchors.size();
  const mesh::ClosestPoint onto(scan);

  // ICP of the anchors (moved by T) onto the scan; T maps the swollen frame into the scan's.
  const auto icp = [&](Eigen::Isometry3d T, int iterations, double& rms, double& worst, int& used) {
    Eigen::Matrix3Xd from(3, anchors.size()), to(3, anchors.size());
    std::vector<double> d(anchors.size());
    for (used = 0; used < iterations; ++used) {
      for (std::size_t i = 0; i < anchors.size(); ++i) {
        const Eigen::Vector3d p = T * anchors[i];
        const auto hit = onto.closest(p);
        from.col(i) = anchors[i];
        to.col(i) = hit.point;
        d[i] = hit.distance_mm;
      }
      std::vector<double> sorted = d;
      std::nth_element(sorted.begin(), sorted.begin() + sorted.size() / 2, sorted.end());
      const double cutoff = std::max(3 * sorted[sorted.size() / 2], 0.5);
      std::vector<int> keep;
      for (std::size_t i = 0; i < d.size(); ++i)
        if (d[i] <= cutoff) keep.push_back(int(i));
      if (keep.size() < 10) break;
      Eigen::Matrix3Xd a(3, keep.size()), b(3, keep.size());
      for (std::size_t k = 0; k < keep.size(); ++k) a.col(k) = from.col(keep[k]), b.col(k) = to.col(keep[k]);
      Eigen::Isometry3d next;
      next.matrix() = Eigen::umeyama(a, b, false);
      const double change = (next.matrix() - T.matrix()).norm();
      T = next;
      if (change < 1e-9) break;
    }
    double s = 0;
    worst = 0;
    for (const auto& p : anchors) {
      const double dist = onto.closest(T * p).distance_mm;
      s += dist * dist;
      worst = std::max(worst, dist);
    }
    rms = std::sqrt(s / anchors.size());
    return T;
  };

  // Starts: as given, and the principal axes aligned (both ways along the axis, 8 turns about it).
  std::vector<std::pair<std::string, Eigen::Isometry3d>> starts = {{"as given", Eigen::Isometry3d::Identity()}};
  const mesh::LimbAxis scan_axis = mesh::limbAxis(scan);
  Eigen::Vector3d region_centroid = Eigen::Vector3d::Zero(), scan_centroid = Eigen::Vector3d::Zero();
  for (const auto& p : swollen.positions) region_centroid += p;
  region_centroid /= double(swollen.vertexCount());
  for (const auto& p : scan.positions) scan_centroid += p;
  scan_centroid /= double(scan.vertexCount());
  for (int flip = 0; flip < 2; ++flip)
    for (int turn = 0; turn < 8; ++turn) {
      const Eigen::Vector3d target = flip ? Eigen::Vector3d(-scan_axis.direction) : scan_axis.direction;
      const Eigen::Quaterniond align = Eigen::Quaterniond::FromTwoVectors(axis.direction, target);
      const Eigen::AngleAxisd spin(turn * std::numbers::pi / 4, target);
      Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
      T.linear() = (spin * align).toRotationMatrix();
      T.translation() = scan_centroid - T.linear() * region_centroid;
      starts.push_back({std::string("principal axes") + (flip ? ", reversed" : "") + ", turned " + std::to_string(45 * turn) + " deg", T});
    }
  double best_rms = std::numeric_limits<double>::infinity();
  Eigen::Isometry3d best = Eigen::Isometry3d::Identity();
  for (const auto& [name, T0] : starts) {
    double rms = 0, worst = 0;
    int used = 0;
    const Eigen::Isometry3d T = icp(T0, 12, rms, worst, used);
    if (rms < best_rms) best_rms = rms, best = T, out.start = name;
  }
  double rms = 0, worst = 0;
  int used = 0;
  best = icp(best, options.max_iterations, rms, worst, used);
  out.anchor_rms_mm = rms;
  out.anchor_max_mm = worst;
  out.iterations = used;
  const Eigen::Isometry3d inverse = best.inverse();
  out.normal = std::move(scan);
  for (auto& p : out.normal.positions) p = inverse * p;
  return out;
}

}  // namespace castforge::inner
