#include "fea/load_case.h"

#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <fstream>
#include <limits>
#include <map>
#include <numbers>
#include <numeric>
#include <set>
#include <sstream>
#include <unordered_map>

#include "core/checks.h"
#include "core/error.h"
#include "core/json_fields.h"
#include "core/text.h"
#include "mesh/detail/disjoint_sets.h"
#include "mesh/limb_axis.h"

namespace castforge::fea {

namespace {

using nlohmann::json;
using Vec3 = Eigen::Vector3d;
constexpr const char* kAxisName[] = {"x", "y", "z"};

using mesh::detail::DisjointSets;

using Matrix6 = Eigen::Matrix<double, 6, 6>;

/// Eigen-decomposition of a symmetric 6 x 6 matrix by cyclic Jacobi rotations: a = V diag(values) V^T.
/// (Plain loops: Eigen's tridiagonalization at this size trips GCC 12's -Wmaybe-uninitialized in its
/// AVX-512 reductions.)
void symmetricEigen6(Matrix6 a, Eigen::Matrix<double, 6, 1>& values, Matrix6& vectors) {
  vectors.setIdentity();
  for (int sweep = 0; sweep < 50; ++sweep) {
    double off = 0, total = 0;
    for (int i = 0; i < 6; ++i)
      for (int j = 0; j < 6; ++j) (i == j ? total : off) += a(i, j) * a(i, j);
    if (off <= 1e-30 * (total + off) || off == 0) break;
    for (int p = 0; p < 5; ++p)
      for (int q = p + 1; q < 6; ++q) {
        if (a(p, q) == 0) continue;
        const double theta = (a(q, q) - a(p, p)) / (2 * a(p, q));
        const double t = (theta >= 0 ? 1.0 : -1.0) / (std::abs(theta) + std::sqrt(theta * theta + 1));
        const double c = 1 / std::sqrt(t * t + 1), s = t * c;
        for (int k = 0; k < 6; ++k) {  // a = J^T a J with the rotation J in the (p, q) plane
          const double akp = a(k, p), akq = a(k, q);
          a(k, p) = c * akp - s * akq;
          a(k, q) = s * akp + c * akq;
        }
        for (int k = 0; k < 6; ++k) {
          const double apk = a(p, k), aqk = a(q, k);
          a(p, k) = c * apk - s * aqk;
          a(q, k) = s * apk + c * aqk;
        }
        for (int k = 0; k < 6; ++k) {
          const double vkp = vectors(k, p), vkq = vectors(k, q);
          vectors(k, p) = c * vkp - s * vkq;
          vectors(k, q) = s * vkp + c * vkq;
        }
      }
  }
  for (int i = 0; i < 6; ++i) values[i] = a(i, i);
}

// ---------------------------------------------------------------------------------------------------
// JSON parsing

uint8_t parseAxes(const JsonFields& f, const json& value, const std::string& path) {
  if (!value.is_string()) f.fail(path, value, "must be a string");
  uint8_t bits = 0;
  for (char c : value.get<std::string>()) {
    const int a = c == 'x' ? 0 : c == 'y' ? 1 : c == 'z' ? 2 : -1;
    if (a < 0 || (bits & (1 << a))) f.fail(path, value, "must be distinct axes from x, y, z, e.g. \"y\" or \"xz\"");
    bits = uint8_t(bits | (1 << a));
  }
  if (!bits) f.fail(path, value, "must name at least one axis of x, y, z");
  return bits;
}

RegionSpec parseRegion(JsonFields r) {
  RegionSpec spec;
  const std::string& path = r.path();
  r.allow({"name", "shape", "min_mm", "max_mm", "center_mm", "radius_mm", "vertices", "vertex_property", "support",
           "axis", "load_n"});
  r.finish();  // unknown keys first: a typo explains the errors it would cause below
  spec.label = path;
  r.string("name", spec.name);
  if (!spec.name.empty()) spec.label += " (\"" + spec.name + "\")";
  const json& shape_value = r.required("shape", "box, sphere or vertices");
  std::string shape;
  r.string("shape", shape);
  auto forbid = [&](std::initializer_list<const char*> keys) {
    for (const char* k : keys)
      if (const json* v = r.value(k)) r.fail(r.name(k), *v, "does not apply to a " + shape + " region");
  };
  if (shape == "box") {
    spec.shape = RegionShape::kBox;
    r.required("min_mm", "a box needs min_mm and max_mm");
    r.required("max_mm", "a box needs min_mm and max_mm");
    r.vector3("min_mm", spec.min_mm);
    r.vector3("max_mm", spec.max_mm);
    for (int a = 0; a < 3; ++a)
      if (!(spec.max_mm[a] >= spec.min_mm[a]))
        r.fail(r.name("max_mm") + "[" + std::to_string(a) + "]", (*r.value("max_mm"))[std::size_t(a)],
               "must be >= min_mm[" + std::to_string(a) + "] = " + formatNumber(spec.min_mm[a]));
    forbid({"center_mm", "radius_mm", "vertices", "vertex_property"});
  } else if (shape == "sphere") {
    spec.shape = RegionShape::kSphere;
    r.required("center_mm", "a sphere needs center_mm and radius_mm");
    r.required("radius_mm", "a sphere needs center_mm and radius_mm");
    r.vector3("center_mm", spec.center_mm);
    r.positive("radius_mm", spec.radius_mm);
    forbid({"min_mm", "max_mm", "vertices", "vertex_property"});
  } else if (shape == "vertices") {
    spec.shape = RegionShape::kVertices;
    forbid({"min_mm", "max_mm", "center_mm", "radius_mm"});
    if (r.has("vertices") == r.has("vertex_property"))
      r.fail(path, "needs exactly one of \"vertices\" (indices) and \"vertex_property\" (a name)");
    if (const json* list = r.array("vertices")) {
      if (list->empty()) r.fail(r.name("vertices"), *list, "must be a non-empty array of vertex indices");
      for (std::size_t i = 0; i < list->size(); ++i) {
        const json& v = (*list)[i];
        if (!v.is_number_integer() || v.get<long long>() < 0 ||
            v.get<long long>() > std::numeric_limits<uint32_t>::max())
          r.fail(r.name("vertices") + "[" + std::to_string(i) + "]", v, "must be a vertex index (an integer >= 0)");
        spec.vertices.push_back(uint32_t(v.get<long long>()));
      }
    } else {
      r.nonEmptyString("vertex_property", spec.vertex_property);
    }
  } else {
    r.fail(r.name("shape"), shape_value, "must be box, sphere or vertices");
  }
  if (r.has("support") == r.has("load_n"))
    r.fail(path, "needs exactly one of \"support\" (fixed or roller) and \"load_n\" (a force vector)");
  if (const json* support = r.value("support")) {
    std::string type;
    r.string("support", type);
    if (type == "fixed") {
      if (const json* axis = r.value("axis"))
        r.fail(r.name("axis"), *axis, "does not apply: a fixed support holds all axes (\"axis\" is for rollers)");
      spec.held_axes = kHoldAll;
    } else if (type == "roller") {
      spec.held_axes = parseAxes(r, r.required("axis", "the held axis of a roller: x, y or z"), r.name("axis"));
    } else {
      r.fail(r.name("support"), *support, "must be fixed or roller");
    }
  } else {
    if (const json* axis = r.value("axis")) r.fail(r.name("axis"), *axis, "applies to roller supports only");
    r.vector3("load_n", spec.load_n);
  }
  return spec;
}

// ---------------------------------------------------------------------------------------------------
// Exposed faces of the voxel solid

struct ExposedFace {
  uint32_t element;
  int axis;  ///< normal axis
  int sign;  ///< outward normal = sign * e_axis
  std::array<uint32_t, 4> nodes;
  Vec3 centre;
};

Vec3 elementCentre(const HexLevel& level, std::size_t e) {
  const IntCoord& c = level.element_coords[e];
  return level.origin_mm + level.element_size_mm * (Vec3(c[0], c[1], c[2]) + Vec3::Constant(0.5));
}

Vec3 nodePosition(const HexLevel& level, uint32_t n) {
  const IntCoord& c = level.node_coords[n];
  return level.origin_mm + level.element_size_mm * Vec3(c[0], c[1], c[2]);
}

std::vector<ExposedFace> exposedFaces(const HexLevel& level) {
  std::vector<ExposedFace> faces;
  const double h = level.element_size_mm;
  for (std::size_t e = 0; e < level.elementCount(); ++e) {
    const uint32_t* nodes = &level.element_nodes[8 * e];
    for (int a = 0; a < 3; ++a)
      for (int sign : {-1, 1}) {
        // The neighbour across the face shares the node at corner (1 << a) (sign +1) or 0 (sign -1), as its
        // corner 0 or (1 << a).
        const uint32_t shared = sign > 0 ? nodes[1 << a] : nodes[0];
        const int corner_in_neighbour = sign > 0 ? 0 : (1 << a);
        if (level.node_elements[8 * std::size_t(shared) + std::size_t(corner_in_neighbour)] != kNone) continue;
        ExposedFace f{uint32_t(e), a, sign, {}, elementCentre(level, e)};
        f.centre[a] += 0.5 * h * sign;
        int k = 0;
        for (int c = 0; c < 8; ++c)
          if (((c >> a) & 1) == (sign > 0 ? 1 : 0)) f.nodes[std::size_t(k++)] = nodes[c];
        faces.push_back(f);
      }
  }
  return faces;
}

// ---------------------------------------------------------------------------------------------------
// Nearest surface vertex (vertex-set regions): a hash grid of cell size = the search radius.

class VertexLocator {
 public:
  VertexLocator(const mesh::TriangleMesh& m, double radius) : mesh_(m), radius_(radius) {
    for (uint32_t v = 0; v < m.vertexCount(); ++v) cells_[key(cell(m.positions[v]))].push_back(v);
  }
  /// The nearest vertex within the radius, or kNone.
  uint32_t nearest(const Vec3& p) const {
    const std::array<int64_t, 3> c = cell(p);
    uint32_t best = kNone;
    double best_d2 = radius_ * radius_;
    for (int64_t dz = -1; dz <= 1; ++dz)
      for (int64_t dy = -1; dy <= 1; ++dy)
        for (int64_t dx = -1; dx <= 1; ++dx) {
          auto it = cells_.find(key({c[0] + dx, c[1] + dy, c[2] + dz}));
          if (it == cells_.end()) continue;
          for (uint32_t v : it->second) {
            const double d2 = (mesh_.positions[v] - p).squaredNorm();
            if (d2 < best_d2 || (d2 == best_d2 && v < best)) {
              best_d2 = d2;
              best = v;
            }
          }
        }
    return best;
  }

