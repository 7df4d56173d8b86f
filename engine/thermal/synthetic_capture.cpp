#include "thermal/synthetic_capture.h"

#include <CGAL/AABB_traits.h>
#include <CGAL/AABB_tree.h>
#include <CGAL/AABB_triangle_primitive.h>
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <numeric>
#include <random>
#include <sstream>
#include <utility>

#include "core/error.h"
#include "mesh/limb_axis.h"
#include "core/random.h"
#include "core/text.h"
#include "mesh/mesh_topology.h"

namespace castforge::thermal {

namespace {

constexpr double kPi = std::numbers::pi;
constexpr const char* kRenderStage = "synthetic capture: ray casting";

double uniform(std::mt19937_64& rng, double lo, double hi) { return lo + (hi - lo) * unitInterval(rng); }

// C-infinity monotone ramp [0, 1] -> [0, 1] with zero slope at both ends, so the axial profile has
// no kink at the limb's ends and its steepest slope is only pi/2 times the mean slope.
double cosineRamp(double s) { return 0.5 - 0.5 * std::cos(kPi * std::clamp(s, 0.0, 1.0)); }

void requireMesh(const mesh::TriangleMesh& mesh, const std::string& context) {
  if (mesh.empty()) throw InputError(context + ": the mesh has no triangles");
  const std::size_t V = mesh.vertexCount();
  for (std::size_t f = 0; f < mesh.faceCount(); ++f)
    for (uint32_t v : mesh.triangles[f])
      if (v >= V)
        throw InputError(context + ": face " + std::to_string(f) + " has vertex index " + std::to_string(v) +
                         " out of range (" + std::to_string(V) + " vertices)");
  for (std::size_t v = 0; v < V; ++v)
    if (!mesh.positions[v].allFinite())
      throw InputError(context + ": vertex " + std::to_string(v) + " has a non-finite coordinate");
}

// Per-part constants of the field model (table in docs/synthetic-capture.md). Forearm and lower leg
// are cooler at the distal end (wrist, ankle) than proximally; the neck is warmest at its base, next
// to the trunk. The warm regions' radii follow each part's size and its 120k-sample edge length: the
// steepest slope of a region is (max_rise - base) / radius, and across the longest edge of the
// sample (1.35 mm on the forearm) it must stay well below 0.1 degC.
struct PartModel {
  bool warm_proximal;
  double radius_min_mm, radius_max_mm;
};

PartModel partModel(sample::BodyPart part) {
  switch (part) {
    case sample::BodyPart::Forearm:
      return {true, 65, 75};
    case sample::BodyPart::LowerLeg:
      return {true, 75, 90};
    case sample::BodyPart::Neck:
      return {false, 55, 65};
    case sample::BodyPart::Wrist:  // a forearm's size: warmer towards the elbow, as the forearm
      return {true, 65, 75};
  }
  throw InputError("synthetic fields: unknown body part " + std::to_string(int(part)));
}

// A warm region's profile at distance d from its centre, in [0, 1], 1 at the centre: a cone of
// radius R (the steepest descent for a given maximum slope, hence the smallest warm area, see
// docs/synthetic-capture.md) with its tip rounded over 5 % of R (hyperbola) and its foot rounded
// by a softplus of width 0.05, so that it is smooth everywhere.
double warmProfile(double d, double radius) {
  constexpr double kTip = 0.05, kFoot = 0.05;
  const double c = kTip * radius;
  const double x = 1 - (std::sqrt(d * d + c * c) - c) / radius;
  auto softplus = [](double t) {
    return t > 0 ? t + kFoot * std::log1p(std::exp(-t / kFoot)) : kFoot * std::log1p(std::exp(t / kFoot));
  };
  return softplus(x) / softplus(1);
}

// The limb frame: unit axis, axial coordinate s in [0, 1] and a unit reference direction around it.
struct LimbFrame {
  Eigen::Vector3d centroid, axis, e0, e1;
  double min_projection = 0, length = 1;

