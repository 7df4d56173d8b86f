#include "solid/cast_solid.h"

#include <openvdb/openvdb.h>
#include <openvdb/tools/Interpolation.h>
#include <openvdb/tools/MeshToVolume.h>
#include <openvdb/tools/VolumeToMesh.h>
#include <openvdb/tree/LeafManager.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_sort.h>

#include <Eigen/Dense>
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <optional>
#include <string>
#include <tuple>
#include <unordered_map>
#include <vector>

#include "core/timer.h"
#include "core/checks.h"
#include "core/error.h"
#include "core/text.h"
#include "fea/voxelize.h"
#include "mesh/mesh_repair.h"
#include "mesh/mesh_topology.h"
#include "solid/detail/solid_level_set.h"

namespace castforge::solid {

namespace {

using Vec3 = Eigen::Vector3d;
using mesh::closestBarycentric;
using IndexWriter = openvdb::tree::ValueAccessor<openvdb::Int32Tree>;
using IndexReader = openvdb::tree::ValueAccessor<const openvdb::Int32Tree>;


/// Checks t and returns its range.
std::pair<double, double> validateThickness(std::span<const double> t, std::size_t vertices, double h) {
  if (t.size() != vertices)
    throw InputError("cast solid: thickness_mm has " + std::to_string(t.size()) + " values, the band has " +
                     std::to_string(vertices) + " vertices (one value per vertex expected)");
  double lo = std::numeric_limits<double>::infinity(), hi = -lo;
  for (std::size_t v = 0; v < t.size(); ++v) {
    const std::string at = "cast solid: thickness_mm[" + std::to_string(v) + "] = " + formatNumber(t[v]) + " mm";
    if (!std::isfinite(t[v]) || !(t[v] > 0)) throw InputError(at + ": must be a positive finite number");
    // Two voxels across the wall: below that the inner and outer zero crossings can fall into one cell
    // and the wall disappears or tears.
    if (t[v] < 2 * h)
      throw InputError(at + " is thinner than 2 voxels (2 * voxel_size_mm = " + formatNumber(2 * h) +
                       " mm): the level set cannot resolve it; use voxel_size_mm <= " + formatNumber(t[v] / 2));
    lo = std::min(lo, t[v]);
    hi = std::max(hi, t[v]);
  }
  return {lo, hi};
}

/// Area-weighted unit vertex normals (double; zero for a vertex no face uses).
std::vector<Vec3> vertexNormals(const mesh::TriangleMesh& m) {
  std::vector<Vec3> n(m.vertexCount(), Vec3::Zero());
  for (const auto& tri : m.triangles) {
    const Vec3 a = (m.positions[tri[1]] - m.positions[tri[0]]).cross(m.positions[tri[2]] - m.positions[tri[0]]);
    for (uint32_t v : tri) n[v] += a;  // |a| = 2 * area: the weight
  }
  for (Vec3& x : n)
    if (x.squaredNorm() > 0) x.normalize();
  return n;
}

/// The thickness field over P as one cubic Bernstein-Bezier triangle per face (the paper's "cubic
/// Bernstein function"). Control values from the vertex values t_i and a per-vertex tangent gradient
/// g_i (least squares over the one-ring): b_iij = t_i + g_i . (p_j - p_i) / 3 on the edges and the
/// centre b_111 = E + (E - V) / 2 (E, V: means of the six edge and three vertex values), the scalar
/// form of PN triangles. Every triangle around a vertex shares that vertex's gradient, so the field
/// is C1 at the vertices (piecewise-linear interpolation kinks at every edge, and the kinks of t show up
/// as creases of the outer face); linear fields are reproduced exactly. The value is clamped to the
/// range of its face's three vertex values so the cubic never overshoots below the t_min the
/// structural loop asked for.
class CubicThickness {
 public:
  CubicThickness(const mesh::TriangleMesh& m, const mesh::MeshTopology& topo, const std::vector<Vec3>& normals,
                 std::span<const double> t) {
    std::vector<Vec3> gradient(m.vertexCount(), Vec3::Zero());
    for (std::size_t v = 0; v < m.vertexCount(); ++v) {
      const Vec3& n = normals[v];
      if (n.squaredNorm() == 0) continue;
      // Tangent basis (e1, e2) of the vertex's plane.
      const Vec3 any = std::abs(n.x()) < 0.9 ? Vec3::UnitX() : Vec3::UnitY();
      const Vec3 e1 = n.cross(any).normalized(), e2 = n.cross(e1);
      Eigen::Matrix2d A = Eigen::Matrix2d::Zero();
      Eigen::Vector2d b = Eigen::Vector2d::Zero();
      double scale = 0;
      for (uint32_t k = topo.vertex_vertex_offsets[v]; k < topo.vertex_vertex_offsets[v + 1]; ++k) {
        const uint32_t u = topo.vertex_neighbors[k];
        const Vec3 d = m.positions[u] - m.positions[v];
        const Eigen::Vector2d x(d.dot(e1), d.dot(e2));
        A += x * x.transpose();
        b += x * (t[u] - t[v]);
        scale = std::max(scale, x.squaredNorm());
      }
      // A one-ring spanning less than a plane (a vertex with collinear neighbours) gets no gradient.
      if (scale == 0 || A.determinant() <= 1e-6 * scale * scale) continue;
      const Eigen::Vector2d g = A.ldlt().solve(b);
      gradient[v] = g.x() * e1 + g.y() * e2;
    }
    control_.resize(m.faceCount());
    range_.resize(m.faceCount());
    for (std::size_t f = 0; f < m.faceCount(); ++f) {
      const auto& tri = m.triangles[f];
      auto edge = [&](int i, int j) {
        return t[tri[i]] + gradient[tri[i]].dot(m.positions[tri[j]] - m.positions[tri[i]]) / 3;
      };
      // Order: b300 b030 b003 | b210 b120 b021 b012 b102 b201 | b111.
      std::array<double, 10>& c = control_[f];
      c[0] = t[tri[0]], c[1] = t[tri[1]], c[2] = t[tri[2]];
      c[3] = edge(0, 1), c[4] = edge(1, 0), c[5] = edge(1, 2), c[6] = edge(2, 1), c[7] = edge(2, 0), c[8] = edge(0, 2);
      const double E = (c[3] + c[4] + c[5] + c[6] + c[7] + c[8]) / 6, V = (c[0] + c[1] + c[2]) / 3;
      c[9] = E + (E - V) / 2;
      range_[f] = {std::min({c[0], c[1], c[2]}), std::max({c[0], c[1], c[2]})};
    }
  }

