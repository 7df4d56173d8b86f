#include "sample/body_part.h"

#include "core/error.h"
#include "core/random.h"
#include "mesh/mesh_repair.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <random>
#include <sstream>
#include <string>

namespace castforge::sample {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kTwoPi = 2 * std::numbers::pi;
constexpr std::size_t kMinTriangles = 500;
constexpr std::size_t kMaxTriangles = 20'000'000;
// Row height over in-ring spacing of an equilateral triangle.
const double kRowHeight = std::sqrt(3.0) / 2;

constexpr std::string_view kValidNames = "forearm|lower-leg|neck|wrist";

// ---- the analytic surface ----------------------------------------------------------------------

// Fritsch-Carlson derivative of the monotone cubic through the stations at station i. It only
// needs the neighbours, so the profile is evaluated without building (and allocating) a spline.
double stationSlope(const std::vector<ShapeStation>& st, double ShapeStation::*value, std::size_t i) {
  const std::size_t last = st.size() - 1;
  auto secant = [&](std::size_t k) {
    return (st[k + 1].*value - st[k].*value) / (st[k + 1].height_fraction - st[k].height_fraction);
  };
  auto width = [&](std::size_t k) { return st[k + 1].height_fraction - st[k].height_fraction; };
  if (last == 1) return secant(0);
  if (i == 0 || i == last) {
    // Three-point one-sided estimate, limited so the end interval stays monotone.
    const std::size_t k = i == 0 ? 0 : last - 1;
    const std::size_t k2 = i == 0 ? 1 : last - 2;
    const double h0 = width(k), h1 = width(k2), d0 = secant(k), d1 = secant(k2);
    double d = ((2 * h0 + h1) * d0 - h0 * d1) / (h0 + h1);
    if (d * d0 <= 0) return 0;
    if (d0 * d1 <= 0 && std::abs(d) > 3 * std::abs(d0)) d = 3 * d0;
    return d;
  }
  const double h0 = width(i - 1), h1 = width(i), d0 = secant(i - 1), d1 = secant(i);
  if (d0 * d1 <= 0) return 0;  // a local extremum stays flat instead of overshooting
  const double w1 = 2 * h1 + h0, w2 = h1 + 2 * h0;
  return (w1 + w2) / (w1 / d0 + w2 / d1);
}

double stationProfile(const std::vector<ShapeStation>& st, double ShapeStation::*value, double t) {
  t = std::clamp(t, 0.0, 1.0);
  std::size_t k = 0;
  while (k + 2 < st.size() && t > st[k + 1].height_fraction) ++k;
  const double h = st[k + 1].height_fraction - st[k].height_fraction;
  const double u = (t - st[k].height_fraction) / h;
  const double m0 = stationSlope(st, value, k) * h, m1 = stationSlope(st, value, k + 1) * h;
  const double y0 = st[k].*value, y1 = st[k + 1].*value;
  const double u2 = u * u, u3 = u2 * u;
  return (2 * u3 - 3 * u2 + 1) * y0 + (u3 - 2 * u2 + u) * m0 + (-2 * u3 + 3 * u2) * y1 + (u3 - u2) * m1;
}

// C2 fade from 1 to 0 over [0, 1], so the flattening leaves no crease in the surface.
double smootherFade(double x) {
  x = std::clamp(x, 0.0, 1.0);
  return 1 - x * x * x * (10 + x * (6 * x - 15));
}

// (1 - u^2)^3: a C2 bump, zero with two vanishing derivatives at |u| = 1.
double bump(double u) {
  if (std::abs(u) >= 1) return 0;
  const double v = 1 - u * u;
  return v * v * v;
}

// One cross-section with every height-dependent quantity already evaluated.
struct Section {
  double z;
  double a;           // semi-axis along x
  double b;           // semi-axis along y
  double flattening;  // f in y = b sin(phi) (1 + f cos^2(phi))
  double bulge_mm;    // bulge amplitude at this height
  double bulge_direction;
  double bulge_half_width;
};

Section sectionAt(const BodyPartShape& shape, double z) {
  const double t = z / shape.length_mm;
  Section s;
  s.z = z;
  s.a = 0.5 * stationProfile(shape.stations, &ShapeStation::width_mm, t);
  s.b = 0.5 * stationProfile(shape.stations, &ShapeStation::depth_mm, t);
  s.flattening = shape.flattening * smootherFade(t / shape.flattening_fraction);
  const ShapeBulge& g = shape.bulge;
  s.bulge_mm = g.amplitude_mm * bump((t - g.center_fraction) / g.half_length_fraction);
  s.bulge_direction = g.direction_rad;
  s.bulge_half_width = g.half_width_rad;
  return s;
}

Eigen::Vector2d sectionPoint(const Section& s, double phi) {
  const double c = std::cos(phi), sn = std::sin(phi);
  const double f = s.flattening;
  // For f <= 0.5, sin(phi) (1 + f cos^2 phi) peaks at exactly 1, so the depth stays 2b while the
  // +-y faces get flatter (f = 0.5: zero curvature at phi = +-pi/2).
  Eigen::Vector2d p(s.a * c, s.b * sn * (1 + f * c * c));
  if (s.bulge_mm > 0) {
    const double delta = std::remainder(phi - s.bulge_direction, kTwoPi);
    if (std::abs(delta) < s.bulge_half_width) {
      const double lobe = std::cos(0.5 * kPi * delta / s.bulge_half_width);
      // Pushing along the normal (not radially) keeps the bump's footprint on the side it belongs to.
      const Eigen::Vector2d tangent(-s.a * sn, s.b * c * (1 + f * c * c - 2 * f * sn * sn));
      const Eigen::Vector2d normal = Eigen::Vector2d(tangent.y(), -tangent.x()).normalized();
      p += s.bulge_mm * lobe * lobe * lobe * normal;
    }
  }
  return p;
}

// ---- validation ------------------------------------------------------------------------------

[[noreturn]] void invalidShape(const std::string& what) {
  throw InputError("sample shape: " + what);
}

std::string number(double v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

void validateShape(const BodyPartShape& shape) {
  if (!std::isfinite(shape.length_mm) || shape.length_mm <= 0)
    invalidShape("length_mm = " + number(shape.length_mm) + " must be > 0");
  const auto& st = shape.stations;
  if (st.size() < 2) invalidShape("needs at least 2 stations, has " + std::to_string(st.size()));
  if (st.front().height_fraction != 0 || st.back().height_fraction != 1)
    invalidShape("stations must start at height_fraction 0 and end at 1, got " +
                 number(st.front().height_fraction) + " and " + number(st.back().height_fraction));
  double smallest_axis = INFINITY;
  for (std::size_t i = 0; i < st.size(); ++i) {
    const std::string name = "stations[" + std::to_string(i) + "]";
    if (i > 0 && !(st[i].height_fraction > st[i - 1].height_fraction))
      invalidShape(name + ".height_fraction = " + number(st[i].height_fraction) +
                   " must be greater than the previous station's " + number(st[i - 1].height_fraction));
    if (!std::isfinite(st[i].width_mm) || st[i].width_mm <= 0)
      invalidShape(name + ".width_mm = " + number(st[i].width_mm) + " must be > 0");
    if (!std::isfinite(st[i].depth_mm) || st[i].depth_mm <= 0)
      invalidShape(name + ".depth_mm = " + number(st[i].depth_mm) + " must be > 0");
    smallest_axis = std::min({smallest_axis, st[i].width_mm, st[i].depth_mm});
  }
  if (!(shape.flattening >= 0 && shape.flattening <= 0.5))
    invalidShape("flattening = " + number(shape.flattening) + " must be in [0, 0.5]");
  if (!(shape.flattening_fraction > 0) || !std::isfinite(shape.flattening_fraction))
    invalidShape("flattening_fraction = " + number(shape.flattening_fraction) + " must be > 0");
  const ShapeBulge& g = shape.bulge;
  // A bulge beyond a quarter of the thinnest axis could fold the offset curve onto itself.
  if (!(g.amplitude_mm >= 0 && g.amplitude_mm <= 0.25 * smallest_axis))
    invalidShape("bulge.amplitude_mm = " + number(g.amplitude_mm) + " must be in [0, " +
                 number(0.25 * smallest_axis) + "] (a quarter of the smallest station axis)");
  if (!(g.half_length_fraction > 0) || !std::isfinite(g.half_length_fraction))
    invalidShape("bulge.half_length_fraction = " + number(g.half_length_fraction) + " must be > 0");
  if (!(g.half_width_rad > 0 && g.half_width_rad <= kPi / 2))
    invalidShape("bulge.half_width_rad = " + number(g.half_width_rad) + " must be in (0, pi/2]");
  if (!std::isfinite(g.center_fraction) || !std::isfinite(g.direction_rad))
    invalidShape("bulge.center_fraction and bulge.direction_rad must be finite");
  const ShapeOpening& o = shape.opening;
  if (o.present) {
    if (!(o.half_length_mm > 0) || !(o.half_width_mm > 0) || !std::isfinite(o.half_length_mm) || !std::isfinite(o.half_width_mm))
      invalidShape("opening.half_length_mm and opening.half_width_mm must be > 0");
    // It must stay clear of both ends, or it would merge with an end loop.
    const double z = o.center_fraction * shape.length_mm;
    if (!(z - o.half_length_mm > 5 && z + o.half_length_mm < shape.length_mm - 5) || !std::isfinite(o.direction_rad))
      invalidShape("opening.center_fraction = " + number(o.center_fraction) + " puts the opening within 5 mm of an end");
  }
}

void validateTarget(std::size_t target_triangles) {
  if (target_triangles < kMinTriangles || target_triangles > kMaxTriangles)
    throw InputError("sample: target_triangles = " + std::to_string(target_triangles) +
                     " is out of range [" + std::to_string(kMinTriangles) + ", " +
                     std::to_string(kMaxTriangles) + "]");
}

// ---- meshing ---------------------------------------------------------------------------------

// Cumulative "rows per ring vertex" along z: J(z) = integral of sqrt(1 + slope^2) / perimeter.
// A ring of n vertices has spacing perimeter / n, so an equilateral row advances
// kRowHeight * perimeter / (n * sqrt(1 + slope^2)) in z, and n * J(L) / kRowHeight rows fill the tube.
struct RowDensity {
  std::vector<double> z;
  std::vector<double> cumulative;
  double total() const { return cumulative.back(); }

  double heightAt(double j) const {
    const auto it = std::lower_bound(cumulative.begin(), cumulative.end(), j);
    if (it == cumulative.begin()) return z.front();
    if (it == cumulative.end()) return z.back();
    const std::size_t k = static_cast<std::size_t>(it - cumulative.begin());
    const double u = (j - cumulative[k - 1]) / (cumulative[k] - cumulative[k - 1]);
    return z[k - 1] + u * (z[k] - z[k - 1]);
  }
};

RowDensity rowDensity(const BodyPartShape& shape) {
  constexpr int kSteps = 256;   // along z; the profile is smooth, this is far finer than needed
  constexpr int kAround = 256;  // around each section
  const double L = shape.length_mm;
  const double dz = 1e-3 * L;
  std::vector<Eigen::Vector2d> p(kAround), lo(kAround), hi(kAround);
  std::vector<double> density(kSteps + 1);
  RowDensity r;
  r.z.resize(kSteps + 1);
  for (int g = 0; g <= kSteps; ++g) {
    const double z = L * g / kSteps;
    const double z_lo = std::max(0.0, z - dz), z_hi = std::min(L, z + dz);
    const Section s = sectionAt(shape, z), s_lo = sectionAt(shape, z_lo), s_hi = sectionAt(shape, z_hi);
    for (int j = 0; j < kAround; ++j) {
      const double phi = kTwoPi * j / kAround;
      p[j] = sectionPoint(s, phi);
      lo[j] = sectionPoint(s_lo, phi);
      hi[j] = sectionPoint(s_hi, phi);
    }
    double perimeter = 0, slope2 = 0;
    for (int j = 0; j < kAround; ++j) {
      const Eigen::Vector2d& next = p[(j + 1) % kAround];
      const Eigen::Vector2d chord = next - p[j];
      const double len = chord.norm();
      // Only the normal component of d(point)/dz tilts the surface; the tangential part is the
      // parametrisation sliding along the section.
      const Eigen::Vector2d normal(chord.y() / len, -chord.x() / len);
      const Eigen::Vector2d rate = 0.5 * ((hi[j] + hi[(j + 1) % kAround]) - (lo[j] + lo[(j + 1) % kAround])) /
                                   (z_hi - z_lo);
      const double slope = rate.dot(normal);
      perimeter += len;
      slope2 += slope * slope * len;
    }
    slope2 /= perimeter;
    r.z[g] = z;
    density[g] = std::sqrt(1 + slope2) / perimeter;
  }
  r.cumulative.resize(kSteps + 1);
  r.cumulative[0] = 0;
  for (int g = 1; g <= kSteps; ++g)
    r.cumulative[g] = r.cumulative[g - 1] + 0.5 * (density[g - 1] + density[g]) * (r.z[g] - r.z[g - 1]);
  return r;
}

std::size_t rowsFor(std::size_t n, double total_density) {
  const double rows = std::round(static_cast<double>(n) * total_density / kRowHeight);
  return std::max<std::size_t>(1, static_cast<std::size_t>(rows));
}

// Places n vertices uniformly in arc length around the section, the first at arc length
// offset * perimeter / n from phi = 0.
void placeRing(const Section& s, std::size_t n, double offset, std::vector<double>& phi_table,
               std::vector<double>& arc_table, Eigen::Vector3d* out) {
  const std::size_t m = phi_table.size() - 1;
  Eigen::Vector2d prev = sectionPoint(s, 0);
  arc_table[0] = 0;
  for (std::size_t j = 1; j <= m; ++j) {
    const Eigen::Vector2d q = sectionPoint(s, phi_table[j]);
    arc_table[j] = arc_table[j - 1] + (q - prev).norm();
    prev = q;
  }
  const double step = arc_table[m] / static_cast<double>(n);
  std::size_t j = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const double target = (static_cast<double>(i) + offset) * step;
    while (j + 1 < m && arc_table[j + 1] < target) ++j;
    const double u = (target - arc_table[j]) / (arc_table[j + 1] - arc_table[j]);
    const double phi = phi_table[j] + u * (phi_table[j + 1] - phi_table[j]);
    const Eigen::Vector2d q = sectionPoint(s, phi);
    out[i] = Eigen::Vector3d(q.x(), q.y(), s.z);
  }
}

/// Leaves out the faces whose centroids lie inside shape.opening's ellipse, and the vertices left
/// without a face. The ellipse is many edges across, so the faces left out around any vertex are
/// contiguous and the new boundary is one manifold loop.
void cutOpening(const BodyPartShape& shape, mesh::TriangleMesh& m) {
  const ShapeOpening& o = shape.opening;
  const double zc = o.center_fraction * shape.length_mm;
  const Eigen::Vector3d centre = surfacePoint(shape, zc, o.direction_rad);
  std::vector<char> keep(m.faceCount(), 1);
  for (std::size_t f = 0; f < m.faceCount(); ++f) {
    const auto& t = m.triangles[f];
    const Eigen::Vector3d c = (m.positions[t[0]] + m.positions[t[1]] + m.positions[t[2]]) / 3;
    if (c.head<2>().dot(centre.head<2>()) <= 0) continue;  // the other side of the limb
    const double along = (c.z() - zc) / o.half_length_mm;
    const double across = (c.head<2>() - centre.head<2>()).norm() / o.half_width_mm;
    if (along * along + across * across < 1) keep[f] = 0;
  }
  mesh::keepFaces(m, keep);
  mesh::removeUnusedVertices(m);
}

}  // namespace

