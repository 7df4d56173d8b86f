#pragma once
// @brief Writing and reading design folders (`castforge design`) and pattern folders (`castforge
// pattern`). File names and property keys: folder_format.h; every file is documented in
// docs/design-job.md.
//
//   writeDesignFolder(result, "out/cast");               // each file under a temporary name, metrics.json last
//   DesignFolder f = readDesignFolder("out/cast");       // what the viewer shows
//   if (f.surface) ...; if (f.solid) ...;

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include <filesystem>
#include <optional>
#include <vector>

#include "core/output_folder.h"
#include "mesh/triangle_mesh.h"

namespace castforge::design {

struct DesignResult;

/// Writes the design's outputs: half_a.stl, half_b.stl, cast.3mf, solid.ply, pattern.ply,
/// surface.ply, generators.csv, stress.vdb, uniform_band.ply (when there is a baseline) and
/// metrics.json (last; its "outputs" name the target's files) into `out`'s staging folder, then
/// commits it (core/output_folder.h): the target is the previous complete folder or this one, never a
/// mix, and an interrupt before the commit leaves the previous one. Sets result.timings.write_s and
/// total_s. Open the OutputFolder before runDesign, so that a folder that cannot be written, or one
/// another run holds, is refused before the work.
void writeDesignFolder(DesignResult& result, OutputFolder& out);
/// The same through an OutputFolder opened on `folder` here.
void writeDesignFolder(DesignResult& result, const std::filesystem::path& folder);
/// The files writeDesignFolder writes for `result`, in order (metrics.json last).
std::vector<std::string> designFolderFiles(const DesignResult& result);

/// A design or pattern folder as read back.
struct DesignFolder {
  /// Design: castforge design; Pattern: castforge pattern; OuterLayer: castforge outer-layer (surface =
  /// S_o with the thermal fields and each face's CVT cell, band = S_h with thickness and stress,
  /// generators = the CVT sites of cells.csv); InnerLayer: castforge inner-layer (inner_* only);
  /// TwoLayer: design --cast two-layer (the outer layer's and the inner layer's files).
  enum class Kind { Design, Pattern, OuterLayer, InnerLayer, TwoLayer };
  Kind kind = Kind::Design;
  std::optional<mesh::TriangleMesh> surface;       ///< the cast region with thermal fields and tessellations
  std::optional<mesh::TriangleMesh> band;          ///< the band surface P (with thickness and stress in a design)
  std::optional<mesh::TriangleMesh> uniform_band;  ///< the uniform baseline's P
  std::optional<mesh::TriangleMesh> solid;         ///< Q with von Mises stress and displacement
  nlohmann::json metrics;                          ///< metrics.json, or null when absent
  std::vector<Eigen::Vector3d> generators;         ///< generators.csv's points, mm (empty when absent)
  /// The inner layer: the linkage deployed on the swollen and the normal limb (face property
  /// expansion_ratio per opening) and the flat sheet's linkage (z = 0).
  std::optional<mesh::TriangleMesh> inner_swollen, inner_normal, inner_flat;
};

/// Reads a folder written by writeDesignFolder, `castforge pattern`, `castforge outer-layer`, `castforge
/// inner-layer` or `design --cast two-layer` (also folders of older
/// versions, told apart by which files exist). Throws InputError when none of its meshes is there or
/// a file is malformed (naming the file).
DesignFolder readDesignFolder(const std::filesystem::path& folder);

/// Reads generators.csv (columns x_mm, y_mm, z_mm found by name).
std::vector<Eigen::Vector3d> readGeneratorsCsv(const std::filesystem::path& path);

}  // namespace castforge::design
