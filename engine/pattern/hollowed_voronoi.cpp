#include "pattern/hollowed_voronoi.h"

#include <tbb/parallel_for.h>
#include <tbb/parallel_sort.h>
#include <tbb/enumerable_thread_specific.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <numeric>
#include <optional>
#include <random>
#include <unordered_map>

#include "core/timer.h"
#include "core/checks.h"
#include "core/text.h"
#include "core/error.h"
#include "core/random.h"
#include "mesh/mesh_topology.h"
#include "pattern/band_surface.h"
#include "pattern/detail/hollowed_voronoi_impl.h"
#include "pattern/energy_reassignment.h"

namespace castforge::pattern {

namespace {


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


// Moves of a group of triangles at once (a boundary row, or a whole cell), evaluated exactly: the
// paper's step 2 reassigns triangles to the cell that lowers E, but a single triangle can rarely
// move alone -- it roughens the boundary, which the band penalizes -- so a boundary that should
// shift by a triangle row, or a cell that should dissolve into its neighbours, needs the row or the
// cell to move together. Evaluation is local: only edges of moved faces can change their cut status.
struct GroupMove {
  std::vector<uint32_t> faces, cells;  // faces[k] moves to cells[k]
  std::vector<double> dist2;           // its squared distance to the new generator, mm^2
  double scale = 0;                    // sum of dist2 * area, for the acceptance threshold
  void clear() { faces.clear(), cells.clear(), dist2.clear(), scale = 0; }
};

// Per-thread scratch of GroupMoves::evaluate: arrays of #F kept zero / kInvalid between calls.
struct MoveScratch {
  std::vector<int> delta;
  std::vector<uint32_t> pending, touched, edges;
  explicit MoveScratch(std::size_t F = 0) : delta(F, 0), pending(F, kInvalid) {}
};

class GroupMoves {
 public:
  GroupMoves(const HollowedVoronoi::Impl& m, const std::vector<double>& face_C, const std::vector<double>& face_rho,
             double lambda, std::vector<uint32_t>& face_cell, std::vector<double>& d2, std::vector<uint8_t>& cut,
             std::vector<uint32_t>& cut_count)
      : m_(m), face_C_(face_C), face_rho_(face_rho), lambda_(lambda), face_cell_(face_cell), d2_(d2), cut_(cut),
        cut_count_(cut_count) {}

  /// Change of E if the move were applied; reads the state only (safe in parallel, one scratch each).
  double evaluate(const GroupMove& move, MoveScratch& s) const {
    double dE = 0;
    for (std::size_t k = 0; k < move.faces.size(); ++k)
      dE += face_rho_[move.faces[k]] * m_.area[move.faces[k]] * (move.dist2[k] - d2_[move.faces[k]]);
    if (lambda_ == 0) return dE;
    for (std::size_t k = 0; k < move.faces.size(); ++k) s.pending[move.faces[k]] = move.cells[k];
    collectEdges(move.faces, s.edges);
    s.touched.clear();
    for (uint32_t e : s.edges) {
      const int change = int(isCut(e, s.pending)) - int(cut_[e]);
      if (!change) continue;
      for (uint32_t q = m_.edge_face_offsets[e]; q < m_.edge_face_offsets[e + 1]; ++q) {
        const uint32_t g = m_.edge_faces_in_range[q];
        if (s.delta[g] == 0) s.touched.push_back(g);
        s.delta[g] += change;
      }
    }
    double dT = 0;
    for (uint32_t g : s.touched) {
      const bool before = cut_count_[g] > 0, after = int(cut_count_[g]) + s.delta[g] > 0;
      if (before != after) dT += (after ? 1.0 : -1.0) * face_C_[g] * m_.area[g];
      s.delta[g] = 0;
    }
    for (uint32_t f : move.faces) s.pending[f] = kInvalid;
    return dE + lambda_ * dT;
  }

