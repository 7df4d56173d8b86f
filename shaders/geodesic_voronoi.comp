#version 450
// Multi-source geodesic distances with nearest-source labels: one Jacobi sweep of the fast iterative
// method (KIND 0, one thread per vertex) or the per-face labels of a converged state (KIND 1, one
// thread per face). Twin of the float kernels in engine/pattern/geodesic_voronoi.cpp: the same
// operations in the same order, every intermediate `precise` so that no a * b + c becomes an FMA
// (the native side is compiled with fp-contract off), so both backends round alike.
//
// A vertex state is its best two (distance, label) pairs with distinct labels, ordered by distance
// then label; an empty slot is (+inf, NO_LABEL). Triangle corner i of face f (vertex c = v_i,
// a = v_{i+1}, b = v_{i+2}) comes unfolded: a = (0, 0), b = (e, 0), c = (cx, cy) with cy >= 0,
// centroid (gx, gy).

layout(local_size_x_id = 0) in;
// After the workgroup-size declaration: common.glsl uses gl_WorkGroupSize.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
layout(constant_id = 1) const uint KIND = 0;

const uint NO_LABEL = 0xFFFFFFFFu;

struct VertexState {
  float d1;
  float d2;
  uint l1;
  uint l2;
};
struct FaceResult {
  float distance;
  uint label;
};

// CSR over the vertices: each corner at c as (a, b, bits of |ac|, bits of |bc|) and (e, 1/e or 0, cx, cy).
layout(std430, binding = 0) readonly buffer CornerOffsets { uint corner_offsets[]; };
layout(std430, binding = 1) readonly buffer CornerEnds { uvec4 corner_ends[]; };
layout(std430, binding = 2) readonly buffer CornerFrame { vec4 corner_frame[]; };
layout(std430, binding = 3) readonly buffer NeighborOffsets { uint neighbor_offsets[]; };
layout(std430, binding = 4) readonly buffer Neighbors { uint neighbors[]; };
layout(std430, binding = 5) readonly buffer Triangles { uvec4 triangles[]; };
layout(std430, binding = 6) readonly buffer FaceFrame { vec4 face_frame[]; };  // 3 per face: (e, 1/e or 0, gx, gy)
layout(std430, binding = 7) readonly buffer CentroidRadius { vec4 centroid_radius[]; };  // per face |v_i g|
layout(std430, binding = 8) readonly buffer StateIn { VertexState state_in[]; };
layout(std430, binding = 9) writeonly buffer StateOut { VertexState state_out[]; };
layout(std430, binding = 10) readonly buffer ChangedIn { uint changed_in[]; };
layout(std430, binding = 11) writeonly buffer ChangedOut { uint changed_out[]; };
layout(std430, binding = 12) buffer Counters { uint changed_count[]; };
layout(std430, binding = 13) writeonly buffer FaceOut { FaceResult face_out[]; };
layout(push_constant) uniform Push {
  uint vertex_count;
  uint face_count;
  uint wave;  // 1 = plane-wave updates, 0 = point-source updates
  uint slot;  // the changed counter of this sweep
  float tolerance;
} pc;

float infinity() { return uintBitsToFloat(0x7F800000u); }

bool precedes(float d, uint l, float d_ref, uint l_ref) { return d < d_ref || (d == d_ref && l < l_ref); }

void insertPair(inout VertexState s, float d, uint l) {
  if (l == NO_LABEL || !(d < infinity())) return;
  if (l == s.l1) {
    if (d < s.d1) s.d1 = d;
    return;
  }
  if (l == s.l2) {
    if (d < s.d2) {
      s.d2 = d;
      if (precedes(s.d2, s.l2, s.d1, s.l1)) {
        float td = s.d1; s.d1 = s.d2; s.d2 = td;
        uint tl = s.l1; s.l1 = s.l2; s.l2 = tl;
      }
    }
    return;
  }
  if (precedes(d, l, s.d1, s.l1)) {
    s.d2 = s.d1;
    s.l2 = s.l1;
    s.d1 = d;
    s.l1 = l;
  } else if (precedes(d, l, s.d2, s.l2)) {
    s.d2 = d;
    s.l2 = l;
  }
}

float distanceOf(VertexState s, uint l) { return l == s.l1 ? s.d1 : (l == s.l2 ? s.d2 : infinity()); }

// Virtual source S at da from a and db from b, beyond ab; |S p| where S p crosses ab, else edge updates.
float pointUpdate(float da, float db, float e, float inv_e, float px, float py, float lap, float lbp) {
  precise float fallback = min(da + lap, db + lbp);
  if (!(e > 0.0)) return fallback;
  precise float sx = 0.5 * ((da - db) * (da + db) * inv_e + e);
  precise float h2 = (da - sx) * (da + sx);
  if (!(h2 >= 0.0)) return fallback;
  precise float sy = -sqrt(h2);
  precise float depth = py - sy;
  if (!(depth > 0.0)) return fallback;
  precise float cross_x = sx * py - px * sy;
  precise float edge_depth = e * depth;
  if (!(cross_x >= 0.0 && cross_x <= edge_depth)) return fallback;
  precise float dx = px - sx;
  precise float dy = py - sy;
  precise float r = sqrt(dx * dx + dy * dy);
  return min(r, fallback);
}

