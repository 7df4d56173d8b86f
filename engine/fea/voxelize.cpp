#include "fea/voxelize.h"

#include <openvdb/openvdb.h>
#include <openvdb/tools/LevelSetUtil.h>
#include <openvdb/tools/MeshToVolume.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <tuple>
#include <unordered_map>
#include <vector>

#include "core/error.h"
#include "core/text.h"
#include "mesh/mesh_repair.h"
#include "mesh/mesh_topology.h"

namespace castforge::fea {

namespace {

using Vec3 = Eigen::Vector3d;
using mesh::closestBarycentric;

void requirePositive(double value, const char* what) {
  if (!(value > 0) || !std::isfinite(value))
    throw InputError(std::string(what) + " = " + formatNumber(value) + " mm: must be a positive number");
}

/// Throws unless `counts` (voxels along x, y, z spanning a box of `size` mm) fit max_dimension.
void requireCounts(const Vec3& counts, const Vec3& size, double h, int max_dimension, const char* what) {
  if (max_dimension < 0) throw InputError("max_dimension = " + std::to_string(max_dimension) + ": must be 0 (no limit) or more");
  if (max_dimension == 0) return;
  static const char* axis[] = {"x", "y", "z"};
  for (int a = 0; a < 3; ++a)
    if (counts[a] > max_dimension) {
      const double smallest = size.maxCoeff() / std::max(1, max_dimension - 1);
      auto mm = [](double v) { return formatNumber(std::round(v * 10) / 10); };
      throw InputError("voxel size = " + formatNumber(h) + " mm: the " + what + "'s bounding box is " + mm(size.x()) +
                       " x " + mm(size.y()) + " x " + mm(size.z()) + " mm, " + formatNumber(counts[a]) +
                       " voxels along " + axis[a] + ", more than the limit of " + std::to_string(max_dimension) +
                       " (use a voxel size of at least " + formatNumber(std::ceil(smallest * 1000) / 1000) + " mm)");
    }
}

/// Throws unless the box [lo, hi] (mm), sampled at voxel centres h * integer, fits max_dimension
/// voxels along each axis.
void requireDimensions(const Vec3& lo, const Vec3& hi, double h, int max_dimension, const char* what) {
  Vec3 counts;
  for (int a = 0; a < 3; ++a) counts[a] = std::floor(hi[a] / h) - std::ceil(lo[a] / h) + 1;
  requireCounts(counts, hi - lo, h, max_dimension, what);
}

/// Mesh vertices in OpenVDB index space (voxel centre (i, j, k) at world h * (i, j, k)).
std::vector<openvdb::Vec3s> indexSpacePoints(const mesh::TriangleMesh& m, double h) {
  std::vector<openvdb::Vec3s> points(m.vertexCount());
  for (std::size_t v = 0; v < m.vertexCount(); ++v) {
    const Vec3 p = m.positions[v] / h;
    points[v] = openvdb::Vec3s(float(p.x()), float(p.y()), float(p.z()));
  }
  return points;
}
std::vector<openvdb::Vec3I> triangleIndices(const mesh::TriangleMesh& m) {
  std::vector<openvdb::Vec3I> triangles(m.faceCount());
  for (std::size_t f = 0; f < m.faceCount(); ++f)
    triangles[f] = openvdb::Vec3I(m.triangles[f][0], m.triangles[f][1], m.triangles[f][2]);
  return triangles;
}

}  // namespace

VoxelGrid voxelGridFromCentres(std::vector<IntCoord> coords, double h, int max_dimension, const char* what) {
  if (coords.empty()) throw InputError(std::string(what) + ": no voxel centre lies inside");
  requirePositive(h, "voxel size");
  IntCoord lo = coords.front(), hi = coords.front();
  for (const auto& c : coords)
    for (int a = 0; a < 3; ++a) {
      lo[a] = std::min(lo[a], c[a]);
      hi[a] = std::max(hi[a], c[a]);
    }
  const Vec3 counts(double(hi[0] - lo[0]) + 1, double(hi[1] - lo[1]) + 1, double(hi[2] - lo[2]) + 1);
  requireCounts(counts, h * counts, h, max_dimension, what);
  for (auto& c : coords)
    for (int a = 0; a < 3; ++a) c[a] -= lo[a];
  std::sort(coords.begin(), coords.end(), [](const IntCoord& a, const IntCoord& b) {
    return std::tie(a[2], a[1], a[0]) < std::tie(b[2], b[1], b[0]);
  });
  coords.erase(std::unique(coords.begin(), coords.end()), coords.end());
  VoxelGrid grid;
  grid.voxel_size_mm = h;
  grid.origin_mm = h * (Vec3(lo[0], lo[1], lo[2]) - Vec3::Constant(0.5));
  grid.voxels = std::move(coords);
  return grid;
}

VoxelGrid voxelizeSolid(const mesh::TriangleMesh& closed_mesh, double voxel_size_mm, int max_dimension) {
  requirePositive(voxel_size_mm, "voxel size");
  mesh::requireValidMesh(closed_mesh, "voxelizeSolid");
  if (closed_mesh.empty()) throw InputError("voxelizeSolid: the solid mesh has no triangles");
  const mesh::MeshTopology topo = mesh::buildTopology(closed_mesh);
  if (!topo.boundary_edges.empty())
    throw InputError("the solid mesh is not closed: it has " + std::to_string(topo.boundary_edges.size() / 2) +
                     " boundary edges (a solid needs a closed surface)");
  const mesh::BoundingBox box = mesh::boundingBox(closed_mesh);
  requireDimensions(box.min, box.max, voxel_size_mm, max_dimension, "solid");

  openvdb::initialize();
  const double h = voxel_size_mm;
  const auto transform = openvdb::math::Transform::createLinearTransform(h);
  const auto points = indexSpacePoints(closed_mesh, h);
  const auto triangles = triangleIndices(closed_mesh);
  openvdb::tools::QuadAndTriangleDataAdapter<openvdb::Vec3s, openvdb::Vec3I> adapter(points, triangles);
  // A narrow band of 2 voxels each side: the interior beyond it is classified by OpenVDB's sign flood
  // fill (inactive values of -background), which sdfInteriorMask includes.
  openvdb::FloatGrid::Ptr sdf = openvdb::tools::meshToVolume<openvdb::FloatGrid>(adapter, *transform, 2.0f, 2.0f);
  openvdb::BoolGrid::Ptr inside = openvdb::tools::sdfInteriorMask(*sdf);
  inside->tree().voxelizeActiveTiles();
  std::vector<IntCoord> coords;
  coords.reserve(inside->activeVoxelCount());
  for (auto it = inside->cbeginValueOn(); it; ++it) {
    if (!it.getValue()) continue;
    const openvdb::Coord c = it.getCoord();
    coords.push_back({c.x(), c.y(), c.z()});
  }
  if (coords.empty())
    throw InputError("voxel size = " + formatNumber(h) +
                     " mm: no voxel centre lies inside the solid (it is thinner than a voxel)");
  return voxelGridFromCentres(std::move(coords), h, max_dimension, "solid");
}

VoxelGrid voxelizeShell(const mesh::TriangleMesh& open_surface, double thickness_mm, double voxel_size_mm,
                        int max_dimension) {
  requirePositive(thickness_mm, "shell thickness");
  requirePositive(voxel_size_mm, "voxel size");
  mesh::requireValidMesh(open_surface, "voxelizeShell");
  if (open_surface.empty()) throw InputError("voxelizeShell: the surface mesh has no triangles");
  const mesh::MeshTopology topo = mesh::buildTopology(open_surface);
  // Before any voxel work: the box of the surface and of each face moved by the thickness along its
  // normal (the shell's extent up to the small excess at convex edges; voxelGridFromCentres checks the result).
  mesh::BoundingBox box = mesh::boundingBox(open_surface);
  for (std::size_t f = 0; f < open_surface.faceCount(); ++f) {
    const Vec3 offset = thickness_mm * mesh::faceNormal(open_surface, f);
    for (uint32_t v : open_surface.triangles[f]) {
      box.min = box.min.cwiseMin(open_surface.positions[v] + offset);
      box.max = box.max.cwiseMax(open_surface.positions[v] + offset);
    }
  }
  requireDimensions(box.min, box.max, voxel_size_mm, max_dimension, "shell");
  // The surface's boundary edges (face, edge index) by vertex: a voxel whose closest surface point lies
  // on one of them must not lie beyond it.
  std::unordered_map<uint32_t, std::vector<std::pair<uint32_t, int>>> boundary_at;
  for (std::size_t f = 0; f < open_surface.faceCount(); ++f)
    for (int e = 0; e < 3; ++e)
      if (topo.face_neighbors[3 * f + std::size_t(e)] == mesh::kInvalid)
        for (int k : {e, (e + 1) % 3})
          boundary_at[open_surface.triangles[f][std::size_t(k)]].push_back({uint32_t(f), e});
  // In-plane outward normal of edge e of face f (away from the face): (b - a) x n for a CCW face.
  auto beyond = [&](uint32_t f, int e, const Vec3& d) {
    const auto& t = open_surface.triangles[f];
    const Vec3 &a = open_surface.positions[t[std::size_t(e)]], &b = open_surface.positions[t[std::size_t((e + 1) % 3)]];
    const Vec3 n = mesh::faceNormal(open_surface, f);
    const Vec3 m = (b - a).cross(n);
    return m.squaredNorm() > 0 && d.dot(m.normalized()) > 1e-9 * voxel_size_mm;
  };

  openvdb::initialize();
  const double h = voxel_size_mm;
  const auto transform = openvdb::math::Transform::createLinearTransform(h);
  const auto points = indexSpacePoints(open_surface, h);
  const auto triangles = triangleIndices(open_surface);
  openvdb::tools::QuadAndTriangleDataAdapter<openvdb::Vec3s, openvdb::Vec3I> adapter(points, triangles);
  // Unsigned distance in a band one voxel wider than the shell, with the closest triangle of each voxel;
  // distance and side are then recomputed exactly (double) from that triangle.
  const float band = float(thickness_mm / h + 1.5);
  openvdb::Int32Grid::Ptr closest = openvdb::Int32Grid::create(int32_t(openvdb::util::INVALID_IDX));
  openvdb::FloatGrid::Ptr udf = openvdb::tools::meshToVolume<openvdb::FloatGrid>(
      adapter, *transform, band, band, openvdb::tools::UNSIGNED_DISTANCE_FIELD, closest.get());

  const double eps = 1e-9;
  std::vector<IntCoord> coords;
  auto accessor = closest->getConstAccessor();
  for (auto it = udf->cbeginValueOn(); it; ++it) {
    if (double(it.getValue()) > thickness_mm + h) continue;  // cheap reject; exact test below
    const openvdb::Coord ijk = it.getCoord();
    const int32_t f = accessor.getValue(ijk);
    if (f < 0 || std::size_t(f) >= open_surface.faceCount()) continue;
    const auto& t = open_surface.triangles[std::size_t(f)];
    const Vec3 p = h * Vec3(ijk.x(), ijk.y(), ijk.z());
    const Vec3 &a = open_surface.positions[t[0]], &b = open_surface.positions[t[1]], &c = open_surface.positions[t[2]];
    const Vec3 w = closestBarycentric(p, a, b, c);
    const Vec3 q = w[0] * a + w[1] * b + w[2] * c;
    const Vec3 d = p - q;
    if (d.norm() > thickness_mm * (1 + eps)) continue;
    const Vec3 n = (b - a).cross(c - a).normalized();
    const double along = d.dot(n);
    if (along < -eps * h) continue;  // inner side
    // Closest point on the surface's boundary (an open end): p must not lie beyond the boundary edges there.
    bool outside = false;
    for (int e = 0; e < 3 && !outside; ++e) {
      if (topo.face_neighbors[3 * std::size_t(f) + std::size_t(e)] == mesh::kInvalid && w[(e + 2) % 3] <= eps)
        outside = beyond(uint32_t(f), e, d);
      if (w[e] >= 1 - eps)
        if (auto it = boundary_at.find(t[std::size_t(e)]); it != boundary_at.end())
          for (const auto& [g, ge] : it->second) outside = outside || beyond(g, ge, d);
    }
    if (outside) continue;
    coords.push_back({ijk.x(), ijk.y(), ijk.z()});
  }
  if (coords.empty())
    throw InputError("shell thickness = " + formatNumber(thickness_mm) + " mm at voxel size = " + formatNumber(h) +
                     " mm: no voxel centre lies in the shell (make the voxels smaller than the shell is thick)");
  return voxelGridFromCentres(std::move(coords), h, max_dimension, "shell");
}

}  // namespace castforge::fea
