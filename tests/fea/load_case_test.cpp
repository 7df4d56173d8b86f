// Load cases: JSON parsing and its errors, regions -> patches of exposed voxel faces, exact totals of
// distributed loads, the 3-point bending preset, and the check that every part is held.
#include "fea/load_case.h"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <set>

#include "core/error.h"
#include "fea/fea_test_grids.h"
#include "fea/voxelize.h"

using namespace castforge;
using namespace castforge::fea;
using Vec3 = Eigen::Vector3d;

namespace {

template <typename F>
std::string messageOf(F&& f) {
  try {
    f();
  } catch (const InputError& e) {
    return e.what();
  }
  return "(no InputError)";
}

Vec3 totalForce(const LoadCase& load) {
  Vec3 sum = Vec3::Zero();
  for (const Vec3& f : load.nodal_force_n) sum += f;
  return sum;
}

/// Nodes with any held bit, and with exactly `bits`.
std::size_t countMask(const LoadCase& load, uint8_t bits) {
  return std::size_t(std::count(load.fixed_mask.begin(), load.fixed_mask.end(), bits));
}

/// A UV sphere (closed, outward) for vertex-set regions.
mesh::TriangleMesh sphereMesh(double r, int rings, int segments) {
  mesh::TriangleMesh m;
  const double pi = std::numbers::pi;
  m.positions.push_back({0, 0, -r});
  for (int i = 1; i < rings; ++i)
    for (int j = 0; j < segments; ++j) {
      const double theta = pi * i / rings - pi / 2, phi = 2 * pi * j / segments;
      m.positions.push_back(r *
                            Vec3(std::cos(theta) * std::cos(phi), std::cos(theta) * std::sin(phi), std::sin(theta)));
    }
  m.positions.push_back({0, 0, r});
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

}  // namespace

TEST(LoadCaseJson, parses_every_region_kind_and_the_preset) {
  const LoadCaseSpec spec = parseLoadCase(R"({
    "description": "two supports, two loads",
    "regions": [
      {"name": "wrist", "shape": "box", "min_mm": [0, 0, 0], "max_mm": [10, 20, 1], "support": "fixed"},
      {"shape": "sphere", "center_mm": [5, 5, 30], "radius_mm": 4, "support": "roller", "axis": "y"},
      {"shape": "vertices", "vertices": [3, 1, 4], "load_n": [0, -50, 0]},
      {"shape": "vertices", "vertex_property": "press", "load_n": [1, 2, 3]}
    ],
    "three_point_bending": {"load_n": 150, "side": "-x", "support_fraction": 0.2, "patch_width_mm": 8,
                           "support_width_mm": 4}
  })",
                                          "case.json");
  ASSERT_EQ(spec.regions.size(), 4u);
  EXPECT_EQ(spec.source, "case.json");
  EXPECT_EQ(spec.regions[0].label, "regions[0] (\"wrist\")");
  EXPECT_EQ(spec.regions[0].shape, RegionShape::kBox);
  EXPECT_EQ(spec.regions[0].held_axes, kHoldAll);
  EXPECT_EQ(spec.regions[0].max_mm, Vec3(10, 20, 1));
  EXPECT_EQ(spec.regions[1].shape, RegionShape::kSphere);
  EXPECT_EQ(spec.regions[1].held_axes, kHoldY);
  EXPECT_DOUBLE_EQ(spec.regions[1].radius_mm, 4);
  EXPECT_EQ(spec.regions[2].vertices, (std::vector<uint32_t>{3, 1, 4}));
  EXPECT_FALSE(spec.regions[2].isSupport());
  EXPECT_EQ(spec.regions[2].load_n, Vec3(0, -50, 0));
  EXPECT_EQ(spec.regions[3].vertex_property, "press");
  ASSERT_TRUE(spec.three_point.has_value());
  EXPECT_DOUBLE_EQ(spec.three_point->load_n, 150);
  EXPECT_EQ(spec.three_point->side, "-x");
  EXPECT_DOUBLE_EQ(spec.three_point->support_fraction, 0.2);
  EXPECT_DOUBLE_EQ(spec.three_point->patch_width_mm, 8);
  EXPECT_DOUBLE_EQ(spec.three_point->support_width_mm, 4);
  // An empty preset object takes every documented default.
  const LoadCaseSpec defaults = parseLoadCase(R"({"three_point_bending": {}})", "d.json");
  EXPECT_DOUBLE_EQ(defaults.three_point->load_n, 200);
  EXPECT_EQ(defaults.three_point->side, "+y");
  EXPECT_DOUBLE_EQ(defaults.three_point->support_fraction, 0.15);
  EXPECT_DOUBLE_EQ(defaults.three_point->patch_width_mm, 10);
  EXPECT_DOUBLE_EQ(defaults.three_point->support_width_mm, 0);
}

