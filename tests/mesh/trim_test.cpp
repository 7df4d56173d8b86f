#include "mesh/trim.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <numbers>

#include "core/error.h"
#include "mesh/mesh_io.h"
#include "mesh/mesh_repair.h"
#include "mesh/mesh_test_meshes.h"
#include "mesh/mesh_topology.h"
#include "support/test_support.h"

namespace castforge::mesh {
namespace {

using testing::cube;
using testing::tube;

constexpr double kRadius = 50;
constexpr int kSegments = 64;

// Tube r = 50 around z, z in [0, 200], rings every 10 mm, with a linear vertex field and face ids.
TriangleMesh testTube() {
  TriangleMesh m = tube(kRadius, 0, 200, kSegments, 21);
  std::vector<double> z(m.vertexCount()), lin(m.vertexCount()), cell(m.faceCount());
  for (std::size_t v = 0; v < z.size(); ++v) {
    const Eigen::Vector3d& p = m.positions[v];
    z[v] = p.z();
    lin[v] = 2 * p.x() - 3 * p.y() + 0.5 * p.z() + 7;
  }
  for (std::size_t f = 0; f < cell.size(); ++f) cell[f] = double(f);
  m.vertex_properties["z"] = z;
  m.vertex_properties["lin"] = lin;
  m.face_properties["cell"] = cell;
  return m;
}

double signedDistance(const CuttingPlane& plane, const Eigen::Vector3d& p) {
  return plane.normal.normalized().dot(p - plane.point);
}

// Each boundary loop must lie on one of the planes to 1e-9 of the diagonal.
void expectLoopsOnPlanes(const TriangleMesh& m, const std::vector<CuttingPlane>& planes) {
  const MeshReport r = inspectMesh(m, {.self_intersections = false});
  const double tolerance = 1e-9 * r.diagonal;
  std::vector<int> used(planes.size(), 0);
  for (const BoundaryLoop& loop : r.boundary_loops) {
    int on = -1;
    for (std::size_t k = 0; k < planes.size(); ++k) {
      const bool all = std::all_of(loop.vertices.begin(), loop.vertices.end(), [&](uint32_t v) {
        return std::abs(signedDistance(planes[k], m.positions[v])) < tolerance;
      });
      if (all) on = static_cast<int>(k);
    }
    ASSERT_GE(on, 0) << "a boundary loop of " << loop.vertexCount() << " vertices lies on no plane";
    ++used[on];
  }
  for (std::size_t k = 0; k < planes.size(); ++k) EXPECT_EQ(used[k], 1) << "plane " << k;
}

// Every vertex of the result is on the kept side of every plane (to rounding).
void expectInside(const TriangleMesh& m, const std::vector<CuttingPlane>& planes) {
  for (const auto& p : m.positions)
    for (const auto& plane : planes) ASSERT_GT(signedDistance(plane, p), -1e-9);
}

TEST(TrimByPlanes, HorizontalCutsOfATube) {
  const TriangleMesh m = testTube();
  const std::vector<CuttingPlane> planes{{{0, 0, 33.3}, {0, 0, 1}}, {{0, 0, 171.7}, {0, 0, -2}}};
  const TriangleMesh t = trimByPlanes(m, planes);  // checks for an open tube itself

  // Planar quads cut by horizontal planes keep exact rectangles: the polygonal band area.
  const double band = kSegments * testing::tubeChord(kRadius, kSegments) * (171.7 - 33.3);
  EXPECT_NEAR(totalArea(t), band, 1e-9 * band);
  const double analytic = 2 * std::numbers::pi * kRadius * (171.7 - 33.3);
  EXPECT_NEAR(totalArea(t), analytic, 0.01 * analytic);

  // 13 whole bands of 2n faces; each cut band keeps 3 faces per segment (a triangle and a split quad).
  EXPECT_EQ(t.faceCount(), std::size_t(13 * 2 * kSegments + 2 * 3 * kSegments));
  const MeshReport r = inspectMesh(t);
  ASSERT_EQ(r.boundaryLoopCount(), 2u);
  for (const auto& loop : r.boundary_loops) EXPECT_EQ(loop.vertexCount(), std::size_t(2 * kSegments));
  EXPECT_EQ(r.degenerate_faces, 0u);
  EXPECT_EQ(r.inconsistent_edges, 0u);
  EXPECT_TRUE(r.self_intersecting_pairs.empty());
  EXPECT_EQ(*r.genus, 0);
  expectLoopsOnPlanes(t, planes);
  expectInside(t, planes);

  // Vertex properties: a linear field is exact on the cut vertices.
  const auto& z = t.vertex_properties.at("z");
  const auto& lin = t.vertex_properties.at("lin");
  ASSERT_EQ(z.size(), t.vertexCount());
  for (std::size_t v = 0; v < t.vertexCount(); ++v) {
    const Eigen::Vector3d& p = t.positions[v];
    EXPECT_NEAR(z[v], p.z(), 1e-9);
    EXPECT_NEAR(lin[v], 2 * p.x() - 3 * p.y() + 0.5 * p.z() + 7, 1e-9);
  }
  // Face properties: every piece keeps its original face's id, so its centroid lies in that face's band.
  const auto& cell = t.face_properties.at("cell");
  ASSERT_EQ(cell.size(), t.faceCount());
  for (std::size_t f = 0; f < t.faceCount(); ++f) {
    const int band_index = static_cast<int>(cell[f]) / (2 * kSegments);
    const auto& tri = t.triangles[f];
    const double cz = (t.positions[tri[0]].z() + t.positions[tri[1]].z() + t.positions[tri[2]].z()) / 3;
    EXPECT_GE(cz, 10.0 * band_index);
    EXPECT_LE(cz, 10.0 * band_index + 10);
  }
  // Orientation survives the cut: all normals still point away from the axis.
  for (std::size_t f = 0; f < t.faceCount(); ++f) {
    const Eigen::Vector3d n = faceNormal(t, f);
    const auto& tri = t.triangles[f];
    const Eigen::Vector3d c = (t.positions[tri[0]] + t.positions[tri[1]] + t.positions[tri[2]]) / 3;
    EXPECT_GT(n.dot(Eigen::Vector3d(c.x(), c.y(), 0)), 0);
  }
}

TEST(TrimByPlanes, TiltedCutsMatchTheTrapezoidArea) {
  const TriangleMesh m = testTube();
  const std::vector<CuttingPlane> planes{{{0, 0, 60}, {0.2, -0.1, 1}}, {{0, 0, 150}, {-0.15, 0.1, -1}}};
  const TriangleMesh t = trimByPlanes(m, planes);
  // On the planes z_bottom = 60 - 0.2 x + 0.1 y and z_top = 150 - 0.15 x + 0.1 y the kept height
  // H = 90 + 0.05 x is linear, so each planar strip of the tube keeps a trapezoid.
  double exact = 0;
  const double chord = testing::tubeChord(kRadius, kSegments);
  for (int j = 0; j < kSegments; ++j) {
    const double x0 = kRadius * std::cos(2 * std::numbers::pi * j / kSegments);
    const double x1 = kRadius * std::cos(2 * std::numbers::pi * (j + 1) / kSegments);
    exact += chord * ((90 + 0.05 * x0) + (90 + 0.05 * x1)) / 2;
  }
  EXPECT_NEAR(totalArea(t), exact, 1e-9 * exact);
  const double analytic = 2 * std::numbers::pi * kRadius * 90;  // the 0.05 x term averages out
  EXPECT_NEAR(totalArea(t), analytic, 0.01 * analytic);
  expectLoopsOnPlanes(t, planes);
  expectInside(t, planes);
  for (std::size_t v = 0; v < t.vertexCount(); ++v) {
    const Eigen::Vector3d& p = t.positions[v];
    EXPECT_NEAR(t.vertex_properties.at("lin")[v], 2 * p.x() - 3 * p.y() + 0.5 * p.z() + 7, 1e-9);
  }
  EXPECT_EQ(inspectMesh(t).degenerate_faces, 0u);
}

TEST(TrimByPlanes, SnapsVerticesNearAPlaneInsteadOfMakingSlivers) {
  const TriangleMesh m = testTube();
  // Exactly through ring 10 (z = 100), and 1e-7 mm beside ring 19: well within 1e-6 x diagonal.
  const std::vector<CuttingPlane> planes{{{0, 0, 100}, {0, 0, 1}}, {{0, 0, 190 + 1e-7}, {0, 0, -1}}};
  const TriangleMesh t = trimByPlanes(m, planes);
  EXPECT_EQ(t.faceCount(), std::size_t(9 * 2 * kSegments));  // whole bands, nothing split
  EXPECT_EQ(t.vertexCount(), std::size_t(10 * kSegments));   // no new vertex
  const MeshReport r = inspectMesh(t);
  ASSERT_EQ(r.boundaryLoopCount(), 2u);
  for (const auto& loop : r.boundary_loops) EXPECT_EQ(loop.vertexCount(), std::size_t(kSegments));
  EXPECT_EQ(r.degenerate_faces, 0u);
  expectLoopsOnPlanes(t, planes);
  // A plane just off a ring on the kept side snaps that ring onto it too, rather than cutting a
  // 1e-7 mm band.
  const TriangleMesh u = trimByPlanes(m, {{{0, 0, 100 - 1e-7}, {0, 0, 1}}, {{0, 0, 190}, {0, 0, -1}}});
  EXPECT_EQ(u.faceCount(), std::size_t(9 * 2 * kSegments));
}

TEST(TrimByPlanes, KeepsTheLargestComponent) {
  TriangleMesh m = testTube();
  const TriangleMesh small = tube(20, 50, 150, 16, 5);
  const auto base = static_cast<uint32_t>(m.positions.size());
  for (const auto& p : small.positions) m.positions.push_back(p + Eigen::Vector3d(300, 0, 0));
  for (auto t : small.triangles) m.triangles.push_back({t[0] + base, t[1] + base, t[2] + base});
  for (auto& [name, values] : m.vertex_properties) values.resize(m.vertexCount(), -1);
  for (auto& [name, values] : m.face_properties) values.resize(m.faceCount(), -1);
  const TriangleMesh t = trimByPlanes(m, {{{0, 0, 40}, {0, 0, 1}}, {{0, 0, 160}, {0, 0, -1}}});
  EXPECT_EQ(connectedComponents(t).count(), 1u);
  EXPECT_LT(boundingBox(t).max.x(), 51.0);
  const auto& cell = t.face_properties.at("cell");
  EXPECT_TRUE(std::none_of(cell.begin(), cell.end(), [](double c) { return c < 0; }));
}

TEST(TrimByPlanes, CapOfATorusIsATube) {
  // A plane x > 30 through a torus (R = 50, r = 15) keeps an arc of the ring: open at both ends.
  const TriangleMesh m = testing::torus(50, 15, 96, 32);
  const std::vector<CuttingPlane> planes{{{30, 0, 0}, {1, 0, 0}}};
  const TriangleMesh t = trimByPlanes(m, planes);
  const MeshReport r = inspectMesh(t);
  EXPECT_EQ(r.boundaryLoopCount(), 2u);
  EXPECT_EQ(*r.genus, 0);
  EXPECT_TRUE(r.self_intersecting_pairs.empty());
  for (const auto& loop : r.boundary_loops)
    for (uint32_t v : loop.vertices) EXPECT_NEAR(t.positions[v].x(), 30.0, 1e-9);
}

TEST(TrimByPlanes, ErrorsAndTheTubeCheck) {
  const TriangleMesh m = testTube();
  try {
    trimByPlanes(m, {{{0, 0, 50}, {0, 0, 0}}});
    FAIL() << "no exception";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("cutting plane 0"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("non-zero normal"), std::string::npos) << e.what();
  }
  try {
    trimByPlanes(m, {{{0, 0, 250}, {0, 0, 1}}});
    FAIL() << "no exception";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("nothing of the mesh is left after cutting plane 0"), std::string::npos);
  }
  // A cube cut once is an open box: one loop, not a tube.
  try {
    trimByPlanes(cube(100), {{{0, 0, 50}, {0, 0, 1}}});
    FAIL() << "no exception";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("1 component(s), 1 boundary loop(s)"), std::string::npos) << e.what();
  }
  const TriangleMesh box = trimByPlanes(cube(100), {{{0, 0, 50}, {0, 0, 1}}}, TrimCheck::kNone);
  EXPECT_NEAR(totalArea(box), 10000 + 4 * 5000, 1e-9);
  EXPECT_EQ(inspectMesh(box).boundaryLoopCount(), 1u);
  // No planes: the tube itself, unchanged.
  const TriangleMesh same = trimByPlanes(m, {});
  EXPECT_EQ(same.positions, m.positions);
  EXPECT_EQ(same.triangles, m.triangles);
}

