#include "pattern/geodesic_voronoi.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <cstdint>
#include <limits>
#include <string>

#include "core/error.h"
#include "gpu/buffer.h"
#include "gpu/context.h"
#include "gpu/kernel.h"
#include "gpu/types.h"
#include "mesh/mesh_repair.h"
#include "mesh/mesh_topology.h"
#include "shaders/geodesic_voronoi_spv.h"

// The float kernels below are twins of shaders/geodesic_voronoi.comp, whose variables are `precise`.
// -march=native would otherwise fuse a * b + c into FMAs here (and not in the shader), and the two
// backends would round differently. Placed after the includes so library headers keep their options.
#pragma GCC optimize("fp-contract=off")

namespace castforge::pattern {

namespace {

constexpr float kInf = std::numeric_limits<float>::infinity();
constexpr uint32_t kWorkgroupSize = 64;
/// Sweeps recorded per submit on the Vulkan path; the changed counters are read back after each.
constexpr uint32_t kSweepsPerSubmit = 16;

// GPU layouts (std430). VertexState is the best two (distance, label) pairs with distinct labels,
// ordered by (distance, label); an empty slot is (+inf, kNoLabel).
struct VertexState {
  float d1, d2;
  uint32_t l1, l2;
};
static_assert(sizeof(VertexState) == 16);
struct FaceResult {
  float distance;
  uint32_t label;
};
static_assert(sizeof(FaceResult) == 8);
struct alignas(16) UInt4 {
  uint32_t x, y, z, w;
};
static_assert(sizeof(UInt4) == 16);

struct SweepPush {
  uint32_t vertex_count;
  uint32_t face_count;
  uint32_t wave;  // 1 = plane-wave updates (solveFromValues), 0 = point-source updates
  uint32_t slot;  // which changed counter this sweep adds to
  float tolerance;
};
static_assert(sizeof(SweepPush) == 20);

constexpr VertexState kEmptyState{kInf, kInf, kNoLabel, kNoLabel};

// The mesh as the update needs it, built once in double and stored in float (both backends read the
// very same floats). For corner i of face f (vertex c = v_i, a = v_{i+1}, b = v_{i+2}) the triangle is
// unfolded with a at the origin, b at (e, 0) and c at (cx, cy), cy >= 0; g is the centroid there.
struct SolverMesh {
  uint32_t vertex_count = 0, face_count = 0;
  std::vector<Eigen::Vector3d> positions;             // #V, mm, for placing point sources
  // CSR over the vertices: the corners at each vertex (ascending face), each as the other two vertices
  // with |ac|, |bc| (bit-cast) and the unfolded frame (e, 1/e or 0, cx, cy): what one vertex update
  // reads, contiguous.
  std::vector<uint32_t> corner_offsets;
  std::vector<UInt4> corner_ends;
  std::vector<gpu::Float4> corner_frame;
  std::vector<uint32_t> neighbor_offsets, neighbors;  // CSR: vertices sharing an edge
  std::vector<UInt4> triangles;                       // #F (v0, v1, v2, 0)
  // Per face, for its centroid value: corner i's frame (e, 1/e or 0, gx, gy) and |v_i g|.
  std::vector<gpu::Float4> face_frame;                // #3F
  std::vector<gpu::Float4> centroid_radius;           // #F (|v0 g|, |v1 g|, |v2 g|, 0)
};

SolverMesh buildSolverMesh(const mesh::TriangleMesh& m) {
  mesh::requireValidMesh(m, "geodesic Voronoi");
  if (m.vertexCount() >= kNoLabel || m.faceCount() >= kNoLabel / 3)
    throw InputError("geodesic Voronoi: mesh of " + std::to_string(m.vertexCount()) + " vertices and " +
                     std::to_string(m.faceCount()) + " faces exceeds 32-bit indexing");
  SolverMesh s;
  s.vertex_count = uint32_t(m.vertexCount());
  s.face_count = uint32_t(m.faceCount());
  s.positions = m.positions;
  const mesh::MeshTopology topo = mesh::buildTopology(m);
  s.neighbor_offsets = topo.vertex_vertex_offsets;
  s.neighbors = topo.vertex_neighbors;

  const std::size_t F = m.faceCount();
  s.triangles.resize(F);
  std::vector<gpu::Float4> frame(3 * F);      // (e, 1/e, cx, cy) of each corner
  std::vector<gpu::Float4> edge_lengths(3 * F);  // (|ac|, |bc|) of each corner
  s.face_frame.resize(3 * F);
  s.centroid_radius.resize(F);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, F, 4096), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t f = r.begin(); f < r.end(); ++f) {
      const auto& t = m.triangles[f];
      s.triangles[f] = {t[0], t[1], t[2], 0};
      const Eigen::Vector3d g = (m.positions[t[0]] + m.positions[t[1]] + m.positions[t[2]]) / 3.0;
      double radius[3];
      for (int i = 0; i < 3; ++i) {
        const Eigen::Vector3d& c = m.positions[t[i]];
        const Eigen::Vector3d& a = m.positions[t[(i + 1) % 3]];
        const Eigen::Vector3d& b = m.positions[t[(i + 2) % 3]];
        radius[i] = (c - g).norm();
        const double e = (b - a).norm();
        double cx = 0, cy = 0, gx = 0, gy = 0;
        if (e > 0) {
          const Eigen::Vector3d u = (b - a) / e;
          cx = (c - a).dot(u);
          cy = (c - a).cross(u).norm();
          gx = (g - a).dot(u);
          gy = (g - a).cross(u).norm();
        }
        const float inv_e = e > 0 ? float(1.0 / e) : 0.0f;
        frame[3 * f + i] = {float(e), inv_e, float(cx), float(cy)};
        edge_lengths[3 * f + i] = {float((c - a).norm()), float((c - b).norm()), 0.0f, 0.0f};
        s.face_frame[3 * f + i] = {float(e), inv_e, float(gx), float(gy)};
      }
      s.centroid_radius[f] = {float(radius[0]), float(radius[1]), float(radius[2]), 0.0f};
    }
  });

  // A face repeating a vertex index has no surface to unfold: it supports no update.
  auto usable = [&](std::size_t f) {
    const auto& t = m.triangles[f];
    return t[0] != t[1] && t[1] != t[2] && t[2] != t[0];
  };
  s.corner_offsets.assign(m.vertexCount() + 1, 0);
  for (std::size_t f = 0; f < F; ++f)
    if (usable(f))
      for (uint32_t v : m.triangles[f]) ++s.corner_offsets[v + 1];
  for (std::size_t v = 0; v < m.vertexCount(); ++v) s.corner_offsets[v + 1] += s.corner_offsets[v];
  s.corner_ends.resize(s.corner_offsets.back());
  s.corner_frame.resize(s.corner_offsets.back());
  std::vector<uint32_t> fill(s.corner_offsets.begin(), s.corner_offsets.end() - 1);
  for (std::size_t f = 0; f < F; ++f) {
    if (!usable(f)) continue;
    const auto& t = m.triangles[f];
    for (uint32_t i = 0; i < 3; ++i) {
      const uint32_t k = fill[t[i]]++;
      const gpu::Float4 len = edge_lengths[3 * f + i];
      s.corner_ends[k] = {t[(i + 1) % 3], t[(i + 2) % 3], std::bit_cast<uint32_t>(len.x), std::bit_cast<uint32_t>(len.y)};
      s.corner_frame[k] = frame[3 * f + i];
    }
  }
  return s;
}

