#include "pattern/energy_reassignment.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>

#include <algorithm>
#include <cmath>
#include <optional>
#include <string>

#include "core/error.h"
#include "gpu/buffer.h"
#include "gpu/context.h"
#include "gpu/kernel.h"
#include "gpu/types.h"
#include "pattern/detail/hollowed_voronoi_impl.h"
#include "shaders/energy_reassignment_spv.h"

// The float kernel below is the twin of shaders/energy_reassignment.comp, whose variables are
// `precise`. -march=native would otherwise fuse a * b + c into FMAs here (and not in the shader), and
// the two backends would round differently. Placed after the includes so library headers keep their
// options.
#pragma GCC optimize("fp-contract=off")

namespace castforge::pattern {

namespace {

constexpr uint32_t kNone = 0xFFFFFFFFu;
constexpr uint32_t kWorkgroupSize = 64;
/// Passes recorded per submit on the Vulkan path; the move counters are read back after each.
constexpr uint32_t kPassesPerSubmit = 8;
constexpr float kMoveThreshold = 1e-12f;
constexpr float kOneThird = 1.0f / 3.0f;

// GPU layouts (std430).
struct FaceRecord {
  uint32_t vertex[3];
  float rho_area;
  uint32_t edge[3];  // MeshTopology::face_edges, kNone where missing
  float unused0;
  uint32_t neighbor[3];  // MeshTopology::face_neighbors, kNone where missing
  float area;
  float center[3];  // centroid, mm
  float unused1;
};
static_assert(sizeof(FaceRecord) == 64);
struct VertexLabels {
  float d1, d2;
  uint32_t l1, l2;
};
static_assert(sizeof(VertexLabels) == 16);
struct ClassPush {
  uint32_t class_begin;
  uint32_t class_size;
  uint32_t slot;
  float lambda;
  float move_threshold;
  float one_third;
  uint32_t min_owned;
};
static_assert(sizeof(ClassPush) == 28);

// What the evaluation of one face reads and writes: the shader's bindings.
struct Arrays {
  const FaceRecord* faces;
  const uint32_t* edge_face_offsets;
  const uint32_t* edge_faces;
  const uint32_t* range_offsets;
  const uint32_t* range_faces;
  const float* c_area;  // #F, C A (the band changes read it for faces all around, so it is dense)
  const VertexLabels* vertices;
  const gpu::Float4* generators;
  uint32_t* face_cell;
  float* d2;
  uint8_t* cut;
  uint32_t* cut_count;
};

// ---- The float kernel: keep every operation in step with shaders/energy_reassignment.comp. ----

inline uint32_t cellWith(const Arrays& a, uint32_t h, uint32_t f, uint32_t j) { return h == f ? j : a.face_cell[h]; }

/// Edge e is cut once f belongs to cell j (HollowedVoronoi::Impl::isCut with f's cell replaced).
inline bool isCutWith(const Arrays& a, uint32_t e, uint32_t f, uint32_t j) {
  const uint32_t begin = a.edge_face_offsets[e], end = a.edge_face_offsets[e + 1];
  if (end - begin < 2) return true;
  const uint32_t first = cellWith(a, a.edge_faces[begin], f, j);
  for (uint32_t k = begin + 1; k < end; ++k)
    if (cellWith(a, a.edge_faces[k], f, j) != first) return true;
  return false;
}

/// Squared distance from the face's centroid to generator j, mm^2.
inline float faceDistance2(const Arrays& a, const FaceRecord& face, uint32_t j, float one_third) {
  float sum = 0.0f;
  uint32_t n = 0;
  for (uint32_t k = 0; k < 3; ++k) {
    const VertexLabels s = a.vertices[face.vertex[k]];
    if (s.l1 == j) {
      sum = sum + s.d1;
      ++n;
    } else if (s.l2 == j) {
      sum = sum + s.d2;
      ++n;
    }
  }
  if (n > 0) {
    const float d = n == 1 ? sum : (n == 2 ? sum * 0.5f : sum * one_third);
    return d * d;
  }
  const gpu::Float4 g = a.generators[j];
  const float dx = face.center[0] - g.x, dy = face.center[1] - g.y, dz = face.center[2] - g.z;
  return dx * dx + dy * dy + dz * dz;
}

/// Change of the band integral of C A if f joins cell j (see the shader's bandChange).
inline float bandChange(const Arrays& a, const FaceRecord& face, uint32_t f, uint32_t j) {
  int change[3];
  uint32_t p[3], stop[3];
  for (uint32_t k = 0; k < 3; ++k) {
    const uint32_t e = face.edge[k];
    change[k] = 0;
    p[k] = stop[k] = 0;
    if (e != kNone) {
      change[k] = (isCutWith(a, e, f, j) ? 1 : 0) - int(a.cut[e]);
      if (change[k] != 0) {
        p[k] = a.range_offsets[e];
        stop[k] = a.range_offsets[e + 1];
      }
    }
  }
  float delta = 0.0f;
  const uint32_t changed = (change[0] != 0 ? 1u : 0u) + (change[1] != 0 ? 1u : 0u) + (change[2] != 0 ? 1u : 0u);
  if (changed == 1) {  // the common case: one list, no merge (the same faces in the same order)
    const uint32_t k = change[0] != 0 ? 0 : (change[1] != 0 ? 1 : 2);
    for (uint32_t q = p[k]; q < stop[k]; ++q) {
      const uint32_t g = a.range_faces[q];
      const uint32_t count = a.cut_count[g];
      const bool before = count > 0, after = int(count) + change[k] > 0;
      if (before != after) delta = after ? delta + a.c_area[g] : delta - a.c_area[g];
    }
    return delta;
  }
  for (;;) {
    uint32_t g = kNone;
    for (uint32_t k = 0; k < 3; ++k)
      if (p[k] < stop[k]) g = std::min(g, a.range_faces[p[k]]);
    if (g == kNone) break;
    int dc = 0;
    for (uint32_t k = 0; k < 3; ++k)
      if (p[k] < stop[k] && a.range_faces[p[k]] == g) {
        dc += change[k];
        ++p[k];
      }
    const uint32_t count = a.cut_count[g];
    const bool before = count > 0, after = int(count) + dc > 0;
    if (before != after) delta = after ? delta + a.c_area[g] : delta - a.c_area[g];
  }
  return delta;
}

/// Evaluates the moves of face f and applies the best; true when it moved.
inline bool relocate(const Arrays& a, uint32_t f, float lambda, float move_threshold, float one_third, uint32_t min_owned) {
  const FaceRecord face = a.faces[f];
  const uint32_t own = a.face_cell[f];
  uint32_t candidates[3];
  uint32_t nc = 0;
  for (uint32_t k = 0; k < 3; ++k) {
    const uint32_t g = face.neighbor[k];
    if (g == kNone) continue;
    const uint32_t j = a.face_cell[g];
    if (j == own) continue;
    bool seen = false;
    for (uint32_t q = 0; q < nc; ++q) seen = seen || candidates[q] == j;
    if (!seen) candidates[nc++] = j;
  }
  if (nc == 0) return false;
  const float d2_own = a.d2[f];
  float best_delta = -move_threshold * std::max(1.0f, d2_own) * face.area;
  uint32_t best = kNone;
  float best_d2 = 0.0f;
  for (uint32_t c = 0; c < nc; ++c) {
    const uint32_t j = candidates[c];
    const float dj2 = faceDistance2(a, face, j, one_third);
    float delta = face.rho_area * (dj2 - d2_own);
    // A move that only the band pays for must fill a notch: j owns at least min_owned of f's
    // edge-neighbours (a tooth pushed into j roughens the boundary; see PatternOptions).
    uint32_t owned = 0;
    for (uint32_t k = 0; k < 3; ++k) owned += face.neighbor[k] != kNone && a.face_cell[face.neighbor[k]] == j ? 1u : 0u;
    if (delta > 0.0f && owned < min_owned) continue;
    if (lambda > 0.0f) delta = delta + lambda * bandChange(a, face, f, j);
    if (delta < best_delta) {
      best_delta = delta;
      best = j;
      best_d2 = dj2;
    }
  }
  if (best == kNone) return false;
  for (uint32_t k = 0; k < 3; ++k) {
    const uint32_t e = face.edge[k];
    if (e == kNone) continue;
    const uint8_t now = isCutWith(a, e, f, best) ? 1 : 0;
    if (now == a.cut[e]) continue;
    const uint32_t step = now ? 1u : kNone;  // +1 or -1 modulo 2^32
    for (uint32_t q = a.range_offsets[e]; q < a.range_offsets[e + 1]; ++q) a.cut_count[a.range_faces[q]] += step;
    a.cut[e] = now;
  }
  a.face_cell[f] = best;
  a.d2[f] = best_d2;
  return true;
}

// ---- Colouring ----

/// Greedy colouring in face order: each face takes the smallest colour that no lower face in
/// conflict with it has. f and h conflict when they share an edge (each reads the other's cell in
/// isCut and writes its own, and both write that edge's cut flag), or when a face lies within r of
/// an edge of f and of an edge of h (both read and write its cut count). The faces within r of an
/// edge of h are those whose in-range edges include one of h's edges, so h conflicts with f through
/// g exactly when h lies on an edge in range of g, for some g in range of f's edges.
std::vector<uint32_t> colourFaces(const HollowedVoronoi::Impl& m, const std::vector<FaceRecord>& faces,
                                  uint32_t* colours) {
  const uint32_t F = uint32_t(faces.size());
  const std::size_t E = m.topo.edgeCount();
  std::vector<uint32_t> colour(F, kNone);
  std::vector<uint32_t> face_seen(F, kNone), reached(F, kNone), edge_seen(E, kNone), forbidden;
  uint32_t count = 0;
  for (uint32_t f = 0; f < F; ++f) {
    auto forbid = [&](uint32_t h) {
      if (h < f && face_seen[h] != f) {
        face_seen[h] = f;
        forbidden[colour[h]] = f;
      }
    };
    auto visitEdge = [&](uint32_t e) {  // the faces on edge e
      if (edge_seen[e] == f) return;
      edge_seen[e] = f;
      for (uint32_t q = m.topo.edge_face_offsets[e]; q < m.topo.edge_face_offsets[e + 1]; ++q)
        forbid(m.topo.edge_faces[q]);
    };
    const FaceRecord& face = faces[f];
    for (uint32_t k = 0; k < 3; ++k) {
      const uint32_t e = face.edge[k];
      if (e == kNone) continue;
      visitEdge(e);
      for (uint32_t q = m.edge_face_offsets[e]; q < m.edge_face_offsets[e + 1]; ++q) {
        const uint32_t g = m.edge_faces_in_range[q];
        if (reached[g] == f) continue;  // within r of two of f's edges
        reached[g] = f;
        for (uint32_t r = m.face_edge_offsets[g]; r < m.face_edge_offsets[g + 1]; ++r)
          visitEdge(m.face_edges_in_range[r]);
      }
    }
    uint32_t c = 0;
    while (c < count && forbidden[c] == f) ++c;
    if (c == count) {
      ++count;
      forbidden.push_back(kNone);
    }
    colour[f] = c;
  }
  *colours = count;
  return colour;
}

[[noreturn]] void throwSize(const char* what, std::size_t got, std::size_t expected, const char* per) {
  throw InputError("energy reassignment: " + std::string(what) + " has " + std::to_string(got) + " entries, expected " +
                   std::to_string(expected) + " (one per " + per + ")");
}

// The Vulkan path: mesh arrays, state buffers and the pipeline live as long as the object.
struct GpuReassignment {
  gpu::Context* context;
  gpu::ComputeKernel kernel;
  gpu::DeviceArray<FaceRecord> faces;
  gpu::DeviceArray<uint32_t> edge_face_offsets, edge_faces, range_offsets, range_faces;
  gpu::DeviceArray<float> c_area;
  gpu::DeviceArray<uint32_t> class_faces;
  gpu::DeviceArray<VertexLabels> vertices;
  std::optional<gpu::DeviceArray<gpu::Float4>> generators;
  gpu::DeviceArray<uint32_t> face_cell;
  gpu::DeviceArray<float> d2;
  gpu::DeviceArray<uint32_t> cut, cut_count, moves;

