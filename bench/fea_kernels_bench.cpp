// The voxel FEA's kernels (engine/fea/stiffness_kernels.h) on a 3 mm cylindrical shell: y = A x on the
// finest level (0.5 mm voxels in a 256^3 box: inner radius 55 mm, 6 voxels thick, 128 mm long, its
// bottom ring clamped) and on a coarse level with per-element matrices (the same shell at 1 mm), one
// block-Jacobi smoothing step, native vs Vulkan on whatever device is present, and a STREAM-style
// triad measured in the same run for the memory bandwidth. Vulkan figures are device-resident (x and
// y stay on the device; one submit per application); native ones read and write host arrays.
//
//   build/bench/castforge_bench_fea_kernels [--benchmark_repetitions=3 --benchmark_report_aggregates_only=true]
//
// GB/s counts each array the kernel touches once (its compulsory traffic; docs/fea-kernels.md), per node:
//   native finest  x 12 + masked copy 12 written + 12 read + neighbour slots 108 + block tables 7 +
//                  corner scales 32 + mask 1 + y 12 = 196 B
//   native coarse  the same without the scales, + the slot matrix rows 2304 B (per slot ~ per node)
//   Vulkan         node record 128 + corner words 32 + node list 4 + x 16 + y 16 = 196 B
//                  (+ 2304 B per element matrix, coarse)
#include "median_reporter.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "fea/hex_element.h"
#include "fea/stiffness_kernels.h"
#include "fea/voxel_grid.h"
#include "gpu/context.h"
#include "gpu/kernel.h"

using namespace castforge;
using namespace castforge::fea;

namespace {

constexpr double kYoungs = 3500, kPoisson = 0.36;
constexpr double kInnerRadius = 55, kThickness = 3, kBox = 128;  // mm

struct Shell {
  HexLevel level;
  std::vector<uint8_t> mask;
  Eigen::Matrix<double, 24, 24> Ke;
  std::vector<float> x, y, b;
};

/// Voxels of edge h whose centre lies between kInnerRadius and kInnerRadius + kThickness from the z
/// axis through the box centre, in (k, j, i) order.
Shell makeShell(double h) {
  Shell s;
  const int n = int(std::lround(kBox / h));
  VoxelGrid grid;
  grid.voxel_size_mm = h;
  grid.origin_mm = Eigen::Vector3d(-kBox / 2, -kBox / 2, 0);
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) {
        const double x = (i + 0.5) * h - kBox / 2, y = (j + 0.5) * h - kBox / 2;
        const double r = std::hypot(x, y);
        if (r >= kInnerRadius && r < kInnerRadius + kThickness) grid.voxels.push_back({i, j, k});
      }
  s.level = buildHexLevel(grid);
  const std::size_t N = s.level.nodeCount();
  s.mask.assign(N, 0);
  for (std::size_t v = 0; v < N; ++v)
    if (s.level.node_coords[v][2] == 0) s.mask[v] = 7;
  s.Ke = kYoungs * h * unitHexStiffness(kPoisson);
  s.x.resize(3 * N);
  s.b.resize(3 * N);
  s.y.resize(3 * N);
  for (std::size_t i = 0; i < 3 * N; ++i) {
    s.x[i] = float(std::sin(0.001 * double(i)));
    s.b[i] = float(std::cos(0.002 * double(i)));
  }
  return s;
}

const Shell& fine() {
  static const Shell s = makeShell(0.5);
  return s;
}
const Shell& coarseShell() {
  static const Shell s = makeShell(1.0);
  return s;
}

/// The coarse level's per-element matrices: E h K_unit scaled by a smooth factor in [0.5, 1.5].
std::vector<float> coarseMatrices(const Shell& s) {
  const std::size_t M = s.level.elementCount();
  std::vector<float> m(576 * M);
  tbb::parallel_for(std::size_t(0), M, [&](std::size_t e) {
    const float f = float(1.0 + 0.5 * std::sin(0.01 * double(e)));
    for (int i = 0; i < 24; ++i)
      for (int j = 0; j < 24; ++j) m[576 * e + 24 * i + j] = f * float(s.Ke(i, j));
  });
  return m;
}

