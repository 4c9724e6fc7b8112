// `rold bench shards`: write and read+verify throughput of the shard format on synthetic
// episodes, each figure the median of several runs, beside the raw disk.
#pragma once

#include <cstdint>
#include <string>

#include "rold/shards/status.h"

namespace rold::bench {

struct ShardsBenchOptions {
  uint64_t size_mib = 1024;  // episode bytes per run
  int runs = 3;              // medians are reported
  std::string dir;           // scratch directory ("" = a new one under the temp directory)
  bool keep = false;         // keep the last shard set written
};

// Writes, verifies (hot and cold cache) and streams a shard set `runs` times and prints the
// medians to stdout.
Status run_shards_bench(const ShardsBenchOptions& options);

}  // namespace rold::bench