 private:
  std::array<int64_t, 3> cell(const Vec3& p) const {
    return {int64_t(std::floor(p.x() / radius_)), int64_t(std::floor(p.y() / radius_)),
            int64_t(std::floor(p.z() / radius_))};
  }
  static uint64_t key(const std::array<int64_t, 3>& c) {
    return (uint64_t(c[0] & 0x1FFFFF) << 42) | (uint64_t(c[1] & 0x1FFFFF) << 21) | uint64_t(c[2] & 0x1FFFFF);
  }
  const mesh::TriangleMesh& mesh_;
  double radius_;
  std::unordered_map<uint64_t, std::vector<uint32_t>> cells_;
};

double meanEdgeLength(const mesh::TriangleMesh& m) {
  double sum = 0;
  for (const auto& t : m.triangles)
    for (int i = 0; i < 3; ++i)
      sum += (m.positions[t[std::size_t(i)]] - m.positions[t[std::size_t((i + 1) % 3)]]).norm();
  return m.faceCount() ? sum / double(3 * m.faceCount()) : 0.0;
}

// ---------------------------------------------------------------------------------------------------
// Applying patches

std::string heldName(uint8_t bits) {
  if (bits == kHoldAll) return "fixed";
  std::string axes;
  for (int a = 0; a < 3; ++a)
    if (bits & (1 << a)) axes += kAxisName[a];
  return (axes.size() == 1 ? "roller " : "held ") + axes;
}

struct Applier {
  const HexLevel& level;
  LoadCase& out;
  LoadCaseReport& report;
  std::vector<char> node_loaded;  // nodes that received a load (for the held-DOF warning)

