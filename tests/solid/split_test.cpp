#include "solid/split.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <functional>
#include <numbers>
#include <string>

#include "core/error.h"
#include "mesh/mesh_repair.h"
#include "mesh/mesh_test_meshes.h"

namespace castforge::solid {
namespace {

using Vec3 = Eigen::Vector3d;
using mesh::TriangleMesh;
constexpr double kPi = std::numbers::pi;

/// A thick tube around the z axis (inner radius r_in, outer r_out, z0..z1) built from n_theta x n_z
/// wall cells; cells with hole(i_z, j_theta) true are left out (windows through the wall). Every
/// face of a kept cell that borders a removed cell or the outside becomes two triangles on the
/// shared vertex lattice, so the surface is closed and, for holes that do not touch diagonally,
/// manifold; outward orientation.
TriangleMesh cellTube(double r_in, double r_out, double z0, double z1, int n_theta, int n_z,
                      const std::function<bool(int, int)>& hole = nullptr) {
  TriangleMesh m;
  auto vid = [&](int layer, int i, int j) {
    return uint32_t((layer * (n_z + 1) + i) * n_theta + ((j % n_theta) + n_theta) % n_theta);
  };
  for (int layer = 0; layer < 2; ++layer)
    for (int i = 0; i <= n_z; ++i)
      for (int j = 0; j < n_theta; ++j) {
        const double r = layer == 0 ? r_in : r_out, a = 2 * kPi * j / n_theta;
        m.positions.emplace_back(r * std::cos(a), r * std::sin(a), z0 + (z1 - z0) * i / n_z);
      }
  auto solidCell = [&](int i, int j) {
    if (i < 0 || i >= n_z) return false;
    j = ((j % n_theta) + n_theta) % n_theta;
    return !(hole && hole(i, j));
  };
  auto cellCentre = [&](int i, int j) {
    const double a = 2 * kPi * (j + 0.5) / n_theta, r = (r_in + r_out) / 2;
    return Vec3(r * std::cos(a), r * std::sin(a), z0 + (z1 - z0) * (i + 0.5) / n_z);
  };
  // A quad a-b-c-d (in cyclic order) as two triangles facing away from `inside`.
  auto quad = [&](uint32_t a, uint32_t b, uint32_t c, uint32_t d, const Vec3& inside) {
    const Vec3 normal = (m.positions[b] - m.positions[a]).cross(m.positions[c] - m.positions[a]);
    const Vec3 centre = (m.positions[a] + m.positions[b] + m.positions[c] + m.positions[d]) / 4;
    if (normal.dot(centre - inside) >= 0) {
      m.triangles.push_back({a, b, c});
      m.triangles.push_back({a, c, d});
    } else {
      m.triangles.push_back({a, c, b});
      m.triangles.push_back({a, d, c});
    }
  };
  for (int i = 0; i < n_z; ++i)
    for (int j = 0; j < n_theta; ++j) {
      if (!solidCell(i, j)) continue;
      const Vec3 inside = cellCentre(i, j);
      for (int layer = 0; layer < 2; ++layer)
        quad(vid(layer, i, j), vid(layer, i, j + 1), vid(layer, i + 1, j + 1), vid(layer, i + 1, j), inside);
      if (!solidCell(i, j + 1))
        quad(vid(0, i, j + 1), vid(1, i, j + 1), vid(1, i + 1, j + 1), vid(0, i + 1, j + 1), inside);
      if (!solidCell(i, j - 1)) quad(vid(0, i, j), vid(1, i, j), vid(1, i + 1, j), vid(0, i + 1, j), inside);
      if (!solidCell(i + 1, j))
        quad(vid(0, i + 1, j), vid(0, i + 1, j + 1), vid(1, i + 1, j + 1), vid(1, i + 1, j), inside);
      if (!solidCell(i - 1, j)) quad(vid(0, i, j), vid(0, i, j + 1), vid(1, i, j + 1), vid(1, i, j), inside);
    }
  mesh::removeUnusedVertices(m);
  return m;
}

// The test tube: 5 mm wall (a cast is 4-6 mm thick, paper 1 Fig. 7), 70 mm long, 1 mm cells.
constexpr double kRin = 25, kRout = 30, kZ0 = -35, kZ1 = 35;
constexpr int kTheta = 160, kZ = 70;

/// Ray-parity point-in-solid test (the ray direction avoids the lattice's symmetry planes).
bool inside(const TriangleMesh& m, const Vec3& p) {
  const Vec3 dir = Vec3(0.2873, 0.5119, 0.8097).normalized();
  int crossings = 0;
  for (const auto& t : m.triangles) {
    const Vec3 &a = m.positions[t[0]], &b = m.positions[t[1]], &c = m.positions[t[2]];
    const Vec3 e1 = b - a, e2 = c - a, q = dir.cross(e2);
    const double det = e1.dot(q);
    if (std::abs(det) < 1e-14) continue;
    const Vec3 s = p - a;
    const double u = s.dot(q) / det;
    if (u < 0 || u > 1) continue;
    const Vec3 r = s.cross(e1);
    const double v = dir.dot(r) / det;
    if (v < 0 || u + v > 1) continue;
    if (e2.dot(r) / det > 0) ++crossings;
  }
  return crossings % 2 == 1;
}

void expectPrintable(const TriangleMesh& half, const char* name) {
  SCOPED_TRACE(name);
  const mesh::MeshReport report = mesh::inspectMesh(half, {.self_intersections = false});
  EXPECT_TRUE(report.closed) << report.summary();
  EXPECT_TRUE(report.manifold) << report.summary();
  EXPECT_EQ(report.inconsistent_edges, 0u);
  EXPECT_GT(mesh::testing::signedVolume(half), 0);
}

SplitOptions testOptions() {
  SplitOptions o;
  o.voxel_size_mm = 0.5;  // 5 mm wall = 10 voxels; keeps each split to a few seconds
  o.pin_spacing_mm = 25;  // two pin positions per seam on the test tubes: the placement tests need a choice
  return o;
}

class SplitTube : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    tube_ = new TriangleMesh(cellTube(kRin, kRout, kZ0, kZ1, kTheta, kZ));
    axis_ = new LimbAxis(limbAxis(*tube_));
    split_ = new SplitResult(splitCast(*tube_, *axis_, testOptions()));
  }
  static void TearDownTestSuite() {
    delete split_;
    delete axis_;
    delete tube_;
  }
  static TriangleMesh* tube_;
  static LimbAxis* axis_;
  static SplitResult* split_;
};
TriangleMesh* SplitTube::tube_ = nullptr;
LimbAxis* SplitTube::axis_ = nullptr;
SplitResult* SplitTube::split_ = nullptr;

