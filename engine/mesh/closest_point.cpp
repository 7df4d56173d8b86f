#include "mesh/closest_point.h"

#include <CGAL/AABB_traits.h>
#include <CGAL/AABB_tree.h>
#include <CGAL/AABB_triangle_primitive.h>
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>

#include <vector>

#include "core/error.h"
#include "mesh/mesh_topology.h"

namespace castforge::mesh {

namespace {
using Kernel = CGAL::Exact_predicates_inexact_constructions_kernel;
using CgalTriangle = Kernel::Triangle_3;
using TriangleIterator = std::vector<CgalTriangle>::const_iterator;
using Primitive = CGAL::AABB_triangle_primitive<Kernel, TriangleIterator>;
using AabbTree = CGAL::AABB_tree<CGAL::AABB_traits<Kernel, Primitive>>;
}  // namespace

struct ClosestPoint::Impl {
  std::vector<CgalTriangle> triangles;
  std::vector<uint32_t> face_of;  // tree triangle -> mesh face
  AabbTree tree;
};

ClosestPoint::ClosestPoint(const TriangleMesh& mesh) : impl_(std::make_unique<Impl>()) {
  auto& m = *impl_;
  m.triangles.reserve(mesh.faceCount());
  for (std::size_t f = 0; f < mesh.faceCount(); ++f) {
    if (isDegenerateFace(mesh, f)) continue;
    const auto& t = mesh.triangles[f];
    auto point = [&](uint32_t v) {
      const auto& p = mesh.positions[v];
      return Kernel::Point_3(p.x(), p.y(), p.z());
    };
    m.triangles.emplace_back(point(t[0]), point(t[1]), point(t[2]));
    m.face_of.push_back(uint32_t(f));
  }
  if (m.triangles.empty()) throw InputError("closest point: the mesh has no non-degenerate triangle");
  m.tree.insert(m.triangles.begin(), m.triangles.end());
  m.tree.build();
  m.tree.accelerate_distance_queries();
}

ClosestPoint::~ClosestPoint() = default;
ClosestPoint::ClosestPoint(ClosestPoint&&) noexcept = default;
ClosestPoint& ClosestPoint::operator=(ClosestPoint&&) noexcept = default;

ClosestPoint::Hit ClosestPoint::closest(const Eigen::Vector3d& query) const {
  const Kernel::Point_3 q(query.x(), query.y(), query.z());
  const auto [point, primitive] = impl_->tree.closest_point_and_primitive(q);
  Hit hit;
  hit.point = {point.x(), point.y(), point.z()};
  hit.face = impl_->face_of[std::size_t(primitive - impl_->triangles.begin())];
  hit.distance_mm = (hit.point - query).norm();
  return hit;
}

}  // namespace castforge::mesh
