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
# 3MF files (three_mf.cpp) through lib3mf 1.8's C interface. Debian's lib3MF.pc also lists -lzip and
# -lz, which lib3MF.so links itself (and libzip's development link is not installed), so only the
# library and its header folder are looked up. Its headers stay private to three_mf.cpp.
find_path(LIB3MF_INCLUDE_DIR Model/COM/NMR_DLLInterfaces.h PATH_SUFFIXES lib3mf REQUIRED)
find_library(LIB3MF_LIBRARY NAMES 3MF REQUIRED)
target_include_directories(castforge_mesh SYSTEM PRIVATE ${LIB3MF_INCLUDE_DIR})
target_link_libraries(castforge_mesh PRIVATE ${LIB3MF_LIBRARY})
# Hole fairing (scan_preparation.cpp, through cgal_bridge.cpp) solves a sparse system with Eigen,
# which CGAL enables where its Eigen3 support target is linked.
include(CGAL_Eigen3_support)
if(TARGET CGAL::Eigen3_support)
  target_link_libraries(castforge_mesh PRIVATE CGAL::Eigen3_support)
endif()