TEST(LimbAxis, of_a_tilted_cylinder_is_its_axis_within_half_a_degree) {
  TriangleMesh m = mesh::testing::tube(35, -90, 110, 64, 41);
  const Eigen::Matrix3d rot = Eigen::AngleAxisd(0.7, Vec3(1, 2, -0.5).normalized()).toRotationMatrix();
  const Vec3 shift(12, -40, 300);
  for (auto& p : m.positions) p = rot * p + shift;
  const LimbAxis axis = limbAxis(m);
  const Vec3 expected = rot * Vec3::UnitZ();
  const double angle = std::acos(std::min(1.0, std::abs(axis.direction.dot(expected)))) * 180 / kPi;
  EXPECT_LT(angle, 0.5);
  EXPECT_NEAR(axis.direction.norm(), 1.0, 1e-12);
  // The point lies on the axis (the area centroid is the middle of the z range, z = 10).
  const Vec3 off = axis.point - shift;
  EXPECT_LT((off - off.dot(expected) * expected).norm(), 1e-6);
  EXPECT_NEAR(off.dot(expected), 10.0, 1e-6);
  // Deterministic sign: the largest coordinate is positive.
  int k = 0;
  axis.direction.cwiseAbs().maxCoeff(&k);
  EXPECT_GT(axis.direction[k], 0);
}

