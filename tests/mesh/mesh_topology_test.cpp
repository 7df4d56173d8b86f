#include "mesh/mesh_topology.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <numbers>

#include "core/error.h"
#include "mesh/mesh_test_meshes.h"

namespace castforge::mesh {
namespace {

using testing::cube;
using testing::tube;

// Two triangles forming the unit square [0,10]^2 in z = 0, sharing edge (0, 2).
TriangleMesh square() {
  TriangleMesh m;
  m.positions = {{0, 0, 0}, {10, 0, 0}, {10, 10, 0}, {0, 10, 0}};
  m.triangles = {{0, 1, 2}, {0, 2, 3}};
  return m;
}

// Checks the invariants every MeshTopology must satisfy, whatever the mesh.
void expectConsistent(const TriangleMesh& mesh, const MeshTopology& t) {
  const std::size_t V = mesh.vertexCount(), F = mesh.faceCount();
  ASSERT_EQ(t.faceCount(), F);
  ASSERT_EQ(t.vertexCount(), V);
  ASSERT_EQ(t.face_neighbors.size(), 3 * F);
  ASSERT_EQ(t.vertex_face_offsets.size(), V + 1);
  ASSERT_EQ(t.vertex_vertex_offsets.size(), V + 1);
  EXPECT_EQ(t.vertex_face_offsets.back(), t.vertex_faces.size());
  EXPECT_EQ(t.vertex_vertex_offsets.back(), t.vertex_neighbors.size());
  EXPECT_EQ(t.vertex_neighbors.size(), 2 * t.edgeCount());  // each edge seen from both ends
  EXPECT_EQ(t.edge_face_offsets.size(), t.edgeCount() + 1);
  for (std::size_t f = 0; f < F; ++f)
    for (int i = 0; i < 3; ++i) {
      const uint32_t g = t.face_neighbors[3 * f + i];
      if (g == kInvalid) continue;
      // Symmetry: g sees f across the same undirected edge.
      const uint32_t a = mesh.triangles[f][i], b = mesh.triangles[f][(i + 1) % 3];
      int back = -1;
      for (int k = 0; k < 3; ++k) {
        const uint32_t c = mesh.triangles[g][k], d = mesh.triangles[g][(k + 1) % 3];
        if ((c == a && d == b) || (c == b && d == a)) back = k;
      }
      ASSERT_GE(back, 0) << "face " << g << " does not contain edge of face " << f;
      EXPECT_EQ(t.face_neighbors[3 * g + back], f);
      EXPECT_EQ(t.face_edges[3 * f + i], t.face_edges[3 * g + back]);
    }
  for (std::size_t v = 0; v < V; ++v) {
    EXPECT_TRUE(std::is_sorted(t.vertex_faces.begin() + t.vertex_face_offsets[v],
                               t.vertex_faces.begin() + t.vertex_face_offsets[v + 1]));
    EXPECT_TRUE(std::is_sorted(t.vertex_neighbors.begin() + t.vertex_vertex_offsets[v],
                               t.vertex_neighbors.begin() + t.vertex_vertex_offsets[v + 1]));
    for (uint32_t k = t.vertex_face_offsets[v]; k < t.vertex_face_offsets[v + 1]; ++k) {
      const auto& tri = mesh.triangles[t.vertex_faces[k]];
      EXPECT_TRUE(std::find(tri.begin(), tri.end(), v) != tri.end());
    }
    for (uint32_t k = t.vertex_vertex_offsets[v]; k < t.vertex_vertex_offsets[v + 1]; ++k) {
      const uint32_t w = t.vertex_neighbors[k];
      // w lists v too.
      EXPECT_TRUE(std::binary_search(t.vertex_neighbors.begin() + t.vertex_vertex_offsets[w],
                                     t.vertex_neighbors.begin() + t.vertex_vertex_offsets[w + 1], v));
    }
  }
}

TEST(MeshTopology, SquareHasOneInteriorAndFourBoundaryEdges) {
  const TriangleMesh m = square();
  const MeshTopology t = buildTopology(m);
  expectConsistent(m, t);
  EXPECT_EQ(t.edgeCount(), 5u);
  // Face 0 = (0,1,2): edge (2,0) is i = 2 and borders face 1 = (0,2,3) across its i = 0 edge (0,2).
  EXPECT_EQ(t.face_neighbors, (std::vector<uint32_t>{kInvalid, kInvalid, 1, 0, kInvalid, kInvalid}));
  EXPECT_EQ(t.edges, (std::vector<uint32_t>{0, 1, 0, 2, 0, 3, 1, 2, 2, 3}));
  EXPECT_EQ(t.edge_face_offsets, (std::vector<uint32_t>{0, 1, 3, 4, 5, 6}));
  EXPECT_EQ(t.edge_faces, (std::vector<uint32_t>{0, 0, 1, 1, 0, 1}));
  EXPECT_EQ(t.vertex_face_offsets, (std::vector<uint32_t>{0, 2, 3, 5, 6}));
  EXPECT_EQ(t.vertex_faces, (std::vector<uint32_t>{0, 1, 0, 0, 1, 1}));
  EXPECT_EQ(t.vertex_vertex_offsets, (std::vector<uint32_t>{0, 3, 5, 8, 10}));
  EXPECT_EQ(t.vertex_neighbors, (std::vector<uint32_t>{1, 2, 3, 0, 2, 0, 1, 3, 0, 2}));
  // Boundary edges in face direction: (0,1), (3,0), (1,2), (2,3) ordered by edge index.
  EXPECT_EQ(t.boundary_edges, (std::vector<uint32_t>{0, 1, 3, 0, 1, 2, 2, 3}));
  EXPECT_TRUE(t.non_manifold_edges.empty());
  EXPECT_FLOAT_EQ(t.face_areas[0], 50.0f);
  EXPECT_FLOAT_EQ(t.face_areas[1], 50.0f);
  for (int f = 0; f < 2; ++f) {
    EXPECT_FLOAT_EQ(t.face_normals[3 * f + 2], 1.0f);
    EXPECT_FLOAT_EQ(t.face_normals[3 * f + 0], 0.0f);
  }
  EXPECT_FLOAT_EQ(t.face_centroids[0], 20.0f / 3);
  EXPECT_FLOAT_EQ(t.face_centroids[1], 10.0f / 3);
  EXPECT_FLOAT_EQ(t.vertex_normals[2], 1.0f);
}

TEST(MeshTopology, CubeIsClosedWithOutwardNormals) {
  const TriangleMesh m = cube(100);
  const MeshTopology t = buildTopology(m);
  expectConsistent(m, t);
  EXPECT_EQ(t.edgeCount(), 18u);
  EXPECT_TRUE(t.boundary_edges.empty());
  EXPECT_TRUE(std::none_of(t.face_neighbors.begin(), t.face_neighbors.end(), [](uint32_t g) { return g == kInvalid; }));
  EXPECT_EQ(t.vertex_faces.size(), 36u);
  EXPECT_EQ(t.vertex_neighbors.size(), 36u);
  for (std::size_t f = 0; f < 12; ++f) {
    EXPECT_FLOAT_EQ(t.face_areas[f], 5000.0f);
    const Eigen::Vector3d n(t.face_normals[3 * f], t.face_normals[3 * f + 1], t.face_normals[3 * f + 2]);
    const Eigen::Vector3d c(t.face_centroids[3 * f], t.face_centroids[3 * f + 1], t.face_centroids[3 * f + 2]);
    EXPECT_NEAR(n.norm(), 1.0, 1e-6);
    EXPECT_GT(n.dot(c - Eigen::Vector3d(50, 50, 50)), 0) << "face " << f << " points inward";
  }
  for (std::size_t v = 0; v < 8; ++v) {
    // Corner normals point along the diagonal from the center (area-weighted over equal faces).
    const Eigen::Vector3d n(t.vertex_normals[3 * v], t.vertex_normals[3 * v + 1], t.vertex_normals[3 * v + 2]);
    const Eigen::Vector3d out = (m.positions[v] - Eigen::Vector3d(50, 50, 50)).normalized();
    EXPECT_NEAR(n.norm(), 1.0, 1e-6);
    EXPECT_GT(n.dot(out), 0.8);
  }
}

TEST(MeshTopology, TubeCsrCountsAndBoundary) {
  const int n = 32, rings = 6;
  const TriangleMesh m = tube(20, 0, 50, n, rings);
  const MeshTopology t = buildTopology(m);
  expectConsistent(m, t);
  const std::size_t F = 2 * n * (rings - 1);
  EXPECT_EQ(t.faceCount(), F);
  // Edges: n per ring (rings), n vertical + n diagonal per band.
  EXPECT_EQ(t.edgeCount(), std::size_t(n * rings + 2 * n * (rings - 1)));
  EXPECT_EQ(t.boundary_edges.size() / 2, std::size_t(2 * n));
  std::size_t invalid = std::count(t.face_neighbors.begin(), t.face_neighbors.end(), kInvalid);
  EXPECT_EQ(invalid, std::size_t(2 * n));  // each rim edge has one face
  // Interior vertices have 6 faces and 6 neighbors; rim vertices 3 faces and 4 neighbors.
  for (std::size_t v = 0; v < m.vertexCount(); ++v) {
    const bool rim = v < std::size_t(n) || v >= std::size_t(n * (rings - 1));
    EXPECT_EQ(t.vertex_face_offsets[v + 1] - t.vertex_face_offsets[v], rim ? 3u : 6u) << v;
    EXPECT_EQ(t.vertex_vertex_offsets[v + 1] - t.vertex_vertex_offsets[v], rim ? 4u : 6u) << v;
  }
  double area = 0;
  for (float a : t.face_areas) area += a;
  EXPECT_NEAR(area, n * testing::tubeChord(20, n) * 50, 1e-3);
}

TEST(MeshTopology, NonManifoldEdgeHasNoNeighbors) {
  // Three triangles hinged on edge (0, 1).
  TriangleMesh m;
  m.positions = {{0, 0, 0}, {10, 0, 0}, {5, 10, 0}, {5, -10, 0}, {5, 0, 10}};
  m.triangles = {{0, 1, 2}, {1, 0, 3}, {0, 1, 4}};
  const MeshTopology t = buildTopology(m);
  expectConsistent(m, t);
  EXPECT_EQ(t.non_manifold_edges, (std::vector<uint32_t>{0, 1}));
  EXPECT_EQ(t.face_neighbors[0], kInvalid);
  EXPECT_EQ(t.face_neighbors[3], kInvalid);
  EXPECT_EQ(t.face_neighbors[6], kInvalid);
  const uint32_t e = t.face_edges[0];
  EXPECT_EQ(t.edge_face_offsets[e + 1] - t.edge_face_offsets[e], 3u);
  EXPECT_EQ(t.boundary_edges.size() / 2, 6u);
}

TEST(MeshTopology, FaceRepeatingAVertexJoinsNoEdge) {
  TriangleMesh m = square();
  m.triangles.push_back({1, 1, 2});
  const MeshTopology t = buildTopology(m);
  expectConsistent(m, t);
  EXPECT_EQ(t.edgeCount(), 5u);
  for (int i = 0; i < 3; ++i) {
    EXPECT_EQ(t.face_neighbors[6 + i], kInvalid);
    EXPECT_EQ(t.face_edges[6 + i], kInvalid);
  }
  EXPECT_FLOAT_EQ(t.face_areas[2], 0.0f);
  EXPECT_FLOAT_EQ(t.face_normals[6] * t.face_normals[6] + t.face_normals[8] * t.face_normals[8], 0.0f);
  // Vertex 1 lists the degenerate face once.
  EXPECT_EQ(t.vertex_face_offsets[2] - t.vertex_face_offsets[1], 2u);
}

TEST(MeshTopology, IsDeterministic) {
  const TriangleMesh m = testing::torus(60, 20, 80, 40);
  const MeshTopology a = buildTopology(m), b = buildTopology(m);
  EXPECT_EQ(a.face_neighbors, b.face_neighbors);
  EXPECT_EQ(a.edges, b.edges);
  EXPECT_EQ(a.vertex_faces, b.vertex_faces);
  EXPECT_EQ(a.vertex_neighbors, b.vertex_neighbors);
  EXPECT_EQ(a.face_normals, b.face_normals);
  EXPECT_EQ(a.vertex_normals, b.vertex_normals);
  expectConsistent(m, a);
  EXPECT_TRUE(a.boundary_edges.empty());
}

TEST(MeshTopology, OutOfRangeIndexIsAnError) {
  TriangleMesh m = square();
  m.triangles.push_back({0, 1, 9});
  EXPECT_THROW(buildTopology(m), Error);
}

TEST(MeshGeometry, AreasNormalsAndBoundingBox) {
  const TriangleMesh m = cube(100);
  EXPECT_DOUBLE_EQ(totalArea(m), 60000.0);
  EXPECT_DOUBLE_EQ(faceArea(m, 0), 5000.0);
  EXPECT_TRUE(faceNormal(m, 0).isApprox(Eigen::Vector3d(0, 0, -1)));
  EXPECT_TRUE(faceNormal(m, 2).isApprox(Eigen::Vector3d(0, 0, 1)));
  const BoundingBox box = boundingBox(m);
  EXPECT_EQ(box.min, Eigen::Vector3d(0, 0, 0));
  EXPECT_EQ(box.max, Eigen::Vector3d(100, 100, 100));
  EXPECT_DOUBLE_EQ(box.diagonal(), 100 * std::sqrt(3.0));
  EXPECT_FALSE(isDegenerateFace(m, 0));

  TriangleMesh d;
  d.positions = {{0, 0, 0}, {10, 0, 0}, {20, 0, 0}, {5, 1e-9, 0}};
  d.triangles = {{0, 1, 2}, {0, 1, 1}, {0, 2, 3}};
  EXPECT_TRUE(isDegenerateFace(d, 0));   // collinear
  EXPECT_TRUE(isDegenerateFace(d, 1));   // repeated index
  EXPECT_FALSE(isDegenerateFace(d, 2));  // thin (1e-10 relative) but not zero area
  EXPECT_EQ(faceNormal(d, 0), Eigen::Vector3d::Zero());
}

TEST(MeshGeometry, TotalAreaKeepsPrecisionOverManyFaces) {
  const TriangleMesh m = tube(50, 0, 100, 400, 201);  // 160k faces
  const double exact = 400 * testing::tubeChord(50, 400) * 100;
  EXPECT_NEAR(totalArea(m), exact, 1e-9 * exact);
}

TEST(MeshComponents, LabelsByLowestFaceAndPicksLargestArea) {
  TriangleMesh m = tube(10, 0, 10, 8, 2);  // 16 faces, area ~ 2 pi r h
  const TriangleMesh c = cube(100);        // 12 faces, area 60000
  const auto base = static_cast<uint32_t>(m.positions.size());
  m.positions.insert(m.positions.end(), c.positions.begin(), c.positions.end());
  for (auto t : c.triangles) m.triangles.push_back({t[0] + base, t[1] + base, t[2] + base});
  const Components comp = connectedComponents(m);
  ASSERT_EQ(comp.count(), 2u);
  EXPECT_EQ(comp.face_counts, (std::vector<std::size_t>{16, 12}));
  EXPECT_EQ(comp.face_component[0], 0u);
  EXPECT_EQ(comp.face_component[16], 1u);
  EXPECT_NEAR(comp.areas[1], 60000.0, 1e-9);
  EXPECT_EQ(comp.largest(), 1u);  // by area, although it has fewer faces
}

}  // namespace
}  // namespace castforge::mesh
