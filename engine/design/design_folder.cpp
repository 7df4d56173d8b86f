#include "design/design_folder.h"

#include <tbb/parallel_invoke.h>

#include <fstream>
#include <sstream>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/timer.h"
#include "design/design.h"
#include "design/folder_format.h"
#include "fea/fea_output.h"
#include "mesh/mesh_io.h"
#include "mesh/three_mf.h"

namespace castforge::design {

namespace fs = std::filesystem;

std::vector<std::string> designFolderFiles(const DesignResult& r) {
  std::vector<std::string> names{files::kHalfA,   files::kHalfB,      files::kCast3mf,    files::kSolid,
                                 files::kPattern, files::kSurface,    files::kGenerators, files::kStressVdb};
  if (r.uniform_band) names.push_back(files::kUniformBand);
  if (!r.comfort.histogram_png.empty()) names.push_back(files::kComfortHistogram);
  names.push_back(files::kMetrics);
  return names;
}

void writeDesignFolder(DesignResult& r, const fs::path& folder) {
  OutputFolder out(folder);
  writeDesignFolder(r, out);
}

void writeDesignFolder(DesignResult& r, OutputFolder& folder) {
  const Timer timer;
  const fs::path& out = folder.staging();
  // Independent files, each written to a temporary name and renamed: side by side.
  const auto& a = r.structural.analysis;
  tbb::parallel_invoke([&] { mesh::writeMesh(out / files::kHalfA, r.halves.half_a); },
                       [&] { mesh::writeMesh(out / files::kHalfB, r.halves.half_b); },
                       [&] { mesh::write3mf(out / files::kCast3mf, {{"half_a", &r.halves.half_a}, {"half_b", &r.halves.half_b}}); },
                       [&] { mesh::writeMesh(out / files::kSolid, r.solid_fields); },
                       [&] { mesh::writeMesh(out / files::kPattern, r.pattern_surface); },
                       [&] {
                         mesh::writeMesh(out / files::kSurface, r.surface);
                         writeFileAtomically(out / files::kGenerators, [&](std::ostream& os) { os << r.generators_csv; });
                         if (r.uniform_band) mesh::writeMesh(out / files::kUniformBand, r.uniform_band->surface);
                         if (!r.comfort.histogram_png.empty())
                           writeFileAtomically(out / files::kComfortHistogram, [&](std::ostream& os) { os << r.comfort.histogram_png; });
                       },
                       [&] { fea::writeFieldsVdb(out / files::kStressVdb, a.level, a.von_mises_mpa, a.displacement_mm); });
  r.timings.write_s = timer.seconds();
  r.timings.total_s += r.timings.write_s;
  const std::string text = designMetrics(r, folder.target()).dump(2);
  writeFileAtomically(out / files::kMetrics, [&](std::ostream& os) { os << text << "\n"; });
  folder.commit();
}

std::vector<Eigen::Vector3d> readGeneratorsCsv(const fs::path& path) {
  std::ifstream in(path);
  if (!in) throw InputError(path.string() + ": cannot be read");
  std::string line;
  std::vector<Eigen::Vector3d> points;
  if (!std::getline(in, line)) return points;
  // Header "cell,x_mm,y_mm,z_mm,...": find the coordinate columns by name.
  std::vector<std::string> header;
  {
    std::stringstream s(line);
    std::string cell;
    while (std::getline(s, cell, ',')) header.push_back(cell);
  }
  const auto column = [&](const std::string& n) {
    const auto it = std::find(header.begin(), header.end(), n);
    if (it == header.end()) throw InputError(path.string() + ": no column " + n);
    return std::size_t(it - header.begin());
  };
  const std::size_t cx = column("x_mm"), cy = column("y_mm"), cz = column("z_mm");
  std::size_t row = 1;
  while (std::getline(in, line)) {
    ++row;
    if (line.empty()) continue;
    std::vector<std::string> cells;
    std::stringstream s(line);
    std::string cell;
    while (std::getline(s, cell, ',')) cells.push_back(cell);
    if (cells.size() < header.size())
      throw InputError(path.string() + ": row " + std::to_string(row) + " has " + std::to_string(cells.size()) + " columns, the header " +
                       std::to_string(header.size()));
    try {
      points.emplace_back(std::stod(cells[cx]), std::stod(cells[cy]), std::stod(cells[cz]));
    } catch (const std::exception&) {
      throw InputError(path.string() + ": row " + std::to_string(row) + ": a coordinate is not a number");
    }
  }
  return points;
}

namespace {
std::optional<mesh::TriangleMesh> readIfPresent(const fs::path& path) {
  if (!fs::is_regular_file(path)) return std::nullopt;
  return mesh::readMesh(path);
}
}  // namespace

DesignFolder readDesignFolder(const fs::path& folder) {
  DesignFolder f;
  const fs::path metrics_path = folder / files::kMetrics;
  if (fs::is_regular_file(metrics_path)) {
    std::ifstream in(metrics_path);
    try {
      in >> f.metrics;
    } catch (const std::exception& e) {
      throw InputError(metrics_path.string() + ": not JSON (" + e.what() + ")");
    }
  }
  // Format 1 says which kind it is; older folders are told apart by their files: a design has
  // surface.ply (the scan) and pattern.ply (P); a pattern folder pattern.ply (the scan) and band.ply (P).
  std::string kind;
  if (f.metrics.is_object() && f.metrics.contains("kind") && f.metrics["kind"].is_string()) kind = f.metrics["kind"].get<std::string>();
  if (kind.empty()) kind = fs::is_regular_file(folder / files::kSurface) || fs::is_regular_file(folder / files::kSolid) ? "design" : "pattern";
  if (kind == "design") {
    f.kind = DesignFolder::Kind::Design;
    f.surface = readIfPresent(folder / files::kSurface);
    f.band = readIfPresent(folder / files::kPattern);
    if (f.band && !f.surface && f.band->face_properties.count(keys::kBandFlag)) {
      f.surface = std::move(f.band);  // only a scan with its tessellation: a pattern folder after all
      f.band.reset();
    }
  } else if (kind == "pattern") {
    f.kind = DesignFolder::Kind::Pattern;
    f.surface = readIfPresent(folder / files::kPattern);
    f.band = readIfPresent(folder / files::kBand);
  } else if (kind == "outer-layer" || kind == "inner-layer" || kind == "two-layer") {
    f.kind = kind == "outer-layer" ? DesignFolder::Kind::OuterLayer
             : kind == "inner-layer" ? DesignFolder::Kind::InnerLayer
                                     : DesignFolder::Kind::TwoLayer;
    if (kind != "inner-layer") {
      f.surface = readIfPresent(folder / files::kOuterRegion);
      f.band = readIfPresent(folder / files::kOuterSurface);
      if (!f.surface && !f.band)
        throw InputError(folder.string() + ": an " + kind + " folder without " + files::kOuterRegion + " or " + files::kOuterSurface);
      if (fs::is_regular_file(folder / files::kOuterCells)) f.generators = readGeneratorsCsv(folder / files::kOuterCells);
    }
    if (kind != "outer-layer") {
      f.inner_swollen = readIfPresent(folder / files::kInnerSwollen);
      f.inner_normal = readIfPresent(folder / files::kInnerNormal);
      f.inner_flat = readIfPresent(folder / files::kInnerFlat);
      if (!f.inner_swollen && !f.inner_normal)
        throw InputError(folder.string() + ": an " + kind + " folder without " + files::kInnerSwollen + " or " + files::kInnerNormal);
    }
    return f;
  } else {
    throw InputError(metrics_path.string() + ": kind = " + kind + " is not design, pattern, outer-layer, inner-layer or two-layer");
  }
  f.uniform_band = readIfPresent(folder / files::kUniformBand);
  f.solid = readIfPresent(folder / files::kSolid);
  if (!f.surface && !f.band && !f.solid)
    throw InputError(folder.string() + ": no " + files::kSurface + ", " + files::kPattern + ", " + files::kBand + " or " + files::kSolid +
                     " (a castforge design or pattern output folder)");
  if (fs::is_regular_file(folder / files::kGenerators)) f.generators = readGeneratorsCsv(folder / files::kGenerators);
  return f;
}

}  // namespace castforge::design