  RegionReport apply(const std::vector<const ExposedFace*>& patch, const std::string& label, uint8_t held,
                     const Vec3& force, const std::string& kind) {
    RegionReport r;
    r.label = label;
    r.kind = kind;
    r.faces = patch.size();
    const double h = level.element_size_mm;
    r.area_mm2 = double(patch.size()) * h * h;
    std::set<uint32_t> nodes;
    for (const ExposedFace* f : patch) {
      r.centroid_mm += f->centre;
      nodes.insert(f->nodes.begin(), f->nodes.end());
    }
    r.nodes = nodes.size();
    if (!patch.empty()) r.centroid_mm /= double(patch.size());
    if (held) {
      for (uint32_t n : nodes) out.fixed_mask[n] = uint8_t(out.fixed_mask[n] | held);
    } else {
      // Uniform traction: force / #faces per face, a quarter per node.
      const Vec3 per_node = force / (4.0 * double(patch.size()));
      for (const ExposedFace* f : patch)
        for (uint32_t n : f->nodes) {
          out.nodal_force_n[n] += per_node;
          node_loaded[n] = 1;
        }
      r.force_n = force;
    }
    report.regions.push_back(r);
    return r;
  }
};

void requireNonEmpty(const std::vector<const ExposedFace*>& patch, const std::string& source, const std::string& label,
                     const std::string& what, const HexLevel& level) {
  if (!patch.empty()) return;
  Vec3 lo = Vec3::Constant(std::numeric_limits<double>::infinity()), hi = -lo;
  for (std::size_t e = 0; e < level.elementCount(); ++e) {
    lo = lo.cwiseMin(elementCentre(level, e));
    hi = hi.cwiseMax(elementCentre(level, e));
  }
  const double h2 = 0.5 * level.element_size_mm;
  std::ostringstream s;
  s << source << ": " << label << ": " << what << " selects no exposed face of the voxelized solid (which spans ("
    << formatNumber(lo.x() - h2) << ", " << formatNumber(lo.y() - h2) << ", " << formatNumber(lo.z() - h2) << ") to ("
    << formatNumber(hi.x() + h2) << ", " << formatNumber(hi.y() + h2) << ", " << formatNumber(hi.z() + h2) << ") mm)";
  throw InputError(s.str());
}

/// Half the width along the axis of a support's contact: at least one voxel row (a roller's line).
double supportHalfWidth(const ThreePointBending& tp, double voxel_mm) {
  return 0.5 * std::max(tp.support_width_mm, voxel_mm) * (1 + 1e-9);
}

/// "(x, y, z)" to three decimals, for messages about directions.
std::string roundedVector(const Vec3& v) {
  return "(" + formatNumber(std::round(v.x() * 1000) / 1000) + ", " + formatNumber(std::round(v.y() * 1000) / 1000) + ", " +
         formatNumber(std::round(v.z() * 1000) / 1000) + ")";
}

/// The node of `patch`'s faces nearest `centre` (ties: the lowest index): where the preset's single
/// extra constraints go.
uint32_t nearestPatchNode(const HexLevel& level, const std::vector<const ExposedFace*>& patch, const Vec3& centre) {
  uint32_t best = kNone;
  double best_d2 = std::numeric_limits<double>::infinity();
  for (const ExposedFace* f : patch)
    for (uint32_t n : f->nodes) {
      const double d2 = (nodePosition(level, n) - centre).squaredNorm();
      if (d2 < best_d2 || (d2 == best_d2 && n < best)) {
        best_d2 = d2;
        best = n;
      }
    }
  return best;
}

/// The 3-point preset turned off the grid axes (ThreePointBending::direction_deg; t.direction = d,
/// its supports' and load's positions along the axis set): patches seen from +d and -d in columns
/// along d, supports holding both components across the limb (no grid axis is normal to the rig).
void applyRotatedThreePoint(const HexLevel& level, const LoadCaseSpec& spec, const std::vector<ExposedFace>& faces,
                            const std::vector<double>& s, ThreePointReport& t, Applier& applier) {
  const ThreePointBending& tp = *spec.three_point;
  const double h = level.element_size_mm;
  const Vec3 d = t.direction;
  const Vec3 across = d.cross(t.axis).normalized();  // the columns' second coordinate (first: along the axis)
  // A face is seen from +d (facing = +1) or -d when its outward normal points that way; of each
  // column (one voxel by one voxel across d) the outermost such face is the rig's contact.
  auto patch = [&](double centre_s, int facing, double half_width) {
    std::map<std::pair<int64_t, int64_t>, std::pair<double, const ExposedFace*>> outermost;
    for (std::size_t i = 0; i < faces.size(); ++i) {
      const ExposedFace& f = faces[i];
      if (facing * f.sign * d[f.axis] <= 1e-9 || std::abs(s[i] - centre_s) > half_width) continue;
      const std::pair<int64_t, int64_t> column{std::llround(s[i] / h), std::llround(across.dot(f.centre) / h)};
      const double height = facing * d.dot(f.centre);
      auto [it, fresh] = outermost.try_emplace(column, height, &f);
      if (!fresh && height > it->second.first) it->second = {height, &f};
    }
    std::vector<const ExposedFace*> out;
    for (const auto& [column, best] : outermost) out.push_back(best.second);
    std::sort(out.begin(), out.end());  // face order (deterministic, as the grid-aligned patches)
    return out;
  };
  const double support_half_width = supportHalfWidth(tp, h);
  const auto support_1 = patch(t.support_s_mm[0], -1, support_half_width);
  const auto support_2 = patch(t.support_s_mm[1], -1, support_half_width);
  const auto load = patch(t.load_s_mm, 1, 0.5 * tp.patch_width_mm);
  const std::string dir = roundedVector(d);
  requireNonEmpty(support_1, spec.source, "three_point_bending support_1",
                  "the side facing -" + dir + " at s = " + formatNumber(t.support_s_mm[0]) + " mm", level);
  requireNonEmpty(support_2, spec.source, "three_point_bending support_2",
                  "the side facing -" + dir + " at s = " + formatNumber(t.support_s_mm[1]) + " mm", level);
  requireNonEmpty(load, spec.source, "three_point_bending load",
                  "the side facing " + dir + " at s = " + formatNumber(t.load_s_mm) + " mm", level);
  // No grid axis is normal to the rig, so a support line cannot hold that component alone: it holds
  // both components across the limb (a line that does not slip round the limb either). Turning about
  // the line moves its nodes along the limb, which stays free, so the part is still simply supported;
  // the one mode left, sliding along the limb, is held at one node of support_1.
  Eigen::Index axial;
  t.axis.cwiseAbs().maxCoeff(&axial);
  const uint8_t transverse = uint8_t(kHoldAll & ~(1 << axial));
  const RegionReport r1 = applier.apply(support_1, "support_1", transverse, Vec3::Zero(), heldName(transverse));
  applier.apply(support_2, "support_2", transverse, Vec3::Zero(), heldName(transverse));
  const uint32_t best = nearestPatchNode(level, support_1, r1.centroid_mm);
  applier.out.fixed_mask[best] = uint8_t(applier.out.fixed_mask[best] | (1 << axial));
  t.pin_node_mm[0] = nodePosition(level, best);
  t.pin_held[0] = kAxisName[axial];
  t.pin_node_mm[1] = Vec3::Zero();
  t.pin_held[1].clear();
  applier.apply(load, "load", 0, -tp.load_n * d, "load");
}

void applyThreePoint(const HexLevel& level, const LoadCaseSpec& spec, const std::vector<ExposedFace>& faces,
                     Applier& applier, LoadCaseReport& report) {
  const ThreePointBending& tp = *spec.three_point;
  const std::string where = spec.source + ": three_point_bending";
  validate(tp, where);
  auto [side_axis, side_sign] = parseSide(tp.side, where + ".side");

  // The limb axis: the caller's (mesh::limbAxis of the cast region), else the principal axis of the
  // voxel centres.
  ThreePointReport t;
  const std::size_t M = level.elementCount();
  for (std::size_t e = 0; e < M; ++e) t.centroid_mm += elementCentre(level, e);
  t.centroid_mm /= double(M);
  if (tp.limb_direction) {
    t.axis = tp.limb_direction->normalized();
    Eigen::Index largest;
    t.axis.cwiseAbs().maxCoeff(&largest);
    if (t.axis[largest] < 0) t.axis = -t.axis;
  } else {
    std::vector<Vec3> centres(M);
    for (std::size_t e = 0; e < M; ++e) centres[e] = elementCentre(level, e);
    t.axis = mesh::principalAxisOfPoints(centres).direction;
  }
  if (std::abs(t.axis[side_axis]) > 0.5)
    throw InputError(where + ".side = " + tp.side + ": the load must act across the limb axis, which is " +
                     roundedVector(t.axis) + " here; choose a side across it");
  // A rotated rig: the side's direction turned about the limb axis (across it first, so that the
  // angle is measured around the limb).
  Vec3 d = Vec3::Zero();
  d[side_axis] = side_sign;
  if (tp.direction_deg != 0) {
    d = (d - d.dot(t.axis) * t.axis).normalized();
    d = Eigen::AngleAxisd(tp.direction_deg * std::numbers::pi / 180, t.axis) * d;
    Eigen::Index largest;
    d.cwiseAbs().maxCoeff(&largest);
    side_axis = int(largest);
    side_sign = d[largest] > 0 ? 1 : -1;
    if (std::abs(d[largest]) > 1 - 1e-9) {  // a grid axis: the preset as it is
      d = Vec3::Zero();
      d[side_axis] = side_sign;
    } else {
      t.grid_aligned = false;
    }
  }
  t.side_axis = side_axis;
  t.side_sign = side_sign;
  t.direction = d;

  std::vector<double> s(faces.size());
  t.s_min_mm = std::numeric_limits<double>::infinity();
  t.s_max_mm = -t.s_min_mm;
  for (std::size_t i = 0; i < faces.size(); ++i) {
    s[i] = (faces[i].centre - t.centroid_mm).dot(t.axis);
    t.s_min_mm = std::min(t.s_min_mm, s[i]);
    t.s_max_mm = std::max(t.s_max_mm, s[i]);
  }
  const double L = t.length();
  t.support_s_mm[0] = t.s_min_mm + tp.support_fraction * L;
  t.support_s_mm[1] = t.s_max_mm - tp.support_fraction * L;
  t.load_s_mm = 0.5 * (t.s_min_mm + t.s_max_mm);

  if (!t.grid_aligned) {
    applyRotatedThreePoint(level, spec, faces, s, t, applier);
    report.three_point = t;
    return;
  }
  // The outermost voxel of each column along the side axis, seen from +side and from -side.
  const int u = (side_axis + 1) % 3, v = (side_axis + 2) % 3;
  auto column = [&](const IntCoord& c) { return (uint64_t(uint32_t(c[u])) << 32) | uint32_t(c[v]); };
  std::unordered_map<uint64_t, std::pair<int32_t, int32_t>> extent;  // column -> (min, max) along side_axis
  for (const IntCoord& c : level.element_coords) {
    auto [it, fresh] = extent.try_emplace(column(c), c[side_axis], c[side_axis]);
    if (!fresh) {
      it->second.first = std::min(it->second.first, c[side_axis]);
      it->second.second = std::max(it->second.second, c[side_axis]);
    }
  }
  // A support's contact is a line across the part (a roller), at least one voxel row wide: a wide
  // support held along the rig restrains the part's turning there, and a beam on 10 mm patches
  // deflects about half of a simply supported one (tests/cli/fea_cli_test.cpp).
  const double support_half_width = supportHalfWidth(tp, level.element_size_mm);
  auto patch = [&](double centre_s, int facing, double half_width) {
    std::vector<const ExposedFace*> out;
    for (std::size_t i = 0; i < faces.size(); ++i) {
      const ExposedFace& f = faces[i];
      if (f.axis != side_axis || f.sign != facing || std::abs(s[i] - centre_s) > half_width) continue;
      const IntCoord& c = level.element_coords[f.element];
      const auto& range = extent.at(column(c));
      if (c[side_axis] == (facing > 0 ? range.second : range.first)) out.push_back(&f);
    }
    return out;
  };
  const std::string side_name = std::string(side_sign > 0 ? "+" : "-") + kAxisName[side_axis];
  const std::string opposite_name = std::string(side_sign > 0 ? "-" : "+") + kAxisName[side_axis];
  const auto support_1 = patch(t.support_s_mm[0], -side_sign, support_half_width);
  const auto support_2 = patch(t.support_s_mm[1], -side_sign, support_half_width);
  const auto load = patch(t.load_s_mm, side_sign, 0.5 * tp.patch_width_mm);
  requireNonEmpty(support_1, spec.source, "three_point_bending support_1",
                  "the " + opposite_name + " side at s = " + formatNumber(t.support_s_mm[0]) + " mm", level);
  requireNonEmpty(support_2, spec.source, "three_point_bending support_2",
                  "the " + opposite_name + " side at s = " + formatNumber(t.support_s_mm[1]) + " mm", level);
  requireNonEmpty(load, spec.source, "three_point_bending load",
                  "the " + side_name + " side at s = " + formatNumber(t.load_s_mm) + " mm", level);
  // Both patches are rollers: they hold only the component along the rig (the side axis), as a
  // straight support nose does. Holding more on a whole patch would clamp the section (holding the
  // axial component on the lower half of a rod stops the section turning, and the beam deflects
  // less than half as much as a simply supported one). The rigid modes that rollers leave free
  // (translation across the side axis in two directions, rotation about the side axis) are removed
  // by the fewest extra constraints: the two other components at the node nearest support_1's
  // centre, and at the node nearest support_2's centre the component that rotation about the side
  // axis moves it along most. They are statically determinate: with loads and roller reactions all
  // along the side axis they carry no force.
  const uint8_t roller = uint8_t(1 << side_axis);
  const RegionReport r1 = applier.apply(support_1, "support_1", roller, Vec3::Zero(), heldName(roller));
  const RegionReport r2 = applier.apply(support_2, "support_2", roller, Vec3::Zero(), heldName(roller));
  const int across[2] = {(side_axis + 1) % 3, (side_axis + 2) % 3};
  Vec3 side_direction = Vec3::Zero();
  side_direction[side_axis] = 1;
  const Vec3 turn = side_direction.cross(t.axis);  // how rotation about the side axis moves support_2 from support_1
  const int turn_axis = std::abs(turn[across[0]]) >= std::abs(turn[across[1]]) ? across[0] : across[1];
  const uint8_t pin_bits[2] = {uint8_t((1 << across[0]) | (1 << across[1])), uint8_t(1 << turn_axis)};
  const std::vector<const ExposedFace*>* patches[2] = {&support_1, &support_2};
  const Vec3 centres[2] = {r1.centroid_mm, r2.centroid_mm};
  for (int k = 0; k < 2; ++k) {
    const uint32_t best = nearestPatchNode(level, *patches[k], centres[k]);
    applier.out.fixed_mask[best] = uint8_t(applier.out.fixed_mask[best] | pin_bits[k]);
    t.pin_node_mm[k] = nodePosition(level, best);
    t.pin_held[k] = heldName(pin_bits[k]).substr(heldName(pin_bits[k]).find(' ') + 1);
  }
  Vec3 force = Vec3::Zero();
  force[side_axis] = -side_sign * tp.load_n;
  applier.apply(load, "load", 0, force, "load");
  report.three_point = t;
}

}  // namespace

// -----------------------------------------------------------------------------------------------------

void validate(const ThreePointBending& tp, std::string_view path) {
  check::positive(tp.load_n, path, "load_n");
  parseSide(tp.side, check::fieldPath(path, "side"));
  check::inRange(tp.support_fraction, 0, 0.5, path, "support_fraction", /*open=*/true);
  check::positive(tp.patch_width_mm, path, "patch_width_mm");
  check::nonNegative(tp.support_width_mm, path, "support_width_mm");
  check::finite(tp.direction_deg, path, "direction_deg");
  if (tp.limb_direction && (!tp.limb_direction->allFinite() || !(tp.limb_direction->norm() > 0)))
    throw InputError(check::fieldPath(path, "limb_direction") + " must be a finite non-zero vector");
}

std::pair<int, int> parseSide(const std::string& side, const std::string& field) {
  if (side.size() == 2 && (side[0] == '+' || side[0] == '-') && side[1] >= 'x' && side[1] <= 'z')
    return {side[1] - 'x', side[0] == '+' ? 1 : -1};
  throw InputError(field + " = " + side + " must be +x, -x, +y, -y, +z or -z");
}

LoadCaseSpec parseLoadCase(std::string_view json_text, const std::string& source) {
  json doc;
  try {
    doc = json::parse(json_text.begin(), json_text.end());
  } catch (const json::parse_error& e) {
    throw InputError(source + ": not valid JSON: " + e.what());
  }
  if (!doc.is_object())
    throw InputError(source + ": the load case must be a JSON object with \"regions\" and/or \"three_point_bending\"");
  JsonFields top(doc, "", source);
  top.allow({"regions", "three_point_bending", "description"});
  top.finish();
  LoadCaseSpec spec;
  spec.source = source;
  if (!top.has("regions") && !top.has("three_point_bending"))
    throw InputError(source + ": no \"regions\" and no \"three_point_bending\": nothing supports or loads the part");
  if (const json* regions = top.array("regions"))
    for (std::size_t i = 0; i < regions->size(); ++i) spec.regions.push_back(parseRegion(top.element(*regions, "regions", i)));
  if (auto t = top.object("three_point_bending")) {
    t->allow({"load_n", "side", "support_fraction", "patch_width_mm", "support_width_mm", "direction_deg"});
    t->finish();
    ThreePointBending tp;
    t->number("load_n", tp.load_n);
    t->string("side", tp.side);
    t->number("support_fraction", tp.support_fraction);
    t->number("patch_width_mm", tp.patch_width_mm);
    t->number("support_width_mm", tp.support_width_mm);
    t->number("direction_deg", tp.direction_deg);
    try {
      validate(tp, "three_point_bending");  // the preset's own checks, once
    } catch (const InputError& e) {
      throw InputError(source + ": " + e.what());
    }
    spec.three_point = tp;
  }
  return spec;
}

LoadCaseSpec readLoadCase(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path.string() + ": cannot open the load-case file");
  std::stringstream text;
  text << in.rdbuf();
  return parseLoadCase(text.str(), path.string());
}

