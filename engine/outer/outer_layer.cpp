#include "outer/outer_layer.h"

#include <algorithm>
#include <cmath>
#include <sstream>

#include "core/checks.h"
#include "core/error.h"
#include "core/text.h"
#include "core/timer.h"
#include "mesh/mesh_topology.h"

namespace castforge::outer {

OuterLayerOptions outerLayerOptions(const fea::Material& material) {
  OuterLayerOptions o;
  auto& t = o.thickness;
  t.t_min_mm = 2.0;  // CF 4.3: "The base model has a uniform thickness of 2mm"
  t.t_max_mm = 7.0;  // "... the thickness reaches a heuristically defined upper bound of 7mm"
  t.delta_t_mm = 1.0;
  t.update = solid::ThicknessUpdate::Gaussian;
  t.gaussian_sigma_mm = 5.0;
  t.risk_radius_mm = 0;       // the Gaussian spreads the rise; R is the over-stressed voxels' points alone
  t.yield_stress_mpa = material.yield_stress_mpa;
  t.safety_factor = 1;        // chi is the yield itself (CF: 2.5e7 N/m^2 for PLA)
  t.max_iterations = 8;       // 2 -> 7 mm in 1 mm steps is 6 rises
  t.solid.voxel_size_mm = 0.5;  // a 2 mm wall spans 4 voxels of the level set
  t.solid.density_g_per_cm3 = material.density_g_per_cm3;
  t.solid.keep_level_set = true;  // the split cuts the pieces from it
  // The mesh checks (closed, manifold, self-intersections: ~3-4 s on the forearm's 1M triangles) are
  // left to the split, which makes them on the two pieces that are printed.
  t.verify_final_solid = false;
  t.solid.check_self_intersections = false;
  t.analysis.material = material;
  // Three FEA voxels through the thinnest wall. The 2 mm forearm layer's peak under the preset,
  // measured: 13.3 MPa at 1 mm voxels, 16.2 at 2/3 mm, 17.6 at 0.5 mm, 18.5 at 0.4 mm (docs/outer-layer.md):
  // two voxels across a wall read its bending stress a quarter low.
  t.analysis.voxel_size_mm = t.t_min_mm / 3;
  o.split.fixing = solid::SplitFixing::CableTies;
  o.split.voxel_size_mm = 0.5;
  return o;
}

void validate(const OuterLayerOptions& o, std::string_view path) {
  validate(o.surface, check::fieldPath(path, "surface"));
  validate(o.cvt, check::fieldPath(path, "cvt"));
  validate(o.hollowing, check::fieldPath(path, "hollowing"));
  validate(o.thickness, check::fieldPath(path, "thickness"));
  validate(o.split, check::fieldPath(path, "split"));
  if (o.split.fixing != solid::SplitFixing::CableTies)
    throw InputError(check::fieldPath(path, "split.fixing") + " must be cable ties for the outer layer (the paper's fixing)");
}

OuterLayer buildOuterLayer(const mesh::TriangleMesh& region, const mesh::LimbAxis& axis, const OuterLayerOptions& options) {
  validate(options, "outer");
  const auto rho_it = region.vertex_properties.find("rho");
  if (rho_it == region.vertex_properties.end() || rho_it->second.size() != region.vertexCount())
    throw InputError("outer layer: the cast region has no per-vertex rho (thermal::computeSensitivity)");
  // What the region can hold, checked before any allocation that grows with the sites: a restricted
  // Voronoi cell needs a few triangles (as the pattern stage's cells do), and a hole inset by r needs a
  // cell wider than 2 r (the average cell, a hexagon of area A / n, has the inradius sqrt(A / (2 sqrt 3 n))).
  const std::size_t max_sites = region.faceCount() / 4;
  if (std::size_t(options.cvt.sites) > max_sites)
    throw InputError("outer.cvt.sites = " + std::to_string(options.cvt.sites) + ": the cast region's " + std::to_string(region.faceCount()) +
                     " triangles hold at most " + std::to_string(max_sites) + " cells (4 triangles or more each)");
  const double area_mm2 = mesh::totalArea(region);
  const double mean_inradius_mm = std::sqrt(area_mm2 / (2 * std::sqrt(3.0) * options.cvt.sites));
  if (options.hollowing.border_mm >= mean_inradius_mm)
    throw InputError("outer.hollowing.border_mm = " + formatNumber(options.hollowing.border_mm) + " leaves no hole: " +
                     std::to_string(options.cvt.sites) + " cells on " + formatNumber(std::round(area_mm2)) +
                     " mm^2 have an average inradius of " + formatNumber(std::round(mean_inradius_mm * 10) / 10) +
                     " mm, and r must be below it (a smaller r or fewer sites)");
  OuterLayer layer;
  Timer clock;
  reportProgress(options.progress, "outer surface", 0);
  layer.offset = offsetSurface(region, options.surface);
  const mesh::TriangleMesh& s_o = layer.offset.surface;
  // rho -> 0 where C -> 4 (the most sensitive skin): the CVT's integrals need rho > 0, and a cell
  // there is as large as the rest of the surface lets it be anyway.
  std::vector<double> rho = s_o.vertex_properties.at("rho");
  for (double& r : rho) r = std::max(r, 1e-6);

  RestrictedVoronoi rvd(s_o, rho, {.backend = options.cvt.backend});
  CvtOptions cvt = options.cvt;
  if (!cvt.progress) cvt.progress = options.progress;
  layer.cvt = restrictedCvt(rvd, sampleSites(s_o, rho, cvt.sites, cvt.seed), cvt);
  layer.diagram = rvd.diagram(layer.cvt.sites);

  // The holes keep clear of the seams, where the cable-tie holes and their borders go.
  HollowingOptions hollowing = options.hollowing;
  const auto seams = solid::seamLines(s_o, axis, options.split);
  hollowing.keep_out_lines = {seams[0], seams[1]};
  hollowing.keep_out_mm = options.split.tieReachMm() + 1.0;
  reportProgress(options.progress, "outer holes", 0);
  layer.hollowed = hollowCells(s_o, rho, layer.diagram, layer.cvt.sites, hollowing);
  layer.surface_s = clock.lap();

  // Eq. 4: the thickness loop on Q(S_h, T).
  solid::StructuralOptions thickness = options.thickness;
  if (!thickness.progress) thickness.progress = options.progress;
  solid::CastSolidBuilder builder(layer.hollowed.surface, thickness.t_max_mm);
  layer.thickness = solid::enhanceStructure(builder, thickness);
  layer.thickness_s = clock.lap();
  mesh::TriangleMesh& s_h = layer.hollowed.surface;
  s_h.vertex_properties["thickness_mm"] = layer.thickness.thickness_mm;
  s_h.vertex_properties["von_mises_mpa"] = layer.thickness.surface_von_mises_mpa;
  if (!layer.thickness.risky_set_empty) layer.warnings.push_back("outer thickness: " + layer.thickness.stop_reason);

  if (options.compare_uniform) {
    reportProgress(options.progress, "outer uniform comparison", 0);
    const double peak_at_t_min = layer.thickness.history.front().peak_von_mises_mpa;
    layer.uniform = solid::uniformThicknessAtPeak(builder, layer.thickness.analysis.peak_von_mises_mpa, thickness, peak_at_t_min);
    layer.uniform_s = clock.lap();
  }

  reportProgress(options.progress, "outer pieces", 0);
  solid::SplitOptions split = options.split;
  if (!split.progress) split.progress = options.progress;
  layer.pieces = solid::splitCast(layer.thickness.solid, axis, split);
  for (const std::string& w : layer.pieces.warnings) layer.warnings.push_back("outer pieces: " + w);
  layer.split_s = clock.lap();
  return layer;
}

std::string outerCellsCsv(const OuterLayer& layer) {
  std::ostringstream s;
  s << "cell,x_mm,y_mm,z_mm,area_mm2,mass,mean_rho,neighbours,voronoi_vertices,hollowed,hole_width_mm,hole_area_mm2,"
       "border_distance_mm,control_points,solid_reason\n";
  const auto& cells = layer.cvt.cells;
  for (std::size_t i = 0; i < layer.cvt.sites.size(); ++i) {
    const auto& x = layer.cvt.sites[i];
    const CellHole& h = layer.hollowed.cells[i];
    s << i << ',' << formatNumber(x.x()) << ',' << formatNumber(x.y()) << ',' << formatNumber(x.z()) << ','
      << formatNumber(cells.area_mm2[i]) << ',' << formatNumber(cells.mass[i]) << ','
      << formatNumber(cells.area_mm2[i] > 0 ? cells.mass[i] / cells.area_mm2[i] : 0) << ','
      << layer.diagram.neighbours[i].size() << ',' << h.voronoi_vertices << ',' << (h.hollowed ? 1 : 0) << ','
      << formatNumber(h.width_mm) << ',' << formatNumber(h.hole_area_mm2) << ',' << formatNumber(h.border_distance_mm) << ','
      << h.control_points.size() << ",\"" << h.solid_reason << "\"\n";
  }
  return s.str();
}

}  // namespace castforge::outer