  template <class T>
  static gpu::DeviceArray<T> array(gpu::Context& c, const std::vector<T>& values, const char* name) {
    gpu::DeviceArray<T> a(c, values.size(), name);
    a.upload(values);
    return a;
  }

  GpuReassignment(gpu::Context& c, const HollowedVoronoi::Impl& m, const std::vector<FaceRecord>& face_records,
                  const std::vector<float>& face_c_area, const std::vector<uint32_t>& classes)
      : context(&c),
        kernel(c, {.name = "energy_reassignment",
                   .spirv = energy_reassignment_spv,
                   .bindings = 14,
                   .push_constant_bytes = sizeof(ClassPush),
                   .specialization = {kWorkgroupSize}}),
        faces(array(c, face_records, "energy_reassignment/faces")),
        edge_face_offsets(array(c, m.topo.edge_face_offsets, "energy_reassignment/edge_face_offsets")),
        edge_faces(array(c, m.topo.edge_faces, "energy_reassignment/edge_faces")),
        range_offsets(array(c, m.edge_face_offsets, "energy_reassignment/range_offsets")),
        range_faces(array(c, m.edge_faces_in_range, "energy_reassignment/range_faces")),
        c_area(array(c, face_c_area, "energy_reassignment/c_area")),
        class_faces(array(c, classes, "energy_reassignment/class_faces")),
        vertices(c, m.mesh->vertexCount(), "energy_reassignment/vertices"),
        face_cell(c, face_records.size(), "energy_reassignment/face_cell"),
        d2(c, face_records.size(), "energy_reassignment/d2"),
        cut(c, m.topo.edgeCount(), "energy_reassignment/cut"),
        cut_count(c, face_records.size(), "energy_reassignment/cut_count"),
        moves(c, kPassesPerSubmit, "energy_reassignment/moves") {}

