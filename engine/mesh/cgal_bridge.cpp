// The one translation unit of castforge_mesh that includes CGAL (see cgal_bridge.h for why).
#include "mesh/cgal_bridge.h"

#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/IO/OBJ.h>
#include <CGAL/IO/OFF.h>
#include <CGAL/IO/STL.h>
#include <CGAL/Polygon_mesh_processing/border.h>
#include <CGAL/Polygon_mesh_processing/orient_polygon_soup.h>
#include <CGAL/Polygon_mesh_processing/remesh.h>
#include <CGAL/Polygon_mesh_processing/triangulate_hole.h>
#include <CGAL/Orthogonal_k_neighbor_search.h>
#include <CGAL/Search_traits_3.h>
#include <CGAL/Search_traits_adapter.h>
#include <CGAL/Surface_mesh.h>
#include <CGAL/boost/iterator/counting_iterator.hpp>
#include <CGAL/property_map.h>
#include <boost/iterator/function_output_iterator.hpp>
#include <stdexcept>
#include <tuple>
#include <unordered_map>
#include <CGAL/box_intersection_d.h>
#include <CGAL/intersections.h>
#include <tbb/concurrent_vector.h>
#include <tbb/parallel_for.h>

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

namespace {

using Kernel = CGAL::Exact_predicates_inexact_constructions_kernel;
using SurfaceMesh = CGAL::Surface_mesh<Kernel::Point_3>;

/// The mesh as a Surface_mesh whose vertex and face indices are castforge's (vertex i is index i).
SurfaceMesh toSurfaceMesh(const std::vector<Eigen::Vector3d>& positions, const std::vector<std::array<uint32_t, 3>>& triangles) {
  SurfaceMesh sm;
  sm.reserve(positions.size(), 3 * triangles.size() / 2 + positions.size(), triangles.size());
  for (const auto& p : positions) sm.add_vertex(Kernel::Point_3(p.x(), p.y(), p.z()));
  for (std::size_t f = 0; f < triangles.size(); ++f) {
    const auto& t = triangles[f];
    const auto face = sm.add_face(SurfaceMesh::Vertex_index(t[0]), SurfaceMesh::Vertex_index(t[1]),
                                  SurfaceMesh::Vertex_index(t[2]));
    if (face == SurfaceMesh::null_face())
      throw std::runtime_error("face " + std::to_string(f) + " makes the mesh non-manifold (repair it first)");
  }
  return sm;
}

/// Back to arrays, compacting away removed elements (vertex order kept).
void fromSurfaceMesh(SurfaceMesh& sm, std::vector<Eigen::Vector3d>& positions, std::vector<std::array<uint32_t, 3>>& triangles) {
  if (sm.has_garbage()) sm.collect_garbage();
  positions.clear();
  triangles.clear();
  positions.reserve(sm.number_of_vertices());
  for (auto v : sm.vertices()) {
    const auto& p = sm.point(v);
    positions.emplace_back(p.x(), p.y(), p.z());
  }
  triangles.reserve(sm.number_of_faces());
  for (auto f : sm.faces()) {
    std::array<uint32_t, 3> t{};
    int k = 0;
    for (auto v : CGAL::vertices_around_face(sm.halfedge(f), sm)) t[std::size_t(k++)] = uint32_t(v.idx());
    triangles.push_back(t);
  }
}

}  // namespace

std::vector<bool> cgalFillHoles(std::vector<Eigen::Vector3d>& positions, std::vector<std::array<uint32_t, 3>>& triangles,
                                const std::vector<std::vector<uint32_t>>& holes) {
  namespace PMP = CGAL::Polygon_mesh_processing;
  SurfaceMesh sm = toSurfaceMesh(positions, triangles);
  std::vector<bool> faired;
  for (const auto& loop : holes) {
    if (loop.size() < 3) throw std::runtime_error("a hole loop needs at least 3 vertices");
    // The border halfedge leaving loop[0] (its face is null: it runs along the hole).
    SurfaceMesh::Halfedge_index border;
    for (auto h : CGAL::halfedges_around_source(SurfaceMesh::Vertex_index(loop[0]), sm))
      if (sm.is_border(h)) border = h;
    if (border == SurfaceMesh::null_halfedge()) throw std::runtime_error("a hole loop's vertex is not on the boundary");
    std::vector<SurfaceMesh::Face_index> new_faces;
    std::vector<SurfaceMesh::Vertex_index> new_vertices;
    const bool ok = std::get<0>(PMP::triangulate_refine_and_fair_hole(sm, border, std::back_inserter(new_faces),
                                                                      std::back_inserter(new_vertices)));
    faired.push_back(ok);
  }
  // Adding faces and vertices leaves no garbage: existing indices stay, new ones follow.
  fromSurfaceMesh(sm, positions, triangles);
  return faired;
}

