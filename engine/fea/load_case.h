#pragma once
// @brief Load cases of the voxel FEA: supports and loads on regions of the voxelized solid's surface,
// from a JSON file (docs/fea.md, "Load-case JSON") or the 3-point bending preset of the
// thermal-comfort paper, turned into the per-node LoadCase the solver takes; and the check that every
// part of the solid is held (a free part makes the stiffness matrix singular).
//
//   using namespace castforge::fea;
//   LoadCaseSpec spec = readLoadCase("load_case.json");     // or: spec.three_point = ThreePointBending{};
//   LoadCaseReport report;
//   LoadCase loads = buildLoadCase(level, spec, &surface, &report);
//   SupportCheck check = findUnsupportedComponents(level, loads);
//   if (!check.ok()) throw castforge::InputError(check.message());
//
// Supports and loads act on contact patches, never on single nodes: a region selects the exposed
// faces (the square faces of active voxels whose neighbour across them is inactive) of the voxel solid
// it covers; a support holds its displacement components on every node of those faces, a load is a
// uniform traction over them: the total force divided by the patch area, i.e. force / #faces per face
// and a quarter of that on each of the face's four nodes (exact for the bilinear face: the nodal sums
// reproduce the total force). Units: mm, N.

#include <Eigen/Core>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "fea/voxel_grid.h"
#include "mesh/triangle_mesh.h"

