#include "thermal/camera_registration.h"

#include <Eigen/Geometry>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <functional>
#include <limits>
#include <numeric>
#include <unordered_map>

#include <nlohmann/json.hpp>

#include <fstream>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/output_folder.h"
#include "core/text.h"
#include "mesh/mesh_topology.h"
#include "thermal/depth_raster.h"
#include "thermal/flir.h"
#include "thermal/thermal_mapping.h"
#include "thermal/thermal_projection.h"

namespace castforge::thermal {

namespace {

constexpr double kDeg = 3.14159265358979323846 / 180;

// ---------------------------------------------------------------------------------------------
// The pose in the limb's cylindrical frame.

// x = [angle_deg, height_mm, distance_mm, yaw_deg, pitch_deg, roll_deg, log_focal]
using Params = std::array<double, 7>;

struct PoseModel {
  RigFrame frame;
  CameraIntrinsics intrinsics;  // the view's (focal scaled by exp(x[6]))
  double hint_height_fraction = 0.5;

  Camera camera(const Params& x) const {
    Camera c;
    c.intrinsics = intrinsics;
    const double scale = std::exp(x[6]);
    c.intrinsics.fx *= scale;
    c.intrinsics.fy *= scale;
    const Eigen::Vector3d centre = frame.target(hint_height_fraction) + x[1] * frame.direction + x[2] * frame.radial(x[0]);
    const Eigen::Matrix3d delta = (Eigen::AngleAxisd(x[5] * kDeg, Eigen::Vector3d::UnitZ()) *
                                   Eigen::AngleAxisd(x[3] * kDeg, Eigen::Vector3d::UnitY()) *
                                   Eigen::AngleAxisd(x[4] * kDeg, Eigen::Vector3d::UnitX()))
                                      .toRotationMatrix();
    c.rotation = delta * frame.lookAtAxis(x[0]);
    c.translation = -c.rotation * centre;
    return c;
  }
};

// ---------------------------------------------------------------------------------------------
// Masks, contours and their distance fields at one image scale.

struct Level {
  double scale = 1;  // of the full-size image
  int width = 0, height = 0;
  std::vector<uint8_t> image_mask;
  cv::Mat image_contour_distance;  // CV_32F, pixels of this level
  std::vector<cv::Point> image_contour;
  std::size_t image_area = 0;
  const mesh::TriangleMesh* mesh = nullptr;  // the scan at this level's detail
};

// Pixels of a mask with a 4-neighbour outside it, image borders excluded (a limb running out of the
// picture has no contour there).
std::vector<cv::Point> contourPixels(const std::vector<uint8_t>& mask, int w, int h) {
  std::vector<cv::Point> out;
  for (int y = 1; y + 1 < h; ++y)
    for (int x = 1; x + 1 < w; ++x) {
      const std::size_t i = std::size_t(y) * std::size_t(w) + std::size_t(x);
      if (!mask[i]) continue;
      if (!mask[i - 1] || !mask[i + 1] || !mask[i - std::size_t(w)] || !mask[i + std::size_t(w)]) out.emplace_back(x, y);
    }
  return out;
}

cv::Mat distanceToPixels(const std::vector<cv::Point>& pixels, int w, int h) {
  cv::Mat seeds(h, w, CV_8U, cv::Scalar(255));
  for (const auto& p : pixels) seeds.at<uint8_t>(p) = 0;
  cv::Mat distance;
  cv::distanceTransform(seeds, distance, cv::DIST_L2, cv::DIST_MASK_PRECISE);
  return distance;
}

// The scan's silhouette through an ideal pinhole: every triangle filled at the pixel centres it covers.
void renderSilhouette(const mesh::TriangleMesh& mesh, const Camera& camera, int w, int h, std::vector<uint8_t>& mask) {
  mask.assign(std::size_t(w) * std::size_t(h), 0);
  const auto& k = camera.intrinsics;
  std::vector<Eigen::Vector2d> px(mesh.vertexCount());
  std::vector<uint8_t> in_front(mesh.vertexCount());
  for (std::size_t i = 0; i < mesh.vertexCount(); ++i) {
    const Eigen::Vector3d c = camera.toCamera(mesh.positions[i]);
    in_front[i] = c.z() > kNearPlaneMm;
    px[i] = {k.fx * c.x() / c.z() + k.cx, k.fy * c.y() / c.z() + k.cy};
  }
  for (const auto& t : mesh.triangles) {
    if (!in_front[t[0]] || !in_front[t[1]] || !in_front[t[2]]) continue;
    const Eigen::Vector2d &a = px[t[0]], &b = px[t[1]], &c = px[t[2]];
    const int x0 = std::max(0, int(std::ceil(std::min({a.x(), b.x(), c.x()}))));
    const int x1 = std::min(w - 1, int(std::floor(std::max({a.x(), b.x(), c.x()}))));
    const int y0 = std::max(0, int(std::ceil(std::min({a.y(), b.y(), c.y()}))));
    const int y1 = std::min(h - 1, int(std::floor(std::max({a.y(), b.y(), c.y()}))));
    if (x0 > x1 || y0 > y1) continue;
    const double area = (b.x() - a.x()) * (c.y() - a.y()) - (b.y() - a.y()) * (c.x() - a.x());
    // Only the skin facing the camera: the inside of an open tube seen through its end is not skin.
    // (Counter-clockwise seen from outside is clockwise in image coordinates, whose y points down.)
    if (!(area < 0)) continue;
    const double s = area > 0 ? 1 : -1;
    for (int y = y0; y <= y1; ++y)
      for (int x = x0; x <= x1; ++x) {
        const double e0 = s * ((b.x() - a.x()) * (y - a.y()) - (b.y() - a.y()) * (x - a.x()));
        const double e1 = s * ((c.x() - b.x()) * (y - b.y()) - (c.y() - b.y()) * (x - b.x()));
        const double e2 = s * ((a.x() - c.x()) * (y - c.y()) - (a.y() - c.y()) * (x - c.x()));
        if (e0 >= 0 && e1 >= 0 && e2 >= 0) mask[std::size_t(y) * std::size_t(w) + std::size_t(x)] = 1;
      }
  }
}

struct Fit {
  double cost = 0;  // full-size pixels
  double iou = 0;
};

CameraIntrinsics scaled(const CameraIntrinsics& k, double s, int w, int h) {
  CameraIntrinsics out = k;
  out.fx *= s;
  out.fy *= s;
  out.cx = (k.cx + 0.5) * s - 0.5;
  out.cy = (k.cy + 0.5) * s - 0.5;
  out.width = w;
  out.height = h;
  out.distortion = {};
  return out;
}

Fit evaluate(const Level& level, const Camera& full_camera, double truncation_px) {
  Camera c = full_camera;
  c.intrinsics = scaled(full_camera.intrinsics, level.scale, level.width, level.height);
  std::vector<uint8_t> model;
  renderSilhouette(*level.mesh, c, level.width, level.height, model);
  const double tau = truncation_px * level.scale;
  std::size_t both = 0, either = 0;
  for (std::size_t i = 0; i < model.size(); ++i) {
    both += model[i] & level.image_mask[i];
    either += model[i] | level.image_mask[i];
  }
  Fit fit;
  fit.iou = either ? double(both) / double(either) : 0;
  const std::vector<cv::Point> model_contour = contourPixels(model, level.width, level.height);
  if (model_contour.empty()) {
    fit.cost = truncation_px;
    return fit;
  }
  double a = 0;
  for (const auto& p : model_contour) a += std::min<double>(level.image_contour_distance.at<float>(p), tau);
  a /= double(model_contour.size());
  const cv::Mat model_distance = distanceToPixels(model_contour, level.width, level.height);
  double b = 0;
  for (const auto& p : level.image_contour) b += std::min<double>(model_distance.at<float>(p), tau);
  b /= double(std::max<std::size_t>(1, level.image_contour.size()));
  fit.cost = 0.5 * (a + b) / level.scale;
  return fit;
}

// ---------------------------------------------------------------------------------------------
// Nelder-Mead over the free parameters (in units of their steps).

struct Minimum {
  Params x{};
  double value = 0;
  bool converged = false;
  int evaluations = 0;
};

Minimum nelderMead(const std::function<double(const Params&)>& f, const Params& x0, const Params& step, const std::vector<int>& free,
                   int max_evaluations, double tolerance) {
  const int n = int(free.size());
  std::vector<Params> simplex(std::size_t(n + 1), x0);
  for (int i = 0; i < n; ++i) simplex[std::size_t(i + 1)][std::size_t(free[std::size_t(i)])] += step[std::size_t(free[std::size_t(i)])];
  std::vector<double> values(std::size_t(n + 1));
  int evaluations = 0;
  for (std::size_t i = 0; i < simplex.size(); ++i) values[i] = f(simplex[i]), ++evaluations;
  bool converged = false;
  while (evaluations < max_evaluations) {
    std::vector<std::size_t> order(simplex.size());
    std::iota(order.begin(), order.end(), std::size_t(0));
    std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return values[a] < values[b]; });
    std::vector<Params> s2;
    std::vector<double> v2;
    for (std::size_t i : order) s2.push_back(simplex[i]), v2.push_back(values[i]);
    simplex.swap(s2);
    values.swap(v2);
    if (values.back() - values.front() < tolerance) {
      converged = true;
      break;
    }
    Params centroid{};
    for (int i = 0; i < n; ++i)
      for (int j : free) centroid[std::size_t(j)] += simplex[std::size_t(i)][std::size_t(j)] / n;
    for (std::size_t j = 0; j < centroid.size(); ++j)
      if (std::find(free.begin(), free.end(), int(j)) == free.end()) centroid[j] = x0[j];
    auto along = [&](double t) {
      Params p = centroid;
      for (int j : free) p[std::size_t(j)] = centroid[std::size_t(j)] + t * (simplex.back()[std::size_t(j)] - centroid[std::size_t(j)]);
      return p;
    };
    const Params reflected = along(-1);
    const double fr = f(reflected);
    ++evaluations;
    if (fr < values.front()) {
      const Params expanded = along(-2);
      const double fe = f(expanded);
      ++evaluations;
      if (fe < fr)
        simplex.back() = expanded, values.back() = fe;
      else
        simplex.back() = reflected, values.back() = fr;
    } else if (fr < values[values.size() - 2]) {
      simplex.back() = reflected, values.back() = fr;
    } else {
      const Params contracted = fr < values.back() ? along(-0.5) : along(0.5);
      const double fc = f(contracted);
      ++evaluations;
      if (fc < std::min(fr, values.back())) {
        simplex.back() = contracted, values.back() = fc;
      } else {  // shrink towards the best
        for (std::size_t i = 1; i < simplex.size(); ++i) {
          for (int j : free) simplex[i][std::size_t(j)] = simplex[0][std::size_t(j)] + 0.5 * (simplex[i][std::size_t(j)] - simplex[0][std::size_t(j)]);
          values[i] = f(simplex[i]);
          ++evaluations;
        }
      }
    }
  }
  const std::size_t best = std::size_t(std::min_element(values.begin(), values.end()) - values.begin());
  return {simplex[best], values[best], converged, evaluations};
}

