#include "outer/restricted_voronoi.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include "core/error.h"
#include "gpu/context.h"
#include "mesh/mesh_repair.h"
#include "mesh/mesh_topology.h"
#include "outer/detail/restricted_voronoi_backend.h"

namespace castforge::outer {

void integrateLinearDensity(const Eigen::Vector3d& a, const Eigen::Vector3d& b, const Eigen::Vector3d& c, double ra,
                            double rb, double rc, const Eigen::Vector3d& origin, double out[6]) {
  const Eigen::Vector3d q[3] = {a - origin, b - origin, c - origin};
  const double r[3] = {ra, rb, rc};
  const double area = 0.5 * (q[1] - q[0]).cross(q[2] - q[0]).norm();
  const double sum_r = ra + rb + rc;
  out[0] = area;
  out[1] = area * sum_r / 3.0;
  // Integral of lambda_i lambda_j over the triangle = A (1 + delta_ij) / 12, so the moment's
  // coefficient of q_j is A (sum_r + r_j) / 12.
  const Eigen::Vector3d moment = area / 12.0 * ((sum_r + ra) * q[0] + (sum_r + rb) * q[1] + (sum_r + rc) * q[2]);
  out[2] = moment.x();
  out[3] = moment.y();
  out[4] = moment.z();
  // Integral of lambda_a lambda_b lambda_c = A m_abc / 60, m = 6 (a = b = c), 2 (two equal), 1 (all
  // different); rho |x|^2 = sum_a r_a lambda_a sum_bc (q_b . q_c) lambda_b lambda_c.
  double energy = 0;
  for (int x = 0; x < 3; ++x)
    for (int y = 0; y < 3; ++y)
      for (int z = 0; z < 3; ++z) {
        const int m = (x == y && y == z) ? 6 : (x == y || y == z || x == z) ? 2 : 1;
        energy += r[x] * m * q[y].dot(q[z]);
      }
  out[5] = area / 60.0 * energy;
}

namespace detail {

namespace {

struct PolygonVertex {
  RvdVertex v;
  uint32_t label = kTriangleEdge;  // the edge from this vertex to the next
  int triangle_edge = -1;          // that edge's local triangle edge (0..2), -1 for a bisector
};

}  // namespace

PieceIntegrals clipAndIntegrate(const mesh::TriangleMesh& surface, std::span<const double> density,
                                const std::vector<uint32_t>& face_edges, const std::vector<uint8_t>& boundary_edge,
                                std::span<const Eigen::Vector3d> sites, const Candidates& candidates, uint32_t f,
                                uint32_t k, RvdPiece* piece) {
  const auto& t = surface.triangles[f];
  const uint32_t begin = candidates.offsets[f], end = candidates.offsets[f + 1];
  const uint32_t site = candidates.sites[begin + k];
  const Eigen::Vector3d& s = sites[site];
  std::vector<PolygonVertex> polygon(3), next;
  polygon.reserve(3 + end - begin);
  next.reserve(3 + end - begin);
  for (int c = 0; c < 3; ++c) {
    auto& p = polygon[c];
    p.v.position = surface.positions[t[c]];
    p.v.density = density[t[c]];
    p.v.kind = 0;
    p.v.a = t[c];
    const uint32_t e = face_edges[3 * f + c];
    p.label = (e != mesh::kInvalid && boundary_edge[e]) ? kSurfaceBoundary : kTriangleEdge;
    p.triangle_edge = c;
  }
  for (uint32_t m = begin; m < end && polygon.size() >= 3; ++m) {
    if (m == begin + k) continue;
    const uint32_t other = candidates.sites[m];
    const Eigen::Vector3d d = sites[other] - s;
    const double dd = d.squaredNorm();
    if (dd == 0) continue;  // a duplicate site: the lower index... both keep the region (measure-zero ties)
    auto side = [&](const Eigen::Vector3d& x) { return 2.0 * (x - s).dot(d) - dd; };
    std::vector<double> value(polygon.size());
    bool any_out = false;
    for (std::size_t i = 0; i < polygon.size(); ++i) {
      value[i] = side(polygon[i].v.position);
      any_out |= value[i] > 0;
    }
    if (!any_out) continue;
    next.clear();
    const std::size_t n = polygon.size();
    for (std::size_t i = 0; i < n; ++i) {
      const std::size_t j = (i + 1) % n;
      const double fp = value[i], fq = value[j];
      const PolygonVertex& P = polygon[i];
      const PolygonVertex& Q = polygon[j];
      auto crossing = [&](uint32_t label, int triangle_edge) {
        const double u = fp / (fp - fq);
        PolygonVertex x;
        x.v.position = P.v.position + u * (Q.v.position - P.v.position);
        x.v.density = P.v.density + u * (Q.v.density - P.v.density);
        if (P.triangle_edge >= 0) {
          x.v.kind = 1;
          x.v.a = face_edges[3 * f + uint32_t(P.triangle_edge)];
          x.v.b = other;
          x.v.c = 0;
        } else {
          x.v.kind = 2;
          x.v.a = f;
          x.v.b = std::min(P.label, other);
          x.v.c = std::max(P.label, other);
        }
        x.label = label;
        x.triangle_edge = triangle_edge;
        return x;
      };
      if (fp <= 0) {
        if (fq > 0) {
          if (fp < 0) {
            next.push_back(P);
            next.push_back(crossing(other, -1));
          } else {
            PolygonVertex on = P;
            on.label = other;
            on.triangle_edge = -1;
            next.push_back(on);
          }
        } else {
          next.push_back(P);
        }
      } else if (fq < 0) {
        next.push_back(crossing(P.label, P.triangle_edge));
      }
    }
    polygon.swap(next);
  }
  PieceIntegrals out;
  if (polygon.size() < 3) return out;
  for (std::size_t i = 1; i + 1 < polygon.size(); ++i) {
    double r[6];
    integrateLinearDensity(polygon[0].v.position, polygon[i].v.position, polygon[i + 1].v.position, polygon[0].v.density,
                           polygon[i].v.density, polygon[i + 1].v.density, s, r);
    out.area += r[0];
    out.mass += r[1];
    out.moment += Eigen::Vector3d(r[2], r[3], r[4]);
    out.energy += r[5];
  }
  if (piece) {
    piece->face = f;
    piece->site = site;
    piece->vertices.clear();
    piece->edge_label.clear();
    for (const auto& p : polygon) {
      piece->vertices.push_back(p.v);
      piece->edge_label.push_back(p.label);
    }
  }
  return out;
}

}  // namespace detail

using detail::Candidates;
using detail::PieceIntegrals;

struct RestrictedVoronoi::Impl {
  const mesh::TriangleMesh* surface = nullptr;
  std::vector<double> density;
  std::vector<uint32_t> face_edges;
  std::vector<uint8_t> boundary_edge;
  std::vector<Eigen::Vector3d> centroid;  // #F
  std::vector<double> reach;              // #F: 2 x the farthest corner from the centroid
  double area = 0;                        // of the surface, mm^2
  gpu::Backend backend = gpu::Backend::Cpu;
  std::unique_ptr<detail::RvdVulkan> vulkan;

