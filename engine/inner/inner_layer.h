#pragma once
// @brief The flexible inner layer of the consistently-fitting paper (section 5) as one stage: the cut
// along the stitching seam, Boundary First Flattening, the lattice and its auxetic linkage, the
// deployed states on the swollen limb S (Eq. 5) and the normal one S_n (Eq. 7), the planar rest state
// (Eq. 9), and the sheet to cut or print.
//
//   InnerLayer layer = buildInnerLayer(swollen_region, mesh::limbAxis(swollen_region), normal_surface, {});
//   layer.expansion_swollen;   // per opening, (A - A_flat) / (A_max - A_flat): in (0, 1) = in tension
//   layer.sheet.outlines;      // the cutting outlines, mm
//
// Method and measured figures: docs/inner-layer.md.

#include <string>
#include <string_view>
#include <vector>

#include "core/progress.h"
#include "gpu/backend.h"
#include "inner/deployment.h"
#include "inner/flattening.h"
#include "inner/linkage.h"
#include "inner/planar_layout.h"
#include "inner/seam_cut.h"
#include "inner/sheet.h"
#include "mesh/limb_axis.h"
#include "mesh/triangle_mesh.h"

namespace castforge::inner {

struct InnerLayerOptions {
  SeamCutOptions seam;               ///< seam 0 of the split plane (angle 0)
  LinkageOptions linkage;            ///< lattice edges >= 8 mm on the limb
  SwollenDeploymentOptions swollen;  ///< Eq. 5, (2, 100, 100, 100)
  NormalDeploymentOptions normal;    ///< Eq. 7, (1, 1), rigid within 5e-4
  PlanarLayoutOptions planar;        ///< Eq. 9, tension margin 0.05, minimal angle 20 deg
  SheetOptions sheet;                ///< 1 mm thick, 1 mm joint disks, 2.5 mm stitching border
  gpu::Backend backend = gpu::Backend::Auto;  ///< of the projective solver's local step
  Progress progress = nullptr;
};
/// Throws InputError "<path>.<field> = <value> ..." for any invalid field.
void validate(const InnerLayerOptions& options, std::string_view path);

struct Range {
  double min = 0, max = 0;
};

struct InnerLayer {
  SeamCut cut;
  Flattening flattening;
  Linkage linkage;
  Deployment on_swollen, on_normal;
  PlanarLayout planar;
  std::vector<double> area_swollen, area_normal, area_max;  ///< per opening, mm^2
  std::vector<double> expansion_swollen, expansion_normal;  ///< per opening
  Range expansion_swollen_range, expansion_normal_range;
  double edge_length_error_max = 0;   ///< over both deployed states and the sheet, against L3D(S)
  bool in_tension = false;            ///< every ratio strictly inside (0, 1) on both
  Sheet sheet;
  std::vector<std::string> warnings;
  struct Timings {
    double cut_s = 0, flatten_s = 0, linkage_s = 0, swollen_s = 0, normal_s = 0, planar_s = 0, sheet_s = 0, total_s = 0;
  } timings;
};

/// The deployed linkage as a mesh: its rigid triangles (face property "opening" = -1) and each
/// opening fanned around its centroid ("opening" = its index), with the face property
/// "expansion_ratio" (0 on the triangles).
mesh::TriangleMesh deployedMesh(const Linkage& linkage, const std::vector<Eigen::Vector3d>& joints, const std::vector<double>& expansion);

/// Throws InputError for invalid options or inputs; Error where a step fails; Cancelled from progress.
InnerLayer buildInnerLayer(const mesh::TriangleMesh& swollen_region, const mesh::LimbAxis& axis, const mesh::TriangleMesh& normal_surface,
                           const InnerLayerOptions& options = {});

}  // namespace castforge::inner