  double axial(const Eigen::Vector3d& p) const { return ((p - centroid).dot(axis) - min_projection) / length; }
  // Unit radial direction of p around the axis (zero on the axis itself, where no direction exists).
  Eigen::Vector3d radial(const Eigen::Vector3d& p) const {
    Eigen::Vector3d r = p - centroid;
    r -= r.dot(axis) * axis;
    const double n = r.norm();
    return n > 0 ? Eigen::Vector3d(r / n) : Eigen::Vector3d::Zero();
  }
};

LimbFrame limbFrame(const mesh::TriangleMesh& mesh) {
  // The limb axis joins the centres of a tube's two end loops (limbAxis), with principalAxis'
  // sign rule: a sample body part then runs from s = 0 at its distal end (z = 0) to s = 1.
  LimbFrame frame;
  const mesh::LimbAxis axis = mesh::limbAxis(mesh);
  frame.centroid = axis.point;
  frame.axis = axis.direction;
  double lo = std::numeric_limits<double>::infinity(), hi = -lo;
  for (const auto& p : mesh.positions) {
    const double t = (p - frame.centroid).dot(frame.axis);
    lo = std::min(lo, t);
    hi = std::max(hi, t);
  }
  frame.min_projection = lo;
  frame.length = std::max(hi - lo, 1e-9);
  // Same reference as rigCameras: the world axis least aligned with the limb axis, so angle 0 is +x
  // for a sample body part (and coincides with its cross-section parameter angle phi).
  int least = 0;
  for (int i = 1; i < 3; ++i)
    if (std::abs(frame.axis[i]) < std::abs(frame.axis[least]) - 1e-6) least = i;  // as rigCameras: near-equal is a tie
  const Eigen::Vector3d w = Eigen::Vector3d::Unit(least);
  frame.e0 = (w - w.dot(frame.axis) * frame.axis).normalized();
  frame.e1 = frame.axis.cross(frame.e0);
  return frame;
}

// A seed-chosen surface point: a face drawn with probability proportional to its area, then a
// uniform point in it. Deterministic: one binary search over the cumulative areas.
Eigen::Vector3d randomSurfacePoint(const mesh::TriangleMesh& mesh, const std::vector<double>& cumulative_area,
                                   std::mt19937_64& rng) {
  const double target = unitInterval(rng) * cumulative_area.back();
  const auto it = std::upper_bound(cumulative_area.begin(), cumulative_area.end(), target);
  const std::size_t f = std::min<std::size_t>(std::size_t(it - cumulative_area.begin()), mesh.faceCount() - 1);
  const auto& t = mesh.triangles[f];
  const double r1 = std::sqrt(unitInterval(rng)), r2 = unitInterval(rng);
  return (1 - r1) * mesh.positions[t[0]] + r1 * (1 - r2) * mesh.positions[t[1]] + r1 * r2 * mesh.positions[t[2]];
}

// ---------------------------------------------------------------------------------------------
// Ray casting

using Kernel = CGAL::Exact_predicates_inexact_constructions_kernel;
using CgalTriangle = Kernel::Triangle_3;
using TriangleIterator = std::vector<CgalTriangle>::const_iterator;
using Primitive = CGAL::AABB_triangle_primitive<Kernel, TriangleIterator>;
using AabbTree = CGAL::AABB_tree<CGAL::AABB_traits<Kernel, Primitive>>;

// OpenCV's radial-tangential model (k1 k2 p1 p2 k3) on normalized coordinates, with its Jacobian.
struct Distortion {
  double k1, k2, p1, p2, k3;

