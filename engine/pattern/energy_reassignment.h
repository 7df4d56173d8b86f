#pragma once
// @brief Step 2 of the modified Lloyd method (thermal-comfort paper, Eq. 7): energy-driven
// reassignment of cell-boundary triangles to a neighbouring cell, in parallel by colour classes.
// Vulkan kernel shaders/energy_reassignment.comp and its native (TBB) twin, bit-identical.
//
//   castforge::pattern::HollowedVoronoi hvt(mesh, 1.5);
//   castforge::pattern::EnergyReassignment kernel(hvt, face_C, face_rho, gpu::Backend::Auto);  // colouring: once
//   auto field = solver.solvePoints(generators);                          // kernel 1
//   auto state = kernel.initialState(field, generators, field.face_label);
//   std::size_t moves = kernel.run(field, generators, 75.0, 3, state);    // state.face_cell, d2, cut, cut_count
//
// A move of face f to the cell j of an edge-neighbour changes E = E_P + lambda E_T by
//   rho_f A_f (d2(f, j) - d2_f) + lambda * (the exact change of the band integral of C),
// and f takes its most negative move below -1e-12 max(1, d2_f) A_f. d2(f, j) is the squared distance
// from f's centroid to generator j: the mean of f's corners' distances to j where j is in their
// best-two labels, else the straight line. The faces are coloured once (constructor) so that two faces
// of one colour never read or write each other's state; a pass runs the colour classes in order, all
// faces of a class at once. The result is therefore that of a sequential sweep in class order,
// independent of threads and backend. Method, colouring rule, exactness and timings:
// docs/energy-reassignment.md.

#include <cstddef>
#include <cstdint>
#include <memory>
#include <vector>

#include "gpu/backend.h"
#include "pattern/geodesic_voronoi.h"
#include "pattern/hollowed_voronoi.h"

namespace castforge::pattern {

/// The state a reassignment updates in place. All arrays are indexed like the HollowedVoronoi's mesh.
struct ReassignmentState {
  std::vector<uint32_t> face_cell;  ///< #F, the cell (generator index) of each face
  std::vector<float> d2;            ///< #F, mm^2, squared distance from the centroid to its own generator
  std::vector<uint8_t> cut;         ///< #E (MeshTopology edges), 1 = cell boundary or surface boundary
  std::vector<uint32_t> cut_count;  ///< #F, cut edges within r of the centroid (> 0 = in the band P)
};

class EnergyReassignment {
 public:
  /// `face_C` and `face_rho` are per face (#F): the sensitivity C and density rho at the centroid.
  /// `hvt` (and its mesh) must outlive this object. Builds the colouring and, for the Vulkan
  /// backend, uploads the mesh arrays. Wrong sizes or non-finite values throw InputError.
  EnergyReassignment(const HollowedVoronoi& hvt, const std::vector<double>& face_C, const std::vector<double>& face_rho,
                     gpu::Backend backend);
  ~EnergyReassignment();

  /// Up to `passes` passes over all faces (every face of a cell boundary evaluates its moves and
  /// takes the best); stops after the first pass without a move (the following ones could not move
  /// either). Returns the number of moves applied. `field` and `generators` are those `state` was
  /// built from: d2 of a new cell is read from the field's best-two labels. Throws InputError for
  /// sizes that do not match the mesh, a cell index not below generators.size(), a negative or
  /// non-finite lambda or negative passes.
  /// `min_owned_neighbors` (1-3): a move that raises E_P (paid for by the band alone) is only taken
  /// when the target cell owns at least this many of the face's edge-neighbours; 1 = no restriction.
  std::size_t run(const GeodesicField& field, const std::vector<GeodesicSource>& generators, double lambda, int passes,
                  ReassignmentState& state, int min_owned_neighbors = 1);

  /// The state of a tessellation: d2 of each face to its own cell (the same float arithmetic the
  /// moves use), cut and cut_count from face_cell.
  ReassignmentState initialState(const GeodesicField& field, const std::vector<GeodesicSource>& generators,
                                 const std::vector<uint32_t>& face_cell) const;
  /// Recomputes state.cut and state.cut_count from state.face_cell.
  void initializeCuts(ReassignmentState& state) const;

  /// GPU timestamps of the last run, first to last, summed over its submissions (0 on cpu).
  double lastGpuMilliseconds() const;
  gpu::Backend backend() const;
  std::size_t colourCount() const;
  /// #F: the colour of each face. A pass runs colour 0's faces, then colour 1's, ...
  const std::vector<uint32_t>& faceColours() const;

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

}  // namespace castforge::pattern
