#include "inner/linkage.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <numbers>

#include "core/checks.h"
#include "core/error.h"
#include "mesh/closest_point.h"
#include "mesh/mesh_topology.h"

namespace castforge::inner {

void validate(const LinkageOptions& options, std::string_view path) { check::inRange(options.edge_mm, 2.0, 50.0, path, "edge_mm"); }

namespace {

double cross2(const Eigen::Vector2d& a, const Eigen::Vector2d& b) { return a.x() * b.y() - a.y() * b.x(); }

double segmentDistance(const Eigen::Vector2d& p, const Eigen::Vector2d& a, const Eigen::Vector2d& b) {
  const Eigen::Vector2d ab = b - a;
  const double t = std::clamp((p - a).dot(ab) / std::max(ab.squaredNorm(), 1e-300), 0.0, 1.0);
  return (a + t * ab - p).norm();
}

// Point location in the flattened disk: a uniform grid of its planar triangles.
class PlanarLocator {
 public:
  PlanarLocator(const std::vector<Eigen::Vector2d>& uv, const std::vector<std::array<uint32_t, 3>>& faces)
      : uv_(uv), faces_(faces) {
    lo_ = Eigen::Vector2d::Constant(std::numeric_limits<double>::infinity());
    hi_ = -lo_;
    for (const auto& p : uv) lo_ = lo_.cwiseMin(p), hi_ = hi_.cwiseMax(p);
    const double area = std::max((hi_ - lo_).prod(), 1e-12);
    cell_ = std::sqrt(area / std::max<double>(1.0, double(faces.size()) / 2));
    nx_ = std::max(1, int(std::ceil((hi_.x() - lo_.x()) / cell_)));
    ny_ = std::max(1, int(std::ceil((hi_.y() - lo_.y()) / cell_)));
    buckets_.resize(std::size_t(nx_) * ny_);
    for (uint32_t f = 0; f < faces.size(); ++f) {
      Eigen::Vector2d a = uv[faces[f][0]], b = a;
      for (uint32_t v : faces[f]) a = a.cwiseMin(uv[v]), b = b.cwiseMax(uv[v]);
      const auto [i0, j0] = cellOf(a);
      const auto [i1, j1] = cellOf(b);
      for (int j = j0; j <= j1; ++j)
        for (int i = i0; i <= i1; ++i) buckets_[std::size_t(j) * nx_ + i].push_back(f);
    }
  }
  // The face containing p (inside = true) or the nearest one; barycentric weights (affine extension
  // outside).
  uint32_t locate(const Eigen::Vector2d& p, Eigen::Vector3d& bary, bool& inside) const {
    const auto [ci, cj] = cellOf(p);
    uint32_t best = mesh::kInvalid;
    double best_distance = std::numeric_limits<double>::infinity();
    for (int ring = 0; ring <= std::max(nx_, ny_); ++ring) {
      for (int j = cj - ring; j <= cj + ring; ++j)
        for (int i = ci - ring; i <= ci + ring; ++i) {
          if (std::max(std::abs(i - ci), std::abs(j - cj)) != ring || i < 0 || j < 0 || i >= nx_ || j >= ny_) continue;
          for (uint32_t f : buckets_[std::size_t(j) * nx_ + i]) {
            const auto& t = faces_[f];
            const Eigen::Vector2d &a = uv_[t[0]], &b = uv_[t[1]], &c = uv_[t[2]];
            const double area = cross2(b - a, c - a);
            if (!(std::abs(area) > 0)) continue;
            const Eigen::Vector3d w(cross2(b - p, c - p) / area, cross2(c - p, a - p) / area, cross2(a - p, b - p) / area);
            if (w.minCoeff() >= -1e-12) {
              bary = w;
              inside = true;
              return f;
            }
            const double d = std::min({segmentDistance(p, a, b), segmentDistance(p, b, c), segmentDistance(p, c, a)});
            if (d < best_distance) best_distance = d, best = f, bary = w;
          }
        }
      // Faces beyond this ring are at least ring * cell away.
      if (best != mesh::kInvalid && best_distance < ring * cell_) break;
    }
    inside = false;
    return best;
  }

