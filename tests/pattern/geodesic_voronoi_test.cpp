#include "pattern/geodesic_voronoi.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <map>
#include <random>

#include "../gpu/gpu_test_support.h"
#include "core/error.h"
#include "sample/body_part.h"

using namespace castforge;
using namespace castforge::pattern;

namespace {

constexpr double kPi = 3.14159265358979323846;

// Rows of near-equilateral triangles, every other row shifted by half an edge: x = (k + (j odd) / 2) s,
// y = j s sqrt(3) / 2. `wrap` closes the rows into rings (an open tube is built from this by wrapping
// x around a circle).
mesh::TriangleMesh staggeredGrid(int columns, int rows, double s, bool wrap) {
  mesh::TriangleMesh m;
  const double h = s * std::sqrt(3.0) / 2;
  for (int j = 0; j <= rows; ++j)
    for (int k = 0; k < columns; ++k) m.positions.push_back({(k + 0.5 * (j % 2)) * s, j * h, 0});
  auto id = [&](int j, int k) { return uint32_t(j * columns + (wrap ? (k % columns) : k)); };
  const int last = wrap ? columns : columns - 1;
  for (int j = 0; j < rows; ++j)
    for (int k = 0; k < last; ++k) {
      if (j % 2 == 0) {
        m.triangles.push_back({id(j, k), id(j, k + 1), id(j + 1, k)});
        m.triangles.push_back({id(j + 1, k), id(j, k + 1), id(j + 1, k + 1)});
      } else {
        m.triangles.push_back({id(j, k), id(j + 1, k + 1), id(j + 1, k)});
        m.triangles.push_back({id(j, k), id(j, k + 1), id(j + 1, k + 1)});
      }
    }
  return m;
}

// Open tube of radius R along z: the staggered grid wrapped around the circle, ~2 columns rows faces.
mesh::TriangleMesh cylinder(double radius, int columns, int rows, double* edge) {
  const double s = 2 * kPi * radius / columns;
  mesh::TriangleMesh m = staggeredGrid(columns, rows, s, true);
  for (auto& p : m.positions) {
    const double theta = p.x() / radius;
    p = Eigen::Vector3d(radius * std::cos(theta), radius * std::sin(theta), p.y());
  }
  *edge = s;
  return m;
}

// Icosahedron subdivided `levels` times, vertices projected onto the sphere: 20 * 4^levels faces.
mesh::TriangleMesh icosphere(double radius, int levels, double* edge) {
  const double t = (1 + std::sqrt(5.0)) / 2;
  mesh::TriangleMesh m;
  m.positions = {{-1, t, 0}, {1, t, 0}, {-1, -t, 0}, {1, -t, 0}, {0, -1, t}, {0, 1, t},
                 {0, -1, -t}, {0, 1, -t}, {t, 0, -1}, {t, 0, 1}, {-t, 0, -1}, {-t, 0, 1}};
  m.triangles = {{0, 11, 5}, {0, 5, 1},  {0, 1, 7},   {0, 7, 10}, {0, 10, 11}, {1, 5, 9}, {5, 11, 4},
                 {11, 10, 2}, {10, 7, 6}, {7, 1, 8},   {3, 9, 4},  {3, 4, 2},   {3, 2, 6}, {3, 6, 8},
                 {3, 8, 9},  {4, 9, 5},  {2, 4, 11},  {6, 2, 10}, {8, 6, 7},   {9, 8, 1}};
  for (int level = 0; level < levels; ++level) {
    std::map<std::pair<uint32_t, uint32_t>, uint32_t> midpoints;
    auto mid = [&](uint32_t a, uint32_t b) {
      auto key = std::minmax(a, b);
      auto [it, inserted] = midpoints.try_emplace(key, uint32_t(m.positions.size()));
      if (inserted) m.positions.push_back((m.positions[a] + m.positions[b]) / 2);
      return it->second;
    };
    std::vector<std::array<uint32_t, 3>> next;
    for (const auto& f : m.triangles) {
      const uint32_t ab = mid(f[0], f[1]), bc = mid(f[1], f[2]), ca = mid(f[2], f[0]);
      next.insert(next.end(), {{f[0], ab, ca}, {f[1], bc, ab}, {f[2], ca, bc}, {ab, bc, ca}});
    }
    m.triangles = std::move(next);
    for (auto& p : m.positions) p = p.normalized();
  }
  for (auto& p : m.positions) p *= radius;
  double total = 0;
  for (const auto& f : m.triangles) total += (m.positions[f[0]] - m.positions[f[1]]).norm();
  *edge = total / double(m.faceCount());
  return m;
}

Eigen::Vector3d centroid(const mesh::TriangleMesh& m, uint32_t f) {
  const auto& t = m.triangles[f];
  return (m.positions[t[0]] + m.positions[t[1]] + m.positions[t[2]]) / 3;
}

/// The face whose centroid is nearest to p.
uint32_t nearestFace(const mesh::TriangleMesh& m, const Eigen::Vector3d& p) {
  uint32_t best = 0;
  for (uint32_t f = 1; f < m.faceCount(); ++f)
    if ((centroid(m, f) - p).squaredNorm() < (centroid(m, best) - p).squaredNorm()) best = f;
  return best;
}

GeodesicVoronoiOptions withBackend(gpu::Backend backend) {
  GeodesicVoronoiOptions o;
  o.backend = backend;
  return o;
}

struct ErrorStats {
  double mean = 0, max = 0;
  std::size_t count = 0;
};

/// Relative error of values[i] against exact(i) over the i < count with exact(i) > min_distance.
template <class Exact>
ErrorStats relativeErrors(const std::vector<float>& values, std::size_t count, double min_distance, Exact exact) {
  ErrorStats s;
  for (std::size_t i = 0; i < count; ++i) {
    const double truth = exact(i);
    if (truth <= min_distance) continue;
    const double e = std::abs(double(values[i]) - truth) / truth;
    s.mean += e;
    s.max = std::max(s.max, e);
    ++s.count;
  }
  if (s.count) s.mean /= double(s.count);
  return s;
}

bool sameBits(const std::vector<float>& a, const std::vector<float>& b) {
  return a.size() == b.size() && (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0);
}

void expectIdentical(const GeodesicField& a, const GeodesicField& b) {
  EXPECT_TRUE(sameBits(a.distance, b.distance));
  EXPECT_TRUE(sameBits(a.second_distance, b.second_distance));
  EXPECT_TRUE(sameBits(a.face_distance, b.face_distance));
  EXPECT_EQ(a.label, b.label);
  EXPECT_EQ(a.second_label, b.second_label);
  EXPECT_EQ(a.face_label, b.face_label);
  EXPECT_EQ(a.sweeps, b.sweeps);
}

// Single source on a mesh with an analytic geodesic distance exact(point), on one backend: the
// issue's bounds at the vertices, and the same bounds for the face distances at the centroids.
template <class Exact>
void checkSingleSource(const char* what, const mesh::TriangleMesh& m, double edge, gpu::Backend backend, uint32_t face,
                       Exact exact) {
  GeodesicVoronoiSolver solver(m, withBackend(backend));
  const GeodesicField field = solver.solvePoints({{.face = face, .point = centroid(m, face)}});
  EXPECT_EQ(field.backend, gpu::backendName(backend));
  const ErrorStats s = relativeErrors(field.distance, m.vertexCount(), 3 * edge, [&](std::size_t v) { return exact(m.positions[v]); });
  const ErrorStats fs = relativeErrors(field.face_distance, m.faceCount(), 3 * edge, [&](std::size_t f) {
    return exact(centroid(m, uint32_t(f)));
  });
  std::printf("  %s, %zu faces, %s backend: relative error over %zu vertices beyond 3 edges mean %.4f %% max %.4f %%, "
              "over %zu face centroids mean %.4f %% max %.4f %%; %d sweeps\n",
              what, m.faceCount(), field.backend.c_str(), s.count, 100 * s.mean, 100 * s.max, fs.count, 100 * fs.mean,
              100 * fs.max, field.sweeps);
  EXPECT_GT(s.count, m.vertexCount() * 9 / 10);
  EXPECT_LT(s.mean, 0.01);
  EXPECT_LT(s.max, 0.05);
  EXPECT_LT(fs.mean, 0.01);
  EXPECT_LT(fs.max, 0.05);
  EXPECT_EQ(field.face_distance[face], 0.0f);  // the source is that face's centroid
  for (std::size_t v = 0; v < m.vertexCount(); ++v) ASSERT_EQ(field.label[v], 0u) << "vertex " << v;
  for (std::size_t f = 0; f < m.faceCount(); ++f) ASSERT_EQ(field.face_label[f], 0u) << "face " << f;
}

void cylinderSingleSource(gpu::Backend backend) {
  const double R = 40;
  double edge = 0;
  const mesh::TriangleMesh m = cylinder(R, 150, 100, &edge);  // 30,000 faces, 145 mm long
  const uint32_t face = nearestFace(m, {R, 0, 60});
  const Eigen::Vector3d s = centroid(m, face);
  const double theta_s = std::atan2(s.y(), s.x());
  checkSingleSource("cylinder R 40 mm", m, edge, backend, face, [&](const Eigen::Vector3d& p) {
    const double dtheta = std::remainder(std::atan2(p.y(), p.x()) - theta_s, 2 * kPi);
    return std::hypot(R * dtheta, p.z() - s.z());
  });
}

void sphereSingleSource(gpu::Backend backend) {
  const double R = 40;
  double edge = 0;
  const mesh::TriangleMesh m = icosphere(R, 5, &edge);  // 20,480 faces
  const uint32_t face = 1234;
  const Eigen::Vector3d s = centroid(m, face).normalized();
  checkSingleSource("icosphere R 40 mm", m, edge, backend, face, [&](const Eigen::Vector3d& p) {
    return R * std::acos(std::clamp(p.normalized().dot(s), -1.0, 1.0));
  });
}

}  // namespace

