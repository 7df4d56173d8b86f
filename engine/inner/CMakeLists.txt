# The flexible inner layer of the consistently-fitting paper (section 5): the normal shape (a second
# scan registered by ICP, or predicted), the cut to a disk along the stitching seam, Boundary First
# Flattening, the equilateral lattice and its auxetic linkage, the projective solver for the deployed
# states on the swollen and the normal limb, and the planar rest state. docs/inner-layer.md.
file(GLOB sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(castforge_inner STATIC ${sources})
target_link_libraries(castforge_inner PUBLIC castforge_mesh castforge_gpu castforge_solid
                      PRIVATE castforge_shaders TBB::tbb)
