// buildHexLevel: numbers the elements (= active voxels, in the grid's order) and their corner nodes
// (unique, sorted by (k, j, i)) with sorted 64-bit keys; no dense grid, so memory and time grow with
// the number of active voxels.
#include <tbb/parallel_for.h>
#include <tbb/parallel_sort.h>

#include <algorithm>
#include <cmath>
#include <string>

#include "core/error.h"
#include "core/text.h"
#include "fea/elasticity_operator.h"
#include "fea/hex_element.h"
#include "fea/voxel_grid.h"

namespace castforge::fea {

namespace {

constexpr int kKeyBits = 21;                   // per axis
constexpr int64_t kKeyRange = int64_t(1) << kKeyBits;

std::string coordText(const IntCoord& c) {
  return "(" + std::to_string(c[0]) + ", " + std::to_string(c[1]) + ", " + std::to_string(c[2]) + ")";
}

/// (k, j, i) lexicographic order, z slowest.
bool lessZyx(const IntCoord& a, const IntCoord& b) {
  if (a[2] != b[2]) return a[2] < b[2];
  if (a[1] != b[1]) return a[1] < b[1];
  return a[0] < b[0];
}

}  // namespace

HexLevel buildHexLevel(const VoxelGrid& grid) {
  const std::size_t M = grid.voxels.size();
  if (M == 0) throw InputError("voxel grid: no active voxels");
  if (!(grid.voxel_size_mm > 0) || !std::isfinite(grid.voxel_size_mm))
    throw InputError("voxel grid: voxel_size_mm = " + formatNumber(grid.voxel_size_mm) + " is not a positive number");
  if (!grid.origin_mm.allFinite()) throw InputError("voxel grid: origin_mm is not finite");
  if (!grid.youngs_scale.empty() && grid.youngs_scale.size() != M)
    throw InputError("voxel grid: youngs_scale has " + std::to_string(grid.youngs_scale.size()) + " values for " +
                     std::to_string(M) + " voxels (expected one per voxel or none)");
  for (std::size_t e = 0; e < grid.youngs_scale.size(); ++e)
    if (!(grid.youngs_scale[e] > 0) || !std::isfinite(grid.youngs_scale[e]))
      throw InputError("voxel grid: youngs_scale[" + std::to_string(e) + "] = " + formatNumber(grid.youngs_scale[e]) +
                       " is not a positive number");

  // Keys relative to the lowest coordinate, 21 bits per axis (nodes reach one past the voxels).
  IntCoord lo = grid.voxels[0], hi = grid.voxels[0];
  for (const auto& v : grid.voxels)
    for (int d = 0; d < 3; ++d) lo[d] = std::min(lo[d], v[d]), hi[d] = std::max(hi[d], v[d]);
  for (int d = 0; d < 3; ++d)
    if (int64_t(hi[d]) - int64_t(lo[d]) + 2 > kKeyRange)
      throw InputError("voxel grid: the voxels span " + std::to_string(int64_t(hi[d]) - lo[d] + 1) + " voxels along axis " +
                       std::to_string(d) + " (at most " + std::to_string(kKeyRange - 2) + " supported)");
  auto key = [&](const IntCoord& c) {
    return (uint64_t(int64_t(c[2]) - lo[2]) << (2 * kKeyBits)) | (uint64_t(int64_t(c[1]) - lo[1]) << kKeyBits) |
           uint64_t(int64_t(c[0]) - lo[0]);
  };

  // Duplicates.
  {
    std::vector<uint64_t> keys(M);
    tbb::parallel_for(std::size_t(0), M, [&](std::size_t e) { keys[e] = key(grid.voxels[e]); });
    tbb::parallel_sort(keys.begin(), keys.end());
    const auto dup = std::adjacent_find(keys.begin(), keys.end());
    if (dup != keys.end()) {
      const uint64_t k = *dup;
      std::size_t first = M, second = M;
      for (std::size_t e = 0; e < M && second == M; ++e)
        if (key(grid.voxels[e]) == k) (first == M ? first : second) = e;
      throw InputError("voxel grid: voxel " + std::to_string(second) + " " + coordText(grid.voxels[second]) +
                       " is a duplicate of voxel " + std::to_string(first));
    }
  }

  HexLevel level;
  level.element_size_mm = grid.voxel_size_mm;
  level.origin_mm = grid.origin_mm;
  level.element_coords = grid.voxels;
  level.element_scale = grid.youngs_scale.empty() ? std::vector<float>(M, 1.0f) : grid.youngs_scale;

  std::vector<uint64_t> corner_keys;
  detail::resizeLarge(corner_keys, 8 * M);
  tbb::parallel_for(std::size_t(0), M, [&](std::size_t e) {
    const IntCoord& v = grid.voxels[e];
    for (int c = 0; c < 8; ++c) {
      const IntCoord o = cornerOffset(c);
      corner_keys[8 * e + c] = key({v[0] + o[0], v[1] + o[1], v[2] + o[2]});
    }
  });
  std::vector<uint64_t> node_keys;
  detail::resizeLarge(node_keys, corner_keys.size());
  std::copy(corner_keys.begin(), corner_keys.end(), node_keys.begin());
  tbb::parallel_sort(node_keys.begin(), node_keys.end());
  node_keys.erase(std::unique(node_keys.begin(), node_keys.end()), node_keys.end());
  const std::size_t N = node_keys.size();
  CASTFORGE_ASSERT(N < kNone, "too many nodes for 32-bit indices");

  level.node_coords.resize(N);
  const uint64_t mask = uint64_t(kKeyRange - 1);
  tbb::parallel_for(std::size_t(0), N, [&](std::size_t n) {
    const uint64_t k = node_keys[n];
    level.node_coords[n] = {int32_t(int64_t(k & mask) + lo[0]), int32_t(int64_t((k >> kKeyBits) & mask) + lo[1]),
                            int32_t(int64_t(k >> (2 * kKeyBits)) + lo[2])};
  });
  detail::resizeLarge(level.element_nodes, 8 * M);
  tbb::parallel_for(std::size_t(0), 8 * M, [&](std::size_t i) {
    level.element_nodes[i] =
        uint32_t(std::lower_bound(node_keys.begin(), node_keys.end(), corner_keys[i]) - node_keys.begin());
  });
  detail::resizeLarge(level.node_elements, 8 * N);
  std::fill(level.node_elements.begin(), level.node_elements.end(), kNone);
  tbb::parallel_for(std::size_t(0), M, [&](std::size_t e) {
    for (int c = 0; c < 8; ++c) level.node_elements[8 * std::size_t(level.element_nodes[8 * e + c]) + c] = uint32_t(e);
  });
  return level;
}

uint32_t findNode(const HexLevel& level, const IntCoord& node) {
  const auto it = std::lower_bound(level.node_coords.begin(), level.node_coords.end(), node, lessZyx);
  if (it == level.node_coords.end() || *it != node) return kNone;
  return uint32_t(it - level.node_coords.begin());
}

}  // namespace castforge::fea
