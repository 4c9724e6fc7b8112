// A small deterministic random generator (xoshiro256**, seeded by splitmix64) with its own
// uniform and normal transforms, so that a seed gives the same numbers on every platform
// and standard library (std::normal_distribution is implementation-defined).
#pragma once

#include <cmath>
#include <cstdint>
#include <string_view>

#include "rold/shards/hash.h"

namespace rold::sim {

using shards::splitmix64;

// Stable seed of (seed, name, index): the same triple gives the same seed everywhere.
inline uint64_t derive_seed(uint64_t seed, std::string_view name, uint64_t index) {
  // FNV-1a over the name, from the basis the simulator's seeds were defined with (one digit
  // short of FNV's own): kept, so that every corpus and evaluation seed stays the same.
  const uint64_t h = shards::fnv1a64(name, 1469598103934665603ull);
  return splitmix64(splitmix64(seed) ^ splitmix64(h) ^ splitmix64(index + 0x632be59bd9b4e019ull));
}

class Rng {
 public:
  explicit Rng(uint64_t seed) {
    uint64_t x = seed;
    for (auto& s : s_) {
      x = splitmix64(x);
      s = x;
    }
  }
  uint64_t next() { return shards::xoshiro256ss_next(s_); }
  double uniform() { return static_cast<double>(next() >> 11) * 0x1.0p-53; }  // [0, 1)
  double uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }
  int uniform_int(int n) { return static_cast<int>(next() % static_cast<uint64_t>(n)); }  // [0, n)
  bool bernoulli(double p) { return uniform() < p; }
  double normal() {  // Box-Muller, one value per call (the pair's second half is dropped)
    double u1 = uniform();
    if (u1 < 1e-300) u1 = 1e-300;
    const double u2 = uniform();
    return std::sqrt(-2.0 * std::log(u1)) * std::cos(6.283185307179586 * u2);
  }

 private:
  uint64_t s_[4];
};

}  // namespace rold::sim
