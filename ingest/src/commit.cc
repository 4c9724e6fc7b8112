#include "commit.h"

#include <algorithm>
#include <cstdio>
#include <filesystem>

#include "rold/shards/fault.h"
#include "rold/shards/file_io.h"
#include "rold/version.h"
#include "state.h"

namespace rold::ingest {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

// "%g" of a number.
std::string number(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", v);
  return buf;
}

// What the subset's statistics say about degenerate actions, once every unit is in: the
// motion dimensions the normalization masks although they hold values (constant over the
// subset), and a warning for actions that are the same at every step, or else for a
// gripper that never changes (it stays real: its bounds are +-1 whatever the data, and a
// policy must still command it).
void report_degenerate_actions(const normalize::ActionStats& stats, const normalize::Normalization& n,
                               normalize::FilterReport* fr) {
  using normalize::kActionDim, normalize::kActionDimNames, normalize::kGripperSlot;
  bool any = false, all_same = true;
  std::string same;  // the one action, "dx 0.1, dy 0, ..."
  for (int d = 0; d < kActionDim; ++d) {
    const normalize::DimStats& s = stats.dim(d);
    if (s.count == 0) continue;  // not mapped
    const bool constant = s.min == s.max;
    const double min = s.min + 0.0, max = s.max + 0.0;  // -0 reported as 0
    any = true;
    all_same = all_same && constant;
    same += (same.empty() ? "" : ", ") + std::string(kActionDimNames[d]) + " " + number(min);
    if (d == kGripperSlot || n.dims[d].real) continue;
    normalize::MaskedDim m;
    m.dim = d;
    m.name = kActionDimNames[d];
    m.value = constant ? min : n.dims[d].low + 0.0;
    m.constant = constant;
    m.min = min;
    m.max = max;
    m.count = s.count;
    fr->masked_dims.push_back(std::move(m));
  }
  const normalize::DimStats& g = stats.dim(kGripperSlot);
  if (any && all_same)
    fr->counts.warnings.push_back("the action is the same at every step (" + same + "; " +
                                  std::to_string(stats.steps()) + " steps)");
  else if (g.count > 0 && g.min == g.max)
    fr->counts.warnings.push_back("the gripper never changes: always " + number(g.min) +
                                  (g.min > 0 ? " (closed)" : " (open)") + " over " + std::to_string(g.count) +
                                  " steps");
}

constexpr size_t kMaxExamples = 20;

}  // namespace

std::string state_name(size_t units_done) {
  return std::string(kStateDir) + "/state-" + std::to_string(units_done) + ".json";
}

normalize::FilterReport excluded_report(const SubsetConfig& cfg, uint64_t source_episodes) {
  normalize::FilterReport fr;
  fr.kind = normalize::FilterReport::Kind::kExcludedByRegistry;
  fr.excluded = true;
  fr.exclude_kind = cfg.exclude_kind;
  fr.reason = cfg.exclude_reason;
  fr.counts.episodes_in = source_episodes;
  return fr;
}

void add_drop_example(normalize::EpisodeCounts* c, normalize::DropExample&& e) {
  const bool lost = is_lost_source_data(e.reason);
  const auto same = std::count_if(c->examples.begin(), c->examples.end(), [&](const normalize::DropExample& x) {
    return is_lost_source_data(x.reason) == lost;
  });
  if (static_cast<size_t>(same) < kMaxExamples) c->examples.push_back(std::move(e));
}

void add_counts(normalize::EpisodeCounts* into, const normalize::EpisodeCounts& o) {
  into->episodes_in += o.episodes_in;
  into->episodes_out += o.episodes_out;
  into->steps_in += o.steps_in;
  into->steps_out += o.steps_out;
  into->bytes_in += o.bytes_in;
  into->gripper_values += o.gripper_values;
  into->gripper_violations += o.gripper_violations;
  for (const auto& [reason, episodes] : o.drops) into->drops[reason] += episodes;
  for (normalize::DropExample e : o.examples) add_drop_example(into, std::move(e));
  into->warnings.insert(into->warnings.end(), o.warnings.begin(), o.warnings.end());
  into->seconds += o.seconds;
}

json finished_report(json report, std::chrono::steady_clock::time_point start) {
  json& t = report["totals"];
  t["seconds_this_run"] = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  t["episodes_this_run"] = 0;
  t["bytes_this_run"] = 0;
  t["episodes_per_second"] = 0.0;
  t["mb_per_second"] = 0.0;
  return report;
}

