#include "solid/assembly.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "core/error.h"
#include "solid/structural.h"

using namespace castforge;
using namespace castforge::solid;

namespace {

/// The voxels of a tube along +z: inner radius r_in, wall `wall`, length L, voxels of edge h, centred
/// on the z axis.
fea::VoxelGrid tubeVoxels(double r_in, double wall, double L, double h) {
  fea::VoxelGrid g;
  g.voxel_size_mm = h;
  const int n_xy = int(std::ceil((r_in + wall) / h)) + 1, n_z = int(std::round(L / h));
  g.origin_mm = Eigen::Vector3d(-n_xy * h, -n_xy * h, 0);
  for (int k = 0; k < n_z; ++k)
    for (int j = 0; j < 2 * n_xy; ++j)
      for (int i = 0; i < 2 * n_xy; ++i) {
        const double x = g.origin_mm.x() + (i + 0.5) * h, y = g.origin_mm.y() + (j + 0.5) * h;
        const double r = std::hypot(x, y);
        if (r >= r_in && r < r_in + wall) g.voxels.push_back({i, j, k});
      }
  return g;
}

/// The split of the tube at angle 0: plane y = 0 through the z axis, pins on both seams (x = +-r_in)
/// at the given heights.
AssemblySeam tubeSeam(double r_in, const std::vector<double>& pin_z) {
  AssemblySeam seam;
  seam.plane_point = Eigen::Vector3d::Zero();
  seam.plane_normal = Eigen::Vector3d::UnitY();
  seam.limb_direction = Eigen::Vector3d::UnitZ();
  for (const double z : pin_z) {
    seam.pin_seam_points.emplace_back(r_in, 0, z);
    seam.pin_seam_points.emplace_back(-r_in, 0, z);
  }
  return seam;
}

CastAnalysisOptions rig() {
  CastAnalysisOptions o;
  o.voxel_size_mm = 1;
  o.three_point.limb_direction = Eigen::Vector3d::UnitZ();  // load on +y, split plane y = 0
  return o;
}

}  // namespace

TEST(SeparateHalves, cuts_the_tube_along_the_plane_and_bridges_the_cut_only_at_the_pins) {
  const fea::VoxelGrid tube = tubeVoxels(30, 4, 120, 1);
  const AssemblySeam seam = tubeSeam(30, {30, 60, 90});
  const SeparatedHalves s = separateHalves(tube, seam);
  EXPECT_EQ(s.pins_joined, 6u);
  EXPECT_EQ(s.pins_missed, 0u);
  EXPECT_EQ(s.voxels_a + s.voxels_b, s.grid.voxels.size());
  EXPECT_EQ(s.grid.voxels.size() + s.gap_voxels, tube.voxels.size());
  // The gap: one voxel layer of half B over the two seams' walls (4 voxels deep, 120 long, less the pins).
  EXPECT_GT(s.gap_voxels, 2u * 4 * 120 * 8 / 10);
  EXPECT_LT(s.gap_voxels, 2u * 4 * 120 * 12 / 10);
  // A pin of 2.5 mm diameter at 1 mm voxels: a few voxels of cross-section, each bonded to half A.
  EXPECT_GE(s.joint_voxels, 6u * 2);
  EXPECT_LE(s.joint_voxels, 6u * 9);
  // After the cut, the only elements of half B that share a node with half A are the joints.
  const fea::HexLevel level = fea::buildHexLevel(s.grid);
  const std::vector<char> joint = jointElements(level, s.half);
  std::size_t joined = 0;
  for (const char j : joint) joined += j != 0;
  EXPECT_EQ(joined, s.joint_voxels);
  // Without pins the cut is complete: no element of B touches A.
  const SeparatedHalves apart = separateHalves(tube, tubeSeam(30, {}));
  const std::vector<char> none = jointElements(fea::buildHexLevel(apart.grid), apart.half);
  for (const char j : none) ASSERT_EQ(j, 0);
}