 private:
  std::pair<int, int> cellOf(const Eigen::Vector2d& p) const {
    return {std::clamp(int((p.x() - lo_.x()) / cell_), 0, nx_ - 1), std::clamp(int((p.y() - lo_.y()) / cell_), 0, ny_ - 1)};
  }
  const std::vector<Eigen::Vector2d>& uv_;
  const std::vector<std::array<uint32_t, 3>>& faces_;
  Eigen::Vector2d lo_, hi_;
  double cell_ = 1;
  int nx_ = 1, ny_ = 1;
  std::vector<std::vector<uint32_t>> buckets_;
};

}  // namespace

Linkage buildLinkage(const SeamCut& cut, const Flattening& flattening, const LinkageOptions& options) {
  validate(options, "inner");
  const mesh::TriangleMesh& disk = cut.disk;
  const std::size_t nB = cut.boundary.size();
  if (flattening.uv.size() != disk.vertexCount()) throw InputError("linkage: the flattening does not belong to the cut");

  // Turn the plane so that end 0 -> end 1 is +y.
  Eigen::Vector2d c0 = Eigen::Vector2d::Zero(), c1 = Eigen::Vector2d::Zero();
  int n0 = 0, n1 = 0;
  for (std::size_t i = 0; i < nB; ++i) {
    const Eigen::Vector2d& p = flattening.uv[cut.boundary[i]];
    if (cut.boundary_kind[i] == BoundaryKind::End0) c0 += p, ++n0;
    if (cut.boundary_kind[i] == BoundaryKind::End1) c1 += p, ++n1;
  }
  if (n0 == 0 || n1 == 0) throw InputError("linkage: the cut has no end loops");
  c0 /= n0;
  c1 /= n1;
  const Eigen::Vector2d up = (c1 - c0).normalized();
  Eigen::Matrix2d R;
  R << up.y(), -up.x(), up.x(), up.y();  // maps `up` to +y
  std::vector<Eigen::Vector2d> uv(disk.vertexCount());
  for (std::size_t v = 0; v < uv.size(); ++v) uv[v] = R * (flattening.uv[v] - c0);
  Eigen::Vector2d lo = uv[0], hi = uv[0];
  for (const auto& p : uv) lo = lo.cwiseMin(p), hi = hi.cwiseMax(p);
  const double x_mid = 0.5 * (lo.x() + hi.x());

  const PlanarLocator locator(uv, disk.triangles);
  const mesh::ClosestPoint onto(disk);
  const auto inDomain = [&](const Eigen::Vector2d& p) {
    Eigen::Vector3d w;
    bool inside = false;
    locator.locate(p, w, inside);
    return inside;
  };
  const auto liftToSurface = [&](const Eigen::Vector2d& p, bool& inside) {
    Eigen::Vector3d w;
    const uint32_t f = locator.locate(p, w, inside);
    const auto& t = disk.triangles[f];
    const Eigen::Vector3d q = w[0] * disk.positions[t[0]] + w[1] * disk.positions[t[1]] + w[2] * disk.positions[t[2]];
    return inside ? q : onto.closest(q).point;
  };

  Linkage L;
  double a = options.edge_mm * flattening.scale_max;
  struct LatticeFace {
    std::array<long, 3> v;
  };
  std::map<std::pair<int, int>, uint32_t> vertex_id;
  std::vector<Eigen::Vector2d> lattice_uv;
  std::vector<Eigen::Vector3d> lattice_xyz;
  std::vector<char> lattice_inside;
  std::vector<std::array<uint32_t, 3>> faces;
  for (int attempt = 0; attempt < 6; ++attempt) {
    const double h = a * std::sqrt(3.0) / 2;
    vertex_id.clear();
    lattice_uv.clear();
    lattice_xyz.clear();
    lattice_inside.clear();
    faces.clear();
    const int j_lo = int(std::floor(lo.y() / h)) - 1, j_hi = int(std::ceil(hi.y() / h)) + 1;
    const int i_lo = int(std::floor(lo.x() / a)) - 2, i_hi = int(std::ceil(hi.x() / a)) + 2;
    const auto position = [&](int i, int j) { return Eigen::Vector2d((i + 0.5 * (j & 1)) * a, j * h); };
    const auto vertex = [&](int i, int j) {
      auto [it, fresh] = vertex_id.insert({{i, j}, uint32_t(lattice_uv.size())});
      if (fresh) {
        lattice_uv.push_back(position(i, j));
        bool inside = false;
        lattice_xyz.push_back(liftToSurface(lattice_uv.back(), inside));
        lattice_inside.push_back(inside);
      }
      return it->second;
    };
    int row_min = std::numeric_limits<int>::max(), row_max = std::numeric_limits<int>::min();
    int col_min = row_min, col_max = row_max;
    for (int j = j_lo; j < j_hi; ++j)
      for (int i = i_lo; i < i_hi; ++i) {
        std::array<std::array<int, 2>, 3> up, down;
        if ((j & 1) == 0) {
          up = {{{i, j}, {i + 1, j}, {i, j + 1}}};
          down = {{{i + 1, j}, {i + 1, j + 1}, {i, j + 1}}};
        } else {
          up = {{{i, j}, {i + 1, j}, {i + 1, j + 1}}};
          down = {{{i, j}, {i + 1, j + 1}, {i, j + 1}}};
        }
        for (const auto& tri : {up, down}) {
          const Eigen::Vector2d centroid =
              (position(tri[0][0], tri[0][1]) + position(tri[1][0], tri[1][1]) + position(tri[2][0], tri[2][1])) / 3;
          if (!inDomain(centroid)) continue;
          faces.push_back({vertex(tri[0][0], tri[0][1]), vertex(tri[1][0], tri[1][1]), vertex(tri[2][0], tri[2][1])});
          row_min = std::min(row_min, j), row_max = std::max(row_max, j);
          col_min = std::min(col_min, i), col_max = std::max(col_max, i);
        }
      }
    if (faces.empty()) throw Error("linkage: no lattice triangle of " + formatNumber(a) + " mm fits the flattened region");
    L.rows = row_max - row_min + 1;
    L.columns = col_max - col_min + 1;
    double shortest = std::numeric_limits<double>::infinity(), longest = 0;
    for (const auto& f : faces) {
      if (!lattice_inside[f[0]] || !lattice_inside[f[1]] || !lattice_inside[f[2]]) continue;
      for (int k = 0; k < 3; ++k) {
        const double l = (lattice_xyz[f[k]] - lattice_xyz[f[(k + 1) % 3]]).norm();
        shortest = std::min(shortest, l);
        longest = std::max(longest, l);
      }
    }
    L.planar_edge_mm = a;
    L.min_edge_mm = shortest;
    L.max_edge_mm = longest;
    if (!(shortest < options.edge_mm * (1 - 1e-9))) break;
    a *= options.edge_mm / shortest * 1.0005;
  }

  // Joints at the lattice edges' midpoints.
  std::map<std::pair<uint32_t, uint32_t>, uint32_t> joint_of_edge;
  std::map<std::pair<uint32_t, uint32_t>, int> edge_faces;
  for (const auto& f : faces)
    for (int k = 0; k < 3; ++k) ++edge_faces[{std::min(f[k], f[(k + 1) % 3]), std::max(f[k], f[(k + 1) % 3])}];
  const auto joint = [&](uint32_t p, uint32_t q) {
    const std::pair<uint32_t, uint32_t> key{std::min(p, q), std::max(p, q)};
    auto [it, fresh] = joint_of_edge.insert({key, uint32_t(L.joints.size())});
    if (fresh) {
      L.planar_joints.push_back(0.5 * (lattice_uv[p] + lattice_uv[q]));
      L.joints.push_back(onto.closest(0.5 * (lattice_xyz[p] + lattice_xyz[q])).point);
    }
    return it->second;
  };
  for (const auto& f : faces) L.triangles.push_back({joint(f[0], f[1]), joint(f[1], f[2]), joint(f[2], f[0])});

  // Openings around interior lattice vertices (six kept faces around them).
  std::vector<std::vector<uint32_t>> vertex_faces(lattice_uv.size());
  for (uint32_t f = 0; f < faces.size(); ++f)
    for (uint32_t v : faces[f]) vertex_faces[v].push_back(f);
  for (uint32_t v = 0; v < lattice_uv.size(); ++v) {
    const std::size_t nf = vertex_faces[v].size();
    if (nf < 2 || nf > 6) continue;
    std::vector<uint32_t> ring;
    for (uint32_t f : vertex_faces[v])
      for (uint32_t w : faces[f])
        if (w != v && std::find(ring.begin(), ring.end(), w) == ring.end()) ring.push_back(w);
    const auto angleOf = [&](uint32_t p) {
      const Eigen::Vector2d d = lattice_uv[p] - lattice_uv[v];
      return std::atan2(d.y(), d.x());
    };
    std::sort(ring.begin(), ring.end(), [&](uint32_t p, uint32_t q) { return angleOf(p) < angleOf(q); });
    if (nf == 6 && ring.size() == 6) {
      std::array<uint32_t, 6> opening;
      for (int k = 0; k < 6; ++k) opening[k] = joint(v, ring[k]);
      L.openings.push_back(opening);
      continue;
    }
    if (ring.size() != nf + 1) continue;
    // Start after the missing faces: the largest angular gap lies between the last and the first.
    std::size_t start = 0;
    double widest = -1;
    for (std::size_t k = 0; k < ring.size(); ++k) {
      double gap = angleOf(ring[k]) - angleOf(ring[(k + ring.size() - 1) % ring.size()]);
      if (gap <= 0) gap += 2 * std::numbers::pi;
      if (gap > widest) widest = gap, start = k;
    }
    std::vector<uint32_t> partial;
    for (std::size_t k = 0; k < ring.size(); ++k) partial.push_back(joint(v, ring[(start + k) % ring.size()]));
    L.partial_openings.push_back(std::move(partial));
  }

  // Straight lines through joints shared by two triangles: with faces (v, w, x) and (w, v, y) on the
  // edge (v, w), m_vx - m_vw - m_wy and m_wx - m_vw - m_vy are straight when fully expanded.
  std::map<std::pair<uint32_t, uint32_t>, std::vector<uint32_t>> faces_of_edge;
  for (uint32_t f = 0; f < faces.size(); ++f)
    for (int k = 0; k < 3; ++k) faces_of_edge[{std::min(faces[f][k], faces[f][(k + 1) % 3]), std::max(faces[f][k], faces[f][(k + 1) % 3])}].push_back(f);
  const auto opposite = [&](uint32_t f, uint32_t v, uint32_t w) {
    for (uint32_t u : faces[f])
      if (u != v && u != w) return u;
    return mesh::kInvalid;
  };
  for (const auto& [edge, fs] : faces_of_edge) {
    if (fs.size() != 2) continue;
    const uint32_t v = edge.first, w = edge.second;
    const uint32_t x = opposite(fs[0], v, w), y = opposite(fs[1], v, w);
    const uint32_t m = joint(v, w);
    L.straight_lines.push_back({joint(v, x), m, joint(w, y)});
    L.straight_lines.push_back({joint(w, x), m, joint(v, y)});
  }

  // Boundary joints: on the ends (held there) or along the seam sides (the stitching border).
  std::vector<std::vector<std::array<Eigen::Vector2d, 2>>> kind_edges(4);
  for (std::size_t i = 0; i < nB; ++i)
    kind_edges[std::size_t(cut.boundary_kind[i])].push_back({uv[cut.boundary[i]], uv[cut.boundary[(i + 1) % nB]]});
  const auto distanceTo = [&](BoundaryKind kind, const Eigen::Vector2d& p) {
    double d = std::numeric_limits<double>::infinity();
    for (const auto& e : kind_edges[std::size_t(kind)]) d = std::min(d, segmentDistance(p, e[0], e[1]));
    return d;
  };
  std::vector<std::pair<double, uint32_t>> seam_sorted[2];
  for (const auto& [edge, count] : edge_faces) {
    if (count != 1) continue;
    const uint32_t j = joint(edge.first, edge.second);
    const Eigen::Vector2d& p = L.planar_joints[j];
    const double d0 = distanceTo(BoundaryKind::End0, p), d1 = distanceTo(BoundaryKind::End1, p);
    const double ds = distanceTo(BoundaryKind::Seam, p), dop = distanceTo(BoundaryKind::Opening, p);
    const double d_end = std::min(d0, d1);
    if (d_end <= a && d_end <= ds && d_end <= dop) {
      L.end_joints[d0 <= d1 ? 0 : 1].push_back(j);
    } else if (ds <= a && ds <= dop) {
      seam_sorted[p.x() < x_mid ? 0 : 1].push_back({p.y(), j});
    }
  }
  for (int s = 0; s < 2; ++s) {
    std::sort(seam_sorted[s].begin(), seam_sorted[s].end());
    for (const auto& [y, j] : seam_sorted[s]) L.seam_joints[s].push_back(j);
    std::sort(L.end_joints[s].begin(), L.end_joints[s].end());
  }
  return L;
}

}  // namespace castforge::inner
