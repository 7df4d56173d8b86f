#pragma once
// @brief Outputs of the voxel FEA: a .vdb file other tools open (OpenVDB grids of von Mises stress and
// displacement magnitude), the stress sampled back onto the solid's surface mesh, and stress
// percentiles (the peak sits in the load and support patches and grows with refinement; the high
// percentiles are the figures that converge).
//
//   using namespace castforge::fea;
//   writeFieldsVdb("out/stress.vdb", level, von_mises, displacement);   // temporary name + rename
//   SurfaceSample s = sampleToSurface(level, von_mises, displacement, surface);
//   surface.vertex_properties["von_mises_mpa"] = s.von_mises_mpa;
//   StressPercentiles p = stressPercentiles(von_mises);                  // p.p999, p.max
//
// Shapes: element values are #M (one per HexLevel element = active voxel), nodal displacement #N
// vectors (ElasticityResult's von_mises_mpa and displacement_mm). Units: mm, MPa.

#include <Eigen/Core>
#include <cstddef>
#include <filesystem>
#include <vector>

#include "fea/voxel_grid.h"
#include "mesh/triangle_mesh.h"

namespace castforge::fea {

/// Percentiles of per-voxel values (all voxels have the same volume, so these are volume percentiles),
/// by linear interpolation between order statistics: the q-quantile of sorted v_0..v_{n-1} is at
/// position q (n - 1).
struct StressPercentiles {
  double p50 = 0, p99 = 0, p999 = 0, max = 0;
  std::size_t count = 0;
};
/// Throws InputError for an empty input or a non-finite value (naming the element).
StressPercentiles stressPercentiles(const std::vector<double>& element_values);
/// One quantile q in [0, 1] by the same rule.
double quantile(std::vector<double> values, double q);

/// Per-voxel displacement: the mean of its eight nodes' displacement vectors, #M.
std::vector<Eigen::Vector3d> elementDisplacement(const HexLevel& level,
                                                 const std::vector<Eigen::Vector3d>& nodal_displacement_mm);

/// Fields on the vertices of a surface mesh (the solid that was voxelized, mm).
struct SurfaceSample {
  std::vector<double> von_mises_mpa;             ///< #V: max over the voxels near the vertex
  std::vector<Eigen::Vector3d> displacement_mm;  ///< #V: mean of those voxels' displacement
  /// Vertices with no active voxel within 2 voxels (values 0): the mesh does not match the grid there.
  std::size_t unsampled = 0;
};
/// For each vertex p, the voxels whose centre c has |c - p| <= one voxel size along every axis (the 2 x 2
/// x 2 voxels around p, 3 along an axis where p lies on a centre plane); where none of them is active,
/// those within 2 voxels. von Mises is the max over them, displacement the mean of elementDisplacement.
SurfaceSample sampleToSurface(const HexLevel& level, const std::vector<double>& element_von_mises_mpa,
                              const std::vector<Eigen::Vector3d>& nodal_displacement_mm,
                              const mesh::TriangleMesh& surface);

/// Writes an OpenVDB file with two FloatGrids on the voxel lattice (voxel (i, j, k) of the level =
/// index coordinate (i, j, k); the transform maps it to its centre in mm, origin + h (i + 1/2, ...)):
/// "von_mises_mpa" (per voxel) and "displacement_mm" (magnitude of elementDisplacement), each active
/// exactly on the elements, background 0, with "unit" metadata ("MPa", "mm"). Through a temporary
/// name + rename (writeFileAtomically). Throws InputError for arrays of the wrong size or a missing
/// output folder, Error when writing fails.
void writeFieldsVdb(const std::filesystem::path& path, const HexLevel& level,
                    const std::vector<double>& element_von_mises_mpa,
                    const std::vector<Eigen::Vector3d>& nodal_displacement_mm);

}  // namespace castforge::fea
