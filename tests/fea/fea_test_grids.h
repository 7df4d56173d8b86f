#pragma once
// Analytic voxel grids and load helpers shared by the FEA tests and the FEA benchmark: boxes (beams,
// blocks), cylindrical and forearm-like tapered shells, node selections and consistent face loads.

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <functional>
#include <vector>

#include "fea/voxel_grid.h"

namespace castforge::fea::test {

// Plain-loop reductions: Eigen's vectorized ones (maxCoeff, norm, dot on long vectors) trip GCC 12's
// -Wmaybe-uninitialized inside its AVX-512 intrinsics headers.
template <typename Derived>
double maxAbs(const Eigen::MatrixBase<Derived>& m) {
  double s = 0;
  for (Eigen::Index j = 0; j < m.cols(); ++j)
    for (Eigen::Index i = 0; i < m.rows(); ++i) s = std::max(s, std::abs(double(m(i, j))));
  return s;
}
template <typename Derived>
double norm(const Eigen::MatrixBase<Derived>& m) {
  double s = 0;
  for (Eigen::Index j = 0; j < m.cols(); ++j)
    for (Eigen::Index i = 0; i < m.rows(); ++i) s += double(m(i, j)) * double(m(i, j));
  return std::sqrt(s);
}
template <typename A, typename B>
double dot(const Eigen::MatrixBase<A>& a, const Eigen::MatrixBase<B>& b) {
  double s = 0;
  for (Eigen::Index i = 0; i < a.size(); ++i) s += double(a(i)) * double(b(i));
  return s;
}

/// nx x ny x nz voxels of edge h from the origin, sorted by (k, j, i).
inline VoxelGrid boxGrid(int nx, int ny, int nz, double h) {
  VoxelGrid g;
  g.voxel_size_mm = h;
  for (int k = 0; k < nz; ++k)
    for (int j = 0; j < ny; ++j)
      for (int i = 0; i < nx; ++i) g.voxels.push_back({i, j, k});
  return g;
}

/// The voxels of edge h whose centre c satisfies inside(c) (mm), in the box [lo, hi], sorted.
inline VoxelGrid gridWhere(const Eigen::Vector3d& lo, const Eigen::Vector3d& hi, double h,
                           const std::function<bool(const Eigen::Vector3d&)>& inside) {
  VoxelGrid g;
  g.voxel_size_mm = h;
  g.origin_mm = lo;
  const Eigen::Vector3d span = (hi - lo) / h;
  const int nx = int(std::ceil(span.x() - 1e-9)), ny = int(std::ceil(span.y() - 1e-9)), nz = int(std::ceil(span.z() - 1e-9));
  for (int k = 0; k < nz; ++k)
    for (int j = 0; j < ny; ++j)
      for (int i = 0; i < nx; ++i)
        if (inside(lo + h * Eigen::Vector3d(i + 0.5, j + 0.5, k + 0.5))) g.voxels.push_back({i, j, k});
  return g;
}

/// A cylindrical tube along x: voxel centres with R <= sqrt(y^2 + z^2) <= R + wall and 0 <= x <= length.
inline VoxelGrid cylinderShell(double inner_radius, double wall, double length, double h) {
  const double ro = inner_radius + wall;
  return gridWhere(Eigen::Vector3d(0, -ro, -ro), Eigen::Vector3d(length, ro, ro), h, [&](const Eigen::Vector3d& c) {
    const double r = std::hypot(c.y(), c.z());
    return r >= inner_radius && r <= ro && c.x() >= 0 && c.x() <= length;
  });
}

/// A forearm-like tube along x: elliptic cross-section with semi-axes (a(x), 0.8 a(x)), a growing
/// linearly from a0 at x = 0 (wrist) to a1 at x = length (elbow); wall of `wall` mm measured outward
/// (approximately: the ellipse of semi-axes + wall).
inline VoxelGrid forearmShell(double a0, double a1, double wall, double length, double h) {
  const double ro = a1 + wall;
  return gridWhere(Eigen::Vector3d(0, -ro, -ro), Eigen::Vector3d(length, ro, ro), h, [&](const Eigen::Vector3d& c) {
    if (c.x() < 0 || c.x() > length) return false;
    const double a = a0 + (a1 - a0) * c.x() / length, b = 0.8 * a;
    const double in = std::pow(c.y() / a, 2) + std::pow(c.z() / b, 2);
    const double out = std::pow(c.y() / (a + wall), 2) + std::pow(c.z() / (b + wall), 2);
    return in >= 1 && out <= 1;
  });
}

/// Position (mm) of node n.
/// Two plates 48 x 8 x 4 voxels (h = 1) stacked in z with a one-voxel gap, joined only by two 2 x 2
/// columns of voxels across the gap (at x = 8 and x = 38): the lower plate (body 0, z < 4) and the
/// upper plate with the columns (body 1). `body` gets each voxel's body.
inline VoxelGrid jointedPlates(std::vector<uint32_t>& body) {
  VoxelGrid g;
  g.voxel_size_mm = 1;
  body.clear();
  for (int k = 0; k < 9; ++k)
    for (int j = 0; j < 8; ++j)
      for (int i = 0; i < 48; ++i) {
        const bool joint = k == 4 && j >= 3 && j < 5 && ((i >= 8 && i < 10) || (i >= 38 && i < 40));
        if (k == 4 && !joint) continue;
        g.voxels.push_back({i, j, k});
        body.push_back(k < 4 ? 0 : 1);
      }
  return g;
}

inline Eigen::Vector3d nodePosition(const HexLevel& level, std::size_t n) {
  const IntCoord& c = level.node_coords[n];
  return level.origin_mm + level.element_size_mm * Eigen::Vector3d(c[0], c[1], c[2]);
}

/// The nodes whose position satisfies pred.
inline std::vector<uint32_t> nodesWhere(const HexLevel& level, const std::function<bool(const Eigen::Vector3d&)>& pred) {
  std::vector<uint32_t> out;
  for (std::size_t n = 0; n < level.nodeCount(); ++n)
    if (pred(nodePosition(level, n))) out.push_back(uint32_t(n));
  return out;
}

/// An empty load case (nothing fixed, no force) for `level`.
inline LoadCase emptyLoad(const HexLevel& level) {
  LoadCase load;
  load.fixed_mask.assign(level.nodeCount(), 0);
  load.nodal_force_n.assign(level.nodeCount(), Eigen::Vector3d::Zero());
  return load;
}

/// Adds the consistent nodal forces of a uniform traction t (N/mm^2) on the boundary faces of the
/// voxels that face `axis` in direction `side` (+1 / -1) and whose face centre satisfies pred: each
/// face of area h^2 gives h^2 / 4 * t to each of its 4 nodes. Returns the loaded area (mm^2).
/// The load of jointedPlates: the upper plate clamped at x = 0, the lower one pulled sideways and
/// down at its far end (x = 48), so everything it carries goes through the columns.
inline LoadCase jointedPlatesLoad(const HexLevel& level) {
  LoadCase load = emptyLoad(level);
  for (const uint32_t n : nodesWhere(level, [](const Eigen::Vector3d& p) { return p.x() < 1e-9 && p.z() > 4.5; })) load.fixed_mask[n] = 7;
  for (const uint32_t n : nodesWhere(level, [](const Eigen::Vector3d& p) { return p.x() > 48 - 1e-9 && p.z() < 4.5; }))
    load.nodal_force_n[n] = Eigen::Vector3d(0, 0.05, -0.1);
  return load;
}

inline double addFaceTraction(const HexLevel& level, int axis, int side, const Eigen::Vector3d& t,
                              const std::function<bool(const Eigen::Vector3d&)>& pred, LoadCase& load) {
  const double h = level.element_size_mm;
  double area = 0;
  for (std::size_t e = 0; e < level.elementCount(); ++e) {
    // The face's local corners have offset (side > 0 ? 1 : 0) along axis. It is a boundary face when
    // the neighbour voxel across it, which has the face's first node at the corner mirrored along
    // axis, is inactive.
    const int want = side > 0 ? 1 : 0;
    int corners[4], k = 0;
    for (int c = 0; c < 8; ++c)
      if (((c >> axis) & 1) == want) corners[k++] = c;
    const uint32_t n0 = level.element_nodes[8 * e + corners[0]];
    const int mirrored = corners[0] ^ (1 << axis);  // the neighbour has node n0 at this local corner
    if (level.node_elements[8 * std::size_t(n0) + mirrored] != kNone) continue;
    Eigen::Vector3d centre = Eigen::Vector3d::Zero();
    for (int c : corners) centre += nodePosition(level, level.element_nodes[8 * e + c]) / 4;
    if (!pred(centre)) continue;
    for (int c : corners) load.nodal_force_n[level.element_nodes[8 * e + c]] += h * h / 4 * t;
    area += h * h;
  }
  return area;
}

}  // namespace castforge::fea::test