BodyPart parseBodyPart(std::string_view name) {
  if (name == "forearm") return BodyPart::Forearm;
  if (name == "lower-leg") return BodyPart::LowerLeg;
  if (name == "neck") return BodyPart::Neck;
  if (name == "wrist") return BodyPart::Wrist;
  throw InputError("unknown body part \"" + std::string(name) + "\": expected " + std::string(kValidNames));
}

std::string_view bodyPartName(BodyPart part) {
  switch (part) {
    case BodyPart::Forearm: return "forearm";
    case BodyPart::LowerLeg: return "lower-leg";
    case BodyPart::Neck: return "neck";
    case BodyPart::Wrist: return "wrist";
  }
  throw Error("unknown body part enumerator " + std::to_string(static_cast<int>(part)));
}

BodyPartShape nominalShape(BodyPart part) {
  BodyPartShape s;
  s.part = part;
  switch (part) {
    case BodyPart::Forearm:
      // Wrist (just proximal to the styloids) to just below the elbow crease. The forearm stays
      // slim distally and fills out in the proximal third where the muscle bellies sit.
      s.length_mm = 250;
      s.stations = {{0.00, 55, 40}, {0.20, 59, 43}, {0.45, 70, 53}, {0.70, 85, 68}, {1.00, 95, 80}};
      s.flattening = 0.4;  // the wrist's flat dorsal and volar faces
      s.flattening_fraction = 0.3;
      // Flexor / brachioradialis mass on the volar (-y) side of the proximal half.
      s.bulge = {0.72, 0.24, 4.0, -kPi / 2, 70 * kPi / 180};
      break;
    case BodyPart::LowerLeg:
      // Just above the malleoli to just below the knee (tibial tuberosity).
      s.length_mm = 330;
      s.stations = {{0.00, 65, 60}, {0.20, 70, 62}, {0.45, 92, 78}, {0.70, 115, 97}, {1.00, 105, 100}};
      // Gastrocnemius / soleus calf at the back (-y): 97 + 8 = 105 mm deep at 70 %.
      s.bulge = {0.70, 0.30, 8.0, -kPi / 2, 85 * kPi / 180};
      break;
    case BodyPart::Neck:
      // Base (above the clavicles) to below the jaw line; circumference ~36 cm at mid-height,
      // flaring toward the shoulders.
      s.length_mm = 100;
      s.stations = {{0.00, 130, 118}, {0.30, 122, 111.5}, {0.60, 120, 110}, {1.00, 119, 109}};
      // Laryngeal prominence at the front (+y).
      s.bulge = {0.60, 0.25, 3.0, kPi / 2, 30 * kPi / 180};
      break;
    case BodyPart::Wrist:
      // A wrist splint's surface: mid-palm (over the metacarpals) across the wrist crease to the
      // middle of the forearm, with the thumb's opening on the radial (+x) side at the thumb's base.
      s.length_mm = 200;
      s.stations = {{0.00, 84, 30}, {0.18, 80, 38}, {0.32, 58, 40}, {0.55, 62, 44}, {1.00, 76, 58}};
      s.flattening = 0.45;  // the flat palm and back of the hand
      s.flattening_fraction = 0.45;
      // The thenar eminence on the palm's (-y) radial side.
      s.bulge = {0.14, 0.12, 3.0, -kPi / 2 + 0.7, 40 * kPi / 180};
      s.opening = {true, 0.17, 0.0, 16, 13};
      break;
  }
  return s;
}

