#pragma once
// Internal: the precomputed band neighbourhoods of a HollowedVoronoi, shared by the Lloyd loop and the
// energy-driven reassignment kernel. Not part of the public API.

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "mesh/mesh_topology.h"
#include "pattern/hollowed_voronoi.h"

namespace castforge::pattern {

struct HollowedVoronoi::Impl {
  const mesh::TriangleMesh* mesh;
  double r;
  mesh::MeshTopology topo;
  std::vector<Eigen::Vector3d> centroid;
  std::vector<double> area;
  // CSR: per face, the edges whose segment passes within r of its centroid; and the inverse.
  std::vector<uint32_t> face_edge_offsets, face_edges_in_range;
  std::vector<uint32_t> edge_face_offsets, edge_faces_in_range;

  bool isCut(uint32_t e, const std::vector<uint32_t>& face_cell) const {
    const uint32_t begin = topo.edge_face_offsets[e], end = topo.edge_face_offsets[e + 1];
    if (end - begin < 2) return true;  // the surface's own boundary is cell boundary (a rim at the cut ends)
    const uint32_t first = face_cell[topo.edge_faces[begin]];
    for (uint32_t k = begin + 1; k < end; ++k)
      if (face_cell[topo.edge_faces[k]] != first) return true;
    return false;
  }
};

}  // namespace castforge::pattern
