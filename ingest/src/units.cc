#include "units.h"

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <set>

#include "rold/ingest/robomimic.h"
#include "rold/shards/crc32c.h"
#include "rold/shards/file_io.h"
#include "rold/shards/manifest.h"
#include "state.h"

namespace rold::ingest {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;
using Clock = std::chrono::steady_clock;

constexpr size_t kRobomimicDemosPerUnit = 50;

// Locates a subset's source under the input root.
Status locate(const std::string& input, SubsetRun* run) {
  const SubsetConfig& cfg = *run->cfg;
  std::string base = input + "/" + cfg.dataset;
  std::error_code ec;
  if (cfg.format == "robomimic") {
    for (const std::string& cand : {base, base + ".hdf5", base + ".h5"})
      if (fs::is_regular_file(cand, ec)) {
        run->source = cand;
        return {};
      }
    return not_found("no robomimic HDF5 file for subset '" + cfg.name + "'").at_file(base);
  }
  if (!fs::is_directory(base, ec)) return not_found("no TFDS directory for subset '" + cfg.name + "'").at_file(base);
  ROLD_ASSIGN_OR_RETURN(auto dirs, find_tfds_dirs(base));
  if (dirs.empty())
    return not_found("no features.json + dataset_info.json under the directory of subset '" + cfg.name + "'")
        .at_file(base);
  run->source = dirs.back();  // the highest version when several are present
  return {};
}

// Lists a located subset's units (and reads what the whole subset needs: the TFDS JSON
// files, or the robomimic file's demos and metadata).
Status add_units(int subset, SubsetRun* r, std::vector<Unit>* units) {
  if (r->cfg->format == "tfds") {
    ROLD_ASSIGN_OR_RETURN(TfdsDataset ds, TfdsDataset::open(r->source));
    r->tfds = std::move(ds);
    r->spec = &r->tfds->features;
    r->source_episodes = r->tfds->episodes();
    for (size_t k = 0; k < r->tfds->shards.size(); ++k) {
      Unit u;
      u.subset = subset;
      u.file = r->tfds->shards[k].path;
      u.shard = k;
      std::error_code ec;
      u.bytes = fs::file_size(u.file, ec);
      u.mtime_ns = shards::mtime_ns(u.file);
      units->push_back(u);
    }
    return {};
  }
  ROLD_ASSIGN_OR_RETURN(auto file, RobomimicFile::open(r->source));
  r->robomimic_spec = file->features();
  r->robomimic_demos = file->demos();
  r->spec = &r->robomimic_spec;
  r->source_episodes = r->robomimic_demos.size();
  r->robomimic.env_args = file->env_args();
  r->robomimic.masks = file->masks();
  std::error_code ec;
  const uint64_t fbytes = fs::file_size(r->source, ec);
  const size_t n = r->robomimic_demos.size();
  for (size_t b = 0; b < n; b += kRobomimicDemosPerUnit) {
    Unit u;
    u.subset = subset;
    u.file = r->source;
    u.demo_begin = b;
    u.demo_end = std::min(n, b + kRobomimicDemosPerUnit);
    u.bytes = n ? fbytes * (u.demo_end - b) / n : 0;
    u.mtime_ns = shards::mtime_ns(u.file);
    units->push_back(u);
  }
  return {};
}

const char* use_name(SubsetRun::Use u) {
  switch (u) {
    case SubsetRun::Use::kIngest:
      return "ok";
    case SubsetRun::Use::kExcluded:
      return "excluded";
    case SubsetRun::Use::kMissingInput:
      return "missing_input";
  }
  return "?";
}

// What a stored episode holds, for the same input: raised when that changes, so that an
// output of an earlier ingest is neither resumed into a mix nor taken as finished.
// 2: episode_metadata/skill.
constexpr std::string_view kStoredEpisodeVersion = "2";

// What an output was made from: the registry, the options, what an episode holds, each
// subset's use and TFDS JSON files (their content), and each source file's name, size and
// modification time (a content hash of terabytes of input would cost a second pass; a
// same-size edit that keeps the mtime goes unseen).

uint32_t fingerprint(const std::string& registry_text, const IngestPlan& plan, uint64_t target_shard_bytes) {
  const normalize::ObservationSettings& o = plan.observation;
  std::string s = registry_text;
  // Appended piece by piece: the same text as a chain of +, without GCC 12's false -Wrestrict.
  auto add = [&s](std::initializer_list<std::string_view> parts) {
    for (std::string_view p : parts) s.append(p);
  };
  add({"|", std::to_string(o.image_size), "|", std::to_string(o.jpeg_quality), "|", o.image_encoder, "|",
       o.text_encoder, "|", std::to_string(target_shard_bytes), "|", o.keep_jpeg ? "1" : "0", "|episode ",
       kStoredEpisodeVersion});
  // A trained encoder's recorded name carries its file's checksum: the same path with other
  // weights is another ingest (built-in and ONNX specs are recorded as they were).
  if (plan.image_encoder_name.rfind("trained:", 0) == 0) add({"|", plan.image_encoder_name});
  for (const auto& r : plan.runs) {
    add({"|", r.cfg->name, ":", use_name(r.use)});
    if (r.tfds) add({":", std::to_string(r.tfds->json_crc)});
  }
  for (const auto& u : plan.units)
    add({"|", u.file, ":", std::to_string(u.bytes), ":", std::to_string(u.mtime_ns), ":",
         std::to_string(u.demo_begin)});
  return shards::crc32c(s);
}

std::string hex8(uint32_t v) {
  char buf[16];
  std::snprintf(buf, sizeof buf, "%08x", v);
  return buf;
}

}  // namespace