TEST(AssemblyAnalysis, two_halves_joined_at_pins_are_less_stiff_than_one_piece_and_stiffer_than_one_half) {
  // A thick PLA tube (radii 10 / 16 mm, 250 mm long: a beam, bending dominates its deflection) in the
  // 3-point rig (200 N on +y at mid-length, rollers at 15 % from the ends), split by the plane y = 0
  // into the loaded front half A and the supported back half B with 3 pins on each seam. Beam theory
  // brackets it: one piece I = pi (R^4 - r^4) / 4 = 43,600 mm^4; one half about its own centroid
  // 4,440 mm^4; the two halves bending together 8,880 mm^4 with no shear between them, more with the
  // pins' shear.
  const fea::VoxelGrid tube = tubeVoxels(10, 6, 250, 1);
  const AssemblySeam seam = tubeSeam(10, {65, 125, 185});
  const CastAnalysis one_piece = analyzeCast(tube, rig());
  const CastAnalysis half = analyzeCast(singleHalf(tube, seam, 'A'), rig());
  CastAnalysisOptions as_printed = rig();
  as_printed.assembly = seam;
  const CastAnalysis assembly = analyzeCast(tube, as_printed);
  std::printf("beam: iterations %d / %d / %d, solve ms %.0f / %.0f / %.0f\n", one_piece.fea_iterations, assembly.fea_iterations,
              half.fea_iterations, one_piece.solve_ms, assembly.solve_ms, half.solve_ms);
  std::printf("beam: stiffness N/mm: one piece %.1f, assembly %.1f, half A alone %.1f; peak MPa: %.2f, %.2f (joints %.2f), %.2f\n",
              one_piece.stiffness_n_per_mm, assembly.stiffness_n_per_mm, half.stiffness_n_per_mm, one_piece.peak_von_mises_mpa,
              assembly.peak_von_mises_mpa, assembly.joint_peak_von_mises_mpa, half.peak_von_mises_mpa);
  EXPECT_TRUE(assembly.assembly);
  EXPECT_EQ(assembly.pins_joined, 6u);
  // The bodies' coarse correction (docs/fea-solver.md "Bodies"): without it, 2e-5 after 200 iterations.
  EXPECT_LE(assembly.fea_iterations, 6 * one_piece.fea_iterations);
  EXPECT_LT(assembly.stiffness_n_per_mm, 0.9 * one_piece.stiffness_n_per_mm);
  EXPECT_GT(assembly.stiffness_n_per_mm, 1.1 * half.stiffness_n_per_mm);
  // What the one-piece analysis hides: the halves bend separately, so the stress away from the pins
  // and the rig's patches is higher in the assembly.
  EXPECT_GT(assembly.peak_von_mises_mpa, one_piece.peak_von_mises_mpa);
}

TEST(AssemblyAnalysis, a_thin_cast_shell_as_two_halves_is_far_less_stiff_than_in_one_piece) {
  // A cast-like shell (4 mm wall, inner radius 30 mm, 200 mm): under the rig's 10 mm load patch its
  // deflection is mostly the wall flattening, not beam bending. In one piece the ring resists that;
  // as two halves joined at 3 pins per seam, the front half's arch is held only at the pins and the
  // load reaches the rollers through the back half's arch. Measured 2026-12-23: one piece 2352 N/mm,
  // assembly 938 N/mm, and the front half alone on the rollers (held along its cut edges) 1814 N/mm:
  // on a shell the single half sitting on its cut faces is stiffer than the pinned assembly, which
  // carries nothing across the seam but the pins (docs/structural.md "The assembly").
  const fea::VoxelGrid tube = tubeVoxels(30, 4, 200, 1);
  const AssemblySeam seam = tubeSeam(30, {50, 100, 150});
  const CastAnalysis one_piece = analyzeCast(tube, rig());
  CastAnalysisOptions as_printed = rig();
  as_printed.assembly = seam;
  const CastAnalysis assembly = analyzeCast(tube, as_printed);
  std::printf("shell: iterations %d / %d, solve ms %.0f / %.0f\n", one_piece.fea_iterations, assembly.fea_iterations,
              one_piece.solve_ms, assembly.solve_ms);
  std::printf("shell: stiffness N/mm: one piece %.1f, assembly %.1f; peak MPa %.2f, %.2f\n", one_piece.stiffness_n_per_mm,
              assembly.stiffness_n_per_mm, one_piece.peak_von_mises_mpa, assembly.peak_von_mises_mpa);
  EXPECT_LE(assembly.fea_iterations, 6 * one_piece.fea_iterations);
  EXPECT_LT(assembly.stiffness_n_per_mm, 0.6 * one_piece.stiffness_n_per_mm);
  EXPECT_GT(assembly.stiffness_n_per_mm, 0.2 * one_piece.stiffness_n_per_mm);
  EXPECT_GT(assembly.peak_von_mises_mpa, 2 * one_piece.peak_von_mises_mpa);
}

