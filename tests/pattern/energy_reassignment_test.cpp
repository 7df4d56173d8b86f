#include "pattern/energy_reassignment.h"

#include <gtest/gtest.h>
#include <tbb/global_control.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <memory>
#include <numeric>
#include <random>
#include <string>

#include "../gpu/gpu_test_support.h"
#include "core/error.h"
#include "core/random.h"
#include "mesh/mesh_topology.h"
#include "pattern/pattern_test_meshes.h"
#include "pattern/detail/hollowed_voronoi_impl.h"
#include "sample/body_part.h"

using namespace castforge;
using namespace castforge::pattern;

namespace {

using Clock = std::chrono::steady_clock;
double msSince(Clock::time_point t) { return std::chrono::duration<double, std::milli>(Clock::now() - t).count(); }

using castforge::test::square;

/// A mesh, random generators, their geodesic Voronoi field and a non-uniform C (and rho = ((4 - C) / 6)^2
/// as in the papers' Eq. 2).
struct Scene {
  std::string name;
  mesh::TriangleMesh mesh;
  std::unique_ptr<HollowedVoronoi> hvt;
  std::vector<double> C, rho;            // per vertex
  std::vector<double> face_C, face_rho;  // per face: vertex means, as optimizePattern computes them
  std::vector<GeodesicSource> generators;
  GeodesicField field;
};

std::unique_ptr<Scene> makeScene(std::string name, mesh::TriangleMesh mesh, std::size_t cells, uint64_t seed,
                                 double r = 1.5) {
  auto s = std::make_unique<Scene>();
  s->name = std::move(name);
  s->mesh = std::move(mesh);
  const auto& m = s->mesh;
  s->hvt = std::make_unique<HollowedVoronoi>(m, r);
  const std::size_t V = m.vertexCount(), F = m.faceCount();
  s->C.resize(V);
  s->rho.resize(V);
  for (std::size_t v = 0; v < V; ++v) {
    const auto& p = m.positions[v];
    s->C[v] = 0.5 + 3 * std::sin(p.x() / 7) * std::cos(p.y() / 9 + p.z() / 11);  // [-2.5, 3.5]
    s->rho[v] = (4 - s->C[v]) / 6 * ((4 - s->C[v]) / 6);
  }
  s->face_C.resize(F);
  s->face_rho.resize(F);
  std::vector<double> cumulative(F);
  double total = 0;
  for (std::size_t f = 0; f < F; ++f) {
    const auto& t = m.triangles[f];
    s->face_C[f] = (s->C[t[0]] + s->C[t[1]] + s->C[t[2]]) / 3.0;
    s->face_rho[f] = (s->rho[t[0]] + s->rho[t[1]] + s->rho[t[2]]) / 3.0;
    cumulative[f] = total += mesh::faceArea(m, f);
  }
  // Area-uniform faces (distinct), a uniform barycentric point on each.
  std::mt19937_64 rng(seed);
  std::vector<uint8_t> taken(F, 0);
  while (s->generators.size() < cells) {
    const double u = unitInterval(rng) * total;
    const uint32_t f = uint32_t(
        std::min<std::size_t>(std::upper_bound(cumulative.begin(), cumulative.end(), u) - cumulative.begin(), F - 1));
    if (taken[f]) continue;
    taken[f] = 1;
    double a = unitInterval(rng), b = unitInterval(rng);
    if (a + b > 1) a = 1 - a, b = 1 - b;
    const auto& t = m.triangles[f];
    s->generators.push_back({f, (1 - a - b) * m.positions[t[0]] + a * m.positions[t[1]] + b * m.positions[t[2]]});
  }
  GeodesicVoronoiSolver solver(m, {.backend = gpu::Backend::Cpu});
  s->field = solver.solvePoints(s->generators);
  for (uint32_t l : s->field.face_label) EXPECT_NE(l, kNoLabel);
  return s;
}

/// The forearm sample; a coarse one needs a wider band than r = 1.5 mm to reach past a triangle's own edges.
std::unique_ptr<Scene> tube(std::size_t triangles, std::size_t cells, double r = 1.5) {
  return makeScene("forearm sample", sample::generateSample(sample::BodyPart::Forearm, {.target_triangles = triangles}),
                   cells, 11, r);
}

// ---- A straightforward reference, in double, from scratch ----

/// Squared distance from face f's centroid to generator k as optimizePattern defines it: the mean of
/// the corners' distances to k where k is in their best two, else the straight line.
double referenceDistance2(const Scene& s, uint32_t f, uint32_t k) {
  const auto& t = s.mesh.triangles[f];
  double sum = 0;
  int n = 0;
  for (uint32_t v : t) {
    if (s.field.label[v] == k) {
      sum += s.field.distance[v];
      ++n;
    } else if (s.field.second_label[v] == k) {
      sum += s.field.second_distance[v];
      ++n;
    }
  }
  const double d = n ? sum / n : (s.hvt->impl().centroid[f] - s.generators[k].point).norm();
  return d * d;
}

/// E = E_P + lambda E_T of a tessellation, the band evaluated from scratch.
double energy(const Scene& s, const std::vector<uint32_t>& face_cell, const std::vector<double>& d2, double lambda) {
  Tessellation t;
  t.face_cell = face_cell;
  t.face_band = s.hvt->band(face_cell);
  return s.hvt->energies(t, d2, s.C, s.rho, lambda).E;
}

std::vector<double> toDouble(const std::vector<float>& v) { return {v.begin(), v.end()}; }

/// cut and cut_count recomputed from face_cell without the library's helpers, and the band they imply
/// equal to HollowedVoronoi::band.
void expectCutsFromScratch(const Scene& s, const ReassignmentState& state) {
  const auto& m = s.hvt->impl();
  const auto& topo = m.topo;
  std::vector<uint8_t> cut(topo.edgeCount());
  for (std::size_t e = 0; e < cut.size(); ++e) {
    const uint32_t begin = topo.edge_face_offsets[e], end = topo.edge_face_offsets[e + 1];
    bool differs = end - begin < 2;
    for (uint32_t k = begin + 1; k < end; ++k)
      differs = differs || state.face_cell[topo.edge_faces[k]] != state.face_cell[topo.edge_faces[begin]];
    cut[e] = differs;
  }
  EXPECT_EQ(state.cut, cut);
  std::vector<uint32_t> count(s.mesh.faceCount(), 0);
  for (std::size_t f = 0; f < count.size(); ++f)
    for (uint32_t k = m.face_edge_offsets[f]; k < m.face_edge_offsets[f + 1]; ++k)
      count[f] += cut[m.face_edges_in_range[k]];
  EXPECT_EQ(state.cut_count, count);
  const auto band = s.hvt->band(state.face_cell);
  for (std::size_t f = 0; f < count.size(); ++f) ASSERT_EQ(band[f], count[f] > 0 ? 1 : 0) << "face " << f;
}

bool sameBits(const std::vector<float>& a, const std::vector<float>& b) {
  return a.size() == b.size() && (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0);
}

void expectIdentical(const ReassignmentState& a, const ReassignmentState& b) {
  EXPECT_EQ(a.face_cell, b.face_cell);
  EXPECT_TRUE(sameBits(a.d2, b.d2));
  EXPECT_EQ(a.cut, b.cut);
  EXPECT_EQ(a.cut_count, b.cut_count);
}

/// Faces in the order a pass visits them: by colour, ascending within a colour.
std::vector<uint32_t> classOrder(const EnergyReassignment& kernel) {
  const auto& colour = kernel.faceColours();
  std::vector<uint32_t> order(colour.size());
  std::iota(order.begin(), order.end(), 0u);
  std::stable_sort(order.begin(), order.end(), [&](uint32_t a, uint32_t b) { return colour[a] < colour[b]; });
  return order;
}

/// Runs the native kernel pass by pass and replays each pass sequentially in class order, evaluating
/// E from scratch (in double) for every candidate move of every face: each move the kernel applied
/// lowered E and was the best candidate, no face it left alone had a move that lowers E, the cut state
/// matches a recomputation, and E did not increase over the pass. Tolerances cover the kernel's
/// float arithmetic: 1e-5 of the magnitude of the terms a move changes.
void checkAgainstSequentialReference(const Scene& s, double lambda, int passes) {
  EnergyReassignment kernel(*s.hvt, s.face_C, s.face_rho, gpu::Backend::Cpu);
  const auto& m = s.hvt->impl();
  const std::size_t F = s.mesh.faceCount();
  ReassignmentState state = kernel.initialState(s.field, s.generators, s.field.face_label);
  std::vector<double> d2(F);
  for (uint32_t f = 0; f < F; ++f) {
    d2[f] = referenceDistance2(s, f, state.face_cell[f]);
    ASSERT_NEAR(state.d2[f], d2[f], 1e-6 * d2[f] + 1e-9) << "face " << f;
  }
  expectCutsFromScratch(s, state);
  // |C| A summed over the faces a move of f can take into or out of the band (for the tolerance).
  std::vector<double> band_scale(F, 0.0);
  for (uint32_t f = 0; f < F; ++f)
    for (int k = 0; k < 3; ++k) {
      const uint32_t e = m.topo.face_edges[3 * f + k];
      if (e == mesh::kInvalid) continue;
      for (uint32_t q = m.edge_face_offsets[e]; q < m.edge_face_offsets[e + 1]; ++q) {
        const uint32_t g = m.edge_faces_in_range[q];
        band_scale[f] += std::abs(s.face_C[g]) * m.area[g];
      }
    }
  const std::vector<uint32_t> order = classOrder(kernel);
  std::size_t total = 0;
  for (int pass = 0; pass < passes; ++pass) {
    const ReassignmentState before = state;
    const std::size_t moves = kernel.run(s.field, s.generators, lambda, 1, state);
    std::vector<uint32_t> cell = before.face_cell;
    double E = energy(s, cell, d2, lambda);
    const double E_start = E;
    double tolerance_sum = 0;
    std::size_t replayed = 0, lowering_missed = 0, not_best = 0, raising = 0;
    for (uint32_t f : order) {
      std::vector<uint32_t> candidates;
      for (int k = 0; k < 3; ++k) {
        const uint32_t g = m.topo.face_neighbors[3 * f + k];
        if (g != mesh::kInvalid && cell[g] != cell[f] &&
            std::find(candidates.begin(), candidates.end(), cell[g]) == candidates.end())
          candidates.push_back(cell[g]);
      }
      const bool moved = state.face_cell[f] != before.face_cell[f];
      if (candidates.empty()) {
        ASSERT_FALSE(moved) << "face " << f << " moved without a neighbouring cell";
        continue;
      }
      const uint32_t own = cell[f];
      const double own_d2 = d2[f];
      double best_delta = INFINITY, chosen_delta = INFINITY, chosen_d2 = 0, scale = 0;
      for (uint32_t j : candidates) {
        cell[f] = j;
        d2[f] = referenceDistance2(s, f, j);
        const double delta = energy(s, cell, d2, lambda) - E;
        scale = std::max(scale, s.face_rho[f] * m.area[f] * (own_d2 + d2[f]) + lambda * band_scale[f]);
        best_delta = std::min(best_delta, delta);
        if (moved && j == state.face_cell[f]) chosen_delta = delta, chosen_d2 = d2[f];
      }
      cell[f] = own;
      d2[f] = own_d2;
      const double tolerance = 1e-5 * scale + 1e-9;
      if (!moved) {
        lowering_missed += best_delta < -tolerance;
        continue;
      }
      ASSERT_LT(chosen_delta, INFINITY) << "face " << f << " moved to cell " << state.face_cell[f]
                                        << ", not a neighbouring one";
      raising += !(chosen_delta < tolerance);
      not_best += chosen_delta > best_delta + tolerance;
      ASSERT_NEAR(state.d2[f], chosen_d2, 1e-6 * chosen_d2 + 1e-9) << "face " << f;
      cell[f] = state.face_cell[f];
      d2[f] = chosen_d2;
      E += chosen_delta;
      tolerance_sum += tolerance;
      ++replayed;
    }
    EXPECT_EQ(raising, 0u) << "moves that raised E";
    EXPECT_EQ(not_best, 0u) << "moves that were not the best candidate";
    EXPECT_EQ(lowering_missed, 0u) << "faces left alone that had a move lowering E";
    EXPECT_EQ(replayed, moves);
    EXPECT_EQ(cell, state.face_cell);
    expectCutsFromScratch(s, state);
    const double E_end = energy(s, state.face_cell, d2, lambda);
    std::printf("  %s, %zu faces, lambda %g, pass %d: %zu moves, E %.6f -> %.6f\n", s.name.c_str(), F, lambda, pass + 1,
                moves, E_start, E_end);
    EXPECT_LE(E_end, E_start + tolerance_sum);
    if (pass == 0) {
      EXPECT_GT(moves, 0u);
    }
    total += moves;
    if (moves == 0) break;
  }
  EXPECT_GT(total, 0u);
}

/// Two faces of one colour must never share an edge (each reads the other's cell and both write
/// that edge's cut flag) nor have a common face within r of their edges (both update its cut count).
void expectValidColouring(const Scene& s, const EnergyReassignment& kernel) {
  const auto& m = s.hvt->impl();
  const std::size_t F = s.mesh.faceCount();
  const auto& colour = kernel.faceColours();
  ASSERT_EQ(colour.size(), F);
  std::vector<std::vector<uint32_t>> on_edges(F), affected(F);
  for (uint32_t f = 0; f < F; ++f) {
    for (int k = 0; k < 3; ++k) {
      const uint32_t e = m.topo.face_edges[3 * f + k];
      if (e == mesh::kInvalid) continue;
      for (uint32_t q = m.topo.edge_face_offsets[e]; q < m.topo.edge_face_offsets[e + 1]; ++q)
        on_edges[f].push_back(m.topo.edge_faces[q]);
      for (uint32_t q = m.edge_face_offsets[e]; q < m.edge_face_offsets[e + 1]; ++q)
        affected[f].push_back(m.edge_faces_in_range[q]);
    }
    std::sort(affected[f].begin(), affected[f].end());
    affected[f].erase(std::unique(affected[f].begin(), affected[f].end()), affected[f].end());
  }
  std::size_t pairs = 0, used = 0;
  for (uint32_t f = 0; f < F; ++f) {
    ASSERT_LT(colour[f], kernel.colourCount());
    for (uint32_t h = f + 1; h < F; ++h) {
      if (colour[f] != colour[h]) continue;
      ++pairs;
      ASSERT_EQ(std::count(on_edges[f].begin(), on_edges[f].end(), h), 0)
          << "faces " << f << " and " << h << " share an edge";
      std::vector<uint32_t> common;
      std::set_intersection(affected[f].begin(), affected[f].end(), affected[h].begin(), affected[h].end(),
                            std::back_inserter(common));
      ASSERT_TRUE(common.empty()) << "faces " << f << " and " << h << " (colour " << colour[f] << ") both reach face "
                                  << common[0];
    }
  }
  std::vector<uint8_t> seen(kernel.colourCount(), 0);
  for (uint32_t c : colour) seen[c] = 1;
  for (uint8_t x : seen) used += x;
  EXPECT_EQ(used, kernel.colourCount()) << "every colour is used";
  std::printf("  %s, %zu faces: %zu colours, %zu same-colour pairs checked\n", s.name.c_str(), F, kernel.colourCount(),
              pairs);
}

void conformance(const Scene& s, int passes) {
  CASTFORGE_REQUIRE_VULKAN(ctx);
  auto start = Clock::now();
  EnergyReassignment native(*s.hvt, s.face_C, s.face_rho, gpu::Backend::Cpu);
  const double build_ms = msSince(start);
  EnergyReassignment vulkan(*s.hvt, s.face_C, s.face_rho, gpu::Backend::Gpu);
  ASSERT_EQ(native.backend(), gpu::Backend::Cpu);
  ASSERT_EQ(vulkan.backend(), gpu::Backend::Gpu);
  EXPECT_EQ(native.faceColours(), vulkan.faceColours());  // the colouring is deterministic
  // lambda 0 and 75 without restriction, and 75 with the notch rule of the Lloyd loop (2 owned neighbours).
  for (auto [lambda, min_owned] : {std::pair{0.0, 1}, std::pair{75.0, 1}, std::pair{75.0, 2}}) {
    const ReassignmentState initial = native.initialState(s.field, s.generators, s.field.face_label);
    ReassignmentState a = initial, b = initial;
    start = Clock::now();
    const std::size_t moves_native = native.run(s.field, s.generators, lambda, passes, a, min_owned);
    const double native_ms = msSince(start);
    start = Clock::now();
    const std::size_t moves_vulkan = vulkan.run(s.field, s.generators, lambda, passes, b, min_owned);
    const double vulkan_ms = msSince(start);
    std::printf(
        "  %s, %zu faces, %zu cells, %zu colours (built in %.0f ms), lambda %g, min owned %d, %d passes: %zu moves; "
        "native %.1f ms, Vulkan (%s) %.1f ms\n",
        s.name.c_str(), s.mesh.faceCount(), s.generators.size(), native.colourCount(), build_ms, lambda, min_owned, passes,
        moves_native, native_ms, ctx->device().name.c_str(), vulkan_ms);
    EXPECT_GT(moves_native, 0u);
    EXPECT_EQ(moves_native, moves_vulkan);
    expectIdentical(a, b);
    expectCutsFromScratch(s, a);
    // E in double did not increase (the moves lowered E in float; allow that rounding).
    const double E0 = energy(s, initial.face_cell, toDouble(initial.d2), lambda);
    const double E1 = energy(s, a.face_cell, toDouble(a.d2), lambda);
    EXPECT_LT(E1, E0 + 1e-6 * std::abs(E0));
  }
  // More passes than one submit records (8): the move counters decide between submits.
  const ReassignmentState initial = native.initialState(s.field, s.generators, s.field.face_label);
  ReassignmentState a = initial, b = initial;
  const std::size_t moves = native.run(s.field, s.generators, 75, 12, a);
  EXPECT_EQ(vulkan.run(s.field, s.generators, 75, 12, b), moves);
  expectIdentical(a, b);
}

}  // namespace

