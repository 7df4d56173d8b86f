#include "thermal/thermal_projection.h"

#include <tbb/parallel_for.h>

#include <bit>
#include <cmath>
#include <cstdint>
#include <limits>

#include "core/error.h"
#include "gpu/context.h"
#include "gpu/kernel.h"
#include "shaders/thermal_projection_spv.h"
#include "thermal/depth_raster.h"

namespace castforge::thermal {

namespace {

constexpr uint32_t kWorkgroupSize = 64;

struct ProjectionPush {
  CameraPush camera;
  float distortion[4];  // k1, k2, p1, p2
  float k3;
  uint32_t width, height, vertex_count;
  float tolerance_mm, min_cosine, border_ramp_px, near_mm;
};
static_assert(sizeof(ProjectionPush) == 112);

ProjectionPush projectionPush(const Camera& camera, std::size_t vertex_count, const ProjectionOptions& options) {
  const auto& k = camera.intrinsics;
  ProjectionPush p{};
  p.camera = cameraPush(camera);
  for (int i = 0; i < 4; ++i) p.distortion[i] = float(k.distortion[i]);
  p.k3 = float(k.distortion[4]);
  p.width = uint32_t(k.width);
  p.height = uint32_t(k.height);
  p.vertex_count = uint32_t(vertex_count);
  p.tolerance_mm = float(options.tolerance_mm);
  p.min_cosine = float(options.min_cosine);
  p.border_ramp_px = float(options.border_ramp_px);
  p.near_mm = kNearPlaneMm;
  return p;
}

void validate(const std::vector<ThermalView>& views, const ProjectionOptions& options) {
  for (const auto& view : views) {
    validateCamera(view.camera, "view " + view.name);
    const auto& k = view.camera.intrinsics;
    if (view.image.width != k.width || view.image.height != k.height)
      throw InputError("view " + view.name + ": image is " + std::to_string(view.image.width) + "x" +
                       std::to_string(view.image.height) + " but its camera expects " + std::to_string(k.width) + "x" +
                       std::to_string(k.height));
    if (k.width < 2 || k.height < 2) throw InputError("view " + view.name + ": image smaller than 2x2 pixels");
  }
  if (!(options.tolerance_mm >= 0) || !(options.min_cosine > 0 && options.min_cosine < 1) || !(options.border_ramp_px > 0))
    throw InputError("thermal projection: tolerance_mm must be >= 0, min_cosine in (0, 1) and border_ramp_px > 0");
}

// The shader's per-vertex computation, in the same float operations.
void projectVertex(const ProjectionPush& pc, const float* depth, const float* celsius, const Eigen::Vector3d& position,
                   const Eigen::Vector3f& normal, float& weight, float& weighted) {
  const float px = float(position.x()), py = float(position.y()), pz = float(position.z());
  const auto& r0 = pc.camera.rotation_row0;
  const auto& r1 = pc.camera.rotation_row1;
  const auto& r2 = pc.camera.rotation_row2;
  const float cx = r0[0] * px + r0[1] * py + r0[2] * pz + r0[3];
  const float cy = r1[0] * px + r1[1] * py + r1[2] * pz + r1[3];
  const float cz = r2[0] * px + r2[1] * py + r2[2] * pz + r2[3];
  if (cz <= pc.near_mm) return;
  const float nx = r0[0] * normal.x() + r0[1] * normal.y() + r0[2] * normal.z();
  const float ny = r1[0] * normal.x() + r1[1] * normal.y() + r1[2] * normal.z();
  const float nz = r2[0] * normal.x() + r2[1] * normal.y() + r2[2] * normal.z();
  const float cosine = -(nx * cx + ny * cy + nz * cz) / std::sqrt(cx * cx + cy * cy + cz * cz);
  if (cosine < pc.min_cosine) return;

  const int W = int(pc.width), H = int(pc.height);
  auto sampleDepth = [&](int x, int y) {
    return (x < 0 || y < 0 || x >= W || y >= H) ? std::numeric_limits<float>::infinity() : depth[std::size_t(y) * W + x];
  };
  const float fx = pc.camera.focal[0], fy = pc.camera.focal[1], ccx = pc.camera.focal[2], ccy = pc.camera.focal[3];
  const float ix = fx * cx / cz + ccx, iy = fy * cy / cz + ccy;
  const int x0 = int(std::floor(ix)), y0 = int(std::floor(iy));
  const float d00 = sampleDepth(x0, y0), d10 = sampleDepth(x0 + 1, y0), d01 = sampleDepth(x0, y0 + 1), d11 = sampleDepth(x0 + 1, y0 + 1);
  if (std::isinf(std::max(std::max(d00, d10), std::max(d01, d11)))) return;  // silhouette: see the shader
  const float nearest = std::min(std::min(d00, d10), std::min(d01, d11));
  const float footprint = cz / fx;
  const float tangent = std::sqrt(std::max(1.0f - cosine * cosine, 0.0f)) / cosine;
  if (cz > nearest + pc.tolerance_mm + 2.0f * footprint * tangent) return;

  const float xn = cx / cz, yn = cy / cz;
  const float r2n = xn * xn + yn * yn;
  const float radial = 1.0f + r2n * (pc.distortion[0] + r2n * (pc.distortion[1] + r2n * pc.k3));
  const float xd = xn * radial + 2.0f * pc.distortion[2] * xn * yn + pc.distortion[3] * (r2n + 2.0f * xn * xn);
  const float yd = yn * radial + pc.distortion[2] * (r2n + 2.0f * yn * yn) + 2.0f * pc.distortion[3] * xn * yn;
  const float ux = fx * xd + ccx, uy = fy * yd + ccy;
  const float w_max = float(W) - 1.0f, h_max = float(H) - 1.0f;
  if (!(ux >= 0.0f && uy >= 0.0f && ux <= w_max && uy <= h_max)) return;
  const uint32_t u0 = std::min(uint32_t(ux), pc.width - 2u), v0 = std::min(uint32_t(uy), pc.height - 2u);
  const float ax = ux - float(u0), ay = uy - float(v0);
  const float t00 = celsius[v0 * pc.width + u0], t10 = celsius[v0 * pc.width + u0 + 1];
  const float t01 = celsius[(v0 + 1) * pc.width + u0], t11 = celsius[(v0 + 1) * pc.width + u0 + 1];
  if (std::isnan(t00) || std::isnan(t10) || std::isnan(t01) || std::isnan(t11)) return;
  const float top = t00 + (t10 - t00) * ax, bottom = t01 + (t11 - t01) * ax;  // GLSL mix(a, b, t) = a + (b - a) t
  const float t = top + (bottom - top) * ay;
  const float border = std::min(std::min(ux, w_max - ux), std::min(uy, h_max - uy));
  const float w = cosine * std::clamp(border / pc.border_ramp_px, 0.0f, 1.0f);
  if (w <= 0.0f) return;
  weight += w;
  weighted += w * t;
}

}  // namespace

ViewAccumulation projectViewsNative(const ProjectionInputs& in, const ProjectionOptions& options) {
  validate(in.views, options);
  const std::size_t V = in.mesh.vertexCount();
  CASTFORGE_ASSERT(in.normals.size() == V, "one normal per vertex");
  ViewAccumulation acc{std::vector<float>(V, 0.0f), std::vector<float>(V, 0.0f), {}};
  for (const auto& view : in.views) {
    const DepthMap depth = rasterizeDepth(in.mesh, view.camera);
    const ProjectionPush pc = projectionPush(view.camera, V, options);
    std::vector<float> before = acc.weight;
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, V, 2048), [&](const auto& r) {
      for (std::size_t i = r.begin(); i < r.end(); ++i)
        projectVertex(pc, depth.depth.data(), view.image.celsius.data(), in.mesh.positions[i], in.normals[i], acc.weight[i],
                      acc.weighted_celsius[i]);
    });
    std::size_t seen = 0;
    for (std::size_t i = 0; i < V; ++i) seen += acc.weight[i] > before[i];
    acc.vertices_seen_per_view.push_back(seen);
  }
  return acc;
}

