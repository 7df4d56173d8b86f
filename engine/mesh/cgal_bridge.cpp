// The one translation unit of castforge_mesh that includes CGAL (see cgal_bridge.h for why).
#include "mesh/cgal_bridge.h"

#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/IO/OBJ.h>
#include <CGAL/IO/OFF.h>
#include <CGAL/IO/STL.h>
#include <CGAL/Polygon_mesh_processing/orient_polygon_soup.h>
#include <CGAL/box_intersection_d.h>
#include <CGAL/intersections.h>
#include <tbb/concurrent_vector.h>

#include <algorithm>
#include <exception>
#include <sstream>

namespace castforge::mesh::detail {
namespace {

using Kernel = CGAL::Epick;
using Point = Kernel::Point_3;

std::vector<Point> toCgal(const std::vector<Eigen::Vector3d>& positions) {
  std::vector<Point> points;
  points.reserve(positions.size());
  for (const auto& p : positions) points.emplace_back(p.x(), p.y(), p.z());
  return points;
}

struct DuplicationRecorder : CGAL::Polygon_mesh_processing::Default_orientation_visitor {
  // The orienter copies its visitor, so the record lives outside it.
  std::vector<std::pair<uint32_t, uint32_t>>* copies = nullptr;
  void duplicated_vertex(std::size_t original, std::size_t copy) {
    copies->emplace_back(static_cast<uint32_t>(original), static_cast<uint32_t>(copy));
  }
};

// The soup counterpart of CGAL's internal do_faces_intersect (CGAL 5.5 offers self-intersection
// tests only on face graphs, and castforge must inspect non-manifold soups that no face graph can
// hold): neighbors sharing a vertex or an edge by index do not count as intersecting unless they
// really overlap beyond it.
class SoupFaceTest {
 public:
  SoupFaceTest(const std::vector<Point>& points, const std::vector<std::array<uint32_t, 3>>& triangles)
      : points_(points), triangles_(triangles) {}

  bool intersect(uint32_t f, uint32_t g) const {
    const auto& a = triangles_[f];
    const auto& b = triangles_[g];
    int shared = 0, ia[3] = {0, 0, 0}, ib[3] = {0, 0, 0};
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j)
        if (a[i] == b[j]) {
          ia[shared] = i;
          ib[shared] = j;
          ++shared;
        }
    const Kernel::Triangle_3 ta(p(a[0]), p(a[1]), p(a[2])), tb(p(b[0]), p(b[1]), p(b[2]));
    switch (shared) {
      case 0:
        return CGAL::do_intersect(ta, tb);
      case 1: {
        // Two triangles through one common corner meet in more than that corner exactly when the edge
        // of one opposite the corner touches the other.
        const int i = ia[0], j = ib[0];
        const Kernel::Segment_3 sa(p(a[(i + 1) % 3]), p(a[(i + 2) % 3])), sb(p(b[(j + 1) % 3]), p(b[(j + 2) % 3]));
        return CGAL::do_intersect(ta, sb) || CGAL::do_intersect(tb, sa);
      }
      case 2: {
        // Sharing an edge, non-coplanar triangles meet only in it; coplanar ones overlap when their
        // third corners lie on the same side of it.
        const Point& s = p(a[ia[0]]);
        const Point& t = p(a[ia[1]]);
        const Point& pa = p(a[3 - ia[0] - ia[1]]);
        const Point& pb = p(b[3 - ib[0] - ib[1]]);
        return CGAL::coplanar(s, t, pa, pb) && CGAL::coplanar_orientation(s, t, pa, pb) == CGAL::POSITIVE;
      }
      default:
        return false;  // the same corners: a duplicate face, counted as such by the caller
    }
  }

 private:
  const Point& p(uint32_t v) const { return points_[v]; }
  const std::vector<Point>& points_;
  const std::vector<std::array<uint32_t, 3>>& triangles_;
};

}  // namespace

bool cgalReadSoup(CgalFormat format, const std::string& content, CgalSoup& soup, std::string& failure) {
  std::vector<Point> points;
  std::vector<std::vector<std::size_t>> polygons;
  std::istringstream is(content);
  bool ok = false;
  try {
    switch (format) {
      case CgalFormat::kAsciiStl: ok = CGAL::IO::read_STL(is, points, polygons); break;
      case CgalFormat::kObj: ok = CGAL::IO::read_OBJ(is, points, polygons); break;
      case CgalFormat::kOff: ok = CGAL::IO::read_OFF(is, points, polygons); break;
    }
  } catch (const std::exception& e) {
    failure = e.what();
    return false;
  }
  if (!ok) return false;
  soup.points.clear();
  soup.points.reserve(points.size());
  for (const auto& q : points) soup.points.emplace_back(q.x(), q.y(), q.z());
  soup.polygons = std::move(polygons);
  return true;
}

std::vector<std::pair<uint32_t, uint32_t>> cgalOrientSoup(std::vector<Eigen::Vector3d>& positions,
                                                          std::vector<std::array<uint32_t, 3>>& triangles) {
  std::vector<Point> points = toCgal(positions);
  std::vector<std::pair<uint32_t, uint32_t>> copies;
  DuplicationRecorder recorder;
  recorder.copies = &copies;
  CGAL::Polygon_mesh_processing::orient_polygon_soup(points, triangles, CGAL::parameters::visitor(recorder));
  for (const auto& [original, copy] : copies) {
    (void)copy;
    positions.push_back(positions[original]);
  }
  return copies;
}

std::vector<std::array<uint32_t, 2>> cgalSelfIntersections(const std::vector<Eigen::Vector3d>& positions,
                                                           const std::vector<std::array<uint32_t, 3>>& triangles,
                                                           const std::vector<char>& skip) {
  using Box = CGAL::Box_intersection_d::Box_with_info_d<double, 3, uint32_t,
                                                        CGAL::Box_intersection_d::ID_FROM_BOX_ADDRESS>;
  const std::vector<Point> points = toCgal(positions);
  std::vector<Box> boxes;
  boxes.reserve(triangles.size());
  for (std::size_t f = 0; f < triangles.size(); ++f) {
    if (skip[f]) continue;
    const auto& t = triangles[f];
    // The exact test below needs non-collinear corners; the caller's degeneracy test is relative, this
    // one exact, so a face both let through cannot reach a predicate's precondition.
    if (CGAL::collinear(points[t[0]], points[t[1]], points[t[2]])) continue;
    boxes.emplace_back(points[t[0]].bbox() + points[t[1]].bbox() + points[t[2]].bbox(), static_cast<uint32_t>(f));
  }
  std::vector<const Box*> box_pointers;
  box_pointers.reserve(boxes.size());
  for (const Box& b : boxes) box_pointers.push_back(&b);

  const SoupFaceTest test(points, triangles);
  tbb::concurrent_vector<std::array<uint32_t, 2>> found;
  auto report = [&](const Box* a, const Box* b) {
    const uint32_t f = a->info(), g = b->info();
    if (test.intersect(f, g)) found.push_back({std::min(f, g), std::max(f, g)});
  };
  // 2000 is CGAL's own cutoff in Polygon_mesh_processing::self_intersections.
  CGAL::box_self_intersection_d<CGAL::Parallel_if_available_tag>(box_pointers.begin(), box_pointers.end(), report,
                                                                 std::ptrdiff_t(2000));
  std::vector<std::array<uint32_t, 2>> pairs(found.begin(), found.end());
  std::sort(pairs.begin(), pairs.end());
  return pairs;
}

}  // namespace castforge::mesh::detail