// ---------------------------------------------------------------------------------------------
// The scan at lower detail for the coarse levels: vertices clustered on a grid (each cluster at the
// mean of its vertices), triangles whose corners fall in three clusters kept. A silhouette only.

mesh::TriangleMesh clusteredMesh(const mesh::TriangleMesh& mesh, double cell_mm) {
  struct Key {
    int64_t x, y, z;
    bool operator==(const Key& o) const { return x == o.x && y == o.y && z == o.z; }
  };
  struct Hash {
    std::size_t operator()(const Key& k) const {
      return std::size_t(k.x * 73856093) ^ std::size_t(k.y * 19349663) ^ std::size_t(k.z * 83492791);
    }
  };
  std::unordered_map<Key, uint32_t, Hash> index;
  std::vector<uint32_t> cluster(mesh.vertexCount());
  std::vector<Eigen::Vector3d> sum;
  std::vector<double> count;
  for (std::size_t i = 0; i < mesh.vertexCount(); ++i) {
    const Eigen::Vector3d& p = mesh.positions[i];
    const Key k{int64_t(std::floor(p.x() / cell_mm)), int64_t(std::floor(p.y() / cell_mm)), int64_t(std::floor(p.z() / cell_mm))};
    auto [it, inserted] = index.emplace(k, uint32_t(sum.size()));
    if (inserted) sum.emplace_back(Eigen::Vector3d::Zero()), count.push_back(0);
    cluster[i] = it->second;
    sum[it->second] += p;
    count[it->second] += 1;
  }
  mesh::TriangleMesh out;
  out.positions.resize(sum.size());
  for (std::size_t c = 0; c < sum.size(); ++c) out.positions[c] = sum[c] / count[c];
  for (const auto& t : mesh.triangles) {
    const uint32_t a = cluster[t[0]], b = cluster[t[1]], c = cluster[t[2]];
    if (a != b && b != c && a != c) out.triangles.push_back({a, b, c});
  }
  return out;
}

double medianEdge(const mesh::TriangleMesh& mesh) {
  std::vector<double> e;
  for (std::size_t f = 0; f < mesh.faceCount(); f += std::max<std::size_t>(1, mesh.faceCount() / 2000)) {
    const auto& t = mesh.triangles[f];
    e.push_back((mesh.positions[t[0]] - mesh.positions[t[1]]).norm());
  }
  if (e.empty()) return 1;
  std::nth_element(e.begin(), e.begin() + std::ptrdiff_t(e.size() / 2), e.end());
  return e[e.size() / 2];
}

