// Energy-driven reassignment (step 2 of the modified Lloyd method) on the 120k-triangle forearm
// sample with 1000 random generators, r = 1.5 mm, lambda = 75 and a non-uniform C: native backend vs
// the Vulkan backend on whatever device is present. Each iteration starts from the geodesic Voronoi
// state (copied outside the timed region) and runs 1 or 3 passes, uploads and downloads included;
// the kernel (colouring, device buffers, pipeline) is built once outside the timed loop.
//
//   build/bench/castforge_bench_reassignment [--benchmark_repetitions=5]
#include "median_reporter.h"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <map>
#include <memory>
#include <random>

#include "gpu/context.h"
#include "pattern/energy_reassignment.h"
#include "pattern/geodesic_voronoi.h"
#include "pattern/hollowed_voronoi.h"
#include "sample/body_part.h"

using namespace castforge;

namespace {

constexpr double kLambda = 75;

struct Scene {
  mesh::TriangleMesh arm;
  std::vector<pattern::GeodesicSource> sources;
  std::vector<double> face_C, face_rho;
  std::unique_ptr<pattern::HollowedVoronoi> hvt;
  pattern::GeodesicField field;
  double hvt_ms = 0;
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
      r.sources.push_back(
          {f, (1 - u - w) * r.arm.positions[t[0]] + u * r.arm.positions[t[1]] + w * r.arm.positions[t[2]]});
    }
    // A smooth sensitivity in [-2.5, 3.5] and the papers' density rho = ((4 - C) / 6)^2, per face.
    for (std::size_t f = 0; f < r.arm.faceCount(); ++f) {
      const auto& t = r.arm.triangles[f];
      const Eigen::Vector3d p = (r.arm.positions[t[0]] + r.arm.positions[t[1]] + r.arm.positions[t[2]]) / 3;
      const double C = 0.5 + 3 * std::sin(p.x() / 7) * std::cos(p.y() / 9 + p.z() / 11);
      r.face_C.push_back(C);
      r.face_rho.push_back((4 - C) / 6 * ((4 - C) / 6));
    }
    const auto start = std::chrono::steady_clock::now();
    r.hvt = std::make_unique<pattern::HollowedVoronoi>(r.arm, 1.5);
    r.hvt_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
    pattern::GeodesicVoronoiSolver solver(r.arm, {.backend = gpu::Backend::Cpu});
    r.field = solver.solvePoints(r.sources);
    return r;
  }();
  return s;
}

struct Facts {
  std::size_t colours = 0, moves = 0;
  double build_ms = 0;
};
std::map<std::string, Facts> facts;  // benchmark name -> what its runs found

void run(benchmark::State& state, gpu::Backend backend, const char* name) {
  const auto& s = scene();
  if (backend == gpu::Backend::Gpu && !gpu::sharedContext()) return state.SkipWithError("no Vulkan device");
  const int passes = int(state.range(0));
  const auto start = std::chrono::steady_clock::now();
  pattern::EnergyReassignment kernel(*s.hvt, s.face_C, s.face_rho, backend);
  Facts& fact = facts[std::string(name) + "/" + std::to_string(passes)];
  fact.build_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  fact.colours = kernel.colourCount();
  const pattern::ReassignmentState initial = kernel.initialState(s.field, s.sources, s.field.face_label);
  pattern::ReassignmentState work = initial;
  fact.moves = kernel.run(s.field, s.sources, kLambda, passes, work);  // warm-up: pipeline, JIT, first touch
  for (auto _ : state) {
    state.PauseTiming();
    work = initial;
    state.ResumeTiming();
    benchmark::DoNotOptimize(kernel.run(s.field, s.sources, kLambda, passes, work));
  }
  state.counters["moves"] = double(fact.moves);
  state.counters["colours"] = double(fact.colours);
}
void reassignNative(benchmark::State& state) { run(state, gpu::Backend::Cpu, "reassignNative"); }
void reassignVulkan(benchmark::State& state) { run(state, gpu::Backend::Gpu, "reassignVulkan"); }

}  // namespace

BENCHMARK(reassignNative)->Arg(1)->Arg(3)->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(2.0);
BENCHMARK(reassignVulkan)->Arg(1)->Arg(3)->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(2.0);

int main(int argc, char** argv) {
  return castforge::bench::runBenchmarks(argc, argv, [](const std::map<std::string, double>& ms) {
    auto ctx = gpu::sharedContext();
    const auto& s = scene();
    std::printf(
        "\nenergy reassignment, %zu-triangle forearm, %zu cells, r = 1.5 mm, lambda = %g "
        "(HollowedVoronoi built in %.0f ms):\n",
        s.arm.faceCount(), s.sources.size(), kLambda, s.hvt_ms);
    for (const char* backend : {"reassignNative", "reassignVulkan"})
      for (int passes : {1, 3}) {
        const std::string name = std::string(backend) + "/" + std::to_string(passes);
        if (!ms.count(name)) continue;
        const Facts& f = facts[name];
        std::printf("  %-14s %s, %d pass%s: %8.1f ms  (%zu moves, %zu colours, kernel built in %.0f ms)\n", backend,
                    backend == std::string("reassignVulkan") && ctx ? ctx->device().name.c_str() : "native C++ (TBB)",
                    passes, passes == 1 ? "" : "es", ms.at(name), f.moves, f.colours, f.build_ms);
      }
    if (ms.count("reassignNative/1") && ms.count("reassignVulkan/1"))
      std::printf("  vulkan / native, 1 pass: %.1f\n", ms.at("reassignVulkan/1") / ms.at("reassignNative/1"));
  });
}
