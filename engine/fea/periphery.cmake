# The FEA's periphery: voxelization (OpenVDB mesh-to-volume), load cases (JSON), output files (.vdb).
# Included by engine/fea/CMakeLists.txt; OpenVDB and nlohmann-json stay private to these .cpp files.
target_sources(castforge_fea PRIVATE
  ${CMAKE_CURRENT_LIST_DIR}/voxelize.cpp
  ${CMAKE_CURRENT_LIST_DIR}/load_case.cpp
  ${CMAKE_CURRENT_LIST_DIR}/fea_output.cpp)
target_link_libraries(castforge_fea PUBLIC castforge_mesh PRIVATE OpenVDB::openvdb nlohmann_json::nlohmann_json)
