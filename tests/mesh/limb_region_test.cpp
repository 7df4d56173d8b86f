// Tests of mesh/limb_region.h: the automatic cast region of a scan.

#include <gtest/gtest.h>

#include <algorithm>

#include "core/error.h"
#include "mesh/limb_axis.h"
#include "mesh/limb_region.h"
#include "mesh/mesh_io.h"
#include "mesh/mesh_repair.h"
#include "sample/body_part.h"
#include "support/hand_scan.h"
#include "support/test_support.h"

using namespace castforge;
using namespace castforge::mesh;

namespace {

Eigen::Vector3d loopCentre(const TriangleMesh& m, const BoundaryLoop& loop) {
  Eigen::Vector3d c = Eigen::Vector3d::Zero();
  for (const uint32_t v : loop.vertices) c += m.positions[v] / double(loop.vertexCount());
  return c;
}

}  // namespace

TEST(LimbRegion, of_a_closed_hand_wrist_forearm_scan_has_two_end_loops_and_a_thumb_opening) {
  // A scanner's closed skin of hand, wrist and forearm (no cut ends). At 8 % of the length from the
  // fingertips the plane crosses the four fingers (four short loops, none the limb's): it moves
  // towards the wrist until it cuts the palm in one loop, where the thumb, apart from the palm, leaves
  // a short loop of its own: the thumb opening.
  const TriangleMesh hand = test::closedHandScan();
  ASSERT_TRUE(inspectMesh(hand, {.self_intersections = false}).closed);
  const LimbRegion region = limbRegion(hand, 0.08);
  SCOPED_TRACE(region.report);
  const MeshReport r = inspectMesh(region.mesh, {.self_intersections = false});
  EXPECT_EQ(r.components, 1u);
  EXPECT_TRUE(r.manifold);
  ASSERT_EQ(r.boundary_loops.size(), 3u) << region.report;
  EXPECT_EQ(region.openings, 1u);
  EXPECT_DOUBLE_EQ(region.first_cut_fraction, 0.08);  // the elbow's cap: one cut, one loop
  EXPECT_GT(region.second_cut_fraction, 0.08);
  EXPECT_NE(region.report.find("moved"), std::string::npos);

  // The loops: the forearm's (elbow side), the palm's, and the thumb's, shorter than half the others,
  // on the radial side (+x) between the palm's plane and the wrist.
  std::vector<BoundaryLoop> loops = r.boundary_loops;
  std::sort(loops.begin(), loops.end(), [](const auto& a, const auto& b) { return a.length < b.length; });
  const Eigen::Vector3d thumb = loopCentre(region.mesh, loops[0]);
  for (int i : {1, 2}) EXPECT_LT(loops[0].length, 0.5 * loops[i].length);
  EXPECT_GT(thumb.x(), 45);
  EXPECT_GT(thumb.z(), 230);
  EXPECT_LT(thumb.z(), 290);
  Eigen::Vector3d first, second;
  ASSERT_TRUE(tubeEndCentres(region.mesh, first, second));
  EXPECT_LT(first.z(), 20);                      // the forearm's cut, 8 % from the elbow
  EXPECT_GT(second.z(), 230);                    // the palm's, proximal to the fingers
  EXPECT_LT(second.z(), 286);
  EXPECT_LT(std::abs(second.x()), 10);           // the palm's loop, not the thumb's
  EXPECT_NEAR(limbAxis(region.mesh).direction.z(), 1, 0.01);
}

TEST(LimbRegion, keeps_the_margin_where_each_plane_cuts_the_limb_in_one_place) {
  for (const char* part : {"forearm", "lower-leg", "neck", "wrist"}) {
    const TriangleMesh m = sample::generateSample(sample::parseBodyPart(part), {.target_triangles = 12000});
    const LimbRegion region = limbRegion(m, 0.08);
    EXPECT_DOUBLE_EQ(region.first_cut_fraction, 0.08) << part << ": " << region.report;
    EXPECT_DOUBLE_EQ(region.second_cut_fraction, 0.08) << part << ": " << region.report;
    EXPECT_EQ(region.report.find("moved"), std::string::npos) << part << ": " << region.report;
    EXPECT_EQ(region.openings, std::string(part) == "wrist" ? 1u : 0u) << part << ": " << region.report;
  }
}

TEST(LimbRegion, keeps_the_margin_on_the_real_scans) {
  CASTFORGE_SKIP_WITHOUT_SHARED_DATA();
  for (const char* name : {"lower-leg-ampscan.stl", "lower-leg-openlimb-mean-skin.stl"}) {
    TriangleMesh scan = readMesh(CASTFORGE_SHARED_MESH(name));
    repairMesh(scan, {.keep_largest_component = true});
    const LimbRegion region = limbRegion(scan, 0.08);
    EXPECT_EQ(region.report.find("moved"), std::string::npos) << name << ": " << region.report;
    EXPECT_EQ(inspectMesh(region.mesh, {.self_intersections = false}).boundary_loops.size(), 2u) << name;
  }
}

TEST(LimbRegion, refuses_a_margin_out_of_range) {
  const TriangleMesh m = sample::generateSample(sample::BodyPart::Forearm, {.target_triangles = 4000});
  EXPECT_THROW(limbRegion(m, -0.01), InputError);
  EXPECT_THROW(limbRegion(m, 0.4), InputError);
}