  void apply(const GroupMove& move, MoveScratch& s) {
    for (std::size_t k = 0; k < move.faces.size(); ++k) face_cell_[move.faces[k]] = move.cells[k], d2_[move.faces[k]] = move.dist2[k];
    collectEdges(move.faces, s.edges);
    for (uint32_t e : s.edges) {
      const uint8_t now = m_.isCut(e, face_cell_);
      if (now == cut_[e]) continue;
      for (uint32_t q = m_.edge_face_offsets[e]; q < m_.edge_face_offsets[e + 1]; ++q)
        cut_count_[m_.edge_faces_in_range[q]] += now ? 1 : uint32_t(-1);
      cut_[e] = now;
    }
  }

 private:
  // isCut with the faces of a pending move in their new cells.
  bool isCut(uint32_t e, const std::vector<uint32_t>& pending) const {
    const uint32_t begin = m_.topo.edge_face_offsets[e], end = m_.topo.edge_face_offsets[e + 1];
    if (end - begin < 2) return true;
    const auto cellOf = [&](uint32_t g) { return pending[g] != kInvalid ? pending[g] : face_cell_[g]; };
    const uint32_t first = cellOf(m_.topo.edge_faces[begin]);
    for (uint32_t k = begin + 1; k < end; ++k)
      if (cellOf(m_.topo.edge_faces[k]) != first) return true;
    return false;
  }
  void collectEdges(const std::vector<uint32_t>& faces, std::vector<uint32_t>& edges) const {
    edges.clear();
    for (uint32_t f : faces)
      for (int k = 0; k < 3; ++k)
        if (uint32_t e = m_.topo.face_edges[3 * f + k]; e != kInvalid) edges.push_back(e);
    std::sort(edges.begin(), edges.end());
    edges.erase(std::unique(edges.begin(), edges.end()), edges.end());
  }