  /// t at barycentric point w of face f, mm.
  double operator()(std::size_t f, const Vec3& w) const {
    const std::array<double, 10>& c = control_[f];
    const double u = w[0], v = w[1], s = w[2];
    const double value = c[0] * u * u * u + c[1] * v * v * v + c[2] * s * s * s +
                         3 * (c[3] * u * u * v + c[4] * u * v * v + c[5] * v * v * s + c[6] * v * s * s +
                              c[7] * u * s * s + c[8] * u * u * s) +
                         6 * c[9] * u * v * s;
    return std::clamp(value, range_[f].first, range_[f].second);
  }

 private:
  std::vector<std::array<double, 10>> control_;
  std::vector<std::pair<double, double>> range_;
};

/// Signed distance (mm) of a point to the rim profile in the plane (e, y) across the wall: the
/// rectangle e <= 0, y <= 0 with its corner rounded by radius r, where e is the signed distance beyond
/// the rim wall (> 0 outside the hole rim) and y = |height above the mid-surface| - t/2. The classic
/// rounded-box distance: exact outside, and inside it is the distance to the nearest side.
double roundedProfile(double e, double y, double r) {
  const double qx = e + r, qy = y + r;
  return std::hypot(std::max(qx, 0.0), std::max(qy, 0.0)) + std::min(std::max(qx, qy), 0.0) - r;
}

std::vector<openvdb::Vec3s> indexSpace(const std::vector<Vec3>& points, double h) {
  std::vector<openvdb::Vec3s> out(points.size());
  for (std::size_t v = 0; v < points.size(); ++v)
    out[v] = openvdb::Vec3s(float(points[v].x() / h), float(points[v].y() / h), float(points[v].z() / h));
  return out;
}

/// Squared distance (mm^2) from x to triangle f of (points, triangles), and its barycentric weights.
double squaredDistance(const Vec3& x, const std::vector<Vec3>& points, const std::array<uint32_t, 3>& tri, Vec3* weights) {
  const Vec3 w = closestBarycentric(x, points[tri[0]], points[tri[1]], points[tri[2]]);
  if (weights) *weights = w;
  return (x - (w[0] * points[tri[0]] + w[1] * points[tri[1]] + w[2] * points[tri[2]])).squaredNorm();
}

/// The closest triangle of every voxel (size h, voxel ijk at h * ijk) within `limit` mm of the mesh
/// (points, triangles): active voxels of the returned tree, the value the triangle index (inactive
/// -2: visited, farther than limit).
///
/// Why not OpenVDB's meshToVolume: its narrow-band expansion computes, for every new voxel, the
/// distance to every triangle found anywhere in the surrounding 10^3 block (deduplicated only when
/// consecutive), so its cost grows with the triangle density (P's 105k triangles are ~1 per voxel),
/// and it was ~85 % of the build. Here the band grows one voxel layer at a time and a new voxel only
/// tries the closest triangles of its 26 already-known neighbours (closest-feature propagation, the
/// vector distance transform): the Voronoi cell of a triangle is connected and, across a band
/// thinner than the curvature radius, grows straight out of the triangle, so the closest triangle of
/// a voxel is almost always the closest of one of its neighbours, and a short descent over the faces
/// around the closest point's vertices repairs most of the rest. Seeds are the voxels within one voxel
/// of each triangle, computed exactly. Not exact everywhere (neither is OpenVDB's expansion): on the
/// 120k forearm band a brute-force check of every 4000th voxel found 3 of 1022 with a triangle up to
/// 0.29 mm farther than the closest, 2-4 mm from S; the solid was unchanged (genus, volume to 0.1 cm^3,
/// crumbs). Deterministic: each layer is computed from the previous ones only, ties go to the smaller
/// triangle index, and the layers are written serially in a fixed order.
openvdb::Int32Tree::Ptr closestTriangles(const std::vector<Vec3>& points, const std::vector<std::array<uint32_t, 3>>& triangles,
                                         double h, double limit) {
  constexpr int32_t kUnvisited = -1, kVisited = -2;
  auto index = std::make_shared<openvdb::Int32Tree>(kUnvisited);
  const double limit2 = limit * limit;
  std::vector<openvdb::Coord> frontier;
  {
    // Seeds: voxels within one voxel (the 26-neighbour spacing is up to sqrt(3) h, so the seed
    // shell is at least two voxels thick and has no gaps the layers could not cross). Found per block
    // of triangles in parallel, then sorted by (voxel, d2, triangle): the first of each voxel is its
    // closest triangle, ties to the smaller index, whatever the schedule.
    struct Seed {
      openvdb::Coord ijk;
      double d2;
      int32_t face;
    };
    const double seed = std::min(h, limit), seed2 = seed * seed;
    constexpr std::size_t kBlock = 1024;
    std::vector<std::vector<Seed>> found((triangles.size() + kBlock - 1) / kBlock);
    tbb::parallel_for(std::size_t(0), found.size(), [&](std::size_t block) {
      std::vector<Seed>& out = found[block];
      for (std::size_t f = block * kBlock; f < std::min(triangles.size(), (block + 1) * kBlock); ++f) {
        const auto& tri = triangles[f];
        Vec3 lo = points[tri[0]], hi = lo;
        for (int k = 1; k < 3; ++k) lo = lo.cwiseMin(points[tri[k]]), hi = hi.cwiseMax(points[tri[k]]);
        const openvdb::Coord a(int(std::floor((lo.x() - seed) / h)), int(std::floor((lo.y() - seed) / h)),
                               int(std::floor((lo.z() - seed) / h)));
        const openvdb::Coord b(int(std::ceil((hi.x() + seed) / h)), int(std::ceil((hi.y() + seed) / h)),
                               int(std::ceil((hi.z() + seed) / h)));
        openvdb::Coord ijk;
        for (ijk[0] = a[0]; ijk[0] <= b[0]; ++ijk[0])
          for (ijk[1] = a[1]; ijk[1] <= b[1]; ++ijk[1])
            for (ijk[2] = a[2]; ijk[2] <= b[2]; ++ijk[2]) {
              const double d2 = squaredDistance(h * Vec3(ijk[0], ijk[1], ijk[2]), points, tri, nullptr);
              if (d2 <= seed2) out.push_back({ijk, d2, int32_t(f)});
            }
      }
    });
    std::vector<Seed> seeds;
    for (const auto& block : found) seeds.insert(seeds.end(), block.begin(), block.end());
    found = {};
    tbb::parallel_sort(seeds.begin(), seeds.end(), [](const Seed& x, const Seed& y) {
      if (x.ijk != y.ijk) return x.ijk < y.ijk;  // lexicographic
      return std::tie(x.d2, x.face) < std::tie(y.d2, y.face);
    });
    IndexWriter at(*index);
    for (std::size_t i = 0; i < seeds.size(); ++i)
      if (i == 0 || seeds[i].ijk != seeds[i - 1].ijk) at.setValue(seeds[i].ijk, seeds[i].face);
    for (auto it = index->cbeginValueOn(); it; ++it) frontier.push_back(it.getCoord());
  }
  // Faces around each vertex: a voxel whose closest point lies on an edge or a vertex of its best
  // candidate also tries the faces around it (repeatedly while that improves), which repairs the
  // rare voxel where no neighbour carries the true closest triangle (thin or sliver triangles,
  // rims turning sharply).
  std::vector<uint32_t> ring_offsets(points.size() + 1, 0), ring;
  for (const auto& tri : triangles)
    for (uint32_t v : tri) ++ring_offsets[v + 1];
  for (std::size_t v = 0; v < points.size(); ++v) ring_offsets[v + 1] += ring_offsets[v];
  ring.resize(ring_offsets.back());
  {
    std::vector<uint32_t> fill(ring_offsets.begin(), ring_offsets.end() - 1);
    for (std::size_t f = 0; f < triangles.size(); ++f)
      for (uint32_t v : triangles[f]) ring[fill[v]++] = uint32_t(f);
  }
  std::vector<openvdb::Coord> candidates;
  std::vector<int32_t> best_face;
  std::vector<double> best_d2;
  while (!frontier.empty()) {
    // The next layer: the unvisited face neighbours of the last one, in the frontier's order.
    candidates.clear();
    {
      IndexWriter at(*index);
      for (const openvdb::Coord& c : frontier)
        for (int k = 0; k < 6; ++k) {
          const openvdb::Coord n = c + openvdb::util::COORD_OFFSETS[k];
          if (at.getValue(n) != kUnvisited) continue;
          at.setValueOff(n, kVisited);
          candidates.push_back(n);
        }
    }
    best_face.assign(candidates.size(), kVisited);
    best_d2.assign(candidates.size(), 0.0);
    // Read-only here: every voxel tries the closest triangles of its known neighbours.
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, candidates.size(), 1024), [&](const tbb::blocked_range<std::size_t>& r) {
      IndexReader at(*index);
      for (std::size_t i = r.begin(); i < r.end(); ++i) {
        const openvdb::Coord& c = candidates[i];
        const Vec3 x = h * Vec3(c[0], c[1], c[2]);
        std::array<int32_t, 26> tried;
        int n_tried = 0;
        int32_t face = kVisited;
        double d2 = std::numeric_limits<double>::infinity();
        for (int k = 0; k < 26; ++k) {
          int32_t f;
          if (!at.probeValue(c + openvdb::util::COORD_OFFSETS[k], f)) continue;
          if (std::find(tried.begin(), tried.begin() + n_tried, f) != tried.begin() + n_tried) continue;
          tried[n_tried++] = f;
          const double e2 = squaredDistance(x, points, triangles[std::size_t(f)], nullptr);
          if (e2 < d2 || (e2 == d2 && f < face)) d2 = e2, face = f;
        }
        for (int step = 0; face >= 0 && step < 4; ++step) {
          Vec3 w;
          squaredDistance(x, points, triangles[std::size_t(face)], &w);
          if (w[0] > 0 && w[1] > 0 && w[2] > 0) break;  // interior: a local minimum
          const int32_t from = face;
          for (int k = 0; k < 3; ++k) {
            if (w[k] == 0) continue;
            const uint32_t v = triangles[std::size_t(from)][std::size_t(k)];
            for (uint32_t j = ring_offsets[v]; j < ring_offsets[v + 1]; ++j) {
              const int32_t g = int32_t(ring[j]);
              if (g == from) continue;
              const double e2 = squaredDistance(x, points, triangles[std::size_t(g)], nullptr);
              if (e2 < d2 || (e2 == d2 && g < face)) d2 = e2, face = g;
            }
          }
          if (face == from) break;
        }
        best_face[i] = face;
        best_d2[i] = d2;
      }
    });
    frontier.clear();
    IndexWriter at(*index);
    for (std::size_t i = 0; i < candidates.size(); ++i) {
      if (best_face[i] < 0 || best_d2[i] > limit2) continue;
      at.setValueOn(candidates[i], best_face[i]);
      frontier.push_back(candidates[i]);
    }
  }
  return index;
}


