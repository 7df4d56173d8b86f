# Every shaders/*.comp is a kernel compiled to SPIR-V at build time and embedded in the binary
# (cmake/Shaders.cmake). common.glsl is shared code included by the kernels.
file(GLOB kernels CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.comp)
castforge_add_shaders(TARGET castforge_shaders SOURCES ${kernels} DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/common.glsl)
