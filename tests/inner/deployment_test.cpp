// The linkage deployed on the swollen and the normal limb, and its planar rest state (CF Eq. 5-9).

#include "inner/deployment.h"

#include <gtest/gtest.h>

#include <chrono>
#include <cstdio>

#include "inner/flattening.h"
#include "inner/linkage.h"
#include "inner/normal_shape.h"
#include "inner/planar_layout.h"
#include "inner/seam_cut.h"
#include "mesh/limb_axis.h"
#include "sample/body_part.h"

namespace castforge::inner {
namespace {

TEST(InnerChain, forearm_with_the_predicted_normal_shape_is_in_tension_on_both) {
  const auto t0 = std::chrono::steady_clock::now();
  const mesh::TriangleMesh region = sample::generateSample(sample::BodyPart::Forearm, {.target_triangles = 20000});
  const mesh::LimbAxis axis = mesh::limbAxis(region);
  const mesh::TriangleMesh normal = swellAlongNormals(region, axis, {}, -1.0);
  const SeamCut cut = cutAlongSeam(region, axis, {});
  const Flattening flat = flattenDisk(cut.disk, cut.boundary, cut.seam_pairs);
  const Linkage L = buildLinkage(cut, flat, {});
  std::printf("  linkage %d x %d, %zu joints, %zu triangles, %zu openings, planar edge %.3f, edges %.3f..%.3f mm, ends %zu/%zu, seams %zu/%zu\n",
              L.rows, L.columns, L.joints.size(), L.triangles.size(), L.openings.size(), L.planar_edge_mm, L.min_edge_mm,
              L.max_edge_mm, L.end_joints[0].size(), L.end_joints[1].size(), L.seam_joints[0].size(), L.seam_joints[1].size());
  const EndLoops ends = endLoops(cut);
  SwollenDeploymentOptions so;
  so.solver.backend = gpu::Backend::Cpu;
  const Deployment on_s = deployOnSwollen(L, region, ends, so);
  NormalDeploymentOptions no;
  no.solver.backend = gpu::Backend::Cpu;
  const Deployment on_n = deployOnNormal(L, on_s, normal, ends, no);
  for (const auto* d : {&on_s, &on_n}) {
    std::printf("  deployment: %zu solves, iterations", d->solves.size());
    for (const auto& s : d->solves) std::printf(" %d (%.0f ms)", s.iterations, s.ms);
    std::printf(", distance mean %.4f max %.4f mm, edge error %.2e, ends %.3f mm\n", d->distance_mean_mm, d->distance_max_mm,
                d->edge_error_max, d->end_distance_max_mm);
  }
  const std::vector<double> a_s = openingAreas(L, on_s.joints), a_n = openingAreas(L, on_n.joints);
  const std::vector<double> a_max = maxOpeningAreas(L, on_s.rest_lengths);
  std::vector<double> bound(a_s.size());
  for (std::size_t h = 0; h < bound.size(); ++h) bound[h] = std::min(a_s[h], a_n[h]);
  const PlanarLayout P = planarLayout(L, on_s.rest_lengths, bound, a_max, {});
  std::printf("  planar: feasible %d, violation %.2e, edge error %.2e, overlaps %zu, min angle %.1f, %d iterations, %.0f ms\n",
              P.feasible, P.max_violation, P.edge_error_max, P.overlaps, P.min_angle_deg_used, P.iterations, P.ms);
  double rs_min = 1e9, rs_max = -1e9, rn_min = 1e9, rn_max = -1e9;
  for (std::size_t h = 0; h < bound.size(); ++h) {
    const double rs = (a_s[h] - P.opening_areas[h]) / (a_max[h] - P.opening_areas[h]);
    const double rn = (a_n[h] - P.opening_areas[h]) / (a_max[h] - P.opening_areas[h]);
    rs_min = std::min(rs_min, rs), rs_max = std::max(rs_max, rs), rn_min = std::min(rn_min, rn), rn_max = std::max(rn_max, rn);
  }
  std::printf("  expansion ratio on S %.3f..%.3f, on S_n %.3f..%.3f; %.0f ms in all\n", rs_min, rs_max, rn_min, rn_max,
              std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
  EXPECT_GT(rs_min, 0);
  EXPECT_LT(rs_max, 1);
  EXPECT_GT(rn_min, 0);
  EXPECT_LT(rn_max, 1);
  EXPECT_LT(on_n.edge_error_max, 1e-3);
  EXPECT_LT(P.edge_error_max, 1e-3);
  EXPECT_EQ(P.overlaps, 0u);
  EXPECT_LT(on_s.distance_mean_mm, 0.5);
  EXPECT_LT(on_n.distance_mean_mm, 0.5);
}

}  // namespace
}  // namespace castforge::inner
