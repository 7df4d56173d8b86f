#include <gtest/gtest.h>

#include <algorithm>

#include "core/error.h"
#include "fea/hex_element.h"
#include "fea/voxel_grid.h"

using namespace castforge;
using namespace castforge::fea;

namespace {
bool lessZyx(const IntCoord& a, const IntCoord& b) {
  return std::tie(a[2], a[1], a[0]) < std::tie(b[2], b[1], b[0]);
}
}  // namespace

TEST(HexLevel, numbers_the_corners_of_the_active_voxels) {
  VoxelGrid grid;
  grid.voxel_size_mm = 0.5;
  grid.voxels = {{0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {-1, 0, 3}};  // an L and a lone voxel, negative coordinates
  grid.youngs_scale = {1, 2, 3, 4};
  const HexLevel level = buildHexLevel(grid);
  EXPECT_EQ(level.elementCount(), 4u);
  EXPECT_EQ(level.nodeCount(), 12u + 4u + 8u);  // 2 voxels share 4 nodes, the third shares 4 more
  EXPECT_TRUE(std::is_sorted(level.node_coords.begin(), level.node_coords.end(), lessZyx));
  EXPECT_EQ(level.element_scale, grid.youngs_scale);
  EXPECT_DOUBLE_EQ(level.element_size_mm, 0.5);
  for (std::size_t e = 0; e < level.elementCount(); ++e)
    for (int c = 0; c < 8; ++c) {
      const uint32_t n = level.element_nodes[8 * e + c];
      const IntCoord o = cornerOffset(c), v = grid.voxels[e];
      EXPECT_EQ(level.node_coords[n], (IntCoord{v[0] + o[0], v[1] + o[1], v[2] + o[2]}));
      EXPECT_EQ(level.node_elements[8 * std::size_t(n) + c], e);
      EXPECT_EQ(findNode(level, level.node_coords[n]), n);
    }
  std::size_t filled = 0;
  for (const uint32_t e : level.node_elements) filled += e != kNone;
  EXPECT_EQ(filled, 8 * level.elementCount());
  EXPECT_EQ(findNode(level, {5, 5, 5}), kNone);
}

TEST(HexLevel, rejects_invalid_grids) {
  VoxelGrid grid;
  EXPECT_THROW(buildHexLevel(grid), InputError);  // empty
  grid.voxels = {{0, 0, 0}, {1, 0, 0}, {0, 0, 0}};
  try {
    buildHexLevel(grid);
    FAIL() << "duplicate accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("voxel 2 (0, 0, 0) is a duplicate of voxel 0"), std::string::npos) << e.what();
  }
  grid.voxels = {{0, 0, 0}, {1, 0, 0}};
  grid.voxel_size_mm = 0;
  EXPECT_THROW(buildHexLevel(grid), InputError);
  grid.voxel_size_mm = 1;
  grid.youngs_scale = {1};
  EXPECT_THROW(buildHexLevel(grid), InputError);
  grid.youngs_scale = {1, -2};
  EXPECT_THROW(buildHexLevel(grid), InputError);
}