Result<std::unique_ptr<Committer>> Committer::open(const IngestOptions& options, const IngestPlan& plan,
                                                   const ResumePoint& resume) {
  std::unique_ptr<Committer> c(new Committer(options, plan));
  c->wopt_.target_shard_bytes = options.target_shard_bytes;
  c->wopt_.append = resume.append;
  c->wopt_.created_by = std::string("rold ") + ROLD_VERSION + " ingest";
  ROLD_ASSIGN_OR_RETURN(c->writer_, shards::ShardSetWriter::create(options.output, c->wopt_));
  c->wopt_.append = true;  // every later writer continues the committed set
  return c;
}

normalize::IngestSection Committer::ingest_section(size_t units_done, bool complete) const {
  normalize::IngestSection s;
  s.fingerprint = plan_.fingerprint;
  s.units_done = units_done;
  s.units_total = plan_.units.size();
  s.complete = complete;
  s.state = state_name(units_done);
  s.image_encoder = plan_.image_encoder_name;
  s.text_encoder = plan_.text_encoder_name;
  s.image_size = plan_.observation.image_size;
  s.jpeg_quality = plan_.observation.jpeg_quality;
  s.registry = opt_.registry;
  return s;
}

Status Committer::write(size_t units_done, bool complete, const std::map<std::string, Final>* finals) {
  IngestState state;
  state.fingerprint = plan_.fingerprint;
  state.units_done = units_done;
  // The statistics go on from exactly what the state records, as a resumed run's do: their
  // sketches are compacted here, not only the copies serialized.
  for (const auto& r : plan_.runs)
    if (r.use == SubsetRun::Use::kIngest) {
      r.stats.compact();
      state.subsets[r.cfg->name] = {r.stats, r.counts};
    }
  std::error_code ec;
  fs::create_directories(opt_.output + "/" + kStateDir, ec);
  const std::string rel = state_name(units_done);
  ROLD_RETURN_IF_ERROR(shards::write_file_atomic(opt_.output + "/" + rel, state.to_string()));
  shards::fault_point("ingest.state_written");  // the new state beside the old, the manifest still old
  const json ingest = ingest_section(units_done, complete).to_json();
  for (const auto& r : plan_.runs) {
    const std::string& name = r.cfg->name;
    writer_->set_section(name, normalize::IngestSection::kName, ingest);
    if (r.use == SubsetRun::Use::kExcluded)
      writer_->set_section(name, normalize::FilterReport::kName, excluded_report(*r.cfg, r.source_episodes).to_json());
    if (!finals) continue;
    auto it = finals->find(name);
    if (it == finals->end()) continue;
    const Final& f = it->second;
    if (f.normalization) writer_->set_section(name, normalize::NormalizationSection::kName, f.normalization->to_json());
    writer_->set_section(name, normalize::FilterReport::kName, f.filter_report.to_json());
    if (f.robomimic) writer_->set_section(name, normalize::RobomimicSection::kName, f.robomimic->to_json());
  }
  ROLD_RETURN_IF_ERROR(writer_->finish());
  shards::fault_point("ingest.manifest_written");  // the new manifest, the old state not yet removed
  // Older states are no longer referenced.
  for (const auto& e : fs::directory_iterator(opt_.output + "/" + kStateDir, ec))
    if (e.path().filename() != fs::path(rel).filename()) fs::remove(e.path(), ec);
  return {};
}

Status Committer::commit(size_t units_done) {
  ROLD_RETURN_IF_ERROR(write(units_done, false, nullptr));
  ROLD_ASSIGN_OR_RETURN(writer_, shards::ShardSetWriter::create(opt_.output, wopt_));
  return {};
}

