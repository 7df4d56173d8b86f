#include "solid/assembly.h"

#include <algorithm>
#include <cmath>
#include <cstdint>

#include "core/error.h"

namespace castforge::solid {

namespace {

using Vec3 = Eigen::Vector3d;

Vec3 voxelCentre(const fea::VoxelGrid& grid, const fea::IntCoord& v) {
  return grid.origin_mm + grid.voxel_size_mm * Vec3(v[0] + 0.5, v[1] + 0.5, v[2] + 0.5);
}

/// A node's grid coordinates in one integer (21 bits per axis around 0: +-10^6 voxels).
uint64_t nodeKey(int32_t x, int32_t y, int32_t z) {
  constexpr int64_t kBias = int64_t(1) << 20;
  return (uint64_t(x + kBias) << 42) | (uint64_t(y + kBias) << 21) | uint64_t(z + kBias);
}

template <typename F>
void forEachCorner(const fea::IntCoord& v, F&& f) {
  for (int c = 0; c < 8; ++c) f(nodeKey(v[0] + (c & 1), v[1] + ((c >> 1) & 1), v[2] + ((c >> 2) & 1)));
}

/// The side of the plane of each voxel: 0 (A, height >= 0) or 1 (B).
std::vector<uint32_t> sideOfPlane(const fea::VoxelGrid& grid, const AssemblySeam& seam) {
  const Vec3 n = seam.plane_normal.normalized();
  std::vector<uint32_t> side(grid.voxels.size());
  for (std::size_t v = 0; v < side.size(); ++v) side[v] = n.dot(voxelCentre(grid, grid.voxels[v]) - seam.plane_point) >= 0 ? 0 : 1;
  return side;
}

}  // namespace

std::vector<uint32_t> halfOfEachVoxel(const fea::VoxelGrid& grid, const AssemblySeam& seam) {
  std::vector<uint32_t> half = sideOfPlane(grid, seam);
  // The pieces of each side: voxels sharing a node (one of the 26 neighbours) on the same side.
  const std::size_t M = grid.voxels.size();
  std::vector<std::pair<uint64_t, uint32_t>> sorted(M);
  for (std::size_t v = 0; v < M; ++v) {
    const auto& c = grid.voxels[v];
    sorted[v] = {nodeKey(c[0], c[1], c[2]), uint32_t(v)};
  }
  std::sort(sorted.begin(), sorted.end());
  auto find = [&](int32_t x, int32_t y, int32_t z) -> int64_t {
    const uint64_t key = nodeKey(x, y, z);
    const auto it = std::lower_bound(sorted.begin(), sorted.end(), std::make_pair(key, uint32_t(0)));
    return it != sorted.end() && it->first == key ? int64_t(it->second) : -1;
  };
  std::vector<uint32_t> parent(M);
  for (std::size_t v = 0; v < M; ++v) parent[v] = uint32_t(v);
  auto root = [&](uint32_t v) {
    while (parent[v] != v) v = parent[v] = parent[parent[v]];
    return v;
  };
  for (std::size_t v = 0; v < M; ++v) {
    const auto& c = grid.voxels[v];
    // Half of the 26 neighbours (the other half finds this voxel).
    for (int dz = 0; dz <= 1; ++dz)
      for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx) {
          if (dz == 0 && (dy < 0 || (dy == 0 && dx <= 0))) continue;
          const int64_t w = find(c[0] + dx, c[1] + dy, c[2] + dz);
          if (w < 0 || half[std::size_t(w)] != half[v]) continue;
          const uint32_t a = root(uint32_t(v)), b = root(uint32_t(w));
          if (a != b) parent[std::max(a, b)] = std::min(a, b);
        }
  }
  // Each side's largest piece stays (ties: the lowest root); the others change sides.
  std::vector<std::size_t> size(M, 0);
  for (std::size_t v = 0; v < M; ++v) ++size[root(uint32_t(v))];
  uint32_t largest[2] = {0, 0};
  std::size_t largest_size[2] = {0, 0};
  for (std::size_t v = 0; v < M; ++v)
    if (parent[v] == v && size[v] > largest_size[half[v]]) largest_size[half[v]] = size[v], largest[half[v]] = uint32_t(v);
  std::vector<uint32_t> side = half;
  for (std::size_t v = 0; v < M; ++v)
    if (root(uint32_t(v)) != largest[side[v]]) half[v] = 1 - side[v];
  return half;
}

