#pragma once
// @brief Validation (inspectMesh) and repair (repairMesh) of triangle meshes, with per-vertex and
// per-face properties following their elements through every step.
//
//   castforge::mesh::MeshReport before = castforge::mesh::inspectMesh(mesh);
//   for (const std::string& line : before.findings()) std::puts(line.c_str());  // "3 non-manifold edges"
//   castforge::mesh::RepairReport fixed = castforge::mesh::repairMesh(mesh, {.keep_largest_component = true});
//   for (const std::string& line : fixed.messages()) std::puts(line.c_str());   // "flipped 1 face ..."

#include <Eigen/Core>
#include <array>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "core/progress.h"
#include "mesh/triangle_mesh.h"

namespace castforge::mesh {

struct RepairOptions {
  /// Merge vertices with exactly equal coordinates (STL stores every corner of every facet apart).
  bool merge_duplicate_vertices = true;
  /// Drop faces that repeat a vertex or have zero area (see isDegenerateFace).
  bool remove_degenerate_faces = true;
  /// Drop faces whose three vertices equal those of an earlier face, in any order.
  bool remove_duplicate_faces = true;
  /// Make neighboring faces agree (CGAL orient_polygon_soup), then turn each closed part outward
  /// (positive volume) and each open part to whichever orientation flips fewer of its faces. A vertex
  /// where the faces cannot agree (non-manifold) is split into copies.
  bool orient = true;
  /// Keep only the vertex-connected component of largest area.
  bool keep_largest_component = false;
  /// Drop vertices no face uses (after the steps above), compacting indices and properties.
  bool remove_unused_vertices = true;
  /// Called as stage "repair" after each step; returning false throws castforge::Cancelled.
  Progress progress = nullptr;
};

/// Counts of what repairMesh changed.
struct RepairReport {
  std::size_t merged_vertices = 0;           ///< vertices merged into an earlier equal one
  std::size_t degenerate_faces_removed = 0;
  std::size_t duplicate_faces_removed = 0;
  std::size_t faces_flipped = 0;             ///< faces whose orientation was reversed
  std::size_t vertices_duplicated = 0;       ///< copies made by orientation at non-manifold vertices
  std::size_t components_removed = 0;        ///< components dropped by keep_largest_component
  std::size_t component_faces_removed = 0;   ///< faces in those components
  std::size_t unused_vertices_removed = 0;

  bool orientationChanged() const { return faces_flipped > 0; }
  bool changedAnything() const;
  /// One human-readable line per non-zero count, e.g. "merged 24 duplicate vertices".
  std::vector<std::string> messages() const;
};

/// Runs the enabled steps in the order of RepairOptions' fields. Merged vertices keep the values of
/// the first (lowest-index) vertex; removed faces and vertices drop theirs; a vertex copy made by
/// orientation copies its original's values. Throws InputError for an invalid mesh (requireValidMesh).
RepairReport repairMesh(TriangleMesh& mesh, const RepairOptions& options = {});

/// A closed chain of boundary edges.
struct BoundaryLoop {
  std::vector<uint32_t> vertices;  ///< in order along the loop (following face orientation where it can)
  double length = 0;               ///< mm
  std::size_t vertexCount() const { return vertices.size(); }
};

struct InspectOptions {
  /// The self-intersection test is the one costly check: about 30 ms of inspectMesh's 35 ms on a
  /// 19k-face leg scan, 1.6 s in all on 300k faces (2 cores).
  bool self_intersections = true;
  /// Called as stage "inspect" between checks; returning false throws castforge::Cancelled.
  Progress progress = nullptr;
};

/// What inspectMesh found. Counts are of elements, lengths mm, areas mm^2.
struct MeshReport {
  std::size_t vertices = 0, faces = 0, edges = 0;
  std::size_t isolated_vertices = 0;  ///< used by no face
  Eigen::Vector3d bbox_min = Eigen::Vector3d::Zero(), bbox_max = Eigen::Vector3d::Zero();
  double diagonal = 0;  ///< bounding-box diagonal, mm
  double area = 0;      ///< mm^2
  std::size_t components = 0;  ///< vertex-connected
  std::size_t boundary_edges = 0;
  std::vector<BoundaryLoop> boundary_loops;
  bool closed = false;    ///< has faces and no boundary edge
  bool manifold = false;  ///< no non-manifold edge and no non-manifold vertex
  std::size_t non_manifold_edges = 0;    ///< edges of three or more faces
  std::size_t non_manifold_vertices = 0; ///< vertices whose faces form more than one edge-connected fan
  std::vector<uint32_t> non_manifold_vertex_ids;  ///< ascending
  std::size_t degenerate_faces = 0;      ///< repeated index or zero area (isDegenerateFace)
  std::size_t duplicate_faces = 0;       ///< faces repeating an earlier face's vertex set
  std::size_t inconsistent_edges = 0;    ///< two-face edges both faces traverse in the same direction
  bool self_intersections_checked = false;
  /// (f, g), f < g, sorted: faces meeting other than in a shared vertex or edge. Degenerate and
  /// duplicate faces are not tested (they are counted above).
  std::vector<std::array<uint32_t, 2>> self_intersecting_pairs;
  long euler_characteristic = 0;  ///< V - E + F over vertices used by faces
  /// From V - E + F = 2c - 2g - b; set only for a manifold mesh (assumed orientable), summed over
  /// components.
  std::optional<long> genus;

  std::size_t boundaryLoopCount() const { return boundary_loops.size(); }
  /// One counted line per problem, e.g. "3 non-manifold edges", "1 self-intersecting face pair".
  /// Openness ("2 boundary loops") and several components are listed too: whether they are a
  /// problem depends on the stage (a cast region must be open at its two ends, mesh::requireCastRegion).
  std::vector<std::string> findings() const;
  /// One line with the main counts, for logs.
  std::string summary() const;
};

MeshReport inspectMesh(const TriangleMesh& mesh, const InspectOptions& options = {});

/// Throws InputError naming `context` unless every index is in range, every position finite and
/// every property has one value per element.
void requireValidMesh(const TriangleMesh& mesh, const std::string& context);

/// Keeps the faces with keep[f] != 0 (keep has #F entries), with their face properties. Vertices
/// stay; call removeUnusedVertices to drop the ones left unused.
void keepFaces(TriangleMesh& mesh, const std::vector<char>& keep);
/// Drops vertices no face uses, compacting indices and vertex properties; returns how many.
std::size_t removeUnusedVertices(TriangleMesh& mesh);
/// Collapses every edge shorter than `min_edge_mm` whose collapse keeps the mesh manifold (the link
/// condition: the two ends share exactly the vertices opposite the edge) and its boundary where it is
/// (a boundary vertex is kept over an interior one; an interior edge between two boundary vertices is
/// left), until none is left; the faces that become degenerate are removed, then unused vertices.
/// The kept vertex keeps its position and properties. Returns the edges collapsed. For the micro-
/// triangles a plane cut leaves where it passes within microns of a vertex, which fold under an offset.
std::size_t collapseShortEdges(TriangleMesh& mesh, double min_edge_mm);
/// Keeps the vertex-connected component of largest area (ties: the one with the lowest face index),
/// then drops unused vertices. Returns the number of components removed.
std::size_t keepLargestComponent(TriangleMesh& mesh);

}  // namespace castforge::mesh