  /// The candidates of every triangle from a uniform grid over the sites (cells about the mean
  /// Voronoi cell's width, at most ~2M of them): the nearest site to the centroid by a growing ring
  /// search, then every site within d(g) + 2r. Blocks of faces in parallel, joined in face order.
  Candidates candidates(std::span<const Eigen::Vector3d> sites) const {
    const std::size_t n = sites.size(), F = centroid.size();
    Eigen::Vector3d lo = sites[0], hi = sites[0];
    for (const auto& p : sites) lo = lo.cwiseMin(p), hi = hi.cwiseMax(p);
    for (const auto& g : centroid) lo = lo.cwiseMin(g), hi = hi.cwiseMax(g);
    const Eigen::Vector3d extent = (hi - lo).cwiseMax(Eigen::Vector3d::Constant(1e-9));
    double cell = std::max(std::sqrt(area / double(n)), 1e-9 * extent.maxCoeff());
    auto dims = [&](double h) { return (extent / h).array().floor().cast<long long>() + 1; };
    while (dims(cell).prod() > (1ll << 21)) cell *= 1.25;
    const Eigen::Array<long long, 3, 1> d = dims(cell);
    auto cellOf = [&](const Eigen::Vector3d& p) {
      Eigen::Array<long long, 3, 1> c = ((p - lo) / cell).array().floor().cast<long long>();
      return c.max(0).min(d - 1).eval();
    };
    auto flat = [&](long long x, long long y, long long z) { return std::size_t((z * d.y() + y) * d.x() + x); };
    std::vector<uint32_t> start(std::size_t(d.prod()) + 1, 0), bucket(n);
    for (std::size_t i = 0; i < n; ++i) {
      const auto c = cellOf(sites[i]);
      ++start[flat(c.x(), c.y(), c.z()) + 1];
    }
    for (std::size_t k = 1; k < start.size(); ++k) start[k] += start[k - 1];
    {
      std::vector<uint32_t> fill(start.begin(), start.end() - 1);
      for (std::size_t i = 0; i < n; ++i) {  // ascending site order within each cell
        const auto c = cellOf(sites[i]);
        bucket[fill[flat(c.x(), c.y(), c.z())]++] = uint32_t(i);
      }
    }
    auto visitBox = [&](const Eigen::Array<long long, 3, 1>& a, const Eigen::Array<long long, 3, 1>& b, auto&& visit) {
      for (long long z = std::max(a.z(), 0ll); z <= std::min(b.z(), d.z() - 1); ++z)
        for (long long y = std::max(a.y(), 0ll); y <= std::min(b.y(), d.y() - 1); ++y)
          for (long long x = std::max(a.x(), 0ll); x <= std::min(b.x(), d.x() - 1); ++x) {
            const std::size_t k = flat(x, y, z);
            for (uint32_t j = start[k]; j < start[k + 1]; ++j) visit(bucket[j]);
          }
    };
    constexpr std::size_t kBlock = 1024;
    const std::size_t blocks = (F + kBlock - 1) / kBlock;
    std::vector<std::vector<uint32_t>> block_sites(blocks), block_counts(blocks);
    tbb::parallel_for(std::size_t(0), blocks, [&](std::size_t b) {
      std::vector<uint32_t>& out = block_sites[b];
      std::vector<uint32_t>& counts = block_counts[b];
      std::vector<uint32_t> found;
      for (std::size_t f = b * kBlock; f < std::min(F, (b + 1) * kBlock); ++f) {
        const Eigen::Vector3d& g = centroid[f];
        const auto c = cellOf(g);
        // Nearest site: rings of cells until the ring's inner distance exceeds the best found.
        double best = std::numeric_limits<double>::infinity();
        for (long long ring = 0;; ++ring) {
          const Eigen::Array<long long, 3, 1> r = Eigen::Array<long long, 3, 1>::Constant(ring);
          visitBox(c - r, c + r, [&](uint32_t i) { best = std::min(best, (sites[i] - g).squaredNorm()); });
          if (std::isfinite(best) && double(ring) * cell >= std::sqrt(best)) break;
          if (ring > d.maxCoeff()) break;
        }
        // The bound plus a margin for rounding: an extra candidate only costs a clip that removes nothing.
        const double radius = (std::sqrt(best) + reach[f]) * (1 + 1e-9) + 1e-9;
        found.clear();
        const Eigen::Vector3d rv = Eigen::Vector3d::Constant(radius);
        visitBox(cellOf(g - rv), cellOf(g + rv), [&](uint32_t i) {
          if ((sites[i] - g).squaredNorm() <= radius * radius) found.push_back(i);
        });
        std::sort(found.begin(), found.end());
        out.insert(out.end(), found.begin(), found.end());
        counts.push_back(uint32_t(found.size()));
      }
    });
    Candidates result;
    result.offsets.assign(F + 1, 0);
    for (std::size_t b = 0, f = 0; b < blocks; ++b)
      for (uint32_t count : block_counts[b]) result.offsets[f + 1] = result.offsets[f] + count, ++f;
    result.sites.reserve(result.offsets.back());
    for (const auto& block : block_sites) result.sites.insert(result.sites.end(), block.begin(), block.end());
    return result;
  }

