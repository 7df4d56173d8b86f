#pragma once
// @brief Voxelization for the FEA: the active voxels of a closed solid, or of a shell of given
// thickness grown outward from an open surface (the cast region, the forearm sample), by OpenVDB's
// sparse mesh-to-volume conversion.
//
//   using namespace castforge;
//   fea::VoxelGrid solid = fea::voxelizeSolid(closed_mesh, 1.0);              // 1 mm voxels
//   mesh::TriangleMesh arm = sample::generateSample(sample::BodyPart::Forearm, {});
//   fea::VoxelGrid shell = fea::voxelizeShell(arm, 3.0, 1.0);                 // 3 mm shell, 1 mm voxels
//   fea::HexLevel level = fea::buildHexLevel(shell);
//
// A voxel is active when its centre lies in the solid (voxel-centre sampling: the voxelized volume
// converges to the true one at first order in the voxel size, errors of both signs cancelling on
// curved surfaces). Only active voxels are stored: OpenVDB's trees hold the narrow band, never a
// dense grid, so memory grows with the shell's volume, not with its bounding box. Voxel centres lie
// on the world lattice voxel_size * (integers), the same for every mesh at one size; coordinates are
// shifted so that the lowest active voxel on each axis is 0 (VoxelGrid::origin_mm is the corner of
// voxel (0, 0, 0)).
// Units: mm.

#include "fea/voxel_grid.h"
#include "mesh/triangle_mesh.h"

namespace castforge::fea {

/// The voxels whose centres lie inside the closed surface `closed_mesh` (mm). Orientation does not
/// matter (inside is decided by OpenVDB's flood fill from outside), self-intersections are tolerated.
/// Throws InputError naming the value for a non-positive or non-finite voxel size, max_dimension < 0,
/// an invalid mesh, a mesh with boundary edges (not closed), a bounding box needing more than
/// max_dimension voxels along an axis, and when no voxel centre lies inside (solid thinner than a voxel).
/// max_dimension 0 (default): no limit per axis (the grid is sparse; fea::checkSolveMemory is the
/// limit that matters).
VoxelGrid voxelizeSolid(const mesh::TriangleMesh& closed_mesh, double voxel_size_mm, int max_dimension = 0);

/// The shell between `open_surface` and its offset by `thickness_mm` along its outward normals (the
/// side its triangles' right-hand-rule normals point to: counter-clockwise seen from outside; a
/// surface oriented the other way grows its shell inward): the voxels whose centre p has its closest
/// surface point c at |p - c| <= thickness on the outer side, (p - c) . n_face >= 0. Where c lies on a
/// boundary edge of the surface (the open ends of a tube), p must not lie beyond that edge (on the
/// far side of its in-plane normal), so the shell ends flush with the surface's boundary instead of
/// wrapping round it. Closed surfaces are accepted too (a hollow shell outside them). Throws
/// InputError as voxelizeSolid for sizes, dimension and empty result (never for openness).
VoxelGrid voxelizeShell(const mesh::TriangleMesh& open_surface, double thickness_mm, double voxel_size_mm,
                        int max_dimension = 0);

/// The grid of voxels whose centres are voxel_size_mm * `centres` (world lattice, as the voxelizers
/// use): duplicates removed, sorted by (k, j, i), shifted so the lowest voxel on each axis is 0, origin
/// set to match. For voxelizers outside this module (e.g. a level set sampled at the centres). Throws
/// InputError for no centres, a non-positive voxel size, or more than max_dimension voxels along an
/// axis (the message names `what`).
VoxelGrid voxelGridFromCentres(std::vector<IntCoord> centres, double voxel_size_mm, int max_dimension, const char* what);

}  // namespace castforge::fea
