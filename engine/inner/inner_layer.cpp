#include "inner/inner_layer.h"

#include <algorithm>
#include <limits>

#include "core/error.h"
#include "core/text.h"
#include "core/timer.h"

namespace castforge::inner {

void validate(const InnerLayerOptions& o, std::string_view path) {
  const std::string p(path);
  validate(o.seam, p.empty() ? "seam" : p + ".seam");
  validate(o.linkage, path);
  validate(o.swollen, p.empty() ? "swollen" : p + ".swollen");
  validate(o.normal, p.empty() ? "normal" : p + ".normal");
  validate(o.planar, p.empty() ? "planar" : p + ".planar");
  validate(o.sheet, p.empty() ? "sheet" : p + ".sheet");
}

mesh::TriangleMesh deployedMesh(const Linkage& L, const std::vector<Eigen::Vector3d>& x, const std::vector<double>& expansion) {
  mesh::TriangleMesh m;
  m.positions = x;
  std::vector<double> opening, ratio;
  for (const auto& t : L.triangles) {
    m.triangles.push_back(t);
    opening.push_back(-1);
    ratio.push_back(0);
  }
  for (std::size_t h = 0; h < L.openings.size(); ++h) {
    Eigen::Vector3d c = Eigen::Vector3d::Zero();
    for (uint32_t j : L.openings[h]) c += x[j];
    const uint32_t centre = uint32_t(m.positions.size());
    m.positions.push_back(c / 6);
    for (int k = 0; k < 6; ++k) {
      m.triangles.push_back({centre, L.openings[h][k], L.openings[h][(k + 1) % 6]});
      opening.push_back(double(h));
      ratio.push_back(expansion.empty() ? 0 : expansion[h]);
    }
  }
  m.face_properties["opening"] = std::move(opening);
  m.face_properties["expansion_ratio"] = std::move(ratio);
  return m;
}

InnerLayer buildInnerLayer(const mesh::TriangleMesh& region, const mesh::LimbAxis& axis, const mesh::TriangleMesh& normal,
                           const InnerLayerOptions& options) {
  validate(options, "inner");
  const Timer total;
  Timer lap;
  InnerLayer r;
  reportProgress(options.progress, "inner cut", 0);
  r.cut = cutAlongSeam(region, axis, options.seam);
  r.timings.cut_s = lap.lap();
  reportProgress(options.progress, "inner flattening", 0);
  r.flattening = flattenDisk(r.cut.disk, r.cut.boundary, r.cut.seam_pairs);
  if (r.flattening.flipped_faces > 0)
    r.warnings.push_back("inner flattening: " + std::to_string(r.flattening.flipped_faces) + " triangles flipped in the plane");
  r.timings.flatten_s = lap.lap();
  reportProgress(options.progress, "inner lattice", 0);
  r.linkage = buildLinkage(r.cut, r.flattening, options.linkage);
  if (r.linkage.openings.empty()) throw Error("inner layer: the lattice has no opening (the region is smaller than two lattice edges)");
  r.timings.linkage_s = lap.lap();
  const EndLoops ends = endLoops(r.cut);

  SwollenDeploymentOptions swollen = options.swollen;
  swollen.solver.backend = options.backend;
  swollen.solver.progress = options.progress;
  r.on_swollen = deployOnSwollen(r.linkage, region, ends, swollen);
  r.timings.swollen_s = lap.lap();
  NormalDeploymentOptions normal_options = options.normal;
  normal_options.solver.backend = options.backend;
  normal_options.solver.progress = options.progress;
  r.on_normal = deployOnNormal(r.linkage, r.on_swollen, normal, ends, normal_options);
  r.timings.normal_s = lap.lap();

  reportProgress(options.progress, "inner planar layout", 0);
  r.area_swollen = openingAreas(r.linkage, r.on_swollen.joints);
  r.area_normal = openingAreas(r.linkage, r.on_normal.joints);
  r.area_max = maxOpeningAreas(r.linkage, r.on_swollen.rest_lengths);
  const std::size_t H = r.area_max.size();
  std::vector<double> bound(H);
  for (std::size_t h = 0; h < H; ++h) bound[h] = std::min(r.area_swollen[h], r.area_normal[h]);
  r.planar = planarLayout(r.linkage, r.on_swollen.rest_lengths, bound, r.area_max, options.planar);
  if (!r.planar.feasible)
    r.warnings.push_back("inner planar layout: the tension constraints hold only within " + formatNumber(r.planar.max_violation) +
                         " and the edges within " + formatNumber(r.planar.edge_error_max) + " at the least minimal angle (" +
                         formatNumber(r.planar.min_angle_deg_used) + " deg)");
  if (r.planar.overlaps > 0)
    r.warnings.push_back("inner planar layout: " + std::to_string(r.planar.overlaps) + " pairs of triangle edges overlap in the flat sheet");
  r.timings.planar_s = lap.lap();

  r.expansion_swollen.resize(H);
  r.expansion_normal.resize(H);
  r.expansion_swollen_range = {std::numeric_limits<double>::infinity(), -std::numeric_limits<double>::infinity()};
  r.expansion_normal_range = r.expansion_swollen_range;
  for (std::size_t h = 0; h < H; ++h) {
    const double flat = r.planar.opening_areas[h], span = r.area_max[h] - flat;
    r.expansion_swollen[h] = (r.area_swollen[h] - flat) / span;
    r.expansion_normal[h] = (r.area_normal[h] - flat) / span;
    r.expansion_swollen_range.min = std::min(r.expansion_swollen_range.min, r.expansion_swollen[h]);
    r.expansion_swollen_range.max = std::max(r.expansion_swollen_range.max, r.expansion_swollen[h]);
    r.expansion_normal_range.min = std::min(r.expansion_normal_range.min, r.expansion_normal[h]);
    r.expansion_normal_range.max = std::max(r.expansion_normal_range.max, r.expansion_normal[h]);
  }
  r.in_tension = r.expansion_swollen_range.min > 0 && r.expansion_swollen_range.max < 1 && r.expansion_normal_range.min > 0 &&
                 r.expansion_normal_range.max < 1;
  if (!r.in_tension)
    r.warnings.push_back("inner layer: not every opening is in tension on both shapes (expansion ratio on S " +
                         formatNumber(r.expansion_swollen_range.min) + ".." + formatNumber(r.expansion_swollen_range.max) + ", on S_n " +
                         formatNumber(r.expansion_normal_range.min) + ".." + formatNumber(r.expansion_normal_range.max) + ")");
  r.edge_length_error_max = std::max({r.on_swollen.edge_error_max, r.on_normal.edge_error_max, r.planar.edge_error_max});

  reportProgress(options.progress, "inner sheet", 0);
  r.sheet = buildSheet(r.linkage, r.planar.joints, options.sheet);
  if (r.sheet.parts != 1)
    r.warnings.push_back("inner sheet: " + std::to_string(r.sheet.parts) + " separate parts (the joint disks do not join every triangle)");
  r.timings.sheet_s = lap.lap();
  r.timings.total_s = total.seconds();
  return r;
}

}  // namespace castforge::inner
