#include "pattern/band_surface.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <cstdio>
#include <limits>
#include <set>
#include <unordered_map>

#include "core/error.h"
#include "mesh/mesh_repair.h"
#include "mesh/mesh_topology.h"
#include "pattern/hollowed_voronoi.h"
#include "pattern/pattern_test_meshes.h"
#include "sample/body_part.h"

using namespace castforge;
using namespace castforge::pattern;
using castforge::test::faceCentroid;
using castforge::test::meshArea;

namespace {

GeodesicVoronoiOptions cpu() {
  GeodesicVoronoiOptions o;
  o.backend = gpu::Backend::Cpu;
  return o;
}

/// The cell-boundary edges of a cell assignment (as in cellBoundaryDistance), as vertex pairs.
std::vector<std::array<uint32_t, 2>> boundaryEdges(const mesh::TriangleMesh& m, const std::vector<uint32_t>& cell) {
  const auto topo = mesh::buildTopology(m);
  std::vector<std::array<uint32_t, 2>> out;
  for (std::size_t e = 0; e < topo.edgeCount(); ++e) {
    const uint32_t b = topo.edge_face_offsets[e], n = topo.edge_face_offsets[e + 1] - b;
    if (n < 2 || cell[topo.edge_faces[b]] != cell[topo.edge_faces[b + 1]]) out.push_back({topo.edges[2 * e], topo.edges[2 * e + 1]});
  }
  return out;
}

/// Euclidean distance to the nearest of a set of segments, exact up to `reach` (+inf beyond): a hash
/// grid of cells of size `reach` holding every segment in each cell its bounding box touches.
class SegmentDistance {
 public:
  SegmentDistance(const mesh::TriangleMesh& m, const std::vector<std::array<uint32_t, 2>>& segments, double reach)
      : m_(m), segments_(segments), h_(reach) {
    for (uint32_t s = 0; s < segments.size(); ++s) {
      const Eigen::Vector3d &a = m.positions[segments[s][0]], &b = m.positions[segments[s][1]];
      const auto lo = cellOf(a.cwiseMin(b)), hi = cellOf(a.cwiseMax(b));
      for (long x = lo[0]; x <= hi[0]; ++x)
        for (long y = lo[1]; y <= hi[1]; ++y)
          for (long z = lo[2]; z <= hi[2]; ++z) grid_[key({x, y, z})].push_back(s);
    }
  }
  double operator()(const Eigen::Vector3d& p) const {
    double best = std::numeric_limits<double>::infinity();
    const auto c = cellOf(p);
    for (long x = c[0] - 1; x <= c[0] + 1; ++x)
      for (long y = c[1] - 1; y <= c[1] + 1; ++y)
        for (long z = c[2] - 1; z <= c[2] + 1; ++z) {
          auto it = grid_.find(key({x, y, z}));
          if (it == grid_.end()) continue;
          for (uint32_t s : it->second) {
            const Eigen::Vector3d &a = m_.positions[segments_[s][0]], &b = m_.positions[segments_[s][1]];
            const Eigen::Vector3d ab = b - a;
            const double t = std::clamp((p - a).dot(ab) / ab.squaredNorm(), 0.0, 1.0);
            best = std::min(best, (a + t * ab - p).norm());
          }
        }
    return best <= h_ ? best : std::numeric_limits<double>::infinity();
  }

 private:
  std::array<long, 3> cellOf(const Eigen::Vector3d& p) const {
    return {long(std::floor(p.x() / h_)), long(std::floor(p.y() / h_)), long(std::floor(p.z() / h_))};
  }
  static uint64_t key(std::array<long, 3> c) {
    return (uint64_t(c[0] & 0x1FFFFF) << 42) | (uint64_t(c[1] & 0x1FFFFF) << 21) | uint64_t(c[2] & 0x1FFFFF);
  }
  const mesh::TriangleMesh& m_;
  const std::vector<std::array<uint32_t, 2>>& segments_;
  double h_;
  std::unordered_map<uint64_t, std::vector<uint32_t>> grid_;
};

/// The open, welded, manifold, consistently oriented surface the band must be, with every vertex at
/// most r from the boundary.
void expectCleanBand(const mesh::TriangleMesh& band, double r) {
  ASSERT_FALSE(band.empty());
  const auto census = castforge::test::edgeCensus(band);
  EXPECT_GT(census.boundary, 0u) << "the band is open";
  EXPECT_EQ(census.bad, 0u) << "every edge has one face, or two traversing it in opposite directions";
  EXPECT_EQ(castforge::test::coincidentVertexPairs(band, 1e-9), 0u) << "crossings are shared, not duplicated";
  ASSERT_EQ(band.vertex_properties.at("distance").size(), band.vertexCount());
  ASSERT_EQ(band.face_properties.at("cell").size(), band.faceCount());
  for (double d : band.vertex_properties.at("distance")) EXPECT_LE(d, r * (1 + 1e-9));
  std::vector<uint8_t> used(band.vertexCount(), 0);
  for (const auto& t : band.triangles)
    for (uint32_t v : t) used[v] = 1;
  EXPECT_EQ(std::count(used.begin(), used.end(), uint8_t(0)), 0) << "no unused vertices";
}

}  // namespace

