#include "support/hand_scan.h"

#include <Eigen/Geometry>
#include <openvdb/openvdb.h>
#include <openvdb/tools/SignedFloodFill.h>
#include <openvdb/tools/VolumeToMesh.h>

#include <algorithm>
#include <cmath>

namespace castforge::test {
namespace {

using Vec3 = Eigen::Vector3d;

// Signed distance to a round cone (a capsule whose radius goes linearly from ra at a to rb at b);
// exact enough for a level set's zero crossing (only the sign and a smooth gradient matter here).
double roundCone(const Vec3& p, const Vec3& a, const Vec3& b, double ra, double rb) {
  const Vec3 ab = b - a;
  const double t = std::clamp((p - a).dot(ab) / ab.squaredNorm(), 0.0, 1.0);
  return (p - (a + t * ab)).norm() - (ra + t * (rb - ra));
}

double roundedBox(const Vec3& p, const Vec3& centre, const Vec3& half, double rounding) {
  const Vec3 q = (p - centre).cwiseAbs() - half;
  return q.cwiseMax(0.0).norm() + std::min(q.maxCoeff(), 0.0) - rounding;
}

// Polynomial smooth minimum (blend width k, mm): the wrist into the palm, the thumb's base.
double smoothMin(double a, double b, double k) {
  const double h = std::clamp(0.5 + 0.5 * (b - a) / k, 0.0, 1.0);
  return b + h * (a - b) - k * h * (1 - h);
}

double handDistance(const Vec3& p) {
  const Vec3 elliptic(p.x() / 1.15, p.y() / 0.85, p.z());
  double d = roundCone(elliptic, {0, 0, 0}, {0, 0, 190}, 36, 26);
  d = smoothMin(d, roundedBox(p, {0, 0, 240}, {36, 11, 40}, 6), 14);
  double fingers = 1e9;
  for (double x : {-27.0, -9.0, 9.0, 27.0}) fingers = std::min(fingers, roundCone(p, {x, 0, 278}, {x, 0, 350}, 7.5, 7.5));
  d = smoothMin(d, fingers, 3);
  return smoothMin(d, roundCone(p, {30, -6, 205}, {72, -16, 290}, 11, 9), 6);
}

}  // namespace

mesh::TriangleMesh closedHandScan(double voxel_mm) {
  openvdb::initialize();
  const double band = 3 * voxel_mm;
  auto grid = openvdb::FloatGrid::create(float(band));
  grid->setTransform(openvdb::math::Transform::createLinearTransform(voxel_mm));
  grid->setGridClass(openvdb::GRID_LEVEL_SET);
  auto access = grid->getAccessor();
  const Vec3 lo(-60, -40, -50), hi(100, 40, 370);
  const openvdb::Coord first(int(std::floor(lo.x() / voxel_mm)), int(std::floor(lo.y() / voxel_mm)), int(std::floor(lo.z() / voxel_mm)));
  const openvdb::Coord last(int(std::ceil(hi.x() / voxel_mm)), int(std::ceil(hi.y() / voxel_mm)), int(std::ceil(hi.z() / voxel_mm)));
  for (int i = first.x(); i <= last.x(); ++i)
    for (int j = first.y(); j <= last.y(); ++j)
      for (int k = first.z(); k <= last.z(); ++k) {
        const double d = handDistance(voxel_mm * Vec3(i, j, k));
        if (std::abs(d) < band) access.setValue({i, j, k}, float(d));
      }
  openvdb::tools::signedFloodFill(grid->tree());

  std::vector<openvdb::Vec3s> points;
  std::vector<openvdb::Vec3I> triangles;
  std::vector<openvdb::Vec4I> quads;
  openvdb::tools::volumeToMesh(*grid, points, triangles, quads, 0.0, 0.0, true);
  mesh::TriangleMesh m;
  for (const auto& p : points) m.positions.emplace_back(p.x(), p.y(), p.z());
  for (const auto& t : triangles) m.triangles.push_back({t[0], t[1], t[2]});
  for (const auto& q : quads) {
    m.triangles.push_back({q[0], q[1], q[2]});
    m.triangles.push_back({q[0], q[2], q[3]});
  }
  double volume = 0;
  for (const auto& t : m.triangles) volume += m.positions[t[0]].dot(m.positions[t[1]].cross(m.positions[t[2]])) / 6;
  if (volume < 0)
    for (auto& t : m.triangles) std::swap(t[1], t[2]);
  return m;
}

}  // namespace castforge::test
