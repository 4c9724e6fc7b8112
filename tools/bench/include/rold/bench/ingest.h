// `rold bench ingest`: `rold ingest` on a generated OXE-like subset (the real TFDS layout,
// 2 camera views of 256x320 JPEGs), beside the JPEG-decode bound measured in the same run,
// and where an image's CPU goes on the ingest's path.
#pragma once

#include <cstdint>
#include <string>

#include "rold/shards/status.h"

namespace rold::bench {

struct IngestBenchOptions {
  uint64_t size_mib = 2048;  // input size to generate
  std::string dir;           // scratch directory ("" = a new one); the input is reused when present
  int workers = 0;           // ingest worker threads (0 = the hardware's threads)
  int steps = 100;           // steps per episode
  bool keep = false;         // keep the generated input
};

// Generates the input (unless present), runs the ingest in a child process (this binary,
// /proc/self/exe, as `rold ingest ...`: the caller must be the rold binary) so that its peak
// RSS and CPU time are its own, and prints the figures to stdout.
Status run_ingest_bench(const IngestBenchOptions& options);

}  // namespace rold::bench
