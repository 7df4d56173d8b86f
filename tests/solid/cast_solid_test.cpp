// buildCastSolid against analytic solids: a flat square band (volume, face heights, rim position),
// a tube whose thickness grows linearly along the axis (wall thickness per station, volume), and a
// tube with round holes cut by the pattern stage's own cutBandSurface (topology: one handle per rim).
#include "solid/cast_solid.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <string>
#include <vector>

#include "core/error.h"
#include "mesh/mesh_repair.h"
#include "mesh/mesh_topology.h"
#include "pattern/band_surface.h"
#include "solid/forearm_band.h"

using namespace castforge;
using namespace castforge::solid;
using Vec3 = Eigen::Vector3d;

namespace {

constexpr double kPi = std::numbers::pi;

/// A square of side `size` at height z0 starting at (x0, x0), n x n quads split along alternating
/// diagonals, CCW seen from +z (normal +z). Offsets keep its faces off the voxel grid.
mesh::TriangleMesh square(double size, int n, double x0, double z0) {
  mesh::TriangleMesh m;
  for (int j = 0; j <= n; ++j)
    for (int i = 0; i <= n; ++i) m.positions.emplace_back(x0 + size * i / n, x0 + size * j / n, z0);
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      const uint32_t a = uint32_t(j * (n + 1) + i), b = a + 1, c = a + uint32_t(n) + 1, d = c + 1;
      if ((i + j) % 2) {
        m.triangles.push_back({a, b, d});
        m.triangles.push_back({a, d, c});
      } else {
        m.triangles.push_back({a, b, c});
        m.triangles.push_back({b, d, c});
      }
    }
  return m;
}

/// An open tube of radius R around the z axis, z in [0, length], outward normals.
mesh::TriangleMesh tube(double R, double length, int around, int along) {
  mesh::TriangleMesh m;
  for (int j = 0; j <= along; ++j)
    for (int i = 0; i < around; ++i) {
      const double phi = 2 * kPi * i / around;
      m.positions.emplace_back(R * std::cos(phi), R * std::sin(phi), length * j / along);
    }
  for (int j = 0; j < along; ++j)
    for (int i = 0; i < around; ++i) {
      const uint32_t a = uint32_t(j * around + i), b = uint32_t(j * around + (i + 1) % around);
      const uint32_t c = a + uint32_t(around), d = b + uint32_t(around);
      m.triangles.push_back({a, b, d});  // CCW seen from outside (radially outward)
      m.triangles.push_back({a, d, c});
    }
  return m;
}

/// Volume a rim rounding of radius r removes from a straight rim of length L, both edges (inner and
/// outer face): 2 (1 - pi/4) r^2 L (a square corner minus a quarter disc, twice).
double rimLoss(double r, double L) { return 2 * (1 - kPi / 4) * r * r * L; }

CastSolidOptions fast() {
  CastSolidOptions o;
  o.check_self_intersections = true;
  return o;
}

void expectValidSolid(const CastSolidResult& q) {
  EXPECT_TRUE(q.closed);
  EXPECT_TRUE(q.manifold);
  EXPECT_TRUE(q.self_intersections_checked);
  EXPECT_FALSE(q.self_intersecting);
  EXPECT_EQ(q.components, 1u);
  // The result is what the flags say, checked independently of the result's own fields.
  const mesh::MeshReport r = mesh::inspectMesh(q.solid, {.self_intersections = false});
  EXPECT_TRUE(r.closed);
  EXPECT_EQ(r.inconsistent_edges, 0u);
  EXPECT_EQ(r.degenerate_faces, 0u);
}

}  // namespace