BodyPartShape individualShape(BodyPart part, uint64_t seed) {
  BodyPartShape s = nominalShape(part);
  if (seed == 0) return s;
  std::mt19937_64 rng(seed);
  auto uniform = [&rng] { return unitInterval(rng); };  // the same shape on every platform
  auto factor = [&uniform](double spread) { return 1 + spread * (2 * uniform() - 1); };
  // One statement per draw: the order of the draws is part of the format.
  s.length_mm *= factor(0.06);
  const double width_scale = factor(0.045);
  const double depth_scale = factor(0.045);
  for (ShapeStation& st : s.stations) {
    // A global build (+-4.5 %) and a local wobble (+-1.5 %) stay within +-6 % at every station.
    st.width_mm *= width_scale * factor(0.015);
    st.depth_mm *= depth_scale * factor(0.015);
  }
  s.flattening = std::min(0.5, s.flattening * factor(0.2));
  s.bulge.center_fraction += 0.06 * (2 * uniform() - 1);
  s.bulge.half_length_fraction *= factor(0.15);
  s.bulge.amplitude_mm *= factor(0.3);
  return s;
}

Eigen::Vector3d surfacePoint(const BodyPartShape& shape, double z, double phi) {
  const Eigen::Vector2d p = sectionPoint(sectionAt(shape, z), phi);
  return {p.x(), p.y(), z};
}

