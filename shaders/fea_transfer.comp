#version 450
// Grid transfers of the voxel FEA's multigrid cycle on nodal vectors (one vec4 (x, y, z, 0) per node),
// one invocation per destination node, a gather over its CSR row (no atomics). MODE (specialization
// constant 1):
//   0 restriction:       dst[m] = M_c sum_k w_k M_f src[node_k]   (b_c = P~^T r_f: the CSR by coarse node
//                        m of the transpose of the prolongation; src = the fine residual, src_mask = the
//                        fine fixed bits, dst_mask = the coarse ones)
//   1 prolongation-add:  dst[n] += M_f sum_k w_k src[node_k]     (x_f += P~ x_c: the CSR by fine node n;
//                        src = the coarse correction, dst_mask = the fine fixed bits; src_mask unused)
// M = zero the fixed components (mask bit d = component d held). The weight is the same for x, y, z.
// Arrays are bound in windows (node ranges below maxStorageBufferRange): per destination node from
// pc.node_begin, CSR entries from pc.entry_base, source nodes from pc.src_base.
// Host class FeaTransfer (engine/fea/fea_transfer.cpp, with the native twin); docs/fea-kernels.md.

layout(local_size_x_id = 0) in;
layout(constant_id = 1) const uint MODE = 0u;
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

layout(std430, binding = 0) readonly buffer Offsets { uint offsets[]; };   // node_count + 1, absolute entries
layout(std430, binding = 1) readonly buffer Nodes { uint nodes[]; };       // absolute source nodes
layout(std430, binding = 2) readonly buffer Weights { float weights[]; };
layout(std430, binding = 3) readonly buffer Src { vec4 src[]; };
layout(std430, binding = 4) readonly buffer SrcMask { uint src_mask[]; };
layout(std430, binding = 5) readonly buffer DstMask { uint dst_mask[]; };
layout(std430, binding = 6) buffer Dst { vec4 dst[]; };
layout(push_constant) uniform Push {
  uint node_begin;  // first destination node of this range (bindings 0, 5, 6 start there)
  uint node_count;
  uint entry_base;  // first CSR entry of bindings 1, 2
  uint src_base;    // first source node of bindings 3, 4
} pc;

vec3 freeOf(uint bits) { return vec3((bits & 1u) == 0u, (bits & 2u) == 0u, (bits & 4u) == 0u); }

void main() {
  const uint i = globalIndex();
  if (i >= pc.node_count) return;
  vec3 s = vec3(0.0);
  const uint k1 = offsets[i + 1u] - pc.entry_base;
  for (uint k = offsets[i] - pc.entry_base; k < k1; ++k) {
    const uint m = nodes[k] - pc.src_base;
    vec3 v = src[m].xyz;
    if (MODE == 0u) v *= freeOf(src_mask[m]);
    s = fma(vec3(weights[k]), v, s);
  }
  s *= freeOf(dst_mask[i]);
  if (MODE == 0u)
    dst[i] = vec4(s, 0.0);
  else
    dst[i] = vec4(dst[i].xyz + s, 0.0);
}