  void checkSites(std::span<const Eigen::Vector3d> sites) const {
    if (sites.empty()) throw InputError("restricted Voronoi: no sites");
    for (std::size_t i = 0; i < sites.size(); ++i)
      if (!sites[i].allFinite())
        throw InputError("restricted Voronoi: site " + std::to_string(i) + " has a non-finite coordinate");
  }

  PieceIntegrals native(std::span<const Eigen::Vector3d> sites, const Candidates& c, uint32_t f, uint32_t k,
                        RvdPiece* piece) const {
    return detail::clipAndIntegrate(*surface, density, face_edges, boundary_edge, sites, c, f, k, piece);
  }
};

RestrictedVoronoi::RestrictedVoronoi(const mesh::TriangleMesh& surface, std::span<const double> density,
                                     const RestrictedVoronoiOptions& options)
    : impl_(std::make_unique<Impl>()) {
  mesh::requireValidMesh(surface, "restricted Voronoi surface");
  if (density.size() != surface.vertexCount())
    throw InputError("restricted Voronoi: density has " + std::to_string(density.size()) + " values for " +
                     std::to_string(surface.vertexCount()) + " vertices");
  for (std::size_t v = 0; v < density.size(); ++v)
    if (!(density[v] > 0 && std::isfinite(density[v])))
      throw InputError("restricted Voronoi: density at vertex " + std::to_string(v) + " = " + std::to_string(density[v]) +
                       " (must be finite and > 0)");
  auto& m = *impl_;
  m.surface = &surface;
  m.density.assign(density.begin(), density.end());
  const mesh::MeshTopology topo = mesh::buildTopology(surface);
  m.face_edges = topo.face_edges;
  m.boundary_edge.assign(topo.edgeCount(), 0);
  for (std::size_t e = 0; e < topo.edgeCount(); ++e)
    m.boundary_edge[e] = topo.edge_face_offsets[e + 1] - topo.edge_face_offsets[e] == 1;
  m.centroid.resize(surface.faceCount());
  m.reach.resize(surface.faceCount());
  for (std::size_t f = 0; f < surface.faceCount(); ++f) {
    const auto& t = surface.triangles[f];
    const Eigen::Vector3d g = (surface.positions[t[0]] + surface.positions[t[1]] + surface.positions[t[2]]) / 3.0;
    double r = 0;
    for (uint32_t v : t) r = std::max(r, (surface.positions[v] - g).norm());
    m.centroid[f] = g;
    m.reach[f] = 2 * r;
    m.area += 0.5 * (surface.positions[t[1]] - surface.positions[t[0]]).cross(surface.positions[t[2]] - surface.positions[t[0]]).norm();
  }
  std::shared_ptr<gpu::Context> context;
  std::string why;
  if (options.backend != gpu::Backend::Cpu) context = gpu::sharedContext(&why);
  m.backend = gpu::resolveBackend(options.backend, context ? &context->device() : nullptr);
  if (m.backend == gpu::Backend::Gpu) m.vulkan = std::make_unique<detail::RvdVulkan>(*context, surface, m.density);
}

RestrictedVoronoi::~RestrictedVoronoi() = default;
RestrictedVoronoi::RestrictedVoronoi(RestrictedVoronoi&&) noexcept = default;
RestrictedVoronoi& RestrictedVoronoi::operator=(RestrictedVoronoi&&) noexcept = default;

gpu::Backend RestrictedVoronoi::backend() const { return impl_->backend; }
const mesh::TriangleMesh& RestrictedVoronoi::surface() const { return *impl_->surface; }
std::span<const double> RestrictedVoronoi::density() const { return impl_->density; }

namespace {

CellIntegrals sumPerSite(std::span<const Eigen::Vector3d> sites, const Candidates& c,
                         const std::vector<PieceIntegrals>& pairs) {
  const std::size_t n = sites.size();
  CellIntegrals out;
  out.area_mm2.assign(n, 0);
  out.mass.assign(n, 0);
  out.energy.assign(n, 0);
  std::vector<Eigen::Vector3d> moment(n, Eigen::Vector3d::Zero());
  for (std::size_t p = 0; p < pairs.size(); ++p) {
    const PieceIntegrals& q = pairs[p];
    if (q.area <= 0) continue;
    const uint32_t i = c.sites[p];
    out.area_mm2[i] += q.area;
    out.mass[i] += q.mass;
    moment[i] += q.moment;
    out.energy[i] += q.energy;
    ++out.pieces;
  }
  out.centroid.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    out.centroid[i] = out.mass[i] > 0 ? Eigen::Vector3d(sites[i] + moment[i] / out.mass[i]) : sites[i];
    out.total_energy += out.energy[i];
    out.total_area_mm2 += out.area_mm2[i];
  }
  return out;
}

}  // namespace

