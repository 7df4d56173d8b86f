// CastSolidBuilder against one-shot buildCastSolid (the reused rim-wall field changes nothing), the
// FEA voxels it samples from the level set against fea::voxelizeSolid of the polygonized solid, and
// splitCast from the kept level set against splitCast from the mesh.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <set>
#include <vector>

#include "core/error.h"
#include "fea/voxelize.h"
#include "solid/cast_solid.h"
#include "solid/forearm_band.h"
#include "solid/split.h"

using namespace castforge;
using namespace castforge::solid;

namespace {

/// The forearm band of the cast-solid tests (20k triangles, 170 cells, r = 1.5 mm), built once.
const mesh::TriangleMesh& band() {
  static const mesh::TriangleMesh b = test::forearmBand(20000, 170, 1.5);
  return b;
}

/// A thickness that varies over the band: 4 mm at one end of the arm to 5.5 mm at the other.
std::vector<double> varyingThickness(const mesh::TriangleMesh& m) {
  double lo = 1e300, hi = -1e300;
  for (const auto& p : m.positions) lo = std::min(lo, p.z()), hi = std::max(hi, p.z());
  std::vector<double> t(m.vertexCount());
  for (std::size_t v = 0; v < t.size(); ++v) t[v] = 4.0 + 1.5 * (m.positions[v].z() - lo) / (hi - lo);
  return t;
}

std::set<fea::IntCoord> worldVoxels(const fea::VoxelGrid& g) {
  // Back to the world lattice: centre = origin + h (c + 1/2) = h * integer.
  std::set<fea::IntCoord> out;
  for (const auto& c : g.voxels) {
    fea::IntCoord w;
    for (int a = 0; a < 3; ++a) w[a] = int32_t(std::lround(g.origin_mm[a] / g.voxel_size_mm + 0.5)) + c[a];
    out.insert(w);
  }
  return out;
}

}  // namespace

TEST(CastSolidBuilder, reuses_the_rim_walls_and_builds_what_buildCastSolid_builds) {
  CastSolidOptions o;
  o.check_self_intersections = false;
  CastSolidBuilder builder(band(), 6.0);
  const std::vector<double> uniform(band().vertexCount(), 4.0), varying = varyingThickness(band());
  const CastSolidResult first = builder.build(uniform, o);
  const CastSolidResult second = builder.build(varying, o);
  EXPECT_FALSE(first.walls_reused);
  EXPECT_TRUE(second.walls_reused);
  EXPECT_EQ(second.walls_ms, 0.0);
  {
    const CastSolidResult& q = second;
    const CastSolidResult alone = buildCastSolid(band(), varying, o);
    // The walls' extent differs (bound 6 mm against the field's own largest t) and with it how each
    // swept quad is split into two triangles (a twisted quad's diagonal bends differently over a
    // longer lever): the rims move by hundredths of a mm, and a hole at the 2-voxel limit may open
    // or close.
    std::printf("builder: genus %ld, %.1f mm^3; alone: genus %ld, %.1f mm^3\n", q.genus, q.volume_mm3, alone.genus, alone.volume_mm3);
    EXPECT_LE(std::abs(q.genus - alone.genus), 2);
    EXPECT_NEAR(q.volume_mm3, alone.volume_mm3, 2e-3 * alone.volume_mm3);
    EXPECT_TRUE(q.closed && q.manifold);
  }
  // A thicker field than the walls cover: they are recomputed for it.
  const CastSolidResult thick = builder.build(std::vector<double>(band().vertexCount(), 6.5), o);
  EXPECT_FALSE(thick.walls_reused);
  EXPECT_TRUE(thick.closed && thick.manifold);
  // A different rim radius, too.
  CastSolidOptions round = o;
  round.rim_radius_mm = 0.5;
  EXPECT_FALSE(builder.build(uniform, round).walls_reused);
}

