#include "fea/fea_output.h"

#include <openvdb/io/Stream.h>
#include <openvdb/openvdb.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <sstream>
#include <string>
#include <tuple>
#include <unordered_map>

#include "core/atomic_file.h"
#include "core/content_id.h"
#include "core/error.h"
#include "core/text.h"

namespace castforge::fea {

namespace {

using Vec3 = Eigen::Vector3d;

void requireSizes(const HexLevel& level, const std::vector<double>& element_values,
                  const std::vector<Eigen::Vector3d>& nodal) {
  if (element_values.size() != level.elementCount())
    throw InputError("von Mises stress has " + std::to_string(element_values.size()) + " values for " +
                     std::to_string(level.elementCount()) + " elements");
  if (nodal.size() != level.nodeCount())
    throw InputError("displacement has " + std::to_string(nodal.size()) + " vectors for " +
                     std::to_string(level.nodeCount()) + " nodes");
}

uint64_t coordKey(int64_t i, int64_t j, int64_t k) {
  return (uint64_t(i & 0x1FFFFF) << 42) | (uint64_t(j & 0x1FFFFF) << 21) | uint64_t(k & 0x1FFFFF);
}

/// The q-quantile of ascending values by linear interpolation at position q (n - 1).
double sortedQuantile(const std::vector<double>& sorted, double q) {
  const double pos = q * double(sorted.size() - 1);
  const std::size_t lo = std::size_t(std::floor(pos));
  if (lo + 1 >= sorted.size()) return sorted.back();
  return sorted[lo] + (pos - double(lo)) * (sorted[lo + 1] - sorted[lo]);
}

}  // namespace

double quantile(std::vector<double> values, double q) {
  CASTFORGE_ASSERT(!values.empty() && q >= 0 && q <= 1, "quantile of a non-empty set, q in [0, 1]");
  std::sort(values.begin(), values.end());
  return sortedQuantile(values, q);
}

StressPercentiles stressPercentiles(const std::vector<double>& element_values) {
  if (element_values.empty()) throw InputError("stress percentiles of no voxels");
  for (std::size_t e = 0; e < element_values.size(); ++e)
    if (!std::isfinite(element_values[e]))
      throw InputError("von Mises stress of element " + std::to_string(e) + " is " + formatNumber(element_values[e]));
  std::vector<double> sorted = element_values;
  std::sort(sorted.begin(), sorted.end());
  StressPercentiles p;
  p.p50 = sortedQuantile(sorted, 0.5);
  p.p99 = sortedQuantile(sorted, 0.99);
  p.p999 = sortedQuantile(sorted, 0.999);
  p.max = sorted.back();
  p.count = sorted.size();
  return p;
}

std::vector<Vec3> elementDisplacement(const HexLevel& level,
                                      const std::vector<Eigen::Vector3d>& nodal_displacement_mm) {
  if (nodal_displacement_mm.size() != level.nodeCount())
    throw InputError("displacement has " + std::to_string(nodal_displacement_mm.size()) + " vectors for " +
                     std::to_string(level.nodeCount()) + " nodes");
  std::vector<Vec3> out(level.elementCount(), Vec3::Zero());
  for (std::size_t e = 0; e < level.elementCount(); ++e) {
    for (int c = 0; c < 8; ++c) {
      out[e] += nodal_displacement_mm[level.element_nodes[8 * e + std::size_t(c)]];
    }
    out[e] /= 8.0;
  }
  return out;
}

SurfaceSample sampleToSurface(const HexLevel& level, const std::vector<double>& element_von_mises_mpa,
                              const std::vector<Eigen::Vector3d>& nodal_displacement_mm,
                              const mesh::TriangleMesh& surface) {
  requireSizes(level, element_von_mises_mpa, nodal_displacement_mm);
  const std::vector<Vec3> u = elementDisplacement(level, nodal_displacement_mm);
  std::unordered_map<uint64_t, uint32_t> element_at;
  element_at.reserve(level.elementCount());
  for (std::size_t e = 0; e < level.elementCount(); ++e) {
    const IntCoord& c = level.element_coords[e];
    element_at.emplace(coordKey(c[0], c[1], c[2]), uint32_t(e));
  }
  const double h = level.element_size_mm;
  SurfaceSample out;
  out.von_mises_mpa.assign(surface.vertexCount(), 0.0);
  out.displacement_mm.assign(surface.vertexCount(), Vec3::Zero());
  for (std::size_t v = 0; v < surface.vertexCount(); ++v) {
    // Voxel (i, j, k) has its centre at index coordinate g = (i, j, k).
    const Vec3 g = (surface.positions[v] - level.origin_mm) / h - Vec3::Constant(0.5);
    bool found = false;
    for (double reach : {1.0, 2.0}) {
      double vm = -1;
      Vec3 sum = Vec3::Zero();
      int count = 0;
      int64_t lo[3], hi[3];
      for (int a = 0; a < 3; ++a) {
        lo[a] = int64_t(std::ceil(g[a] - reach - 1e-9));
        hi[a] = int64_t(std::floor(g[a] + reach + 1e-9));
      }
      for (int64_t k = lo[2]; k <= hi[2]; ++k)
        for (int64_t j = lo[1]; j <= hi[1]; ++j)
          for (int64_t i = lo[0]; i <= hi[0]; ++i) {
            auto it = element_at.find(coordKey(i, j, k));
            if (it == element_at.end()) continue;
            vm = std::max(vm, element_von_mises_mpa[it->second]);
            sum += u[it->second];
            ++count;
          }
      if (count) {
        out.von_mises_mpa[v] = vm;
        out.displacement_mm[v] = sum / double(count);
        found = true;
        break;
      }
    }
    if (!found) ++out.unsampled;
  }
  return out;
}

namespace {

/// OpenVDB draws a random UUID for every file it writes (the header's 36-character "xxxxxxxx-xxxx-
/// ...") and offers no way to set it: it is replaced by one derived from the rest of the file, so the
/// same fields give the same bytes.
void replaceFileUuid(std::string& bytes, const std::filesystem::path& path) {
  // The header: magic (8 bytes), file version (4), library version (4 + 4), "has grid offsets" (1),
  // then the UUID as text. Found by its shape in the header rather than trusted to that offset.
  auto isUuidAt = [&](std::size_t at) {
    if (at + 36 > bytes.size()) return false;
    for (std::size_t i = 0; i < 36; ++i) {
      const char c = bytes[at + i];
      const bool dash = i == 8 || i == 13 || i == 18 || i == 23;
      if (dash ? c != '-' : !std::isxdigit(static_cast<unsigned char>(c))) return false;
    }
    return true;
  };
  std::size_t at = std::string::npos;
  for (std::size_t i = 0; i < std::min<std::size_t>(bytes.size(), 64) && at == std::string::npos; ++i)
    if (isUuidAt(i)) at = i;
  if (at == std::string::npos) throw Error(path.string() + ": OpenVDB's header has no file UUID where it was expected");
  ContentHash hash;
  hash.add(bytes.data(), at).add(bytes.data() + at + 36, bytes.size() - at - 36);
  const std::string uuid = hash.uuid();
  bytes.replace(at, 36, uuid);
}

}  // namespace

void writeFieldsVdb(const std::filesystem::path& path, const HexLevel& level,
                    const std::vector<double>& element_von_mises_mpa,
                    const std::vector<Eigen::Vector3d>& nodal_displacement_mm) {
  requireSizes(level, element_von_mises_mpa, nodal_displacement_mm);
  openvdb::initialize();
  const double h = level.element_size_mm;
  openvdb::math::Transform::Ptr transform = openvdb::math::Transform::createLinearTransform(h);
  const Vec3 centre0 = level.origin_mm + Vec3::Constant(0.5 * h);
  transform->postTranslate(openvdb::Vec3d(centre0.x(), centre0.y(), centre0.z()));

  const std::vector<Vec3> u = elementDisplacement(level, nodal_displacement_mm);
  openvdb::FloatGrid::Ptr stress = openvdb::FloatGrid::create(0.0f);
  openvdb::FloatGrid::Ptr displacement = openvdb::FloatGrid::create(0.0f);
  {
    auto sa = stress->getAccessor();
    auto da = displacement->getAccessor();
    for (std::size_t e = 0; e < level.elementCount(); ++e) {
      const IntCoord& c = level.element_coords[e];
      const openvdb::Coord ijk(c[0], c[1], c[2]);
      sa.setValueOn(ijk, float(element_von_mises_mpa[e]));
      da.setValueOn(ijk, float(u[e].norm()));
    }
  }
  for (auto [grid, name, unit] :
       {std::tuple{stress, "von_mises_mpa", "MPa"}, std::tuple{displacement, "displacement_mm", "mm"}}) {
    grid->setName(name);
    grid->setTransform(transform->copy());
    grid->insertMeta("unit", openvdb::StringMetadata(unit));
  }
  openvdb::GridPtrVec grids{stress, displacement};
  std::ostringstream buffer;
  openvdb::io::Stream(buffer).write(grids);
  std::string bytes = std::move(buffer).str();
  replaceFileUuid(bytes, path);
  writeFileAtomically(path, [&](std::ostream& os) { os.write(bytes.data(), std::streamsize(bytes.size())); });
}

}  // namespace castforge::fea
