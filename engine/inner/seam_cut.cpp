#include "inner/seam_cut.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <numeric>
#include <queue>
#include <set>

#include "core/checks.h"
#include "core/error.h"
#include "mesh/detail/disjoint_sets.h"
#include "mesh/mesh_repair.h"
#include "mesh/mesh_topology.h"
#include "solid/split.h"

namespace castforge::inner {

void validate(const SeamCutOptions& options, std::string_view path) {
  if (options.seam != 0 && options.seam != 1) check::fail(path, "seam", options.seam, "must be 0 or 1 (one of the split plane's two seams)");
  check::finite(options.angle_deg, path, "angle_deg");
  check::nonNegative(options.plane_weight_per_mm, path, "plane_weight_per_mm");
}

namespace {


// Distance of x from the half-plane {axis.point + t d + s e : s >= 0}.
double halfPlaneDistance(const Eigen::Vector3d& x, const mesh::LimbAxis& axis, const Eigen::Vector3d& e) {
  const Eigen::Vector3d r = x - axis.point;
  const Eigen::Vector3d radial = r - r.dot(axis.direction) * axis.direction;
  const double along = radial.dot(e);
  if (along >= 0) return (radial - along * e).norm();
  return radial.norm();
}

}  // namespace

RegionLoops regionLoops(const mesh::TriangleMesh& region, const mesh::MeshReport& report, const mesh::LimbAxis& axis) {
  if (report.boundary_loops.size() < 2)
    throw InputError("the region has " + std::to_string(report.boundary_loops.size()) + " boundary loops; a cast region is open at both ends");
  // The end loops as mesh::limbAxis finds them: of the loops at least half as long as the longest,
  // the two whose (length-weighted) centres lie farthest apart; the others are openings.
  RegionLoops r;
  for (const mesh::BoundaryLoop& b : report.boundary_loops) {
    RegionLoops::Loop l;
    l.vertices = b.vertices;
    const std::size_t n = b.vertices.size();
    for (std::size_t i = 0; i < n; ++i) {
      const Eigen::Vector3d& p = region.positions[b.vertices[i]];
      const Eigen::Vector3d& q = region.positions[b.vertices[(i + 1) % n]];
      const double len = (q - p).norm();
      l.length += len;
      l.centre += 0.5 * len * (p + q);
    }
    if (l.length > 0) l.centre /= l.length;
    r.loops.push_back(std::move(l));
  }
  double longest = 0;
  for (const auto& l : r.loops) longest = std::max(longest, l.length);
  double farthest = -1;
  for (std::size_t i = 0; i < r.loops.size(); ++i)
    for (std::size_t j = i + 1; j < r.loops.size(); ++j) {
      if (r.loops[i].length < 0.5 * longest || r.loops[j].length < 0.5 * longest) continue;
      const double d = (r.loops[i].centre - r.loops[j].centre).norm();
      if (d > farthest) farthest = d, r.end0 = i, r.end1 = j;
    }
  const auto along = [&](const Eigen::Vector3d& p) { return axis.direction.dot(p - axis.point); };
  if (along(r.loops[r.end0].centre) > along(r.loops[r.end1].centre)) std::swap(r.end0, r.end1);
  for (std::size_t i = 0; i < r.loops.size(); ++i)
    if (i != r.end0 && i != r.end1) r.openings.push_back(i);
  std::sort(r.openings.begin(), r.openings.end(),
            [&](std::size_t a, std::size_t b) { return along(r.loops[a].centre) < along(r.loops[b].centre); });
  return r;
}

SeamCut cutAlongSeam(const mesh::TriangleMesh& region, const mesh::LimbAxis& axis, const SeamCutOptions& options) {
  validate(options, "seam_cut");
  mesh::requireValidMesh(region, "seam cut: region");
  mesh::InspectOptions inspect_options;
  inspect_options.self_intersections = false;
  const mesh::MeshReport report = mesh::inspectMesh(region, inspect_options);
  if (!report.manifold || report.components != 1)
    throw InputError("seam cut: the region must be one manifold surface (" + report.summary() + ")");
  if (report.boundaryLoopCount() < 2)
    throw InputError("seam cut: the region has " + std::to_string(report.boundaryLoopCount()) +
                     " boundary loops; a cast region is open at both ends");

  const RegionLoops classified = regionLoops(region, report, axis);
  const std::vector<RegionLoops::Loop>& loops = classified.loops;
  const std::size_t end0 = classified.end0, end1 = classified.end1;
  const std::vector<std::size_t>& openings = classified.openings;
  std::vector<std::size_t> chain = {end0};
  chain.insert(chain.end(), openings.begin(), openings.end());
  chain.push_back(end1);

  const solid::SplitFrame frame = solid::splitFrame(axis, options.angle_deg);
  const Eigen::Vector3d e = options.seam == 0 ? frame.seam_direction : Eigen::Vector3d(-frame.seam_direction);
  const std::size_t V = region.vertexCount();
  std::vector<double> plane_distance(V);
  for (std::size_t v = 0; v < V; ++v) plane_distance[v] = halfPlaneDistance(region.positions[v], axis, e);

  const mesh::MeshTopology topo = mesh::buildTopology(region);
  std::vector<int> loop_of(V, -1);
  for (std::size_t i = 0; i < loops.size(); ++i)
    for (uint32_t v : loops[i].vertices) loop_of[v] = int(i);

  // One path per consecutive pair of loops in the chain; each leaves its loop at the vertex nearest
  // the half-plane (not where the previous path arrived) and may touch no boundary or earlier path
  // vertex on the way.
  std::vector<char> used(V, 0);
  std::set<std::pair<uint32_t, uint32_t>> cut_edges;
  SeamCut cut;
  uint32_t arrived = mesh::kInvalid;
  for (std::size_t k = 0; k + 1 < chain.size(); ++k) {
    const RegionLoops::Loop& from = loops[chain[k]];
    uint32_t source = mesh::kInvalid;
    for (uint32_t v : from.vertices)
      if (v != arrived && (source == mesh::kInvalid || plane_distance[v] < plane_distance[source])) source = v;
    const int target_loop = int(chain[k + 1]);
    std::vector<double> dist(V, std::numeric_limits<double>::infinity());
    std::vector<uint32_t> previous(V, mesh::kInvalid);
    using Item = std::pair<double, uint32_t>;
    std::priority_queue<Item, std::vector<Item>, std::greater<>> queue;
    dist[source] = 0;
    queue.push({0.0, source});
    uint32_t reached = mesh::kInvalid;
    while (!queue.empty()) {
      const auto [d, v] = queue.top();
      queue.pop();
      if (d > dist[v]) continue;
      if (loop_of[v] == target_loop) {
        reached = v;
        break;
      }
      if (v != source && loop_of[v] >= 0) continue;  // only the ends of a path lie on a boundary
      for (uint32_t i = topo.vertex_vertex_offsets[v]; i < topo.vertex_vertex_offsets[v + 1]; ++i) {
        const uint32_t w = topo.vertex_neighbors[i];
        if (used[w]) continue;
        if (loop_of[w] >= 0 && loop_of[w] != target_loop) continue;
        const double len = (region.positions[w] - region.positions[v]).norm();
        const double cost = len * (1.0 + options.plane_weight_per_mm * 0.5 * (plane_distance[v] + plane_distance[w]));
        if (d + cost < dist[w]) {
          dist[w] = d + cost;
          previous[w] = v;
          queue.push({dist[w], w});
        }
      }
    }
    if (reached == mesh::kInvalid)
      throw Error("seam cut: no path over the region joins boundary loop " + std::to_string(k) + " to the next");
    std::vector<uint32_t> path;
    for (uint32_t v = reached; v != mesh::kInvalid; v = previous[v]) path.push_back(v);
    std::reverse(path.begin(), path.end());
    if (path.size() < 2) throw Error("seam cut: boundary loops touch each other");
    for (std::size_t i = 0; i + 1 < path.size(); ++i) {
      const uint32_t a = path[i], b = path[i + 1];
      cut_edges.insert({std::min(a, b), std::max(a, b)});
      cut.seam_length_mm += (region.positions[b] - region.positions[a]).norm();
    }
    for (uint32_t v : path) {
      if (loop_of[v] < 0) used[v] = 1;
      cut.seam_max_plane_distance_mm = std::max(cut.seam_max_plane_distance_mm, plane_distance[v]);
      cut.seam_path.push_back(v);
    }
    arrived = reached;
  }
  cut.openings = openings.size();

  // Split every vertex on the cut into one copy per wedge: faces around it that share an edge other
  // than a cut edge stay together.
  const std::size_t F = region.faceCount();
  std::vector<std::array<uint32_t, 3>> triangles = region.triangles;
  std::vector<uint32_t> region_vertex(V);
  std::iota(region_vertex.begin(), region_vertex.end(), 0u);
  std::set<uint32_t> cut_vertices;
  for (const auto& [a, b] : cut_edges) cut_vertices.insert(a), cut_vertices.insert(b);
  for (uint32_t v : cut_vertices) {
    const uint32_t begin = topo.vertex_face_offsets[v], end = topo.vertex_face_offsets[v + 1];
    const uint32_t count = end - begin;
    mesh::detail::DisjointSets wedges(count);
    for (uint32_t i = 0; i < count; ++i)
      for (uint32_t j = i + 1; j < count; ++j) {
        const auto& fi = region.triangles[topo.vertex_faces[begin + i]];
        const auto& fj = region.triangles[topo.vertex_faces[begin + j]];
        for (uint32_t w : fi) {
          if (w == v || std::find(fj.begin(), fj.end(), w) == fj.end()) continue;
          if (!cut_edges.count({std::min(v, w), std::max(v, w)})) wedges.unite(i, j);
        }
      }
    std::map<uint32_t, uint32_t> copy_of_root;
    for (uint32_t i = 0; i < count; ++i) {
      const uint32_t root = wedges.find(i);
      auto [it, fresh] = copy_of_root.insert({root, v});
      if (fresh && copy_of_root.size() > 1) {
        it->second = uint32_t(region_vertex.size());
        region_vertex.push_back(v);
      }
      const uint32_t f = topo.vertex_faces[begin + i];
      for (uint32_t& c : triangles[f])
        if (c == v) c = it->second;
    }
  }
  cut.region_vertex = region_vertex;
  cut.disk.triangles = std::move(triangles);
  cut.disk.positions.resize(region_vertex.size());
  for (std::size_t v = 0; v < region_vertex.size(); ++v) cut.disk.positions[v] = region.positions[region_vertex[v]];
  for (const auto& [name, values] : region.vertex_properties) {
    std::vector<double>& out = cut.disk.vertex_properties[name];
    out.resize(region_vertex.size());
    for (std::size_t v = 0; v < region_vertex.size(); ++v) out[v] = values[region_vertex[v]];
  }
  cut.disk.face_properties = region.face_properties;
  (void)F;

  // The disk's boundary loop, following its faces (boundary edges in their faces' direction).
  const mesh::MeshTopology disk_topo = mesh::buildTopology(cut.disk);
  const std::size_t B = disk_topo.boundary_edges.size() / 2;
  std::vector<uint32_t> next(cut.disk.vertexCount(), mesh::kInvalid);
  for (std::size_t i = 0; i < B; ++i) {
    const uint32_t a = disk_topo.boundary_edges[2 * i], b = disk_topo.boundary_edges[2 * i + 1];
    if (next[a] != mesh::kInvalid) throw Error("seam cut: the cut region's boundary is not one simple loop");
    next[a] = b;
  }
  const uint32_t start = disk_topo.boundary_edges[0];
  for (uint32_t v = start;;) {
    cut.boundary.push_back(v);
    v = next[v];
    if (v == mesh::kInvalid) throw Error("seam cut: the cut region's boundary is open");
    if (v == start) break;
    if (cut.boundary.size() > B) throw Error("seam cut: the cut region's boundary is not one loop");
  }
  if (cut.boundary.size() != B)
    throw Error("seam cut: the cut region has " + std::to_string(B - cut.boundary.size() + 1) +
                " boundary loops, not one (the cut did not reach every loop)");
  const std::size_t n = cut.boundary.size();
  cut.boundary_kind.resize(n);
  std::map<std::pair<uint32_t, uint32_t>, uint32_t> seam_edge_first;
  for (std::size_t i = 0; i < n; ++i) {
    const uint32_t a = region_vertex[cut.boundary[i]], b = region_vertex[cut.boundary[(i + 1) % n]];
    const std::pair<uint32_t, uint32_t> key{std::min(a, b), std::max(a, b)};
    if (cut_edges.count(key)) {
      cut.boundary_kind[i] = BoundaryKind::Seam;
      auto [it, fresh] = seam_edge_first.insert({key, uint32_t(i)});
      if (!fresh) cut.seam_pairs.push_back({it->second, uint32_t(i)});
    } else {
      const int l = loop_of[a] >= 0 && loop_of[a] == loop_of[b] ? loop_of[a] : (loop_of[a] >= 0 ? loop_of[a] : loop_of[b]);
      cut.boundary_kind[i] = std::size_t(l) == end0 ? BoundaryKind::End0 : std::size_t(l) == end1 ? BoundaryKind::End1 : BoundaryKind::Opening;
    }
  }
  return cut;
}

}  // namespace castforge::inner
