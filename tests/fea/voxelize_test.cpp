// Voxelization of closed solids and of shells grown from open surfaces, against analytic volumes.
#include "fea/voxelize.h"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "core/error.h"
#include "mesh/mesh_test_meshes.h"
#include "mesh/mesh_topology.h"
#include "sample/body_part.h"

using namespace castforge;
using castforge::fea::VoxelGrid;
using Vec3 = Eigen::Vector3d;
constexpr double kPi = std::numbers::pi;

namespace {

double volume(const VoxelGrid& g) { return double(g.voxels.size()) * std::pow(g.voxel_size_mm, 3); }

/// The box [lo, hi], closed, outward.
mesh::TriangleMesh box(const Vec3& lo, const Vec3& hi) {
  mesh::TriangleMesh m = mesh::testing::cube(1);
  for (auto& p : m.positions) p = lo + p.cwiseProduct(hi - lo);
  return m;
}

/// UV sphere of radius r about c: `rings` latitude bands, `segments` longitudes, closed, outward.
mesh::TriangleMesh sphere(const Vec3& c, double r, int rings, int segments) {
  mesh::TriangleMesh m;
  m.positions.push_back(c + Vec3(0, 0, -r));
  for (int i = 1; i < rings; ++i) {
    const double theta = kPi * i / rings - kPi / 2;
    for (int j = 0; j < segments; ++j) {
      const double phi = 2 * kPi * j / segments;
      m.positions.push_back(
          c + r * Vec3(std::cos(theta) * std::cos(phi), std::cos(theta) * std::sin(phi), std::sin(theta)));
    }
  }
  m.positions.push_back(c + Vec3(0, 0, r));
  const uint32_t top = uint32_t(m.positions.size() - 1);
  auto at = [&](int i, int j) { return uint32_t(1 + (i - 1) * segments + (j % segments)); };
  for (int j = 0; j < segments; ++j) m.triangles.push_back({0, at(1, j + 1), at(1, j)});
  for (int i = 1; i + 1 < rings; ++i)
    for (int j = 0; j < segments; ++j) {
      m.triangles.push_back({at(i, j), at(i, j + 1), at(i + 1, j + 1)});
      m.triangles.push_back({at(i, j), at(i + 1, j + 1), at(i + 1, j)});
    }
  for (int j = 0; j < segments; ++j) m.triangles.push_back({top, at(rings - 1, j), at(rings - 1, j + 1)});
  return m;
}

/// Cylinder of radius r around z from z0 to z1 with both caps (fans about the axis), closed, outward.
mesh::TriangleMesh cappedCylinder(double r, double z0, double z1, int segments, int rings) {
  mesh::TriangleMesh m = mesh::testing::tube(r, z0, z1, segments, rings);
  const uint32_t bottom = uint32_t(m.positions.size()), top = bottom + 1;
  m.positions.emplace_back(0, 0, z0);
  m.positions.emplace_back(0, 0, z1);
  const uint32_t last = uint32_t((rings - 1) * segments);
  for (int j = 0; j < segments; ++j) {
    const uint32_t a = uint32_t(j), b = uint32_t((j + 1) % segments);
    m.triangles.push_back({bottom, b, a});
    m.triangles.push_back({top, last + a, last + b});
  }
  return m;
}

template <typename F>
std::string messageOf(F&& f) {
  try {
    f();
  } catch (const InputError& e) {
    return e.what();
  }
  return "(no InputError)";
}

}  // namespace

