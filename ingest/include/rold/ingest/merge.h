// `rold merge A B ... -o C`: shard sets ingested separately become one. Every shard file is
// copied byte for byte (checked against its manifest entry while it is copied) and renamed
// into C's layout (<subset>/shard-NNNNN, the inputs' shards in the order of the inputs); each
// subset's statistics are the inputs' mergeable statistics merged (their resume states hold
// them with their sketches: nothing is recomputed from the episodes), and its normalization
// and filter report are derived from the merged statistics by the ingest's own code
// (ingest/src/commit.h). C gets its own resume state (so that it can be merged again), one
// manifest written last and report.json. Any error leaves no output behind.
#pragma once

#include <cstdio>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "rold/shards/status.h"

namespace rold::ingest {

struct MergeOptions {
  std::vector<std::string> inputs;  // at least two complete shard sets of rold ingest or merge
  std::string output;               // must not exist
  // The registry whose defaults and checks derive the merged sections; "" = the one the
  // inputs' ingest sections name (they must all name the same file then).
  std::string registry;
  std::FILE* progress = nullptr;  // a line per input copied; nullptr = quiet
};

// Merges the inputs into options.output and returns the report (also <output>/report.json,
// in the ingest's report format with "merged_from"). A subset ingested in several inputs is
// merged when their ingest settings (encoders, image size, JPEG quality) and schemas agree,
// and refused naming both inputs when not. Refused as well, naming the file or key: an input
// without a manifest or with a damaged one, an incomplete ingest, a missing or inconsistent
// resume state, a shard whose bytes differ from its manifest entry, a registry that does not
// give back an input's recorded normalization, an output that exists.
Result<nlohmann::json> merge_shard_sets(const MergeOptions& options);

}  // namespace rold::ingest
