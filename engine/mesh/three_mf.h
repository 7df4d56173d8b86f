#pragma once
// @brief 3MF files (3D Manufacturing Format) for printing: several named meshes in one file, in
// millimetres, written and read by lib3mf.
//
//   using namespace castforge;
//   mesh::write3mf("out/cast.3mf", {{"half_a", &split.half_a}, {"half_b", &split.half_b}});
//   std::vector<mesh::NamedMesh> parts = mesh::read3mf("out/cast.3mf");  // parts[0].name == "half_a"
//
// Each mesh becomes one mesh object with its name and one build item (identity transform), in the
// order given, with the model unit "millimeter". 3MF stores vertex coordinates as 32-bit floats
// (about 1e-5 mm at 100 mm from the origin); per-vertex and per-face properties are not written.
// Writes go through writeFileAtomically: a failed write leaves no file behind.

#include <filesystem>
#include <string>
#include <utility>
#include <vector>

#include "mesh/triangle_mesh.h"

namespace castforge::mesh {

/// One object of a 3MF file.
struct NamedMesh {
  std::string name;   ///< the object's name ("" when the file gives none)
  TriangleMesh mesh;  ///< positions in mm, with the build item's transform applied
};

/// Writes `objects` (name, mesh) to `path` (extension .3mf). Throws InputError for another extension,
/// a missing output folder, no objects, a null or empty mesh, an invalid mesh (requireValidMesh), an
/// empty name or a name used twice, or more than 2^31 vertices; Error when lib3mf or the write fails.
void write3mf(const std::filesystem::path& path,
              const std::vector<std::pair<std::string, const TriangleMesh*>>& objects);

/// Reads every build item of a 3MF file as one mesh, in the order of the build, converted from the
/// file's unit to mm and with the item's transform applied. Throws InputError for a missing file, a
/// file lib3mf cannot read (the message carries lib3mf's), or a build item that is not a mesh object
/// (components are not supported).
std::vector<NamedMesh> read3mf(const std::filesystem::path& path);

}  // namespace castforge::mesh
