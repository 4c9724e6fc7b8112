// The ingest's resume state, <output>/ingest-state/state-<units>.json, written before the
// manifest that names it at every commit: each ingested subset's action statistics (with
// their sketches, for the merge) and counts after that many units.
#pragma once

#include <cstdint>
#include <map>
#include <string>

#include "rold/normalize/sections.h"
#include "rold/normalize/stats.h"
#include "rold/shards/status.h"

namespace rold::ingest {

struct IngestState {
  struct Subset {
    normalize::ActionStats stats;
    normalize::EpisodeCounts counts;
  };
  std::string fingerprint;
  uint64_t units_done = 0;
  std::map<std::string, Subset> subsets;

  std::string to_string() const;
  // Errors are data errors saying what does not fit (the caller names the file).
  static Result<IngestState> parse(std::string_view text);
};

}  // namespace rold::ingest
