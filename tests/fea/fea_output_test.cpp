// FEA outputs: stress percentiles, stress and displacement sampled onto surface vertices, and the .vdb
// file read back with OpenVDB's own reader.
#include "fea/fea_output.h"

#include <gtest/gtest.h>
#include <openvdb/openvdb.h>

#include <cmath>
#include <filesystem>

#include "core/error.h"
#include "fea/fea_test_grids.h"
#include "support/test_support.h"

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

/// 10 x 4 x 4 voxels of 1 mm from (5, -2, 1): von Mises = the voxel's i, displacement u(x) = (0.01 x, 0, -0.02 y).
struct Fields {
  HexLevel level;
  std::vector<double> von_mises;
  std::vector<Vec3> displacement;
};
Fields fields() {
  VoxelGrid grid = fea::test::boxGrid(10, 4, 4, 1.0);
  grid.origin_mm = Vec3(5, -2, 1);
  Fields f{buildHexLevel(grid), {}, {}};
  for (const IntCoord& c : f.level.element_coords) f.von_mises.push_back(double(c[0]));
  for (std::size_t n = 0; n < f.level.nodeCount(); ++n) {
    const Vec3 p = fea::test::nodePosition(f.level, n);
    f.displacement.emplace_back(0.01 * p.x(), 0, -0.02 * p.y());
  }
  return f;
}

}  // namespace

TEST(StressPercentiles, interpolate_between_order_statistics) {
  std::vector<double> v;
  for (int i = 1000; i >= 1; --i) v.push_back(i);  // any order
  const StressPercentiles p = stressPercentiles(v);
  EXPECT_DOUBLE_EQ(p.p50, 500.5);
  EXPECT_NEAR(p.p99, 1 + 0.99 * 999, 1e-9);
  EXPECT_NEAR(p.p999, 1 + 0.999 * 999, 1e-9);
  EXPECT_DOUBLE_EQ(p.max, 1000);
  EXPECT_EQ(p.count, 1000u);
  EXPECT_NEAR(quantile(v, 0.25), 250.75, 1e-12);
  EXPECT_DOUBLE_EQ(stressPercentiles({7}).p999, 7);
  EXPECT_NE(messageOf([] { stressPercentiles({}); }).find("no voxels"), std::string::npos);
  EXPECT_EQ(messageOf([] { stressPercentiles({1, NAN}); }), "von Mises stress of element 1 is nan");
}

TEST(SurfaceSample, takes_the_max_stress_and_mean_displacement_of_the_voxels_around_a_vertex) {
  const Fields f = fields();
  mesh::TriangleMesh surface;
  surface.positions = {
      {8.2, 0, 3},    // voxel centres x = 5.5 + i within 1 mm: i = 2, 3 -> max 3
      {5.0, -2, 1},   // the corner: only voxel (0, 0, 0) is within 1 mm
      {8.2, 3.5, 3},  // 1.5 mm outside +y: none within 1 mm, voxels i = 1..4 within 2 mm -> max 4
      {100, 0, 0},    // far away: unsampled
  };
  const SurfaceSample s = sampleToSurface(f.level, f.von_mises, f.displacement, surface);
  ASSERT_EQ(s.von_mises_mpa.size(), 4u);
  EXPECT_DOUBLE_EQ(s.von_mises_mpa[0], 3);
  EXPECT_DOUBLE_EQ(s.von_mises_mpa[1], 0);
  EXPECT_DOUBLE_EQ(s.von_mises_mpa[2], 4);
  EXPECT_DOUBLE_EQ(s.von_mises_mpa[3], 0);
  EXPECT_EQ(s.unsampled, 1u);
  // u is linear, so each voxel's mean of its 8 nodes is u at its centre; the vertex gets the mean over
  // the 2 x 2 x 2 voxels around it: centres x 7.5, 8.5 (mean 8), y -0.5, 0.5 (mean 0).
  EXPECT_NEAR((s.displacement_mm[0] - Vec3(0.08, 0, 0)).norm(), 0, 1e-12);
  EXPECT_NEAR((s.displacement_mm[1] - Vec3(0.055, 0, 0.03)).norm(), 0,
              1e-12);  // voxel (0, 0, 0) centred at (5.5, -1.5, 1.5)
  const std::vector<Vec3> u = elementDisplacement(f.level, f.displacement);
  for (std::size_t e = 0; e < f.level.elementCount(); ++e) {
    const IntCoord& c = f.level.element_coords[e];
    const Vec3 centre = f.level.origin_mm + Vec3(c[0] + 0.5, c[1] + 0.5, c[2] + 0.5);
    ASSERT_NEAR((u[e] - Vec3(0.01 * centre.x(), 0, -0.02 * centre.y())).norm(), 0, 1e-12);
  }
  EXPECT_NE(messageOf([&] {
              sampleToSurface(f.level, {1, 2}, f.displacement, surface);
            }).find("2 values for 160 elements"),
            std::string::npos);
}