TEST(GeodesicVoronoi, cylinder_single_source_matches_analytic_geodesic_native) { cylinderSingleSource(gpu::Backend::Cpu); }

TEST(GeodesicVoronoi, cylinder_single_source_matches_analytic_geodesic_vulkan) {
  CASTFORGE_REQUIRE_VULKAN(ctx);
  cylinderSingleSource(gpu::Backend::Gpu);
}

TEST(GeodesicVoronoi, sphere_single_source_matches_analytic_geodesic_native) { sphereSingleSource(gpu::Backend::Cpu); }

TEST(GeodesicVoronoi, sphere_single_source_matches_analytic_geodesic_vulkan) {
  CASTFORGE_REQUIRE_VULKAN(ctx);
  sphereSingleSource(gpu::Backend::Gpu);
}

// On a plane the geodesic Voronoi diagram of two points is split by their perpendicular bisector:
// every vertex and face centroid farther than one edge length from it takes the nearer source.
TEST(GeodesicVoronoi, two_sources_on_a_plane_split_along_the_perpendicular_bisector) {
  CASTFORGE_REQUIRE_VULKAN(ctx);
  const double s = 1.4;
  const mesh::TriangleMesh m = staggeredGrid(90, 100, s, false);  // 124 x 121 mm, 17,800 faces
  const Eigen::Vector3d p0(40, 50, 0), p1(85, 75, 0);
  const std::vector<GeodesicSource> sources{{nearestFace(m, p0), p0}, {nearestFace(m, p1), p1}};
  // Sources must lie on their faces: use the centroids themselves.
  const std::vector<GeodesicSource> on_faces{{sources[0].face, centroid(m, sources[0].face)},
                                             {sources[1].face, centroid(m, sources[1].face)}};
  const Eigen::Vector3d a = on_faces[0].point, b = on_faces[1].point;
  const Eigen::Vector3d n = (b - a).normalized(), mid = (a + b) / 2;
  for (gpu::Backend backend : {gpu::Backend::Cpu, gpu::Backend::Gpu}) {
    GeodesicVoronoiSolver solver(m, withBackend(backend));
    const GeodesicField field = solver.solvePoints(on_faces);
    std::size_t checked = 0, wrong = 0, faces_checked = 0, faces_wrong = 0;
    double worst = 0;
    for (std::size_t v = 0; v < m.vertexCount(); ++v) {
      const auto& p = m.positions[v];
      const double side = (p - mid).dot(n);
      const uint32_t expected = side < 0 ? 0u : 1u;
      const double exact = (p - (expected == 0 ? a : b)).norm();
      worst = std::max(worst, std::abs(field.distance[v] - exact));
      if (std::abs(side) <= s) continue;
      ++checked;
      wrong += field.label[v] != expected;
      EXPECT_EQ(field.second_label[v], 1u - expected) << "vertex " << v;
    }
    double worst_face = 0;
    for (uint32_t f = 0; f < m.faceCount(); ++f) {
      const Eigen::Vector3d g = centroid(m, f);
      const double side = (g - mid).dot(n);
      worst_face = std::max(worst_face, std::abs(field.face_distance[f] - std::min((g - a).norm(), (g - b).norm())));
      if (std::abs(side) <= s) continue;
      ++faces_checked;
      faces_wrong += field.face_label[f] != (side < 0 ? 0u : 1u);
    }
    std::printf("  plane, %s backend: %zu / %zu vertices and %zu / %zu faces off the bisector mislabelled; "
                "max |d - Euclidean| %.2e mm at vertices, %.2e mm at centroids; %d sweeps\n",
                field.backend.c_str(), wrong, checked, faces_wrong, faces_checked, worst, worst_face, field.sweeps);
    EXPECT_EQ(wrong, 0u);
    EXPECT_EQ(faces_wrong, 0u);
    EXPECT_GT(checked, m.vertexCount() * 9 / 10);
    EXPECT_LT(worst, 1e-3);  // the virtual-source update is exact on a flat mesh, up to float rounding
    EXPECT_LT(worst_face, 1e-3);
  }
}

