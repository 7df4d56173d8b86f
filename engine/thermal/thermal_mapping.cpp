#include "thermal/thermal_mapping.h"

#include <Eigen/Geometry>
#include <Eigen/Sparse>
#include <Eigen/SparseCholesky>
#include <chrono>
#include <cmath>
#include <numeric>
#include <sstream>

#include "core/timer.h"
#include "core/error.h"
#include "mesh/limb_axis.h"
#include "gpu/context.h"
#include "mesh/detail/disjoint_sets.h"
#include "mesh/mesh_topology.h"

namespace castforge::thermal {

namespace {


std::string percent(double fraction) {
  std::ostringstream s;
  s.precision(3);
  s << 100.0 * fraction << "%";
  return s.str();
}

TemperatureMap blend(const mesh::TriangleMesh& mesh, const ViewAccumulation& acc, const std::vector<ThermalView>& views,
                     const std::vector<double>& areas, const MappingOptions& options, const std::string& set,
                     std::vector<std::string>& warnings) {
  for (std::size_t v = 0; v < views.size(); ++v)
    if (acc.vertices_seen_per_view[v] == 0) {
      const std::size_t invalid = views[v].image.invalidPixels(), pixels = views[v].image.celsius.size();
      if (invalid == pixels) throw InputError("view " + views[v].name + ": every pixel of its image is NaN (no data)");
      // Samples are bilinear: NaN scattered over the image (every other column, say) spoils them all,
      // and the camera is then not what is wrong.
      if (4 * invalid > pixels)
        throw InputError("view " + views[v].name + " sees no vertex: " + percent(double(invalid) / double(pixels)) +
                         " of its image's pixels are NaN (no data), so no vertex finds four valid pixels to sample; "
                         "check the image before the camera");
      throw InputError("view " + views[v].name + " sees no vertex of the mesh: is its camera looking away from it or misplaced?");
    }
  const std::size_t V = mesh.vertexCount();
  TemperatureMap map;
  map.celsius.assign(V, 0.0);
  map.seen.assign(V, 0);
  map.vertices_seen_per_view = acc.vertices_seen_per_view;
  double seen_area = 0, total_area = 0;
  for (std::size_t i = 0; i < V; ++i) {
    total_area += areas[i];
    if (acc.weight[i] >= options.min_weight) {
      map.seen[i] = 1;
      map.celsius[i] = double(acc.weighted_celsius[i]) / double(acc.weight[i]);
      seen_area += areas[i];
    }
  }
  map.coverage = total_area > 0 ? seen_area / total_area : 0;
  if (seen_area == 0) throw InputError(set + " views: no vertex is seen well enough (summed weight >= min_weight)");
  map.filled_vertices = V - std::size_t(std::count(map.seen.begin(), map.seen.end(), uint8_t(1)));
  // Below a few percent the fill would invent nearly the whole field: a wrong capture, not a result.
  if (map.coverage < 0.05)
    throw InputError(set + " views see only " + percent(map.coverage) +
                     " of the surface: are the cameras placed for this scan (same frame, mm)?");
  if (map.coverage < 0.5)
    warnings.push_back(set + " views cover only " + percent(map.coverage) + " of the surface; the rest is interpolated");
  map.celsius = harmonicFill(mesh, std::move(map.celsius), map.seen, &warnings);
  return map;
}

}  // namespace

std::vector<double> vertexAreas(const mesh::TriangleMesh& mesh) {
  std::vector<double> areas(mesh.vertexCount(), 0.0);
  for (std::size_t f = 0; f < mesh.faceCount(); ++f) {
    const double a = mesh::faceArea(mesh, f) / 3.0;
    for (uint32_t v : mesh.triangles[f]) areas[v] += a;
  }
  return areas;
}

std::vector<Eigen::Vector3f> vertexNormals(const mesh::TriangleMesh& mesh) {
  std::vector<Eigen::Vector3d> sum(mesh.vertexCount(), Eigen::Vector3d::Zero());
  for (std::size_t f = 0; f < mesh.faceCount(); ++f) {
    const auto& t = mesh.triangles[f];
    // The cross product's length is twice the area: area weighting for free.
    const Eigen::Vector3d n = (mesh.positions[t[1]] - mesh.positions[t[0]]).cross(mesh.positions[t[2]] - mesh.positions[t[0]]);
    for (uint32_t v : t) sum[v] += n;
  }
  std::vector<Eigen::Vector3f> normals(mesh.vertexCount(), Eigen::Vector3f::Zero());
  for (std::size_t i = 0; i < sum.size(); ++i)
    if (double len = sum[i].norm(); len > 0) normals[i] = (sum[i] / len).cast<float>();
  return normals;
}

std::vector<double> harmonicFill(const mesh::TriangleMesh& mesh, std::vector<double> values, const std::vector<uint8_t>& known,
                                 std::vector<std::string>* warnings) {
  const std::size_t V = mesh.vertexCount();
  CASTFORGE_ASSERT(values.size() == V && known.size() == V, "harmonicFill: one value and flag per vertex");
  std::vector<int> unknown_index(V, -1);
  int unknowns = 0;
  for (std::size_t i = 0; i < V; ++i)
    if (!known[i]) unknown_index[i] = unknowns++;
  if (unknowns == 0) return values;

  // Unknown regions without any known neighbour have no boundary data: the Laplacian block is
  // singular there. Find them with union-find over unknown-unknown edges.
  mesh::detail::DisjointSets regions(V);
  std::vector<uint8_t> touches_known(V, 0);
  for (const auto& t : mesh.triangles)
    for (int k = 0; k < 3; ++k) {
      uint32_t a = t[k], b = t[(k + 1) % 3];
      if (!known[a] && !known[b]) regions.unite(a, b);
    }
  for (const auto& t : mesh.triangles)
    for (int k = 0; k < 3; ++k) {
      uint32_t a = t[k], b = t[(k + 1) % 3];
      if (!known[a] && known[b]) touches_known[regions.find(a)] = 1;
      if (!known[b] && known[a]) touches_known[regions.find(b)] = 1;
    }
  double known_sum = 0;
  std::size_t known_count = 0;
  for (std::size_t i = 0; i < V; ++i)
    if (known[i]) known_sum += values[i], ++known_count;
  if (known_count == 0) throw InputError("harmonic fill: no vertex has a known value");
  const double known_mean = known_sum / double(known_count);
  std::size_t isolated = 0;
  for (std::size_t i = 0; i < V; ++i)
    if (!known[i] && !touches_known[regions.find(i)]) {
      values[i] = known_mean;
      ++isolated;
    }
  if (isolated && warnings)
    warnings->push_back(std::to_string(isolated) + " vertices lie in regions no view reaches and touch no seen vertex (e.g. a "
                        "separate component); they get the mean temperature");

  // Cotangent weights, clamped at a small positive value so that the system stays an M-matrix
  // (a maximum principle: the fill never leaves the range of its boundary values).
  std::vector<Eigen::Triplet<double>> triplets;
  Eigen::VectorXd rhs = Eigen::VectorXd::Zero(unknowns);
  std::vector<double> diagonal(unknowns, 0.0);
  auto couple = [&](uint32_t a, uint32_t b, double w) {
    const int ia = unknown_index[a];
    if (ia < 0 || !touches_known[regions.find(a)]) return;
    diagonal[ia] += w;
    const int ib = unknown_index[b];
    if (ib >= 0)
      triplets.emplace_back(ia, ib, -w);
    else
      rhs[ia] += w * values[b];
  };
  for (const auto& t : mesh.triangles) {
    for (int k = 0; k < 3; ++k) {
      const Eigen::Vector3d& o = mesh.positions[t[k]];
      const uint32_t a = t[(k + 1) % 3], b = t[(k + 2) % 3];
      const Eigen::Vector3d u = mesh.positions[a] - o, v = mesh.positions[b] - o;
      const double s = u.cross(v).norm();
      const double cot = s > 0 ? u.dot(v) / s : 0.0;
      const double w = std::max(0.5 * cot, 1e-6);
      couple(a, b, w);
      couple(b, a, w);
    }
  }
  for (int i = 0; i < unknowns; ++i) triplets.emplace_back(i, i, diagonal[i] > 0 ? diagonal[i] : 1.0);
  Eigen::SparseMatrix<double> L(unknowns, unknowns);
  L.setFromTriplets(triplets.begin(), triplets.end());
  // Isolated unknowns have identity rows: rhs = their preset value keeps it.
  for (std::size_t i = 0; i < V; ++i)
    if (unknown_index[i] >= 0 && !touches_known[regions.find(i)]) rhs[unknown_index[i]] = values[i];
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> solver(L);
  if (solver.info() != Eigen::Success) throw Error("harmonic fill: factorization of the Laplacian failed");
  Eigen::VectorXd x = solver.solve(rhs);
  if (solver.info() != Eigen::Success) throw Error("harmonic fill: solve failed");
  for (std::size_t i = 0; i < V; ++i)
    if (unknown_index[i] >= 0) values[i] = x[unknown_index[i]];
  return values;
}

MappingResult mapCapture(const mesh::TriangleMesh& mesh, const Capture& capture, const MappingOptions& options) {
  for (const auto* set : {&capture.T, &capture.tau})
    for (const ThermalView& view : *set)
      if (!view.posed)
        throw InputError("view " + view.name + " has no camera pose (only intrinsics and a hint): find it first with castforge capture "
                         "(thermal/camera_registration.h)");
  if (mesh.empty()) throw InputError("thermal mapping: the mesh has no triangles");
  if (capture.T.empty() || capture.tau.empty()) throw InputError("thermal mapping: the capture needs at least one T and one tau view");
  MappingResult result;
  for (const auto* set : {&capture.T, &capture.tau})
    for (const auto& view : *set)
      if (std::size_t nan = view.image.invalidPixels())
        result.warnings.push_back("view " + view.name + ": " + std::to_string(nan) + " pixels (" +
                                  percent(double(nan) / double(view.image.celsius.size())) +
                                  ") have no data (NaN) and are not used");

  std::shared_ptr<gpu::Context> context;
  std::string why;
  if (options.backend != gpu::Backend::Cpu) context = gpu::sharedContext(&why);
  const gpu::Backend backend = gpu::resolveBackend(options.backend, context ? &context->device() : nullptr);
  result.backend = gpu::backendName(backend);
  result.device = backend == gpu::Backend::Gpu ? context->device().name : "native C++ (TBB)";

  auto normals = vertexNormals(mesh);
  const auto areas = vertexAreas(mesh);
  // Scans may come wound inward (a repaired open tube keeps whichever orientation flipped fewer
  // faces): the visibility test needs normals pointing out of the limb, away from its axis.
  {
    const mesh::LimbAxis axis = mesh::limbAxis(mesh);
    double outward = 0;
    for (std::size_t v = 0; v < normals.size(); ++v) {
      Eigen::Vector3d radial = mesh.positions[v] - axis.point;
      radial -= radial.dot(axis.direction) * axis.direction;
      if (double len = radial.norm(); len > 0) outward += areas[v] * normals[v].cast<double>().dot(radial / len);
    }
    if (outward < 0) {
      for (auto& n : normals) n = -n;
      result.warnings.push_back("the scan's faces are wound inward (normals point into the limb); the mapping uses flipped normals");
    }
  }
  reportProgress(options.progress, "thermal mapping", 0.0);
  Timer start;
  ViewAccumulation acc_T, acc_tau;
  if (backend == gpu::Backend::Gpu) {
    ThermalProjection projection(*context, mesh, normals);
    acc_T = projection.run(capture.T, options.projection);
    reportProgress(options.progress, "thermal mapping", 0.4);
    acc_tau = projection.run(capture.tau, options.projection);
  } else {
    acc_T = projectViewsNative({mesh, normals, capture.T}, options.projection);
    reportProgress(options.progress, "thermal mapping", 0.4);
    acc_tau = projectViewsNative({mesh, normals, capture.tau}, options.projection);
  }
  result.projection_ms = start.milliseconds();
  reportProgress(options.progress, "thermal mapping", 0.8);
  start = Timer();
  result.T = blend(mesh, acc_T, capture.T, areas, options, "T", result.warnings);
  result.tau = blend(mesh, acc_tau, capture.tau, areas, options, "tau", result.warnings);
  result.fill_ms = start.milliseconds();
  reportProgress(options.progress, "thermal mapping", 1.0);
  return result;
}

}  // namespace castforge::thermal
