// The voxel elasticity solver (engine/fea/elasticity_solver.h) on the forearm sample's 3 mm shell
// (engine/sample, 120k triangles, 250 mm long; fea::voxelizeShell) at 1 mm voxels (a 256^3 grid) and
// at 2 mm (the same shape in a 128^3 grid), under the 3-point bending preset (200 N at mid-length on
// +y, two roller supports at 15 % from the ends, 10 mm contact patches).
//   - solveMultigrid/h: the solver from the voxel grid (hierarchy, Galerkin operators, PCG to 1e-6);
//   - solveEigenCG/h: the same system assembled (Eigen::SparseMatrix) and solved by Eigen's
//     ConjugateGradient with IncompleteCholesky to the same tolerance (assembly not timed);
//   - solveVulkan/h: the same solve on the Vulkan backend (ElasticitySolverOptions::backend = Gpu: the
//     device multigrid cycle and fp32 CG vectors, lavapipe here). Warm-up first (VULKAN-NOTES: the first
//     dispatch of a pipeline JITs): one solve builds everything and compiles the pipelines; the timed
//     solve is a second one on the same solver (same supports: iterations only), against a second solve
//     of a native solver, so the ratio compares the iterations alone;
//   - applyFloat / applyDouble: y = A x on the finest level at 1 mm (the operator the PCG and the
//     smoothers use), in nodes/s and GB/s of compulsory traffic;
//   - triad: a STREAM-style triad a = b + s c on 3 x 32M doubles with TBB, for the memory bandwidth.
//
//   build/bench/castforge_bench_fea [--benchmark_filter=solveMultigrid]
//   The Eigen comparison is single-threaded and slow (~20 s at 2 mm, ~5 min at 1 mm):
//   CASTFORGE_FEA_BENCH_EIGEN=0 skips it, =2 runs only the 2 mm one.
// GCC 12 reports -Wmaybe-uninitialized inside its own AVX-512 intrinsics when it inlines Eigen's
// vectorized reductions (ConjugateGradient, IncompleteCholesky): a known false positive.
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#include "median_reporter.h"

#include <tbb/parallel_for.h>

#include <Eigen/IterativeLinearSolvers>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "fea/elasticity_operator.h"
#include "fea/elasticity_solver.h"
#include "fea/load_case.h"
#include "fea/voxelize.h"
#include "sample/body_part.h"
#include "gpu/context.h"

using namespace castforge;
using namespace castforge::fea;

