# Vulkan compute runtime (Vulkan-Hpp RAII) and the generic primitives: exclusive scan, stream
# compaction, segmented reduction. vulkan.hpp is included only by the .cpp files of this folder
# (through detail/vulkan_context.h); public headers stay light.
file(GLOB sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(castforge_gpu STATIC ${sources})
target_link_libraries(castforge_gpu PUBLIC castforge_core PRIVATE Vulkan::Vulkan castforge_shaders TBB::tbb)
target_compile_definitions(castforge_gpu PRIVATE VULKAN_HPP_NO_SPACESHIP_OPERATOR)