LoadCase buildLoadCase(const HexLevel& level, const LoadCaseSpec& spec, const mesh::TriangleMesh* surface,
                       LoadCaseReport* report) {
  if (level.elementCount() == 0) throw InputError(spec.source + ": the voxelized solid has no elements");
  LoadCase out;
  out.fixed_mask.assign(level.nodeCount(), 0);
  out.nodal_force_n.assign(level.nodeCount(), Vec3::Zero());
  LoadCaseReport local;
  LoadCaseReport& rep = report ? *report : local;
  rep = LoadCaseReport{};
  Applier applier{level, out, rep, std::vector<char>(level.nodeCount(), 0)};
  const std::vector<ExposedFace> faces = exposedFaces(level);
  const double h = level.element_size_mm;

  std::optional<VertexLocator> locator;
  for (const RegionSpec& r : spec.regions) {
    std::vector<const ExposedFace*> patch;
    std::string what;
    if (r.shape == RegionShape::kBox) {
      what = "the box";
      for (const ExposedFace& f : faces)
        if ((f.centre.array() >= r.min_mm.array()).all() && (f.centre.array() <= r.max_mm.array()).all())
          patch.push_back(&f);
    } else if (r.shape == RegionShape::kSphere) {
      what = "the sphere";
      for (const ExposedFace& f : faces)
        if ((f.centre - r.center_mm).norm() <= r.radius_mm) patch.push_back(&f);
    } else {
      what = "the vertex set";
      if (!surface || surface->vertexCount() == 0)
        throw InputError(spec.source + ": " + r.label + ": a vertices region needs the solid's surface mesh");
      std::vector<char> in_set(surface->vertexCount(), 0);
      if (r.vertex_property.empty()) {
        for (std::size_t i = 0; i < r.vertices.size(); ++i) {
          if (r.vertices[i] >= surface->vertexCount())
            throw InputError(spec.source + ": " + r.label + ".vertices[" + std::to_string(i) +
                             "] = " + std::to_string(r.vertices[i]) + ": outside the surface's vertices 0.." +
                             std::to_string(surface->vertexCount() - 1));
          in_set[r.vertices[i]] = 1;
        }
      } else {
        auto it = surface->vertex_properties.find(r.vertex_property);
        if (it == surface->vertex_properties.end()) {
          std::string names;
          for (const auto& [name, values] : surface->vertex_properties) names += (names.empty() ? "" : ", ") + name;
          throw InputError(
              spec.source + ": " + r.label + ".vertex_property = \"" + r.vertex_property +
              "\": the surface mesh has no such vertex property (it has: " + (names.empty() ? "none" : names) + ")");
        }
        std::size_t count = 0;
        for (std::size_t v = 0; v < it->second.size(); ++v) count += (in_set[v] = it->second[v] > 0);
        if (!count)
          throw InputError(spec.source + ": " + r.label + ".vertex_property = \"" + r.vertex_property +
                           "\": no vertex has a value > 0");
      }
      if (!locator) locator.emplace(*surface, 2 * h + meanEdgeLength(*surface));
      for (const ExposedFace& f : faces) {
        const uint32_t v = locator->nearest(f.centre);
        if (v != kNone && in_set[v]) patch.push_back(&f);
      }
    }
    requireNonEmpty(patch, spec.source, r.label, what, level);
    applier.apply(patch, r.label, r.held_axes, r.load_n, r.isSupport() ? heldName(r.held_axes) : "load");
  }
  if (spec.three_point) applyThreePoint(level, spec, faces, applier, rep);

  // Force on held components goes straight into the support: say so.
  Vec3 lost = Vec3::Zero(), total = Vec3::Zero();
  for (std::size_t n = 0; n < level.nodeCount(); ++n) {
    total += out.nodal_force_n[n];
    for (int a = 0; a < 3; ++a)
      if (out.fixed_mask[n] & (1 << a)) lost[a] += std::abs(out.nodal_force_n[n][a]);
  }
  if (lost.norm() > 1e-9 * std::max(1.0, total.norm()))
    rep.warnings.push_back(
        formatNumber(lost.norm()) +
        " N of the loads falls on displacement components a support holds; it goes straight into that "
        "support and bends nothing");
  bool any_load = false;
  for (const auto& f : out.nodal_force_n) any_load = any_load || f.squaredNorm() > 0;
  if (!any_load) rep.warnings.push_back("the load case has no load: the displacement will be zero");
  return out;
}

