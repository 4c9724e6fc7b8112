// The training daemon (run.h): configuration, the phase loop, validation, metrics, status,
// checkpoints with their checks, pruning and resume.
#include "rold/trainer/run.h"

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cinttypes>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <set>

#include <yaml-cpp/yaml.h>

#include "rold/shards/crc32c.h"
#include "rold/shards/file_io.h"
#include "rold/trainer/checkpoint.h"
#include "rold/trainer/safetensors.h"

namespace rold::trainer {
namespace fs = std::filesystem;
using nlohmann::json;
using shards::crc32c;

// ---- configuration ---------------------------------------------------------------------------
namespace {

json yaml_to_json(const YAML::Node& n) {
  switch (n.Type()) {
    case YAML::NodeType::Map: {
      json j = json::object();
      for (const auto& kv : n) j[kv.first.as<std::string>()] = yaml_to_json(kv.second);
      return j;
    }
    case YAML::NodeType::Sequence: {
      json j = json::array();
      for (const auto& v : n) j.push_back(yaml_to_json(v));
      return j;
    }
    case YAML::NodeType::Scalar: {
      const std::string s = n.Scalar();
      if (n.Tag() == "!") return s;  // quoted
      if (s == "true" || s == "True") return true;
      if (s == "false" || s == "False") return false;
      if (s == "null" || s == "~") return nullptr;
      char* end = nullptr;
      long long i = std::strtoll(s.c_str(), &end, 10);
      if (!s.empty() && *end == 0) return i;
      double d = std::strtod(s.c_str(), &end);
      if (!s.empty() && *end == 0) return d;
      return s;
    }
    default:
      return nullptr;
  }
}

// Reads typed fields from a JSON object, collecting every problem with its dotted key;
// unknown keys are errors too (a misspelt option must not be silently ignored).
class Fields {
 public:
  Fields(const json& j, std::string prefix, std::vector<std::string>* problems)
      : j_(j), prefix_(std::move(prefix)), problems_(problems) {
    if (!j_.is_object()) problems_->push_back(where("") + ": expected a mapping");
  }
  ~Fields() {
    if (!j_.is_object()) return;
    for (const auto& [k, v] : j_.items())
      if (!used_.count(k)) problems_->push_back(where(k) + ": unknown key");
  }
  template <class T>
  void get(const std::string& k, T* out) {
    used_.insert(k);
    if (!j_.is_object() || !j_.contains(k) || j_[k].is_null()) return;
    const json& v = j_[k];
    try {
      if constexpr (std::is_same_v<T, bool>) {
        if (!v.is_boolean()) throw std::runtime_error("expected true or false");
        *out = v.get<bool>();
      } else if constexpr (std::is_integral_v<T>) {
        if (!v.is_number_integer()) throw std::runtime_error("expected an integer");
        *out = v.get<T>();
      } else if constexpr (std::is_floating_point_v<T>) {
        if (!v.is_number()) throw std::runtime_error("expected a number");
        *out = v.get<T>();
      } else if constexpr (std::is_same_v<T, std::string>) {
        if (!v.is_string()) throw std::runtime_error("expected a string");
        *out = v.get<std::string>();
      } else {
        *out = v.get<T>();
      }
    } catch (const std::exception& e) {
      problems_->push_back(where(k) + ": " + e.what() + ", got " + v.dump());
    }
  }
  const json* sub(const std::string& k) {
    used_.insert(k);
    if (!j_.is_object() || !j_.contains(k) || j_[k].is_null()) return nullptr;
    return &j_[k];
  }
  std::string where(const std::string& k) const {
    return prefix_.empty() ? k : (k.empty() ? prefix_ : prefix_ + "." + k);
  }

