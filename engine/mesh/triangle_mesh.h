#pragma once
// @brief The triangle mesh every castforge stage passes around: an indexed face set in millimetres
// with named per-vertex and per-face scalar properties.
//
//   castforge::mesh::TriangleMesh m;
//   m.positions = {{0, 0, 0}, {10, 0, 0}, {0, 10, 0}};
//   m.triangles = {{0, 1, 2}};
//   m.vertex_properties["T"] = {34.1, 34.5, 35.0};  // degC, one value per vertex

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace castforge::mesh {

/// name -> one value per element. std::map keeps the order of properties in files deterministic.
using ScalarProperties = std::map<std::string, std::vector<double>>;

struct TriangleMesh {
  std::vector<Eigen::Vector3d> positions;           ///< #V vertex positions, mm
  std::vector<std::array<uint32_t, 3>> triangles;   ///< #F vertex indices, counter-clockwise seen from outside
  ScalarProperties vertex_properties;               ///< each of size #V
  ScalarProperties face_properties;                 ///< each of size #F

  std::size_t vertexCount() const { return positions.size(); }
  std::size_t faceCount() const { return triangles.size(); }
  bool empty() const { return triangles.empty(); }
};

}  // namespace castforge::mesh
