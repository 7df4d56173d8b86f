# The cast solid Q (cast_solid.h): band surface P + per-vertex thickness -> closed solid, through an
# OpenVDB narrow-band level set. OpenVDB stays private to cast_solid.cpp.
target_sources(castforge_solid PRIVATE ${CMAKE_CURRENT_LIST_DIR}/cast_solid.cpp ${CMAKE_CURRENT_LIST_DIR}/solid_level_set.cpp)
target_link_libraries(castforge_solid PRIVATE OpenVDB::openvdb)