// The image's silhouette in ideal-pinhole pixels (the depth map's and the model's space).
std::vector<uint8_t> undistortedSilhouette(const std::vector<uint8_t>& mask, const CameraIntrinsics& k) {
  const bool distorted = std::any_of(k.distortion.begin(), k.distortion.end(), [](double d) { return d != 0; });
  if (!distorted) return mask;
  const cv::Mat K = (cv::Mat_<double>(3, 3) << k.fx, 0, k.cx, 0, k.fy, k.cy, 0, 0, 1);
  const cv::Mat D = (cv::Mat_<double>(1, 5) << k.distortion[0], k.distortion[1], k.distortion[2], k.distortion[3], k.distortion[4]);
  cv::Mat map1, map2;
  cv::initUndistortRectifyMap(K, D, cv::Mat(), K, cv::Size(k.width, k.height), CV_32FC1, map1, map2);
  cv::Mat src(k.height, k.width, CV_8U, const_cast<uint8_t*>(mask.data())), dst;
  cv::remap(src, dst, map1, map2, cv::INTER_NEAREST, cv::BORDER_CONSTANT, 0);
  return std::vector<uint8_t>(dst.begin<uint8_t>(), dst.end<uint8_t>());
}

Level makeLevel(const std::vector<uint8_t>& full_mask, int w, int h, double s, const mesh::TriangleMesh* detail) {
  Level l;
  l.scale = s;
  l.width = std::max(8, int(std::lround(w * s)));
  l.height = std::max(8, int(std::lround(h * s)));
  cv::Mat full(h, w, CV_8U, const_cast<uint8_t*>(full_mask.data())), f32, small;
  full.convertTo(f32, CV_32F);
  cv::resize(f32, small, cv::Size(l.width, l.height), 0, 0, cv::INTER_AREA);
  l.image_mask.resize(std::size_t(l.width) * std::size_t(l.height));
  for (int y = 0; y < l.height; ++y)
    for (int x = 0; x < l.width; ++x) l.image_mask[std::size_t(y) * std::size_t(l.width) + std::size_t(x)] = small.at<float>(y, x) >= 0.5f;
  l.image_area = std::size_t(std::count(l.image_mask.begin(), l.image_mask.end(), uint8_t(1)));
  l.image_contour = contourPixels(l.image_mask, l.width, l.height);
  l.image_contour_distance = distanceToPixels(l.image_contour, l.width, l.height);
  l.mesh = detail;
  return l;
}

std::string startText(double angle, double factor) {
  char b[64];
  std::snprintf(b, sizeof b, "angle %+.0f deg, distance x%.2f", angle, factor);
  return b;
}

}  // namespace

void RegistrationOptions::validate() const {
  if (start_angles_deg.empty()) throw InputError("registration.start_angles_deg must hold at least one angle");
  if (start_distance_factors.empty()) throw InputError("registration.start_distance_factors must hold at least one factor");
  for (double f : start_distance_factors)
    if (!(f > 0 && f < 10)) throw InputError("registration.start_distance_factors: " + formatNumber(f) + " must be in (0, 10)");
  for (double a : start_angles_deg)
    if (!std::isfinite(a)) throw InputError("registration.start_angles_deg: " + formatNumber(a) + " is not finite");
  if (!(contour_truncation_px > 0)) throw InputError("registration.contour_truncation_px = " + formatNumber(contour_truncation_px) + " must be positive");
  if (!(uncertainty_cost_px > 0)) throw InputError("registration.uncertainty_cost_px = " + formatNumber(uncertainty_cost_px) + " must be positive");
  if (!(uncertainty_range_deg > 0 && uncertainty_range_deg <= 90))
    throw InputError("registration.uncertainty_range_deg = " + formatNumber(uncertainty_range_deg) + " must be in (0, 90]");
  if (!(min_coverage >= 0 && min_coverage <= 1)) throw InputError("registration.min_coverage = " + formatNumber(min_coverage) + " must be in [0, 1]");
  if (!(min_iou >= 0 && min_iou < 1)) throw InputError("registration.min_iou = " + formatNumber(min_iou) + " must be in [0, 1)");
  if (!(min_silhouette_fraction >= 0 && min_silhouette_fraction < 1))
    throw InputError("registration.min_silhouette_fraction = " + formatNumber(min_silhouette_fraction) + " must be in [0, 1)");
}

std::vector<uint8_t> limbSilhouette(const ThermalImage& image, double* threshold_out) {
  const std::size_t n = image.celsius.size();
  std::vector<float> finite;
  finite.reserve(n);
  for (float v : image.celsius)
    if (std::isfinite(v)) finite.push_back(v);
  std::vector<uint8_t> mask(n, 0);
  if (finite.size() < 16) return mask;
  // Otsu on the temperatures between the 0.5th and 99.5th percentiles (256 bins).
  std::vector<float> sorted = finite;
  std::sort(sorted.begin(), sorted.end());
  const double lo = sorted[sorted.size() / 200], hi = sorted[sorted.size() - 1 - sorted.size() / 200];
  if (!(hi - lo > 0.2)) return mask;  // a flat image: no warm region stands out
  std::vector<double> histogram(256, 0);
  for (float v : finite) histogram[std::size_t(std::clamp(int((v - lo) / (hi - lo) * 255.0), 0, 255))] += 1;
  double total = double(finite.size()), sum_all = 0;
  for (int i = 0; i < 256; ++i) sum_all += i * histogram[std::size_t(i)];
  double weight_b = 0, sum_b = 0, best = -1;
  int best_bin = 128;
  for (int i = 0; i < 256; ++i) {
    weight_b += histogram[std::size_t(i)];
    if (weight_b == 0) continue;
    const double weight_f = total - weight_b;
    if (weight_f == 0) break;
    sum_b += i * histogram[std::size_t(i)];
    const double mb = sum_b / weight_b, mf = (sum_all - sum_b) / weight_f;
    const double between = weight_b * weight_f * (mb - mf) * (mb - mf);
    if (between > best) best = between, best_bin = i;
  }
  const double threshold = lo + (best_bin + 0.5) / 255.0 * (hi - lo);
  if (threshold_out) *threshold_out = threshold;
  cv::Mat m(image.height, image.width, CV_8U, cv::Scalar(0));
  for (int y = 0; y < image.height; ++y)
    for (int x = 0; x < image.width; ++x) {
      const float v = image.at(x, y);
      m.at<uint8_t>(y, x) = std::isfinite(v) && v > threshold ? 255 : 0;
    }
  // A warm table edge or wall runs across the picture: rows and columns more than 90 % warm are not
  // the limb (which the hint's framing keeps inside the picture), and go before the limb is picked.
  for (int y = 0; y < image.height; ++y)
    if (cv::countNonZero(m.row(y)) > 0.9 * image.width) m.row(y).setTo(0);
  for (int x = 0; x < image.width; ++x)
    if (cv::countNonZero(m.col(x)) > 0.9 * image.height) m.col(x).setTo(0);
  // Opening removes noise specks and thin bridges; the largest part is the limb (with whatever warm
  // thing touches it: the contour distance's truncation copes with that).
  cv::morphologyEx(m, m, cv::MORPH_OPEN, cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(5, 5)));
  cv::Mat labels, stats, centroids;
  const int count = cv::connectedComponentsWithStats(m, labels, stats, centroids, 8, CV_32S);
  int largest = 0, largest_area = 0;
  for (int c = 1; c < count; ++c)
    if (stats.at<int>(c, cv::CC_STAT_AREA) > largest_area) largest_area = stats.at<int>(c, cv::CC_STAT_AREA), largest = c;
  if (largest == 0) return mask;
  for (int y = 0; y < image.height; ++y)
    for (int x = 0; x < image.width; ++x)
      mask[std::size_t(y) * std::size_t(image.width) + std::size_t(x)] = labels.at<int>(y, x) == largest;
  return mask;
}