// A 40 mm square (0.5 mm grid) split into two cells by the line x = 15: the distance to the cell
// boundary is min(|x - 15|, distance to the square's outline), and P is the strip |x - 15| < r joined
// with the rim of width r: 40^2 - 37^2 + 3 x 37 = 342 mm^2 at r = 1.5.
TEST(BandSurface, flat_square_distance_and_band_area_match_the_analytic_strip_and_rim) {
  const double x0 = 15, r = 1.5;
  const auto m = castforge::test::square(40, 80);
  std::vector<uint32_t> cell(m.faceCount());
  for (std::size_t f = 0; f < cell.size(); ++f) cell[f] = faceCentroid(m, f).x() < x0 ? 0 : 1;
  GeodesicVoronoiSolver solver(m, cpu());
  const auto d = cellBoundaryDistance(solver, m, cell);
  ASSERT_EQ(d.size(), m.vertexCount());
  const double h = 0.5;  // grid spacing, mm
  // The analytic distance, and the gap to the second-nearest of the five lines (0 on a medial line).
  auto exact = [&](const Eigen::Vector3d& p, double* gap = nullptr) {
    std::array<double, 5> c{std::abs(p.x() - x0), p.x(), 40 - p.x(), p.y(), 40 - p.y()};
    std::sort(c.begin(), c.end());
    if (gap) *gap = c[1] - c[0];
    return c[0];
  };
  double max_error = 0, max_error_single = 0, sum = 0;
  std::size_t medial = 0;
  for (std::size_t v = 0; v < m.vertexCount(); ++v) {
    double gap = 0;
    const double truth = exact(m.positions[v], &gap), e = std::abs(d[v] - truth);
    if (truth == 0) {
      EXPECT_EQ(d[v], 0.0f) << m.positions[v].transpose();
    }
    max_error = std::max(max_error, e);
    if (gap > h) max_error_single = std::max(max_error_single, e);
    medial += gap <= h;
    sum += e;
  }
  const auto band = cutBandSurface(m, cell, d, r);
  const double area = meshArea(band), expected = 40.0 * 40.0 - 37.0 * 37.0 + 3.0 * 37.0;
  std::printf("square: distance error mean %.2e mm, max %.2e mm (%.3f h) over all %zu vertices, %.2e mm over those more than h "
              "from a medial line; A(P) %.3f mm^2, analytic %.1f (%+.3f %%); %zu band faces\n",
              sum / double(m.vertexCount()), max_error, max_error / h, m.vertexCount(), max_error_single, area, expected,
              100 * (area - expected) / expected, band.faceCount());
  // A straight front is exact. Where two fronts meet at a right angle (the medial lines from the
  // square's corners and from the ends of the line x = x0), a plane-wave update from one corner of each
  // front sees the chord between them: h (1 - 1/sqrt 2) = 0.29 h too low, carried along the line.
  EXPECT_LT(max_error_single, 1e-4);
  EXPECT_LT(max_error, 0.3 * h);
  EXPECT_LT(medial, m.vertexCount() / 10);
  EXPECT_NEAR(area, expected, 0.01 * expected);
  expectCleanBand(band, r);
  // Every band vertex lies within r of the analytic boundary (up to the medial lines' error), the cut ones at r.
  for (std::size_t v = 0; v < band.vertexCount(); ++v) EXPECT_LE(exact(band.positions[v]), r + 0.3 * h);
  // Faces keep their source face's cell: the side of x0 their centroid lies on.
  for (std::size_t f = 0; f < band.faceCount(); ++f)
    ASSERT_EQ(band.face_properties.at("cell")[f], faceCentroid(band, f).x() < x0 ? 0.0 : 1.0) << f;
  // Holes: one per cell, plus the square's outline.
  EXPECT_EQ(mesh::inspectMesh(band).boundaryLoopCount(), 3u);
}

