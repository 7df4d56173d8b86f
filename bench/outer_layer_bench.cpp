// The outer layer's Must-show figures against the consistently-fitting paper's Table 1 (i7-7700K:
// surface optimization 7 s for 28.6k facets / 150 sites, 15 s for 63.8k / 200; thickness
// optimization 102-172 s with Abaqus at 40 s per analysis). On the forearm and lower-leg samples
// (120k triangles, synthetic thermal fields, rho of CF Eq. 2) with S_o remeshed to those facet counts:
//   - surface optimization: the restricted CVT (Lloyd, 100 iterations at most) and the B-spline holes,
//     with the native RVD kernel and with the Vulkan one (lavapipe here), and their ratio;
//   - thickness optimization: Eq. 4's loop under the 3-point preset (200 N), native FEA, and the same
//     loop on the Vulkan FEA for the forearm; and the forearm at 400 N, where 2 mm is over-stressed and
//     the loop has to iterate.
// The targets (issue 17): surface < 1 s, thickness < 15 s on this 2-core machine, native.
//
//   build/bench/castforge_bench_outer_layer [--benchmark_repetitions=3]
#include "median_reporter.h"

#include <cstdio>
#include <map>
#include <memory>

#include "gpu/context.h"
#include "mesh/limb_axis.h"
#include "outer/outer_layer.h"
#include "sample/body_part.h"
#include "thermal/sensitivity.h"
#include "thermal/synthetic_capture.h"

using namespace castforge;

namespace {

struct Scene {
  sample::BodyPart part;
  int sites;
  std::size_t faces;
  outer::OffsetSurface s_o;
  std::vector<double> rho;
  mesh::LimbAxis axis;
  outer::HollowedSurface hollowed;  // from the native surface run, for the thickness benchmarks
};

Scene& scene(int index) {
  static std::map<int, std::unique_ptr<Scene>> scenes;
  auto& s = scenes[index];
  if (!s) {
    s = std::make_unique<Scene>();
    s->part = index == 0 ? sample::BodyPart::Forearm : sample::BodyPart::LowerLeg;
    s->sites = index == 0 ? 150 : 200;
    s->faces = index == 0 ? 28600 : 63800;
    mesh::TriangleMesh region = sample::generateSample(s->part, {});
    const auto fields = thermal::syntheticThermalFields(region, {.part = s->part, .seed = 1});
    region.vertex_properties["rho"] =
        thermal::computeSensitivity(region, fields.T, fields.tau, thermal::alphaForBodyPart(s->part)).rho;
    s->axis = mesh::limbAxis(region);
    s->s_o = outer::offsetSurface(region, {.target_faces = s->faces});
    s->rho = s->s_o.surface.vertex_properties.at("rho");
    for (double& r : s->rho) r = std::max(r, 1e-6);
  }
  return *s;
}

struct SurfaceFigures {
  int iterations = 0;
  std::size_t holes = 0;
  double energy = 0;
};
std::map<std::string, SurfaceFigures> surface_of;
std::map<std::string, solid::StructuralResult> thickness_of;

outer::OuterLayerOptions options() { return outer::outerLayerOptions(fea::materialPreset(fea::MaterialPreset::PLA)); }

void surface(benchmark::State& state, gpu::Backend backend, const std::string& name) {
  Scene& s = scene(int(state.range(0)));
  if (backend == gpu::Backend::Gpu && !gpu::sharedContext()) return state.SkipWithError("no Vulkan device");
  outer::OuterLayerOptions o = options();
  o.cvt.sites = s.sites;
  o.cvt.backend = backend;
  outer::HollowingOptions h = o.hollowing;
  const auto seams = solid::seamLines(s.s_o.surface, s.axis, o.split);
  h.keep_out_lines = {seams[0], seams[1]};
  h.keep_out_mm = o.split.tieReachMm() + 1.0;
  for (auto _ : state) {
    outer::RestrictedVoronoi rvd(s.s_o.surface, s.rho, {.backend = backend});
    const outer::CvtResult cvt = outer::restrictedCvt(rvd, outer::sampleSites(s.s_o.surface, s.rho, s.sites, o.cvt.seed), o.cvt);
    const outer::RestrictedVoronoiDiagram d = rvd.diagram(cvt.sites);
    outer::HollowedSurface hollowed = outer::hollowCells(s.s_o.surface, s.rho, d, cvt.sites, h);
    surface_of[name + "/" + std::to_string(state.range(0))] = {cvt.iterations, hollowed.holes, cvt.cells.total_energy};
    if (backend == gpu::Backend::Cpu) s.hollowed = std::move(hollowed);
  }
}
void surfaceNative(benchmark::State& state) { surface(state, gpu::Backend::Cpu, "surfaceNative"); }
void surfaceVulkan(benchmark::State& state) { surface(state, gpu::Backend::Gpu, "surfaceVulkan"); }

void thickness(benchmark::State& state, gpu::Backend backend, const std::string& name) {
  Scene& s = scene(int(state.range(0)));
  if (backend == gpu::Backend::Gpu && !gpu::sharedContext()) return state.SkipWithError("no Vulkan device");
  if (s.hollowed.surface.empty()) return state.SkipWithError("run surfaceNative first");
  outer::OuterLayerOptions o = options();
  o.thickness.analysis.solver.backend = backend;
  o.thickness.solid.keep_level_set = false;  // the pieces are not cut here
  if (state.range(1) > 0) o.thickness.analysis.three_point.load_n = double(state.range(1));
  for (auto _ : state) {
    solid::CastSolidBuilder builder(s.hollowed.surface, o.thickness.t_max_mm);
    thickness_of[name + "/" + std::to_string(state.range(0)) + "/" + std::to_string(state.range(1))] =
        solid::enhanceStructure(builder, o.thickness);
  }
}
void thicknessNative(benchmark::State& state) { thickness(state, gpu::Backend::Cpu, "thicknessNative"); }
void thicknessVulkan(benchmark::State& state) { thickness(state, gpu::Backend::Gpu, "thicknessVulkan"); }

}  // namespace

