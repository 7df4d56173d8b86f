#version 450
// The update of one block-Jacobi / Chebyshev smoothing step of the voxel FEA, one invocation per node:
//   z = D^-1 r,   p = omega z + beta p   (beta = 0: p = omega z, the old p is not read),   x = x + p,
// with r = b - A x from fea_apply_stiffness (RESIDUAL = 1) dispatched just before. D^-1 is the
// inverse of the node's 3x3 diagonal block of A (1 on fixed DOFs), 3 vec4 rows per node.
// Twin of FeaSmooth's native step in engine/fea/stiffness_kernels.cpp; docs/fea-kernels.md.

layout(local_size_x_id = 0) in;
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

layout(std430, binding = 0) readonly buffer Dinv { vec4 dinv[]; };  // 3 rows per node (x, y, z, 0)
layout(std430, binding = 1) readonly buffer R { vec4 r[]; };
layout(std430, binding = 2) buffer P { vec4 p[]; };
layout(std430, binding = 3) buffer X { vec4 x[]; };
layout(push_constant) uniform Push {
  uint node_count;
  float omega;
  float beta;
} pc;

void main() {
  const uint i = globalIndex();
  if (i >= pc.node_count) return;
  const vec3 res = r[i].xyz;
  const vec3 z = vec3(dot(dinv[3u * i].xyz, res), dot(dinv[3u * i + 1u].xyz, res), dot(dinv[3u * i + 2u].xyz, res));
  vec3 step = pc.omega * z;
  if (pc.beta != 0.0) step = fma(vec3(pc.beta), p[i].xyz, step);
  p[i] = vec4(step, 0.0);
  x[i] = vec4(x[i].xyz + step, 0.0);
}