Camera hintCamera(const mesh::TriangleMesh& scan, const CameraIntrinsics& intrinsics, const PoseHint& hint) {
  RigOptions rig;
  rig.count = 1;
  rig.distance_mm = hint.distance_mm;
  rig.height_fraction = hint.height_fraction;
  rig.start_angle_deg = hint.angle_deg;
  rig.intrinsics = intrinsics;
  return rigCameras(scan, rig).front();
}

ViewRegistration registerView(const mesh::TriangleMesh& scan, const ThermalView& view, const PoseHint& hint, const RegistrationOptions& options) {
  options.validate();
  const auto t0 = std::chrono::steady_clock::now();
  ViewRegistration out;
  out.view = view.name;
  out.registered = true;
  out.camera = view.camera;
  const CameraIntrinsics& k = view.camera.intrinsics;
  const int w = k.width, h = k.height;

  const std::vector<uint8_t> silhouette = undistortedSilhouette(limbSilhouette(view.image, &out.silhouette_threshold_celsius), k);
  const std::size_t warm = std::size_t(std::count(silhouette.begin(), silhouette.end(), uint8_t(1)));
  if (double(warm) < options.min_silhouette_fraction * double(silhouette.size())) {
    out.shows_limb = false;
    out.note = "no warm region stands out in the image (" + std::to_string(warm) + " pixels): it does not show the limb";
    return out;
  }

  PoseModel model;
  model.frame = rigFrame(scan);
  model.intrinsics = k;
  model.intrinsics.distortion = {};
  model.hint_height_fraction = hint.height_fraction;

  // The scan at the detail each level resolves: a cluster per half pixel at the hint's distance.
  const double edge = medianEdge(scan);
  std::vector<mesh::TriangleMesh> details;
  details.reserve(3);
  const double scales[3] = {0.25, 0.5, 1.0};
  std::vector<Level> levels;
  for (double s : scales) {
    const double mm_per_px = hint.distance_mm / (k.fx * s);
    const mesh::TriangleMesh* detail = &scan;
    if (0.5 * mm_per_px > 1.5 * edge) {
      details.push_back(clusteredMesh(scan, 0.5 * mm_per_px));
      detail = &details.back();
    }
    levels.push_back(makeLevel(silhouette, w, h, s, detail));
  }

  const Params step0{10, 20, 0.1 * hint.distance_mm, 2, 2, 2, 0.05};
  std::vector<int> free{0, 1, 2, 3, 4, 5};
  if (options.estimate_focal) free.push_back(6);
  // Far contour pixels (a hand, a warm blob) cost a constant: 20 px on the quarter-size image, where
  // the starts are far off, tighter once the fit is close.
  auto truncation = [&](const Level& level) { return options.contour_truncation_px * std::min(1.0, 0.25 / level.scale + 0.125); };
  auto costAt = [&](const Level& level) {
    return [&, lp = &level](const Params& x) { return evaluate(*lp, model.camera(x), truncation(*lp)).cost; };
  };
  auto scaledStep = [&](double f) {
    Params s = step0;
    for (double& v : s) v *= f;
    return s;
  };

  // Every start on the quarter-size image, in parallel.
  struct Start {
    Params x{};
    double angle = 0, factor = 1;
    Minimum m;
  };
  std::vector<Start> starts;
  for (double a : options.start_angles_deg)
    for (double f : options.start_distance_factors) {
      Start s;
      s.angle = a;
      s.factor = f;
      s.x = {hint.angle_deg + a, 0, hint.distance_mm * f, 0, 0, 0, 0};
      starts.push_back(s);
    }
  // Each start first matched in size (area ~ 1 / distance^2) and centre (yaw, pitch) to the image's
  // silhouette, so that a hint's distance may be far off; the distance factors then spread around it.
  const Level& coarse = levels[0];
  double image_u = 0, image_v = 0;
  for (int y = 0; y < coarse.height; ++y)
    for (int x = 0; x < coarse.width; ++x)
      if (coarse.image_mask[std::size_t(y) * std::size_t(coarse.width) + std::size_t(x)]) image_u += x, image_v += y;
  image_u /= double(std::max<std::size_t>(1, coarse.image_area));
  image_v /= double(std::max<std::size_t>(1, coarse.image_area));
  auto matchSizeAndCentre = [&](Params x) {
    for (int pass = 0; pass < 3; ++pass) {
      Camera c = model.camera(x);
      c.intrinsics = scaled(c.intrinsics, coarse.scale, coarse.width, coarse.height);
      std::vector<uint8_t> m;
      renderSilhouette(*coarse.mesh, c, coarse.width, coarse.height, m);
      double area = 0, u = 0, v = 0;
      for (int y = 0; y < coarse.height; ++y)
        for (int xx = 0; xx < coarse.width; ++xx)
          if (m[std::size_t(y) * std::size_t(coarse.width) + std::size_t(xx)]) area += 1, u += xx, v += y;
      if (area < 4) {
        x[2] *= 0.7;  // nothing in view: come closer
        continue;
      }
      x[2] *= std::clamp(std::sqrt(area / double(coarse.image_area)), 0.5, 2.0);
      const double f = c.intrinsics.fx;
      x[3] += std::atan((image_u - u / area) / f) / kDeg;
      x[4] -= std::atan((image_v - v / area) / f) / kDeg;
    }
    return x;
  };
  std::vector<Params> matched(options.start_angles_deg.size());
  tbb::parallel_for(std::size_t(0), matched.size(), [&](std::size_t i) {
    matched[i] = matchSizeAndCentre(Params{hint.angle_deg + options.start_angles_deg[i], 0, hint.distance_mm, 0, 0, 0, 0});
  });
  for (std::size_t i = 0; i < starts.size(); ++i) {
    const std::size_t a = i / options.start_distance_factors.size();
    starts[i].x = matched[a];
    starts[i].x[2] *= options.start_distance_factors[i % options.start_distance_factors.size()];
  }
  tbb::parallel_for(std::size_t(0), starts.size(), [&](std::size_t i) {
    starts[i].m = nelderMead(costAt(levels[0]), starts[i].x, scaledStep(1.0), free, 160, 0.02);
  });
  std::vector<std::size_t> order(starts.size());
  std::iota(order.begin(), order.end(), std::size_t(0));
  std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return starts[a].m.value < starts[b].m.value || (starts[a].m.value == starts[b].m.value && a < b); });
  reportProgress(options.progress, "camera registration", 0.4);

  // The best three at half size, the best of them at full size.
  const std::size_t keep = std::min<std::size_t>(3, order.size());
  std::vector<Minimum> half(keep);
  tbb::parallel_for(std::size_t(0), keep, [&](std::size_t i) {
    half[i] = nelderMead(costAt(levels[1]), starts[order[i]].m.x, scaledStep(0.3), free, 140, 0.01);
  });
  std::size_t best = 0;
  for (std::size_t i = 1; i < keep; ++i)
    if (half[i].value < half[best].value) best = i;
  out.winning_start = int(order[best]);
  out.winning_start_text = startText(starts[order[best]].angle, starts[order[best]].factor);
  Minimum fine = nelderMead(costAt(levels[2]), half[best].x, scaledStep(0.1), free, 140, 0.005);
  out.converged = fine.converged;
  reportProgress(options.progress, "camera registration", 0.7);

  // The angle's profile: at each angle around the found one the other parameters re-fitted (half size).
  const double found_angle = fine.x[0];
  const double best_cost = evaluate(levels[1], model.camera(fine.x), truncation(levels[1])).cost;
  std::vector<int> others;
  for (int j : free)
    if (j != 0) others.push_back(j);
  const double range = options.uncertainty_range_deg;
  std::vector<double> offsets;
  for (double d = -range; d <= range + 1e-9; d += 1.5) offsets.push_back(d);
  std::vector<double> profile(offsets.size());
  tbb::parallel_for(std::size_t(0), offsets.size(), [&](std::size_t i) {
    Params x = fine.x;
    x[0] = found_angle + offsets[i];
    profile[i] = offsets[i] == 0 ? best_cost : nelderMead(costAt(levels[1]), x, scaledStep(0.3), others, 90, 0.01).value;
  });
  double lo = 0, hi = 0;
  const double limit = std::min(best_cost, *std::min_element(profile.begin(), profile.end())) + options.uncertainty_cost_px;
  for (std::size_t i = 0; i < offsets.size(); ++i)
    if (profile[i] <= limit) lo = std::min(lo, offsets[i]), hi = std::max(hi, offsets[i]);
  out.valley_half_width_deg = 0.5 * (hi - lo);
  // In a flat valley the fit's own angle is where the search happened to stop; the parabola through
  // the valley's profile (least squares) places its centre from every point of it, and the fit's
  // residuals give that centre's standard error (propagated through vertex = -b / 2c).
  out.angle_uncertainty_deg = std::max(1.0, out.valley_half_width_deg);  // when no parabola fits
  {
    Eigen::Matrix3d ata = Eigen::Matrix3d::Zero();
    Eigen::Vector3d atb = Eigen::Vector3d::Zero();
    std::vector<std::size_t> used;
    for (std::size_t i = 0; i < offsets.size(); ++i) {
      if (profile[i] > limit + 4 * options.uncertainty_cost_px) continue;  // the valley only
      const Eigen::Vector3d row(1, offsets[i], offsets[i] * offsets[i]);
      ata += row * row.transpose();
      atb += row * profile[i];
      used.push_back(i);
    }
    const Eigen::Vector3d coef = ata.ldlt().solve(atb);
    if (used.size() >= 5 && coef.allFinite() && coef[2] > 0) {
      double rss = 0;
      for (std::size_t i : used) {
        const double r = profile[i] - (coef[0] + coef[1] * offsets[i] + coef[2] * offsets[i] * offsets[i]);
        rss += r * r;
      }
      const Eigen::Matrix3d covariance = rss / double(used.size() - 3) * ata.inverse();
      const Eigen::Vector3d gradient(0, -1 / (2 * coef[2]), coef[1] / (2 * coef[2] * coef[2]));
      const double standard_error = std::sqrt(std::max(0.0, gradient.dot(covariance * gradient)));
      // Two standard errors, at least the profile's 1.5-degree spacing / 2, at most the valley.
      out.angle_uncertainty_deg = std::clamp(2 * standard_error, 0.75, std::max(0.75, out.valley_half_width_deg));
      const double vertex = std::clamp(-coef[1] / (2 * coef[2]), lo, hi);
      if (std::abs(vertex) > 0.25) {
        Params x = fine.x;
        x[0] = found_angle + vertex;
        const Minimum refit = nelderMead(costAt(levels[2]), x, scaledStep(0.1), others, 100, 0.005);
        fine.x = refit.x;
      }
    }
  }
  out.centre_uncertainty_mm = fine.x[2] * out.angle_uncertainty_deg * kDeg;

  out.camera = model.camera(fine.x);
  out.camera.name = view.camera.name;
  out.camera.intrinsics.distortion = k.distortion;  // the pose fits the undistorted silhouette; keep the lens
  const Fit final_fit = evaluate(levels[2], out.camera, truncation(levels[2]));
  out.iou = final_fit.iou;
  out.contour_distance_px = final_fit.cost;
  out.uncertain = out.angle_uncertainty_deg > options.uncertain_angle_deg || out.iou < options.certain_iou;
  if (out.iou < options.min_iou) {
    out.shows_limb = false;
    out.note = "the scan's silhouette overlaps the image's warm region by IoU " + formatNumber(std::round(out.iou * 1000) / 1000) +
               " at best (below " + formatNumber(options.min_iou) + "): the view does not show this limb";
  }
  out.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return out;
}