  void record(gpu::CommandRecorder& rec, const ClassPush& push) {
    rec.dispatchThreads(kernel,
                        {{&faces.buffer()},
                         {&edge_face_offsets.buffer()},
                         {&edge_faces.buffer()},
                         {&range_offsets.buffer()},
                         {&range_faces.buffer()},
                         {&c_area.buffer()},
                         {&class_faces.buffer()},
                         {&vertices.buffer()},
                         {&generators->buffer()},
                         {&face_cell.buffer()},
                         {&d2.buffer()},
                         {&cut.buffer()},
                         {&cut_count.buffer()},
                         {&moves.buffer()}},
                        push, push.class_size, "energy_reassignment/class");
  }
};

}  // namespace

struct EnergyReassignment::Impl {
  const HollowedVoronoi::Impl* m = nullptr;
  uint32_t face_count = 0, edge_count = 0, vertex_count = 0;
  std::vector<FaceRecord> faces;
  std::vector<float> c_area;            // #F, C A
  std::vector<uint32_t> colour;         // #F
  std::vector<uint32_t> class_offsets;  // #colours + 1, into class_faces
  std::vector<uint32_t> class_faces;    // faces by colour, ascending within a colour
  gpu::Backend backend = gpu::Backend::Cpu;
  std::unique_ptr<GpuReassignment> gpu;

