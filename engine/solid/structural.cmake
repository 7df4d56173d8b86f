# Structural enhancement (Eq. 8): the FEA-driven thickness loop and the uniform-thickness comparison.
target_sources(castforge_solid PRIVATE ${CMAKE_CURRENT_LIST_DIR}/structural.cpp)
target_link_libraries(castforge_solid PUBLIC castforge_fea)
