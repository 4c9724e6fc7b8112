// What an ingest will do, before anything is read: the registry's selected subsets, each
// located under --input and resolved against its features, cut into units of work (one TFDS
// shard file, or a run of robomimic demos) in a fixed order; the fingerprint of all that;
// and, for an output that already holds part of the same ingest, where to resume. A unit is
// what a later MPI rank will take; the order of units is the order of the output.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "rold/ingest/pipeline.h"
#include "rold/ingest/registry.h"
#include "rold/ingest/tfds.h"
#include "rold/normalize/observation.h"
#include "rold/normalize/sections.h"
#include "rold/normalize/stats.h"

namespace rold::ingest {

inline constexpr const char* kStateDir = "ingest-state";

struct SubsetRun {
  enum class Use { kIngest, kExcluded, kMissingInput };  // excluded by the registry; no source found
  const SubsetConfig* cfg = nullptr;
  Use use = Use::kIngest;
  std::string source;  // dataset dir or HDF5 file
  std::optional<TfdsDataset> tfds;
  FeatureSpec robomimic_spec;
  std::vector<std::string> robomimic_demos;
  normalize::RobomimicSection robomimic;
  const FeatureSpec* spec = nullptr;
  ResolvedSubset resolved;
  const FeatureLeaf* reward = nullptr;
  uint64_t source_episodes = 0;
  // Accumulated over every unit committed so far (restored on resume).
  normalize::ActionStats stats;
  normalize::EpisodeCounts counts;
};

struct Unit {
  int subset = 0;
  std::string file;                     // the TFDS shard or the HDF5 file
  size_t shard = 0;                     // index into tfds->shards
  size_t demo_begin = 0, demo_end = 0;  // robomimic demos [begin, end)
  uint64_t bytes = 0;
  int64_t mtime_ns = 0;  // of the file: with its size, what tells a changed input
};

// Built once and not moved (runs point into the registry, leaves into the runs' specs).
struct IngestPlan {
  Registry registry;
  std::string registry_path;
  normalize::ObservationSettings observation;
  std::string input;
  std::string image_encoder_name = "none", text_encoder_name = "none";
  std::vector<SubsetRun> runs;  // the selected subsets, in registry order
  std::vector<Unit> units;      // every unit of every included subset, in order
  uint64_t total_bytes = 0;
  std::string fingerprint;  // 8 hex digits
};

// Reads the registry, applies the options' overrides, checks the encoders, locates and
// resolves every selected subset and lists its units. Errors name the file, subset and key.
Result<std::unique_ptr<IngestPlan>> plan_ingest(const IngestOptions& options);

// Where an output stands against the plan.
struct ResumePoint {
  size_t units_done = 0;
  bool append = false;                     // the output holds committed units of this ingest
  std::optional<nlohmann::json> finished;  // a complete ingest's report: nothing left to do
};

// An output without a manifest starts at unit 0; one with the manifest of the same ingest
// (fingerprint) resumes after its committed units, with each subset's statistics and counts
// restored into the plan; any other manifest is refused (choose a new --output).
Result<ResumePoint> find_resume_point(const std::string& output, IngestPlan* plan);

// The file a unit's input path is reported as (relative to --input when under it).
std::string rel_path(const std::string& path, const std::string& root);

}  // namespace rold::ingest