 private:
  const json& j_;
  std::string prefix_;
  std::vector<std::string>* problems_;
  std::set<std::string> used_;
};

}  // namespace

Result<RunConfig> RunConfig::from_yaml_text(const std::string& text, const std::string& name) {
  json root;
  try {
    root = yaml_to_json(YAML::Load(text));
  } catch (const YAML::Exception& e) {
    return invalid_argument(name + ": YAML error: " + e.what());
  }
  RunConfig c;
  std::vector<std::string> problems;
  {
    Fields f(root, "", &problems);
    f.get("run", &c.run_dir);
    f.get("stage", &c.stage);
    f.get("seed", &c.seed);
    f.get("threads", &c.threads);
    if (const json* d = f.sub("data")) {
      Fields g(*d, "data", &problems);
      g.get("shards", &c.data.shards);
      g.get("horizon", &c.data.horizon);
      g.get("subsets", &c.data.subsets);
      g.get("weights", &c.data.weights);
      g.get("val_fraction", &c.data.val_fraction);
      g.get("use_state", &c.data.use_state);
      g.get("block_episodes", &c.data.block_episodes);
      g.get("windows_per_episode", &c.data.windows_per_episode);
    }
    if (const json* m = f.sub("model")) {
      if (!m->is_object())
        problems.push_back("model: expected a mapping");
      else
        c.model = *m;
    }
    if (const json* i = f.sub("init")) {
      Fields g(*i, "init", &problems);
      g.get("ata", &c.init_ata);
      g.get("lpg", &c.init_lpg);
    }
    if (const json* t = f.sub("train")) {
      Fields g(*t, "train", &problems);
      g.get("batch", &c.batch);
      g.get("steps", &c.steps);
      g.get("finetune_ata_steps", &c.finetune_ata_steps);
      g.get("log_every", &c.log_every);
      g.get("stop_after", &c.stop_after);
    }
    if (const json* o = f.sub("optim")) {
      Fields g(*o, "optim", &problems);
      g.get("peak_lr", &c.optim.peak_lr);
      g.get("min_lr", &c.optim.min_lr);
      g.get("warmup", &c.optim.warmup);
      g.get("clip_norm", &c.optim.clip_norm);
      g.get("ema_decay", &c.optim.ema_decay);
      g.get("beta1", &c.optim.adam.beta1);
      g.get("beta2", &c.optim.adam.beta2);
      g.get("eps", &c.optim.adam.eps);
      g.get("weight_decay", &c.optim.adam.weight_decay);
      g.get("decoupled", &c.optim.adam.decoupled);
      g.get("kl_weight", &c.kl_weight);
    }
    if (const json* v = f.sub("validation")) {
      Fields g(*v, "validation", &problems);
      g.get("every", &c.validate_every);
      g.get("windows", &c.val_windows);
    }
    if (const json* k = f.sub("checkpoint")) {
      Fields g(*k, "checkpoint", &problems);
      g.get("every_steps", &c.checkpoint_every);
      g.get("every_minutes", &c.checkpoint_minutes);
      g.get("keep", &c.keep);
    }
    if (const json* s = f.sub("status")) {
      Fields g(*s, "status", &problems);
      g.get("every_seconds", &c.status_seconds);
    }
  }
  if (!problems.empty()) {
    std::string m = name + ": " + std::to_string(problems.size()) + " problem(s):";
    for (const auto& p : problems) m += "\n  " + p;
    return invalid_argument(m);
  }
  c.data.seed = c.seed;
  if (Status st = c.validate(); !st.ok()) return invalid_argument(name + ": " + st.message());
  return c;
}

Result<RunConfig> RunConfig::from_yaml(const std::string& path) {
  ROLD_ASSIGN_OR_RETURN(std::string text, shards::read_file(path));
  return from_yaml_text(text, path);
}

std::vector<PhaseConfig> RunConfig::phases() const {
  if (stage == "finetune")
    return {{ModelKind::kAta, finetune_ata_steps < 0 ? steps : finetune_ata_steps}, {ModelKind::kLpg, steps}};
  return {{stage == "lpg" ? ModelKind::kLpg : ModelKind::kAta, steps}};  // the stage is its one phase
}

Status RunConfig::validate() const {
  if (run_dir.empty()) return invalid_argument("run: the run directory is required");
  if (data.shards.empty()) return invalid_argument("data.shards: the shard set is required");
  if (stage != "ata" && stage != "lpg" && stage != "finetune")
    return invalid_argument("stage: '" + stage + "' is not ata, lpg or finetune");
  if (stage == "lpg" && init_ata.empty()) return invalid_argument("init.ata: stage lpg needs the pre-trained ATA");
  if (stage == "finetune" && (init_ata.empty() || init_lpg.empty()))
    return invalid_argument("init.ata and init.lpg: stage finetune needs the pre-trained ATA and LPG");
  if (batch <= 0) return invalid_argument("train.batch must be > 0");
  if (steps <= 0) return invalid_argument("train.steps must be > 0");
  if (stage == "finetune" && finetune_ata_steps == 0)
    return invalid_argument("train.finetune_ata_steps must be > 0 or -1");
  if (data.horizon <= 0) return invalid_argument("data.horizon must be > 0");
  if (!(optim.peak_lr > 0)) return invalid_argument("optim.peak_lr must be > 0");
  if (optim.warmup < 0) return invalid_argument("optim.warmup must be >= 0");
  if (log_every <= 0 || validate_every <= 0 || checkpoint_every <= 0)
    return invalid_argument("log_every, validation.every and checkpoint.every_steps must be > 0");
  if (keep < 1) return invalid_argument("checkpoint.keep must be >= 1");
  if (threads < 1) return invalid_argument("threads must be >= 1");
  if (val_windows < 0) return invalid_argument("validation.windows must be >= 0");
  return Status();
}

json RunConfig::to_json() const {
  json d = {{"shards", data.shards},
            {"horizon", data.horizon},
            {"subsets", data.subsets},
            {"weights", data.weights},
            {"val_fraction", data.val_fraction},
            {"use_state", data.use_state},
            {"block_episodes", data.block_episodes},
            {"windows_per_episode", data.windows_per_episode}};
  json o = {
      {"peak_lr", optim.peak_lr},          {"min_lr", optim.min_lr},       {"warmup", optim.warmup},
      {"clip_norm", optim.clip_norm},      {"ema_decay", optim.ema_decay}, {"beta1", optim.adam.beta1},
      {"beta2", optim.adam.beta2},         {"eps", optim.adam.eps},        {"weight_decay", optim.adam.weight_decay},
      {"decoupled", optim.adam.decoupled}, {"kl_weight", kl_weight}};
  return {{"run", run_dir},
          {"stage", stage},
          {"seed", seed},
          {"threads", threads},
          {"data", d},
          {"model", model},
          {"init", {{"ata", init_ata}, {"lpg", init_lpg}}},
          {"train",
           {{"batch", batch}, {"steps", steps}, {"finetune_ata_steps", finetune_ata_steps}, {"log_every", log_every}}},
          {"optim", o},
          {"validation", {{"every", validate_every}, {"windows", val_windows}}},
          {"checkpoint", {{"every_steps", checkpoint_every}, {"every_minutes", checkpoint_minutes}, {"keep", keep}}},
          {"status", {{"every_seconds", status_seconds}}}};
}

// What must not change between a run and its resume (the losses would differ otherwise).
static json fingerprint(const RunConfig& c) {
  json j = c.to_json();
  j.erase("run");
  j.erase("threads");
  j["train"].erase("steps");
  j["train"].erase("log_every");
  j.erase("checkpoint");
  j.erase("status");
  return j;
}

// ---- checkpoints ------------------------------------------------------------------------------
namespace {

std::string step_name(int64_t step) {
  char b[32];
  std::snprintf(b, sizeof b, "step-%07" PRId64, step);
  return b;
}

std::string now_iso() {
  std::time_t t = std::time(nullptr);
  char b[32];
  std::strftime(b, sizeof b, "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&t));
  return b;
}

std::string hex64(uint64_t v) {
  char b[20];
  std::snprintf(b, sizeof b, "%016" PRIx64, v);
  return b;
}

Result<uint64_t> parse_hex64(const json& j) {
  if (!j.is_string() || j.get<std::string>().size() != 16) return data_error("expected 16 hex digits");
  char* end = nullptr;
  const std::string s = j.get<std::string>();
  uint64_t v = std::strtoull(s.c_str(), &end, 16);
  if (*end) return data_error("expected 16 hex digits, got '" + s + "'");
  return v;
}

json rng_to_json(const Rng& r) {
  Rng::State s = r.state();
  uint64_t spare;
  std::memcpy(&spare, &s.spare, 8);
  return {{"s", {hex64(s.s[0]), hex64(s.s[1]), hex64(s.s[2]), hex64(s.s[3])}},
          {"has_spare", s.has_spare},
          {"spare", hex64(spare)}};
}

Status rng_from_json(const json& j, Rng* r) {
  if (!j.is_object() || !j.contains("s") || !j["s"].is_array() || j["s"].size() != 4 || !j.contains("has_spare") ||
      !j.contains("spare"))
    return data_error("rng: expected {s: [4 hex], has_spare, spare}");
  Rng::State s{};
  for (int i = 0; i < 4; ++i) {
    ROLD_ASSIGN_OR_RETURN(s.s[i], parse_hex64(j["s"][i]));
  }
  ROLD_ASSIGN_OR_RETURN(uint64_t spare, parse_hex64(j["spare"]));
  std::memcpy(&s.spare, &spare, 8);
  s.has_spare = j["has_spare"].get<bool>();
  r->set_state(s);
  return Status();
}

// What state.json records of a file, and checks on load.
json entry_of(std::string_view bytes) {
  return {{"bytes", bytes.size()}, {"crc32c", crc32c(bytes)}};
}

Result<json> file_entry(const std::string& path) {
  ROLD_ASSIGN_OR_RETURN(std::string bytes, shards::read_file(path));
  return entry_of(bytes);
}

std::vector<std::pair<int64_t, std::string>> step_dirs(const std::string& run_dir) {
  std::vector<std::pair<int64_t, std::string>> out;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(run_dir, ec)) {
    const std::string n = e.path().filename().string();
    if (!e.is_directory(ec) || n.rfind("step-", 0) != 0) continue;
    char* end = nullptr;
    long long s = std::strtoll(n.c_str() + 5, &end, 10);
    if (*end == 0 && n.size() > 5) out.push_back({s, e.path().string()});
  }
  std::sort(out.begin(), out.end());
  return out;
}

std::string read_pointer(const std::string& path) {
  auto t = shards::read_file(path);
  if (!t.ok()) return "";
  std::string s = t.value();
  while (!s.empty() && (s.back() == '\n' || s.back() == ' ')) s.pop_back();
  return s;
}

}  // namespace

Result<CheckpointInfo> check_checkpoint(const std::string& dir) {
  const std::string sp = dir + "/state.json";
  auto text = shards::read_file(sp);
  if (!text.ok()) return data_error(sp + ": cannot read (" + text.status().message() + ")");
  json st = json::parse(text.value(), nullptr, false);
  if (!st.is_object() || !st.contains("step") || !st["step"].is_number_integer() || !st.contains("files") ||
      !st["files"].is_object())
    return data_error(sp + ": not a checkpoint state (expected an object with step and files)");
  if (!st["files"].contains("model.safetensors")) return data_error(sp + ": lists no model.safetensors");
  for (const auto& [name, want] : st["files"].items()) {
    const std::string p = dir + "/" + name;
    auto bytes = shards::read_file(p);
    if (!bytes.ok()) return data_error(p + ": missing or unreadable (" + bytes.status().message() + ")");
    const json got = entry_of(bytes.value());
    if (got["bytes"] != want["bytes"])
      return data_error(p + ": " + got["bytes"].dump() + " bytes, state.json says " + want["bytes"].dump());
    if (got["crc32c"] != want["crc32c"])
      return data_error(p + ": CRC-32C " + got["crc32c"].dump() + ", state.json says " + want["crc32c"].dump());
    if (name == "model.safetensors") {  // the bytes just checked, parsed as safetensors
      auto f = SafetensorsFile::parse(std::move(bytes).value(), p);
      if (!f.ok()) return data_error(f.status().message());
    }
  }
  return CheckpointInfo{fs::absolute(dir).lexically_normal().string(), st["step"].get<int64_t>(), st};
}

Result<CheckpointInfo> find_checkpoint(const std::string& run_dir, std::vector<std::string>* messages) {
  std::vector<std::string> candidates;
  const std::string latest = read_pointer(run_dir + "/latest");
  if (!latest.empty()) candidates.push_back(run_dir + "/" + latest);
  auto dirs = step_dirs(run_dir);
  for (auto it = dirs.rbegin(); it != dirs.rend(); ++it)
    if (candidates.empty() || it->second != candidates.front()) candidates.push_back(it->second);
  for (const auto& c : candidates) {
    auto info = check_checkpoint(c);
    if (info.ok()) return info;
    if (messages) messages->push_back("checkpoint " + c + " rejected: " + info.status().message());
  }
  return not_found("no usable checkpoint in " + run_dir);
}

Result<std::string> resolve_model_path(const std::string& path) {
  std::error_code ec;
  if (fs::is_regular_file(path, ec)) {
    // A run's `latest` / `best-<phase>` pointer: a short file naming a sibling checkpoint.
    if (fs::file_size(path, ec) < 256) {
      auto text = shards::read_file(path);
      std::string name = text.ok() ? *text : std::string();
      while (!name.empty() && std::isspace(static_cast<unsigned char>(name.back()))) name.pop_back();
      const fs::path target = fs::path(path).parent_path() / name;
      if (!name.empty() && name.find('/') == std::string::npos && fs::exists(target / "state.json", ec)) {
        ROLD_ASSIGN_OR_RETURN(auto info, check_checkpoint(target.string()));
        return info.dir + "/model.safetensors";
      }
    }
    return path;
  }
  if (!fs::is_directory(path, ec)) return not_found(path + ": no such checkpoint, run directory or model file");
  if (fs::exists(path + "/state.json", ec)) {
    ROLD_ASSIGN_OR_RETURN(auto info, check_checkpoint(path));
    return info.dir + "/model.safetensors";
  }
  ROLD_ASSIGN_OR_RETURN(auto info, find_checkpoint(path));
  return info.dir + "/model.safetensors";
}

// ---- the run --------------------------------------------------------------------------------
namespace {

// Copies every tensor of a model file whose name (not starting with `skip_prefix`) and shape
// exist in ps; returns the names of ps entries that got nothing (new parameters).
Result<std::vector<std::string>> load_matching(const std::string& path, ParamStore<float>& ps,
                                               const std::string& skip_prefix) {
  ROLD_ASSIGN_OR_RETURN(auto file, SafetensorsFile::read(path));
  std::vector<std::string> fresh;
  for (const auto& e : ps.entries()) {
    if (!skip_prefix.empty() && e.name.rfind(skip_prefix, 0) == 0) continue;
    const TensorInfo* t = file.find(e.name);
    if (!t || t->dtype != "F32" || t->shape != e.shape) {
      fresh.push_back(e.name);
      continue;
    }
    std::string_view d = file.data(*t);
    std::memcpy(ps.values().data() + e.offset, d.data(), e.size * sizeof(float));
  }
  return fresh;
}

// Fine-tuning adds the low-dim state token; any other parameter the pre-trained file lacks
// means it is not the model this configuration describes.
Status only_state_token_is_new(const std::string& path, const std::vector<std::string>& fresh) {
  std::string bad;
  for (const auto& n : fresh)
    if (n.rfind("low_dim_emb.", 0) != 0) bad += "\n  " + n;
  if (bad.empty()) return Status();
  return data_error(path +
                    " does not fit the fine-tuned model (preset or model settings differ); missing or "
                    "differently shaped:" +
                    bad);
}

struct Trainer {
  const RunConfig& cfg;
  const RunHooks& hooks;
  std::unique_ptr<WindowSampler> sampler;
  std::vector<Batch> val;
  std::vector<PhaseConfig> phases;
  int64_t phase_offset(size_t p) const {
    int64_t o = 0;
    for (size_t i = 0; i < p; ++i) o += phases[i].steps;
    return o;
  }
  int64_t total_steps() const { return phase_offset(phases.size()); }