  const HollowedVoronoi::Impl& m_;
  const std::vector<double>& face_C_;
  const std::vector<double>& face_rho_;
  double lambda_;
  std::vector<uint32_t>& face_cell_;
  std::vector<double>& d2_;
  std::vector<uint8_t>& cut_;
  std::vector<uint32_t>& cut_count_;
};

double acceptanceThreshold(const GroupMove& move) { return -1e-9 * std::max(1.0, move.scale); }

// Step 2 on groups: every cell whose dissolution into its neighbours lowers E dissolves (its
// triangles go to the nearest other generator each); then, for every pair of adjacent cells, the
// boundary shifts by one triangle row (the faces of one cell around the pair's boundary vertices)
// in the direction that lowers E, if either does. Candidates are evaluated in parallel against the
// state at the start of a sweep; the few that lower E are then re-evaluated and applied one by one
// in a fixed order (so the result does not depend on threads), each cell taking part in at most one
// move per sweep, since a move makes the face lists built for its cells stale. Returns faces moved.
std::size_t groupMoves(GroupMoves& groups, const HollowedVoronoi::Impl& m, const GeodesicField& field,
                       const std::vector<GeodesicSource>& generators, const std::vector<uint32_t>& face_cell,
                       const std::vector<uint8_t>& cut, const PatternOptions& options) {
  const std::size_t F = face_cell.size(), n = generators.size();
  std::size_t moved = 0;
  tbb::enumerable_thread_specific<MoveScratch> scratch([F] { return MoveScratch(F); });
  tbb::enumerable_thread_specific<GroupMove> move_buffer;
  std::vector<uint8_t> touched(n, 0);

  // Dissolution.
  std::vector<uint32_t> cell_offsets(n + 1, 0), cell_faces(F);
  for (uint32_t k : face_cell) ++cell_offsets[k + 1];
  for (std::size_t k = 0; k < n; ++k) cell_offsets[k + 1] += cell_offsets[k];
  {
    std::vector<uint32_t> fill(cell_offsets.begin(), cell_offsets.end() - 1);
    for (uint32_t f = 0; f < F; ++f) cell_faces[fill[face_cell[f]]++] = f;
  }
  std::vector<uint8_t> dissolved(n, 0);
  const auto dissolution = [&](uint32_t i, GroupMove& move) {
    move.clear();
    for (uint32_t q = cell_offsets[i]; q < cell_offsets[i + 1]; ++q) {
      const uint32_t f = cell_faces[q];
      uint32_t best = kInvalid;
      double best_d2 = INFINITY;
      for (uint32_t v : m.mesh->triangles[f])
        for (uint32_t k : {field.label[v], field.second_label[v]}) {
          if (k == i || k == kNoLabel || dissolved[k]) continue;
          if (double dk = distance2(field, m, generators, f, k); dk < best_d2) best_d2 = dk, best = k;
        }
      if (best == kInvalid) return false;
      move.faces.push_back(f), move.cells.push_back(best), move.dist2.push_back(best_d2);
      move.scale += best_d2 * m.area[f];
    }
    return !move.faces.empty();
  };
  std::vector<uint8_t> promising(n, 0);
  tbb::parallel_for(tbb::blocked_range<uint32_t>(0, uint32_t(n), 16), [&](const auto& range) {
    auto& move = move_buffer.local();
    auto& s = scratch.local();
    for (uint32_t i = range.begin(); i < range.end(); ++i)
      promising[i] = dissolution(i, move) && groups.evaluate(move, s) < acceptanceThreshold(move);
  });
  {
    auto& move = move_buffer.local();
    auto& s = scratch.local();
    for (uint32_t i = 0; i < n; ++i) {
      if (!promising[i] || touched[i] || !dissolution(i, move) || groups.evaluate(move, s) >= acceptanceThreshold(move)) continue;
      groups.apply(move, s);
      dissolved[i] = touched[i] = 1;
      for (uint32_t k : move.cells) touched[k] = 1;
      moved += move.faces.size();
    }
  }

  // Boundary rows between adjacent cells.
  for (int sweep = 0; sweep < options.reassignment_passes; ++sweep) {
    std::vector<std::pair<uint64_t, uint32_t>> pair_vertices;  // (cell pair, boundary vertex)
    for (std::size_t e = 0; e < cut.size(); ++e) {
      if (!cut[e]) continue;
      const uint32_t b = m.topo.edge_face_offsets[e];
      if (m.topo.edge_face_offsets[e + 1] - b != 2) continue;
      uint32_t a = face_cell[m.topo.edge_faces[b]], c = face_cell[m.topo.edge_faces[b + 1]];
      if (a == c) continue;
      if (a > c) std::swap(a, c);
      const uint64_t key = (uint64_t(a) << 32) | c;
      pair_vertices.emplace_back(key, m.topo.edges[2 * e]);
      pair_vertices.emplace_back(key, m.topo.edges[2 * e + 1]);
    }
    tbb::parallel_sort(pair_vertices.begin(), pair_vertices.end());
    pair_vertices.erase(std::unique(pair_vertices.begin(), pair_vertices.end()), pair_vertices.end());
    std::vector<std::size_t> pair_begin;
    for (std::size_t q = 0; q < pair_vertices.size(); ++q)
      if (q == 0 || pair_vertices[q].first != pair_vertices[q - 1].first) pair_begin.push_back(q);
    pair_begin.push_back(pair_vertices.size());
    const std::size_t pairs = pair_begin.size() - 1;
    // The row of `from`'s faces around the pair's boundary vertices, moving to `to`.
    const auto row = [&](std::size_t p, uint32_t from, uint32_t to, GroupMove& move) {
      move.clear();
      for (std::size_t q = pair_begin[p]; q < pair_begin[p + 1]; ++q) {
        const uint32_t v = pair_vertices[q].second;
        for (uint32_t o = m.topo.vertex_face_offsets[v]; o < m.topo.vertex_face_offsets[v + 1]; ++o)
          if (const uint32_t f = m.topo.vertex_faces[o]; face_cell[f] == from) move.faces.push_back(f);
      }
      std::sort(move.faces.begin(), move.faces.end());
      move.faces.erase(std::unique(move.faces.begin(), move.faces.end()), move.faces.end());
      for (uint32_t f : move.faces) {
        move.cells.push_back(to), move.dist2.push_back(distance2(field, m, generators, f, to));
        move.scale += move.dist2.back() * m.area[f];
      }
      return !move.faces.empty();
    };
    const auto cellsOf = [&](std::size_t p) {
      const uint64_t key = pair_vertices[pair_begin[p]].first;
      return std::pair<uint32_t, uint32_t>{uint32_t(key >> 32), uint32_t(key)};
    };
    // Per pair: 0 = no move lowers E, 1 = a's row to c, 2 = c's row to a.
    std::vector<uint8_t> direction(pairs, 0);
    const auto bestDirection = [&](std::size_t p, GroupMove& move, MoveScratch& s) -> uint8_t {
      const auto [a, c] = cellsOf(p);
      double best = INFINITY;
      uint8_t chosen = 0;
      for (uint8_t d : {uint8_t(1), uint8_t(2)}) {
        if (!(d == 1 ? row(p, a, c, move) : row(p, c, a, move))) continue;
        const double dE = groups.evaluate(move, s);
        if (dE < acceptanceThreshold(move) && dE < best) best = dE, chosen = d;
      }
      return chosen;
    };
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, pairs, 16), [&](const auto& range) {
      auto& move = move_buffer.local();
      auto& s = scratch.local();
      for (std::size_t p = range.begin(); p < range.end(); ++p) direction[p] = bestDirection(p, move, s);
    });
    std::fill(touched.begin(), touched.end(), 0);
    std::size_t sweep_moved = 0;
    auto& move = move_buffer.local();
    auto& s = scratch.local();
    for (std::size_t p = 0; p < pairs; ++p) {
      const auto [a, c] = cellsOf(p);
      if (!direction[p] || touched[a] || touched[c]) continue;
      const uint8_t d = bestDirection(p, move, s);  // again: earlier moves of this sweep may have changed E nearby
      if (!d) continue;
      d == 1 ? row(p, a, c, move) : row(p, c, a, move);
      groups.apply(move, s);
      sweep_moved += move.faces.size();
      touched[a] = touched[c] = 1;
    }
    moved += sweep_moved;
    if (!sweep_moved) break;
  }
  return moved;
}

