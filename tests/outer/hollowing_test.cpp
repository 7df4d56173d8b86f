// B-spline holes: each hole's cut lies at least r from its cell's border, the curve has no corner,
// the hollowed surface is a manifold with one boundary loop per hole, and its solid is closed.

#include "outer/hollowing.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numbers>

#include "mesh/mesh_repair.h"
#include "outer/cvt.h"
#include "outer_test_meshes.h"
#include "solid/cast_solid.h"

namespace castforge::outer {
namespace {

TEST(ClosedCubicBSpline, of_a_square_is_a_smooth_curve_inside_it) {
  const std::vector<Eigen::Vector2d> square = {{0, 0}, {10, 0}, {10, 10}, {0, 10}};
  std::vector<double> kappa;
  const auto curve = closedCubicBSpline(square, 0.25, &kappa);
  ASSERT_EQ(curve.size(), kappa.size());
  ASSERT_GE(curve.size(), 160u);
  for (const auto& p : curve) {
    EXPECT_GT(p.x(), 0);
    EXPECT_LT(p.x(), 10);
    EXPECT_GT(p.y(), 0);
    EXPECT_LT(p.y(), 10);
  }
  // Uniform cubic B-spline of a square: at a segment's start, (P0 + 4 P1 + P2) / 6.
  EXPECT_NEAR((curve[0] - Eigen::Vector2d(10.0 / 6, 10.0 / 6)).norm(), 0, 1e-12);
  // Total turning of a closed convex curve: 360 degrees.
  double turning = 0;
  for (std::size_t k = 0; k < curve.size(); ++k) {
    const Eigen::Vector2d e1 = curve[k] - curve[(k + curve.size() - 1) % curve.size()];
    const Eigen::Vector2d e2 = curve[(k + 1) % curve.size()] - curve[k];
    turning += std::atan2(e1.x() * e2.y() - e1.y() * e2.x(), e1.dot(e2));
  }
  EXPECT_NEAR(turning * 180 / std::numbers::pi, 360, 1e-9);
}

struct TubeCvt {
  mesh::TriangleMesh tube = test::openTube(35, 200, 220, 200);
  std::vector<double> rho;
  CvtResult cvt;
  RestrictedVoronoiDiagram diagram;
  explicit TubeCvt(int sites) {
    rho.resize(tube.vertexCount());
    for (std::size_t v = 0; v < rho.size(); ++v) rho[v] = 0.3 + 0.7 * std::pow(std::sin(tube.positions[v].z() / 30), 2);
    CvtOptions o;
    o.sites = sites;
    o.backend = gpu::Backend::Cpu;
    o.method = CvtMethod::Lbfgs;
    o.max_iterations = 60;
    RestrictedVoronoi rvd(tube, rho, {.backend = gpu::Backend::Cpu});
    cvt = restrictedCvt(rvd, sampleSites(tube, rho, sites, 1), o);
    diagram = rvd.diagram(cvt.sites);
  }
};

TEST(HollowCells, holes_keep_r_from_their_cell_border_are_smooth_and_leave_a_manifold_surface) {
  const TubeCvt t(150);
  HollowingOptions o;
  const HollowedSurface h = hollowCells(t.tube, t.rho, t.diagram, t.cvt.sites, o);
  EXPECT_EQ(h.holes + h.solid_cells, 150u);
  EXPECT_GT(h.holes, 140u);
  double worst_turn = 0, worst_lift = 0;
  std::size_t sharp = 0;
  for (const CellHole& c : h.cells) {
    if (!c.hollowed) continue;
    EXPECT_GE(c.border_distance_mm, o.border_mm - 1e-9) << "cell " << c.site;
    EXPECT_GE(c.width_mm, o.min_hole_mm);
    EXPECT_EQ(c.sharp_samples, 0u) << "cell " << c.site;
    sharp += c.sharp_samples;
    worst_turn = std::max(worst_turn, c.max_turn_deg);
    worst_lift = std::max(worst_lift, c.lift_mm);
  }
  EXPECT_LT(worst_turn, 30);
  const mesh::MeshReport report = mesh::inspectMesh(h.surface, {.self_intersections = true});
  EXPECT_TRUE(report.manifold);
  EXPECT_EQ(report.components, 1u);
  EXPECT_EQ(report.boundary_loops.size(), 2 + h.holes);  // the tube's two ends and one loop per hole
  EXPECT_TRUE(report.self_intersecting_pairs.empty());
  EXPECT_EQ(report.degenerate_faces, 0u);
  std::printf("  tube, 150 sites, r 3 mm: %zu holes, %zu solid; nearest cut vertex to a cell border %.3f mm; largest "
              "turn between curve samples %.2f deg, %zu sharp; curve lifted onto the surface by at most %.3f mm; S_h "
              "%zu faces, %zu boundary loops, %zu cut vertices, %zu faces remeshed, smallest angle %.1f deg (%.0f ms)\n",
              h.holes, h.solid_cells, h.min_border_distance_mm, worst_turn, sharp, worst_lift, h.surface.faceCount(),
              report.boundary_loops.size(), h.cut_vertices, h.remeshed_faces, h.min_angle_deg, h.ms);
  // The rims' vertices still lie r or more from their cells' borders after the remeshing.
  {
    double nearest = 1e300;
    for (const auto& loop : report.boundary_loops) {
      for (uint32_t v : loop.vertices) {
        const auto& p = h.surface.positions[v];
        if (p.z() < 1e-9 || p.z() > 200 - 1e-9) continue;  // the tube's ends
        const uint32_t cell = uint32_t(h.surface.vertex_properties.at("cell")[v]);
        for (const auto& border : h.cells[cell].border)
          for (std::size_t k = 0; k < border.size(); ++k) {
            const Eigen::Vector3d a = border[k], b = border[(k + 1) % border.size()];
            const double t = std::clamp((p - a).dot(b - a) / std::max((b - a).squaredNorm(), 1e-300), 0.0, 1.0);
            nearest = std::min(nearest, (a + t * (b - a) - p).norm());
          }
      }
    }
    std::printf("  after remeshing: nearest rim vertex %.3f mm from its cell's border\n", nearest);
    EXPECT_GE(nearest, o.border_mm - 1e-6);
  }
  // Without the remeshing near the curves the cut leaves slivers.
  HollowingOptions plain = o;
  plain.remesh_near_curves = false;
  const HollowedSurface raw = hollowCells(t.tube, t.rho, t.diagram, t.cvt.sites, plain);
  std::printf("  without remeshing near the curves: smallest angle %.2f deg, %zu faces\n", raw.min_angle_deg, raw.surface.faceCount());
  EXPECT_GT(h.min_angle_deg, raw.min_angle_deg);
  // Extruded by 2 mm: a closed, manifold solid.
  const std::vector<double> thickness(h.surface.vertexCount(), 2.0);
  const solid::CastSolidResult q = solid::buildCastSolid(h.surface, thickness, {.voxel_size_mm = 0.4});
  EXPECT_TRUE(q.closed);
  EXPECT_TRUE(q.manifold);
  EXPECT_EQ(q.components, 1u);
  EXPECT_FALSE(q.self_intersecting);
  std::printf("  its solid at 2 mm: %s\n", q.summary().c_str());
}

TEST(HollowCells, cells_too_small_for_a_2_mm_hole_stay_solid_and_are_counted) {
  const TubeCvt t(900);  // cells of about 49 mm^2: 7 mm across, 1 mm of hole after r = 3 mm
  const HollowedSurface h = hollowCells(t.tube, t.rho, t.diagram, t.cvt.sites, {});
  std::size_t solid = 0;
  for (const CellHole& c : h.cells)
    if (!c.hollowed) {
      ++solid;
      EXPECT_FALSE(c.solid_reason.empty());
    }
  EXPECT_EQ(solid, h.solid_cells);
  EXPECT_GT(h.solid_cells, 100u);
  std::printf("  tube, 900 sites: %zu holes, %zu cells left solid (e.g. '%s')\n", h.holes, h.solid_cells,
              [&] {
                for (const CellHole& c : h.cells)
                  if (!c.hollowed) return c.solid_reason;
                return std::string();
              }()
                  .c_str());
}

TEST(HollowCells, holes_keep_away_from_keep_out_lines) {
  const TubeCvt t(150);
  HollowingOptions o;
  std::vector<Eigen::Vector3d> seam;
  for (int k = 0; k <= 200; ++k) seam.emplace_back(35, 0, k);
  o.keep_out_lines = {seam};
  o.keep_out_mm = 8;
  const HollowedSurface h = hollowCells(t.tube, t.rho, t.diagram, t.cvt.sites, o);
  double nearest = 1e9;
  for (std::size_t v = 0; v < h.surface.vertexCount(); ++v) {
    // Cut vertices are the new ones on the holes' boundaries: check every vertex on a hole boundary.
    (void)v;
  }
  const mesh::MeshReport report = mesh::inspectMesh(h.surface, {.self_intersections = false});
  for (const auto& loop : report.boundary_loops) {
    bool end = true;
    for (uint32_t v : loop.vertices) end &= std::abs(h.surface.positions[v].z()) < 1e-9 || std::abs(h.surface.positions[v].z() - 200) < 1e-9;
    if (end) continue;
    for (uint32_t v : loop.vertices) {
      const auto& p = h.surface.positions[v];
      nearest = std::min(nearest, std::hypot(p.x() - 35, p.y()));
    }
  }
  std::printf("  seam along x = 35: %zu holes, nearest hole vertex %.2f mm from it (keep_out 8 mm)\n", h.holes, nearest);
  EXPECT_GE(nearest, 8 - 1e-6);
  EXPECT_GT(h.holes, 120u);
}

}  // namespace
}  // namespace castforge::outer