  // per phase
  size_t phase = 0;
  std::unique_ptr<Model<float>> model;
  std::unique_ptr<DataParallel> replicas;  // of model, one per thread
  std::unique_ptr<Optimizer> opt;
  Rng rng{1};
  int64_t step = 0;  // global steps done
  double best_val = std::numeric_limits<double>::infinity();
  double last_val = std::numeric_limits<double>::quiet_NaN();
  int64_t last_val_step = -1;
  double last_loss = std::numeric_limits<double>::quiet_NaN();
  std::string last_checkpoint;
  std::FILE* metrics = nullptr;
  std::vector<double> rates;
  RunResult result;

  std::chrono::steady_clock::time_point t_start = std::chrono::steady_clock::now();
  std::chrono::steady_clock::time_point t_ckpt = t_start, t_status = t_start;
  double elapsed_before = 0;  // seconds of earlier sessions of this run

  void log(const std::string& s) const {
    if (hooks.log) hooks.log(s);
  }
  const char* phase_name() const { return model_kind_name(phases[phase].kind); }
  double elapsed() const {
    return elapsed_before + std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
  }

  Result<ModelConfig> model_config(ModelKind kind) const {
    std::string preset = cfg.model.value("preset", std::string("tiny"));
    ROLD_ASSIGN_OR_RETURN(ModelConfig base, ModelConfig::preset_config(preset, kind));
    json j = json::parse(base.to_json());
    for (const auto& [k, v] : cfg.model.items())
      if (k != "preset") {
        if (!j.contains(k) || k == "kind") return invalid_argument("model." + k + ": not a model setting");
        j[k] = v;
      }
    j["h"] = sampler->horizon();
    j["A"] = sampler->action_dim();
    j["F"] = sampler->feature_dim();
    if (sampler->lang_dim() > 0) j["T"] = sampler->lang_dim();
    j["S"] = sampler->state_dim();
    j["n_img"] = 1;
    j["kl_weight"] = cfg.kl_weight;
    ROLD_ASSIGN_OR_RETURN(ModelConfig c, ModelConfig::from_json(j.dump()));
    if (kind == ModelKind::kLpg && sampler->lang_dim() == 0)
      return data_error("the LPG needs instruction embeddings, and no subset of " + cfg.data.shards + " has them");
    ROLD_RETURN_IF_ERROR(c.validate());
    return c;
  }

