#pragma once
// Deterministic random inputs for the conformance tests (the same on every platform).
#include <cstdint>
#include <random>
#include <vector>

namespace castforge::test {

inline std::vector<uint32_t> randomUints(std::size_t n, uint32_t bound, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::vector<uint32_t> v(n);
  for (auto& x : v) x = bound ? uint32_t(rng() % bound) : uint32_t(rng());
  return v;
}

/// Uniform in [-range, range), from the raw 64-bit output (no std distribution: those differ between libraries).
inline float randomFloat(std::mt19937_64& rng, float range) {
  return float((double(rng() >> 11) * 0x1.0p-53 * 2.0 - 1.0) * range);
}

}  // namespace castforge::test
