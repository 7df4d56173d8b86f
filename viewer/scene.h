#pragma once
// @brief What the viewer shows: the layers of a design or pattern output folder (or of one mesh file)
// and the fields that colour them, with the values a pick reads.
//
//   Scene scene = loadScene("out/demo/cast");          // a `castforge design` or `castforge pattern` folder
//   const Field& c = scene.field("C");                 // throws InputError listing the fields
//   Pick p = pickPoint(scene, c, camera, 500.5, 400.5, {});
//   if (p.hit) std::printf("C = %g\n", p.value);
//
// Folder layout read (docs/viewer.md): surface.ply (design) or pattern.ply with per-face `cell`
// (pattern): the scan with T, tau, C, rho and both tessellations; the band surface (design's
// pattern.ply, pattern's band.ply) with thickness_mm and von_mises_mpa; uniform_band.ply; solid.ply
// with von_mises_mpa and displacement_{x,y,z}_mm; generators.csv; metrics.json. Missing files only
// remove the fields that need them.

#include <Eigen/Core>
#include <filesystem>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "camera.h"
#include "colour_map.h"
#include "mesh/triangle_mesh.h"

namespace castforge::viewer {

/// Values at or below this are "no data" (drawn grey): the shader's kMissingValue.
inline constexpr float kMissingValue = -1.0e30f;

struct Layer {
  std::string name;                               ///< "scan", "band", "uniform band", "solid", "generators", "mesh"
  mesh::TriangleMesh mesh;                        ///< mm; no triangles for a point layer
  std::vector<Eigen::Vector3f> displacement_mm;   ///< #V (FEA) or empty
  bool points = false;
  /// A closed, outward-oriented surface (the solid): its back faces are never visible, so the
  /// renderer culls them.
  bool closed = false;
};

/// One drawn piece of a field: a layer coloured by per-vertex or per-face values.
struct FieldPart {
  std::size_t layer = 0;
  std::vector<float> values;       ///< #V, or #F when per_face; kMissingValue where there is no data
  bool per_face = false;
  std::vector<float> band_flag;    ///< #F or empty: faces drawn darker (a tessellation's band)
  bool plain = false;              ///< drawn in one neutral colour (generators, context)
  /// Drawn translated by this, mm (the baseline beside the optimized pattern; 0 otherwise).
  Eigen::Vector3d offset_mm = Eigen::Vector3d::Zero();
};

struct Field {
  std::string name;      ///< the --field name: T, tau, T-tau, C, rho, pattern, uniform-pattern, compare, band, thickness, stress
  std::string title;     ///< legend title
  std::string unit;      ///< "degC", "mm", "MPa" or "" (dimensionless)
  ColourMap map = ColourMap::Inferno;
  double min = 0, max = 1;          ///< of every value with data
  double range_min = 0, range_max = 1;  ///< the default colour range (stress: 0 to the 99.5th percentile)
  bool deformable = false;          ///< has the FEA displacement (deformation scale slider)
  std::string description;          ///< one line for the panel
  std::vector<FieldPart> parts;
  bool hasLegendBar() const { return map == ColourMap::Inferno || map == ColourMap::Viridis; }
};

/// The pattern stage's inputs kept for the viewer's interactive re-run.
struct PatternSetup {
  std::size_t scan_layer = 0;
  std::vector<double> C, rho;
  std::size_t cells = 1000;
  double r_mm = 1.5, lambda = 75;
  uint64_t seed = 0;
  int max_iterations = 60;
};

struct Scene {
  std::filesystem::path source;
  std::vector<Layer> layers;
  std::vector<Field> fields;
  SceneFrame frame;
  std::vector<std::pair<std::string, std::string>> figures;  ///< label, value (from metrics.json) for the panel
  std::optional<PatternSetup> pattern;                       ///< when the scan has C (and rho)

  /// Throws InputError naming the field and listing those there are.
  const Field& field(const std::string& name) const;
  std::size_t fieldIndex(const std::string& name) const;
  std::string fieldNames() const;
};

/// Reads a design / pattern output folder or one mesh file (.ply with per-vertex and per-face
/// properties, .stl, .obj, .off). Throws InputError for a missing path, a folder with none of the
/// known files, or a malformed file (the reader's message).
Scene loadScene(const std::filesystem::path& path);

/// Sets a field's parts (and recomputes its min / max / range) after its values changed.
void updateFieldRange(Field& field);
/// The "pattern" field's parts for a tessellation of the scan (cells, band, generators): used at load
/// time and by the interactive re-run. `generators` are points on the scan, mm.
void setPatternField(Scene& scene, const std::string& field_name, const std::vector<uint32_t>& face_cell,
                     const std::vector<uint8_t>& face_band, const std::vector<Eigen::Vector3d>* generators);

/// The compare field: the optimized pattern with the uniform one beside it, one width plus a gap to
/// the side of the front view (uses scene.frame; rebuilt after a re-run).
void setCompareField(Scene& scene);
/// The scene's frame with the centre and radius of what `field` draws (the compare field is wider).
SceneFrame frameFor(const Scene& scene, const Field& field);


struct Pick {
  bool hit = false;
  std::size_t part = 0;           ///< index into field.parts
  uint32_t face = 0;
  Eigen::Vector3d point = Eigen::Vector3d::Zero();        ///< mm, as drawn
  Eigen::Vector3d barycentric = Eigen::Vector3d::Zero();
  double distance_mm = 0;
  float value = kMissingValue;    ///< the field's value there (interpolated, or the face's)
  std::vector<std::pair<std::string, double>> properties;  ///< every vertex property of the layer, interpolated
};

/// The nearest drawn triangle under image point (x, y) (pixel coordinates, centres at half-integers).
Pick pickPoint(const Scene& scene, const Field& field, const Camera& camera, double x, double y, double deformation_scale);

}  // namespace castforge::viewer
