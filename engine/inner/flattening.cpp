#include "inner/flattening.h"

#include <Eigen/Dense>
#include <Eigen/Sparse>
#include <Eigen/SparseCholesky>
#include <algorithm>
#include <cmath>
#include <numbers>

#include "core/error.h"

namespace castforge::inner {

namespace {

double cornerAngle(const Eigen::Vector3d& at, const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  const Eigen::Vector3d u = a - at, v = b - at;
  return std::atan2(u.cross(v).norm(), u.dot(v));
}
double cornerAngle2(const Eigen::Vector2d& at, const Eigen::Vector2d& a, const Eigen::Vector2d& b) {
  const Eigen::Vector2d u = a - at, v = b - at;
  return std::atan2(std::abs(u.x() * v.y() - u.y() * v.x()), u.dot(v));
}

}  // namespace

Flattening flattenDisk(const mesh::TriangleMesh& disk, const std::vector<uint32_t>& boundary,
                       const std::vector<std::array<uint32_t, 2>>& seam_pairs) {
  const std::size_t V = disk.vertexCount(), F = disk.faceCount(), nB = boundary.size();
  if (nB < 3) throw InputError("flattening: the disk's boundary has " + std::to_string(nB) + " vertices");
  constexpr double kPi = std::numbers::pi;
  std::vector<int> index(V, -1);  // interior index, or -(boundary position) - 2
  for (std::size_t i = 0; i < nB; ++i) {
    if (boundary[i] >= V) throw InputError("flattening: boundary vertex out of range");
    index[boundary[i]] = -int(i) - 2;
  }
  int nI = 0;
  for (std::size_t v = 0; v < V; ++v)
    if (index[v] == -1) index[v] = nI++;

  // Angle sums and cotan weights.
  std::vector<double> angle_sum(V, 0.0);
  std::vector<Eigen::Triplet<double>> entries;
  entries.reserve(12 * F);
  Eigen::VectorXd diagonal = Eigen::VectorXd::Zero(V);
  for (std::size_t f = 0; f < F; ++f) {
    const auto& t = disk.triangles[f];
    for (int c = 0; c < 3; ++c) {
      const uint32_t i = t[c], j = t[(c + 1) % 3], k = t[(c + 2) % 3];
      const Eigen::Vector3d &pi = disk.positions[i], &pj = disk.positions[j], &pk = disk.positions[k];
      const double angle = cornerAngle(pi, pj, pk);
      angle_sum[i] += angle;
      // cot of the angle at i weighs the opposite edge (j, k).
      const Eigen::Vector3d u = pj - pi, w = pk - pi;
      const double cross = u.cross(w).norm();
      const double cot = cross > 1e-300 ? u.dot(w) / cross : 0.0;
      const double weight = 0.5 * cot;
      entries.emplace_back(j, k, -weight);
      entries.emplace_back(k, j, -weight);
      diagonal[j] += weight;
      diagonal[k] += weight;
    }
  }
  for (std::size_t v = 0; v < V; ++v) entries.emplace_back(v, v, diagonal[v]);
  Eigen::SparseMatrix<double> L(V, V);
  L.setFromTriplets(entries.begin(), entries.end());

  // Blocks L_II and L_IB.
  std::vector<Eigen::Triplet<double>> ii, ib;
  for (int k = 0; k < L.outerSize(); ++k)
    for (Eigen::SparseMatrix<double>::InnerIterator it(L, k); it; ++it) {
      const int r = index[it.row()], c = index[it.col()];
      if (r >= 0 && c >= 0) ii.emplace_back(r, c, it.value());
      else if (r >= 0 && c < 0) ib.emplace_back(r, -c - 2, it.value());
    }
  Eigen::SparseMatrix<double> Lii(nI, nI), Lib(nI, nB);
  Lii.setFromTriplets(ii.begin(), ii.end());
  Lib.setFromTriplets(ib.begin(), ib.end());

  Flattening out;
  out.uv.assign(V, Eigen::Vector2d::Zero());
  out.log_scale.assign(V, 0.0);
  Eigen::VectorXd u_interior = Eigen::VectorXd::Zero(nI);
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> solver;
  if (nI > 0) {
    solver.compute(Lii);
    if (solver.info() != Eigen::Success) throw Error("flattening: the cotan Laplacian could not be factored (degenerate triangles?)");
    Eigen::VectorXd defect(nI);
    for (std::size_t v = 0; v < V; ++v)
      if (index[v] >= 0) defect[index[v]] = 2 * kPi - angle_sum[v];
    u_interior = solver.solve(-defect);
    for (std::size_t v = 0; v < V; ++v)
      if (index[v] >= 0) out.log_scale[v] = u_interior[index[v]];
  }
  // k~_B = k_B + (L u)_B with u_B = 0: (L u)_B = L_BI u_I = (L_IB)^T u_I.
  Eigen::VectorXd curvature(nB);
  const Eigen::VectorXd flux = nI > 0 ? Eigen::VectorXd(Lib.transpose() * u_interior) : Eigen::VectorXd::Zero(nB);
  for (std::size_t i = 0; i < nB; ++i) curvature[i] = kPi - angle_sum[boundary[i]] + flux[i];

  // Boundary lengths (u = 0 there keeps them) and the tangents from the turning angles.
  std::vector<double> length(nB), phi(nB);
  std::vector<Eigen::Vector2d> tangent(nB);
  double turn = 0;
  for (std::size_t i = 0; i < nB; ++i) {
    length[i] = (disk.positions[boundary[(i + 1) % nB]] - disk.positions[boundary[i]]).norm();
    if (i > 0) turn += curvature[i];
    tangent[i] = {std::cos(turn), std::sin(turn)};
  }
  // The least change of the lengths (norm sum (l* - l)^2 / l) that closes the curve, with each seam
  // pair as one variable.
  std::vector<int> variable(nB, -1);
  std::vector<double> weight, target_sum;
  std::vector<Eigen::Vector2d> direction;
  for (const auto& pair : seam_pairs) {
    const int k = int(weight.size());
    variable[pair[0]] = variable[pair[1]] = k;
    weight.push_back(0);
    target_sum.push_back(0);
    direction.push_back(Eigen::Vector2d::Zero());
  }
  for (std::size_t i = 0; i < nB; ++i) {
    if (variable[i] < 0) {
      variable[i] = int(weight.size());
      weight.push_back(0);
      target_sum.push_back(0);
      direction.push_back(Eigen::Vector2d::Zero());
    }
    const int k = variable[i];
    const double w = 1.0 / std::max(length[i], 1e-12);
    weight[k] += w;
    target_sum[k] += w * length[i];
    direction[k] += tangent[i];
  }
  const std::size_t K = weight.size();
  std::vector<double> target(K);
  Eigen::Matrix2d M = Eigen::Matrix2d::Zero();
  Eigen::Vector2d gap = Eigen::Vector2d::Zero();
  for (std::size_t k = 0; k < K; ++k) {
    target[k] = target_sum[k] / weight[k];
    M += direction[k] * direction[k].transpose() / weight[k];
    gap += target[k] * direction[k];
  }
  // M is singular when the free lengths all point one way (a cylinder's paired seam sides cancel):
  // the minimum-norm solution then leaves the other direction alone, where the curve already closes.
  const Eigen::Vector2d lambda = M.completeOrthogonalDecomposition().solve(gap);
  std::vector<double> closed(nB);
  for (std::size_t i = 0; i < nB; ++i) {
    const int k = variable[i];
    closed[i] = target[k] - direction[k].dot(lambda) / weight[k];
    out.closing_change = std::max(out.closing_change, std::abs(closed[i] - length[i]) / std::max(length[i], 1e-12));
  }
  Eigen::VectorXd bx(nB), by(nB);
  Eigen::Vector2d at = Eigen::Vector2d::Zero();
  for (std::size_t i = 0; i < nB; ++i) {
    out.uv[boundary[i]] = at;
    bx[i] = at.x();
    by[i] = at.y();
    at += closed[i] * tangent[i];
  }
  double side_a = 0, side_b = 0;
  for (const auto& pair : seam_pairs) side_a += closed[pair[0]], side_b += closed[pair[1]];
  out.seam_length_mismatch_mm = std::abs(side_a - side_b);

  // Harmonic extension: L_II x_I = -L_IB x_B, the same factors.
  if (nI > 0) {
    const Eigen::VectorXd xi = solver.solve(Eigen::VectorXd(-(Lib * bx)));
    const Eigen::VectorXd yi = solver.solve(Eigen::VectorXd(-(Lib * by)));
    for (std::size_t v = 0; v < V; ++v)
      if (index[v] >= 0) out.uv[v] = {xi[index[v]], yi[index[v]]};
  }

  // Distortion.
  out.scale.resize(F);
  double weighted = 0, total_area = 0;
  out.scale_min = std::numeric_limits<double>::infinity();
  out.scale_max = 0;
  for (std::size_t f = 0; f < F; ++f) {
    const auto& t = disk.triangles[f];
    const Eigen::Vector2d &a = out.uv[t[0]], &b = out.uv[t[1]], &c = out.uv[t[2]];
    const double planar = 0.5 * ((b - a).x() * (c - a).y() - (b - a).y() * (c - a).x());
    const double surface = 0.5 * (disk.positions[t[1]] - disk.positions[t[0]]).cross(disk.positions[t[2]] - disk.positions[t[0]]).norm();
    if (planar <= 0) ++out.flipped_faces;
    out.scale[f] = surface > 0 ? std::sqrt(std::abs(planar) / surface) : 1.0;
    out.scale_min = std::min(out.scale_min, out.scale[f]);
    out.scale_max = std::max(out.scale_max, out.scale[f]);
    for (int k = 0; k < 3; ++k) {
      const double a3 = cornerAngle(disk.positions[t[k]], disk.positions[t[(k + 1) % 3]], disk.positions[t[(k + 2) % 3]]);
      const double a2 = cornerAngle2(out.uv[t[k]], out.uv[t[(k + 1) % 3]], out.uv[t[(k + 2) % 3]]);
      const double d = std::abs(a2 - a3) * 180.0 / kPi;
      out.angle_distortion_max_deg = std::max(out.angle_distortion_max_deg, d);
      weighted += surface * d / 3;
    }
    total_area += surface;
  }
  out.angle_distortion_mean_deg = total_area > 0 ? weighted / total_area : 0;
  return out;
}

}  // namespace castforge::inner
