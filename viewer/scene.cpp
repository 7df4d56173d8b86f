#include "scene.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <sstream>
#include <tbb/parallel_for.h>
#include <unordered_map>

#include "core/error.h"
#include "core/text.h"
#include "design/design_folder.h"
#include "design/folder_format.h"
#include "mesh/mesh_io.h"
#include "mesh/limb_axis.h"

namespace castforge::viewer {
namespace fs = std::filesystem;
namespace {

std::vector<float> toValues(const std::vector<double>& v) {
  std::vector<float> out(v.size());
  for (std::size_t i = 0; i < v.size(); ++i) out[i] = std::isfinite(v[i]) ? float(v[i]) : kMissingValue;
  return out;
}

const std::vector<double>* vertexProperty(const Layer& layer, const std::string& name) {
  const auto it = layer.mesh.vertex_properties.find(name);
  return it == layer.mesh.vertex_properties.end() ? nullptr : &it->second;
}
const std::vector<double>* faceProperty(const Layer& layer, const std::string& name) {
  const auto it = layer.mesh.face_properties.find(name);
  return it == layer.mesh.face_properties.end() ? nullptr : &it->second;
}

std::string unitOf(const std::string& property) {
  auto ends = [&](const std::string& s) { return property.size() >= s.size() && property.compare(property.size() - s.size(), s.size(), s) == 0; };
  if (property == "T" || property == "tau" || ends("_degc")) return "degC";
  if (ends("_mpa")) return "MPa";
  if (ends("_mm") || property == "distance" || ends("distance")) return "mm";
  return "";
}

SceneFrame frameOf(const mesh::TriangleMesh& m) {
  SceneFrame f;
  const std::vector<Eigen::Vector3d>& points = m.positions;
  if (points.empty()) return f;
  // The engine's limb axis (the end loops' centres of an open tube, else the principal axis, with
  // the sign rule that shows the same limb upright every time): on a short, wide part such as the
  // neck the largest variance lies across the tube.
  const Eigen::Vector3d axis = mesh::limbAxis(m).direction;
  Eigen::Vector3d front = Eigen::Vector3d::UnitY();
  if (std::abs(axis.dot(front)) > 0.9) front = Eigen::Vector3d::UnitX();
  front = (front - front.dot(axis) * axis).normalized();
  f.axis = axis;
  f.front = front;
  Eigen::Vector3d lo = points[0], hi = points[0];
  for (const auto& p : points) {
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  f.centre = 0.5 * (lo + hi);
  double r2 = 0;
  for (const auto& p : points) r2 = std::max(r2, (p - f.centre).squaredNorm());
  f.radius_mm = std::max(1.0, std::sqrt(r2));
  return f;
}

std::optional<Layer> readLayer(const fs::path& path, const std::string& name) {
  if (!fs::is_regular_file(path)) return std::nullopt;
  Layer layer;
  layer.name = name;
  layer.mesh = mesh::readMesh(path);
  return layer;
}

Field scalarField(std::string name, std::string title, std::string unit, ColourMap map, std::size_t layer, std::vector<float> values,
                  std::string description) {
  Field f;
  f.name = std::move(name);
  f.title = std::move(title);
  f.unit = std::move(unit);
  f.map = map;
  f.description = std::move(description);
  FieldPart part;
  part.layer = layer;
  part.values = std::move(values);
  f.parts.push_back(std::move(part));
  updateFieldRange(f);
  return f;
}

/// A field of one value per face of `layer` (a face property).
Field faceField(std::string name, std::string title, ColourMap map, std::size_t layer, std::vector<float> values, std::string description) {
  Field f = scalarField(std::move(name), std::move(title), "", map, layer, std::move(values), std::move(description));
  f.parts[0].per_face = true;
  return f;
}

/// A layer drawn in one neutral colour (a mesh without fields).
Field plainField(std::string name, std::string title, std::size_t layer, std::size_t vertices) {
  Field f;
  f.name = std::move(name);
  f.title = std::move(title);
  f.map = ColourMap::Plain;
  FieldPart part;
  part.layer = layer;
  part.values.assign(vertices, 0.0f);
  part.plain = true;
  f.parts.push_back(std::move(part));
  return f;
}

/// Appends to `m` an arrow whose tip is at `tip` and whose shaft runs back along `back` (unit):
/// a cone `head_mm` long, then a shaft to `length_mm`, 16 sides, both ends capped.
void appendArrow(mesh::TriangleMesh& m, const Eigen::Vector3d& tip, const Eigen::Vector3d& back, double length_mm,
                 double head_mm, double head_radius_mm, double shaft_radius_mm) {
  constexpr int kSides = 16;
  const Eigen::Vector3d u = back.unitOrthogonal(), v = back.cross(u);
  auto ring = [&](const Eigen::Vector3d& centre, double radius) {
    const uint32_t first = uint32_t(m.positions.size());
    for (int k = 0; k < kSides; ++k) {
      const double a = 2 * std::acos(-1.0) * k / kSides;
      m.positions.push_back(centre + radius * (std::cos(a) * u + std::sin(a) * v));
    }
    return first;
  };
  auto point = [&](const Eigen::Vector3d& p) {
    m.positions.push_back(p);
    return uint32_t(m.positions.size() - 1);
  };
  const uint32_t apex = point(tip);
  const uint32_t head = ring(tip + head_mm * back, head_radius_mm);
  const uint32_t shaft0 = ring(tip + head_mm * back, shaft_radius_mm);
  const uint32_t shaft1 = ring(tip + length_mm * back, shaft_radius_mm);
  const uint32_t end = point(tip + length_mm * back);
  for (uint32_t k = 0; k < kSides; ++k) {
    const uint32_t n = (k + 1) % kSides;
    m.triangles.push_back({apex, head + n, head + k});       // the cone
    m.triangles.push_back({head + k, head + n, shaft0 + n});  // the head's back, out to the shaft
    m.triangles.push_back({head + k, shaft0 + n, shaft0 + k});
    m.triangles.push_back({shaft0 + k, shaft0 + n, shaft1 + n});  // the shaft
    m.triangles.push_back({shaft0 + k, shaft1 + n, shaft1 + k});
    m.triangles.push_back({shaft1 + k, shaft1 + n, end});     // the cap
  }
}

bool intersect(const Ray& ray, const Eigen::Vector3d& a, const Eigen::Vector3d& b, const Eigen::Vector3d& c, double& t, double& u, double& v);

/// Where the line through `point` along `outward` first meets `solid` coming from outside (a patch's
/// centroid is a mean over faces across a curved part, inside it); `point` itself when the line
/// meets nothing above it (it passes through a hole of the web).
Eigen::Vector3d surfaceAbove(const mesh::TriangleMesh& solid, const Eigen::Vector3d& point, const Eigen::Vector3d& outward) {
  constexpr double kFarMm = 1000;
  const Ray ray{point + kFarMm * outward, -outward};
  double nearest = kFarMm;
  for (const auto& tri : solid.triangles) {
    double t = 0, u = 0, v = 0;
    if (intersect(ray, solid.positions[tri[0]], solid.positions[tri[1]], solid.positions[tri[2]], t, u, v)) nearest = std::min(nearest, t);
  }
  return ray.origin + nearest * ray.direction;
}

/// The 3-point rig of each analysed direction (metrics.json optimized.fea.directions): an arrow
/// pressing on the load patch along -d and one under each support pushing back along +d, their tips
/// on the solid's surface (2 mm off it). Empty when the metrics have no rig (a load case of the
/// user's, an older folder).
std::optional<Layer> rigLayer(const nlohmann::json& metrics, const mesh::TriangleMesh& solid) {
  const nlohmann::json* directions = &metrics;
  for (const char* key : {"optimized", "fea", "directions"}) {
    if (!directions->is_object() || !directions->contains(key)) return std::nullopt;
    directions = &(*directions)[key];
  }
  if (!directions->is_array()) return std::nullopt;
  auto vec = [](const nlohmann::json& j) { return Eigen::Vector3d(j.at(0).get<double>(), j.at(1).get<double>(), j.at(2).get<double>()); };
  Layer layer;
  layer.name = "rig";
  for (const nlohmann::json& d : *directions) {
    if (!d.contains("load_centroid_mm") || !d.contains("load_direction")) continue;
    const Eigen::Vector3d dir = vec(d["load_direction"]).normalized();
    appendArrow(layer.mesh, surfaceAbove(solid, vec(d["load_centroid_mm"]), dir) + 2 * dir, dir, 45, 10, 4, 1.5);
    for (const nlohmann::json& support : d.value("support_centroids_mm", nlohmann::json::array()))
      appendArrow(layer.mesh, surfaceAbove(solid, vec(support), -dir) - 2 * dir, -dir, 25, 7, 3, 1.2);
  }
  if (layer.mesh.empty()) return std::nullopt;
  return layer;
}

std::size_t addLayer(Scene& scene, Layer layer) {
  scene.layers.push_back(std::move(layer));
  return scene.layers.size() - 1;
}

void addFigure(Scene& scene, const nlohmann::json& metrics, const std::string& label, std::initializer_list<const char*> path, int digits = 4) {
  const nlohmann::json* node = &metrics;
  for (const char* key : path) {
    if (!node->is_object() || !node->contains(key)) return;
    node = &(*node)[key];
  }
  if (node->is_number()) {
    std::ostringstream s;
    s.precision(digits);
    s << node->get<double>();
    scene.figures.emplace_back(label, s.str());
  } else if (node->is_string() || node->is_boolean()) {
    scene.figures.emplace_back(label, node->dump());
  }
}

bool intersect(const Ray& ray, const Eigen::Vector3d& a, const Eigen::Vector3d& b, const Eigen::Vector3d& c, double& t, double& u, double& v) {
  // Moller-Trumbore, both sides (the scan and the band are open surfaces).
  const Eigen::Vector3d e1 = b - a, e2 = c - a;
  const Eigen::Vector3d p = ray.direction.cross(e2);
  const double det = e1.dot(p);
  if (std::abs(det) < 1e-14) return false;
  const double inv = 1.0 / det;
  const Eigen::Vector3d s = ray.origin - a;
  u = s.dot(p) * inv;
  if (u < 0 || u > 1) return false;
  const Eigen::Vector3d q = s.cross(e1);
  v = ray.direction.dot(q) * inv;
  if (v < 0 || u + v > 1) return false;
  t = e2.dot(q) * inv;
  return t > 0;
}


/// For each of `targets`, the value of the nearest of `sources` within `radius_mm` (kMissingValue
/// where there is none). A uniform hash grid: the band and the solid are thin shells, so each cell
/// holds a handful of points and a query looks at 27 cells.
std::vector<float> nearestValues(const std::vector<Eigen::Vector3d>& sources, const std::vector<double>& values,
                                 const std::vector<Eigen::Vector3d>& targets, double radius_mm) {
  const double h = radius_mm;
  auto key = [&](const Eigen::Vector3d& p) {
    return Eigen::Vector3i(int(std::floor(p.x() / h)), int(std::floor(p.y() / h)), int(std::floor(p.z() / h)));
  };
  auto hash = [](const Eigen::Vector3i& k) {
    return (uint64_t(uint32_t(k.x())) * 73856093u) ^ (uint64_t(uint32_t(k.y())) * 19349663u) ^ (uint64_t(uint32_t(k.z())) * 83492791u);
  };
  std::unordered_map<uint64_t, std::vector<uint32_t>> grid;
  for (uint32_t i = 0; i < sources.size(); ++i) grid[hash(key(sources[i]))].push_back(i);
  std::vector<float> out(targets.size(), kMissingValue);
  tbb::parallel_for(std::size_t(0), targets.size(), [&](std::size_t t) {
    const Eigen::Vector3i k = key(targets[t]);
    double best = radius_mm * radius_mm;
    for (int dz = -1; dz <= 1; ++dz)
      for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx) {
          const auto it = grid.find(hash(k + Eigen::Vector3i(dx, dy, dz)));
          if (it == grid.end()) continue;
          for (const uint32_t i : it->second) {
            const double d2 = (sources[i] - targets[t]).squaredNorm();
            if (d2 <= best) {
              best = d2;
              out[t] = float(values[i]);
            }
          }
        }
  });
  return out;
}
}  // namespace

void updateFieldRange(Field& field) {
  double lo = std::numeric_limits<double>::infinity(), hi = -lo;
  std::vector<float> all;
  for (const auto& part : field.parts) {
    if (part.plain) continue;
    for (const float v : part.values)
      if (v > kMissingValue) {
        lo = std::min(lo, double(v));
        hi = std::max(hi, double(v));
        all.push_back(v);
      }
  }
  if (!(lo <= hi)) lo = hi = 0;
  field.min = lo;
  field.max = hi;
  field.range_min = lo;
  field.range_max = hi;
  if (field.name == "stress" && !all.empty()) {
    // The peaks sit in the rig's contact patches and grow with refinement (docs/fea.md): a colour
    // range to the absolute max would leave the rest of the cast dark.
    const std::size_t k = std::min(all.size() - 1, std::size_t(0.995 * double(all.size() - 1)));
    std::nth_element(all.begin(), all.begin() + std::ptrdiff_t(k), all.end());
    field.range_min = 0;
    field.range_max = std::max(double(all[k]), 1e-9);
  }
}

namespace {

/// A categorical field of one cell id per face of layer `scan` (band faces drawn dark), with the
/// cells' sites as a point layer when given; replaces a field of the same name.
void setCellField(Scene& scene, std::size_t scan, const std::string& field_name, const std::string& title,
                  const std::string& description, const std::vector<uint32_t>& face_cell, const std::vector<uint8_t>& face_band,
                  const std::vector<Eigen::Vector3d>* generators) {
  CASTFORGE_ASSERT(face_cell.size() == scene.layers[scan].mesh.faceCount(), "setCellField: one cell per face");
  Field f;
  f.name = field_name;
  f.title = title;
  f.map = ColourMap::Categorical;
  f.description = description;
  FieldPart cells;
  cells.layer = scan;
  cells.per_face = true;
  cells.values.assign(face_cell.begin(), face_cell.end());
  cells.band_flag.assign(face_band.begin(), face_band.end());
  f.parts.push_back(std::move(cells));
  if (generators && !generators->empty()) {
    std::size_t layer = scene.layers.size();
    for (std::size_t i = 0; i < scene.layers.size(); ++i)
      if (scene.layers[i].name == "generators") layer = i;
    if (layer == scene.layers.size()) {
      Layer points;
      points.name = "generators";
      points.points = true;
      scene.layers.push_back(std::move(points));
    }
    scene.layers[layer].mesh.positions = *generators;
    FieldPart points;
    points.layer = layer;
    points.values.assign(generators->size(), 0.0f);
    points.plain = true;
    f.parts.push_back(std::move(points));
  }
  updateFieldRange(f);
  std::size_t cell_count = 0;
  for (const uint32_t c : face_cell) cell_count = std::max<std::size_t>(cell_count, c + 1);
  f.min = 0;
  f.max = double(cell_count);
  for (auto& existing : scene.fields)
    if (existing.name == field_name) {
      existing = std::move(f);
      return;
    }
  scene.fields.push_back(std::move(f));
}

}  // namespace

void setPatternField(Scene& scene, const std::string& field_name, const std::vector<uint32_t>& face_cell,
                     const std::vector<uint8_t>& face_band, const std::vector<Eigen::Vector3d>* generators) {
  CASTFORGE_ASSERT(scene.pattern.has_value(), "setPatternField without a scan");
  setCellField(scene, scene.pattern->scan_layer, field_name,
               field_name == "pattern" ? "Hollowed Voronoi cells" : "uniform pattern cells",
               field_name == "pattern" ? "the optimized tessellation: one colour per cell, the band P (the cast's material) dark"
                                       : "the uniformly-sparse baseline (lambda = 0, same A(P)): cells, the band dark",
               face_cell, face_band, generators);
}

void setCompareField(Scene& scene) {
  std::size_t pattern = scene.fields.size(), uniform = scene.fields.size();
  for (std::size_t i = 0; i < scene.fields.size(); ++i) {
    if (scene.fields[i].name == "pattern") pattern = i;
    if (scene.fields[i].name == "uniform-pattern") uniform = i;
  }
  if (pattern == scene.fields.size() || uniform == scene.fields.size()) return;
  Field compare = scene.fields[pattern];
  compare.name = "compare";
  compare.title = "optimized (left) | uniform (right)";
  compare.description = "the optimized pattern beside the uniformly-sparse baseline of the same A(P)";
  FieldPart baseline = scene.fields[uniform].parts.front();
  const Eigen::Vector3d side = scene.frame.axis.cross(scene.frame.front).normalized();
  double lo = std::numeric_limits<double>::infinity(), hi = -lo;
  for (const auto& p : scene.layers[compare.parts.front().layer].mesh.positions) {
    lo = std::min(lo, p.dot(side));
    hi = std::max(hi, p.dot(side));
  }
  baseline.offset_mm = side * (1.15 * (hi - lo) + 10.0);
  compare.parts.push_back(std::move(baseline));
  for (auto& existing : scene.fields)
    if (existing.name == "compare") {
      existing = std::move(compare);
      return;
    }
  scene.fields.insert(scene.fields.begin() + std::ptrdiff_t(uniform) + 1, std::move(compare));  // listed beside the two patterns
}

SceneFrame frameFor(const Scene& scene, const Field& field) {
  SceneFrame f = scene.frame;
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity()), hi = -lo;
  for (const auto& part : field.parts) {
    const Eigen::Vector3d& offset = part.offset_mm;
    for (const auto& p : scene.layers[part.layer].mesh.positions) {
      lo = lo.cwiseMin(p + offset);
      hi = hi.cwiseMax(p + offset);
    }
  }
  if (!(lo.x() <= hi.x())) return f;
  f.centre = 0.5 * (lo + hi);
  double r2 = 0;
  for (const auto& part : field.parts) {
    const Eigen::Vector3d& offset = part.offset_mm;
    for (const auto& p : scene.layers[part.layer].mesh.positions) r2 = std::max(r2, (p + offset - f.centre).squaredNorm());
  }
  f.radius_mm = std::max(1.0, std::sqrt(r2));
  return f;
}