struct Facts {
  double nodes = 0, bytes = 0, gpu_ms = 0;
  std::size_t ranges = 0;
  std::string device;
  double build_ms = 0;  // constructing the kernel object (tables, uploads, pipeline)
};

double msSince(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t).count();
}
std::map<std::string, Facts> facts;

double bytesPerApply(const HexLevel& level, bool coarse, bool vulkan) {
  const double N = double(level.nodeCount()), M = double(level.elementCount());
  if (vulkan) return N * (128 + 32 + 4 + 16 + 16) + (coarse ? M * 2304 : 0);
  return N * (12 + 12 + 12 + 108 + 7 + 1 + 12) + (coarse ? N * 2304 : N * 32);
}

bool haveVulkan(benchmark::State& state) {
  if (gpu::sharedContext()) return true;
  state.SkipWithError("no Vulkan device");
  return false;
}

// ---- triad ----
void BM_Triad(benchmark::State& state) {
  const std::size_t n = std::size_t(1) << 24;  // 3 arrays of 64 MiB
  static std::vector<float> a(n), b(n, 1.0f), c(n, 2.0f);
  const float s = 3.0f;
  for (auto _ : state) {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 1 << 16), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t i = r.begin(); i < r.end(); ++i) a[i] = b[i] + s * c[i];
    });
    benchmark::DoNotOptimize(a.data());
  }
  facts["BM_Triad"] = {double(n), 12.0 * double(n), 0, 0, "native"};
}
BENCHMARK(BM_Triad)->Unit(benchmark::kMillisecond)->UseRealTime();

// ---- y = A x ----
template <bool Coarse>
void BM_ApplyNative(benchmark::State& state) {
  const Shell& s = Coarse ? coarseShell() : fine();
  std::vector<float> matrices = Coarse ? coarseMatrices(s) : std::vector<float>();
  const auto start = std::chrono::steady_clock::now();
  const FeaApplyStiffness op =
      Coarse ? FeaApplyStiffness::coarse(s.level, std::move(matrices), s.mask, {.backend = gpu::Backend::Cpu})
             : FeaApplyStiffness::finest(s.level, s.Ke, s.mask, {.backend = gpu::Backend::Cpu});
  const double build_ms = msSince(start);
  std::vector<float> y(s.x.size());
  op.apply(s.x, y);  // first touch
  for (auto _ : state) {
    op.apply(s.x, y);
    benchmark::DoNotOptimize(y.data());
  }
  facts[Coarse ? "BM_ApplyNative<true>" : "BM_ApplyNative<false>"] = {
      double(s.level.nodeCount()), bytesPerApply(s.level, Coarse, false), 0, 0, "native", build_ms};
}
BENCHMARK_TEMPLATE(BM_ApplyNative, false)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_TEMPLATE(BM_ApplyNative, true)->Unit(benchmark::kMillisecond)->UseRealTime();

template <bool Coarse>
void BM_ApplyVulkan(benchmark::State& state) {
  if (!haveVulkan(state)) return;
  const Shell& s = Coarse ? coarseShell() : fine();
  std::vector<float> matrices = Coarse ? coarseMatrices(s) : std::vector<float>();
  const auto start = std::chrono::steady_clock::now();
  const FeaApplyStiffness op =
      Coarse ? FeaApplyStiffness::coarse(s.level, std::move(matrices), s.mask, {.backend = gpu::Backend::Gpu})
             : FeaApplyStiffness::finest(s.level, s.Ke, s.mask, {.backend = gpu::Backend::Gpu});
  const double build_ms = msSince(start);
  gpu::Context& ctx = op.context();
  DeviceNodalVector x(ctx, s.level.nodeCount(), "x"), y(ctx, s.level.nodeCount(), "y");
  uploadNodal(s.x, x);
  gpu::CommandRecorder rec(ctx);
  op.record(rec, x, y);
  rec.submitAndWait();  // JIT and first touch
  double gpu_ms = 0;
  for (auto _ : state) {
    op.record(rec, x, y);
    gpu_ms += rec.submitAndWait().total_gpu_ms;
  }
  facts[Coarse ? "BM_ApplyVulkan<true>" : "BM_ApplyVulkan<false>"] = {double(s.level.nodeCount()),
                                                                      bytesPerApply(s.level, Coarse, true),
                                                                      gpu_ms / double(state.iterations()),
                                                                      op.dispatchRanges(),
                                                                      ctx.device().name,
                                                                      build_ms};
}
BENCHMARK_TEMPLATE(BM_ApplyVulkan, false)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_TEMPLATE(BM_ApplyVulkan, true)->Unit(benchmark::kMillisecond)->UseRealTime();

