// Scan preparation (mesh::prepareScan) and the unit rule (mesh::resolveLimbUnits): loose parts,
// scanner holes, non-manifold vertices, coarse scans, and scans in other units.
#include "mesh/scan_preparation.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <numbers>

#include "core/error.h"
#include "mesh/limb_axis.h"
#include "mesh/mesh_repair.h"
#include "mesh_test_meshes.h"

namespace castforge::mesh {
namespace {

double area(const TriangleMesh& m) {
  double a = 0;
  for (const auto& t : m.triangles)
    a += 0.5 * (m.positions[t[1]] - m.positions[t[0]]).cross(m.positions[t[2]] - m.positions[t[0]]).norm();
  return a;
}

void append(TriangleMesh& to, const TriangleMesh& part) {
  const uint32_t base = uint32_t(to.positions.size());
  to.positions.insert(to.positions.end(), part.positions.begin(), part.positions.end());
  for (auto t : part.triangles) to.triangles.push_back({t[0] + base, t[1] + base, t[2] + base});
}

/// A forearm-sized tube (r 35 mm, 250 mm, edges about 1.6 mm) with what a scanner leaves: a 3-triangle
/// hole in the middle, a loose 10 mm cube beside it, and a stray triangle touching the tube at one
/// vertex (a non-manifold vertex).
TriangleMesh damagedScan(double* intact_area) {
  TriangleMesh m = testing::tube(35, 0, 250, 140, 160);
  *intact_area = area(m);
  // The hole: three consecutive faces of one strip, away from the ends.
  const std::size_t first = 2 * (80 * 140 + 20);
  m.triangles.erase(m.triangles.begin() + std::ptrdiff_t(first), m.triangles.begin() + std::ptrdiff_t(first + 3));
  TriangleMesh cube = testing::cube(10);
  for (auto& p : cube.positions) p += Eigen::Vector3d(80, 0, 100);
  append(m, cube);
  // The stray triangle shares vertex (ring 40, index 70) of the tube and sticks out.
  const uint32_t shared = 40 * 140 + 70;
  const Eigen::Vector3d p = m.positions[shared];
  const uint32_t a = uint32_t(m.positions.size());
  m.positions.push_back(p + Eigen::Vector3d(-5, 0, 3));
  m.positions.push_back(p + Eigen::Vector3d(-5, 0, -3));
  m.triangles.push_back({shared, a, a + 1});
  return m;
}

TEST(ScanPreparation, keeps_the_skin_fills_the_small_hole_and_splits_the_non_manifold_vertex) {
  double intact = 0;
  TriangleMesh scan = damagedScan(&intact);
  const MeshReport before = inspectMesh(scan, {.self_intersections = false});
  EXPECT_FALSE(before.manifold);
  EXPECT_EQ(before.components, 2u);  // the cube; the stray triangle hangs on the tube by a vertex
  ScanPreparationOptions options;
  options.remesh = false;  // the tube's triangles are already the working resolution
  const ScanPreparation prep = prepareScan(scan, options, "scan.obj");
  const MeshReport after = inspectMesh(scan, {.self_intersections = false});
  EXPECT_TRUE(after.manifold);
  EXPECT_EQ(after.components, 1u);
  ASSERT_EQ(after.boundary_loops.size(), 2u);  // the two ends, nothing else
  for (const auto& loop : after.boundary_loops) EXPECT_NEAR(loop.length, 140 * testing::tubeChord(35, 140), 1e-6);
  EXPECT_EQ(prep.open_loops_kept, 2u);
  ASSERT_EQ(prep.filled_hole_perimeters_mm.size(), 1u);
  EXPECT_LT(prep.filled_hole_perimeters_mm[0], 15.0);  // 5 edges of about 1.6 to 2.2 mm
  EXPECT_GE(prep.fill_faces_added, 3u);
  EXPECT_EQ(prep.unfaired_holes, 0u);
  EXPECT_EQ(prep.repair.components_removed, 2u);  // the cube and the stray triangle once split off
  EXPECT_NEAR(prep.dropped_area_mm2, 600 + 15, 1e-6);
  EXPECT_NEAR(area(scan), intact, 1e-3 * intact);  // the filled hole gives back the missing area
  EXPECT_FALSE(prep.remeshed);
  const auto lines = prep.lines();
  const auto has = [&](const std::string& text) {
    return std::any_of(lines.begin(), lines.end(), [&](const std::string& l) { return l.find(text) != std::string::npos; });
  };
  EXPECT_TRUE(has("dropped 2 other parts")) << ::testing::PrintToString(lines);
  EXPECT_TRUE(has("filled 1 hole of the scan")) << ::testing::PrintToString(lines);
}

TEST(ScanPreparation, a_coarse_scan_is_remeshed_with_its_boundary_and_properties_kept) {
  // A 457-triangle-like splint: 24 segments x 6 rings, edges 9 mm around and 50 mm along.
  TriangleMesh scan = testing::tube(35, 0, 250, 24, 6);
  scan.vertex_properties["height"].resize(scan.vertexCount());
  for (std::size_t v = 0; v < scan.vertexCount(); ++v) scan.vertex_properties["height"][v] = scan.positions[v].z();
  ScanPreparationOptions options;
  options.target_edge_mm = 4;  // coarser than the default, to keep the test fast
  const ScanPreparation prep = prepareScan(scan, options, "splint.stl");
  ASSERT_TRUE(prep.remeshed);
  EXPECT_GT(prep.median_edge_before_mm, 8.0);
  EXPECT_NEAR(prep.median_edge_after_mm, 4.0, 1.0);
  EXPECT_GT(prep.faces_after, 10 * prep.faces_before);
  const MeshReport after = inspectMesh(scan, {.self_intersections = true});
  EXPECT_TRUE(after.manifold);
  EXPECT_EQ(after.components, 1u);
  EXPECT_TRUE(after.self_intersecting_pairs.empty());
  ASSERT_EQ(after.boundary_loops.size(), 2u);
  // The ends stay where they were: every boundary vertex on an end plane, on the original polygon.
  for (const auto& loop : after.boundary_loops)
    for (uint32_t v : loop.vertices) {
      const Eigen::Vector3d& p = scan.positions[v];
      EXPECT_TRUE(std::abs(p.z()) < 1e-9 || std::abs(p.z() - 250) < 1e-9) << p.transpose();
      EXPECT_LE(std::hypot(p.x(), p.y()), 35 + 1e-9);
      EXPECT_GE(std::hypot(p.x(), p.y()), 35 * std::cos(std::numbers::pi / 24) - 1e-9);
    }
  // Properties follow (nearest old vertex): within one old edge of the true height.
  ASSERT_EQ(scan.vertex_properties.at("height").size(), scan.vertexCount());
  for (std::size_t v = 0; v < scan.vertexCount(); ++v)
    EXPECT_NEAR(scan.vertex_properties.at("height")[v], scan.positions[v].z(), 25.0 + 1e-9);
}

TEST(ScanPreparation, an_even_scan_at_the_working_resolution_is_left_as_it_is) {
  TriangleMesh scan = testing::tube(35, 0, 250, 140, 160);
  const TriangleMesh original = scan;
  const ScanPreparation prep = prepareScan(scan, {}, "scan.stl");
  EXPECT_FALSE(prep.remeshed);
  EXPECT_TRUE(prep.lines().empty());
  EXPECT_EQ(scan.positions, original.positions);
  EXPECT_EQ(scan.triangles, original.triangles);
}

TEST(ScanPreparation, options_out_of_range_are_refused_with_their_field) {
  ScanPreparationOptions o;
  o.target_edge_mm = 0;
  try {
    validate(o, "input");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("input.target_edge_mm = 0"), std::string::npos) << e.what();
  }
  o = {};
  o.max_hole_perimeter_mm = -1;
  EXPECT_THROW(validate(o, "input"), InputError);
}

TEST(LimbUnits, auto_keeps_millimetres_and_finds_the_one_other_unit_that_makes_a_limb) {
  TriangleMesh arm = testing::tube(35, 0, 250, 24, 6);
  EXPECT_EQ(resolveLimbUnits(arm, "auto", "arm.stl", "--units").unit, "mm");
  EXPECT_FALSE(resolveLimbUnits(arm, "auto", "arm.stl", "--units").guessed);
  TriangleMesh metres = arm;
  for (auto& p : metres.positions) p /= 1000;
  const LimbUnits m = resolveLimbUnits(metres, "auto", "arm.stl", "--units");
  EXPECT_EQ(m.unit, "m");
  EXPECT_DOUBLE_EQ(m.scale_to_mm, 1000);
  EXPECT_TRUE(m.guessed);
  EXPECT_NE(m.warning.find("read as m (--units = auto): the scan spans 0.25 m = 250 mm"), std::string::npos) << m.warning;
  // 25 units: 250 mm in cm or 635 mm in inches: ambiguous, refused with both.
  TriangleMesh ambiguous = arm;
  for (auto& p : ambiguous.positions) p /= 10;
  try {
    resolveLimbUnits(ambiguous, "auto", "arm.stl", "--units");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("a limb in cm (250 mm) or in (635 mm); say which with --units"), std::string::npos)
        << e.what();
  }
  TriangleMesh micro = arm;
  for (auto& p : micro.positions) p *= 1000;
  EXPECT_THROW(resolveLimbUnits(micro, "auto", "arm.stl", "--units"), InputError);
  // An explicit unit is taken as given.
  EXPECT_DOUBLE_EQ(resolveLimbUnits(ambiguous, "in", "arm.stl", "--units").scale_to_mm, 25.4);
  EXPECT_THROW(resolveLimbUnits(arm, "ft", "arm.stl", "--units"), InputError);
}

}  // namespace
}  // namespace castforge::mesh