// -----------------------------------------------------------------------------------------------------

std::string SupportCheck::message() const {
  if (unsupported.empty()) return "every part of the solid is held";
  std::ostringstream s;
  s << unsupported.size() << " of " << components << " connected part" << (components == 1 ? "" : "s")
    << " of the solid " << (unsupported.size() == 1 ? "is" : "are")
    << " not held by the supports (the stiffness matrix is singular): ";
  for (std::size_t i = 0; i < unsupported.size(); ++i) {
    const auto& c = unsupported[i];
    s << (i ? "; " : "") << c.voxels << " voxels (" << formatNumber(std::round(c.volume_mm3 * 10) / 10)
      << " mm^3) from (" << formatNumber(c.bbox_min_mm.x()) << ", " << formatNumber(c.bbox_min_mm.y()) << ", "
      << formatNumber(c.bbox_min_mm.z()) << ") to (" << formatNumber(c.bbox_max_mm.x()) << ", "
      << formatNumber(c.bbox_max_mm.y()) << ", " << formatNumber(c.bbox_max_mm.z()) << ") mm, "
      << (c.held_dofs == 0 ? std::string("no support") : std::to_string(c.held_dofs) + " held displacement components")
      << ", free: " << c.free_description;
    if (c.force_n.norm() > 0) s << ", loaded with " << formatNumber(std::round(c.force_n.norm() * 1000) / 1000) << " N";
    if (i == 4 && unsupported.size() > 6) {
      s << "; and " << unsupported.size() - 5 << " more";
      break;
    }
  }
  return s.str();
}

