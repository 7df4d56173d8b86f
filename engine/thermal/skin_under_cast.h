#pragma once
// @brief The skin temperature a patient will feel under the printed cast, which neither paper
// computes: theta(x) = tau + (T - tau) f(x), where T is the skin under full cover (the 30 minutes
// under plastic film), tau the neutral nude skin, and f the covered fraction of the skin around x
// smoothed by lateral conduction in the skin; and from theta a local thermal sensation.
//
//   auto covered = castforge::thermal::faceCoverage(region, band.distance, r_mm);
//   auto s = castforge::thermal::predictSkinUnderCast(region, T, tau, covered, {});
//   // s.theta[i]: degC at vertex i; s.sensation[i] on Zhang's 9-point scale (0 neutral, +2 warm)
//
// f solves the screened Poisson equation f - l^2 Lap f = c on the scan surface (c = 1 on covered
// triangles, 0 in the holes; cotangent Laplacian, lumped vertex areas; Neumann at the region's
// border). It is the steady state of a thin conducting sheet (the skin, thickness d, conductivity k)
// exchanging heat with its surroundings at a rate h per area: k d Lap theta = h (theta - theta_local),
// so l = sqrt(k d / h). With k = 0.37 W/(m K) (skin, Duck 1990), d = 2 mm (epidermis and dermis) and
// h = 30 W/(m^2 K) (surface exchange and perfusion together) l = 5 mm: castforge's own derivation
// (docs/thermal.md, "The skin temperature under the cast"). A coverage step then decays as exp(-x/l)
// and a fine pattern of coverage fraction f gives f.
//
// The local sensation is the static part of Zhang et al.'s model (Building and Environment 45(2),
// 2010, Part I, Eq. 2) with the rest of the body at its set point:
//   S = 4 (2 / (1 + exp(-(C1 + K1) (theta - tau))) - 1),
// tau taken as the local set point, C1 the segment's warm coefficient (C1+) or cool one (C1-) and K1
// its local-minus-mean coefficient (forearm: 0.7 / 0.3, K1 0.1; lower leg 0.4 / 0.29, 0.1; neck
// 0.9 / 0.38, 0.18; the wrist cast is read as forearm), as pythermalcomfort tabulates them.

#include <cstdint>
#include <string>
#include <vector>

#include "core/progress.h"
#include "mesh/triangle_mesh.h"
#include "sample/body_part.h"

namespace castforge::thermal {

struct SkinUnderCastOptions {
  /// l of the screened Poisson equation, mm (see above). 0 = no lateral conduction (f = c per vertex).
  double conduction_length_mm = 5.0;
  sample::BodyPart body_part = sample::BodyPart::Forearm;  ///< Zhang's coefficients
  Progress progress;
  /// InputError naming the field for a negative or non-finite length.
  void validate() const;
};

struct SkinUnderCast {
  std::vector<double> covered_fraction;  ///< #V, f in [0, 1]
  std::vector<double> theta;             ///< #V, degC
  std::vector<double> sensation;         ///< #V, Zhang's 9-point local sensation (-4 very cold .. +4 very hot)
};

/// f of the faces' covered shares `face_covered` (#F, 0 = open .. 1 = the cast covers the whole triangle).
std::vector<double> coveredFraction(const mesh::TriangleMesh& mesh, const std::vector<double>& face_covered, double conduction_length_mm);

/// The covered share of each face where the cast covers the skin whose distance to a cell boundary
/// (per vertex, linear on each face) is at most `band_width_mm`: the band P of pattern/cell_band.h,
/// fixings and seam rims included. Exact for the linear field (the triangle clipped at the iso-line).
std::vector<double> faceCoverage(const mesh::TriangleMesh& mesh, const std::vector<float>& boundary_distance_mm, double band_width_mm);

/// Zhang's static local sensation of a skin `delta_celsius` = theta - tau above its set point.
double localSensation(double delta_celsius, sample::BodyPart part);

/// theta, f and the sensation at every vertex. T and tau per vertex (#V), face_covered per face (#F).
SkinUnderCast predictSkinUnderCast(const mesh::TriangleMesh& mesh, const std::vector<double>& T, const std::vector<double>& tau,
                                   const std::vector<double>& face_covered, const SkinUnderCastOptions& options = {});

/// Area-weighted figures of theta - tau over a set of vertices, degC.
struct WarmingStats {
  double mean = 0;
  double p95 = 0;                  ///< the area-weighted 95th percentile
  double above_1c_fraction = 0;    ///< area fraction warmed by more than 1 degC
  double area_mm2 = 0;
};
/// metrics.json's comfort figures of one cast: the sensitive skin (C above its area-weighted
/// median) and all of it.
struct ComfortFigures {
  WarmingStats sensitive, all;
};
ComfortFigures comfortFigures(const mesh::TriangleMesh& mesh, const std::vector<double>& theta, const std::vector<double>& tau,
                              const std::vector<double>& C);

/// A PNG of two histograms of theta - tau side by side (the optimized and the uniform cast on the
/// same axes, area fractions per 0.25 degC bin, the sensitive half darker), with titles, axis labels
/// and each cast's p95 marked: the computed counterpart of the first paper's Fig. 15. Encoded bytes.
std::string comfortHistogramPng(const mesh::TriangleMesh& mesh, const std::vector<double>& tau, const std::vector<double>& C,
                                const std::vector<double>& theta_optimized, const std::vector<double>& theta_uniform);

}  // namespace castforge::thermal
