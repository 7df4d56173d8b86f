// Geodesic Voronoi solve (multi-source FIM, best two labels per vertex, face labels) on the
// 120k-triangle forearm sample with 1000 random point sources, as one Lloyd iteration of the pattern
// stage runs it: native backend vs the Vulkan backend on whatever device is present, with their
// ratio. The solver (topology, device buffers, pipelines) is built once outside the timed loop.
//
//   build/bench/castforge_bench_geodesic [--benchmark_repetitions=5]
#include "median_reporter.h"

#include <cstdio>
#include <map>
#include <random>
#include <set>

#include "gpu/context.h"
#include "pattern/geodesic_voronoi.h"
#include "sample/body_part.h"

using namespace castforge;

namespace {

struct Scene {
  mesh::TriangleMesh arm;
  std::vector<pattern::GeodesicSource> sources;
};
const Scene& scene() {
  static const Scene s = [] {
    Scene r;
    r.arm = sample::generateSample(sample::BodyPart::Forearm, {});
    std::mt19937_64 rng(1);
    std::uniform_int_distribution<uint32_t> pick(0, uint32_t(r.arm.faceCount() - 1));
    std::uniform_real_distribution<double> unit(0, 1);
    for (int i = 0; i < 1000; ++i) {
      const uint32_t f = pick(rng);
      double u = unit(rng), w = unit(rng);
      if (u + w > 1) u = 1 - u, w = 1 - w;
      const auto& t = r.arm.triangles[f];
      r.sources.push_back({f, (1 - u - w) * r.arm.positions[t[0]] + u * r.arm.positions[t[1]] + w * r.arm.positions[t[2]]});
    }
    return r;
  }();
  return s;
}

std::map<std::string, int> sweeps_of;  // benchmark name -> FIM sweeps of its solve

void run(benchmark::State& state, gpu::Backend backend, const char* name) {
  const auto& s = scene();
  if (backend == gpu::Backend::Gpu && !gpu::sharedContext()) return state.SkipWithError("no Vulkan device");
  pattern::GeodesicVoronoiOptions options;
  options.backend = backend;
  pattern::GeodesicVoronoiSolver solver(s.arm, options);
  int sweeps = solver.solvePoints(s.sources).sweeps;  // warm-up: pipelines, JIT, first touch
  for (auto _ : state) {
    auto field = solver.solvePoints(s.sources);
    sweeps = field.sweeps;
    benchmark::DoNotOptimize(field.face_label.data());
  }
  sweeps_of[name] = sweeps;
  state.counters["sweeps"] = sweeps;
  state.counters["triangles"] = double(s.arm.faceCount());
  state.counters["sources"] = double(s.sources.size());
}
void solveNative(benchmark::State& state) { run(state, gpu::Backend::Cpu, "solveNative"); }
void solveVulkan(benchmark::State& state) { run(state, gpu::Backend::Gpu, "solveVulkan"); }


}  // namespace

BENCHMARK(solveNative)->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(2.0);
BENCHMARK(solveVulkan)->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(2.0);

int main(int argc, char** argv) {
  return castforge::bench::runBenchmarks(argc, argv, [](const std::map<std::string, double>& ms) {
    if (!ms.count("solveNative") || !ms.count("solveVulkan")) return;
    auto ctx = gpu::sharedContext();
    const auto& s = scene();
    std::printf("\ngeodesic Voronoi, %zu-triangle forearm, %zu point sources:\n", s.arm.faceCount(), s.sources.size());
    std::printf("  native C++ (TBB): %8.1f ms  (%d sweeps)\n", ms.at("solveNative"), sweeps_of["solveNative"]);
    std::printf("  Vulkan (%s): %8.1f ms  (%d sweeps)\n", ctx ? ctx->device().name.c_str() : "none", ms.at("solveVulkan"),
                sweeps_of["solveVulkan"]);
    std::printf("  vulkan / native:  %8.1f\n", ms.at("solveVulkan") / ms.at("solveNative"));
  });
}
