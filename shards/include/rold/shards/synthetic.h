// Synthetic episodes whose every value encodes its own episode id, step and dimension, so
// that a read-back is checked by arithmetic (tests, benchmarks, the built-in demo).
#pragma once

#include <cstdint>
#include <functional>
#include <string>

#include "rold/shards/episode.h"
#include "rold/shards/status.h"

namespace rold::shards {

struct SyntheticOptions {
  std::string subset = "synthetic";
  int min_steps = 4, max_steps = 40;
  int views = 2;
  bool images = true;
  int image_bytes = 256;      // per step and view, when no image_encoder is given
  int feature_dim = 16;       // 0: no features
  int state_dim = 9;          // 0: no state
  int language_embedding_dim = 8;
  // Optional: makes the encoded image of (episode, view, step); replaces the filler bytes.
  std::function<std::string(uint64_t episode, int view, int64_t step)> image_encoder;
};

// Episode `id` (also its source_episode_index). T = min_steps + (id * 7919) mod span.
void make_synthetic_episode(uint64_t id, const SyntheticOptions& options, Episode* out);

// Checks that e is exactly make_synthetic_episode(e.source_episode_index, options); the
// error names the first differing key and position.
Status check_synthetic_episode(const Episode& e, const SyntheticOptions& options);

}  // namespace rold::shards
