#pragma once
// @brief Deterministic random numbers: the same bits on every platform.
//
//   std::mt19937_64 rng(seed);
//   double u = castforge::unitInterval(rng);  // in [0, 1)
//
// std::mt19937_64's raw output is specified by the standard, its distributions are not, so
// castforge maps the top 53 bits itself.

#include <random>

namespace castforge {

inline double unitInterval(std::mt19937_64& rng) { return double(rng() >> 11) * 0x1.0p-53; }

}  // namespace castforge