CellIntegrals RestrictedVoronoi::integrate(std::span<const Eigen::Vector3d> sites) {
  auto& m = *impl_;
  m.checkSites(sites);
  const Candidates c = m.candidates(sites);
  const std::size_t F = m.surface->faceCount();
  std::vector<PieceIntegrals> pairs(c.sites.size());
  double gpu_ms = 0;
  std::size_t fallback = 0;
  const bool on_gpu = m.backend == gpu::Backend::Gpu;
  if (on_gpu) gpu_ms = m.vulkan->integrate(sites, c, pairs);
  std::vector<uint32_t> native_faces;
  for (uint32_t f = 0; f < F; ++f)
    if (!on_gpu || c.offsets[f + 1] - c.offsets[f] > detail::kShaderMaxCandidates) native_faces.push_back(f);
  if (on_gpu) fallback = native_faces.size();
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, native_faces.size(), 256), [&](const auto& range) {
    for (std::size_t i = range.begin(); i != range.end(); ++i) {
      const uint32_t f = native_faces[i];
      for (uint32_t k = 0; k < c.offsets[f + 1] - c.offsets[f]; ++k)
        pairs[c.offsets[f] + k] = m.native(sites, c, f, k, nullptr);
    }
  });
  CellIntegrals out = sumPerSite(sites, c, pairs);
  out.backend = gpu::backendName(m.backend);
  out.gpu_ms = gpu_ms;
  out.native_fallback_faces = fallback;
  return out;
}

