#pragma once
// @brief Plain types whose layout matches GLSL std430 buffers.

#include <cstdint>

namespace castforge::gpu {

struct alignas(16) Float4 {
  float x = 0, y = 0, z = 0, w = 0;
  friend bool operator==(const Float4&, const Float4&) = default;
};
static_assert(sizeof(Float4) == 16 && alignof(Float4) == 16, "Float4 must match GLSL vec4 (std430)");

struct alignas(8) Float2 {
  float x = 0, y = 0;
  friend bool operator==(const Float2&, const Float2&) = default;
};
static_assert(sizeof(Float2) == 8 && alignof(Float2) == 8, "Float2 must match GLSL vec2 (std430)");

struct alignas(16) UInt4 {
  uint32_t x = 0, y = 0, z = 0, w = 0;
  friend bool operator==(const UInt4&, const UInt4&) = default;
};
static_assert(sizeof(UInt4) == 16 && alignof(UInt4) == 16, "UInt4 must match GLSL uvec4 (std430)");

struct Double4 {
  double x = 0, y = 0, z = 0, w = 0;
};

inline constexpr uint32_t kInvalidIndex = 0xFFFFFFFFu;

}  // namespace castforge::gpu
