// Benchmarks of the runtime's generic primitives on both backends: the Vulkan kernel on whatever
// device is present (lavapipe here) and the native C++ (TBB) reference, on 1M and 10M elements.
// After Google Benchmark's own table it prints, per primitive and size, both times and their ratio.
//
//   build/bench/castforge_bench_primitives [--benchmark_repetitions=5]
#include "median_reporter.h"

#include <cstdio>
#include <map>
#include <set>
#include <random>

#include "gpu/context.h"
#include "gpu/exclusive_scan.h"
#include "gpu/segmented_reduction.h"

using namespace castforge::gpu;

namespace {

std::shared_ptr<Context> context() {
  static auto c = sharedContext();
  return c;
}

std::vector<uint32_t> randomUints(std::size_t n, uint32_t bound) {
  std::mt19937_64 rng(n);
  std::vector<uint32_t> v(n);
  for (auto& x : v) x = uint32_t(rng() % bound);
  return v;
}

struct ReductionInput {
  std::vector<uint32_t> labels;
  std::vector<Float4> values;
};
ReductionInput reductionInput(std::size_t n) {
  std::mt19937_64 rng(n);
  ReductionInput in{std::vector<uint32_t>(n), std::vector<Float4>(n)};
  uint32_t label = 0;
  for (std::size_t i = 0; i < n; ++i) {
    if (rng() % 128 == 0) label = uint32_t(rng() % 1000);  // ~1000 cells, runs of ~128 faces
    in.labels[i] = label;
    float a = float(rng() % 1000) / 1000.0f;
    in.values[i] = {a * 100.0f, a * 50.0f, a * 200.0f, a};
  }
  return in;
}

void scanNative(benchmark::State& state) {
  auto in = randomUints(state.range(0), 16);
  std::vector<uint32_t> out(in.size());
  for (auto _ : state) benchmark::DoNotOptimize(ExclusiveScan::cpu(in, out));
  state.SetItemsProcessed(state.iterations() * state.range(0));
}

void scanVulkan(benchmark::State& state) {
  auto ctx = context();
  if (!ctx) return state.SkipWithError("no Vulkan device");
  auto in = randomUints(state.range(0), 16);
  DeviceArray<uint32_t> data(*ctx, in.size(), "data");
  ExclusiveScan scan(*ctx);
  data.upload(in);
  scan.run(data, in.size());  // warm-up: the first dispatch of a pipeline pays the JIT
  for (auto _ : state) {
    state.PauseTiming();
    data.upload(in);
    state.ResumeTiming();
    benchmark::DoNotOptimize(scan.run(data, in.size()));
  }
  state.SetItemsProcessed(state.iterations() * state.range(0));
}

void reduceNative(benchmark::State& state) {
  auto in = reductionInput(state.range(0));
  for (auto _ : state) benchmark::DoNotOptimize(SegmentedReduction::cpu(in.labels, in.values, 1000));
  state.SetItemsProcessed(state.iterations() * state.range(0));
}

void reduceVulkan(benchmark::State& state) {
  auto ctx = context();
  if (!ctx) return state.SkipWithError("no Vulkan device");
  auto in = reductionInput(state.range(0));
  DeviceArray<uint32_t> labels(*ctx, in.labels.size(), "labels");
  DeviceArray<Float4> values(*ctx, in.values.size(), "values");
  labels.upload(in.labels);
  values.upload(in.values);
  SegmentedReduction reduce(*ctx);
  reduce.run(labels, values, in.labels.size(), 1000);  // warm-up
  for (auto _ : state) benchmark::DoNotOptimize(reduce.run(labels, values, in.labels.size(), 1000));
  state.SetItemsProcessed(state.iterations() * state.range(0));
}


}  // namespace

BENCHMARK(scanNative)->Arg(1'000'000)->Arg(10'000'000)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(scanVulkan)->Arg(1'000'000)->Arg(10'000'000)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(reduceNative)->Arg(1'000'000)->Arg(10'000'000)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(reduceVulkan)->Arg(1'000'000)->Arg(10'000'000)->Unit(benchmark::kMillisecond)->UseRealTime();

int main(int argc, char** argv) {
  // Every benchmark here is registered in milliseconds.
  return castforge::bench::runBenchmarks(argc, argv, [](const std::map<std::string, double>& ms) {
    std::printf("\n%-18s %10s %12s %12s %14s\n", "primitive", "elements", "vulkan_ms", "native_ms", "vulkan/native");
    for (const char* primitive : {"scan", "reduce"})
      for (const char* n : {"1000000", "10000000"}) {
        auto v = ms.find(std::string(primitive) + "Vulkan/" + n);
        auto c = ms.find(std::string(primitive) + "Native/" + n);
        if (v == ms.end() || c == ms.end()) continue;
        std::printf("%-18s %10s %12.2f %12.2f %14.1f\n", std::string(primitive) == "scan" ? "exclusive_scan" : "segmented_reduce", n,
                    v->second, c->second, v->second / c->second);
      }
    auto ctx = context();
    std::printf("vulkan device: %s\n", ctx ? ctx->device().name.c_str() : "none");
  });
}