BENCHMARK(surfaceNative)->Arg(0)->Arg(1)->Unit(benchmark::kSecond)->UseRealTime()->Iterations(1)->Repetitions(3);
BENCHMARK(surfaceVulkan)->Arg(0)->Arg(1)->Unit(benchmark::kSecond)->UseRealTime()->Iterations(1)->Repetitions(1);
// Args: scene (0 forearm, 1 lower leg), load N (0: the preset's 200).
BENCHMARK(thicknessNative)->Args({0, 0})->Args({1, 0})->Args({0, 400})->Unit(benchmark::kSecond)->UseRealTime()->Iterations(1)->Repetitions(3);
BENCHMARK(thicknessVulkan)->Args({0, 0})->Unit(benchmark::kSecond)->UseRealTime()->Iterations(1)->Repetitions(1);

int main(int argc, char** argv) {
  return castforge::bench::runBenchmarks(argc, argv, [](const std::map<std::string, double>& t) {
    auto ctx = gpu::sharedContext();
    const std::string device = ctx ? ctx->device().name : "none";
    std::printf("\nouter layer against CF Table 1 (i7-7700K: surface 7 s / 15 s, thickness 102-172 s):\n");
    for (int i = 0; i < 2; ++i) {
      const Scene& s = scene(i);
      const std::string arg = "/" + std::to_string(i);
      std::printf("  %s, S_o %zu faces (target %zu), %d sites:\n", std::string(sample::bodyPartName(s.part)).c_str(),
                  s.s_o.surface.faceCount(), s.faces, s.sites);
      if (t.count("surfaceNative" + arg)) {
        const auto& f = surface_of["surfaceNative" + arg];
        std::printf("    surface optimization, native:          %6.2f s  (%d CVT iterations, %zu holes; target < 1 s)\n",
                    t.at("surfaceNative" + arg), f.iterations, f.holes);
      }
      if (t.count("surfaceVulkan" + arg) && t.count("surfaceNative" + arg)) {
        const auto& f = surface_of["surfaceVulkan" + arg];
        std::printf("    surface optimization, Vulkan (%s): %6.2f s  (%d CVT iterations, %zu holes); Vulkan / native %.2f\n",
                    device.c_str(), t.at("surfaceVulkan" + arg), f.iterations, f.holes,
                    t.at("surfaceVulkan" + arg) / t.at("surfaceNative" + arg));
      }
      for (const char* load : {"/0", "/400"})
        for (const char* which : {"thicknessNative", "thicknessVulkan"}) {
          const std::string key = which + arg + load;
          if (!t.count(key)) continue;
          const auto& r = thickness_of[key];
          std::printf("    thickness optimization, %s, %s: %6.2f s  (%zu FEA runs, %s; %.1f g, peak %.2f MPa; target < 15 s native)\n",
                      std::string(load) == "/0" ? "200 N" : "400 N",
                      std::string(which) == "thicknessNative" ? "native" : ("Vulkan FEA (" + device + ")").c_str(), t.at(key),
                      r.history.size(), r.stop_reason.c_str(), r.solid.weight_g, r.analysis.peak_von_mises_mpa);
          for (const auto& h : r.history)
            std::printf("      iteration %d: solid %.2f s, FEA %.2f s (%d PCG iterations), peak %.2f MPa\n", h.iteration,
                        h.solid_ms / 1000, h.fea_ms / 1000, h.fea_iterations, h.peak_von_mises_mpa);
        }
      if (t.count("thicknessVulkan" + arg + "/0") && t.count("thicknessNative" + arg + "/0"))
        std::printf("    thickness, Vulkan FEA / native:       %6.2f\n", t.at("thicknessVulkan" + arg + "/0") / t.at("thicknessNative" + arg + "/0"));
    }
  });
}
