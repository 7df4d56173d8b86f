#version 450
// Energy-driven reassignment (step 2 of the modified Lloyd method): one thread per face of one colour
// class; each face on a cell boundary evaluates moving to the cell of each edge-neighbour, takes the
// most negative change of E = E_P + lambda E_T below the threshold and applies it (face_cell, d2, the
// cut flags of its edges and the cut counts of the faces within r of those edges). Faces of one class
// never read or write each other's state (engine/pattern/energy_reassignment.cpp builds the classes),
// so a dispatch equals a sequential sweep over its class.
//
// Twin of the native kernel in engine/pattern/energy_reassignment.cpp: the same float operations in
// the same order, every intermediate `precise` so that no a * b + c becomes an FMA (the native side
// is compiled with fp-contract off), so both backends round alike. Float constants that are not
// exact in decimal come from the host through push constants.

layout(local_size_x_id = 0) in;
// After the workgroup-size declaration: common.glsl uses gl_WorkGroupSize.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

const uint NONE = 0xFFFFFFFFu;

// Per face: corners, its edges (NONE where missing), the faces across them (NONE at the surface's
// boundary or a non-manifold edge), rho A and A as float, and the centroid (mm).
struct Face {
  uint vertex[3];
  float rho_area;
  uint edge[3];
  float unused0;
  uint neighbor[3];
  float area;
  float center[3];
  float unused1;
};
// A vertex's best two (distance, label) pairs from the geodesic Voronoi field.
struct VertexLabels {
  float d1;
  float d2;
  uint l1;
  uint l2;
};

layout(std430, binding = 0) readonly buffer Faces { Face faces[]; };
layout(std430, binding = 1) readonly buffer EdgeFaceOffsets { uint edge_face_offsets[]; };  // CSR: faces on each edge
layout(std430, binding = 2) readonly buffer EdgeFaces { uint edge_faces[]; };
layout(std430, binding = 3) readonly buffer RangeOffsets { uint range_offsets[]; };  // CSR: faces within r of each edge
layout(std430, binding = 4) readonly buffer RangeFaces { uint range_faces[]; };      // ascending per edge
layout(std430, binding = 5) readonly buffer CArea { float c_area[]; };             // per face C A
layout(std430, binding = 6) readonly buffer ClassFaces { uint class_faces[]; };      // by colour, ascending
layout(std430, binding = 7) readonly buffer Vertices { VertexLabels vertices[]; };
layout(std430, binding = 8) readonly buffer Generators { vec4 generators[]; };
layout(std430, binding = 9) buffer FaceCell { uint face_cell[]; };
layout(std430, binding = 10) buffer Distance2 { float d2[]; };
layout(std430, binding = 11) buffer Cut { uint cut[]; };  // per edge, 0 or 1
layout(std430, binding = 12) buffer CutCount { uint cut_count[]; };
layout(std430, binding = 13) buffer Moves { uint moves[]; };  // one counter per pass of the submit
layout(push_constant) uniform Push {
  uint class_begin;       // first entry of this class in class_faces
  uint class_size;
  uint slot;              // the moves counter of this pass
  float lambda;
  float move_threshold;   // 1e-12
  float one_third;        // 1 / 3 rounded to float
  uint min_owned;         // a move that raises E_P needs j to own this many of f's edge-neighbours
} pc;

uint cellWith(uint h, uint f, uint j) { return h == f ? j : face_cell[h]; }

// Edge e is cut (a cell boundary) once f belongs to cell j: its faces lie in different cells, or it
// is an edge of the surface's own boundary.
bool isCutWith(uint e, uint f, uint j) {
  const uint begin = edge_face_offsets[e];
  const uint end = edge_face_offsets[e + 1u];
  if (end - begin < 2u) return true;
  const uint first = cellWith(edge_faces[begin], f, j);
  for (uint k = begin + 1u; k < end; ++k)
    if (cellWith(edge_faces[k], f, j) != first) return true;
  return false;
}

// Squared distance from the centroid to generator j: the mean of the corners' distances to j where
// j is in their best two, else the straight line.
float faceDistance2(Face face, uint j) {
  precise float sum = 0.0;
  uint n = 0u;
  for (uint k = 0u; k < 3u; ++k) {
    const VertexLabels s = vertices[face.vertex[k]];
    if (s.l1 == j) {
      sum = sum + s.d1;
      ++n;
    } else if (s.l2 == j) {
      sum = sum + s.d2;
      ++n;
    }
  }
  if (n > 0u) {
    precise float d = n == 1u ? sum : (n == 2u ? sum * 0.5 : sum * pc.one_third);
    precise float dd = d * d;
    return dd;
  }
  const vec4 g = generators[j];
  precise float dx = face.center[0] - g.x;
  precise float dy = face.center[1] - g.y;
  precise float dz = face.center[2] - g.z;
  precise float r2 = dx * dx + dy * dy + dz * dz;
  return r2;
}