TEST(CastSolidBuilder, fea_voxels_from_the_level_set_match_voxelizing_the_solid) {
  CastSolidOptions o;
  o.check_self_intersections = false;
  o.analysis_voxel_size_mm = 1.0;
  const CastSolidResult q = buildCastSolid(band(), varyingThickness(band()), o);
  ASSERT_FALSE(q.analysis_grid.voxels.empty());
  EXPECT_EQ(q.analysis_grid.voxel_size_mm, 1.0);
  const std::set<fea::IntCoord> sampled = worldVoxels(q.analysis_grid);
  const std::set<fea::IntCoord> voxelized = worldVoxels(fea::voxelizeSolid(q.solid, 1.0));
  std::size_t only_sampled = 0, only_voxelized = 0;
  for (const auto& c : sampled) only_sampled += !voxelized.count(c);
  for (const auto& c : voxelized) only_voxelized += !sampled.count(c);
  std::printf("FEA voxels: %zu sampled, %zu voxelized; %zu only sampled, %zu only voxelized, %zu crumb voxels left out\n",
              sampled.size(), voxelized.size(), only_sampled, only_voxelized, q.analysis_crumb_voxels);
  // Both decide voxel-centre inside-ness, one on the field, one on its polygonization, which lies
  // a few hundredths of a mm inside the field's zero level on the 1 mm rim roundings (2 voxels of the
  // level set): the centres that close to the surface flip, ~1 % more inside the field overall.
  EXPECT_LT(double(only_sampled + only_voxelized), 0.05 * double(voxelized.size()));
  EXPECT_GT(sampled.size(), voxelized.size());
  EXPECT_NEAR(double(sampled.size()), double(voxelized.size()), 0.02 * double(voxelized.size()));
}

TEST(CastSolidBuilder, halves_from_the_kept_level_set_match_halves_from_the_mesh) {
  CastSolidOptions o;
  o.check_self_intersections = false;
  o.keep_level_set = true;
  const CastSolidResult q = buildCastSolid(band(), std::vector<double>(band().vertexCount(), 5.0), o);
  ASSERT_TRUE(q.level_set);
  SplitOptions so;
  so.voxel_size_mm = 0.5;  // the level set's: cut from it
  const LimbAxis axis = limbAxis(q.solid);
  const SplitResult from_field = splitCast(q, axis, so);
  const SplitResult from_mesh = splitCast(q.solid, axis, so);
  std::printf("pins %d / %d, slots %d / %d, volume A %.1f / %.1f, B %.1f / %.1f mm^3 (level set / mesh), Q %.1f mm^3\n",
              from_field.pins, from_mesh.pins, from_field.slots, from_mesh.slots, from_field.volume_a, from_mesh.volume_a,
              from_field.volume_b, from_mesh.volume_b, q.volume_mm3);
  EXPECT_EQ(from_field.pins, from_mesh.pins);
  EXPECT_EQ(from_field.pins_per_seam, from_mesh.pins_per_seam);
  EXPECT_EQ(from_field.slots, from_mesh.slots);
  for (std::size_t k = 0; k < std::min(from_field.pin_centres.size(), from_mesh.pin_centres.size()); ++k)
    EXPECT_LT((from_field.pin_centres[k] - from_mesh.pin_centres[k]).norm(), 0.5) << "pin " << k;
  // The halves from the field add up to Q (pins added, sockets and slots removed: a few tenths of a
  // percent); from the mesh they lose ~1 %: polygonizing the polygonization again rounds the 1 mm rim
  // roundings (2 voxels) off once more.
  const double field_sum = from_field.volume_a + from_field.volume_b, mesh_sum = from_mesh.volume_a + from_mesh.volume_b;
  EXPECT_NEAR(field_sum, q.volume_mm3, 0.004 * q.volume_mm3);
  EXPECT_LT(std::abs(field_sum - q.volume_mm3), std::abs(mesh_sum - q.volume_mm3));
  EXPECT_NEAR(from_field.volume_a, from_mesh.volume_a, 0.02 * from_mesh.volume_a);
  EXPECT_NEAR(from_field.volume_b, from_mesh.volume_b, 0.02 * from_mesh.volume_b);
}
