#include "thermal/depth_raster.h"

#include <tbb/parallel_for.h>

#include <atomic>
#include <bit>
#include <cmath>
#include <cstdint>

#include "core/error.h"
#include "gpu/context.h"
#include "gpu/kernel.h"
#include "shaders/depth_raster_spv.h"

namespace castforge::thermal {

namespace {

constexpr uint32_t kWorkgroupSize = 64;
constexpr uint32_t kInfinityBits = 0x7F800000u;

struct RasterPush {
  CameraPush camera;
  uint32_t width, height, face_count;
  float near_mm;
};
static_assert(sizeof(RasterPush) == 80);

struct Vec2f {
  float x, y;
};

inline float edgeFunction(Vec2f a, Vec2f b, Vec2f p) { return (b.x - a.x) * (p.y - a.y) - (b.y - a.y) * (p.x - a.x); }

void atomicMin64(uint64_t& slot, uint64_t value) {
  std::atomic_ref<uint64_t> ref(slot);
  uint64_t current = ref.load(std::memory_order_relaxed);
  while (value < current && !ref.compare_exchange_weak(current, value, std::memory_order_relaxed)) {
  }
}

}  // namespace

CameraPush cameraPush(const Camera& camera) {
  CameraPush p{};
  for (int c = 0; c < 3; ++c) {
    p.rotation_row0[c] = float(camera.rotation(0, c));
    p.rotation_row1[c] = float(camera.rotation(1, c));
    p.rotation_row2[c] = float(camera.rotation(2, c));
  }
  p.rotation_row0[3] = float(camera.translation.x());
  p.rotation_row1[3] = float(camera.translation.y());
  p.rotation_row2[3] = float(camera.translation.z());
  const auto& k = camera.intrinsics;
  p.focal[0] = float(k.fx);
  p.focal[1] = float(k.fy);
  p.focal[2] = float(k.cx);
  p.focal[3] = float(k.cy);
  return p;
}

DepthMap rasterizeDepth(const mesh::TriangleMesh& mesh, const Camera& camera, bool with_faces) {
  validateCamera(camera, "depth raster: camera " + camera.name);
  const int width = camera.intrinsics.width, height = camera.intrinsics.height;
  const CameraPush cp = cameraPush(camera);
  // The same float arithmetic as the shader, so both backends draw the same pixels (up to rounding).
  const std::size_t V = mesh.vertexCount();
  std::vector<float> cz(V);
  std::vector<Vec2f> screen(V);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, V, 4096), [&](const auto& r) {
    for (std::size_t i = r.begin(); i < r.end(); ++i) {
      const float px = float(mesh.positions[i].x()), py = float(mesh.positions[i].y()), pz = float(mesh.positions[i].z());
      const float x = cp.rotation_row0[0] * px + cp.rotation_row0[1] * py + cp.rotation_row0[2] * pz + cp.rotation_row0[3];
      const float y = cp.rotation_row1[0] * px + cp.rotation_row1[1] * py + cp.rotation_row1[2] * pz + cp.rotation_row1[3];
      const float z = cp.rotation_row2[0] * px + cp.rotation_row2[1] * py + cp.rotation_row2[2] * pz + cp.rotation_row2[3];
      cz[i] = z;
      screen[i] = {cp.focal[0] * x / z + cp.focal[2], cp.focal[1] * y / z + cp.focal[3]};
    }
  });
  // Key = depth bits (high) | face (low): the minimum is the nearest depth, ties to the lower face,
  // whatever order the threads run in.
  std::vector<uint64_t> keys(std::size_t(width) * std::size_t(height), ~uint64_t(0));
  const std::size_t F = mesh.faceCount();
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, F, 512), [&](const auto& r) {
    for (std::size_t f = r.begin(); f < r.end(); ++f) {
      const auto& t = mesh.triangles[f];
      const float z0 = cz[t[0]], z1 = cz[t[1]], z2 = cz[t[2]];
      if (z0 <= kNearPlaneMm || z1 <= kNearPlaneMm || z2 <= kNearPlaneMm) continue;
      const Vec2f s0 = screen[t[0]], s1 = screen[t[1]], s2 = screen[t[2]];
      const float area = edgeFunction(s0, s1, s2);
      if (area == 0.0f) continue;
      const float lo_x = std::max(std::ceil(std::min({s0.x, s1.x, s2.x})), 0.0f);
      const float lo_y = std::max(std::ceil(std::min({s0.y, s1.y, s2.y})), 0.0f);
      const float hi_x = std::min(std::floor(std::max({s0.x, s1.x, s2.x})), float(width) - 1.0f);
      const float hi_y = std::min(std::floor(std::max({s0.y, s1.y, s2.y})), float(height) - 1.0f);
      const float inv_area = 1.0f / area;
      const float iz0 = 1.0f / z0, iz1 = 1.0f / z1, iz2 = 1.0f / z2;
      for (float y = lo_y; y <= hi_y; y += 1.0f)
        for (float x = lo_x; x <= hi_x; x += 1.0f) {
          const Vec2f p{x, y};
          const float b0 = edgeFunction(s1, s2, p) * inv_area;
          const float b1 = edgeFunction(s2, s0, p) * inv_area;
          const float b2 = edgeFunction(s0, s1, p) * inv_area;
          if (b0 < 0.0f || b1 < 0.0f || b2 < 0.0f) continue;
          const float z = 1.0f / (b0 * iz0 + b1 * iz1 + b2 * iz2);
          atomicMin64(keys[std::size_t(y) * std::size_t(width) + std::size_t(x)],
                      (uint64_t(std::bit_cast<uint32_t>(z)) << 32) | uint64_t(f));
        }
    }
  });
  DepthMap map;
  map.width = width;
  map.height = height;
  map.depth.resize(keys.size());
  if (with_faces) map.face.resize(keys.size());
  for (std::size_t i = 0; i < keys.size(); ++i) {
    const bool empty = keys[i] == ~uint64_t(0);
    map.depth[i] = empty ? std::numeric_limits<float>::infinity() : std::bit_cast<float>(uint32_t(keys[i] >> 32));
    if (with_faces) map.face[i] = empty ? kNoFace : uint32_t(keys[i] & 0xFFFFFFFFu);
  }
  return map;
}