std::string rel_path(const std::string& path, const std::string& root) {
  std::error_code ec;
  auto r = fs::relative(path, root, ec);
  return ec ? path : r.string();
}

Result<std::unique_ptr<IngestPlan>> plan_ingest(const IngestOptions& opt) {
  if (opt.input.empty() || opt.output.empty()) return invalid_argument("ingest needs --input and --output");
  auto plan = std::make_unique<IngestPlan>();
  IngestPlan& p = *plan;
  ROLD_ASSIGN_OR_RETURN(std::string registry_text, shards::read_file(opt.registry));
  ROLD_ASSIGN_OR_RETURN(p.registry, parse_registry(registry_text, opt.registry));
  p.registry_path = opt.registry;
  p.input = opt.input;
  const RegistryDefaults& def = p.registry.defaults;
  normalize::ObservationSettings& o = p.observation;
  o.image_size = opt.image_size > 0 ? opt.image_size : def.image_size;
  o.jpeg_quality = def.jpeg_quality;
  o.keep_jpeg = def.keep_jpeg;
  o.image_encoder = opt.image_encoder.empty() ? def.image_encoder : opt.image_encoder;
  o.text_encoder = opt.text_encoder.empty() ? def.text_encoder : opt.text_encoder;
  if (!o.keep_jpeg && o.image_encoder == "none")
    return invalid_argument("keep_jpeg: false with image_encoder none would store no images");
  {  // The encoders: check the specs once, and record their names.
    ROLD_ASSIGN_OR_RETURN(auto probe, normalize::ObservationTransform::create(o));
    p.image_encoder_name = probe->image_encoder_name();
    p.text_encoder_name = probe->text_encoder_name();
  }

  // Subsets and their sources.
  std::set<std::string> wanted(opt.subsets.begin(), opt.subsets.end());
  for (const auto& w : wanted)
    if (!p.registry.find(w)) return invalid_argument("subset '" + w + "' is not in the registry").at_file(opt.registry);
  for (const auto& cfg : p.registry.subsets) {
    if (!wanted.empty() && !wanted.count(cfg.name)) continue;
    SubsetRun r;
    r.cfg = &cfg;
    p.runs.push_back(std::move(r));
  }
  std::set<std::string> hdf5_checked;  // subsets may share a robomimic file: each is read once
  for (size_t i = 0; i < p.runs.size(); ++i) {
    SubsetRun& r = p.runs[i];
    const SubsetConfig& cfg = *r.cfg;
    Status where = locate(opt.input, &r);
    if (!cfg.include) {
      r.use = SubsetRun::Use::kExcluded;
      if (where.ok() && cfg.format == "tfds") {  // count what is being left out
        auto ds = TfdsDataset::open(r.source);
        if (ds.ok()) r.source_episodes = ds->episodes();
      }
      continue;
    }
    if (!where.ok()) {
      if (wanted.count(cfg.name)) return where;  // asked for by name: its absence is an error
      r.use = SubsetRun::Use::kMissingInput;
      continue;
    }
    if (cfg.format != "tfds" && hdf5_checked.insert(r.source).second) {
      // libhdf5 may crash or hang on a corrupt file: a child reads it first (robomimic.h).
      std::error_code ec;
      const double seconds = opt.hdf5_check_seconds >= 0 ? opt.hdf5_check_seconds
                                                        : robomimic_check_seconds(fs::file_size(r.source, ec));
      ROLD_RETURN_IF_ERROR(check_robomimic_file_in_child(r.source, seconds));
    }
    ROLD_RETURN_IF_ERROR(add_units(static_cast<int>(i), &r, &p.units));
    auto res = resolve_subset(cfg, *r.spec);
    if (!res.ok()) {
      Status st = res.status();
      return std::move(st).at_file(cfg.format == "tfds" ? r.source + "/features.json" : r.source);
    }
    r.resolved = std::move(res).value();
    for (const char* k : {"reward", "rewards"}) {
      const FeatureLeaf* l = r.spec->find(step_key(*r.spec, k));
      if (l && l->is_numeric() && l->per_step && l->elements_per_step() == 1) r.reward = l;
    }
    if (o.text_encoder == "source" && !cfg.language_embedding_key.empty() && !r.resolved.language_embedding)
      return internal_error("language embedding not resolved");
  }
  for (const auto& u : p.units) p.total_bytes += u.bytes;
  p.fingerprint = hex8(fingerprint(registry_text, p, opt.target_shard_bytes));
  return plan;
}

