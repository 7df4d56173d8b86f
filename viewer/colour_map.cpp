#include "colour_map.h"

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>

#include "core/error.h"

namespace castforge::viewer {
namespace {

std::array<Rgb, 256> buildTable(int opencv_map) {
  cv::Mat ramp(1, 256, CV_8UC1);
  for (int i = 0; i < 256; ++i) ramp.at<uint8_t>(0, i) = uint8_t(i);
  cv::Mat bgr;
  cv::applyColorMap(ramp, bgr, opencv_map);
  std::array<Rgb, 256> table;
  for (int i = 0; i < 256; ++i) {
    const cv::Vec3b c = bgr.at<cv::Vec3b>(0, i);
    table[i] = {c[2], c[1], c[0]};
  }
  return table;
}

Rgb toRgb(float r, float g, float b) {
  auto byte = [](float x) { return uint8_t(std::lround(std::clamp(x, 0.0f, 1.0f) * 255.0f)); };
  return {byte(r), byte(g), byte(b)};
}

}  // namespace

const std::array<Rgb, 256>& colourTable(ColourMap map) {
  static const std::array<Rgb, 256> inferno = buildTable(cv::COLORMAP_INFERNO);
  static const std::array<Rgb, 256> viridis = buildTable(cv::COLORMAP_VIRIDIS);
  CASTFORGE_ASSERT(map == ColourMap::Inferno || map == ColourMap::Viridis, "colourTable: not a perceptual map");
  return map == ColourMap::Inferno ? inferno : viridis;
}

Rgb mapColour(ColourMap map, double t) {
  if (!(t >= 0)) t = 0;  // NaN too
  const int index = int(std::floor(std::min(t, 1.0) * 255.0 + 0.5));
  return colourTable(map)[index];
}

Rgb mapValue(ColourMap map, double value, double min, double max) {
  return mapColour(map, max > min ? (value - min) / (max - min) : 0.5);
}

Rgb categoricalColour(uint32_t id) {
  // Mirrors surface.frag: hsvToRgb(h, s, v) with the same steps.
  const float h = float(std::fmod(double(id % 4096u) * 0.618034, 1.0));
  const float s = 0.45f + 0.25f * float((id / 7u) % 3u) / 2.0f;
  const float v = 0.80f + 0.15f * float((id / 3u) % 2u);
  float rgb[3];
  const float offsets[3] = {0, 4, 2};
  for (int c = 0; c < 3; ++c) {
    const float k = std::clamp(std::fabs(std::fmod(h * 6.0f + offsets[c], 6.0f) - 3.0f) - 1.0f, 0.0f, 1.0f);
    rgb[c] = v * (1.0f + (k - 1.0f) * s);
  }
  return toRgb(rgb[0], rgb[1], rgb[2]);
}

ColourMap parseColourMap(const std::string& name, const std::string& what) {
  if (name == "inferno") return ColourMap::Inferno;
  if (name == "viridis") return ColourMap::Viridis;
  throw InputError(what + " = " + name + ": not a colour map (inferno | viridis)");
}

const char* colourMapName(ColourMap map) {
  switch (map) {
    case ColourMap::Inferno: return "inferno";
    case ColourMap::Viridis: return "viridis";
    case ColourMap::Categorical: return "categorical";
    case ColourMap::Plain: return "plain";
  }
  return "?";
}

}  // namespace castforge::viewer
