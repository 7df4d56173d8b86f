// The Vulkan backend of outer/restricted_voronoi.h: shaders/restricted_voronoi.comp, one thread per
// (triangle, candidate site) pair. The triangles' corners stay on the device for the object's life;
// the sites and candidate lists of each call are uploaded into buffers that grow as needed.

#include <optional>

#include "gpu/buffer.h"
#include "gpu/context.h"
#include "gpu/kernel.h"
#include "gpu/types.h"
#include "outer/detail/restricted_voronoi_backend.h"
#include "shaders/restricted_voronoi_spv.h"

namespace castforge::outer::detail {

namespace {
constexpr uint32_t kWorkgroupSize = 64;
struct Push {
  uint32_t pair_count;
};
static_assert(sizeof(Push) == 4);

template <class T>
void uploadGrowing(gpu::Context& context, std::optional<gpu::DeviceArray<T>>& array, const std::vector<T>& values,
                   const char* name) {
  if (!array || array->size() < values.size()) array.emplace(context, std::max<std::size_t>(values.size(), 1), name);
  array->upload(values);
}
}  // namespace

struct RvdVulkan::Impl {
  gpu::Context* context;
  gpu::ComputeKernel kernel;
  gpu::DeviceArray<gpu::Float4> corners;
  std::optional<gpu::DeviceArray<uint32_t>> pair_face, offsets, pair_site;
  std::optional<gpu::DeviceArray<gpu::Float4>> sites, pieces;

  Impl(gpu::Context& c, const mesh::TriangleMesh& surface, std::span<const double> density)
      : context(&c),
        kernel(c, {.name = "restricted_voronoi", .spirv = restricted_voronoi_spv, .bindings = 6,
                   .push_constant_bytes = sizeof(Push), .specialization = {kWorkgroupSize}}),
        corners(c, std::max<std::size_t>(3 * surface.faceCount(), 1), "restricted_voronoi/corners") {
    std::vector<gpu::Float4> values(3 * surface.faceCount());
    for (std::size_t f = 0; f < surface.faceCount(); ++f)
      for (int k = 0; k < 3; ++k) {
        const uint32_t v = surface.triangles[f][k];
        const auto& p = surface.positions[v];
        values[3 * f + k] = {float(p.x()), float(p.y()), float(p.z()), float(density[v])};
      }
    corners.upload(values);
  }
};

RvdVulkan::RvdVulkan(gpu::Context& context, const mesh::TriangleMesh& surface, std::span<const double> density)
    : impl_(std::make_unique<Impl>(context, surface, density)) {}
RvdVulkan::~RvdVulkan() = default;

double RvdVulkan::integrate(std::span<const Eigen::Vector3d> sites, const Candidates& candidates,
                            std::vector<PieceIntegrals>& out) {
  auto& m = *impl_;
  const std::size_t pairs = candidates.sites.size();
  out.assign(pairs, PieceIntegrals{});
  if (pairs == 0) return 0;
  std::vector<uint32_t> pair_face(pairs);
  for (std::size_t f = 0; f + 1 < candidates.offsets.size(); ++f)
    for (uint32_t p = candidates.offsets[f]; p < candidates.offsets[f + 1]; ++p) pair_face[p] = uint32_t(f);
  std::vector<gpu::Float4> site_values(sites.size());
  for (std::size_t i = 0; i < sites.size(); ++i)
    site_values[i] = {float(sites[i].x()), float(sites[i].y()), float(sites[i].z()), 0.0f};
  uploadGrowing(*m.context, m.pair_face, pair_face, "restricted_voronoi/pair_face");
  uploadGrowing(*m.context, m.offsets, candidates.offsets, "restricted_voronoi/offsets");
  uploadGrowing(*m.context, m.pair_site, candidates.sites, "restricted_voronoi/pair_site");
  uploadGrowing(*m.context, m.sites, site_values, "restricted_voronoi/sites");
  if (!m.pieces || m.pieces->size() < 2 * pairs) m.pieces.emplace(*m.context, 2 * pairs, "restricted_voronoi/pieces");
  gpu::CommandRecorder rec(*m.context);
  rec.dispatchThreads(m.kernel,
                      {{&m.corners.buffer()}, {&m.pair_face->buffer()}, {&m.offsets->buffer()}, {&m.pair_site->buffer()},
                       {&m.sites->buffer()}, {&m.pieces->buffer()}},
                      Push{uint32_t(pairs)}, pairs, "restricted_voronoi");
  const double gpu_ms = rec.submitAndWait().total_gpu_ms;
  const std::vector<gpu::Float4> pieces = m.pieces->download(0, 2 * pairs);
  for (std::size_t p = 0; p < pairs; ++p) {
    const gpu::Float4& a = pieces[2 * p];
    const gpu::Float4& b = pieces[2 * p + 1];
    out[p].area = a.x;
    out[p].mass = a.y;
    out[p].moment = {a.z, a.w, b.x};
    out[p].energy = b.y;
  }
  return gpu_ms;
}

}  // namespace castforge::outer::detail
