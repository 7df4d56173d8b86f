// The inner layer end to end on the forearm sample with the predicted normal shape (the issue's
// first Must-show), and its sheet.

#include "inner/inner_layer.h"

#include <gtest/gtest.h>

#include <cstdio>

#include "inner/normal_shape.h"
#include "mesh/limb_axis.h"
#include "mesh/mesh_repair.h"
#include "sample/body_part.h"

namespace castforge::inner {
namespace {

void printLayer(const char* name, const InnerLayer& r) {
  std::printf("  %s: lattice %d x %d (edges %.2f..%.2f mm on the limb), %zu triangles, %zu openings; expansion ratio on S %.3f..%.3f, "
              "on S_n %.3f..%.3f; edge error %.2e (S_n %.2e, flat %.2e); distance to S %.4f / %.4f mm, to S_n %.4f / %.4f mm; "
              "S_n edge error before the rigid solve %.2e (%d rigid-solve iterations); flat: feasible %d, min angle %.0f deg (%d reductions, %d iterations), %zu overlaps; sheet %zu parts, %zu outlines, %zu stitch holes; BFF angle "
              "distortion %.3f deg mean; %.2f s (S %.2f, S_n %.2f, flat %.2f, sheet %.2f)\n",
              name, r.linkage.columns, r.linkage.rows, r.linkage.min_edge_mm, r.linkage.max_edge_mm, r.linkage.triangles.size(),
              r.linkage.openings.size(), r.expansion_swollen_range.min, r.expansion_swollen_range.max, r.expansion_normal_range.min,
              r.expansion_normal_range.max, r.edge_length_error_max, r.on_normal.edge_error_max, r.planar.edge_error_max,
              r.on_swollen.distance_mean_mm, r.on_swollen.distance_max_mm, r.on_normal.distance_mean_mm, r.on_normal.distance_max_mm, r.on_normal.edge_error_after_solve, r.on_normal.rigid_iterations,
              r.planar.feasible, r.planar.min_angle_deg_used, r.planar.angle_reductions, r.planar.iterations, r.planar.overlaps, r.sheet.parts, r.sheet.outlines.size(),
              r.sheet.stitch_holes, r.flattening.angle_distortion_mean_deg, r.timings.total_s, r.timings.swollen_s, r.timings.normal_s,
              r.timings.planar_s, r.timings.sheet_s);
}

void expectMustShow(const InnerLayer& r) {
  EXPECT_TRUE(r.in_tension);
  EXPECT_GT(r.expansion_swollen_range.min, 0);
  EXPECT_LT(r.expansion_swollen_range.max, 1);
  EXPECT_GT(r.expansion_normal_range.min, 0);
  EXPECT_LT(r.expansion_normal_range.max, 1);
  EXPECT_LT(r.edge_length_error_max, 1e-3);  // the rigid triangles within 0.1 % in all three states
  EXPECT_EQ(r.planar.overlaps, 0u);
  EXPECT_LT(r.on_swollen.distance_mean_mm, 0.5);
  EXPECT_LT(r.on_normal.distance_mean_mm, 0.5);
  EXPECT_GE(r.linkage.min_edge_mm, 8.0 - 1e-9);
  EXPECT_EQ(r.sheet.parts, 1u);
  const mesh::MeshReport solid = mesh::inspectMesh(r.sheet.solid, {.self_intersections = false});
  EXPECT_TRUE(solid.closed);
  EXPECT_TRUE(solid.manifold);
}

TEST(InnerLayer, forearm_with_the_predicted_normal_shape_is_in_tension_on_both) {
  const mesh::TriangleMesh region = sample::generateSample(sample::BodyPart::Forearm, {.target_triangles = 20000});
  const mesh::LimbAxis axis = mesh::limbAxis(region);
  const mesh::TriangleMesh normal = swellAlongNormals(region, axis, {}, -1.0);
  InnerLayerOptions o;
  o.backend = gpu::Backend::Cpu;
  const InnerLayer r = buildInnerLayer(region, axis, normal, o);
  printLayer("forearm", r);
  expectMustShow(r);
}

}  // namespace
}  // namespace castforge::inner