TEST(FieldsVdb, reads_back_with_openvdb_with_the_values_and_the_transform_in_mm) {
  const Fields f = fields();
  const auto dir = castforge::test::scratchDir("fea_output_vdb");
  const auto path = dir / "stress.vdb";
  writeFieldsVdb(path, f.level, f.von_mises, f.displacement);
  // Only the file: the temporary name is gone.
  std::size_t entries = 0;
  for ([[maybe_unused]] const auto& entry : std::filesystem::directory_iterator(dir)) ++entries;
  EXPECT_EQ(entries, 1u);

  openvdb::initialize();
  openvdb::io::File file(path.string());
  file.open();
  openvdb::FloatGrid::Ptr stress = openvdb::gridPtrCast<openvdb::FloatGrid>(file.readGrid("von_mises_mpa"));
  openvdb::FloatGrid::Ptr displacement = openvdb::gridPtrCast<openvdb::FloatGrid>(file.readGrid("displacement_mm"));
  file.close();
  ASSERT_TRUE(stress && displacement);
  EXPECT_EQ(stress->activeVoxelCount(), f.level.elementCount());
  EXPECT_EQ(displacement->activeVoxelCount(), f.level.elementCount());
  EXPECT_EQ(stress->metaValue<std::string>("unit"), "MPa");
  EXPECT_EQ(displacement->metaValue<std::string>("unit"), "mm");
  EXPECT_DOUBLE_EQ(stress->voxelSize()[0], 1.0);
  const auto sa = stress->getConstAccessor();
  const auto da = displacement->getConstAccessor();
  const std::vector<Vec3> u = elementDisplacement(f.level, f.displacement);
  for (std::size_t e = 0; e < f.level.elementCount(); ++e) {
    const IntCoord& c = f.level.element_coords[e];
    const openvdb::Coord ijk(c[0], c[1], c[2]);
    ASSERT_TRUE(sa.isValueOn(ijk));
    ASSERT_FLOAT_EQ(sa.getValue(ijk), float(f.von_mises[e]));
    ASSERT_FLOAT_EQ(da.getValue(ijk), float(u[e].norm()));
    // Index (i, j, k) maps to the voxel's centre in mm.
    const openvdb::Vec3d w = stress->indexToWorld(ijk);
    const Vec3 centre = f.level.origin_mm + Vec3(c[0] + 0.5, c[1] + 0.5, c[2] + 0.5);
    ASSERT_NEAR((Vec3(w.x(), w.y(), w.z()) - centre).norm(), 0, 1e-12);
  }
  EXPECT_FALSE(sa.isValueOn(openvdb::Coord(10, 0, 0)));  // outside: background 0, inactive
  EXPECT_EQ(sa.getValue(openvdb::Coord(10, 0, 0)), 0.0f);
  EXPECT_NE(messageOf([&] {
              writeFieldsVdb(dir / "missing" / "stress.vdb", f.level, f.von_mises, f.displacement);
            }).find("does not exist"),
            std::string::npos);
}