// n random generators on distinct triangles. With candidates = 1 they are area-uniform; with k > 1
// each is the farthest from those already placed among k area-uniform candidates (Mitchell's
// best-candidate sampling): still random, but without the clumps of uniform sampling that start the
// Lloyd iteration with tiny, non-hollowable cells (removed at once) and many defects to anneal.
std::vector<GeodesicSource> initialGenerators(const HollowedVoronoi::Impl& m, std::size_t n, int candidates, uint64_t seed) {
  const std::size_t F = m.area.size();
  std::vector<double> cumulative(F);
  double total = 0;
  for (std::size_t f = 0; f < F; ++f) cumulative[f] = total += m.area[f];
  std::mt19937_64 rng(seed);
  const auto randomFace = [&] {
    const double u = unitInterval(rng) * total;
    return uint32_t(std::min<std::size_t>(std::upper_bound(cumulative.begin(), cumulative.end(), u) - cumulative.begin(), F - 1));
  };
  // Nearest placed generator through a hash grid of the expected spacing; farther than two grid
  // cells counts as two cells (far enough that the candidate wins on other grounds).
  const double spacing = std::sqrt(total / double(n));
  const auto key = [&](const Eigen::Vector3d& p) {
    const Eigen::Array3i c = (p / spacing).array().floor().cast<int>();
    return std::array<int, 3>{c.x(), c.y(), c.z()};
  };
  struct KeyHash {
    std::size_t operator()(const std::array<int, 3>& k) const {
      return std::size_t(k[0]) * 73856093u ^ std::size_t(k[1]) * 19349663u ^ std::size_t(k[2]) * 83492791u;
    }
  };
  std::unordered_map<std::array<int, 3>, std::vector<uint32_t>, KeyHash> grid;
  std::vector<GeodesicSource> generators;
  std::vector<uint8_t> taken(F, 0);
  const auto nearest = [&](const Eigen::Vector3d& p) {
    const auto c = key(p);
    double best = 2 * spacing;
    for (int dx = -2; dx <= 2; ++dx)
      for (int dy = -2; dy <= 2; ++dy)
        for (int dz = -2; dz <= 2; ++dz)
          if (auto it = grid.find({c[0] + dx, c[1] + dy, c[2] + dz}); it != grid.end())
            for (uint32_t g : it->second) best = std::min(best, (generators[g].point - p).norm());
    return best;
  };
  while (generators.size() < n) {
    uint32_t chosen = kInvalid;
    double chosen_distance = -1;
    for (int k = 0; k < std::max(1, candidates); ++k) {
      const uint32_t f = randomFace();
      if (taken[f]) continue;
      const double d = candidates > 1 ? nearest(m.centroid[f]) : 0.0;
      if (d > chosen_distance) chosen_distance = d, chosen = f;
    }
    if (chosen == kInvalid) continue;
    taken[chosen] = 1;
    grid[key(m.centroid[chosen])].push_back(uint32_t(generators.size()));
    generators.push_back({chosen, m.centroid[chosen]});
  }
  return generators;
}