  Eigen::Vector2d apply(const Eigen::Vector2d& n) const {
    const double x = n.x(), y = n.y();
    const double r2 = x * x + y * y, r4 = r2 * r2, r6 = r4 * r2;
    const double radial = 1 + k1 * r2 + k2 * r4 + k3 * r6;
    return {x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x), y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y};
  }
  Eigen::Matrix2d jacobian(const Eigen::Vector2d& n) const {
    const double x = n.x(), y = n.y();
    const double r2 = x * x + y * y, r4 = r2 * r2;
    const double radial = 1 + k1 * r2 + k2 * r4 + k3 * r4 * r2;
    const double dradial = k1 + 2 * k2 * r2 + 3 * k3 * r4;  // d radial / d r2
    Eigen::Matrix2d j;
    j(0, 0) = radial + 2 * x * x * dradial + 2 * p1 * y + 6 * p2 * x;
    j(0, 1) = 2 * x * y * dradial + 2 * p1 * x + 2 * p2 * y;
    j(1, 0) = 2 * x * y * dradial + 2 * p1 * x + 2 * p2 * y;
    j(1, 1) = radial + 2 * y * y * dradial + 6 * p1 * y + 2 * p2 * x;
    return j;
  }
};

}  // namespace

Eigen::Vector2d undistortPixel(const CameraIntrinsics& in, const Eigen::Vector2d& pixel) {
  const Eigen::Vector2d target((pixel.x() - in.cx) / in.fx, (pixel.y() - in.cy) / in.fy);
  const auto& k = in.distortion;
  if (k[0] == 0 && k[1] == 0 && k[2] == 0 && k[3] == 0 && k[4] == 0) return target;
  const Distortion d{k[0], k[1], k[2], k[3], k[4]};

  // cv::undistortPoints' fixed-point iteration x <- (x_d - tangential(x)) / radial(x). OpenCV stops
  // after a few iterations; here it runs until the step stalls, because the synthetic images must
  // reproduce projectDistorted to far below a pixel (the mapping tests compare at 1e-3 mm).
  Eigen::Vector2d n = target;
  for (int it = 0; it < 100; ++it) {
    const double x = n.x(), y = n.y();
    const double r2 = x * x + y * y, r4 = r2 * r2, r6 = r4 * r2;
    const double icdist = 1 / (1 + d.k1 * r2 + d.k2 * r4 + d.k3 * r6);
    const double dx = 2 * d.p1 * x * y + d.p2 * (r2 + 2 * x * x);
    const double dy = d.p1 * (r2 + 2 * y * y) + 2 * d.p2 * x * y;
    const Eigen::Vector2d next((target.x() - dx) * icdist, (target.y() - dy) * icdist);
    if (!next.allFinite()) break;
    const double step = (next - n).cwiseAbs().maxCoeff();
    n = next;
    if (step <= 1e-16) break;
  }
  if (!n.allFinite()) n = target;
  // Newton polish: the fixed point converges only linearly (and not at all where the distortion is
  // strong); two or three Newton steps take the residual to rounding level. A step is kept only if
  // it reduces the residual, so the result is never worse than the fixed point's.
  double residual = (d.apply(n) - target).norm();
  for (int it = 0; it < 8 && residual > 0; ++it) {
    const Eigen::Matrix2d j = d.jacobian(n);
    if (std::abs(j.determinant()) < 1e-300) break;
    const Eigen::Vector2d candidate = n - j.inverse() * (d.apply(n) - target);
    const double r = (d.apply(candidate) - target).norm();
    if (!(r < residual)) break;
    n = candidate;
    residual = r;
  }
  return n;
}

struct ThermalRayCaster::Impl {
  const mesh::TriangleMesh* mesh = nullptr;
  std::vector<CgalTriangle> triangles;  // non-degenerate faces only: CGAL's intersections reject degenerate ones
  std::vector<uint32_t> faces;          // mesh face of each entry of `triangles`
  AabbTree tree;
};

