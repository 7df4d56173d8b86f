# Sample body parts: deterministic, anatomically proportioned open tubes (forearm, lower leg, neck).
file(GLOB sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(castforge_sample STATIC ${sources})
target_link_libraries(castforge_sample PUBLIC castforge_mesh)
# A seed must give the same shape everywhere; fused multiply-adds (-march=native on FMA hardware)
# would round the variation differently from one CPU to the next.
target_compile_options(castforge_sample PRIVATE -ffp-contract=off)