TEST(CastSolid, flat_square_volume_face_heights_and_rim_position_match_the_extrusion) {
  const double size = 40, x0 = 0.17, z0 = 0.13, t = 4;
  const mesh::TriangleMesh band = square(size, 40, x0, z0);
  const std::vector<double> thickness(band.vertexCount(), t);
  for (double clearance : {0.0, 0.7})
    for (double rim : {1.0, 2.0}) {
      SCOPED_TRACE("clearance " + std::to_string(clearance) + " rim radius " + std::to_string(rim));
      CastSolidOptions o = fast();
      o.clearance_mm = clearance;
      o.rim_radius_mm = rim;
      const CastSolidResult q = buildCastSolid(band, thickness, o);
      expectValidSolid(q);
      EXPECT_EQ(q.genus, 0);
      // Inner face on z0 + clearance, outer on z0 + clearance + t; the rim walls on the square's
      // edges (the holes of P keep their size). The faces are flat, so the linear interpolation of
      // the polygonizer is exact up to float rounding.
      // With rim radius t/2 the rim is fully round: its outermost line falls between the voxel samples
      // and the polygon only approaches it (within a few hundredths of a voxel here).
      const double rim_tolerance = rim < t / 2 ? 2e-3 : 0.05;
      const mesh::BoundingBox box = mesh::boundingBox(q.solid);
      EXPECT_NEAR(box.min.z(), z0 + clearance, 2e-3);
      EXPECT_NEAR(box.max.z(), z0 + clearance + t, 2e-3);
      EXPECT_NEAR(box.min.x(), x0, rim_tolerance);
      EXPECT_NEAR(box.max.x(), x0 + size, rim_tolerance);
      EXPECT_NEAR(box.min.y(), x0, rim_tolerance);
      EXPECT_NEAR(box.max.y(), x0 + size, rim_tolerance);
      EXPECT_LE(box.max.x(), x0 + size + 2e-3);  // never beyond P's rim line
      // Slab minus the rounding of the four rims. At the square's corners the roundings of two rims
      // meet in a mitre, which removes 2 * 2 * (5/6 - pi/4) r^3 less per corner than two full rims.
      const double expected = size * size * t - rimLoss(rim, 4 * size) + 4 * 4 * (5.0 / 6 - kPi / 4) * std::pow(rim, 3);
      std::printf("flat, clearance %.1f, rim %.1f: volume %.1f mm^3, analytic %.1f (%+.3f %%), z %.4f-%.4f, x %.4f-%.4f\n",
                  clearance, rim, q.volume_mm3, expected, 100 * (q.volume_mm3 / expected - 1), box.min.z(), box.max.z(),
                  box.min.x(), box.max.x());
      EXPECT_NEAR(q.volume_mm3 / expected, 1.0, 0.005) << q.summary();
      EXPECT_NEAR(q.weight_g, q.volume_mm3 / 1000 * o.density_g_per_cm3, 1e-9);
      EXPECT_DOUBLE_EQ(q.thickness_min_mm, t);
      EXPECT_DOUBLE_EQ(q.thickness_max_mm, t);
    }
}

TEST(CastSolid, tube_wall_follows_a_linear_thickness_along_the_axis) {
  const double R = 20, length = 80, clearance = 0.3, rim = 1.0;
  const mesh::TriangleMesh band = tube(R, length, 160, 80);
  auto t_at = [&](double z) { return 4 + 2 * z / length; };
  std::vector<double> thickness;
  for (const Vec3& p : band.positions) thickness.push_back(t_at(p.z()));
  CastSolidOptions o = fast();
  o.clearance_mm = clearance;
  o.rim_radius_mm = rim;
  const CastSolidResult q = buildCastSolid(band, thickness, o);
  expectValidSolid(q);
  EXPECT_EQ(q.genus, 1);  // a thickened annulus is a solid torus
  const double Ri = R + clearance;
  for (double z : {10.0, 25.0, 40.0, 55.0, 70.0}) {
    // Vertices of Q in a thin slice; inner face below the mid radius, outer face above it.
    double inner = 0, outer = 0;
    int n_inner = 0, n_outer = 0;
    for (const Vec3& p : q.solid.positions) {
      if (std::abs(p.z() - z) > 0.3) continue;
      const double r = std::hypot(p.x(), p.y());
      if (r < Ri + t_at(z) / 2) inner += r, ++n_inner;
      else outer += r, ++n_outer;
    }
    ASSERT_GT(n_inner, 100);
    ASSERT_GT(n_outer, 100);
    inner /= n_inner, outer /= n_outer;
    std::printf("tube z %.0f: inner radius %.4f (%.2f), wall %.4f mm (t %.4f)\n", z, inner, Ri, outer - inner, t_at(z));
    EXPECT_NEAR(inner, Ri, 0.02) << "z = " << z;  // 0.003 of it: the polygon's chords
    EXPECT_NEAR(outer - inner, t_at(z), 0.02) << "z = " << z;
  }
  // Shell of revolution: pi * integral of (Ri + t)^2 - Ri^2 dz, minus the rounding at both ends
  // (Pappus: the removed corner areas times 2 pi times their centroid radii, Ri + 0.2234 r and
  // Ri + t - 0.2234 r, summing to 2 Ri + t).
  const double integral_t = length * 5, integral_t2 = length * (16 + 8 + 4.0 / 3);
  double expected = kPi * (2 * Ri * integral_t + integral_t2);
  for (double t_end : {4.0, 6.0}) expected -= 2 * kPi * (1 - kPi / 4) * rim * rim * (2 * Ri + t_end);
  std::printf("tube: volume %.1f mm^3, analytic %.1f (%+.3f %%)\n", q.volume_mm3, expected, 100 * (q.volume_mm3 / expected - 1));
  EXPECT_NEAR(q.volume_mm3 / expected, 1.0, 0.003) << q.summary();
  EXPECT_DOUBLE_EQ(q.thickness_min_mm, 4);
  EXPECT_DOUBLE_EQ(q.thickness_max_mm, 6);
}

