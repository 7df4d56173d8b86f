#include "solid/split.h"

#include <openvdb/openvdb.h>
#include <openvdb/tools/Composite.h>
#include <openvdb/tools/LevelSetUtil.h>
#include <openvdb/tools/MeshToVolume.h>
#include <openvdb/tools/VolumeToMesh.h>
#include <openvdb/tree/LeafManager.h>
#include <tbb/parallel_invoke.h>

#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <numbers>
#include <optional>
#include <string>
#include <vector>

#include "core/checks.h"
#include "core/timer.h"
#include "core/error.h"
#include "core/text.h"
#include "mesh/mesh_repair.h"
#include "solid/detail/solid_level_set.h"

namespace castforge::solid {
namespace {

using Vec3 = Eigen::Vector3d;
constexpr const char* kStage = "split";

std::string where(std::string_view path, const char* field) { return check::fieldPath(path, field); }

}  // namespace

void validate(const SplitOptions& o, std::string_view path) {
  check::finite(o.angle_deg, path, "angle_deg");
  check::voxelSize(o.voxel_size_mm, path, "voxel_size_mm");
  check::positive(o.pin_diameter_mm, path, "pin_diameter_mm");
  check::positive(o.pin_length_mm, path, "pin_length_mm");
  check::nonNegative(o.fit_clearance_mm, path, "fit_clearance_mm");
  check::nonNegative(o.pin_wall_margin_mm, path, "pin_wall_margin_mm");
  check::nonNegative(o.seam_rim_mm, path, "seam_rim_mm");
  check::positive(o.pin_spacing_mm, path, "pin_spacing_mm");
  check::positive(o.slot_width_mm, path, "slot_width_mm");
  check::positive(o.slot_height_mm, path, "slot_height_mm");
  check::nonNegative(o.slot_end_margin_mm, path, "slot_end_margin_mm");
  check::positive(o.slot_seam_distance_mm, path, "slot_seam_distance_mm");
  check::nonNegative(o.slot_search_mm, path, "slot_search_mm");
  check::nonNegative(o.slot_rim_mm, path, "slot_rim_mm");
  check::positive(o.tie_hole_diameter_mm, path, "tie_hole_diameter_mm");
  check::positive(o.tie_spacing_mm, path, "tie_spacing_mm");
  check::positive(o.tie_edge_distance_mm, path, "tie_edge_distance_mm");
  check::nonNegative(o.tie_border_mm, path, "tie_border_mm");
  check::nonNegative(o.tie_end_margin_mm, path, "tie_end_margin_mm");
  if (o.fixing == SplitFixing::CableTies) {
    if (o.tie_edge_distance_mm <= o.tie_hole_diameter_mm / 2 + o.tie_border_mm)
      throw InputError(where(path, "tie_edge_distance_mm") + " = " + formatNumber(o.tie_edge_distance_mm) +
                       " mm must exceed tie_hole_diameter_mm / 2 + tie_border_mm = " +
                       formatNumber(o.tie_hole_diameter_mm / 2 + o.tie_border_mm) + " mm (the hole would open the cut edge)");
    if (o.voxel_size_mm > o.tie_hole_diameter_mm / 4)
      throw InputError(where(path, "voxel_size_mm") + " = " + formatNumber(o.voxel_size_mm) +
                       " mm is too coarse for tie_hole_diameter_mm = " + formatNumber(o.tie_hole_diameter_mm) +
                       " mm (at most a quarter of it)");
    if (o.tie_spacing_mm <= o.tie_hole_diameter_mm + 2 * o.tie_border_mm)
      throw InputError(where(path, "tie_spacing_mm") + " = " + formatNumber(o.tie_spacing_mm) +
                       " mm must exceed the hole with its border on both sides (" +
                       formatNumber(o.tie_hole_diameter_mm + 2 * o.tie_border_mm) + " mm)");
    return;  // the pins' and slots' constraints do not apply
  }
  const double r = o.pin_diameter_mm / 2;
  if (o.fit_clearance_mm >= r)
    throw InputError(where(path, "fit_clearance_mm") + " = " + formatNumber(o.fit_clearance_mm) +
                     " mm must be less than the pin radius (pin_diameter_mm / 2 = " + formatNumber(r) + " mm)");
  // Below 4 voxels across, the pin's level set no longer resolves a round pin and its clearance.
  if (o.voxel_size_mm > o.pin_diameter_mm / 4)
    throw InputError(where(path, "voxel_size_mm") + " = " + formatNumber(o.voxel_size_mm) + " mm is too coarse for pin_diameter_mm = " +
                     formatNumber(o.pin_diameter_mm) + " mm (at most a quarter of it)");
  if (o.voxel_size_mm > o.slot_height_mm / 2)
    throw InputError(where(path, "voxel_size_mm") + " = " + formatNumber(o.voxel_size_mm) + " mm is too coarse for slot_height_mm = " +
                     formatNumber(o.slot_height_mm) + " mm (at most half of it)");
  // A slot must lie on its own half: its box reaches slot_height / 2 towards the plane.
  if (o.slot_seam_distance_mm <= o.slot_height_mm / 2 + o.voxel_size_mm)
    throw InputError(where(path, "slot_seam_distance_mm") + " = " + formatNumber(o.slot_seam_distance_mm) +
                     " mm must exceed slot_height_mm / 2 + voxel_size_mm = " + formatNumber(o.slot_height_mm / 2 + o.voxel_size_mm) +
                     " mm (the slot would cross the cut)");
}

namespace {


// --- analytic signed distances of the tools (negative inside) -------------------------------------

/// A capped cylinder from a to b of radius radius.
struct Cylinder {
  Vec3 a, b;
  double radius;
  Vec3 lo, hi;  ///< world bounding box
  Cylinder(const Vec3& a_, const Vec3& b_, double r) : a(a_), b(b_), radius(r) {
    lo = a.cwiseMin(b).array() - r;
    hi = a.cwiseMax(b).array() + r;
  }
  double distance(const Vec3& p) const {
    const Vec3 axis = b - a;
    const double length = axis.norm();
    const Vec3 d = axis / length;
    const double along = (p - a).dot(d);
    const double radial = ((p - a) - along * d).norm();
    const double dx = radial - radius, dy = std::abs(along - length / 2) - length / 2;
    return std::min(std::max(dx, dy), 0.0) + Eigen::Vector2d(std::max(dx, 0.0), std::max(dy, 0.0)).norm();
  }
};

/// An oriented box: centre, orthonormal axes (columns) and half extents.
struct Box {
  Vec3 centre;
  Eigen::Matrix3d axes;
  Vec3 half;
  Vec3 lo, hi;
  Box(const Vec3& c, const Eigen::Matrix3d& ax, const Vec3& h) : centre(c), axes(ax), half(h) {
    const Vec3 reach = ax.cwiseAbs() * h;
    lo = c - reach;
    hi = c + reach;
  }
  double distance(const Vec3& p) const {
    const Vec3 q = (axes.transpose() * (p - centre)).cwiseAbs() - half;
    return q.cwiseMax(0.0).norm() + std::min(q.maxCoeff(), 0.0);
  }
};

bool boxesOverlap(const Vec3& alo, const Vec3& ahi, const Vec3& blo, const Vec3& bhi, double grow) {
  for (int k = 0; k < 3; ++k)
    if (ahi[k] + grow < blo[k] || bhi[k] + grow < alo[k]) return false;
  return true;
}

// --- the solid's signed distance ------------------------------------------------------------------

/// Q's narrow-band signed distance with an interior band deep enough for the pin test. Inactive
/// values (beyond the band) count as the band's limit on their side.
class SolidField {
 public:
  SolidField(openvdb::FloatGrid::Ptr grid, double h, double ex_width, double in_width)
      : grid_(std::move(grid)), acc_(grid_->getConstAccessor()), h_(h), ex_(ex_width), in_(in_width) {}