SupportCheck findUnsupportedComponents(const HexLevel& level, const LoadCase& load_case) {
  const std::size_t M = level.elementCount(), N = level.nodeCount();
  CASTFORGE_ASSERT(load_case.fixed_mask.size() == N, "fixed_mask has one entry per node");
  DisjointSets sets(M);
  for (std::size_t n = 0; n < N; ++n) {
    uint32_t first = kNone;
    for (int c = 0; c < 8; ++c) {
      const uint32_t e = level.node_elements[8 * n + std::size_t(c)];
      if (e == kNone) continue;
      if (first == kNone)
        first = e;
      else
        sets.unite(first, e);
    }
  }
  std::vector<uint32_t> component(M);
  std::unordered_map<uint32_t, uint32_t> id_of_root;
  for (std::size_t e = 0; e < M; ++e) {
    const uint32_t root = sets.find(uint32_t(e));
    auto [it, fresh] = id_of_root.try_emplace(root, uint32_t(id_of_root.size()));
    component[e] = it->second;
  }
  const std::size_t C = id_of_root.size();
  const double h = level.element_size_mm;

  struct Acc {
    std::size_t voxels = 0, held = 0;
    Vec3 lo = Vec3::Constant(std::numeric_limits<double>::infinity()),
         hi = -Vec3::Constant(std::numeric_limits<double>::infinity());
    Vec3 centre_sum = Vec3::Zero();
    Matrix6 gram = Matrix6::Zero();
    uint8_t axes = 0;
    Vec3 force = Vec3::Zero();
  };
  std::vector<Acc> acc(C);
  for (std::size_t e = 0; e < M; ++e) {
    Acc& a = acc[component[e]];
    ++a.voxels;
    const Vec3 c = elementCentre(level, e);
    a.lo = a.lo.cwiseMin(c - Vec3::Constant(0.5 * h));
    a.hi = a.hi.cwiseMax(c + Vec3::Constant(0.5 * h));
    a.centre_sum += c;
  }
  // Each node belongs to one component (all its elements are connected through it).
  std::vector<uint32_t> node_component(N, kNone);
  for (std::size_t e = 0; e < M; ++e)
    for (int c = 0; c < 8; ++c) node_component[level.element_nodes[8 * e + std::size_t(c)]] = component[e];
  for (std::size_t n = 0; n < N; ++n)
    if (node_component[n] != kNone && n < load_case.nodal_force_n.size())
      acc[node_component[n]].force += load_case.nodal_force_n[n];
  for (std::size_t n = 0; n < N; ++n) {
    const uint8_t bits = load_case.fixed_mask[n];
    if (!bits || node_component[n] == kNone) continue;
    Acc& a = acc[node_component[n]];
    const double scale = std::max((a.hi - a.lo).norm(), h);
    const IntCoord& q = level.node_coords[n];
    const Vec3 x = level.origin_mm + h * Vec3(q[0], q[1], q[2]);
    const Vec3 r = (x - a.centre_sum / double(a.voxels)) / scale;
    for (int d = 0; d < 3; ++d) {
      if (!(bits & (1 << d))) continue;
      ++a.held;
      a.axes = uint8_t(a.axes | (1 << d));
      Eigen::Matrix<double, 6, 1> row;
      row.head<3>() = Vec3::Unit(d);
      row.tail<3>() = r.cross(Vec3::Unit(d));  // (w x r)_d = w . (r x e_d)
      a.gram += row * row.transpose();
    }
  }

  SupportCheck check;
  check.components = C;
  for (uint32_t id = 0; id < C; ++id) {
    Acc& a = acc[id];
    Eigen::Matrix<double, 6, 1> values;
    Matrix6 vectors;
    symmetricEigen6(a.gram, values, vectors);
    const double tol = 1e-9 * std::max(values.maxCoeff(), 1e-300);
    int free_modes = 0;
    for (int i = 0; i < 6; ++i) free_modes += values[i] <= tol;
    if (a.held == 0) free_modes = 6;
    if (free_modes == 0) continue;
    UnsupportedComponent u;
    u.voxels = a.voxels;
    u.volume_mm3 = double(a.voxels) * h * h * h;
    u.bbox_min_mm = a.lo;
    u.bbox_max_mm = a.hi;
    u.held_dofs = a.held;
    u.free_modes = free_modes;
    u.force_n = a.force;
    for (std::size_t e = 0; e < M; ++e)
      if (component[e] == id) u.elements.push_back(uint32_t(e));
    std::vector<std::string> parts;
    int free_translations = 0;
    for (int d = 0; d < 3; ++d)
      if (!(a.axes & (1 << d))) {
        parts.push_back(std::string("translation ") + kAxisName[d]);
        ++free_translations;
      }
    const int rotations = free_modes - free_translations;
    if (rotations == 1 && a.held > 0) {
      // The null-space direction with a rotation part (orthogonal to the free translations).
      Eigen::Matrix<double, 6, 1> best = Eigen::Matrix<double, 6, 1>::Zero();
      for (int i = 0; i < 6; ++i) {
        if (values[i] > tol) continue;
        Eigen::Matrix<double, 6, 1> m = vectors.col(i);
        for (int d = 0; d < 3; ++d)
          if (!(a.axes & (1 << d))) m[d] = 0;
        if (m.tail<3>().norm() > best.tail<3>().norm()) best = m;
      }
      const Vec3 w = best.tail<3>(), t = best.head<3>();
      if (w.norm() > 1e-6) {
        const double scale = std::max((a.hi - a.lo).norm(), h);
        const Vec3 axis = w.normalized() * (w[Eigen::Index(0)] + w[1] + w[2] < 0 ? -1.0 : 1.0);
        const Vec3 through = a.centre_sum / double(a.voxels) + scale * w.cross(t) / w.squaredNorm();
        auto r3 = [](double v) { return formatNumber(std::round(v * 1000) / 1000 + 0.0); };  // + 0.0: no "-0"
        auto r1 = [](double v) { return formatNumber(std::round(v * 10) / 10 + 0.0); };
        parts.push_back("rotation about (" + r3(axis.x()) + ", " + r3(axis.y()) + ", " + r3(axis.z()) + ") through (" +
                        r1(through.x()) + ", " + r1(through.y()) + ", " + r1(through.z()) + ") mm");
      } else {
        parts.push_back("1 rotation");
      }
    } else if (rotations > 0) {
      parts.push_back(std::to_string(rotations) + " rotations");
    }
    for (std::size_t i = 0; i < parts.size(); ++i) u.free_description += (i ? ", " : "") + parts[i];
    check.unsupported.push_back(u);
  }
  std::stable_sort(check.unsupported.begin(), check.unsupported.end(),
                   [](const UnsupportedComponent& a, const UnsupportedComponent& b) { return a.voxels > b.voxels; });
  return check;
}