/// Voxels of the rim-wall field's band inside the walls: the rounding needs the distance to the wall
/// up to rim_radius, plus the polygonizer's 3 voxels.
double rimWallInsideBand(double rim_radius, double h) { return float(rim_radius / h + 3); }

/// The rim walls' field: the signed distance (mm, negative inside) to the prism E, P extruded along
/// its vertex normals from clearance - margin to clearance + bound + margin and closed by the rim walls
/// (each boundary edge of P swept along its vertices' normals). The walls lie on the lines P_v + s n_v
/// whatever t is, so one prism built to the largest thickness `bound` serves every field t <= bound;
/// its inner and outer faces stay at least `margin` from Q's. The side comes from OpenVDB's
/// inside/outside classification of a closed mesh, not from the kind of closest feature on S: near a
/// rim where S bends or the rim turns, a point beyond the wall can have its closest point of S on an
/// interior edge, and classifying by that leaves specks of material in the holes (seen on the forearm
/// pattern).
openvdb::FloatGrid::Ptr rimWallField(const mesh::TriangleMesh& band, const mesh::MeshTopology& topo, const std::vector<Vec3>& normals,
                                     const openvdb::math::Transform& transform, double h, double clearance, double bound,
                                     double rim_radius) {
  // The margin keeps E's inner and outer faces farther than the rounding and the band from Q's faces,
  // so only the rim walls shape phi.
  const double margin = rim_radius + 4 * h;
  const uint32_t nv = uint32_t(band.vertexCount());
  std::vector<Vec3> points(2 * std::size_t(nv));
  for (uint32_t v = 0; v < nv; ++v) {
    points[v] = band.positions[v] + (clearance - margin) * normals[v];               // below: v
    points[nv + v] = band.positions[v] + (clearance + bound + margin) * normals[v];  // above: nv + v
  }
  std::vector<openvdb::Vec3I> triangles;
  triangles.reserve(2 * band.faceCount() + topo.boundary_edges.size());
  for (const auto& tri : band.triangles) {
    triangles.emplace_back(tri[0], tri[2], tri[1]);  // reversed: faces away from the cast
    triangles.emplace_back(nv + tri[0], nv + tri[1], nv + tri[2]);
  }
  for (std::size_t k = 0; k + 1 < topo.boundary_edges.size(); k += 2) {
    // (a, b) as its face traverses it, the face on its left seen from outside: the quad
    // (a, b, b', a') faces away from the face.
    const uint32_t a = topo.boundary_edges[k], b = topo.boundary_edges[k + 1];
    triangles.emplace_back(a, b, nv + b);
    triangles.emplace_back(a, nv + b, nv + a);
  }
  const auto index_points = indexSpace(points, h);
  openvdb::tools::QuadAndTriangleDataAdapter<openvdb::Vec3s, openvdb::Vec3I> adapter(index_points, triangles);
  // Outside, 2 voxels are enough (beyond them phi is positive through e alone).
  return openvdb::tools::meshToVolume<openvdb::FloatGrid>(adapter, transform, 2.0f, float(rimWallInsideBand(rim_radius, h)));
}