TEST(LimbAxis, refuses_a_mesh_without_a_long_axis) {
  EXPECT_THROW(limbAxis(mesh::testing::cube(40)), InputError);
  EXPECT_THROW(limbAxis(TriangleMesh{}), InputError);
}

TEST_F(SplitTube, halves_are_closed_manifold_and_outward) {
  expectPrintable(split_->half_a, "half A");
  expectPrintable(split_->half_b, "half B");
  EXPECT_EQ(split_->components_a, 1u);
  EXPECT_EQ(split_->components_b, 1u);
  EXPECT_TRUE(split_->warnings.empty()) << split_->warnings.front();
}

TEST_F(SplitTube, reference_plane_is_perpendicular_to_y_and_seams_lie_along_x) {
  EXPECT_LT((axis_->direction - Vec3::UnitZ()).norm(), 1e-9);
  EXPECT_LT((split_->plane_normal - Vec3::UnitY()).norm(), 1e-9);
  EXPECT_LT((split_->seam_direction + Vec3::UnitX()).norm(), 1e-9);  // z x y = -x
}

TEST_F(SplitTube, volumes_add_up_to_the_tube_plus_pins_minus_sockets_and_slots) {
  const SplitOptions o = testOptions();
  const double r = o.pin_diameter_mm / 2, c = o.fit_clearance_mm, L = o.pin_length_mm;
  const double tube = mesh::testing::signedVolume(*tube_);
  EXPECT_NEAR(split_->volume_solid, tube, 1e-6 * tube);
  const double pins = split_->pins * kPi * r * r * L;
  const double sockets = split_->pins * kPi * (r + c) * (r + c) * (L + c);
  const double slots = split_->slots * o.slot_width_mm * o.slot_height_mm * (kRout - kRin);
  const double expected = tube + pins - sockets - slots;
  const double got = split_->volume_a + split_->volume_b;
  std::printf("tube %.1f mm^3, A %.1f, B %.1f, A + B %.1f, expected %.1f (pins %d, slots %d), %.0f ms\n", tube,
              split_->volume_a, split_->volume_b, got, expected, split_->pins, split_->slots, split_->build_ms);
  EXPECT_NEAR(got, expected, 0.003 * tube);
  // The plane through the axis halves the tube: each half holds its half, A with the pins added.
  EXPECT_NEAR(split_->volume_a, tube / 2 + pins - split_->slots / 2 * o.slot_width_mm * o.slot_height_mm * 5,
              0.003 * tube);
}

TEST_F(SplitTube, solid_tube_gets_pins_on_both_seams_and_slots_at_both_ends) {
  // 70 mm tube, slot zones 15 mm at each end: 40 mm for pins at 25 mm spacing = 2 per seam.
  EXPECT_EQ(split_->pins, 4);
  EXPECT_EQ(split_->pins_per_seam[0], 2);
  EXPECT_EQ(split_->pins_per_seam[1], 2);
  EXPECT_EQ(split_->slots, 8);
  ASSERT_EQ(split_->pin_centres.size(), 4u);
  for (const Vec3& p : split_->pin_centres) {
    EXPECT_NEAR(p.y(), 0.0, 1e-9);                                        // on the cutting plane
    EXPECT_NEAR(std::hypot(p.x(), p.y()), (kRin + kRout) / 2, 0.3);        // in the middle of the wall
    EXPECT_NEAR(std::abs(p.z()), 12.5, 1e-9);                              // evenly spaced, centred
  }
}

