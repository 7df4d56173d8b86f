#include "pattern/hollowed_voronoi.h"

#include <tbb/parallel_for.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <random>
#include <unordered_map>

#include "core/error.h"
#include "core/random.h"
#include "mesh/mesh_topology.h"
#include "pattern/detail/hollowed_voronoi_impl.h"

namespace castforge::pattern {

namespace {

using Clock = std::chrono::steady_clock;
double msSince(Clock::time_point t) { return std::chrono::duration<double, std::milli>(Clock::now() - t).count(); }

constexpr uint32_t kInvalid = 0xFFFFFFFFu;

// Closest point on triangle (a, b, c) to p (Ericson, Real-Time Collision Detection, 5.1.5).
Eigen::Vector3d closestPointOnTriangle(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                                       const Eigen::Vector3d& c) {
  const Eigen::Vector3d ab = b - a, ac = c - a, ap = p - a;
  const double d1 = ab.dot(ap), d2 = ac.dot(ap);
  if (d1 <= 0 && d2 <= 0) return a;
  const Eigen::Vector3d bp = p - b;
  const double d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0 && d4 <= d3) return b;
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) return a + ab * (d1 / (d1 - d3));
  const Eigen::Vector3d cp = p - c;
  const double d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0 && d5 <= d6) return c;
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) return a + ac * (d2 / (d2 - d6));
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
  const double denom = 1.0 / (va + vb + vc);
  return a + ab * (vb * denom) + ac * (vc * denom);
}

double segmentDistance(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  const Eigen::Vector3d ab = b - a;
  const double len2 = ab.squaredNorm();
  const double t = len2 > 0 ? std::clamp((p - a).dot(ab) / len2, 0.0, 1.0) : 0.0;
  return (a + t * ab - p).norm();
}


}  // namespace


HollowedVoronoi::HollowedVoronoi(const mesh::TriangleMesh& mesh, double band_width_mm) : impl_(std::make_unique<Impl>()) {
  if (!(band_width_mm > 0)) throw InputError("band width r = " + std::to_string(band_width_mm) + " mm: must be positive");
  auto& m = *impl_;
  m.mesh = &mesh;
  m.r = band_width_mm;
  m.topo = mesh::buildTopology(mesh);
  const std::size_t F = mesh.faceCount(), E = m.topo.edgeCount();
  m.centroid.resize(F);
  m.area.resize(F);
  for (std::size_t f = 0; f < F; ++f) {
    const auto& t = mesh.triangles[f];
    m.centroid[f] = (mesh.positions[t[0]] + mesh.positions[t[1]] + mesh.positions[t[2]]) / 3.0;
    m.area[f] = mesh::faceArea(mesh, f);
  }
  // Faces within r of a centroid form an edge-connected patch: a breadth-first walk that stops at
  // faces farther than r finds them, and their edges within r are the face's band neighbourhood.
  std::vector<std::vector<uint32_t>> lists(F);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, F, 256), [&](const auto& range) {
    std::vector<uint32_t> queue;
    std::unordered_map<uint32_t, char> seen;
    for (std::size_t f = range.begin(); f < range.end(); ++f) {
      const Eigen::Vector3d& p = m.centroid[f];
      queue.assign(1, uint32_t(f));
      seen.clear();
      seen[uint32_t(f)] = 1;
      auto& out = lists[f];
      for (std::size_t head = 0; head < queue.size(); ++head) {
        const uint32_t g = queue[head];
        const auto& t = mesh.triangles[g];
        for (int k = 0; k < 3; ++k) {
          const uint32_t e = m.topo.face_edges[3 * g + k];
          if (e == kInvalid) continue;
          if (segmentDistance(p, mesh.positions[t[k]], mesh.positions[t[(k + 1) % 3]]) >= m.r) continue;
          out.push_back(e);
          for (uint32_t j = m.topo.edge_face_offsets[e]; j < m.topo.edge_face_offsets[e + 1]; ++j) {
            const uint32_t h = m.topo.edge_faces[j];
            if (seen.emplace(h, 1).second) queue.push_back(h);
          }
        }
      }
      std::sort(out.begin(), out.end());
      out.erase(std::unique(out.begin(), out.end()), out.end());
    }
  });
  m.face_edge_offsets.assign(F + 1, 0);
  for (std::size_t f = 0; f < F; ++f) m.face_edge_offsets[f + 1] = m.face_edge_offsets[f] + uint32_t(lists[f].size());
  m.face_edges_in_range.reserve(m.face_edge_offsets[F]);
  std::vector<uint32_t> count(E + 1, 0);
  for (const auto& l : lists) {
    m.face_edges_in_range.insert(m.face_edges_in_range.end(), l.begin(), l.end());
    for (uint32_t e : l) ++count[e + 1];
  }
  m.edge_face_offsets.assign(E + 1, 0);
  for (std::size_t e = 0; e < E; ++e) m.edge_face_offsets[e + 1] = m.edge_face_offsets[e] + count[e + 1];
  m.edge_faces_in_range.resize(m.edge_face_offsets[E]);
  std::vector<uint32_t> fill(m.edge_face_offsets.begin(), m.edge_face_offsets.end() - 1);
  for (std::size_t f = 0; f < F; ++f)
    for (uint32_t e : lists[f]) m.edge_faces_in_range[fill[e]++] = uint32_t(f);  // ascending faces per edge
}