/// The FEA voxels of Q: centres H * c (world lattice) where phi, trilinearly interpolated, is below
/// zero. Candidates are the centres within one level-set voxel of an inside sample (an inside point
/// has an inside corner in its cell); face-and-corner-connected pieces of fewer than 8 voxels are
/// left out and counted in `crumb_voxels`.
std::vector<fea::IntCoord> sampleInside(const openvdb::FloatGrid& phi, double h, double H, std::size_t& crumb_voxels) {
  const double ratio = h / H;
  openvdb::tree::LeafManager<const openvdb::FloatTree> leaves(phi.tree());
  std::vector<std::vector<fea::IntCoord>> per_leaf(leaves.leafCount());
  leaves.foreach([&](const openvdb::FloatTree::LeafNodeType& leaf, std::size_t n) {
    std::vector<fea::IntCoord>& out = per_leaf[n];
    for (auto it = leaf.cbeginValueOn(); it; ++it) {
      if (!(*it < 0)) continue;
      const openvdb::Coord p = it.getCoord();
      std::array<int32_t, 3> lo, hi;
      for (int a = 0; a < 3; ++a) {
        lo[a] = int32_t(std::ceil((p[a] - 1) * ratio - 1e-9));
        hi[a] = int32_t(std::floor((p[a] + 1) * ratio + 1e-9));
      }
      for (int32_t z = lo[2]; z <= hi[2]; ++z)
        for (int32_t y = lo[1]; y <= hi[1]; ++y)
          for (int32_t x = lo[0]; x <= hi[0]; ++x) out.push_back({x, y, z});
    }
    std::sort(out.begin(), out.end());
    out.erase(std::unique(out.begin(), out.end()), out.end());
  });
  std::vector<fea::IntCoord> candidates;
  for (const auto& v : per_leaf) candidates.insert(candidates.end(), v.begin(), v.end());
  per_leaf = {};
  std::sort(candidates.begin(), candidates.end());
  candidates.erase(std::unique(candidates.begin(), candidates.end()), candidates.end());
  std::vector<char> inside(candidates.size(), 0);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, candidates.size(), 4096), [&](const tbb::blocked_range<std::size_t>& r) {
    const openvdb::FloatGrid::ConstAccessor at = phi.getConstAccessor();
    for (std::size_t i = r.begin(); i < r.end(); ++i) {
      const fea::IntCoord& c = candidates[i];
      const openvdb::Vec3d x(c[0] / ratio, c[1] / ratio, c[2] / ratio);  // index space of phi
      inside[i] = openvdb::tools::BoxSampler::sample(at, x) < 0;
    }
  });
  std::vector<fea::IntCoord> voxels;
  for (std::size_t i = 0; i < candidates.size(); ++i)
    if (inside[i]) voxels.push_back(candidates[i]);
  // Pieces: union-find over the 26 neighbours (voxels sharing a node share FEA degrees of freedom).
  auto key = [](const fea::IntCoord& c) {
    return (uint64_t(uint32_t(c[0]) & 0x1FFFFF) << 42) | (uint64_t(uint32_t(c[1]) & 0x1FFFFF) << 21) | uint64_t(uint32_t(c[2]) & 0x1FFFFF);
  };
  std::unordered_map<uint64_t, uint32_t> index;
  index.reserve(voxels.size());
  for (uint32_t i = 0; i < voxels.size(); ++i) index.emplace(key(voxels[i]), i);
  std::vector<uint32_t> parent(voxels.size());
  for (uint32_t i = 0; i < parent.size(); ++i) parent[i] = i;
  auto find = [&](uint32_t v) {
    while (parent[v] != v) v = parent[v] = parent[parent[v]];
    return v;
  };
  for (uint32_t i = 0; i < voxels.size(); ++i)
    for (int dz = -1; dz <= 1; ++dz)
      for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx) {
          if (dx == 0 && dy == 0 && dz == 0) continue;
          const auto it = index.find(key({voxels[i][0] + dx, voxels[i][1] + dy, voxels[i][2] + dz}));
          if (it != index.end()) parent[find(it->second)] = find(i);
        }
  std::vector<uint32_t> size(voxels.size(), 0);
  for (uint32_t i = 0; i < voxels.size(); ++i) ++size[find(i)];
  std::vector<fea::IntCoord> kept;
  kept.reserve(voxels.size());
  crumb_voxels = 0;
  for (uint32_t i = 0; i < voxels.size(); ++i) {
    if (size[find(i)] >= 8)
      kept.push_back(voxels[i]);
    else
      ++crumb_voxels;
  }
  return kept;
}

}  // namespace

