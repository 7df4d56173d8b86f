#include "legend.h"

#include <cmath>

namespace castforge::viewer {

LegendLayout legendLayout(int width, int height) {
  LegendLayout l;
  l.bar_x1 = width - 24;
  l.bar_x0 = l.bar_x1 - 26;
  l.bar_y0 = int(std::lround(0.16 * height));
  l.bar_y1 = int(std::lround(0.84 * height));
  l.text_right = l.bar_x0 - 8;
  l.title_y = l.bar_y0 - 44;
  return l;
}

double legendFraction(const LegendLayout& l, int y) {
  const int rows = l.bar_y1 - l.bar_y0;
  return rows <= 1 ? 0.5 : 1.0 - double(y - l.bar_y0) / double(rows - 1);
}

}  // namespace castforge::viewer
