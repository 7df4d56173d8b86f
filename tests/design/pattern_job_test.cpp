// design::runPatternJob / writePatternFolder, the pattern stage as `castforge pattern` runs it: the
// folder reads back through readDesignFolder, the baseline matches the optimized A(P), and every
// refusal names the field or the file.
#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "core/error.h"
#include "design/design_folder.h"
#include "design/folder_format.h"
#include "design/pattern_job.h"
#include "mesh/mesh_io.h"
#include "sample/body_part.h"
#include "support/test_support.h"

namespace castforge::design {
namespace {

namespace fs = std::filesystem;

/// A forearm sample with C rising linearly along its length from -2 to 4 (the range of castforge
/// thermal's C), written as PLY.
fs::path meshWithSensitivity(const fs::path& dir, bool with_C = true) {
  mesh::TriangleMesh m = sample::generateSample(sample::BodyPart::Forearm, {.target_triangles = 6000, .seed = 0});
  double lo = 1e300, hi = -1e300;
  for (const auto& p : m.positions) lo = std::min(lo, p.z()), hi = std::max(hi, p.z());
  std::vector<double> C(m.vertexCount());
  for (std::size_t v = 0; v < C.size(); ++v) C[v] = -2 + 6 * (m.positions[v].z() - lo) / (hi - lo);
  if (with_C) m.vertex_properties["C"] = C;
  const fs::path path = dir / (with_C ? "arm.ply" : "arm_no_C.ply");
  mesh::writeMesh(path, m);
  return path;
}

std::string refusal(const PatternJob& job) {
  try {
    runPatternJob(job);
  } catch (const InputError& e) {
    return e.what();
  }
  return "(no error)";
}

TEST(PatternJob, writes_a_folder_the_viewer_reads_with_a_baseline_of_the_same_covered_area) {
  const fs::path dir = test::scratchDir("design_pattern_job");
  PatternJob job;
  job.mesh = meshWithSensitivity(dir);
  job.output = dir / "out";
  job.pattern.initial_cells = 60;
  job.pattern.max_iterations = 15;
  const Timer started;
  OutputFolder out(job.output);
  const PatternJobResult r = runPatternJob(job);
  ASSERT_TRUE(r.baseline.has_value()) << (r.baseline_error ? *r.baseline_error : "");
  // The baseline is searched for the optimized pattern's A(P): within its stated tolerance or warned.
  const double rel = std::abs(r.baseline->pattern.energies.covered_area / r.optimized.energies.covered_area - 1);
  if (r.baseline->tolerance_met)
    EXPECT_LE(rel, 0.01);
  else
    EXPECT_FALSE(r.warnings.empty());
  EXPECT_GT(r.band.surface.faceCount(), 0u);
  EXPECT_EQ(r.surface.vertex_properties.count(keys::kSensitivity), 1u);
  EXPECT_EQ(r.surface.vertex_properties.count(keys::kDensity), 1u);

  const nlohmann::json m = writePatternFolder(job, r, out, started);
  EXPECT_EQ(m["kind"], "pattern");
  EXPECT_EQ(m["format"], kFolderFormat);
  EXPECT_EQ(m["options"]["cells"], 60);
  EXPECT_EQ(m["outputs"].size(), patternFolderFiles(r).size());
  for (const auto& f : patternFolderFiles(r)) EXPECT_TRUE(fs::is_regular_file(job.output / f)) << f;

  const DesignFolder folder = readDesignFolder(job.output);
  EXPECT_EQ(folder.kind, DesignFolder::Kind::Pattern);
  ASSERT_TRUE(folder.band.has_value());
  EXPECT_EQ(folder.band->faceCount(), r.band.surface.faceCount());
  ASSERT_TRUE(folder.uniform_band.has_value());
  EXPECT_EQ(folder.generators.size(), r.optimized.cells_end);
  EXPECT_EQ(folder.metrics, m);  // metrics.json as written

  // The same job again: the same folder (the seed fixes the pattern).
  const PatternJobResult again = runPatternJob(job);
  EXPECT_EQ(again.optimized.cells_end, r.optimized.cells_end);
  EXPECT_EQ(again.optimized.energies.E, r.optimized.energies.E);
}

TEST(PatternJob, refusals_name_the_field_or_the_file) {
  const fs::path dir = test::scratchDir("design_pattern_job_refusals");
  PatternJob job;
  job.mesh = meshWithSensitivity(dir);
  job.output = dir / "out";

  PatternJob bad = job;
  bad.pattern.band_width_mm = -1;
  EXPECT_NE(refusal(bad).find("pattern.band_width_mm = -1 must be a positive number"), std::string::npos) << refusal(bad);
  bad = job;
  bad.pattern.initial_cells = 100000;  // 6000 triangles hold at most 1500 cells
  EXPECT_NE(refusal(bad).find("pattern.initial_cells = 100000 must be at most"), std::string::npos) << refusal(bad);
  bad = job;
  bad.pattern.band_width_mm = 1e6;  // a band wider than the limb: refused at once, not minutes of work
  EXPECT_NE(refusal(bad).find("pattern.band_width_mm = "), std::string::npos) << refusal(bad);
  EXPECT_NE(refusal(bad).find("is too large for 1000 cells"), std::string::npos) << refusal(bad);
  bad = job;
  bad.mesh = meshWithSensitivity(dir, false);
  EXPECT_NE(refusal(bad).find("arm_no_C.ply: no vertex property 'C'"), std::string::npos) << refusal(bad);
  bad = job;
  bad.density = PatternDensity::Thermal;  // the mesh has C but no rho
  EXPECT_NE(refusal(bad).find("no vertex property 'rho'"), std::string::npos) << refusal(bad);
  bad = job;
  bad.output.clear();
  EXPECT_NE(refusal(bad).find("output"), std::string::npos) << refusal(bad);
}

}  // namespace
}  // namespace castforge::design
