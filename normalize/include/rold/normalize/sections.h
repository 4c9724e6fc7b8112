// The manifest sections `rold ingest` writes for each subset (shards/FORMAT.md leaves
// sections to higher layers; this header is their one owner): what the ingest did
// (`ingest`: its observation settings and resume state), how the subset's actions are
// normalized (`normalization`), what was kept and dropped and why (`filter_report`), and the
// robomimic file's metadata (`robomimic`). Every reader (the trainer's window sampler,
// `rold eval`, the server) goes through these structs, never through section keys. A
// missing field takes its default (hand-written and older manifests); a field of the wrong
// type is a data error naming the section and field.
#pragma once

#include <array>
#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "rold/normalize/action.h"
#include "rold/normalize/observation.h"
#include "rold/normalize/stats.h"
#include "rold/shards/status.h"

namespace rold::normalize {

// ---- ingest ---------------------------------------------------------------------------------

struct IngestSection {
  static constexpr const char* kName = "ingest";
  std::string fingerprint;  // 8 hex digits: what the output was made from (resume refuses others)
  uint64_t units_done = 0, units_total = 0;
  bool complete = false;
  std::string state;  // the resume state file, relative to the output
  // The encoders' recorded names (ObservationTransform::*_encoder_name), the crop size and
  // the JPEG quality; the registry the ingest ran with.
  std::string image_encoder = "none", text_encoder = "none";
  int image_size = 224, jpeg_quality = 90;
  std::string registry;

  // The settings that rebuild the ingest's transform for the features (keep_jpeg false):
  // the encoder specs from the recorded names.
  Result<ObservationSettings> observation() const;
  nlohmann::json to_json() const;
  static Result<IngestSection> from_json(const nlohmann::json& j);
};

// ---- normalization --------------------------------------------------------------------------

// What the manifest records of a subset's action mapping (registry.md): enough to tell the
// unified layout, not to redo the mapping (rotation offset and tolerances are not kept).
struct MappingRecord {
  std::vector<std::string> action_keys;
  ActionMapping mapping;
  // True when the unified action is the source action unchanged: index 0..6, scale 1,
  // relative, gripper +1 = close in [-1, 1] (a downstream Env's own action layout).
  bool is_identity() const;
  nlohmann::json to_json() const;
  static Result<MappingRecord> from_json(const nlohmann::json& j);
};

struct NormalizationSection {
  static constexpr const char* kName = "normalization";
  Normalization normalization;           // applied by the trainer, inverted at evaluation
  std::optional<MappingRecord> mapping;  // absent in hand-written manifests
  std::vector<std::string> views;
  std::string canonical_view;
  bool proprioception_for_pretraining = false;

  nlohmann::json to_json() const;  // Normalization::to_json's fields and the ones above
  static Result<NormalizationSection> from_json(const nlohmann::json& j);
};

// ---- filter_report (also each subset's entry of report.json) --------------------------------

// One dropped episode (or, for a read error, the records it cost) in the report.
struct DropExample {
  std::string file;  // relative to --input
  uint64_t offset = 0;
  std::optional<int64_t> episode_index;  // episodes only
  std::string reason, message;
  std::optional<std::string> key;
  std::optional<uint64_t> episodes_lost;  // read errors only
  nlohmann::json to_json() const;
  static Result<DropExample> from_json(const nlohmann::json& j);
};

// A subset's counts as the ingest accumulates them (also kept in its resume state).
struct EpisodeCounts {
  uint64_t episodes_in = 0, episodes_out = 0, steps_in = 0, steps_out = 0, bytes_in = 0;
  uint64_t gripper_values = 0, gripper_violations = 0;
  std::map<std::string, uint64_t> drops;  // reason -> episodes
  std::vector<DropExample> examples;      // the first few drops
  std::vector<std::string> warnings;
  double seconds = 0;  // written only where asked (the report and the resume state)

  nlohmann::json to_json(bool with_seconds) const;
  static Result<EpisodeCounts> from_json(const nlohmann::json& j);
};

// A dimension that holds values but that the normalization masks (`real: false`) because it
// does not vary over the subset: exactly constant (min == max; `value` is the constant), or
// nearly (pretraining: its quantile bounds closer than min_range, `value` the lower one;
// downstream: min and max closer than that). The gripper is never masked this way.
struct MaskedDim {
  int dim = 0;       // 0..5
  std::string name;  // kActionDimNames[dim]
  double value = 0;
  bool constant = true;  // exactly: min == max
  double min = 0, max = 0;
  uint64_t count = 0;  // values seen
  nlohmann::json to_json() const;
  static Result<MaskedDim> from_json(const nlohmann::json& j);
};

struct FilterReport {
  static constexpr const char* kName = "filter_report";
  enum class Kind {
    kIngested,            // read (or partly read): counts, shares, maybe excluded for quality
    kExcludedByRegistry,  // include: false: only the source's episode count
    kMissingInput,        // no source found under --input
  };
  Kind kind = Kind::kIngested;
  bool excluded = false;
  std::string exclude_kind;  // the registry's kind, or "quality"
  std::string reason;
  EpisodeCounts counts;  // kExcludedByRegistry: episodes_in is the source's count
  // kIngested only:
  uint64_t source_episodes = 0;
  double bad_episode_share = 0;
  std::array<double, kActionDim> clipped_share{};
  std::string source;  // relative to --input
  // Of the dropped episodes, those whose source could not be read: lost source data
  // (docs/ingest.md), as opposed to those a check or the registry filtered out.
  uint64_t lost_episodes = 0;
  std::vector<MaskedDim> masked_dims;  // in dimension order

  nlohmann::json to_json(bool with_seconds = false) const;
  static Result<FilterReport> from_json(const nlohmann::json& j);
};

// ---- robomimic --------------------------------------------------------------------------------

struct RobomimicSection {
  static constexpr const char* kName = "robomimic";
  nlohmann::json env_args = nlohmann::json::object();     // robomimic's own, as the file holds it
  std::map<std::string, std::vector<std::string>> masks;  // filter key -> demo names
  nlohmann::json to_json() const;
  static Result<RobomimicSection> from_json(const nlohmann::json& j);
};

// ---- a subset's sections ------------------------------------------------------------------------

struct SubsetSections {
  std::optional<IngestSection> ingest;
  std::optional<NormalizationSection> normalization;
  std::optional<FilterReport> filter_report;
  std::optional<RobomimicSection> robomimic;

  bool excluded() const { return filter_report && filter_report->excluded; }
  // Parses the sections of one subset's manifest entry; errors name "sections.<name>" and
  // the field as key. Sections of other names are left alone.
  static Result<SubsetSections> from_json(const nlohmann::json& sections);
};

}  // namespace rold::normalize