namespace {

struct Scene {
  VoxelGrid grid;
  HexLevel level;
  LoadCase load;
};

/// The forearm sample's 3 mm shell at voxel size h under the 3-point bending preset (the figure of
/// the issue and of tests/fea/forearm_shell_test.cpp).
const Scene& scene(double h) {
  static std::map<double, std::unique_ptr<Scene>> cache;
  auto& s = cache[h];
  if (!s) {
    s = std::make_unique<Scene>();
    static const mesh::TriangleMesh arm = sample::generateSample(sample::BodyPart::Forearm, {});
    s->grid = voxelizeShell(arm, 3.0, h, h < 1.5 ? 256 : 128);
    s->level = buildHexLevel(s->grid);
    LoadCaseSpec spec;
    spec.three_point = ThreePointBending{};  // 200 N at mid-length on +y, supports at 15 % from the ends
    s->load = buildLoadCase(s->level, spec);
  }
  return *s;
}

struct SolveFigures {
  int iterations = 0;
  double setup_ms = 0, solve_ms = 0, ms_per_vcycle = 0, peak = 0, compliance = 0;
  std::size_t dofs = 0;
  int levels = 0;
};
std::map<std::string, SolveFigures> figures;

void solveMultigrid(benchmark::State& state) {
  const double h = state.range(0) == 1 ? 1.0 : 2.0;
  const Scene& s = scene(h);
  SolveFigures f;
  for (auto _ : state) {
    ElasticitySolver solver(s.grid, Material{}, {});
    const ElasticityResult r = solver.solve(s.load);
    f = {r.iterations, r.timings.setup_ms, r.timings.solve_ms, r.timings.ms_per_vcycle, r.peak_displacement_mm,
         r.compliance_nmm, r.dofs, r.levels};
    benchmark::DoNotOptimize(r.displacement_mm.data());
  }
  figures["solveMultigrid/" + std::to_string(state.range(0))] = f;
  state.counters["iterations"] = f.iterations;
  state.counters["dofs"] = double(f.dofs);
  state.counters["setup_ms"] = f.setup_ms;
  state.counters["solve_ms"] = f.solve_ms;
}

struct VulkanFigures {
  double first_ms = 0;            ///< first solve on the Vulkan backend: hierarchy, uploads, pipelines, solve
  SolveFigures vulkan, native;    ///< the second solves
  double vulkan_wall_ms = 0, native_wall_ms = 0, gpu_ms = 0, max_difference = 0;
  std::size_t submits = 0;
};
std::map<std::string, VulkanFigures> vulkan_figures;

void solveVulkan(benchmark::State& state) {
  const double h = state.range(0) == 1 ? 1.0 : 2.0;
  const Scene& s = scene(h);
  std::string why;
  if (!gpu::sharedContext(&why)) return state.SkipWithError(("no Vulkan device: " + why).c_str());
  VulkanFigures f;
  auto figuresOf = [](const ElasticityResult& r) {
    return SolveFigures{r.iterations, r.timings.setup_ms, r.timings.solve_ms, r.timings.ms_per_vcycle,
                        r.peak_displacement_mm, r.compliance_nmm, r.dofs, r.levels};
  };
  ElasticitySolverOptions vo;
  vo.backend = gpu::Backend::Gpu;
  ElasticitySolverOptions no;
  no.backend = gpu::Backend::Cpu;
  for (auto _ : state) {
    auto t0 = std::chrono::steady_clock::now();
    ElasticitySolver vulkan(s.grid, Material{}, vo);
    vulkan.solve(s.load);  // warm-up: everything built, every pipeline dispatched once
    f.first_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    t0 = std::chrono::steady_clock::now();
    const ElasticityResult rv = vulkan.solve(s.load);
    f.vulkan_wall_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    ElasticitySolver native(s.grid, Material{}, no);
    native.solve(s.load);
    t0 = std::chrono::steady_clock::now();
    const ElasticityResult rn = native.solve(s.load);
    f.native_wall_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    f.vulkan = figuresOf(rv), f.native = figuresOf(rn);
    f.gpu_ms = rv.timings.gpu_ms, f.submits = rv.timings.gpu_submits;
    double d = 0, n = 0;
    for (std::size_t i = 0; i < rn.displacement_mm.size(); ++i)
      d = std::max(d, (rv.displacement_mm[i] - rn.displacement_mm[i]).norm()), n = std::max(n, rn.displacement_mm[i].norm());
    f.max_difference = d / n;
  }
  vulkan_figures[std::to_string(state.range(0))] = f;
  state.counters["iterations"] = f.vulkan.iterations;
  state.counters["vulkan_ms"] = f.vulkan_wall_ms;
  state.counters["native_ms"] = f.native_wall_ms;
}

void solveEigenCG(benchmark::State& state) {
  const char* env = std::getenv("CASTFORGE_FEA_BENCH_EIGEN");
  if (env && (std::string(env) == "0" || (std::string(env) == "2" && state.range(0) == 1)))
    return state.SkipWithError(("skipped: CASTFORGE_FEA_BENCH_EIGEN=" + std::string(env)).c_str());
  const double h = state.range(0) == 1 ? 1.0 : 2.0;
  const Scene& s = scene(h);
  const Eigen::SparseMatrix<double> A = assembleStiffness(s.level, Material{}, s.load.fixed_mask);
  Eigen::VectorXd b(A.rows());
  for (std::size_t n = 0; n < s.level.nodeCount(); ++n)
    for (int d = 0; d < 3; ++d) b[3 * n + d] = (s.load.fixed_mask[n] >> d & 1) ? 0.0 : s.load.nodal_force_n[n][d];
  SolveFigures f;
  for (auto _ : state) {
    const auto t0 = std::chrono::steady_clock::now();
    Eigen::ConjugateGradient<Eigen::SparseMatrix<double>, Eigen::Lower | Eigen::Upper,
                             Eigen::IncompleteCholesky<double>>
        cg;
    cg.setTolerance(1e-6);
    cg.setMaxIterations(20000);
    cg.compute(A);
    const auto t1 = std::chrono::steady_clock::now();
    const Eigen::VectorXd u = cg.solve(b);
    const auto t2 = std::chrono::steady_clock::now();
    f.iterations = int(cg.iterations());
    f.setup_ms = std::chrono::duration<double, std::milli>(t1 - t0).count();
    f.solve_ms = std::chrono::duration<double, std::milli>(t2 - t1).count();
    f.dofs = std::size_t(A.rows());
    if (cg.info() != Eigen::Success) state.SkipWithError("Eigen CG did not converge");
    benchmark::DoNotOptimize(u.data());
  }
  figures["solveEigenCG/" + std::to_string(state.range(0))] = f;
  state.counters["iterations"] = f.iterations;
  state.counters["setup_ms"] = f.setup_ms;
}

/// Compulsory traffic of one finest-level application: x read, y written and read back by the
/// scatter, per element the node indices, scale and fixed bits and its colour-list entry.
double applyBytes(const HexLevel& level, std::size_t scalar) {
  return double(level.nodeCount()) * 3 * scalar * 3 + double(level.elementCount()) * (32 + 4 + 4 + 4);
}
std::map<std::string, double> apply_bytes;

template <typename T>
void applyFinest(benchmark::State& state, const char* name) {
  const Scene& s = scene(1.0);
  const auto op = ElasticityOperator::finest(s.level, Material{}, s.load.fixed_mask);
  std::vector<T> x(op.dofCount()), y(op.dofCount());
  for (std::size_t i = 0; i < x.size(); ++i) x[i] = T(std::sin(0.001 * double(i)));
  op.apply(x.data(), y.data());
  for (auto _ : state) {
    op.apply(x.data(), y.data());
    benchmark::DoNotOptimize(y.data());
  }
  apply_bytes[name] = applyBytes(s.level, sizeof(T));
  state.counters["nodes/s"] = benchmark::Counter(double(s.level.nodeCount()), benchmark::Counter::kIsIterationInvariantRate);
}
void applyFloat(benchmark::State& state) { applyFinest<float>(state, "applyFloat"); }
void applyDouble(benchmark::State& state) { applyFinest<double>(state, "applyDouble"); }

constexpr std::size_t kTriad = std::size_t(32) << 20;
void triad(benchmark::State& state) {
  std::vector<double> a(kTriad), b(kTriad, 1.0), c(kTriad, 2.0);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, kTriad, 1 << 16), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t i = r.begin(); i < r.end(); ++i) a[i] = 0;
  });
  for (auto _ : state) {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, kTriad, 1 << 16), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t i = r.begin(); i < r.end(); ++i) a[i] = b[i] + 3.0 * c[i];
    });
    benchmark::DoNotOptimize(a.data());
  }
}

}  // namespace