const Field& Scene::field(const std::string& name) const { return fields[fieldIndex(name)]; }

std::size_t Scene::fieldIndex(const std::string& name) const {
  for (std::size_t i = 0; i < fields.size(); ++i)
    if (fields[i].name == name) return i;
  throw InputError("--field " + name + ": " + source.string() + " has no such field (it has: " + fieldNames() + ")");
}

std::string Scene::fieldNames() const {
  std::string s;
  for (const auto& f : fields) s += (s.empty() ? "" : ", ") + f.name;
  return s;
}

Scene loadScene(const fs::path& path) {
  Scene scene;
  scene.source = path;
  if (!fs::exists(path)) throw InputError(path.string() + ": no such file or folder");
  std::optional<std::size_t> frame_layer;  // the scan, else the band, else the solid

  if (!fs::is_directory(path)) {
    Layer layer = *readLayer(path, "mesh");
    const std::size_t index = addLayer(scene, std::move(layer));
    const Layer& l = scene.layers[index];
    for (const auto& [name, values] : l.mesh.vertex_properties)
      scene.fields.push_back(scalarField(name, name, unitOf(name), ColourMap::Inferno, index, toValues(values), "vertex property " + name));
    for (const auto& [name, values] : l.mesh.face_properties)
      scene.fields.push_back(faceField(name, name, ColourMap::Categorical, index, toValues(values), "face property " + name + ", one colour per value"));
    if (scene.fields.empty()) scene.fields.push_back(plainField("surface", "surface", index, l.mesh.vertexCount()));
    scene.frame = frameOf(l.mesh);
    return scene;
  }

  // A design or a pattern folder, read by the engine's readDesignFolder (file names and layout:
  // design/folder_format.h).
  design::DesignFolder folder = design::readDesignFolder(path);
  auto layerOf = [](std::optional<mesh::TriangleMesh>& m, const char* name) -> std::optional<Layer> {
    if (!m) return std::nullopt;
    Layer layer;
    layer.name = name;
    layer.mesh = std::move(*m);
    return layer;
  };
  const bool outer = folder.kind == design::DesignFolder::Kind::OuterLayer || folder.kind == design::DesignFolder::Kind::TwoLayer;
  // An outer-layer folder: the scan layer is S_o (the region 1 mm out), the band layer S_h.
  std::optional<Layer> scan = layerOf(folder.surface, "scan");
  std::optional<Layer> band = layerOf(folder.band, outer ? "outer layer" : "band");
  std::optional<Layer> uniform = layerOf(folder.uniform_band, "uniform band");
  std::optional<Layer> solid = layerOf(folder.solid, "solid");
  const nlohmann::json& metrics = folder.metrics;

  if (scan) {
    const std::size_t s = addLayer(scene, std::move(*scan));
    const Layer& l = scene.layers[s];
    frame_layer = s;
    const auto* T = vertexProperty(l, design::keys::kTemperature);
    const auto* tau = vertexProperty(l, design::keys::kThreshold);
    const auto* C = vertexProperty(l, design::keys::kSensitivity);
    const auto* rho = vertexProperty(l, design::keys::kDensity);
    if (T) scene.fields.push_back(scalarField("T", "T, skin temperature", "degC", ColourMap::Inferno, s, toValues(*T), "skin temperature mapped from the thermal images"));
    if (tau) scene.fields.push_back(scalarField("tau", "tau, temperature threshold", "degC", ColourMap::Inferno, s, toValues(*tau), "the sensitivity threshold images (Eq. 1)"));
    if (T && tau) {
      std::vector<double> d(T->size());
      for (std::size_t i = 0; i < d.size(); ++i) d[i] = (*T)[i] - (*tau)[i];
      scene.fields.push_back(scalarField("T-tau", "T - tau", "degC", ColourMap::Inferno, s, toValues(d), "how far the skin is above its threshold"));
    }
    // The skin under the printed cast (thermal/skin_under_cast.h): theta for the optimized and the
    // uniform cast, their difference (the comparison: positive where the optimized cast is cooler) and
    // the local sensation.
    const auto* theta = vertexProperty(l, design::keys::kTheta);
    const auto* theta_uniform = vertexProperty(l, design::keys::kUniformTheta);
    const auto* sensation = vertexProperty(l, design::keys::kSensation);
    if (theta) scene.fields.push_back(scalarField("theta", "theta, skin under the cast", "degC", ColourMap::Inferno, s, toValues(*theta), "the predicted skin temperature under the optimized cast"));
    if (theta_uniform) scene.fields.push_back(scalarField("theta-uniform", "theta, skin under the uniform cast", "degC", ColourMap::Inferno, s, toValues(*theta_uniform), "the same under the uniform cast of equal coverage"));
    if (theta && theta_uniform) {
      std::vector<double> d(theta->size());
      for (std::size_t i = 0; i < d.size(); ++i) d[i] = (*theta_uniform)[i] - (*theta)[i];
      scene.fields.push_back(scalarField("theta-gain", "theta uniform - theta optimized", "degC", ColourMap::Viridis, s, toValues(d), "how much cooler the optimized cast keeps the skin"));
    }
    if (sensation) scene.fields.push_back(scalarField("sensation", "local thermal sensation under the cast", "", ColourMap::Inferno, s, toValues(*sensation), "Zhang's 9-point scale: 0 neutral, 1 slightly warm, 2 warm"));
    if (C) scene.fields.push_back(scalarField("C", "C, thermal-comfort sensitivity", "", ColourMap::Inferno, s, toValues(*C), "Eq. 2: high = keep uncovered"));
    if (rho) scene.fields.push_back(scalarField("rho", "rho, cell density", "", ColourMap::Viridis, s, toValues(*rho), "Eq. 2's density of the second paper's CVT"));
    if (C && !outer) {  // the pattern panel re-runs paper 1's pattern stage
      PatternSetup setup;
      setup.scan_layer = s;
      setup.C = *C;
      setup.rho = rho ? *rho : std::vector<double>(C->size(), 1.0);
      if (metrics.contains("options") && metrics["options"].is_object()) {
        // The pattern panel's defaults; a value of the wrong kind is the folder's fault, said so.
        const auto& o = metrics["options"];
        auto number = [&](const char* key, double lo) -> std::optional<double> {
          if (!o.contains(key) || o[key].is_null()) return std::nullopt;
          if (!o[key].is_number() || !(o[key].get<double>() >= lo))
            throw InputError((path / design::files::kMetrics).string() + ": options." + key + " = " + o[key].dump() + " is not a number >= " + formatNumber(lo));
          return o[key].get<double>();
        };
        if (auto v = number("cells", 2)) setup.cells = std::size_t(*v);
        if (auto v = number("r_mm", 1e-3)) setup.r_mm = *v;
        if (auto v = number("lambda", 0)) setup.lambda = *v;
        if (auto v = number("seed", 0)) setup.seed = uint64_t(*v);
        if (auto v = number("max_iterations", 1)) setup.max_iterations = int(*v);
      }
      scene.pattern = std::move(setup);
    }
    const auto* cell = faceProperty(l, design::keys::kCell);
    const auto* face_band = faceProperty(l, design::keys::kBandFlag);
    if (outer && cell) {
      std::vector<Eigen::Vector3d> sites = std::move(folder.generators);
      setCellField(scene, s, "cells", "restricted CVT cells",
                   "the outer layer's restricted Voronoi cells on S_o (the consistently-fitting paper, Eq. 3), sites as points",
                   std::vector<uint32_t>(cell->begin(), cell->end()), std::vector<uint8_t>(cell->size(), 0), &sites);
    }
    if (cell && face_band && scene.pattern) {
      const std::vector<uint32_t> cells(cell->begin(), cell->end());
      const std::vector<uint8_t> flags(face_band->begin(), face_band->end());
      std::vector<Eigen::Vector3d> generators = std::move(folder.generators);
      setPatternField(scene, "pattern", cells, flags, &generators);
      const auto* ucell = faceProperty(scene.layers[s], design::keys::kUniformCell);
      const auto* uband = faceProperty(scene.layers[s], design::keys::kUniformBandFlag);
      if (ucell && uband) {
        setPatternField(scene, "uniform-pattern", std::vector<uint32_t>(ucell->begin(), ucell->end()),
                        std::vector<uint8_t>(uband->begin(), uband->end()), nullptr);
      }
    }
  }
  if (band) {
    const std::size_t b = addLayer(scene, std::move(*band));
    const Layer& l = scene.layers[b];
    if (!frame_layer) frame_layer = b;
    if (const auto* d = vertexProperty(l, design::keys::kBandDistance))
      scene.fields.push_back(scalarField("band", "band P, distance to the cell boundary", "mm", ColourMap::Viridis, b, toValues(*d), "the band surface P: the cast's material before thickening"));
    if (const auto* t = vertexProperty(l, design::keys::kThickness))
      scene.fields.push_back(scalarField("thickness", "thickness t", "mm", ColourMap::Viridis, b, toValues(*t),
                                         outer ? "the outer layer's thickness T (Eq. 4's loop) on the hollowed surface S_h"
                                               : "the structural loop's thickness (Eq. 8) on P"));
    if (const auto* vm = vertexProperty(l, design::keys::kVonMises))
      scene.fields.push_back(scalarField("band-stress", outer ? "von Mises stress on S_h" : "von Mises stress on P", "MPa",
                                         ColourMap::Inferno, b, toValues(*vm),
                                         outer ? "the final FEA's stress on the outer layer, sampled onto S_h's vertices"
                                               : "the final FEA's stress sampled onto the band vertices"));
    if (outer)
      if (const auto* rho = vertexProperty(l, design::keys::kDensity))
        scene.fields.push_back(scalarField("outer-rho", "rho on S_h", "", ColourMap::Viridis, b, toValues(*rho),
                                           "the CVT density on the hollowed outer layer: low rho, large cells and holes"));
  }
  if (uniform) {
    const std::size_t u = addLayer(scene, std::move(*uniform));
    if (const auto* d = vertexProperty(scene.layers[u], design::keys::kBandDistance))
      scene.fields.push_back(scalarField("uniform-band", "uniform band, distance to the cell boundary", "mm", ColourMap::Viridis, u, toValues(*d), "the uniformly-sparse baseline's band surface"));
  }
  if (solid) {
    solid->closed = true;  // Q is checked closed and manifold by castforge design (docs/cast-solid.md)
    const std::size_t q = addLayer(scene, std::move(*solid));
    Layer& l = scene.layers[q];
    if (!frame_layer) frame_layer = q;
    const auto* dx = vertexProperty(l, design::keys::kDisplacement[0]);
    const auto* dy = vertexProperty(l, design::keys::kDisplacement[1]);
    const auto* dz = vertexProperty(l, design::keys::kDisplacement[2]);
    if (dx && dy && dz) {
      l.displacement_mm.resize(l.mesh.vertexCount());
      for (std::size_t i = 0; i < l.displacement_mm.size(); ++i) l.displacement_mm[i] = Eigen::Vector3f(float((*dx)[i]), float((*dy)[i]), float((*dz)[i]));
    }
    // The thickness on Q: each solid vertex takes that of the nearest band vertex (within the largest
    // thickness plus the rim rounding, so both faces of the shell and the rims get one).
    for (const auto& layer : scene.layers)
      if (layer.name == "band")
        if (const auto* t = vertexProperty(layer, design::keys::kThickness)) {
          const double t_max = *std::max_element(t->begin(), t->end());
          scene.fields.push_back(scalarField("solid-thickness", "thickness t on the solid", "mm", ColourMap::Viridis, q,
                                             nearestValues(layer.mesh.positions, *t, l.mesh.positions, t_max + 2.0),
                                             "the solid Q coloured by the thickness of the band point beneath it"));
        }
    if (const auto* vm = vertexProperty(l, design::keys::kVonMises)) {
      Field f = scalarField("stress", "von Mises stress", "MPa", ColourMap::Inferno, q, toValues(*vm), "the final cast under 3-point bending (voxel FEA)");
      f.deformable = !l.displacement_mm.empty();
      // The loaded directions: the rig's arrows, drawn plain beside the stress.
      if (std::optional<Layer> rig = rigLayer(metrics, l.mesh)) {
        const std::size_t vertices = rig->mesh.vertexCount();
        const std::size_t directions = metrics["optimized"]["fea"]["directions"].size();
        f.description += directions > 1 ? "; the envelope of " + std::to_string(directions) + " load directions (arrows)"
                                        : std::string("; arrows: the load and the supports");
        FieldPart arrows;
        arrows.layer = addLayer(scene, std::move(*rig));
        arrows.values.assign(vertices, 0.0f);
        arrows.plain = true;
        f.parts.push_back(std::move(arrows));
      }
      scene.fields.push_back(std::move(f));
    } else {
      scene.fields.push_back(plainField("solid", "solid Q", q, l.mesh.vertexCount()));
    }
  }
  // The inner layer (castforge inner-layer, design --cast two-layer): both deployed states coloured
  // by each opening's expansion ratio (CF Fig. 7), and the flat sheet's linkage laid beside the limb.
  const auto innerField = [&](std::optional<mesh::TriangleMesh>& m, const char* layer_name, const char* name, const char* title,
                              const char* description) {
    if (!m) return;
    const std::vector<double> ratio =
        m->face_properties.count("expansion_ratio") ? m->face_properties.at("expansion_ratio") : std::vector<double>(m->faceCount(), 0.0);
    Layer layer;
    layer.name = layer_name;
    layer.mesh = std::move(*m);
    const std::size_t index = addLayer(scene, std::move(layer));
    if (!frame_layer) frame_layer = index;
    scene.fields.push_back(faceField(name, title, ColourMap::Inferno, index, toValues(ratio), description));
  };
  innerField(folder.inner_swollen, "inner on S", "inner-swollen", "inner layer on the swollen limb: expansion ratio",
             "each opening's (A - A_flat) / (A_max - A_flat) on S (CF Fig. 7; the rigid triangles 0): in (0, 1) is in tension");
  innerField(folder.inner_normal, "inner on S_n", "inner-normal", "inner layer on the normal limb: expansion ratio",
             "each opening's expansion ratio on S_n, the healed limb: above 0 it still pulls against the skin");
  if (folder.inner_flat) {
    // Beside whatever else is drawn, facing the front view: the sheet's plane (x, y) turned into the
    // plane of the limb axis (its y, end 0 to end 1, up) and the view's side direction, its centre
    // moved next to the limb.
    mesh::TriangleMesh& flat = *folder.inner_flat;
    if (frame_layer) {
      const SceneFrame limb = frameOf(scene.layers[*frame_layer].mesh);
      const Eigen::Vector3d side = limb.axis.cross(limb.front).normalized();
      Eigen::Vector3d lo = flat.positions.empty() ? Eigen::Vector3d::Zero() : flat.positions[0], hi = lo;
      for (const auto& p : flat.positions) lo = lo.cwiseMin(p), hi = hi.cwiseMax(p);
      const Eigen::Vector3d mid = 0.5 * (lo + hi);
      const double half = 0.5 * (hi - lo).head<2>().norm();
      const Eigen::Vector3d centre = limb.centre + (limb.radius_mm + half) * side;
      for (auto& p : flat.positions) p = centre + (p.x() - mid.x()) * side + (p.y() - mid.y()) * limb.axis;
    }
    Layer layer;
    layer.name = "inner flat";
    const std::size_t vertices = flat.vertexCount();
    layer.mesh = std::move(flat);
    const std::size_t index = addLayer(scene, std::move(layer));
    if (!frame_layer) frame_layer = index;
    scene.fields.push_back(plainField("inner-flat", "inner layer, the flat sheet (its linkage as cut)", index, vertices));
  }
  if (scene.fields.empty())
    throw InputError(path.string() + ": its meshes carry none of the fields the viewer shows (T, tau, C, rho, cell, distance, thickness_mm, von_mises_mpa, expansion_ratio)");
  scene.frame = frameOf(scene.layers[*frame_layer].mesh);
  // The frame's sphere holds every layer.
  for (const auto& layer : scene.layers)
    for (const auto& p : layer.mesh.positions) scene.frame.radius_mm = std::max(scene.frame.radius_mm, (p - scene.frame.centre).norm());
  setCompareField(scene);  // after the frame: the baseline goes to the side of the front view

  if (!metrics.is_null()) {
    addFigure(scene, metrics, "A(P)/A(M) optimized", {"optimized", "coverage"});
    addFigure(scene, metrics, "E_T optimized", {"optimized", "E_T"}, 6);
    addFigure(scene, metrics, "A(P)/A(M) uniform", {"uniform_pattern", "coverage"});
    addFigure(scene, metrics, "E_T uniform", {"uniform_pattern", "E_T"}, 6);
    addFigure(scene, metrics, "peak von Mises (MPa)", {"optimized", "peak_von_mises_mpa"});
    addFigure(scene, metrics, "weight (g)", {"optimized", "weight_g"});
    addFigure(scene, metrics, "stiffness (N/mm)", {"optimized", "stiffness_n_per_mm"});
    addFigure(scene, metrics, "uniform-thickness peak (MPa)", {"uniform_thickness", "peak_von_mises_mpa"});
    addFigure(scene, metrics, "sigma_bar (MPa)", {"structural", "sigma_bar_mpa"});
    addFigure(scene, metrics, "A(P)/A(M)", {"coverage"});
    addFigure(scene, metrics, "E_T", {"energies", "E_T"}, 6);
  }
  return scene;
}