// The three marching-triangle cases on one right triangle with legs 1 (area 1/2), r = 1.
TEST(BandSurface, cuts_a_triangle_at_the_linearly_interpolated_iso_line) {
  mesh::TriangleMesh t;
  t.positions = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
  t.triangles = {{0, 1, 2}};
  t.vertex_properties["C"] = {1, 3, 5};
  t.face_properties["tag"] = {7};
  const std::vector<uint32_t> cell{4};
  struct Case {
    std::vector<float> d;
    double area;
    std::size_t vertices;
  } cases[] = {
      {{0, 2, 2}, 0.125, 3},        // one corner inside: the corner triangle up to the midpoints
      {{2, 0, 0}, 0.375, 4},        // two inside: the quad, as two triangles
      {{0, 1, 2}, 0.25, 3},         // corner 1 exactly on the cut: a vertex of P, no sliver
      {{0.5f, 0.5f, 0.5f}, 0.5, 3}, // all inside: kept whole
      {{1, 3, 1}, 0.0, 0},          // none inside (two on the cut): dropped
  };
  for (const auto& c : cases) {
    const auto band = cutBandSurface(t, cell, c.d, 1.0);
    EXPECT_NEAR(meshArea(band), c.area, 1e-12) << c.d[0] << " " << c.d[1] << " " << c.d[2];
    EXPECT_EQ(band.vertexCount(), c.vertices);
    for (std::size_t f = 0; f < band.faceCount(); ++f) {
      EXPECT_EQ(band.face_properties.at("cell")[f], 4.0);
      EXPECT_EQ(band.face_properties.at("tag")[f], 7.0);
      const auto& tri = band.triangles[f];
      const double z = (band.positions[tri[1]] - band.positions[tri[0]]).cross(band.positions[tri[2]] - band.positions[tri[0]]).z();
      EXPECT_GT(z, 0) << "orientation kept";
    }
  }
  // Properties are interpolated along the edge: d = (0, 2, 2) cuts at the midpoints, C = 2 and 3.
  const auto band = cutBandSurface(t, cell, {0, 2, 2}, 1.0);
  std::multiset<double> C(band.vertex_properties.at("C").begin(), band.vertex_properties.at("C").end());
  EXPECT_EQ(C, (std::multiset<double>{1, 2, 3}));
  std::multiset<double> D(band.vertex_properties.at("distance").begin(), band.vertex_properties.at("distance").end());
  EXPECT_EQ(D, (std::multiset<double>{0, 1, 1}));
}

TEST(BandSurface, a_large_r_keeps_every_face_whole) {
  const auto m = castforge::test::square(10, 8);
  std::vector<uint32_t> cell(m.faceCount(), 0);
  GeodesicVoronoiSolver solver(m, cpu());
  const auto d = cellBoundaryDistance(solver, m, cell);
  const auto band = cutBandSurface(m, cell, d, 100);
  EXPECT_EQ(band.faceCount(), m.faceCount());
  EXPECT_EQ(band.vertexCount(), m.vertexCount());
  EXPECT_NEAR(meshArea(band), 100, 1e-9);
}

TEST(BandSurface, rejects_bad_sizes_r_and_distances) {
  const auto m = castforge::test::square(10, 2);
  std::vector<uint32_t> cell(m.faceCount(), 0);
  std::vector<float> d(m.vertexCount(), 1.0f);
  GeodesicVoronoiSolver solver(m, cpu());
  EXPECT_THROW(cellBoundaryDistance(solver, m, std::vector<uint32_t>(3, 0)), InputError);
  EXPECT_THROW(cutBandSurface(m, std::vector<uint32_t>(3, 0), d, 1.5), InputError);
  EXPECT_THROW(cutBandSurface(m, cell, std::vector<float>(2, 0.0f), 1.5), InputError);
  EXPECT_THROW(cutBandSurface(m, cell, d, 0), InputError);
  EXPECT_THROW(cutBandSurface(m, cell, d, -1), InputError);
  d[3] = -1;
  EXPECT_THROW(cutBandSurface(m, cell, d, 1.5), InputError);
  d[3] = std::nanf("");
  EXPECT_THROW(cutBandSurface(m, cell, d, 1.5), InputError);
}

