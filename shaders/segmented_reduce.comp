#version 450
// Per-label sums of vec4 values, deterministic and exact: every value is converted to 64-bit fixed
// point (value * 2^k, k chosen by the host so that no sum can overflow) and added with integer
// atomics, which commute; the result is the same bit for bit whatever the order of the additions,
// and identical to the native C++ reference. 64-bit adds are done as two 32-bit atomics with an
// explicit carry, because 64-bit buffer atomics are optional in Vulkan.
// MODE 0 (range): atomicMax of the IEEE bits of |value| (ordered like the magnitudes for
//   non-negative floats; NaN and Inf compare above every finite value) into max_bits[0].
// MODE 1 (accumulate): sums[label] += fixed(value) for label < segment_count.
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require

layout(local_size_x_id = 0) in;
// After the workgroup-size declaration: common.glsl uses gl_WorkGroupSize.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
layout(constant_id = 1) const uint MODE = 0;

layout(std430, binding = 0) readonly buffer Labels { uint labels[]; };
layout(std430, binding = 1) readonly buffer Values { vec4 values[]; };
layout(std430, binding = 2) buffer Sums { uint sums[]; };  // per segment: 4 x (low word, high word)
layout(push_constant) uniform Push {
  uint count;
  uint segment_count;
  float scale;  // 2^k, exact
} pc;

shared uint workgroup_max;

const float kSmallestNormal = 1.17549435e-38;

void main() {
  const uint i = globalIndex();
  if (MODE == 0) {
    if (gl_LocalInvocationID.x == 0) workgroup_max = 0u;
    barrier();
    if (i < pc.count) {
      vec4 v = abs(values[i]);
      uint m = max(max(floatBitsToUint(v.x), floatBitsToUint(v.y)), max(floatBitsToUint(v.z), floatBitsToUint(v.w)));
      if (m < 0x00800000u) m = 0u;  // subnormal magnitudes count as zero, as in the accumulate pass
      atomicMax(workgroup_max, m);
    }
    barrier();
    if (gl_LocalInvocationID.x == 0) atomicMax(sums[0], workgroup_max);
    return;
  }
  if (i >= pc.count) return;
  const uint label = labels[i];
  if (label >= pc.segment_count) return;
  const vec4 v = values[i];
  for (uint c = 0; c < 4; ++c) {
    // Subnormal inputs count as zero on both backends (GPUs may flush them).
    float x = abs(v[c]) < kSmallestNormal ? 0.0 : v[c];
    int64_t q = int64_t(x * pc.scale);  // exact product (power of two), truncated toward zero
    uint64_t u = uint64_t(q);
    uint lo = uint(u & 0xFFFFFFFFul);
    uint hi = uint(u >> 32);
    uint slot = label * 8u + c * 2u;
    uint before = atomicAdd(sums[slot], lo);
    uint carry = (before + lo < before) ? 1u : 0u;
    atomicAdd(sums[slot + 1u], hi + carry);
  }
}