namespace {

// Step 5: the views of one set turned about the limb axis so that they agree in temperature where
// both see the skin. Each view's turn stays within its silhouette's uncertainty.
void refineByTemperature(const mesh::TriangleMesh& scan, std::vector<ThermalView*>& views, std::vector<ViewRegistration*>& regs,
                         const RigFrame& frame) {
  if (views.size() < 2) return;
  const std::vector<Eigen::Vector3f> normals = vertexNormals(scan);
  const ProjectionOptions projection;
  auto turned = [&](const Camera& c, double deg) {
    // Rotating the camera about the limb axis by deg: x_cam = R Rot^-1 (X - p) + ..., i.e. the world turned by -deg.
    const Eigen::Matrix3d rot = Eigen::AngleAxisd(deg * kDeg, frame.direction).toRotationMatrix();
    Camera t = c;
    const Eigen::Vector3d centre = frame.point + rot * (c.center() - frame.point);
    t.rotation = c.rotation * rot.transpose();
    t.translation = -t.rotation * centre;
    return t;
  };
  // Per view: the temperature it gives each vertex (NaN where it does not see it).
  auto sample = [&](const ThermalView& v, const Camera& c) {
    ThermalView copy = v;
    copy.camera = c;
    const std::vector<ThermalView> one{copy};
    const ViewAccumulation acc = projectViewsNative({scan, normals, one}, projection);
    std::vector<float> t(scan.vertexCount(), std::numeric_limits<float>::quiet_NaN());
    for (std::size_t i = 0; i < t.size(); ++i)
      if (acc.weight[i] > 0.3f) t[i] = acc.weighted_celsius[i] / acc.weight[i];
    return t;
  };
  const std::size_t n = views.size();
  std::vector<double> shift(n, 0.0);
  std::vector<std::vector<float>> samples(n);
  for (std::size_t i = 0; i < n; ++i) samples[i] = sample(*views[i], regs[i]->camera);
  auto disagreement = [&](std::size_t i, const std::vector<float>& ti) {
    double sum = 0;
    std::size_t count = 0;
    for (std::size_t j = 0; j < n; ++j) {
      if (j == i) continue;
      for (std::size_t v = 0; v < ti.size(); ++v)
        if (std::isfinite(ti[v]) && std::isfinite(samples[j][v])) {
          const double d = double(ti[v]) - double(samples[j][v]);
          sum += d * d;
          ++count;
        }
    }
    return count > 50 ? sum / double(count) : std::numeric_limits<double>::quiet_NaN();
  };
  // The turns change the angles between the views, not their common angle: that one the
  // silhouettes fix (weakly, but without bias), so after every round the turns' mean, weighted by each
  // view's silhouette certainty (1 / uncertainty^2), is taken out again.
  auto recentre = [&] {
    double sum = 0, weights = 0;
    for (std::size_t i = 0; i < n; ++i) {
      const double w = 1 / std::max(1e-3, regs[i]->angle_uncertainty_deg * regs[i]->angle_uncertainty_deg);
      sum += w * shift[i];
      weights += w;
    }
    const double mean = sum / weights;
    if (std::abs(mean) < 1e-9) return;
    for (std::size_t i = 0; i < n; ++i) {
      regs[i]->camera = turned(regs[i]->camera, -mean);
      shift[i] -= mean;
      samples[i] = sample(*views[i], regs[i]->camera);
    }
  };
  // Coordinate descent: each view in turn takes the best turn on a shrinking grid, three times round.
  for (int round = 0; round < 3; ++round) {
    if (round > 0) recentre();
    for (std::size_t i = 0; i < n; ++i) {
      const double bound = regs[i]->angle_uncertainty_deg;
      double best_shift = shift[i], best_value = disagreement(i, samples[i]);
      if (!std::isfinite(best_value)) continue;
      for (double stepsize : {2.0, 0.5, 0.125}) {
        const double centre = best_shift;
        for (int k = -3; k <= 3; ++k) {
          const double s = std::clamp(centre + k * stepsize, -bound, bound);
          if (s == best_shift) continue;
          const double value = disagreement(i, sample(*views[i], turned(regs[i]->camera, s - shift[i])));
          if (std::isfinite(value) && value < best_value) best_value = value, best_shift = s;
        }
      }
      if (best_shift != shift[i]) {
        regs[i]->camera = turned(regs[i]->camera, best_shift - shift[i]);
        shift[i] = best_shift;
        samples[i] = sample(*views[i], regs[i]->camera);
      }
    }
  }
  recentre();
  // The angles between the views now come from the skin's temperatures; what is left of each view's
  // uncertainty is that of the common angle, the weighted mean of the views' silhouette estimates.
  double information = 0;
  for (std::size_t i = 0; i < n; ++i) information += 1 / std::max(1e-6, regs[i]->angle_uncertainty_deg * regs[i]->angle_uncertainty_deg);
  const double common = 1 / std::sqrt(information);
  for (std::size_t i = 0; i < n; ++i) {
    regs[i]->temperature_shift_deg = shift[i];
    regs[i]->angle_uncertainty_deg = common;
  }
}

}  // namespace

