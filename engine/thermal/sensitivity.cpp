#include "thermal/sensitivity.h"

#include <cmath>
#include <sstream>

#include "core/error.h"
#include "thermal/thermal_mapping.h"

namespace castforge::thermal {

double alphaForBodyPart(sample::BodyPart part) {
  switch (part) {
    case sample::BodyPart::Forearm: return 0.7;
    case sample::BodyPart::Wrist: return 0.7;  // a wrist cast covers the distal forearm: paper 1's forearm alpha
    case sample::BodyPart::Neck: return 1.25;
    case sample::BodyPart::LowerLeg: return 0.4;
  }
  throw Error("alphaForBodyPart: unknown body part");
}

double alphaForBodyPart(std::string_view body_part) {
  if (body_part == "forearm" || body_part == "neck" || body_part == "lower-leg") return alphaForBodyPart(sample::parseBodyPart(body_part));
  throw InputError("unknown body part '" + std::string(body_part) +
                   "': alpha is known for forearm (0.7), neck (1.25) and lower-leg (0.4); give --alpha for another");
}

double comfortSensitivity(double T, double tau, double alpha) {
  const double rise = std::max(T - tau, 0.0);
  return 12.0 / (1.0 + std::exp(-alpha * rise)) - 8.0;
}

double cvtDensity(double C) {
  const double d = (4.0 - C) / 6.0;
  return d * d;
}

SensitivityResult computeSensitivity(const mesh::TriangleMesh& mesh, const std::vector<double>& T, const std::vector<double>& tau,
                                     double alpha) {
  const std::size_t V = mesh.vertexCount();
  if (T.size() != V || tau.size() != V)
    throw InputError("sensitivity: T has " + std::to_string(T.size()) + " and tau " + std::to_string(tau.size()) +
                     " values for " + std::to_string(V) + " vertices");
  if (!(alpha > 0) || !std::isfinite(alpha)) throw InputError("--alpha " + std::to_string(alpha) + ": must be a positive number");
  SensitivityResult r;
  r.C.resize(V);
  r.rho.resize(V);
  const auto areas = vertexAreas(mesh);
  double total = 0;
  for (std::size_t i = 0; i < V; ++i) {
    if (!std::isfinite(T[i]) || !std::isfinite(tau[i]))
      throw InputError("sensitivity: vertex " + std::to_string(i) + " has a non-finite temperature");
    total += areas[i];
    if (T[i] < tau[i]) {
      ++r.clamped_vertices;
      r.clamped_area_mm2 += areas[i];
    }
    r.C[i] = comfortSensitivity(T[i], tau[i], alpha);
    r.rho[i] = cvtDensity(r.C[i]);
  }
  r.clamped_area_fraction = total > 0 ? r.clamped_area_mm2 / total : 0;
  if (V > 0 && r.clamped_vertices == V)
    throw InputError("T < tau at every vertex: T must be the skin right after 30 minutes under plastic film and tau the neutral "
                     "nude skin; are the two sets swapped?");
  if (r.clamped_vertices) {
    std::ostringstream s;
    s.precision(3);
    s << r.clamped_vertices << " vertices (" << r.clamped_area_mm2 << " mm^2, " << 100 * r.clamped_area_fraction
      << "% of the area) have T < tau; T - tau is clamped to 0 there (C = -2)";
    r.warnings.push_back(s.str());
  }
  return r;
}

}  // namespace castforge::thermal
