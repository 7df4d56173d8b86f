#version 450
#extension GL_GOOGLE_include_directive : require
// One part of the viewer's scene: positions, a displacement (the deformed shape under the load case)
// and one scalar per vertex; the fragment stage maps the scalar to a colour.
#include "surface_push.glsl"

layout(location = 0) in vec3 position_mm;
layout(location = 1) in vec3 displacement_mm;
layout(location = 2) in float vertex_value;

layout(location = 0) out vec3 world_mm;
layout(location = 1) out float value;

void main() {
  vec3 p = position_mm + push.range.z * displacement_mm + push.offset.xyz;
  world_mm = p;
  value = vertex_value;
  gl_Position = push.view_projection * vec4(p, 1.0);
  gl_PointSize = push.eye.w;
}