// A 20k-triangle sample forearm (edges ~2.4 mm) with a 12-cell CVT from optimizePattern: the
// distance matches the Euclidean distance to the boundary edges (on a limb at a few mm the geodesic
// and Euclidean distances agree far below the FIM's error), and A(P) of the cut surface matches a
// sampled estimate of {x : Euclidean distance < r} on the same triangles; P is one manifold tube with
// a boundary loop at each end and one around each hole.
TEST(BandSurface, forearm_tessellation_gives_a_clean_band_with_one_hole_per_cell) {
  const double r = 1.5;
  const auto arm = sample::generateSample(sample::BodyPart::Forearm, {.target_triangles = 20000, .seed = 0});
  PatternOptions options;
  options.initial_cells = 12;
  options.lambda = 0;
  options.max_iterations = 20;
  options.seed = 3;
  options.backend = gpu::Backend::Cpu;
  const std::vector<double> C(arm.vertexCount(), 0.0), rho(arm.vertexCount(), 1.0);
  const auto pattern = optimizePattern(arm, C, rho, options);
  const auto& cell = pattern.tessellation.face_cell;

  GeodesicVoronoiSolver solver(arm, cpu());
  const auto d = cellBoundaryDistance(solver, arm, cell);
  const auto edges = boundaryEdges(arm, cell);
  std::vector<uint8_t> on_boundary(arm.vertexCount(), 0);
  for (const auto& e : edges) on_boundary[e[0]] = on_boundary[e[1]] = 1;
  const SegmentDistance euclid(arm, edges, 4 * r);
  double edge = 0;  // mean edge length, mm
  for (const auto& t : arm.triangles) edge += (arm.positions[t[0]] - arm.positions[t[1]]).norm();
  edge /= double(arm.faceCount());
  double sum = 0, max_error = 0, below = 0;
  std::size_t count = 0;
  for (std::size_t v = 0; v < arm.vertexCount(); ++v) {
    if (on_boundary[v]) {
      ASSERT_EQ(d[v], 0.0f) << v;
      continue;
    }
    ASSERT_GT(d[v], 0.0f) << v;
    const double e = euclid(arm.positions[v]);
    if (!std::isfinite(e)) continue;
    sum += std::abs(d[v] - e);
    max_error = std::max(max_error, std::abs(d[v] - e));
    below = std::max(below, e - d[v]);
    ++count;
  }
  const auto band = cutBandSurface(arm, cell, d, r);
  // Sampled A(P): 15 points per triangle on a barycentric grid.
  double sampled = 0;
  for (std::size_t f = 0; f < arm.faceCount(); ++f) {
    const auto& t = arm.triangles[f];
    int in = 0, n = 0;
    for (int i = 0; i < 5; ++i)
      for (int j = 0; i + j < 5; ++j, ++n) {
        const double a = (i + 1.0 / 3) / 5, b = (j + 1.0 / 3) / 5;
        in += euclid(arm.positions[t[0]] + a * (arm.positions[t[1]] - arm.positions[t[0]]) +
                     b * (arm.positions[t[2]] - arm.positions[t[0]])) < r;
      }
    sampled += mesh::faceArea(arm, f) * in / n;
  }
  const double area = meshArea(band);
  // Holes of P: connected sets of vertices at or beyond r (edges joining them lie outside P).
  std::size_t holes = 0;
  {
    const auto topo = mesh::buildTopology(arm);
    std::vector<uint8_t> seen(arm.vertexCount(), 0);
    std::vector<uint32_t> stack;
    for (uint32_t v = 0; v < arm.vertexCount(); ++v) {
      if (seen[v] || d[v] < r) continue;
      ++holes;
      stack.assign(1, v);
      seen[v] = 1;
      while (!stack.empty()) {
        const uint32_t u = stack.back();
        stack.pop_back();
        for (uint32_t k = topo.vertex_vertex_offsets[u]; k < topo.vertex_vertex_offsets[u + 1]; ++k)
          if (const uint32_t w = topo.vertex_neighbors[k]; !seen[w] && d[w] >= r) seen[w] = 1, stack.push_back(w);
      }
    }
  }
  const auto report = mesh::inspectMesh(band);
  std::printf("forearm %zu faces (mean edge %.2f mm), %zu cells: |distance - Euclidean| within %.1f mm over %zu vertices: mean %.3f "
              "max %.3f mm (%.2f edges; most below: %.3f mm); A(P) cut %.1f mm^2, sampled %.1f (%+.2f %%), per-triangle band %.1f; "
              "%zu band faces, %zu boundary loops, %zu holes\n",
              arm.faceCount(), edge, pattern.cells_end, 4 * r, count, sum / double(count), max_error, max_error / edge, below, area,
              sampled, 100 * (area - sampled) / sampled, pattern.energies.covered_area, band.faceCount(), report.boundaryLoopCount(),
              holes);
  EXPECT_GT(count, arm.vertexCount() / 10);
  // Plane-wave updates across a corner of the boundary's staircase of edges see the chord between two
  // boundary vertices, not the edges: up to ~0.3 edge lengths below, on few vertices.
  EXPECT_LT(sum / double(count), 0.03 * edge);
  EXPECT_LT(max_error, 0.3 * edge);
  EXPECT_NEAR(area, sampled, 0.03 * sampled);  // the chords make P slightly wider (measured +1.4 to +1.9 %)
  expectCleanBand(band, r);
  EXPECT_TRUE(report.manifold);
  EXPECT_EQ(report.components, 1u);
  EXPECT_EQ(report.boundaryLoopCount(), 2 + holes) << "the tube's two ends plus one loop per hole";
  EXPECT_GE(holes, pattern.cells_end - 1);
}