SectionSize sectionSize(const BodyPartShape& shape, double z) {
  // A multiple of 4, so the +-x and +-y parameter angles are sampled exactly.
  constexpr int kAround = 4096;
  const Section s = sectionAt(shape, z);
  Eigen::Vector2d lo(INFINITY, INFINITY), hi(-INFINITY, -INFINITY);
  Eigen::Vector2d first = sectionPoint(s, 0), prev = first;
  double perimeter = 0;
  for (int j = 0; j < kAround; ++j) {
    const Eigen::Vector2d q = j == 0 ? first : sectionPoint(s, kTwoPi * j / kAround);
    lo = lo.cwiseMin(q);
    hi = hi.cwiseMax(q);
    perimeter += (q - prev).norm();
    prev = q;
  }
  perimeter += (first - prev).norm();
  return {hi.x() - lo.x(), hi.y() - lo.y(), perimeter};
}

mesh::TriangleMesh generateSample(BodyPart part, const SampleOptions& options) {
  validateTarget(options.target_triangles);
  return generateSample(individualShape(part, options.seed), options.target_triangles);
}

mesh::TriangleMesh generateSample(const BodyPartShape& shape, std::size_t target_triangles) {
  validateTarget(target_triangles);
  validateShape(shape);
  const RowDensity density = rowDensity(shape);

  // Faces = 2 n rows with rows ~ n J / kRowHeight, so n ~ sqrt(target kRowHeight / (2 J)); the
  // rounding of rows makes the count jump, so try the neighbours and keep the closest.
  const double target = static_cast<double>(target_triangles);
  const double n_guess = std::sqrt(target * kRowHeight / (2 * density.total()));
  const std::size_t n_lo = static_cast<std::size_t>(std::max(3.0, std::floor(n_guess) - 3));
  std::size_t n = n_lo;
  double best = INFINITY;
  for (std::size_t c = n_lo; c <= n_lo + 7; ++c) {
    const double miss = std::abs(2.0 * static_cast<double>(c * rowsFor(c, density.total())) - target);
    if (miss < best) best = miss, n = c;
  }
  const std::size_t rows = rowsFor(n, density.total());

  mesh::TriangleMesh m;
  m.positions.resize(n * (rows + 1));
  const std::size_t table_size = std::max<std::size_t>(1024, 4 * n);
  std::vector<double> phi_table(table_size + 1), arc_table(table_size + 1);
  for (std::size_t j = 0; j <= table_size; ++j)
    phi_table[j] = kTwoPi * static_cast<double>(j) / static_cast<double>(table_size);
  for (std::size_t k = 0; k <= rows; ++k) {
    // Rows are equally spaced in J, which is the adapted spacing rescaled to end exactly at z = L.
    const double z = k == 0      ? 0.0
                     : k == rows ? shape.length_mm
                                 : density.heightAt(density.total() * static_cast<double>(k) /
                                                    static_cast<double>(rows));
    placeRing(sectionAt(shape, z), n, (k % 2) ? 0.5 : 0.0, phi_table, arc_table, &m.positions[k * n]);
  }

  m.triangles.reserve(2 * n * rows);
  for (std::size_t k = 0; k < rows; ++k) {
    const auto lower = static_cast<uint32_t>(k * n), upper = static_cast<uint32_t>((k + 1) * n);
    for (uint32_t i = 0; i < n; ++i) {
      const uint32_t next = (i + 1 == n) ? 0 : i + 1;
      const uint32_t a = lower + i, a1 = lower + next, b = upper + i, b1 = upper + next;
      // The half-step offset alternates, so the diagonal alternates with it and every triangle
      // spans one spacing on one ring and its apex sits midway on the other.
      if (k % 2 == 0) {
        m.triangles.push_back({a, a1, b});
        m.triangles.push_back({b, a1, b1});
      } else {
        m.triangles.push_back({a, b1, b});
        m.triangles.push_back({a, a1, b1});
      }
    }
  }
  if (shape.opening.present) cutOpening(shape, m);
  return m;
}

}  // namespace castforge::sample