TEST(EnergyReassignment, vulkan_and_native_agree_bit_for_bit_on_a_flat_patch) {
  const auto s = makeScene("flat patch", square(60, 120), 200, 3);  // 28,800 faces of 0.5 mm
  conformance(*s, 3);
}

TEST(EnergyReassignment, vulkan_and_native_agree_bit_for_bit_on_a_forearm_tube) {
  const auto s = tube(30000, 250);
  conformance(*s, 3);
}

TEST(EnergyReassignment, native_result_does_not_depend_on_the_thread_count) {
  const auto s = makeScene("flat patch", square(40, 80), 100, 5);
  EnergyReassignment kernel(*s->hvt, s->face_C, s->face_rho, gpu::Backend::Cpu);
  const ReassignmentState initial = kernel.initialState(s->field, s->generators, s->field.face_label);
  ReassignmentState a = initial, b = initial;
  const std::size_t moves = kernel.run(s->field, s->generators, 75, 3, a);
  {
    tbb::global_control one(tbb::global_control::max_allowed_parallelism, 1);
    EXPECT_EQ(kernel.run(s->field, s->generators, 75, 3, b), moves);
  }
  expectIdentical(a, b);
}

TEST(EnergyReassignment, native_moves_lower_E_of_a_sequential_reference_on_a_flat_patch) {
  const auto s = makeScene("flat patch", square(30, 40), 25, 9);  // 3,200 faces of 0.75 mm
  for (double lambda : {0.0, 75.0}) checkAgainstSequentialReference(*s, lambda, 3);
}