// Each target point projected onto the nearest point of its own cell's triangles (fallback[k] for a
// cell without triangles).
std::vector<GeodesicSource> projectOntoCells(const mesh::TriangleMesh& mesh, const std::vector<uint32_t>& face_cell,
                                             const std::vector<Eigen::Vector3d>& target,
                                             const std::vector<GeodesicSource>& fallback) {
  std::vector<GeodesicSource> projected = fallback;
  std::vector<double> best_distance(target.size(), INFINITY);
  for (std::size_t f = 0; f < face_cell.size(); ++f) {
    const uint32_t k = face_cell[f];
    const auto& tri = mesh.triangles[f];
    const Eigen::Vector3d q = closestPointOnTriangle(target[k], mesh.positions[tri[0]], mesh.positions[tri[1]], mesh.positions[tri[2]]);
    if (double d = (q - target[k]).squaredNorm(); d < best_distance[k]) {
      best_distance[k] = d;
      projected[k] = {uint32_t(f), q};
    }
  }
  return projected;
}

}  // namespace

struct PatternOptimizer::Impl {
  const mesh::TriangleMesh& mesh;
  std::vector<double> C, rho;
  double band_width_mm;
  gpu::Backend backend;
  HollowedVoronoi hvt;
  GeodesicVoronoiSolver solver;
  std::vector<double> face_C, face_rho;
  std::optional<EnergyReassignment> reassignment;

  Impl(const mesh::TriangleMesh& m, const std::vector<double>& c, const std::vector<double>& r, double width, gpu::Backend b)
      : mesh(m), C(c), rho(r), band_width_mm(width), backend(b), hvt(m, width), solver(m, {.backend = b}) {
    const std::size_t F = mesh.faceCount();
    face_C.resize(F);
    face_rho.resize(F);
    for (std::size_t f = 0; f < F; ++f) {
      const auto& t = mesh.triangles[f];
      face_C[f] = (C[t[0]] + C[t[1]] + C[t[2]]) / 3.0;
      face_rho[f] = (rho[t[0]] + rho[t[1]] + rho[t[2]]) / 3.0;
    }
    reassignment.emplace(hvt, face_C, face_rho, backend);
  }
};

namespace {
const mesh::TriangleMesh& checkedInputs(const mesh::TriangleMesh& mesh, const std::vector<double>& C, const std::vector<double>& rho) {
  const std::size_t V = mesh.vertexCount();
  if (C.size() != V || rho.size() != V)
    throw InputError("pattern: C has " + std::to_string(C.size()) + " and rho " + std::to_string(rho.size()) + " values for " +
                     std::to_string(V) + " vertices");
  return mesh;
}
}  // namespace

PatternOptimizer::PatternOptimizer(const mesh::TriangleMesh& mesh, const std::vector<double>& C, const std::vector<double>& rho,
                                   double band_width_mm, gpu::Backend backend)
    : impl_(std::make_unique<Impl>(checkedInputs(mesh, C, rho), C, rho, band_width_mm, backend)) {}
PatternOptimizer::~PatternOptimizer() = default;
const mesh::TriangleMesh& PatternOptimizer::mesh() const { return impl_->mesh; }
double PatternOptimizer::bandWidth() const { return impl_->band_width_mm; }

PatternResult optimizePattern(const mesh::TriangleMesh& mesh, const std::vector<double>& C, const std::vector<double>& rho,
                              const PatternOptions& options) {
  PatternOptimizer optimizer(mesh, C, rho, options.band_width_mm, options.backend);
  return optimizer.run(options);
}