CaptureRegistration registerCapture(const mesh::TriangleMesh& scan, Capture& capture, const RegistrationOptions& options) {
  options.validate();
  CaptureRegistration result;
  const RigFrame frame = rigFrame(scan);
  std::size_t total = 0, done = 0;
  for (const auto* set : {&capture.T, &capture.tau})
    for (const auto& v : *set) total += !v.posed;
  for (auto* set : {&capture.T, &capture.tau}) {
    std::vector<ViewRegistration> regs(set->size());
    std::vector<ThermalView*> moved;
    std::vector<ViewRegistration*> moved_regs;
    for (std::size_t i = 0; i < set->size(); ++i) {
      ThermalView& v = (*set)[i];
      if (v.posed) {
        regs[i].view = v.name;
        regs[i].camera = v.camera;
        regs[i].registered = false;
        continue;
      }
      if (!v.hint) throw InputError("view " + v.name + " has neither a pose nor a hint to find one");
      regs[i] = registerView(scan, v, *v.hint, options);
      reportProgress(options.progress, "camera registration", double(++done) / double(std::max<std::size_t>(1, total)));
      if (regs[i].shows_limb) moved.push_back(&v), moved_regs.push_back(&regs[i]);
    }
    if (options.refine_with_temperature) refineByTemperature(scan, moved, moved_regs, frame);
    for (ViewRegistration* r : moved_regs) {
      r->centre_uncertainty_mm = (r->camera.center() - frame.point).norm() * r->angle_uncertainty_deg * kDeg;
      // Uncertain: the angle is loosely fixed, or the silhouette disagrees with the scan's (something
      // warm touches the limb, or the scan is not this limb).
      r->uncertain = r->angle_uncertainty_deg > options.uncertain_angle_deg || r->iou < options.certain_iou;
    }
    std::vector<ThermalView> kept;
    std::vector<std::string> left_out;
    for (std::size_t i = 0; i < set->size(); ++i) {
      ThermalView& v = (*set)[i];
      if (!regs[i].shows_limb) {
        left_out.push_back(v.name);
        result.warnings.push_back("view " + v.name + " left out: " + regs[i].note);
      } else {
        if (regs[i].registered) {
          v.camera = regs[i].camera;
          v.posed = true;
          if (regs[i].uncertain)
            result.warnings.push_back("view " + v.name + ": its angle about the limb axis is uncertain by +-" +
                                      formatNumber(std::round(regs[i].angle_uncertainty_deg * 10) / 10) +
                                      " deg (a near-cylindrical limb's silhouette barely changes with it)");
        }
        kept.push_back(std::move(v));
      }
      result.views.push_back(std::move(regs[i]));
    }
    std::string names;
    for (const auto& n : left_out) names += (names.empty() ? "" : ", ") + n;
    if (kept.empty()) throw InputError("no view of the set is left to map temperatures from: " + names + " do not show the limb");
    if (!left_out.empty()) {
      // What the views left see: the area share of the scan with some view's weight (as mapCapture counts it).
      const std::vector<Eigen::Vector3f> normals = vertexNormals(scan);
      const ViewAccumulation acc = projectViewsNative({scan, normals, kept}, ProjectionOptions{});
      const std::vector<double> areas = vertexAreas(scan);
      double seen = 0, total = 0;
      for (std::size_t i = 0; i < areas.size(); ++i) {
        total += areas[i];
        if (acc.weight[i] >= 0.02f) seen += areas[i];
      }
      const double coverage = total > 0 ? seen / total : 0;
      if (coverage < options.min_coverage)
        throw InputError("the views left after " + names + " (which do not show the limb) see " + formatNumber(std::round(coverage * 1000) / 10) +
                         " % of the scan, less than the " + formatNumber(options.min_coverage * 100) + " % a mapping needs: retake those views");
    }
    *set = std::move(kept);
  }
  return result;
}