  StepOptions step_options(size_t p) const {
    StepOptions so = cfg.optim;
    so.total = phases[p].steps;
    so.warmup = std::min<int64_t>(so.warmup, phases[p].steps);
    return so;
  }

  // The model from now on, with its replicas (which take its values at every step).
  void adopt(std::unique_ptr<Model<float>> m) {
    replicas.reset();
    model = std::move(m);
    replicas = std::make_unique<DataParallel>(*model, cfg.threads);
  }

  // A fresh model for phase p (from its initialisation), a fresh optimizer.
  Status begin_phase(size_t p, const std::string& previous_phase_model) {
    phase = p;
    const ModelKind kind = phases[p].kind;
    ROLD_ASSIGN_OR_RETURN(ModelConfig mc, model_config(kind));
    ROLD_ASSIGN_OR_RETURN(auto fresh_model, Model<float>::create(mc, cfg.seed * 1000003 + p));
    adopt(std::move(fresh_model));
    auto& ps = model->params();
    auto report_fresh = [&](const std::string& from, const std::vector<std::string>& fresh) {
      std::string s = std::string("phase ") + model_kind_name(kind) + ": initialised from " + from;
      if (!fresh.empty()) {
        s += "; new parameters:";
        for (const auto& n : fresh) s += " " + n;
      }
      log(s);
    };
    if (kind == ModelKind::kAta && cfg.stage == "finetune") {
      ROLD_ASSIGN_OR_RETURN(std::string path, resolve_model_path(cfg.init_ata));
      ROLD_ASSIGN_OR_RETURN(auto fresh, load_matching(path, ps, ""));
      ROLD_RETURN_IF_ERROR(only_state_token_is_new(path, fresh));
      report_fresh(path, fresh);
    } else if (kind == ModelKind::kLpg) {
      const std::string ata_path = cfg.stage == "finetune" ? previous_phase_model : cfg.init_ata;
      ROLD_ASSIGN_OR_RETURN(std::string path, resolve_model_path(ata_path));
      ROLD_ASSIGN_OR_RETURN(auto ata, load_model(path));
      ROLD_RETURN_IF_ERROR(init_lpg_from_ata(*model, *ata));
      if (cfg.stage == "finetune") {
        ROLD_ASSIGN_OR_RETURN(std::string lp, resolve_model_path(cfg.init_lpg));
        ROLD_ASSIGN_OR_RETURN(auto fresh, load_matching(lp, ps, "autoencoder."));
        ROLD_RETURN_IF_ERROR(only_state_token_is_new(lp, fresh));
        report_fresh(lp + " (autoencoder: " + path + ")", fresh);
      } else {
        log("phase lpg: autoencoder (frozen) from " + path);
      }
    }
    opt = std::make_unique<Optimizer>(ps, step_options(p));
    rng = Rng(cfg.seed * 7919 + 17 * p + 1);
    best_val = std::numeric_limits<double>::infinity();
    last_val = std::numeric_limits<double>::quiet_NaN();
    last_val_step = -1;
    return Status();
  }