TEST_F(SplitTube, each_half_lies_on_its_side_of_the_plane_except_the_pins) {
  const SplitOptions o = testOptions();
  // Within 0.6 voxel: the polygonization's vertices where the cut meets Q's faces.
  const double tol = 0.6 * o.voxel_size_mm, r = o.pin_diameter_mm / 2, L = o.pin_length_mm;
  const Vec3 n = split_->plane_normal;
  double deepest_pin = 0;
  int outside_pins = 0;
  for (const Vec3& p : split_->half_a.positions) {
    const double s = n.dot(p - axis_->point);
    if (s >= -tol) continue;
    bool in_pin = false;
    for (const Vec3& c : split_->pin_centres) {
      const Vec3 q = p - c;
      if (-n.dot(q) <= L + tol && (q - q.dot(n) * n).norm() <= r + tol) in_pin = true;
    }
    outside_pins += !in_pin;
    deepest_pin = std::max(deepest_pin, -s);
  }
  EXPECT_EQ(outside_pins, 0);
  EXPECT_NEAR(deepest_pin, L, tol);  // the pins do stick out of A by their length
  int wrong_side = 0;
  for (const Vec3& p : split_->half_b.positions) wrong_side += n.dot(p - axis_->point) > tol;
  EXPECT_EQ(wrong_side, 0);
}

TEST_F(SplitTube, sockets_are_open_in_b_and_pins_solid_in_a) {
  const Vec3 n = split_->plane_normal;
  for (const Vec3& c : split_->pin_centres) {
    const Vec3 in_pin = c - 2.0 * n;  // halfway along the pin, on its axis
    EXPECT_TRUE(inside(split_->half_a, in_pin));
    EXPECT_FALSE(inside(split_->half_b, in_pin));
    // Beside the socket, B is solid.
    EXPECT_TRUE(inside(split_->half_b, in_pin + 2.0 * Vec3::UnitZ()));
  }
}

TEST_F(SplitTube, slots_go_through_the_wall_next_to_solid_material) {
  const SplitOptions o = testOptions();
  ASSERT_EQ(split_->strap_slots.size(), 8u);
  for (const StrapSlot& slot : split_->strap_slots) {
    const TriangleMesh& half = slot.half == 'A' ? split_->half_a : split_->half_b;
    SCOPED_TRACE(std::string("slot on half ") + slot.half + " seam " + std::to_string(slot.seam));
    // Open at the middle of the wall and near both wall faces, material 1.5 mm beyond its ends.
    for (double depth : {-2.0, 0.0, 2.0}) EXPECT_FALSE(inside(half, slot.centre + depth * slot.through));
    const Vec3 beside = slot.centre + (o.slot_width_mm / 2 + 1.5) * Vec3::UnitZ();
    const Vec3 beside2 = slot.centre - (o.slot_width_mm / 2 + 1.5) * Vec3::UnitZ();
    EXPECT_TRUE(inside(half, beside));
    EXPECT_TRUE(inside(half, beside2));
    EXPECT_NEAR(std::abs(split_->plane_normal.dot(slot.centre - axis_->point)), o.slot_seam_distance_mm, 1e-9);
    EXPECT_NEAR(std::abs(slot.centre.z()), 35 - o.slot_end_margin_mm, 1e-9);
  }
}

// A window through the wall on seam 1 (+x) from z = -20 to 5 mm: the pin near z = -12.5 has no
// solid wall within its search range, the one near z = 12.5 does.
TEST(SplitCast, pins_go_only_where_the_wall_is_solid) {
  auto window = [](int i, int j) {
    const double z = kZ0 + i + 0.5, a = 2 * kPi * (j + 0.5) / kTheta;
    return z > -20 && z < 5 && std::abs(std::remainder(a, 2 * kPi)) < 0.25;
  };
  const TriangleMesh holed = cellTube(kRin, kRout, kZ0, kZ1, kTheta, kZ, window);
  ASSERT_TRUE(mesh::inspectMesh(holed, {.self_intersections = false}).closed);
  const SplitOptions o = testOptions();
  const SplitResult split = splitCast(holed, {Vec3::Zero(), Vec3::UnitZ()}, o);
  EXPECT_EQ(split.pins_per_seam[0], 2);
  EXPECT_EQ(split.pins_per_seam[1], 1);
  const double r = o.pin_diameter_mm / 2, c = o.fit_clearance_mm;
  for (std::size_t k = 0; k < split.pin_centres.size(); ++k) {
    const Vec3& p = split.pin_centres[k];
    if (split.pin_seams[k] != 1) continue;
    EXPECT_GT(p.x(), 0);
    EXPECT_GE(p.z(), 5 + r + c + o.pin_wall_margin_mm - 1e-9) << "the socket would break into the window";
  }
  expectPrintable(split.half_a, "half A");
  expectPrintable(split.half_b, "half B");
  EXPECT_TRUE(split.warnings.empty());
}