Pick pickPoint(const Scene& scene, const Field& field, const Camera& camera, double x, double y, double deformation_scale) {
  const Ray ray = camera.rayThrough(x, y);
  Pick best;
  best.distance_mm = std::numeric_limits<double>::infinity();
  for (std::size_t pi = 0; pi < field.parts.size(); ++pi) {
    const FieldPart& part = field.parts[pi];
    const Layer& layer = scene.layers[part.layer];
    if (layer.points) continue;
    const Eigen::Vector3d& offset = part.offset_mm;
    const bool deformed = field.deformable && deformation_scale != 0 && !layer.displacement_mm.empty();
    auto at = [&](uint32_t v) {
      Eigen::Vector3d p = layer.mesh.positions[v] + offset;
      if (deformed) p += deformation_scale * layer.displacement_mm[v].cast<double>();
      return p;
    };
    for (uint32_t f = 0; f < layer.mesh.faceCount(); ++f) {
      const auto& tri = layer.mesh.triangles[f];
      double t, u, v;
      if (!intersect(ray, at(tri[0]), at(tri[1]), at(tri[2]), t, u, v) || t >= best.distance_mm) continue;
      best.hit = true;
      best.part = pi;
      best.face = f;
      best.distance_mm = t;
      best.barycentric = {1 - u - v, u, v};
    }
  }
  if (!best.hit) return best;
  const FieldPart& part = field.parts[best.part];
  const Layer& layer = scene.layers[part.layer];
  const auto& tri = layer.mesh.triangles[best.face];
  best.point = ray.origin + best.distance_mm * ray.direction;
  if (part.per_face) {
    best.value = part.values[best.face];
  } else {
    double value = 0;
    bool missing = false;
    for (int k = 0; k < 3; ++k) {
      const float vk = part.values[tri[k]];
      missing |= vk <= kMissingValue;
      value += best.barycentric[k] * vk;
    }
    best.value = missing ? kMissingValue : float(value);
  }
  for (const auto& [name, values] : layer.mesh.vertex_properties) {
    double value = 0;
    for (int k = 0; k < 3; ++k) value += best.barycentric[k] * values[tri[k]];
    best.properties.emplace_back(name, value);
  }
  for (const auto& [name, values] : layer.mesh.face_properties) best.properties.emplace_back(name, values[best.face]);
  return best;
}

}  // namespace castforge::viewer
