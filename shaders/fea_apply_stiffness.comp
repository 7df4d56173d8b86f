#version 450
// Matrix-free y = A x (or y = b - A x) of one level of the voxel FEA, node-centric gather: one
// invocation per node of a list. The node's up to 27 coupled neighbours are read once (one vec4 each,
// fixed components zeroed by the record's free bits), then
//   general path: for each of its 8 local corners c, the element there contributes K_e[3c..3c+2, :]
//                 times the element's 24 values (6 vec4 dots per row);
//   uniform path (finest level, push constant `uniform` = 1, nodes whose 8 elements all exist with one
//                 scale s): y = s sum_t S_t x_t, S_t = the sum of K's 3x3 blocks coupling the node to
//                 neighbour t (243 multiply-adds instead of 576).
//   A = M K M + (I - M): on fixed DOFs y = x (residual: b - x), elsewhere fixed x count as 0.
// Modes (specialization constants 1, 2): COARSE = 0: K_e = s_e K, K and S_t given as specialization
// constants 3.. (compile-time constants for the driver: lavapipe loads a buffer value once per
// invocation even at a constant address, which made K's 144 vec4 loads 3/4 of the run time), s_e in
// the corner words; COARSE = 1: K_e per element (binding 2: 144 vec4 per element, row-major 24x24),
// element indices in the corner words. RESIDUAL = 1 writes b - A x.
// The corner loop and the dot products are spelled out by macros so every index is a literal.
// Twin of the native kernels in engine/fea/stiffness_kernels.cpp (fp32 both; not bit-identical: sums
// run in another order). Layout: docs/fea-kernels.md.

layout(local_size_x_id = 0) in;
layout(constant_id = 1) const uint COARSE = 0u;
layout(constant_id = 2) const uint RESIDUAL = 0u;
// After the workgroup-size declaration: common.glsl uses gl_WorkGroupSize.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

const uint NONE = 0xFFFFFFFFu;

// ---- The finest level's matrices as specialization constants ----
// K (row-major 24x24): constant 3 + 24 row + col; KV<c>_<a>_<q> = columns 4q..4q+3 of row 3c + a.
#define DECLK(c, a, q)                                                                           \
  layout(constant_id = 3 + 24 * (3 * c + a) + 4 * q) const float K##c##_##a##_##q##_0 = 0.0;     \
  layout(constant_id = 4 + 24 * (3 * c + a) + 4 * q) const float K##c##_##a##_##q##_1 = 0.0;     \
  layout(constant_id = 5 + 24 * (3 * c + a) + 4 * q) const float K##c##_##a##_##q##_2 = 0.0;     \
  layout(constant_id = 6 + 24 * (3 * c + a) + 4 * q) const float K##c##_##a##_##q##_3 = 0.0;     \
  const vec4 KV##c##_##a##_##q = vec4(K##c##_##a##_##q##_0, K##c##_##a##_##q##_1, K##c##_##a##_##q##_2, K##c##_##a##_##q##_3);
#define DECLK_ROW(c, a) DECLK(c, a, 0) DECLK(c, a, 1) DECLK(c, a, 2) DECLK(c, a, 3) DECLK(c, a, 4) DECLK(c, a, 5)
#define DECLK_CORNER(c) DECLK_ROW(c, 0) DECLK_ROW(c, 1) DECLK_ROW(c, 2)
DECLK_CORNER(0) DECLK_CORNER(1) DECLK_CORNER(2) DECLK_CORNER(3)
DECLK_CORNER(4) DECLK_CORNER(5) DECLK_CORNER(6) DECLK_CORNER(7)
// S_t (3x3 per neighbour t): constant 579 + 9 t + 3 a + b; SV<t>_<a> = row a.
#define DECLS(t, a)                                                                              \
  layout(constant_id = 579 + 9 * t + 3 * a) const float S##t##_##a##_0 = 0.0;                    \
  layout(constant_id = 580 + 9 * t + 3 * a) const float S##t##_##a##_1 = 0.0;                    \
  layout(constant_id = 581 + 9 * t + 3 * a) const float S##t##_##a##_2 = 0.0;                    \
  const vec3 SV##t##_##a = vec3(S##t##_##a##_0, S##t##_##a##_1, S##t##_##a##_2);
#define DECLS_T(t) DECLS(t, 0) DECLS(t, 1) DECLS(t, 2)
DECLS_T(0) DECLS_T(1) DECLS_T(2) DECLS_T(3) DECLS_T(4) DECLS_T(5) DECLS_T(6) DECLS_T(7) DECLS_T(8)
DECLS_T(9) DECLS_T(10) DECLS_T(11) DECLS_T(12) DECLS_T(13) DECLS_T(14) DECLS_T(15) DECLS_T(16) DECLS_T(17)
DECLS_T(18) DECLS_T(19) DECLS_T(20) DECLS_T(21) DECLS_T(22) DECLS_T(23) DECLS_T(24) DECLS_T(25) DECLS_T(26)