// Plane wave: unit gradient of the linear interpolant, its characteristic through p crossing ab.
float waveUpdate(float da, float db, float e, float inv_e, float px, float py, float lap, float lbp) {
  precise float fallback = min(da + lap, db + lbp);
  if (!(e > 0.0)) return fallback;
  precise float gx = (db - da) * inv_e;
  precise float gy2 = (1.0 - gx) * (1.0 + gx);
  if (!(gy2 > 0.0)) return fallback;
  precise float gy = sqrt(gy2);
  precise float foot = px * gy - gx * py;
  precise float edge_gy = e * gy;
  if (!(foot >= 0.0 && foot <= edge_gy)) return fallback;
  precise float r = da + gx * px + gy * py;
  return min(r, fallback);
}

float localUpdate(float da, float db, float e, float inv_e, float px, float py, float lap, float lbp) {
  return pc.wave != 0u ? waveUpdate(da, db, e, inv_e, px, py, lap, lbp) : pointUpdate(da, db, e, inv_e, px, py, lap, lbp);
}

// Triangle updates from the triangles whose two other corners both carry l; edge updates only
// where no triangle around c does.
float labelCandidate(uint c, uint l) {
  precise float triangle = infinity();
  precise float edge = infinity();
  bool has_triangle = false;
  for (uint k = corner_offsets[c]; k < corner_offsets[c + 1u]; ++k) {
    const uvec4 ends = corner_ends[k];
    const float da = distanceOf(state_in[ends.x], l);
    const float db = distanceOf(state_in[ends.y], l);
    const float lac = uintBitsToFloat(ends.z);
    const float lbc = uintBitsToFloat(ends.w);
    if (da < infinity() && db < infinity()) {
      const vec4 fr = corner_frame[k];
      triangle = min(triangle, localUpdate(da, db, fr.x, fr.y, fr.z, fr.w, lac, lbc));
      has_triangle = true;
    } else if (da < infinity()) {
      edge = min(edge, da + lac);
    } else if (db < infinity()) {
      edge = min(edge, db + lbc);
    }
  }
  return has_triangle ? triangle : edge;
}

VertexState updateVertex(uint c) {
  const VertexState prev = state_in[c];
  VertexState best = VertexState(infinity(), infinity(), NO_LABEL, NO_LABEL);
  insertPair(best, prev.d1, prev.l1);
  insertPair(best, prev.d2, prev.l2);
  const uint begin = neighbor_offsets[c];
  const uint end = neighbor_offsets[c + 1u];
  for (uint k = begin; k < end; ++k) {
    const VertexState s = state_in[neighbors[k]];
    for (uint j = 0u; j < 2u; ++j) {
      const uint l = j == 0u ? s.l1 : s.l2;
      if (l == NO_LABEL) continue;
      bool seen = false;
      for (uint q = begin; q < k && !seen; ++q) {
        const VertexState o = state_in[neighbors[q]];
        seen = o.l1 == l || o.l2 == l;
      }
      if (seen) continue;
      insertPair(best, labelCandidate(c, l), l);
    }
  }
  return best;
}

void sweepVertex(uint v) {
  bool awake = false;
  for (uint k = neighbor_offsets[v]; k < neighbor_offsets[v + 1u] && !awake; ++k) awake = changed_in[neighbors[k]] != 0u;
  const VertexState before = state_in[v];
  if (!awake) {
    state_out[v] = before;
    changed_out[v] = 0u;
    return;
  }
  const VertexState now = updateVertex(v);
  precise float limit1 = before.d1 - pc.tolerance;
  precise float limit2 = before.d2 - pc.tolerance;
  const bool changed = now.l1 != before.l1 || now.l2 != before.l2 || now.d1 < limit1 || now.d2 < limit2;
  state_out[v] = now;
  changed_out[v] = changed ? 1u : 0u;
  if (changed) atomicAdd(changed_count[pc.slot], 1u);
}

float faceLabelDistance(uint f, uint l, uvec4 t) {
  const vec4 r = centroid_radius[f];
  const float d[3] = float[3](distanceOf(state_in[t.x], l), distanceOf(state_in[t.y], l), distanceOf(state_in[t.z], l));
  const float radius[3] = float[3](r.x, r.y, r.z);
  precise float triangle = infinity();
  precise float edge = infinity();
  bool has_triangle = false;
  for (uint i = 0u; i < 3u; ++i) {
    const uint a = (i + 1u) % 3u;
    const uint b = (i + 2u) % 3u;
    if (d[a] < infinity() && d[b] < infinity()) {
      const vec4 fr = face_frame[3u * f + i];
      triangle = min(triangle, localUpdate(d[a], d[b], fr.x, fr.y, fr.z, fr.w, radius[a], radius[b]));
      has_triangle = true;
    }
    if (d[i] < infinity()) edge = min(edge, d[i] + radius[i]);
  }
  return has_triangle ? triangle : edge;
}

void labelFace(uint f) {
  const uvec4 t = triangles[f];
  const VertexState s[3] = VertexState[3](state_in[t.x], state_in[t.y], state_in[t.z]);
  FaceResult best = FaceResult(infinity(), NO_LABEL);
  for (uint k = 0u; k < 6u; ++k) {
    const uint l = (k & 1u) == 0u ? s[k / 2u].l1 : s[k / 2u].l2;
    if (l == NO_LABEL) continue;
    bool seen = false;
    for (uint q = 0u; q < k && !seen; ++q) seen = ((q & 1u) == 0u ? s[q / 2u].l1 : s[q / 2u].l2) == l;
    if (seen) continue;
    const float d = faceLabelDistance(f, l, t);
    if (d < infinity() && precedes(d, l, best.distance, best.label)) best = FaceResult(d, l);
  }
  face_out[f] = best;
}

void main() {
  const uint i = globalIndex();
  if (KIND == 0u) {
    if (i < pc.vertex_count) sweepVertex(i);
  } else {
    if (i < pc.face_count) labelFace(i);
  }
}
