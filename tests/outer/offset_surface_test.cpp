// S_o: the cast region offset by the inner layer's thickness, free of self-intersections.

#include "outer/offset_surface.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "mesh/limb_region.h"
#include "mesh/mesh_io.h"
#include "mesh/mesh_repair.h"
#include "mesh/scan_preparation.h"
#include "support/test_support.h"
#include "outer_test_meshes.h"
#include "sample/body_part.h"

namespace castforge::outer {
namespace {

TEST(OffsetSurface, of_a_tube_is_the_tube_one_mm_wider_with_the_same_ends) {
  mesh::TriangleMesh tube = test::openTube(35, 200, 96, 100);
  tube.vertex_properties["rho"] = std::vector<double>(tube.vertexCount(), 0.5);
  const OffsetSurface s = offsetSurface(tube, {.offset_mm = 1.0});
  double worst = 0;
  for (const auto& p : s.surface.positions) worst = std::max(worst, std::abs(std::hypot(p.x(), p.y()) - 36));
  EXPECT_LT(worst, 0.05);  // the polygon's vertex normals: radius 36 at the vertices
  EXPECT_NEAR(s.min_distance_mm, 1.0, 1e-3);
  EXPECT_EQ(s.self_intersecting_pairs, 0u);
  EXPECT_EQ(s.surface.vertex_properties.at("rho").size(), s.surface.vertexCount());
  const mesh::TriangleMesh fine = test::openTube(35, 200, 192, 200);  // 76,800 faces, remeshed to 30,000
  const OffsetSurface r = offsetSurface(fine, {.offset_mm = 1.0, .target_faces = 30000});
  EXPECT_TRUE(r.remeshed);
  EXPECT_LT(double(r.surface.faceCount()), 0.6 * fine.faceCount());  // a regular grid's count jumps with the edge
  EXPECT_EQ(mesh::inspectMesh(r.surface, {.self_intersections = false}).boundary_loops.size(), 2u);
  for (const auto& p : r.surface.positions) EXPECT_NEAR(std::hypot(p.x(), p.y()), 36, 0.05);
}

TEST(OffsetSurface, of_every_sample_cast_region_is_one_mm_out_and_does_not_intersect_itself) {
  for (auto part : {sample::BodyPart::Forearm, sample::BodyPart::LowerLeg, sample::BodyPart::Neck}) {
    const mesh::TriangleMesh region = sample::generateSample(part, {.target_triangles = 30000});
    const OffsetSurface s = offsetSurface(region, {});
    std::printf("  %s: %zu faces, S_o %.4f..%.4f mm from the region, %zu vertices stepped on past the normal step, "
                "%.0f ms\n",
                std::string(sample::bodyPartName(part)).c_str(), s.surface.faceCount(), s.min_distance_mm,
                s.max_distance_mm, s.corrected_vertices, s.ms);
    EXPECT_EQ(s.self_intersecting_pairs, 0u);
    EXPECT_GT(s.min_distance_mm, 0.999);
    EXPECT_LT(s.max_distance_mm, 1.01);
  }
  // Remeshed to the facet counts of the paper's Table 1 (28.6k forearm, 63.8k lower leg).
  for (auto [part, faces] : {std::pair{sample::BodyPart::Forearm, std::size_t(28600)}, {sample::BodyPart::LowerLeg, std::size_t(63800)}}) {
    const mesh::TriangleMesh region = sample::generateSample(part, {.target_triangles = 120000});
    const OffsetSurface s = offsetSurface(region, {.target_faces = faces});
    std::printf("  %s remeshed to %zu faces (target %zu), %.0f ms\n", std::string(sample::bodyPartName(part)).c_str(),
                s.surface.faceCount(), faces, s.ms);
    EXPECT_NEAR(double(s.surface.faceCount()), double(faces), 0.05 * faces);
    EXPECT_EQ(mesh::inspectMesh(s.surface, {.self_intersections = false}).boundary_loops.size(), 2u);
  }
}

// The real scans, prepared and cut as castforge outer-layer does: their cut ends carry micro-triangles
// (a plane passing microns from a vertex) that fold under the offset until collapsed, and slivers
// whose tilted normals need the averaged directions.
TEST(OffsetSurface, of_the_real_scans_cast_regions_does_not_intersect_itself) {
  CASTFORGE_SKIP_WITHOUT_SHARED_DATA();
  for (const char* name : {"lower-leg-ampscan.stl", "lower-leg-openlimb-mean-skin.stl"}) {
    mesh::TriangleMesh scan = mesh::readMesh(CASTFORGE_SHARED_MESH(name));
    mesh::prepareScan(scan, {}, name);
    const mesh::LimbRegion region = mesh::limbRegion(scan, 0.08);
    const OffsetSurface s = offsetSurface(region.mesh, {});
    std::printf("  %s: %zu faces; %zu micro-edges collapsed, %zu crossing face pairs at first, %d repair rounds; S_o "
                "%.4f..%.4f mm from the region\n",
                name, region.mesh.faceCount(), s.collapsed_edges, s.self_intersecting_pairs, s.repair_rounds,
                s.min_distance_mm, s.max_distance_mm);
    EXPECT_GT(s.min_distance_mm, 0.999) << name;
    EXPECT_LT(s.max_distance_mm, 1.05) << name;
    EXPECT_EQ(mesh::inspectMesh(s.surface, {.self_intersections = true}).self_intersecting_pairs.size(), 0u) << name;
    EXPECT_EQ(mesh::inspectMesh(s.surface, {.self_intersections = false}).boundary_loops.size(), 2u) << name;
  }
}

}  // namespace
}  // namespace castforge::outer