// Per node 8 uvec4: words 0..26 the node of neighbour t (offset (t % 3 - 1, t / 3 % 3 - 1, t / 9 - 1);
// NONE where no element couples them), words 27..29 bits "component b of neighbour t is free"
// (bit 3 (t % 10) + b of word 27 + t / 10), word 30 the node's own fixed bits, word 31 unused.
layout(std430, binding = 0) readonly buffer Records { uvec4 records[]; };
// Per node 2 uvec4: per local corner c the element's scale (float bits, 0 = no element; finest) or
// the element index (NONE = no element; coarse).
layout(std430, binding = 1) readonly buffer Corners { uvec4 corners[]; };
layout(std430, binding = 2) readonly buffer Matrices { vec4 kmat[]; };  // coarse; unused when finest
layout(std430, binding = 3) readonly buffer X { vec4 x[]; };  // window from node pc.x_base
layout(std430, binding = 4) readonly buffer B { vec4 b[]; };  // residual mode: window from pc.node_begin
layout(std430, binding = 5) writeonly buffer Y { vec4 y[]; }; // window from pc.node_begin
layout(std430, binding = 6) readonly buffer Nodes { uint nodes[]; };  // the nodes to process (absolute)
layout(push_constant) uniform Push {
  uint node_begin;    // first node of this range; bindings 0, 1, 4, 5 start there
  uint node_count;    // entries of `nodes` to process
  uint x_base;        // first node of binding 3
  uint element_base;  // first element of binding 2 (coarse)
  uint list_begin;    // first entry of `nodes`
  uint uniform_path;  // 1: every listed node has 8 elements of one scale (finest)
} pc;

// Neighbour index of corner d of the element at local corner c.
uint neighbor(uint c, uint d) {
  return ((d & 1u) + 1u - (c & 1u)) + 3u * (((d >> 1u) & 1u) + 1u - ((c >> 1u) & 1u)) +
         9u * (((d >> 2u) & 1u) + 1u - ((c >> 2u) & 1u));
}

void main() {
  const uint i = globalIndex();
  if (i >= pc.node_count) return;
  const uint n = nodes[pc.list_begin + i];
  const uint r = n - pc.node_begin;
  uvec4 rec[8];
  for (uint q = 0u; q < 8u; ++q) rec[q] = records[8u * r + q];

  vec3 xn[27];
  for (uint t = 0u; t < 27u; ++t) {
    const uint m = rec[t >> 2u][t & 3u];
    const uint w = 27u + t / 10u;
    const uint free_bits = (rec[w >> 2u][w & 3u] >> (3u * (t % 10u))) & 7u;
    // A missing neighbour has no free bits: read any valid entry and zero it.
    const vec3 v = x[m == NONE ? 0u : m - pc.x_base].xyz;
    xn[t] = mix(vec3(0.0), v, bvec3((free_bits & 1u) != 0u, (free_bits & 2u) != 0u, (free_bits & 4u) != 0u));
  }

  const uvec4 cw0 = corners[2u * r];
  const uvec4 cw1 = corners[2u * r + 1u];
  vec3 acc = vec3(0.0);
  if (COARSE == 0u && pc.uniform_path != 0u) {
#define TERM(t) acc += vec3(dot(SV##t##_0, xn[t]), dot(SV##t##_1, xn[t]), dot(SV##t##_2, xn[t]));
    TERM(0) TERM(1) TERM(2) TERM(3) TERM(4) TERM(5) TERM(6) TERM(7) TERM(8)
    TERM(9) TERM(10) TERM(11) TERM(12) TERM(13) TERM(14) TERM(15) TERM(16) TERM(17)
    TERM(18) TERM(19) TERM(20) TERM(21) TERM(22) TERM(23) TERM(24) TERM(25) TERM(26)
#undef TERM
    acc *= uintBitsToFloat(cw0.x);
  } else {
    // Row a of corner c's block row times the element's 24 values, as 6 vec4 dots:
    // (d0.xyz, d1.x), (d1.yz, d2.xy), (d2.z, d3.xyz), (d4.xyz, d5.x), (d5.yz, d6.xy), (d6.z, d7.xyz).
#define XV(c, d) xn[neighbor(uint(c), uint(d))]
#define KV(c, a, q) (COARSE != 0u ? kmat[base + (3u * uint(c) + uint(a)) * 6u + uint(q)] : KV##c##_##a##_##q)
#define ROW(c, a)                                                                                         \
  (dot(KV(c, a, 0), vec4(XV(c, 0), XV(c, 1).x)) + dot(KV(c, a, 1), vec4(XV(c, 1).yz, XV(c, 2).xy)) +      \
   dot(KV(c, a, 2), vec4(XV(c, 2).z, XV(c, 3))) + dot(KV(c, a, 3), vec4(XV(c, 4), XV(c, 5).x)) +           \
   dot(KV(c, a, 4), vec4(XV(c, 5).yz, XV(c, 6).xy)) + dot(KV(c, a, 5), vec4(XV(c, 6).z, XV(c, 7))))
#define CORNER(c, word)                                                                                   \
  if (COARSE != 0u ? word != NONE : word != 0u) {                                                         \
    const uint base = COARSE != 0u ? (word - pc.element_base) * 144u : 0u;                                \
    const vec3 t = vec3(ROW(c, 0), ROW(c, 1), ROW(c, 2));                                                 \
    if (COARSE != 0u) acc += t;                                                                           \
    else acc = fma(vec3(uintBitsToFloat(word)), t, acc);                                                  \
  }
    CORNER(0, cw0.x) CORNER(1, cw0.y) CORNER(2, cw0.z) CORNER(3, cw0.w)
    CORNER(4, cw1.x) CORNER(5, cw1.y) CORNER(6, cw1.z) CORNER(7, cw1.w)
#undef CORNER
#undef ROW
#undef KV
#undef XV
  }

  const uint fixed_bits = rec[7].z;
  const vec3 own = x[n - pc.x_base].xyz;
  vec3 result = mix(acc, own, bvec3((fixed_bits & 1u) != 0u, (fixed_bits & 2u) != 0u, (fixed_bits & 4u) != 0u));
  if (RESIDUAL != 0u) result = b[r].xyz - result;
  y[r] = vec4(result, 0.0);
}
