#pragma once
// @brief Reading and writing triangle meshes: STL (ASCII and binary), OBJ, OFF and PLY, the format
// chosen by the file extension.
//
//   castforge::mesh::ReadReport report;
//   castforge::mesh::TriangleMesh leg = castforge::mesh::readMesh("scan.stl", {.scale = 1000}, &report);  // file in metres
//   castforge::mesh::writeMesh("out/leg.ply", leg);  // binary PLY with every vertex and face property
//
// Every problem with an input file is a castforge::InputError whose message names the file and says
// what is wrong ("scan.stl: binary STL size mismatch: header says 1200 facets, so 60084 bytes are
// expected, but the file has 58000 bytes (truncated, or not an STL file)"). Writes go through
// writeFileAtomically: a failed write leaves no file behind.

#include <cstddef>
#include <filesystem>
#include <string>
#include <vector>

#include "mesh/mesh_repair.h"
#include "mesh/triangle_mesh.h"

namespace castforge::mesh {

/// A mesh whose bounding-box diagonal is below this (after scaling) is refused: castforge works in
/// millimetres and no limb is 5 mm across, so such a file is almost surely in metres.
inline constexpr double kMinMeshDiagonalMm = 5.0;

/// "mm", "cm", "m", "in" -> mm per unit (ReadOptions::scale); InputError "<field> = <units> must be
/// mm, cm, m or in" for anything else. The one rule behind the job file's input.units and every
/// command's --units.
double unitScaleToMm(const std::string& units, const std::string& field);

struct ReadOptions {
  /// Multiplies every coordinate: file units -> mm (a file in metres needs 1000, the CLI's `--units m`).
  double scale = 1.0;
  /// Merge exactly equal vertices (the first step of repairMesh). STL stores every facet's corners
  /// apart, so without it an STL surface falls apart into loose triangles.
  bool merge_duplicate_vertices = true;
  /// Split polygons with more than three vertices (OBJ, OFF, PLY) as fans around their first vertex,
  /// copying face properties to every piece; false makes such a polygon an InputError.
  bool triangulate_polygons = true;
  /// Refuse a mesh under 5 mm across (after scaling): a file in metres read as mm. false for a reader
  /// that decides the unit itself afterwards (mesh::readLimbMesh with units = auto).
  bool refuse_tiny = true;
};

/// What readMesh read.
struct ReadReport {
  std::string format;               ///< e.g. "binary STL", "ASCII STL", "OBJ", "OFF", "PLY (ascii)"
  std::size_t file_vertices = 0;    ///< vertices in the file; for STL the facet corners (3 per facet)
  std::size_t file_faces = 0;       ///< polygons (facets) in the file
  std::size_t triangulated_polygons = 0;  ///< polygons of more than three vertices split as fans
  RepairReport repair;              ///< what the duplicate-vertex merge did
  /// e.g. {"binary STL: 12 facets, 36 corners", "merged 28 duplicate vertices"}.
  std::vector<std::string> messages() const;
};

/// Reads .stl (ASCII or binary, told apart by the binary size rule 84 + 50 * facets, never by the
/// header text), .obj, .off (CGAL's readers) or .ply (ascii, binary little- or big-endian; every
/// scalar vertex property other than x, y, z and every scalar face property, of any PLY type, becomes
/// a property). Positions are scaled by options.scale to mm. Throws InputError for a missing, empty,
/// truncated or malformed file, a non-finite coordinate, a face index out of range, an unknown
/// extension, or a mesh under kMinMeshDiagonalMm across.
TriangleMesh readMesh(const std::filesystem::path& path, const ReadOptions& options = {},
                      ReadReport* report = nullptr);

struct WriteOptions {
  /// STL and PLY: write text instead of binary (OBJ is always text).
  bool ascii = false;
  /// PLY: positions as double instead of float (float keeps ~0.01 um at 1 m: enough for printing).
  bool double_positions = false;
  /// PLY: properties as double instead of float.
  bool double_properties = false;
};

/// Writes .stl (binary, or ASCII with options.ascii; geometry only), .obj (geometry only, shortest
/// round-trip decimal coordinates) or .ply (binary little-endian by default; every vertex and face
/// property). Throws InputError for an unsupported extension, a missing output folder, an invalid
/// mesh (requireValidMesh) or a property name PLY cannot hold; Error when the write fails.
void writeMesh(const std::filesystem::path& path, const TriangleMesh& mesh, const WriteOptions& options = {});

}  // namespace castforge::mesh
