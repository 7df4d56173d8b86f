#pragma once
// @brief Internal to castforge_mesh (mesh_io.cpp uses it): the PLY reader and writer, and RawMesh, a
// file's content before triangulation and checks.
//
//   detail::RawMesh raw = detail::parsePly(bytes, "scan.ply");  // throws InputError("scan.ply: ...")
//
// castforge reads PLY itself because CGAL's PLY reader hands custom per-vertex properties only to
// Surface_mesh and point sets, while castforge needs every scalar vertex and face property (T, tau,
// mask, cell id, ...) on the raw soup, before repair has made it a mesh.

#include <Eigen/Core>
#include <cstdint>
#include <ostream>
#include <string>
#include <vector>

#include "mesh/triangle_mesh.h"

namespace castforge::mesh::detail {

struct RawMesh {
  std::vector<Eigen::Vector3d> points;        ///< #V, file units
  std::vector<uint32_t> polygon_offsets{0};   ///< #P+1 into polygon_indices
  std::vector<int64_t> polygon_indices;       ///< as stored in the file, 0-based; range checked later
  ScalarProperties vertex_properties;         ///< each #V
  ScalarProperties face_properties;           ///< each #P (one value per polygon)
  std::string format;                         ///< e.g. "PLY (binary_little_endian)"

  std::size_t polygonCount() const { return polygon_offsets.size() - 1; }
};

/// Parses a whole PLY file. `name` starts every InputError message.
RawMesh parsePly(const std::string& content, const std::string& name);

struct PlyWriteSettings {
  bool ascii = false;
  bool double_positions = false;
  bool double_properties = false;
};

/// Writes `mesh` as PLY: x, y, z then every vertex property (std::map order), a face list
/// "vertex_indices" (uchar count, int index) then every face property. Throws InputError naming
/// `name` for a property name PLY cannot hold.
void writePly(std::ostream& os, const TriangleMesh& mesh, const PlyWriteSettings& settings, const std::string& name);

}  // namespace castforge::mesh::detail