namespace {
/// Isotropic remeshing of `patch` with the edges `is_constrained` says constrained: never flipped nor
/// moved off their line; with `protect`, never split or collapsed either (CGAL then requires them no
/// longer than 4/3 of the target). Then the mesh written back.
template <class FaceRange, class IsConstrained>
void remeshPatch(SurfaceMesh& sm, const FaceRange& patch, IsConstrained is_constrained, double target_edge_mm, int iterations,
                 bool protect, std::vector<Eigen::Vector3d>& positions, std::vector<std::array<uint32_t, 3>>& triangles) {
  namespace PMP = CGAL::Polygon_mesh_processing;
  auto constrained = sm.add_property_map<SurfaceMesh::Edge_index, bool>("e:castforge_constrained", false).first;
  for (auto e : sm.edges())
    if (is_constrained(e)) constrained[e] = true;
  PMP::isotropic_remeshing(patch, target_edge_mm, sm,
                           CGAL::parameters::number_of_iterations(iterations)
                               .edge_is_constrained_map(constrained)
                               .protect_constraints(protect)
                               .relax_constraints(false));
  sm.remove_property_map(constrained);
  fromSurfaceMesh(sm, positions, triangles);
}
}  // namespace

void cgalIsotropicRemesh(std::vector<Eigen::Vector3d>& positions, std::vector<std::array<uint32_t, 3>>& triangles,
                         double target_edge_mm, int iterations) {
  namespace PMP = CGAL::Polygon_mesh_processing;
  SurfaceMesh sm = toSurfaceMesh(positions, triangles);
  std::vector<SurfaceMesh::Edge_index> border;
  PMP::border_halfedges(faces(sm), sm, boost::make_function_output_iterator([&](SurfaceMesh::Halfedge_index h) {
                          border.push_back(sm.edge(h));
                        }));
  PMP::split_long_edges(border, target_edge_mm, sm);
  remeshPatch(sm, faces(sm), [&](SurfaceMesh::Edge_index e) { return sm.is_border(e); }, target_edge_mm, iterations, true,
              positions, triangles);
}

void cgalIsotropicRemeshFaces(std::vector<Eigen::Vector3d>& positions, std::vector<std::array<uint32_t, 3>>& triangles,
                              const std::vector<char>& selected, double target_edge_mm, int iterations) {
  SurfaceMesh sm = toSurfaceMesh(positions, triangles);
  auto is_selected = [&](SurfaceMesh::Face_index f) { return f != SurfaceMesh::null_face() && selected[std::size_t(f)] != 0; };
  std::vector<SurfaceMesh::Face_index> patch;
  for (auto f : sm.faces())
    if (is_selected(f)) patch.push_back(f);
  if (patch.empty()) return;
  // The selection's outline is constrained too, so nothing outside it moves.
  remeshPatch(
      sm, patch,
      [&](SurfaceMesh::Edge_index e) {
        const auto h = sm.halfedge(e);
        return sm.is_border(e) || is_selected(sm.face(h)) != is_selected(sm.face(sm.opposite(h)));
      },
      target_edge_mm, iterations, false, positions, triangles);
}

std::vector<uint32_t> cgalNearestPoints(const std::vector<Eigen::Vector3d>& points, const std::vector<Eigen::Vector3d>& queries) {
  if (points.empty()) throw std::runtime_error("nearest points: no points to search");
  std::vector<Kernel::Point_3> cgal_points;
  cgal_points.reserve(points.size());
  for (const auto& p : points) cgal_points.emplace_back(p.x(), p.y(), p.z());
  using PointMap = CGAL::Pointer_property_map<Kernel::Point_3>::type;
  using Traits = CGAL::Search_traits_adapter<std::size_t, PointMap, CGAL::Search_traits_3<Kernel>>;
  using Search = CGAL::Orthogonal_k_neighbor_search<Traits>;
  using Tree = Search::Tree;
  PointMap point_map = CGAL::make_property_map(cgal_points);
  Tree tree(boost::counting_iterator<std::size_t>(0), boost::counting_iterator<std::size_t>(points.size()),
            Tree::Splitter(), Traits(point_map));
  tree.build();
  std::vector<uint32_t> nearest(queries.size());
  tbb::parallel_for(std::size_t(0), queries.size(), [&](std::size_t q) {
    const Kernel::Point_3 query(queries[q].x(), queries[q].y(), queries[q].z());
    Search search(tree, query, 1, 0, true, Search::Distance(point_map));
    nearest[q] = uint32_t(search.begin()->first);
  });
  return nearest;
}

}  // namespace castforge::mesh::detail