  // Workspace of the steps, reused.
  std::vector<float> noise, z, mean, logvar, tt, eps;
  Batch batch;

  // One loss evaluation (train: with backward and dropout) on a batch, its rows split
  // between the replicas; noise from r (drawn here, the same for any thread count).
  double loss_on(const Batch& b, Rng& r, bool training, double* mse, double* kl) {
    const Inputs<float> in = b.inputs();
    const ModelConfig& c = model->config();
    const size_t nz = size_t(b.B) * c.dz;
    noise.resize(nz);
    for (auto& v : noise) v = float(r.normal());
    const bool ata = c.kind == ModelKind::kAta;
    if (!ata) {
      mean.resize(nz);
      logvar.resize(nz);
      z.resize(nz);
      eps.resize(nz);
      tt.resize(b.B);
      for (int i = 0; i < b.B; ++i) tt[i] = float(std::min<uint64_t>(999, uint64_t(r.uniform() * 1000)));
      for (auto& v : eps) v = float(r.normal());
    }
    const auto sums = replicas->run(b.B, r, training, [&](Model<float>& m, int b0, int b1, Rng& rr) {
      const Inputs<float> s = slice_rows(in, c, b0, b1);
      const size_t o = size_t(b0) * c.dz;
      DataParallel::Losses l;
      if (ata) {
        l.loss = m.ata_loss(s, noise.data() + o, training, training, &rr, &l.mse, &l.kl);
        return l;
      }
      // z drawn from the frozen ATA's posterior of this slice's chunks
      m.ata_encode(s, mean.data() + o, logvar.data() + o);
      for (size_t i = o; i < o + size_t(s.B) * c.dz; ++i) z[i] = mean[i] + std::exp(0.5f * logvar[i]) * noise[i];
      l.loss = l.mse = m.lpg_loss(s, z.data() + o, tt.data() + b0, eps.data() + o, training, training, &rr);
      return l;
    });
    if (mse) *mse = sums.mse;
    if (kl) *kl = sums.kl;
    return sums.loss;
  }