TEST(CastSolid, tube_with_holes_gets_one_handle_per_rim_and_its_weight_from_the_density) {
  // Round holes cut out of a tube by the pattern stage's iso-line cut: the "distance" is r at
  // hole_radius from a centre, so cutBandSurface keeps the skin farther than hole_radius from every
  // centre.
  const double R = 20, length = 60, hole_radius = 4, r = 1.5, t = 4;
  const mesh::TriangleMesh skin = tube(R, length, 160, 76);
  std::vector<Vec3> centres;
  for (int j = 0; j < 3; ++j)
    for (int i = 0; i < 6; ++i) {
      const double phi = 2 * kPi * (i + 0.5 * (j % 2)) / 6;
      centres.emplace_back(R * std::cos(phi), R * std::sin(phi), 12 + 18 * j);
    }
  std::vector<float> distance;
  for (const Vec3& p : skin.positions) {
    double nearest = 1e9;
    for (const Vec3& c : centres) nearest = std::min(nearest, (p - c).norm());
    distance.push_back(float(std::max(0.0, hole_radius + r - nearest)));
  }
  const mesh::TriangleMesh band =
      pattern::cutBandSurface(skin, std::vector<uint32_t>(skin.faceCount(), 0), distance, r);
  const mesh::MeshReport p = mesh::inspectMesh(band, {.self_intersections = false});
  ASSERT_EQ(p.boundaryLoopCount(), 2 + centres.size());
  ASSERT_EQ(p.genus.value_or(-1), 0);

  CastSolidOptions o = fast();
  o.density_g_per_cm3 = 0.946;  // polypropylene
  const CastSolidResult q = buildCastSolid(band, std::vector<double>(band.vertexCount(), t), o);
  expectValidSolid(q);
  // Thickening a connected surface of genus g with b boundary loops gives a handlebody of genus 2g + b - 1.
  EXPECT_EQ(q.genus, long(p.boundaryLoopCount()) - 1);
  EXPECT_NEAR(q.weight_g, q.volume_mm3 * 0.946 / 1000, 1e-9);
  // A band on a cylinder thickened outward by t holds A t (1 + t / 2R) (annulus per unit area of its
  // inner face), less the rim roundings along every boundary loop.
  double rims = 0;
  for (const auto& loop : p.boundary_loops) rims += loop.length;
  const double expected = p.area * t * (1 + t / (2 * R)) - rimLoss(o.rim_radius_mm, rims);
  std::printf("tube with %zu holes: genus %ld, volume %.1f mm^3, estimate %.1f (%+.3f %%), %.2f g\n", centres.size(),
              q.genus, q.volume_mm3, expected, 100 * (q.volume_mm3 / expected - 1), q.weight_g);
  EXPECT_NEAR(q.volume_mm3 / expected, 1.0, 0.01) << q.summary();
}

