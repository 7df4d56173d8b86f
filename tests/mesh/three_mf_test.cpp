#include "mesh/three_mf.h"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <string>

#include "core/error.h"
#include "mesh/mesh_test_meshes.h"
#include "support/test_support.h"

namespace castforge::mesh {
namespace {

namespace fs = std::filesystem;

// A cube moved off the origin (coordinates with fractional digits, as a printed part has) and a
// tube of another size: two objects that differ in every count.
TriangleMesh offsetCube() {
  TriangleMesh m = testing::cube(23.456789);
  for (auto& p : m.positions) p += Eigen::Vector3d(101.123456, -47.654321, 12.5);
  return m;
}

void expectInputError(const std::function<void()>& f, const std::string& part) {
  try {
    f();
    ADD_FAILURE() << "expected InputError containing '" << part << "'";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find(part), std::string::npos) << e.what();
  }
}

TEST(ThreeMf, round_trip_keeps_names_counts_and_coordinates_within_1e4_mm) {
  const fs::path dir = test::scratchDir("three_mf_round_trip");
  const TriangleMesh a = offsetCube();
  const TriangleMesh b = testing::tube(31.7, -20, 55.25, 40, 9);
  const fs::path path = dir / "cast.3mf";
  write3mf(path, {{"half_a", &a}, {"half_b", &b}});
  ASSERT_TRUE(fs::is_regular_file(path));
  // No temporary file is left next to the output.
  int files = 0;
  for (const auto& entry : fs::directory_iterator(dir)) files += entry.is_regular_file();
  EXPECT_EQ(files, 1);

  const std::vector<NamedMesh> back = read3mf(path);
  ASSERT_EQ(back.size(), 2u);
  const TriangleMesh* originals[2] = {&a, &b};
  const char* names[2] = {"half_a", "half_b"};
  for (int i = 0; i < 2; ++i) {
    SCOPED_TRACE(names[i]);
    EXPECT_EQ(back[i].name, names[i]);
    const TriangleMesh& in = *originals[i];
    const TriangleMesh& out = back[i].mesh;
    ASSERT_EQ(out.vertexCount(), in.vertexCount());
    ASSERT_EQ(out.faceCount(), in.faceCount());
    double worst = 0;
    for (std::size_t v = 0; v < in.vertexCount(); ++v)
      worst = std::max(worst, (out.positions[v] - in.positions[v]).cwiseAbs().maxCoeff());
    EXPECT_LT(worst, 1e-4);
    for (std::size_t f = 0; f < in.faceCount(); ++f) EXPECT_EQ(out.triangles[f], in.triangles[f]) << "face " << f;
  }
  // The orientation survives: the cube still encloses its positive volume.
  EXPECT_NEAR(testing::signedVolume(back[0].mesh), std::pow(23.456789, 3), 1e-2);
}

TEST(ThreeMf, package_is_a_zip_holding_the_3d_model_part) {
  const fs::path dir = test::scratchDir("three_mf_package");
  const TriangleMesh a = testing::cube(10);
  write3mf(dir / "one.3mf", {{"cube", &a}});
  const std::string bytes = test::readFile(dir / "one.3mf");
  ASSERT_GE(bytes.size(), 4u);
  EXPECT_EQ(bytes.substr(0, 2), "PK");  // an OPC package is a zip archive
  EXPECT_NE(bytes.find("3D/3dmodel.model"), std::string::npos);
}

TEST(ThreeMf, bad_inputs_name_the_problem) {
  const fs::path dir = test::scratchDir("three_mf_errors");
  const TriangleMesh a = testing::cube(10);
  const TriangleMesh empty;
  expectInputError([&] { write3mf(dir / "x.stl", {{"a", &a}}); }, ".3mf");
  expectInputError([&] { write3mf(dir / "x.3mf", {}); }, "no objects");
  expectInputError([&] { write3mf(dir / "x.3mf", {{"", &a}}); }, "empty name");
  expectInputError([&] { write3mf(dir / "x.3mf", {{"a", &a}, {"a", &a}}); }, "used twice");
  expectInputError([&] { write3mf(dir / "x.3mf", {{"a", nullptr}}); }, "null");
  expectInputError([&] { write3mf(dir / "x.3mf", {{"a", &empty}}); }, "no triangles");
  expectInputError([&] { write3mf(dir / "missing" / "x.3mf", {{"a", &a}}); }, "does not exist");
  EXPECT_FALSE(fs::exists(dir / "x.3mf"));

  expectInputError([&] { read3mf(dir / "absent.3mf"); }, "no such file");
  {
    std::ofstream junk(dir / "junk.3mf", std::ios::binary);
    junk << "this is not a zip archive";
  }
  expectInputError([&] { read3mf(dir / "junk.3mf"); }, "junk.3mf");
}

}  // namespace
}  // namespace castforge::mesh
