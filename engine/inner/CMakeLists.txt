# The flexible inner layer of the consistently-fitting paper (section 5): the normal shape (a second
# scan registered by ICP, or predicted), the cut to a disk along the stitching seam, Boundary First
# Flattening, the equilateral lattice and its auxetic linkage, the projective solver for the deployed
# states on the swollen and the normal limb (Vulkan kernel shaders/linkage_projection.comp with its
# native twin), the planar rest state, and the sheet as cut (Clipper outlines, DXF by dxflib).
# docs/inner-layer.md.
find_package(PkgConfig REQUIRED)
pkg_check_modules(POLYCLIPPING REQUIRED IMPORTED_TARGET polyclipping)
pkg_check_modules(DXFLIB REQUIRED IMPORTED_TARGET dxflib)
file(GLOB sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(castforge_inner STATIC ${sources})
target_link_libraries(castforge_inner PUBLIC castforge_mesh castforge_gpu castforge_solid
                      PRIVATE castforge_shaders TBB::tbb PkgConfig::POLYCLIPPING PkgConfig::DXFLIB)