TEST(LoadCaseJson, errors_name_the_file_the_field_and_the_value) {
  auto error = [](const std::string& text) { return messageOf([&] { parseLoadCase(text, "load_case.json"); }); };
  const std::string box = R"({"shape": "box", "min_mm": [0, 0, 0], "max_mm": [1, 1, 1], "support": "fixed"})";
  EXPECT_EQ(error(R"({"regions": [)" + box + "," + box +
                  R"(, {"shape": "sphere", "center_mm": [0, 0, 0], "radius_mm": -1, "load_n": [0, 0, 1]}]})"),
            "load_case.json: regions[2].radius_mm = -1 must be a positive number");
  EXPECT_EQ(error(R"({"regions": [{"shape": "box", "min_mm": [0, 0], "max_mm": [1, 1, 1], "support": "fixed"}]})"),
            "load_case.json: regions[0].min_mm = [0,0] must be an array of 3 numbers [x, y, z]");
  EXPECT_EQ(error(R"({"regions": [{"shape": "box", "min_mm": [0, 0, 5], "max_mm": [1, 1, 1], "support": "fixed"}]})"),
            "load_case.json: regions[0].max_mm[2] = 1 must be >= min_mm[2] = 5");
  EXPECT_EQ(error(R"({"regions": [{"shape": "cone", "support": "fixed"}]})"),
            "load_case.json: regions[0].shape = \"cone\" must be box, sphere or vertices");
  EXPECT_EQ(error(R"({"regions": [{"shape": "box", "min_mm": [0, 0, 0], "max_mm": [1, 1, 1], "support": "pinned"}]})"),
            "load_case.json: regions[0].support = \"pinned\" must be fixed or roller");
  EXPECT_NE(error(R"({"regions": [{"shape": "box", "min_mm": [0, 0, 0], "max_mm": [1, 1, 1], "support": "roller"}]})")
                .find("regions[0].axis is missing (the held axis of a roller"),
            std::string::npos);
  EXPECT_EQ(
      error(
          R"({"regions": [{"shape": "box", "min_mm": [0, 0, 0], "max_mm": [1, 1, 1], "support": "roller", "axis": "w"}]})"),
      "load_case.json: regions[0].axis = \"w\" must be distinct axes from x, y, z, e.g. \"y\" or \"xz\"");
  EXPECT_NE(
      error(
          R"({"regions": [{"shape": "box", "min_mm": [0, 0, 0], "max_mm": [1, 1, 1], "support": "fixed", "load_n": [0, 0, 1]}]})")
          .find("regions[0] needs exactly one of \"support\""),
      std::string::npos);
  EXPECT_NE(error(R"({"regions": [{"shape": "box", "min_mm": [0, 0, 0], "max_mm": [1, 1, 1], "suport": "fixed"}]})")
                .find("regions[0].suport is not a known field (expected one of: name, shape,"),
            std::string::npos);
  EXPECT_EQ(error(R"({"regions": [{"shape": "vertices", "vertices": [1, -2], "load_n": [0, 0, 1]}]})"),
            "load_case.json: regions[0].vertices[1] = -2 must be a vertex index (an integer >= 0)");
  EXPECT_EQ(
      error(R"({"regions": [{"shape": "sphere", "center_mm": [0, 0, 0], "radius_mm": 2, "load_n": [0, "a", 1]}]})"),
      "load_case.json: regions[0].load_n[1] = \"a\" must be a number");
  EXPECT_EQ(error(R"({"three_point_bending": {"side": "+w"}})"),
            "load_case.json: three_point_bending.side = +w must be +x, -x, +y, -y, +z or -z");
  EXPECT_EQ(error(R"({"three_point_bending": {"support_fraction": 0.5}})"),
            "load_case.json: three_point_bending.support_fraction = 0.5 must be in (0, 0.5)");
  EXPECT_EQ(error(R"({"three_point_bending": {"load_n": 0}})"),
            "load_case.json: three_point_bending.load_n = 0 must be a positive number");
  EXPECT_NE(error(R"({"regions": [], "loads": []})").find("load_case.json: loads is not a known field (expected one of: regions, three_point_bending, description)"), std::string::npos);
  EXPECT_NE(error(R"({})").find("nothing supports or loads"), std::string::npos);
  EXPECT_NE(error(R"({"regions": [)").find("load_case.json: not valid JSON"), std::string::npos);
  EXPECT_NE(
      messageOf([] { readLoadCase("/nonexistent/load_case.json"); }).find("/nonexistent/load_case.json: cannot open"),
      std::string::npos);
}