// The conformance requirement: 40 generators on the forearm sample give the same labels on
// both backends and distances within 1e-5 relative. Both run the same float operations in the same
// order (no FMA contraction on either side), so labels may differ only at float near-ties: at most
// 0.05 % of the faces (and of the vertices), each where the two backends' distances differ by less
// than 1e-4 mm.
TEST(GeodesicVoronoi, forearm_labels_and_distances_agree_between_backends) {
  CASTFORGE_REQUIRE_VULKAN(ctx);
  const mesh::TriangleMesh arm = sample::generateSample(sample::BodyPart::Forearm, {.target_triangles = 30000});
  std::mt19937_64 rng(11);
  std::uniform_int_distribution<uint32_t> pick(0, uint32_t(arm.faceCount() - 1));
  std::uniform_real_distribution<double> unit(0, 1);
  std::vector<GeodesicSource> sources;
  for (int i = 0; i < 40; ++i) {
    const uint32_t f = pick(rng);
    double u = unit(rng), w = unit(rng);
    if (u + w > 1) u = 1 - u, w = 1 - w;
    const auto& t = arm.triangles[f];
    sources.push_back({f, (1 - u - w) * arm.positions[t[0]] + u * arm.positions[t[1]] + w * arm.positions[t[2]]});
  }
  GeodesicVoronoiSolver native(arm, withBackend(gpu::Backend::Cpu));
  GeodesicVoronoiSolver vulkan(arm, withBackend(gpu::Backend::Gpu));
  const GeodesicField a = native.solvePoints(sources);
  const GeodesicField b = vulkan.solvePoints(sources);
  EXPECT_EQ(a.backend, "cpu");
  EXPECT_EQ(b.backend, "gpu");
  const std::size_t V = arm.vertexCount(), F = arm.faceCount();
  std::size_t bit_equal = 0, label_diff = 0, face_diff = 0;
  double max_rel = 0;
  for (std::size_t v = 0; v < V; ++v) {
    bit_equal += std::memcmp(&a.distance[v], &b.distance[v], sizeof(float)) == 0;
    ASSERT_TRUE(std::isfinite(a.distance[v])) << "vertex " << v;
    max_rel = std::max(max_rel, std::abs(double(a.distance[v]) - b.distance[v]) / std::max(1e-3, double(a.distance[v])));
    if (a.label[v] != b.label[v]) {
      ++label_diff;
      EXPECT_LT(std::abs(a.distance[v] - b.distance[v]), 1e-4) << "vertex " << v;
    }
  }
  std::size_t second_diff = 0;
  double max_rel_second = 0;
  for (std::size_t v = 0; v < V; ++v) {
    second_diff += a.second_label[v] != b.second_label[v];
    if (std::isfinite(a.second_distance[v]))
      max_rel_second = std::max(max_rel_second, std::abs(double(a.second_distance[v]) - b.second_distance[v]) /
                                                    std::max(1e-3, double(a.second_distance[v])));
    else
      EXPECT_TRUE(std::isinf(b.second_distance[v])) << "vertex " << v;
  }
  std::size_t face_bit_equal = 0;
  double max_rel_face = 0;
  for (std::size_t f = 0; f < F; ++f) {
    face_bit_equal += std::memcmp(&a.face_distance[f], &b.face_distance[f], sizeof(float)) == 0;
    max_rel_face = std::max(max_rel_face, std::abs(double(a.face_distance[f]) - b.face_distance[f]) /
                                              std::max(1e-3, double(a.face_distance[f])));
    if (a.face_label[f] != b.face_label[f]) {
      ++face_diff;
      EXPECT_LT(std::abs(a.face_distance[f] - b.face_distance[f]), 1e-4) << "face " << f;
    }
  }
  std::printf("  forearm %zu faces, 40 sources: bit-identical distances at %zu / %zu vertices and %zu / %zu faces; max "
              "relative difference %.2e (vertices), %.2e (second), %.2e (faces); labels differ at %zu vertices (%zu "
              "second labels) and %zu faces; sweeps native %d, vulkan %d\n",
              F, bit_equal, V, face_bit_equal, F, max_rel, max_rel_second, max_rel_face, label_diff, second_diff, face_diff,
              a.sweeps, b.sweeps);
  EXPECT_LT(max_rel, 1e-5);
  EXPECT_LT(max_rel_second, 1e-5);
  EXPECT_LT(max_rel_face, 1e-5);
  EXPECT_LE(double(second_diff), 0.0005 * double(V));
  EXPECT_LE(double(label_diff), 0.0005 * double(V));
  EXPECT_LE(double(face_diff), 0.0005 * double(F));
  std::vector<std::size_t> cell_faces(sources.size());
  for (uint32_t l : a.face_label) {
    ASSERT_LT(l, sources.size());
    ++cell_faces[l];
  }
  for (std::size_t i = 0; i < sources.size(); ++i) {
    EXPECT_GT(cell_faces[i], 0u) << "cell " << i << " has no face";
    const uint32_t f = sources[i].face;
    EXPECT_EQ(a.face_label[f], i) << "a generator's own face belongs to its cell";
    EXPECT_EQ(a.face_distance[f], float((sources[i].point - centroid(arm, f)).norm())) << "straight inside its face";
  }
}

