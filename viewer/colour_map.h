#pragma once
// @brief The viewer's colour maps: matplotlib's perceptual inferno and viridis (OpenCV's tables, the
// same ones as the thermal previews) and a categorical palette for cell ids. The GPU shader
// (viewer/shaders/surface.frag) indexes the same 256 entries, so a screenshot can be checked here.
//
//   using namespace castforge::viewer;
//   Rgb hot = mapColour(ColourMap::Inferno, 0.97);          // t in [0, 1]
//   Rgb c = mapValue(ColourMap::Viridis, 4.6, 4.0, 6.0);    // value, range min, range max (4.6 mm)

#include <array>
#include <cstdint>
#include <string>

namespace castforge::viewer {

enum class ColourMap { Inferno = 0, Viridis = 1, Categorical = 2, Plain = 3 };

using Rgb = std::array<uint8_t, 3>;

/// The 256 entries of a perceptual map (Inferno or Viridis), entry 0 for the range's minimum.
const std::array<Rgb, 256>& colourTable(ColourMap map);
/// Entry round(255 t) of the table, t clamped to [0, 1] (what the shader does).
Rgb mapColour(ColourMap map, double t);
/// The colour of `value` in [min, max] (the middle entry when max <= min).
Rgb mapValue(ColourMap map, double value, double min, double max);
/// The categorical palette's colour of a cell id (golden-ratio hue steps; surface.frag's categorical()).
Rgb categoricalColour(uint32_t id);

/// "inferno" | "viridis"; throws InputError naming `what` otherwise.
ColourMap parseColourMap(const std::string& name, const std::string& what);
const char* colourMapName(ColourMap map);

}  // namespace castforge::viewer
