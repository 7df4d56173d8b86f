#version 450
// Restricted Voronoi diagram, the per-triangle clipping and integration kernel (outer layer, the
// consistently-fitting paper's section 4.1): one thread per (triangle, candidate site) pair clips the
// triangle by the bisector planes of that site with every other candidate of the triangle
// (Sutherland-Hodgman, keeping 2 (x - s) . (s_j - s) <= |s_j - s|^2) and integrates the density,
// linear over the triangle, exactly over the fan of the clipped polygon: area, mass, first moment
// about the site, and the integral of rho |x - s|^2.
//
// Twin of detail::clipAndIntegrate in engine/outer/restricted_voronoi.cpp (double there, float here,
// in coordinates relative to the site). Triangles with more candidates than MAX_CANDIDATES are left
// to the native code (their entries are zero here); the host sums the pairs per site in double.

layout(local_size_x_id = 0) in;
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

const uint MAX_VERTICES = 16;
const uint MAX_CANDIDATES = MAX_VERTICES - 2;

layout(std430, binding = 0) readonly buffer Corners { vec4 corners[]; };      // #F x 3: (x, y, z, rho)
layout(std430, binding = 1) readonly buffer PairFace { uint pair_face[]; };   // #pairs
layout(std430, binding = 2) readonly buffer Offsets { uint offsets[]; };      // #F + 1: CSR of the candidates
layout(std430, binding = 3) readonly buffer PairSite { uint pair_site[]; };   // #pairs, ascending per face
layout(std430, binding = 4) readonly buffer Sites { vec4 sites[]; };          // (x, y, z, 0)
layout(std430, binding = 5) writeonly buffer Pieces { vec4 pieces[]; };       // #pairs x 2

layout(push_constant) uniform Push {
  uint pair_count;
} pc;

void main() {
  const uint p = globalIndex();
  if (p >= pc.pair_count) return;
  const uint f = pair_face[p];
  const uint begin = offsets[f], end = offsets[f + 1];
  vec4 integrals0 = vec4(0.0);  // area, mass, moment.xy
  vec4 integrals1 = vec4(0.0);  // moment.z, energy, 0, 0
  if (end - begin <= MAX_CANDIDATES) {
    const vec3 s = sites[pair_site[p]].xyz;
    vec3 P[MAX_VERTICES];
    float R[MAX_VERTICES];
    vec3 Q[MAX_VERTICES];
    float RQ[MAX_VERTICES];
    float value[MAX_VERTICES];
    uint n = 3;
    for (uint c = 0; c < 3; ++c) {
      const vec4 corner = corners[3 * f + c];
      P[c] = corner.xyz - s;
      R[c] = corner.w;
    }
    for (uint m = begin; m < end && n >= 3; ++m) {
      if (m == p) continue;
      const vec3 d = sites[pair_site[m]].xyz - s;
      const float dd = dot(d, d);
      if (dd == 0.0) continue;
      bool any_out = false;
      for (uint i = 0; i < n; ++i) {
        value[i] = 2.0 * dot(P[i], d) - dd;
        any_out = any_out || value[i] > 0.0;
      }
      if (!any_out) continue;
      uint k = 0;
      for (uint i = 0; i < n; ++i) {
        const uint j = (i + 1 == n) ? 0 : i + 1;
        const float fp = value[i], fq = value[j];
        if (fp <= 0.0) {
          if (k < MAX_VERTICES) { Q[k] = P[i]; RQ[k] = R[i]; ++k; }
          if (fq > 0.0 && fp < 0.0 && k < MAX_VERTICES) {
            const float u = fp / (fp - fq);
            Q[k] = P[i] + u * (P[j] - P[i]);
            RQ[k] = R[i] + u * (R[j] - R[i]);
            ++k;
          }
        } else if (fq < 0.0 && k < MAX_VERTICES) {
          const float u = fp / (fp - fq);
          Q[k] = P[i] + u * (P[j] - P[i]);
          RQ[k] = R[i] + u * (R[j] - R[i]);
          ++k;
        }
      }
      n = k;
      for (uint i = 0; i < n; ++i) { P[i] = Q[i]; R[i] = RQ[i]; }
    }
    if (n >= 3) {
      float area = 0.0, mass = 0.0, energy = 0.0;
      vec3 moment = vec3(0.0);
      for (uint i = 1; i + 1 < n; ++i) {
        const vec3 q[3] = vec3[3](P[0], P[i], P[i + 1]);
        const float r[3] = float[3](R[0], R[i], R[i + 1]);
        const float a = 0.5 * length(cross(q[1] - q[0], q[2] - q[0]));
        const float sum_r = r[0] + r[1] + r[2];
        area += a;
        mass += a * sum_r / 3.0;
        moment += a / 12.0 * ((sum_r + r[0]) * q[0] + (sum_r + r[1]) * q[1] + (sum_r + r[2]) * q[2]);
        float e = 0.0;
        for (int x = 0; x < 3; ++x)
          for (int y = 0; y < 3; ++y)
            for (int z = 0; z < 3; ++z) {
              const float w = (x == y && y == z) ? 6.0 : ((x == y || y == z || x == z) ? 2.0 : 1.0);
              e += r[x] * w * dot(q[y], q[z]);
            }
        energy += a / 60.0 * e;
      }
      integrals0 = vec4(area, mass, moment.x, moment.y);
      integrals1 = vec4(moment.z, energy, 0.0, 0.0);
    }
  }
  pieces[2 * p] = integrals0;
  pieces[2 * p + 1] = integrals1;
}
