#pragma once
// @brief Boundary First Flattening (Sawhney and Crane 2017) with a free boundary: the conformal map
// of a disk to the plane that keeps the boundary's lengths (scale factor u = 0 on the boundary, the
// map of least area distortion among conformal ones). The inner layer's lattice is laid out in it.
//
//   Flattening f = flattenDisk(cut.disk, cut.boundary, cut.seam_pairs);
//   f.uv[v];             // the vertex in the plane, mm
//   f.scale[face];       // planar length / surface length on that face (the conformal factor)
//
// Steps: the cotan Laplacian L; the scale factor with u_B = 0 from L_II u_I = -Omega_I (Omega the
// interior angle defects: the flat metric e^{2u} g); the boundary's target curvature
// k~ = k + (L u)_B (the Dirichlet-to-Neumann map of u: it adds the interior's curvature to the
// boundary, so k~ sums to 2 pi); the boundary curve from the turning angles k~ and the lengths
// e^{(u_i+u_j)/2} l_ij, corrected to close by the least change of the lengths in the norm weighted by
// 1/l (closed form, 2 x 2 system); the interior as the harmonic extension of the curve. L_II is
// factored once (Eigen SimplicialLDLT) for the three solves. The seam's two sides keep equal lengths:
// the closing correction treats each pair of seam edges as one length, so the sheet's edges meet when
// stitched.

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <vector>

#include "mesh/triangle_mesh.h"

namespace castforge::inner {

struct Flattening {
  std::vector<Eigen::Vector2d> uv;       ///< per vertex, mm (the boundary counter-clockwise)
  std::vector<double> log_scale;         ///< per vertex, u (0 on the boundary)
  std::vector<double> scale;             ///< per face, sqrt(planar area / surface area)
  double angle_distortion_mean_deg = 0;  ///< |planar angle - surface angle| over all corners, area-weighted
  double angle_distortion_max_deg = 0;
  double scale_min = 0, scale_max = 0;   ///< of `scale`
  std::size_t flipped_faces = 0;         ///< faces with negative planar area (0 for a valid map)
  double closing_change = 0;             ///< largest relative change of a boundary length made to close the curve
  double seam_length_mismatch_mm = 0;    ///< |sum of side A - sum of side B| of the seam pairs' planar lengths
};

/// `boundary`: the disk's boundary vertices in order, faces on the left; `seam_pairs`: boundary edges
/// (index i: boundary[i] -> boundary[i+1]) that must keep equal lengths. Throws InputError for a mesh
/// that is not a disk with this boundary, Error when the Laplacian cannot be factored.
Flattening flattenDisk(const mesh::TriangleMesh& disk, const std::vector<uint32_t>& boundary,
                       const std::vector<std::array<uint32_t, 2>>& seam_pairs = {});

}  // namespace castforge::inner