// Distance to a line from values written into the endpoints of the edges it crosses (the way the
// band's distance to the cell boundaries is seeded): the plane-wave update reproduces the distance
// to the line within 1 %, each side keeping its own label. The line runs from the bottom to the top
// edge of the patch; the 1 % bound is checked where the foot of the perpendicular lies on it at least
// 3 edge lengths from its ends (the same exclusion as around a point source). Beyond the ends the
// front is the circle around an end point, which plane waves approximate less well: reported, with a
// 5 % bound against the distance to the segment.
TEST(GeodesicVoronoi, values_on_a_line_propagate_to_the_distance_from_the_line) {
  CASTFORGE_REQUIRE_VULKAN(ctx);
  const double s = 1.4;
  const mesh::TriangleMesh m = staggeredGrid(90, 100, s, false);
  const Eigen::Vector3d n(std::cos(0.5), std::sin(0.5), 0);
  const double offset = Eigen::Vector3d(62, 60, 0).dot(n);
  auto signedDistance = [&](std::size_t v) { return m.positions[v].dot(n) - offset; };
  const double top = 100 * s * std::sqrt(3.0) / 2;
  const Eigen::Vector3d p0(offset / n.x(), 0, 0), p1((offset - top * n.y()) / n.x(), top, 0);
  auto along = [&](std::size_t v) { return (m.positions[v] - p0).dot(p1 - p0) / (p1 - p0).squaredNorm(); };
  const double margin = 3 * s / (p1 - p0).norm();
  auto facing = [&](std::size_t v) { return along(v) > margin && along(v) < 1 - margin; };
  auto segmentDistance = [&](std::size_t v) {
    return (m.positions[v] - (p0 + std::clamp(along(v), 0.0, 1.0) * (p1 - p0))).norm();
  };
  std::vector<float> seed(m.vertexCount(), std::numeric_limits<float>::infinity());
  std::vector<uint32_t> label(m.vertexCount(), kNoLabel);
  for (const auto& t : m.triangles)
    for (int i = 0; i < 3; ++i) {
      const uint32_t p = t[i], q = t[(i + 1) % 3];
      if ((signedDistance(p) < 0) == (signedDistance(q) < 0)) continue;
      for (uint32_t v : {p, q}) {
        seed[v] = float(std::abs(signedDistance(v)));
        label[v] = signedDistance(v) < 0 ? 0u : 1u;
      }
    }
  for (gpu::Backend backend : {gpu::Backend::Cpu, gpu::Backend::Gpu}) {
    GeodesicVoronoiSolver solver(m, withBackend(backend));
    const GeodesicField field = solver.solveFromValues(seed, label);
    const ErrorStats e = relativeErrors(field.distance, m.vertexCount(), 3 * s, [&](std::size_t v) {
      return facing(v) ? std::abs(signedDistance(v)) : 0.0;  // 0: not counted
    });
    const ErrorStats fan = relativeErrors(field.distance, m.vertexCount(), 3 * s, [&](std::size_t v) {
      return facing(v) ? 0.0 : segmentDistance(v);
    });
    std::size_t wrong_side = 0;
    for (std::size_t v = 0; v < m.vertexCount(); ++v)
      if (std::abs(signedDistance(v)) > s) wrong_side += field.label[v] != (signedDistance(v) < 0 ? 0u : 1u);
    std::printf("  line on a plane, %s backend: relative error mean %.2e max %.2e over %zu vertices facing the line, "
                "mean %.2e max %.2e over %zu near or beyond its ends; %zu on the wrong side, %d sweeps\n",
                field.backend.c_str(), e.mean, e.max, e.count, fan.mean, fan.max, fan.count, wrong_side, field.sweeps);
    EXPECT_LT(e.max, 0.01);
    EXPECT_LT(fan.max, 0.05);
    EXPECT_EQ(wrong_side, 0u);
    EXPECT_GT(e.count, m.vertexCount() * 6 / 10);
  }
}