AssemblySeam assemblySeam(const mesh::LimbAxis& axis, const SplitOptions& split, const std::vector<FixingSite>& sites) {
  validate(split, "SplitOptions");
  if (!(axis.direction.norm() > 0)) throw InputError("assembly seam: the limb axis has a zero direction");
  const SplitFrame frame = splitFrame(axis, split.angle_deg);
  AssemblySeam seam;
  seam.plane_point = axis.point;
  seam.plane_normal = frame.normal;
  seam.limb_direction = axis.direction.normalized();
  seam.pin_radius_mm = split.pin_diameter_mm / 2;
  for (const auto& s : sites)
    if (s.kind == FixingSite::Kind::Pin) seam.pin_seam_points.push_back(s.centre);
  return seam;
}

SeparatedHalves separateHalves(const fea::VoxelGrid& grid, const AssemblySeam& seam) {
  const double h = grid.voxel_size_mm;
  const Vec3 n = seam.plane_normal.normalized(), d = seam.limb_direction.normalized(), p = seam.plane_point;
  const std::size_t M = grid.voxels.size();
  SeparatedHalves out;
  // Two voxels share a node only when their centres are at most sqrt(3) h apart, so only voxels that
  // close to the plane can touch the other half.
  const double near_plane = std::sqrt(3.0) * h + 1e-9;
  std::vector<double> height(M);
  std::vector<std::size_t> near;  // voxels within one voxel of the plane: where the pins' walls are found
  for (std::size_t v = 0; v < M; ++v) {
    height[v] = n.dot(voxelCentre(grid, grid.voxels[v]) - p);
    if (std::abs(height[v]) <= h) near.push_back(v);
  }
  // The half of each voxel; only the voxels near the plane can touch the other half (a piece that
  // changed sides touches nothing of its new half's other side).
  const std::vector<uint32_t> half = halfOfEachVoxel(grid, seam);

  // Each pin's axis: along n through the middle of the wall at its seam point.
  struct PinAxis {
    Vec3 point;
  };
  std::vector<PinAxis> axes;
  constexpr double kWallSearchMm = 15;
  for (const Vec3& s : seam.pin_seam_points) {
    Vec3 radial = (s - p) - (s - p).dot(d) * d - (s - p).dot(n) * n;
    if (!(radial.norm() > 0)) {
      ++out.pins_missed;
      continue;
    }
    radial.normalize();
    double sum = 0;
    std::size_t count = 0;
    for (const std::size_t v : near) {
      const Vec3 c = voxelCentre(grid, grid.voxels[v]);
      if (std::abs(d.dot(c - s)) > h) continue;
      const double out_of_skin = radial.dot(c - s);
      if (out_of_skin < -h || out_of_skin > kWallSearchMm) continue;
      sum += out_of_skin;
      ++count;
    }
    if (count == 0) {
      ++out.pins_missed;
      continue;
    }
    const Vec3 middle = s + (sum / double(count)) * radial;
    axes.push_back({middle - n.dot(middle - p) * n});
  }
  const double joint_radius = std::max(seam.pin_radius_mm, 0.75 * h);
  std::vector<char> pin_has_joint(axes.size(), 0);
  auto jointPin = [&](const Vec3& c) -> int {
    for (std::size_t a = 0; a < axes.size(); ++a) {
      const Vec3 r = c - axes[a].point;
      if ((r - r.dot(n) * n).norm() <= joint_radius) return int(a);
    }
    return -1;
  };

  // The nodes of half A's voxels near the plane.
  std::vector<uint64_t> a_nodes;
  for (std::size_t v = 0; v < M; ++v)
    if (half[v] == 0 && std::abs(height[v]) <= near_plane) forEachCorner(grid.voxels[v], [&](uint64_t k) { a_nodes.push_back(k); });
  std::sort(a_nodes.begin(), a_nodes.end());
  a_nodes.erase(std::unique(a_nodes.begin(), a_nodes.end()), a_nodes.end());

  std::vector<char> remove(M, 0);
  for (std::size_t v = 0; v < M; ++v) {
    if (half[v] == 0 || std::abs(height[v]) > near_plane) continue;
    bool touches_a = false;
    forEachCorner(grid.voxels[v], [&](uint64_t k) { touches_a = touches_a || std::binary_search(a_nodes.begin(), a_nodes.end(), k); });
    if (!touches_a) continue;
    const int pin = jointPin(voxelCentre(grid, grid.voxels[v]));
    if (pin >= 0) {
      ++out.joint_voxels;
      pin_has_joint[std::size_t(pin)] = 1;
    } else {
      remove[v] = 1;
      ++out.gap_voxels;
    }
  }
  out.pins_joined = std::size_t(std::count(pin_has_joint.begin(), pin_has_joint.end(), 1));
  out.pins_missed += axes.size() - out.pins_joined;

  out.grid.origin_mm = grid.origin_mm;
  out.grid.voxel_size_mm = h;
  const bool scaled = !grid.youngs_scale.empty();
  out.grid.voxels.reserve(M - out.gap_voxels);
  for (std::size_t v = 0; v < M; ++v) {
    if (remove[v]) continue;
    out.grid.voxels.push_back(grid.voxels[v]);
    if (scaled) out.grid.youngs_scale.push_back(grid.youngs_scale[v]);
    out.half.push_back(half[v]);
    ++(half[v] == 0 ? out.voxels_a : out.voxels_b);
  }
  return out;
}

