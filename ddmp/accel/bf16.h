// bfloat16 <-> float32 as torch converts them, shared by the kernels (ddmp/*.cpp; ddmp/build.py
// puts this header's bytes into every kernel's cache key, so a change here rebuilds them).
#pragma once

#include <cstdint>
#include <cstring>

namespace ddmp_bf16 {

inline float to_float(uint16_t h) {
  const uint32_t u = uint32_t(h) << 16;
  float f;
  std::memcpy(&f, &u, 4);
  return f;
}

inline uint16_t from_float(float f) {  // round to nearest even, as torch does; NaN stays NaN
  uint32_t u;
  std::memcpy(&u, &f, 4);
  const uint32_t rounded = (u + 0x7fffu + ((u >> 16) & 1u)) >> 16;
  const uint32_t quiet_nan = (u >> 16) | 0x40u;
  return uint16_t((u & 0x7fffffffu) > 0x7f800000u ? quiet_nan : rounded);
}

}  // namespace ddmp_bf16
