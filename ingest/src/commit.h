// Making the ingest's work durable and saying what it did. After each unit, commit() writes
// the resume state and then the manifest that names it (the manifest written last is what
// makes shards visible, shards/FORMAT.md), so a killed ingest loses at most the unit it was
// in. At the end, finish() derives each subset's normalization from its statistics, decides
// the quality exclusions, writes the final manifest sections and returns report.json.
#pragma once

#include <chrono>
#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <string>

#include <nlohmann/json.hpp>

#include "rold/ingest/pipeline.h"
#include "rold/normalize/sections.h"
#include "rold/shards/writer.h"
#include "units.h"

namespace rold::ingest {

class Committer {
 public:
  // Opens the output's shard set writer (appending after a resume point with units).
  static Result<std::unique_ptr<Committer>> open(const IngestOptions& options, const IngestPlan& plan,
                                                 const ResumePoint& resume);

  // Adds a kept episode to the current (uncommitted) shards.
  Status add(const shards::EncodedEpisode& episode) { return writer_->add(episode); }
  // Commits everything up to `units_done` units: the state file, then the manifest.
  Status commit(size_t units_done);
  // The final commit of a complete ingest (the subsets' final sections) and the report of
  // this run (also written to <output>/report.json); complete = every unit is committed.
  // seconds_this_run counts from start.
  Result<nlohmann::json> finish(size_t units_done, bool complete, std::chrono::steady_clock::time_point start,
                                uint64_t episodes_this_run, uint64_t bytes_this_run, int workers);

 private:
  Committer(const IngestOptions& options, const IngestPlan& plan) : opt_(options), plan_(plan) {}
  struct Final {
    normalize::FilterReport filter_report;
    std::optional<normalize::NormalizationSection> normalization;
    std::optional<normalize::RobomimicSection> robomimic;
  };
  Status write(size_t units_done, bool complete, const std::map<std::string, Final>* final_sections);
  normalize::IngestSection ingest_section(size_t units_done, bool complete) const;
  Final final_sections(const SubsetRun& run, bool complete) const;

  const IngestOptions& opt_;
  const IngestPlan& plan_;
  shards::WriterOptions wopt_;
  std::unique_ptr<shards::ShardSetWriter> writer_;
};

}  // namespace rold::ingest
