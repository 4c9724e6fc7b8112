// CRC-32C (Castagnoli, RFC 3720) and TFRecord's masking of stored CRCs.
//
// crc32c() uses the SSE4.2 crc32 instruction when the CPU has it and a slicing table
// otherwise; both give identical results (tests check them against formats.md 1.2).
#pragma once

#include <cstddef>
#include <cstdint>
#include <string_view>

namespace rold::shards {

// CRC-32C of data, continuing from a previous crc (0 to start), as TF's Extend(crc, data, n).
uint32_t crc32c_extend(uint32_t crc, const void* data, size_t n);
inline uint32_t crc32c(const void* data, size_t n) { return crc32c_extend(0, data, n); }
inline uint32_t crc32c(std::string_view s) { return crc32c(s.data(), s.size()); }

// The two implementations, exposed for tests and benchmarks.
uint32_t crc32c_extend_portable(uint32_t crc, const void* data, size_t n);
uint32_t crc32c_extend_hardware(uint32_t crc, const void* data, size_t n);  // requires sse4.2
bool crc32c_hardware_available();

inline constexpr uint32_t kCrcMaskDelta = 0xa282ead8u;
inline constexpr uint32_t crc32c_mask(uint32_t crc) {
  return ((crc >> 15) | (crc << 17)) + kCrcMaskDelta;
}
inline constexpr uint32_t crc32c_unmask(uint32_t masked) {
  uint32_t rot = masked - kCrcMaskDelta;
  return (rot >> 17) | (rot << 15);
}

}  // namespace rold::shards
