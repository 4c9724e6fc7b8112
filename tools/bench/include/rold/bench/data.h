// `rold bench data`: throughput of trainer's window sampler (WindowSampler::next with its
// prefetch thread) over a synthetic shard set (2 subsets, 20..60 steps, 2 views of F = 512
// features, E = 512), far above what training consumes (docs/training.md); or over a shard
// set of the user's, with the sampler's view and augmentation options (data.image_shift).
#pragma once

#include <string>
#include <vector>

#include "rold/shards/status.h"

namespace rold::bench {

struct DataBenchOptions {
  int episodes = 200;  // per subset
  int batch = 256;     // windows per next()
  int batches = 100;   // next() calls per run
  int runs = 5;        // each with its own seed; the median is reported
  std::string shards;  // a shard set to sample instead of the synthetic one ("": synthetic)
  std::vector<std::string> subsets;  // of `shards` (empty: all)
  bool all_views = false;            // data.all_views
  int image_shift = 0;               // data.image_shift
};

// Writes the synthetic set to a temporary directory (or samples options.shards), times `runs`
// runs of `batches` batches and prints windows/s per run and their median to stdout.
Status run_data_bench(const DataBenchOptions& options);

}  // namespace rold::bench
