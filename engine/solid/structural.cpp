#include "solid/structural.h"

#include <tbb/parallel_for.h>

#include <Eigen/Eigenvalues>
#include <Eigen/SparseCholesky>
#include <Eigen/SparseCore>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <string>
#include <unordered_map>

#include "core/timer.h"
#include "core/checks.h"
#include "core/error.h"
#include "mesh/limb_axis.h"
#include "core/text.h"
#include "fea/fea_output.h"
#include "fea/voxelize.h"
#include "mesh/mesh_repair.h"

namespace castforge::solid {

namespace {


/// Nearest band vertex to a point, by a uniform bucket grid over the vertices (cell = `cell_mm`):
/// the queries (voxel centres of Q) lie within the cast's thickness of P, so a few rings of cells
/// around the query always hold the answer; a kd-tree library would add a dependency for this one use.
class NearestVertex {
 public:
  NearestVertex(const std::vector<Eigen::Vector3d>& points, double cell_mm) : points_(points), cell_(cell_mm) {
    for (std::size_t i = 0; i < points.size(); ++i) buckets_[key(cellOf(points[i]))].push_back(uint32_t(i));
  }
  /// The nearest point within `max_rings` rings of cells (kNone beyond: none is that close).
  uint32_t find(const Eigen::Vector3d& q, int max_rings) const {
    const Eigen::Vector3i c = cellOf(q);
    uint32_t best = fea::kNone;
    double best_d2 = std::numeric_limits<double>::infinity();
    for (int ring = 0; ring <= max_rings; ++ring) {
      for (int dz = -ring; dz <= ring; ++dz)
        for (int dy = -ring; dy <= ring; ++dy)
          for (int dx = -ring; dx <= ring; ++dx) {
            if (std::max({std::abs(dx), std::abs(dy), std::abs(dz)}) != ring) continue;
            const auto it = buckets_.find(key(c + Eigen::Vector3i(dx, dy, dz)));
            if (it == buckets_.end()) continue;
            for (const uint32_t i : it->second) {
              const double d2 = (points_[i] - q).squaredNorm();
              if (d2 < best_d2 || (d2 == best_d2 && i < best)) best_d2 = d2, best = i;
            }
          }
      // Everything within ring * cell of q has been seen: stop once the best is that close.
      if (best != fea::kNone && std::sqrt(best_d2) <= ring * cell_) break;
    }
    return best;
  }

