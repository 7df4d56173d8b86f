cmake_minimum_required(VERSION 3.25)
project(castforge VERSION 0.1.0 LANGUAGES CXX)

# castforge: personalized 3D-printed orthopedic casts (see README.md, docs/architecture.md).

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(CASTFORGE_NATIVE_ARCH "Compile with -march=native (the binary runs where it was built)" ON)
option(CASTFORGE_BUILD_TESTS "Build the GoogleTest suite" ON)
option(CASTFORGE_BUILD_BENCH "Build the Google Benchmark programs" ON)
option(CASTFORGE_BUILD_VIEWER "Build the GLFW + Vulkan viewer (castforge view, viewer/)" ON)

add_compile_options(-Wall -Wextra)
if(CASTFORGE_NATIVE_ARCH)
  add_compile_options(-march=native)
endif()
# Internal invariants are asserts that stay on in every build type (see docs/architecture.md, "Checks"),
# so Release must not define NDEBUG.
string(REPLACE "-DNDEBUG" "" CMAKE_CXX_FLAGS_RELEASE "${CMAKE_CXX_FLAGS_RELEASE}")
string(REPLACE "-DNDEBUG" "" CMAKE_CXX_FLAGS_RELWITHDEBINFO "${CMAKE_CXX_FLAGS_RELWITHDEBINFO}")

find_package(Vulkan REQUIRED)
find_program(GLSLANG_VALIDATOR glslangValidator REQUIRED)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(TBB REQUIRED)
find_package(CGAL REQUIRED)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(Threads REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs calib3d)
# OpenVDB (engine/fea): Debian's libopenvdb-dev ships a find module, not a package configuration file.
# The module also requires Boost iostreams' CMake files (libboost-iostreams-dev).
list(APPEND CMAKE_MODULE_PATH /usr/lib/${CMAKE_LIBRARY_ARCHITECTURE}/cmake/OpenVDB)
find_package(OpenVDB REQUIRED)

include(cmake/Shaders.cmake)

add_subdirectory(shaders)
add_subdirectory(engine)
if(CASTFORGE_BUILD_VIEWER)
  add_subdirectory(viewer)
endif()
add_subdirectory(host)

if(CASTFORGE_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(CASTFORGE_BUILD_BENCH)
  add_subdirectory(bench)
endif()
