// One source episode through the ingest: decoded, checked, its action mapped to the unified
// 7-D action, and every step through the observation transform (normalize/observation.h)
// into the stored episode; or dropped with a reason and an example for the report. Runs on
// a worker thread, with that worker's transform and scratch.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "rold/normalize/observation.h"
#include "rold/normalize/sections.h"
#include "rold/shards/episode.h"
#include "rold/shards/writer.h"
#include "units.h"

namespace rold::ingest {

// A unit of work for a worker, in reading order (seq).
struct Job {
  enum Kind { kEpisode, kUnitEnd, kReadError } kind = kEpisode;
  uint64_t seq = 0;
  int subset = 0;
  size_t unit = 0;
  std::string file;
  uint64_t offset = 0;
  int64_t index = 0;
  std::string payload;            // TFDS record
  std::optional<RawEpisode> raw;  // robomimic demo, already read
  Status error;                   // kReadError
  uint64_t lost = 1;              // kReadError: the episodes it costs (TFDS: the rest of the shard)
  uint64_t bytes = 0;
};

// What a worker made of a job, for the writer.
struct Out {
  Job::Kind kind = Job::kEpisode;
  int subset = 0;
  size_t unit = 0;
  bool keep = false;
  shards::EncodedEpisode enc;
  std::vector<float> action;
  std::vector<uint8_t> mask;
  int64_t steps = 0;
  std::string reason;
  normalize::DropExample example;
  uint64_t gripper_values = 0, gripper_violations = 0, bytes = 0;
  uint64_t lost = 1;  // kReadError
  Status fatal;       // not the episode's fault: the ingest stops
};

// A worker's encoders and scratch, reused across episodes.
struct WorkerContext {
  std::unique_ptr<normalize::ObservationTransform> transform;
  shards::ExampleView view;
  shards::EpisodeEncoder encoder;
};

// Processes one kEpisode job (its payload or raw demo may be consumed).
Out process_episode(const SubsetRun& subset, const std::string& input_root, Job& job, WorkerContext& w);

// The report's entry for a kReadError job.
Out read_error_outcome(const Job& job, const std::string& input_root);

}  // namespace rold::ingest