void validate(const CastSolidOptions& o, std::string_view path) {
  check::voxelSize(o.voxel_size_mm, path, "voxel_size_mm");
  check::nonNegative(o.clearance_mm, path, "clearance_mm");
  check::nonNegative(o.rim_radius_mm, path, "rim_radius_mm");
  check::positive(o.density_g_per_cm3, path, "density_g_per_cm3");
  if (o.analysis_voxel_size_mm != 0) check::voxelSize(o.analysis_voxel_size_mm, path, "analysis_voxel_size_mm");  // 0: auto
  check::atLeast(o.analysis_max_dimension, 0, path, "analysis_max_dimension");
}

std::string CastSolidResult::summary() const {
  char line[512];
  std::snprintf(line, sizeof line,
                "cast solid: %zu triangles, %zu vertices, %zu component%s, genus %ld, %s%s%s, volume %.1f cm^3, "
                "weight %.1f g, thickness %.2f-%.2f mm, %zu crumbs dropped, %zu voxels, %.0f ms (level set %.0f: "
                "distance %.0f, walls %.0f; mesh %.0f, inspect %.0f)",
                solid.faceCount(), solid.vertexCount(), components, components == 1 ? "" : "s", genus,
                closed ? "closed" : "open", manifold ? ", manifold" : ", non-manifold",
                !self_intersections_checked ? ", self-intersections not checked"
                : self_intersecting         ? ", self-intersecting"
                                            : ", no self-intersections",
                volume_mm3 / 1000, weight_g, thickness_min_mm, thickness_max_mm, dropped_crumbs, active_voxels, build_ms,
                level_set_ms, distance_ms, walls_ms, meshing_ms, inspect_ms);
  return line;
}

