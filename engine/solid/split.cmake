# The split of the cast solid Q into two wearable halves with interlocking pins and strap slots
# (paper 1, "Fabrication"; docs/cast-halves.md). Included by engine/solid/CMakeLists.txt; OpenVDB
# stays private to split.cpp.
target_sources(castforge_solid PRIVATE ${CMAKE_CURRENT_LIST_DIR}/split.cpp)
target_link_libraries(castforge_solid PRIVATE OpenVDB::openvdb)