TEST(VoxelizeSolid, box_with_integer_sides_gives_its_exact_volume_and_grid_frame) {
  // Voxel centres lie on the lattice h * integer; [0.3, 20.3] holds exactly 20 of them at h = 1.
  const VoxelGrid g = fea::voxelizeSolid(box({0.3, 0.2, 0.1}, {20.3, 10.2, 8.1}), 1.0);
  EXPECT_EQ(g.voxels.size(), 20u * 10u * 8u);
  EXPECT_DOUBLE_EQ(g.voxel_size_mm, 1.0);
  // Voxel (0, 0, 0) is the one centred at (1, 1, 1): its corner is the origin.
  EXPECT_NEAR((g.origin_mm - Vec3(0.5, 0.5, 0.5)).norm(), 0, 1e-12);
  EXPECT_EQ(g.voxels.front(), (fea::IntCoord{0, 0, 0}));
  EXPECT_EQ(g.voxels.back(), (fea::IntCoord{19, 9, 7}));
  for (std::size_t i = 1; i < g.voxels.size(); ++i) {  // sorted by (k, j, i), unique
    const auto &a = g.voxels[i - 1], &b = g.voxels[i];
    EXPECT_TRUE(std::tie(a[2], a[1], a[0]) < std::tie(b[2], b[1], b[0]));
  }
}

TEST(VoxelizeSolid, sphere_volume_matches_the_mesh_within_two_percent) {
  const mesh::TriangleMesh s = sphere({1.1, -2.3, 0.7}, 10, 48, 96);
  const double exact = mesh::testing::signedVolume(s);  // the polyhedron, ~0.2 % under 4/3 pi r^3
  EXPECT_NEAR(exact, 4.0 / 3 * kPi * 1000, 0.01 * 4.0 / 3 * kPi * 1000);
  for (double h : {1.0, 0.5}) {
    const VoxelGrid g = fea::voxelizeSolid(s, h);
    EXPECT_NEAR(volume(g) / exact, 1.0, 0.02) << "h = " << h;
  }
}

TEST(VoxelizeSolid, capped_cylinder_volume_matches_the_mesh_within_two_percent) {
  const mesh::TriangleMesh c = cappedCylinder(8, 0.25, 30.25, 64, 16);
  const double exact = mesh::testing::signedVolume(c);
  const VoxelGrid g = fea::voxelizeSolid(c, 0.5);
  EXPECT_NEAR(volume(g) / exact, 1.0, 0.02);
  // Every voxel centre is inside the cylinder.
  for (const auto& v : g.voxels) {
    const Vec3 p = g.origin_mm + g.voxel_size_mm * (Vec3(v[0], v[1], v[2]) + Vec3::Constant(0.5));
    ASSERT_LE(std::hypot(p.x(), p.y()), 8.0);
    ASSERT_GE(p.z(), 0.25);
    ASSERT_LE(p.z(), 30.25);
  }
}

TEST(VoxelizeSolid, orientation_does_not_matter) {
  mesh::TriangleMesh s = sphere({0, 0, 0}, 6, 24, 48);
  const std::size_t n = fea::voxelizeSolid(s, 0.5).voxels.size();
  for (auto& t : s.triangles) std::swap(t[1], t[2]);
  EXPECT_EQ(fea::voxelizeSolid(s, 0.5).voxels.size(), n);
}

TEST(VoxelizeSolid, bad_input_errors_name_the_value) {
  const mesh::TriangleMesh b = box({0, 0, 0}, {300, 10, 10});
  EXPECT_NE(messageOf([&] { fea::voxelizeSolid(b, 0); }).find("voxel size = 0 mm: must be a positive number"),
            std::string::npos);
  EXPECT_NE(messageOf([&] { fea::voxelizeSolid(b, -1); }).find("voxel size = -1"), std::string::npos);
  EXPECT_NE(messageOf([&] { fea::voxelizeSolid(b, std::nan("")); }).find("voxel size = nan"), std::string::npos);
  const std::string big = messageOf([&] { fea::voxelizeSolid(b, 1.0, 256); });
  EXPECT_NE(big.find("voxel size = 1 mm"), std::string::npos) << big;
  EXPECT_NE(big.find("301 voxels along x, more than the limit of 256"), std::string::npos) << big;
  EXPECT_NO_THROW(fea::voxelizeSolid(b, 1.0, 320));
  EXPECT_NO_THROW(fea::voxelizeSolid(b, 1.0));  // no limit by default: the grid is sparse
  const std::string open = messageOf([&] { fea::voxelizeSolid(mesh::testing::tube(10, 0, 30, 32, 8), 1.0); });
  EXPECT_NE(open.find("not closed"), std::string::npos) << open;
  const std::string thin = messageOf([&] { fea::voxelizeSolid(box({0.1, 0.1, 0.1}, {20.1, 20.1, 0.4}), 1.0); });
  EXPECT_NE(thin.find("no voxel centre lies inside"), std::string::npos) << thin;
}

