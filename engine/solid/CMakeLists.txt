# The cast solid (paper 1, "Structural Enhancement" and "Fabrication"): the band surface P thickened
# by a per-vertex thickness into a closed solid Q (OpenVDB level sets, cast_solid.cpp and
# solid_level_set.cpp), the structural loop of Eq. 8 on the voxel FEA (structural.cpp), and Q split
# into two wearable halves with interlocks and strap slots (split.cpp; docs/cast-halves.md). OpenVDB
# stays private to these .cpp files.
add_library(castforge_solid STATIC
  cast_solid.cpp
  solid_level_set.cpp
  structural.cpp
  split.cpp
  assembly.cpp)
target_link_libraries(castforge_solid
  PUBLIC castforge_core castforge_mesh castforge_fea Eigen3::Eigen TBB::tbb
  PRIVATE OpenVDB::openvdb)