TEST(LoadCaseBuild, box_load_is_a_uniform_traction_with_the_exact_total) {
  const HexLevel level = buildHexLevel(test::boxGrid(20, 10, 4, 1.0));  // [0, 20] x [0, 10] x [0, 4]
  LoadCaseSpec spec;
  spec.source = "test";
  RegionSpec top;
  top.label = "top";
  top.min_mm = Vec3(-1, -1, 3.9);
  top.max_mm = Vec3(21, 11, 5);
  top.load_n = Vec3(3, 0, -100);
  RegionSpec bottom;
  bottom.label = "bottom";
  bottom.min_mm = Vec3(-1, -1, -1);
  bottom.max_mm = Vec3(21, 11, 0.1);
  bottom.held_axes = kHoldAll;
  spec.regions = {top, bottom};
  LoadCaseReport report;
  const LoadCase load = buildLoadCase(level, spec, nullptr, &report);
  EXPECT_NEAR((totalForce(load) - Vec3(3, 0, -100)).norm(), 0, 1e-12);
  ASSERT_EQ(report.regions.size(), 2u);
  EXPECT_EQ(report.regions[0].faces, 200u);  // only the top faces have centres at z = 4
  EXPECT_EQ(report.regions[0].nodes, 21u * 11u);
  EXPECT_DOUBLE_EQ(report.regions[0].area_mm2, 200);
  EXPECT_EQ(report.regions[0].kind, "load");
  EXPECT_NEAR((report.regions[0].centroid_mm - Vec3(10, 5, 4)).norm(), 0, 1e-12);
  EXPECT_EQ(report.regions[1].kind, "fixed");
  EXPECT_EQ(countMask(load, kHoldAll), 21u * 11u);  // every bottom node, no other
  EXPECT_EQ(countMask(load, 0), level.nodeCount() - 21u * 11u);
  // Traction 100 N / 200 mm^2: an interior top node carries 4 quarter faces, an edge node 2, a corner 1.
  for (std::size_t n = 0; n < level.nodeCount(); ++n) {
    const Vec3 p = test::nodePosition(level, n);
    if (p.z() != 4) {
      EXPECT_EQ(load.nodal_force_n[n], Vec3::Zero());
      continue;
    }
    const int shared = (p.x() > 0 && p.x() < 20 ? 2 : 1) * (p.y() > 0 && p.y() < 10 ? 2 : 1);
    EXPECT_NEAR(load.nodal_force_n[n].z(), -100.0 / 200 / 4 * shared, 1e-12);
  }
  EXPECT_TRUE(report.warnings.empty());
}

TEST(LoadCaseBuild, sphere_and_roller_supports_hold_the_named_axes) {
  const HexLevel level = buildHexLevel(test::boxGrid(10, 10, 10, 0.5));  // [0, 5]^3
  LoadCaseSpec spec;
  RegionSpec corner;
  corner.label = "corner";
  corner.shape = RegionShape::kSphere;
  corner.center_mm = Vec3(0, 0, 0);
  corner.radius_mm = 1.2;
  corner.held_axes = kHoldY;
  spec.regions = {corner};
  LoadCaseReport report;
  const LoadCase load = buildLoadCase(level, spec, nullptr, &report);
  EXPECT_EQ(report.regions[0].kind, "roller y");
  std::size_t held = 0;
  for (std::size_t n = 0; n < level.nodeCount(); ++n) {
    if (!load.fixed_mask[n]) continue;
    ++held;
    EXPECT_EQ(load.fixed_mask[n], kHoldY);
    EXPECT_LE(test::nodePosition(level, n).norm(), 1.2 + 0.5 * std::sqrt(2.0));  // nodes of faces centred within r
  }
  EXPECT_EQ(held, report.regions[0].nodes);
  EXPECT_GT(held, 0u);
  // Loads only: the report warns that nothing is loaded.
  EXPECT_FALSE(report.warnings.empty());
}