// ---- The float kernels: keep every operation in step with shaders/geodesic_voronoi.comp. ----

/// Total order of (distance, label) pairs: nearer first, ties to the lower label.
inline bool precedes(float d, uint32_t l, float d_ref, uint32_t l_ref) { return d < d_ref || (d == d_ref && l < l_ref); }

/// Offers (d, l) to a best-two list; a label already listed keeps the smaller of its two distances.
inline void insertPair(VertexState& s, float d, uint32_t l) {
  if (l == kNoLabel || !(d < kInf)) return;
  if (l == s.l1) {
    if (d < s.d1) s.d1 = d;
    return;
  }
  if (l == s.l2) {
    if (d < s.d2) {
      s.d2 = d;
      if (precedes(s.d2, s.l2, s.d1, s.l1)) {
        std::swap(s.d1, s.d2);
        std::swap(s.l1, s.l2);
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

inline float distanceOf(const VertexState& s, uint32_t l) { return l == s.l1 ? s.d1 : (l == s.l2 ? s.d2 : kInf); }

/// Point-source update of p from edge (a, b) unfolded as a = (0, 0), b = (e, 0), p = (px, py), py >= 0:
/// the virtual source S lies at da from a and db from b on the far side of ab; |S p| when the segment
/// S p crosses ab, else the edge updates. lap = |a p|, lbp = |b p|.
inline float pointUpdate(float da, float db, float e, float inv_e, float px, float py, float lap, float lbp) {
  const float fallback = std::min(da + lap, db + lbp);
  if (!(e > 0.0f)) return fallback;
  const float sx = 0.5f * ((da - db) * (da + db) * inv_e + e);
  const float h2 = (da - sx) * (da + sx);
  if (!(h2 >= 0.0f)) return fallback;  // the two circles do not meet: da, db violate the triangle inequality
  const float sy = -std::sqrt(h2);
  const float depth = py - sy;
  if (!(depth > 0.0f)) return fallback;
  // S p meets the line ab at x = cross / depth; inside the edge without a division.
  const float cross = sx * py - px * sy;
  if (!(cross >= 0.0f && cross <= e * depth)) return fallback;
  const float dx = px - sx, dy = py - sy;
  return std::min(std::sqrt(dx * dx + dy * dy), fallback);
}

/// Plane-wave (eikonal) update: the linear interpolant of d over (a, b, p) has a unit gradient that
/// points away from ab; valid when the characteristic through p comes through the edge ab.
inline float waveUpdate(float da, float db, float e, float inv_e, float px, float py, float lap, float lbp) {
  const float fallback = std::min(da + lap, db + lbp);
  if (!(e > 0.0f)) return fallback;
  const float gx = (db - da) * inv_e;
  const float gy2 = (1.0f - gx) * (1.0f + gx);
  if (!(gy2 > 0.0f)) return fallback;
  const float gy = std::sqrt(gy2);
  // The characteristic through p meets ab at x = foot / gy.
  const float foot = px * gy - gx * py;
  if (!(foot >= 0.0f && foot <= e * gy)) return fallback;
  return std::min(da + gx * px + gy * py, fallback);
}

inline float localUpdate(bool wave, float da, float db, float e, float inv_e, float px, float py, float lap, float lbp) {
  return wave ? waveUpdate(da, db, e, inv_e, px, py, lap, lbp) : pointUpdate(da, db, e, inv_e, px, py, lap, lbp);
}

/// Distance of label l at vertex c from c's incident triangles: the best triangle update among the
/// triangles whose two other vertices both carry l; only where there is none, the best edge update.
float labelCandidate(const SolverMesh& m, const VertexState* state, bool wave, uint32_t c, uint32_t l) {
  float triangle = kInf, edge = kInf;
  bool has_triangle = false;
  for (uint32_t k = m.corner_offsets[c]; k < m.corner_offsets[c + 1]; ++k) {
    const UInt4 ends = m.corner_ends[k];
    const float da = distanceOf(state[ends.x], l);
    const float db = distanceOf(state[ends.y], l);
    const float lac = std::bit_cast<float>(ends.z), lbc = std::bit_cast<float>(ends.w);
    if (da < kInf && db < kInf) {
      const gpu::Float4 fr = m.corner_frame[k];
      triangle = std::min(triangle, localUpdate(wave, da, db, fr.x, fr.y, fr.z, fr.w, lac, lbc));
      has_triangle = true;
    } else if (da < kInf) {
      edge = std::min(edge, da + lac);
    } else if (db < kInf) {
      edge = std::min(edge, db + lbc);
    }
  }
  return has_triangle ? triangle : edge;
}

/// One Jacobi update of vertex c: its previous pairs and, for every label its neighbours carry, that
/// label's candidate; the best two survive.
VertexState updateVertex(const SolverMesh& m, const VertexState* state, bool wave, uint32_t c) {
  const VertexState prev = state[c];
  VertexState best = kEmptyState;
  insertPair(best, prev.d1, prev.l1);
  insertPair(best, prev.d2, prev.l2);
  const uint32_t begin = m.neighbor_offsets[c], end = m.neighbor_offsets[c + 1];
  for (uint32_t k = begin; k < end; ++k) {
    const VertexState s = state[m.neighbors[k]];
    for (uint32_t j = 0; j < 2; ++j) {
      const uint32_t l = j == 0 ? s.l1 : s.l2;
      if (l == kNoLabel) continue;
      bool seen = false;  // each label once: skip it when an earlier neighbour carries it
      for (uint32_t q = begin; q < k && !seen; ++q) {
        const VertexState o = state[m.neighbors[q]];
        seen = o.l1 == l || o.l2 == l;
      }
      if (seen) continue;
      insertPair(best, labelCandidate(m, state, wave, c, l), l);
    }
  }
  return best;
}

inline bool changedSignificantly(const VertexState& now, const VertexState& before, float tolerance) {
  return now.l1 != before.l1 || now.l2 != before.l2 || now.d1 < before.d1 - tolerance || now.d2 < before.d2 - tolerance;
}

/// Distance of label l at the centroid of face f: the local updates from the face's own edges whose
/// two ends carry l (the one from the upwind edge is the smallest); only where none does, the edge
/// update d_v + |v g| from a vertex that carries it.
float faceLabelDistance(const SolverMesh& m, const VertexState* state, bool wave, uint32_t f, uint32_t l) {
  const UInt4 t = m.triangles[f];
  const gpu::Float4 r = m.centroid_radius[f];
  const float d[3] = {distanceOf(state[t.x], l), distanceOf(state[t.y], l), distanceOf(state[t.z], l)};
  const float radius[3] = {r.x, r.y, r.z};
  float triangle = kInf, edge = kInf;
  bool has_triangle = false;
  for (uint32_t i = 0; i < 3; ++i) {
    const uint32_t a = (i + 1) % 3, b = (i + 2) % 3;
    if (d[a] < kInf && d[b] < kInf) {
      const gpu::Float4 fr = m.face_frame[3 * f + i];
      triangle = std::min(triangle, localUpdate(wave, d[a], d[b], fr.x, fr.y, fr.z, fr.w, radius[a], radius[b]));
      has_triangle = true;
    }
    if (d[i] < kInf) edge = std::min(edge, d[i] + radius[i]);
  }
  return has_triangle ? triangle : edge;
}

/// The label of face f: among the labels its corners carry, the one nearest to the centroid.
FaceResult faceLabel(const SolverMesh& m, const VertexState* state, bool wave, uint32_t f) {
  const UInt4 t = m.triangles[f];
  const VertexState s[3] = {state[t.x], state[t.y], state[t.z]};
  FaceResult best{kInf, kNoLabel};
  for (uint32_t k = 0; k < 6; ++k) {
    const uint32_t l = (k & 1u) == 0 ? s[k / 2].l1 : s[k / 2].l2;
    if (l == kNoLabel) continue;
    bool seen = false;
    for (uint32_t q = 0; q < k && !seen; ++q) seen = ((q & 1u) == 0 ? s[q / 2].l1 : s[q / 2].l2) == l;
    if (seen) continue;
    const float d = faceLabelDistance(m, state, wave, f, l);
    if (d < kInf && precedes(d, l, best.distance, best.label)) best = {d, l};
  }
  return best;
}

GeodesicField makeField(const std::vector<VertexState>& state, const std::vector<FaceResult>& faces, int sweeps,
                        gpu::Backend backend) {
  GeodesicField field;
  const std::size_t V = state.size();
  field.distance.resize(V);
  field.label.resize(V);
  field.second_distance.resize(V);
  field.second_label.resize(V);
  for (std::size_t v = 0; v < V; ++v) {
    field.distance[v] = state[v].d1;
    field.label[v] = state[v].l1;
    field.second_distance[v] = state[v].d2;
    field.second_label[v] = state[v].l2;
  }
  field.face_label.resize(faces.size());
  field.face_distance.resize(faces.size());
  for (std::size_t f = 0; f < faces.size(); ++f) {
    field.face_label[f] = faces[f].label;
    field.face_distance[f] = faces[f].distance;
  }
  field.sweeps = sweeps;
  field.backend = gpu::backendName(backend);
  return field;
}

[[noreturn]] void throwNotConverged(int max_sweeps) {
  throw Error("geodesic Voronoi: the fast iterative method did not converge within max_sweeps = " +
              std::to_string(max_sweeps) + " sweeps (raise GeodesicVoronoiOptions::max_sweeps or tolerance_mm)");
}

// The Vulkan path: the mesh arrays, both state buffers and the pipelines live as long as the solver.
struct GpuSolver {
  gpu::Context* context;
  gpu::ComputeKernel sweep, faces;
  gpu::DeviceArray<uint32_t> corner_offsets;
  gpu::DeviceArray<UInt4> corner_ends;
  gpu::DeviceArray<gpu::Float4> corner_frame;
  gpu::DeviceArray<uint32_t> neighbor_offsets, neighbors;
  gpu::DeviceArray<UInt4> triangles;
  gpu::DeviceArray<gpu::Float4> face_frame, centroid_radius;
  std::array<gpu::DeviceArray<VertexState>, 2> state;
  std::array<gpu::DeviceArray<uint32_t>, 2> changed;
  gpu::DeviceArray<uint32_t> counters;
  gpu::DeviceArray<FaceResult> face_out;

  static gpu::KernelDesc desc(const char* name, uint32_t kind) {
    return {.name = name, .spirv = geodesic_voronoi_spv, .bindings = 14, .push_constant_bytes = sizeof(SweepPush),
            .specialization = {kWorkgroupSize, kind}};
  }
  template <class T>
  static gpu::DeviceArray<T> array(gpu::Context& c, const std::vector<T>& values, const char* name) {
    gpu::DeviceArray<T> a(c, values.size(), name);
    a.upload(values);
    return a;
  }

  GpuSolver(gpu::Context& c, const SolverMesh& m)
      : context(&c),
        sweep(c, desc("geodesic_voronoi/sweep", 0)),
        faces(c, desc("geodesic_voronoi/faces", 1)),
        corner_offsets(array(c, m.corner_offsets, "geodesic_voronoi/corner_offsets")),
        corner_ends(array(c, m.corner_ends, "geodesic_voronoi/corner_ends")),
        corner_frame(array(c, m.corner_frame, "geodesic_voronoi/corner_frame")),
        neighbor_offsets(array(c, m.neighbor_offsets, "geodesic_voronoi/neighbor_offsets")),
        neighbors(array(c, m.neighbors, "geodesic_voronoi/neighbors")),
        triangles(array(c, m.triangles, "geodesic_voronoi/triangles")),
        face_frame(array(c, m.face_frame, "geodesic_voronoi/face_frame")),
        centroid_radius(array(c, m.centroid_radius, "geodesic_voronoi/centroid_radius")),
        state{gpu::DeviceArray<VertexState>(c, m.vertex_count, "geodesic_voronoi/state0"),
              gpu::DeviceArray<VertexState>(c, m.vertex_count, "geodesic_voronoi/state1")},
        changed{gpu::DeviceArray<uint32_t>(c, m.vertex_count, "geodesic_voronoi/changed0"),
                gpu::DeviceArray<uint32_t>(c, m.vertex_count, "geodesic_voronoi/changed1")},
        counters(c, kSweepsPerSubmit, "geodesic_voronoi/changed_counts"),
        face_out(c, m.face_count, "geodesic_voronoi/face_out") {}

  void record(gpu::CommandRecorder& rec, const gpu::ComputeKernel& kernel, const SweepPush& push, int parity,
              uint64_t threads, std::string label) {
    const int in = parity, out = 1 - parity;
    rec.dispatchThreads(kernel,
                        {{&corner_offsets.buffer()}, {&corner_ends.buffer()}, {&corner_frame.buffer()},
                         {&neighbor_offsets.buffer()}, {&neighbors.buffer()}, {&triangles.buffer()},
                         {&face_frame.buffer()}, {&centroid_radius.buffer()}, {&state[in].buffer()}, {&state[out].buffer()},
                         {&changed[in].buffer()}, {&changed[out].buffer()}, {&counters.buffer()}, {&face_out.buffer()}},
                        push, threads, std::move(label));
  }
};

}  // namespace

struct GeodesicVoronoiSolver::Impl {
  GeodesicVoronoiOptions options;
  SolverMesh mesh;
  gpu::Backend backend = gpu::Backend::Cpu;
  std::unique_ptr<GpuSolver> gpu;

  GeodesicField solve(std::vector<VertexState> initial, bool wave);
  int sweepNative(std::vector<VertexState>& state, std::vector<uint8_t>& changed, bool wave) const;
  GeodesicField solveNative(std::vector<VertexState> state, bool wave) const;
  GeodesicField solveGpu(const std::vector<VertexState>& state, bool wave);
};

GeodesicVoronoiSolver::GeodesicVoronoiSolver(const mesh::TriangleMesh& mesh, const GeodesicVoronoiOptions& options)
    : impl_(std::make_unique<Impl>()) {
  if (!(options.tolerance_mm >= 0 && std::isfinite(options.tolerance_mm)))
    throw InputError("geodesic Voronoi: tolerance_mm must be finite and >= 0, got " + std::to_string(options.tolerance_mm));
  if (options.max_sweeps < 1)
    throw InputError("geodesic Voronoi: max_sweeps must be >= 1, got " + std::to_string(options.max_sweeps));
  auto& impl = *impl_;
  impl.options = options;
  impl.mesh = buildSolverMesh(mesh);
  std::shared_ptr<gpu::Context> context;
  std::string why;
  if (options.backend != gpu::Backend::Cpu) context = gpu::sharedContext(&why);
  impl.backend = gpu::resolveBackend(options.backend, context ? &context->device() : nullptr);
  if (impl.backend == gpu::Backend::Gpu) {
    const uint64_t range = context->device().max_storage_buffer_range;
    const uint64_t largest = std::max<uint64_t>(uint64_t(impl.mesh.face_count) * 3 * sizeof(gpu::Float4),
                                                uint64_t(impl.mesh.vertex_count) * sizeof(VertexState));  // face_frame, state
    if (largest > range)
      throw Error("geodesic Voronoi: a mesh of " + std::to_string(impl.mesh.face_count) + " faces needs a " +
                  std::to_string(largest) + "-byte storage binding, over this device's maxStorageBufferRange of " +
                  std::to_string(range) + " bytes (" + context->device().name + "); use the cpu backend");
    impl.gpu = std::make_unique<GpuSolver>(*context, impl.mesh);
  }
}

GeodesicVoronoiSolver::~GeodesicVoronoiSolver() = default;

gpu::Backend GeodesicVoronoiSolver::backend() const { return impl_->backend; }

GeodesicField GeodesicVoronoiSolver::solvePoints(const std::vector<GeodesicSource>& sources) {
  const auto& m = impl_->mesh;
  if (sources.size() >= kNoLabel) throw InputError("geodesic Voronoi: too many sources");
  std::vector<VertexState> initial(m.vertex_count, kEmptyState);
  for (std::size_t i = 0; i < sources.size(); ++i) {
    const auto& s = sources[i];
    const std::string what = "geodesic Voronoi: source " + std::to_string(i);
    if (s.face >= m.face_count)
      throw InputError(what + ": face " + std::to_string(s.face) + " out of range (the mesh has " +
                       std::to_string(m.face_count) + " faces)");
    if (!s.point.allFinite()) throw InputError(what + ": point has a non-finite coordinate");
    const UInt4 t = m.triangles[s.face];
    const gpu::Float4* fr = &m.face_frame[3 * std::size_t(s.face)];
    const double longest = std::max({double(fr[0].x), double(fr[1].x), double(fr[2].x)});
    for (uint32_t v : {t.x, t.y, t.z}) {
      const double d = (s.point - m.positions[v]).norm();
      if (d > 2 * longest + 1e-9)
        throw InputError(what + ": point is " + std::to_string(d) + " mm from vertex " + std::to_string(v) +
                         " of its face " + std::to_string(s.face) + ", whose longest edge is " + std::to_string(longest) +
                         " mm (the point must lie on that face)");
      insertPair(initial[v], float(d), uint32_t(i));
    }
  }
  GeodesicField field = impl_->solve(std::move(initial), false);
  // A virtual source reconstructed from a face's own corners lies beyond the edge, never inside the
  // face, so the face update cannot see a source within the face: there the distance to the centroid
  // is the straight one, merged in here (the same on both backends).
  for (std::size_t i = 0; i < sources.size(); ++i) {
    const uint32_t f = sources[i].face;
    const UInt4 t = m.triangles[f];
    const Eigen::Vector3d g = (m.positions[t.x] + m.positions[t.y] + m.positions[t.z]) / 3.0;
    const float d = float((sources[i].point - g).norm());
    if (precedes(d, uint32_t(i), field.face_distance[f], field.face_label[f])) {  // also when i won with a larger value
      field.face_distance[f] = d;
      field.face_label[f] = uint32_t(i);
    }
  }
  return field;
}

GeodesicField GeodesicVoronoiSolver::solveFromValues(const std::vector<float>& distance, const std::vector<uint32_t>& label) {
  const auto& m = impl_->mesh;
  if (distance.size() != m.vertex_count || label.size() != m.vertex_count)
    throw InputError("geodesic Voronoi: solveFromValues needs one distance and one label per vertex (" +
                     std::to_string(m.vertex_count) + "), got " + std::to_string(distance.size()) + " distances and " +
                     std::to_string(label.size()) + " labels");
  std::vector<VertexState> initial(m.vertex_count, kEmptyState);
  for (std::size_t v = 0; v < distance.size(); ++v) {
    const float d = distance[v];
    if (std::isnan(d) || d < 0)
      throw InputError("geodesic Voronoi: solveFromValues: distance[" + std::to_string(v) + "] = " + std::to_string(d) +
                       " (expected >= 0, or +inf for no value)");
    if (std::isinf(d)) continue;
    if (label[v] == kNoLabel)
      throw InputError("geodesic Voronoi: solveFromValues: vertex " + std::to_string(v) +
                       " has a finite distance but label kNoLabel");
    initial[v] = {d, kInf, label[v], kNoLabel};
  }
  return impl_->solve(std::move(initial), true);
}

GeodesicField GeodesicVoronoiSolver::Impl::solve(std::vector<VertexState> initial, bool wave) {
  return backend == gpu::Backend::Gpu ? solveGpu(initial, wave) : solveNative(std::move(initial), wave);
}

GeodesicField GeodesicVoronoiSolver::Impl::solveNative(std::vector<VertexState> state, bool wave) const {
  const std::size_t V = mesh.vertex_count;
  std::vector<uint8_t> changed(V);
  for (std::size_t v = 0; v < V; ++v) changed[v] = state[v].l1 != kNoLabel;
  const int sweeps = sweepNative(state, changed, wave);
  std::vector<FaceResult> faces(mesh.face_count);
  tbb::parallel_for(tbb::blocked_range<uint32_t>(0, mesh.face_count, 2048), [&](const tbb::blocked_range<uint32_t>& r) {
    for (uint32_t f = r.begin(); f < r.end(); ++f) faces[f] = faceLabel(mesh, state.data(), wave, f);
  });
  return makeField(state, faces, sweeps, gpu::Backend::Cpu);
}

int GeodesicVoronoiSolver::Impl::sweepNative(std::vector<VertexState>& state, std::vector<uint8_t>& changed,
                                              bool wave) const {
  const uint32_t V = mesh.vertex_count;
  const float tolerance = float(options.tolerance_mm);
  std::vector<VertexState> next(V);
  std::vector<uint8_t> next_changed(V);
  for (int sweep = 1; sweep <= options.max_sweeps; ++sweep) {
    // Jacobi: every vertex reads the previous sweep's state only, so the result is independent of
    // the thread count and schedule, and the shader's sweep computes exactly the same.
    const std::size_t count = tbb::parallel_reduce(
        tbb::blocked_range<uint32_t>(0, V, 1024), std::size_t(0),
        [&](const tbb::blocked_range<uint32_t>& r, std::size_t n) {
          for (uint32_t v = r.begin(); v < r.end(); ++v) {
            bool active = false;
            for (uint32_t k = mesh.neighbor_offsets[v]; k < mesh.neighbor_offsets[v + 1] && !active; ++k)
              active = changed[mesh.neighbors[k]] != 0;
            if (!active) {
              next[v] = state[v];
              next_changed[v] = 0;
              continue;
            }
            next[v] = updateVertex(mesh, state.data(), wave, v);
            next_changed[v] = changedSignificantly(next[v], state[v], tolerance);
            n += next_changed[v];
          }
          return n;
        },
        [](std::size_t a, std::size_t b) { return a + b; });
    state.swap(next);
    changed.swap(next_changed);
    if (count == 0) return sweep;
  }
  throwNotConverged(options.max_sweeps);
}

GeodesicField GeodesicVoronoiSolver::Impl::solveGpu(const std::vector<VertexState>& initial, bool wave) {
  auto& g = *gpu;
  const uint32_t V = mesh.vertex_count;
  std::vector<uint32_t> changed(V);
  for (uint32_t v = 0; v < V; ++v) changed[v] = initial[v].l1 != kNoLabel;
  g.state[0].upload(initial);
  g.changed[0].upload(changed);
  SweepPush push{V, mesh.face_count, wave ? 1u : 0u, 0, float(options.tolerance_mm)};
  gpu::CommandRecorder rec(*g.context);
  int done = 0, sweeps = 0;
  double gpu_ms = 0;
  while (sweeps == 0) {
    if (done >= options.max_sweeps) throwNotConverged(options.max_sweeps);
    const uint32_t batch = uint32_t(std::min<int>(int(kSweepsPerSubmit), options.max_sweeps - done));
    rec.fill(g.counters.buffer(), 0);
    for (uint32_t k = 0; k < batch; ++k) {
      push.slot = k;
      g.record(rec, g.sweep, push, (done + int(k)) % 2, V, "geodesic_voronoi/sweep");
    }
    gpu_ms += rec.submitAndWait().total_gpu_ms;
    // Sweeps after the first one without a change find every vertex inactive and copy the state:
    // the result is the state after that sweep, as on the native path.
    const std::vector<uint32_t> counts = g.counters.download(0, batch);
    for (uint32_t k = 0; k < batch && sweeps == 0; ++k)
      if (counts[k] == 0) sweeps = done + int(k) + 1;
    done += int(batch);
  }
  const int parity = done % 2;  // the buffer the last recorded sweep wrote
  g.record(rec, g.faces, push, parity, mesh.face_count, "geodesic_voronoi/faces");
  gpu_ms += rec.submitAndWait().total_gpu_ms;
  GeodesicField field = makeField(g.state[parity].download(), g.face_out.download(), sweeps, gpu::Backend::Gpu);
  field.gpu_ms = gpu_ms;
  return field;
}

}  // namespace castforge::pattern