struct ThermalProjection::Impl {
  gpu::Context* context;
  DepthRaster raster;
  gpu::ComputeKernel kernel;
  gpu::DeviceArray<gpu::Float4> normals;
  gpu::DeviceArray<gpu::Float2> accumulated;
  std::vector<std::unique_ptr<gpu::DeviceArray<uint32_t>>> depth;  // one per view, kept between runs
  std::vector<std::unique_ptr<gpu::DeviceArray<float>>> images;
  std::vector<std::unique_ptr<gpu::DeviceArray<gpu::Float2>>> snapshots;  // accumulator after each view
  std::size_t vertex_count;
  double last_gpu_ms = 0;

  Impl(gpu::Context& c, const mesh::TriangleMesh& mesh, const std::vector<Eigen::Vector3f>& n)
      : context(&c),
        raster(c, mesh),
        kernel(c, {.name = "thermal_projection", .spirv = thermal_projection_spv, .bindings = 5,
                   .push_constant_bytes = sizeof(ProjectionPush), .specialization = {kWorkgroupSize}}),
        normals(c, mesh.vertexCount(), "thermal_projection/normals"),
        accumulated(c, mesh.vertexCount(), "thermal_projection/accumulated"),
        vertex_count(mesh.vertexCount()) {
    CASTFORGE_ASSERT(n.size() == mesh.vertexCount(), "one normal per vertex");
    std::vector<gpu::Float4> packed(n.size());
    for (std::size_t i = 0; i < n.size(); ++i) packed[i] = {n[i].x(), n[i].y(), n[i].z(), 0.0f};
    normals.upload(packed);
  }