TEST(LoadCaseBuild, vertex_sets_select_the_faces_nearest_their_vertices) {
  const mesh::TriangleMesh ball = sphereMesh(10, 24, 48);
  const VoxelGrid grid = voxelizeSolid(ball, 1.0);
  const HexLevel level = buildHexLevel(grid);
  mesh::TriangleMesh surface = ball;
  std::vector<double> press(ball.vertexCount(), 0.0);
  std::vector<uint32_t> cap;
  for (uint32_t v = 0; v < ball.vertexCount(); ++v)
    if (ball.positions[v].z() > 8) {
      press[v] = 1;
      cap.push_back(v);
    }
  surface.vertex_properties["press"] = press;
  for (bool by_property : {true, false}) {
    LoadCaseSpec spec;
    spec.source = "ball.json";
    RegionSpec r;
    r.label = "regions[0]";
    r.shape = RegionShape::kVertices;
    if (by_property)
      r.vertex_property = "press";
    else
      r.vertices = cap;
    r.load_n = Vec3(0, 0, -40);
    spec.regions = {r};
    LoadCaseReport report;
    const LoadCase load = buildLoadCase(level, spec, &surface, &report);
    EXPECT_NEAR((totalForce(load) - Vec3(0, 0, -40)).norm(), 0, 1e-12);
    EXPECT_GT(report.regions[0].faces, 20u);
    for (std::size_t n = 0; n < level.nodeCount(); ++n)
      if (load.nodal_force_n[n].squaredNorm() > 0) {
        EXPECT_GT(test::nodePosition(level, n).z(), 6.0);
      }
    EXPECT_GT(report.regions[0].centroid_mm.z(), 8.0);
  }
  LoadCaseSpec bad;
  bad.source = "ball.json";
  RegionSpec r;
  r.label = "regions[0]";
  r.shape = RegionShape::kVertices;
  r.vertices = {0, uint32_t(ball.vertexCount())};
  r.load_n = Vec3(0, 0, 1);
  bad.regions = {r};
  EXPECT_EQ(messageOf([&] { buildLoadCase(level, bad, &surface); }),
            "ball.json: regions[0].vertices[1] = " + std::to_string(ball.vertexCount()) +
                ": outside the surface's vertices 0.." + std::to_string(ball.vertexCount() - 1));
  EXPECT_NE(messageOf([&] {
              buildLoadCase(level, bad);
            }).find("regions[0]: a vertices region needs the solid's surface mesh"),
            std::string::npos);
  bad.regions[0].vertex_property = "T";
  EXPECT_NE(messageOf([&] {
              buildLoadCase(level, bad, &surface);
            }).find("regions[0].vertex_property = \"T\": the surface mesh has no such vertex property (it has: press)"),
            std::string::npos);
}

TEST(LoadCaseBuild, a_region_that_misses_the_solid_is_an_error_naming_it) {
  const HexLevel level = buildHexLevel(test::boxGrid(4, 4, 4, 1.0));
  LoadCaseSpec spec;
  spec.source = "case.json";
  RegionSpec far;
  far.label = "regions[1] (\"elbow\")";
  far.shape = RegionShape::kSphere;
  far.center_mm = Vec3(100, 0, 0);
  far.radius_mm = 3;
  far.held_axes = kHoldAll;
  spec.regions = {far};
  EXPECT_EQ(messageOf([&] { buildLoadCase(level, spec); }),
            "case.json: regions[1] (\"elbow\"): the sphere selects no exposed face of the voxelized solid (which spans "
            "(0, 0, 0) "
            "to (4, 4, 4) mm)");
}