TEST(EnergyReassignment, native_moves_lower_E_of_a_sequential_reference_on_a_coarse_tube) {
  const auto s = tube(3000, 30, 6.0);  // 2,944 faces of ~5 mm
  for (double lambda : {0.0, 75.0}) checkAgainstSequentialReference(*s, lambda, 3);
}

TEST(EnergyReassignment, colouring_separates_faces_that_share_state) {
  const auto flat = makeScene("flat patch", square(20, 24), 10, 1);  // 1,152 faces of 0.83 mm
  expectValidColouring(*flat, EnergyReassignment(*flat->hvt, flat->face_C, flat->face_rho, gpu::Backend::Cpu));
  const auto coarse = tube(2000, 10, 6.0);
  expectValidColouring(*coarse, EnergyReassignment(*coarse->hvt, coarse->face_C, coarse->face_rho, gpu::Backend::Cpu));
  // A fin on an interior edge: three faces on one (non-manifold) edge must get three colours.
  auto fin = square(10, 10);
  const uint32_t a = fin.triangles[100][0], b = fin.triangles[100][1];
  fin.positions.emplace_back((fin.positions[a] + fin.positions[b]) / 2 + Eigen::Vector3d(0, 0, 1));
  fin.triangles.push_back({a, b, uint32_t(fin.positions.size() - 1)});
  const auto finned = makeScene("patch with a fin", std::move(fin), 5, 2);
  expectValidColouring(*finned, EnergyReassignment(*finned->hvt, finned->face_C, finned->face_rho, gpu::Backend::Cpu));
}