Result<ResumePoint> find_resume_point(const std::string& output, IngestPlan* plan) {
  ResumePoint rp;
  const std::string manifest_path = output + "/" + shards::kManifestName;
  auto existing = shards::read_file(manifest_path);
  if (!existing.ok()) {
    if (existing.status().code() != StatusCode::kNotFound) return existing.status();
    return rp;
  }
  ROLD_ASSIGN_OR_RETURN(shards::Manifest m, shards::parse_manifest(*existing, manifest_path));
  std::optional<normalize::IngestSection> ingest;
  for (const auto& [name, info] : m.subsets) {
    auto sections = normalize::SubsetSections::from_json(info.sections);
    if (!sections.ok()) {
      Status st = sections.status();
      return std::move(st).at_file(manifest_path);
    }
    if (sections->ingest) ingest = sections->ingest;
  }
  if (!ingest || ingest->fingerprint != plan->fingerprint)
    return Status(StatusCode::kAlreadyExists,
                  "the output holds a different shard set or ingest (registry, options or input changed); "
                  "choose a new --output")
        .at_file(manifest_path);
  rp.units_done = ingest->units_done;
  const std::string state_file = output + "/" + ingest->state;
  ROLD_ASSIGN_OR_RETURN(std::string state_text, shards::read_file(state_file));
  auto state = IngestState::parse(state_text);
  if (!state.ok())
    return data_error("ingest state does not match the manifest: " + state.status().to_string()).at_file(state_file);
  if (state->units_done != rp.units_done)
    return data_error("ingest state does not match the manifest").at_file(state_file);
  for (auto& r : plan->runs) {
    auto it = state->subsets.find(r.cfg->name);
    if (it == state->subsets.end()) continue;
    r.stats = it->second.stats;
    r.counts = it->second.counts;
  }
  // A finished ingest run again: nothing to do and nothing is written; its report stands.
  if (ingest->complete && rp.units_done == plan->units.size()) {
    auto rep = shards::read_file(output + "/report.json");
    json report = rep.ok() ? json::parse(*rep, nullptr, false) : json();
    if (report.is_object() && report.contains("totals")) rp.finished = std::move(report);
  }
  rp.append = true;
  if (rp.units_done > plan->units.size())
    return data_error("ingest state names more units than there are").at_file(manifest_path);
  return rp;
}

}  // namespace rold::ingest
