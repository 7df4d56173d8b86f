# Mesh core: IO, validation and repair (CGAL Polygon_mesh_processing), CSR adjacency, cast-region trim.
file(GLOB sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(castforge_mesh STATIC ${sources})
target_link_libraries(castforge_mesh PUBLIC castforge_core Eigen3::Eigen PRIVATE CGAL::CGAL TBB::tbb)
# CGAL runs its parallel algorithms (box intersection for self-intersection tests) only where
# CGAL_LINKED_WITH_TBB is defined; CGAL's own module defines it, and only cgal_bridge.cpp includes CGAL.
include(CGAL_TBB_support)
if(TARGET CGAL::TBB_support)
  target_link_libraries(castforge_mesh PRIVATE CGAL::TBB_support)
endif()
