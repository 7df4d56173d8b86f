#pragma once
// @brief Multi-source geodesic distances with nearest-source labels on a triangle mesh: a fast
// iterative method (FIM) eikonal solve with triangle-unfolding updates, keeping per vertex the best
// two (distance, label) pairs. Vulkan kernel shaders/geodesic_voronoi.comp and its native twin.
//
//   castforge::pattern::GeodesicVoronoiSolver solver(mesh, {});       // keeps topology (and device buffers)
//   auto field = solver.solvePoints({{.face = 12, .point = p0}, {.face = 900, .point = p1}});
//   uint32_t cell_of_face_7 = field.face_label[7];                     // per-triangle Voronoi assignment
//   float d = field.distance[v];                                       // mm to the nearest generator
//
// Distances are in mm along the surface. Point sources use the unfolded point-source ("virtual
// source") update, which is exact for a flat neighbourhood; general initial values (e.g. distance to
// the cell boundaries) use the plane-wave update. A triangle update is only taken when both of its
// supporting vertices carry the label being propagated (best-two lists), so labels stay right near
// cell boundaries. Both backends run the same float operations in the same order (Jacobi sweeps, no
// FMA contraction): on lavapipe their results are bit-identical. Method, rules and measured accuracy:
// docs/geodesic-voronoi.md.

#include <Eigen/Core>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "gpu/backend.h"
#include "mesh/triangle_mesh.h"

namespace castforge::pattern {

inline constexpr uint32_t kNoLabel = 0xFFFFFFFFu;

struct GeodesicSource {
  uint32_t face = 0;                               ///< the triangle containing the point
  Eigen::Vector3d point = Eigen::Vector3d::Zero(); ///< on that triangle, mm
};

struct GeodesicVoronoiOptions {
  gpu::Backend backend = gpu::Backend::Auto;
  /// A vertex update smaller than this does not re-activate its neighbours, mm.
  double tolerance_mm = 1e-5;
  /// Safety cap on FIM sweeps over the active list (convergence normally takes far fewer).
  int max_sweeps = 100000;
};

struct GeodesicField {
  std::vector<float> distance;          ///< #V, mm, to the nearest source (+inf where unreachable)
  std::vector<uint32_t> label;          ///< #V, index of that source (kNoLabel where unreachable)
  /// #V, mm, to the nearest source of another label: exact near cell boundaries, where both labels are
  /// in every vertex's best two; deep inside a cell it may slightly overestimate (+inf if no other label)
  std::vector<float> second_distance;
  std::vector<uint32_t> second_label;   ///< #V
  /// #F, the source nearest to the face's centroid, each candidate label evaluated there by the same
  /// update from the face's own edges; ties to the lower label (kNoLabel where unreachable)
  std::vector<uint32_t> face_label;
  std::vector<float> face_distance;     ///< #F, mm, that distance (+inf where unreachable)
  int sweeps = 0;                       ///< FIM sweeps, the last being the first in which no vertex changed
  std::string backend;                  ///< "gpu" or "cpu"
  double gpu_ms = 0;                    ///< GPU timestamps, first to last, summed over submissions (0 on cpu)
};

class GeodesicVoronoiSolver {
 public:
  GeodesicVoronoiSolver(const mesh::TriangleMesh& mesh, const GeodesicVoronoiOptions& options);
  ~GeodesicVoronoiSolver();

  /// Distances and labels from point sources; label i = sources[i]. Ties go to the lower label.
  /// Each point must lie on its face: a point farther than twice the face's longest edge from one of
  /// its corners, a face index out of range or a non-finite coordinate throws InputError.
  GeodesicField solvePoints(const std::vector<GeodesicSource>& sources);

  /// Distances from given vertex values (distance[v] finite = a source vertex with that value,
  /// label[v] its label), propagated with plane-wave updates: e.g. the distance to a curve whose
  /// crossings of the mesh edges were written into the endpoints.
  /// Values only decrease (a given value larger than what propagation from the others yields is
  /// lowered). Sizes other than #V, a negative or NaN distance, or a finite distance with kNoLabel
  /// throw InputError.
  GeodesicField solveFromValues(const std::vector<float>& distance, const std::vector<uint32_t>& label);

  /// The backend every solve of this solver runs on (options.backend resolved by gpu::resolveBackend).
  gpu::Backend backend() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace castforge::pattern
