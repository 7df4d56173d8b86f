#include "sample/body_part.h"

#include "core/error.h"
#include "mesh/mesh_repair.h"

#include <Eigen/Geometry>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <map>
#include <numbers>
#include <numeric>
#include <ostream>
#include <string>
#include <tuple>
#include <unordered_map>
#include <utility>
#include <vector>

namespace castforge::sample {

// Test names and failure messages show "lower-leg" instead of the enumerator's bytes.
void PrintTo(BodyPart part, std::ostream* os) { *os << bodyPartName(part); }

namespace {

constexpr double kPi = std::numbers::pi;
constexpr BodyPart kAllParts[] = {BodyPart::Forearm, BodyPart::LowerLeg, BodyPart::Neck};

// Meshes are built once per (part, target, seed): the suite checks many properties of the same mesh.
const mesh::TriangleMesh& cachedSample(BodyPart part, std::size_t target, uint64_t seed = 0) {
  static std::map<std::tuple<BodyPart, std::size_t, uint64_t>, mesh::TriangleMesh> cache;
  auto key = std::make_tuple(part, target, seed);
  auto it = cache.find(key);
  if (it == cache.end()) it = cache.emplace(key, generateSample(part, {target, seed})).first;
  return it->second;
}

// Topology computed from the triangle list alone, independent of the mesh module.
struct Topology {
  std::size_t max_faces_per_edge = 0;
  std::size_t repeated_directed_edges = 0;  // > 0: neighbouring faces disagree on orientation
  std::size_t boundary_edges = 0;
  std::size_t boundary_loops = 0;
  std::size_t components = 0;
  std::size_t unused_vertices = 0;
  long long euler = 0;  // V - E + F
  std::vector<std::vector<uint32_t>> loops;
};

Topology topologyOf(const mesh::TriangleMesh& m) {
  Topology t;
  const std::size_t nv = m.vertexCount();
  auto key = [](uint32_t a, uint32_t b) { return (uint64_t(a) << 32) | b; };
  std::unordered_map<uint64_t, int> undirected, directed;
  undirected.reserve(3 * m.faceCount());
  directed.reserve(3 * m.faceCount());
  std::vector<uint32_t> parent(nv);
  std::iota(parent.begin(), parent.end(), 0u);
  auto find = [&](uint32_t v) {
    while (parent[v] != v) v = parent[v] = parent[parent[v]];
    return v;
  };
  std::vector<bool> used(nv, false);
  for (const auto& f : m.triangles) {
    for (int e = 0; e < 3; ++e) {
      const uint32_t a = f[e], b = f[(e + 1) % 3];
      ++undirected[key(std::min(a, b), std::max(a, b))];
      if (++directed[key(a, b)] > 1) ++t.repeated_directed_edges;
      parent[find(a)] = find(b);
      used[a] = true;
    }
  }
  // A boundary edge has no twin; following them from tail to head walks each boundary loop.
  std::unordered_map<uint32_t, uint32_t> next;
  for (const auto& [k, count] : undirected) {
    t.max_faces_per_edge = std::max<std::size_t>(t.max_faces_per_edge, count);
    if (count != 1) continue;
    ++t.boundary_edges;
    const uint32_t a = uint32_t(k >> 32), b = uint32_t(k & 0xffffffffu);
    if (directed.count(key(a, b))) next[a] = b;
    else next[b] = a;
  }
  std::unordered_map<uint32_t, bool> visited;
  for (const auto& [start, unused] : next) {
    (void)unused;
    if (visited[start]) continue;
    std::vector<uint32_t> loop;
    for (uint32_t v = start; !visited[v]; v = next.at(v)) {
      visited[v] = true;
      loop.push_back(v);
    }
    t.loops.push_back(std::move(loop));
  }
  t.boundary_loops = t.loops.size();
  for (uint32_t v = 0; v < nv; ++v) {
    if (!used[v]) ++t.unused_vertices;
    else if (find(v) == v) ++t.components;
  }
  t.euler = (long long)nv - (long long)undirected.size() + (long long)m.faceCount();
  return t;
}

double triangleMinAngle(const mesh::TriangleMesh& m, const std::array<uint32_t, 3>& f) {
  double worst = kPi;
  for (int c = 0; c < 3; ++c) {
    const Eigen::Vector3d& p = m.positions[f[c]];
    const Eigen::Vector3d u = m.positions[f[(c + 1) % 3]] - p, v = m.positions[f[(c + 2) % 3]] - p;
    worst = std::min(worst, std::atan2(u.cross(v).norm(), u.dot(v)));
  }
  return worst * 180 / kPi;
}

struct AngleStats {
  double worst = 180;
  double mean = 0;
};

AngleStats angleStats(const mesh::TriangleMesh& m) {
  AngleStats s;
  for (const auto& f : m.triangles) {
    const double a = triangleMinAngle(m, f);
    s.worst = std::min(s.worst, a);
    s.mean += a;
  }
  s.mean /= double(m.faceCount());
  return s;
}

double meshArea(const mesh::TriangleMesh& m) {
  double area = 0;
  for (const auto& f : m.triangles)
    area += 0.5 * (m.positions[f[1]] - m.positions[f[0]]).cross(m.positions[f[2]] - m.positions[f[0]]).norm();
  return area;
}

// Volume of the tube closed by flat caps at both ends: with the field (x, y, 0) / 2 the caps carry
// no flux, so the divergence theorem needs only the open surface. Negative if oriented inward.
double closedVolume(const mesh::TriangleMesh& m) {
  double volume = 0;
  for (const auto& f : m.triangles) {
    const Eigen::Vector3d &a = m.positions[f[0]], &b = m.positions[f[1]], &c = m.positions[f[2]];
    const Eigen::Vector3d area = 0.5 * (b - a).cross(c - a);
    const Eigen::Vector3d centroid = (a + b + c) / 3;
    volume += 0.5 * (centroid.x() * area.x() + centroid.y() * area.y());
  }
  return volume;
}

// Extents of the mesh's intersection with the plane z = z0.
struct Slice {
  double width = 0, depth = 0;
};

Slice sliceAt(const mesh::TriangleMesh& m, double z0) {
  Eigen::Vector2d lo(INFINITY, INFINITY), hi(-INFINITY, -INFINITY);
  for (const auto& f : m.triangles) {
    for (int e = 0; e < 3; ++e) {
      const Eigen::Vector3d &a = m.positions[f[e]], &b = m.positions[f[(e + 1) % 3]];
      if ((a.z() - z0) * (b.z() - z0) > 0 || a.z() == b.z()) continue;
      const Eigen::Vector3d p = a + (b - a) * ((z0 - a.z()) / (b.z() - a.z()));
      lo = lo.cwiseMin(p.head<2>());
      hi = hi.cwiseMax(p.head<2>());
    }
  }
  return {hi.x() - lo.x(), hi.y() - lo.y()};
}

// The analytic surface's area, integral of |dp/dphi x dp/dz|, by midpoint rule and central
// differences: no arc-length tables, rings or triangles involved.
double analyticArea(const BodyPartShape& s) {
  constexpr int kZ = 300, kPhi = 720;
  const double dz = s.length_mm / kZ, dphi = 2 * kPi / kPhi, eps = 1e-4;
  double area = 0;
  for (int i = 0; i < kZ; ++i) {
    const double z = (i + 0.5) * dz;
    for (int j = 0; j < kPhi; ++j) {
      const double phi = (j + 0.5) * dphi;
      const Eigen::Vector3d d_phi = (surfacePoint(s, z, phi + eps) - surfacePoint(s, z, phi - eps)) / (2 * eps);
      const Eigen::Vector3d d_z = (surfacePoint(s, z + eps, phi) - surfacePoint(s, z - eps, phi)) / (2 * eps);
      area += d_phi.cross(d_z).norm() * dz * dphi;
    }
  }
  return area;
}

// Integral of the cross-section area (shoelace over surface points) along z.
double analyticVolume(const BodyPartShape& s) {
  constexpr int kZ = 300, kPhi = 2048;
  const double dz = s.length_mm / kZ;
  double volume = 0;
  for (int i = 0; i < kZ; ++i) {
    const double z = (i + 0.5) * dz;
    double twice_area = 0;
    Eigen::Vector3d prev = surfacePoint(s, z, 0);
    for (int j = 1; j <= kPhi; ++j) {
      const Eigen::Vector3d q = surfacePoint(s, z, 2 * kPi * j / kPhi);
      twice_area += prev.x() * q.y() - q.x() * prev.y();
      prev = q;
    }
    volume += 0.5 * twice_area * dz;
  }
  return volume;
}

// The dimensions documented in docs/samples.md: full axes in mm at heights in mm.
struct Documented {
  double z, width, depth;
};

std::vector<Documented> documentedSections(BodyPart part) {
  switch (part) {
    case BodyPart::Forearm:
      return {{0, 55, 40}, {50, 59, 43}, {125, 72.8, 55.7}, {180, 85.9, 73.0}, {250, 95, 80}};
    case BodyPart::LowerLeg:
      return {{0, 65, 60}, {66, 70, 62}, {165, 97.3, 83.4}, {231, 115, 105}, {330, 105, 100}};
    case BodyPart::Neck:
      return {{0, 130, 118}, {30, 122, 111.5}, {60, 120, 113}, {100, 119, 109}};
  }
  return {};
}

double documentedLength(BodyPart part) {
  switch (part) {
    case BodyPart::Forearm: return 250;
    case BodyPart::LowerLeg: return 330;
    case BodyPart::Neck: return 100;
  }
  return 0;
}

class BodyPartSample : public ::testing::TestWithParam<BodyPart> {};

std::string partName(const ::testing::TestParamInfo<BodyPart>& info) {
  std::string name(bodyPartName(info.param));
  std::erase(name, '-');
  return name;
}

TEST_P(BodyPartSample, TriangleCountWithinThreePercentOfTarget) {
  for (std::size_t target : {std::size_t(20000), SampleOptions{}.target_triangles}) {
    const auto& m = cachedSample(GetParam(), target);
    const double miss = (double(m.faceCount()) - double(target)) / double(target);
    RecordProperty("faces_for_" + std::to_string(target), std::to_string(m.faceCount()));
    EXPECT_LT(std::abs(miss), 0.03) << target << " -> " << m.faceCount() << " faces";
    EXPECT_EQ(m.vertexCount() * 2, m.faceCount() + 2 * topologyOf(m).loops.front().size())
        << "a tube of rings has 2 faces per vertex, less one ring";
  }
}

TEST_P(BodyPartSample, IsOneOpenTubeOfGenusZero) {
  for (std::size_t target : {std::size_t(20000), std::size_t(120000)}) {
    const auto& m = cachedSample(GetParam(), target);
    const Topology t = topologyOf(m);
    EXPECT_EQ(t.max_faces_per_edge, 2u);
    EXPECT_EQ(t.repeated_directed_edges, 0u) << "inconsistent orientation";
    EXPECT_EQ(t.boundary_loops, 2u);
    EXPECT_EQ(t.components, 1u);
    EXPECT_EQ(t.unused_vertices, 0u);
    // Euler characteristic of a connected orientable surface: 2 - 2 genus - boundary loops.
    EXPECT_EQ(t.euler, 0) << "genus " << (2 - t.euler - (long long)t.boundary_loops) / 2.0;
    EXPECT_TRUE(m.vertex_properties.empty());
    EXPECT_TRUE(m.face_properties.empty());

    // One loop lies in z = 0, the other in z = L.
    ASSERT_EQ(t.loops.size(), 2u);
    std::vector<double> loop_z;
    for (const auto& loop : t.loops) {
      double lo = INFINITY, hi = -INFINITY;
      for (uint32_t v : loop) lo = std::min(lo, m.positions[v].z()), hi = std::max(hi, m.positions[v].z());
      EXPECT_EQ(lo, hi) << "boundary loop not planar";
      loop_z.push_back(lo);
    }
    std::sort(loop_z.begin(), loop_z.end());
    EXPECT_EQ(loop_z[0], 0.0);
    EXPECT_EQ(loop_z[1], nominalShape(GetParam()).length_mm);
  }
}

TEST_P(BodyPartSample, FacesPointOutward) {
  const auto& m = cachedSample(GetParam(), 120000);
  std::size_t outward = 0;
  for (const auto& f : m.triangles) {
    const Eigen::Vector3d &a = m.positions[f[0]], &b = m.positions[f[1]], &c = m.positions[f[2]];
    const Eigen::Vector3d normal = (b - a).cross(c - a);
    const Eigen::Vector3d centroid = (a + b + c) / 3;
    if (normal.x() * centroid.x() + normal.y() * centroid.y() > 0) ++outward;
  }
  EXPECT_EQ(outward, m.faceCount()) << "every face's normal points away from the z axis";

  const double volume = closedVolume(m);
  const double expected = analyticVolume(nominalShape(GetParam()));
  EXPECT_GT(volume, 0);
  EXPECT_NEAR(volume / expected, 1.0, 0.0005) << volume << " mm^3 vs " << expected;  // measured -0.012 %
}

TEST_P(BodyPartSample, LengthAndCrossSectionsMatchTheDocumentation) {
  const BodyPart part = GetParam();
  const BodyPartShape shape = nominalShape(part);
  EXPECT_EQ(shape.length_mm, documentedLength(part));
  for (std::size_t target : {std::size_t(20000), std::size_t(120000)}) {
    const auto& m = cachedSample(part, target);
    double z_lo = INFINITY, z_hi = -INFINITY;
    for (const auto& p : m.positions) z_lo = std::min(z_lo, p.z()), z_hi = std::max(z_hi, p.z());
    EXPECT_NEAR(z_lo, 0, 0.5);
    EXPECT_NEAR(z_hi, documentedLength(part), 0.5);

    for (const Documented& d : documentedSections(part)) {
      // Slice just inside the ends, where the plane meets faces instead of a boundary ring.
      const double z = std::clamp(d.z, 1e-3, shape.length_mm - 1e-3);
      const Slice slice = sliceAt(m, z);
      EXPECT_NEAR(slice.width, d.width, 2.0) << "z = " << d.z;
      EXPECT_NEAR(slice.depth, d.depth, 2.0) << "z = " << d.z;
      // The table rounds to 0.1 mm; the analytic measure and the mesh agree much closer.
      const SectionSize exact = sectionSize(shape, d.z);
      EXPECT_NEAR(exact.width_mm, d.width, 0.05) << "z = " << d.z;
      EXPECT_NEAR(exact.depth_mm, d.depth, 0.05) << "z = " << d.z;
      EXPECT_NEAR(slice.width, exact.width_mm, 0.1) << "z = " << d.z;
      EXPECT_NEAR(slice.depth, exact.depth_mm, 0.1) << "z = " << d.z;
    }
  }
}

TEST_P(BodyPartSample, ProfileIsSmoothAndNotAStraightCone) {
  const BodyPartShape shape = nominalShape(GetParam());
  const double L = shape.length_mm;
  // Width at mid-height differs from the average of the ends (a cone would match it).
  const double mid = sectionSize(shape, 0.5 * L).width_mm;
  const double ends = 0.5 * (sectionSize(shape, 0).width_mm + sectionSize(shape, L).width_mm);
  EXPECT_GT(std::abs(mid - ends), 1.0);
  // No kinks: the width's second difference over 1 mm steps stays tiny everywhere.
  for (double z = 1; z + 1 <= L; z += 1) {
    const double w0 = sectionSize(shape, z - 1).width_mm, w1 = sectionSize(shape, z).width_mm,
                 w2 = sectionSize(shape, z + 1).width_mm;
    EXPECT_LT(std::abs(w0 - 2 * w1 + w2), 0.02) << "z = " << z;
  }
}

TEST_P(BodyPartSample, AreaMatchesTheAnalyticSurface) {
  const double expected = analyticArea(nominalShape(GetParam()));
  for (std::size_t target : {std::size_t(20000), std::size_t(120000)}) {
    const double area = meshArea(cachedSample(GetParam(), target));
    RecordProperty("area_mm2_" + std::to_string(target), std::to_string(area));
    // An inscribed mesh is a hair smaller than the surface: measured -0.02 % at 20k faces.
    EXPECT_NEAR(area / expected, 1.0, 0.001) << area << " mm^2 vs " << expected;
  }
}

TEST_P(BodyPartSample, TrianglesAreNearEquilateral) {
  for (std::size_t target : {std::size_t(20000), std::size_t(120000)}) {
    const AngleStats s = angleStats(cachedSample(GetParam(), target));
    RecordProperty("worst_min_angle_" + std::to_string(target), std::to_string(s.worst));
    RecordProperty("mean_min_angle_" + std::to_string(target), std::to_string(s.mean));
    // Measured: worst 55.9..56.9 deg, mean 59.19..59.44 deg over the three parts and both targets.
    EXPECT_GT(s.worst, 55.5);
    EXPECT_GT(s.mean, 59.0);
  }
}

TEST_P(BodyPartSample, SeedIsDeterministicAndKeepsTheTopology) {
  const BodyPart part = GetParam();
  const auto a = generateSample(part, {20000, 7});
  const auto b = generateSample(part, {20000, 7});
  ASSERT_EQ(a.vertexCount(), b.vertexCount());
  ASSERT_EQ(a.faceCount(), b.faceCount());
  EXPECT_EQ(std::memcmp(a.positions.data(), b.positions.data(), a.vertexCount() * sizeof(Eigen::Vector3d)), 0);
  EXPECT_EQ(a.triangles, b.triangles);

  const auto& nominal = cachedSample(part, 20000, 0);
  const auto& other = cachedSample(part, 20000, 8);
  for (const mesh::TriangleMesh* m : {&a, &other}) {
    EXPECT_NE(m->positions, nominal.positions);
    const Topology t = topologyOf(*m);
    EXPECT_EQ(t.boundary_loops, 2u);
    EXPECT_EQ(t.components, 1u);
    EXPECT_EQ(t.max_faces_per_edge, 2u);
    EXPECT_EQ(t.repeated_directed_edges, 0u);
    EXPECT_EQ(t.euler, 0);
    EXPECT_LT(std::abs(double(m->faceCount()) / 20000 - 1), 0.03);
    // Seeds 1..30 measured: worst 54.4 deg, mean >= 58.9 deg.
    const AngleStats s = angleStats(*m);
    EXPECT_GT(s.worst, 54.0);
    EXPECT_GT(s.mean, 58.8);
  }
  EXPECT_NE(a.positions, other.positions);
}

TEST_P(BodyPartSample, SeedVariesWithinSixPercent) {
  const BodyPart part = GetParam();
  const BodyPartShape nominal = nominalShape(part);
  const BodyPartShape zero = individualShape(part, 0);
  EXPECT_EQ(zero.length_mm, nominal.length_mm);
  EXPECT_EQ(zero.bulge.amplitude_mm, nominal.bulge.amplitude_mm);
  double smallest = INFINITY, largest = -INFINITY;
  for (uint64_t seed = 1; seed <= 300; ++seed) {
    const BodyPartShape s = individualShape(part, seed);
    const double length = s.length_mm / nominal.length_mm;
    EXPECT_LE(std::abs(length - 1), 0.06);
    smallest = std::min(smallest, length);
    largest = std::max(largest, length);
    ASSERT_EQ(s.stations.size(), nominal.stations.size());
    for (std::size_t i = 0; i < s.stations.size(); ++i) {
      EXPECT_LE(std::abs(s.stations[i].width_mm / nominal.stations[i].width_mm - 1), 0.06);
      EXPECT_LE(std::abs(s.stations[i].depth_mm / nominal.stations[i].depth_mm - 1), 0.06);
    }
    EXPECT_LE(std::abs(s.bulge.center_fraction - nominal.bulge.center_fraction), 0.06);
    EXPECT_LE(std::abs(s.bulge.amplitude_mm / nominal.bulge.amplitude_mm - 1), 0.3);
  }
  // The draws actually use the range rather than collapsing onto the nominal shape.
  EXPECT_LT(smallest, 0.95);
  EXPECT_GT(largest, 1.05);
}

INSTANTIATE_TEST_SUITE_P(AllParts, BodyPartSample, ::testing::ValuesIn(kAllParts), partName);

TEST(BodyPart, NamesRoundTrip) {
  for (BodyPart part : kAllParts) EXPECT_EQ(parseBodyPart(bodyPartName(part)), part);
  EXPECT_EQ(bodyPartName(BodyPart::LowerLeg), "lower-leg");
}

TEST(BodyPart, UnknownNameListsTheValidOnes) {
  try {
    parseBodyPart("upper-arm");
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("upper-arm"), std::string::npos) << what;
    EXPECT_NE(what.find("forearm|lower-leg|neck"), std::string::npos) << what;
  }
  EXPECT_THROW(parseBodyPart("Forearm"), InputError);
  EXPECT_THROW(parseBodyPart(""), InputError);
}

TEST(BodyPart, SeedVariationIsBitIdenticalEverywhere) {
  // Pinned values: std::mt19937_64's output is fixed by the standard and the conversion to [0, 1)
  // is ours, so these hold on every standard library and CPU.
  EXPECT_EQ(individualShape(BodyPart::Forearm, 1).length_mm, 0x1.de0858626fec8p+7);
  EXPECT_EQ(individualShape(BodyPart::LowerLeg, 1).length_mm, 0x1.3b80634b3563cp+8);
  EXPECT_EQ(individualShape(BodyPart::Neck, 1).length_mm, 0x1.7e6d1381f323ap+6);
}

TEST(BodyPart, RejectsTargetsOutOfRange) {
  for (std::size_t bad : {std::size_t(0), std::size_t(499), std::size_t(20'000'001)}) {
    try {
      generateSample(BodyPart::Neck, {bad, 0});
      FAIL() << "expected InputError for " << bad;
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find("target_triangles = " + std::to_string(bad)), std::string::npos)
          << e.what();
    }
  }
  const auto smallest = generateSample(BodyPart::Neck, {500, 0});
  EXPECT_LT(std::abs(double(smallest.faceCount()) / 500 - 1), 0.03);
  EXPECT_EQ(topologyOf(smallest).boundary_loops, 2u);
}