// The change of the band integral of C A if f joins cell j: the edges of f whose cut flag changes
// change the cut count of the faces within r of them (a three-way merge of their ascending lists,
// so each face is visited once, in ascending order); a face whose count goes 0 -> > 0 enters the
// band (+C A), > 0 -> 0 leaves it (-C A).
float bandChange(Face face, uint f, uint j) {
  int change[3];
  uint p[3];
  uint stop[3];
  for (uint k = 0u; k < 3u; ++k) {
    const uint e = face.edge[k];
    change[k] = 0;
    p[k] = 0u;
    stop[k] = 0u;
    if (e != NONE) {
      change[k] = (isCutWith(e, f, j) ? 1 : 0) - int(cut[e]);
      if (change[k] != 0) {
        p[k] = range_offsets[e];
        stop[k] = range_offsets[e + 1u];
      }
    }
  }
  precise float delta = 0.0;
  const uint changed = (change[0] != 0 ? 1u : 0u) + (change[1] != 0 ? 1u : 0u) + (change[2] != 0 ? 1u : 0u);
  if (changed == 1u) {  // the common case: one list, no merge (the same faces in the same order)
    const uint k = change[0] != 0 ? 0u : (change[1] != 0 ? 1u : 2u);
    for (uint q = p[k]; q < stop[k]; ++q) {
      const uint g = range_faces[q];
      const uint count = cut_count[g];
      const bool before = count > 0u;
      const bool after = int(count) + change[k] > 0;
      if (before != after) delta = after ? delta + c_area[g] : delta - c_area[g];
    }
    return delta;
  }
  for (;;) {
    uint g = NONE;
    for (uint k = 0u; k < 3u; ++k)
      if (p[k] < stop[k]) g = min(g, range_faces[p[k]]);
    if (g == NONE) break;
    int dc = 0;
    for (uint k = 0u; k < 3u; ++k)
      if (p[k] < stop[k] && range_faces[p[k]] == g) {
        dc += change[k];
        ++p[k];
      }
    const uint count = cut_count[g];
    const bool before = count > 0u;
    const bool after = int(count) + dc > 0;
    if (before != after) delta = after ? delta + c_area[g] : delta - c_area[g];
  }
  return delta;
}

void main() {
  const uint i = globalIndex();
  if (i >= pc.class_size) return;
  const uint f = class_faces[pc.class_begin + i];
  const Face face = faces[f];
  const uint own = face_cell[f];
  uint candidates[3];
  uint nc = 0u;
  for (uint k = 0u; k < 3u; ++k) {
    const uint g = face.neighbor[k];
    if (g == NONE) continue;
    const uint j = face_cell[g];
    if (j == own) continue;
    bool seen = false;
    for (uint q = 0u; q < nc; ++q) seen = seen || candidates[q] == j;
    if (!seen) candidates[nc++] = j;
  }
  if (nc == 0u) return;
  const float d2_own = d2[f];
  precise float best_delta = -pc.move_threshold * max(1.0, d2_own) * face.area;
  uint best = NONE;
  float best_d2 = 0.0;
  for (uint c = 0u; c < nc; ++c) {
    const uint j = candidates[c];
    const float dj2 = faceDistance2(face, j);
    precise float delta = face.rho_area * (dj2 - d2_own);
    uint owned = 0u;
    for (uint k = 0u; k < 3u; ++k) owned += face.neighbor[k] != NONE && face_cell[face.neighbor[k]] == j ? 1u : 0u;
    if (delta > 0.0 && owned < pc.min_owned) continue;
    if (pc.lambda > 0.0) delta = delta + pc.lambda * bandChange(face, f, j);
    if (delta < best_delta) {
      best_delta = delta;
      best = j;
      best_d2 = dj2;
    }
  }
  if (best == NONE) return;
  for (uint k = 0u; k < 3u; ++k) {
    const uint e = face.edge[k];
    if (e == NONE) continue;
    const uint now = isCutWith(e, f, best) ? 1u : 0u;
    if (now == cut[e]) continue;
    const uint step = now != 0u ? 1u : NONE;  // +1 or -1 modulo 2^32
    for (uint q = range_offsets[e]; q < range_offsets[e + 1u]; ++q) cut_count[range_faces[q]] += step;
    cut[e] = now;
  }
  face_cell[f] = best;
  d2[f] = best_d2;
  atomicAdd(moves[pc.slot], 1u);
}
