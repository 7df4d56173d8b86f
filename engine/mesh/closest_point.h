#pragma once
// @brief Closest points on a triangle mesh (CGAL's AABB tree, built once): the projection onto a
// surface that the CVT's Lloyd steps, the offset surface and the holes' curves use.
//
//   castforge::mesh::ClosestPoint onto(surface);
//   auto hit = onto.closest({10, 2, 40});   // hit.point on the surface, hit.face, hit.distance_mm
//
// Queries are const and may run in parallel. Degenerate triangles are left out of the tree.

#include <Eigen/Core>
#include <cstdint>
#include <memory>

#include "mesh/triangle_mesh.h"

namespace castforge::mesh {

class ClosestPoint {
 public:
  /// The mesh must outlive nothing: its triangles are copied into the tree. Throws InputError for a
  /// mesh without a non-degenerate triangle.
  explicit ClosestPoint(const TriangleMesh& mesh);
  ~ClosestPoint();
  ClosestPoint(ClosestPoint&&) noexcept;
  ClosestPoint& operator=(ClosestPoint&&) noexcept;

  struct Hit {
    Eigen::Vector3d point = Eigen::Vector3d::Zero();  ///< on the surface, mm
    uint32_t face = 0;                                ///< the triangle it lies on
    double distance_mm = 0;
  };
  Hit closest(const Eigen::Vector3d& query) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace castforge::mesh
