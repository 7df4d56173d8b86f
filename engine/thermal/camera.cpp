#include "thermal/camera.h"

#include <Eigen/Geometry>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdint>
#include <fstream>
#include <iterator>
#include <limits>
#include <numbers>
#include <numeric>
#include <optional>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/text.h"
#include "mesh/limb_axis.h"

namespace castforge::thermal {

namespace {

// The mapping stage projects millions of points; the formulas mirror cvProjectPoints2Internal term by
// term (including the multiplication by 1/z rather than a division) so both agree to the last bits.
Eigen::Vector2d normalizedCoordinates(const Eigen::Vector3d& p) {
  const double iz = p.z() != 0 ? 1.0 / p.z() : 1.0;
  return {p.x() * iz, p.y() * iz};
}

int storageFormat(const std::filesystem::path& path) {
  const std::string ext = lowerExtension(path);
  if (ext == ".yml" || ext == ".yaml") return cv::FileStorage::FORMAT_YAML;
  if (ext == ".json") return cv::FileStorage::FORMAT_JSON;
  if (ext == ".xml") return cv::FileStorage::FORMAT_XML;
  throw InputError(path.string() + ": unsupported camera file extension '" + path.extension().string() +
                   "' (expected .yml, .yaml, .json or .xml)");
}

// Reads a numeric field stored either as an opencv-matrix or as a plain (possibly nested) sequence,
// since hand-written JSON cameras rarely carry OpenCV's type_id wrapper.
std::vector<double> readNumbers(const cv::FileNode& node, const std::string& file, const std::string& field) {
  std::vector<double> values;
  auto bad = [&](const std::string& why) { return InputError(file + ": field '" + field + "' " + why); };
  if (node.isMap()) {
    cv::Mat m;
    try {
      cv::read(node, m, cv::Mat());
    } catch (const cv::Exception& e) {
      throw bad("is not a matrix: " + e.err);
    }
    if (m.empty()) throw bad("is not a matrix (expected an opencv-matrix or a list of numbers)");
    if (m.channels() != 1) throw bad("has " + std::to_string(m.channels()) + " channels, expected 1");
    m.convertTo(m, CV_64F);
    m = m.reshape(1, 1);
    values.assign(m.ptr<double>(), m.ptr<double>() + m.total());
  } else if (node.isSeq()) {
    for (const auto& item : node) {
      if (item.isSeq()) {
        for (const auto& sub : item) {
          if (!sub.isInt() && !sub.isReal()) throw bad("contains a non-numeric value");
          values.push_back(sub.real());
        }
      } else if (item.isInt() || item.isReal()) {
        values.push_back(item.real());
      } else {
        throw bad("contains a non-numeric value");
      }
    }
  } else if (node.isInt() || node.isReal()) {
    values.push_back(node.real());
  } else {
    throw bad("is not a matrix or a list of numbers");
  }
  for (double v : values)
    if (!std::isfinite(v)) throw bad("contains a non-finite value (" + formatNumber(v) + ")");
  return values;
}

std::vector<double> readSized(const cv::FileStorage& fs, const std::string& file, const std::string& field,
                              std::size_t count, const std::string& shape) {
  const cv::FileNode node = fs[field];
  if (node.empty() || node.isNone()) throw InputError(file + ": missing field '" + field + "' (" + shape + ")");
  auto values = readNumbers(node, file, field);
  if (values.size() != count)
    throw InputError(file + ": field '" + field + "' has " + std::to_string(values.size()) + " values, expected " +
                     shape);
  return values;
}

int readPositiveInt(const cv::FileStorage& fs, const std::string& file, const std::string& field) {
  const cv::FileNode node = fs[field];
  if (node.empty() || node.isNone()) throw InputError(file + ": missing field '" + field + "' (pixels)");
  if (!node.isInt() && !node.isReal()) throw InputError(file + ": field '" + field + "' is not a number");
  const double v = node.real();
  if (!std::isfinite(v) || v != std::floor(v) || v <= 0 || v > 1e6)
    throw InputError(file + ": field '" + field + "' = " + formatNumber(v) + " is not a positive whole number of pixels");
  return int(v);
}

// cos and sin of an angle in degrees, exact at multiples of 90 so that a 4-camera rig has clean
// rotation matrices (no 6e-17 entries).
std::pair<double, double> cosSinDegrees(double degrees) {
  const double reduced = std::fmod(degrees, 360.0);
  const double quarter = reduced / 90.0;
  if (quarter == std::floor(quarter)) {
    switch ((int(quarter) % 4 + 4) % 4) {
      case 0: return {1, 0};
      case 1: return {0, 1};
      case 2: return {-1, 0};
      default: return {0, -1};
    }
  }
  const double radians = reduced * std::numbers::pi / 180.0;
  return {std::cos(radians), std::sin(radians)};
}

// OpenCV's parser errors carry "<name>(<line>): <what>" in the function field (and the function in the
// message field); turn that into "line N: what", shifted back over the lines loadCamera added.
std::string parseErrorText(const cv::Exception& e, int added_lines) {
  if (e.code == cv::Error::StsParseError) {
    const std::string& s = e.func;
    const std::size_t close = s.rfind("): ");
    const std::size_t open = close == std::string::npos ? std::string::npos : s.rfind('(', close);
    if (open != std::string::npos) {
      const std::string digits = s.substr(open + 1, close - open - 1);
      if (!digits.empty() && std::all_of(digits.begin(), digits.end(), [](unsigned char c) { return std::isdigit(c); })) {
        const int line = std::max(1, std::stoi(digits) - added_lines);
        return "line " + std::to_string(line) + ": " + s.substr(close + 3);
      }
    }
  }
  return e.err;
}

void writeMatrix(cv::FileStorage& fs, const std::string& field, const double* data, int rows, int cols) {
  cv::Mat m(rows, cols, CV_64F);
  std::copy(data, data + rows * cols, m.ptr<double>());
  fs << field << m;
}

}  // namespace

Eigen::Vector2d Camera::projectIdeal(const Eigen::Vector3d& camera_point) const {
  const Eigen::Vector2d n = normalizedCoordinates(camera_point);
  return {n.x() * intrinsics.fx + intrinsics.cx, n.y() * intrinsics.fy + intrinsics.cy};
}

Eigen::Vector2d Camera::projectDistorted(const Eigen::Vector3d& camera_point) const {
  const Eigen::Vector2d n = normalizedCoordinates(camera_point);
  const double x = n.x(), y = n.y();
  const auto& k = intrinsics.distortion;  // k1 k2 p1 p2 k3
  const double r2 = x * x + y * y, r4 = r2 * r2, r6 = r4 * r2;
  const double a1 = 2 * x * y, a2 = r2 + 2 * x * x, a3 = r2 + 2 * y * y;
  const double cdist = 1 + k[0] * r2 + k[1] * r4 + k[4] * r6;
  const double xd = x * cdist + k[2] * a1 + k[3] * a2;
  const double yd = y * cdist + k[2] * a3 + k[3] * a1;
  return {xd * intrinsics.fx + intrinsics.cx, yd * intrinsics.fy + intrinsics.cy};
}

void validateCamera(const Camera& camera, const std::string& context) {
  const auto& in = camera.intrinsics;
  auto fail = [&](const std::string& why) { throw InputError(context + ": " + why); };
  if (!std::isfinite(in.fx) || in.fx <= 0) fail("focal length fx = " + formatNumber(in.fx) + " is not positive");
  if (!std::isfinite(in.fy) || in.fy <= 0) fail("focal length fy = " + formatNumber(in.fy) + " is not positive");
  if (!std::isfinite(in.cx) || !std::isfinite(in.cy))
    fail("principal point (" + formatNumber(in.cx) + ", " + formatNumber(in.cy) + ") is not finite");
  for (double d : in.distortion)
    if (!std::isfinite(d)) fail("distortion coefficient " + formatNumber(d) + " is not finite");
  if (in.width <= 0) fail("image_width = " + std::to_string(in.width) + " is not positive");
  if (in.height <= 0) fail("image_height = " + std::to_string(in.height) + " is not positive");
  if (!camera.rotation.allFinite()) fail("rotation_matrix has a non-finite entry");
  if (!camera.translation.allFinite()) fail("translation has a non-finite entry");
  const double orthogonality = (camera.rotation.transpose() * camera.rotation - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
  if (orthogonality > 1e-6)
    fail("rotation_matrix is not orthonormal (max |R^T R - I| = " + formatNumber(orthogonality) + ", tolerance 1e-6)");
  const double det = camera.rotation.determinant();
  if (std::abs(det - 1) > 1e-6) fail("rotation_matrix has determinant " + formatNumber(det) + ", expected +1 (a reflection)");
}

Camera loadCamera(const std::filesystem::path& path, bool* has_pose) {
  const std::string file = path.string();
  const int format = storageFormat(path);
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) throw InputError(file + ": camera file does not exist");
  std::ifstream in(path, std::ios::binary);
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (!in && !in.eof()) throw InputError(file + ": cannot read camera file");
  if (text.starts_with("\xEF\xBB\xBF")) text.erase(0, 3);
  const std::size_t first = text.find_first_not_of(" \t\r\n");
  if (first == std::string::npos) throw InputError(file + ": camera file is empty");
  text.erase(0, first);
  // FileStorage recognises YAML and XML only by their signature line, which hand-written files
  // (and other tools' calibration output) often lack; the extension already says what the file is.
  int added_lines = 0;
  if (format == cv::FileStorage::FORMAT_YAML && !text.starts_with("%YAML")) {
    text.insert(0, "%YAML:1.0\n");
    added_lines = 1;
  }
  if (format == cv::FileStorage::FORMAT_XML && !text.starts_with("<?xml")) {
    text.insert(0, "<?xml version=\"1.0\"?>\n");
    added_lines = 1;
  }

  cv::FileStorage fs;
  try {
    fs.open(text, cv::FileStorage::READ | cv::FileStorage::MEMORY | format);
  } catch (const cv::Exception& e) {
    throw InputError(file + ": not a valid OpenCV FileStorage file: " + parseErrorText(e, added_lines));
  }
  if (!fs.isOpened()) throw InputError(file + ": not a valid OpenCV FileStorage file");

  Camera camera;
  try {
    const cv::FileNode name = fs["name"];
    camera.name = name.isString() ? name.string() : path.stem().string();

    const auto K = readSized(fs, file, "camera_matrix", 9, "3x3");
    // The model has no skew and a unit last row; anything else would be silently misprojected.
    const double zero_entries[] = {K[1], K[3], K[6], K[7]};
    for (double z : zero_entries)
      if (z != 0)
        throw InputError(file + ": field 'camera_matrix' has skew or off-diagonal entry " + formatNumber(z) +
                         "; expected [fx 0 cx; 0 fy cy; 0 0 1]");
    if (K[8] != 1)
      throw InputError(file + ": field 'camera_matrix' has bottom-right entry " + formatNumber(K[8]) + ", expected 1");
    camera.intrinsics.fx = K[0];
    camera.intrinsics.cx = K[2];
    camera.intrinsics.fy = K[4];
    camera.intrinsics.cy = K[5];
    if (K[0] <= 0 || K[4] <= 0)
      throw InputError(file + ": field 'camera_matrix' has non-positive focal length (fx = " + formatNumber(K[0]) +
                       ", fy = " + formatNumber(K[4]) + ")");

    const cv::FileNode dist = fs["distortion_coefficients"];
    if (dist.empty() || dist.isNone())
      throw InputError(file + ": missing field 'distortion_coefficients' (k1 k2 p1 p2 [k3 ...])");
    const auto d = readNumbers(dist, file, "distortion_coefficients");
    if (d.size() < 4)
      throw InputError(file + ": field 'distortion_coefficients' has " + std::to_string(d.size()) +
                       " values, expected 4, 5 or more (k1 k2 p1 p2 [k3 ...])");
    for (std::size_t i = 5; i < d.size(); ++i)
      if (d[i] != 0)
        throw InputError(file + ": field 'distortion_coefficients' value " + std::to_string(i + 1) + " = " +
                         formatNumber(d[i]) + " is not supported (only k1 k2 p1 p2 k3; rational, thin-prism and tilt terms must be 0)");
    std::copy_n(d.begin(), std::min<std::size_t>(5, d.size()), camera.intrinsics.distortion.begin());

    camera.intrinsics.width = readPositiveInt(fs, file, "image_width");
    camera.intrinsics.height = readPositiveInt(fs, file, "image_height");

    const cv::FileNode rm = fs["rotation_matrix"], rv = fs["rotation_vector"], tn = fs["translation"];
    const bool has_matrix = !rm.empty() && !rm.isNone(), has_vector = !rv.empty() && !rv.isNone();
    const bool has_translation = !tn.empty() && !tn.isNone();
    if (has_matrix && has_vector)
      throw InputError(file + ": both 'rotation_matrix' and 'rotation_vector' are given; give one");
    if (has_pose) *has_pose = true;
    if (has_pose && !has_matrix && !has_vector && !has_translation) {
      // Intrinsics only: the pose is to be found from the image (thermal/camera_registration.h).
      *has_pose = false;
      validateCamera(camera, file);
      return camera;
    }
    if (!has_matrix && !has_vector)
      throw InputError(file + ": missing field 'rotation_matrix' (3x3) or 'rotation_vector' (3, Rodrigues)");
    if (has_matrix) {
      const auto R = readSized(fs, file, "rotation_matrix", 9, "3x3");
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) camera.rotation(r, c) = R[3 * r + c];
    } else {
      const auto r = readSized(fs, file, "rotation_vector", 3, "3 (Rodrigues)");
      cv::Matx33d R;
      cv::Rodrigues(cv::Vec3d(r[0], r[1], r[2]), R);
      for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) camera.rotation(i, j) = R(i, j);
    }
    const auto t = readSized(fs, file, "translation", 3, "3, mm");
    camera.translation = {t[0], t[1], t[2]};
  } catch (const cv::Exception& e) {
    throw InputError(file + ": invalid camera file: " + e.err);
  }
  validateCamera(camera, file);
  return camera;
}