TEST(BodyPart, RejectsInvalidShapes) {
  auto expectRejected = [](BodyPartShape s, const std::string& field) {
    try {
      generateSample(s, 1000);
      FAIL() << "expected InputError naming " << field;
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find(field), std::string::npos) << e.what();
    }
  };
  BodyPartShape s = nominalShape(BodyPart::Forearm);
  s.length_mm = -1;
  expectRejected(s, "length_mm = -1");
  s = nominalShape(BodyPart::Forearm);
  s.stations[2].height_fraction = 0.1;
  expectRejected(s, "stations[2].height_fraction = 0.1");
  s = nominalShape(BodyPart::Forearm);
  s.stations[1].depth_mm = 0;
  expectRejected(s, "stations[1].depth_mm = 0");
  s = nominalShape(BodyPart::Forearm);
  s.stations.back().height_fraction = 0.9;
  expectRejected(s, "end at 1");
  s = nominalShape(BodyPart::Forearm);
  s.flattening = 0.7;
  expectRejected(s, "flattening = 0.7");
  s = nominalShape(BodyPart::Forearm);
  s.bulge.amplitude_mm = 50;
  expectRejected(s, "bulge.amplitude_mm = 50");
  s = nominalShape(BodyPart::Forearm);
  s.bulge.half_width_rad = 2;
  expectRejected(s, "bulge.half_width_rad = 2");
}

