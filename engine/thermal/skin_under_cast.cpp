#include "thermal/skin_under_cast.h"

#include <Eigen/Geometry>
#include <Eigen/Sparse>
#include <Eigen/IterativeLinearSolvers>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <numeric>

#include "core/error.h"
#include "core/text.h"
#include "mesh/mesh_topology.h"
#include "thermal/thermal_mapping.h"

namespace castforge::thermal {

void SkinUnderCastOptions::validate() const {
  if (!std::isfinite(conduction_length_mm) || conduction_length_mm < 0 || conduction_length_mm > 1000)
    throw InputError("comfort.conduction_length_mm = " + formatNumber(conduction_length_mm) + " must be in [0, 1000] mm");
}

std::vector<double> coveredFraction(const mesh::TriangleMesh& mesh, const std::vector<double>& face_covered, double length_mm) {
  const std::size_t V = mesh.vertexCount(), F = mesh.faceCount();
  CASTFORGE_ASSERT(face_covered.size() == F, "coveredFraction: one flag per face");
  // Lumped mass (a third of each face's area per vertex) and the covered share of it.
  Eigen::VectorXd mass = Eigen::VectorXd::Zero(Eigen::Index(V)), rhs = Eigen::VectorXd::Zero(Eigen::Index(V));
  for (std::size_t f = 0; f < F; ++f) {
    const double a = mesh::faceArea(mesh, f) / 3.0;
    for (uint32_t v : mesh.triangles[f]) {
      mass[v] += a;
      rhs[v] += a * std::clamp(face_covered[f], 0.0, 1.0);
    }
  }
  std::vector<double> out(V, 0.0);
  if (length_mm == 0) {
    for (std::size_t i = 0; i < V; ++i) out[i] = mass[Eigen::Index(i)] > 0 ? rhs[Eigen::Index(i)] / mass[Eigen::Index(i)] : 0.0;
    return out;
  }
  // (M + l^2 L) f = M c with L the cotangent stiffness matrix (positive semi-definite on any mesh: the
  // P1 Dirichlet energy), so the system is symmetric positive definite.
  const double l2 = length_mm * length_mm;
  std::vector<Eigen::Triplet<double>> triplets;
  triplets.reserve(F * 12 + V);
  for (const auto& t : mesh.triangles)
    for (int k = 0; k < 3; ++k) {
      const Eigen::Vector3d& o = mesh.positions[t[k]];
      const uint32_t a = t[(k + 1) % 3], b = t[(k + 2) % 3];
      const Eigen::Vector3d u = mesh.positions[a] - o, v = mesh.positions[b] - o;
      const double s = u.cross(v).norm();
      if (!(s > 0)) continue;
      const double w = 0.5 * u.dot(v) / s * l2;
      triplets.emplace_back(a, b, -w);
      triplets.emplace_back(b, a, -w);
      triplets.emplace_back(a, a, w);
      triplets.emplace_back(b, b, w);
    }
  for (std::size_t i = 0; i < V; ++i) triplets.emplace_back(Eigen::Index(i), Eigen::Index(i), mass[Eigen::Index(i)] > 0 ? mass[Eigen::Index(i)] : 1.0);
  Eigen::SparseMatrix<double> A{Eigen::Index(V), Eigen::Index(V)};
  A.setFromTriplets(triplets.begin(), triplets.end());
  // Conjugate gradients with the diagonal preconditioner: the mass term keeps the condition number
  // near (l / h)^2 (a few hundred), so it converges in tens of iterations, far below a factorization.
  Eigen::ConjugateGradient<Eigen::SparseMatrix<double>, Eigen::Lower | Eigen::Upper> solver;
  solver.setTolerance(1e-10);
  solver.setMaxIterations(std::max<Eigen::Index>(1000, Eigen::Index(V)));
  solver.compute(A);
  Eigen::VectorXd initial = Eigen::VectorXd::Zero(Eigen::Index(V));
  for (std::size_t i = 0; i < V; ++i) initial[Eigen::Index(i)] = mass[Eigen::Index(i)] > 0 ? rhs[Eigen::Index(i)] / mass[Eigen::Index(i)] : 0.0;
  const Eigen::VectorXd f = solver.solveWithGuess(rhs, initial);
  if (solver.info() != Eigen::Success)
    throw Error("skin under the cast: the screened Poisson solve did not converge (" + std::to_string(solver.iterations()) +
                " iterations, residual " + formatNumber(solver.error()) + ")");
  // Negative cotangents (obtuse triangles) may overshoot [0, 1] by rounding-sized amounts.
  for (std::size_t i = 0; i < V; ++i) out[i] = std::clamp(f[Eigen::Index(i)], 0.0, 1.0);
  return out;
}

std::vector<double> faceCoverage(const mesh::TriangleMesh& mesh, const std::vector<float>& distance, double r) {
  CASTFORGE_ASSERT(distance.size() == mesh.vertexCount(), "faceCoverage: one distance per vertex");
  std::vector<double> share(mesh.faceCount(), 0.0);
  for (std::size_t f = 0; f < mesh.faceCount(); ++f) {
    // g = d - r, linear on the face; the covered part is where g <= 0.
    std::array<double, 3> g;
    for (int k = 0; k < 3; ++k) g[std::size_t(k)] = double(distance[mesh.triangles[f][std::size_t(k)]]) - r;
    const int inside = int(g[0] <= 0) + int(g[1] <= 0) + int(g[2] <= 0);
    if (inside == 3) {
      share[f] = 1;
    } else if (inside > 0) {
      // The sub-triangle at the vertex alone on its side has area fraction s1 s2, s_i = the edge
      // parameters where g crosses 0.
      std::sort(g.begin(), g.end());
      const bool lone_inside = inside == 1;
      const double apex = lone_inside ? g[0] : g[2];
      const double a = lone_inside ? g[1] : g[0], b = lone_inside ? g[2] : g[1];
      const double corner = (apex / (apex - a)) * (apex / (apex - b));
      share[f] = lone_inside ? corner : 1 - corner;
    }
  }
  return share;
}

namespace {

struct ZhangCoefficients {
  double c1_warm, c1_cool, k1;
};
ZhangCoefficients zhang(sample::BodyPart part) {
  switch (part) {
    case sample::BodyPart::LowerLeg:
      return {0.4, 0.29, 0.1};
    case sample::BodyPart::Neck:
      return {0.9, 0.38, 0.18};
    case sample::BodyPart::Forearm:
    case sample::BodyPart::Wrist:
      break;
  }
  return {0.7, 0.3, 0.1};
}

}  // namespace

double localSensation(double delta, sample::BodyPart part) {
  const ZhangCoefficients z = zhang(part);
  const double c1 = delta < 0 ? z.c1_cool : z.c1_warm;
  return 4 * (2 / (1 + std::exp(-(c1 + z.k1) * delta)) - 1);
}

SkinUnderCast predictSkinUnderCast(const mesh::TriangleMesh& mesh, const std::vector<double>& T, const std::vector<double>& tau,
                                   const std::vector<double>& face_covered, const SkinUnderCastOptions& options) {
  options.validate();
  const std::size_t V = mesh.vertexCount();
  if (T.size() != V || tau.size() != V || face_covered.size() != mesh.faceCount())
    throw Error("skin under the cast: " + std::to_string(T.size()) + " T, " + std::to_string(tau.size()) + " tau values and " +
                std::to_string(face_covered.size()) + " face flags for " + std::to_string(V) + " vertices and " +
                std::to_string(mesh.faceCount()) + " faces");
  reportProgress(options.progress, "skin under the cast", 0);
  SkinUnderCast s;
  s.covered_fraction = coveredFraction(mesh, face_covered, options.conduction_length_mm);
  s.theta.resize(V);
  s.sensation.resize(V);
  for (std::size_t i = 0; i < V; ++i) {
    // T < tau is clamped as C clamps it (thermal/sensitivity.h): the film does not cool the skin.
    const double warming = std::max(0.0, T[i] - tau[i]);
    s.theta[i] = tau[i] + warming * s.covered_fraction[i];
    s.sensation[i] = localSensation(s.theta[i] - tau[i], options.body_part);
  }
  reportProgress(options.progress, "skin under the cast", 1);
  return s;
}

namespace {

// Area-weighted quantile of `values` over the entries of `order` (sorted by value).
double weightedQuantile(const std::vector<double>& values, const std::vector<double>& weights, std::vector<std::size_t> members, double q) {
  if (members.empty()) return 0;
  std::sort(members.begin(), members.end(), [&](std::size_t a, std::size_t b) { return values[a] < values[b] || (values[a] == values[b] && a < b); });
  double total = 0;
  for (std::size_t i : members) total += weights[i];
  double acc = 0;
  for (std::size_t i : members) {
    acc += weights[i];
    if (acc >= q * total) return values[i];
  }
  return values[members.back()];
}

WarmingStats warmingStats(const std::vector<double>& delta, const std::vector<double>& areas, const std::vector<std::size_t>& members) {
  WarmingStats s;
  double sum = 0, above = 0;
  for (std::size_t i : members) {
    s.area_mm2 += areas[i];
    sum += areas[i] * delta[i];
    if (delta[i] > 1.0) above += areas[i];
  }
  if (s.area_mm2 > 0) {
    s.mean = sum / s.area_mm2;
    s.above_1c_fraction = above / s.area_mm2;
  }
  s.p95 = weightedQuantile(delta, areas, members, 0.95);
  return s;
}

std::vector<std::size_t> sensitiveVertices(const std::vector<double>& C, const std::vector<double>& areas) {
  std::vector<std::size_t> all(C.size());
  std::iota(all.begin(), all.end(), std::size_t(0));
  const double median = weightedQuantile(C, areas, all, 0.5);
  std::vector<std::size_t> sensitive;
  for (std::size_t i = 0; i < C.size(); ++i)
    if (C[i] > median) sensitive.push_back(i);
  return sensitive;
}

}  // namespace

ComfortFigures comfortFigures(const mesh::TriangleMesh& mesh, const std::vector<double>& theta, const std::vector<double>& tau,
                              const std::vector<double>& C) {
  const std::size_t V = mesh.vertexCount();
  CASTFORGE_ASSERT(theta.size() == V && tau.size() == V && C.size() == V, "comfortFigures: one value per vertex");
  const std::vector<double> areas = vertexAreas(mesh);
  std::vector<double> delta(V);
  for (std::size_t i = 0; i < V; ++i) delta[i] = theta[i] - tau[i];
  std::vector<std::size_t> all(V);
  std::iota(all.begin(), all.end(), std::size_t(0));
  return {warmingStats(delta, areas, sensitiveVertices(C, areas)), warmingStats(delta, areas, all)};
}

std::string comfortHistogramPng(const mesh::TriangleMesh& mesh, const std::vector<double>& tau, const std::vector<double>& C,
                                const std::vector<double>& theta_optimized, const std::vector<double>& theta_uniform) {
  const std::size_t V = mesh.vertexCount();
  const std::vector<double> areas = vertexAreas(mesh);
  const std::vector<std::size_t> sensitive = sensitiveVertices(C, areas);
  std::vector<uint8_t> is_sensitive(V, 0);
  for (std::size_t i : sensitive) is_sensitive[i] = 1;
  double total_area = 0;
  for (double a : areas) total_area += a;
  double hi = 0.5;
  for (std::size_t i = 0; i < V; ++i) hi = std::max({hi, theta_optimized[i] - tau[i], theta_uniform[i] - tau[i]});
  constexpr double kBin = 0.25;
  const int bins = int(std::ceil(hi / kBin + 1e-9));
  struct Histogram {
    std::vector<double> all, sensitive;
    double p95 = 0;
  };
  auto histogram = [&](const std::vector<double>& theta) {
    Histogram h{std::vector<double>(std::size_t(bins), 0.0), std::vector<double>(std::size_t(bins), 0.0), 0};
    for (std::size_t i = 0; i < V; ++i) {
      const int b = std::clamp(int((theta[i] - tau[i]) / kBin), 0, bins - 1);
      h.all[std::size_t(b)] += areas[i] / total_area;
      if (is_sensitive[i]) h.sensitive[std::size_t(b)] += areas[i] / total_area;
    }
    std::vector<double> delta(V);
    for (std::size_t i = 0; i < V; ++i) delta[i] = theta[i] - tau[i];
    h.p95 = weightedQuantile(delta, areas, sensitive, 0.95);
    return h;
  };
  const Histogram panels[2] = {histogram(theta_optimized), histogram(theta_uniform)};
  double peak = 1e-9;
  for (const auto& h : panels) peak = std::max(peak, *std::max_element(h.all.begin(), h.all.end()));

  const int panel_w = 420, panel_h = 300, margin_l = 60, margin_b = 75, margin_t = 40;
  cv::Mat img(panel_h + margin_t + margin_b, 2 * (panel_w + margin_l) + 40, CV_8UC3, cv::Scalar(255, 255, 255));
  const char* titles[2] = {"optimized cast", "uniform cast (same coverage)"};
  for (int p = 0; p < 2; ++p) {
    const int x0 = margin_l + p * (panel_w + margin_l + 20), y0 = margin_t, y1 = margin_t + panel_h;
    const Histogram& h = panels[p];
    const double bar_w = double(panel_w) / bins;
    for (int b = 0; b < bins; ++b) {
      const int xa = x0 + int(b * bar_w), xb = x0 + int((b + 1) * bar_w) - 1;
      const int ya = y1 - int(h.all[std::size_t(b)] / peak * (panel_h - 10));
      const int ys = y1 - int(h.sensitive[std::size_t(b)] / peak * (panel_h - 10));
      cv::rectangle(img, {xa, ya}, {xb, y1}, cv::Scalar(230, 180, 120), cv::FILLED);
      cv::rectangle(img, {xa, ys}, {xb, y1}, cv::Scalar(40, 60, 200), cv::FILLED);
    }
    cv::line(img, {x0, y1}, {x0 + panel_w, y1}, cv::Scalar(0, 0, 0), 1);
    cv::line(img, {x0, y0}, {x0, y1}, cv::Scalar(0, 0, 0), 1);
    for (int tick = 0; tick <= int(bins * kBin); ++tick) {
      const int x = x0 + int(tick / kBin * bar_w);
      cv::line(img, {x, y1}, {x, y1 + 5}, cv::Scalar(0, 0, 0), 1);
      cv::putText(img, std::to_string(tick), {x - 4, y1 + 20}, cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
    }
    const int xp = x0 + int(h.p95 / kBin * bar_w);
    cv::line(img, {xp, y0}, {xp, y1}, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
    char label[64];
    std::snprintf(label, sizeof label, "p95 sensitive %.2f C", h.p95);
    const int label_x = xp + 175 < x0 + panel_w ? xp + 4 : xp - 172;  // beside the line, inside the panel
    cv::putText(img, label, {label_x, y0 + 16}, cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
    char peak_label[32];
    std::snprintf(peak_label, sizeof peak_label, "%.2f", peak);
    cv::putText(img, peak_label, {x0 - 40, y1 - (panel_h - 10) + 5}, cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
    cv::putText(img, titles[p], {x0, y0 - 14}, cv::FONT_HERSHEY_SIMPLEX, 0.55, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
    cv::putText(img, "theta - tau (C)", {x0 + panel_w / 2 - 60, y1 + 40}, cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  }
  cv::putText(img, "area fraction of the skin per 0.25 C; red: the sensitive half (C above its median), blue: the rest", {margin_l, img.rows - 10},
              cv::FONT_HERSHEY_SIMPLEX, 0.42, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  std::vector<uchar> png;
  if (!cv::imencode(".png", img, png)) throw Error("comfort histogram: PNG encoder failed");
  return std::string(png.begin(), png.end());
}

}  // namespace castforge::thermal