HollowedVoronoi::~HollowedVoronoi() = default;

std::vector<uint8_t> HollowedVoronoi::band(const std::vector<uint32_t>& face_cell) const {
  const auto& m = *impl_;
  const std::size_t F = face_cell.size();
  std::vector<uint8_t> cut(m.topo.edgeCount());
  for (std::size_t e = 0; e < cut.size(); ++e) cut[e] = m.isCut(uint32_t(e), face_cell);
  std::vector<uint8_t> L(F, 0);
  for (std::size_t f = 0; f < F; ++f)
    for (uint32_t k = m.face_edge_offsets[f]; k < m.face_edge_offsets[f + 1]; ++k)
      if (cut[m.face_edges_in_range[k]]) {
        L[f] = 1;
        break;
      }
  return L;
}

PatternEnergies HollowedVoronoi::energies(const Tessellation& t, const std::vector<double>& face_distance2,
                                          const std::vector<double>& C, const std::vector<double>& rho, double lambda) const {
  const auto& m = *impl_;
  PatternEnergies e;
  for (std::size_t f = 0; f < t.face_cell.size(); ++f) {
    const auto& tri = m.mesh->triangles[f];
    const double c = (C[tri[0]] + C[tri[1]] + C[tri[2]]) / 3.0;
    const double p = (rho[tri[0]] + rho[tri[1]] + rho[tri[2]]) / 3.0;
    e.total_area += m.area[f];
    if (t.face_band[f]) {
      e.covered_area += m.area[f];
      e.E_T += c * m.area[f];
    }
    e.E_P += p * face_distance2[f] * m.area[f];
  }
  e.E = e.E_P + lambda * e.E_T;
  return e;
}

namespace {

// Squared geodesic distance from face f's centroid to generator k: the mean of its vertices'
// distances to k where the solver kept k in their best-two lists, else the straight-line distance
// (a cell two rings away that no vertex lists is rarely a move target, and then it is close).
double distance2(const GeodesicField& field, const HollowedVoronoi::Impl& m, const std::vector<GeodesicSource>& generators,
                 uint32_t f, uint32_t k) {
  const auto& t = m.mesh->triangles[f];
  double sum = 0;
  int n = 0;
  for (uint32_t v : t) {
    if (field.label[v] == k) {
      sum += field.distance[v];
      ++n;
    } else if (field.second_label[v] == k) {
      sum += field.second_distance[v];
      ++n;
    }
  }
  const double d = n ? sum / n : (m.centroid[f] - generators[k].point).norm();
  return d * d;
}

}  // namespace

