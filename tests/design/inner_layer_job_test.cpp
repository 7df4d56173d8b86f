// The inner-layer job on real scans: each lower-leg skin scan in ../shared/data taken as the normal
// shape, a swollen version made from it (8 % more circumference at mid-length, fading to the ends),
// the swollen region as the input and the scan as --normal (the same limb: not mirrored).

#include "design/inner_layer_job.h"

#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>

#include "inner/normal_shape.h"
#include "mesh/limb_axis.h"
#include "mesh/mesh_io.h"
#include "mesh/mesh_repair.h"
#include "support/test_support.h"

namespace castforge::design {
namespace {

namespace fs = std::filesystem;

// mirrored: the swollen limb is the scan's mirror image (the other side of the body), so the normal scan
// is the healthy counterpart limb and is mirrored back and registered by ICP from scratch.
void runOnScan(const fs::path& scan, bool mirrored) {
  // The scan's cast region as the pipeline cuts it, inflated: the swollen limb.
  ScanInput input;
  input.mesh = scan;
  const PreparedRegion normal_region = prepareRegionGeometry(input, {});
  const mesh::LimbAxis axis = mesh::limbAxis(normal_region.region);
  const inner::SwellingProfile swelling{.peak_fraction = 0.08, .peak_position = 0.5};
  mesh::TriangleMesh swollen = inner::swellAlongNormals(normal_region.region, axis, swelling, +1.0);
  if (mirrored) {
    for (auto& p : swollen.positions) p.x() = 40.0 - p.x();  // across x = 20 mm, not the scan's own mirror plane
    for (auto& t : swollen.triangles) std::swap(t[1], t[2]);
  }
  const fs::path dir = fs::temp_directory_path() / ("castforge-inner-" + scan.stem().string());
  fs::create_directories(dir);
  const fs::path swollen_path = dir / "swollen.ply";
  mesh::writeMesh(swollen_path, swollen);

  InnerLayerJob job;
  ScanInput swollen_input;
  swollen_input.mesh = swollen_path;
  swollen_input.region = WholeScan{};
  swollen_input.preparation.remesh = false;  // the region is the pipeline's, remeshed already
  job.input = swollen_input;
  job.normal.scan = scan;
  job.normal.registration.mirror = mirrored;
  job.inner.backend = gpu::Backend::Cpu;
  InnerLayerDesign d = runInnerLayer(job);
  const inner::InnerLayer& l = d.layer;
  std::printf("  %s%s: registered on the ends %.3f mm RMS (%s); lattice %d x %d, %zu openings; expansion ratio on S %.3f..%.3f, "
              "on S_n %.3f..%.3f; edges within %.3f %%; %zu overlaps; distance to S %.3f, to S_n %.3f mm mean; %.1f s\n",
              scan.filename().string().c_str(), mirrored ? " (the counterpart limb, mirrored)" : "", d.registration->anchor_rms_mm, d.registration->start.c_str(), l.linkage.columns,
              l.linkage.rows, l.linkage.openings.size(), l.expansion_swollen_range.min, l.expansion_swollen_range.max,
              l.expansion_normal_range.min, l.expansion_normal_range.max, 100 * l.edge_length_error_max, l.planar.overlaps,
              l.on_swollen.distance_mean_mm, l.on_normal.distance_mean_mm, l.timings.total_s);
  // The ends did not swell: the same surface there, up to the region's remeshing (1.5 mm edges).
  EXPECT_LT(d.registration->anchor_rms_mm, 0.5);
  EXPECT_TRUE(l.in_tension);
  EXPECT_GT(l.expansion_swollen_range.min, 0);
  EXPECT_LT(l.expansion_swollen_range.max, 1);
  EXPECT_GT(l.expansion_normal_range.min, 0);
  EXPECT_LT(l.expansion_normal_range.max, 1);
  EXPECT_LT(l.edge_length_error_max, 1e-3);
  EXPECT_EQ(l.planar.overlaps, 0u);
  EXPECT_LT(l.on_swollen.distance_mean_mm, 0.5);
  EXPECT_LT(l.on_normal.distance_mean_mm, 0.5);
  EXPECT_EQ(l.sheet.parts, 1u);
  fs::remove_all(dir);
}

TEST(InnerLayerJob, lower_leg_ampscan_as_the_mirrored_normal_counterpart_of_its_swollen_version) {
  CASTFORGE_SKIP_WITHOUT_SHARED_DATA();
  runOnScan(CASTFORGE_SHARED_MESH("lower-leg-ampscan.stl"), true);
}

TEST(InnerLayerJob, lower_leg_openlimb_skin_as_the_normal_shape_of_its_swollen_version) {
  CASTFORGE_SKIP_WITHOUT_SHARED_DATA();
  runOnScan(CASTFORGE_SHARED_MESH("lower-leg-openlimb-mean-skin.stl"), false);
}

TEST(InnerLayerJob, refuses_bad_options_by_field) {
  InnerLayerJob job;
  job.inner.linkage.edge_mm = 1;
  EXPECT_THROW(validate(job), InputError);
  job = {};
  job.normal.profile.peak_fraction = 0.5;
  EXPECT_THROW(validate(job), InputError);
  job = {};
  job.inner.planar.min_expansion_ratio = 0;
  EXPECT_THROW(validate(job), InputError);
}

}  // namespace
}  // namespace castforge::design
