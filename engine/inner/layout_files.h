#pragma once
// @brief The inner layer's cutting files: the sheet's outlines as SVG (a viewBox in millimetres, one
// closed <path> per outline, strokes only, as laser cutters read them; y downward, so the sheet reads
// as seen from above) and as DXF R12 (AC1009, one closed POLYLINE per outline on layer CUT, written
// with dxflib; y upward). Both put the sheet's bounding box at the origin.
//
//   writeLayoutSvg(sheet, "inner_layout.svg");
//   writeLayoutDxf(sheet, "inner_layout.dxf");

#include <filesystem>

#include "inner/sheet.h"

namespace castforge::inner {

/// Throws Error when the file cannot be written.
void writeLayoutSvg(const Sheet& sheet, const std::filesystem::path& path);
void writeLayoutDxf(const Sheet& sheet, const std::filesystem::path& path);

}  // namespace castforge::inner
