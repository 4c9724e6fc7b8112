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

// ---- a subset's final sections, from its totals (the ingest's finish and rold merge) -------

// What the end of an ingest writes for an ingested subset besides its ingest section.
struct FinalSections {
  normalize::FilterReport filter_report;
  std::optional<normalize::NormalizationSection> normalization;
  std::optional<normalize::RobomimicSection> robomimic;
};

// An ingested subset's normalization and filter report from its statistics and counts over
// every unit: the quantile bounds of the registry's defaults, the quality exclusions of its
// checks (too many bad episodes, too much clipping, nothing readable once every unit was
// read), the dimensions masked for being constant and the degenerate-action warnings.
// source is relative to --input; robomimic is the file's metadata (robomimic subsets only).
FinalSections final_sections(const SubsetConfig& cfg, const RegistryDefaults& defaults,
                             const normalize::ActionStats& stats, const normalize::EpisodeCounts& counts,
                             uint64_t source_episodes, const std::string& source,
                             const normalize::RobomimicSection* robomimic, bool complete);

// The filter report of a subset the registry excludes (source_episodes: what is left out).
normalize::FilterReport excluded_report(const SubsetConfig& cfg, uint64_t source_episodes);

// Keeps the first few drop examples of each kind (lost source data and filtered episodes
// apart, so that many filtered episodes never crowd out the example of a lost one).
void add_drop_example(normalize::EpisodeCounts* counts, normalize::DropExample&& example);

// Adds the counts of other units (another rank's, another shard set's) to *into: the sums,
// the drops by reason, the examples as add_drop_example keeps them, the warnings.
void add_counts(normalize::EpisodeCounts* into, const normalize::EpisodeCounts& other);

// The resume state file of a commit after units_done units, relative to the output.
std::string state_name(size_t units_done);

// The report of a finished ingest run again (nothing left to do, nothing written): its own,
// with this run's figures those of a run that read nothing, counted from start.
nlohmann::json finished_report(nlohmann::json report, std::chrono::steady_clock::time_point start);

class Committer {
 public:
  // Opens the output's shard set writer (appending after a resume point with units).
  static Result<std::unique_ptr<Committer>> open(const IngestOptions& options, const IngestPlan& plan,
                                                 const ResumePoint& resume);

  // Adds a kept episode to the current (uncommitted) shards.
  Status add(const shards::EncodedEpisode& episode) { return writer_->add(episode); }
  // Adds a shard a partitioned ingest's rank wrote for a unit (shards/writer.h adopt_shard).
  Status adopt(const std::string& subset, const shards::Schema& schema, const shards::ShardInfo& shard) {
    return writer_->adopt_shard(subset, schema, shard);
  }
  // Commits everything up to `units_done` units: the state file, then the manifest.
  Status commit(size_t units_done);
  // The final commit of a complete ingest (the subsets' final sections) and the report of
  // this run (also written to <output>/report.json); complete = every unit is committed.
  // seconds_this_run counts from start.
  Result<nlohmann::json> finish(size_t units_done, bool complete, std::chrono::steady_clock::time_point start,
                                uint64_t episodes_this_run, uint64_t bytes_this_run, int workers);

 private:
  Committer(const IngestOptions& options, const IngestPlan& plan) : opt_(options), plan_(plan) {}
  using Final = FinalSections;
  Status write(size_t units_done, bool complete, const std::map<std::string, Final>* finals);
  normalize::IngestSection ingest_section(size_t units_done, bool complete) const;

  const IngestOptions& opt_;
  const IngestPlan& plan_;
  shards::WriterOptions wopt_;
  std::unique_ptr<shards::ShardSetWriter> writer_;
};

}  // namespace rold::ingest