TEST(TrimByMask, KeepsFacesWithAllVerticesMasked) {
  TriangleMesh m = testTube();
  std::vector<double> mask(m.vertexCount());
  for (std::size_t v = 0; v < mask.size(); ++v) mask[v] = m.positions[v].z() >= 50 && m.positions[v].z() <= 150;
  m.vertex_properties["mask"] = mask;
  const TriangleMesh t = trimByMask(m, "mask");
  EXPECT_EQ(t.faceCount(), std::size_t(10 * 2 * kSegments));
  EXPECT_EQ(t.vertexCount(), std::size_t(11 * kSegments));
  const BoundingBox box = boundingBox(t);
  EXPECT_DOUBLE_EQ(box.min.z(), 50);
  EXPECT_DOUBLE_EQ(box.max.z(), 150);
  for (std::size_t v = 0; v < t.vertexCount(); ++v) EXPECT_EQ(t.vertex_properties.at("z")[v], t.positions[v].z());
  // Faces keep their ids: the first kept face is the first face of band 5.
  EXPECT_EQ(t.face_properties.at("cell").front(), 5 * 2 * kSegments);
  EXPECT_EQ(inspectMesh(t).boundaryLoopCount(), 2u);
}

TEST(TrimByMask, KeepsTheLargerOfTwoMaskedBands) {
  TriangleMesh m = testTube();
  std::vector<double> mask(m.vertexCount());
  for (std::size_t v = 0; v < mask.size(); ++v) {
    const double z = m.positions[v].z();
    mask[v] = (z >= 20 && z <= 60) || (z >= 100 && z <= 180) ? 0.9 : 0.1;
  }
  m.vertex_properties["mask"] = mask;
  const TriangleMesh t = trimByMask(m, "mask");
  const BoundingBox box = boundingBox(t);
  EXPECT_DOUBLE_EQ(box.min.z(), 100);
  EXPECT_DOUBLE_EQ(box.max.z(), 180);
}

