// The cut to a disk along the stitching seam.

#include "inner/seam_cut.h"

#include <gtest/gtest.h>

#include <cstdio>

#include "../outer/outer_test_meshes.h"
#include "core/error.h"
#include "mesh/limb_axis.h"
#include "mesh/mesh_repair.h"
#include "sample/body_part.h"

namespace castforge::inner {
namespace {

void expectDisk(const SeamCut& cut) {
  const mesh::MeshReport r = mesh::inspectMesh(cut.disk, {.self_intersections = false});
  EXPECT_TRUE(r.manifold);
  EXPECT_EQ(r.components, 1u);
  EXPECT_EQ(r.boundary_loops.size(), 1u);
  EXPECT_EQ(r.euler_characteristic, 1);
  std::size_t seam_edges = 0, end0 = 0, end1 = 0;
  for (BoundaryKind k : cut.boundary_kind) {
    seam_edges += k == BoundaryKind::Seam;
    end0 += k == BoundaryKind::End0;
    end1 += k == BoundaryKind::End1;
  }
  EXPECT_EQ(seam_edges, 2 * cut.seam_pairs.size());
  EXPECT_GT(end0, 0u);
  EXPECT_GT(end1, 0u);
}

TEST(SeamCut, of_every_sample_is_a_disk_cut_near_the_split_plane) {
  for (auto part : {sample::BodyPart::Forearm, sample::BodyPart::LowerLeg, sample::BodyPart::Neck, sample::BodyPart::Wrist}) {
    const mesh::TriangleMesh region = sample::generateSample(part, {.target_triangles = 20000});
    for (int seam : {0, 1}) {
      const SeamCut cut = cutAlongSeam(region, mesh::limbAxis(region), {.seam = seam});
      std::printf("  %s seam %d: cut %.1f mm, %zu openings passed, at most %.2f mm from the half-plane\n",
                  std::string(sample::bodyPartName(part)).c_str(), seam, cut.seam_length_mm, cut.openings,
                  cut.seam_max_plane_distance_mm);
      expectDisk(cut);
      EXPECT_EQ(cut.openings, part == sample::BodyPart::Wrist ? 1u : 0u);
      EXPECT_LT(cut.seam_max_plane_distance_mm, part == sample::BodyPart::Wrist ? 60.0 : 5.0);
    }
  }
}

TEST(SeamCut, refuses_a_closed_surface_and_a_bad_seam) {
  mesh::TriangleMesh tube = test::openTube(35, 200, 24, 10);
  EXPECT_THROW(validate(SeamCutOptions{.seam = 2}, "inner"), InputError);
  mesh::TriangleMesh one_end = tube;
  one_end.positions.emplace_back(0, 0, 0);
  for (uint32_t i = 0; i < 24; ++i) one_end.triangles.push_back({uint32_t(one_end.positions.size() - 1), (i + 1) % 24, i});
  EXPECT_THROW(cutAlongSeam(one_end, mesh::limbAxis(tube), {}), InputError);
}

}  // namespace
}  // namespace castforge::inner