  double voxel(const openvdb::Coord& c) const {
    float v = 0;
    const bool on = acc_.probeValue(c, v);
    if (on) return v;
    return v < 0 ? -in_ : ex_;
  }
  /// Trilinear interpolation between voxel centres (at integer multiples of h).
  double operator()(const Vec3& p) const {
    const Vec3 x = p / h_;
    const Vec3 f = x.array().floor();
    const Vec3 t = x - f;
    const openvdb::Coord c0(int(f.x()), int(f.y()), int(f.z()));
    double value = 0;
    for (int k = 0; k < 8; ++k) {
      const int dx = k & 1, dy = (k >> 1) & 1, dz = (k >> 2) & 1;
      const double w = (dx ? t.x() : 1 - t.x()) * (dy ? t.y() : 1 - t.y()) * (dz ? t.z() : 1 - t.z());
      if (w != 0) value += w * voxel(c0.offsetBy(dx, dy, dz));
    }
    return value;
  }

 private:
  openvdb::FloatGrid::Ptr grid_;
  openvdb::FloatGrid::ConstAccessor acc_;
  double h_, ex_, in_;
};

/// The wall met along a ray: the deepest point of its deepest solid interval.
struct WallHit {
  Vec3 point;        ///< deepest sample (mid-surface), mm
  double depth;      ///< signed distance there (negative)
  double thickness;  ///< length of the solid interval along the ray, mm
};

std::optional<WallHit> wallAlong(const SolidField& phi, const Vec3& origin, const Vec3& dir, double max_range,
                                 double step) {
  std::optional<WallHit> best;
  double start = -1, deepest = 0;
  Vec3 deepest_at = origin;
  const int n = int(std::ceil(max_range / step));
  for (int i = 0; i <= n + 1; ++i) {
    const double rho = i * step;
    const Vec3 p = origin + rho * dir;
    const double v = i <= n ? phi(p) : 1.0;  // close an interval still open at the end
    if (v < 0) {
      if (start < 0) {
        start = rho;
        deepest = v;
        deepest_at = p;
      } else if (v < deepest) {
        deepest = v;
        deepest_at = p;
      }
    } else if (start >= 0) {
      if (!best || deepest < best->depth) best = WallHit{deepest_at, deepest, rho - start};
      start = -1;
    }
  }
  return best;
}

// --- composite level sets and meshing -------------------------------------------------------------

struct Tools {
  Vec3 plane_point, normal;
  double side = 1;  ///< +1: keep n . (x - p) >= 0 (half A), -1: the other side (half B)
  std::vector<Cylinder> add;      ///< union (pins, on A)
  std::vector<Cylinder> remove;   ///< difference (sockets, on B)
  std::vector<Box> slots;         ///< difference (both halves)
};

/// The half's signed distance at p given Q's value there, clamped to the band [-in, ex].
double composite(const Tools& tools, const Vec3& p, double q, double reach, double ex, double in) {
  double v = std::max(q, -tools.side * tools.normal.dot(p - tools.plane_point));
  auto near = [&](const Vec3& lo, const Vec3& hi) {
    return (p.array() >= lo.array() - reach).all() && (p.array() <= hi.array() + reach).all();
  };
  for (const Cylinder& c : tools.add)
    if (near(c.lo, c.hi)) v = std::min(v, c.distance(p));
  for (const Cylinder& c : tools.remove)
    if (near(c.lo, c.hi)) v = std::max(v, -c.distance(p));
  for (const Box& b : tools.slots)
    if (near(b.lo, b.hi)) v = std::max(v, -b.distance(p));
  return std::clamp(v, -in, ex);
}

/// Whether an interior tile of Q (world box lo..hi) may meet a tool's surface within `reach`: such
/// tiles become leaf voxels so the cut, pins and slots are resolved there.
bool tileMeetsTools(const Tools& a, const Tools& b, const Vec3& lo, const Vec3& hi, double reach) {
  double smin = std::numeric_limits<double>::infinity(), smax = -smin;
  for (int k = 0; k < 8; ++k) {
    const Vec3 corner((k & 1) ? hi.x() : lo.x(), (k & 2) ? hi.y() : lo.y(), (k & 4) ? hi.z() : lo.z());
    const double s = a.normal.dot(corner - a.plane_point);
    smin = std::min(smin, s);
    smax = std::max(smax, s);
  }
  if (smax >= -reach && smin <= reach) return true;
  for (const Tools* t : {&a, &b}) {
    for (const Cylinder& c : t->add)
      if (boxesOverlap(lo, hi, c.lo, c.hi, reach)) return true;
    for (const Cylinder& c : t->remove)
      if (boxesOverlap(lo, hi, c.lo, c.hi, reach)) return true;
    for (const Box& s : t->slots)
      if (boxesOverlap(lo, hi, s.lo, s.hi, reach)) return true;
  }
  return false;
}

/// The half's level set from Q's (already densified near the tools): the composite field, clamped
/// to the band [-in, ex].
openvdb::FloatGrid::Ptr composeHalf(const openvdb::FloatGrid& q_grid, const Tools& tools, double h, double ex, double in) {
  openvdb::FloatGrid::Ptr grid = q_grid.deepCopy();
  const double reach = in + ex + h;
  // Every voxel of every leaf, active or not: inactive voxels next to the band carry only a sign in
  // Q's grid, and the cut or a tool may bring the surface to them.
  openvdb::tree::LeafManager<openvdb::FloatTree> leaves(grid->tree());
  leaves.foreach([&](openvdb::FloatTree::LeafNodeType& leaf, std::size_t) {
    for (auto it = leaf.beginValueAll(); it; ++it) {
      const openvdb::Coord c = it.getCoord();
      const double q = it.isValueOn() ? double(*it) : (*it < 0 ? -in : ex);
      const double v = composite(tools, Vec3(c.x(), c.y(), c.z()) * h, q, reach, ex, in);
      it.setValue(float(v));
      it.setValueOn(v > -in && v < ex);
    }
  });
  // Tiles (constant regions) met no tool within `reach` (those were densified), so their centre's
  // value gives their sign.
  {
    auto it = grid->tree().beginValueAll();
    it.setMaxDepth(openvdb::FloatTree::ValueAllIter::LEAF_DEPTH - 1);
    for (; it; ++it) {
      if (!it.isTileValue()) continue;
      openvdb::CoordBBox box;
      it.getBoundingBox(box);
      const openvdb::Vec3d centre = box.getCenter();
      const double q = *it < 0 ? -in : ex;
      const double v = composite(tools, Vec3(centre.x(), centre.y(), centre.z()) * h, q, reach, ex, in);
      it.setValue(float(v < 0 ? -in : ex));
      it.setValueOff();
    }
  }
  return grid;
}

/// A half's level set meshed at 0. Specks: closed pieces of a few triangles the polygonization
/// leaves where the composite field touches zero at single voxels (e.g. where a hole's edge grazes
/// the cut).
mesh::TriangleMesh meshHalf(const openvdb::FloatGrid& grid, double speck_volume, std::size_t& specks) {
  mesh::TriangleMesh m = detail::polygonizeLevelSet(grid, true);
  specks += detail::dropSmallPieces(m, speck_volume).first;
  return m;
}

/// Pieces the plane cuts off from their half (a sliver of a thumb's sleeve that rises a millimetre
/// across the plane, away from the half's body): every piece of each half but its largest goes to
/// the other half, which it meets across the plane (the piece was cut from Q there). Level sets, so
/// the union is exact where they meet. Returns the pieces moved.
std::size_t exchangeCutOffPieces(openvdb::FloatGrid::Ptr& a, openvdb::FloatGrid::Ptr& b) {
  std::vector<openvdb::FloatGrid::Ptr> pieces_a, pieces_b;
  tbb::parallel_invoke([&] { openvdb::tools::segmentSDF(*a, pieces_a); },
                       [&] { openvdb::tools::segmentSDF(*b, pieces_b); });
  if (pieces_a.size() < 2 && pieces_b.size() < 2) return 0;
  // segmentSDF orders the pieces by their surface voxels, largest first.
  openvdb::FloatGrid::Ptr new_a = pieces_a.empty() ? a : pieces_a.front();
  openvdb::FloatGrid::Ptr new_b = pieces_b.empty() ? b : pieces_b.front();
  std::size_t moved = 0;
  for (std::size_t k = 1; k < pieces_b.size(); ++k, ++moved) openvdb::tools::csgUnion(*new_a, *pieces_b[k]);
  for (std::size_t k = 1; k < pieces_a.size(); ++k, ++moved) openvdb::tools::csgUnion(*new_b, *pieces_a[k]);
  a = new_a;
  b = new_b;
  return moved;
}

/// Smooths the vertices of the given faces and their neighbours (two rings) towards the average of
/// their neighbours. Where the cut meets another sharp edge of Q (the end rims of the cast) the
/// polygonization can fold a few triangles through each other within one voxel; a few local
/// Laplacian steps unfold them and move the surface by less than a voxel.
void relaxFaces(mesh::TriangleMesh& m, const std::vector<std::array<uint32_t, 2>>& pairs) {
  std::vector<char> region(m.vertexCount(), 0);
  for (const auto& pair : pairs)
    for (uint32_t f : pair)
      for (uint32_t v : m.triangles[f]) region[v] = 1;
  for (int ring = 0; ring < 2; ++ring) {
    std::vector<char> grown = region;
    for (const auto& t : m.triangles)
      if (region[t[0]] || region[t[1]] || region[t[2]]) grown[t[0]] = grown[t[1]] = grown[t[2]] = 1;
    region.swap(grown);
  }
  for (int iteration = 0; iteration < 3; ++iteration) {
    std::vector<Vec3> sum(m.vertexCount(), Vec3::Zero());
    std::vector<int> count(m.vertexCount(), 0);
    for (const auto& t : m.triangles)
      for (int k = 0; k < 3; ++k) {
        const uint32_t v = t[std::size_t(k)];
        if (!region[v]) continue;
        for (int j = 1; j < 3; ++j) {
          sum[v] += m.positions[t[std::size_t((k + j) % 3)]];
          ++count[v];
        }
      }
    for (std::size_t v = 0; v < m.vertexCount(); ++v)
      if (region[v] && count[v] > 0) m.positions[v] = 0.5 * m.positions[v] + 0.5 * sum[v] / count[v];
  }
}

/// Checks a half and unfolds local self-intersections (relaxFaces, up to three rounds); throws Error
/// naming what is wrong when the half is still not a closed, manifold, outward solid.
void requireGoodHalf(mesh::TriangleMesh& half, const char* name, double& volume, std::size_t& components,
                     std::size_t& relaxed, const Progress& progress) {
  if (half.empty())
    throw Error(std::string("splitCast: half ") + name + " came out empty (no solid on this side of the cut)");
  mesh::MeshReport report = mesh::inspectMesh(half, {.self_intersections = true, .progress = progress});
  for (int round = 0; round < 3 && !report.self_intersecting_pairs.empty() && report.closed && report.manifold;
       ++round) {
    relaxed += report.self_intersecting_pairs.size();
    relaxFaces(half, report.self_intersecting_pairs);
    report = mesh::inspectMesh(half, {.self_intersections = true, .progress = progress});
  }
  volume = detail::signedVolume(half);
  components = report.components;
  std::string problems;
  auto add = [&](const std::string& p) { problems += (problems.empty() ? "" : ", ") + p; };
  if (!report.closed) add(std::to_string(report.boundary_edges) + " boundary edges");
  if (!report.manifold)
    add(std::to_string(report.non_manifold_edges) + " non-manifold edges, " +
        std::to_string(report.non_manifold_vertices) + " non-manifold vertices");
  if (!report.self_intersecting_pairs.empty()) {
    const auto& t = half.triangles[report.self_intersecting_pairs.front()[0]];
    const Vec3 at = (half.positions[t[0]] + half.positions[t[1]] + half.positions[t[2]]) / 3;
    add(std::to_string(report.self_intersecting_pairs.size()) + " self-intersecting face pairs, the first at (" +
        formatNumber(at.x()) + ", " + formatNumber(at.y()) + ", " + formatNumber(at.z()) + ") mm");
  }
  if (report.inconsistent_edges > 0) add(std::to_string(report.inconsistent_edges) + " inconsistently oriented edges");
  if (volume <= 0) add("non-positive volume " + formatNumber(volume) + " mm^3");
  if (!problems.empty())
    throw Error(std::string("splitCast: half ") + name + " is not a printable solid (" + problems +
                "); a smaller voxel_size_mm may resolve the thin features that cause it");
}

}  // namespace


SplitFrame splitFrame(const LimbAxis& axis, double angle_deg) {
  const Vec3 d = axis.direction.normalized();
  // The plane: normal = world +y made perpendicular to the axis (or +x for an axis along y), turned by
  // angle_deg about the axis.
  Vec3 reference = Vec3::UnitY();
  if (std::abs(d.dot(reference)) > std::cos(std::numbers::pi / 180)) reference = Vec3::UnitX();
  const Vec3 n0 = (reference - reference.dot(d) * d).normalized();
  const double angle = angle_deg * std::numbers::pi / 180;
  SplitFrame frame;
  frame.normal = (std::cos(angle) * n0 + std::sin(angle) * d.cross(n0)).normalized();
  frame.seam_direction = d.cross(frame.normal).normalized();
  return frame;
}

/// The extent of a surface's vertices along the axis through o with unit direction d (mm from o).
static std::pair<double, double> axialRange(const mesh::TriangleMesh& surface, const Vec3& o, const Vec3& d) {
  double t_min = std::numeric_limits<double>::infinity(), t_max = -t_min;
  for (const Vec3& p : surface.positions) {
    const double t = (p - o).dot(d);
    t_min = std::min(t_min, t);
    t_max = std::max(t_max, t);
  }
  return {t_min, t_max};
}

FixingPlan fixingPlan(double t_min, double t_max, const SplitOptions& options) {
  FixingPlan plan;
  plan.slot_t = {t_min + options.slot_end_margin_mm, t_max - options.slot_end_margin_mm};
  const double keep_out = options.slot_end_margin_mm + options.slot_width_mm;
  const double lo_t = t_min + keep_out, hi_t = t_max - keep_out;
  if (hi_t >= lo_t) {
    const int count = int(std::floor((hi_t - lo_t) / options.pin_spacing_mm)) + 1;
    const double t_centre = (lo_t + hi_t) / 2;
    for (int k = 0; k < count; ++k) plan.pin_t.push_back(t_centre + (k - (count - 1) / 2.0) * options.pin_spacing_mm);
  }
  return plan;
}

std::vector<FixingSite> fixingSites(const mesh::TriangleMesh& surface, const LimbAxis& axis, const SplitOptions& options) {
  validate(options, "SplitOptions");
  if (surface.positions.empty()) return {};
  const Vec3 d = axis.direction.normalized(), o = axis.point;
  const SplitFrame frame = splitFrame(axis, options.angle_deg);
  const auto [t_min, t_max] = axialRange(surface, o, d);
  const FixingPlan plan = fixingPlan(t_min, t_max, options);
  // Where a ray from inside the limb outwards meets the wall: the nearest crossing of a triangle
  // (Moller-Trumbore), exact on any mesh (the nearest vertex was up to half an edge off on a coarse
  // region, enough to leave a slot's rim outside its disc), with that triangle's unit normal.
  struct WallPoint {
    Vec3 point, normal;
  };
  auto wallPoint = [&](const Vec3& origin, const Vec3& direction) -> std::optional<WallPoint> {
    double best = std::numeric_limits<double>::infinity();
    std::optional<WallPoint> found;
    for (const auto& tri : surface.triangles) {
      const Vec3 &p0 = surface.positions[tri[0]], &p1 = surface.positions[tri[1]], &p2 = surface.positions[tri[2]];
      const Vec3 e1 = p1 - p0, e2 = p2 - p0, q = direction.cross(e2);
      const double det = e1.dot(q);
      if (std::abs(det) < 1e-12) continue;
      const Vec3 s0 = origin - p0;
      const double u = s0.dot(q) / det;
      if (u < 0 || u > 1) continue;
      const Vec3 r0 = s0.cross(e1);
      const double v = direction.dot(r0) / det;
      if (v < 0 || u + v > 1) continue;
      const double along = e2.dot(r0) / det;
      if (along > 0 && along < best) {
        const Vec3 n = e1.cross(e2);
        best = along;
        found = WallPoint{origin + along * direction, n.norm() > 0 ? Vec3(n.normalized()) : Vec3::Zero()};
      }
    }
    return found;
  };
  // What splitCast's pin test asks of the wall (see FixingSite::min_thickness_mm): the same depth,
  // length and overlap as there.
  const double pin_depth = options.pin_diameter_mm / 2 + options.fit_clearance_mm + options.pin_wall_margin_mm;
  const double pin_span = options.pin_length_mm + options.fit_clearance_mm + 2 * options.voxel_size_mm;
  auto pinThickness = [&](const Vec3& wall_normal) {
    const double sin_tilt = std::abs(wall_normal.dot(frame.normal));
    return 2 * pin_depth + pin_span * sin_tilt + options.voxel_size_mm;
  };
  std::vector<FixingSite> sites;
  // The discs hold what splitCast tests: a socket reaches pin_length + clearance across the seam and
  // needs pin radius + clearance + wall margin of wall around it; a slot's box needs slot_rim_mm of
  // wall beyond its edges. kAllowance covers the solid's rounded rims (rim_radius_mm, 1 mm) and the
  // voxel of depth the tests ask for.
  constexpr double kAllowance = 1.5;
  // A pin's patch is narrow along the seam (the socket's wall) and long across it (the socket's depth):
  // a disc as long across would be a stiff lump on the web, whose rim the FEA sees as a stress raiser.
  const double pin_radius = options.pin_diameter_mm / 2 + options.fit_clearance_mm + options.pin_wall_margin_mm + kAllowance;
  const double pin_half_length = options.pin_length_mm + 2 * options.fit_clearance_mm;
  const double slot_radius = std::hypot(options.slot_width_mm / 2 + options.slot_rim_mm, options.slot_height_mm / 2 + options.slot_rim_mm) +
                             kAllowance;
  for (int seam = 0; seam < 2; ++seam) {
    const Vec3 e = seam == 0 ? frame.seam_direction : Vec3(-frame.seam_direction);
    for (const double t : plan.pin_t)
      if (auto w = wallPoint(o + t * d, e))
        sites.push_back({w->point, pin_radius, frame.normal, pin_half_length, FixingSite::Kind::Pin, pinThickness(w->normal)});
    for (const double t : plan.slot_t)
      for (const double side : {1.0, -1.0})
        if (auto w = wallPoint(o + t * d + side * options.slot_seam_distance_mm * frame.normal, e))
          sites.push_back({w->point, slot_radius, frame.normal, 0.0, FixingSite::Kind::Slot, 0.0});
  }
  return sites;
}

std::array<std::vector<Vec3>, 2> seamLines(const mesh::TriangleMesh& surface, const LimbAxis& axis, const SplitOptions& options,
                                           double step_mm) {
  validate(options, "SplitOptions");
  std::array<std::vector<Vec3>, 2> lines;
  if (surface.positions.empty() || !(step_mm > 0)) return lines;
  const Vec3 d = axis.direction.normalized(), o = axis.point;
  const SplitFrame frame = splitFrame(axis, options.angle_deg);
  const auto [t_min, t_max] = axialRange(surface, o, d);
  // Per seam, per axial slab of step_mm: the vertex on the seam's side of the plane nearest to it
  // (the wall where the plane cuts it), ordered along the axis.
  const int slabs = std::max(1, int(std::ceil((t_max - t_min) / step_mm)));
  for (int seam = 0; seam < 2; ++seam) {
    const Vec3 e = seam == 0 ? frame.seam_direction : Vec3(-frame.seam_direction);
    std::vector<double> best(std::size_t(slabs), std::numeric_limits<double>::infinity());
    std::vector<int> found(std::size_t(slabs), -1);
    for (std::size_t v = 0; v < surface.vertexCount(); ++v) {
      const Vec3 w = surface.positions[v] - o;
      const double t = w.dot(d);
      if (w.dot(e) <= 0) continue;  // the other seam's side
      const int slab = std::clamp(int((t - t_min) / step_mm), 0, slabs - 1);
      const double off = std::abs(w.dot(frame.normal));
      if (off < best[std::size_t(slab)]) best[std::size_t(slab)] = off, found[std::size_t(slab)] = int(v);
    }
    for (int slab = 0; slab < slabs; ++slab)
      if (found[std::size_t(slab)] >= 0) lines[std::size_t(seam)].push_back(surface.positions[std::size_t(found[std::size_t(slab)])]);
  }
  return lines;
}

std::vector<double> fixingThickness(const mesh::TriangleMesh& band, const std::vector<FixingSite>& sites, double base_mm,
                                    double falloff_mm) {
  std::vector<double> out(band.vertexCount(), 0.0);
  for (const FixingSite& site : sites) {
    if (!(site.min_thickness_mm > base_mm)) continue;
    const Vec3 a = site.centre - site.half_length_mm * site.direction, b = site.centre + site.half_length_mm * site.direction;
    for (std::size_t v = 0; v < band.vertexCount(); ++v) {
      const Vec3& p = band.positions[v];
      const double s = std::clamp((p - a).dot(b - a) / std::max((b - a).squaredNorm(), 1e-300), 0.0, 1.0);
      const double beyond = (p - (a + s * (b - a))).norm() - site.radius_mm;
      if (beyond >= falloff_mm) continue;
      const double w = beyond <= 0 ? 1.0 : 1.0 - beyond / falloff_mm;
      out[v] = std::max(out[v], base_mm + w * (site.min_thickness_mm - base_mm));
    }
  }
  return out;
}

namespace {

/// Q's level set (buildCastSolid's phi) in the form the split works on: values clamped to the band
/// [-in, ex], voxels beyond it inactive with only their sign kept.
openvdb::FloatGrid::Ptr splitBand(const openvdb::FloatGrid& phi, double ex, double in) {
  openvdb::FloatGrid::Ptr grid = phi.deepCopy();
  openvdb::tree::LeafManager<openvdb::FloatTree> leaves(grid->tree());
  leaves.foreach([&](openvdb::FloatTree::LeafNodeType& leaf, std::size_t) {
    for (openvdb::Index i = 0; i < openvdb::FloatTree::LeafNodeType::SIZE; ++i) {
      if (!leaf.isValueOn(i)) continue;
      const double v = leaf.getValue(i);
      if (v >= ex)
        leaf.setValueOff(i, float(ex));
      else if (v <= -in)
        leaf.setValueOff(i, float(-in));
    }
  });
  return grid;
}

/// Q's signed distance near the cutting plane, where pins and slots are placed (|n . (x - o)| <=
/// slab): the unsigned distance to the polygonized solid (its triangles within slab + in of the
/// plane) signed by the level set; elsewhere the level set as it is. The level set itself is no
/// distance deep inside Q: its value is the depth below the faces or the distance to the nearest rim
/// wall, whichever is less, and the walls of a hole too narrow to open at the level set's resolution
/// still count although the solid has no hole there -- on the forearm demo that cost 3 of 6 pins.
openvdb::FloatGrid::Ptr placementField(const mesh::TriangleMesh& solid, const openvdb::FloatGrid& band, const Vec3& n, const Vec3& o,
                                       double slab, double h, double ex, double in, const openvdb::math::Transform& transform) {
  const double reach = slab + in + h;
  std::vector<uint32_t> index(solid.vertexCount(), UINT32_MAX);
  std::vector<openvdb::Vec3s> points;
  std::vector<openvdb::Vec3I> triangles;
  auto vertex = [&](uint32_t v) {
    if (index[v] == UINT32_MAX) {
      index[v] = uint32_t(points.size());
      const Vec3& p = solid.positions[v];
      points.emplace_back(float(p.x()), float(p.y()), float(p.z()));
    }
    return index[v];
  };
  for (const auto& t : solid.triangles) {
    bool near = false;
    for (uint32_t v : t) near |= std::abs(n.dot(solid.positions[v] - o)) <= reach;
    if (near) triangles.emplace_back(vertex(t[0]), vertex(t[1]), vertex(t[2]));
  }
  openvdb::FloatGrid::Ptr out = band.deepCopy();
  if (triangles.empty()) return out;
  const openvdb::FloatGrid::Ptr udf = openvdb::tools::meshToUnsignedDistanceField<openvdb::FloatGrid>(
      transform, points, triangles, std::vector<openvdb::Vec4I>(), float(in / h));
  openvdb::tree::LeafManager<openvdb::FloatTree> leaves(out->tree());
  leaves.foreach([&](openvdb::FloatTree::LeafNodeType& leaf, std::size_t) {
    const openvdb::FloatGrid::ConstAccessor distance = udf->getConstAccessor();
    for (openvdb::Index i = 0; i < openvdb::FloatTree::LeafNodeType::SIZE; ++i) {
      const openvdb::Coord c = leaf.offsetToGlobalCoord(i);
      if (std::abs(n.dot(h * Vec3(c.x(), c.y(), c.z()) - o)) > slab) continue;
      const double sign = leaf.getValue(i) < 0 ? -1.0 : 1.0;
      float u = 0;
      const double value = distance.probeValue(c, u) ? sign * double(u) : sign < 0 ? -in : ex;
      if (value > -in && value < ex)
        leaf.setValueOn(i, float(value));
      else
        leaf.setValueOff(i, float(std::clamp(value, -in, ex)));
    }
  });
  return out;
}

SplitResult splitImpl(const mesh::TriangleMesh& solid, const SolidLevelSet* level_set, bool known_closed, const LimbAxis& axis_in,
                      const SplitOptions& options) {
  const Timer start;
  validate(options, "SplitOptions");
  mesh::requireValidMesh(solid, "splitCast");
  if (solid.empty()) throw InputError("splitCast: the solid has no triangles");
  if (!axis_in.point.allFinite() || !axis_in.direction.allFinite() || !(axis_in.direction.norm() > 1e-12))
    throw InputError("splitCast: the limb axis needs a finite point and a non-zero direction (direction = (" +
                     formatNumber(axis_in.direction.x()) + ", " + formatNumber(axis_in.direction.y()) + ", " +
                     formatNumber(axis_in.direction.z()) + "))");
  if (!known_closed) {
    const mesh::MeshReport report = mesh::inspectMesh(solid, {.self_intersections = false});
    if (!report.closed)
      throw InputError("splitCast: the solid is not closed: it has " + std::to_string(report.boundary_edges) +
                       " boundary edges in " + std::to_string(report.boundaryLoopCount()) +
                       " boundary loops (a solid needs a closed surface)");
  }
  reportProgress(options.progress, kStage, 0.0);

  const double h = options.voxel_size_mm;
  const double r = options.pin_diameter_mm / 2, c = options.fit_clearance_mm, L = options.pin_length_mm;
  const Vec3 d = axis_in.direction.normalized();
  const Vec3 o = axis_in.point;

  SplitResult result;
  result.volume_solid = detail::signedVolume(solid);
  if (result.volume_solid < 0) result.volume_solid = -result.volume_solid;

  const SplitFrame frame = splitFrame(axis_in, options.angle_deg);
  const Vec3 n = frame.normal, e = frame.seam_direction;
  result.plane_normal = n;
  result.seam_direction = e;

  // Extent of the solid along the axis and away from it.
  double t_min = std::numeric_limits<double>::infinity(), t_max = -t_min, rho_max = 0;
  Vec3 lo = solid.positions[0], hi = solid.positions[0];
  for (const Vec3& p : solid.positions) {
    const double t = (p - o).dot(d);
    t_min = std::min(t_min, t);
    t_max = std::max(t_max, t);
    rho_max = std::max(rho_max, ((p - o) - t * d).norm());
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  const double diagonal = (hi - lo).norm();
  if (h > diagonal / 10)
    throw InputError("SplitOptions::voxel_size_mm = " + formatNumber(h) + " mm is too coarse for a solid " +
                     formatNumber(diagonal) + " mm across (at most a tenth of it)");

  // Q's signed distance. The exterior band is the usual 3 voxels; the interior band reaches the
  // depth the pin test asks for, plus 3 voxels for the interpolation and the cut's own band.
  openvdb::initialize();
  const double pin_depth = r + c + options.pin_wall_margin_mm;
  const float ex_voxels = 3.0f;
  const float in_voxels = float(std::ceil(pin_depth / h) + 3);
  const double ex = ex_voxels * h, in = in_voxels * h;
  const auto transform = openvdb::math::Transform::createLinearTransform(h);
  // From the level set Q was polygonized from when there is one at this resolution; else Q's signed
  // distance from the mesh. The level set still holds the crumbs the mesh dropped (pieces below 8
  // voxels of volume), so the halves drop specks by the same rule; from a mesh only sub-voxel specks.
  const bool from_level_set = level_set && level_set->grid && level_set->voxel_size_mm == h;
  const double speck_volume = (from_level_set ? 8 : 1) * h * h * h;
  openvdb::FloatGrid::Ptr q_grid;
  if (from_level_set) {
    q_grid = splitBand(*level_set->grid, ex, in);
  } else {
    std::vector<openvdb::Vec3s> points(solid.vertexCount());
    for (std::size_t v = 0; v < points.size(); ++v)
      points[v] = openvdb::Vec3s(float(solid.positions[v].x()), float(solid.positions[v].y()), float(solid.positions[v].z()));
    std::vector<openvdb::Vec3I> triangles(solid.faceCount());
    for (std::size_t f = 0; f < triangles.size(); ++f)
      triangles[f] = openvdb::Vec3I(solid.triangles[f][0], solid.triangles[f][1], solid.triangles[f][2]);
    q_grid = openvdb::tools::meshToSignedDistanceField<openvdb::FloatGrid>(
        *transform, points, triangles, std::vector<openvdb::Vec4I>(), ex_voxels, in_voxels);
    points.clear();
    triangles.clear();
  }
  reportProgress(options.progress, kStage, 0.25);
  // The sampler holds an accessor on Q's tree: it lives only through placement, before the tree is
  // densified.
  std::optional<SolidField> phi_holder;
  if (from_level_set) {
    const double slab = std::max({L + c, options.slot_seam_distance_mm + options.slot_height_mm / 2 + options.slot_rim_mm,
                                  options.tieReachMm()}) +
                        2 * h;
    phi_holder.emplace(placementField(solid, *q_grid, n, o, slab, h, ex, in, *transform), h, ex, in);
  } else {
    phi_holder.emplace(q_grid, h, ex, in);
  }
  const SolidField& phi = *phi_holder;
  const double step = h / 2;
  const double ray_range = rho_max + 2 * h;
  auto axisPoint = [&](double t) -> Vec3 { return o + t * d; };
  auto seamDir = [&](int seam) -> Vec3 { return seam == 0 ? e : Vec3(-e); };

  Tools tools_a, tools_b;
  tools_a.plane_point = tools_b.plane_point = o;
  tools_a.normal = tools_b.normal = n;
  tools_a.side = 1;
  tools_b.side = -1;

  if (options.fixing == SplitFixing::CableTies) {
    // Cable-tie perforations: pairs of holes, one on each half at tie_edge_distance from the plane,
    // at the same place along each seam, every tie_spacing, where the wall holds both with their border.
    const double tr = options.tie_hole_diameter_mm / 2;
    const double lo_t = t_min + options.tie_end_margin_mm, hi_t = t_max - options.tie_end_margin_mm;
    const int count = hi_t >= lo_t ? int(std::floor((hi_t - lo_t) / options.tie_spacing_mm)) + 1 : 0;
    const double first = 0.5 * (lo_t + hi_t) - 0.5 * (count - 1) * options.tie_spacing_mm;
    const double search_step = std::max(h, 0.5);
    struct Candidate {
      Vec3 centre, through;
      double half_length;
    };
    auto holeAt = [&](double t, int seam, double side) -> std::optional<Candidate> {
      const Vec3 origin = axisPoint(t) + side * options.tie_edge_distance_mm * n;
      const auto hit = wallAlong(phi, origin, seamDir(seam), ray_range, step);
      if (!hit || hit->depth > -h) return std::nullopt;
      const Vec3 radial = (hit->point - o) - (hit->point - o).dot(d) * d;
      if (radial.norm() < 1e-9) return std::nullopt;
      const Vec3 through = radial.normalized();
      const Vec3 around = through.cross(d).normalized();
      // Solid wall on a ring of the hole's radius + border (12 points), somewhere through the wall.
      double drift = 0;
      for (int k = 0; k < 12; ++k) {
        const double angle = 2 * std::numbers::pi * k / 12;
        const Vec3 p = hit->point + (tr + options.tie_border_mm) * (std::cos(angle) * d + std::sin(angle) * around);
        double deepest = std::numeric_limits<double>::infinity(), at = 0;
        for (double s = -hit->thickness; s <= hit->thickness + 1e-9; s += h / 2) {
          const double value = phi(p + s * through);
          if (value < deepest) deepest = value, at = s;
        }
        if (deepest > -h) return std::nullopt;
        drift = std::max(drift, std::abs(at));
      }
      return Candidate{hit->point, through, hit->thickness / 2 + drift + 1.0 + 2 * h};
    };
    for (int seam = 0; seam < 2; ++seam)
      for (int k = 0; k < count; ++k) {
        const double t_nominal = first + k * options.tie_spacing_mm;
        const double max_shift = options.tie_spacing_mm / 3;
        for (int s = 0; s <= 2 * int(std::floor(max_shift / search_step)); ++s) {
          const double t = t_nominal + (s % 2 == 1 ? 1 : -1) * ((s + 1) / 2) * search_step;
          if (t < lo_t - 1e-9 || t > hi_t + 1e-9) continue;
          const auto a = holeAt(t, seam, 1.0), b = holeAt(t, seam, -1.0);
          if (!a || !b) continue;
          bool clear = true;  // a shifted pair keeps its border from the previous one
          for (const CableTieHole& other : result.tie_holes)
            if (other.seam == seam && std::abs(other.axial_mm - t) < 2 * (tr + options.tie_border_mm)) clear = false;
          if (!clear) continue;
          tools_a.remove.emplace_back(a->centre - a->half_length * a->through, a->centre + a->half_length * a->through, tr);
          tools_b.remove.emplace_back(b->centre - b->half_length * b->through, b->centre + b->half_length * b->through, tr);
          result.tie_holes.push_back({a->centre, a->through, 'A', seam, t});
          result.tie_holes.push_back({b->centre, b->through, 'B', seam, t});
          ++result.tie_pairs_per_seam[std::size_t(seam)];
          break;
        }
      }
    for (int seam = 0; seam < 2; ++seam)
      if (result.tie_pairs_per_seam[std::size_t(seam)] < 2)
        result.warnings.push_back("seam " + std::to_string(seam) + " got " +
                                  std::to_string(result.tie_pairs_per_seam[std::size_t(seam)]) +
                                  " cable-tie hole pairs (2 or more hold a seam): the wall along it is not solid " +
                                  formatNumber(tr + options.tie_border_mm) + " mm around the holes' places");
  } else {
  const FixingPlan plan = fixingPlan(t_min, t_max, options);
    // Strap slots, first, so pins can keep clear of them: at each end, next to each seam, on each half.
    const double search_step = std::max(h, 0.5);
    const char* half_names = "AB";
    std::vector<Box> slots;
    for (int end = 0; end < 2; ++end) {
      const double t_nominal = plan.slot_t[std::size_t(end)];
      const double inward = end == 0 ? 1.0 : -1.0;
      for (int seam = 0; seam < 2; ++seam)
        for (int half = 0; half < 2; ++half) {
          const double side = half == 0 ? 1.0 : -1.0;
          bool placed = false;
          for (double shift = 0; shift <= options.slot_search_mm + 1e-9 && !placed; shift += search_step) {
            const double t = t_nominal + inward * shift;
            if (t <= t_min || t >= t_max) break;
            // Along a line parallel to the seam ray, offset by the slot's distance from the plane: the
            // wall it meets lies exactly that far from the cut.
            const Vec3 origin = axisPoint(t) + side * options.slot_seam_distance_mm * n;
            const auto hit = wallAlong(phi, origin, seamDir(seam), ray_range, step);
            if (!hit || hit->depth > -h) continue;
            const Vec3 radial = (hit->point - o) - (hit->point - o).dot(d) * d;
            if (radial.norm() < 1e-9) continue;
            const Vec3 through = radial.normalized();
            const Vec3 around = through.cross(d).normalized();
            const double hw = options.slot_width_mm / 2, hh = options.slot_height_mm / 2;
            // Solid wall under the slot's rim: at each of the 3 x 3 rim points, somewhere through the wall.
            // The wall need not be parallel to the axis and to `around` (a tapering leg, a section off
            // the axis): each point looks for the wall along `through`, and the box reaches as far.
            bool solid_rim = true;
            double drift = 0;
            for (int a = -1; a <= 1 && solid_rim; ++a)
              for (int b = -1; b <= 1 && solid_rim; ++b) {
                const Vec3 p = hit->point + a * (hw + options.slot_rim_mm) * d + b * (hh + options.slot_rim_mm) * around;
                double deepest = std::numeric_limits<double>::infinity(), at = 0;
                for (double s = -hit->thickness; s <= hit->thickness + 1e-9; s += h / 2) {
                  const double value = phi(p + s * through);
                  if (value < deepest || (value == deepest && std::abs(s) < std::abs(at))) deepest = value, at = s;
                }
                if (deepest > -h) solid_rim = false;
                drift = std::max(drift, std::abs(at));
              }
            if (!solid_rim) continue;
            Eigen::Matrix3d axes;
            axes.col(0) = d;
            axes.col(1) = around;
            axes.col(2) = through;
            slots.emplace_back(hit->point, axes, Vec3(hw, hh, hit->thickness / 2 + drift + 1.0 + 2 * h));
            result.strap_slots.push_back({hit->point, through, half_names[half], seam, end});
            placed = true;
          }
          if (!placed)
            result.warnings.push_back("no strap slot at end " + std::to_string(end) + " of seam " +
                                      std::to_string(seam) + " on half " + half_names[half] +
                                      ": no solid wall with a " + formatNumber(options.slot_rim_mm) +
                                      " mm rim within " + formatNumber(options.slot_search_mm) + " mm of the nominal place");
        }
    }
    result.slots = int(slots.size());
    tools_a.slots = tools_b.slots = slots;
    reportProgress(options.progress, kStage, 0.35);

    // Pins along each seam, evenly spaced between the slot zones, each moved along the seam (up to a
    // third of the spacing) to the nearest place where the wall holds its socket.
    const double keep_out = options.slot_end_margin_mm + options.slot_width_mm;
    const double lo_t = t_min + keep_out, hi_t = t_max - keep_out;
    const double overlap = 2 * h;  // the pin starts inside half A so the union fuses
    {
      const int count = int(plan.pin_t.size());
      for (int seam = 0; seam < 2; ++seam)
        for (int k = 0; k < count; ++k) {
          const double t_nominal = plan.pin_t[std::size_t(k)];
          const double max_shift = options.pin_spacing_mm / 3;
          for (int s = 0; s <= 2 * int(std::floor(max_shift / search_step)); ++s) {
            const double shift = (s % 2 == 1 ? 1 : -1) * ((s + 1) / 2) * search_step;
            const double t = t_nominal + shift;
            if (t < lo_t || t > hi_t) continue;
            const auto hit = wallAlong(phi, axisPoint(t), seamDir(seam), ray_range, step);
            if (!hit || hit->depth > -pin_depth) continue;
            // The pin axis crosses the plane on the seam ray near the deepest wall point. The pin is
            // straight while the wall curves away from it, so the crossing point moves along the ray
            // (by up to 1 mm) to where the worst point of the whole axis lies deepest in the wall.
            const Vec3 deepest = hit->point - n.dot(hit->point - o) * n;
            Vec3 centre = deepest;
            double best_excess = std::numeric_limits<double>::infinity();
            // Across the whole wall (at least 1 mm each way): a thickened wall at a tilted seam (a boss,
            // FixingSite::min_thickness_mm) holds the pin off its middle.
            const double reach = std::max(1.0, 0.5 * hit->thickness);
            for (double offset = -reach; offset <= reach + 1e-9; offset += h / 4) {
              const Vec3 candidate = deepest + offset * seamDir(seam);
              double excess = -std::numeric_limits<double>::infinity();  // > 0: too shallow somewhere
              for (double along = -(L + c); along <= overlap + 1e-9; along += step)
                excess = std::max(excess, phi(candidate + along * n) - (along <= 0 ? -pin_depth : -r));
              if (excess < best_excess) {
                best_excess = excess;
                centre = candidate;
              }
            }
            if (best_excess > 0) continue;
            const Cylinder pin(centre + overlap * n, centre - L * n, r);
            const Cylinder socket(centre + (overlap + ex) * n, centre - (L + c) * n, r + c);
            bool clear = true;
            for (const Box& slot : slots)
              if (boxesOverlap(socket.lo, socket.hi, slot.lo, slot.hi, options.slot_rim_mm)) clear = false;
            for (const Vec3& other : result.pin_centres)
              if ((other - centre).norm() < 2 * (r + c) + options.pin_wall_margin_mm + 1.0) clear = false;
            if (!clear) continue;
            tools_a.add.push_back(pin);
            tools_b.remove.push_back(socket);
            result.pin_centres.push_back(centre);
            result.pin_seams.push_back(seam);
            ++result.pins_per_seam[std::size_t(seam)];
            break;
          }
        }
    }
    result.pins = int(result.pin_centres.size());
    for (int seam = 0; seam < 2; ++seam)
      if (result.pins_per_seam[std::size_t(seam)] == 0)
        result.warnings.push_back("seam " + std::to_string(seam) + " got no pin: " +
                                  (hi_t < lo_t ? std::string("the solid is too short for pins between the slot zones")
                                               : "no place along it where the wall is solid " +
                                                     formatNumber(pin_depth) + " mm deep around the pin axis"));
  }
  reportProgress(options.progress, kStage, 0.45);

  phi_holder.reset();

  // Interior tiles of Q near the cut or a tool become voxels (only those: the rest of the interior
  // stays constant tiles).
  {
    const double reach = in + ex + 2 * h;
    std::vector<std::pair<openvdb::CoordBBox, float>> dense;
    auto it = q_grid->tree().cbeginValueAll();
    it.setMaxDepth(openvdb::FloatTree::ValueAllIter::LEAF_DEPTH - 1);
    for (; it; ++it) {
      if (!it.isTileValue() || *it >= 0) continue;
      openvdb::CoordBBox box;
      it.getBoundingBox(box);
      const Vec3 blo = Vec3(box.min().x(), box.min().y(), box.min().z()) * h - Vec3::Constant(h / 2);
      const Vec3 bhi = Vec3(box.max().x(), box.max().y(), box.max().z()) * h + Vec3::Constant(h / 2);
      if (tileMeetsTools(tools_a, tools_b, blo, bhi, reach)) dense.emplace_back(box, *it);
    }
    for (const auto& [box, value] : dense) q_grid->tree().denseFill(box, value, false);
  }
  reportProgress(options.progress, kStage, 0.5);

  // The halves are independent: each is meshed and checked (the CGAL self-intersection test is
  // serial) beside the other. The checks report no progress from there (two threads would race on
  // the callback); cancelling takes effect after them.
  std::size_t specks_a = 0, specks_b = 0, unfolded_a = 0, unfolded_b = 0;
  openvdb::FloatGrid::Ptr grid_a, grid_b;
  auto meshBoth = [&] {
    specks_a = specks_b = unfolded_a = unfolded_b = 0;
    tbb::parallel_invoke(
        [&] {
          result.half_a = meshHalf(*grid_a, speck_volume, specks_a);
          requireGoodHalf(result.half_a, "A", result.volume_a, result.components_a, unfolded_a, nullptr);
        },
        [&] {
          result.half_b = meshHalf(*grid_b, speck_volume, specks_b);
          requireGoodHalf(result.half_b, "B", result.volume_b, result.components_b, unfolded_b, nullptr);
        });
  };
  tbb::parallel_invoke([&] { grid_a = composeHalf(*q_grid, tools_a, h, ex, in); },
                       [&] { grid_b = composeHalf(*q_grid, tools_b, h, ex, in); });
  q_grid.reset();
  meshBoth();
  // Only where a half came out in pieces (so the common case is meshed once, as before).
  if ((result.components_a > 1 || result.components_b > 1) && (result.moved_pieces = exchangeCutOffPieces(grid_a, grid_b)) > 0)
    meshBoth();
  result.dropped_specks += specks_a + specks_b;
  result.unfolded_pairs += unfolded_a + unfolded_b;
  reportProgress(options.progress, kStage, 0.95);
  if (result.components_a > 1)
    result.warnings.push_back("half A is in " + std::to_string(result.components_a) + " pieces");
  if (result.components_b > 1)
    result.warnings.push_back("half B is in " + std::to_string(result.components_b) + " pieces");
  reportProgress(options.progress, kStage, 1.0);
  result.build_ms = start.milliseconds();
  return result;
}

}  // namespace

SplitResult splitCast(const mesh::TriangleMesh& solid, const LimbAxis& axis, const SplitOptions& options) {
  return splitImpl(solid, nullptr, false, axis, options);
}

SplitResult splitCast(const CastSolidResult& q, const LimbAxis& axis, const SplitOptions& options) {
  // buildCastSolid verified closed and manifold (it throws otherwise).
  return splitImpl(q.solid, q.level_set.get(), q.closed && q.manifold, axis, options);
}

}  // namespace castforge::solid
