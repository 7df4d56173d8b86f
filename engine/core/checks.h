#pragma once
// @brief The option checks every stage's `validate` is built from. Each names the field by its path
// (the job file's spelling, e.g. "thickness.t_min_mm") and its value, and throws InputError:
//
//   check::positive(o.t_min_mm, path, "t_min_mm");   // "thickness.t_min_mm = -1 must be a positive number"
//   check::atMost(o.t_min_mm, o.t_max_mm, path, "t_min_mm", "t_max_mm");
//
// `path` is the prefix of the options struct ("" for none); the message is "<path>.<field> = <value> ...".

#include <cmath>
#include <string>
#include <string_view>

#include "core/error.h"
#include "core/text.h"

namespace castforge::check {

/// "<path>.<field>" (or just field when path is empty).
inline std::string fieldPath(std::string_view path, std::string_view field) {
  return path.empty() ? std::string(field) : std::string(path) + "." + std::string(field);
}

[[noreturn]] inline void fail(std::string_view path, std::string_view field, double value, std::string_view why) {
  throw InputError(fieldPath(path, field) + " = " + formatNumber(value) + " " + std::string(why));
}

inline void finite(double value, std::string_view path, std::string_view field) {
  if (!std::isfinite(value)) fail(path, field, value, "must be a finite number");
}
inline void positive(double value, std::string_view path, std::string_view field) {
  if (!(value > 0) || !std::isfinite(value)) fail(path, field, value, "must be a positive number");
}
inline void nonNegative(double value, std::string_view path, std::string_view field) {
  if (!(value >= 0) || !std::isfinite(value)) fail(path, field, value, "must be a finite number >= 0");
}
/// lo <= value <= hi (closed) or lo < value < hi (open), finite.
inline void inRange(double value, double lo, double hi, std::string_view path, std::string_view field, bool open = false) {
  const bool inside = open ? (value > lo && value < hi) : (value >= lo && value <= hi);
  if (!inside || !std::isfinite(value))
    fail(path, field, value,
         "must be in " + std::string(open ? "(" : "[") + formatNumber(lo) + ", " + formatNumber(hi) + (open ? ")" : "]"));
}
/// A whole-number count or limit: value >= lo.
inline void atLeast(long long value, long long lo, std::string_view path, std::string_view field) {
  if (value < lo) fail(path, field, double(value), "must be at least " + std::to_string(lo));
}
/// Two fields of one struct that must be ordered: a <= b.
inline void ordered(double a, double b, std::string_view path, std::string_view field_a, std::string_view field_b) {
  if (a > b)
    throw InputError(fieldPath(path, field_a) + " = " + formatNumber(a) + " is above " + fieldPath(path, field_b) + " = " +
                     formatNumber(b));
}

/// Physical sanity bounds that every command applies to what it is given (docs/reliability.md): they
/// turn a unit mistake (a scan in metres, a voxel of 1e-6 mm) into a refusal before any work, where it
/// would otherwise run for minutes and exhaust the memory.
inline constexpr double kMinVoxelMm = 0.1, kMaxVoxelMm = 5.0;   ///< a voxel of a cast's grids
inline constexpr double kMinLimbMm = 50.0, kMaxLimbMm = 1500.0;  ///< the largest extent of a limb scan

/// A voxel edge in [kMinVoxelMm, kMaxVoxelMm].
inline void voxelSize(double value, std::string_view path, std::string_view field) {
  if (!(value >= kMinVoxelMm && value <= kMaxVoxelMm) || !std::isfinite(value))
    fail(path, field, value,
         "must be in [" + formatNumber(kMinVoxelMm) + ", " + formatNumber(kMaxVoxelMm) + "] mm (a voxel of the cast's grid)");
}

}  // namespace castforge::check