TEST(AssemblyAnalysis, halves_without_pins_are_refused_as_not_held) {
  const fea::VoxelGrid tube = tubeVoxels(30, 4, 120, 2);
  CastAnalysisOptions o = rig();
  o.voxel_size_mm = 2;
  o.assembly = tubeSeam(30, {});
  try {
    analyzeCast(tube, o);
    FAIL() << "two halves without pins were analysed";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("two halves joined at 0 pins"), std::string::npos) << e.what();
  }
}

TEST(CastAnalysisDirections, the_rig_from_four_directions_gives_their_envelope_on_one_hierarchy) {
  // The thick tube of the beam test in the rig turned about its axis to 0, 45, 90 and 135 degrees
  // (CastAnalysisOptions::load_directions 4). In one piece the round tube is the same beam in every
  // direction: the four stiffnesses agree within 5 % (the voxels' staircase differs at 45 degrees).
  // As the printed halves (plane y = 0, seams at +-x) they do not: at 0 degrees the seams lie on the
  // neutral plane, at 90 degrees on the outermost fibres.
  const fea::VoxelGrid tube = tubeVoxels(10, 6, 250, 1);
  CastAnalysisOptions four = rig();
  four.load_directions = 4;
  const CastAnalysis a = analyzeCast(tube, four);
  ASSERT_EQ(a.directions.size(), 4u);
  double peak = 0, weakest = 1e300, slowest = 0;
  int iterations = 0;
  for (std::size_t k = 0; k < 4; ++k) {
    const auto& d = a.directions[k];
    std::printf("one piece at %g deg: load direction (%.3f, %.3f, %.3f), %.2f MPa, %.1f N/mm, %d iterations\n", d.angle_deg,
                d.load_direction.x(), d.load_direction.y(), d.load_direction.z(), d.peak_von_mises_mpa, d.stiffness_n_per_mm,
                d.fea_iterations);
    EXPECT_DOUBLE_EQ(d.angle_deg, 45.0 * double(k));
    // +y turned about +z by the angle.
    const double angle = d.angle_deg * std::acos(-1.0) / 180;
    EXPECT_NEAR(d.load_direction.x(), -std::sin(angle), 1e-9);
    EXPECT_NEAR(d.load_direction.y(), std::cos(angle), 1e-9);
    peak = std::max(peak, d.peak_von_mises_mpa);
    weakest = std::min(weakest, d.stiffness_n_per_mm);
    slowest = std::max(slowest, d.stiffness_n_per_mm);
    iterations += d.fea_iterations;
  }
  EXPECT_DOUBLE_EQ(a.peak_von_mises_mpa, peak);
  EXPECT_DOUBLE_EQ(a.stiffness_n_per_mm, weakest);
  EXPECT_EQ(a.fea_iterations, iterations);
  EXPECT_LT(slowest / weakest, 1.05);
  // The first direction is the preset itself: the same figures as a one-direction analysis.
  const CastAnalysis one = analyzeCast(tube, rig());
  EXPECT_DOUBLE_EQ(one.directions.at(0).stiffness_n_per_mm, a.directions[0].stiffness_n_per_mm);
  EXPECT_DOUBLE_EQ(one.peak_von_mises_mpa, a.directions[0].peak_von_mises_mpa);
  // The envelope covers every direction's stress voxel by voxel.
  for (std::size_t e = 0; e < one.von_mises_mpa.size(); ++e)
    if (!one.contact_zone[e] && !a.contact_zone[e]) ASSERT_GE(a.von_mises_mpa[e], one.von_mises_mpa[e]);

  CastAnalysisOptions printed = four;
  printed.assembly = tubeSeam(10, {65, 125, 185});
  const CastAnalysis halves = analyzeCast(tube, printed);
  ASSERT_EQ(halves.directions.size(), 4u);
  for (const auto& d : halves.directions)
    std::printf("assembly at %g deg: %.2f MPa, %.1f N/mm, %d iterations\n", d.angle_deg, d.peak_von_mises_mpa,
                d.stiffness_n_per_mm, d.fea_iterations);
  EXPECT_GT(halves.directions[2].stiffness_n_per_mm, 1.1 * halves.directions[0].stiffness_n_per_mm);
  for (std::size_t k = 0; k < 4; ++k) EXPECT_LT(halves.directions[k].stiffness_n_per_mm, a.directions[k].stiffness_n_per_mm);
}

