#pragma once
// The band surface P of a Voronoi pattern on the forearm sample: `cells` generators at the centroids
// of evenly strided faces (a fixed, spread-out choice standing in for the Lloyd-optimized pattern,
// which does not change what the solid stage sees), the cell-boundary distance and the iso-line cut
// at r, all by the pattern stage's own code on the native backend.
#include <cstdint>
#include <vector>

#include "pattern/band_surface.h"
#include "pattern/geodesic_voronoi.h"
#include "sample/body_part.h"

namespace castforge::test {

inline mesh::TriangleMesh forearmBand(std::size_t triangles, std::size_t cells, double r) {
  sample::SampleOptions sample_options;
  sample_options.target_triangles = triangles;
  const mesh::TriangleMesh skin = sample::generateSample(sample::BodyPart::Forearm, sample_options);
  pattern::GeodesicVoronoiOptions options;
  options.backend = gpu::Backend::Cpu;
  pattern::GeodesicVoronoiSolver solver(skin, options);
  std::vector<pattern::GeodesicSource> sources;
  // Every stride-th face, jittered within its stride by a fixed hash, spreads the generators over the
  // whole arm (deterministically; some cells are merged or tiny, which the solid stage must survive).
  const std::size_t stride = skin.faceCount() / cells;
  for (std::size_t k = 0; k < cells; ++k) {
    const std::size_t f = (k * stride + (k * 7919) % stride) % skin.faceCount();
    const auto& t = skin.triangles[f];
    sources.push_back({uint32_t(f), (skin.positions[t[0]] + skin.positions[t[1]] + skin.positions[t[2]]) / 3});
  }
  const pattern::GeodesicField field = solver.solvePoints(sources);
  const std::vector<float> distance = pattern::cellBoundaryDistance(solver, skin, field.face_label);
  return pattern::cutBandSurface(skin, field.face_label, distance, r);
}

}  // namespace castforge::test
