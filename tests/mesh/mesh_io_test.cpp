#include "mesh/mesh_io.h"

#include <gtest/gtest.h>

#include <array>
#include <bit>
#include <cmath>
#include <cstring>
#include <fstream>
#include <functional>
#include <initializer_list>
#include <limits>
#include <random>

#include "core/error.h"
#include "mesh/mesh_test_meshes.h"
#include "mesh/mesh_topology.h"
#include "support/test_support.h"

namespace castforge::mesh {
namespace {

namespace fs = std::filesystem;
using testing::cube;
using testing::tube;

void writeBytes(const fs::path& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

std::string readBytes(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

// Runs `f`, which must throw InputError whose message contains every one of `parts`.
void expectInputError(const std::function<void()>& f, std::initializer_list<std::string> parts) {
  try {
    f();
    ADD_FAILURE() << "no InputError thrown";
  } catch (const InputError& e) {
    const std::string what = e.what();
    for (const std::string& part : parts) EXPECT_NE(what.find(part), std::string::npos) << "'" << part << "' not in: " << what;
  } catch (const std::exception& e) {
    ADD_FAILURE() << "not an InputError: " << e.what();
  }
}

template <typename T>
void put(std::string& out, T value, bool big_endian = false) {
  auto bytes = std::bit_cast<std::array<char, sizeof(T)>>(value);
  if (big_endian != (std::endian::native == std::endian::big)) std::reverse(bytes.begin(), bytes.end());
  out.append(bytes.data(), bytes.size());
}

// A binary STL written independently of writeMesh, with a chosen 80-byte header.
std::string binaryStl(const TriangleMesh& m, const std::string& header) {
  std::string out = header;
  out.resize(80, ' ');
  put(out, static_cast<uint32_t>(m.faceCount()));
  for (const auto& t : m.triangles) {
    for (int k = 0; k < 3; ++k) put(out, 0.0f);
    for (uint32_t v : t)
      for (int k = 0; k < 3; ++k) put(out, static_cast<float>(m.positions[v][k]));
    put(out, uint16_t{0});
  }
  return out;
}

// The corners of every face, in order: equal for two meshes that differ only in vertex numbering.
void expectSameGeometry(const TriangleMesh& a, const TriangleMesh& b) {
  ASSERT_EQ(a.vertexCount(), b.vertexCount());
  ASSERT_EQ(a.faceCount(), b.faceCount());
  for (std::size_t f = 0; f < a.faceCount(); ++f)
    for (int k = 0; k < 3; ++k)
      ASSERT_EQ(a.positions[a.triangles[f][k]], b.positions[b.triangles[f][k]]) << "face " << f << " corner " << k;
}

TriangleMesh floatExact(TriangleMesh m) {
  for (auto& p : m.positions) p = p.cast<float>().cast<double>();
  return m;
}

// The tube with properties on both elements, all exactly representable as float.
TriangleMesh tubeWithProperties() {
  TriangleMesh m = floatExact(tube(40, -30, 90, 48, 7));
  std::vector<double> T(m.vertexCount()), mask(m.vertexCount()), cell(m.faceCount());
  for (std::size_t v = 0; v < T.size(); ++v) {
    T[v] = 32.5 + 0.25 * double(v % 11);
    mask[v] = v % 3 == 0 ? 1 : 0;
  }
  for (std::size_t f = 0; f < cell.size(); ++f) cell[f] = double(f / 4);
  m.vertex_properties["T"] = T;
  m.vertex_properties["mask"] = mask;
  m.face_properties["cell"] = cell;
  return m;
}

void expectIdentical(const TriangleMesh& a, const TriangleMesh& b) {
  EXPECT_EQ(a.positions, b.positions);
  EXPECT_EQ(a.triangles, b.triangles);
  EXPECT_EQ(a.vertex_properties, b.vertex_properties);
  EXPECT_EQ(a.face_properties, b.face_properties);
}

TEST(MeshIo, BinaryStlRoundTrip) {
  const fs::path dir = test::scratchDir("MeshIo.BinaryStlRoundTrip");
  TriangleMesh m = cube(100);
  for (auto& p : m.positions) p += Eigen::Vector3d(0.5, -12.25, 7.75);  // exact in float
  writeMesh(dir / "cube.stl", m);
  const std::string bytes = readBytes(dir / "cube.stl");
  EXPECT_EQ(bytes.size(), 84u + 50u * 12u);
  EXPECT_NE(bytes.compare(0, 5, "solid"), 0) << "a binary STL header must not start with 'solid'";
  ReadReport report;
  const TriangleMesh back = readMesh(dir / "cube.stl", {}, &report);
  expectSameGeometry(back, m);
  EXPECT_EQ(report.format, "binary STL");
  EXPECT_EQ(report.file_faces, 12u);
  EXPECT_EQ(report.file_vertices, 36u);
  EXPECT_EQ(report.repair.merged_vertices, 28u);
  EXPECT_EQ(report.messages(), (std::vector<std::string>{"binary STL: 12 facets, 36 corners", "merged 28 duplicate vertices"}));
  // Written normals are the unit face normals.
  float nz;
  std::memcpy(&nz, bytes.data() + 84 + 8, 4);
  EXPECT_FLOAT_EQ(nz, -1.0f);  // face 0 is on the bottom
  EXPECT_TRUE(inspectMesh(back).closed);
}

TEST(MeshIo, AsciiAndBinaryStlOfTheSameCubeGiveTheSameMesh) {
  const fs::path dir = test::scratchDir("MeshIo.AsciiAndBinaryStl");
  const TriangleMesh m = cube(100);
  writeMesh(dir / "binary.stl", m);
  writeMesh(dir / "ascii.stl", m, {.ascii = true});
  EXPECT_EQ(readBytes(dir / "ascii.stl").compare(0, 6, "solid "), 0);
  ReadReport rb, ra;
  const TriangleMesh b = readMesh(dir / "binary.stl", {}, &rb);
  const TriangleMesh a = readMesh(dir / "ascii.stl", {}, &ra);
  EXPECT_EQ(a.positions, b.positions);
  EXPECT_EQ(a.triangles, b.triangles);
  EXPECT_EQ(ra.format, "ASCII STL");
  EXPECT_EQ(ra.repair.merged_vertices, rb.repair.merged_vertices);
  expectSameGeometry(a, m);
  // Without the merge, both keep the 36 corners the file stores.
  EXPECT_EQ(readMesh(dir / "ascii.stl", {.merge_duplicate_vertices = false}).vertexCount(), 36u);
  EXPECT_EQ(readMesh(dir / "binary.stl", {.merge_duplicate_vertices = false}).vertexCount(), 36u);
}

TEST(MeshIo, AsciiStlKeepsFullDoublePrecision) {
  const fs::path dir = test::scratchDir("MeshIo.AsciiStlPrecision");
  const TriangleMesh m = tube(33.3, 0, 71.1, 17, 3);  // coordinates not exact in float
  writeMesh(dir / "tube.stl", m, {.ascii = true});
  expectSameGeometry(readMesh(dir / "tube.stl"), m);
}

TEST(MeshIo, HandWrittenAsciiStl) {
  const fs::path dir = test::scratchDir("MeshIo.HandWrittenAsciiStl");
  writeBytes(dir / "square.stl",
             "solid square\n"
             "  facet normal 0 0 1\n    outer loop\n      vertex 0 0 0\n      vertex 100 0 0\n"
             "      vertex 100 100 0\n    endloop\n  endfacet\n"
             "  facet normal 0 0 1\r\n    outer loop\r\n      vertex 0 0 0\r\n      vertex 100 100 0\r\n"
             "      vertex 0 100 0\r\n    endloop\r\n  endfacet\r\n"
             "endsolid square\n");
  const TriangleMesh m = readMesh(dir / "square.stl");
  EXPECT_EQ(m.vertexCount(), 4u);
  EXPECT_EQ(m.faceCount(), 2u);
  EXPECT_DOUBLE_EQ(totalArea(m), 10000.0);
  EXPECT_EQ(m.triangles[1], (std::array<uint32_t, 3>{0, 2, 3}));
}

TEST(MeshIo, BinaryStlWithSolidOrColorHeaderIsReadAsBinary) {
  const fs::path dir = test::scratchDir("MeshIo.BinaryStlHeaders");
  const TriangleMesh m = cube(100);
  for (const std::string header : {"solid part exported by a CAD program", "COLOR=\x7f\x7f\x7f MATERIAL=", "solid\n"}) {
    writeBytes(dir / "cube.stl", binaryStl(m, header));
    ReadReport report;
    const TriangleMesh back = readMesh(dir / "cube.stl", {}, &report);
    EXPECT_EQ(report.format, "binary STL") << header;
    expectSameGeometry(back, m);
  }
}

TEST(MeshIo, PlyRoundTripWithProperties) {
  const fs::path dir = test::scratchDir("MeshIo.PlyRoundTrip");
  const TriangleMesh m = tubeWithProperties();
  writeMesh(dir / "binary.ply", m);
  writeMesh(dir / "ascii.ply", m, {.ascii = true});
  const std::string header = readBytes(dir / "binary.ply").substr(0, 400);
  EXPECT_NE(header.find("format binary_little_endian 1.0\n"), std::string::npos);
  EXPECT_NE(header.find("property float T\n"), std::string::npos);
  EXPECT_NE(header.find("property float cell\n"), std::string::npos);
  ReadReport report;
  expectIdentical(readMesh(dir / "binary.ply", {}, &report), m);
  EXPECT_EQ(report.format, "PLY (binary_little_endian)");
  EXPECT_EQ(report.repair.merged_vertices, 0u);
  expectIdentical(readMesh(dir / "ascii.ply", {}, &report), m);
  EXPECT_EQ(report.format, "PLY (ascii)");
}

TEST(MeshIo, PlyDoubleOptionsKeepEveryBit) {
  const fs::path dir = test::scratchDir("MeshIo.PlyDouble");
  TriangleMesh m = tube(40.1, -3.3, 77.7, 31, 5);
  std::vector<double> tau(m.vertexCount());
  for (std::size_t v = 0; v < tau.size(); ++v) tau[v] = std::sqrt(2.0 + v) / 3.0;
  m.vertex_properties["tau"] = tau;
  m.face_properties["area"] = std::vector<double>(m.faceCount(), 1.0 / 7.0);
  const WriteOptions exact{.double_positions = true, .double_properties = true};
  writeMesh(dir / "binary.ply", m, exact);
  expectIdentical(readMesh(dir / "binary.ply"), m);
  WriteOptions ascii = exact;
  ascii.ascii = true;
  writeMesh(dir / "ascii.ply", m, ascii);
  expectIdentical(readMesh(dir / "ascii.ply"), m);
  // The float default rounds positions and properties to float.
  writeMesh(dir / "float.ply", m);
  const TriangleMesh f = readMesh(dir / "float.ply");
  EXPECT_EQ(f.positions[5], m.positions[5].cast<float>().cast<double>());
  EXPECT_EQ(f.vertex_properties.at("tau")[5], double(float(tau[5])));
}

TEST(MeshIo, PlyBigEndianEveryScalarTypeAndSkippedElements) {
  const fs::path dir = test::scratchDir("MeshIo.PlyBigEndian");
  std::string ply =
      "ply\nformat binary_big_endian 1.0\ncomment every PLY scalar type\n"
      "element vertex 4\nproperty float x\nproperty float y\nproperty double z\n"
      "property uchar red\nproperty char c\nproperty short s\nproperty ushort us\nproperty int i\n"
      "property uint ui\nproperty list uchar float skipped_list\n"
      "element edge 1\nproperty int vertex1\nproperty int vertex2\n"
      "element face 2\nproperty list uchar uint vertex_indices\nproperty int16 label\nproperty float32 quality\n"
      "end_header\n";
  const double xyz[4][3] = {{0, 0, 0}, {100, 0, 0}, {100, 100, 0}, {0, 100, 0.125}};
  for (int v = 0; v < 4; ++v) {
    put(ply, float(xyz[v][0]), true);
    put(ply, float(xyz[v][1]), true);
    put(ply, double(xyz[v][2]), true);
    put(ply, uint8_t(200 + v), true);
    put(ply, int8_t(-100 - v), true);
    put(ply, int16_t(-30000 + v), true);
    put(ply, uint16_t(60000 + v), true);
    put(ply, int32_t(-2000000000 + v), true);
    put(ply, uint32_t(4000000000u + v), true);
    put(ply, uint8_t(2), true);
    put(ply, 1.5f, true);
    put(ply, 2.5f, true);
  }
  put(ply, int32_t(0), true);
  put(ply, int32_t(1), true);
  put(ply, uint8_t(3), true);
  for (uint32_t i : {0u, 1u, 2u}) put(ply, i, true);
  put(ply, int16_t(-7), true);
  put(ply, 0.75f, true);
  put(ply, uint8_t(3), true);
  for (uint32_t i : {0u, 2u, 3u}) put(ply, i, true);
  put(ply, int16_t(9), true);
  put(ply, 0.5f, true);
  writeBytes(dir / "square.ply", ply);

  ReadReport report;
  const TriangleMesh m = readMesh(dir / "square.ply", {}, &report);
  EXPECT_EQ(report.format, "PLY (binary_big_endian)");
  ASSERT_EQ(m.vertexCount(), 4u);
  EXPECT_EQ(m.positions[3], Eigen::Vector3d(0, 100, 0.125));
  EXPECT_EQ(m.triangles, (std::vector<std::array<uint32_t, 3>>{{0, 1, 2}, {0, 2, 3}}));
  const std::vector<std::string> names{"c", "i", "red", "s", "ui", "us"};
  std::vector<std::string> got;
  for (const auto& [name, values] : m.vertex_properties) got.push_back(name);
  EXPECT_EQ(got, names);  // the list is skipped, x y z are positions
  EXPECT_EQ(m.vertex_properties.at("red"), (std::vector<double>{200, 201, 202, 203}));
  EXPECT_EQ(m.vertex_properties.at("c")[1], -101);
  EXPECT_EQ(m.vertex_properties.at("s")[2], -29998);
  EXPECT_EQ(m.vertex_properties.at("us")[3], 60003);
  EXPECT_EQ(m.vertex_properties.at("i")[0], -2000000000);
  EXPECT_EQ(m.vertex_properties.at("ui")[3], 4000000003.0);
  EXPECT_EQ(m.face_properties.at("label"), (std::vector<double>{-7, 9}));
  EXPECT_EQ(m.face_properties.at("quality"), (std::vector<double>{0.75, 0.5}));
}

TEST(MeshIo, AsciiPlyPolygonsAreFanTriangulatedWithTheirProperties) {
  const fs::path dir = test::scratchDir("MeshIo.AsciiPlyPolygons");
  writeBytes(dir / "cube.ply",
             "ply\r\nformat ascii 1.0\r\nelement vertex 8\r\nproperty float x\r\nproperty float y\r\n"
             "property float z\r\nproperty uchar mask\r\nelement face 6\r\n"
             "property list uchar int vertex_index\r\nproperty int side\r\nend_header\r\n"
             "0 0 0 1\n100 0 0 1\n100 100 0 0\n0 100 0 0\n0 0 100 1\n100 0 100 1\n100 100 100 0\n0 100 100 +1\n"
             "4 0 3 2 1 0\n4 4 5 6 7 1\n4 0 1 5 4 2\n4 3 7 6 2 3\n4 0 4 7 3 4\n4 1 2 6 5 5\n");
  ReadReport report;
  const TriangleMesh m = readMesh(dir / "cube.ply", {}, &report);
  EXPECT_EQ(report.triangulated_polygons, 6u);
  EXPECT_EQ(report.file_faces, 6u);
  ASSERT_EQ(m.faceCount(), 12u);
  EXPECT_EQ(m.triangles[0], (std::array<uint32_t, 3>{0, 3, 2}));
  EXPECT_EQ(m.triangles[1], (std::array<uint32_t, 3>{0, 2, 1}));
  EXPECT_EQ(m.face_properties.at("side"), (std::vector<double>{0, 0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5}));
  EXPECT_EQ(m.vertex_properties.at("mask")[7], 1);
  const MeshReport r = inspectMesh(m);
  EXPECT_DOUBLE_EQ(r.area, 60000.0);
  EXPECT_TRUE(r.closed);
  EXPECT_EQ(r.inconsistent_edges, 0u);
  expectInputError([&] { readMesh(dir / "cube.ply", {.triangulate_polygons = false}); },
                   {"cube.ply", "face 0 has 4 vertices"});
}

TEST(MeshIo, ObjRoundTripIsExact) {
  const fs::path dir = test::scratchDir("MeshIo.ObjRoundTrip");
  const TriangleMesh m = tube(41.7, -12.3, 88.8, 29, 6);
  writeMesh(dir / "tube.obj", m);
  ReadReport report;
  const TriangleMesh back = readMesh(dir / "tube.obj", {}, &report);
  EXPECT_EQ(report.format, "OBJ");
  EXPECT_EQ(back.positions, m.positions);
  EXPECT_EQ(back.triangles, m.triangles);
}

TEST(MeshIo, ObjWithTexturesNormalsQuadsAndRelativeIndices) {
  const fs::path dir = test::scratchDir("MeshIo.ObjForms");
  writeBytes(dir / "quad.obj",
             "# a square and a triangle\nmtllib x.mtl\no square\n"
             "v 0 0 0\nv 100 0 0\nv 100 100 0\nv 0 100 0\nvt 0 0\nvn 0 0 1\n"
             "usemtl skin\ns off\nf 1/1/1 2/1/1 3/1/1 4/1/1\n"
             "v 50 50 80\nf -5 -4 -1\n");
  const TriangleMesh m = readMesh(dir / "quad.obj");
  EXPECT_EQ(m.triangles, (std::vector<std::array<uint32_t, 3>>{{0, 1, 2}, {0, 2, 3}, {0, 1, 4}}));
  EXPECT_EQ(m.positions[4], Eigen::Vector3d(50, 50, 80));
}

TEST(MeshIo, OffWithQuads) {
  const fs::path dir = test::scratchDir("MeshIo.Off");
  writeBytes(dir / "cube.off",
             "OFF\n# a cube of quads\n8 6 12\n0 0 0\n100 0 0\n100 100 0\n0 100 0\n0 0 100\n100 0 100\n"
             "100 100 100\n0 100 100\n4 0 3 2 1\n4 4 5 6 7\n4 0 1 5 4\n4 3 7 6 2\n4 0 4 7 3\n4 1 2 6 5\n");
  ReadReport report;
  const TriangleMesh m = readMesh(dir / "cube.off", {}, &report);
  EXPECT_EQ(report.format, "OFF");
  EXPECT_EQ(report.triangulated_polygons, 6u);
  EXPECT_EQ(m.faceCount(), 12u);
  const MeshReport r = inspectMesh(m);
  EXPECT_DOUBLE_EQ(r.area, 60000.0);
  EXPECT_TRUE(r.closed);
  EXPECT_EQ(*r.genus, 0);
}

TEST(MeshIo, UnitsScaleAndTheTinyMeshCheck) {
  const fs::path dir = test::scratchDir("MeshIo.Units");
  writeMesh(dir / "cube_m.stl", cube(0.1));  // a 100 mm cube in metres
  const TriangleMesh m = readMesh(dir / "cube_m.stl", {.scale = 1000});
  EXPECT_NEAR(boundingBox(m).size().x(), 100.0, 1e-5);
  EXPECT_NEAR(totalArea(m), 60000.0, 0.01);
  expectInputError([&] { readMesh(dir / "cube_m.stl"); }, {"cube_m.stl", "0.173", "mm across", "--units m"});
  expectInputError([&] { readMesh(dir / "cube_m.stl", {.scale = -1}); }, {"cube_m.stl", "scale"});
}

class MeshIoBadInput : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = test::scratchDir(std::string("MeshIoBadInput.") + ::testing::UnitTest::GetInstance()->current_test_info()->name());
  }
  fs::path file(const std::string& name, const std::string& bytes) {
    writeBytes(dir_ / name, bytes);
    return dir_ / name;
  }
  // The problem must be reported, naming the file, and nothing may be written next to it.
  void expectRefused(const fs::path& path, std::initializer_list<std::string> parts) {
    const auto before = std::distance(fs::directory_iterator(dir_), fs::directory_iterator());
    std::vector<std::string> all{path.filename().string()};
    all.insert(all.end(), parts.begin(), parts.end());
    try {
      readMesh(path);
      ADD_FAILURE() << "no InputError for " << path;
    } catch (const InputError& e) {
      const std::string what = e.what();
      for (const auto& part : all) EXPECT_NE(what.find(part), std::string::npos) << "'" << part << "' not in: " << what;
    }
    EXPECT_EQ(std::distance(fs::directory_iterator(dir_), fs::directory_iterator()), before);
  }
  std::string cubeStl() const { return binaryStl(cube(100), "test"); }
  fs::path dir_;
};

TEST_F(MeshIoBadInput, MissingFile) { expectRefused(dir_ / "nowhere.stl", {"file not found"}); }

TEST_F(MeshIoBadInput, EmptyFile) { expectRefused(file("empty.stl", ""), {"the file is empty"}); }

TEST_F(MeshIoBadInput, Folder) {
  fs::create_directory(dir_ / "folder.stl");
  expectRefused(dir_ / "folder.stl", {"is a folder"});
}

TEST_F(MeshIoBadInput, UnknownExtension) { expectRefused(file("mesh.xyz", "v 0 0 0\n"), {"unknown mesh file extension '.xyz'"}); }

TEST_F(MeshIoBadInput, TruncatedBinaryStl) {
  expectRefused(file("cut.stl", cubeStl().substr(0, 600)),
                {"binary STL size mismatch", "header says 12 facets", "684 bytes are expected", "file has 600 bytes"});
  expectRefused(file("short.stl", cubeStl().substr(0, 50)), {"only 50 bytes", "too short for a binary STL"});
  // A binary file whose header starts with "solid", cut short, is still judged by its size.
  std::string solid = binaryStl(cube(100), "solid cube");
  expectRefused(file("solid_cut.stl", solid.substr(0, 650)), {"header says 12 facets", "file has 650 bytes"});
}

TEST_F(MeshIoBadInput, NanInBinaryStl) {
  std::string stl = cubeStl();
  const float nan = std::numeric_limits<float>::quiet_NaN();
  std::memcpy(stl.data() + 84 + 50 * 3 + 12 + 12 * 1, &nan, 4);  // facet 3, vertex 1, x
  expectRefused(file("nan.stl", stl), {"facet 3: vertex 1 has a non-finite coordinate (nan"});
  const float inf = std::numeric_limits<float>::infinity();
  stl = cubeStl();
  std::memcpy(stl.data() + 84 + 50 * 11 + 12 + 12 * 2 + 8, &inf, 4);  // facet 11, vertex 2, z
  expectRefused(file("inf.stl", stl), {"facet 11: vertex 2 has a non-finite coordinate", "inf)"});
}

TEST_F(MeshIoBadInput, NanInTextFormats) {
  expectRefused(file("nan.obj", "v 0 0 0\nv 100 0 0\nv 0 nan 0\nf 1 2 3\n"),
                {"line 3 (vertex 3)", "'nan' is not a finite number"});
  expectRefused(file("nan.off", "OFF\n3 1 0\n0 0 0\n100 0 0\n0 100 inf\n3 0 1 2\n"),
                {"line 5 (vertex 2)", "'inf' is not a finite number"});
  expectRefused(file("nan.stl",
                     "solid s\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex NaN 0 0\nvertex 0 100 0\n"
                     "endloop\nendfacet\nendsolid s\n"),
                {"line 5 (facet 0), vertex 1", "'NaN' is not a finite number"});
  expectRefused(file("nan.ply",
                     "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                     "element face 1\nproperty list uchar int vertex_indices\nend_header\n"
                     "0 0 0\n100 0 0\n0 nan 0\n3 0 1 2\n"),
                {"vertex 2 has a non-finite coordinate (0, nan, 0)"});
  expectRefused(file("word.ply",
                     "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                     "element face 1\nproperty list uchar int vertex_indices\nend_header\n"
                     "0 0 0\n100 zero 0\n0 1 0\n3 0 1 2\n"),
                {"vertex 1: 'zero' is not a number"});
}

TEST_F(MeshIoBadInput, NanInBinaryPly) {
  std::string ply =
      "ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty double x\nproperty double y\n"
      "property double z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n";
  const double coords[9] = {0, 0, 0, 100, 0, 0, 0, 100, std::numeric_limits<double>::infinity()};
  for (double c : coords) put(ply, c);
  put(ply, uint8_t(3));
  for (int32_t i : {0, 1, 2}) put(ply, i);
  expectRefused(file("inf.ply", ply), {"vertex 2 has a non-finite coordinate (0, 100, inf)"});
}

TEST_F(MeshIoBadInput, RandomBytes) {
  std::mt19937 rng(7);
  std::string noise(3000, '\0');
  for (char& c : noise) c = static_cast<char>(rng());
  expectRefused(file("noise.stl", noise), {"binary STL size mismatch", "file has 3000 bytes"});
  expectRefused(file("noise.ply", noise), {"does not start with 'ply'"});
  expectRefused(file("noise.obj", noise), {"not a text file"});
  expectRefused(file("noise.off", noise), {"no OFF header"});
}

TEST_F(MeshIoBadInput, TextFilesThatAreNotMeshes) {
  const std::string text =
      "castforge designs 3D-printed orthopedic casts.\nThis is a README, not a mesh, and it is long enough to "
      "pass for a binary header.\n";
  expectRefused(file("readme.stl", text), {"does not start with 'solid'", "not an STL file"});
  expectRefused(file("readme.ply", text), {"does not start with 'ply'"});
  expectRefused(file("readme.obj", text), {"line 1: unrecognized OBJ statement 'castforge'"});
  expectRefused(file("readme.off", text), {"does not start with an OFF header"});
  expectRefused(file("notes.stl", "solid state physics, chapter 1\nbands and gaps\n"),
                {"starts with 'solid' but has no 'endsolid' line"});
}

TEST_F(MeshIoBadInput, FaceIndexOutOfRange) {
  expectRefused(file("far.obj", "v 0 0 0\nv 100 0 0\nv 0 100 0\nf 1 2 9\n"),
                {"line 4: face 1 uses vertex 9, but the file has only 3 vertices (OBJ counts from 1)"});
  // One past the end slips through CGAL's own OBJ check; castforge's catches it.
  expectRefused(file("next.obj", "v 0 0 0\nv 100 0 0\nv 0 100 0\nf 1 2 4\n"),
                {"face 1 uses vertex 4, but the file has only 3 vertices (OBJ counts from 1)"});
  expectRefused(file("back.obj", "v 0 0 0\nv 100 0 0\nv 0 100 0\nf -1 -2 -5\n"), {"face 1 uses vertex"});
  expectRefused(file("far.off", "OFF\n3 1 0\n0 0 0\n100 0 0\n0 100 0\n3 0 1 5\n"),
                {"line 6 (face 0): uses vertex index 5, but the file has only 3 vertices"});
  expectRefused(file("far.ply",
                     "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                     "element face 2\nproperty list uchar int vertex_indices\nend_header\n"
                     "0 0 0\n100 0 0\n0 100 0\n3 0 1 2\n3 0 2 -1\n"),
                {"face 1 uses vertex before the first, but the file has only 3 vertices"});
  expectRefused(file("far2.ply",
                     "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                     "element face 1\nproperty list uchar int vertex_indices\nend_header\n"
                     "0 0 0\n100 0 0\n0 100 0\n3 0 1 3\n"),
                {"face 0 uses vertex 3, but the file has only 3 vertices"});
}

TEST_F(MeshIoBadInput, MalformedStructure) {
  expectRefused(file("open.stl", "solid s\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 100 0 0\n"),
                {"ends inside facet 0 (truncated)"});
  expectRefused(file("quad.stl",
                     "solid s\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 100 0 0\nvertex 100 100 0\n"
                     "vertex 0 100 0\nendloop\nendfacet\nendsolid s\n"),
                {"facet has 4 vertices (STL facets are triangles)"});
  expectRefused(file("points.obj", "v 0 0 0\nv 100 0 0\nv 0 100 0\n"), {"no faces ('f' lines) found"});
  expectRefused(file("line.obj", "v 0 0 0\nv 100 0 0\nv 0 100 0\nf 1 2\n"), {"face 1 has 2 vertices"});
  expectRefused(file("cloud.ply",
                     "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\n"
                     "end_header\n0 0 0\n"),
                {"no face element (a point cloud, not a mesh)"});
  expectRefused(file("cut.ply",
                     "ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                     "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n" +
                         std::string(30, '\0')),
                {"truncated"});
  expectRefused(file("huge.ply",
                     "ply\nformat binary_little_endian 1.0\nelement vertex 4000000000\nproperty float x\n"
                     "property float y\nproperty float z\nend_header\n" + std::string(64, '\0')),
                {"header declares 4000000000 'vertex' elements", "truncated?"});
  expectRefused(file("noend.ply", "ply\nformat ascii 1.0\nelement vertex 3\n"), {"no end_header line"});
  expectRefused(file("weird.ply", "ply\nformat binary_middle_endian 1.0\nend_header\n"),
                {"unknown PLY format 'binary_middle_endian'"});
  expectRefused(file("pair.ply",
                     "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                     "element face 1\nproperty list uchar int vertex_indices\nend_header\n"
                     "0 0 0\n100 0 0\n0 100 0\n2 0 1\n"),
                {"face 0 has 2 vertices (a face needs at least 3)"});
  expectRefused(file("huge.off", "OFF\n900000000 1 0\n0 0 0\n"), {"declares 900000000 vertices", "truncated?"});
  expectRefused(file("short.off", "OFF\n4 1 0\n0 0 0\n100 0 0\n0 100 0\n"), {"ends after 3 of 4 vertices"});
  expectRefused(file("nofaces.stl", binaryStl(TriangleMesh{}, "empty")), {"contains no triangles"});
}

TEST(MeshIoWrite, FailuresLeaveNothingBehind) {
  const fs::path dir = test::scratchDir("MeshIoWrite.Failures");
  auto entries = [&] { return std::distance(fs::directory_iterator(dir), fs::directory_iterator()); };
  expectInputError([&] { writeMesh(dir / "cube.off", cube(100)); }, {"cube.off", "cannot write '.off' files"});
  TriangleMesh broken = cube(100);
  broken.triangles[3][1] = 99;
  expectInputError([&] { writeMesh(dir / "broken.ply", broken); }, {"broken.ply", "face 3 uses vertex 99"});
  TriangleMesh spaced = cube(100);
  spaced.vertex_properties["skin temperature"] = std::vector<double>(8, 34.0);
  expectInputError([&] { writeMesh(dir / "spaced.ply", spaced); }, {"spaced.ply", "'skin temperature'"});
  expectInputError([&] { writeMesh(dir / "no" / "such" / "cube.stl", cube(100)); }, {"does not exist"});
  EXPECT_EQ(entries(), 0) << "a failed write left a file";

  // A failed write over an existing file keeps the old content.
  writeMesh(dir / "keep.ply", cube(100));
  const std::string before = readBytes(dir / "keep.ply");
  expectInputError([&] { writeMesh(dir / "keep.ply", spaced); }, {"keep.ply"});
  EXPECT_EQ(readBytes(dir / "keep.ply"), before);
  EXPECT_EQ(entries(), 1);
}

// Real meshes from ../shared/data. Counts are exact (the files are fixed); sizes are the measured
// bounding boxes to 0.01 mm (float data), which also agree with ../shared/data/README.md's rounded
// figures.
TEST(RealMeshes, OpenLimbMeanSkin) {
  CASTFORGE_SKIP_WITHOUT_SHARED_DATA();
  ReadReport read;
  const TriangleMesh m = readMesh(CASTFORGE_SHARED_MESH("lower-leg-openlimb-mean-skin.stl"), {}, &read);
  EXPECT_EQ(read.format, "binary STL");
  EXPECT_EQ(read.file_faces, 19161u);  // "~19k triangles"
  EXPECT_EQ(read.repair.merged_vertices, 47833u);
  const MeshReport r = inspectMesh(m);
  EXPECT_EQ(r.faces, 19161u);
  EXPECT_EQ(r.vertices, 9650u);
  const Eigen::Vector3d size = r.bbox_max - r.bbox_min;  // "~128 x 135 x 257 mm"
  EXPECT_NEAR(size.x(), 127.639, 0.01);
  EXPECT_NEAR(size.y(), 135.028, 0.01);
  EXPECT_NEAR(size.z(), 257.142, 0.01);
  EXPECT_NEAR(r.area, 86436.08, 0.1);
  EXPECT_EQ(r.components, 1u);
  EXPECT_TRUE(r.manifold);
  // Open at the proximal cut: one loop at the top of the box.
  ASSERT_EQ(r.boundaryLoopCount(), 1u);
  EXPECT_EQ(r.boundary_loops[0].vertexCount(), 137u);
  EXPECT_NEAR(r.boundary_loops[0].length, 399.843, 0.01);
  for (uint32_t v : r.boundary_loops[0].vertices) EXPECT_GT(m.positions[v].z(), r.bbox_max.z() - 2.0);
  EXPECT_EQ(*r.genus, 0);
  EXPECT_TRUE(r.self_intersecting_pairs.empty());
  EXPECT_EQ(r.degenerate_faces + r.duplicate_faces + r.non_manifold_edges, 0u);
}

TEST(RealMeshes, OpenLimbMeanBonesHasAColorHeaderAndIsNotInMillimetres) {
  CASTFORGE_SKIP_WITHOUT_SHARED_DATA();
  const fs::path path = CASTFORGE_SHARED_MESH("lower-leg-openlimb-mean-bones.stl");
  std::string head(80, '\0');
  std::ifstream(path, std::ios::binary).read(head.data(), 80);
  ASSERT_EQ(head.compare(0, 6, "COLOR="), 0);
  // Read as binary (size rule), its coordinates span 0.70 units: far below a limb in mm, so castforge
  // refuses it and points at --units m.
  expectInputError([&] { readMesh(path); }, {"lower-leg-openlimb-mean-bones.stl", "0.6956", "--units m"});
  ReadReport read;
  const TriangleMesh m = readMesh(path, {.scale = 1000}, &read);
  EXPECT_EQ(read.format, "binary STL");
  EXPECT_EQ(m.faceCount(), 19749u);
  EXPECT_EQ(m.vertexCount(), 9904u);
  const MeshReport r = inspectMesh(m);
  const Eigen::Vector3d size = r.bbox_max - r.bbox_min;
  EXPECT_NEAR(size.x(), 238.644, 0.01);
  EXPECT_NEAR(size.y(), 245.789, 0.01);
  EXPECT_NEAR(size.z(), 605.395, 0.01);
  // Measured: four components, two large (tibia-sized) and two small (fibula-sized) in area: a
  // tibia and fibula pair twice; one tibia is open at its top cut.
  const Components c = connectedComponents(m);
  ASSERT_EQ(c.count(), 4u);
  EXPECT_EQ(c.face_counts, (std::vector<std::size_t>{7693, 2246, 7362, 2448}));
  EXPECT_EQ(r.boundaryLoopCount(), 1u);
  EXPECT_TRUE(r.manifold);
  EXPECT_EQ(*r.genus, 0);
  EXPECT_TRUE(r.self_intersecting_pairs.empty());
}

TEST(RealMeshes, AmpscanScan) {
  CASTFORGE_SKIP_WITHOUT_SHARED_DATA();
  ReadReport read;
  const TriangleMesh m = readMesh(CASTFORGE_SHARED_MESH("lower-leg-ampscan.stl"), {}, &read);
  EXPECT_EQ(read.format, "binary STL");
  const MeshReport r = inspectMesh(m);
  EXPECT_EQ(r.faces, 14944u);  // "~15k triangles"
  EXPECT_EQ(r.vertices, 7530u);
  const Eigen::Vector3d size = r.bbox_max - r.bbox_min;  // "~115 x 127 x 260 mm"
  EXPECT_NEAR(size.x(), 114.684, 0.01);
  EXPECT_NEAR(size.y(), 127.057, 0.01);
  EXPECT_NEAR(size.z(), 260.112, 0.01);
  EXPECT_EQ(r.components, 1u);
  ASSERT_EQ(r.boundaryLoopCount(), 1u);  // "open at one end"
  EXPECT_EQ(r.boundary_loops[0].vertexCount(), 114u);
  EXPECT_NEAR(r.boundary_loops[0].length, 376.567, 0.01);
  EXPECT_TRUE(r.manifold);
  EXPECT_EQ(*r.genus, 0);
  EXPECT_EQ(r.inconsistent_edges, 0u);
  EXPECT_TRUE(r.self_intersecting_pairs.empty());
}

TEST(RealMeshes, WriteAndReadBackAsPly) {
  CASTFORGE_SKIP_WITHOUT_SHARED_DATA();
  const fs::path dir = test::scratchDir("RealMeshes.PlyRoundTrip");
  TriangleMesh m = readMesh(CASTFORGE_SHARED_MESH("lower-leg-ampscan.stl"));
  std::vector<double> z(m.vertexCount());
  for (std::size_t v = 0; v < z.size(); ++v) z[v] = static_cast<float>(m.positions[v].z());
  m.vertex_properties["height"] = z;
  writeMesh(dir / "scan.ply", m);
  expectIdentical(readMesh(dir / "scan.ply"), m);  // STL data is float already
}

}  // namespace
}  // namespace castforge::mesh
