#version 450
// Stream compaction, stable: out[k] = (HAS_VALUES ? values[i] : i) for the k-th index i, in increasing
// order, whose flag is non-zero.
// MODE 0 (mark): positions[i] = flags[i] != 0 ? 1 : 0. The host then runs exclusive_scan on positions.
// MODE 1 (scatter): out[positions[i]] = value for each flagged i.

layout(local_size_x_id = 0) in;
// After the workgroup-size declaration: common.glsl uses gl_WorkGroupSize.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
layout(constant_id = 1) const uint MODE = 0;
layout(constant_id = 2) const uint HAS_VALUES = 0;

layout(std430, binding = 0) readonly buffer Flags { uint flags[]; };
layout(std430, binding = 1) buffer Positions { uint positions[]; };
layout(std430, binding = 2) readonly buffer Values { uint values[]; };
layout(std430, binding = 3) writeonly buffer Out { uint compacted[]; };
layout(push_constant) uniform Push { uint count; } pc;

void main() {
  const uint i = globalIndex();
  if (i >= pc.count) return;
  if (MODE == 0) {
    positions[i] = flags[i] != 0u ? 1u : 0u;
  } else if (flags[i] != 0u) {
    compacted[positions[i]] = HAS_VALUES != 0 ? values[i] : i;
  }
}