TEST(ThreePointBending, supports_and_load_sit_where_documented) {
  // A beam 20 (x) x 10 (y) x 120 (z) mm: limb axis z, length 120, centroid z = 60.
  const HexLevel level = buildHexLevel(test::boxGrid(20, 10, 120, 1.0));
  LoadCaseSpec spec;
  spec.three_point = ThreePointBending{};
  LoadCaseReport report;
  const LoadCase load = buildLoadCase(level, spec, nullptr, &report);
  ASSERT_TRUE(report.three_point.has_value());
  const ThreePointReport& t = *report.three_point;
  EXPECT_NEAR((t.axis - Vec3::UnitZ()).norm(), 0, 1e-9);
  EXPECT_NEAR(t.length(), 120, 1e-9);
  EXPECT_NEAR(t.support_s_mm[0], -60 + 0.15 * 120, 1e-9);  // z = 18
  EXPECT_NEAR(t.support_s_mm[1], 60 - 0.15 * 120, 1e-9);   // z = 102
  EXPECT_NEAR(t.load_s_mm, 0, 1e-9);                       // z = 60
  ASSERT_EQ(report.regions.size(), 3u);
  EXPECT_EQ(report.regions[0].label, "support_1");
  EXPECT_EQ(report.regions[0].kind, "roller y");
  EXPECT_EQ(report.regions[1].kind, "roller y");
  // The rollers' free rigid modes go at one node each, the nodes nearest the patch centres.
  EXPECT_EQ(t.pin_held[0], "xz");
  EXPECT_EQ(t.pin_held[1], "x");
  EXPECT_NEAR((t.pin_node_mm[0] - Vec3(10, 0, 18)).norm(), 0, 1e-9);
  EXPECT_NEAR((t.pin_node_mm[1] - Vec3(10, 0, 102)).norm(), 0, 1e-9);
  EXPECT_EQ(report.regions[2].kind, "load");
  // The load patch: 10 mm along the axis (10 voxel layers) across the 20 mm width. The supports are
  // lines: the face rows within half a voxel of z = 18 and 102 (17.5 and 18.5, 101.5 and 102.5).
  EXPECT_EQ(report.regions[2].faces, 10u * 20u);
  EXPECT_EQ(report.regions[0].faces, 2u * 20u);
  EXPECT_EQ(report.regions[1].faces, 2u * 20u);
  EXPECT_NEAR((report.regions[0].centroid_mm - Vec3(10, 0, 18)).norm(), 0, 1e-9);
  EXPECT_NEAR((report.regions[1].centroid_mm - Vec3(10, 0, 102)).norm(), 0, 1e-9);
  EXPECT_NEAR((report.regions[2].centroid_mm - Vec3(10, 10, 60)).norm(), 0, 1e-9);
  EXPECT_NEAR((totalForce(load) - Vec3(0, -200, 0)).norm(), 0, 1e-12);  // +y side pushed towards -y
  for (std::size_t n = 0; n < level.nodeCount(); ++n) {
    const Vec3 p = test::nodePosition(level, n);
    if (load.fixed_mask[n] == kHoldAll) {
      EXPECT_EQ(p, Vec3(10, 0, 18));
    } else if (load.fixed_mask[n] == (kHoldX | kHoldY)) {
      EXPECT_EQ(p, Vec3(10, 0, 102));
    } else if (load.fixed_mask[n] == kHoldY) {
      EXPECT_EQ(p.y(), 0);
      EXPECT_TRUE((p.z() >= 17 && p.z() <= 19) || (p.z() >= 101 && p.z() <= 103)) << p.transpose();
    } else {
      EXPECT_EQ(load.fixed_mask[n], 0);
    }
    if (load.nodal_force_n[n].squaredNorm() > 0) {
      EXPECT_EQ(p.y(), 10);
      EXPECT_TRUE(p.z() >= 55 && p.z() <= 65) << p.transpose();
    }
  }
  EXPECT_TRUE(findUnsupportedComponents(level, load).ok());
}