namespace castforge::fea {

enum class RegionShape {
  kBox,       ///< axis-aligned box min_mm..max_mm: exposed faces whose centre lies inside (bounds included)
  kSphere,    ///< exposed faces whose centre lies within radius_mm of center_mm
  kVertices,  ///< exposed faces whose nearest vertex of the solid's surface mesh is in the set (see buildLoadCase)
};

/// Bits of LoadCase::fixed_mask.
inline constexpr uint8_t kHoldX = 1, kHoldY = 2, kHoldZ = 4, kHoldAll = 7;

/// One region of a load case: where (shape) and what (a support, or a load).
struct RegionSpec {
  std::string label;  ///< for messages: "regions[2]" or "regions[2] (\"wrist\")"
  std::string name;   ///< the JSON "name", may be empty
  RegionShape shape = RegionShape::kBox;
  Eigen::Vector3d min_mm = Eigen::Vector3d::Zero(), max_mm = Eigen::Vector3d::Zero();  ///< kBox
  Eigen::Vector3d center_mm = Eigen::Vector3d::Zero();                                 ///< kSphere
  double radius_mm = 0;                                                                ///< kSphere
  std::vector<uint32_t> vertices;  ///< kVertices: indices into the surface mesh
  std::string vertex_property;     ///< kVertices: or the vertices whose property value is > 0
  /// A support: the displacement components held at 0 (kHoldAll = fixed, one bit = roller). 0 = a load.
  uint8_t held_axes = 0;
  Eigen::Vector3d load_n = Eigen::Vector3d::Zero();  ///< a load: the total force, N
  bool isSupport() const { return held_axes != 0; }
};

/// The 3-point bending set-up of the thermal-comfort paper's structural test, on the voxel solid.
/// The limb axis is the principal axis of largest variance of the voxel centres; s = position along
/// it. Two supports on the side opposite the load, centred at support_fraction x length from each end;
/// the load at mid-length on `side`, pushing towards -side. The load patch is patch_width_mm wide along the
/// axis and spans the part across: it is the outermost exposed face of every voxel column along the
/// side axis, seen from that side (what a straight rig nose pressed onto the part touches), whose
/// centre lies within patch_width / 2 of the patch's s; the supports are chosen the same way over
/// support_width_mm (one voxel row by default: a line). Both supports are rollers holding only the
/// side axis (the component normal to the rig); the rigid modes they leave free (translation across
/// the side axis, rotation about it) are removed by the fewest extra constraints, at one node each:
/// the two other components at the node nearest support_1's centre, and one component at the node
/// nearest support_2's centre. Those carry no force (statically determinate), so the part is the
/// simply supported beam of the rig, not a clamped one.
struct ThreePointBending {
  double load_n = 200;      ///< total load, N, > 0
  std::string side = "+y";  ///< "+x", "-x", "+y", "-y", "+z" or "-z": the loaded side; the load pushes towards -side
  double support_fraction = 0.15;  ///< support centres from each end, fraction of the length, in (0, 0.5)
  double patch_width_mm = 10;      ///< width of the load's contact patch along the axis, mm, > 0
  /// Width of each support's contact along the axis, mm, >= 0; 0 (default): one voxel row, the line
  /// contact of a roller. Wider supports restrain the part's turning: at 10 mm a 30 mm rod deflects
  /// half of a simply supported beam.
  double support_width_mm = 0;
  /// The limb axis' direction (mesh::limbAxis of the cast region, which the design passes); none: the
  /// principal axis of the voxel centres (castforge fea on a solid alone).
  std::optional<Eigen::Vector3d> limb_direction;
  /// The rig turned about the limb axis by this angle from `side` (degrees, right-handed about the
  /// axis): the load then acts from d = side's direction rotated so. Where d is a grid axis (0, and
  /// 90 degrees on a limb along a grid axis) the preset is exactly as above with that axis as the side.
  /// Elsewhere (45 degrees) no grid axis is normal to the rig: the patches are the outermost exposed
  /// faces seen from +d (load) and -d (supports) in columns along d, the load acts along -d, and each
  /// support line holds both components across the limb (the grid axes other than the one nearest
  /// the limb axis), one node of support_1 the third: a support line that does not slip round the
  /// limb; still simply supported along it (docs/fea.md "Rotated rigs").
  double direction_deg = 0;
};

/// Throws InputError "<path>.<field> = <value> ..." for a non-positive load or patch width, a support
/// fraction outside (0, 0.5) or an unknown side.
void validate(const ThreePointBending& preset, std::string_view path);

struct LoadCaseSpec {
  std::string source = "load case";  ///< file name or description, starts every message
  std::vector<RegionSpec> regions;
  std::optional<ThreePointBending> three_point;
};

/// Parses a load-case JSON document (schema in docs/fea.md). Throws InputError naming the source, the
/// field and the value: "load_case.json: regions[2].radius_mm = -1: must be positive". Unknown keys are
/// errors too (a typo must not silently drop a support).
LoadCaseSpec parseLoadCase(std::string_view json_text, const std::string& source);
/// Reads and parses a load-case file; the source in messages is the path.
LoadCaseSpec readLoadCase(const std::filesystem::path& path);
/// "+y" -> (axis 1, sign +1); anything else throws InputError naming `field` and the value.
std::pair<int, int> parseSide(const std::string& side, const std::string& field);

/// What buildLoadCase applied, region by region (the preset's regions are "support_1", "support_2", "load").
struct RegionReport {
  std::string label;
  std::string kind;       ///< "fixed", "roller x|y|z", "held xz", ... or "load"
  std::size_t faces = 0;  ///< exposed voxel faces in the patch
  std::size_t nodes = 0;  ///< distinct nodes of those faces
  double area_mm2 = 0;    ///< patch area
  Eigen::Vector3d centroid_mm = Eigen::Vector3d::Zero();  ///< of the patch's face centres
  Eigen::Vector3d force_n = Eigen::Vector3d::Zero();      ///< applied total (loads)
};
struct ThreePointReport {
  Eigen::Vector3d axis = Eigen::Vector3d::UnitZ();        ///< unit limb axis (largest component positive)
  Eigen::Vector3d centroid_mm = Eigen::Vector3d::Zero();  ///< of the voxel centres; s = 0 there
  double s_min_mm = 0, s_max_mm = 0;                      ///< extent of the exposed faces' centres along the axis
  double support_s_mm[2] = {0, 0};                        ///< centres of support_1 and support_2 (rollers)
  /// The single nodes that remove the rollers' free rigid modes, and the components held there
  /// ("xz" at support_1 and "x" at support_2 for side y and axis z).
  Eigen::Vector3d pin_node_mm[2] = {Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()};
  std::string pin_held[2];
  double load_s_mm = 0;
  /// The loaded side: +y = (1, +1); for a rotated rig off the grid axes, the grid axis nearest it.
  int side_axis = 1, side_sign = 1;
  Eigen::Vector3d direction = Eigen::Vector3d::UnitY();  ///< unit: the loaded side's outward direction d
  bool grid_aligned = true;  ///< d is a grid axis: the supports are rollers along it
  double length() const { return s_max_mm - s_min_mm; }
};
struct LoadCaseReport {
  std::vector<RegionReport> regions;
  std::optional<ThreePointReport> three_point;
  std::vector<std::string> warnings;  ///< e.g. part of a load falls on held displacement components
};

/// Turns the spec into nodal boundary conditions and forces on `level`. `surface` is the solid's surface
/// mesh (mm, the mesh that was voxelized), needed only by vertex-set regions: an exposed face belongs
/// to a vertex set when its nearest surface vertex is in the set and lies within 2 voxels plus one mean
/// edge length of the face centre. Throws InputError naming the region when it selects no exposed face,
/// when a vertex index or property is invalid, and for invalid preset parameters.
LoadCase buildLoadCase(const HexLevel& level, const LoadCaseSpec& spec, const mesh::TriangleMesh* surface = nullptr,
                       LoadCaseReport* report = nullptr);

/// A connected part of the solid (elements sharing a node) that its supports do not hold.
struct UnsupportedComponent {
  std::size_t voxels = 0;
  double volume_mm3 = 0;
  Eigen::Vector3d bbox_min_mm = Eigen::Vector3d::Zero(), bbox_max_mm = Eigen::Vector3d::Zero();
  std::size_t held_dofs = 0;  ///< constrained displacement components on its nodes (0: no support at all)
  int free_modes = 6;         ///< rigid-body modes (of 6) the constraints leave free
  std::string
      free_description;  ///< e.g. "translation x, translation z, rotation about (0, 1, 0) through (12, 3, 140) mm"
  Eigen::Vector3d force_n = Eigen::Vector3d::Zero();  ///< sum of the loads on its nodes
  std::vector<uint32_t> elements;                     ///< its elements, ascending
};
struct SupportCheck {
  std::size_t components = 0;                     ///< connected components of the solid
  std::vector<UnsupportedComponent> unsupported;  ///< largest first
  bool ok() const { return unsupported.empty(); }
  /// One message for the user listing every unsupported component with its size and location.
  std::string message() const;
};

/// For each connected component of elements (two elements are connected when they share a node),
/// checks that its constrained displacement components remove all six rigid-body modes: the 6 x 6 Gram
/// matrix of the constraints on rigid motions u(x) = t + w x (x - c) must have full rank (a held
/// component d at node x removes the motion with t_d + (w x (x - c))_d != 0). This catches a part with
/// no support, supports that hold only one direction (rollers all along y leave translation in x and z
/// and rotation about y free), and supports on a single line of nodes (rotation about that line).
/// It does not catch a mechanism inside a component (parts joined at a single node or edge of a voxel,
/// which the stiffness matrix holds only weakly).
SupportCheck findUnsupportedComponents(const HexLevel& level, const LoadCase& load_case);

/// `grid` without the voxels of check.unsupported (a check on buildHexLevel(grid), whose elements are
/// the grid's voxels in order): what is left when loose pieces that carry no load are dropped. The
/// caller decides which pieces may go (none loaded or held, some component left) and checks again.
VoxelGrid withoutUnsupported(const VoxelGrid& grid, const SupportCheck& check);

/// Per element (#M, 0/1): whether it lies near the patches, i.e. one of its nodes is at most
/// floor(distance_mm / voxel size) steps from a held or loaded node, a step joining two nodes of one
/// element (through the solid, Chebyshev-like): distance 0 marks the voxels touching the patches, and
/// each voxel size more adds a layer. The stress there is the contact's (docs/fea.md, "Peak stress and
/// the patches").
std::vector<char> patchNeighbourhood(const HexLevel& level, const LoadCase& load_case, double distance_mm);
/// The same from any seed nodes (#N, non-zero = seed): the elements with a node at most
/// floor(distance_mm / voxel size) such steps from a seed.
std::vector<char> nodeNeighbourhood(const HexLevel& level, const std::vector<char>& seed_nodes, double distance_mm);

}  // namespace castforge::fea
