#version 450
#extension GL_GOOGLE_include_directive : require
// One part of the viewer's scene: positions, a displacement (the deformed shape under the load case)
// and one scalar per vertex; the fragment stage maps the scalar to a colour.
#include "surface_push.glsl"

layout(location = 0) in vec3 position_mm;
layout(location = 1) in vec3 displacement_mm;
layout(location = 2) in vec2 vertex_value;  // x: the value, y: 1 where the vertex has data, 0 where not

layout(location = 0) out vec3 world_mm;
layout(location = 1) out vec2 value;

void main() {
  vec3 p = position_mm + push.range.z * displacement_mm + push.offset.xyz;
  world_mm = p;
  value = vertex_value;
  gl_Position = push.view_projection * vec4(p, 1.0);
  gl_PointSize = push.eye.w;
  // Points (the generators) sit on the surface: a little towards the camera, so the surface they lie
  // on does not hide half of each sprite.
  if (push.eye.w > 1.0) gl_Position.z -= 2.0e-4 * gl_Position.w;
}
