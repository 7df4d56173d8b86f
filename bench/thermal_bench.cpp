// Thermal mapping of the 120k-triangle forearm sample from 2 x 4 radiometric images of 640 x 480
// (a synthetic capture rendered by ray casting): native backend vs the Vulkan backend on whatever
// device is present, with their ratio. The target: under 1 s with the native backend.
//
//   build/bench/castforge_bench_thermal [--benchmark_repetitions=5]
#include "median_reporter.h"

#include <cstdio>
#include <map>
#include <set>

#include "gpu/context.h"
#include "sample/body_part.h"
#include "thermal/synthetic_capture.h"
#include "thermal/thermal_mapping.h"

using namespace castforge;

namespace {

struct Scene {
  mesh::TriangleMesh arm;
  thermal::Capture capture;
};
const Scene& scene() {
  static const Scene s = [] {
    Scene r;
    r.arm = sample::generateSample(sample::BodyPart::Forearm, {});
    auto fields = thermal::syntheticThermalFields(r.arm, {.part = sample::BodyPart::Forearm, .seed = 1});
    thermal::SyntheticCaptureOptions options;  // 4 views of 640 x 480 for each of T and tau
    r.capture = thermal::renderSyntheticCapture(r.arm, fields, options);
    return r;
  }();
  return s;
}

void run(benchmark::State& state, gpu::Backend backend) {
  const auto& s = scene();
  thermal::MappingOptions options;
  options.backend = backend;
  if (backend == gpu::Backend::Gpu && !gpu::sharedContext()) return state.SkipWithError("no Vulkan device");
  thermal::mapCapture(s.arm, s.capture, options);  // warm-up: pipelines, JIT, first touch
  double projection = 0, fill = 0;
  for (auto _ : state) {
    auto r = thermal::mapCapture(s.arm, s.capture, options);
    projection += r.projection_ms;
    fill += r.fill_ms;
  }
  state.counters["projection_ms"] = projection / double(state.iterations());
  state.counters["fill_ms"] = fill / double(state.iterations());
  state.counters["triangles"] = double(s.arm.faceCount());
}
void mapNative(benchmark::State& state) { run(state, gpu::Backend::Cpu); }

// The synthetic capture itself (ray casting 8 images of 640 x 480): what `castforge sample --thermal` costs.
void renderSyntheticCapture(benchmark::State& state) {
  const auto& s = scene();
  auto fields = thermal::syntheticThermalFields(s.arm, {.part = sample::BodyPart::Forearm, .seed = 1});
  for (auto _ : state) benchmark::DoNotOptimize(thermal::renderSyntheticCapture(s.arm, fields, {}));
}
void mapVulkan(benchmark::State& state) { run(state, gpu::Backend::Gpu); }


}  // namespace

BENCHMARK(mapNative)->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(2.0);
BENCHMARK(mapVulkan)->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(2.0);
BENCHMARK(renderSyntheticCapture)->Unit(benchmark::kMillisecond)->UseRealTime();

int main(int argc, char** argv) {
  return castforge::bench::runBenchmarks(argc, argv, [](const std::map<std::string, double>& ms) {
    if (!ms.count("mapNative") || !ms.count("mapVulkan")) return;
    auto ctx = gpu::sharedContext();
    std::printf("\nthermal mapping, 120k-triangle forearm, 2 x 4 images of 640 x 480:\n");
    std::printf("  native C++ (TBB): %8.1f ms  (target < 1000 ms)\n", ms.at("mapNative"));
    std::printf("  Vulkan (%s): %8.1f ms\n", ctx ? ctx->device().name.c_str() : "none", ms.at("mapVulkan"));
    std::printf("  vulkan / native:  %8.1f\n", ms.at("mapVulkan") / ms.at("mapNative"));
  });
}