fea::VoxelGrid singleHalf(const fea::VoxelGrid& grid, const AssemblySeam& seam, char half) {
  if (half != 'A' && half != 'B') throw InputError(std::string("single half: half = '") + half + "' must be 'A' or 'B'");
  const std::vector<uint32_t> halves = halfOfEachVoxel(grid, seam);
  fea::VoxelGrid out;
  out.origin_mm = grid.origin_mm;
  out.voxel_size_mm = grid.voxel_size_mm;
  const bool scaled = !grid.youngs_scale.empty();
  for (std::size_t v = 0; v < grid.voxels.size(); ++v) {
    if ((halves[v] == 0) != (half == 'A')) continue;
    out.voxels.push_back(grid.voxels[v]);
    if (scaled) out.youngs_scale.push_back(grid.youngs_scale[v]);
  }
  return out;
}

std::vector<char> jointElements(const fea::HexLevel& level, const std::vector<uint32_t>& element_half) {
  const std::size_t M = level.elementCount(), N = level.nodeCount();
  if (element_half.size() != M)
    throw InputError("joint elements: " + std::to_string(element_half.size()) + " halves for " + std::to_string(M) + " elements");
  std::vector<char> node_on_a(N, 0);
  for (std::size_t e = 0; e < M; ++e)
    if (element_half[e] == 0)
      for (int c = 0; c < 8; ++c) node_on_a[level.element_nodes[8 * e + std::size_t(c)]] = 1;
  std::vector<char> joint(M, 0);
  for (std::size_t e = 0; e < M; ++e)
    if (element_half[e] != 0)
      for (int c = 0; c < 8; ++c) joint[e] = joint[e] || node_on_a[level.element_nodes[8 * e + std::size_t(c)]];
  return joint;
}

}  // namespace castforge::solid
