#include "design/design.h"

#include <tbb/parallel_invoke.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <nlohmann/json.hpp>
#include <sstream>

#include "core/error.h"
#include "core/machine.h"
#include "core/text.h"
#include "core/timer.h"
#include "design/folder_format.h"
#include "fea/elasticity_solver.h"
#include "fea/fea_output.h"
#include "mesh/limb_axis.h"
#include "mesh/limb_region.h"
#include "mesh/mesh_io.h"
#include "mesh/mesh_repair.h"
#include "mesh/mesh_topology.h"
#include "mesh/trim.h"
#include "pattern/geodesic_voronoi.h"
#include "sample/body_part.h"
#include "thermal/capture.h"
#include "thermal/sensitivity.h"
#include "thermal/synthetic_capture.h"
#include "thermal/thermal_mapping.h"

namespace castforge::design {

namespace {

using nlohmann::json;

std::vector<double> toDouble(const std::vector<float>& v) { return {v.begin(), v.end()}; }
std::vector<double> toDouble(const std::vector<uint32_t>& v) { return {v.begin(), v.end()}; }
std::vector<double> toDouble(const std::vector<uint8_t>& v) { return {v.begin(), v.end()}; }

/// The cast region of the job's input, with the report of how it was cut and, for a scan, how it was
/// read and prepared.
mesh::TriangleMesh castRegion(const Input& input, PreparedRegion& result, const Progress& progress) {
  std::string& report = result.region_report;
  if (const auto* s = std::get_if<SampleInput>(&input)) {
    reportProgress(progress, "sample", 0);
    return sample::generateSample(s->part, {.target_triangles = s->triangles, .seed = s->seed});
  }
  const auto& scan_input = std::get<ScanInput>(input);
  reportProgress(progress, "read scan", 0);
  const std::string name = scan_input.mesh.string();
  mesh::LimbUnits units;
  mesh::TriangleMesh scan = mesh::readLimbMesh(scan_input.mesh, scan_input.units, "input.units", &units);
  result.scan_units = units.unit;
  if (units.guessed) result.warnings.push_back("units: " + units.warning);
  // Scans come with flipped faces, duplicates, loose fragments, scanner holes and uneven triangles:
  // prepared before cutting, so the region's orientation, components and resolution are the limb's.
  mesh::ScanPreparationOptions preparation = scan_input.preparation;
  preparation.progress = progress;
  result.scan_preparation = mesh::prepareScan(scan, preparation, name).lines();
  if (const auto* a = std::get_if<AutoRegion>(&scan_input.region)) {
    mesh::LimbRegion region = mesh::limbRegion(scan, a->margin_fraction);
    report = region.report;
    return std::move(region.mesh);
  }
  if (const auto* p = std::get_if<PlaneRegion>(&scan_input.region)) {
    mesh::TriangleMesh region = mesh::trimByPlanes(scan, p->planes, mesh::TrimCheck::kCastRegion);
    report = "region: " + std::to_string(p->planes.size()) + " planes; kept " + std::to_string(region.faceCount()) + " of " +
             std::to_string(scan.faceCount()) + " triangles";
    return region;
  }
  if (const auto* m = std::get_if<MaskRegion>(&scan_input.region)) {
    mesh::TriangleMesh region = mesh::trimByMask(scan, m->property, mesh::TrimCheck::kCastRegion);
    report = "region: mask '" + m->property + "'; kept " + std::to_string(region.faceCount()) + " of " +
             std::to_string(scan.faceCount()) + " triangles";
    return region;
  }
  mesh::requireCastRegion(scan, name + " (input.region = none)");
  return scan;
}

}  // namespace

ResourceEstimate estimateResources(const DesignJob& job, double area_mm2) {
  // Measured (docs/reliability.md): castforge design --sample forearm --triangles 24000, region
  // 52,600 mm^2, t_max 4 mm: peak RSS 0.78 GB at h = 0.5 mm, 1.80 GB at h = 0.3 mm, 14.8 s / 30.7 s.
  constexpr double kBaseBytes = 0.4e9, kBytesPerSolidVoxel = 122;
  constexpr double kSecondsPerSolidVoxel = 1.9e-6;
  const double h = job.structural.solid.voxel_size_mm, t = job.structural.t_max_mm;
  const double h_fea = job.structural.analysis.voxel_size_mm;
  ResourceEstimate e;
  e.solid_voxels = area_mm2 * (t + 6 * h) / (h * h * h);
  e.fea_elements = area_mm2 * t / (h_fea * h_fea * h_fea);
  e.peak_memory_bytes = kBaseBytes + std::max(kBytesPerSolidVoxel * e.solid_voxels, fea::kSolveBytesPerElement * e.fea_elements);
  e.solid_seconds = kSecondsPerSolidVoxel * e.solid_voxels;
  return e;
}


void checkResources(const DesignJob& job, double area_mm2, double available_bytes) {
  if (available_bytes <= 0) available_bytes = 0.9 * physicalMemoryBytes();
  if (available_bytes <= 0) return;  // unknown: nothing to compare with
  const ResourceEstimate e = estimateResources(job, area_mm2);
  if (e.peak_memory_bytes <= available_bytes) return;
  const auto gb = [](double bytes) { return formatNumber(std::round(bytes / 1e8) / 10) + " GB"; };
  throw InputError(job.source + ": this job needs about " + gb(e.peak_memory_bytes) + " (" +
                   formatNumber(std::round(e.solid_voxels / 1e5) / 10) + " M solid voxels at solid.voxel_size_mm = " +
                   formatNumber(job.structural.solid.voxel_size_mm) + ", " + formatNumber(std::round(e.fea_elements / 1e5) / 10) +
                   " M FEA elements at fea.voxel_size_mm = " + formatNumber(job.structural.analysis.voxel_size_mm) + ", on " +
                   formatNumber(std::round(area_mm2)) + " mm^2 of cast region), over the " + gb(available_bytes) +
                   " this machine can give it: use coarser voxels or a smaller region");
}

/// The structural options of the job with the material's constants in place.
solid::StructuralOptions structuralOptions(const DesignJob& job, const Progress& progress) {
  solid::StructuralOptions so = job.structural;
  so.yield_stress_mpa = job.material.yield_stress_mpa;
  so.solid.density_g_per_cm3 = job.material.density_g_per_cm3;
  so.analysis.material = job.material;
  so.progress = progress;
  so.solid.progress = nullptr;
  so.solid.keep_level_set = true;  // the split cuts the halves from Q's own level set
  // The final solid's checks (closed, manifold, and CGAL's self-intersection test, mostly serial,
  // ~3-4 s on the demo) run beside the uniform-thickness comparison instead of at the end of the loop.
  so.verify_final_solid = false;
  return so;
}

PreparedRegion prepareRegionGeometry(const Input& input, const Progress& progress) {
  PreparedRegion r;
  Timer lap;
  r.region = castRegion(input, r, progress);
  r.region_openings = mesh::inspectMesh(r.region, {.self_intersections = false}).boundary_loops.size() - 2;
  if (r.region_openings > 0)
    r.region_report += std::string(r.region_report.empty() ? "region: " : "; ") + std::to_string(r.region_openings) +
                       (r.region_openings == 1 ? " opening" : " openings") + " besides the two ends, kept open with a rim";
  r.input_s = lap.lap();
  return r;
}

PreparedRegion prepareRegion(const Input& input, uint64_t thermal_seed, const Progress& progress,
                             const std::function<void(const mesh::TriangleMesh&)>& check_region) {
  Timer lap;
  PreparedRegion r = prepareRegionGeometry(input, progress);
  if (check_region) check_region(r.region);
  const BodyPart part = bodyPart(input);
  const std::string part_name(sample::bodyPartName(part));
  thermal::Capture capture;
  const auto* scan_input = std::get_if<ScanInput>(&input);
  if (scan_input && scan_input->capture) capture = thermal::loadCapture(*scan_input->capture, r.region);
  if (scan_input && scan_input->synthetic_thermal)
    r.warnings.push_back("thermal: the temperatures are synthetic (input.thermal = synthetic): the pattern follows "
                         "invented skin temperatures, not this patient's");
  r.input_s = lap.lap();
  if (!scan_input || !scan_input->capture) {
    reportProgress(progress, "synthetic capture", 0);
    const thermal::ThermalFields truth = thermal::syntheticThermalFields(r.region, {.part = part, .seed = thermal_seed});
    capture = thermal::renderSyntheticCapture(r.region, truth, {.seed = thermal_seed, .body_part = part_name, .progress = progress});
  }
  reportProgress(progress, "thermal mapping", 0);
  thermal::MappingOptions mapping;
  mapping.progress = progress;
  const thermal::MappingResult mapped = thermal::mapCapture(r.region, capture, mapping);
  for (const auto& w : mapped.warnings) r.warnings.push_back("thermal mapping: " + w);
  r.thermal.alpha = thermal::alphaForBodyPart(part);
  r.thermal.backend = mapped.backend;
  r.thermal.device = mapped.device;
  r.thermal.coverage_T = mapped.T.coverage;
  r.thermal.coverage_tau = mapped.tau.coverage;
  const thermal::SensitivityResult sensitivity =
      thermal::computeSensitivity(r.region, mapped.T.celsius, mapped.tau.celsius, r.thermal.alpha);
  for (const auto& w : sensitivity.warnings) r.warnings.push_back("sensitivity: " + w);
  r.region.vertex_properties[keys::kTemperature] = mapped.T.celsius;
  r.region.vertex_properties[keys::kThreshold] = mapped.tau.celsius;
  r.region.vertex_properties[keys::kSensitivity] = sensitivity.C;
  r.region.vertex_properties[keys::kDensity] = sensitivity.rho;
  r.thermal_s = lap.lap();
  return r;
}

namespace {

// The skin under both casts: the band's covered share of each region face (P where the boundary
// distance is at most r, fixings and seam rims included), then theta and its figures.
DesignResult::Comfort skinUnderCasts(const DesignResult& r, const DesignJob& job, const Progress& progress) {
  thermal::SkinUnderCastOptions options = job.comfort;
  options.body_part = bodyPart(job);
  options.progress = progress;
  const std::vector<double>& T = r.region.vertex_properties.at(keys::kTemperature);
  const std::vector<double>& tau = r.region.vertex_properties.at(keys::kThreshold);
  const std::vector<double>& C = r.region.vertex_properties.at(keys::kSensitivity);
  DesignResult::Comfort c;
  c.optimized = thermal::predictSkinUnderCast(r.region, T, tau, thermal::faceCoverage(r.region, r.band.distance, job.pattern.band_width_mm), options);
  c.optimized_figures = thermal::comfortFigures(r.region, c.optimized.theta, tau, C);
  if (r.uniform_band && r.baseline) {
    c.uniform = thermal::predictSkinUnderCast(r.region, T, tau,
                                              thermal::faceCoverage(r.region, r.uniform_band->distance, r.baseline->band_width_mm), options);
    c.uniform_figures = thermal::comfortFigures(r.region, c.uniform->theta, tau, C);
    c.histogram_png = thermal::comfortHistogramPng(r.region, tau, C, c.optimized.theta, c.uniform->theta);
  }
  return c;
}

void addComfortFields(mesh::TriangleMesh& surface, const DesignResult::Comfort& c) {
  surface.vertex_properties[keys::kTheta] = c.optimized.theta;
  surface.vertex_properties[keys::kSensation] = c.optimized.sensation;
  surface.vertex_properties[keys::kCoveredFraction] = c.optimized.covered_fraction;
  if (c.uniform) {
    surface.vertex_properties[keys::kUniformTheta] = c.uniform->theta;
    surface.vertex_properties[keys::kUniformSensation] = c.uniform->sensation;
    surface.vertex_properties[keys::kUniformCoveredFraction] = c.uniform->covered_fraction;
  }
}

}  // namespace

DesignResult runDesign(const DesignJob& job, const Progress& progress, const ResourceGate& gate) {
  const Timer total;
  validate(job);
  DesignResult r;
  r.job = job;
  Timer lap;

  // 1. Scan and cast region, thermal fields, C and rho.
  PreparedRegion prepared = prepareRegion(job.input, job.thermal_seed, progress, [&](const mesh::TriangleMesh& region) {
    try {
      // What depends on the region's size, before the thermal and pattern work starts (job file names).
      pattern::validateFit(job.pattern, region, "pattern", {.cells = "cells", .band_width = "r_mm"});
    } catch (const InputError& e) {
      throw InputError(job.source + ": " + e.what());
    }
    const double area_mm2 = mesh::totalArea(region);
    if (gate)
      gate(estimateResources(job, area_mm2), area_mm2);
    else
      checkResources(job, area_mm2);
  });
  r.region = std::move(prepared.region);
  r.region_report = std::move(prepared.region_report);
  r.region_openings = prepared.region_openings;
  r.scan_units = std::move(prepared.scan_units);
  r.scan_preparation = std::move(prepared.scan_preparation);
  r.thermal = std::move(prepared.thermal);
  r.warnings = std::move(prepared.warnings);
  r.timings.input_s = prepared.input_s;
  r.timings.thermal_s = prepared.thermal_s;
  lap = Timer();

  // 2. Pattern and the uniformly-sparse baseline.
  pattern::PatternOptions po = job.pattern;
  po.progress = progress;
  // Paper 1's CVT is unweighted (rho = 1); rho of Eq. 2 is the second paper's density.
  const std::vector<double> uniform_rho(r.region.vertexCount(), 1.0);
  // One preparation (band neighbourhoods, geodesic solver, colouring) for the optimized pattern and
  // every trial of the baseline's search.
  const std::vector<double>& sensitivity = r.region.vertex_properties.at(keys::kSensitivity);  // C
  pattern::PatternOptimizer optimizer(r.region, sensitivity, uniform_rho, po.band_width_mm, po.backend);
  r.optimized = optimizer.run(po);
  pattern::GeodesicVoronoiOptions geodesic;
  pattern::GeodesicVoronoiSolver solver(r.region, geodesic);
  // One limb axis for the fixings, the load case and the split: the cast region's (mesh::limbAxis).
  const mesh::LimbAxis limb = mesh::limbAxis(r.region);
  // The band keeps the wall solid where the split puts its pins and strap slots (solid::fixingSites):
  // the same discs in the optimized and in the uniform band, so the comparison stays fair.
  r.fixing_sites = solid::fixingSites(r.region, limb, job.split);
  std::vector<pattern::SolidDisc> fixings;
  for (const auto& site : r.fixing_sites) fixings.push_back({site.centre, site.radius_mm, site.direction, site.half_length_mm});
  // And a continuous rim along each seam, so the split cuts no piece of the web loose.
  std::vector<pattern::SolidStrip> rims;
  if (job.split.seam_rim_mm > 0)
    for (auto& line : solid::seamLines(r.region, limb, job.split))
      if (line.size() >= 2) rims.push_back({std::move(line), job.split.seam_rim_mm / 2});
  r.band = pattern::makeCellBand(solver, r.region, r.optimized.tessellation, po.band_width_mm, fixings, rims);
  r.timings.pattern_s = lap.lap();

  reportProgress(progress, "uniform pattern", 0);
  try {
    r.baseline = pattern::uniformBaselineAnyWidth(optimizer, sensitivity, uniform_rho, po, r.optimized.energies.covered_area);
    if (r.baseline->band_width_mm != po.band_width_mm)
      r.warnings.push_back("uniform pattern: no cell count reaches A(P) at r = " + formatNumber(po.band_width_mm) +
                           " mm on this region; the baseline uses r = " + formatNumber(r.baseline->band_width_mm) +
                           " mm to expose the same skin area");
  } catch (const InputError& e) {
    r.warnings.push_back(std::string("no uniform pattern baseline: ") + e.what());
  }
  r.timings.uniform_pattern_s = lap.lap();

  // 3. Structural enhancement (Eq. 8) and the uniform-thickness cast of the same weight; 4. the halves.
  solid::StructuralOptions so = structuralOptions(job, progress);
  so.analysis.three_point.limb_direction = limb.direction;
  // The printed cast is two halves joined at the pins: the loop and the reports analyse that
  // (solid/assembly.h), the one-piece solid only for comparison (StructuralResult::one_piece).
  if (job.analyse_assembly) so.analysis.assembly = solid::assemblySeam(limb, job.split, r.fixing_sites);
  // Where a pin crosses a tilted wall, the wall is thickened into a boss that holds it straight.
  r.fixing_thickness_mm = solid::fixingThickness(r.band.surface, r.fixing_sites, so.t_min_mm);
  so.fixing_thickness_mm = r.fixing_thickness_mm;
  double thickest = so.t_max_mm;
  for (const double t : so.fixing_thickness_mm) thickest = std::max(thickest, t);
  // One builder for both: the rim walls of P, about half of every solid build, are computed once.
  solid::CastSolidBuilder builder(r.band.surface, thickest);
  r.structural = solid::enhanceStructure(builder, so);
  if (!r.structural.risky_set_empty) r.warnings.push_back("structural enhancement: " + r.structural.stop_reason);
  r.timings.structural_s = lap.lap();
  reportProgress(progress, "uniform thickness", 0);
  double mean_thickness = 0;
  for (const double t : r.structural.thickness_mm) mean_thickness += t / double(r.structural.thickness_mm.size());
  tbb::parallel_invoke(
      [&] {
        const Timer clock;
        solid::verifyCastSolid(r.structural.solid, so.solid.check_self_intersections);
        r.timings.solid_check_s = clock.seconds();
      },
      [&] { r.uniform = solid::uniformThicknessAtWeight(builder, r.structural.solid.weight_g, so, mean_thickness); });
  if (r.structural.solid.self_intersecting)
    r.warnings.push_back("cast solid: the final solid has self-intersecting faces (a slicer may repair them; see docs/cast-solid.md)");
  r.timings.uniform_thickness_s = lap.lap();

  reportProgress(progress, "split", 0);
  solid::SplitOptions split = job.split;
  split.progress = progress;
  r.halves = solid::splitCast(r.structural.solid, limb, split);
  for (const auto& w : r.halves.warnings) r.warnings.push_back("split: " + w);
  r.timings.split_s = lap.lap();

  // 5. The output fields. pattern.ply: P with the thickness and the stress; surface.ply: the cast
  // region with the thermal fields and both tessellations; solid.ply: Q with the final FEA's stress
  // and displacement on its vertices. The viewer (docs/viewer.md) shows these; none is needed to print.
  r.pattern_surface = r.band.surface;
  r.pattern_surface.vertex_properties[keys::kThickness] = r.structural.thickness_mm;
  r.pattern_surface.vertex_properties[keys::kVonMises] = r.structural.surface_von_mises_mpa;
  r.solid_fields = r.structural.solid.solid;
  tbb::parallel_invoke(
      [&] {
        if (r.baseline)
          r.uniform_band = pattern::makeCellBand(solver, r.region, r.baseline->pattern.tessellation, r.baseline->band_width_mm, fixings, rims);
        r.surface = tessellatedSurface(r.region, r.band, r.optimized.tessellation, r.uniform_band ? &*r.uniform_band : nullptr,
                                       r.baseline ? &r.baseline->pattern.tessellation : nullptr);
      },
      [&] {
        const auto& a = r.structural.analysis;
        const fea::SurfaceSample sampled = fea::sampleToSurface(a.level, a.von_mises_mpa, a.displacement_mm, r.solid_fields);
        r.solid_fields.vertex_properties[keys::kVonMises] = sampled.von_mises_mpa;
        for (int c = 0; c < 3; ++c) {
          std::vector<double> d(sampled.displacement_mm.size());
          for (std::size_t v = 0; v < d.size(); ++v) d[v] = sampled.displacement_mm[v][c];
          r.solid_fields.vertex_properties[keys::kDisplacement[c]] = std::move(d);
        }
      });
  r.generators_csv = generatorsCsv(r.region, r.optimized.tessellation, r.band.cells);
  {
    const Timer clock;
    r.comfort = skinUnderCasts(r, job, progress);
    addComfortFields(r.surface, r.comfort);
    r.timings.comfort_s = clock.seconds();
  }
  r.timings.fields_s = lap.lap();
  r.timings.total_s = total.seconds();
  return r;
}

mesh::TriangleMesh tessellatedSurface(const mesh::TriangleMesh& surface, const pattern::CellBand& band, const pattern::Tessellation& t,
                                      const pattern::CellBand* uniform_band, const pattern::Tessellation* uniform) {
  mesh::TriangleMesh m = surface;
  m.vertex_properties[keys::kBoundaryDistance] = toDouble(band.distance);
  m.face_properties[keys::kCell] = toDouble(band.cells.face_cell);
  m.face_properties[keys::kBandFlag] = toDouble(t.face_band);
  if (uniform_band && uniform) {
    m.vertex_properties[keys::kUniformBoundaryDistance] = toDouble(uniform_band->distance);
    m.face_properties[keys::kUniformCell] = toDouble(uniform_band->cells.face_cell);
    m.face_properties[keys::kUniformBandFlag] = toDouble(uniform->face_band);
  }
  return m;
}

std::string generatorsCsv(const mesh::TriangleMesh& m, const pattern::Tessellation& t, const pattern::CompactCells& cells) {
  const std::size_t k = cells.old_id.size();
  std::vector<std::size_t> triangles(k, 0);
  std::vector<double> area(k, 0.0), covered(k, 0.0);
  for (std::size_t f = 0; f < m.faceCount(); ++f) {
    const uint32_t c = cells.face_cell[f];
    const double a = mesh::faceArea(m, f);
    ++triangles[c];
    area[c] += a;
    if (t.face_band[f]) covered[c] += a;
  }
  std::ostringstream s;
  s.precision(10);
  s << "cell,x_mm,y_mm,z_mm,face,triangles,area_mm2,covered_area_mm2\n";
  for (std::size_t c = 0; c < k; ++c) {
    const auto& g = t.generators[cells.old_id[c]];
    s << c << "," << g.point.x() << "," << g.point.y() << "," << g.point.z() << "," << g.face << "," << triangles[c] << "," << area[c]
      << "," << covered[c] << "\n";
  }
  return s.str();
}

}  // namespace castforge::design