  double validate() {
    if (val.empty()) return std::numeric_limits<double>::quiet_NaN();
    double sum = 0;
    int n = 0;
    for (size_t i = 0; i < val.size(); ++i) {
      Rng r(0x76616c ^ (cfg.seed * 31 + i));  // the same noise at every validation
      // ATA: the reconstruction error (the KL term depends on the weight); LPG: the noise loss.
      double mse = 0, kl = 0;
      loss_on(val[i], r, false, &mse, &kl);
      sum += mse * val[i].B;
      n += val[i].B;
    }
    return sum / n;
  }

  void write_metrics(const json& j) {
    if (!metrics) return;
    std::string s = j.dump() + "\n";
    std::fwrite(s.data(), 1, s.size(), metrics);
    std::fflush(metrics);
  }

  void write_status(const std::string& state) {
    const double el = elapsed();
    const int64_t total = total_steps();
    double rate = rates.empty() ? 0 : rates.back();
    double eta = rate > 0 ? double(total - step) * cfg.batch / rate : -1;
    json s = {{"run", cfg.run_dir},
              {"stage", cfg.stage},
              {"phase", phase_name()},
              {"state", state},
              {"step", step},
              {"total_steps", total},
              {"phase_step", step - phase_offset(phase)},
              {"phase_steps", phases[phase].steps},
              {"loss", std::isfinite(last_loss) ? json(last_loss) : json(nullptr)},
              {"val_loss", std::isfinite(last_val) ? json(last_val) : json(nullptr)},
              {"best_val_loss", std::isfinite(best_val) ? json(best_val) : json(nullptr)},
              {"lr", opt ? opt->lr() : 0.0},
              {"samples_per_s", rate},
              {"eta_s", eta},
              {"elapsed_s", el},
              {"last_checkpoint", last_checkpoint},
              {"updated_at", now_iso()}};
    (void)shards::write_file_atomic(cfg.run_dir + "/status.json", s.dump(2) + "\n");
    t_status = std::chrono::steady_clock::now();
  }

  Status save_checkpoint(bool phase_done) {
    const std::string name = step_name(step);
    const std::string tmp = cfg.run_dir + "/.tmp-" + name, final_dir = cfg.run_dir + "/" + name;
    std::error_code ec;
    fs::remove_all(tmp, ec);
    fs::create_directories(tmp, ec);
    if (ec) return io_error("cannot create " + tmp + ": " + ec.message());
    ROLD_RETURN_IF_ERROR(save_model(tmp + "/model.safetensors", *model));
    ROLD_RETURN_IF_ERROR(save_optimizer(tmp + "/optim.safetensors", model->params(), opt->adam(),
                                        cfg.optim.ema_decay > 0 ? &opt->ema() : nullptr));
    json files = json::object();
    for (const char* f : {"model.safetensors", "optim.safetensors"}) {
      ROLD_ASSIGN_OR_RETURN(json e, file_entry(tmp + "/" + f));
      files[f] = e;
    }
    const bool val_now = last_val_step == step;
    json st = {{"step", step},
               {"stage", cfg.stage},
               {"phase", phase_name()},
               {"phase_index", phase},
               {"phase_step", step - phase_offset(phase)},
               {"phase_done", phase_done},
               {"model_kind", model_kind_name(model->config().kind)},
               {"val_loss", val_now && std::isfinite(last_val) ? json(last_val) : json(nullptr)},
               {"best_val_loss", std::isfinite(best_val) ? json(best_val) : json(nullptr)},
               {"train_loss", std::isfinite(last_loss) ? json(last_loss) : json(nullptr)},
               {"rng", rng_to_json(rng)},
               {"sampler", sampler->position().to_json()},
               {"samples_seen", step * cfg.batch},
               {"elapsed_s", elapsed()},
               {"created_at", now_iso()},
               {"fingerprint", fingerprint(cfg)},
               {"files", files}};
    ROLD_RETURN_IF_ERROR(shards::write_file_atomic(tmp + "/state.json", st.dump(2) + "\n"));
    fs::remove_all(final_dir, ec);  // a checkpoint of the same step from an abandoned session
    fs::rename(tmp, final_dir, ec);
    if (ec) return io_error("cannot rename " + tmp + " to " + final_dir + ": " + ec.message());
    ROLD_RETURN_IF_ERROR(shards::fsync_dir(cfg.run_dir));
    if (val_now && std::isfinite(last_val) && last_val <= best_val) {
      best_val = last_val;
      ROLD_RETURN_IF_ERROR(shards::write_file_atomic(cfg.run_dir + "/best-" + phase_name(), name + "\n"));
    }
    ROLD_RETURN_IF_ERROR(shards::write_file_atomic(cfg.run_dir + "/latest", name + "\n"));
    last_checkpoint = final_dir;
    t_ckpt = std::chrono::steady_clock::now();
    prune();
    log("checkpoint " + final_dir + (val_now ? " (val " + std::to_string(last_val) + ")" : ""));
    if (hooks.on_checkpoint) hooks.on_checkpoint(final_dir);
    return Status();
  }

