#include "inner/sheet.h"

#include <CGAL/Constrained_Delaunay_triangulation_2.h>
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/Triangulation_face_base_with_info_2.h>
#include <CGAL/Triangulation_vertex_base_with_info_2.h>
#include <clipper.hpp>

#include <algorithm>
#include <cmath>
#include <list>
#include <map>
#include <numbers>

#include "core/checks.h"
#include "core/error.h"

namespace castforge::inner {

void validate(const SheetOptions& o, std::string_view path) {
  check::positive(o.thickness_mm, path, "thickness_mm");
  check::positive(o.joint_disk_radius_mm, path, "joint_disk_radius_mm");
  check::nonNegative(o.border_width_mm, path, "border_width_mm");
  check::positive(o.stitch_spacing_mm, path, "stitch_spacing_mm");
  check::nonNegative(o.stitch_hole_diameter_mm, path, "stitch_hole_diameter_mm");
  if (o.border_width_mm > 0 && !(o.stitch_hole_diameter_mm < o.border_width_mm))
    check::fail(path, "stitch_hole_diameter_mm", o.stitch_hole_diameter_mm, "must be below border_width_mm (the hole sits in the border)");
  check::atLeast(o.circle_segments, 8, path, "circle_segments");
}

namespace {

constexpr double kScale = 1e4;  // Clipper's integer grid: 0.1 um

ClipperLib::IntPoint toInt(const Eigen::Vector2d& p) {
  return {ClipperLib::cInt(std::llround(p.x() * kScale)), ClipperLib::cInt(std::llround(p.y() * kScale))};
}
Eigen::Vector2d fromInt(const ClipperLib::IntPoint& p) { return {double(p.X) / kScale, double(p.Y) / kScale}; }

ClipperLib::Path circle(const Eigen::Vector2d& c, double r, int segments) {
  ClipperLib::Path path;
  for (int k = 0; k < segments; ++k) {
    const double a = 2 * std::numbers::pi * k / segments;
    path.push_back(toInt(c + r * Eigen::Vector2d(std::cos(a), std::sin(a))));
  }
  return path;
}

void collect(const ClipperLib::PolyNode& node, Sheet& sheet) {
  for (const ClipperLib::PolyNode* child : node.Childs) {
    Outline o;
    o.hole = child->IsHole();
    for (const auto& p : child->Contour) o.points.push_back(fromInt(p));
    for (std::size_t i = 0; i < o.points.size(); ++i) o.length_mm += (o.points[(i + 1) % o.points.size()] - o.points[i]).norm();
    if (!o.hole) ++sheet.parts;
    sheet.area_mm2 += ClipperLib::Area(child->Contour) / (kScale * kScale);
    sheet.outlines.push_back(std::move(o));
    collect(*child, sheet);
  }
}

// The sheet's solid: the outlines' constrained Delaunay triangulation, faces inside at odd nesting
// depth, as top and bottom caps joined by walls along every outline.
mesh::TriangleMesh extrude(const Sheet& sheet, double thickness) {
  using K = CGAL::Exact_predicates_inexact_constructions_kernel;
  struct FaceInfo {
    int depth = -1;
  };
  using Vb = CGAL::Triangulation_vertex_base_with_info_2<uint32_t, K>;
  using Fb = CGAL::Constrained_triangulation_face_base_2<K, CGAL::Triangulation_face_base_with_info_2<FaceInfo, K>>;
  using Tds = CGAL::Triangulation_data_structure_2<Vb, Fb>;
  using CDT = CGAL::Constrained_Delaunay_triangulation_2<K, Tds, CGAL::Exact_predicates_tag>;
  CDT cdt;
  std::vector<std::vector<CDT::Vertex_handle>> handles;
  for (const Outline& o : sheet.outlines) {
    std::vector<CDT::Vertex_handle> h;
    for (const auto& p : o.points) h.push_back(cdt.insert(K::Point_2(p.x(), p.y())));
    for (std::size_t i = 0; i < h.size(); ++i)
      if (h[i] != h[(i + 1) % h.size()]) cdt.insert_constraint(h[i], h[(i + 1) % h.size()]);
    handles.push_back(std::move(h));
  }
  // Nesting depth by flood fill from the infinite face, +1 across each constraint.
  std::list<CDT::Edge> border;
  const auto fill = [&](CDT::Face_handle start, int depth) {
    std::list<CDT::Face_handle> queue{start};
    while (!queue.empty()) {
      CDT::Face_handle f = queue.front();
      queue.pop_front();
      if (f->info().depth != -1) continue;
      f->info().depth = depth;
      for (int i = 0; i < 3; ++i) {
        CDT::Face_handle n = f->neighbor(i);
        if (n->info().depth != -1) continue;
        if (cdt.is_constrained(CDT::Edge(f, i))) border.push_back(CDT::Edge(f, i));
        else queue.push_back(n);
      }
    }
  };
  fill(cdt.infinite_face(), 0);
  while (!border.empty()) {
    const CDT::Edge e = border.front();
    border.pop_front();
    CDT::Face_handle n = e.first->neighbor(e.second);
    if (n->info().depth == -1) fill(n, e.first->info().depth + 1);
  }
  mesh::TriangleMesh m;
  uint32_t next = 0;
  for (auto v = cdt.finite_vertices_begin(); v != cdt.finite_vertices_end(); ++v) {
    v->info() = next++;
    m.positions.emplace_back(v->point().x(), v->point().y(), 0.0);
  }
  const uint32_t n = next;
  for (uint32_t i = 0; i < n; ++i) m.positions.emplace_back(m.positions[i].x(), m.positions[i].y(), thickness);
  for (auto f = cdt.finite_faces_begin(); f != cdt.finite_faces_end(); ++f) {
    if (f->info().depth % 2 != 1) continue;
    const uint32_t a = f->vertex(0)->info(), b = f->vertex(1)->info(), c = f->vertex(2)->info();  // counter-clockwise
    m.triangles.push_back({a + n, b + n, c + n});  // top, normal +z
    m.triangles.push_back({a, c, b});              // bottom, normal -z
  }
  // Walls: each constrained edge between an inside and an outside face, outward.
  for (auto f = cdt.finite_faces_begin(); f != cdt.finite_faces_end(); ++f) {
    if (f->info().depth % 2 != 1) continue;
    for (int i = 0; i < 3; ++i) {
      CDT::Face_handle g = f->neighbor(i);
      if (g->info().depth % 2 == 1 && !cdt.is_infinite(g)) continue;
      // Edge opposite vertex i, counter-clockwise in f: (i+1, i+2); outside lies to its right.
      const uint32_t a = f->vertex((i + 1) % 3)->info(), b = f->vertex((i + 2) % 3)->info();
      m.triangles.push_back({a, b + n, a + n});
      m.triangles.push_back({a, b, b + n});
    }
  }
  return m;
}

}  // namespace

Sheet buildSheet(const Linkage& L, const std::vector<Eigen::Vector2d>& u, const SheetOptions& o) {
  validate(o, "inner.sheet");
  if (u.size() != L.joints.size()) throw InputError("sheet: one planar position per joint expected");
  ClipperLib::Paths pieces;
  for (const auto& t : L.triangles) {
    ClipperLib::Path p = {toInt(u[t[0]]), toInt(u[t[1]]), toInt(u[t[2]])};
    if (!ClipperLib::Orientation(p)) ClipperLib::ReversePath(p);
    pieces.push_back(std::move(p));
  }
  // Disks at every joint shared by two triangles (the hinges) and at the free corners, so every
  // corner is rounded the same.
  for (const auto& p : u) pieces.push_back(circle(p, o.joint_disk_radius_mm, o.circle_segments));

  Sheet sheet;
  ClipperLib::Paths holes;
  Eigen::Vector2d centre = Eigen::Vector2d::Zero();
  for (const auto& p : u) centre += p;
  centre /= double(std::max<std::size_t>(u.size(), 1));
  if (o.border_width_mm > 0)
    for (int side = 0; side < 2; ++side) {
      const std::vector<uint32_t>& seam = L.seam_joints[side];
      if (seam.size() < 2) continue;
      // The border's centre line: the seam joints moved outward (away from the sheet's centre, across
      // the seam's direction) by the joint disk's radius plus half the border.
      std::vector<Eigen::Vector2d> line;
      const double shift = o.joint_disk_radius_mm + 0.5 * o.border_width_mm - 0.25 * o.joint_disk_radius_mm;
      for (std::size_t i = 0; i < seam.size(); ++i) {
        const Eigen::Vector2d a = u[seam[i == 0 ? 0 : i - 1]], b = u[seam[std::min(i + 1, seam.size() - 1)]];
        Eigen::Vector2d normal(-(b - a).y(), (b - a).x());
        if (normal.norm() == 0) continue;
        normal.normalize();
        if (normal.dot(u[seam[i]] - centre) < 0) normal = -normal;
        line.push_back(u[seam[i]] + shift * normal);
      }
      ClipperLib::Path open;
      for (const auto& p : line) open.push_back(toInt(p));
      ClipperLib::ClipperOffset offset;
      offset.AddPath(open, ClipperLib::jtRound, ClipperLib::etOpenRound);
      ClipperLib::Paths strip;
      offset.Execute(strip, 0.5 * o.border_width_mm * kScale);
      pieces.insert(pieces.end(), strip.begin(), strip.end());
      // Stitch holes every stitch_spacing_mm along the centre line, from half a spacing in.
      if (o.stitch_hole_diameter_mm > 0) {
        double length = 0;
        for (std::size_t i = 0; i + 1 < line.size(); ++i) length += (line[i + 1] - line[i]).norm();
        const int count = std::max(1, int(std::floor(length / o.stitch_spacing_mm)));
        const double step = length / count;
        double at = 0.5 * step, walked = 0;
        for (std::size_t i = 0; i + 1 < line.size() && at < length; ++i) {
          const double seg = (line[i + 1] - line[i]).norm();
          while (at <= walked + seg && at < length) {
            const Eigen::Vector2d c = line[i] + (line[i + 1] - line[i]) * ((at - walked) / std::max(seg, 1e-12));
            holes.push_back(circle(c, 0.5 * o.stitch_hole_diameter_mm, o.circle_segments));
            ++sheet.stitch_holes;
            at += step;
          }
          walked += seg;
        }
      }
    }
  ClipperLib::Clipper clipper;
  clipper.AddPaths(pieces, ClipperLib::ptSubject, true);
  ClipperLib::Paths united;
  clipper.Execute(ClipperLib::ctUnion, united, ClipperLib::pftNonZero, ClipperLib::pftNonZero);
  ClipperLib::Clipper cut;
  cut.StrictlySimple(true);  // no two outlines touch: the extrusion stays manifold
  cut.AddPaths(united, ClipperLib::ptSubject, true);
  cut.AddPaths(holes, ClipperLib::ptClip, true);
  ClipperLib::PolyTree tree;
  cut.Execute(ClipperLib::ctDifference, tree, ClipperLib::pftNonZero, ClipperLib::pftNonZero);
  collect(tree, sheet);
  if (sheet.outlines.empty()) throw Error("sheet: the linkage has no outline");
  sheet.min = sheet.outlines[0].points[0];
  sheet.max = sheet.min;
  for (const auto& ol : sheet.outlines)
    for (const auto& p : ol.points) sheet.min = sheet.min.cwiseMin(p), sheet.max = sheet.max.cwiseMax(p);
  sheet.solid = extrude(sheet, o.thickness_mm);
  return sheet;
}

}  // namespace castforge::inner
