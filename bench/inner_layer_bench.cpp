// The inner layer's Must-show figure against the consistently-fitting paper's Table 1 (i7-7700K,
// inner-layer optimization: 42 s for a 16x20 linkage, 162 s for 25x32, 621 s for 30x39): the whole
// stage (cut, Boundary First Flattening, lattice, Eq. 5 on S, Eq. 7 on S_n, Eq. 9's flat layout and
// the sheet) on linkages of those resolutions, with the projection step native and on Vulkan
// (lavapipe here), in the same run. The limbs: the forearm sample for 16x20 and the lower-leg sample
// for 25x32 and 30x39 (120k triangles, the predicted normal shape), the lattice edge chosen so that the
// linkage's columns x rows (the paper's "PlanarRes.") is the paper's.
// The targets (issue 18): < 3 s, < 10 s and < 30 s on this 2-core machine.
//
//   build/bench/castforge_bench_inner_layer [--benchmark_repetitions=3]
#include "median_reporter.h"

#include <cmath>
#include <cstdio>
#include <map>
#include <memory>

#include "gpu/context.h"
#include "inner/inner_layer.h"
#include "inner/normal_shape.h"
#include "mesh/limb_axis.h"
#include "sample/body_part.h"

using namespace castforge;

namespace {

struct Target {
  sample::BodyPart part;
  int columns, rows;
  double paper_s;
};
const Target kTargets[] = {{sample::BodyPart::Forearm, 16, 20, 42}, {sample::BodyPart::LowerLeg, 25, 32, 162}, {sample::BodyPart::LowerLeg, 30, 39, 621}};

struct Scene {
  mesh::TriangleMesh region, normal;
  mesh::LimbAxis axis;
  double edge_mm = 8;
  int columns = 0, rows = 0;
};

Scene& scene(int index) {
  static std::map<int, std::unique_ptr<Scene>> scenes;
  auto& s = scenes[index];
  if (!s) {
    s = std::make_unique<Scene>();
    const Target& t = kTargets[index];
    s->region = sample::generateSample(t.part, {});
    s->axis = mesh::limbAxis(s->region);
    s->normal = inner::swellAlongNormals(s->region, s->axis, {}, -1.0);
    // The edge whose lattice has the paper's columns x rows (bisection on the cell count).
    const inner::SeamCut cut = inner::cutAlongSeam(s->region, s->axis, {});
    const inner::Flattening flat = inner::flattenDisk(cut.disk, cut.boundary, cut.seam_pairs);
    double lo = 4, hi = 40;
    for (int it = 0; it < 20; ++it) {
      const double mid = std::sqrt(lo * hi);
      const inner::Linkage L = inner::buildLinkage(cut, flat, {.edge_mm = mid});
      s->edge_mm = mid, s->columns = L.columns, s->rows = L.rows;
      if (L.columns * L.rows > t.columns * t.rows) lo = mid;
      else hi = mid;
    }
  }
  return *s;
}

std::map<std::string, inner::InnerLayer> layer_of;

void innerLayer(benchmark::State& state, gpu::Backend backend, const std::string& name) {
  Scene& s = scene(int(state.range(0)));
  if (backend == gpu::Backend::Gpu && !gpu::sharedContext()) return state.SkipWithError("no Vulkan device");
  inner::InnerLayerOptions o;
  o.linkage.edge_mm = s.edge_mm;
  o.backend = backend;
  for (auto _ : state) layer_of[name + "/" + std::to_string(state.range(0))] = inner::buildInnerLayer(s.region, s.axis, s.normal, o);
}
void innerNative(benchmark::State& state) { innerLayer(state, gpu::Backend::Cpu, "innerNative"); }
void innerVulkan(benchmark::State& state) { innerLayer(state, gpu::Backend::Gpu, "innerVulkan"); }

}  // namespace

BENCHMARK(innerNative)->Arg(0)->Arg(1)->Arg(2)->Unit(benchmark::kSecond)->UseRealTime()->Iterations(1)->Repetitions(3);
BENCHMARK(innerVulkan)->Arg(0)->Arg(1)->Arg(2)->Unit(benchmark::kSecond)->UseRealTime()->Iterations(1)->Repetitions(1);

int main(int argc, char** argv) {
  return castforge::bench::runBenchmarks(argc, argv, [](const std::map<std::string, double>& t) {
    auto ctx = gpu::sharedContext();
    const std::string device = ctx ? ctx->device().name : "none";
    std::printf("\ninner layer against CF Table 1 (i7-7700K: 42 s for 16x20, 162 s for 25x32, 621 s for 30x39):\n");
    const double targets[] = {3, 10, 30};
    for (int i = 0; i < 3; ++i) {
      const Scene& s = scene(i);
      const Target& target = kTargets[i];
      const std::string arg = "/" + std::to_string(i);
      std::printf("  %s, linkage %d x %d (paper %d x %d) at %.2f mm edges:\n", std::string(sample::bodyPartName(target.part)).c_str(),
                  s.columns, s.rows, target.columns, target.rows, s.edge_mm);
      for (const char* which : {"innerNative", "innerVulkan"}) {
        const std::string key = which + arg;
        if (!t.count(key)) continue;
        const inner::InnerLayer& l = layer_of[key];
        std::printf("    %-28s %6.2f s  (S %.2f, S_n %.2f, flat %.2f; %zu triangles, %zu openings; ratios S %.3f..%.4f, S_n %.3f..%.4f; "
                    "edges %.3f %%; paper / this %.0f; target < %.0f s)\n",
                    std::string(which) == "innerNative" ? "native:" : ("Vulkan (" + device + "):").c_str(), t.at(key),
                    l.timings.swollen_s, l.timings.normal_s, l.timings.planar_s, l.linkage.triangles.size(), l.linkage.openings.size(),
                    l.expansion_swollen_range.min, l.expansion_swollen_range.max, l.expansion_normal_range.min, l.expansion_normal_range.max,
                    100 * l.edge_length_error_max, target.paper_s / t.at(key), targets[i]);
      }
      if (t.count("innerVulkan" + arg) && t.count("innerNative" + arg))
        std::printf("    Vulkan / native:             %6.2f\n", t.at("innerVulkan" + arg) / t.at("innerNative" + arg));
    }
  });
}
