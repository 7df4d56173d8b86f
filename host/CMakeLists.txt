# The castforge command line (CLI11 subcommands): it parses, runs an engine call and prints; the
# pipelines live in the engine (engine/design), which never depends on host/.
file(GLOB sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_executable(castforge ${sources})
target_link_libraries(castforge PRIVATE castforge_server castforge_design castforge_solid castforge_fea castforge_gpu castforge_mesh castforge_pattern castforge_sample castforge_thermal CLI11::CLI11 nlohmann_json::nlohmann_json)
set_target_properties(castforge PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
if(CASTFORGE_BUILD_VIEWER)
  target_link_libraries(castforge PRIVATE castforge_viewer)
  target_compile_definitions(castforge PRIVATE CASTFORGE_HAVE_VIEWER=1)
endif()
