#pragma once
// @brief The cast solid's level set as CastSolidResult::level_set hands it on (to splitCast): internal
// to engine/solid, because it names OpenVDB types, which public headers keep out.

#include <openvdb/openvdb.h>

namespace castforge::solid {

/// phi of docs/cast-solid.md: mm, negative inside Q, active on the narrow band of the mid-surface
/// (all of Q's interior and 3 voxels outside), inactive voxels positive (outside); index (i, j, k) at
/// world voxel_size_mm * (i, j, k). Crumbs the mesh dropped are still in it.
struct SolidLevelSet {
  openvdb::FloatGrid::ConstPtr grid;
  double voxel_size_mm = 0;
};

}  // namespace castforge::solid