TEST(TrimByMask, Errors) {
  TriangleMesh m = testTube();
  try {
    trimByMask(m, "cast");
    FAIL() << "no exception";
  } catch (const InputError& e) {
    EXPECT_STREQ(e.what(), "trim by mask: the mesh has no vertex property 'cast' (it has: lin, z)");
  }
  m.vertex_properties["cast"] = std::vector<double>(m.vertexCount(), 0.0);
  EXPECT_THROW(trimByMask(m, "cast"), InputError);
  // A mask covering everything leaves a tube: fine. One covering one end: still a tube.
  m.vertex_properties["cast"] = std::vector<double>(m.vertexCount(), 1.0);
  EXPECT_EQ(trimByMask(m, "cast").faceCount(), m.faceCount());
}

TEST(RequireCastRegion, CountsInTheMessage) {
  EXPECT_NO_THROW(requireCastRegion(tube(30, 0, 50, 24, 3), "tube"));
  try {
    requireCastRegion(cube(100), "cast region of leg.stl");
    FAIL() << "no exception";
  } catch (const InputError& e) {
    EXPECT_STREQ(e.what(),
                 "cast region of leg.stl: the cast region must be one manifold open surface around the limb (1 "
                 "component with 2 end loops and any openings), but it has 1 component(s), 0 boundary loop(s), 0 "
                 "non-manifold edge(s) and 0 non-manifold vertex(es)");
  }
  TriangleMesh two = tube(30, 0, 50, 24, 3);
  const TriangleMesh other = tube(30, 100, 150, 24, 3);
  const auto base = static_cast<uint32_t>(two.positions.size());
  two.positions.insert(two.positions.end(), other.positions.begin(), other.positions.end());
  for (auto t : other.triangles) two.triangles.push_back({t[0] + base, t[1] + base, t[2] + base});
  EXPECT_THROW(requireCastRegion(two, "two tubes"), InputError);
  // A tube with a window: 2 end loops and an opening, a cast region.
  TriangleMesh window = tube(30, 0, 50, 24, 10);
  std::vector<char> keep(window.faceCount(), 1);
  for (std::size_t f = 0; f < window.faceCount(); ++f) {
    const auto& t = window.triangles[f];
    const Eigen::Vector3d c = (window.positions[t[0]] + window.positions[t[1]] + window.positions[t[2]]) / 3;
    if ((c - Eigen::Vector3d(30, 0, 25)).norm() < 6) keep[f] = 0;
  }
  keepFaces(window, keep);
  ASSERT_EQ(inspectMesh(window, {.self_intersections = false}).boundary_loops.size(), 3u);
  EXPECT_NO_THROW(requireCastRegion(window, "tube with a window"));
}

