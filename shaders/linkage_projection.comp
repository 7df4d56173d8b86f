#version 450
// The local step of the inner layer's projective solver (the consistently-fitting paper's section
// 5.2, ShapeOp style): one thread per shape constraint projects its points, taken relative to their
// mean, onto the nearest configuration of its kind:
//   0 equilateral: the nearest equilateral triangle in the points' plane with their orientation and
//     any size (the first discrete Fourier component of the corners: alpha = 1/3 sum z_k w^-k, then
//     z_k = alpha w^k, w = exp(2 pi i / 3));
//   1 line: the best-fit line through the three points (the principal axis of their scatter matrix);
//   2 edge: the two points at the rest length along their direction.
// Twin of detail::projectShape in engine/inner/projective_solver.cpp (double there, float here,
// positions relative to the host's origin).

layout(local_size_x_id = 0) in;
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

layout(std430, binding = 0) readonly buffer Constraints { uvec4 constraints[]; };  // (kind, p0, p1, p2)
layout(std430, binding = 1) readonly buffer Rest { float rest[]; };                // edge rest lengths, mm
layout(std430, binding = 2) readonly buffer Positions { vec4 positions[]; };       // (x, y, z, 0)
layout(std430, binding = 3) writeonly buffer Projected { vec4 projected[]; };      // #constraints x 3

layout(push_constant) uniform Push {
  uint constraint_count;
} pc;

const float PI = 3.14159265358979;

void main() {
  const uint c = globalIndex();
  if (c >= pc.constraint_count) return;
  const uvec4 k = constraints[c];
  vec3 p[3];
  p[0] = vec3(0.0);
  p[1] = vec3(0.0);
  p[2] = vec3(0.0);
  if (k.x == 2u) {
    const vec3 d = positions[k.z].xyz - positions[k.y].xyz;
    const float len = length(d);
    const vec3 half_edge = len > 0.0 ? d * (0.5 * rest[c] / len) : vec3(0.0);
    p[0] = -half_edge;
    p[1] = half_edge;
  } else {
    const vec3 x0 = positions[k.y].xyz, x1 = positions[k.z].xyz, x2 = positions[k.w].xyz;
    const vec3 mean = (x0 + x1 + x2) / 3.0;
    vec3 d[3];
    d[0] = x0 - mean;
    d[1] = x1 - mean;
    d[2] = x2 - mean;
    if (k.x == 0u) {
      const vec3 n = cross(d[1] - d[0], d[2] - d[0]);
      const float nl = length(n);
      const vec3 a = length(d[0]) > 0.0 ? d[0] : d[1];
      if (nl > 0.0 && length(a) > 0.0) {
        const vec3 e1 = normalize(a), e2 = cross(n / nl, e1);
        vec2 alpha = vec2(0.0);
        for (int i = 0; i < 3; ++i) {
          const vec2 z = vec2(dot(d[i], e1), dot(d[i], e2));
          const float t = -2.0 * PI * float(i) / 3.0;
          alpha += vec2(z.x * cos(t) - z.y * sin(t), z.x * sin(t) + z.y * cos(t));
        }
        alpha /= 3.0;
        for (int i = 0; i < 3; ++i) {
          const float t = 2.0 * PI * float(i) / 3.0;
          const vec2 z = vec2(alpha.x * cos(t) - alpha.y * sin(t), alpha.x * sin(t) + alpha.y * cos(t));
          p[i] = z.x * e1 + z.y * e2;
        }
      }
    } else {
      // The scatter matrix's dominant eigenvector. The offsets sum to zero, so they span at most a
      // plane: in its basis the 2 x 2 scatter's principal axis has the closed form
      // theta = atan(2 b, a - c) / 2.
      vec3 u = d[0];
      if (dot(d[1], d[1]) > dot(u, u)) u = d[1];
      if (dot(d[2], d[2]) > dot(u, u)) u = d[2];
      if (dot(u, u) > 0.0) {
        const vec3 e1 = normalize(u);
        const vec3 n = cross(d[1] - d[0], d[2] - d[0]);
        vec3 axis = e1;
        if (length(n) > 0.0) {
          const vec3 e2 = normalize(cross(n, e1));
          float a = 0.0, b = 0.0, cc = 0.0;
          for (int i = 0; i < 3; ++i) {
            const float x = dot(d[i], e1), y = dot(d[i], e2);
            a += x * x;
            b += x * y;
            cc += y * y;
          }
          const float theta = 0.5 * atan(2.0 * b, a - cc);
          axis = cos(theta) * e1 + sin(theta) * e2;
        }
        for (int i = 0; i < 3; ++i) p[i] = axis * dot(d[i], axis);
      }
    }
  }
  projected[3 * c + 0] = vec4(p[0], 0.0);
  projected[3 * c + 1] = vec4(p[1], 0.0);
  projected[3 * c + 2] = vec4(p[2], 0.0);
}