struct CastSolidBuilder::Impl {
  const mesh::TriangleMesh& band;
  mesh::MeshTopology topo;
  std::vector<Vec3> normals;
  bool has_walls = false;           // band has a rim (boundary edges)
  double requested_bound = 0;       // constructor's thickness bound, mm (0: the first build's)
  // The cached wall field and what it was built for.
  openvdb::FloatGrid::Ptr prism;
  double prism_h = 0, prism_clearance = 0, prism_rim_option = 0, prism_bound = 0;
  double prism_inside_mm = 0;       // depth of its interior band, mm

  explicit Impl(const mesh::TriangleMesh& m, double bound) : band(m), requested_bound(bound) {
    mesh::requireValidMesh(band, "cast solid: band");
    if (band.empty()) throw InputError("cast solid: the band surface has no triangles");
    if (!(bound >= 0) || !std::isfinite(bound))
      throw InputError("cast solid: thickness_bound_mm = " + formatNumber(bound) + ": must be a finite number of mm, >= 0 (0: the first build's)");
    topo = mesh::buildTopology(band);
    normals = vertexNormals(band);
    has_walls = !topo.boundary_edges.empty();
  }

  /// The wall field for a build with these options and largest thickness; recomputed only when it
  /// does not cover them. Returns the time spent, ms.
  double ensureWalls(const CastSolidOptions& o, double t_max, const openvdb::math::Transform& transform, bool& reused) {
    reused = false;
    if (!has_walls) return 0;
    const double h = o.voxel_size_mm;
    if (prism && prism_h == h && prism_clearance == o.clearance_mm && prism_rim_option == o.rim_radius_mm && t_max <= prism_bound) {
      reused = true;
      return 0;
    }
    const Timer start;
    const double bound = std::max(t_max, requested_bound);
    // The prism's margin and inner band are sized for the largest rounding any t <= bound asks for.
    const double rim_radius = std::min(o.rim_radius_mm, bound / 2);
    prism.reset();
    prism = rimWallField(band, topo, normals, transform, h, o.clearance_mm, bound, rim_radius);
    prism_inside_mm = rimWallInsideBand(rim_radius, h) * h;
    prism_h = h, prism_clearance = o.clearance_mm, prism_rim_option = o.rim_radius_mm, prism_bound = bound;
    return start.milliseconds();
  }

  CastSolidResult build(std::span<const double> thickness_mm, const CastSolidOptions& options);
};

