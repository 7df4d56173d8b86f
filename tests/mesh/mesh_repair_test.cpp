#include "mesh/mesh_repair.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <numbers>

#include "core/error.h"
#include "mesh/mesh_io.h"
#include "mesh/mesh_test_meshes.h"
#include "mesh/mesh_topology.h"
#include "support/test_support.h"

namespace castforge::mesh {
namespace {

using testing::cube;
using testing::signedVolume;
using testing::soupOf;
using testing::tube;

bool hasFinding(const MeshReport& r, const std::string& text) {
  const auto f = r.findings();
  return std::any_of(f.begin(), f.end(), [&](const std::string& line) { return line.find(text) != std::string::npos; });
}

void append(TriangleMesh& to, const TriangleMesh& from) {
  const auto base = static_cast<uint32_t>(to.positions.size());
  to.positions.insert(to.positions.end(), from.positions.begin(), from.positions.end());
  for (auto t : from.triangles) to.triangles.push_back({t[0] + base, t[1] + base, t[2] + base});
}

TEST(InspectMesh, CubeOf100mm) {
  const MeshReport r = inspectMesh(cube(100));
  EXPECT_EQ(r.vertices, 8u);
  EXPECT_EQ(r.faces, 12u);
  EXPECT_EQ(r.edges, 18u);
  EXPECT_DOUBLE_EQ(r.area, 60000.0);
  EXPECT_EQ(r.bbox_min, Eigen::Vector3d(0, 0, 0));
  EXPECT_EQ(r.bbox_max, Eigen::Vector3d(100, 100, 100));
  EXPECT_DOUBLE_EQ(r.diagonal, 100 * std::sqrt(3.0));
  EXPECT_TRUE(r.closed);
  EXPECT_TRUE(r.manifold);
  EXPECT_EQ(r.components, 1u);
  EXPECT_EQ(r.boundaryLoopCount(), 0u);
  EXPECT_EQ(r.euler_characteristic, 2);
  ASSERT_TRUE(r.genus.has_value());
  EXPECT_EQ(*r.genus, 0);
  EXPECT_TRUE(r.self_intersections_checked);
  EXPECT_TRUE(r.self_intersecting_pairs.empty());
  EXPECT_EQ(r.inconsistent_edges, 0u);
  EXPECT_TRUE(r.findings().empty()) << r.findings().front();
  EXPECT_NE(r.summary().find("12 faces"), std::string::npos);
  EXPECT_NE(r.summary().find("genus 0"), std::string::npos);
}

TEST(InspectMesh, EmptyMeshAndIsolatedVertices) {
  MeshReport r = inspectMesh(TriangleMesh{});
  EXPECT_EQ(r.faces, 0u);
  EXPECT_FALSE(r.closed);
  EXPECT_FALSE(r.genus.has_value());
  EXPECT_EQ(r.findings(), (std::vector<std::string>{"the mesh has no faces"}));
  TriangleMesh m = cube(100);
  m.positions.push_back({500, 0, 0});
  r = inspectMesh(m);
  EXPECT_EQ(r.isolated_vertices, 1u);
  EXPECT_EQ(r.euler_characteristic, 2);  // over used vertices
  EXPECT_EQ(*r.genus, 0);
  EXPECT_EQ(r.diagonal, Eigen::Vector3d(500, 100, 100).norm());  // the box spans every vertex
  EXPECT_EQ(r.findings(), (std::vector<std::string>{"1 isolated vertex (used by no face)"}));
  TriangleMesh empty;
  EXPECT_FALSE(repairMesh(empty).changedAnything());
}

TEST(InspectMesh, OpenTubeHasTwoLoopsOfPolygonPerimeter) {
  const double radius = 40;
  const int n = 96;
  const MeshReport r = inspectMesh(tube(radius, 0, 120, n, 13));
  EXPECT_EQ(r.components, 1u);
  EXPECT_FALSE(r.closed);
  EXPECT_TRUE(r.manifold);
  ASSERT_EQ(r.boundaryLoopCount(), 2u);
  const double perimeter = n * testing::tubeChord(radius, n);
  for (const BoundaryLoop& loop : r.boundary_loops) {
    EXPECT_EQ(loop.vertexCount(), std::size_t(n));
    EXPECT_NEAR(loop.length, perimeter, 1e-9 * perimeter);
    // And within discretization of the circle: 2 pi r (1 - (pi/n)^2 / 6).
    EXPECT_NEAR(loop.length, 2 * std::numbers::pi * radius, 2 * std::numbers::pi * radius * 2e-4);
  }
  EXPECT_EQ(r.euler_characteristic, 0);
  ASSERT_TRUE(r.genus.has_value());
  EXPECT_EQ(*r.genus, 0);
  EXPECT_NEAR(r.area, perimeter * 120, 1e-9 * perimeter * 120);
  EXPECT_TRUE(hasFinding(r, "2 boundary loops"));
  EXPECT_EQ(r.findings().size(), 1u);
}

TEST(InspectMesh, TorusHasGenusOne) {
  const MeshReport r = inspectMesh(testing::torus(50, 15, 48, 24));
  EXPECT_TRUE(r.closed);
  EXPECT_TRUE(r.manifold);
  EXPECT_EQ(r.euler_characteristic, 0);
  ASSERT_TRUE(r.genus.has_value());
  EXPECT_EQ(*r.genus, 1);
  EXPECT_TRUE(r.self_intersecting_pairs.empty());
}

TEST(InspectMesh, TwoCubesAreTwoComponentsOfGenusZero) {
  TriangleMesh m = cube(100);
  TriangleMesh far = cube(50);
  for (auto& p : far.positions) p += Eigen::Vector3d(300, 0, 0);
  append(m, far);
  const MeshReport r = inspectMesh(m);
  EXPECT_EQ(r.components, 2u);
  EXPECT_EQ(r.euler_characteristic, 4);
  EXPECT_EQ(*r.genus, 0);
  EXPECT_TRUE(hasFinding(r, "2 connected components"));
}

TEST(InspectMesh, NonManifoldEdge) {
  // A cube with an extra fin hinged on its edge (0, 1): that edge has three faces.
  TriangleMesh m = cube(100);
  m.positions.push_back({50, -100, -100});
  m.triangles.push_back({0, 1, 8});
  const MeshReport r = inspectMesh(m);
  EXPECT_EQ(r.non_manifold_edges, 1u);
  EXPECT_FALSE(r.manifold);
  EXPECT_FALSE(r.genus.has_value());
  EXPECT_TRUE(hasFinding(r, "1 non-manifold edge"));
}

TEST(InspectMesh, NonManifoldVertexOfTwoCubesTouchingAtACorner) {
  TriangleMesh m = cube(100);
  TriangleMesh other = cube(100);
  for (auto& p : other.positions) p += Eigen::Vector3d(100, 100, 100);
  append(m, other);
  // Merge other's vertex 0 (at (100,100,100)) into the first cube's vertex 6.
  for (auto& t : m.triangles)
    for (auto& v : t)
      if (v == 8) v = 6;
  removeUnusedVertices(m);
  const MeshReport r = inspectMesh(m);
  EXPECT_EQ(r.non_manifold_edges, 0u);
  EXPECT_EQ(r.non_manifold_vertices, 1u);
  EXPECT_EQ(r.non_manifold_vertex_ids, (std::vector<uint32_t>{6}));
  EXPECT_FALSE(r.manifold);
  EXPECT_EQ(r.components, 1u);
  EXPECT_TRUE(hasFinding(r, "1 non-manifold vertex"));
  // Touching at a shared vertex is no self-intersection.
  EXPECT_TRUE(r.self_intersecting_pairs.empty());
}

TEST(InspectMesh, DegenerateAndDuplicateFaces) {
  TriangleMesh m = cube(100);
  m.triangles.push_back({0, 0, 1});   // repeated index
  m.positions.push_back({50, 0, 0});  // vertex 8 on edge (0, 1)
  m.triangles.push_back({0, 8, 1});   // collinear
  m.triangles.push_back({2, 6, 1});   // same vertices as face 10 = (1, 2, 6), reversed
  m.triangles.push_back({4, 5, 6});   // same as face 2
  const MeshReport r = inspectMesh(m);
  EXPECT_EQ(r.degenerate_faces, 2u);
  EXPECT_EQ(r.duplicate_faces, 2u);
  EXPECT_TRUE(hasFinding(r, "2 degenerate faces"));
  EXPECT_TRUE(hasFinding(r, "2 duplicate faces"));
  // The extra faces stack a third face on cube edges: (0,1) by the collinear face, (1,2), (2,6), (1,6)
  // by the reversed copy, (4,5), (5,6), (4,6) by the exact copy.
  EXPECT_EQ(r.non_manifold_edges, 7u);
}

TEST(InspectMesh, OneFlippedFaceGivesThreeInconsistentEdges) {
  TriangleMesh m = cube(100);
  std::swap(m.triangles[5][1], m.triangles[5][2]);
  const MeshReport r = inspectMesh(m);
  EXPECT_EQ(r.inconsistent_edges, 3u);
  EXPECT_TRUE(r.manifold);
  EXPECT_TRUE(hasFinding(r, "3 inconsistently oriented edges"));
}

TEST(InspectMesh, SelfIntersections) {
  // Two triangles crossing through each other.
  TriangleMesh m;
  m.positions = {{0, 0, 0}, {100, 0, 0}, {0, 100, 0}, {20, 20, -50}, {20, 20, 50}, {80, 80, 0}};
  m.triangles = {{0, 1, 2}, {3, 4, 5}};
  MeshReport r = inspectMesh(m);
  EXPECT_EQ(r.self_intersecting_pairs, (std::vector<std::array<uint32_t, 2>>{{0, 1}}));
  EXPECT_TRUE(hasFinding(r, "1 self-intersecting face pair"));

  // A spike through a cube's top: only the top triangle it pierces counts.
  TriangleMesh c = cube(100);
  c.positions.push_back({60, 30, 50});
  c.positions.push_back({70, 30, 150});
  c.positions.push_back({60, 40, 150});
  c.triangles.push_back({8, 9, 10});
  r = inspectMesh(c);
  ASSERT_EQ(r.self_intersecting_pairs.size(), 1u);
  // It crosses z = 100 at x > y, inside top face 2 = (4, 5, 6), not face 3 = (4, 6, 7).
  EXPECT_EQ(r.self_intersecting_pairs[0], (std::array<uint32_t, 2>{2, 12}));

  // Two coplanar faces sharing an edge and folded onto each other overlap.
  TriangleMesh fold;
  fold.positions = {{0, 0, 0}, {100, 0, 0}, {50, 50, 0}, {60, 30, 0}};
  fold.triangles = {{0, 1, 2}, {1, 0, 3}};
  r = inspectMesh(fold);
  EXPECT_EQ(r.self_intersecting_pairs.size(), 1u);
  // Unfolded (third corner on the other side), they do not.
  fold.positions[3] = {60, -30, 0};
  r = inspectMesh(fold);
  EXPECT_TRUE(r.self_intersecting_pairs.empty());

  // Sharing one vertex and crossing beyond it.
  TriangleMesh star;
  star.positions = {{0, 0, 0}, {100, 0, 0}, {0, 100, 0}, {30, 30, -40}, {30, 30, 40}};
  star.triangles = {{0, 1, 2}, {0, 3, 4}};
  r = inspectMesh(star);
  EXPECT_EQ(r.self_intersecting_pairs.size(), 1u);

  EXPECT_FALSE(inspectMesh(star, {.self_intersections = false}).self_intersections_checked);
}

TEST(RepairMesh, MergesStlCornersKeepingFirstVertexValues) {
  TriangleMesh m = cube(100);
  m.vertex_properties["id"] = {0, 1, 2, 3, 4, 5, 6, 7};
  m.face_properties["cell"] = {0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11};
  TriangleMesh s = soupOf(m);
  // Give each corner a distinct second property: the merged vertex must keep its first corner's value.
  std::vector<double> corner(36);
  for (int k = 0; k < 36; ++k) corner[k] = k;
  s.vertex_properties["corner"] = corner;
  ASSERT_EQ(s.vertexCount(), 36u);
  const RepairReport rep = repairMesh(s, {.orient = false});
  EXPECT_EQ(rep.merged_vertices, 28u);
  EXPECT_EQ(rep.faces_flipped, 0u);
  ASSERT_EQ(s.vertexCount(), 8u);
  // First-occurrence order: face 0 = (0, 2, 1) gives cube vertices 0, 2, 1, then face 1 adds 3, ...
  for (std::size_t v = 0; v < 8; ++v) {
    const auto id = static_cast<std::size_t>(s.vertex_properties["id"][v]);
    EXPECT_EQ(s.positions[v], m.positions[id]);
  }
  // The first corner of cube vertex 0 is corner 0, of vertex 2 corner 1, of vertex 1 corner 2.
  EXPECT_EQ(s.vertex_properties["corner"][0], 0);
  EXPECT_EQ(s.vertex_properties["corner"][1], 1);
  EXPECT_EQ(s.vertex_properties["corner"][2], 2);
  EXPECT_EQ(s.face_properties["cell"], m.face_properties["cell"]);
  const MeshReport r = inspectMesh(s);
  EXPECT_TRUE(r.closed);
  EXPECT_EQ(*r.genus, 0);
  EXPECT_EQ(rep.messages(), (std::vector<std::string>{"merged 28 duplicate vertices"}));
}

TEST(RepairMesh, RemovesDegenerateAndDuplicateFacesWithTheirProperties) {
  TriangleMesh m = cube(100);
  m.positions.push_back({50, 0, 0});
  m.triangles.push_back({0, 0, 1});  // 12: degenerate
  m.triangles.push_back({0, 8, 1});  // 13: degenerate (collinear)
  m.triangles.push_back({2, 6, 1});  // 14: duplicate of 10
  m.triangles.push_back({4, 5, 6});  // 15: duplicate of 2
  std::vector<double> cell(16);
  for (int f = 0; f < 16; ++f) cell[f] = 100 + f;
  m.face_properties["cell"] = cell;
  m.vertex_properties["w"] = {0, 1, 2, 3, 4, 5, 6, 7, 8};
  const RepairReport rep = repairMesh(m);
  EXPECT_EQ(rep.degenerate_faces_removed, 2u);
  EXPECT_EQ(rep.duplicate_faces_removed, 2u);
  EXPECT_EQ(rep.faces_flipped, 0u);
  EXPECT_EQ(rep.unused_vertices_removed, 1u);  // vertex 8, used only by the collinear face
  ASSERT_EQ(m.faceCount(), 12u);
  for (int f = 0; f < 12; ++f) EXPECT_EQ(m.face_properties["cell"][f], 100 + f);
  EXPECT_EQ(m.vertex_properties["w"], (std::vector<double>{0, 1, 2, 3, 4, 5, 6, 7}));
  EXPECT_EQ(m.triangles, cube(100).triangles);
  const auto msg = rep.messages();
  EXPECT_NE(std::find(msg.begin(), msg.end(), "removed 2 degenerate faces (zero area)"), msg.end());
  EXPECT_NE(std::find(msg.begin(), msg.end(), "removed 2 duplicate faces"), msg.end());
}

TEST(RepairMesh, FlipsTheOneFlippedFaceOfAClosedMesh) {
  for (std::size_t bad : {0u, 5u, 11u}) {
    TriangleMesh m = cube(100);
    std::swap(m.triangles[bad][1], m.triangles[bad][2]);
    const RepairReport rep = repairMesh(m);
    EXPECT_EQ(rep.faces_flipped, 1u) << "bad face " << bad;
    EXPECT_TRUE(rep.orientationChanged());
    EXPECT_EQ(rep.vertices_duplicated, 0u);
    const TriangleMesh good = cube(100);
    // The repaired face keeps its first corner: (a, c, b) of the swapped (a, c, b) is (a, b, c).
    EXPECT_EQ(m.triangles, good.triangles) << "bad face " << bad;
    EXPECT_EQ(inspectMesh(m).inconsistent_edges, 0u);
    EXPECT_DOUBLE_EQ(signedVolume(m), 1e6);
  }
}

TEST(RepairMesh, TurnsAnInsideOutClosedMeshOutward) {
  TriangleMesh m = cube(100);
  for (auto& t : m.triangles) std::swap(t[1], t[2]);
  ASSERT_LT(signedVolume(m), 0);
  const RepairReport rep = repairMesh(m);
  EXPECT_EQ(rep.faces_flipped, 12u);
  EXPECT_DOUBLE_EQ(signedVolume(m), 1e6);
}

TEST(RepairMesh, OpenTubeKeepsTheMajorityOrientation) {
  TriangleMesh m = tube(30, 0, 60, 24, 4);
  const TriangleMesh good = m;
  std::swap(m.triangles[0][1], m.triangles[0][2]);  // CGAL's seed face is the bad one
  std::swap(m.triangles[77][1], m.triangles[77][2]);
  const RepairReport rep = repairMesh(m);
  EXPECT_EQ(rep.faces_flipped, 2u);
  EXPECT_EQ(m.triangles, good.triangles);
}

TEST(RepairMesh, OrientationSplitsANonManifoldVertexCopyingItsProperties) {
  // Two cubes sharing one corner (vertex 6): orienting the soup separates them there.
  TriangleMesh m = cube(100);
  TriangleMesh other = cube(100);
  for (auto& p : other.positions) p += Eigen::Vector3d(100, 100, 100);
  append(m, other);
  for (auto& t : m.triangles)
    for (auto& v : t)
      if (v == 8) v = 6;
  removeUnusedVertices(m);
  std::vector<double> T(m.vertexCount());
  for (std::size_t v = 0; v < T.size(); ++v) T[v] = 30 + v;
  m.vertex_properties["T"] = T;
  const RepairReport rep = repairMesh(m);
  EXPECT_EQ(rep.vertices_duplicated, 1u);
  EXPECT_EQ(rep.faces_flipped, 0u);
  ASSERT_EQ(m.vertexCount(), 16u);
  EXPECT_EQ(m.positions[15], m.positions[6]);
  EXPECT_EQ(m.vertex_properties["T"][15], 36);
  const MeshReport r = inspectMesh(m);
  EXPECT_TRUE(r.manifold);
  EXPECT_EQ(r.components, 2u);
}

TEST(RepairMesh, KeepsTheLargestComponent) {
  TriangleMesh m;
  TriangleMesh chip = cube(5);  // a 5 mm speck before the real surface
  for (auto& p : chip.positions) p += Eigen::Vector3d(-200, 0, 0);
  append(m, chip);
  append(m, cube(100));
  std::vector<double> id(m.vertexCount()), cell(m.faceCount());
  for (std::size_t v = 0; v < id.size(); ++v) id[v] = v;
  for (std::size_t f = 0; f < cell.size(); ++f) cell[f] = f;
  m.vertex_properties["id"] = id;
  m.face_properties["cell"] = cell;
  const RepairReport rep = repairMesh(m, {.keep_largest_component = true});
  EXPECT_EQ(rep.components_removed, 1u);
  EXPECT_EQ(rep.component_faces_removed, 12u);
  EXPECT_EQ(rep.unused_vertices_removed, 8u);
  EXPECT_EQ(m.faceCount(), 12u);
  EXPECT_EQ(m.positions, cube(100).positions);
  EXPECT_EQ(m.triangles, cube(100).triangles);
  EXPECT_EQ(m.vertex_properties["id"], (std::vector<double>{8, 9, 10, 11, 12, 13, 14, 15}));
  EXPECT_EQ(m.face_properties["cell"].front(), 12);
  EXPECT_NE(rep.messages().back().find("removed 8 unused vertices"), std::string::npos);
}

TEST(RepairMesh, RejectsInvalidMeshes) {
  TriangleMesh m = cube(100);
  m.positions[3].y() = std::nan("");
  try {
    repairMesh(m);
    FAIL() << "no exception";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("vertex 3 has a non-finite coordinate"), std::string::npos) << e.what();
  }
  m = cube(100);
  m.triangles[4][2] = 8;
  EXPECT_THROW(repairMesh(m), InputError);
  m = cube(100);
  m.vertex_properties["T"] = {1, 2};
  try {
    requireValidMesh(m, "leg.ply");
    FAIL() << "no exception";
  } catch (const InputError& e) {
    EXPECT_STREQ(e.what(), "leg.ply: vertex property 'T' has 2 values for 8 vertices");
  }
}

TEST(RepairMesh, CleanMeshIsUntouched) {
  TriangleMesh m = testing::torus(50, 15, 32, 16);
  const TriangleMesh before = m;
  const RepairReport rep = repairMesh(m);
  EXPECT_FALSE(rep.changedAnything());
  EXPECT_TRUE(rep.messages().empty());
  EXPECT_EQ(m.positions, before.positions);
  EXPECT_EQ(m.triangles, before.triangles);
}

TEST(Progress, InspectAndRepairReportAndCancel) {
  std::vector<double> seen;
  const Progress record = [&](std::string_view stage, double fraction) {
    EXPECT_TRUE(stage == "inspect" || stage == "repair");
    seen.push_back(fraction);
    return true;
  };
  inspectMesh(cube(100), {.progress = record});
  EXPECT_EQ(seen, (std::vector<double>{0.0, 0.2, 1.0}));
  seen.clear();
  TriangleMesh m = cube(100);
  repairMesh(m, {.progress = record});
  ASSERT_EQ(seen.size(), 7u);
  EXPECT_TRUE(std::is_sorted(seen.begin(), seen.end()));
  EXPECT_EQ(seen.back(), 1.0);

  const Progress stop = [](std::string_view, double fraction) { return fraction < 0.5; };
  EXPECT_THROW(inspectMesh(cube(100), {.progress = stop}), Cancelled);
  EXPECT_THROW(repairMesh(m, {.progress = stop}), Cancelled);
}

// 1-to-4 midpoint subdivision (shared midpoints), to grow a real mesh for the timing check.
TriangleMesh subdivide(const TriangleMesh& in) {
  TriangleMesh out;
  out.positions = in.positions;
  std::map<std::pair<uint32_t, uint32_t>, uint32_t> mid;
  auto midpoint = [&](uint32_t a, uint32_t b) {
    const auto key = std::minmax(a, b);
    auto [it, inserted] = mid.try_emplace({key.first, key.second}, static_cast<uint32_t>(out.positions.size()));
    if (inserted) out.positions.push_back(0.5 * (in.positions[a] + in.positions[b]));
    return it->second;
  };
  for (const auto& t : in.triangles) {
    const uint32_t ab = midpoint(t[0], t[1]), bc = midpoint(t[1], t[2]), ca = midpoint(t[2], t[0]);
    out.triangles.push_back({t[0], ab, ca});
    out.triangles.push_back({ab, t[1], bc});
    out.triangles.push_back({ca, bc, t[2]});
    out.triangles.push_back({ab, bc, ca});
  }
  return out;
}

TEST(RealMeshes, SkinOrientationIsRepaired) {
  CASTFORGE_SKIP_WITHOUT_SHARED_DATA();
  TriangleMesh skin = readMesh(CASTFORGE_SHARED_MESH("lower-leg-openlimb-mean-skin.stl"));
  const MeshReport before = inspectMesh(skin);
  // Measured: the OpenLimb mean skin has a few faces wound against their neighbors (26 edges).
  EXPECT_EQ(before.inconsistent_edges, 26u);
  EXPECT_TRUE(before.manifold);
  EXPECT_TRUE(before.self_intersecting_pairs.empty());
  const RepairReport rep = repairMesh(skin);
  EXPECT_EQ(rep.faces_flipped, 19u);
  EXPECT_EQ(rep.merged_vertices, 0u);  // readMesh merged already
  EXPECT_EQ(rep.degenerate_faces_removed + rep.duplicate_faces_removed + rep.vertices_duplicated, 0u);
  const MeshReport after = inspectMesh(skin);
  EXPECT_EQ(after.inconsistent_edges, 0u);
  EXPECT_EQ(after.faces, before.faces);
  EXPECT_DOUBLE_EQ(after.area, before.area);
  EXPECT_EQ(after.boundaryLoopCount(), 1u);
  EXPECT_EQ(*after.genus, 0);
}

TEST(RealMeshes, InspectsASubdividedSkinOfThreeHundredThousandFaces) {
  CASTFORGE_SKIP_WITHOUT_SHARED_DATA();
  const TriangleMesh skin = readMesh(CASTFORGE_SHARED_MESH("lower-leg-openlimb-mean-skin.stl"));
  const TriangleMesh big = subdivide(subdivide(skin));  // 16 x 19161 = 306576 faces
  ASSERT_EQ(big.faceCount(), 16 * skin.faceCount());
  const MeshReport r = inspectMesh(big);
  // Subdivision keeps the topology: same genus, loops, and area to rounding.
  EXPECT_EQ(r.boundaryLoopCount(), 1u);
  EXPECT_EQ(*r.genus, 0);
  EXPECT_NEAR(r.area, totalArea(skin), 1e-9 * r.area);
  EXPECT_TRUE(r.self_intersecting_pairs.empty());
}

}  // namespace
}  // namespace castforge::mesh

