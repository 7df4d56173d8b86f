#include "thermal/field_preview.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/atomic_file.h"
#include "core/error.h"
#include "thermal/depth_raster.h"

namespace castforge::thermal {

namespace {

std::string label(double v, const std::string& unit) {
  char text[64];
  std::snprintf(text, sizeof text, "%.2f%s%s", v, unit.empty() ? "" : " ", unit.c_str());
  return text;
}

}  // namespace

void writeFieldPreview(const std::filesystem::path& path, const mesh::TriangleMesh& mesh, const std::vector<double>& values,
                       const Camera& camera, const PreviewOptions& options) {
  const std::vector<uint8_t> png = renderFieldPreview(mesh, values, camera, options);
  writeFileAtomically(path, [&](std::ostream& os) { os.write(reinterpret_cast<const char*>(png.data()), std::streamsize(png.size())); });
}

std::vector<uint8_t> renderFieldPreview(const mesh::TriangleMesh& mesh, const std::vector<double>& values, const Camera& camera,
                                        const PreviewOptions& options) {
  if (values.size() != mesh.vertexCount())
    throw Error("preview " + options.title + ": " + std::to_string(values.size()) + " values for " +
                std::to_string(mesh.vertexCount()) + " vertices");
  const DepthMap depth = rasterizeDepth(mesh, camera, /*with_faces=*/true);
  double lo = options.min.value_or(*std::min_element(values.begin(), values.end()));
  double hi = options.max.value_or(*std::max_element(values.begin(), values.end()));
  if (!(hi > lo)) hi = lo + 1e-6;

  const int W = depth.width, H = depth.height;
  std::vector<Eigen::Vector3d> cam(mesh.vertexCount());
  for (std::size_t i = 0; i < cam.size(); ++i) cam[i] = camera.toCamera(mesh.positions[i]);
  cv::Mat levels(H, W, CV_8UC1, cv::Scalar(0));
  cv::Mat covered(H, W, CV_8UC1, cv::Scalar(0));
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      const uint32_t f = depth.face[std::size_t(y) * W + x];
      if (f == kNoFace) continue;
      const auto& t = mesh.triangles[f];
      Eigen::Vector2d s[3];
      for (int k = 0; k < 3; ++k) s[k] = camera.projectIdeal(cam[t[k]]);
      auto edge = [](const Eigen::Vector2d& a, const Eigen::Vector2d& b, const Eigen::Vector2d& p) {
        return (b.x() - a.x()) * (p.y() - a.y()) - (b.y() - a.y()) * (p.x() - a.x());
      };
      const Eigen::Vector2d p(x, y);
      const double area = edge(s[0], s[1], s[2]);
      double b[3] = {edge(s[1], s[2], p) / area, edge(s[2], s[0], p) / area, edge(s[0], s[1], p) / area};
      // Perspective-correct weights: screen barycentrics divided by depth, renormalized.
      double sum = 0;
      for (int k = 0; k < 3; ++k) sum += (b[k] = std::max(b[k], 0.0) / cam[t[k]].z());
      double v = 0;
      for (int k = 0; k < 3; ++k) v += b[k] / sum * values[t[k]];
      levels.at<uint8_t>(y, x) = uint8_t(std::lround(255.0 * std::clamp((v - lo) / (hi - lo), 0.0, 1.0)));
      covered.at<uint8_t>(y, x) = 255;
    }
  const int map_id = options.color_map == ColorMap::Inferno ? cv::COLORMAP_INFERNO : cv::COLORMAP_VIRIDIS;
  cv::Mat colored;
  cv::applyColorMap(levels, colored, map_id);

  const int legend_width = 130;
  cv::Mat canvas(H, W + legend_width, CV_8UC3, cv::Scalar(48, 48, 48));
  colored.copyTo(canvas(cv::Rect(0, 0, W, H)), covered);
  // Legend: a vertical bar of the colour map, max at the top.
  const int bar_top = H / 8, bar_height = H * 3 / 4, bar_left = W + 12, bar_width = 22;
  cv::Mat ramp(bar_height, 1, CV_8UC1);
  for (int r = 0; r < bar_height; ++r) ramp.at<uint8_t>(r, 0) = uint8_t(std::lround(255.0 * (bar_height - 1 - r) / (bar_height - 1)));
  cv::Mat ramp_colored;
  cv::applyColorMap(ramp, ramp_colored, map_id);
  cv::resize(ramp_colored, canvas(cv::Rect(bar_left, bar_top, bar_width, bar_height)), cv::Size(bar_width, bar_height), 0, 0,
             cv::INTER_NEAREST);
  cv::rectangle(canvas, cv::Rect(bar_left, bar_top, bar_width, bar_height), cv::Scalar(230, 230, 230), 1);
  const double font = 0.42;
  const cv::Scalar text_color(240, 240, 240);
  for (int k = 0; k <= 2; ++k) {
    const double value = hi - (hi - lo) * k / 2.0;
    const int y = bar_top + (bar_height - 1) * k / 2;
    cv::line(canvas, {bar_left + bar_width, y}, {bar_left + bar_width + 5, y}, text_color, 1);
    cv::putText(canvas, label(value, options.unit), {bar_left + bar_width + 8, y + 4}, cv::FONT_HERSHEY_SIMPLEX, font, text_color, 1,
                cv::LINE_AA);
  }
  cv::putText(canvas, options.title, {8, 20}, cv::FONT_HERSHEY_SIMPLEX, 0.55, text_color, 1, cv::LINE_AA);
  cv::putText(canvas, camera.name, {8, H - 10}, cv::FONT_HERSHEY_SIMPLEX, font, text_color, 1, cv::LINE_AA);

  std::vector<uchar> png;
  if (!cv::imencode(".png", canvas, png)) throw Error("preview " + options.title + ": PNG encoding failed");
  return png;
}

}  // namespace castforge::thermal
