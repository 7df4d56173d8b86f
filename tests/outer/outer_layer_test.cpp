// The outer layer stage on the forearm sample: S_o, CVT, holes, Eq. 4's thickness loop under the
// 3-point preset against a uniform layer of the same peak stress, and the two perforated pieces.

#include "outer/outer_layer.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cstdio>

#include "mesh/mesh_repair.h"
#include "sample/body_part.h"
#include "thermal/sensitivity.h"
#include "thermal/synthetic_capture.h"

namespace castforge::outer {
namespace {

mesh::TriangleMesh regionWithRho(sample::BodyPart part, std::size_t triangles) {
  mesh::TriangleMesh region = sample::generateSample(part, {.target_triangles = triangles});
  const thermal::ThermalFields f = thermal::syntheticThermalFields(region, {.part = part});
  const auto s = thermal::computeSensitivity(region, f.T, f.tau, thermal::alphaForBodyPart(part));
  region.vertex_properties["C"] = s.C;
  region.vertex_properties["rho"] = s.rho;
  return region;
}

TEST(OuterLayer, forearm_thickness_rises_only_where_stress_exceeded_chi_and_beats_a_uniform_layer) {
  const mesh::TriangleMesh region = regionWithRho(sample::BodyPart::Forearm, 30000);
  OuterLayerOptions o = outerLayerOptions(fea::materialPreset(fea::MaterialPreset::PLA));
  o.cvt.backend = gpu::Backend::Cpu;
  // At the preset's 200 N the 2 mm layer peaks at 16 MPa, below chi = 25 MPa, and the loop has nothing
  // to do; at 400 N (a patient leaning on the cast) 2 mm is over-stressed at the rig's middle.
  o.thickness.analysis.three_point.load_n = 400;
  const OuterLayer layer = buildOuterLayer(region, mesh::limbAxis(region), o);
  const auto& t = layer.thickness;
  std::printf("  forearm: S_o %zu faces; %zu sites, %d CVT iterations, E %.4g; %zu holes, %zu solid cells; %.2f s\n",
              layer.offset.surface.faceCount(), layer.cvt.sites.size(), layer.cvt.iterations, layer.cvt.cells.total_energy,
              layer.hollowed.holes, layer.hollowed.solid_cells, layer.surface_s);
  for (const auto& h : t.history)
    std::printf("    iteration %d: t %.2f..%.2f mm (mean %.2f), %.1f g, peak %.2f MPa, %zu risky voxels, %zu risky vertices "
                "(%.0f + %.0f ms)\n",
                h.iteration, h.t_min_mm, h.t_max_mm, h.t_mean_mm, h.weight_g, h.peak_von_mises_mpa, h.risky_voxels,
                h.risky_vertices, h.solid_ms, h.fea_ms);
  std::printf("  loop: %s after %zu FEA runs, %.2f s; final %.1f g, peak %.2f MPa (chi %.0f)\n", t.stop_reason.c_str(),
              t.history.size(), layer.thickness_s, t.solid.weight_g, t.analysis.peak_von_mises_mpa, t.sigma_bar_mpa);
  ASSERT_TRUE(layer.uniform);
  std::printf("  uniform layer at the same peak: t %.2f mm, %.1f g, peak %.2f MPa (%d FEA runs, %.1f s)\n",
              layer.uniform->thickness_mm, layer.uniform->solid.weight_g, layer.uniform->analysis.peak_von_mises_mpa,
              layer.uniform->solid_builds, layer.uniform_s);
  std::printf("  pieces: %zu + %zu components, %d + %d tie hole pairs, %.1f s\n", layer.pieces.components_a,
              layer.pieces.components_b, layer.pieces.tie_pairs_per_seam[0], layer.pieces.tie_pairs_per_seam[1], layer.split_s);
  // Thickness rose only within the Gaussian's reach (3 sigma) of vertices that were over-stressed.
  const mesh::TriangleMesh& s_h = layer.hollowed.surface;
  std::vector<Eigen::Vector3d> risky;
  for (std::size_t v = 0; v < s_h.vertexCount(); ++v)
    if (t.ever_risky[v]) risky.push_back(s_h.positions[v]);
  std::size_t raised = 0;
  for (std::size_t v = 0; v < s_h.vertexCount(); ++v) {
    if (t.thickness_mm[v] <= o.thickness.t_min_mm + 1e-9) continue;
    ++raised;
    double nearest = 1e300;
    for (const auto& p : risky) nearest = std::min(nearest, (p - s_h.positions[v]).norm());
    EXPECT_LE(nearest, 3 * o.thickness.gaussian_sigma_mm + 1e-9) << "vertex " << v;
  }
  EXPECT_GT(raised, 0u);
  EXPECT_LT(raised, s_h.vertexCount());
  if (t.risky_set_empty) {
    EXPECT_LE(t.analysis.peak_von_mises_mpa, t.sigma_bar_mpa);
  } else {
    EXPECT_NE(t.stop_reason.find("t_max reached"), std::string::npos) << t.stop_reason;
  }
  // Lighter than the uniform layer with the same peak stress.
  EXPECT_LE(layer.uniform->analysis.peak_von_mises_mpa, t.analysis.peak_von_mises_mpa * 1.001);
  EXPECT_LT(t.solid.weight_g, layer.uniform->solid.weight_g);
  // Two closed, manifold pieces with cable-tie holes on both seams.
  for (const auto* half : {&layer.pieces.half_a, &layer.pieces.half_b}) {
    const mesh::MeshReport r = mesh::inspectMesh(*half, {.self_intersections = false});
    EXPECT_TRUE(r.closed);
    EXPECT_TRUE(r.manifold);
    EXPECT_EQ(r.components, 1u);
  }
  EXPECT_GE(layer.pieces.tie_pairs_per_seam[0], 2);
  EXPECT_GE(layer.pieces.tie_pairs_per_seam[1], 2);
}

}  // namespace
}  // namespace castforge::outer
