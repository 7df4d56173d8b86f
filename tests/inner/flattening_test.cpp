// Boundary First Flattening with a free boundary: exact on developable disks, conformal on limbs.

#include "inner/flattening.h"

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <cstdio>
#include <random>

#include "../outer/outer_test_meshes.h"
#include "inner/seam_cut.h"
#include "mesh/limb_axis.h"
#include "mesh/mesh_repair.h"
#include "sample/body_part.h"

namespace castforge::inner {
namespace {

// A jittered planar grid on [0, 100] x [0, 60] (z = 0), normals up.
mesh::TriangleMesh planarDisk(int nx, int ny, uint32_t seed) {
  mesh::TriangleMesh m;
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> jitter(-0.3, 0.3);
  const double hx = 100.0 / nx, hy = 60.0 / ny;
  for (int j = 0; j <= ny; ++j)
    for (int i = 0; i <= nx; ++i) {
      const bool inner = i > 0 && j > 0 && i < nx && j < ny;
      m.positions.emplace_back(hx * (i + (inner ? jitter(rng) : 0)), hy * (j + (inner ? jitter(rng) : 0)), 0);
    }
  for (int j = 0; j < ny; ++j)
    for (int i = 0; i < nx; ++i) {
      const uint32_t a = j * (nx + 1) + i, b = a + 1, c = a + nx + 1, d = c + 1;
      m.triangles.push_back({a, b, d});
      m.triangles.push_back({a, d, c});
    }
  return m;
}

std::vector<uint32_t> boundaryOf(const mesh::TriangleMesh& m) {
  const mesh::MeshReport r = mesh::inspectMesh(m, {.self_intersections = false});
  EXPECT_EQ(r.boundary_loops.size(), 1u);
  return r.boundary_loops.at(0).vertices;
}

TEST(Flattening, of_a_planar_disk_is_the_identity_up_to_a_rigid_motion) {
  const mesh::TriangleMesh disk = planarDisk(25, 15, 7);
  std::vector<uint32_t> boundary = boundaryOf(disk);
  const Flattening f = flattenDisk(disk, boundary);
  // Best rigid motion (with scale) from the plane's coordinates onto the map (Umeyama).
  Eigen::MatrixXd from(2, disk.vertexCount()), to(2, disk.vertexCount());
  for (std::size_t v = 0; v < disk.vertexCount(); ++v) {
    from.col(v) = disk.positions[v].head<2>();
    to.col(v) = f.uv[v];
  }
  const Eigen::Matrix3d T = Eigen::umeyama(from, to, true);
  const double scale = std::sqrt(std::abs(T.topLeftCorner<2, 2>().determinant()));
  double worst = 0;
  for (std::size_t v = 0; v < disk.vertexCount(); ++v)
    worst = std::max(worst, (T.topLeftCorner<2, 2>() * from.col(v) + T.topRightCorner<2, 1>() - to.col(v)).norm());
  std::printf("  planar disk: worst deviation %.3g mm, scale %.9f, angle distortion max %.3g deg\n", worst, scale, f.angle_distortion_max_deg);
  EXPECT_LT(worst, 1e-8);
  EXPECT_NEAR(scale, 1.0, 1e-9);  // u = 0 on the boundary keeps its lengths: a rigid motion
  EXPECT_EQ(f.flipped_faces, 0u);
  EXPECT_LT(f.angle_distortion_max_deg, 1e-6);
}

TEST(Flattening, of_a_cylinder_cut_along_a_line_is_isometric) {
  const mesh::TriangleMesh tube = test::openTube(35, 200, 96, 100);
  const SeamCut cut = cutAlongSeam(tube, mesh::limbAxis(tube), {});
  EXPECT_LT(cut.seam_max_plane_distance_mm, 1e-9);  // a generator of the tube lies in the half-plane
  EXPECT_NEAR(cut.seam_length_mm, 200, 1e-9);
  const Flattening f = flattenDisk(cut.disk, cut.boundary, cut.seam_pairs);
  double worst = 0;
  for (const auto& t : cut.disk.triangles)
    for (int k = 0; k < 3; ++k) {
      const uint32_t a = t[k], b = t[(k + 1) % 3];
      const double l3 = (cut.disk.positions[a] - cut.disk.positions[b]).norm(), l2 = (f.uv[a] - f.uv[b]).norm();
      worst = std::max(worst, std::abs(l2 - l3) / l3);
    }
  std::printf("  cylinder: worst relative edge-length change %.3g, scale %.9f..%.9f, seam sides differ by %.3g mm\n", worst,
              f.scale_min, f.scale_max, f.seam_length_mismatch_mm);
  EXPECT_LT(worst, 1e-6);
  EXPECT_EQ(f.flipped_faces, 0u);
  EXPECT_LT(f.seam_length_mismatch_mm, 1e-9);
}

TEST(Flattening, of_the_forearm_sample_is_conformal_with_equal_seam_sides) {
  const mesh::TriangleMesh region = sample::generateSample(sample::BodyPart::Forearm, {.target_triangles = 20000});
  const SeamCut cut = cutAlongSeam(region, mesh::limbAxis(region), {});
  const Flattening f = flattenDisk(cut.disk, cut.boundary, cut.seam_pairs);
  std::printf("  forearm: %zu faces, angle distortion mean %.3f max %.3f deg, scale %.3f..%.3f, closing change %.2e, "
              "seam sides differ by %.2e mm\n",
              cut.disk.faceCount(), f.angle_distortion_mean_deg, f.angle_distortion_max_deg, f.scale_min, f.scale_max,
              f.closing_change, f.seam_length_mismatch_mm);
  EXPECT_EQ(f.flipped_faces, 0u);
  EXPECT_LT(f.angle_distortion_mean_deg, 1.0);
  EXPECT_LT(f.seam_length_mismatch_mm, 1e-9);
  EXPECT_GT(f.scale_min, 0.8);
  EXPECT_LT(f.scale_max, 1.25);
}

}  // namespace
}  // namespace castforge::inner
