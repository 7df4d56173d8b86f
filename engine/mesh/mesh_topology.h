#pragma once
// @brief Flat, GPU-friendly adjacency of a triangle mesh (CSR arrays of uint32_t) and the small
// double-precision geometry helpers the other stages share.
//
//   castforge::mesh::MeshTopology topo = castforge::mesh::buildTopology(mesh);
//   for (uint32_t k = topo.vertex_face_offsets[v]; k < topo.vertex_face_offsets[v + 1]; ++k)
//     visit(topo.vertex_faces[k]);                    // faces around vertex v, ascending
//   uint32_t g = topo.face_neighbors[3 * f + 1];      // across edge (v1, v2) of face f, or kInvalid
//
// Every array is built deterministically (same mesh -> bit-identical arrays, whatever the thread
// count), so GPU kernels fed from them give reproducible results.

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "mesh/triangle_mesh.h"

namespace castforge::mesh {

/// Marks a missing neighbor / edge in the uint32_t arrays below.
inline constexpr uint32_t kInvalid = 0xFFFFFFFFu;

struct MeshTopology {
  /// #F*3: the face across edge (v_i, v_{i+1 mod 3}) of each face; kInvalid where that edge is a
  /// boundary edge (one face) or non-manifold (three or more faces).
  std::vector<uint32_t> face_neighbors;
  /// #F*3: index into `edges` of edge (v_i, v_{i+1 mod 3}). A face that repeats a vertex index has
  /// no surface and takes part in no edge: its entries here and in face_neighbors are kInvalid.
  std::vector<uint32_t> face_edges;

  /// #E*2: every undirected edge once as (a, b) with a < b, sorted lexicographically.
  std::vector<uint32_t> edges;
  /// CSR, #E+1 offsets: the faces using each edge, ascending. 1 face = boundary, >2 = non-manifold.
  std::vector<uint32_t> edge_face_offsets, edge_faces;

  /// CSR, #V+1 offsets: the faces around each vertex, ascending, each face once.
  std::vector<uint32_t> vertex_face_offsets, vertex_faces;
  /// CSR, #V+1 offsets: the vertices sharing an edge with each vertex, ascending.
  std::vector<uint32_t> vertex_vertex_offsets, vertex_neighbors;

  /// #B*2: boundary edges (exactly one face) as (a, b) in the direction their face traverses them,
  /// ordered by edge index.
  std::vector<uint32_t> boundary_edges;
  /// #N*2: non-manifold edges (three or more faces) as (a, b) with a < b, ordered by edge index.
  std::vector<uint32_t> non_manifold_edges;

  std::vector<float> face_areas;      ///< #F, mm^2
  std::vector<float> face_normals;    ///< #F*3, unit normals (right-hand rule); zero for a degenerate face
  std::vector<float> face_centroids;  ///< #F*3, mm
  std::vector<float> vertex_normals;  ///< #V*3, area-weighted unit normals; zero for an isolated vertex

  std::size_t faceCount() const { return face_areas.size(); }
  std::size_t vertexCount() const { return vertex_face_offsets.empty() ? 0 : vertex_face_offsets.size() - 1; }
  std::size_t edgeCount() const { return edges.size() / 2; }
};

/// Builds all arrays of MeshTopology (parallel with TBB). The mesh's indices must be in range
/// (castforge::mesh::requireValidMesh checks that); a violation throws castforge::Error.
MeshTopology buildTopology(const TriangleMesh& mesh);

/// Axis-aligned bounding box of all vertices, mm. An empty mesh gives min = max = 0.
struct BoundingBox {
  Eigen::Vector3d min = Eigen::Vector3d::Zero();
  Eigen::Vector3d max = Eigen::Vector3d::Zero();
  Eigen::Vector3d size() const { return max - min; }
  double diagonal() const { return (max - min).norm(); }
};
BoundingBox boundingBox(const TriangleMesh& mesh);

/// Area of face f, mm^2.
double faceArea(const TriangleMesh& mesh, std::size_t f);
/// Unit normal of face f by the right-hand rule over (v0, v1, v2); zero for a degenerate face.
Eigen::Vector3d faceNormal(const TriangleMesh& mesh, std::size_t f);
/// Sum of all face areas, mm^2 (compensated summation, so large meshes keep full precision).
double totalArea(const TriangleMesh& mesh);
/// True when face f repeats a vertex index or has (numerically) zero area: twice its area is at most
/// 1e-12 times its longest edge squared, i.e. its corners are collinear to rounding.
bool isDegenerateFace(const TriangleMesh& mesh, std::size_t f);

/// Closest point to p on the triangle (a, b, c) (Ericson, Real-Time Collision Detection 5.1.5), as
/// barycentric weights of a, b, c. Weights of features the point does not lie on are exactly 0 and a
/// vertex's weight is exactly 1 (callers tell vertex, edge and face regions apart by that).
Eigen::Vector3d closestBarycentric(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                                   const Eigen::Vector3d& c);

/// Vertex-connected components (faces sharing a vertex are connected).
struct Components {
  std::vector<uint32_t> face_component;  ///< #F, component id; ids numbered by their lowest face index
  std::vector<std::size_t> face_counts;  ///< #C, faces per component
  std::vector<double> areas;             ///< #C, mm^2
  std::size_t count() const { return face_counts.size(); }
  /// The component with the largest area; ties go to the lower id. Requires count() > 0.
  uint32_t largest() const;
};
Components connectedComponents(const TriangleMesh& mesh);

}  // namespace castforge::mesh