// A micro-triangle (a vertex 2 microns from its neighbour, as a plane cut leaves) is collapsed; the
// mesh stays manifold with its boundary where it was.
TEST(CollapseShortEdges, removes_a_micro_edge_and_keeps_the_boundary) {
  using namespace castforge::mesh;
  TriangleMesh m;
  const int n = 6;
  for (int j = 0; j <= n; ++j)
    for (int i = 0; i <= n; ++i) m.positions.emplace_back(i, j, 0.0);
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      const uint32_t a = j * (n + 1) + i, b = a + 1, c = a + n + 1, d = c + 1;
      m.triangles.push_back({a, b, d});
      m.triangles.push_back({a, d, c});
    }
  // Split edge (a, b) by a vertex 2 microns from a: the faces on the edge become two each.
  auto splitNear = [&](uint32_t a, uint32_t b) {
    const uint32_t mid = uint32_t(m.positions.size());
    m.positions.push_back(m.positions[a] + 0.002 * (m.positions[b] - m.positions[a]).normalized());
    const std::size_t F = m.faceCount();
    for (std::size_t f = 0; f < F; ++f)
      for (int k = 0; k < 3; ++k) {
        auto& t = m.triangles[f];
        const uint32_t p = t[k], q = t[(k + 1) % 3], r = t[(k + 2) % 3];
        if ((p == a && q == b) || (p == b && q == a)) {
          t = {p, mid, r};
          m.triangles.push_back({mid, q, r});
          break;
        }
      }
  };
  splitNear(3 * (n + 1) + 3, 3 * (n + 1) + 4);  // interior edge: two faces become four
  splitNear(0, 1);                              // boundary edge: one face becomes two
  const std::size_t faces = m.faceCount();
  const std::size_t collapsed = collapseShortEdges(m, 0.01);
  EXPECT_EQ(collapsed, 2u);
  EXPECT_EQ(m.faceCount(), faces - 3);  // back to the grid: 2 + 1 faces fewer
  EXPECT_EQ(m.vertexCount(), std::size_t((n + 1) * (n + 1)));
  const MeshReport r = inspectMesh(m, {.self_intersections = true});
  EXPECT_TRUE(r.manifold);
  EXPECT_EQ(r.boundary_loops.size(), 1u);
  EXPECT_EQ(r.degenerate_faces, 0u);
  EXPECT_TRUE(r.self_intersecting_pairs.empty());
  EXPECT_EQ(collapseShortEdges(m, 0.01), 0u);
}