CastSolidResult CastSolidBuilder::Impl::build(std::span<const double> thickness_mm, const CastSolidOptions& options) {
  const Timer start;
  validate(options, "CastSolidOptions");
  if (!(options.analysis_voxel_size_mm >= 0) || !std::isfinite(options.analysis_voxel_size_mm))
    throw InputError("cast solid: analysis_voxel_size_mm = " + formatNumber(options.analysis_voxel_size_mm) +
                     ": must be a finite number of mm, >= 0 (0: no FEA voxels)");
  const double h = options.voxel_size_mm;
  CastSolidResult result;
  std::tie(result.thickness_min_mm, result.thickness_max_mm) = validateThickness(thickness_mm, band.vertexCount(), h);
  const std::string stage = "cast solid";
  reportProgress(options.progress, stage, 0.0);

  // --- The mid-surface S: every vertex of P moved along its normal by clearance + t/2. Q is the set of
  // points within t/2 of S (measured across the wall), cut off at P's rim walls.
  const CubicThickness thickness(band, topo, normals, thickness_mm);
  std::vector<Vec3> mid(band.vertexCount());
  for (std::size_t v = 0; v < band.vertexCount(); ++v)
    mid[v] = band.positions[v] + (options.clearance_mm + thickness_mm[v] / 2) * normals[v];
  openvdb::initialize();
  const auto transform = openvdb::math::Transform::createLinearTransform(h);
  // Narrow band of the distance to S: everything within t_max/2 (all of Q) plus 3 voxels outside it,
  // the band the polygonizer and a later offset need. Memory ~ area(P) * (t + 6h) / h^3.
  const double band_mm = result.thickness_max_mm / 2 + 3 * h;
  const openvdb::Int32Tree::Ptr closest = closestTriangles(mid, band.triangles, h, band_mm);
  result.distance_ms = start.milliseconds();
  reportProgress(options.progress, stage, 0.3);

  // --- The rim walls' signed distance e (rimWallField): on which side of the rim walls a point lies
  // and how far from the nearest wall.
  const double rim_radius = std::min(options.rim_radius_mm, result.thickness_max_mm / 2);
  result.rim_radius_mm = rim_radius;
  result.walls_ms = ensureWalls(options, result.thickness_max_mm, *transform, result.walls_reused);
  const openvdb::FloatGrid::Ptr prism = has_walls ? this->prism : nullptr;
  const double wall_depth_mm = prism_inside_mm;
  reportProgress(options.progress, stage, 0.45);

  // --- The field phi (mm, negative inside Q) on the voxels of S's narrow band:
  //   y = d_S(x) - t(c)/2   (d_S: distance to S, recomputed in double from the voxel's closest
  //                          triangle; t at the closest point c),
  //   e = sdf_E(x)           (negative inside the rim walls),
  //   phi = roundedProfile(e, y, min(rim radius, t(c)/2)).
  // Inside the walls d_S is the height above or below the mid-surface, so this is the rounded
  // rectangle across the wall; beyond a wall d_S also grows with e, which keeps phi positive and
  // continuous there. This is the paper's thickness-scaled distance field, kept in mm (|grad phi| ~ 1
  // rather than the 2/t of d / (t/2), the same zero set) so the polygonizer's linear interpolation
  // and any later offset of the level set see a true distance.
  const float background = float(band_mm);
  openvdb::FloatGrid::Ptr phi = openvdb::FloatGrid::create(background);
  phi->setTransform(transform);
  phi->setGridClass(openvdb::GRID_LEVEL_SET);
  phi->tree().topologyUnion(*closest);
  {
    openvdb::tree::LeafManager<openvdb::FloatTree> leaves(phi->tree());
    leaves.foreach([&](openvdb::FloatTree::LeafNodeType& leaf, std::size_t) {
      IndexReader closest_at(*closest);
      std::optional<openvdb::FloatGrid::ConstAccessor> prism_at;
      if (prism) prism_at.emplace(prism->getConstAccessor());
      for (auto it = leaf.beginValueOn(); it; ++it) {
        const openvdb::Coord ijk = it.getCoord();
        const int32_t face = closest_at.getValue(ijk);
        if (face < 0 || std::size_t(face) >= band.faceCount()) {
          it.setValue(background);
          continue;
        }
        const std::size_t f = std::size_t(face);
        const auto& tri = band.triangles[f];
        const Vec3 x = h * Vec3(ijk.x(), ijk.y(), ijk.z());
        const Vec3 w = closestBarycentric(x, mid[tri[0]], mid[tri[1]], mid[tri[2]]);
        const double d = (x - (w[0] * mid[tri[0]] + w[1] * mid[tri[1]] + w[2] * mid[tri[2]])).norm();
        const double t = thickness(f, w);
        // Beyond E's band a point is deep inside the walls or beyond one. OpenVDB gives both the
        // exterior background magnitude; inside, the band's depth is used instead: at least that far
        // from every wall, so phi stays a lower bound on the depth in Q (which the halves' pin test
        // reads) and never affects the zero level (the band is deeper than the rounding). A band with
        // no rim has no walls: e = -infinity.
        double e = -std::numeric_limits<double>::infinity();
        if (prism_at) {
          float value = 0;
          e = prism_at->probeValue(ijk, value) ? double(value) : value < 0 ? -wall_depth_mm : double(value);
        }
        double value = std::clamp(roundedProfile(e, d - t / 2, std::min(rim_radius, t / 2)), -band_mm, band_mm);
        // A sample on (or within float rounding of) the zero level puts the polygonizer's edge crossings
        // on the voxel itself, and the points of all cells around it coincide: zero-area triangles and
        // faces touching at unshared points (a plane wall on a grid plane does this on every voxel).
        // Moving such samples off the level by 1e-3 voxels shifts the surface by at most that.
        if (std::abs(value) < 1e-3 * h) value = value < 0 ? -1e-3 * h : 1e-3 * h;
        it.setValue(float(value));
      }
    });
  }
  result.active_voxels = std::size_t(phi->activeVoxelCount());
  result.level_set_ms = start.milliseconds();
  reportProgress(options.progress, stage, 0.6);

  if (options.analysis_voxel_size_mm > 0) {
    const Timer sampling_start;
    std::vector<fea::IntCoord> centres = sampleInside(*phi, h, options.analysis_voxel_size_mm, result.analysis_crumb_voxels);
    if (centres.empty())
      throw InputError("cast solid: analysis_voxel_size_mm = " + formatNumber(options.analysis_voxel_size_mm) +
                       " mm: no FEA voxel centre lies inside the solid (it is thinner than a voxel)");
    result.analysis_grid =
        fea::voxelGridFromCentres(std::move(centres), options.analysis_voxel_size_mm, options.analysis_max_dimension, "cast solid");
    result.sampling_ms = sampling_start.milliseconds();
  }

  // --- Polygonize the zero level (OpenVDB's dual marching cubes, adaptivity 0: all quads, welded,
  // manifold; detail::polygonizeLevelSet), oriented outward.
  const Timer mesh_start;
  {
    result.solid = detail::polygonizeLevelSet(*phi, false);
    if (options.keep_level_set) {
      auto kept = std::make_shared<SolidLevelSet>();
      kept->grid = phi;
      kept->voxel_size_mm = h;
      result.level_set = std::move(kept);
    }
    phi.reset();
    result.volume_mm3 = detail::signedVolume(result.solid);  // positive: polygonizeLevelSet orients outward
  }
  // A crumb is anything below a cube of 2 voxels.
  std::tie(result.dropped_crumbs, result.dropped_crumb_volume_mm3) = detail::dropSmallPieces(result.solid, 8 * h * h * h);
  result.volume_mm3 -= result.dropped_crumb_volume_mm3;
  result.weight_g = result.volume_mm3 / 1000 * options.density_g_per_cm3;
  result.meshing_ms = mesh_start.milliseconds();
  if (result.solid.empty())
    throw Error("cast solid: the level set has no zero crossing (thickness " + formatNumber(result.thickness_min_mm) +
                "-" + formatNumber(result.thickness_max_mm) + " mm at voxel size " + formatNumber(h) + " mm)");
  reportProgress(options.progress, stage, 0.7);

  if (options.verify_mesh) verifyCastSolid(result, options.check_self_intersections);
  result.build_ms = start.milliseconds();
  reportProgress(options.progress, stage, 1.0);
  return result;
}