void saveCamera(const std::filesystem::path& path, const Camera& camera) {
  const int format = storageFormat(path);
  validateCamera(camera, path.string());
  const auto& in = camera.intrinsics;
  std::string text;
  try {
    cv::FileStorage fs(path.filename().string(), cv::FileStorage::WRITE | cv::FileStorage::MEMORY | format);
    if (!camera.name.empty()) fs << "name" << camera.name;
    fs << "image_width" << in.width << "image_height" << in.height;
    const double K[9] = {in.fx, 0, in.cx, 0, in.fy, in.cy, 0, 0, 1};
    writeMatrix(fs, "camera_matrix", K, 3, 3);
    writeMatrix(fs, "distortion_coefficients", in.distortion.data(), 1, 5);
    double R[9];
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) R[3 * r + c] = camera.rotation(r, c);
    writeMatrix(fs, "rotation_matrix", R, 3, 3);
    writeMatrix(fs, "translation", camera.translation.data(), 3, 1);
    text = fs.releaseAndGetString();
  } catch (const cv::Exception& e) {
    throw Error(path.string() + ": cannot encode camera: " + e.err);
  }
  writeFileAtomically(path, [&](std::ostream& os) { os << text; });
}

CameraIntrinsics intrinsicsFromFieldOfView(int width, int height, double fov_deg, const std::string& context) {
  if (!(fov_deg > 1 && fov_deg < 179))
    throw InputError(context + ": field of view " + formatNumber(fov_deg) + " deg is outside (1, 179): give a camera file with the intrinsics");
  if (width <= 0 || height <= 0) throw InputError(context + ": image size " + std::to_string(width) + "x" + std::to_string(height));
  CameraIntrinsics k;
  k.width = width;
  k.height = height;
  k.fx = k.fy = 0.5 * width / std::tan(0.5 * fov_deg * std::acos(-1.0) / 180);
  k.cx = 0.5 * (width - 1);
  k.cy = 0.5 * (height - 1);
  return k;
}