  /// The per-call inputs in GPU layout, checked against the mesh.
  void prepare(const GeodesicField& field, const std::vector<GeodesicSource>& generators,
               const std::vector<uint32_t>& face_cell, std::vector<VertexLabels>& vertices,
               std::vector<gpu::Float4>& points) const;
  Arrays arrays(const std::vector<VertexLabels>& vertices, const std::vector<gpu::Float4>& points,
                ReassignmentState* state) const {
    return {faces.data(),
            m->topo.edge_face_offsets.data(),
            m->topo.edge_faces.data(),
            m->edge_face_offsets.data(),
            m->edge_faces_in_range.data(),
            c_area.data(),
            vertices.data(),
            points.data(),
            state ? state->face_cell.data() : nullptr,
            state ? state->d2.data() : nullptr,
            state ? state->cut.data() : nullptr,
            state ? state->cut_count.data() : nullptr};
  }
  std::size_t runNative(const Arrays& a, float lambda, int passes, uint32_t min_owned) const;
  double last_gpu_ms = 0;
  std::size_t runGpu(const std::vector<VertexLabels>& vertices, const std::vector<gpu::Float4>& points, float lambda,
                     int passes, uint32_t min_owned, ReassignmentState& state);
};

EnergyReassignment::EnergyReassignment(const HollowedVoronoi& hvt, const std::vector<double>& face_C,
                                       const std::vector<double>& face_rho, gpu::Backend backend)
    : impl_(std::make_unique<Impl>()) {
  auto& impl = *impl_;
  const auto& m = hvt.impl();
  impl.m = &m;
  const mesh::TriangleMesh& mesh = *m.mesh;
  const std::size_t F = mesh.faceCount();
  if (F >= kNone || m.topo.edgeCount() >= kNone || mesh.vertexCount() >= kNone)
    throw InputError("energy reassignment: a mesh of " + std::to_string(F) + " faces exceeds 32-bit indexing");
  if (face_C.size() != F) throwSize("face_C", face_C.size(), F, "face");
  if (face_rho.size() != F) throwSize("face_rho", face_rho.size(), F, "face");
  for (std::size_t f = 0; f < F; ++f)
    if (!std::isfinite(face_C[f]) || !std::isfinite(face_rho[f]) || face_rho[f] < 0)
      throw InputError("energy reassignment: face " + std::to_string(f) + " has C = " + std::to_string(face_C[f]) +
                       " and rho = " + std::to_string(face_rho[f]) + " (expected finite values, rho >= 0)");
  impl.face_count = uint32_t(F);
  impl.edge_count = uint32_t(m.topo.edgeCount());
  impl.vertex_count = uint32_t(mesh.vertexCount());
  impl.faces.resize(F);
  for (std::size_t f = 0; f < F; ++f) {
    FaceRecord& r = impl.faces[f];
    for (int k = 0; k < 3; ++k) {
      r.vertex[k] = mesh.triangles[f][k];
      r.edge[k] = m.topo.face_edges[3 * f + k];
      r.neighbor[k] = m.topo.face_neighbors[3 * f + k];
      r.center[k] = float(m.centroid[f][k]);
    }
    r.rho_area = float(face_rho[f] * m.area[f]);
    r.area = float(m.area[f]);
    r.unused0 = r.unused1 = 0.0f;
  }
  impl.c_area.resize(F);
  for (std::size_t f = 0; f < F; ++f) impl.c_area[f] = float(face_C[f] * m.area[f]);

  uint32_t colours = 0;
  impl.colour = colourFaces(m, impl.faces, &colours);
  impl.class_offsets.assign(colours + 1, 0);
  for (uint32_t c : impl.colour) ++impl.class_offsets[c + 1];
  for (uint32_t c = 0; c < colours; ++c) impl.class_offsets[c + 1] += impl.class_offsets[c];
  impl.class_faces.resize(F);
  std::vector<uint32_t> fill(impl.class_offsets.begin(), impl.class_offsets.end() - 1);
  for (uint32_t f = 0; f < F; ++f) impl.class_faces[fill[impl.colour[f]]++] = f;

  std::shared_ptr<gpu::Context> context;
  std::string why;
  if (backend != gpu::Backend::Cpu) context = gpu::sharedContext(&why);
  impl.backend = gpu::resolveBackend(backend, context ? &context->device() : nullptr);
  if (impl.backend == gpu::Backend::Gpu) {
    const uint64_t range = context->device().max_storage_buffer_range;
    const uint64_t largest =
        std::max(uint64_t(F) * sizeof(FaceRecord), uint64_t(m.edge_faces_in_range.size()) * sizeof(uint32_t));
    if (largest > range)
      throw Error("energy reassignment: a mesh of " + std::to_string(F) + " faces needs a " + std::to_string(largest) +
                  "-byte storage binding, over this device's maxStorageBufferRange of " + std::to_string(range) +
                  " bytes (" + context->device().name + "); use the cpu backend");
    impl.gpu = std::make_unique<GpuReassignment>(*context, m, impl.faces, impl.c_area, impl.class_faces);
  }
}

EnergyReassignment::~EnergyReassignment() = default;

double EnergyReassignment::lastGpuMilliseconds() const { return impl_->last_gpu_ms; }

gpu::Backend EnergyReassignment::backend() const { return impl_->backend; }
std::size_t EnergyReassignment::colourCount() const { return impl_->class_offsets.size() - 1; }
const std::vector<uint32_t>& EnergyReassignment::faceColours() const { return impl_->colour; }

void EnergyReassignment::Impl::prepare(const GeodesicField& field, const std::vector<GeodesicSource>& generators,
                                       const std::vector<uint32_t>& face_cell, std::vector<VertexLabels>& vertices,
                                       std::vector<gpu::Float4>& points) const {
  const std::size_t V = vertex_count;
  if (field.distance.size() != V) throwSize("field.distance", field.distance.size(), V, "vertex");
  if (field.label.size() != V) throwSize("field.label", field.label.size(), V, "vertex");
  if (field.second_distance.size() != V) throwSize("field.second_distance", field.second_distance.size(), V, "vertex");
  if (field.second_label.size() != V) throwSize("field.second_label", field.second_label.size(), V, "vertex");
  if (face_cell.size() != face_count) throwSize("face_cell", face_cell.size(), face_count, "face");
  if (generators.size() >= kNone) throw InputError("energy reassignment: too many generators");
  for (std::size_t f = 0; f < face_cell.size(); ++f)
    if (face_cell[f] >= generators.size())
      throw InputError("energy reassignment: face_cell[" + std::to_string(f) + "] = " + std::to_string(face_cell[f]) +
                       " is not a generator index (there are " + std::to_string(generators.size()) + ")");
  vertices.resize(V);
  for (std::size_t v = 0; v < V; ++v)
    vertices[v] = {field.distance[v], field.second_distance[v], field.label[v], field.second_label[v]};
  points.resize(std::max<std::size_t>(generators.size(), 1));
  for (std::size_t k = 0; k < generators.size(); ++k) {
    const Eigen::Vector3d& p = generators[k].point;
    points[k] = {float(p.x()), float(p.y()), float(p.z()), 0.0f};
  }
}

ReassignmentState EnergyReassignment::initialState(const GeodesicField& field,
                                                   const std::vector<GeodesicSource>& generators,
                                                   const std::vector<uint32_t>& face_cell) const {
  const auto& impl = *impl_;
  std::vector<VertexLabels> vertices;
  std::vector<gpu::Float4> points;
  impl.prepare(field, generators, face_cell, vertices, points);
  ReassignmentState state;
  state.face_cell = face_cell;
  state.d2.resize(impl.face_count);
  const Arrays a = impl.arrays(vertices, points, nullptr);
  tbb::parallel_for(tbb::blocked_range<uint32_t>(0, impl.face_count, 4096), [&](const tbb::blocked_range<uint32_t>& r) {
    for (uint32_t f = r.begin(); f < r.end(); ++f)
      state.d2[f] = faceDistance2(a, impl.faces[f], face_cell[f], kOneThird);
  });
  initializeCuts(state);
  return state;
}

void EnergyReassignment::initializeCuts(ReassignmentState& state) const {
  const auto& impl = *impl_;
  const auto& m = *impl.m;
  if (state.face_cell.size() != impl.face_count)
    throwSize("state.face_cell", state.face_cell.size(), impl.face_count, "face");
  state.cut.resize(impl.edge_count);
  state.cut_count.resize(impl.face_count);
  tbb::parallel_for(tbb::blocked_range<uint32_t>(0, impl.edge_count, 4096), [&](const tbb::blocked_range<uint32_t>& r) {
    for (uint32_t e = r.begin(); e < r.end(); ++e) state.cut[e] = m.isCut(e, state.face_cell) ? 1 : 0;
  });
  tbb::parallel_for(tbb::blocked_range<uint32_t>(0, impl.face_count, 4096), [&](const tbb::blocked_range<uint32_t>& r) {
    for (uint32_t f = r.begin(); f < r.end(); ++f) {
      uint32_t n = 0;
      for (uint32_t k = m.face_edge_offsets[f]; k < m.face_edge_offsets[f + 1]; ++k)
        n += state.cut[m.face_edges_in_range[k]];
      state.cut_count[f] = n;
    }
  });
}

std::size_t EnergyReassignment::run(const GeodesicField& field, const std::vector<GeodesicSource>& generators,
                                    double lambda, int passes, ReassignmentState& state, int min_owned_neighbors) {
  auto& impl = *impl_;
  if (min_owned_neighbors < 1 || min_owned_neighbors > 3)
    throw InputError("energy reassignment: min_owned_neighbors = " + std::to_string(min_owned_neighbors) + " must be 1, 2 or 3");
  if (!(lambda >= 0) || !std::isfinite(lambda))
    throw InputError("energy reassignment: lambda = " + std::to_string(lambda) + " must be finite and >= 0");
  if (passes < 0) throw InputError("energy reassignment: passes = " + std::to_string(passes) + " must be >= 0");
  if (state.d2.size() != impl.face_count) throwSize("state.d2", state.d2.size(), impl.face_count, "face");
  if (state.cut.size() != impl.edge_count) throwSize("state.cut", state.cut.size(), impl.edge_count, "edge");
  if (state.cut_count.size() != impl.face_count)
    throwSize("state.cut_count", state.cut_count.size(), impl.face_count, "face");
  std::vector<VertexLabels> vertices;
  std::vector<gpu::Float4> points;
  impl.prepare(field, generators, state.face_cell, vertices, points);
  if (passes == 0) return 0;
  const uint32_t min_owned = uint32_t(min_owned_neighbors);
  if (impl.backend == gpu::Backend::Gpu) return impl.runGpu(vertices, points, float(lambda), passes, min_owned, state);
  return impl.runNative(impl.arrays(vertices, points, &state), float(lambda), passes, min_owned);
}

std::size_t EnergyReassignment::Impl::runNative(const Arrays& a, float lambda, int passes, uint32_t min_owned) const {
  std::size_t total = 0;
  for (int pass = 0; pass < passes; ++pass) {
    std::size_t moved = 0;
    // One class at a time: its faces touch disjoint state, so the order within it does not matter.
    for (std::size_t c = 0; c + 1 < class_offsets.size(); ++c)
      moved += tbb::parallel_reduce(
          tbb::blocked_range<uint32_t>(class_offsets[c], class_offsets[c + 1], 256), std::size_t(0),
          [&](const tbb::blocked_range<uint32_t>& r, std::size_t n) {
            for (uint32_t i = r.begin(); i < r.end(); ++i)
              n += relocate(a, class_faces[i], lambda, kMoveThreshold, kOneThird, min_owned);
            return n;
          },
          [](std::size_t x, std::size_t y) { return x + y; });
    total += moved;
    if (moved == 0) break;
  }
  return total;
}

std::size_t EnergyReassignment::Impl::runGpu(const std::vector<VertexLabels>& vertex_labels,
                                             const std::vector<gpu::Float4>& points, float lambda, int passes,
                                             uint32_t min_owned, ReassignmentState& state) {
  auto& g = *gpu;
  if (!g.generators || g.generators->size() < points.size())
    g.generators.emplace(*g.context, points.size(), "energy_reassignment/generators");
  g.generators->upload(points);
  g.vertices.upload(vertex_labels);
  g.face_cell.upload(state.face_cell);
  g.d2.upload(state.d2);
  g.cut.upload(std::vector<uint32_t>(state.cut.begin(), state.cut.end()));
  g.cut_count.upload(state.cut_count);

  gpu::CommandRecorder rec(*g.context);
  std::size_t total = 0;
  int done = 0;
  last_gpu_ms = 0;
  while (done < passes) {
    const uint32_t batch = uint32_t(std::min<int>(int(kPassesPerSubmit), passes - done));
    rec.fill(g.moves.buffer(), 0);
    for (uint32_t p = 0; p < batch; ++p)
      for (std::size_t c = 0; c + 1 < class_offsets.size(); ++c) {
        const ClassPush push{class_offsets[c], class_offsets[c + 1] - class_offsets[c], p, lambda, kMoveThreshold,
                             kOneThird, min_owned};
        if (push.class_size) g.record(rec, push);
      }
    last_gpu_ms += rec.submitAndWait().total_gpu_ms;
    // Passes after the first one without a move find the same state and move nothing either: the
    // result is the state after that pass, as on the native path.
    const std::vector<uint32_t> moves = g.moves.download(0, batch);
    bool still = true;
    for (uint32_t p = 0; p < batch && still; ++p) {
      total += moves[p];
      still = moves[p] != 0;
    }
    done += int(batch);
    if (!still) break;
  }
  state.face_cell = g.face_cell.download();
  state.d2 = g.d2.download();
  const std::vector<uint32_t> cut = g.cut.download();
  state.cut.assign(cut.begin(), cut.end());
  state.cut_count = g.cut_count.download();
  return total;
}

}  // namespace castforge::pattern
