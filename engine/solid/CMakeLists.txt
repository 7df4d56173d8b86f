# The cast solid (paper 1, "Structural Enhancement" and "Fabrication"): the band surface P thickened
# by a per-vertex thickness into a closed solid Q (OpenVDB), and Q split into two wearable halves
# with interlocks and strap slots. Each part adds its sources and private dependencies in its own
# fragment next to this file (cast_solid.cmake, split.cmake).
add_library(castforge_solid STATIC)
target_link_libraries(castforge_solid PUBLIC castforge_core castforge_mesh Eigen3::Eigen TBB::tbb)
file(GLOB fragments CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cmake)
foreach(fragment IN LISTS fragments)
  include(${fragment})
endforeach()
