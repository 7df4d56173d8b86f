#version 450
// Projection, visibility and blending of one thermal view onto the scan's vertices: one invocation
// per vertex adds (w, w * T) to its accumulator, where T is the view's image sampled bilinearly at
// the vertex's distorted projection and w = cos(normal, ray to the camera) * border ramp, or nothing
// when the vertex is hidden (deeper than the depth map around its undistorted projection by more
// than the slope-scaled tolerance), lies on a silhouette (a depth pixel around it is empty), faces away (cos < min_cosine), falls outside the image, or any
// of its four image samples is NaN. Native twin: engine/thermal/thermal_projection.cpp.
layout(local_size_x_id = 0) in;
// After the workgroup-size declaration: common.glsl uses gl_WorkGroupSize.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

layout(std430, binding = 0) readonly buffer Positions { vec4 positions[]; };  // world, mm
layout(std430, binding = 1) readonly buffer Normals { vec4 normals[]; };      // world, unit
layout(std430, binding = 2) readonly buffer Depth { float depth[]; };         // width * height, mm
layout(std430, binding = 3) readonly buffer Image { float celsius[]; };       // width * height
layout(std430, binding = 4) buffer Accumulator { vec2 accumulated[]; };       // (sum w, sum w T)
layout(push_constant) uniform Push {
  vec4 rotation_row0;  // xyz: row 0 of R, w: t.x
  vec4 rotation_row1;
  vec4 rotation_row2;
  vec4 focal;          // fx, fy, cx, cy
  vec4 distortion;     // k1, k2, p1, p2
  float k3;
  uint width;
  uint height;
  uint vertex_count;
  float tolerance_mm;
  float min_cosine;
  float border_ramp_px;
  float near_mm;
} pc;

float sampleDepth(int x, int y) {
  if (x < 0 || y < 0 || x >= int(pc.width) || y >= int(pc.height)) return 1.0 / 0.0;
  return depth[uint(y) * pc.width + uint(x)];
}

void main() {
  const uint i = globalIndex();
  if (i >= pc.vertex_count) return;
  const vec3 p = positions[i].xyz;
  const vec3 n = normals[i].xyz;
  const vec3 c = vec3(dot(pc.rotation_row0.xyz, p) + pc.rotation_row0.w, dot(pc.rotation_row1.xyz, p) + pc.rotation_row1.w,
                      dot(pc.rotation_row2.xyz, p) + pc.rotation_row2.w);
  if (c.z <= pc.near_mm) return;
  const vec3 nc = vec3(dot(pc.rotation_row0.xyz, n), dot(pc.rotation_row1.xyz, n), dot(pc.rotation_row2.xyz, n));
  const float cosine = -dot(nc, c) / length(c);
  if (cosine < pc.min_cosine) return;

  // Visibility: the nearest surface among the 2x2 depth pixels around the undistorted projection.
  const vec2 ideal = vec2(pc.focal.x * c.x / c.z + pc.focal.z, pc.focal.y * c.y / c.z + pc.focal.w);
  const int x0 = int(floor(ideal.x)), y0 = int(floor(ideal.y));
  const float d00 = sampleDepth(x0, y0), d10 = sampleDepth(x0 + 1, y0), d01 = sampleDepth(x0, y0 + 1), d11 = sampleDepth(x0 + 1, y0 + 1);
  // On a silhouette some of these pixels see the background: the image's bilinear sample there
  // would mix in the room's temperature, so such a vertex takes nothing from this view.
  if (isinf(max(max(d00, d10), max(d01, d11)))) return;
  const float nearest = min(min(d00, d10), min(d01, d11));
  const float footprint = c.z / pc.focal.x;  // mm per pixel at the vertex
  const float tangent = sqrt(max(1.0 - cosine * cosine, 0.0)) / cosine;
  if (c.z > nearest + pc.tolerance_mm + 2.0 * footprint * tangent) return;

  // Where the (distorted) thermal image shows the vertex.
  const float xn = c.x / c.z, yn = c.y / c.z;
  const float r2 = xn * xn + yn * yn;
  const float radial = 1.0 + r2 * (pc.distortion.x + r2 * (pc.distortion.y + r2 * pc.k3));
  const float xd = xn * radial + 2.0 * pc.distortion.z * xn * yn + pc.distortion.w * (r2 + 2.0 * xn * xn);
  const float yd = yn * radial + pc.distortion.z * (r2 + 2.0 * yn * yn) + 2.0 * pc.distortion.w * xn * yn;
  const vec2 pixel = vec2(pc.focal.x * xd + pc.focal.z, pc.focal.y * yd + pc.focal.w);
  const float w_max = float(pc.width) - 1.0, h_max = float(pc.height) - 1.0;
  if (!(pixel.x >= 0.0 && pixel.y >= 0.0 && pixel.x <= w_max && pixel.y <= h_max)) return;
  const uint u0 = min(uint(pixel.x), pc.width - 2u), v0 = min(uint(pixel.y), pc.height - 2u);
  const float fx = pixel.x - float(u0), fy = pixel.y - float(v0);
  const float t00 = celsius[v0 * pc.width + u0], t10 = celsius[v0 * pc.width + u0 + 1u];
  const float t01 = celsius[(v0 + 1u) * pc.width + u0], t11 = celsius[(v0 + 1u) * pc.width + u0 + 1u];
  if (isnan(t00) || isnan(t10) || isnan(t01) || isnan(t11)) return;
  const float t = mix(mix(t00, t10, fx), mix(t01, t11, fx), fy);

  const float border = min(min(pixel.x, w_max - pixel.x), min(pixel.y, h_max - pixel.y));
  const float w = cosine * clamp(border / pc.border_ramp_px, 0.0, 1.0);
  if (w <= 0.0) return;
  accumulated[i] += vec2(w, w * t);
}
