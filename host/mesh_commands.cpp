// castforge info / trim: inspect a scan, and cut it to the region to be cast.
#include <cmath>
#include <iostream>
#include <sstream>

#include "commands.h"
#include "core/error.h"
#include "mesh/limb_axis.h"
#include "mesh/mesh_io.h"
#include "mesh/mesh_repair.h"
#include "mesh/trim.h"

namespace castforge::cli {

namespace {

/// The mesh at `path` in mm for --units `units` (auto: mesh::resolveLimbUnits, its choice on stderr).
mesh::TriangleMesh readInUnits(const std::string& path, const std::string& units, mesh::ReadReport* read = nullptr) {
  mesh::LimbUnits u;
  // Any mesh, not only a limb: no size check after the unit.
  mesh::TriangleMesh m = mesh::readLimbMesh(path, units, "--units", &u, read, /*check_extent=*/false);
  if (u.guessed) std::cerr << "castforge: warning: " << u.warning << "\n";
  return m;
}

nlohmann::json vec(const Eigen::Vector3d& v) { return {v.x(), v.y(), v.z()}; }

nlohmann::json reportJson(const mesh::MeshReport& r) {
  nlohmann::json loops = nlohmann::json::array();
  for (const auto& l : r.boundary_loops) loops.push_back({{"vertices", l.vertexCount()}, {"length_mm", l.length}});
  nlohmann::json j{{"triangles", r.faces},
                   {"vertices", r.vertices},
                   {"edges", r.edges},
                   {"area_mm2", r.area},
                   {"bbox_min_mm", vec(r.bbox_min)},
                   {"bbox_max_mm", vec(r.bbox_max)},
                   {"bbox_size_mm", vec(r.bbox_max - r.bbox_min)},
                   {"diagonal_mm", r.diagonal},
                   {"components", r.components},
                   {"boundary_loops", r.boundaryLoopCount()},
                   {"boundary_loop_details", loops},
                   {"boundary_edges", r.boundary_edges},
                   {"closed", r.closed},
                   {"manifold", r.manifold},
                   {"non_manifold_edges", r.non_manifold_edges},
                   {"non_manifold_vertices", r.non_manifold_vertices},
                   {"degenerate_faces", r.degenerate_faces},
                   {"duplicate_faces", r.duplicate_faces},
                   {"inconsistent_edges", r.inconsistent_edges},
                   {"isolated_vertices", r.isolated_vertices},
                   {"euler_characteristic", r.euler_characteristic},
                   {"findings", r.findings()}};
  j["genus"] = r.genus ? nlohmann::json(*r.genus) : nlohmann::json(nullptr);
  j["self_intersecting_pairs"] = r.self_intersections_checked ? nlohmann::json(r.self_intersecting_pairs.size()) : nlohmann::json(nullptr);
  return j;
}

std::string reportText(const std::string& name, const mesh::MeshReport& r, const std::vector<std::string>& read_messages) {
  std::ostringstream s;
  s.setf(std::ios::fixed);
  s.precision(1);
  Eigen::Vector3d size = r.bbox_max - r.bbox_min;
  s << name << "\n"
    << "  " << r.faces << " triangles, " << r.vertices << " vertices, " << r.edges << " edges, " << r.components
    << " component(s)\n"
    << "  bounding box " << size.x() << " x " << size.y() << " x " << size.z() << " mm, area " << r.area << " mm^2\n"
    << "  " << (r.closed ? "closed" : "open") << ", " << (r.manifold ? "manifold" : "not manifold") << ", "
    << r.boundaryLoopCount() << " boundary loop(s)";
  for (const auto& l : r.boundary_loops) s << " [" << l.vertexCount() << " vertices, " << l.length << " mm]";
  s << "\n  genus " << (r.genus ? std::to_string(*r.genus) : std::string("n/a (not manifold)")) << ", Euler characteristic "
    << r.euler_characteristic << "\n";
  for (const auto& m : read_messages) s << "  read: " << m << "\n";
  auto findings = r.findings();
  if (findings.empty()) s << "  no problems found\n";
  for (const auto& f : findings) s << "  finding: " << f << "\n";
  return s.str();
}

/// "px,py,pz,nx,ny,nz" -> plane keeping the side the normal points to.
}  // namespace

mesh::CuttingPlane parsePlane(const std::string& text) {
  std::vector<double> v;
  std::stringstream in(text);
  std::string item;
  while (std::getline(in, item, ',')) {
    try {
      std::size_t used = 0;
      v.push_back(std::stod(item, &used));
      if (used != item.size()) throw std::invalid_argument(item);
    } catch (const std::exception&) {
      throw InputError("--plane " + text + ": '" + item + "' is not a number (expected px,py,pz,nx,ny,nz in mm)");
    }
  }
  if (v.size() != 6) throw InputError("--plane " + text + ": expected 6 numbers px,py,pz,nx,ny,nz, got " + std::to_string(v.size()));
  mesh::CuttingPlane plane{{v[0], v[1], v[2]}, {v[3], v[4], v[5]}};
  if (!plane.point.allFinite()) throw InputError("--plane " + text + ": the point (px, py, pz) must be finite");
  if (!(plane.normal.norm() > 0) || !plane.normal.allFinite())
    throw InputError("--plane " + text + ": the normal (nx, ny, nz) must be a finite non-zero vector");
  plane.normal.normalize();
  return plane;
}

void addInfoCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand("info", "Counts, bounding box (mm), area (mm^2), genus, boundary loops and every validation "
                                         "finding of a mesh (STL, OBJ, PLY, OFF)");
  struct Args {
    std::string path, units = "mm";
    bool json = false, skip_self_intersections = false, repair = false;
  };
  auto args = std::make_shared<Args>();
  cmd->add_option("MESH", args->path, "Mesh file")->required();
  cmd->add_option("--units", args->units,
                  "Units of the file's coordinates, scaled to mm: mm, cm, m, in, or auto (a limb: mm unless only cm, m or in "
                  "make it 50-1500 mm)")->capture_default_str();
  cmd->add_flag("--no-self-intersections", args->skip_self_intersections, "Skip the self-intersection test (the costly check)");
  cmd->add_flag("--repair", args->repair,
                "Also repair (remove degenerate and duplicate faces, orient consistently) and report the mesh after it");
  cmd->add_flag("--json", args->json, "Print a JSON object of the figures");
  cmd->callback([args] {
    mesh::ReadReport read;
    auto m = readInUnits(args->path, args->units, &read);
    const mesh::InspectOptions inspect{.self_intersections = !args->skip_self_intersections};
    auto report = mesh::inspectMesh(m, inspect);
    auto j = reportJson(report);
    j["file"] = args->path;
    j["format"] = read.format;
    j["read_messages"] = read.messages();
    std::string text = reportText(args->path + " (" + read.format + ")", report, read.messages());
    if (args->repair) {
      auto fixed = mesh::repairMesh(m);
      auto after = mesh::inspectMesh(m, inspect);
      j["repair_messages"] = fixed.messages();
      j["after_repair"] = reportJson(after);
      text += reportText("after repair", after, fixed.messages());
    }
    printResult(args->json, j, text);
  });
}

void addTrimCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand("trim", "Cut a scan to the region to be cast: between cutting planes (exact cuts, vertex "
                                         "properties interpolated) or where a per-vertex mask is set; the result must be "
                                         "an open tube with two boundary loops");
  struct Args {
    std::string path, output, units = "mm", mask;
    std::vector<std::string> planes;
    bool json = false, keep_all_components = false;
  };
  auto args = std::make_shared<Args>();
  cmd->add_option("MESH", args->path, "Input mesh")->required();
  cmd->add_option("-o,--output", args->output, "Output mesh (.ply keeps properties, .stl, .obj)")->required();
  auto* plane = cmd->add_option("--plane", args->planes,
                                "Cutting plane px,py,pz,nx,ny,nz (mm); the side the normal points to is kept. Repeat for "
                                "the two ends");
  auto* mask = cmd->add_option("--mask", args->mask, "Per-vertex PLY property: faces whose three vertices have it > 0.5 are kept");
  plane->excludes(mask);
  mask->excludes(plane);
  cmd->add_option("--units", args->units,
                  "Units of the input's coordinates: mm, cm, m, in or auto (mm unless only cm, m or in make it a limb of 50-1500 mm; a warning "
                  "names the choice)")->capture_default_str();
  cmd->add_flag("--keep-all-components", args->keep_all_components,
                "Do not drop the scan's smaller components (loose scan fragments) before cutting");
  cmd->add_flag("--json", args->json, "Print a JSON object of the result's figures");
  cmd->callback([args] {
    if (args->planes.empty() && args->mask.empty()) throw InputError("trim: give --plane (twice, one per end) or --mask");
    auto m = readInUnits(args->path, args->units);
    // Scans come with flipped faces, duplicates and loose fragments: repair before cutting so the
    // region's orientation and components are those of the limb.
    auto fixed = mesh::repairMesh(m, {.keep_largest_component = !args->keep_all_components});
    mesh::TriangleMesh region;
    if (!args->mask.empty()) {
      region = mesh::trimByMask(m, args->mask);
    } else {
      std::vector<mesh::CuttingPlane> planes;
      for (const auto& p : args->planes) planes.push_back(parsePlane(p));
      region = mesh::trimByPlanes(m, planes);
    }
    mesh::writeMesh(args->output, region);
    auto report = mesh::inspectMesh(region);
    auto j = reportJson(report);
    j["output"] = args->output;
    j["repair_messages"] = fixed.messages();
    printResult(args->json, j, reportText(args->output, report, fixed.messages()));
  });
}

}  // namespace castforge::cli
