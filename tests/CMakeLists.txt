# One GoogleTest executable per engine module (tests/<module>/*_test.cpp), each test registered with
# CTest by gtest_discover_tests. Test files mirror the source file they test.
find_package(GTest REQUIRED)
include(GoogleTest)

add_library(castforge_test_support STATIC support/test_support.cpp)
target_link_libraries(castforge_test_support PUBLIC castforge_core GTest::gtest)
target_include_directories(castforge_test_support PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_compile_definitions(castforge_test_support PUBLIC
  CASTFORGE_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  CASTFORGE_BINARY_DIR="${PROJECT_BINARY_DIR}")

# Generated scans no sample body part gives (a closed hand-wrist-forearm skin), made with OpenVDB.
add_library(castforge_test_scans STATIC support/hand_scan.cpp)
target_link_libraries(castforge_test_scans PUBLIC castforge_mesh PRIVATE OpenVDB::openvdb)
target_include_directories(castforge_test_scans PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})

function(castforge_add_test_suite module)
  file(GLOB sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${module}/*_test.cpp)
  if(NOT sources)
    return()
  endif()
  add_executable(castforge_${module}_tests ${sources})
  target_link_libraries(castforge_${module}_tests PRIVATE castforge_test_support GTest::gtest_main ${ARGN})
  gtest_discover_tests(castforge_${module}_tests
    DISCOVERY_TIMEOUT 120
    PROPERTIES ENVIRONMENT "XDG_RUNTIME_DIR=${PROJECT_BINARY_DIR}/xdg")
endfunction()

file(MAKE_DIRECTORY ${PROJECT_BINARY_DIR}/xdg)
castforge_add_test_suite(core castforge_core)
castforge_add_test_suite(gpu castforge_gpu castforge_shaders)
castforge_add_test_suite(mesh castforge_mesh castforge_sample castforge_test_scans)
castforge_add_test_suite(sample castforge_sample castforge_mesh)
castforge_add_test_suite(thermal castforge_thermal castforge_sample castforge_shaders ${OpenCV_LIBS})
if(TARGET castforge_thermal_tests)
  target_include_directories(castforge_thermal_tests SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
endif()
castforge_add_test_suite(pattern castforge_pattern castforge_sample castforge_thermal castforge_shaders)
castforge_add_test_suite(fea castforge_fea castforge_sample castforge_mesh castforge_gpu castforge_shaders)
castforge_add_test_suite(solid castforge_solid castforge_pattern castforge_sample castforge_thermal castforge_shaders)
castforge_add_test_suite(outer castforge_outer castforge_sample castforge_thermal castforge_shaders)
castforge_add_test_suite(inner castforge_inner castforge_sample castforge_shaders)
castforge_add_test_suite(server castforge_server PkgConfig::HTTPLIB)
# The server tests start castforge serve / worker / submit and share a small job's helpers.
target_sources(castforge_server_tests PRIVATE server/server_support.cpp)
add_dependencies(castforge_server_tests castforge)
target_compile_definitions(castforge_server_tests PRIVATE CASTFORGE_EXE="$<TARGET_FILE:castforge>")
castforge_add_test_suite(design castforge_design)
castforge_add_test_suite(cli castforge_mesh castforge_thermal castforge_test_scans)
# The command-line tests run the real castforge binary.
if(TARGET castforge_cli_tests)
  add_dependencies(castforge_cli_tests castforge)
  target_compile_definitions(castforge_cli_tests PRIVATE CASTFORGE_EXE="$<TARGET_FILE:castforge>")
endif()

# The viewer (castforge view): unit tests, the shader-vs-CPU colour conformance test, and the command
# line on a small forearm design made once by the fixture below (the screenshot tests need its folder).
if(CASTFORGE_BUILD_VIEWER)
  set(viewer_design_dir ${PROJECT_BINARY_DIR}/tests/viewer_design)
  file(GLOB viewer_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/viewer/*_test.cpp)
  add_executable(castforge_viewer_tests ${viewer_tests})
  target_link_libraries(castforge_viewer_tests PRIVATE castforge_test_support GTest::gtest_main castforge_viewer castforge_mesh
                        castforge_pattern castforge_sample Vulkan::Vulkan ${OpenCV_LIBS})
  target_include_directories(castforge_viewer_tests SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
  target_compile_definitions(castforge_viewer_tests PRIVATE VULKAN_HPP_NO_SPACESHIP_OPERATOR)
  add_dependencies(castforge_viewer_tests castforge)
  target_compile_definitions(castforge_viewer_tests PRIVATE CASTFORGE_EXE="$<TARGET_FILE:castforge>"
                             CASTFORGE_VIEWER_DESIGN_DIR="${viewer_design_dir}")
  add_test(NAME viewer_design_folder
           COMMAND $<TARGET_FILE:castforge> design --sample forearm --triangles 24000 --cells 200 --fea-voxel 2 --sigma-bar 8
                   -o ${viewer_design_dir})
  set_tests_properties(viewer_design_folder PROPERTIES FIXTURES_SETUP viewer_design
                       ENVIRONMENT "XDG_RUNTIME_DIR=${PROJECT_BINARY_DIR}/xdg")
  gtest_discover_tests(castforge_viewer_tests
    DISCOVERY_TIMEOUT 120
    PROPERTIES ENVIRONMENT "XDG_RUNTIME_DIR=${PROJECT_BINARY_DIR}/xdg" FIXTURES_REQUIRED viewer_design)
endif()

# Issue 16's robustness matrix at reduced size (about 20k triangles, 200 cells, 2 mm FEA voxels):
# castforge design on the three samples at seeds 0 and 1 (seed 2 in the full table), the real scans in ../shared/data (skipped
# with a message when absent) and a scan in metres; fails unless every cast closes (both halves closed
# and manifold in one piece, at least 2 pins per seam, a strap slot at each end of each seam on each
# half). The full-size table is docs/robustness.md (the same script without --reduced).
find_package(Python3 REQUIRED COMPONENTS Interpreter)
add_test(NAME RobustnessMatrix.every_input_gives_a_cast_that_closes
         COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/tests/robustness/matrix.py --exe $<TARGET_FILE:castforge>
                 --reduced --check --out ${PROJECT_BINARY_DIR}/test-scratch/robustness)
# The longest test starts first (CTest runs higher COST first), beside the others instead of after them.
set_tests_properties(RobustnessMatrix.every_input_gives_a_cast_that_closes PROPERTIES
                     TIMEOUT 1500 COST 100000 ENVIRONMENT "XDG_RUNTIME_DIR=${PROJECT_BINARY_DIR}/xdg")