ThermalRayCaster::ThermalRayCaster(const mesh::TriangleMesh& mesh) : impl_(std::make_unique<Impl>()) {
  requireMesh(mesh, "ray caster");
  impl_->mesh = &mesh;
  impl_->triangles.reserve(mesh.faceCount());
  impl_->faces.reserve(mesh.faceCount());
  auto point = [&](uint32_t v) {
    const Eigen::Vector3d& p = mesh.positions[v];
    return Kernel::Point_3(p.x(), p.y(), p.z());
  };
  for (std::size_t f = 0; f < mesh.faceCount(); ++f) {
    if (mesh::isDegenerateFace(mesh, f)) continue;
    const auto& t = mesh.triangles[f];
    impl_->triangles.emplace_back(point(t[0]), point(t[1]), point(t[2]));
    impl_->faces.push_back(uint32_t(f));
  }
  if (impl_->triangles.empty()) throw InputError("ray caster: every face of the mesh is degenerate");
  impl_->tree.insert(impl_->triangles.cbegin(), impl_->triangles.cend());
  // Built now, not lazily on the first query: the queries run concurrently.
  impl_->tree.build();
}

ThermalRayCaster::~ThermalRayCaster() = default;
ThermalRayCaster::ThermalRayCaster(ThermalRayCaster&&) noexcept = default;
ThermalRayCaster& ThermalRayCaster::operator=(ThermalRayCaster&&) noexcept = default;

std::optional<RayHit> ThermalRayCaster::castPixel(const Camera& camera, const Eigen::Vector2d& pixel) const {
  const Eigen::Vector2d n = undistortPixel(camera.intrinsics, pixel);
  const Eigen::Vector3d origin = camera.center();
  const Eigen::Vector3d direction = camera.rotation.transpose() * Eigen::Vector3d(n.x(), n.y(), 1.0);
  const Kernel::Ray_3 ray(Kernel::Point_3(origin.x(), origin.y(), origin.z()),
                          Kernel::Vector_3(direction.x(), direction.y(), direction.z()));
  const auto found = impl_->tree.first_intersection(ray);
  if (!found) return std::nullopt;

  Eigen::Vector3d hit;
  if (const auto* p = boost::get<Kernel::Point_3>(&found->first)) {
    hit = {p->x(), p->y(), p->z()};
  } else if (const auto* s = boost::get<Kernel::Segment_3>(&found->first)) {
    // The ray lies in the triangle's plane: the segment's end nearer the camera is the first hit.
    const Eigen::Vector3d a(s->source().x(), s->source().y(), s->source().z());
    const Eigen::Vector3d b(s->target().x(), s->target().y(), s->target().z());
    hit = (a - origin).squaredNorm() <= (b - origin).squaredNorm() ? a : b;
  } else {
    return std::nullopt;
  }

  const std::size_t index = std::size_t(found->second - impl_->triangles.cbegin());
  RayHit result;
  result.face = impl_->faces[index];
  result.point = hit;
  result.distance_mm = (hit - origin).norm();
  // Barycentric coordinates of the hit in its triangle (least squares in the triangle's plane),
  // clamped and renormalized so that interpolated values never leave the range of the corners'.
  const auto& t = impl_->mesh->triangles[result.face];
  const Eigen::Vector3d& a = impl_->mesh->positions[t[0]];
  const Eigen::Vector3d e1 = impl_->mesh->positions[t[1]] - a, e2 = impl_->mesh->positions[t[2]] - a, q = hit - a;
  const double d11 = e1.dot(e1), d12 = e1.dot(e2), d22 = e2.dot(e2), q1 = q.dot(e1), q2 = q.dot(e2);
  const double det = d11 * d22 - d12 * d12;
  double w1 = det > 0 ? (d22 * q1 - d12 * q2) / det : 0;
  double w2 = det > 0 ? (d11 * q2 - d12 * q1) / det : 0;
  double w0 = 1 - w1 - w2;
  w0 = std::max(w0, 0.0);
  w1 = std::max(w1, 0.0);
  w2 = std::max(w2, 0.0);
  const double sum = w0 + w1 + w2;
  result.barycentric = sum > 0 ? Eigen::Vector3d(w0 / sum, w1 / sum, w2 / sum) : Eigen::Vector3d(1, 0, 0);
  return result;
}