TEST(EnergyReassignment, rejects_inputs_that_do_not_match_the_mesh) {
  const auto s = makeScene("flat patch", square(10, 10), 4, 1);
  EXPECT_THROW(EnergyReassignment(*s->hvt, std::vector<double>(3, 0.0), s->face_rho, gpu::Backend::Cpu), InputError);
  auto nan_rho = s->face_rho;
  nan_rho[7] = NAN;
  EXPECT_THROW(EnergyReassignment(*s->hvt, s->face_C, nan_rho, gpu::Backend::Cpu), InputError);
  EnergyReassignment kernel(*s->hvt, s->face_C, s->face_rho, gpu::Backend::Cpu);
  const ReassignmentState good = kernel.initialState(s->field, s->generators, s->field.face_label);
  auto state = good;
  EXPECT_THROW(kernel.run(s->field, s->generators, -1, 1, state), InputError);
  EXPECT_THROW(kernel.run(s->field, s->generators, 75, -1, state), InputError);
  state.face_cell[3] = uint32_t(s->generators.size());
  EXPECT_THROW(kernel.run(s->field, s->generators, 75, 1, state), InputError);
  state = good;
  state.cut.pop_back();
  EXPECT_THROW(kernel.run(s->field, s->generators, 75, 1, state), InputError);
  state = good;
  GeodesicField short_field = s->field;
  short_field.second_label.pop_back();
  EXPECT_THROW(kernel.run(short_field, s->generators, 75, 1, state), InputError);
  EXPECT_EQ(kernel.run(s->field, s->generators, 75, 0, state), 0u);
  expectIdentical(state, good);
}