std::vector<char> patchNeighbourhood(const HexLevel& level, const LoadCase& load_case, double distance_mm) {
  const std::size_t N = level.nodeCount();
  CASTFORGE_ASSERT(load_case.fixed_mask.size() == N && load_case.nodal_force_n.size() == N,
                   "load case sized for the level");
  std::vector<char> seeds(N, 0);
  for (std::size_t n = 0; n < N; ++n) seeds[n] = load_case.fixed_mask[n] || load_case.nodal_force_n[n].squaredNorm() > 0;
  return nodeNeighbourhood(level, seeds, distance_mm);
}

std::vector<char> nodeNeighbourhood(const HexLevel& level, const std::vector<char>& seed_nodes, double distance_mm) {
  const std::size_t M = level.elementCount(), N = level.nodeCount();
  CASTFORGE_ASSERT(seed_nodes.size() == N, "seed nodes sized for the level");
  const int steps = int(std::floor(distance_mm / level.element_size_mm + 1e-9));
  // Breadth-first from the seeds, `steps` steps through shared elements.
  std::vector<int> depth(N, -1);
  std::vector<uint32_t> frontier;
  for (std::size_t n = 0; n < N; ++n)
    if (seed_nodes[n]) {
      depth[n] = 0;
      frontier.push_back(uint32_t(n));
    }
  for (int d = 1; d <= steps && !frontier.empty(); ++d) {
    std::vector<uint32_t> next;
    for (uint32_t n : frontier)
      for (int c = 0; c < 8; ++c) {
        const uint32_t e = level.node_elements[8 * std::size_t(n) + std::size_t(c)];
        if (e == kNone) continue;
        for (int k = 0; k < 8; ++k) {
          const uint32_t m = level.element_nodes[8 * std::size_t(e) + std::size_t(k)];
          if (depth[m] < 0) {
            depth[m] = d;
            next.push_back(m);
          }
        }
      }
    frontier.swap(next);
  }
  std::vector<char> near(M, 0);
  for (std::size_t e = 0; e < M; ++e)
    for (int c = 0; c < 8; ++c) near[e] = near[e] || depth[level.element_nodes[8 * e + std::size_t(c)]] >= 0;
  return near;
}

VoxelGrid withoutUnsupported(const VoxelGrid& grid, const SupportCheck& check) {
  std::vector<char> drop(grid.voxels.size(), 0);
  for (const auto& c : check.unsupported)
    for (const uint32_t e : c.elements) drop[e] = 1;
  VoxelGrid kept;
  kept.origin_mm = grid.origin_mm;
  kept.voxel_size_mm = grid.voxel_size_mm;
  const bool scaled = !grid.youngs_scale.empty();
  for (std::size_t e = 0; e < grid.voxels.size(); ++e) {
    if (drop[e]) continue;
    kept.voxels.push_back(grid.voxels[e]);
    if (scaled) kept.youngs_scale.push_back(grid.youngs_scale[e]);
  }
  return kept;
}

}  // namespace castforge::fea
