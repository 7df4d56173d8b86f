// The Vulkan backend of the projective solver's local step: shaders/linkage_projection.comp, one
// thread per shape constraint. The constraints stay on the device for the object's life; each call
// uploads the positions (relative to the first call's centroid, so float keeps ~1e-5 mm).

#include <optional>

#include "gpu/buffer.h"
#include "gpu/context.h"
#include "gpu/kernel.h"
#include "gpu/types.h"
#include "inner/detail/linkage_projection_backend.h"
#include "shaders/linkage_projection_spv.h"

namespace castforge::inner::detail {

namespace {
constexpr uint32_t kWorkgroupSize = 64;
struct Push {
  uint32_t constraint_count;
};
static_assert(sizeof(Push) == 4);
}  // namespace

struct LinkageProjectionVulkan::Impl {
  gpu::Context* context;
  gpu::ComputeKernel kernel;
  std::size_t count;
  gpu::DeviceArray<gpu::UInt4> constraints;
  gpu::DeviceArray<float> rest;
  gpu::DeviceArray<gpu::Float4> projected;
  std::optional<gpu::DeviceArray<gpu::Float4>> positions;
  std::optional<Eigen::Vector3d> origin;

  Impl(gpu::Context& c, const std::vector<ShapeConstraint>& shapes)
      : context(&c),
        kernel(c, {.name = "linkage_projection", .spirv = linkage_projection_spv, .bindings = 4,
                   .push_constant_bytes = sizeof(Push), .specialization = {kWorkgroupSize}}),
        count(shapes.size()),
        constraints(c, std::max<std::size_t>(shapes.size(), 1), "linkage_projection/constraints"),
        rest(c, std::max<std::size_t>(shapes.size(), 1), "linkage_projection/rest"),
        projected(c, std::max<std::size_t>(3 * shapes.size(), 1), "linkage_projection/projected") {
    std::vector<gpu::UInt4> values(std::max<std::size_t>(shapes.size(), 1));
    std::vector<float> rests(values.size(), 0.0f);
    for (std::size_t i = 0; i < shapes.size(); ++i) {
      const ShapeConstraint& s = shapes[i];
      values[i] = {uint32_t(s.kind), s.points[0], s.points[1], s.kind == ShapeKind::Edge ? s.points[1] : s.points[2]};
      rests[i] = float(s.rest);
    }
    constraints.upload(values);
    rest.upload(rests);
  }
};

LinkageProjectionVulkan::LinkageProjectionVulkan(gpu::Context& context, const std::vector<ShapeConstraint>& constraints)
    : impl_(std::make_unique<Impl>(context, constraints)) {}
LinkageProjectionVulkan::~LinkageProjectionVulkan() = default;

double LinkageProjectionVulkan::project(std::span<const Eigen::Vector3d> x, std::vector<std::array<Eigen::Vector3d, 3>>& out) {
  auto& m = *impl_;
  out.assign(m.count, {Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()});
  if (m.count == 0 || x.empty()) return 0;
  if (!m.origin) {
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    for (const auto& p : x) sum += p;
    m.origin = sum / double(x.size());
  }
  std::vector<gpu::Float4> values(x.size());
  for (std::size_t i = 0; i < x.size(); ++i) {
    const Eigen::Vector3d p = x[i] - *m.origin;
    values[i] = {float(p.x()), float(p.y()), float(p.z()), 0.0f};
  }
  if (!m.positions || m.positions->size() < values.size()) m.positions.emplace(*m.context, values.size(), "linkage_projection/positions");
  m.positions->upload(values);
  gpu::CommandRecorder rec(*m.context);
  rec.dispatchThreads(m.kernel, {{&m.constraints.buffer()}, {&m.rest.buffer()}, {&m.positions->buffer()}, {&m.projected.buffer()}},
                      Push{uint32_t(m.count)}, m.count, "linkage_projection");
  const double gpu_ms = rec.submitAndWait().total_gpu_ms;
  const std::vector<gpu::Float4> result = m.projected.download(0, 3 * m.count);
  for (std::size_t c = 0; c < m.count; ++c)
    for (int k = 0; k < 3; ++k) {
      const gpu::Float4& q = result[3 * c + k];
      out[c][k] = {q.x, q.y, q.z};
    }
  return gpu_ms;
}

}  // namespace castforge::inner::detail
