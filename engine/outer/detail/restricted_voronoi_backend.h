#pragma once
// What the two backends of outer/restricted_voronoi.h share: the surface as the clipping kernel reads
// it, the per-triangle candidate sites, and one piece's integrals. Not a public header.

#include <Eigen/Core>
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "outer/restricted_voronoi.h"

namespace castforge::gpu {
class Context;
}

namespace castforge::outer::detail {

/// The integrals of one (triangle, site) piece: area, mass, first moment about the site, energy
/// (integral of rho |x - site|^2). Zero for an empty piece.
struct PieceIntegrals {
  double area = 0, mass = 0;
  Eigen::Vector3d moment = Eigen::Vector3d::Zero();
  double energy = 0;
};

/// Candidate sites of each triangle, CSR (ascending site index per triangle).
struct Candidates {
  std::vector<uint32_t> offsets;  // #F + 1
  std::vector<uint32_t> sites;
};

/// A shader polygon holds at most this many vertices: a triangle clipped by k - 1 bisectors has at
/// most 3 + (k - 1) vertices, so triangles with more than kShaderMaxCandidates candidates go to the
/// native code.
inline constexpr uint32_t kShaderMaxVertices = 16;
inline constexpr uint32_t kShaderMaxCandidates = kShaderMaxVertices - 2;

/// Clips triangle f to the cell of candidate k of the face (sites[candidates.sites[offset + k]]) and
/// integrates the piece in double (the native kernel). With `piece` set, also fills its polygon.
PieceIntegrals clipAndIntegrate(const mesh::TriangleMesh& surface, std::span<const double> density,
                                const std::vector<uint32_t>& face_edges, const std::vector<uint8_t>& boundary_edge,
                                std::span<const Eigen::Vector3d> sites, const Candidates& candidates, uint32_t f,
                                uint32_t k, RvdPiece* piece);

/// The Vulkan twin: every candidate pair of the faces with at most kShaderMaxCandidates candidates,
/// in float; entries of the other faces are left zero.
class RvdVulkan {
 public:
  RvdVulkan(gpu::Context& context, const mesh::TriangleMesh& surface, std::span<const double> density);
  ~RvdVulkan();
  /// out: one entry per candidate pair (candidates.sites.size()). Returns the GPU time, ms.
  double integrate(std::span<const Eigen::Vector3d> sites, const Candidates& candidates,
                   std::vector<PieceIntegrals>& out);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace castforge::outer::detail