TEST(ThreePointBending, patches_on_a_tube_are_the_outermost_faces_only) {
  // A tube along x: the load patch is on the outside of the +y half, never on the inside of the -y half.
  const HexLevel level = buildHexLevel(test::cylinderShell(15, 3, 150, 1.0));
  LoadCaseSpec spec;
  spec.three_point = ThreePointBending{.load_n = 120, .side = "-y", .limb_direction = {}};
  LoadCaseReport report;
  const LoadCase load = buildLoadCase(level, spec, nullptr, &report);
  EXPECT_NEAR((report.three_point->axis - Vec3::UnitX()).norm(), 0, 1e-9);
  EXPECT_NEAR((totalForce(load) - Vec3(0, 120, 0)).norm(), 0, 1e-12);
  for (std::size_t n = 0; n < level.nodeCount(); ++n) {
    const Vec3 p = test::nodePosition(level, n);
    const bool loaded = load.nodal_force_n[n].squaredNorm() > 0, held = load.fixed_mask[n] != 0;
    if (loaded) {
      EXPECT_LT(p.y(), 0) << "load on the -y side";
    }
    if (held) {
      EXPECT_GT(p.y(), 0) << "supports on the +y side";
    }
    if (loaded || held) {
      EXPECT_GE(std::hypot(p.y(), p.z()), 15 + 1.0) << "outer surface only";
    }
  }
  EXPECT_TRUE(findUnsupportedComponents(level, load).ok());
  // A side along the limb axis cannot bend it.
  spec.three_point->side = "+x";
  EXPECT_NE(messageOf([&] {
              buildLoadCase(level, spec);
            }).find("three_point_bending.side = +x: the load must act across the limb axis"),
            std::string::npos);
}

TEST(SupportCheck, finds_a_separate_block_without_support) {
  VoxelGrid grid;
  grid.voxel_size_mm = 1;
  for (int k = 0; k < 4; ++k)
    for (int j = 0; j < 4; ++j)
      for (int i = 0; i < 4; ++i) grid.voxels.push_back({i, j, k});
  for (int k = 0; k < 2; ++k)
    for (int j = 0; j < 3; ++j)
      for (int i = 10; i < 15; ++i) grid.voxels.push_back({i, j, k});
  std::sort(grid.voxels.begin(), grid.voxels.end(), [](const IntCoord& a, const IntCoord& b) {
    return std::tie(a[2], a[1], a[0]) < std::tie(b[2], b[1], b[0]);
  });
  const HexLevel level = buildHexLevel(grid);
  LoadCase load = test::emptyLoad(level);
  // Nothing held: both blocks are free in all six modes.
  SupportCheck none = findUnsupportedComponents(level, load);
  EXPECT_EQ(none.components, 2u);
  ASSERT_EQ(none.unsupported.size(), 2u);
  EXPECT_EQ(none.unsupported[0].voxels, 64u);  // largest first
  EXPECT_EQ(none.unsupported[1].voxels, 30u);
  EXPECT_EQ(none.unsupported[1].held_dofs, 0u);
  EXPECT_EQ(none.unsupported[1].free_modes, 6);
  // Fix the bottom of the first block: only the second one is reported, with its size and place.
  for (uint32_t n : test::nodesWhere(level, [](const Vec3& p) { return p.z() == 0 && p.x() <= 4; }))
    load.fixed_mask[n] = kHoldAll;
  const SupportCheck one = findUnsupportedComponents(level, load);
  ASSERT_EQ(one.unsupported.size(), 1u);
  const UnsupportedComponent& c = one.unsupported[0];
  EXPECT_EQ(c.voxels, 30u);
  EXPECT_DOUBLE_EQ(c.volume_mm3, 30);
  EXPECT_EQ(c.bbox_min_mm, Vec3(10, 0, 0));
  EXPECT_EQ(c.bbox_max_mm, Vec3(15, 3, 2));
  EXPECT_EQ(c.free_description, "translation x, translation y, translation z, 3 rotations");
  EXPECT_EQ(
      one.message(),
      "1 of 2 connected parts of the solid is not held by the supports (the stiffness matrix is singular): 30 voxels "
      "(30 mm^3) from (10, 0, 0) to (15, 3, 2) mm, no support, free: translation x, translation y, translation z, 3 "
      "rotations");
  // Fixing the second block's end too: all held.
  for (uint32_t n : test::nodesWhere(level, [](const Vec3& p) { return p.x() == 10; })) load.fixed_mask[n] = kHoldAll;
  EXPECT_TRUE(findUnsupportedComponents(level, load).ok());
}