TEST(GeodesicVoronoi, repeated_solves_are_bit_identical) {
  CASTFORGE_REQUIRE_VULKAN(ctx);
  const mesh::TriangleMesh arm = sample::generateSample(sample::BodyPart::Forearm, {.target_triangles = 8000});
  std::vector<GeodesicSource> sources;
  for (uint32_t f = 0; f < arm.faceCount(); f += 397) sources.push_back({f, centroid(arm, f)});
  for (gpu::Backend backend : {gpu::Backend::Cpu, gpu::Backend::Gpu}) {
    GeodesicVoronoiSolver solver(arm, withBackend(backend));
    const GeodesicField first = solver.solvePoints(sources);
    const GeodesicField again = solver.solvePoints(sources);
    GeodesicVoronoiSolver fresh(arm, withBackend(backend));
    const GeodesicField other = fresh.solvePoints(sources);
    expectIdentical(first, again);
    expectIdentical(first, other);
  }
}

// A component no source reaches keeps +inf and kNoLabel on both backends, vertices and faces alike.
TEST(GeodesicVoronoi, unreachable_component_keeps_infinity_and_no_label) {
  CASTFORGE_REQUIRE_VULKAN(ctx);
  mesh::TriangleMesh m = staggeredGrid(20, 20, 1.0, false);
  const std::size_t first_vertices = m.vertexCount(), first_faces = m.faceCount();
  const mesh::TriangleMesh other = staggeredGrid(20, 20, 1.0, false);
  for (const auto& p : other.positions) m.positions.push_back(p + Eigen::Vector3d(100, 0, 0));
  for (const auto& t : other.triangles)
    m.triangles.push_back({t[0] + uint32_t(first_vertices), t[1] + uint32_t(first_vertices), t[2] + uint32_t(first_vertices)});
  for (gpu::Backend backend : {gpu::Backend::Cpu, gpu::Backend::Gpu}) {
    GeodesicVoronoiSolver solver(m, withBackend(backend));
    const GeodesicField field = solver.solvePoints({{.face = 7, .point = centroid(m, 7)}});
    for (std::size_t v = 0; v < m.vertexCount(); ++v) {
      if (v < first_vertices) {
        EXPECT_EQ(field.label[v], 0u);
        EXPECT_TRUE(std::isfinite(field.distance[v]));
      } else {
        EXPECT_EQ(field.label[v], kNoLabel);
        EXPECT_TRUE(std::isinf(field.distance[v]));
      }
      EXPECT_EQ(field.second_label[v], kNoLabel);
      EXPECT_TRUE(std::isinf(field.second_distance[v]));
    }
    for (std::size_t f = 0; f < m.faceCount(); ++f) {
      EXPECT_EQ(field.face_label[f], f < first_faces ? 0u : kNoLabel);
      EXPECT_EQ(std::isinf(field.face_distance[f]), f >= first_faces);
    }
    // No source at all: everything unreachable.
    const GeodesicField none = solver.solvePoints({});
    EXPECT_TRUE(std::all_of(none.label.begin(), none.label.end(), [](uint32_t l) { return l == kNoLabel; }));
    EXPECT_TRUE(std::all_of(none.face_label.begin(), none.face_label.end(), [](uint32_t l) { return l == kNoLabel; }));
  }
}