RigFrame rigFrame(const mesh::TriangleMesh& mesh) {
  const mesh::LimbAxis axis = mesh::limbAxis(mesh);
  RigFrame f;
  f.point = axis.point;
  f.direction = axis.direction;
  f.min_projection = axis.min_projection;
  f.max_projection = axis.max_projection;
  const Eigen::Vector3d& d = axis.direction;
  // Reference direction for angle 0: the world axis least aligned with the limb axis (ties go to x,
  // then y), made perpendicular to it. For a limb along z this is +x, and angle 90 is +y.
  int least = 0;
  for (int i = 1; i < 3; ++i)
    if (std::abs(d[i]) < std::abs(d[least]) - 1e-6) least = i;  // near-equal counts as a tie: rounding must not pick
  const Eigen::Vector3d world_axis = Eigen::Vector3d::Unit(least);
  f.e0 = (world_axis - world_axis.dot(d) * d).normalized();
  f.e1 = d.cross(f.e0);
  return f;
}

Eigen::Vector3d RigFrame::radial(double angle_deg) const {
  const auto [c, s] = cosSinDegrees(angle_deg);
  return c * e0 + s * e1;
}

Eigen::Matrix3d RigFrame::lookAtAxis(double angle_deg) const {
  const Eigen::Vector3d z = -radial(angle_deg);  // optical axis towards the axis point
  const Eigen::Vector3d y = -direction;          // image down = against the limb axis, so the limb runs vertically
  const Eigen::Vector3d x = y.cross(z);          // right-handed camera frame, det R = +1
  Eigen::Matrix3d r;
  r.row(0) = x.transpose();
  r.row(1) = y.transpose();
  r.row(2) = z.transpose();
  return r;
}

