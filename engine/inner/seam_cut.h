#pragma once
// @brief The cast region cut open into a topological disk along the stitching seam (the
// consistently-fitting paper's section 5: the inner layer is flattened, cut, printed flat and
// stitched together along this seam).
//
//   SeamCut cut = cutAlongSeam(region, mesh::limbAxis(region), {.seam = 0});
//   cut.disk;            // one boundary loop: end 0, seam side, end 1, the other seam side
//   cut.boundary;        // the disk's boundary vertices in order (faces on the left)
//
// The seam runs from the end loop at low axial position to the one at high position, through every
// opening (a thumb hole) in axial order, as the cheapest path over the region's edges whose cost is
// each edge's length times (1 + its distance, mm, from the seam half-plane / 1 mm). The half-plane
// is the outer layer's split plane on seam 0 or 1 (solid::splitFrame), so the inner layer is stitched
// where the outer layer's pieces meet. Each vertex on the path becomes one vertex per wedge of faces
// between the path's edges (two on the path, three where it meets an opening twice).

#include <cstdint>
#include <string_view>
#include <vector>

#include <Eigen/Core>

#include "mesh/limb_axis.h"
#include "mesh/mesh_repair.h"
#include "mesh/triangle_mesh.h"

namespace castforge::inner {

struct SeamCutOptions {
  int seam = 0;              ///< which of the split plane's two seams (solid::splitFrame): 0 along +e, 1 along -e
  double angle_deg = 0;      ///< the split plane's turn about the axis (solid::SplitOptions::angle_deg)
  /// Cost per mm of distance from the seam half-plane, relative to the edge length: how strongly the
  /// path keeps to the plane rather than taking the shortest way.
  double plane_weight_per_mm = 1.0;
};

/// Throws InputError "<path>.<field> = <value> ..." for a seam other than 0 or 1, a non-finite angle
/// or a weight that is negative or not finite.
void validate(const SeamCutOptions& options, std::string_view path);

/// A cast region's boundary loops told apart as mesh::limbAxis does: of the loops at least half as
/// long as the longest, the two whose centres lie farthest apart are the ends (end 0 at the lower axial
/// position); the others are openings, in axial order. The one rule the seam cut and the swelling
/// profile share.
struct RegionLoops {
  struct Loop {
    std::vector<uint32_t> vertices;
    double length = 0;
    Eigen::Vector3d centre = Eigen::Vector3d::Zero();  ///< length-weighted
  };
  std::vector<Loop> loops;
  std::size_t end0 = 0, end1 = 1;
  std::vector<std::size_t> openings;
};
/// `report`: mesh::inspectMesh(region). Throws InputError for fewer than two loops.
RegionLoops regionLoops(const mesh::TriangleMesh& region, const mesh::MeshReport& report, const mesh::LimbAxis& axis);

/// What each boundary edge of the disk was in the region.
enum class BoundaryKind : uint8_t { End0, End1, Opening, Seam };

struct SeamCut {
  mesh::TriangleMesh disk;                ///< the region's faces, the seam's vertices duplicated; the region's properties
  std::vector<uint32_t> region_vertex;    ///< per disk vertex, the region vertex it copies
  /// The disk's one boundary loop, in order with the faces on the left (counter-clockwise when
  /// flattened); edge i runs from boundary[i] to boundary[(i + 1) % n].
  std::vector<uint32_t> boundary;
  std::vector<BoundaryKind> boundary_kind;  ///< per boundary edge
  /// Boundary edges that are the same region edge seen from the two sides of the seam, (i, j), i < j.
  std::vector<std::array<uint32_t, 2>> seam_pairs;
  std::vector<uint32_t> seam_path;        ///< region vertices along the cut (every path, end 0 first)
  double seam_length_mm = 0;              ///< of the cut, once
  double seam_max_plane_distance_mm = 0;  ///< how far the cut strays from the half-plane
  std::size_t openings = 0;               ///< openings the cut passes through
};

/// Throws InputError for invalid options or a region that is not one manifold surface with two end
/// loops (mesh::requireCastRegion's shape); Error when no path joins the loops.
SeamCut cutAlongSeam(const mesh::TriangleMesh& region, const mesh::LimbAxis& axis, const SeamCutOptions& options = {});

}  // namespace castforge::inner