  // Keeps the last K, the best of each phase and the end of each finished phase.
  void prune() {
    auto dirs = step_dirs(cfg.run_dir);
    std::set<std::string> keep;
    for (size_t i = dirs.size() > size_t(cfg.keep) ? dirs.size() - cfg.keep : 0; i < dirs.size(); ++i)
      keep.insert(dirs[i].second);
    for (const auto& p : phases) {
      std::string b = read_pointer(cfg.run_dir + "/best-" + model_kind_name(p.kind));
      if (!b.empty()) keep.insert(cfg.run_dir + "/" + b);
    }
    for (const auto& [s, d] : dirs) {
      if (keep.count(d)) continue;
      auto t = shards::read_file(d + "/state.json");
      json st = t.ok() ? json::parse(t.value(), nullptr, false) : json();
      if (st.is_object() && st.value("phase_done", false)) continue;
      std::error_code ec;
      fs::remove_all(d, ec);
    }
  }

  // Restores everything from a checkpoint; returns false when it ends a phase that has a
  // successor (the caller starts that phase from it).
  Status restore(const CheckpointInfo& info) {
    const json& st = info.state;
    if (st.value("fingerprint", json()) != fingerprint(cfg)) {
      return invalid_argument(
          "the run directory " + cfg.run_dir + " holds a run with another configuration (" + info.dir +
          "); choose a new run directory, or restore the configuration it was started with:\n  then: " +
          st.value("fingerprint", json()).dump() + "\n  now:  " + fingerprint(cfg).dump());
    }
    phase = st.value("phase_index", 0);
    if (phase >= phases.size()) return data_error(info.dir + "/state.json: phase_index out of range");
    step = info.step;
    ROLD_ASSIGN_OR_RETURN(auto loaded, load_model(info.dir + "/model.safetensors"));
    adopt(std::move(loaded));
    opt = std::make_unique<Optimizer>(model->params(), step_options(phase));
    ROLD_RETURN_IF_ERROR(load_optimizer(info.dir + "/optim.safetensors", model->params(), &opt->adam(),
                                        cfg.optim.ema_decay > 0 ? &opt->ema() : nullptr));
    ROLD_RETURN_IF_ERROR(rng_from_json(st.value("rng", json()), &rng).at_file(info.dir + "/state.json"));
    ROLD_ASSIGN_OR_RETURN(auto pos, SamplerPosition::from_json(st.value("sampler", json())));
    ROLD_RETURN_IF_ERROR(sampler->seek(pos));
    auto number = [&](const char* k, double otherwise) {
      return st.contains(k) && st[k].is_number() ? st[k].get<double>() : otherwise;
    };
    const double nan = std::numeric_limits<double>::quiet_NaN();
    best_val = number("best_val_loss", std::numeric_limits<double>::infinity());
    last_val = number("val_loss", nan);
    last_val_step = std::isfinite(last_val) ? step : -1;
    last_loss = number("train_loss", nan);
    elapsed_before = st.value("elapsed_s", 0.0);
    last_checkpoint = info.dir;
    return Status();
  }

  // metrics.jsonl keeps only the lines up to the checkpoint's step (a resumed run rewrites
  // what followed, identically).
  Status open_metrics(int64_t upto) {
    const std::string p = cfg.run_dir + "/metrics.jsonl";
    std::string kept;
    if (upto >= 0) {
      std::ifstream in(p);
      std::string line;
      while (std::getline(in, line)) {
        json j = json::parse(line, nullptr, false);
        if (j.is_object() && j.value("step", int64_t(-1)) <= upto) kept += line + "\n";
      }
    }
    ROLD_RETURN_IF_ERROR(shards::write_file_atomic(p, kept));
    metrics = std::fopen(p.c_str(), "ab");
    if (!metrics) return io_error("cannot open " + p);
    return Status();
  }