TEST(CastSolid, forearm_pattern_band_keeps_every_hole) {
  // The real pattern stage's band on the forearm sample at 12k triangles (~120 triangles per cell, as
  // in the paper's 120k / 1000), r = 1.5 mm, thickness 4 -> 6 mm from the distal to the proximal end.
  const mesh::TriangleMesh band = test::forearmBand(12000, 100, 1.5);
  const mesh::MeshReport p = mesh::inspectMesh(band, {.self_intersections = false});
  ASSERT_TRUE(p.manifold);
  ASSERT_TRUE(p.genus.has_value());
  const mesh::BoundingBox box = mesh::boundingBox(band);
  std::vector<double> thickness;
  for (const Vec3& x : band.positions) thickness.push_back(4 + 2 * (x.z() - box.min.z()) / box.size().z());
  CastSolidOptions o = fast();
  const CastSolidResult q = buildCastSolid(band, thickness, o);
  std::printf("band: %zu triangles, %zu boundary loops, area %.0f mm^2; %s\n", band.faceCount(),
              p.boundaryLoopCount(), p.area, q.summary().c_str());
  EXPECT_TRUE(q.closed);
  EXPECT_TRUE(q.manifold);
  EXPECT_FALSE(q.self_intersecting);
  // Each component of P (genus g, b loops) becomes a handlebody of genus 2g + b - 1: no hole closes
  // up and no strip between two holes breaks.
  EXPECT_EQ(q.components, p.components);
  EXPECT_EQ(q.genus, 2 * *p.genus + long(p.boundaryLoopCount()) - long(p.components));
  EXPECT_NEAR(q.weight_g, q.volume_mm3 * o.density_g_per_cm3 / 1000, 1e-9);
  // Volume between A * t_min and A * t_max (the forearm is convex across: the outer face is larger).
  EXPECT_GT(q.volume_mm3, p.area * 4 * 0.9);
  EXPECT_LT(q.volume_mm3, p.area * 6 * 1.15);
}

TEST(CastSolid, same_input_gives_the_same_solid) {
  const mesh::TriangleMesh band = square(20, 20, 0.1, 0.2);
  std::vector<double> thickness;
  for (const Vec3& p : band.positions) thickness.push_back(3 + 0.05 * p.x() + 0.02 * p.y() * p.y());
  const CastSolidResult a = buildCastSolid(band, thickness, fast());
  const CastSolidResult b = buildCastSolid(band, thickness, fast());
  EXPECT_EQ(a.solid.positions, b.solid.positions);
  EXPECT_EQ(a.solid.triangles, b.solid.triangles);
  EXPECT_DOUBLE_EQ(a.thickness_min_mm, 3 + 0.05 * 0.1 + 0.02 * 0.01);
}

TEST(CastSolid, progress_reaches_one_and_cancelling_throws) {
  const mesh::TriangleMesh band = square(10, 10, 0.1, 0.2);
  const std::vector<double> thickness(band.vertexCount(), 2);
  CastSolidOptions o = fast();
  double last = -1;
  o.progress = [&](std::string_view stage, double f) {
    EXPECT_EQ(stage, "cast solid");
    EXPECT_GE(f, last);
    last = f;
    return true;
  };
  buildCastSolid(band, thickness, o);
  EXPECT_EQ(last, 1.0);
  o.progress = [](std::string_view, double f) { return f < 0.5; };
  EXPECT_THROW(buildCastSolid(band, thickness, o), Cancelled);
}

TEST(CastSolid, bad_inputs_are_rejected_naming_the_field) {
  const mesh::TriangleMesh band = square(10, 10, 0, 0);
  const std::vector<double> good(band.vertexCount(), 4);
  auto message = [&](std::vector<double> t, CastSolidOptions o) -> std::string {
    try {
      buildCastSolid(band, t, o);
    } catch (const InputError& e) {
      return e.what();
    }
    return "no InputError";
  };
  EXPECT_NE(message(std::vector<double>(5, 4.0), {}).find("thickness_mm has 5 values"), std::string::npos);
  auto with = [&](std::size_t v, double value) {
    std::vector<double> t = good;
    t[v] = value;
    return t;
  };
  EXPECT_NE(message(with(7, -1), {}).find("thickness_mm[7] = -1"), std::string::npos);
  EXPECT_NE(message(with(3, std::nan("")), {}).find("thickness_mm[3]"), std::string::npos);
  EXPECT_NE(message(with(9, 0.8), {}).find("thickness_mm[9] = 0.8 mm is thinner than 2 voxels"), std::string::npos);
  auto option = [&](auto set) {
    CastSolidOptions o;
    set(o);
    return message(good, o);
  };
  EXPECT_NE(option([](auto& o) { o.voxel_size_mm = 0; }).find("voxel_size_mm = 0"), std::string::npos);
  EXPECT_NE(option([](auto& o) { o.clearance_mm = -1; }).find("clearance_mm = -1"), std::string::npos);
  EXPECT_NE(option([](auto& o) { o.rim_radius_mm = -0.5; }).find("rim_radius_mm = -0.5"), std::string::npos);
  EXPECT_NE(option([](auto& o) { o.density_g_per_cm3 = 0; }).find("density_g_per_cm3 = 0"), std::string::npos);
  EXPECT_NE(message({}, {}).find("thickness_mm has 0 values"), std::string::npos);
  EXPECT_THROW(buildCastSolid(mesh::TriangleMesh{}, {}, {}), InputError);
}