TEST(GeodesicVoronoi, rejects_invalid_sources_values_and_options) {
  const mesh::TriangleMesh m = staggeredGrid(10, 10, 1.0, false);
  GeodesicVoronoiSolver solver(m, withBackend(gpu::Backend::Cpu));
  EXPECT_EQ(solver.backend(), gpu::Backend::Cpu);
  EXPECT_THROW(solver.solvePoints({{.face = uint32_t(m.faceCount()), .point = centroid(m, 0)}}), InputError);
  EXPECT_THROW(solver.solvePoints({{.face = 0, .point = centroid(m, 0) + Eigen::Vector3d(50, 0, 0)}}), InputError);
  EXPECT_THROW(solver.solvePoints({{.face = 0, .point = Eigen::Vector3d(NAN, 0, 0)}}), InputError);
  EXPECT_THROW(solver.solveFromValues({1.0f}, {0}), InputError);
  std::vector<float> d(m.vertexCount(), std::numeric_limits<float>::infinity());
  std::vector<uint32_t> l(m.vertexCount(), kNoLabel);
  d[3] = 0.5f;
  EXPECT_THROW(solver.solveFromValues(d, l), InputError);  // a value without a label
  d[3] = -1.0f;
  l[3] = 0;
  EXPECT_THROW(solver.solveFromValues(d, l), InputError);
  GeodesicVoronoiOptions bad = withBackend(gpu::Backend::Cpu);
  bad.tolerance_mm = -1;
  EXPECT_THROW(GeodesicVoronoiSolver(m, bad), InputError);
  bad = withBackend(gpu::Backend::Cpu);
  bad.max_sweeps = 0;
  EXPECT_THROW(GeodesicVoronoiSolver(m, bad), InputError);
  // A sweep cap below what convergence needs is an error, not a half-propagated field.
  bad.max_sweeps = 3;
  GeodesicVoronoiSolver capped(m, bad);
  EXPECT_THROW(capped.solvePoints({{.face = 0, .point = centroid(m, 0)}}), Error);
}