TEST(SplitCast, warns_when_a_seam_gets_no_pin) {
  auto window = [](int i, int j) {
    const double z = kZ0 + i + 0.5, a = 2 * kPi * (j + 0.5) / kTheta;
    return z > -24 && z < 24 && std::abs(std::remainder(a, 2 * kPi)) < 0.25;
  };
  const TriangleMesh holed = cellTube(kRin, kRout, kZ0, kZ1, kTheta, kZ, window);
  const SplitResult split = splitCast(holed, {Vec3::Zero(), Vec3::UnitZ()}, testOptions());
  EXPECT_EQ(split.pins_per_seam[0], 2);
  EXPECT_EQ(split.pins_per_seam[1], 0);
  bool warned = false;
  for (const std::string& w : split.warnings) warned |= w.find("seam 1 got no pin") != std::string::npos;
  EXPECT_TRUE(warned) << split.warnings.size() << " warnings";
}

TEST(SplitCast, angle_turns_the_plane_about_the_axis) {
  // A short tube (no room for pins between the 15 mm slot zones: a warning, not an error).
  const TriangleMesh tube = cellTube(kRin, kRout, -13, 13, kTheta, 26);
  SplitOptions o = testOptions();
  o.voxel_size_mm = 0.6;
  o.angle_deg = 90;
  const SplitResult split = splitCast(tube, {Vec3::Zero(), Vec3::UnitZ()}, o);
  // +y turned by 90 degrees about +z is -x.
  EXPECT_LT((split.plane_normal + Vec3::UnitX()).norm(), 1e-12);
  EXPECT_EQ(split.pins, 0);
  bool warned = false;
  for (const std::string& w : split.warnings) warned |= w.find("too short for pins") != std::string::npos;
  EXPECT_TRUE(warned);
  // Within 0.6 voxel of the plane: the polygonization's vertices where the cut meets Q's faces.
  for (const Vec3& p : split.half_a.positions) ASSERT_LE(p.x(), 0.6 * o.voxel_size_mm);
  for (const Vec3& p : split.half_b.positions) ASSERT_GE(p.x(), -0.6 * o.voxel_size_mm);
  expectPrintable(split.half_a, "half A");
  expectPrintable(split.half_b, "half B");
  // At 0.6 mm voxels the short tube's sharp rims (a large share of its surface) round off by
  // about 0.6 % of its volume.
  const double tube_volume = mesh::testing::signedVolume(tube);
  EXPECT_NEAR(split.volume_a + split.volume_b,
              tube_volume - split.slots * o.slot_width_mm * o.slot_height_mm * (kRout - kRin), 0.01 * tube_volume);
}

void expectInputError(const std::function<void()>& f, std::initializer_list<std::string> parts) {
  try {
    f();
    ADD_FAILURE() << "expected InputError";
  } catch (const InputError& e) {
    for (const auto& part : parts) EXPECT_NE(std::string(e.what()).find(part), std::string::npos) << e.what();
  }
}