TEST(VoxelizeShell, cylinder_tube_gives_the_annulus_and_ends_flush) {
  const double R = 20, t = 3, L = 60, h = 0.5;
  const int segments = 256;
  const mesh::TriangleMesh tube = mesh::testing::tube(R, 0.1, 0.1 + L, segments, 31);
  const VoxelGrid g = fea::voxelizeShell(tube, t, h);
  // The polygon's apothem is R cos(pi / n); the shell is the annulus outside it.
  const double r_in = R * std::cos(kPi / segments);
  const double exact = kPi * (std::pow(r_in + t, 2) - r_in * r_in) * L;
  EXPECT_NEAR(volume(g) / exact, 1.0, 0.02);
  for (const auto& v : g.voxels) {
    const Vec3 p = g.origin_mm + h * (Vec3(v[0], v[1], v[2]) + Vec3::Constant(0.5));
    const double r = std::hypot(p.x(), p.y());
    ASSERT_GE(r, r_in - 1e-9);
    ASSERT_LE(r, R + t + 1e-9);
    ASSERT_GE(p.z(), 0.1 - 1e-9);  // nothing wraps round the open ends
    ASSERT_LE(p.z(), 0.1 + L + 1e-9);
  }
}

TEST(VoxelizeShell, forearm_sample_shell_volume_is_area_times_thickness_plus_curvature_term) {
  // For a tube the outward offset by t encloses A t + (t^2 / 2) * integral of 2H dA = A t + pi L t^2
  // (the curvature of each closed cross-section integrates to 2 pi).
  const mesh::TriangleMesh arm = sample::generateSample(sample::BodyPart::Forearm, {.target_triangles = 20000});
  const double t = 3, h = 1;
  const double area = mesh::totalArea(arm);
  const mesh::BoundingBox box = mesh::boundingBox(arm);
  const double L = box.size().z();
  const VoxelGrid g = fea::voxelizeShell(arm, t, h);
  const double expected = area * t + kPi * L * t * t;
  EXPECT_NEAR(volume(g) / expected, 1.0, 0.03) << "voxels " << g.voxels.size() << ", A t = " << area * t;
  EXPECT_GT(volume(g), area * t);  // grown outward: more than A t, less than 10 % more
  EXPECT_LT(volume(g), 1.1 * area * t);
  EXPECT_TRUE(g.youngs_scale.empty());
}

TEST(VoxelizeShell, bad_input_errors_name_the_value) {
  const mesh::TriangleMesh tube = mesh::testing::tube(20, 0, 60, 64, 8);
  EXPECT_NE(messageOf([&] { fea::voxelizeShell(tube, 0, 1); }).find("shell thickness = 0 mm"), std::string::npos);
  EXPECT_NE(messageOf([&] { fea::voxelizeShell(tube, 3, -0.5); }).find("voxel size = -0.5 mm"), std::string::npos);
  const std::string big = messageOf([&] { fea::voxelizeShell(tube, 3, 0.1, 256); });
  EXPECT_NE(big.find("more than the limit of 256"), std::string::npos) << big;
  // A square at z = 0.5 with a 0.01 mm shell: no lattice plane z = 2 k lies in [0.5, 0.51].
  mesh::TriangleMesh square;
  square.positions = {{0, 0, 0.5}, {20, 0, 0.5}, {20, 20, 0.5}, {0, 20, 0.5}};
  square.triangles = {{0, 1, 2}, {0, 2, 3}};
  const std::string thin = messageOf([&] { fea::voxelizeShell(square, 0.01, 2.0); });
  EXPECT_NE(thin.find("no voxel centre lies in the shell"), std::string::npos) << thin;
}