// The wrist: the tube parts' checks above assume a tube of rings; its thumb opening is a third
// boundary loop, so it has its own.
TEST(WristSample, IsOneManifoldSurfaceWithTwoPlanarEndsAndAThumbOpening) {
  for (const uint64_t seed : {uint64_t(0), uint64_t(7)}) {
    const mesh::TriangleMesh m = generateSample(BodyPart::Wrist, {40000, seed});
    const BodyPartShape shape = individualShape(BodyPart::Wrist, seed);
    const Topology t = topologyOf(m);
    EXPECT_EQ(t.max_faces_per_edge, 2u);
    EXPECT_EQ(t.repeated_directed_edges, 0u);
    EXPECT_EQ(t.components, 1u);
    EXPECT_EQ(t.unused_vertices, 0u);
    EXPECT_EQ(t.euler, -1) << "2 - 2 genus - 3 loops with genus 0";
    const mesh::MeshReport report = mesh::inspectMesh(m, {.self_intersections = false});
    EXPECT_TRUE(report.manifold);
    ASSERT_EQ(report.boundary_loops.size(), 3u);
    EXPECT_LT(std::abs(double(m.faceCount()) / 40000 - 1), 0.05);
    // Two loops in z = 0 and z = L; the third around the opening's centre on the radial (+x) side.
    int planar = 0;
    for (const auto& loop : report.boundary_loops) {
      double lo = INFINITY, hi = -INFINITY;
      Eigen::Vector3d c = Eigen::Vector3d::Zero();
      for (const uint32_t v : loop.vertices) {
        lo = std::min(lo, m.positions[v].z()), hi = std::max(hi, m.positions[v].z());
        c += m.positions[v] / double(loop.vertexCount());
      }
      if (lo == hi && (lo == 0 || lo == shape.length_mm)) {
        ++planar;
        continue;
      }
      const Eigen::Vector3d centre = surfacePoint(shape, shape.opening.center_fraction * shape.length_mm, shape.opening.direction_rad);
      EXPECT_LT((c - centre).norm(), 6) << "seed " << seed;
      // An ellipse of half axes 16 x 13 mm is 91 mm around; the faces' staircase adds a little.
      EXPECT_GT(loop.length, 88) << "seed " << seed;
      EXPECT_LT(loop.length, 125) << "seed " << seed;
    }
    EXPECT_EQ(planar, 2) << "seed " << seed;
  }
  const auto a = generateSample(BodyPart::Wrist, {20000, 7}), b = generateSample(BodyPart::Wrist, {20000, 7});
  EXPECT_EQ(a.positions, b.positions);
  EXPECT_EQ(a.triangles, b.triangles);
  EXPECT_EQ(parseBodyPart("wrist"), BodyPart::Wrist);
}
}  // namespace
}  // namespace castforge::sample
