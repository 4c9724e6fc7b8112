// RunConfig (run.h): the YAML configuration with every problem named by its key, the
// checks, the JSON of run.json and the fingerprint a resume must match.
#include "rold/trainer/run.h"

#include <cstdlib>
#include <set>
#include <stdexcept>
#include <type_traits>

#include <yaml-cpp/yaml.h>

#include "rold/shards/file_io.h"

namespace rold::trainer {
using nlohmann::json;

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

json RunConfig::fingerprint() const {
  json j = to_json();
  j.erase("run");
  j.erase("threads");
  j["train"].erase("steps");
  j["train"].erase("log_every");
  j.erase("checkpoint");
  j.erase("status");
  return j;
}

}  // namespace rold::trainer
