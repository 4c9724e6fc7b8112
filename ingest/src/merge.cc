#include "rold/ingest/merge.h"

#include <chrono>
#include <filesystem>
#include <map>
#include <optional>
#include <sstream>

#include "commit.h"
#include "rold/ingest/registry.h"
#include "rold/normalize/sections.h"
#include "rold/shards/crc32c.h"
#include "rold/shards/dir_lock.h"
#include "rold/shards/file_io.h"
#include "rold/shards/manifest.h"
#include "rold/shards/writer.h"
#include "rold/version.h"
#include "state.h"

namespace rold::ingest {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;
using Clock = std::chrono::steady_clock;

// One input, read and checked before anything is written.
struct Input {
  std::string root, manifest_path;
  shards::Manifest manifest;
  std::map<std::string, normalize::SubsetSections> sections;
  IngestState state;
  std::string state_path;
  uint64_t units_total = 0;
};

// A subset of one input, as the merge sees it.
struct Part {
  const Input* input = nullptr;
  const shards::SubsetInfo* info = nullptr;
  const normalize::SubsetSections* sections = nullptr;
};

std::string hex8(uint32_t v) {
  char buf[16];
  std::snprintf(buf, sizeof buf, "%08x", v);
  return buf;
}

Result<Input> read_input(const std::string& root) {
  Input in;
  in.root = root;
  in.manifest_path = root + "/" + shards::kManifestName;
  auto text = shards::read_file(in.manifest_path);
  if (!text.ok()) {
    if (text.status().code() == StatusCode::kNotFound)
      return not_found("no manifest.json: not a shard set (or an ingest that committed nothing)")
          .at_file(in.manifest_path);
    return text.status();
  }
  ROLD_ASSIGN_OR_RETURN(in.manifest, shards::parse_manifest(*text, in.manifest_path));
  std::optional<normalize::IngestSection> ingest;
  for (const auto& [name, info] : in.manifest.subsets) {
    auto s = normalize::SubsetSections::from_json(info.sections);
    if (!s.ok()) {
      Status st = s.status();
      return std::move(st).at_file(in.manifest_path);
    }
    if (!s->ingest)
      return data_error("no ingest section: not written by rold ingest or rold merge")
          .at_file(in.manifest_path)
          .at_key("subsets." + name + ".sections.ingest");
    if (!ingest) ingest = s->ingest;
    if (!s->ingest->complete)
      return data_error("an incomplete ingest (" + std::to_string(s->ingest->units_done) + " of " +
                        std::to_string(s->ingest->units_total) +
                        " units): finish it with the same rold ingest command first")
          .at_file(in.manifest_path)
          .at_key("subsets." + name + ".sections.ingest.complete");
    if (!s->filter_report)
      return data_error("no filter_report section").at_file(in.manifest_path).at_key("subsets." + name + ".sections");
    if (s->ingest->fingerprint != ingest->fingerprint || s->ingest->state != ingest->state)
      return data_error("subsets of one shard set name different ingests").at_file(in.manifest_path)
          .at_key("subsets." + name + ".sections.ingest");
    in.sections.emplace(name, std::move(s).value());
  }
  if (!ingest) return data_error("the shard set has no subsets").at_file(in.manifest_path);
  in.units_total = ingest->units_total;
  in.state_path = root + "/" + ingest->state;
  ROLD_ASSIGN_OR_RETURN(std::string state_text, shards::read_file(in.state_path));
  auto state = IngestState::parse(state_text);
  if (!state.ok()) {
    Status st = state.status();
    return std::move(st).at_file(in.state_path);
  }
  in.state = std::move(state).value();
  if (in.state.fingerprint != ingest->fingerprint || in.state.units_done != ingest->units_done)
    return data_error("the resume state is not the one the manifest names (fingerprint " + in.state.fingerprint +
                      ", " + std::to_string(in.state.units_done) + " units; the manifest says " +
                      ingest->fingerprint + ", " + std::to_string(ingest->units_done) + ")")
        .at_file(in.state_path);
  for (const auto& [name, s] : in.sections)
    if (s.filter_report->kind == normalize::FilterReport::Kind::kIngested && !in.state.subsets.count(name))
      return data_error("the resume state has no statistics of subset '" + name + "'").at_file(in.state_path);
  return in;
}

// The settings an ingest section records that decide what a stored step is.
std::string settings_difference(const normalize::IngestSection& a, const normalize::IngestSection& b) {
  std::string d;
  auto cmp = [&d](const char* key, const auto& x, const auto& y) {
    if (x == y) return;
    std::ostringstream s;
    s << key << " " << x << " vs " << y;
    d += (d.empty() ? "" : ", ") + s.str();
  };
  cmp("image_encoder", a.image_encoder, b.image_encoder);
  cmp("text_encoder", a.text_encoder, b.text_encoder);
  cmp("image_size", a.image_size, b.image_size);
  cmp("jpeg_quality", a.jpeg_quality, b.jpeg_quality);
  return d;
}

// The merged subset: what is written for it.
struct Merged {
  std::vector<Part> shards_from;  // the ingested parts, in input order
  normalize::IngestSection ingest;
  FinalSections final;
  bool ingested = false;
  normalize::ActionStats stats;
  normalize::EpisodeCounts counts;
};

Result<Merged> merge_subset(const std::string& name, const std::vector<Part>& parts, const Registry& registry,
                            const std::string& registry_path) {
  using Kind = normalize::FilterReport::Kind;
  Merged m;
  std::vector<Part> ingested, excluded;
  for (const Part& p : parts) {
    const Kind k = p.sections->filter_report->kind;
    if (k == Kind::kIngested) ingested.push_back(p);
    if (k == Kind::kExcludedByRegistry) excluded.push_back(p);
  }
  const Part& first = ingested.empty() ? (excluded.empty() ? parts.front() : excluded.front()) : ingested.front();
  m.ingest = *first.sections->ingest;
  if (!ingested.empty() && !excluded.empty())
    return data_error("subset '" + name + "' is ingested in " + ingested.front().input->root +
                            " but excluded by the registry in " + excluded.front().input->root +
                            ": they were made with different registries")
        .at_file(excluded.front().input->manifest_path);
  if (ingested.empty()) {
    m.final.filter_report = *first.sections->filter_report;
    if (!excluded.empty()) {
      m.final.filter_report.counts.episodes_in = 0;
      for (const Part& p : excluded)
        m.final.filter_report.counts.episodes_in += p.sections->filter_report->counts.episodes_in;
    }
    return m;
  }
  const SubsetConfig* cfg = registry.find(name);
  if (!cfg)
    return not_found("subset '" + name + "' of " + first.input->root + " is not in the registry").at_file(registry_path);
  for (size_t i = 1; i < ingested.size(); ++i) {
    const Part& p = ingested[i];
    const std::string d = settings_difference(*first.sections->ingest, *p.sections->ingest);
    if (!d.empty())
      return data_error("subset '" + name + "' was ingested with other settings in " + first.input->root +
                              " and " + p.input->root + " (" + d + "); ingest them alike to merge them")
          .at_file(p.input->manifest_path)
          .at_key("subsets." + name + ".sections.ingest");
    shards::Schema a = first.info->schema, b = p.info->schema;
    shards::add_optional_keys(b, &a);
    shards::add_optional_keys(first.info->schema, &b);
    if (const std::string sd = shards::schema_difference(a, b); !sd.empty())
      return data_error("subset '" + name + "' has other episode keys in " + first.input->root + " and " +
                              p.input->root + ": " + sd)
          .at_file(p.input->manifest_path)
          .at_key("subsets." + name + ".schema");
    if (cfg->format == "robomimic")
      return data_error("robomimic subset '" + name + "' is in " + first.input->root + " and " +
                              p.input->root + ": its demo masks name the demos of one file, merge it from one input")
          .at_file(p.input->manifest_path);
  }
  uint64_t source_episodes = 0;
  std::string source;
  const normalize::RobomimicSection* robomimic = nullptr;
  for (size_t i = 0; i < ingested.size(); ++i) {
    const Part& p = ingested[i];
    const IngestState::Subset& st = p.input->state.subsets.at(name);
    const normalize::FilterReport& fr = *p.sections->filter_report;
    // The registry must give back what the ingest derived from these statistics: then the
    // merged sections are the ingest's own.
    FinalSections again = final_sections(*cfg, registry.defaults, st.stats, st.counts, fr.source_episodes, fr.source,
                                         p.sections->robomimic ? &*p.sections->robomimic : nullptr, true);
    if (!p.sections->normalization || again.normalization->to_json() != p.sections->normalization->to_json() ||
        again.filter_report.to_json() != fr.to_json())
      return invalid_argument("the registry does not give back the normalization and filter report that " +
                              p.input->root + " records for subset '" + name +
                              "' (changed since the ingest?); pass the registry it was ingested with")
          .at_file(registry_path);
    if (i == 0) {
      m.stats = st.stats;
    } else {
      m.stats.merge(st.stats);
    }
    add_counts(&m.counts, st.counts);
    source_episodes += fr.source_episodes;
    if (source.empty())
      source = fr.source;
    else if (source != fr.source && source.find("; " + fr.source) == std::string::npos)
      source += "; " + fr.source;
    if (p.sections->robomimic) robomimic = &*p.sections->robomimic;
    m.shards_from.push_back(p);
  }
  m.final = final_sections(*cfg, registry.defaults, m.stats, m.counts, source_episodes, source, robomimic, true);
  m.ingested = true;
  return m;
}

Result<json> merge_into(const MergeOptions& opt, const std::vector<Input>& inputs,
                        std::map<std::string, Merged>& merged, const std::string& fingerprint, uint64_t units,
                        Clock::time_point t0) {
  shards::WriterOptions wopt;
  wopt.created_by = std::string("rold ") + ROLD_VERSION + " merge";
  wopt.target_shard_bytes = ~uint64_t{0};
  ROLD_ASSIGN_OR_RETURN(std::unique_ptr<shards::ShardSetWriter> writer,
                        shards::ShardSetWriter::create(opt.output, wopt));
  uint64_t shards_copied = 0, bytes_copied = 0, episodes_copied = 0;
  for (const Input& in : inputs) {
    for (auto& [name, m] : merged)
      for (const Part& p : m.shards_from) {
        if (p.input != &in) continue;
        for (const shards::ShardInfo& sh : p.info->shards) {
          ROLD_RETURN_IF_ERROR(writer->add_shard_copy(name, p.info->schema, in.root, sh));
          ++shards_copied;
          bytes_copied += sh.bytes;
          episodes_copied += sh.episodes;
        }
      }
    if (opt.progress)
      std::fprintf(opt.progress, "merge: %s copied (%llu shards, %llu episodes so far)\n", in.root.c_str(),
                   static_cast<unsigned long long>(shards_copied), static_cast<unsigned long long>(episodes_copied));
  }
  // The merged set's own resume state (what a later merge reads), then the manifest.
  IngestState state;
  state.fingerprint = fingerprint;
  state.units_done = units;
  for (const auto& [name, m] : merged)
    if (m.ingested) state.subsets[name] = {m.stats, m.counts};
  const std::string state_rel = state_name(units);
  std::error_code ec;
  fs::create_directories(opt.output + "/" + kStateDir, ec);
  if (ec) return io_error("cannot create directory: " + ec.message()).at_file(opt.output + "/" + kStateDir);
  ROLD_RETURN_IF_ERROR(shards::write_file_atomic(opt.output + "/" + state_rel, state.to_string()));

  json report = {{"format", "rold-ingest-report"},
                 {"merged_from", json::array()},
                 {"output", opt.output},
                 {"complete", true},
                 {"units_done", units},
                 {"units_total", units},
                 {"subsets", json::object()}};
  for (const Input& in : inputs) report["merged_from"].push_back(in.root);
  uint64_t tot_in = 0, tot_out = 0, tot_bytes = 0, tot_lost = 0;
  for (auto& [name, m] : merged) {
    m.ingest.fingerprint = fingerprint;
    m.ingest.units_done = m.ingest.units_total = units;
    m.ingest.complete = true;
    m.ingest.state = state_rel;
    if (!opt.registry.empty()) m.ingest.registry = opt.registry;
    writer->set_section(name, normalize::IngestSection::kName, m.ingest.to_json());
    writer->set_section(name, normalize::FilterReport::kName, m.final.filter_report.to_json());
    if (m.final.normalization)
      writer->set_section(name, normalize::NormalizationSection::kName, m.final.normalization->to_json());
    if (m.final.robomimic) writer->set_section(name, normalize::RobomimicSection::kName, m.final.robomimic->to_json());
    report["subsets"][name] = m.final.filter_report.to_json(/*with_seconds=*/m.ingested);
    if (!m.ingested) continue;
    tot_in += m.counts.episodes_in;
    tot_out += m.counts.episodes_out;
    tot_bytes += m.counts.bytes_in;
    tot_lost += m.final.filter_report.lost_episodes;
  }
  ROLD_RETURN_IF_ERROR(writer->finish());
  const double seconds = std::chrono::duration<double>(Clock::now() - t0).count();
  report["totals"] = {{"episodes_in", tot_in},
                      {"episodes_out", tot_out},
                      {"lost_episodes", tot_lost},
                      {"bytes_in", tot_bytes},
                      {"shards_copied", shards_copied},
                      {"seconds_this_run", seconds},
                      {"episodes_this_run", episodes_copied},
                      {"bytes_this_run", bytes_copied},
                      {"episodes_per_second", seconds > 0 ? static_cast<double>(episodes_copied) / seconds : 0.0},
                      {"mb_per_second", seconds > 0 ? static_cast<double>(bytes_copied) / seconds / 1e6 : 0.0}};
  ROLD_RETURN_IF_ERROR(shards::write_file_atomic(opt.output + "/report.json", report.dump(2)));
  return report;
}

}  // namespace