void validate(const PatternOptions& o, std::string_view path) {
  check::atLeast((long long)std::min<std::size_t>(o.initial_cells, std::size_t(1) << 62), 1, path, "initial_cells");
  check::positive(o.band_width_mm, path, "band_width_mm");
  check::nonNegative(o.lambda, path, "lambda");
  check::atLeast(o.initial_candidates, 1, path, "initial_candidates");
  check::atLeast(o.max_iterations, 1, path, "max_iterations");
  check::atLeast(o.max_backtracks, 0, path, "max_backtracks");
  check::nonNegative(o.move_tolerance_mm, path, "move_tolerance_mm");
  check::atLeast(o.stagnation_iterations, 0, path, "stagnation_iterations");
  check::nonNegative(o.energy_tolerance, path, "energy_tolerance");
  check::atLeast(o.reassignment_passes, 0, path, "reassignment_passes");
  check::atLeast(o.min_owned_neighbors, 0, path, "min_owned_neighbors");
}

void validateFit(const PatternOptions& o, const mesh::TriangleMesh& surface, std::string_view path,
                 const PatternFieldNames& names) {
  const std::size_t F = surface.faceCount();
  if (o.initial_cells * 4 > F)
    throw InputError(check::fieldPath(path, names.cells) + " = " + std::to_string(o.initial_cells) + " must be at most " +
                     std::to_string(F / 4) + " (" + std::to_string(F) + " triangles, 4 per cell)");
  const double area = mesh::totalArea(surface);
  const double cell_mm = std::sqrt(area / double(std::max<std::size_t>(o.initial_cells, 1)));
  if (2 * o.band_width_mm >= cell_mm)
    throw InputError(check::fieldPath(path, names.band_width) + " = " + formatNumber(o.band_width_mm) + " is too large for " +
                     std::to_string(o.initial_cells) + " cells on " + formatNumber(area) + " mm^2: cells are about " +
                     formatNumber(cell_mm) + " mm across, so 2 r must stay below that");
}

