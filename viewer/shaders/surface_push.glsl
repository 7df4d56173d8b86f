// Push constants shared by surface.vert and surface.frag (viewer/vulkan_renderer.cpp: SurfacePush).
layout(push_constant) uniform SurfacePush {
  mat4 view_projection;  // world (mm) -> Vulkan clip space
  vec4 eye;              // xyz: camera position (mm); w: point size (px) for point lists, 1 for triangles
  vec4 range;            // x: value at the colour map's first entry, y: at its last; z: deformation scale; w: unused
  vec4 offset;           // xyz: translation of this part (mm), e.g. the baseline beside the optimized pattern
  ivec4 mode;            // x: colour map (0 inferno, 1 viridis, 2 categorical, 3 plain); y: 1 = values per face;
                         // z: 1 = headlight shading; w: 1 = darken faces flagged in band_flag
} push;

// Values at or below this mark a vertex or face without data (drawn grey), e.g. tau outside the capture.
const float kMissingValue = -1.0e30;