TEST(CastAnalysisDirections, are_refused_out_of_range_or_with_a_load_case) {
  CastAnalysisOptions o = rig();
  o.load_directions = 0;
  EXPECT_THROW(validate(o, "fea"), InputError);
  o.load_directions = 13;
  EXPECT_THROW(validate(o, "fea"), InputError);
  o.load_directions = 4;
  o.load_case = fea::LoadCaseSpec{};
  EXPECT_THROW(validate(o, "fea"), InputError);
}

TEST(HalfOfEachVoxel, gives_a_piece_the_plane_cuts_off_its_side_to_the_other_half) {
  // A tube (inner radius 30, wall 4 mm, split by y = 0) with a knob on half B's wall that rises 2 mm
  // across the plane, away from half A's wall: the knob's top is on A's side of the plane but
  // touches nothing of A, so it belongs to B (as splitCast gives it to B: SplitResult::moved_pieces).
  fea::VoxelGrid g = tubeVoxels(30, 4, 120, 1);
  const std::size_t tube = g.voxels.size();
  // Voxel centres x = -35 + i + 0.5, y = -35 + j + 0.5: a bridge from the wall at x 33.5 to 36.5 at
  // y -2.5 and -1.5, and the knob at x 36.5 to 38.5 from y -0.5 up to 1.5.
  for (int k = 50; k <= 52; ++k) {
    for (int i = 68; i <= 71; ++i)
      for (int j = 32; j <= 33; ++j) g.voxels.push_back({i, j, k});
    for (int i = 71; i <= 73; ++i)
      for (int j = 34; j <= 36; ++j) g.voxels.push_back({i, j, k});
  }
  const AssemblySeam seam = tubeSeam(30, {30, 60, 90});
  const std::vector<uint32_t> half = halfOfEachVoxel(g, seam);
  std::size_t knob_top = 0;
  for (std::size_t v = 0; v < g.voxels.size(); ++v) {
    const double y = g.origin_mm.y() + (g.voxels[v][1] + 0.5) * g.voxel_size_mm;
    if (v >= tube && y > 0) {
      EXPECT_EQ(half[v], 1u) << "the knob's top is half B's";
      ++knob_top;
    } else {
      ASSERT_EQ(half[v], y >= 0 ? 0u : 1u) << "voxel " << v;
    }
  }
  EXPECT_EQ(knob_top, 3u * 3 * 2);
  // The cut treats it so: no gap is cut under the knob's top, and it counts on B.
  const SeparatedHalves plain = separateHalves(tubeVoxels(30, 4, 120, 1), seam);
  const SeparatedHalves knobbed = separateHalves(g, seam);
  EXPECT_EQ(knobbed.gap_voxels, plain.gap_voxels);
  EXPECT_EQ(knobbed.voxels_a, plain.voxels_a);
  EXPECT_EQ(knobbed.voxels_b, plain.voxels_b + (g.voxels.size() - tube));
  EXPECT_EQ(singleHalf(g, seam, 'B').voxels.size(), knobbed.voxels_b + knobbed.gap_voxels);
}