TEST(SplitCast, bad_options_and_open_solids_are_input_errors_naming_the_field) {
  const TriangleMesh tube = cellTube(kRin, kRout, -10, 10, 40, 4);
  const LimbAxis axis{Vec3::Zero(), Vec3::UnitZ()};
  auto with = [&](const std::function<void(SplitOptions&)>& change) {
    SplitOptions o;
    change(o);
    return [&tube, &axis, o] { splitCast(tube, axis, o); };
  };
  expectInputError(with([](SplitOptions& o) { o.voxel_size_mm = 0; }), {"voxel_size_mm", "= 0"});
  expectInputError(with([](SplitOptions& o) { o.pin_length_mm = -1; }), {"pin_length_mm", "-1"});
  expectInputError(with([](SplitOptions& o) { o.fit_clearance_mm = 1.25; }), {"fit_clearance_mm", "1.25", "radius"});
  expectInputError(with([](SplitOptions& o) { o.voxel_size_mm = 1; }), {"voxel_size_mm", "too coarse"});
  expectInputError(with([](SplitOptions& o) { o.angle_deg = std::nan(""); }), {"angle_deg"});
  expectInputError(with([](SplitOptions& o) { o.slot_seam_distance_mm = 1; }), {"slot_seam_distance_mm"});
  expectInputError([&] { splitCast(tube, {Vec3::Zero(), Vec3::Zero()}, {}); }, {"direction"});
  expectInputError([&] { splitCast(mesh::testing::tube(20, 0, 50, 32, 5), axis, {}); }, {"not closed"});
}

TEST(SplitCast, progress_callback_cancels) {
  const TriangleMesh tube = cellTube(kRin, kRout, -10, 10, 40, 4);
  SplitOptions o = testOptions();
  o.progress = [](std::string_view stage, double) { return stage != "split"; };
  EXPECT_THROW(splitCast(tube, {Vec3::Zero(), Vec3::UnitZ()}, o), Cancelled);
}

}  // namespace
}  // namespace castforge::solid

namespace castforge::solid {
// The fixing sites are where splitCast first looks: one capsule per planned pin on each seam (across
// the seam, at the seam point) and one disc per slot (off the plane on its half, near each end).
TEST(FixingSites, lie_where_the_split_looks_first_on_each_seam_and_half) {
  const mesh::TriangleMesh tube = mesh::testing::tube(40, 0, 200, 96, 100);
  const LimbAxis axis{Vec3(0, 0, 100), Vec3::UnitZ()};
  SplitOptions o;
  o.pin_spacing_mm = 60;
  const FixingPlan plan = fixingPlan(-100, 100, o);
  ASSERT_EQ(plan.pin_t.size(), 3u);  // [-85, 85]: 170 / 60 -> 3 positions, centred
  EXPECT_NEAR(plan.pin_t[1], 0, 1e-12);
  EXPECT_NEAR(plan.slot_t[0], -90, 1e-12);
  const std::vector<FixingSite> sites = fixingSites(tube, axis, o);
  int pins = 0, slots = 0;
  const SplitFrame frame = splitFrame(axis, o.angle_deg);
  for (const auto& s : sites) {
    EXPECT_NEAR(std::hypot(s.centre.x(), s.centre.y()), 40, 0.5);  // on the wall
    const double off_plane = frame.normal.dot(s.centre - axis.point);
    if (s.kind == FixingSite::Kind::Pin) {
      ++pins;
      EXPECT_LT(std::abs(off_plane), 1.5);
      EXPECT_NEAR(s.half_length_mm, o.pin_length_mm + 2 * o.fit_clearance_mm, 1e-12);
    } else {
      ++slots;
      EXPECT_NEAR(std::abs(off_plane), o.slot_seam_distance_mm, 1.5);
      EXPECT_EQ(s.half_length_mm, 0);
    }
  }
  EXPECT_EQ(pins, 6);
  EXPECT_EQ(slots, 8);
}
}  // namespace castforge::solid

