// Small non-cryptographic hashes and generators for stable seeds, splits and buckets, the
// same on every platform and standard library (integrity checks use crc32c.h).
#pragma once

#include <cinttypes>
#include <cstdint>
#include <cstdio>
#include <string>
#include <string_view>

namespace rold::shards {

inline constexpr uint64_t kGoldenGamma = 0x9e3779b97f4a7c15ull;

// SplitMix64's output for state x: the finaliser of x + the golden-ratio increment.
inline uint64_t splitmix64(uint64_t x) {
  uint64_t z = x + kGoldenGamma;
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
  return z ^ (z >> 31);
}

// The SplitMix64 generator: the output for *state, which then advances.
inline uint64_t splitmix64_next(uint64_t* state) {
  const uint64_t z = splitmix64(*state);
  *state += kGoldenGamma;
  return z;
}

// One step of xoshiro256** on its 4-word state: the next 64 random bits.
inline uint64_t xoshiro256ss_next(uint64_t s[4]) {
  auto rotl = [](uint64_t x, int k) { return (x << k) | (x >> (64 - k)); };
  const uint64_t result = rotl(s[1] * 5, 7) * 9;
  const uint64_t t = s[1] << 17;
  s[2] ^= s[0];
  s[3] ^= s[1];
  s[1] ^= s[2];
  s[0] ^= s[3];
  s[2] ^= t;
  s[3] = rotl(s[3], 45);
  return result;
}

// FNV-1a (64-bit) of the bytes, from `basis` (FNV's offset basis by default).
inline constexpr uint64_t kFnv1aBasis = 0xcbf29ce484222325ull;
inline uint64_t fnv1a64(std::string_view s, uint64_t basis = kFnv1aBasis) {
  uint64_t h = basis;
  for (unsigned char c : s) h = (h ^ c) * 0x100000001b3ull;
  return h;
}

// A 64-bit value as 16 lower-case hex digits (seeds, fingerprints in JSON).
inline std::string hex64(uint64_t v) {
  char b[20];
  std::snprintf(b, sizeof b, "%016" PRIx64, v);
  return b;
}

}  // namespace rold::shards
