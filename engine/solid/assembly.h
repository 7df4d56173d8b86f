#pragma once
// @brief The printed cast as the FEA sees it: two halves, separate bodies on either side of the
// split's cutting plane, joined only where the pins engage their sockets (issue 16, docs/structural.md
// "The assembly").
//
//   using namespace castforge::solid;
//   AssemblySeam seam = assemblySeam(limb, job.split, fixingSites(region, limb, job.split));
//   SeparatedHalves halves = separateHalves(q.analysis_grid, seam);   // a gap along the seam, pins bridge it
//   CastAnalysisOptions o; o.assembly = seam;                           // or let analyzeCast do it
//
// The voxel grid of the one-piece solid Q is cut along the plane: every voxel of half B (the plane's
// negative side) that shares a node with a voxel of half A is removed, except the voxels of B within
// the pin's radius of a pin's axis. The two halves then share nodes only at the pins, so no force
// crosses the seam anywhere else: no contact, no friction, no straps (conservative; the straps and
// the halves bearing on each other in compression would add stiffness). A pin is modelled as a
// bonded patch of voxels of its cross-section at the cut face: it carries shear (what a pin in a
// socket does) and also tension across the seam (what the straps would carry). The gap is one voxel
// layer of half B, so the halves' walls lose up to one voxel of material at the cut. Units: mm.

#include <Eigen/Core>
#include <cstddef>
#include <vector>

#include "fea/voxel_grid.h"
#include "mesh/limb_axis.h"
#include "solid/split.h"

namespace castforge::solid {

/// The cutting plane of the split and the pins that join its two halves.
struct AssemblySeam {
  Eigen::Vector3d plane_point = Eigen::Vector3d::Zero();   ///< on the limb axis
  Eigen::Vector3d plane_normal = Eigen::Vector3d::UnitY();  ///< unit; half A on its positive side
  Eigen::Vector3d limb_direction = Eigen::Vector3d::UnitZ(); ///< unit, in the plane
  /// Each pin's seam point: where the ray from the axis meets the skin in the plane (the pin sites of
  /// fixingSites). The pin's axis runs along plane_normal through the middle of the wall there.
  std::vector<Eigen::Vector3d> pin_seam_points;
  double pin_radius_mm = 1.25;  ///< SplitOptions::pin_diameter_mm / 2
};

/// The seam of splitCast's plane (SplitOptions::angle_deg about `axis`) with a pin at every pin site
/// of `sites` (fixingSites of the cast region).
AssemblySeam assemblySeam(const mesh::LimbAxis& axis, const SplitOptions& split, const std::vector<FixingSite>& sites);

struct SeparatedHalves {
  fea::VoxelGrid grid;            ///< the input's voxels less the gap (same order, youngs_scale kept)
  std::size_t gap_voxels = 0;     ///< voxels of half B removed along the seam
  std::size_t joint_voxels = 0;   ///< voxels of half B kept at the pins (bonded to half A)
  std::size_t pins_joined = 0;    ///< pins with at least one joint voxel
  std::size_t pins_missed = 0;    ///< pins that found no wall around their seam point in the grid
  std::size_t voxels_a = 0, voxels_b = 0;  ///< of the returned grid on each half
  /// Per voxel of `grid`: its half (halfOfEachVoxel of the input: 0 A, 1 B), for
  /// ElasticitySolverOptions::element_body and jointElements.
  std::vector<uint32_t> half;
};

/// Cuts `grid` along the seam's plane and bridges the cut at the pins (see above). A pin's axis goes
/// through the middle of the wall found in the grid at its seam point (the voxels within one voxel of
/// the plane and of the pin's axial position, within 15 mm outwards of the seam point); the joint is
/// the voxels of half B next to the cut whose centres are within max(pin radius, 0.75 voxel) of that
/// axis, so a pin always has at least one column of voxels.
SeparatedHalves separateHalves(const fea::VoxelGrid& grid, const AssemblySeam& seam);

/// The voxels of one half of `grid` (halfOfEachVoxel: 'A' 0, 'B' 1), for analysing a single half.
fea::VoxelGrid singleHalf(const fea::VoxelGrid& grid, const AssemblySeam& seam, char half);

/// Per voxel of `grid`: 0 on half A, 1 on half B: the side of the plane (A positive), except for a
/// piece the plane cuts off from its side's body (its voxels share no node with the rest of that
/// side, and it is not that side's largest piece), which belongs to the other half, as in splitCast
/// (SplitResult::moved_pieces). The bodies of fea::ElasticitySolverOptions::element_body.
std::vector<uint32_t> halfOfEachVoxel(const fea::VoxelGrid& grid, const AssemblySeam& seam);

/// Per element of `level` (whose half is `element_half`, halfOfEachVoxel of its grid): 1 where the
/// element is on half B and shares a node with an element on half A (after separateHalves: the pins'
/// joints), else 0.
std::vector<char> jointElements(const fea::HexLevel& level, const std::vector<uint32_t>& element_half);

}  // namespace castforge::solid