PatternResult optimizePattern(const mesh::TriangleMesh& mesh, const std::vector<double>& C, const std::vector<double>& rho,
                              const PatternOptions& options) {
  const std::size_t V = mesh.vertexCount(), F = mesh.faceCount();
  if (C.size() != V || rho.size() != V)
    throw InputError("pattern: C has " + std::to_string(C.size()) + " and rho " + std::to_string(rho.size()) + " values for " +
                     std::to_string(V) + " vertices");
  if (options.initial_cells < 1 || options.initial_cells * 4 > F)
    throw InputError("pattern: " + std::to_string(options.initial_cells) + " cells need at least 4 triangles each; the mesh has " +
                     std::to_string(F));
  if (!(options.lambda >= 0)) throw InputError("pattern: lambda = " + std::to_string(options.lambda) + " must be >= 0");
  HollowedVoronoi hvt(mesh, options.band_width_mm);
  const auto& m = hvt.impl();
  GeodesicVoronoiSolver solver(mesh, {.backend = options.backend});

  // Step 0: n generators on distinct triangles, area-uniform from the seed.
  std::vector<double> cumulative(F);
  double total = 0;
  for (std::size_t f = 0; f < F; ++f) cumulative[f] = total += m.area[f];
  std::mt19937_64 rng(options.seed);
  std::vector<uint8_t> taken(F, 0);
  std::vector<GeodesicSource> generators;
  while (generators.size() < options.initial_cells) {
    const double u = unitInterval(rng) * total;
    const uint32_t f = uint32_t(std::min<std::size_t>(std::upper_bound(cumulative.begin(), cumulative.end(), u) - cumulative.begin(), F - 1));
    if (taken[f]) continue;
    taken[f] = 1;
    generators.push_back({f, m.centroid[f]});
  }

  PatternResult result;
  result.cells_start = generators.size();
  std::vector<double> face_C(F), face_rho(F);
  for (std::size_t f = 0; f < F; ++f) {
    const auto& t = mesh.triangles[f];
    face_C[f] = (C[t[0]] + C[t[1]] + C[t[2]]) / 3.0;
    face_rho[f] = (rho[t[0]] + rho[t[1]] + rho[t[2]]) / 3.0;
  }

  // Step 1 runs once: the geodesic Voronoi membership of the initial generators. Later iterations
  // go back to step 2 (as in the paper): cells then change only by energy-driven reassignment and by
  // the removal of cells, whose triangles join the nearest remaining generator.
  std::vector<uint32_t> face_cell;
  std::vector<uint32_t> remap;  // old cell index -> new, kInvalid for a removed cell
  for (int iteration = 1; iteration <= options.max_iterations; ++iteration) {
    reportProgress(options.progress, "pattern", double(iteration - 1) / options.max_iterations);
    // Geodesic distances from the current generators (and, for step 1 and removed cells, membership).
    auto start = Clock::now();
    GeodesicField field = solver.solvePoints(generators);
    result.backend = field.backend;
    Tessellation t;
    t.generators = generators;
    if (face_cell.empty()) {
      face_cell = field.face_label;
    } else {
      for (std::size_t f = 0; f < F; ++f) face_cell[f] = remap[face_cell[f]] != kInvalid ? remap[face_cell[f]] : field.face_label[f];
    }
    t.face_cell = face_cell;
    for (std::size_t f = 0; f < F; ++f)
      if (t.face_cell[f] == kNoLabel) {  // unreachable from every generator (another component): nearest by straight line
        double best = INFINITY;
        for (uint32_t k = 0; k < generators.size(); ++k)
          if (double d = (m.centroid[f] - generators[k].point).squaredNorm(); d < best) best = d, t.face_cell[f] = k;
      }
    std::vector<double> d2(F);
    for (std::size_t f = 0; f < F; ++f) d2[f] = distance2(field, m, generators, uint32_t(f), t.face_cell[f]);
    result.membership_ms += msSince(start);

    // Step 2: energy-driven reassignment of cell-boundary triangles to a neighbouring cell. The band
    // is kept as a count of cut edges within r of each face, so a move's change of E_T is exact.
    start = Clock::now();
    std::vector<uint8_t> cut(m.topo.edgeCount());
    for (std::size_t e = 0; e < cut.size(); ++e) cut[e] = m.isCut(uint32_t(e), t.face_cell);
    std::vector<uint32_t> cut_count(F, 0);
    for (std::size_t f = 0; f < F; ++f)
      for (uint32_t k = m.face_edge_offsets[f]; k < m.face_edge_offsets[f + 1]; ++k) cut_count[f] += cut[m.face_edges_in_range[k]];
    std::size_t reassigned = 0;
    std::unordered_map<uint32_t, int> delta_count;
    for (int pass = 0; pass < options.reassignment_passes; ++pass) {
      std::size_t moved = 0;
      for (uint32_t f = 0; f < F; ++f) {
        const uint32_t own = t.face_cell[f];
        uint32_t candidates[3];
        int nc = 0;
        for (int k = 0; k < 3; ++k) {
          const uint32_t g = m.topo.face_neighbors[3 * f + k];
          if (g == kInvalid) continue;
          const uint32_t j = t.face_cell[g];
          if (j != own && std::find(candidates, candidates + nc, j) == candidates + nc) candidates[nc++] = j;
        }
        double best_delta = -1e-12 * std::max(1.0, d2[f]) * m.area[f];
        uint32_t best = kInvalid;
        double best_d2 = 0;
        for (int c = 0; c < nc; ++c) {
          const uint32_t j = candidates[c];
          const double dj2 = distance2(field, m, generators, f, j);
          double delta = face_rho[f] * m.area[f] * (dj2 - d2[f]);
          if (options.lambda > 0) {
            // Edges of f whose cut status changes when f joins j, and the band faces they reach.
            t.face_cell[f] = j;
            delta_count.clear();
            for (int k = 0; k < 3; ++k) {
              const uint32_t e = m.topo.face_edges[3 * f + k];
              if (e == kInvalid) continue;
              const int change = int(m.isCut(e, t.face_cell)) - int(cut[e]);
              if (!change) continue;
              for (uint32_t q = m.edge_face_offsets[e]; q < m.edge_face_offsets[e + 1]; ++q) delta_count[m.edge_faces_in_range[q]] += change;
            }
            t.face_cell[f] = own;
            double delta_T = 0;
            for (const auto& [g, dc] : delta_count) {
              const bool before = cut_count[g] > 0, after = int(cut_count[g]) + dc > 0;
              if (before != after) delta_T += (after ? 1.0 : -1.0) * face_C[g] * m.area[g];
            }
            delta += options.lambda * delta_T;
          }
          if (delta < best_delta) best_delta = delta, best = j, best_d2 = dj2;
        }
        if (best == kInvalid) continue;
        // Apply: update the cut edges and the counts they feed.
        t.face_cell[f] = best;
        d2[f] = best_d2;
        for (int k = 0; k < 3; ++k) {
          const uint32_t e = m.topo.face_edges[3 * f + k];
          if (e == kInvalid) continue;
          const uint8_t now = m.isCut(e, t.face_cell);
          if (now == cut[e]) continue;
          for (uint32_t q = m.edge_face_offsets[e]; q < m.edge_face_offsets[e + 1]; ++q) cut_count[m.edge_faces_in_range[q]] += now ? 1 : uint32_t(-1);
          cut[e] = now;
        }
        ++moved;
      }
      reassigned += moved;
      if (!moved) break;
    }
    t.face_band.resize(F);
    for (std::size_t f = 0; f < F; ++f) t.face_band[f] = cut_count[f] > 0;
    const PatternEnergies energies = hvt.energies(t, d2, C, rho, options.lambda);
    result.reassignment_ms += msSince(start);

    // Step 3: generators to the rho-weighted centroids of their cells (Eq. 5), projected back onto
    // the nearest point of the cell's own triangles.
    start = Clock::now();
    const std::size_t n = generators.size();
    std::vector<Eigen::Vector3d> weighted(n, Eigen::Vector3d::Zero());
    std::vector<double> mass(n, 0.0);
    std::vector<uint8_t> hollowable(n, 0);
    for (std::size_t f = 0; f < F; ++f) {
      const uint32_t k = t.face_cell[f];
      weighted[k] += face_rho[f] * m.area[f] * m.centroid[f];
      mass[k] += face_rho[f] * m.area[f];
      if (!t.face_band[f]) hollowable[k] = 1;  // some triangle farther than r from the cell's boundary
    }
    std::vector<GeodesicSource> moved_generators(n);
    std::vector<double> best_distance(n, INFINITY);
    std::vector<Eigen::Vector3d> target(n);
    for (std::size_t k = 0; k < n; ++k) target[k] = mass[k] > 0 ? Eigen::Vector3d(weighted[k] / mass[k]) : generators[k].point;
    for (std::size_t f = 0; f < F; ++f) {
      const uint32_t k = t.face_cell[f];
      const auto& tri = mesh.triangles[f];
      const Eigen::Vector3d q = closestPointOnTriangle(target[k], mesh.positions[tri[0]], mesh.positions[tri[1]], mesh.positions[tri[2]]);
      if (double d = (q - target[k]).squaredNorm(); d < best_distance[k]) {
        best_distance[k] = d;
        moved_generators[k] = {uint32_t(f), q};
      }
    }
    // Step 4: cells that cannot be hollowed (every triangle within r of the boundary) or that lost all
    // their triangles are removed with their generators.
    std::vector<GeodesicSource> next;
    double max_move = 0;
    std::size_t removed = 0;
    remap.assign(n, kInvalid);
    for (std::size_t k = 0; k < n; ++k) {
      if (mass[k] <= 0 || !hollowable[k]) {
        ++removed;
        continue;
      }
      max_move = std::max(max_move, (moved_generators[k].point - generators[k].point).norm());
      remap[k] = uint32_t(next.size());
      next.push_back(moved_generators[k]);
    }
    face_cell = t.face_cell;
    result.centroid_ms += msSince(start);
    if (next.empty()) throw InputError("pattern: every cell was removed as too small to be hollowed; use fewer cells or a smaller r");

    result.history.push_back({iteration, next.size(), energies, reassigned, removed, max_move});
    result.tessellation = t;
    result.energies = energies;
    result.iterations = iteration;
    // Step 5: stop when no generator moved (and none was removed).
    generators = std::move(next);
    if (removed == 0 && max_move <= options.move_tolerance_mm) {
      result.converged = true;
      break;
    }
  }
  // The tessellation of the last iteration (its face_cell indexes its own generators); cells that
  // lost every triangle to their neighbours are not counted.
  std::vector<uint8_t> used(result.tessellation.generators.size(), 0);
  for (uint32_t k : result.tessellation.face_cell) used[k] = 1;
  result.cells_end = std::size_t(std::count(used.begin(), used.end(), uint8_t(1)));
  reportProgress(options.progress, "pattern", 1.0);
  return result;
}

}  // namespace castforge::pattern