ThermalImage ThermalRayCaster::render(const std::vector<double>& vertex_celsius, const Camera& camera,
                                      double ambient_celsius, const Progress& progress, double progress_begin,
                                      double progress_end) const {
  const mesh::TriangleMesh& mesh = *impl_->mesh;
  if (vertex_celsius.size() != mesh.vertexCount())
    throw InputError("render thermal image: the field has " + std::to_string(vertex_celsius.size()) +
                     " values, the mesh " + std::to_string(mesh.vertexCount()) + " vertices");
  if (!std::isfinite(ambient_celsius))
    throw InputError("render thermal image: ambient_celsius = " + formatNumber(ambient_celsius) + " is not finite");
  validateCamera(camera, "render thermal image: camera '" + camera.name + "'");

  ThermalImage image;
  image.width = camera.intrinsics.width;
  image.height = camera.intrinsics.height;
  image.celsius.assign(std::size_t(image.width) * std::size_t(image.height), float(ambient_celsius));

  // Bands of rows: pixels inside a band are cast in parallel; progress (and cancellation) is
  // reported from the calling thread between bands, so the callback never runs concurrently.
  const int band_rows = 16;
  const std::size_t width = std::size_t(image.width);
  reportProgress(progress, kRenderStage, progress_begin);
  for (int row0 = 0; row0 < image.height; row0 += band_rows) {
    const int row1 = std::min(image.height, row0 + band_rows);
    tbb::parallel_for(tbb::blocked_range<std::size_t>(std::size_t(row0) * width, std::size_t(row1) * width, 256),
                      [&](const tbb::blocked_range<std::size_t>& range) {
                        for (std::size_t i = range.begin(); i != range.end(); ++i) {
                          const Eigen::Vector2d pixel(double(i % width), double(i / width));
                          const auto hit = castPixel(camera, pixel);
                          if (!hit) continue;
                          const auto& t = mesh.triangles[hit->face];
                          const double value = hit->barycentric[0] * vertex_celsius[t[0]] +
                                               hit->barycentric[1] * vertex_celsius[t[1]] +
                                               hit->barycentric[2] * vertex_celsius[t[2]];
                          image.celsius[i] = float(value);
                        }
                      });
    reportProgress(progress, kRenderStage,
                   progress_begin + (progress_end - progress_begin) * double(row1) / double(image.height));
  }
  return image;
}

ThermalImage renderThermalImage(const mesh::TriangleMesh& mesh, const std::vector<double>& vertex_celsius,
                                const Camera& camera, double ambient_celsius, const Progress& progress) {
  const ThermalRayCaster caster(mesh);
  return caster.render(vertex_celsius, camera, ambient_celsius, progress);
}

// -------------------------------------------------------------------------------------------------
// Fields

