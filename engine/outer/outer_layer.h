#pragma once
// @brief The rigid outer layer of the consistently-fitting paper (section 4) as one stage: the target
// surface S_o, the density-driven restricted CVT, the B-spline holes, the stress-driven thickness (Eq. 4)
// and the two pieces with cable-tie perforations.
//
//   OuterLayerOptions o = outerLayerOptions(fea::materialPreset(fea::MaterialPreset::PLA));
//   OuterLayer layer = buildOuterLayer(region, mesh::limbAxis(region), o);  // region has "rho"
//   layer.pieces.half_a, layer.pieces.half_b;   // closed, manifold, to print
//
// The region is the cast region on the skin with the per-vertex density rho = ((4 - C) / 6)^2 (CF
// Eq. 2, thermal::computeSensitivity); S_o is it offset by the inner layer's thickness; the holes keep
// clear of the seams, where the perforations go. Method and measured figures: docs/outer-layer.md.

#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "core/progress.h"
#include "fea/material.h"
#include "mesh/limb_axis.h"
#include "mesh/triangle_mesh.h"
#include "outer/cvt.h"
#include "outer/hollowing.h"
#include "outer/offset_surface.h"
#include "solid/split.h"
#include "solid/structural.h"

namespace castforge::outer {

struct OuterLayerOptions {
  OffsetSurfaceOptions surface;      ///< offset 1 mm (the inner layer), the region's triangulation
  CvtOptions cvt;                    ///< 150 sites, Lloyd
  HollowingOptions hollowing;        ///< r = 3 mm; keep_out from the seams is set by the stage
  /// Eq. 4's loop: t from 2 mm, +1 mm Gaussian-spread (sigma 5 mm) where von Mises > chi, up to 7 mm;
  /// chi = the material's yield (PLA 25 MPa, safety factor 1); the 3-point preset; 0.5 mm level set,
  /// FEA voxels of t_min / 3 (2/3 mm: three through the thinnest wall), the solid as one piece.
  solid::StructuralOptions thickness;
  /// The two pieces: cable-tie perforations (4 mm holes every 25 mm, 5 mm from the cut), 0.5 mm voxels.
  solid::SplitOptions split;
  /// Also find the uniform thickness with the loop's peak stress (solid::uniformThicknessAtPeak), for
  /// the weight comparison of Eq. 4 (several FEA runs more).
  bool compare_uniform = true;
  Progress progress = nullptr;
};

/// The defaults above with the material's constants in place (E, nu, density, yield as chi).
OuterLayerOptions outerLayerOptions(const fea::Material& material);

/// Throws InputError "<path>.<field> = <value> ..." for any invalid field.
void validate(const OuterLayerOptions& options, std::string_view path);

struct OuterLayer {
  OffsetSurface offset;                    ///< S_o, with "rho"
  CvtResult cvt;
  RestrictedVoronoiDiagram diagram;        ///< of the final sites
  /// S_h with "rho", "cell", and after the loop "thickness_mm" and "von_mises_mpa" (per vertex)
  HollowedSurface hollowed;
  solid::StructuralResult thickness;       ///< the loop: its solid, FEA and history
  std::optional<solid::UniformThicknessCast> uniform;  ///< the same peak at one thickness
  solid::SplitResult pieces;               ///< the two pieces, perforated
  std::vector<std::string> warnings;
  double surface_s = 0;                    ///< S_o, CVT and hollowing
  double thickness_s = 0;                  ///< the loop
  double uniform_s = 0, split_s = 0;
};

/// Builds the outer layer on `region` (mm; per-vertex "rho" > 0) around `axis`. Throws InputError for
/// invalid options or a region without rho, what the stages throw, Cancelled from the progress callback.
OuterLayer buildOuterLayer(const mesh::TriangleMesh& region, const mesh::LimbAxis& axis, const OuterLayerOptions& options);

/// cells.csv: one row per site.
std::string outerCellsCsv(const OuterLayer& layer);

}  // namespace castforge::outer
