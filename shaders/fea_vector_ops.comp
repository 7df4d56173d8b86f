#version 450
// Vector operations of a conjugate-gradient loop on nodal vectors (one vec4 (x, y, z, 0) per node), one
// invocation per node; OP (specialization constant 1) picks the operation:
//   0 axpy:            out = a in0 + out
//   1 xpay:            out = in0 + a out
//   2 block multiply:  out = B in1, B = 3 vec4 rows per node in in0 (e.g. the inverse diagonal blocks)
//   3 dot:             out[partial_base + workgroup] = sum over the workgroup's nodes of dot(in0, in1)
//                      (float, tree in shared memory; the host adds the partials in double)
// Host class FeaVectorOps in engine/fea/stiffness_kernels.cpp; docs/fea-kernels.md.

layout(local_size_x_id = 0) in;
layout(constant_id = 1) const uint OP = 0u;
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

layout(std430, binding = 0) readonly buffer In0 { vec4 in0[]; };
layout(std430, binding = 1) readonly buffer In1 { vec4 in1[]; };
layout(std430, binding = 2) buffer Out { vec4 outv[]; };
layout(push_constant) uniform Push {
  uint node_count;
  float a;
  uint partial_base;
} pc;

shared float partial[gl_WorkGroupSize.x];

void main() {
  const uint i = globalIndex();
  if (OP == 3u) {
    const uint l = gl_LocalInvocationID.x;
    partial[l] = i < pc.node_count ? dot(in0[i].xyz, in1[i].xyz) : 0.0;
    barrier();
    for (uint s = gl_WorkGroupSize.x / 2u; s > 0u; s >>= 1u) {
      if (l < s) partial[l] += partial[l + s];
      barrier();
    }
    if (l == 0u) outv[pc.partial_base + flatWorkgroupIndex()] = vec4(partial[0], 0.0, 0.0, 0.0);
    return;
  }
  if (i >= pc.node_count) return;
  if (OP == 0u) {
    outv[i] = vec4(fma(vec3(pc.a), in0[i].xyz, outv[i].xyz), 0.0);
  } else if (OP == 1u) {
    outv[i] = vec4(fma(vec3(pc.a), outv[i].xyz, in0[i].xyz), 0.0);
  } else {
    const vec3 v = in1[i].xyz;
    outv[i] = vec4(dot(in0[3u * i].xyz, v), dot(in0[3u * i + 1u].xyz, v), dot(in0[3u * i + 2u].xyz, v), 0.0);
  }
}
