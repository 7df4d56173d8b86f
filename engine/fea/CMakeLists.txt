# Voxel finite-element analysis, three libraries so that the linker enforces the layering:
# - castforge_fea_core: hexahedral levels of a voxel grid, the matrix-free elasticity operator,
#   geometric multigrid with per-element Galerkin coarse operators, materials (docs/fea-solver.md).
#   Needs only Eigen and TBB.
# - castforge_fea_kernels: the FEA's Vulkan kernels with their native twins (K application,
#   smoothing, vector operations, transfers) and the device multigrid (docs/fea-kernels.md).
# - castforge_fea: the solver (native or Vulkan backend) and its periphery: voxelization (OpenVDB
#   mesh-to-volume), load cases (JSON), output files (.vdb) (docs/fea.md).
add_library(castforge_fea_core STATIC
  material.cpp
  hex_element.cpp
  hex_level.cpp
  elasticity_operator.cpp
  multigrid.cpp)
target_link_libraries(castforge_fea_core PUBLIC castforge_core Eigen3::Eigen TBB::tbb)

add_library(castforge_fea_kernels STATIC
  stiffness_kernels.cpp
  stiffness_native.cpp
  stiffness_vulkan.cpp
  fea_transfer.cpp
  device_multigrid.cpp)
target_link_libraries(castforge_fea_kernels PUBLIC castforge_fea_core castforge_gpu PRIVATE castforge_shaders)

add_library(castforge_fea STATIC
  elasticity_solver.cpp
  voxelize.cpp
  load_case.cpp
  fea_output.cpp)
target_link_libraries(castforge_fea
  PUBLIC castforge_fea_core castforge_fea_kernels castforge_mesh
  PRIVATE OpenVDB::openvdb nlohmann_json::nlohmann_json)
