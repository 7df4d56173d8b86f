#include "outer/hollowing.h"

#include <tbb/parallel_for.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <bit>
#include <chrono>
#include <cmath>
#include <limits>
#include <numbers>
#include <unordered_map>

#include "core/checks.h"
#include "core/error.h"
#include "mesh/cgal_bridge.h"
#include "mesh/closest_point.h"
#include "mesh/mesh_repair.h"
#include "mesh/mesh_topology.h"

namespace castforge::outer {

void validate(const HollowingOptions& o, std::string_view path) {
  check::positive(o.border_mm, path, "border_mm");
  check::positive(o.min_hole_mm, path, "min_hole_mm");
  check::positive(o.sample_spacing_mm, path, "sample_spacing_mm");
  check::positive(o.border_piece_mm, path, "border_piece_mm");
  check::nonNegative(o.keep_out_mm, path, "keep_out_mm");
}

std::vector<Eigen::Vector2d> closedCubicBSpline(const std::vector<Eigen::Vector2d>& control, double spacing_mm,
                                                std::vector<double>* curvature) {
  const std::size_t m = control.size();
  std::vector<Eigen::Vector2d> out;
  if (curvature) curvature->clear();
  if (m < 3) return out;
  for (std::size_t k = 0; k < m; ++k) {
    const Eigen::Vector2d& P0 = control[(k + m - 1) % m];
    const Eigen::Vector2d& P1 = control[k];
    const Eigen::Vector2d& P2 = control[(k + 1) % m];
    const Eigen::Vector2d& P3 = control[(k + 2) % m];
    // Enough samples for the spacing and for at most about 5 degrees of turning between samples (a
    // segment next to a short control edge turns through most of the polygon's corner).
    const Eigen::Vector2d t0 = P2 - P0, t1 = P3 - P1;
    const double turn = std::atan2(std::abs(t0.x() * t1.y() - t0.y() * t1.x()), t0.dot(t1));
    const int samples = std::max({4, int(std::ceil((P2 - P1).norm() / spacing_mm)), int(std::ceil(turn / (5 * std::numbers::pi / 180)))});
    for (int s = 0; s < samples; ++s) {
      const double t = double(s) / samples, u = 1 - t;
      out.push_back((u * u * u * P0 + (3 * t * t * t - 6 * t * t + 4) * P1 + (-3 * t * t * t + 3 * t * t + 3 * t + 1) * P2 +
                     t * t * t * P3) /
                    6);
      if (curvature) {
        const Eigen::Vector2d d1 = (-3 * u * u * P0 + (9 * t * t - 12 * t) * P1 + (-9 * t * t + 6 * t + 3) * P2 + 3 * t * t * P3) / 6;
        const Eigen::Vector2d d2 = (6 * u * P0 + (18 * t - 12) * P1 + (-18 * t + 6) * P2 + 6 * t * P3) / 6;
        const double speed = d1.norm();
        curvature->push_back(speed > 0 ? std::abs(d1.x() * d2.y() - d1.y() * d2.x()) / (speed * speed * speed)
                                       : std::numeric_limits<double>::infinity());
      }
    }
  }
  return out;
}

namespace {

struct VertexKey {
  uint32_t kind, a, b, c;
  bool operator==(const VertexKey&) const = default;
};
struct VertexKeyHash {
  std::size_t operator()(const VertexKey& k) const {
    uint64_t h = k.kind;
    h = h * 0x9E3779B97F4A7C15ull ^ k.a;
    h = h * 0x9E3779B97F4A7C15ull ^ k.b;
    h = h * 0x9E3779B97F4A7C15ull ^ k.c;
    return std::size_t(h ^ (h >> 29));
  }
};
VertexKey keyOf(const RvdVertex& v) { return {v.kind, v.a, v.b, v.c}; }

struct BorderPoint {
  Eigen::Vector3d position;
  uint32_t label;  // of the edge leaving this point
};

/// The border loops of one cell: its pieces' edges that are bisectors or surface boundary, chained.
std::vector<std::vector<BorderPoint>> borderLoops(const RestrictedVoronoiDiagram& d, uint32_t site) {
  struct Edge {
    VertexKey from, to;
    Eigen::Vector3d p, q;
    uint32_t label;
  };
  std::vector<Edge> edges;
  for (uint32_t index : d.cell_pieces[site]) {
    const RvdPiece& piece = d.pieces[index];
    const std::size_t V = piece.vertices.size();
    for (std::size_t k = 0; k < V; ++k) {
      if (piece.edge_label[k] == kTriangleEdge) continue;
      const RvdVertex &a = piece.vertices[k], &b = piece.vertices[(k + 1) % V];
      if (keyOf(a) == keyOf(b)) continue;
      edges.push_back({keyOf(a), keyOf(b), a.position, b.position, piece.edge_label[k]});
    }
  }
  std::unordered_multimap<VertexKey, std::size_t, VertexKeyHash> starting;
  for (std::size_t e = 0; e < edges.size(); ++e) starting.emplace(edges[e].from, e);
  std::vector<char> used(edges.size(), 0);
  std::vector<std::vector<BorderPoint>> loops;
  for (std::size_t first = 0; first < edges.size(); ++first) {
    if (used[first]) continue;
    std::vector<BorderPoint> loop;
    std::size_t e = first;
    while (!used[e]) {
      used[e] = 1;
      loop.push_back({edges[e].p, edges[e].label});
      std::size_t next = edges.size();
      auto [lo, hi] = starting.equal_range(edges[e].to);
      for (auto it = lo; it != hi; ++it)
        if (!used[it->second]) {
          next = it->second;
          break;
        }
      if (next == edges.size()) break;  // open chain (a degenerate configuration): keep what it has
      e = next;
    }
    if (loop.size() >= 2) loops.push_back(std::move(loop));
  }
  return loops;
}

struct HalfPlane {
  Eigen::Vector2d normal;  // unit, pointing out of the allowed side
  double offset;           // allowed: normal . p <= offset
};

std::vector<Eigen::Vector2d> clip(std::vector<Eigen::Vector2d> polygon, const HalfPlane& h) {
  std::vector<Eigen::Vector2d> out;
  const std::size_t n = polygon.size();
  for (std::size_t i = 0; i < n; ++i) {
    const Eigen::Vector2d &P = polygon[i], &Q = polygon[(i + 1) % n];
    const double fp = h.normal.dot(P) - h.offset, fq = h.normal.dot(Q) - h.offset;
    if (fp <= 0) out.push_back(P);
    if ((fp < 0 && fq > 0) || (fp > 0 && fq < 0)) out.push_back(P + fp / (fp - fq) * (Q - P));
  }
  return out;
}

double polygonArea(const std::vector<Eigen::Vector2d>& p) {
  double a = 0;
  for (std::size_t i = 0; i < p.size(); ++i) {
    const auto &u = p[i], &v = p[(i + 1) % p.size()];
    a += u.x() * v.y() - u.y() * v.x();
  }
  return 0.5 * a;
}

double segmentDistance(const Eigen::Vector3d& x, const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  const Eigen::Vector3d ab = b - a;
  const double len2 = ab.squaredNorm();
  const double t = len2 > 0 ? std::clamp((x - a).dot(ab) / len2, 0.0, 1.0) : 0.0;
  return (a + t * ab - x).norm();
}

/// A hole's curve as the convex polygon of its samples: edge lines (outward unit normal, offset).
struct HoleShape {
  Eigen::Vector3d origin, u, w, n;
  std::vector<Eigen::Vector2d> samples;
  std::vector<HalfPlane> edges;
  Eigen::Vector2d project(const Eigen::Vector3d& x) const { return {(x - origin).dot(u), (x - origin).dot(w)}; }
  double signedDistance(const Eigen::Vector2d& p) const {
    double f = -std::numeric_limits<double>::infinity();
    for (const auto& e : edges) f = std::max(f, e.normal.dot(p) - e.offset);
    return f;
  }
  /// The parameter in [0, 1] where the segment from inside point a to outside point b leaves the polygon.
  double exit(const Eigen::Vector2d& a, const Eigen::Vector2d& b) const {
    double t = 1;
    const Eigen::Vector2d d = b - a;
    for (const auto& e : edges) {
      const double along = e.normal.dot(d);
      if (along > 0) t = std::min(t, (e.offset - e.normal.dot(a)) / along);
    }
    return std::clamp(t, 0.0, 1.0);
  }
};

}  // namespace

HollowedSurface hollowCells(const mesh::TriangleMesh& surface, std::span<const double> density,
                            const RestrictedVoronoiDiagram& d, std::span<const Eigen::Vector3d> sites,
                            const HollowingOptions& o) {
  validate(o, "hollowing");
  const auto start = std::chrono::steady_clock::now();
  const std::size_t n = sites.size(), V = surface.vertexCount();
  if (density.size() != V) throw InputError("hollowing: density has " + std::to_string(density.size()) + " values for " +
                                            std::to_string(V) + " vertices");
  if (d.cell_pieces.size() != n) throw InputError("hollowing: the diagram is not of these sites");
  const mesh::MeshTopology topo = mesh::buildTopology(surface);
  const mesh::ClosestPoint onto(surface);
  HollowedSurface out;
  out.cells.resize(n);
  std::vector<HoleShape> shapes(n);

  tbb::parallel_for(std::size_t(0), n, [&](std::size_t i) {
    CellHole& cell = out.cells[i];
    cell.site = uint32_t(i);
    const Eigen::Vector3d s = sites[i];
    Eigen::Vector3d normal = Eigen::Vector3d::Zero();
    for (uint32_t p : d.cell_pieces[i]) {
      const RvdPiece& piece = d.pieces[p];
      for (std::size_t k = 1; k + 1 < piece.vertices.size(); ++k)
        normal += (piece.vertices[k].position - piece.vertices[0].position)
                      .cross(piece.vertices[k + 1].position - piece.vertices[0].position);
    }
    if (normal.norm() == 0) {
      cell.solid_reason = "empty cell";
      return;
    }
    normal.normalize();
    cell.normal = normal;
    const std::vector<std::vector<BorderPoint>> loops = borderLoops(d, uint32_t(i));
    if (loops.empty()) {
      cell.solid_reason = "no border";
      return;
    }
    HoleShape& shape = shapes[i];
    shape.origin = s;
    shape.n = normal;
    shape.u = normal.unitOrthogonal();
    shape.w = normal.cross(shape.u);
    double reach = 0;
    std::vector<HalfPlane> planes;
    auto addPieces = [&](const std::vector<Eigen::Vector3d>& points, bool closed, double offset_mm) {
      // Cut into chords of at most border_piece_mm; each chord's half-plane lies offset_mm inside
      // the farthest-in of the points it covers.
      std::vector<Eigen::Vector2d> p2;
      for (const auto& x : points) p2.push_back(shape.project(x));
      if (closed && !p2.empty()) p2.push_back(p2.front());
      std::size_t begin = 0;
      while (begin + 1 < p2.size()) {
        std::size_t end = begin + 1;
        double length = (p2[end] - p2[begin]).norm();
        while (end + 1 < p2.size() && length + (p2[end + 1] - p2[end]).norm() <= o.border_piece_mm) {
          length += (p2[end + 1] - p2[end]).norm();
          ++end;
        }
        const Eigen::Vector2d chord = p2[end] - p2[begin];
        const Eigen::Vector2d mid = 0.5 * (p2[begin] + p2[end]);
        Eigen::Vector2d nu = chord.norm() > 1e-9 ? Eigen::Vector2d(chord.y(), -chord.x()).normalized()
                                                 : (mid.norm() > 1e-12 ? Eigen::Vector2d(mid.normalized()) : Eigen::Vector2d(1, 0));
        if (nu.dot(mid) < 0) nu = -nu;  // pointing away from the site (the origin)
        double lowest = std::numeric_limits<double>::infinity();
        for (std::size_t k = begin; k <= end; ++k) lowest = std::min(lowest, nu.dot(p2[k]));
        planes.push_back({nu, lowest - offset_mm});
        begin = end;
      }
    };
    for (const auto& loop : loops) {
      std::vector<Eigen::Vector3d> points;
      for (std::size_t k = 0; k < loop.size(); ++k) {
        points.push_back(loop[k].position);
        reach = std::max(reach, (loop[k].position - s).norm());
        if (loop[k].label != loop[(k + loop.size() - 1) % loop.size()].label) ++cell.voronoi_vertices;
      }
      cell.border.push_back(points);
      // Break the loop at its corners so that no chord spans two border pieces of different neighbours.
      std::size_t first_corner = 0;
      for (std::size_t k = 0; k < loop.size(); ++k)
        if (loop[k].label != loop[(k + loop.size() - 1) % loop.size()].label) {
          first_corner = k;
          break;
        }
      // Runs of edges with one label (one neighbour's bisector, or the surface's boundary).
      const std::size_t L = loop.size();
      std::vector<Eigen::Vector3d> run = {loop[first_corner].position};
      for (std::size_t step = 0; step < L; ++step) {
        const std::size_t k = (first_corner + step) % L, next = (k + 1) % L;
        run.push_back(loop[next].position);
        if (step + 1 == L || loop[next].label != loop[k].label) {
          addPieces(run, false, o.border_mm);
          run.assign(1, loop[next].position);
        }
      }
    }
    // Keep-out lines near the cell.
    for (const auto& line : o.keep_out_lines) {
      std::vector<Eigen::Vector3d> near;
      for (const auto& x : line) {
        const double dist = (x - s).norm();
        if (dist < reach + o.keep_out_mm && (x - s).dot(normal) > -reach) {
          near.push_back(x);
        } else if (near.size() >= 1) {
          addPieces(near, false, o.keep_out_mm);
          near.clear();
        }
      }
      if (!near.empty()) addPieces(near, false, o.keep_out_mm);
    }
    const double R = 2 * reach + 1;
    std::vector<Eigen::Vector2d> polygon = {{-R, -R}, {R, -R}, {R, R}, {-R, R}};
    for (const HalfPlane& h : planes) {
      polygon = clip(std::move(polygon), h);
      if (polygon.size() < 3) break;
    }
    std::vector<Eigen::Vector2d> control;
    for (const auto& p : polygon)
      if (control.empty() || (p - control.back()).norm() > 0.05) control.push_back(p);
    while (control.size() >= 2 && (control.front() - control.back()).norm() <= 0.05) control.pop_back();
    if (control.size() < 3 || polygonArea(control) <= 0) {
      cell.solid_reason = "shrunk polygon empty";
      return;
    }
    for (const auto& c : control) cell.control_points.push_back(s + c.x() * shape.u + c.y() * shape.w);
    std::vector<double> kappa;
    shape.samples = closedCubicBSpline(control, o.sample_spacing_mm, &kappa);
    const std::size_t m = shape.samples.size();
    for (std::size_t k = 0; k < m; ++k) {
      const Eigen::Vector2d& a = shape.samples[k];
      const Eigen::Vector2d& b = shape.samples[(k + 1) % m];
      const Eigen::Vector2d edge = b - a;
      if (edge.norm() < 1e-12) continue;
      const Eigen::Vector2d nu = Eigen::Vector2d(edge.y(), -edge.x()).normalized();  // outward for CCW
      shape.edges.push_back({nu, nu.dot(a)});
    }
    double width = std::numeric_limits<double>::infinity();
    for (const auto& e : shape.edges) {
      double farthest = 0;
      for (const auto& p : shape.samples) farthest = std::max(farthest, e.offset - e.normal.dot(p));
      width = std::min(width, farthest);
    }
    for (std::size_t k = 0; k < m; ++k) {
      const Eigen::Vector2d& prev = shape.samples[(k + m - 1) % m];
      const Eigen::Vector2d& here = shape.samples[k];
      const Eigen::Vector2d& next = shape.samples[(k + 1) % m];
      const Eigen::Vector2d e1 = here - prev, e2 = next - here;
      const double turn = std::atan2(std::abs(e1.x() * e2.y() - e1.y() * e2.x()), e1.dot(e2)) * 180 / std::numbers::pi;
      const double k_max = std::max({kappa[(k + m - 1) % m], kappa[k], kappa[(k + 1) % m]});
      const double allowed = 1.25 * k_max * 0.5 * (e1.norm() + e2.norm()) * 180 / std::numbers::pi + 0.1;
      cell.max_turn_deg = std::max(cell.max_turn_deg, turn);
      if (turn > allowed) ++cell.sharp_samples;
    }
    if (width < o.min_hole_mm) {
      cell.solid_reason = "hole " + std::to_string(width) + " mm wide (min_hole_mm " + std::to_string(o.min_hole_mm) + ")";
      shape.edges.clear();
      return;
    }
    cell.width_mm = width;
    cell.hole_area_mm2 = polygonArea(shape.samples);
    for (const auto& p : shape.samples) {
      const Eigen::Vector3d x = s + p.x() * shape.u + p.y() * shape.w;
      const auto hit = onto.closest(x);
      cell.curve.push_back(hit.point);
      cell.lift_mm = std::max(cell.lift_mm, hit.distance_mm);
    }
    cell.hollowed = true;
  });

  // Each vertex's cell (its nearest site) and signed distance to that cell's curve.
  const std::vector<Eigen::Vector3d> site_points(sites.begin(), sites.end());
  const std::vector<uint32_t> vertex_cell = mesh::detail::cgalNearestPoints(site_points, surface.positions);
  std::vector<double> f(V, 1.0);
  tbb::parallel_for(std::size_t(0), V, [&](std::size_t v) {
    const uint32_t i = vertex_cell[v];
    if (!out.cells[i].hollowed) return;
    const Eigen::Vector3d vn(topo.vertex_normals[3 * v], topo.vertex_normals[3 * v + 1], topo.vertex_normals[3 * v + 2]);
    if (vn.dot(shapes[i].n) < 0.3) return;  // a fold turned away from the cell: never inside its hole
    f[v] = shapes[i].signedDistance(shapes[i].project(surface.positions[v]));
  });
  auto inside = [&](uint32_t v) { return f[v] < 0; };

  mesh::TriangleMesh& h = out.surface;
  h.positions = surface.positions;
  std::vector<double> rho(density.begin(), density.end());
  std::vector<double> cell_of(V);
  for (std::size_t v = 0; v < V; ++v) cell_of[v] = vertex_cell[v];
  std::unordered_map<uint64_t, uint32_t> crossing;
  std::vector<uint32_t> crossing_hole;  // per new vertex (index - V)
  auto cut = [&](uint32_t a, uint32_t b) -> uint32_t {  // a inside, b outside
    const uint64_t key = (uint64_t(std::min(a, b)) << 32) | std::max(a, b);
    auto it = crossing.find(key);
    if (it != crossing.end()) return it->second;
    const HoleShape& shape = shapes[vertex_cell[a]];
    const double t = shape.exit(shape.project(surface.positions[a]), shape.project(surface.positions[b]));
    const uint32_t index = uint32_t(h.positions.size());
    h.positions.push_back(surface.positions[a] + t * (surface.positions[b] - surface.positions[a]));
    rho.push_back(density[a] + t * (density[b] - density[a]));
    cell_of.push_back(vertex_cell[a]);
    crossing_hole.push_back(vertex_cell[a]);
    crossing.emplace(key, index);
    return index;
  };
  std::vector<double> face_cell;
  for (std::size_t face = 0; face < surface.faceCount(); ++face) {
    const auto& t = surface.triangles[face];
    const int count = int(inside(t[0])) + int(inside(t[1])) + int(inside(t[2]));
    const double fc = d.face_site.empty() ? vertex_cell[t[0]] : d.face_site[face];
    if (count == 0) {
      h.triangles.push_back(t);
      face_cell.push_back(fc);
      continue;
    }
    if (count == 3) continue;
    // Rotate so that corner 0 is the odd one out (the single inside or the single outside corner).
    int odd = 0;
    for (int k = 0; k < 3; ++k)
      if ((count == 1) == inside(t[k])) odd = k;
    const uint32_t a = t[odd], b = t[(odd + 1) % 3], c = t[(odd + 2) % 3];
    if (count == 1) {  // a inside: keep the quad b, c, X(ca), X(ab)
      const uint32_t xab = cut(a, b), xca = cut(a, c);
      h.triangles.push_back({xab, b, c});
      h.triangles.push_back({xab, c, xca});
      face_cell.push_back(fc);
      face_cell.push_back(fc);
    } else {  // a outside: keep the triangle a, X(ab), X(ac)
      const uint32_t xab = cut(b, a), xac = cut(c, a);
      h.triangles.push_back({a, xab, xac});
      face_cell.push_back(fc);
    }
  }
  out.cut_vertices = crossing.size();
  std::vector<Eigen::Vector3d> crossing_positions(h.positions.begin() + std::ptrdiff_t(V), h.positions.end());
  h.vertex_properties["rho"] = rho;
  h.vertex_properties["cell"] = cell_of;
  h.face_properties["cell"] = face_cell;
  std::vector<double> on_cut(h.vertexCount(), 0.0);
  for (std::size_t v = V; v < on_cut.size(); ++v) on_cut[v] = 1;
  h.vertex_properties["on_cut"] = std::move(on_cut);
  // Drop the degenerate triangles where a crossing fell on a corner (t = 0 or 1), then unused vertices.
  std::vector<char> keep(h.faceCount(), 1);
  for (std::size_t face = 0; face < h.faceCount(); ++face) {
    const auto& t = h.triangles[face];
    const Eigen::Vector3d e = (h.positions[t[1]] - h.positions[t[0]]).cross(h.positions[t[2]] - h.positions[t[0]]);
    if (e.norm() <= 1e-14) keep[face] = 0;
  }
  mesh::keepFaces(h, keep);
  mesh::removeUnusedVertices(h);
  if (o.remesh_near_curves && out.cut_vertices > 0) {
    // The faces touching a cut vertex, remeshed at S_o's median edge (one round: the slivers are what
    // it is for); the rims (borders) and the selection's outline stay on their lines, so the holes and
    // the rest stay exact.
    std::vector<double> edges;
    for (const auto& t : surface.triangles)
      for (int k = 0; k < 3; ++k) edges.push_back((surface.positions[t[k]] - surface.positions[t[(k + 1) % 3]]).norm());
    std::nth_element(edges.begin(), edges.begin() + std::ptrdiff_t(edges.size() / 2), edges.end());
    const double target = edges[edges.size() / 2];
    // Where the curve passes near a vertex it crosses two edges close together: the rim's short edge
    // (and the slivers on it) collapse first. A rim vertex is kept over an interior one, so the rim
    // stays a chain of chords of the sampled curve, inside its convex polygon.
    mesh::collapseShortEdges(h, 0.2 * target);
    const std::vector<double>& cut = h.vertex_properties.at("on_cut");
    std::vector<char> selected(h.faceCount(), 0);
    for (std::size_t f = 0; f < h.faceCount(); ++f)
      for (uint32_t v : h.triangles[f])
        if (cut[v] > 0) selected[f] = 1;
    out.remeshed_faces = std::size_t(std::count(selected.begin(), selected.end(), 1));
    const mesh::TriangleMesh before = h;
    mesh::detail::cgalIsotropicRemeshFaces(h.positions, h.triangles, selected, target, 1);
    // The fields: vertices and faces outside the remeshed patch are the old ones (found by their exact
    // coordinates); the patch's new ones take them from the closest point of the old patch: rho linear
    // over its triangle, cell that of its nearest corner; a face's cell that of the triangle under its centroid.
    const std::vector<double>& rho_before = before.vertex_properties.at("rho");
    const std::vector<double>& cell_before = before.vertex_properties.at("cell");
    const std::vector<double>& face_cell_before = before.face_properties.at("cell");
    struct PointHash {
      std::size_t operator()(const Eigen::Vector3d& p) const {
        const auto bits = [](double x) { return std::bit_cast<uint64_t>(x); };
        return std::size_t((bits(p.x()) * 0x9E3779B97F4A7C15ull) ^ (bits(p.y()) * 0xC2B2AE3D27D4EB4Full) ^ bits(p.z()));
      }
    };
    std::unordered_map<Eigen::Vector3d, uint32_t, PointHash> old_vertex;
    old_vertex.reserve(before.vertexCount());
    for (std::size_t v = 0; v < before.vertexCount(); ++v) old_vertex.emplace(before.positions[v], uint32_t(v));
    std::unordered_map<uint64_t, uint32_t> old_face;  // sorted corner triple -> face (outside the patch)
    auto tripleKey = [](std::array<uint32_t, 3> t) {
      std::sort(t.begin(), t.end());
      return (uint64_t(t[0]) * 0x100000001B3ull ^ uint64_t(t[1])) * 0x100000001B3ull ^ uint64_t(t[2]);
    };
    mesh::TriangleMesh patch;
    patch.positions = before.positions;
    std::vector<uint32_t> patch_face;
    for (std::size_t f = 0; f < before.faceCount(); ++f) {
      if (selected[f]) {
        patch.triangles.push_back(before.triangles[f]);
        patch_face.push_back(uint32_t(f));
      } else {
        old_face.emplace(tripleKey(before.triangles[f]), uint32_t(f));
      }
    }
    const mesh::ClosestPoint on_patch(patch);
    std::vector<uint32_t> old_index(h.vertexCount(), mesh::kInvalid);
    std::vector<double> new_rho(h.vertexCount()), new_cell(h.vertexCount()), new_face_cell(h.faceCount());
    tbb::parallel_for(std::size_t(0), h.vertexCount(), [&](std::size_t v) {
      if (const auto it = old_vertex.find(h.positions[v]); it != old_vertex.end()) {
        old_index[v] = it->second;
        new_rho[v] = rho_before[it->second];
        new_cell[v] = cell_before[it->second];
        return;
      }
      const auto hit = on_patch.closest(h.positions[v]);
      const auto& t = patch.triangles[hit.face];
      const Eigen::Vector3d b =
          mesh::closestBarycentric(hit.point, before.positions[t[0]], before.positions[t[1]], before.positions[t[2]]);
      new_rho[v] = b[0] * rho_before[t[0]] + b[1] * rho_before[t[1]] + b[2] * rho_before[t[2]];
      int corner = 0;
      for (int k = 1; k < 3; ++k)
        if (b[k] > b[corner]) corner = k;
      new_cell[v] = cell_before[t[corner]];
    });
    tbb::parallel_for(std::size_t(0), h.faceCount(), [&](std::size_t f) {
      const auto& t = h.triangles[f];
      if (old_index[t[0]] != mesh::kInvalid && old_index[t[1]] != mesh::kInvalid && old_index[t[2]] != mesh::kInvalid)
        if (const auto it = old_face.find(tripleKey({old_index[t[0]], old_index[t[1]], old_index[t[2]]})); it != old_face.end()) {
          new_face_cell[f] = face_cell_before[it->second];
          return;
        }
      const Eigen::Vector3d g = (h.positions[t[0]] + h.positions[t[1]] + h.positions[t[2]]) / 3.0;
      new_face_cell[f] = face_cell_before[patch_face[on_patch.closest(g).face]];
    });
    h.vertex_properties.clear();
    h.face_properties.clear();
    h.vertex_properties["rho"] = std::move(new_rho);
    h.vertex_properties["cell"] = std::move(new_cell);
    h.face_properties["cell"] = std::move(new_face_cell);
  }
  h.vertex_properties.erase("on_cut");
  out.min_angle_deg = 180;
  for (const auto& t : h.triangles)
    for (int k = 0; k < 3; ++k) {
      const Eigen::Vector3d a = h.positions[t[(k + 1) % 3]] - h.positions[t[k]], b = h.positions[t[(k + 2) % 3]] - h.positions[t[k]];
      out.min_angle_deg = std::min(out.min_angle_deg, std::atan2(a.cross(b).norm(), a.dot(b)) * 180 / std::numbers::pi);
    }

  // Measured: each hole's cut vertices against its cell's border.
  double min_distance = std::numeric_limits<double>::infinity();
  for (std::size_t k = 0; k < crossing_positions.size(); ++k) {
    CellHole& cell = out.cells[crossing_hole[k]];
    double best = std::numeric_limits<double>::infinity();
    for (const auto& loop : cell.border)
      for (std::size_t j = 0; j < loop.size(); ++j)
        best = std::min(best, segmentDistance(crossing_positions[k], loop[j], loop[(j + 1) % loop.size()]));
    cell.border_distance_mm = cell.border_distance_mm == 0 ? best : std::min(cell.border_distance_mm, best);
    min_distance = std::min(min_distance, best);
  }
  out.min_border_distance_mm = std::isfinite(min_distance) ? min_distance : 0;
  for (const CellHole& cell : out.cells) (cell.hollowed ? out.holes : out.solid_cells)++;
  out.ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  return out;
}

}  // namespace castforge::outer