void verifyCastSolid(CastSolidResult& result, bool self_intersections) {
  // Dual marching cubes on a level set that is positive outside a bounded band gives a closed,
  // manifold mesh; anything else is a bug, reported as such.
  const Timer inspect_start;
  mesh::InspectOptions inspect;
  inspect.self_intersections = self_intersections;
  const mesh::MeshReport report = mesh::inspectMesh(result.solid, inspect);
  result.inspect_ms += inspect_start.milliseconds();
  result.inspected = true;
  result.closed = report.closed;
  result.manifold = report.manifold;
  result.self_intersections_checked = report.self_intersections_checked;
  result.self_intersecting = !report.self_intersecting_pairs.empty();
  result.components = report.components;
  result.genus = report.genus.value_or(0);
  if (!result.closed || !result.manifold) {
    std::string findings;
    for (const std::string& line : report.findings()) findings += (findings.empty() ? "" : "; ") + line;
    throw Error("cast solid: the polygonized solid is not a closed manifold (" + findings + ")");
  }
}

CastSolidBuilder::CastSolidBuilder(const mesh::TriangleMesh& band, double thickness_bound_mm)
    : impl_(std::make_unique<Impl>(band, thickness_bound_mm)) {}
CastSolidBuilder::~CastSolidBuilder() = default;
CastSolidBuilder::CastSolidBuilder(CastSolidBuilder&&) noexcept = default;
CastSolidBuilder& CastSolidBuilder::operator=(CastSolidBuilder&&) noexcept = default;
CastSolidResult CastSolidBuilder::build(std::span<const double> thickness_mm, const CastSolidOptions& options) {
  return impl_->build(thickness_mm, options);
}
const mesh::TriangleMesh& CastSolidBuilder::band() const { return impl_->band; }

CastSolidResult buildCastSolid(const mesh::TriangleMesh& band, std::span<const double> thickness_mm,
                               const CastSolidOptions& options) {
  validate(options, "CastSolidOptions");
  CastSolidBuilder builder(band);
  return builder.build(thickness_mm, options);
}

}  // namespace castforge::solid