ThermalFields syntheticThermalFields(const mesh::TriangleMesh& mesh, const SyntheticFieldOptions& options) {
  const std::string context = "synthetic fields";
  requireMesh(mesh, context);
  if (options.warm_regions < 0 || options.warm_regions > 16)
    throw InputError(context + ": warm_regions = " + std::to_string(options.warm_regions) + " is outside 0 to 16");
  if (!std::isfinite(options.tau_min_celsius) || !std::isfinite(options.tau_max_celsius) ||
      options.tau_min_celsius > options.tau_max_celsius)
    throw InputError(context + ": tau range [" + formatNumber(options.tau_min_celsius) + ", " +
                     formatNumber(options.tau_max_celsius) + "] degC is not a finite interval with min <= max");
  if (!std::isfinite(options.max_rise_celsius) || options.max_rise_celsius < 0)
    throw InputError(context + ": max_rise_celsius = " + formatNumber(options.max_rise_celsius) +
                     " is not a finite value >= 0");
  const PartModel model = partModel(options.part);
  const LimbFrame frame = limbFrame(mesh);

  // Every random quantity is drawn up front, in a fixed order, so the fields depend on the seed only.
  std::mt19937_64 rng(options.seed);
  const double tau_phase = uniform(rng, 0, 2 * kPi);  // direction of the warmer side of tau
  const double mod_phase = uniform(rng, 0, 2 * kPi);  // phase of the axial modulation of tau
  const double w_axial = uniform(rng, 0.5, 0.65);     // axial and wave weights share 0.75
  const double w_mod = 0.75 - w_axial;
  const double w_circ = 0.15;
  const double base_phase = uniform(rng, 0, 2 * kPi);  // direction of the warmer side of the base rise

  std::vector<double> cumulative(mesh.faceCount());
  double area = 0;
  for (std::size_t f = 0; f < mesh.faceCount(); ++f) cumulative[f] = area += mesh::faceArea(mesh, f);
  if (!(area > 0)) throw InputError(context + ": the mesh has no surface area");

  struct Bump {
    Eigen::Vector3d center;
    double radius, amplitude;
  };
  std::vector<Bump> bumps;
  for (int k = 0; k < options.warm_regions; ++k) {
    const double radius = uniform(rng, model.radius_min_mm, model.radius_max_mm);
    // The first region is the hottest (it reaches max_rise exactly); the others a little less.
    const double amplitude = k == 0 ? 1.0 : uniform(rng, 0.75, 0.95);
    // Centres away from the open ends (so each region lies on the limb) and two radii apart (so the
    // regions stay distinct, as in Fig. 3, and their slopes do not add up). Where that does not fit
    // (short parts, many regions) the candidate farthest from the others is taken.
    Eigen::Vector3d best = Eigen::Vector3d::Zero();
    double best_score = -std::numeric_limits<double>::infinity();
    for (int attempt = 0; attempt < 64; ++attempt) {
      const Eigen::Vector3d candidate = randomSurfacePoint(mesh, cumulative, rng);
      const double s = frame.axial(candidate);
      double nearest = std::numeric_limits<double>::infinity();
      for (const Bump& b : bumps) nearest = std::min(nearest, (b.center - candidate).norm());
      const bool inside = s >= 0.15 && s <= 0.85;
      // Inside candidates always beat outside ones; among each, the farther from the others wins.
      const double score = (inside ? 1e12 : 0) + std::min(nearest, 1e11);
      if (score > best_score) {
        best_score = score;
        best = candidate;
      }
      if (inside && nearest >= 2 * model.radius_max_mm) break;
    }
    bumps.push_back({best, radius, amplitude});
  }

  const Eigen::Vector3d tau_dir = std::cos(tau_phase) * frame.e0 + std::sin(tau_phase) * frame.e1;
  const Eigen::Vector3d base_dir = std::cos(base_phase) * frame.e0 + std::sin(base_phase) * frame.e1;
  const double tau_span = options.tau_max_celsius - options.tau_min_celsius;
  const double rise_max = options.max_rise_celsius;

  ThermalFields fields;
  const std::size_t V = mesh.vertexCount();
  fields.T.resize(V);
  fields.tau.resize(V);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, V, 1024), [&](const tbb::blocked_range<std::size_t>& range) {
    for (std::size_t v = range.begin(); v != range.end(); ++v) {
      const Eigen::Vector3d& p = mesh.positions[v];
      const double s = std::clamp(frame.axial(p), 0.0, 1.0);
      const Eigen::Vector3d r = frame.radial(p);
      // tau in [tau_min, tau_max]: 0.1 + axial ramp + slow axial wave + one-period circumferential wave,
      // each term in [0, its weight] and the weights summing to 1.
      const double axial = cosineRamp(model.warm_proximal ? s : 1 - s);
      const double wave = 0.5 + 0.5 * std::sin(2 * kPi * s / 0.8 + mod_phase);
      const double circ = 0.5 + 0.5 * r.dot(tau_dir);
      const double tau01 = 0.1 + w_axial * axial + w_mod * wave + w_circ * circ;
      const double tau = options.tau_min_celsius + tau_span * std::clamp(tau01, 0.0, 1.0);

      // Rise: a small base (5-10 % of max_rise, warmer on one side) plus the soft union
      // 1 - prod(1 - a_k g_k) of the regions, which is smooth, at most 1, and 1 at the first one's centre.
      const double base = rise_max * (0.05 + 0.05 * (0.5 + 0.5 * r.dot(base_dir)));
      double cold = 1;
      for (const Bump& b : bumps) cold *= 1 - b.amplitude * warmProfile((p - b.center).norm(), b.radius);
      const double rise = std::clamp(base + (rise_max - base) * (1 - cold), 0.0, rise_max);
      fields.tau[v] = tau;
      fields.T[v] = tau + rise;
    }
  });
  return fields;
}

