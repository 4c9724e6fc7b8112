// The streaming ingest: every selected subset of a registry, read from --input (TFDS
// directories or robomimic HDF5 files), checked, mapped to the unified action, images
// cropped/resized/encoded, and written as a shard set in one pass. Parallel stages with
// bounded queues (one reader, N workers, one writer) so memory is flat in the input
// size; output independent of the worker count; the unit of work is one source shard,
// and each finished unit is committed (shards + manifest), so a killed run started again
// with the same command skips finished units and ends with the same shards.
#pragma once

#include <cstdint>
#include <cstdio>
#include <functional>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "rold/shards/status.h"

namespace rold::shards {
class Comm;
}

namespace rold::ingest {

struct IngestOptions {
  std::string registry;             // path of the YAML registry
  std::string input, output;        // directories
  std::vector<std::string> subsets; // restrict to these (all when empty); unknown names are errors
  int workers = 0;                  // 0 = hardware threads
  size_t queue_episodes = 0;        // episodes in flight (0 = 2 x workers + 2)
  uint64_t target_shard_bytes = 256ull << 20;
  // Overrides of the registry defaults ("" = keep).
  std::string image_encoder, text_encoder;
  int image_size = 0;
  // Progress: a rewritten line on a TTY, a plain line every `progress_seconds` otherwise;
  // nullptr = no progress.
  std::FILE* progress = nullptr;
  double progress_seconds = 10.0;
  // Stop after committing this many units (tests of resume); 0 = no limit.
  uint64_t stop_after_units = 0;
  // The process group of an MPI job (shards/comm.h). With more than one rank the ingest is
  // partitioned: unit i is rank i mod N's, each rank writes its units' shards into the
  // output, rank 0 holds the output's lock, gathers the ranks' statistics and writes the one
  // manifest last (docs/ingest.md "Partitioned ingest"). nullptr or one rank: one process.
  shards::Comm* comm = nullptr;
  // robomimic files are read once in a child process first, which libhdf5's crashes and
  // hangs on corrupt files cannot take down (check_robomimic_file_in_child): its deadline
  // in seconds; < 0: robomimic_check_seconds of the file's size; 0: no check.
  double hdf5_check_seconds = -1;
};

// Runs the ingest. On success returns the report (also written to <output>/report.json):
// per subset episodes in/out, drops by reason with examples, the episodes lost, clipped share
// per dimension, the dimensions masked for being constant, warnings, time; totals and rates.
// A source that cannot be read at all, or a registry entry that does not fit its data, is an
// error naming the file, subset and key. Lost source data is not an error here: the report
// counts it and the caller decides (data_loss_warning).
Result<nlohmann::json> run_ingest(const IngestOptions& options);

// A human summary of a report (a few lines per subset).
std::string summarize_report(const nlohmann::json& report);

// ---- lost source data (docs/ingest.md) --------------------------------------------------

// True for the drop reasons that are lost source data: the source's bytes could not be read
// into the episode its own features declare (corrupt_record, read_error, decode_error,
// shape_mismatch, image_error). Every other drop is an episode read completely and then
// filtered by a check or the registry.
bool is_lost_source_data(std::string_view drop_reason);

// What a report says was lost, "" when nothing was: "N source episodes lost in S subsets
// (first: <subset> <file> offset <o>: <message> [<reason>]); the shard set omits them".
// Counted from each subset's drops, so a report of an earlier run is read the same way.
std::string data_loss_warning(const nlohmann::json& report);

// For callers that ingest data they generated themselves (rold demo, rold experiment): lost
// source data there is a data error naming the output and the loss; ok otherwise.
Status refuse_data_loss(const nlohmann::json& report);

}  // namespace rold::ingest
