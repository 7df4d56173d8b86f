#version 450
// Exclusive prefix sum of uint32 (wrapping), in place, by blocks of WORKGROUP_SIZE * ITEMS elements.
// MODE 0 (scan blocks): each workgroup scans its block and writes the block's total to block_sums.
// MODE 1 (add offsets): adds the scanned block_sums[block] to every element of the block.
// The host (engine/gpu/exclusive_scan.cpp) recurses on block_sums until one block remains.

layout(local_size_x_id = 0) in;
// After the workgroup-size declaration: common.glsl uses gl_WorkGroupSize.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
layout(constant_id = 1) const uint ITEMS = 4;
layout(constant_id = 2) const uint MODE = 0;

layout(std430, binding = 0) buffer Data { uint data[]; };
layout(std430, binding = 1) buffer BlockSums { uint block_sums[]; };
layout(push_constant) uniform Push { uint count; } pc;

shared uint partial[gl_WorkGroupSize.x];

void main() {
  const uint block = flatWorkgroupIndex();
  const uint lane = gl_LocalInvocationID.x;
  const uint base = block * gl_WorkGroupSize.x * ITEMS + lane * ITEMS;
  if (MODE == 1) {
    const uint offset = block_sums[block];
    for (uint k = 0; k < ITEMS; ++k)
      if (base + k < pc.count) data[base + k] += offset;
    return;
  }
  uint values[ITEMS];
  uint sum = 0;
  for (uint k = 0; k < ITEMS; ++k) {
    values[k] = base + k < pc.count ? data[base + k] : 0u;
    sum += values[k];
  }
  // Hillis-Steele inclusive scan of the per-thread sums in shared memory.
  partial[lane] = sum;
  barrier();
  for (uint stride = 1; stride < gl_WorkGroupSize.x; stride <<= 1) {
    uint add = lane >= stride ? partial[lane - stride] : 0u;
    barrier();
    partial[lane] += add;
    barrier();
  }
  uint running = partial[lane] - sum;  // exclusive prefix of this thread's items
  for (uint k = 0; k < ITEMS; ++k) {
    if (base + k < pc.count) data[base + k] = running;
    running += values[k];
  }
  if (lane == gl_WorkGroupSize.x - 1) block_sums[block] = partial[lane];
}
