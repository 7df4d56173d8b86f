// The viewer's colour maps against matplotlib's published endpoints and the rules the shader follows.
#include "viewer/colour_map.h"

#include <gtest/gtest.h>

#include <cstdlib>
#include <set>

#include "core/error.h"

namespace castforge::viewer {
namespace {

void expectNear(const Rgb& got, const Rgb& want, int tolerance) {
  for (int c = 0; c < 3; ++c) EXPECT_LE(std::abs(int(got[c]) - int(want[c])), tolerance) << "channel " << c;
}

TEST(ColourMap, endpoints_are_matplotlibs) {
  // matplotlib: inferno(0) = (0, 0, 4), inferno(1) = (252, 255, 164); viridis(0) = (68, 1, 84), viridis(1) = (253, 231, 37).
  expectNear(mapColour(ColourMap::Inferno, 0), {0, 0, 4}, 2);
  expectNear(mapColour(ColourMap::Inferno, 1), {252, 255, 164}, 2);
  expectNear(mapColour(ColourMap::Viridis, 0), {68, 1, 84}, 2);
  expectNear(mapColour(ColourMap::Viridis, 1), {253, 231, 37}, 2);
}

TEST(ColourMap, maps_values_by_rounding_to_the_nearest_entry_and_clamps) {
  const auto& table = colourTable(ColourMap::Inferno);
  EXPECT_EQ(mapValue(ColourMap::Inferno, 5.0, 0.0, 10.0), table[128]);  // 127.5 rounds up
  EXPECT_EQ(mapValue(ColourMap::Inferno, -3.0, 0.0, 10.0), table[0]);
  EXPECT_EQ(mapValue(ColourMap::Inferno, 30.0, 0.0, 10.0), table[255]);
  EXPECT_EQ(mapValue(ColourMap::Inferno, 1.0, 2.0, 2.0), table[128]);  // empty range: the middle
  // Inferno's luminance grows monotonically: brighter means hotter.
  auto luminance = [](const Rgb& c) { return 0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2]; };
  for (int i = 8; i < 256; i += 8) EXPECT_GT(luminance(table[i]), luminance(table[i - 8])) << i;
}

TEST(ColourMap, neighbouring_cells_get_different_colours) {
  for (uint32_t id = 0; id < 500; ++id) {
    const Rgb a = categoricalColour(id), b = categoricalColour(id + 1);
    EXPECT_GT(std::abs(int(a[0]) - int(b[0])) + std::abs(int(a[1]) - int(b[1])) + std::abs(int(a[2]) - int(b[2])), 30) << id;
  }
}

TEST(ColourMap, parses_names_and_rejects_others) {
  EXPECT_EQ(parseColourMap("viridis", "--colour-map"), ColourMap::Viridis);
  try {
    parseColourMap("jet", "--colour-map");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("--colour-map = jet"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace castforge::viewer