// Cuts a real leg between 20 % and 80 % of its height: a tube around the shank.
void trimRealLeg(const std::string& file) {
  TriangleMesh m = readMesh(CASTFORGE_SHARED_MESH(file));
  repairMesh(m);
  std::vector<double> height(m.vertexCount());
  for (std::size_t v = 0; v < height.size(); ++v) height[v] = m.positions[v].z();
  m.vertex_properties["height"] = height;
  const BoundingBox box = boundingBox(m);
  const double z0 = box.min.z() + 0.2 * box.size().z(), z1 = box.min.z() + 0.8 * box.size().z();
  const std::vector<CuttingPlane> planes{{{0, 0, z0}, {0, 0, 1}}, {{0, 0, z1}, {0, 0, -1}}};
  const TriangleMesh t = trimByPlanes(m, planes);
  expectLoopsOnPlanes(t, planes);
  expectInside(t, planes);
  EXPECT_LT(totalArea(t), totalArea(m));
  // Cut vertices get height = z exactly; a vertex snapped onto a plane keeps its own value, off by at
  // most the snap distance (1e-6 x diagonal).
  const double snap = 1e-6 * box.diagonal();
  for (std::size_t v = 0; v < t.vertexCount(); ++v) {
    const Eigen::Vector3d& p = t.positions[v];
    const bool on_plane = std::abs(p.z() - z0) < 1e-9 * box.diagonal() || std::abs(p.z() - z1) < 1e-9 * box.diagonal();
    EXPECT_NEAR(t.vertex_properties.at("height")[v], p.z(), on_plane ? snap : 1e-9);
  }
  const MeshReport r = inspectMesh(t);
  EXPECT_EQ(r.degenerate_faces, 0u);
  EXPECT_EQ(r.inconsistent_edges, 0u);
  EXPECT_TRUE(r.self_intersecting_pairs.empty());
  EXPECT_EQ(*r.genus, 0);
}

TEST(RealMeshes, TrimOpenLimbSkin) {
  CASTFORGE_SKIP_WITHOUT_SHARED_DATA();
  trimRealLeg("lower-leg-openlimb-mean-skin.stl");
}

TEST(RealMeshes, TrimAmpscan) {
  CASTFORGE_SKIP_WITHOUT_SHARED_DATA();
  trimRealLeg("lower-leg-ampscan.stl");
}

}  // namespace
}  // namespace castforge::mesh
