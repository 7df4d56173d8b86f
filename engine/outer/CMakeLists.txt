# The rigid outer layer of the consistently-fitting paper (section 4): the restricted Voronoi
# diagram on the offset surface S_o (Vulkan kernel shaders/restricted_voronoi.comp with its native
# twin), the density-driven restricted CVT (Lloyd, L-BFGS), the B-spline holes and the stress-driven
# thickness on the voxel FEA. docs/outer-layer.md.
file(GLOB sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(castforge_outer STATIC ${sources})
target_link_libraries(castforge_outer PUBLIC castforge_mesh castforge_gpu castforge_solid castforge_fea
                      PRIVATE castforge_shaders TBB::tbb)