namespace castforge::solid {
// Fixing sites are the rays' exact crossings of the wall, and a pin site asks for the thickness a
// straight pin along the plane normal needs where the wall crosses the plane at an angle.
TEST(FixingSites, are_exact_crossings_and_a_tilted_wall_asks_for_a_boss) {
  const SplitOptions o;
  const double depth = o.pin_diameter_mm / 2 + o.fit_clearance_mm + o.pin_wall_margin_mm;
  const double span = o.pin_length_mm + o.fit_clearance_mm + 2 * o.voxel_size_mm;
  // A coarse tube (24 facets) centred on the axis: the seam rays (+-x) hit facet middles, walls
  // parallel to the normal (y): 4.0 mm, no boss.
  mesh::TriangleMesh centred = mesh::testing::tube(40, 0, 200, 24, 6);
  const Eigen::Matrix3d half_facet = Eigen::AngleAxisd(std::numbers::pi / 24, Vec3::UnitZ()).toRotationMatrix();
  for (Vec3& p : centred.positions) p = half_facet * p;  // vertices at +-7.5 degrees from the rays
  int pins = 0;
  for (const auto& s : fixingSites(centred, {Vec3(0, 0, 100), Vec3::UnitZ()}, o)) {
    if (s.kind != FixingSite::Kind::Pin) continue;
    ++pins;
    EXPECT_NEAR(s.centre.y(), 0, 1e-9);  // on the ray itself, not at a vertex 5 mm away
    EXPECT_NEAR(s.min_thickness_mm, 2 * depth + o.voxel_size_mm, 0.05);
  }
  // The same tube with the axis 12 mm off its centre along y: the rays meet the wall where its normal
  // leans towards y by asin(12 / 40) (within a facet's 7.5 degrees).
  mesh::TriangleMesh fine = mesh::testing::tube(40, 0, 200, 192, 20);
  EXPECT_EQ(pins, 6);
  pins = 0;
  for (const auto& s : fixingSites(fine, {Vec3(0, 12, 100), Vec3::UnitZ()}, o)) {
    if (s.kind != FixingSite::Kind::Pin) continue;
    ++pins;
    EXPECT_NEAR(s.centre.y(), 12, 1e-9);
    EXPECT_NEAR(s.min_thickness_mm, 2 * depth + span * 12.0 / 40 + o.voxel_size_mm, 0.1);  // 5.56 mm
  }
  EXPECT_EQ(pins, 6);
}

TEST(FixingThickness, is_the_sites_thickness_on_the_capsule_falling_to_t_min_over_the_falloff) {
  mesh::TriangleMesh band;
  for (int i = 0; i <= 40; ++i) band.positions.emplace_back(0.5 * i, 0, 0);  // points 0..20 mm along x
  FixingSite site;
  site.centre = Vec3::Zero();
  site.radius_mm = 3;
  site.direction = Vec3::UnitY();
  site.half_length_mm = 0;
  site.min_thickness_mm = 6;
  const std::vector<double> t = fixingThickness(band, {site}, 4.0, 4.0);
  EXPECT_DOUBLE_EQ(t[0], 6);       // on the capsule
  EXPECT_DOUBLE_EQ(t[6], 6);       // 3 mm: its rim
  EXPECT_DOUBLE_EQ(t[10], 5);      // 5 mm: halfway down the 4 mm falloff
  EXPECT_DOUBLE_EQ(t[14], 0);      // 7 mm: beyond it
  site.min_thickness_mm = 3.9;     // a site that asks for less than t_min makes no boss
  for (const double x : fixingThickness(band, {site}, 4.0)) EXPECT_EQ(x, 0);
}

TEST(SeamLines, follow_the_wall_where_the_plane_cuts_it_from_end_to_end) {
  const mesh::TriangleMesh tube = mesh::testing::tube(40, 0, 200, 192, 101);
  const auto lines = seamLines(tube, {Vec3(0, 0, 100), Vec3::UnitZ()}, SplitOptions{}, 2.0);
  for (int seam = 0; seam < 2; ++seam) {
    ASSERT_GE(lines[std::size_t(seam)].size(), 90u);
    for (const Vec3& p : lines[std::size_t(seam)]) {
      EXPECT_NEAR(std::abs(p.y()), 0, 1e-9);                    // a vertex on the plane (the tube has one at angle 0)
      EXPECT_NEAR(p.x(), seam == 0 ? -40 : 40, 1e-9) << seam;  // seam 0 along axis x normal = z x y = -x
    }
    EXPECT_LT(lines[std::size_t(seam)].front().z(), 3);
    EXPECT_GT(lines[std::size_t(seam)].back().z(), 197);
  }
}
}  // namespace castforge::solid

