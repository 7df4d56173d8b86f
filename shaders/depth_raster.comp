#version 450
// Depth map of a triangle mesh seen by a pinhole camera (ideal projection, no distortion): one
// invocation per triangle rasterizes it at pixel centres and keeps the nearest camera-frame depth
// per pixel with atomicMin on the IEEE bits (positive floats order like their bits).
// Both orientations are drawn (a back face occludes as well as a front face). Triangles with a
// vertex at or behind the near plane are skipped. Native twin: engine/thermal/depth_raster.cpp.
layout(local_size_x_id = 0) in;
// After the workgroup-size declaration: common.glsl uses gl_WorkGroupSize.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

layout(std430, binding = 0) readonly buffer Positions { vec4 positions[]; };  // world, mm
layout(std430, binding = 1) readonly buffer Triangles { uint triangles[]; };  // 3 per face
layout(std430, binding = 2) buffer Depth { uint depth_bits[]; };              // width * height
layout(push_constant) uniform Push {
  vec4 rotation_row0;  // xyz: row 0 of R, w: t.x
  vec4 rotation_row1;
  vec4 rotation_row2;
  vec4 focal;          // fx, fy, cx, cy
  uint width;
  uint height;
  uint face_count;
  float near_mm;
} pc;

vec3 toCamera(vec3 p) {
  return vec3(dot(pc.rotation_row0.xyz, p) + pc.rotation_row0.w, dot(pc.rotation_row1.xyz, p) + pc.rotation_row1.w,
              dot(pc.rotation_row2.xyz, p) + pc.rotation_row2.w);
}

float edgeFunction(vec2 a, vec2 b, vec2 p) { return (b.x - a.x) * (p.y - a.y) - (b.y - a.y) * (p.x - a.x); }

void main() {
  const uint f = globalIndex();
  if (f >= pc.face_count) return;
  vec3 c0 = toCamera(positions[triangles[3 * f]].xyz);
  vec3 c1 = toCamera(positions[triangles[3 * f + 1]].xyz);
  vec3 c2 = toCamera(positions[triangles[3 * f + 2]].xyz);
  if (c0.z <= pc.near_mm || c1.z <= pc.near_mm || c2.z <= pc.near_mm) return;
  vec2 s0 = vec2(pc.focal.x * c0.x / c0.z + pc.focal.z, pc.focal.y * c0.y / c0.z + pc.focal.w);
  vec2 s1 = vec2(pc.focal.x * c1.x / c1.z + pc.focal.z, pc.focal.y * c1.y / c1.z + pc.focal.w);
  vec2 s2 = vec2(pc.focal.x * c2.x / c2.z + pc.focal.z, pc.focal.y * c2.y / c2.z + pc.focal.w);
  float area = edgeFunction(s0, s1, s2);
  if (area == 0.0) return;
  vec2 lo = max(ceil(min(min(s0, s1), s2)), vec2(0.0));
  vec2 hi = min(floor(max(max(s0, s1), s2)), vec2(float(pc.width) - 1.0, float(pc.height) - 1.0));
  const float inv_area = 1.0 / area;
  const vec3 inv_z = vec3(1.0 / c0.z, 1.0 / c1.z, 1.0 / c2.z);
  for (float y = lo.y; y <= hi.y; y += 1.0) {
    for (float x = lo.x; x <= hi.x; x += 1.0) {
      vec2 p = vec2(x, y);
      float b0 = edgeFunction(s1, s2, p) * inv_area;
      float b1 = edgeFunction(s2, s0, p) * inv_area;
      float b2 = edgeFunction(s0, s1, p) * inv_area;
      if (b0 < 0.0 || b1 < 0.0 || b2 < 0.0) continue;
      // 1/z is affine in screen space, z itself is not.
      float z = 1.0 / (b0 * inv_z.x + b1 * inv_z.y + b2 * inv_z.z);
      atomicMin(depth_bits[uint(y) * pc.width + uint(x)], floatBitsToUint(z));
    }
  }
}