PatternResult PatternOptimizer::run(const PatternOptions& options) {
  validate(options, "PatternOptions");
  const mesh::TriangleMesh& mesh = impl_->mesh;
  const std::vector<double>& C = impl_->C;
  const std::vector<double>& rho = impl_->rho;
  const std::size_t F = mesh.faceCount();
  if (options.band_width_mm != impl_->band_width_mm || options.backend != impl_->backend)
    throw InputError("pattern: band_width_mm = " + std::to_string(options.band_width_mm) +
                     " and the backend must be those the optimizer was prepared for (band_width_mm = " +
                     std::to_string(impl_->band_width_mm) + ")");
  if (options.initial_cells < 1 || options.initial_cells * 4 > F)
    throw InputError("pattern: " + std::to_string(options.initial_cells) + " cells need at least 4 triangles each; the mesh has " +
                     std::to_string(F));
  if (!(options.lambda >= 0)) throw InputError("pattern: lambda = " + std::to_string(options.lambda) + " must be >= 0");
  const HollowedVoronoi& hvt = impl_->hvt;
  const auto& m = hvt.impl();
  GeodesicVoronoiSolver& solver = impl_->solver;

  // Step 0: n generators on distinct triangles, random from the seed (see initialGenerators).
  std::vector<GeodesicSource> generators = initialGenerators(m, options.initial_cells, options.initial_candidates, options.seed);

  PatternResult result;
  result.cells_start = generators.size();
  const std::vector<double>& face_C = impl_->face_C;
  const std::vector<double>& face_rho = impl_->face_rho;
  EnergyReassignment& reassignment = *impl_->reassignment;

  // Step 1 runs once: the geodesic Voronoi membership of the initial generators. Later iterations
  // go back to step 2 (as in the paper): cells then change only by energy-driven reassignment and by
  // the removal of cells, whose triangles join the nearest remaining generator.
  std::vector<uint32_t> face_cell;
  std::vector<uint32_t> remap;  // old cell index -> new, kInvalid for a removed cell
  int backtracks = 0;           // consecutive retries of the current iteration
  struct {
    int iteration = 0;
    Tessellation tessellation;
    PatternEnergies energies;
  } best;
  best.energies.E = INFINITY;
  for (int attempt = 1; attempt <= options.max_iterations; ++attempt) {
    reportProgress(options.progress, "pattern", double(attempt - 1) / options.max_iterations);
    // Geodesic distances from the current generators (and, for step 1 and removed cells, membership).
    Timer start;
    GeodesicField field = solver.solvePoints(generators);
    result.backend = field.backend;
    result.membership_gpu_ms += field.gpu_ms;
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
    result.membership_ms += start.milliseconds();

    // Step 2: energy-driven reassignment of cell-boundary triangles to a neighbouring cell. The band
    // is kept as a count of cut edges within r of each face, so a move's change of E_T is exact.
    // Single triangles move in parallel by colour classes (kernel 2), then groups (groupMoves).
    start = Timer();
    ReassignmentState state = reassignment.initialState(field, generators, t.face_cell);
    std::vector<double> d2(state.d2.begin(), state.d2.end());
    if (result.history.empty()) {  // the starting tessellation, as record 0
      t.face_band.resize(F);
      for (std::size_t f = 0; f < F; ++f) t.face_band[f] = state.cut_count[f] > 0;
      result.history.push_back({0, generators.size(), hvt.energies(t, d2, C, rho, options.lambda), 0, 0, 0});
    }
    std::size_t reassigned = reassignment.run(field, generators, options.lambda, options.reassignment_passes, state,
                                              options.min_owned_neighbors);
    result.reassignment_gpu_ms += reassignment.lastGpuMilliseconds();
    t.face_cell = std::move(state.face_cell);
    d2.assign(state.d2.begin(), state.d2.end());
    std::vector<uint8_t> cut = std::move(state.cut);
    std::vector<uint32_t> cut_count = std::move(state.cut_count);
    result.single_moves_ms += start.milliseconds();
    if (options.group_moves) {
      GroupMoves groups(m, face_C, face_rho, options.lambda, t.face_cell, d2, cut, cut_count);
      reassigned += groupMoves(groups, m, field, generators, t.face_cell, cut, options);
    }
    t.face_band.resize(F);
    for (std::size_t f = 0; f < F; ++f) t.face_band[f] = cut_count[f] > 0;
    const PatternEnergies energies = hvt.energies(t, d2, C, rho, options.lambda);
    result.reassignment_ms += start.milliseconds();

    // Step 3: generators to the rho-weighted centroids of their cells (Eq. 5), projected back onto
    // the nearest point of the cell's own triangles.
    start = Timer();
    const std::size_t n = generators.size();
    std::vector<Eigen::Vector3d> weighted(n, Eigen::Vector3d::Zero());
    std::vector<double> mass(n, 0.0);
    for (std::size_t f = 0; f < F; ++f) {
      const uint32_t k = t.face_cell[f];
      weighted[k] += face_rho[f] * m.area[f] * m.centroid[f];
      mass[k] += face_rho[f] * m.area[f];
    }
    std::vector<Eigen::Vector3d> target(n);
    for (std::size_t k = 0; k < n; ++k) target[k] = mass[k] > 0 ? Eigen::Vector3d(weighted[k] / mass[k]) : generators[k].point;
    const std::vector<GeodesicSource> moved_generators = projectOntoCells(mesh, t.face_cell, target, generators);
    result.centroid_ms += start.milliseconds();

    // Step 4: cells that cannot be hollowed or that lost all their triangles are removed with their
    // generators. A cell can be hollowed when some point of it is at least r from its boundary, judged
    // on the vertices' geodesic distance to the cell boundary -- the field the band surface P is cut
    // from, so every cell that stays has a hole in P.
    start = Timer();
    const std::vector<float> boundary_distance = cellBoundaryDistance(solver, mesh, t.face_cell);
    std::vector<uint8_t> hollowable(n, 0);
    for (std::size_t f = 0; f < F; ++f) {
      const auto& tri = mesh.triangles[f];
      for (uint32_t v : tri)
        if (boundary_distance[v] >= options.band_width_mm) hollowable[t.face_cell[f]] = 1;
    }
    std::vector<GeodesicSource> next;
    double max_move = 0;
    std::size_t removed = 0, non_hollowable = 0;
    remap.assign(n, kInvalid);
    for (std::size_t k = 0; k < n; ++k) {
      if (mass[k] <= 0 || !hollowable[k]) {
        ++removed;
        non_hollowable += mass[k] > 0;
        continue;
      }
      max_move = std::max(max_move, (moved_generators[k].point - generators[k].point).norm());
      remap[k] = uint32_t(next.size());
      next.push_back(moved_generators[k]);
    }
    face_cell = t.face_cell;
    result.removal_ms += start.milliseconds();
    if (next.empty()) throw InputError("pattern: every cell was removed as too small to be hollowed; use fewer cells or a smaller r");

    // Step 5 on a discrete mesh: the centroid step minimizes the straight-line energy of a fixed
    // partition, E is measured with geodesic distances, so a step can raise E (and Lloyd can fall
    // into a 2-cycle). When E rose although the previous iteration removed no cell, the iteration is
    // discarded and retried from the previous state with the generators moved half as far (up to
    // max_backtracks times); then the previous state, the lowest E reached, is the result.
    if (result.iterations > 0 && result.history.back().removed_cells == 0 && energies.E > result.energies.E) {
      if (backtracks >= options.max_backtracks) {
        result.converged = true;
        result.stop_reason = "energy stopped decreasing";
        break;
      }
      ++backtracks, ++result.backtracks;
      const auto& previous = result.tessellation;
      std::vector<Eigen::Vector3d> halfway(previous.generators.size());
      for (std::size_t k = 0; k < halfway.size(); ++k) halfway[k] = 0.5 * (previous.generators[k].point + generators[k].point);
      generators = projectOntoCells(mesh, previous.face_cell, halfway, previous.generators);
      face_cell = previous.face_cell;
      remap.resize(generators.size());
      std::iota(remap.begin(), remap.end(), 0u);
      continue;
    }
    backtracks = 0;
    result.history.push_back({++result.iterations, next.size(), energies, reassigned, removed, max_move});
    result.tessellation = t;
    result.energies = energies;
    // The result is the lowest-E state whose cells can all be hollowed (empty ones do no harm).
    if (non_hollowable == 0 && energies.E < best.energies.E) best = {result.iterations, t, energies};
    // Step 5: stop when no generator moved (and none was removed), or when E stagnates: removing
    // non-hollowable cells raises E, and with C < 0 cells shrink, are removed and regrow, so E and
    // the generators can keep moving without getting anywhere.
    generators = std::move(next);
    if (removed == 0 && max_move <= options.move_tolerance_mm) {
      result.converged = true;
      result.stop_reason = "no generator moved";
      break;
    }
    const int window = options.stagnation_iterations;
    if (window > 0 && result.iterations > window) {
      double before = INFINITY, recent = INFINITY;
      for (std::size_t k = 0; k < result.history.size(); ++k)
        (int(k) > result.iterations - window ? recent : before) =
            std::min(int(k) > result.iterations - window ? recent : before, result.history[k].energies.E);
      if (recent > before - options.energy_tolerance * std::abs(before)) {
        result.converged = true;
        result.stop_reason = "energy stagnated";
        break;
      }
    }
  }
  if (result.stop_reason.empty()) result.stop_reason = "iteration cap";
  // The result is the lowest-E tessellation reached (usually the last).
  if (best.iteration > 0 && best.iteration != result.iterations) {
    result.tessellation = std::move(best.tessellation);
    result.energies = best.energies;
  }
  result.result_iteration = best.iteration > 0 ? best.iteration : result.iterations;
  // The tessellation of the last iteration (its face_cell indexes its own generators); cells that
  // lost every triangle to their neighbours are not counted.
  std::vector<uint8_t> used(result.tessellation.generators.size(), 0);
  for (uint32_t k : result.tessellation.face_cell) used[k] = 1;
  result.cells_end = std::size_t(std::count(used.begin(), used.end(), uint8_t(1)));
  reportProgress(options.progress, "pattern", 1.0);
  return result;
}

}  // namespace castforge::pattern
