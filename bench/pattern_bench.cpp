// The pattern stage's Must-show figure: the modified Lloyd method on the 120k-triangle forearm
// sample (synthetic thermal fields, seed 1, C by Eq. 2 with alpha = 0.7), n = 1000 cells, r = 1.5 mm,
// lambda = 75, to convergence, with the native backend and with the Vulkan backend on whatever
// device is present (lavapipe here); prints both wall times, their ratio, iterations and seconds
// per Lloyd iteration. Each run builds its optimizer from scratch, as `castforge pattern` does.
//
//   build/bench/castforge_bench_pattern [--benchmark_repetitions=3]
#include "median_reporter.h"

#include <cstdio>
#include <cstdlib>
#include <map>

#include "gpu/context.h"
#include "pattern/hollowed_voronoi.h"
#include "sample/body_part.h"
#include "thermal/sensitivity.h"
#include "thermal/synthetic_capture.h"

using namespace castforge;

namespace {

struct Scene {
  mesh::TriangleMesh arm;
  std::vector<double> C, rho;
};
const Scene& scene() {
  static const Scene s = [] {
    Scene r;
    r.arm = sample::generateSample(sample::BodyPart::Forearm, {});
    thermal::SyntheticFieldOptions fields_options;
    fields_options.seed = 1;
    const auto fields = thermal::syntheticThermalFields(r.arm, fields_options);
    r.C = thermal::computeSensitivity(r.arm, fields.T, fields.tau, thermal::alphaForBodyPart("forearm")).C;
    r.rho.assign(r.arm.vertexCount(), 1.0);  // the thermal-comfort paper's uniform density
    return r;
  }();
  return s;
}

std::map<std::string, pattern::PatternResult> result_of;  // benchmark name -> its last result

void run(benchmark::State& state, gpu::Backend backend, const char* name) {
  const auto& s = scene();
  if (backend == gpu::Backend::Gpu && !gpu::sharedContext()) return state.SkipWithError("no Vulkan device");
  pattern::PatternOptions options;  // n = 1000, r = 1.5 mm, lambda = 75
  options.backend = backend;
  for (auto _ : state) {
    auto result = pattern::optimizePattern(s.arm, s.C, s.rho, options);
    benchmark::DoNotOptimize(result.tessellation.face_cell.data());
    result_of[name] = std::move(result);
  }
  const auto& r = result_of[name];
  state.counters["iterations"] = r.iterations;
  state.counters["cells_end"] = double(r.cells_end);
  state.counters["coverage"] = r.energies.coveredFraction();
}
void optimizeNative(benchmark::State& state) { run(state, gpu::Backend::Cpu, "optimizeNative"); }
void optimizeVulkan(benchmark::State& state) { run(state, gpu::Backend::Gpu, "optimizeVulkan"); }

}  // namespace

BENCHMARK(optimizeNative)->Unit(benchmark::kSecond)->UseRealTime()->Iterations(1)->Repetitions(3);
BENCHMARK(optimizeVulkan)->Unit(benchmark::kSecond)->UseRealTime()->Iterations(1)->Repetitions(1);

int main(int argc, char** argv) {
  return castforge::bench::runBenchmarks(argc, argv, [](const std::map<std::string, double>& s) {
    auto ctx = gpu::sharedContext();
    const auto& sc = scene();
    std::printf("\npattern optimization, %zu-triangle forearm, n = 1000, r = 1.5 mm, lambda = 75:\n", sc.arm.faceCount());
    for (const char* name : {"optimizeNative", "optimizeVulkan"}) {
      if (!s.count(name) || !result_of.count(name)) continue;
      const auto& r = result_of[name];
      std::printf("  %-34s %7.2f s  %3d iterations (%s), %.3f s/iteration, cells %zu -> %zu, A(P)/A(M) %.4f, E_T %.6g\n",
                  std::string(name) == "optimizeNative" ? "native C++ (TBB):" : ("Vulkan (" + (ctx ? ctx->device().name : std::string("none")) + "):").c_str(),
                  s.at(name), r.iterations, r.stop_reason.c_str(), s.at(name) / std::max(1, r.iterations), r.cells_start,
                  r.cells_end, r.energies.coveredFraction(), r.energies.E_T);
      if (std::getenv("CASTFORGE_BENCH_HISTORY"))
        for (const auto& h : r.history)
          std::printf("      iteration %3d: %zu cells, A(P)/A(M) %.4f, E %.8g, max move %.3f mm, %zu faces moved, %zu cells removed\n",
                      h.iteration, h.cells, h.energies.coveredFraction(), h.energies.E, h.max_move_mm, h.reassigned_faces,
                      h.removed_cells);
      std::printf("      stages: membership %.0f ms, reassignment %.0f ms (single-triangle moves %.0f ms), centroids %.0f ms, "
                  "removal %.0f ms\n",
                  r.membership_ms, r.reassignment_ms, r.single_moves_ms, r.centroid_ms, r.removal_ms);
    }
    if (s.count("optimizeNative") && s.count("optimizeVulkan"))
      std::printf("  vulkan / native: %.1f\n", s.at("optimizeVulkan") / s.at("optimizeNative"));
  });
}