FinalSections final_sections(const SubsetConfig& cfg, const RegistryDefaults& def, const normalize::ActionStats& stats,
                             const normalize::EpisodeCounts& c, uint64_t source_episodes, const std::string& source,
                             const normalize::RobomimicSection* robomimic, bool complete) {
  FinalSections f;
  normalize::NormalizationOptions nopt;
  nopt.low_quantile = def.low_quantile;
  nopt.high_quantile = def.high_quantile;
  nopt.downstream = cfg.downstream;
  normalize::NormalizationSection ns;
  ns.normalization = normalize::compute_normalization(stats, nopt);
  normalize::FilterReport& fr = f.filter_report;
  fr.counts = c;
  double max_clipped = 0;
  for (int d = 0; d < normalize::kActionDim; ++d) {
    fr.clipped_share[d] = ns.normalization.dims[d].clipped_share;
    max_clipped = std::max(max_clipped, fr.clipped_share[d]);
  }
  const uint64_t bad = c.episodes_in - c.episodes_out;
  fr.bad_episode_share = c.episodes_in ? static_cast<double>(bad) / static_cast<double>(c.episodes_in) : 0.0;
  if (c.episodes_in > 0 && fr.bad_episode_share > cfg.checks.max_bad_episode_share)
    fr.reason = "bad episode share " + std::to_string(fr.bad_episode_share) + " > max_bad_episode_share " +
                std::to_string(cfg.checks.max_bad_episode_share);
  else if (!cfg.downstream && max_clipped > cfg.checks.max_clipped_share)
    fr.reason = "clipped share " + std::to_string(max_clipped) + " > max_clipped_share " +
                std::to_string(cfg.checks.max_clipped_share);
  if (complete && c.episodes_in == 0 && source_episodes > 0) fr.reason = "no episode could be read";
  fr.excluded = !fr.reason.empty();
  if (fr.excluded) fr.exclude_kind = "quality";
  fr.source_episodes = source_episodes;
  fr.source = source;
  for (const auto& [reason, episodes] : c.drops)
    if (is_lost_source_data(reason)) fr.lost_episodes += episodes;
  report_degenerate_actions(stats, ns.normalization, &fr);
  ns.mapping = normalize::MappingRecord{cfg.action_keys, cfg.mapping};
  for (const auto& v : cfg.views) ns.views.push_back(v.name);
  ns.canonical_view = cfg.canonical_view;
  ns.proprioception_for_pretraining = false;
  f.normalization = std::move(ns);
  if (cfg.format == "robomimic" && robomimic) f.robomimic = *robomimic;
  return f;
}

Result<json> Committer::finish(size_t units_done, bool complete, std::chrono::steady_clock::time_point start,
                               uint64_t episodes_this_run, uint64_t bytes_this_run, int workers) {
  json report = {{"format", "rold-ingest-report"},
                 {"registry", opt_.registry},
                 {"input", opt_.input},
                 {"output", opt_.output},
                 {"complete", complete},
                 {"units_done", units_done},
                 {"units_total", plan_.units.size()},
                 {"image_encoder", plan_.image_encoder_name},
                 {"text_encoder", plan_.text_encoder_name},
                 {"subsets", json::object()}};
  std::map<std::string, Final> sections;
  uint64_t tot_in = 0, tot_out = 0, tot_bytes = 0, tot_lost = 0;
  for (const auto& r : plan_.runs) {
    const std::string& name = r.cfg->name;
    json entry;
    if (r.use == SubsetRun::Use::kExcluded) {
      entry = excluded_report(*r.cfg, r.source_episodes).to_json();
    } else if (r.use == SubsetRun::Use::kMissingInput) {
      Final f;
      f.filter_report.kind = normalize::FilterReport::Kind::kMissingInput;
      entry = f.filter_report.to_json();
      sections[name] = std::move(f);
    } else {
      Final f = final_sections(*r.cfg, plan_.registry.defaults, r.stats, r.counts, r.source_episodes,
                               rel_path(r.source, plan_.input), &r.robomimic, complete);
      entry = f.filter_report.to_json(/*with_seconds=*/true);
      tot_lost += f.filter_report.lost_episodes;
      sections[name] = std::move(f);
      tot_in += r.counts.episodes_in;
      tot_out += r.counts.episodes_out;
      tot_bytes += r.counts.bytes_in;
    }
    report["subsets"][name] = entry;
  }
  if (complete) ROLD_RETURN_IF_ERROR(write(units_done, true, &sections));  // also when nothing was left to do
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  report["totals"] = {{"episodes_in", tot_in},
                      {"episodes_out", tot_out},
                      {"lost_episodes", tot_lost},
                      {"bytes_in", tot_bytes},
                      {"seconds_this_run", seconds},
                      {"episodes_this_run", episodes_this_run},
                      {"bytes_this_run", bytes_this_run},
                      {"episodes_per_second", seconds > 0 ? static_cast<double>(episodes_this_run) / seconds : 0.0},
                      {"mb_per_second", seconds > 0 ? static_cast<double>(bytes_this_run) / seconds / 1e6 : 0.0},
                      {"workers", workers}};
  ROLD_RETURN_IF_ERROR(shards::write_file_atomic(opt_.output + "/report.json", report.dump(2)));
  return report;
}

}  // namespace rold::ingest
