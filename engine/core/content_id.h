#pragma once
// @brief Identifiers derived from content, for file formats that want a UUID (3MF's p:UUID, the
// OpenVDB file header): the same job writes the same bytes, where a random UUID would make every
// run's files differ.
//
//   ContentHash h;  h.add(vertices.data(), bytes);  h.add("half_a");
//   std::string id = h.uuid();   // "3f2a...-....-5...-8...-............", RFC 4122 layout, version 5 bits
//
// The hash is FNV-1a 64 run twice with different offset bases, mixed by SplitMix64: an identifier,
// not a cryptographic digest.

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <string>
#include <string_view>

namespace castforge {

class ContentHash {
 public:
  ContentHash& add(const void* data, std::size_t bytes) {
    const auto* p = static_cast<const unsigned char*>(data);
    for (std::size_t i = 0; i < bytes; ++i) {
      a_ = (a_ ^ p[i]) * kPrime;
      b_ = (b_ ^ p[i]) * kPrime;
    }
    return *this;
  }
  ContentHash& add(std::string_view text) {
    add(text.data(), text.size());
    const unsigned char end = 0;  // "ab" + "c" differs from "a" + "bc"
    return add(&end, 1);
  }
  ContentHash& add(uint64_t value) { return add(&value, sizeof value); }

  /// The 128 bits as a UUID string, with the version (5) and variant (10xx) bits of RFC 4122.
  std::string uuid() const {
    uint64_t hi = mix(a_ ^ mix(b_)), lo = mix(b_ + 0x9e3779b97f4a7c15ULL * (a_ | 1));
    hi = (hi & ~0xF000ULL) | 0x5000ULL;                       // version 5 (name-based)
    lo = (lo & 0x3FFFFFFFFFFFFFFFULL) | 0x8000000000000000ULL;  // variant 10xx
    char s[37];
    std::snprintf(s, sizeof s, "%08x-%04x-%04x-%04x-%012llx", unsigned(hi >> 32), unsigned(hi >> 16 & 0xFFFF),
                  unsigned(hi & 0xFFFF), unsigned(lo >> 48), static_cast<unsigned long long>(lo & 0xFFFFFFFFFFFFULL));
    return s;
  }

 private:
  static constexpr uint64_t kPrime = 0x100000001b3ULL;
  static uint64_t mix(uint64_t z) {
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    return z ^ (z >> 31);
  }
  uint64_t a_ = 0xcbf29ce484222325ULL;  // FNV-1a 64's offset basis
  uint64_t b_ = 0x84222325cbf29ce4ULL;  // a second basis: two independent 64-bit halves
};

}  // namespace castforge