TEST(SupportCheck, rollers_in_one_direction_leave_rigid_modes_free) {
  const HexLevel level = buildHexLevel(test::boxGrid(40, 4, 4, 1.0));  // beam along x
  LoadCase load = test::emptyLoad(level);
  for (uint32_t n : test::nodesWhere(level, [](const Vec3& p) { return p.z() == 0 && (p.x() <= 2 || p.x() >= 38); }))
    load.fixed_mask[n] = kHoldZ;
  const SupportCheck rollers = findUnsupportedComponents(level, load);
  ASSERT_EQ(rollers.unsupported.size(), 1u);
  EXPECT_EQ(rollers.unsupported[0].free_modes, 3);
  EXPECT_EQ(rollers.unsupported[0].free_description,
            "translation x, translation y, rotation about (0, 0, 1) through (20, 2, 2) mm");
  // Holding x and y on one support patch too removes them all.
  for (uint32_t n : test::nodesWhere(level, [](const Vec3& p) { return p.z() == 0 && p.x() <= 2; }))
    load.fixed_mask[n] = kHoldAll;
  EXPECT_TRUE(findUnsupportedComponents(level, load).ok());
  // A single line of fixed nodes (the edge x = 0, z = 0 along y) leaves the rotation about it.
  LoadCase line = test::emptyLoad(level);
  for (uint32_t n : test::nodesWhere(level, [](const Vec3& p) { return p.x() == 0 && p.z() == 0; }))
    line.fixed_mask[n] = kHoldAll;
  const SupportCheck hinge = findUnsupportedComponents(level, line);
  ASSERT_EQ(hinge.unsupported.size(), 1u);
  EXPECT_EQ(hinge.unsupported[0].free_modes, 1);
  EXPECT_EQ(hinge.unsupported[0].free_description, "rotation about (0, 1, 0) through (0, 2, 0) mm");
}

TEST(SupportCheck, reports_the_load_on_a_free_part_and_its_elements) {
  VoxelGrid grid = test::boxGrid(3, 3, 3, 1.0);
  grid.voxels.push_back(
      {6, 0, 0});  // a lone voxel beside the block (sorted: same k and j, larger i... after (2, 0, 0))
  std::sort(grid.voxels.begin(), grid.voxels.end(), [](const IntCoord& a, const IntCoord& b) {
    return std::tie(a[2], a[1], a[0]) < std::tie(b[2], b[1], b[0]);
  });
  const HexLevel level = buildHexLevel(grid);
  LoadCase load = test::emptyLoad(level);
  for (uint32_t n : test::nodesWhere(level, [](const Vec3& p) { return p.z() == 0 && p.x() <= 3; }))
    load.fixed_mask[n] = kHoldAll;
  for (uint32_t n : test::nodesWhere(level, [](const Vec3& p) { return p.x() >= 6 && p.z() == 1; }))
    load.nodal_force_n[n] = Vec3(0, 0, -1.25);
  const SupportCheck check = findUnsupportedComponents(level, load);
  ASSERT_EQ(check.unsupported.size(), 1u);
  EXPECT_EQ(check.unsupported[0].force_n, Vec3(0, 0, -5));
  ASSERT_EQ(check.unsupported[0].elements.size(), 1u);
  EXPECT_EQ(level.element_coords[check.unsupported[0].elements[0]], (IntCoord{6, 0, 0}));
  EXPECT_NE(check.message().find(
                "no support, free: translation x, translation y, translation z, 3 rotations, loaded with 5 N"),
            std::string::npos)
      << check.message();
}

TEST(PatchNeighbourhood, marks_the_voxel_layers_around_held_and_loaded_nodes) {
  const HexLevel level = buildHexLevel(test::boxGrid(10, 1, 1, 1.0));
  LoadCase load = test::emptyLoad(level);
  for (uint32_t n : test::nodesWhere(level, [](const Vec3& p) { return p.x() == 0; })) load.fixed_mask[n] = kHoldAll;
  for (uint32_t n : test::nodesWhere(level, [](const Vec3& p) { return p.x() == 10; }))
    load.nodal_force_n[n] = Vec3(0, 1, 0);
  auto marked = [&](double d) {
    std::string s;
    const auto near = patchNeighbourhood(level, load, d);
    for (std::size_t e = 0; e < level.elementCount(); ++e) s += near[e] ? '#' : '.';
    return s;
  };
  EXPECT_EQ(marked(0), "#........#");
  EXPECT_EQ(marked(0.5), "#........#");
  EXPECT_EQ(marked(2), "###....###");
  EXPECT_EQ(marked(10), "##########");
}