// ---- one block-Jacobi step (finest level) ----
void BM_JacobiNative(benchmark::State& state) {
  const Shell& s = fine();
  const FeaApplyStiffness op = FeaApplyStiffness::finest(s.level, s.Ke, s.mask, {.backend = gpu::Backend::Cpu});
  const FeaSmooth smoother(op);
  std::vector<float> x = s.x, p(s.x.size(), 0.0f);
  smoother.step(s.b, x, p, 0.6f, 0.0f);
  for (auto _ : state) smoother.step(s.b, x, p, 0.6f, 0.0f);
  facts["BM_JacobiNative"] = {double(s.level.nodeCount()), 0, 0, 0, "native"};
}
BENCHMARK(BM_JacobiNative)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_JacobiVulkan(benchmark::State& state) {
  if (!haveVulkan(state)) return;
  const Shell& s = fine();
  const FeaApplyStiffness op = FeaApplyStiffness::finest(s.level, s.Ke, s.mask, {.backend = gpu::Backend::Gpu});
  const FeaSmooth smoother(op);
  gpu::Context& ctx = op.context();
  const std::size_t N = s.level.nodeCount();
  DeviceNodalVector b(ctx, N, "b"), x(ctx, N, "x"), p(ctx, N, "p"), r(ctx, N, "r");
  uploadNodal(s.b, b);
  uploadNodal(s.x, x);
  gpu::CommandRecorder rec(ctx);
  smoother.recordStep(rec, b, x, p, r, 0.6f, 0.0f);
  rec.submitAndWait();
  double gpu_ms = 0;
  for (auto _ : state) {
    smoother.recordStep(rec, b, x, p, r, 0.6f, 0.0f);
    gpu_ms += rec.submitAndWait().total_gpu_ms;
  }
  facts["BM_JacobiVulkan"] = {double(N), 0, gpu_ms / double(state.iterations()), op.dispatchRanges(),
                              ctx.device().name};
}
BENCHMARK(BM_JacobiVulkan)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace

int main(int argc, char** argv) {
  return castforge::bench::runBenchmarks(argc, argv, [](const std::map<std::string, double>& ms) {
    const Shell& f = fine();
    const Shell& c = coarseShell();
    std::printf("\nfinest shell: %zu elements, %zu nodes; coarse shell (1 mm): %zu elements, %zu nodes\n",
                f.level.elementCount(), f.level.nodeCount(), c.level.elementCount(), c.level.nodeCount());
    std::printf("%-24s %10s %12s %10s %10s %10s  %s\n", "benchmark", "ms", "Mnodes/s", "GB/s", "GPU ms", "build ms",
                "device");
    for (const auto& [name, t] : ms) {
      const auto it = facts.find(name);
      if (it == facts.end()) continue;
      const Facts& x = it->second;
      const double gbs = x.bytes / (t * 1e-3) * 1e-9;
      std::printf("%-24s %10.2f %12.2f %10.2f %10.2f %10.1f  %s%s\n", name.c_str(), t,
                  name == "BM_Triad" ? 0.0 : x.nodes / (t * 1e-3) * 1e-6, x.bytes > 0 ? gbs : 0.0, x.gpu_ms, x.build_ms,
                  x.device.c_str(), x.ranges > 1 ? (" (" + std::to_string(x.ranges) + " node ranges)").c_str() : "");
    }
  });
}