struct DepthRaster::Impl {
  gpu::Context* context;
  gpu::ComputeKernel kernel;
  gpu::DeviceArray<gpu::Float4> positions;
  gpu::DeviceArray<uint32_t> triangles;
  std::size_t face_count;
  Impl(gpu::Context& c, const mesh::TriangleMesh& mesh)
      : context(&c),
        kernel(c, {.name = "depth_raster", .spirv = depth_raster_spv, .bindings = 3, .push_constant_bytes = sizeof(RasterPush),
                   .specialization = {kWorkgroupSize}}),
        positions(c, mesh.vertexCount(), "depth_raster/positions"),
        triangles(c, mesh.faceCount() * 3, "depth_raster/triangles"),
        face_count(mesh.faceCount()) {
    std::vector<gpu::Float4> p(mesh.vertexCount());
    for (std::size_t i = 0; i < p.size(); ++i)
      p[i] = {float(mesh.positions[i].x()), float(mesh.positions[i].y()), float(mesh.positions[i].z()), 1.0f};
    positions.upload(p);
    std::vector<uint32_t> t(mesh.faceCount() * 3);
    for (std::size_t f = 0; f < mesh.faceCount(); ++f)
      for (int k = 0; k < 3; ++k) t[3 * f + k] = mesh.triangles[f][k];
    triangles.upload(t);
  }
};

DepthRaster::DepthRaster(gpu::Context& context, const mesh::TriangleMesh& mesh) : impl_(std::make_unique<Impl>(context, mesh)) {
  if (mesh.empty()) throw InputError("depth raster: the mesh has no triangles");
}
DepthRaster::~DepthRaster() = default;
const gpu::DeviceArray<gpu::Float4>& DepthRaster::positions() const { return impl_->positions; }

void DepthRaster::record(gpu::CommandRecorder& recorder, const Camera& camera, gpu::DeviceArray<uint32_t>& depth_bits) {
  validateCamera(camera, "depth raster: camera " + camera.name);
  const auto& k = camera.intrinsics;
  if (depth_bits.size() < std::size_t(k.width) * std::size_t(k.height))
    throw Error("depth raster: depth buffer smaller than the camera's image");
  recorder.fill(depth_bits.buffer(), kInfinityBits, 0, std::size_t(k.width) * std::size_t(k.height) * 4);
  RasterPush push{cameraPush(camera), uint32_t(k.width), uint32_t(k.height), uint32_t(impl_->face_count), kNearPlaneMm};
  recorder.dispatchThreads(impl_->kernel, {{&impl_->positions.buffer()}, {&impl_->triangles.buffer()}, {&depth_bits.buffer()}},
                           push, impl_->face_count, "depth_raster " + camera.name);
}

DepthMap DepthRaster::run(const Camera& camera) {
  const auto& k = camera.intrinsics;
  gpu::DeviceArray<uint32_t> bits(*impl_->context, std::size_t(k.width) * std::size_t(k.height), "depth_raster/depth");
  gpu::CommandRecorder recorder(*impl_->context);
  record(recorder, camera, bits);
  recorder.submitAndWait();
  DepthMap map;
  map.width = k.width;
  map.height = k.height;
  auto raw = bits.download();
  map.depth.resize(raw.size());
  for (std::size_t i = 0; i < raw.size(); ++i) map.depth[i] = std::bit_cast<float>(raw[i]);
  return map;
}

}  // namespace castforge::thermal
