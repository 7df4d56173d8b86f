# The FEA kernels (docs/fea-kernels.md): matrix-free K application, block-Jacobi / Chebyshev smoothing
# step and conjugate-gradient vector operations, each a Vulkan shader (shaders/fea_*.comp) with a native
# TBB/SIMD twin. Included by engine/fea/CMakeLists.txt; the shaders' embedded SPIR-V stays private.
target_sources(castforge_fea PRIVATE
  ${CMAKE_CURRENT_LIST_DIR}/stiffness_kernels.cpp
  ${CMAKE_CURRENT_LIST_DIR}/fea_transfer.cpp
  ${CMAKE_CURRENT_LIST_DIR}/device_multigrid.cpp)
target_link_libraries(castforge_fea PUBLIC castforge_gpu PRIVATE castforge_shaders)
