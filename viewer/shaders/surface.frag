#version 450
#extension GL_GOOGLE_include_directive : require
// Colour-maps the scalar of a vertex (interpolated) or of a face (gl_PrimitiveID) with the same
// 256-entry tables and categorical palette as viewer/colour_map.cpp, so a screenshot's pixels can be
// checked against the map on the CPU. Shading is a headlight on the face normal from screen-space
// derivatives (no normals are stored: flat faces, and nothing to recompute for the deformed shape).
#include "surface_push.glsl"

layout(set = 0, binding = 0) uniform ColourMaps { vec4 entry[512]; } maps;  // inferno 0-255, viridis 256-511
layout(set = 0, binding = 1) readonly buffer FaceValues { float face_value[]; };
layout(set = 0, binding = 2) readonly buffer BandFlags { float band_flag[]; };

layout(location = 0) in vec3 world_mm;
layout(location = 1) in vec2 value;  // interpolated (value, has data)
layout(location = 0) out vec4 colour;

vec3 hsvToRgb(float h, float s, float v) {
  vec3 k = clamp(abs(mod(h * 6.0 + vec3(0.0, 4.0, 2.0), 6.0) - 3.0) - 1.0, 0.0, 1.0);
  return v * mix(vec3(1.0), k, s);
}

// Well-separated hues for neighbouring ids (golden-ratio steps), as categoricalColour() on the CPU.
vec3 categorical(uint id) {
  float h = fract(float(id % 4096u) * 0.618034);
  float s = 0.45 + 0.25 * float((id / 7u) % 3u) / 2.0;
  float v = 0.80 + 0.15 * float((id / 3u) % 2u);
  return hsvToRgb(h, s, v);
}

void main() {
  // A triangle with a vertex without data is "no data" throughout (as pickPoint says): the flag is
  // below 1 anywhere inside it.
  float v = push.mode.y == 1 ? face_value[gl_PrimitiveID] : (value.y < 0.9999 ? kMissingValue : value.x);
  vec3 base;
  if (push.mode.x == 3) {
    base = vec3(0.78, 0.76, 0.72);
  } else if (v <= kMissingValue) {
    base = vec3(0.45);
  } else if (push.mode.x == 2) {
    base = categorical(uint(max(v, 0.0) + 0.5));
  } else {
    float span = push.range.y - push.range.x;
    float t = span > 0.0 ? clamp((v - push.range.x) / span, 0.0, 1.0) : 0.5;
    int index = int(floor(t * 255.0 + 0.5));
    base = maps.entry[push.mode.x * 256 + index].rgb;
  }
  if (push.mode.w == 1 && band_flag[gl_PrimitiveID] > 0.5) base *= 0.35;
  if (push.mode.z == 1) {
    vec3 n = cross(dFdx(world_mm), dFdy(world_mm));
    float len = length(n);
    float lambert = len > 0.0 ? abs(dot(n / len, normalize(push.eye.xyz - world_mm))) : 1.0;
    base *= 0.35 + 0.65 * lambert;
  }
  colour = vec4(base, 1.0);
}
