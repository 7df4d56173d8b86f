// The two-layer job: one cast region, the outer layer's stage, then the inner layer's on the same
// region and seam plane, both written into one folder with one metrics.json.
#include "design/two_layer_job.h"

#include <nlohmann/json.hpp>

#include "core/atomic_file.h"
#include "core/timer.h"
#include "design/folder_format.h"

namespace castforge::design {

namespace fs = std::filesystem;
using json = nlohmann::json;

TwoLayerDesign runTwoLayer(const OuterLayerJob& outer_job, InnerLayerJob inner_job, const Progress& progress) {
  const Timer total;
  inner_job.input = outer_job.input;
  inner_job.inner.seam.angle_deg = outer_job.outer.split.angle_deg;
  validate(outer_job);
  validate(inner_job);
  TwoLayerDesign d;
  d.outer = runOuterLayer(outer_job, progress);
  d.inner = runInnerLayer(inner_job, d.outer.prepared, progress);
  d.warnings = d.outer.warnings;
  for (const auto& w : d.inner.warnings)
    if (std::find(d.warnings.begin(), d.warnings.end(), w) == d.warnings.end()) d.warnings.push_back(w);
  d.total_s = total.seconds();
  return d;
}

std::vector<std::string> twoLayerFolderFiles() {
  std::vector<std::string> files = outerLayerFolderFiles();
  files.pop_back();  // metrics.json, last
  for (const auto& f : innerLayerFolderFiles())
    if (f != files::kMetrics) files.push_back(f);
  files.push_back(files::kMetrics);
  return files;
}

void writeTwoLayerFolder(TwoLayerDesign& d, const fs::path& path) {
  OutputFolder folder(path);
  writeTwoLayerFolder(d, folder);
}

void writeTwoLayerFolder(TwoLayerDesign& d, OutputFolder& folder) {
  writeOuterLayerFiles(d.outer, folder);
  writeInnerLayerFiles(d.inner, folder);
  const std::string text = twoLayerMetrics(d, folder.target()).dump(2);
  writeFileAtomically(folder.staging() / files::kMetrics, [&](std::ostream& os) { os << text << "\n"; });
  folder.commit();
}

json twoLayerMetrics(const TwoLayerDesign& d, const fs::path& folder) {
  json outer = outerLayerMetrics(d.outer, folder);
  const json inner = innerLayerMetrics(d.inner, folder);
  json m;
  m["format"] = kFolderFormat;
  m["kind"] = "two-layer";
  m["input"] = outer["input"];
  m["material"] = outer["material"];
  m["normal"] = inner["normal"];
  m["outer"] = outer["outer"];
  m["inner"] = inner["inner"];
  m["timings_s"] = outer["timings_s"];
  m["timings_s"]["normal"] = d.inner.timings.normal_s;
  m["timings_s"]["inner"] = d.inner.timings.inner_s;
  m["timings_s"]["write"] = d.outer.timings.write_s + d.inner.timings.write_s;
  m["timings_s"]["total"] = d.total_s + d.outer.timings.write_s + d.inner.timings.write_s;
  m["warnings"] = d.warnings;
  json outputs = json::array();
  for (const auto& f : twoLayerFolderFiles()) outputs.push_back((folder / f).string());
  m["outputs"] = outputs;
  return m;
}

}  // namespace castforge::design