// -------------------------------------------------------------------------------------------------
// Rig and capture

double rigDistanceToFit(const mesh::TriangleMesh& mesh, const RigOptions& rig, double margin_fraction) {
  const std::string context = "rig distance";
  requireMesh(mesh, context);
  if (!std::isfinite(margin_fraction) || margin_fraction < 0 || margin_fraction >= 0.9)
    throw InputError(context + ": margin_fraction = " + formatNumber(margin_fraction) + " is outside [0, 0.9)");
  const CameraIntrinsics& in = rig.intrinsics;
  const double keep = 1 - margin_fraction;
  // Room from the principal point to each image edge (pixel centres run 0 .. size - 1, the edges are
  // half a pixel further out), shrunk by the margin.
  const double left = (in.cx + 0.5) * keep, right = (in.width - 0.5 - in.cx) * keep;
  const double top = (in.cy + 0.5) * keep, bottom = (in.height - 0.5 - in.cy) * keep;
  if (!(left > 0 && right > 0 && top > 0 && bottom > 0) || !(in.fx > 0) || !(in.fy > 0))
    throw InputError(context + ": the principal point (" + formatNumber(in.cx) + ", " + formatNumber(in.cy) +
                     ") must lie inside the " + std::to_string(in.width) + " x " + std::to_string(in.height) +
                     " image and the focal lengths must be positive");

  // Only vertices of faces count: a stray unreferenced vertex is not part of the limb.
  std::vector<char> used(mesh.vertexCount(), 0);
  for (const auto& t : mesh.triangles)
    for (uint32_t v : t) used[v] = 1;
  std::vector<Eigen::Vector3d> points;
  for (std::size_t v = 0; v < mesh.vertexCount(); ++v)
    if (used[v]) points.push_back(mesh.positions[v]);
  const mesh::LimbAxis axis = mesh::limbAxis(mesh);
  double radius = 0;
  for (const auto& p : points) {
    Eigen::Vector3d r = p - axis.point;
    r -= r.dot(axis.direction) * axis.direction;
    radius = std::max(radius, r.norm());
  }
  // Cameras of a probe rig. Changing the distance moves each camera along its optical axis (it looks
  // at the axis point), so a vertex's camera x and y stay and its depth shifts by the change: the
  // fitting distance follows vertex by vertex in closed form.
  RigOptions probe = rig;
  probe.distance_mm = 2 * radius + (axis.max_projection - axis.min_projection) + 1;
  const std::vector<Camera> cameras = rigCameras(mesh, probe);
  double distance = 0;
  for (const Camera& cam : cameras) {
    for (const auto& p : points) {
      const Eigen::Vector3d c = cam.toCamera(p);
      const double offset = c.z() - probe.distance_mm;  // depth = distance + offset
      const double need_x = in.fx * std::abs(c.x()) / (c.x() >= 0 ? right : left);
      const double need_y = in.fy * std::abs(c.y()) / (c.y() >= 0 ? bottom : top);
      // The camera also stays at least 1 mm in front of every vertex.
      distance = std::max({distance, need_x - offset, need_y - offset, 1 - offset});
    }
  }
  return distance;
}