BENCHMARK(solveMultigrid)->Arg(2)->Arg(1)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(1);
BENCHMARK(solveVulkan)->Arg(2)->Arg(1)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(1);
BENCHMARK(solveEigenCG)->Arg(2)->Arg(1)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(1);
BENCHMARK(applyFloat)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(applyDouble)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(triad)->Unit(benchmark::kMillisecond)->UseRealTime();

int main(int argc, char** argv) {
  return castforge::bench::runBenchmarks(argc, argv, [](const std::map<std::string, double>& ms) {
    std::printf("\nvoxel elasticity, the forearm sample's 3 mm shell, PLA, 3-point bending 200 N, to 1e-6:\n");
    for (const char* arg : {"2", "1"}) {
      const std::string mg = std::string("solveMultigrid/") + arg, eg = std::string("solveEigenCG/") + arg;
      if (!ms.count(mg) && !vulkan_figures.count(arg)) continue;
      const SolveFigures& f = ms.count(mg) ? figures[mg] : vulkan_figures[arg].vulkan;
      std::printf("  %s mm voxels (%s^3 grid): %zu DOFs, %d levels\n", arg, arg[0] == '1' ? "256" : "128", f.dofs, f.levels);
      if (ms.count(mg))
        std::printf("    multigrid PCG:  %8.0f ms wall (setup %.0f + solve %.0f), %d iterations, %.1f ms per V-cycle, "
                  "peak |u| %.4f mm\n",
                  ms.at(mg), f.setup_ms, f.solve_ms, f.iterations, f.ms_per_vcycle, f.peak);
      if (ms.count(eg)) {
        const SolveFigures& e = figures[eg];
        std::printf("    Eigen CG + IC:  %8.0f ms wall (factorization %.0f + solve %.0f), %d iterations; Eigen / multigrid = %.1f\n",
                    ms.at(eg), e.setup_ms, e.solve_ms, e.iterations, ms.at(eg) / ms.at(mg));
      }
      if (vulkan_figures.count(arg)) {
        const VulkanFigures& v = vulkan_figures[arg];
        std::printf("    Vulkan (%s): first solve %.0f ms (hierarchy, uploads, pipelines, solve); second solve %.0f ms "
                    "(%d iterations, %.1f ms per cycle, GPU %.0f ms in %zu submits) vs native second solve %.0f ms "
                    "(%d iterations, %.1f ms per cycle): Vulkan / native = %.1f; max |u_vulkan - u_native| / max |u| = %.1e\n",
                    gpu::sharedContext()->device().name.c_str(), v.first_ms, v.vulkan_wall_ms, v.vulkan.iterations,
                    v.vulkan.ms_per_vcycle, v.gpu_ms, v.submits, v.native_wall_ms, v.native.iterations,
                    v.native.ms_per_vcycle, v.vulkan_wall_ms / v.native_wall_ms, v.max_difference);
      }
    }
    const Scene& s = scene(1.0);
    for (const char* name : {"applyFloat", "applyDouble"}) {
      if (!ms.count(name)) continue;
      const double sec = ms.at(name) / 1e3;
      std::printf("  y = A x at 1 mm (%s): %.2f ms, %.0f million nodes/s, %.1f GB/s compulsory traffic\n",
                  name + 5, ms.at(name), double(s.level.nodeCount()) / sec / 1e6, apply_bytes[name] / sec / 1e9);
    }
    if (ms.count("triad"))
      std::printf("  STREAM triad (TBB, 3 x %zu doubles): %.1f GB/s\n", kTriad, 3.0 * 8 * double(kTriad) / (ms.at("triad") / 1e3) / 1e9);
  });
}