  template <class T>
  static gpu::DeviceArray<T>& slot(gpu::Context& c, std::vector<std::unique_ptr<gpu::DeviceArray<T>>>& v, std::size_t i,
                                   std::size_t count, const char* name) {
    if (v.size() <= i) v.resize(i + 1);
    if (!v[i] || v[i]->size() < count) v[i] = std::make_unique<gpu::DeviceArray<T>>(c, count, name);
    return *v[i];
  }
};

ThermalProjection::ThermalProjection(gpu::Context& context, const mesh::TriangleMesh& mesh,
                                     const std::vector<Eigen::Vector3f>& normals)
    : impl_(std::make_unique<Impl>(context, mesh, normals)) {}
ThermalProjection::~ThermalProjection() = default;
double ThermalProjection::lastGpuMilliseconds() const { return impl_->last_gpu_ms; }

ViewAccumulation ThermalProjection::run(const std::vector<ThermalView>& views, const ProjectionOptions& options) {
  validate(views, options);
  auto& impl = *impl_;
  const std::size_t V = impl.vertex_count;
  // Upload every view's image first: uploads are synchronous, dispatches then go in one submit.
  for (std::size_t v = 0; v < views.size(); ++v) {
    const auto& k = views[v].camera.intrinsics;
    const std::size_t pixels = std::size_t(k.width) * std::size_t(k.height);
    Impl::slot(*impl.context, impl.images, v, pixels, "thermal_projection/image").upload(views[v].image.celsius);
    Impl::slot(*impl.context, impl.depth, v, pixels, "thermal_projection/depth");
    Impl::slot(*impl.context, impl.snapshots, v, V, "thermal_projection/snapshot");
  }
  gpu::CommandRecorder recorder(*impl.context);
  recorder.fill(impl.accumulated.buffer(), 0);
  // Views are blended one after the other into the same accumulator (the recorder's barriers order
  // them), so a vertex's sum has the same order as the native path's.
  for (std::size_t v = 0; v < views.size(); ++v) {
    impl.raster.record(recorder, views[v].camera, *impl.depth[v]);
    ProjectionPush push = projectionPush(views[v].camera, V, options);
    recorder.dispatchThreads(impl.kernel,
                             {{&impl.raster.positions().buffer()}, {&impl.normals.buffer()}, {&impl.depth[v]->buffer()},
                              {&impl.images[v]->buffer()}, {&impl.accumulated.buffer()}},
                             push, V, "thermal_projection " + views[v].name);
    recorder.copy(impl.accumulated.buffer(), impl.snapshots[v]->buffer(), V * sizeof(gpu::Float2));
  }
  auto submit = recorder.submitAndWait();
  impl.last_gpu_ms = submit.total_gpu_ms;
  auto sums = impl.accumulated.download(0, V);
  ViewAccumulation acc{std::vector<float>(V), std::vector<float>(V), {}};
  for (std::size_t i = 0; i < V; ++i) {
    acc.weight[i] = sums[i].x;
    acc.weighted_celsius[i] = sums[i].y;
  }
  // A vertex is seen by view v when the accumulated weight grew during v.
  std::vector<float> before(V, 0.0f);
  for (std::size_t v = 0; v < views.size(); ++v) {
    auto after = impl.snapshots[v]->download(0, V);
    std::size_t seen = 0;
    for (std::size_t i = 0; i < V; ++i) {
      seen += after[i].x > before[i];
      before[i] = after[i].x;
    }
    acc.vertices_seen_per_view.push_back(seen);
  }
  return acc;
}

}  // namespace castforge::thermal