Capture renderSyntheticCapture(const mesh::TriangleMesh& mesh, const ThermalFields& fields,
                               const SyntheticCaptureOptions& options) {
  const std::string context = "synthetic capture";
  requireMesh(mesh, context);
  const std::size_t V = mesh.vertexCount();
  if (fields.T.size() != V || fields.tau.size() != V)
    throw InputError(context + ": the fields have " + std::to_string(fields.T.size()) + " T and " +
                     std::to_string(fields.tau.size()) + " tau values, the mesh " + std::to_string(V) + " vertices");
  for (std::size_t v = 0; v < V; ++v)
    if (!std::isfinite(fields.T[v]) || !std::isfinite(fields.tau[v]))
      throw InputError(context + ": vertex " + std::to_string(v) + " has a non-finite T or tau");
  if (!std::isfinite(options.ambient_celsius))
    throw InputError(context + ": ambient_celsius = " + formatNumber(options.ambient_celsius) + " is not finite");
  if (!std::isfinite(options.noise_celsius) || options.noise_celsius < 0)
    throw InputError(context + ": noise_celsius = " + formatNumber(options.noise_celsius) +
                     " is not a finite value >= 0");
  if (!std::isfinite(options.rig.distance_mm) || options.rig.distance_mm < 0)
    throw InputError(context + ": rig.distance_mm = " + formatNumber(options.rig.distance_mm) +
                     " is negative (0 = fit the limb in the image)");

  RigOptions rig = options.rig;
  if (rig.distance_mm == 0) rig.distance_mm = rigDistanceToFit(mesh, rig, options.fit_margin_fraction);
  std::vector<Camera> cameras = rigCameras(mesh, rig);
  for (std::size_t i = 0; i < cameras.size(); ++i) cameras[i].name = "view" + std::to_string(i);

  const ThermalRayCaster caster(mesh);
  Capture capture;
  const std::size_t images = 2 * cameras.size();
  std::size_t done = 0;
  auto renderSet = [&](const std::string& set, const std::vector<double>& field, std::vector<ThermalView>& views) {
    for (const Camera& cam : cameras) {
      ThermalView view;
      view.name = set + "/" + cam.name;
      view.camera = cam;
      view.image = caster.render(field, cam, options.ambient_celsius, options.progress, double(done) / double(images),
                                 double(done + 1) / double(images));
      if (options.noise_celsius > 0) {
        // Sensor noise on every pixel: (sum of 4 uniforms - 2) * sqrt(3) has zero mean and unit
        // variance; drawn sequentially per image from a stream of its own, so it is independent of
        // the thread count and of the other images.
        std::mt19937_64 rng(options.seed ^ (0x9E3779B97F4A7C15ull * (done + 1)));
        const double scale = options.noise_celsius * std::sqrt(3.0);
        for (float& value : view.image.celsius) {
          const double u = unitInterval(rng) + unitInterval(rng) + unitInterval(rng) + unitInterval(rng) - 2;
          value = float(double(value) + scale * u);
        }
      }
      views.push_back(std::move(view));
      ++done;
    }
  };
  renderSet("T", fields.T, capture.T);
  renderSet("tau", fields.tau, capture.tau);
  capture.ambient_celsius = options.ambient_celsius;
  if (!options.body_part.empty()) capture.body_part = options.body_part;
  return capture;
}

void addThermalClutter(ThermalImage& img, const ThermalClutter& c) {
  auto at = [&](int x, int y) -> float& { return img.celsius[std::size_t(y) * std::size_t(img.width) + std::size_t(x)]; };
  const int row = img.height / 2;
  int edge = 0;
  for (int x = 0; x < img.width; ++x)
    if (at(x, row) > c.limb_above_celsius) edge = x;
  const int cx = edge + c.blob_radius_px - 2, r2 = c.blob_radius_px * c.blob_radius_px;
  for (int y = 0; y < img.height; ++y)
    for (int x = 0; x < img.width; ++x) {
      if (!(at(x, y) <= c.limb_above_celsius)) continue;  // the limb (NaN pixels stay too)
      if ((x - cx) * (x - cx) + (y - row) * (y - row) < r2) at(x, y) = float(c.blob_celsius);
      if (y >= img.height - c.strip_rows) at(x, y) = float(c.strip_celsius);
    }
}

}  // namespace castforge::thermal