  Result<RunResult> run() {
    phases = cfg.phases();
    std::error_code ec;
    fs::create_directories(cfg.run_dir, ec);
    if (ec) return io_error("cannot create " + cfg.run_dir + ": " + ec.message());
    for (const auto& e : fs::directory_iterator(cfg.run_dir, ec))
      if (e.path().filename().string().rfind(".tmp-", 0) == 0) fs::remove_all(e.path(), ec);
    set_compute_threads(1);  // the threads run data-parallel replicas (DataParallel)
    ROLD_ASSIGN_OR_RETURN(sampler, WindowSampler::open(cfg.data));
    ROLD_ASSIGN_OR_RETURN(val, sampler->validation(cfg.batch, cfg.val_windows));
    std::vector<std::string> messages;
    auto found = find_checkpoint(cfg.run_dir, &messages);
    for (const auto& m : messages) log(m);
    result.messages = messages;
    int64_t resumed_at = -1;
    if (found.ok()) {
      ROLD_RETURN_IF_ERROR(restore(found.value()));
      result.resumed = true;
      result.resumed_from = found.value().dir;
      resumed_at = step;
      log("resuming from " + found.value().dir + " (step " + std::to_string(step) + ", phase " + phase_name() + ")");
      if (found.value().state.value("phase_done", false)) {
        if (phase + 1 >= phases.size()) {
          log("the run is already complete");
          result.finished = true;
        } else {
          ROLD_RETURN_IF_ERROR(begin_phase(phase + 1, found.value().dir));
        }
      }
    } else if (found.status().code() != StatusCode::kNotFound) {
      return found.status();
    } else if (!messages.empty()) {
      // Checkpoints exist but none passes its checks: starting over would overwrite them.
      std::string m = cfg.run_dir + " holds checkpoints, and none is usable:";
      for (const auto& x : messages) m += "\n  " + x;
      return data_error(m + "\nmove them away or choose another run directory");
    } else {
      ROLD_RETURN_IF_ERROR(begin_phase(0, ""));
    }
    // Written only now: a refused resume must leave the existing run's files as they were.
    json desc = {{"config", cfg.to_json()}, {"data", sampler->describe()}, {"phases", json::array()}};
    for (const auto& p : phases) desc["phases"].push_back({{"kind", model_kind_name(p.kind)}, {"steps", p.steps}});
    ROLD_RETURN_IF_ERROR(shards::write_file_atomic(cfg.run_dir + "/run.json", desc.dump(2) + "\n"));
    ROLD_RETURN_IF_ERROR(open_metrics(resumed_at));
    if (!result.finished) ROLD_RETURN_IF_ERROR(loop());
    if (metrics) std::fclose(metrics);
    metrics = nullptr;
    result.step = step;
    result.last_checkpoint = last_checkpoint;
    result.best_val_loss = best_val;
    result.last_val_loss = last_val;
    result.last_train_loss = last_loss;
    result.seconds = elapsed();
    if (!rates.empty()) {
      std::vector<double> r = rates;
      std::nth_element(r.begin(), r.begin() + r.size() / 2, r.end());
      result.samples_per_s = r[r.size() / 2];
    }
    write_status(result.finished ? "finished" : "stopped");
    return result;
  }

  Status loop() {
    auto t_log = std::chrono::steady_clock::now();
    int64_t steps_since_log = 0;
    for (;;) {
      const int64_t phase_end = phase_offset(phase + 1);
      while (step < phase_end) {
        if (hooks.stop && hooks.stop->load()) {
          log("stop requested at step " + std::to_string(step) + ": writing a checkpoint");
          ROLD_RETURN_IF_ERROR(save_checkpoint(false));
          return Status();
        }
        ROLD_RETURN_IF_ERROR(sampler->next(cfg.batch, &batch));
        model->params().zero_grad();
        double mse = 0, kl = 0;
        const double lr = opt->lr();
        last_loss = loss_on(batch, rng, true, &mse, &kl);
        const double gnorm = opt->step(model->params());
        if (!std::isfinite(last_loss))
          return data_error("the loss became " + std::to_string(last_loss) + " at step " + std::to_string(step + 1) +
                            " (phase " + phase_name() + "); the last checkpoint is " + last_checkpoint);
        ++step;
        ++steps_since_log;
        if (step % cfg.log_every == 0) {
          auto now = std::chrono::steady_clock::now();
          double dt = std::chrono::duration<double>(now - t_log).count();
          if (dt > 0) rates.push_back(double(steps_since_log) * cfg.batch / dt);
          t_log = now;
          steps_since_log = 0;
          json m = {{"step", step}, {"phase", phase_name()}, {"loss", last_loss}, {"lr", lr}, {"grad_norm", gnorm}};
          if (phases[phase].kind == ModelKind::kAta) {
            m["mse"] = mse;
            m["kl"] = kl;
          }
          write_metrics(m);
        }
        const bool end = step == phase_end;
        if (step % cfg.validate_every == 0 || end) {
          last_val = validate();
          last_val_step = step;
          if (std::isfinite(last_val)) write_metrics({{"step", step}, {"phase", phase_name()}, {"val_loss", last_val}});
          log("step " + std::to_string(step) + "/" + std::to_string(total_steps()) + " " + phase_name() + " loss " +
              std::to_string(last_loss) + " val " + std::to_string(last_val) +
              (rates.empty() ? "" : " (" + std::to_string(int(rates.back())) + " samples/s)"));
        }
        const double since_ckpt = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_ckpt).count();
        const bool stop_here = cfg.stop_after >= 0 && step >= cfg.stop_after;
        if (end || step % cfg.checkpoint_every == 0 || since_ckpt > cfg.checkpoint_minutes * 60 || stop_here)
          ROLD_RETURN_IF_ERROR(save_checkpoint(end));
        if (std::chrono::duration<double>(std::chrono::steady_clock::now() - t_status).count() >= cfg.status_seconds)
          write_status("running");
        if (stop_here && !end) {
          log("stop_after " + std::to_string(cfg.stop_after) + " reached");
          return Status();
        }
        if (stop_here && end && phase + 1 < phases.size()) return Status();
      }
      if (phase + 1 >= phases.size()) {
        result.finished = true;
        return Status();
      }
      ROLD_RETURN_IF_ERROR(begin_phase(phase + 1, last_checkpoint));
    }
  }
};

}  // namespace

Result<RunResult> run_training(const RunConfig& cfg, const RunHooks& hooks) {
  ROLD_RETURN_IF_ERROR(cfg.validate());
  Trainer t{cfg, hooks};
  return t.run();
}

}  // namespace rold::trainer