RestrictedVoronoiDiagram RestrictedVoronoi::diagram(std::span<const Eigen::Vector3d> sites) const {
  const auto& m = *impl_;
  m.checkSites(sites);
  const Candidates c = m.candidates(sites);
  const std::size_t F = m.surface->faceCount();
  std::vector<PieceIntegrals> pairs(c.sites.size());
  std::vector<RvdPiece> all(c.sites.size());
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, F, 256), [&](const auto& range) {
    for (std::size_t f = range.begin(); f != range.end(); ++f)
      for (uint32_t k = 0; k < c.offsets[f + 1] - c.offsets[f]; ++k)
        pairs[c.offsets[f] + k] = m.native(sites, c, uint32_t(f), k, &all[c.offsets[f] + k]);
  });
  RestrictedVoronoiDiagram d;
  d.integrals = sumPerSite(sites, c, pairs);
  d.integrals.backend = "cpu";
  const std::size_t n = sites.size();
  d.cell_pieces.resize(n);
  d.face_site.assign(F, 0);
  std::vector<double> best(F, -1);
  const double scale = std::sqrt(std::max(d.integrals.total_area_mm2, 1e-300));
  std::vector<std::vector<uint32_t>> neighbours(n);
  for (std::size_t p = 0; p < pairs.size(); ++p) {
    if (pairs[p].area <= 0) continue;
    RvdPiece& piece = all[p];
    const uint32_t index = uint32_t(d.pieces.size());
    d.cell_pieces[piece.site].push_back(index);
    if (pairs[p].area > best[piece.face]) {
      best[piece.face] = pairs[p].area;
      d.face_site[piece.face] = piece.site;
    }
    const std::size_t V = piece.vertices.size();
    for (std::size_t k = 0; k < V; ++k) {
      const uint32_t label = piece.edge_label[k];
      if (label == kTriangleEdge || label == kSurfaceBoundary) continue;
      const double length = (piece.vertices[(k + 1) % V].position - piece.vertices[k].position).norm();
      if (length > 1e-9 * scale) neighbours[piece.site].push_back(label);
    }
    d.pieces.push_back(std::move(piece));
  }
  for (auto& list : neighbours) {
    std::sort(list.begin(), list.end());
    list.erase(std::unique(list.begin(), list.end()), list.end());
  }
  d.neighbours = std::move(neighbours);
  return d;
}

}  // namespace castforge::outer
