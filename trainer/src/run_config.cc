// RunConfig (run.h): the YAML configuration with every problem named by its key, the
// checks, the JSON of run.json and the fingerprint a resume must match.
#include "rold/trainer/run.h"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <set>
#include <stdexcept>
#include <type_traits>

#include <yaml-cpp/yaml.h>

#include "rold/shards/file_io.h"
#include "rold/shards/json_fields.h"
#include "rold/shards/utf8.h"
#include "rold/shards/yaml_tree.h"

namespace rold::trainer {
using nlohmann::json;

namespace {

// A misspelt option must not be silently ignored.
constexpr auto kStrict = shards::JsonFields::Unknown::kProblem;

json node_to_json(const YAML::Node& n) {
  switch (n.Type()) {
    case YAML::NodeType::Map: {
      json j = json::object();
      for (const auto& kv : n) j[kv.first.as<std::string>()] = node_to_json(kv.second);
      return j;
    }
    case YAML::NodeType::Sequence: {
      json j = json::array();
      for (const auto& v : n) j.push_back(node_to_json(v));
      return j;
    }
    case YAML::NodeType::Scalar: {
      const std::string s = n.Scalar();
      if (n.Tag() == "!") return s;  // quoted
      if (s == "true" || s == "True") return true;
      if (s == "false" || s == "False") return false;
      if (s == "null" || s == "~") return nullptr;
      // An integer out of range, and nan, inf or 1e999, stay text (so reading the key as a
      // number is an error naming it): clamped, or written to run.json as null, they would
      // change the run silently.
      char* end = nullptr;
      errno = 0;
      long long i = std::strtoll(s.c_str(), &end, 10);
      if (!s.empty() && *end == 0 && errno == 0) return i;
      double d = std::strtod(s.c_str(), &end);
      if (!s.empty() && *end == 0 && std::isfinite(d)) return d;
      return s;
    }
    default:
      return nullptr;
  }
}

}  // namespace

Result<json> yaml_to_json(const std::string& text, const std::string& name) {
  // The JSON is written back (run.json, the resume fingerprint) and must be UTF-8.
  if (const size_t bad = shards::utf8_invalid_at(text); bad != std::string::npos)
    return invalid_argument(name + ": not UTF-8 text (byte " + std::to_string(bad) + ")");
  try {
    const YAML::Node root = YAML::Load(text);
    if (Status t = shards::check_yaml_tree(root); !t.ok()) return invalid_argument(name + ": " + t.message());
    return node_to_json(root);
  } catch (const YAML::Exception& e) {
    return invalid_argument(name + ": YAML error: " + e.what());
  }
}

json shard_roots_json(const std::vector<std::string>& roots) {
  return roots.size() == 1 ? json(roots.front()) : json(roots);
}

Result<bool> parse_lpg_latent(const std::string& name) {
  if (name == "sample" || name == "mean") return name == "mean";
  return invalid_argument("expected sample or mean, got '" + name + "'");
}

Result<RunConfig> RunConfig::from_yaml_text(const std::string& text, const std::string& name) {
  ROLD_ASSIGN_OR_RETURN(json root, yaml_to_json(text, name));
  RunConfig c;
  std::vector<shards::FieldProblem> problems;
  {
    shards::JsonFields f(root, "", &problems, kStrict);
    f.get("run", &c.run_dir);
    f.get("stage", &c.stage);
    std::string lpg_kind = model_kind_name(c.lpg_kind);
    f.get("lpg_kind", &lpg_kind);
    if (auto k = parse_model_kind(lpg_kind); !k.ok() || !is_lpg(k.value()))
      problems.push_back({"lpg_kind", "expected lpg or lpg_regress, got '" + lpg_kind + "'"});
    else
      c.lpg_kind = k.value();
    f.get("seed", &c.seed);
    f.get("threads", &c.threads);
    if (const json* d = f.sub("data")) {
      shards::JsonFields g(*d, "data", &problems, kStrict);
      if (const json* s = g.sub("shards")) {  // a root, or a list of roots
        if (s->is_string()) {
          c.data.shards = {s->get<std::string>()};
        } else {
          std::vector<std::string> roots;
          bool ok = s->is_array() && !s->empty();
          for (const json& r : ok ? *s : json::array()) {
            ok = ok && r.is_string() && !r.get<std::string>().empty();
            if (ok) roots.push_back(r.get<std::string>());
          }
          if (ok)
            c.data.shards = std::move(roots);
          else
            g.fail("shards", "expected a shard set root or a non-empty list of roots, got " + s->dump());
        }
      }
      g.get("horizon", &c.data.horizon);
      g.get("subsets", &c.data.subsets);
      g.get("weights", &c.data.weights);
      g.get("val_fraction", &c.data.val_fraction);
      g.get("use_state", &c.data.use_state);
      g.get("all_views", &c.data.all_views);
      g.get("image_shift", &c.data.image_shift);
      g.get("block_episodes", &c.data.block_episodes);
      g.get("windows_per_episode", &c.data.windows_per_episode);
    }
    if (const json* m = f.sub("model")) {
      if (!m->is_object())
        problems.push_back({"model", "expected a mapping"});
      else
        c.model = *m;
    }
    if (const json* i = f.sub("init")) {
      shards::JsonFields g(*i, "init", &problems, kStrict);
      g.get("ata", &c.init_ata);
      g.get("lpg", &c.init_lpg);
      g.get("model", &c.init_model);
    }
    if (const json* t = f.sub("train")) {
      shards::JsonFields g(*t, "train", &problems, kStrict);
      g.get("batch", &c.batch);
      g.get("steps", &c.steps);
      g.get("finetune_ata_steps", &c.finetune_ata_steps);
      g.get("scale_latents", &c.scale_latents);
      std::string lpg_latent = "sample";
      g.get("lpg_latent", &lpg_latent);
      if (auto on_mean = parse_lpg_latent(lpg_latent); on_mean.ok())
        c.lpg_on_mean = *on_mean;
      else
        problems.push_back({"train.lpg_latent", on_mean.status().message()});
      g.get("log_every", &c.log_every);
      g.get("stop_after", &c.stop_after);
    }
    if (const json* o = f.sub("optim")) {
      shards::JsonFields g(*o, "optim", &problems, kStrict);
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
      shards::JsonFields g(*v, "validation", &problems, kStrict);
      g.get("every", &c.validate_every);
      g.get("windows", &c.val_windows);
    }
    if (const json* k = f.sub("checkpoint")) {
      shards::JsonFields g(*k, "checkpoint", &problems, kStrict);
      g.get("every_steps", &c.checkpoint_every);
      g.get("every_minutes", &c.checkpoint_minutes);
      g.get("keep", &c.keep);
    }
    if (const json* s = f.sub("status")) {
      shards::JsonFields g(*s, "status", &problems, kStrict);
      g.get("every_seconds", &c.status_seconds);
    }
  }
  if (!problems.empty()) {
    std::string m = name + ": " + std::to_string(problems.size()) + " problem(s):";
    for (const auto& p : problems) m += "\n  " + p.to_string();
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
    return {{ModelKind::kAta, finetune_ata_steps < 0 ? steps : finetune_ata_steps}, {lpg_kind, steps}};
  // the stage is its one phase
  if (stage == "lpg") return {{lpg_kind, steps}};
  if (stage == "dp") return {{ModelKind::kDp, steps}};
  if (stage == "act") return {{ModelKind::kAct, steps}};
  if (stage == "lisa") return {{ModelKind::kLisa, steps}};
  return {{ModelKind::kAta, steps}};
}

Status RunConfig::validate() const {
  if (run_dir.empty()) return invalid_argument("run: the run directory is required");
  if (data.shards.empty() || std::find(data.shards.begin(), data.shards.end(), "") != data.shards.end())
    return invalid_argument("data.shards: the shard set is required");
  const bool baseline = stage == "dp" || stage == "act" || stage == "lisa";  // one phase, init.model
  if (stage != "ata" && stage != "lpg" && stage != "finetune" && !baseline)
    return invalid_argument("stage: '" + stage + "' is not ata, lpg, finetune, dp, act or lisa");
  if (stage == "lpg" && (init_ata.empty() || init_ata == kInitNone))
    return invalid_argument("init.ata: stage lpg needs the pre-trained ATA");
  if (stage == "finetune" && (init_ata.empty() || init_lpg.empty()))
    return invalid_argument(
        "init.ata and init.lpg: stage finetune needs the pre-trained ATA and LPG (or 'none' for both: random "
        "initialisation, no pre-training)");
  if (stage == "finetune" && (init_ata == kInitNone) != (init_lpg == kInitNone))
    return invalid_argument("init.ata and init.lpg: 'none' is for both or neither");
  if (!init_model.empty() && !baseline)
    return invalid_argument(
        "init.model: only for stages dp, act and lisa (the ATA and LPG take init.ata and init.lpg)");
  if (baseline && (!init_ata.empty() || !init_lpg.empty()))
    return invalid_argument("init.ata, init.lpg: not used by stage " + stage);
  if (batch <= 0) return invalid_argument("train.batch must be > 0");
  if (steps <= 0) return invalid_argument("train.steps must be > 0");
  if (stage == "finetune" && finetune_ata_steps == 0)
    return invalid_argument("train.finetune_ata_steps must be > 0 or -1");
  if (data.horizon <= 0) return invalid_argument("data.horizon must be > 0");
  if (data.image_shift < 0) return invalid_argument("data.image_shift must be >= 0 (0: off)");
  if (!(optim.peak_lr > 0)) return invalid_argument("optim.peak_lr must be > 0");
  if (optim.warmup < 0) return invalid_argument("optim.warmup must be >= 0");
  if (log_every <= 0 || validate_every <= 0 || checkpoint_every <= 0)
    return invalid_argument("log_every, validation.every and checkpoint.every_steps must be > 0");
  if (keep < 1) return invalid_argument("checkpoint.keep must be >= 1");
  if (threads < 1) return invalid_argument("threads must be >= 1");
  if (val_windows < 0) return invalid_argument("validation.windows must be >= 0");
  if (!(data.val_fraction >= 0 && data.val_fraction <= 1)) return invalid_argument("data.val_fraction must be in [0, 1]");
  for (const PhaseConfig& p : phases()) ROLD_RETURN_IF_ERROR(model_base(p.kind).status());
  return Status();
}

Result<ModelConfig> RunConfig::model_base(ModelKind kind) const {
  const json* preset = model.contains("preset") ? &model["preset"] : nullptr;
  if (preset && !preset->is_string()) return invalid_argument("model.preset: expected a string");
  auto base = ModelConfig::preset_config(preset ? preset->get<std::string>() : "tiny", kind);
  if (!base.ok()) return invalid_argument("model.preset: " + base.status().message());
  json j = json::parse(base->to_json());
  for (const auto& [k, v] : model.items())
    if (k != "preset") {
      // prediction is in the JSON of lpg and dp configs only (ModelConfig::to_json)
      if ((!j.contains(k) && k != "prediction") || k == "kind")
        return invalid_argument("model." + k + ": not a model setting");
      j[k] = v;
    }
  auto c = ModelConfig::from_json(j.dump());
  if (!c.ok()) return invalid_argument("model: " + c.status().message());
  return c;
}

json RunConfig::to_json() const {
  json d = {{"shards", shard_roots_json(data.shards)},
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
  // Keys a run of the first stages (ata, lpg, finetune) did not have are written only when
  // set, so that such a run's fingerprint stays what it was.
  if (data.all_views) d["all_views"] = true;
  if (data.image_shift != 0) d["image_shift"] = data.image_shift;
  json init = {{"ata", init_ata}, {"lpg", init_lpg}};
  if (!init_model.empty()) init["model"] = init_model;
  json train = {{"batch", batch}, {"steps", steps}, {"finetune_ata_steps", finetune_ata_steps}, {"log_every", log_every}};
  if (scale_latents) train["scale_latents"] = true;
  if (lpg_on_mean) train["lpg_latent"] = "mean";
  json j = {
      {"run", run_dir},
      {"stage", stage},
      {"seed", seed},
      {"threads", threads},
      {"data", d},
      {"model", model},
      {"init", init},
      {"train", train},
      {"optim", o},
      {"validation", {{"every", validate_every}, {"windows", val_windows}}},
      {"checkpoint", {{"every_steps", checkpoint_every}, {"every_minutes", checkpoint_minutes}, {"keep", keep}}},
      {"status", {{"every_seconds", status_seconds}}}};
  if (lpg_kind != ModelKind::kLpg) j["lpg_kind"] = model_kind_name(lpg_kind);
  return j;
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
