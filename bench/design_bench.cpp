// The issue-6 figure: `castforge design` on the forearm demo (120k triangles, n = 1000, r = 1.5 mm,
// lambda = 75, safety factor 4) end to end, each stage's time from metrics.json, median of the runs,
// against the 60 s budget and the paper's 40-150 minutes for the same size; optionally the same run
// with --backend gpu (Vulkan; lavapipe here) once.
//
//   build/bench/castforge_bench_design [runs=3] [--gpu]
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <string>
#include <vector>
#include <nlohmann/json.hpp>

namespace fs = std::filesystem;

namespace {

nlohmann::json runDesign(const std::string& backend, const fs::path& out) {
  fs::remove_all(out);
  const std::string command = std::string(CASTFORGE_EXE) + " --backend " + backend +
                              " design --sample forearm --safety-factor 4 -o " + out.string() + " > " +
                              (out.string() + ".log") + " 2>&1";
  if (std::system(command.c_str()) != 0) {
    std::fprintf(stderr, "failed: %s (see %s.log)\n", command.c_str(), out.string().c_str());
    std::exit(1);
  }
  std::ifstream in(out / "metrics.json");
  return nlohmann::json::parse(in);
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.size() % 2 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]);
}

}  // namespace

int main(int argc, char** argv) {
  int runs = 3;
  bool gpu = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--gpu") gpu = true;
    else runs = std::max(1, std::atoi(a.c_str()));
  }
  const fs::path scratch = fs::temp_directory_path() / "castforge_bench_design";
  fs::create_directories(scratch);
  const char* stages[] = {"input", "thermal", "pattern", "uniform_pattern", "structural", "uniform_thickness", "split", "write", "total"};
  std::map<std::string, std::vector<double>> times;
  nlohmann::json last;
  for (int r = 0; r < runs; ++r) {
    last = runDesign("auto", scratch / ("cpu" + std::to_string(r)));
    for (const char* s : stages) times[s].push_back(last["timings_s"][s].get<double>());
    std::printf("run %d: %.1f s\n", r + 1, last["timings_s"]["total"].get<double>());
  }
  std::printf("\ncastforge design, forearm demo (120k triangles, n = 1000, r = 1.5 mm, lambda = 75), backend %s, median of %d:\n",
              last["backend"].get<std::string>().c_str(), runs);
  for (const char* s : stages) std::printf("  %-18s %7.1f s\n", s, median(times[s]));
  const double total = median(times["total"]);
  std::printf("  budget 60 s: %.2f x the budget; the paper's 40-150 min for this size: %.0f-%.0f x faster\n", total / 60,
              40 * 60 / total, 150 * 60 / total);
  std::printf("  structural loop: %zu FEA runs, %s; optimized %.2f MPa vs uniform thickness %.2f MPa at %.1f g\n",
              last["structural"]["history"].size(), last["structural"]["stop_reason"].get<std::string>().c_str(),
              last["optimized"]["peak_von_mises_mpa"].get<double>(), last["uniform_thickness"]["peak_von_mises_mpa"].get<double>(),
              last["optimized"]["weight_g"].get<double>());
  if (gpu) {
    const nlohmann::json g = runDesign("gpu", scratch / "gpu");
    std::printf("\n--backend gpu (%s): %.1f s total (%.1f x the native run); pattern %.1f s, structural %.1f s\n",
                g["device"].get<std::string>().c_str(), g["timings_s"]["total"].get<double>(),
                g["timings_s"]["total"].get<double>() / total, g["timings_s"]["pattern"].get<double>(),
                g["timings_s"]["structural"].get<double>());
  }
  return 0;
}