Result<json> merge_shard_sets(const MergeOptions& opt) {
  const auto t0 = Clock::now();
  if (opt.inputs.size() < 2) return invalid_argument("merge needs at least two shard sets");
  if (opt.output.empty()) return invalid_argument("merge needs an output (-o)");
  std::error_code ec;
  if (fs::exists(opt.output, ec))
    return Status(StatusCode::kAlreadyExists, "the output exists; merge writes a new directory").at_file(opt.output);
  std::vector<Input> inputs;
  inputs.reserve(opt.inputs.size());
  for (const std::string& root : opt.inputs) {
    for (const Input& in : inputs)
      if (fs::equivalent(in.root, root, ec))
        return invalid_argument("the same shard set is given twice: " + in.root + " and " + root);
    ROLD_ASSIGN_OR_RETURN(Input in, read_input(root));
    inputs.push_back(std::move(in));
  }

  // The registry: given, or the one every input names.
  std::string registry_path = opt.registry;
  if (registry_path.empty()) {
    for (const Input& in : inputs)
      for (const auto& [name, s] : in.sections) {
        if (registry_path.empty()) registry_path = s.ingest->registry;
        if (s.ingest->registry != registry_path)
          return invalid_argument("the inputs were ingested with different registries (" + registry_path + ", " +
                                  s.ingest->registry + " in " + in.root + "); pass --registry");
      }
  }
  ROLD_ASSIGN_OR_RETURN(std::string registry_text, shards::read_file(registry_path));
  ROLD_ASSIGN_OR_RETURN(Registry registry, parse_registry(registry_text, registry_path));

  // Every subset of every input, merged in memory first: nothing is written before all is known.
  std::map<std::string, std::vector<Part>> parts;
  std::string fp_text = "merge";
  uint64_t units = 0;
  for (const Input& in : inputs) {
    for (const auto& [name, info] : in.manifest.subsets) parts[name].push_back({&in, &info, &in.sections.at(name)});
    fp_text += "|" + in.sections.begin()->second.ingest->fingerprint;
    units += in.units_total;
  }
  const std::string fingerprint = hex8(shards::crc32c(fp_text));
  std::map<std::string, Merged> merged;
  for (const auto& [name, ps] : parts) {
    ROLD_ASSIGN_OR_RETURN(Merged m, merge_subset(name, ps, registry, registry_path));
    merged.emplace(name, std::move(m));
  }

  // The output: created here, and removed again by any failure.
  fs::create_directories(opt.output, ec);
  if (ec) return io_error("cannot create the output: " + ec.message()).at_file(opt.output);
  Result<json> report = [&]() -> Result<json> {
    ROLD_ASSIGN_OR_RETURN(shards::DirLock lock, shards::DirLock::acquire(opt.output, "rold merge"));
    return merge_into(opt, inputs, merged, fingerprint, units, t0);
  }();
  if (!report.ok()) fs::remove_all(opt.output, ec);
  return report;
}

}  // namespace rold::ingest
