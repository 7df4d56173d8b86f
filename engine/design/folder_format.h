#pragma once
// @brief The design folder's format: file names and the property keys its meshes carry, named once.
// `castforge design` writes a design folder, `castforge pattern` a pattern folder; the viewer reads
// both through readDesignFolder (design_folder.h). docs/design-job.md documents every file and key.

namespace castforge::design {

/// Version of the folder format, metrics.json's "format" key.
inline constexpr int kFolderFormat = 1;

namespace files {
inline constexpr const char* kHalfA = "half_a.stl";           ///< printable half A (loaded front)
inline constexpr const char* kHalfB = "half_b.stl";           ///< printable half B
inline constexpr const char* kCast3mf = "cast.3mf";           ///< both halves, two objects
inline constexpr const char* kSolid = "solid.ply";            ///< Q with the final FEA's fields
inline constexpr const char* kSurface = "surface.ply";        ///< design: the cast region with thermal fields and tessellations
inline constexpr const char* kPattern = "pattern.ply";        ///< design: the band surface P with thickness and stress;
                                                              ///< pattern folder: the surface with its tessellations
inline constexpr const char* kBand = "band.ply";              ///< pattern folder: the band surface P
inline constexpr const char* kBandObj = "band.obj";           ///< pattern folder: P for other tools
inline constexpr const char* kUniformBand = "uniform_band.ply";  ///< the uniform baseline's band surface
inline constexpr const char* kGenerators = "generators.csv";  ///< one row per cell
inline constexpr const char* kStressVdb = "stress.vdb";       ///< von Mises and displacement per voxel
inline constexpr const char* kMetrics = "metrics.json";       ///< every figure of the run, written last
inline constexpr const char* kComfortHistogram = "comfort_histogram.png";  ///< theta - tau under both casts (thermal/skin_under_cast.h)
inline constexpr const char* kFeaSurface = "surface.ply";     ///< castforge fea: the analysed solid's surface with its stress
// The outer-layer folder (castforge outer-layer, docs/outer-layer.md).
inline constexpr const char* kOuterA = "outer_a.stl";             ///< outer layer, piece A (loaded front)
inline constexpr const char* kOuterB = "outer_b.stl";             ///< piece B
inline constexpr const char* kOuter3mf = "outer.3mf";             ///< both pieces
inline constexpr const char* kOuterSurface = "outer_surface.ply"; ///< S_h with rho, cell, thickness_mm, von_mises_mpa
inline constexpr const char* kOuterRegion = "outer_region.ply";   ///< S_o with T, tau, C, rho and each face's CVT cell
inline constexpr const char* kOuterCells = "cells.csv";           ///< one row per CVT site
inline constexpr const char* kInnerLayoutSvg = "inner_layout.svg";  ///< the inner layer's cutting outlines, mm
inline constexpr const char* kInnerLayoutDxf = "inner_layout.dxf";  ///< the same, DXF R12
inline constexpr const char* kInnerSheet = "inner_sheet.stl";       ///< the flat sheet, 1 mm (TPU printing)
inline constexpr const char* kInnerSwollen = "inner_swollen.ply";   ///< the linkage deployed on S, expansion_ratio per opening
inline constexpr const char* kInnerNormal = "inner_normal.ply";     ///< deployed on S_n
inline constexpr const char* kInnerFlat = "inner_flat.ply";         ///< the planar rest state (z = 0): the rigid triangles
inline constexpr const char* kInnerNormalSurface = "inner_normal_surface.ply";  ///< S_n as used (predicted or registered)
}  // namespace files

namespace keys {
// Per-vertex keys of the cast region (surface.ply).
inline constexpr const char* kTemperature = "T";        ///< skin temperature, degC
inline constexpr const char* kThreshold = "tau";        ///< threshold temperature, degC
inline constexpr const char* kSensitivity = "C";        ///< Eq. 2
inline constexpr const char* kDensity = "rho";          ///< Eq. 2's CVT density
inline constexpr const char* kBoundaryDistance = "boundary_distance";  ///< mm to the cell boundary
inline constexpr const char* kUniformBoundaryDistance = "uniform_boundary_distance";
inline constexpr const char* kTheta = "theta";                  ///< predicted skin temperature under the cast, degC
inline constexpr const char* kUniformTheta = "theta_uniform";   ///< the same under the uniform cast of equal coverage
inline constexpr const char* kSensation = "sensation";          ///< Zhang's local sensation of theta (9-point scale)
inline constexpr const char* kUniformSensation = "sensation_uniform";
inline constexpr const char* kCoveredFraction = "covered_fraction";  ///< f: the cast's smoothed cover, 0..1
inline constexpr const char* kUniformCoveredFraction = "covered_fraction_uniform";
// Per-face keys of the cast region.
inline constexpr const char* kCell = "cell";            ///< compact cell id
inline constexpr const char* kBandFlag = "band";        ///< 1 = the triangle is in the band L
inline constexpr const char* kUniformCell = "uniform_cell";
inline constexpr const char* kUniformBandFlag = "uniform_band";
// Per-vertex keys of the band surface P (pattern.ply of a design) and of Q (solid.ply).
inline constexpr const char* kBandDistance = "distance";     ///< cutBandSurface's boundary distance
inline constexpr const char* kThickness = "thickness_mm";
inline constexpr const char* kVonMises = "von_mises_mpa";
inline constexpr const char* kDisplacement[3] = {"displacement_x_mm", "displacement_y_mm", "displacement_z_mm"};
}  // namespace keys

}  // namespace castforge::design