std::string registrationOverlayPng(const mesh::TriangleMesh& scan, const ThermalView& view, const Camera& camera, const Camera* hint_camera) {
  const ThermalImage& img = view.image;
  double lo = std::numeric_limits<double>::infinity(), hi = -lo;
  for (float v : img.celsius)
    if (std::isfinite(v)) lo = std::min(lo, double(v)), hi = std::max(hi, double(v));
  if (!(hi > lo)) hi = lo + 1;
  cv::Mat grey(img.height, img.width, CV_8U);
  for (int y = 0; y < img.height; ++y)
    for (int x = 0; x < img.width; ++x) {
      const float v = img.at(x, y);
      grey.at<uint8_t>(y, x) = std::isfinite(v) ? uint8_t(std::clamp((v - lo) / (hi - lo) * 255.0, 0.0, 255.0)) : 0;
    }
  cv::Mat colour;
  cv::applyColorMap(grey, colour, cv::COLORMAP_INFERNO);
  auto draw = [&](const Camera& c, const cv::Scalar& bgr) {
    // The silhouette drawn in the distorted image: rendered ideal, then each contour pixel distorted.
    std::vector<uint8_t> mask;
    Camera ideal = c;
    renderSilhouette(scan, ideal, img.width, img.height, mask);
    for (const auto& p : contourPixels(mask, img.width, img.height)) {
      const Eigen::Vector3d ray((p.x - c.intrinsics.cx) / c.intrinsics.fx, (p.y - c.intrinsics.cy) / c.intrinsics.fy, 1.0);
      const Eigen::Vector2d d = c.projectDistorted(ray);
      const cv::Point q(int(std::lround(d.x())), int(std::lround(d.y())));
      if (q.x >= 0 && q.y >= 0 && q.x < img.width && q.y < img.height) colour.at<cv::Vec3b>(q) = cv::Vec3b(uchar(bgr[0]), uchar(bgr[1]), uchar(bgr[2]));
    }
  };
  if (hint_camera) draw(*hint_camera, cv::Scalar(170, 170, 170));
  draw(camera, cv::Scalar(80, 255, 80));
  cv::putText(colour, view.name, {6, 16}, cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
  std::vector<uchar> png;
  if (!cv::imencode(".png", colour, png)) throw Error("registration overlay: PNG encoder failed");
  return std::string(png.begin(), png.end());
}

PoseError poseError(const mesh::TriangleMesh& scan, const Camera& known, const Camera& found) {
  PoseError e;
  const Eigen::Matrix3d relative = found.rotation * known.rotation.transpose();
  e.rotation_deg = Eigen::AngleAxisd(relative).angle() / kDeg;
  e.centre_mm = (found.center() - known.center()).norm();
  const DepthMap depth = rasterizeDepth(scan, known);
  double sum = 0;
  for (std::size_t i = 0; i < scan.vertexCount(); ++i) {
    const Eigen::Vector3d c = known.toCamera(scan.positions[i]);
    if (c.z() <= kNearPlaneMm) continue;
    const Eigen::Vector2d ideal = known.projectIdeal(c);
    const int x = int(std::lround(ideal.x())), y = int(std::lround(ideal.y()));
    if (x < 0 || y < 0 || x >= depth.width || y >= depth.height) continue;
    if (c.z() > depth.at(x, y) + 1.5) continue;  // hidden
    const Eigen::Vector3d f = found.toCamera(scan.positions[i]);
    if (f.z() <= kNearPlaneMm) continue;
    sum += (found.projectDistorted(f) - known.projectDistorted(c)).norm();
    ++e.vertices;
  }
  e.mean_reprojection_px = e.vertices ? sum / double(e.vertices) : std::numeric_limits<double>::quiet_NaN();
  return e;
}

namespace {

std::vector<std::filesystem::path> expandImagePaths(const std::vector<std::filesystem::path>& paths, const char* set) {
  std::vector<std::filesystem::path> out;
  for (const auto& p : paths) {
    std::error_code ec;
    if (std::filesystem::is_directory(p, ec)) {
      std::vector<std::filesystem::path> found;
      for (const auto& entry : std::filesystem::directory_iterator(p)) {
        const std::string ext = lowerExtension(entry.path());
        if (entry.is_regular_file() && (ext == ".jpg" || ext == ".jpeg" || ext == ".fff")) found.push_back(entry.path());
      }
      std::sort(found.begin(), found.end());
      if (found.empty()) throw InputError(p.string() + ": the folder given for " + set + " holds no FLIR file (.jpg, .jpeg, .fff)");
      out.insert(out.end(), found.begin(), found.end());
    } else {
      out.push_back(p);
    }
  }
  if (out.empty() || out.size() > 8)
    throw InputError(std::string(set) + ": " + std::to_string(out.size()) + " images, expected 1 to 8 views");
  return out;
}

}  // namespace

Capture captureFromImages(const std::vector<std::filesystem::path>& T_paths, const std::vector<std::filesystem::path>& tau_paths,
                          const ImageSetOptions& options) {
  if (!(options.distance_mm > 0) || !std::isfinite(options.distance_mm))
    throw InputError("--distance-mm = " + formatNumber(options.distance_mm) + " must be positive");
  if (!(options.height_fraction >= 0 && options.height_fraction <= 1))
    throw InputError("--height-fraction = " + formatNumber(options.height_fraction) + " must be in [0, 1]");
  std::optional<Camera> shared;
  if (options.intrinsics_file) {
    bool has_pose = false;
    shared = loadCamera(*options.intrinsics_file, &has_pose);
  }
  Capture capture;
  const std::pair<const char*, const std::vector<std::filesystem::path>*> sets[] = {{"T", &T_paths}, {"tau", &tau_paths}};
  for (const auto& [set, paths] : sets) {
    const std::vector<std::filesystem::path> files = expandImagePaths(*paths, set);
    std::vector<ThermalView>& views = std::string(set) == "T" ? capture.T : capture.tau;
    for (std::size_t i = 0; i < files.size(); ++i) {
      ThermalView v;
      v.name = std::string(set) + "/view" + std::to_string(i);
      v.source.file = files[i];
      v.source.radiometric = options.radiometric;
      const bool flir = isFlirFile(files[i]);
      if (!flir) v.source.radiometric = {};
      v.image = readThermalImage(v.source);
      if (shared) {
        v.camera = *shared;
        if (v.camera.intrinsics.width != v.image.width || v.camera.intrinsics.height != v.image.height)
          throw InputError(files[i].string() + ": the image is " + std::to_string(v.image.width) + "x" + std::to_string(v.image.height) +
                           " but " + options.intrinsics_file->string() + " is for " + std::to_string(v.camera.intrinsics.width) + "x" +
                           std::to_string(v.camera.intrinsics.height));
      } else {
        if (!flir)
          throw InputError(files[i].string() + ": not a FLIR file, so no field of view is recorded: give --intrinsics CAMERA_FILE");
        v.camera.intrinsics = intrinsicsFromFieldOfView(v.image.width, v.image.height, readFlirFile(files[i]).field_of_view_deg, files[i].string());
      }
      v.camera.name = "view" + std::to_string(i);
      v.posed = false;
      v.hint = PoseHint{options.start_angle_deg + 360.0 * double(i) / double(files.size()), options.distance_mm, options.height_fraction};
      views.push_back(std::move(v));
    }
  }
  return capture;
}

void writeRegisteredCapture(const std::filesystem::path& folder, const mesh::TriangleMesh& scan, const Capture& original,
                            const Capture& registered, const CaptureRegistration& registration) {
  OutputFolder out(folder, {"capture.json", "registration.json"});
  const std::filesystem::path& dir = out.staging();
  std::filesystem::create_directories(dir / "overlays");
  nlohmann::ordered_json root;
  root["format"] = "castforge-capture";
  root["version"] = 1;
  if (registered.body_part) root["body_part"] = *registered.body_part;
  if (registered.ambient_celsius) root["ambient_celsius"] = *registered.ambient_celsius;
  const std::pair<const char*, const std::vector<ThermalView>*> sets[] = {{"T", &registered.T}, {"tau", &registered.tau}};
  for (const auto& [set, views] : sets) {
    nlohmann::ordered_json block;
    block["views"] = nlohmann::ordered_json::array();
    for (const ThermalView& v : *views) {
      std::string name = v.name;
      if (name.starts_with(std::string(set) + "/")) name.erase(0, std::strlen(set) + 1);
      const std::string stem = std::string(set) + "_" + name;
      saveCamera(dir / (stem + ".yml"), v.camera);
      nlohmann::ordered_json view{{"name", name}, {"camera", stem + ".yml"}};
      if (!v.source.file.empty()) {
        // The view's own file, copied: the calibration of a FLIR file stays with it.
        const std::string image = stem + lowerExtension(v.source.file);
        std::filesystem::copy_file(v.source.file, dir / image, std::filesystem::copy_options::overwrite_existing);
        view["image"] = image;
        if (isFlirFile(v.source.file)) {
          if (v.source.radiometric.emissivity) view["emissivity"] = *v.source.radiometric.emissivity;
          if (v.source.radiometric.distance_mm) view["distance_mm"] = *v.source.radiometric.distance_mm;
          if (v.source.radiometric.reflected_celsius) view["reflected_celsius"] = *v.source.radiometric.reflected_celsius;
        } else {
          view["scale"] = v.source.scale;
          view["offset"] = v.source.offset;
        }
      } else {
        const std::string image = stem + ".tif";
        writeThermalImage(dir / image, v.image, {.scale = 1, .offset = 0, .float_tiff = true});
        view["image"] = image;
      }
      block["views"].push_back(view);
    }
    root[set] = block;
  }
  // Overlays and the report of every view, also those left out.
  nlohmann::ordered_json report = nlohmann::ordered_json::array();
  std::size_t k = 0;
  for (const auto* set : {&original.T, &original.tau})
    for (const ThermalView& v : *set) {
      const ViewRegistration& r = registration.views.at(k++);
      std::string file = v.name;
      std::replace(file.begin(), file.end(), '/', '_');
      std::optional<Camera> hint;
      if (v.hint) {
        hint = hintCamera(scan, v.camera.intrinsics, *v.hint);
        hint->intrinsics.distortion = v.camera.intrinsics.distortion;
      }
      const std::string png = registrationOverlayPng(scan, v, r.camera, hint ? &*hint : nullptr);
      writeFileAtomically(dir / "overlays" / (file + ".png"), [&](std::ostream& os) { os << png; });
      report.push_back({{"view", r.view},
                        {"registered", r.registered},
                        {"shows_limb", r.shows_limb},
                        {"iou", r.iou},
                        {"contour_distance_px", r.contour_distance_px},
                        {"winning_start", r.winning_start},
                        {"winning_start_text", r.winning_start_text},
                        {"angle_uncertainty_deg", r.angle_uncertainty_deg},
                        {"centre_uncertainty_mm", r.centre_uncertainty_mm},
                        {"temperature_shift_deg", r.temperature_shift_deg},
                        {"silhouette_threshold_celsius", r.silhouette_threshold_celsius},
                        {"converged", r.converged},
                        {"uncertain", r.uncertain},
                        {"note", r.note},
                        {"overlay", "overlays/" + file + ".png"},
                        {"seconds", r.seconds}});
    }
  nlohmann::ordered_json reg{{"views", report}, {"warnings", registration.warnings}};
  writeFileAtomically(dir / "registration.json", [&](std::ostream& os) { os << reg.dump(2) << '\n'; });
  writeFileAtomically(dir / "capture.json", [&](std::ostream& os) { os << root.dump(2) << '\n'; });
  out.commit();
}

}  // namespace castforge::thermal