 private:
  Eigen::Vector3i cellOf(const Eigen::Vector3d& p) const {
    return Eigen::Vector3i(int(std::floor(p.x() / cell_)), int(std::floor(p.y() / cell_)), int(std::floor(p.z() / cell_)));
  }
  static uint64_t key(const Eigen::Vector3i& c) {
    return (uint64_t(uint32_t(c.x()) & 0x1FFFFF) << 42) | (uint64_t(uint32_t(c.y()) & 0x1FFFFF) << 21) |
           uint64_t(uint32_t(c.z()) & 0x1FFFFF);
  }
  const std::vector<Eigen::Vector3d>& points_;
  double cell_;
  std::unordered_map<uint64_t, std::vector<uint32_t>> buckets_;
};

Eigen::Vector3d voxelCentre(const fea::HexLevel& level, std::size_t e) {
  const fea::IntCoord& c = level.element_coords[e];
  return level.origin_mm + level.element_size_mm * (Eigen::Vector3d(c[0], c[1], c[2]) + Eigen::Vector3d::Constant(0.5));
}

}  // namespace

void validate(const CastAnalysisOptions& o, std::string_view path) {
  fea::validate(o.material, check::fieldPath(path, "material"));
  fea::validate(o.three_point, path);
  if (o.load_case)
    for (const auto& region : o.load_case->regions)
      if (region.shape == fea::RegionShape::kVertices)
        throw InputError(o.load_case->source + ": " + region.label +
                         ": vertex regions need the surface the file numbers; a cast's load case takes boxes and spheres "
                         "in the scan's coordinates (mm)");
  check::voxelSize(o.voxel_size_mm, path, "voxel_size_mm");
  check::atLeast(o.max_dimension, 0, path, "max_dimension");
  check::nonNegative(o.contact_zone_mm, path, "contact_zone_mm");
  check::atLeast(o.load_directions, 1, path, "load_directions");
  if (o.load_directions > 12) check::fail(path, "load_directions", o.load_directions, "must be at most 12 (15 degrees apart)");
  if (o.load_case && o.load_directions > 1)
    check::fail(path, "load_directions", o.load_directions, "must be 1 with a load case (its loads are where it puts them)");
}

void validate(const StructuralOptions& o, std::string_view path) {
  check::positive(o.t_min_mm, path, "t_min_mm");
  check::positive(o.t_max_mm, path, "t_max_mm");
  check::ordered(o.t_min_mm, o.t_max_mm, path, "t_min_mm", "t_max_mm");
  check::positive(o.delta_t_mm, path, "delta_t_mm");
  check::positive(o.yield_stress_mpa, path, "yield_stress_mpa");
  check::positive(o.safety_factor, path, "safety_factor");
  if (o.sigma_bar_mpa) check::positive(*o.sigma_bar_mpa, path, "sigma_bar_mpa");
  check::atLeast(o.max_iterations, 1, path, "max_iterations");
  check::nonNegative(o.risk_radius_mm, path, "risk_radius_mm");
  check::positive(o.gaussian_sigma_mm, path, "gaussian_sigma_mm");
  validate(o.solid, check::fieldPath(path, "solid"));
  validate(o.analysis, check::fieldPath(path, "analysis"));
}

CastAnalysis analyzeCast(const mesh::TriangleMesh& solid, const CastAnalysisOptions& options) {
  const Timer t;
  fea::VoxelGrid grid = fea::voxelizeSolid(solid, options.voxel_size_mm, options.max_dimension);
  const double voxelize_ms = t.milliseconds();
  CastAnalysis a = analyzeCast(std::move(grid), options);
  a.voxelize_ms += voxelize_ms;
  return a;
}

CastAnalysis analyzeCast(fea::VoxelGrid grid, const CastAnalysisOptions& options) {
  validate(options, "CastAnalysisOptions");
  fea::checkSolveMemory(grid.voxels.size(), grid.voxel_size_mm, "cast solid");  // before the hierarchy is built
  CastAnalysis a;
  Timer t;
  std::vector<uint32_t> element_half;  // the assembly: each voxel's half (the solver's bodies)
  if (options.assembly) {
    SeparatedHalves halves = separateHalves(grid, *options.assembly);
    grid = std::move(halves.grid);
    element_half = std::move(halves.half);
    a.assembly = true;
    a.gap_voxels = halves.gap_voxels;
    a.joint_voxels = halves.joint_voxels;
    a.pins_joined = halves.pins_joined;
    a.pins_missed = halves.pins_missed;
    if (halves.voxels_a == 0 || halves.voxels_b == 0)
      throw InputError("cast solid as two halves: half " + std::string(halves.voxels_a == 0 ? "A" : "B") +
                       " has no voxels (the cutting plane misses the solid)");
  }
  a.level = fea::buildHexLevel(grid);
  // One load case per direction of the rig (the preset turned about the limb axis), or the given one.
  std::vector<fea::LoadCaseSpec> specs;
  if (options.load_case) {
    specs.push_back(*options.load_case);
    if (specs[0].three_point && !specs[0].three_point->limb_direction)
      specs[0].three_point->limb_direction = options.three_point.limb_direction;
  } else {
    for (int k = 0; k < options.load_directions; ++k) {
      fea::LoadCaseSpec spec;
      spec.source = "3-point bending preset";
      spec.three_point = options.three_point;
      spec.three_point->direction_deg += 180.0 * k / options.load_directions;
      specs.push_back(std::move(spec));
    }
  }
  const std::string loaded_by = (options.load_case ? specs[0].source : std::string("3-point bending")) +
                                (a.assembly ? " (two halves joined at " + std::to_string(a.pins_joined) + " pins)" : "");
  std::vector<fea::LoadCase> loads;
  std::vector<fea::LoadCaseReport> reports(specs.size());
  auto buildLoads = [&] {
    loads.clear();
    for (std::size_t k = 0; k < specs.size(); ++k) loads.push_back(fea::buildLoadCase(a.level, specs[k], nullptr, &reports[k]));
  };
  buildLoads();
  // Loose crumbs of the voxelization (a strut thinner than a voxel cut through) carry no load; a
  // loaded or partly held piece is a real problem of the design. Crumbs are the same for every
  // direction (none touches a patch), so the first direction's check decides which go.
  fea::SupportCheck check = fea::findUnsupportedComponents(a.level, loads[0]);
  if (!check.ok()) {
    for (const auto& c : check.unsupported)
      if (c.force_n.squaredNorm() > 0 || c.held_dofs > 0 || check.unsupported.size() >= check.components)
        throw InputError("cast solid under " + loaded_by + ": " + check.message());
    for (const auto& c : check.unsupported) a.dropped_voxels += c.elements.size();
    if (!element_half.empty()) {
      std::vector<char> dropped(element_half.size(), 0);
      for (const auto& c : check.unsupported)
        for (const uint32_t e : c.elements) dropped[e] = 1;
      std::vector<uint32_t> kept;
      for (std::size_t e = 0; e < element_half.size(); ++e)
        if (!dropped[e]) kept.push_back(element_half[e]);
      element_half = std::move(kept);
    }
    grid = fea::withoutUnsupported(grid, check);
    a.level = fea::buildHexLevel(grid);
    buildLoads();
  }
  for (const fea::LoadCase& load : loads) {
    check = fea::findUnsupportedComponents(a.level, load);
    if (!check.ok()) throw InputError("cast solid under " + loaded_by + ": " + check.message());
  }
  a.voxels = grid.voxels.size();
  a.voxelize_ms = t.milliseconds();

  // The joints' zone (the assembly): the same for every direction.
  std::vector<char> near_joint;
  if (a.assembly) {
    const std::vector<char> joint = jointElements(a.level, element_half);
    std::vector<char> seeds(a.level.nodeCount(), 0);
    for (std::size_t e = 0; e < joint.size(); ++e)
      if (joint[e])
        for (int c = 0; c < 8; ++c) seeds[a.level.element_nodes[8 * e + std::size_t(c)]] = 1;
    near_joint = fea::nodeNeighbourhood(a.level, seeds, options.contact_zone_mm);
  }

  t = Timer();
  fea::ElasticitySolverOptions solver_options = options.solver;
  // The halves' own motions for the preconditioner: the multigrid alone glues them (docs/fea-solver.md "Bodies").
  if (a.assembly) solver_options.element_body = element_half;
  // One solver, so one hierarchy, for every direction: a direction's own supports rebuild only the
  // operators that depend on them (ElasticitySolver::solve).
  fea::ElasticitySolver solver(grid, options.material, solver_options);
  const std::size_t M = a.level.elementCount();
  a.von_mises_mpa.assign(M, 0.0);
  a.contact_zone.assign(M, 1);
  std::vector<double> counted(M, -1.0);  // per voxel the largest stress outside a direction's contact zone
  for (std::size_t k = 0; k < loads.size(); ++k) {
    const fea::LoadCase& load = loads[k];
    fea::ElasticityResult r = solver.solve(load);
    CastAnalysis::Direction dir;
    dir.angle_deg = options.load_case ? 0.0 : specs[k].three_point->direction_deg;
    if (reports[k].three_point) {
      dir.load_direction = reports[k].three_point->direction;
      for (const fea::RegionReport& region : reports[k].regions) {
        if (region.label == "load") dir.load_centroid_mm = region.centroid_mm;
        if (region.label == "support_1") dir.support_centroids_mm[0] = region.centroid_mm;
        if (region.label == "support_2") dir.support_centroids_mm[1] = region.centroid_mm;
      }
    }
    dir.fea_iterations = r.iterations;
    // Stiffness: the total applied force over the peak displacement (the preset: load_n / peak).
    Eigen::Vector3d total_force = Eigen::Vector3d::Zero();
    for (const auto& f : load.nodal_force_n) total_force += f;
    const double force_n = options.load_case ? total_force.norm() : options.three_point.load_n;
    dir.stiffness_n_per_mm = r.peak_displacement_mm > 0 ? force_n / r.peak_displacement_mm : 0.0;
    std::vector<char> zone = fea::patchNeighbourhood(a.level, load, options.contact_zone_mm);
    for (std::size_t e = 0; e < M; ++e) {
      if (!near_joint.empty() && near_joint[e]) {
        zone[e] = 1;
        a.joint_peak_von_mises_mpa = std::max(a.joint_peak_von_mises_mpa, r.von_mises_mpa[e]);
      }
      a.von_mises_mpa[e] = std::max(a.von_mises_mpa[e], r.von_mises_mpa[e]);
      if (!zone[e]) {
        counted[e] = std::max(counted[e], r.von_mises_mpa[e]);
        dir.peak_von_mises_mpa = std::max(dir.peak_von_mises_mpa, r.von_mises_mpa[e]);
      }
    }
    a.fea_iterations += r.iterations;
    a.final_residual = std::max(a.final_residual, r.final_residual);
    a.peak_displacement_mm = std::max(a.peak_displacement_mm, r.peak_displacement_mm);
    if (k == 0) {
      a.dofs = r.dofs;
      a.backend = r.backend;
      a.compliance_nmm = r.compliance_nmm;
      a.displacement_mm = std::move(r.displacement_mm);
      a.stiffness_n_per_mm = dir.stiffness_n_per_mm;
    }
    a.stiffness_n_per_mm = std::min(a.stiffness_n_per_mm, dir.stiffness_n_per_mm);
    a.directions.push_back(dir);
  }
  a.solve_ms = t.milliseconds();
  // The envelope: a voxel counts (for the peak and for R) with its largest stress among the
  // directions whose contact zone it is not in; in every direction's zone, it is contact.
  for (std::size_t e = 0; e < M; ++e)
    if (counted[e] >= 0) {
      a.contact_zone[e] = 0;
      a.von_mises_mpa[e] = counted[e];
    }
  std::vector<double> away;
  for (std::size_t e = 0; e < M; ++e) {
    a.peak_von_mises_all_mpa = std::max(a.peak_von_mises_all_mpa, a.von_mises_mpa[e]);
    if (!a.contact_zone[e]) away.push_back(a.von_mises_mpa[e]);
  }
  if (!away.empty()) {
    a.peak_von_mises_mpa = *std::max_element(away.begin(), away.end());
    a.p999_von_mises_mpa = fea::quantile(std::move(away), 0.999);
  }
  return a;
}

std::vector<uint8_t> castEndVertices(const mesh::TriangleMesh& band) {
  const std::size_t V = band.vertexCount();
  std::vector<uint8_t> boundary(V, 0);
  {
    // Boundary edges: used by one triangle.
    std::unordered_map<uint64_t, int> edges;
    edges.reserve(3 * band.faceCount());
    for (const auto& f : band.triangles)
      for (int k = 0; k < 3; ++k) {
        const uint32_t a = f[k], b = f[(k + 1) % 3];
        ++edges[(uint64_t(std::min(a, b)) << 32) | std::max(a, b)];
      }
    for (const auto& [key, count] : edges)
      if (count == 1) boundary[key >> 32] = 1, boundary[key & 0xFFFFFFFFu] = 1;
  }
  std::vector<uint8_t> ends(V, 0);
  const auto it = band.vertex_properties.find("distance");
  if (it != band.vertex_properties.end() && it->second.size() == V) {
    const double largest = *std::max_element(it->second.begin(), it->second.end());
    for (std::size_t v = 0; v < V; ++v) ends[v] = boundary[v] && it->second[v] <= 1e-6 * largest;
    return ends;
  }
  // No distance property: the boundary near the extremes of the limb axis.
  const Eigen::Vector3d axis = mesh::limbAxis(band).direction;
  double lo = std::numeric_limits<double>::infinity(), hi = -lo;
  for (std::size_t v = 0; v < V; ++v)
    if (boundary[v]) lo = std::min(lo, axis.dot(band.positions[v])), hi = std::max(hi, axis.dot(band.positions[v]));
  for (std::size_t v = 0; v < V; ++v) {
    const double s = axis.dot(band.positions[v]);
    ends[v] = boundary[v] && (s <= lo + 1.0 || s >= hi - 1.0);
  }
  return ends;
}

std::vector<double> harmonicThickness(const mesh::TriangleMesh& band, const std::vector<double>& values,
                                      const std::vector<uint8_t>& constrained, double lo, double hi) {
  const std::size_t V = band.vertexCount();
  if (values.size() != V || constrained.size() != V)
    throw InputError("harmonic thickness: " + std::to_string(values.size()) + " values and " +
                     std::to_string(constrained.size()) + " constraint flags for " + std::to_string(V) + " vertices");
  // Cotangent Laplacian (the P1 finite-element stiffness: positive semi-definite on any triangulation,
  // so the constrained system is definite wherever a constraint reaches).
  std::vector<Eigen::Triplet<double>> entries;
  entries.reserve(12 * band.faceCount());
  std::vector<double> diagonal(V, 0.0);
  for (const auto& f : band.triangles) {
    for (int k = 0; k < 3; ++k) {
      const uint32_t i = f[k], j = f[(k + 1) % 3], o = f[(k + 2) % 3];
      const Eigen::Vector3d u = band.positions[i] - band.positions[o], w = band.positions[j] - band.positions[o];
      const double cross = u.cross(w).norm();
      if (!(cross > 1e-300)) continue;  // degenerate triangle: no coupling
      const double cot = 0.5 * u.dot(w) / cross;
      entries.emplace_back(int(i), int(j), -cot);
      entries.emplace_back(int(j), int(i), -cot);
      diagonal[i] += cot, diagonal[j] += cot;
    }
  }
  // Parts of the band no constraint reaches: a tiny screening term towards `lo` keeps the system
  // definite there and changes the constrained parts by ~1e-9 relative.
  double mean_diagonal = 0;
  for (const double d : diagonal) mean_diagonal += std::abs(d);
  mean_diagonal = V ? mean_diagonal / double(V) : 1.0;
  const double screen = 1e-9 * (mean_diagonal > 0 ? mean_diagonal : 1.0);
  for (std::size_t v = 0; v < V; ++v) entries.emplace_back(int(v), int(v), diagonal[v] + screen);
  const int n = int(V);
  Eigen::SparseMatrix<double> L(n, n);
  L.setFromTriplets(entries.begin(), entries.end());

  // Eliminate the constrained vertices: L_ff t_f = screen lo - L_fc t_c.
  std::vector<int> free_index(V, -1);
  int free_count = 0;
  for (std::size_t v = 0; v < V; ++v)
    if (!constrained[v]) free_index[v] = free_count++;
  std::vector<double> t(V, lo);
  for (std::size_t v = 0; v < V; ++v)
    if (constrained[v]) t[v] = values[v];
  if (free_count > 0) {
    std::vector<Eigen::Triplet<double>> ff;
    Eigen::VectorXd rhs = Eigen::VectorXd::Constant(free_count, screen * lo);
    for (int col = 0; col < L.outerSize(); ++col)
      for (Eigen::SparseMatrix<double>::InnerIterator it(L, col); it; ++it) {
        const int row = int(it.row());
        if (free_index[row] < 0) continue;
        if (free_index[col] >= 0)
          ff.emplace_back(free_index[row], free_index[col], it.value());
        else
          rhs[free_index[row]] -= it.value() * values[col];
      }
    Eigen::SparseMatrix<double> A(free_count, free_count);
    A.setFromTriplets(ff.begin(), ff.end());
    Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> ldlt(A);
    if (ldlt.info() != Eigen::Success) throw Error("harmonic thickness: the cotangent Laplacian could not be factorized");
    const Eigen::VectorXd x = ldlt.solve(rhs);
    for (std::size_t v = 0; v < V; ++v)
      if (free_index[v] >= 0) t[v] = x[free_index[v]];
  }
  for (double& x : t) x = std::clamp(std::isfinite(x) ? x : lo, lo, hi);
  return t;
}

StructuralResult enhanceStructure(const mesh::TriangleMesh& band, const StructuralOptions& options) {
  validate(options, "StructuralOptions");
  CastSolidBuilder builder(band, options.t_max_mm);
  return enhanceStructure(builder, options);
}

StructuralResult enhanceStructure(CastSolidBuilder& builder, const StructuralOptions& options) {
  validate(options, "StructuralOptions");
  const mesh::TriangleMesh& band = builder.band();
  const std::size_t V = band.vertexCount();
  if (V == 0 || band.faceCount() == 0) throw InputError("structural enhancement: the band surface is empty");
  StructuralResult result;
  result.sigma_bar_mpa = options.sigmaBar();
  const double eps = 1e-9 * options.t_max_mm;
  const std::vector<uint8_t> ends = castEndVertices(band);
  if (!options.fixing_thickness_mm.empty() && options.fixing_thickness_mm.size() != V)
    throw InputError("structural enhancement: fixing_thickness_mm has " + std::to_string(options.fixing_thickness_mm.size()) +
                     " values for " + std::to_string(V) + " band vertices");
  // The fixings' bosses are a floor under every thickness field the loop makes.
  const auto withFixings = [&](std::vector<double> t) {
    for (std::size_t v = 0; v < options.fixing_thickness_mm.size(); ++v) t[v] = std::max(t[v], options.fixing_thickness_mm[v]);
    return t;
  };
  std::vector<double> t = withFixings(std::vector<double>(V, options.t_min_mm));
  // R accumulates: a vertex once risky keeps its raised thickness as a constraint (Eq. 8 with R the
  // union of the risky sets so far). With only the current R constrained, a region thickened in one
  // iteration would relax back towards t_min in the next, become risky again and oscillate.
  std::vector<uint8_t> ever_risky(V, 0);
  NearestVertex nearest(band.positions, 2.0);
  // The solids in between are only weighed and analysed (from their level sets): the mesh checks
  // run once, on the solid the loop returns.
  CastSolidOptions solid_options = options.solid;
  solid_options.verify_mesh = false;
  solid_options.check_self_intersections = false;
  solid_options.analysis_voxel_size_mm = options.analysis.voxel_size_mm;
  solid_options.analysis_max_dimension = options.analysis.max_dimension;
  const int rings = int(std::ceil((options.t_max_mm + options.solid.clearance_mm + 2 * options.analysis.voxel_size_mm) / 2.0)) + 1;
  fea::VoxelGrid one_piece_grid;

  for (int it = 1; it <= options.max_iterations; ++it) {
    reportProgress(options.progress, "structural enhancement", double(it - 1) / double(options.max_iterations));
    StructuralIteration h;
    h.iteration = it;
    h.t_min_mm = *std::min_element(t.begin(), t.end());
    h.t_max_mm = *std::max_element(t.begin(), t.end());
    for (const double x : t) h.t_mean_mm += x / double(V);
    Timer clock;
    CastSolidResult q = builder.build(t, solid_options);
    h.solid_ms = clock.milliseconds();
    h.weight_g = q.weight_g;
    h.volume_mm3 = q.volume_mm3;
    clock = Timer();
    if (options.analysis.assembly) one_piece_grid = q.analysis_grid;  // kept for the one-piece comparison
    CastAnalysis a = analyzeCast(std::move(q.analysis_grid), options.analysis);
    a.voxelize_ms += q.sampling_ms;
    h.fea_ms = clock.milliseconds();
    h.peak_von_mises_mpa = a.peak_von_mises_mpa;
    h.stiffness_n_per_mm = a.stiffness_n_per_mm;
    h.fea_iterations = a.fea_iterations;

    // R: the closest band vertex of every voxel above sigma_bar outside the contact zone; and the
    // stress seen by each band vertex (max over the voxels it is closest to).
    const std::size_t M = a.von_mises_mpa.size();
    std::vector<uint32_t> closest(M, fea::kNone);
    tbb::parallel_for(std::size_t(0), M, [&](std::size_t e) { closest[e] = nearest.find(voxelCentre(a.level, e), rings); });
    std::vector<double> surface_stress(V, 0.0);
    std::vector<uint8_t> risky(V, 0);
    for (std::size_t e = 0; e < M; ++e) {
      const uint32_t v = closest[e];
      if (v == fea::kNone) continue;
      surface_stress[v] = std::max(surface_stress[v], a.von_mises_mpa[e]);
      if (!a.contact_zone[e] && a.von_mises_mpa[e] > result.sigma_bar_mpa) {
        ++h.risky_voxels;
        risky[v] = 1;
      }
    }
    if (options.risk_radius_mm > 0) {
      // Dilate the closest points into patches: every band vertex within risk_radius of one.
      std::vector<Eigen::Vector3d> seeds;
      for (std::size_t v = 0; v < V; ++v)
        if (risky[v]) seeds.push_back(band.positions[v]);
      if (!seeds.empty()) {
        const NearestVertex near_seed(seeds, options.risk_radius_mm);
        tbb::parallel_for(std::size_t(0), V, [&](std::size_t v) {
          if (risky[v]) return;
          const uint32_t s = near_seed.find(band.positions[v], 1);
          if (s != fea::kNone && (seeds[s] - band.positions[v]).norm() <= options.risk_radius_mm) risky[v] = 2;
        });
      }
    }
    for (std::size_t v = 0; v < V; ++v)
      if (risky[v]) {
        ++h.risky_vertices;
        if (t[v] >= options.t_max_mm - eps) ++h.risky_at_t_max;
      }

    const bool empty = h.risky_vertices == 0;
    const bool stuck = !empty && h.risky_at_t_max == h.risky_vertices;
    result.thickness_mm = t;
    result.solid = std::move(q);
    result.analysis = std::move(a);
    result.surface_von_mises_mpa = std::move(surface_stress);
    if (empty) {
      result.history.push_back(h);
      result.risky_set_empty = true;
      result.stop_reason = "risky set empty";
      break;
    }
    if (stuck) {
      result.history.push_back(h);
      result.stop_reason = "t_max reached: " + std::to_string(h.risky_vertices) + " band vertices are at t_max = " +
                           formatNumber(options.t_max_mm) + " mm with von Mises stress up to " +
                           formatNumber(h.peak_von_mises_mpa) + " MPa, above sigma_bar = " +
                           formatNumber(result.sigma_bar_mpa) + " MPa";
      break;
    }
    if (it == options.max_iterations) {
      result.history.push_back(h);
      result.stop_reason = "max_iterations reached (" + std::to_string(options.max_iterations) + ") with " +
                           std::to_string(h.risky_vertices) + " risky band vertices";
      break;
    }
    clock = Timer();
    if (options.update == ThicknessUpdate::Gaussian) {
      // Eq. 4's loop: each risky point raises its surroundings by delta_t exp(-d^2 / (2 sigma^2)).
      std::vector<Eigen::Vector3d> seeds;
      for (std::size_t v = 0; v < V; ++v)
        if (risky[v]) {
          seeds.push_back(band.positions[v]);
          ever_risky[v] = 1;
        }
      const double sigma = options.gaussian_sigma_mm, reach = 3 * sigma;
      const NearestVertex near_seed(seeds, reach);  // one ring of cells of 3 sigma holds every seed within 3 sigma
      tbb::parallel_for(std::size_t(0), V, [&](std::size_t v) {
        const uint32_t nearest_seed = near_seed.find(band.positions[v], 1);
        if (nearest_seed == fea::kNone) return;
        const double d2 = (seeds[nearest_seed] - band.positions[v]).squaredNorm();
        if (d2 > reach * reach) return;
        t[v] = std::min(t[v] + options.delta_t_mm * std::exp(-d2 / (2 * sigma * sigma)), options.t_max_mm);
      });
      t = withFixings(std::move(t));
      h.harmonic_ms = clock.milliseconds();
      result.history.push_back(h);
      continue;
    }
    // Eq. 8: t = t_prev + delta_t on R, t_min on dM \ R, harmonic elsewhere.
    std::vector<uint8_t> constrained(V, 0);
    std::vector<double> values(V, options.t_min_mm);
    for (std::size_t v = 0; v < V; ++v) {
      if (risky[v]) {
        ever_risky[v] = 1;
        constrained[v] = 1;
        values[v] = std::min(t[v] + options.delta_t_mm, options.t_max_mm);
      } else if (ever_risky[v]) {
        constrained[v] = 1;
        values[v] = t[v];
      } else if (ends[v]) {
        constrained[v] = 1;
        values[v] = options.t_min_mm;
      }
    }
    t = withFixings(harmonicThickness(band, values, constrained, options.t_min_mm, options.t_max_mm));
    h.harmonic_ms = clock.milliseconds();
    result.history.push_back(h);
  }
  result.ever_risky = std::move(ever_risky);
  if (options.analysis.assembly) {
    CastAnalysisOptions one_piece = options.analysis;
    one_piece.assembly.reset();
    result.one_piece = analyzeCast(std::move(one_piece_grid), one_piece);
  }
  if (options.verify_final_solid) verifyCastSolid(result.solid, options.solid.check_self_intersections);
  reportProgress(options.progress, "structural enhancement", 1.0);
  return result;
}

namespace {
/// The solids of a uniform-thickness search: weighed and analysed from their level sets, not printed
/// (the one returned gets the mesh checks without the costly self-intersection test).
CastSolidOptions uniformSearchSolidOptions(const StructuralOptions& options) {
  CastSolidOptions o = options.solid;
  o.verify_mesh = false;
  o.check_self_intersections = false;
  o.analysis_voxel_size_mm = options.analysis.voxel_size_mm;
  o.analysis_max_dimension = options.analysis.max_dimension;
  o.keep_level_set = false;
  return o;
}

}  // namespace

UniformThicknessCast uniformThicknessAtWeight(const mesh::TriangleMesh& band, double target_weight_g,
                                              const StructuralOptions& options, double initial_thickness_mm) {
  validate(options, "StructuralOptions");
  CastSolidBuilder builder(band, options.t_max_mm);
  return uniformThicknessAtWeight(builder, target_weight_g, options, initial_thickness_mm);
}

UniformThicknessCast uniformThicknessAtWeight(CastSolidBuilder& builder, double target_weight_g,
                                              const StructuralOptions& options, double initial_thickness_mm) {
  validate(options, "StructuralOptions");
  check::positive(target_weight_g, "uniformThicknessAtWeight", "target_weight_g");
  const mesh::TriangleMesh& band = builder.band();
  UniformThicknessCast u;
  const CastSolidOptions solid_options = uniformSearchSolidOptions(options);
  auto build = [&](double thickness) {
    ++u.solid_builds;
    return builder.build(std::vector<double>(band.vertexCount(), thickness), solid_options);
  };
  // The weight is nearly proportional to t (faces ~ t, rims ~ t^2, small): a proportional step from
  // the guess, then secant steps.
  double t0 = initial_thickness_mm > 0 ? initial_thickness_mm : 0.5 * (options.t_min_mm + options.t_max_mm);
  CastSolidResult q0 = build(t0);
  auto close = [&](const CastSolidResult& q) { return std::abs(q.weight_g - target_weight_g) <= 0.005 * target_weight_g; };
  double t1 = t0;
  CastSolidResult q1 = q0;
  if (!close(q0)) {
    const double floor_mm = 2.5 * options.solid.voxel_size_mm;
    t1 = std::max(t0 * target_weight_g / q0.weight_g, floor_mm);
    q1 = build(t1);
    for (int k = 0; k < 3 && !close(q1); ++k) {
      const double slope = (q1.weight_g - q0.weight_g) / (t1 - t0);
      if (!(slope > 0) || !std::isfinite(slope)) break;
      const double t2 = std::clamp(t1 + (target_weight_g - q1.weight_g) / slope, floor_mm, 4 * options.t_max_mm);
      t0 = t1, q0 = std::move(q1);
      t1 = t2, q1 = build(t2);
    }
  }
  const bool first = std::abs(q0.weight_g - target_weight_g) < std::abs(q1.weight_g - target_weight_g);
  u.thickness_mm = first ? t0 : t1;
  u.solid = first ? std::move(q0) : std::move(q1);
  u.weight_error = (u.solid.weight_g - target_weight_g) / target_weight_g;
  verifyCastSolid(u.solid, false);
  const double sampling_ms = u.solid.sampling_ms;
  u.analysis = analyzeCast(std::move(u.solid.analysis_grid), options.analysis);
  u.analysis.voxelize_ms += sampling_ms;
  return u;
}

UniformThicknessCast uniformThicknessAtPeak(CastSolidBuilder& builder, double target_peak_mpa,
                                            const StructuralOptions& options, double peak_at_t_min) {
  validate(options, "StructuralOptions");
  check::positive(target_peak_mpa, "uniformThicknessAtPeak", "target_peak_mpa");
  const mesh::TriangleMesh& band = builder.band();
  const CastSolidOptions solid_options = uniformSearchSolidOptions(options);
  UniformThicknessCast best;
  bool have_best = false;
  auto run = [&](double t) {
    UniformThicknessCast u;
    u.thickness_mm = t;
    u.solid = builder.build(std::vector<double>(band.vertexCount(), t), solid_options);
    u.solid_builds = 1;
    const double sampling_ms = u.solid.sampling_ms;
    u.analysis = analyzeCast(std::move(u.solid.analysis_grid), options.analysis);
    u.analysis.voxelize_ms += sampling_ms;
    return u;
  };
  int builds = 0;
  // Bracket [lo, hi]: peak(lo) > target >= peak(hi).
  double lo = options.t_min_mm, peak_lo = peak_at_t_min;
  if (!(peak_lo > 0)) {
    UniformThicknessCast u = run(lo);
    ++builds;
    peak_lo = u.analysis.peak_von_mises_mpa;
    if (peak_lo <= target_peak_mpa) {
      u.solid_builds = builds;
      verifyCastSolid(u.solid, false);
      return u;
    }
  } else if (peak_lo <= target_peak_mpa) {
    UniformThicknessCast u = run(lo);  // the caller knew the peak, not the solid
    u.solid_builds = 1;
    verifyCastSolid(u.solid, false);
    return u;
  }
  double hi = options.t_max_mm, peak_hi = 0;
  double t = std::clamp(lo * std::sqrt(peak_lo / target_peak_mpa), lo, hi);  // peak ~ 1 / t^2
  for (int k = 0; k < 7; ++k) {
    UniformThicknessCast u = run(t);
    ++builds;
    const double peak = u.analysis.peak_von_mises_mpa;
    if (peak <= target_peak_mpa) {
      hi = t, peak_hi = peak;
      if (!have_best || t < best.thickness_mm) best = std::move(u), have_best = true;
      if (peak >= 0.98 * target_peak_mpa) break;
    } else {
      lo = t, peak_lo = peak;
      if (t >= options.t_max_mm - 1e-9) {
        if (!have_best) best = std::move(u), have_best = true;
        break;
      }
    }
    if (hi - lo <= 0.05) break;
    // Secant on log(peak) vs log(t) when both ends are known, else the 1 / t^2 step from lo.
    double next = peak_hi > 0 ? std::exp(std::log(lo) + (std::log(target_peak_mpa) - std::log(peak_lo)) *
                                                         (std::log(hi) - std::log(lo)) / (std::log(peak_hi) - std::log(peak_lo)))
                              : lo * std::sqrt(peak_lo / target_peak_mpa) * 1.02;
    if (!(next > lo && next < hi) || !std::isfinite(next)) next = 0.5 * (lo + hi);
    t = std::clamp(next, lo + 0.01, hi - 0.01 > lo ? hi - 0.01 : hi);
  }
  if (!have_best) best = run(options.t_max_mm), ++builds;
  best.solid_builds = builds;
  verifyCastSolid(best.solid, false);
  return best;
}

}  // namespace castforge::solid
