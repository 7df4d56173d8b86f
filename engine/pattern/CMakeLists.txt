# Thermal-comfort pattern: geodesic Voronoi tessellation on the surface (Vulkan kernel with a native
# twin), hollowed band, energies, and the modified Lloyd method of the thermal-comfort paper.
file(GLOB sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(castforge_pattern STATIC ${sources})
target_link_libraries(castforge_pattern PUBLIC castforge_mesh castforge_gpu PRIVATE castforge_shaders TBB::tbb)