std::vector<Camera> rigCameras(const mesh::TriangleMesh& mesh, const RigOptions& options) {
  if (options.count < 1 || options.count > 8)
    throw InputError("rig: count = " + std::to_string(options.count) + " is outside 1 to 8");
  if (!std::isfinite(options.distance_mm) || options.distance_mm <= 0)
    throw InputError("rig: distance_mm = " + formatNumber(options.distance_mm) + " is not positive");
  if (!std::isfinite(options.height_fraction) || options.height_fraction < 0 || options.height_fraction > 1)
    throw InputError("rig: height_fraction = " + formatNumber(options.height_fraction) + " is outside [0, 1]");
  if (!std::isfinite(options.start_angle_deg))
    throw InputError("rig: start_angle_deg = " + formatNumber(options.start_angle_deg) + " is not finite");

  const RigFrame frame = rigFrame(mesh);
  const Eigen::Vector3d target = frame.target(options.height_fraction);

  std::vector<Camera> cameras;
  cameras.reserve(std::size_t(options.count));
  for (int i = 0; i < options.count; ++i) {
    const double angle = options.start_angle_deg + 360.0 * i / options.count;
    const Eigen::Vector3d center = target + options.distance_mm * frame.radial(angle);
    Camera cam;
    cam.name = "rig_" + std::to_string(i);
    cam.intrinsics = options.intrinsics;
    cam.rotation = frame.lookAtAxis(angle);
    cam.translation = -cam.rotation * center;
    validateCamera(cam, "rig camera " + std::to_string(i));
    cameras.push_back(std::move(cam));
  }
  return cameras;
}

}  // namespace castforge::thermal