namespace castforge::solid {
namespace {
// The outer layer's fixing: pairs of cable-tie holes, matched across each seam, through a plain tube.
TEST(SplitCableTies, holes_come_in_matched_pairs_along_both_seams_and_remove_their_volume) {
  const TriangleMesh tube = cellTube(kRin, kRout, 0, 120, kTheta, 120);
  const LimbAxis axis = limbAxis(tube);
  SplitOptions o = testOptions();
  o.fixing = SplitFixing::CableTies;
  const SplitResult s = splitCast(tube, axis, o);
  expectPrintable(s.half_a, "half A");
  expectPrintable(s.half_b, "half B");
  EXPECT_EQ(s.components_a, 1u);
  EXPECT_EQ(s.components_b, 1u);
  EXPECT_EQ(s.pins, 0);
  EXPECT_EQ(s.slots, 0);
  // 120 mm, 10 mm margins: 100 mm at 25 mm spacing = 5 pairs on each seam.
  EXPECT_EQ(s.tie_pairs_per_seam[0], 5);
  EXPECT_EQ(s.tie_pairs_per_seam[1], 5);
  ASSERT_EQ(s.tie_holes.size(), 20u);
  for (std::size_t k = 0; k < s.tie_holes.size(); k += 2) {
    const CableTieHole &a = s.tie_holes[k], &b = s.tie_holes[k + 1];
    EXPECT_EQ(a.half, 'A');
    EXPECT_EQ(b.half, 'B');
    EXPECT_EQ(a.seam, b.seam);
    EXPECT_DOUBLE_EQ(a.axial_mm, b.axial_mm);
    // Each centre lies tie_edge_distance from the plane, on its own half, in the wall.
    EXPECT_NEAR(s.plane_normal.dot(a.centre - axis.point), o.tie_edge_distance_mm, 1e-6);
    EXPECT_NEAR(s.plane_normal.dot(b.centre - axis.point), -o.tie_edge_distance_mm, 1e-6);
    const double radius = ((a.centre - axis.point) - (a.centre - axis.point).dot(axis.direction) * axis.direction).norm();
    EXPECT_GT(radius, kRin);
    EXPECT_LT(radius, kRout);
    // Nothing of half A inside its hole's cylinder (a 0.5 mm voxel's rounding aside).
    for (const auto& p : s.half_a.positions) {
      const Vec3 d = p - a.centre;
      const double along = d.dot(a.through);
      if (std::abs(along) > 0.5 * (kRout - kRin) - 0.5) continue;
      EXPECT_GT((d - along * a.through).norm(), o.tie_hole_diameter_mm / 2 - 0.3);
    }
  }
  // The holes take their volume: pi r^2 x wall per hole.
  const double tube_volume = mesh::testing::signedVolume(tube);
  const double r = o.tie_hole_diameter_mm / 2;
  const double holes = double(s.tie_holes.size()) * kPi * r * r * (kRout - kRin);
  std::printf("cable ties: %zu holes, A + B %.1f mm^3 against %.1f expected\n", s.tie_holes.size(), s.volume_a + s.volume_b,
              tube_volume - holes);
  EXPECT_NEAR(s.volume_a + s.volume_b, tube_volume - holes, 0.003 * tube_volume);
  // Refused: a hole that would open the cut edge.
  o.tie_edge_distance_mm = 3;
  EXPECT_THROW(validate(o, "split"), InputError);
}

}  // namespace
}  // namespace castforge::solid
