# castforge_add_shaders(TARGET <name> SOURCES a.comp b.comp ... [DEPENDS included.glsl ...])
#
# Compiles each GLSL shader to SPIR-V with glslangValidator at build time and embeds it as
# `const uint32_t <stem>_spv[]` in <build>/generated/shaders/<stem>_spv.h (the Kompute
# approach: no shader file is looked up at run time). A compile error fails the build and prints
# glslangValidator's message. The INTERFACE library <name> puts the generated folder on the include path.
# Compute kernels (.comp) keep their stem; graphics stages get the stage appended (viewer/shaders/
# surface.vert -> surface_vert_spv), so a .vert and a .frag of the same name do not collide.
function(castforge_add_shaders)
  cmake_parse_arguments(ARG "" "TARGET" "SOURCES;DEPENDS" ${ARGN})
  set(out_dir "${CMAKE_BINARY_DIR}/generated/shaders")
  file(MAKE_DIRECTORY "${out_dir}")
  set(headers)
  foreach(src IN LISTS ARG_SOURCES)
    get_filename_component(stem "${src}" NAME_WE)
    get_filename_component(stage "${src}" LAST_EXT)
    if(NOT stage STREQUAL ".comp")
      string(SUBSTRING "${stage}" 1 -1 stage)
      set(stem "${stem}_${stage}")
    endif()
    get_filename_component(abs "${src}" ABSOLUTE)
    set(hdr "${out_dir}/${stem}_spv.h")
    # --vn writes the SPIR-V words as a C array; include <cstdint> before the generated header.
    add_custom_command(
      OUTPUT "${hdr}"
      COMMAND "${GLSLANG_VALIDATOR}" -V --target-env vulkan1.2 -I${CMAKE_CURRENT_SOURCE_DIR}
              --vn ${stem}_spv -o "${hdr}" "${abs}"
      DEPENDS "${abs}" ${ARG_DEPENDS}
      COMMENT "glslangValidator ${src}"
      VERBATIM)
    list(APPEND headers "${hdr}")
  endforeach()
  add_custom_target(${ARG_TARGET}_compile DEPENDS ${headers})
  add_library(${ARG_TARGET} INTERFACE)
  target_include_directories(${ARG_TARGET} INTERFACE "${CMAKE_BINARY_DIR}/generated")
  add_dependencies(${ARG_TARGET} ${ARG_TARGET}_compile)
endfunction()
