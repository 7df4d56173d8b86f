# The castforge engine: one static library per module, so a module builds and tests on its own.
# Heavy headers (CGAL, OpenVDB, OpenCV, vulkan.hpp) are included only by .cpp files of the module
# that needs them, never by a public header.
add_subdirectory(core)
add_subdirectory(gpu)
add_subdirectory(mesh)
add_subdirectory(sample)
add_subdirectory(thermal)
add_subdirectory(pattern)
add_subdirectory(fea)
add_subdirectory(solid)
add_subdirectory(outer)
add_subdirectory(inner)
add_subdirectory(design)
add_subdirectory(server)
