#pragma once
// @brief Where the colour legend sits in an image (screenshots and the window draw it the same way),
// so tests can read the bar's pixels back.
//
//   LegendLayout l = legendLayout(1000, 800);
//   // pixel row y in [l.bar_y0, l.bar_y1) of the bar has colour mapColour(map, legendFraction(l, y))

namespace castforge::viewer {

struct LegendLayout {
  int bar_x0 = 0, bar_x1 = 0;  ///< columns [x0, x1) of the colour bar
  int bar_y0 = 0, bar_y1 = 0;  ///< rows [y0, y1): y0 shows the range's maximum, y1 - 1 its minimum
  int text_right = 0;          ///< the value labels end here (left of the bar)
  int title_y = 0;             ///< top of the title line
};

LegendLayout legendLayout(int width, int height);
/// The colour-map fraction shown on bar row y (1 at bar_y0, 0 at bar_y1 - 1).
double legendFraction(const LegendLayout& layout, int y);

}  // namespace castforge::viewer
