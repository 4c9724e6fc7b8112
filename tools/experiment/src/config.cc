// The experiment's methods, configuration and selection (experiment.h).
#include <algorithm>
#include <cstdlib>

#include "rold/experiment/experiment.h"
#include "rold/shards/file_io.h"
#include "rold/shards/json_fields.h"
#include "rold/sim/robomimic.h"
#include "rold/trainer/encoder_train.h"

namespace rold::experiment {
using nlohmann::json;

const std::vector<MethodSpec>& known_methods() {
  using trainer::ModelKind;
  static const std::vector<MethodSpec> m = {
      {"rold", "rold", "finetune", true, json::object(), ModelKind::kLpg, "RoLD"},
      {"rold_scratch", "rold", "finetune", false, json::object(), ModelKind::kLpg, "RoLD w/o pre-training"},
      {"rold_regress", "rold_regress", "finetune", true, json::object(), ModelKind::kLpgRegress,
       "RoLD, non-diffusion LPG"},
      {"rold_task_aware",
       "rold_task_aware",
       "finetune",
       true,
       {{"task_aware", true}},
       ModelKind::kLpg,
       "RoLD, task-aware ATA"},
      {"rold_obs_agnostic",
       "rold_obs_agnostic",
       "finetune",
       true,
       {{"obs_agnostic", true}},
       ModelKind::kLpg,
       "RoLD, obs-agnostic ATA"},
      {"dp", "dp", "dp", true, json::object(), ModelKind::kLpg, "DP"},
      {"dp_scratch", "dp", "dp", false, json::object(), ModelKind::kLpg, "DP w/o pre-training"},
      {"act", "act", "act", true, json::object(), ModelKind::kLpg, "ACT"},
      {"act_scratch", "act", "act", false, json::object(), ModelKind::kLpg, "ACT w/o pre-training"},
      {"lisa", "lisa", "lisa", true, json::object(), ModelKind::kLpg, "LISA-like"},
      {"lisa_scratch", "lisa", "lisa", false, json::object(), ModelKind::kLpg, "LISA-like w/o pre-training"},
  };
  return m;
}

Result<MethodSpec> find_method(const std::string& name) {
  std::string names;
  for (const auto& m : known_methods()) {
    if (m.name == name) return m;
    names += (names.empty() ? "" : ", ") + m.name;
  }
  return invalid_argument("unknown method '" + name + "' (known: " + names + ")");
}

namespace {

constexpr auto kStrict = shards::JsonFields::Unknown::kProblem;

void read_train(shards::JsonFields& f, const char* key, TrainSettings* t, std::vector<shards::FieldProblem>* p) {
  if (const json* j = f.sub(key)) {
    shards::JsonFields g(*j, key, p, kStrict);
    g.get("steps", &t->steps);
    g.get("ata_steps", &t->ata_steps);
    g.get("batch", &t->batch);
    g.get("peak_lr", &t->peak_lr);
    g.get("warmup", &t->warmup);
    g.get("ema_decay", &t->ema_decay);
    g.get("scale_latents", &t->scale_latents);
    g.get("lpg_latent", &t->lpg_latent);
    g.get("prediction", &t->prediction);
  }
}

}  // namespace

Result<ExperimentConfig> ExperimentConfig::from_yaml_text(const std::string& text, const std::string& name) {
  ROLD_ASSIGN_OR_RETURN(json root, trainer::yaml_to_json(text, name));
  ExperimentConfig c;
  c.source = root;
  std::vector<shards::FieldProblem> problems;
  {
    shards::JsonFields f(root, "", &problems, kStrict);
    f.get("name", &c.name);
    f.get("methods", &c.methods);
    f.get("tasks", &c.tasks);
    f.get("data", &c.data);
    f.get("seeds", &c.seeds);
    f.get("threads", &c.threads);
    f.get("preset", &c.preset);
    f.get("horizon", &c.horizon);
    f.get("corpus_preset", &c.corpus_preset);
    f.get("demos_ph", &c.demos_ph);
    f.get("demos_mh", &c.demos_mh);
    f.get("multi_task", &c.multi_task);
    f.get("all_views", &c.all_views);
    f.get("image_shift", &c.image_shift);
    f.get("equal_parameters", &c.equal_parameters);
    f.get("registry", &c.registry);
    read_train(f, "pretrain", &c.pretrain, &problems);
    read_train(f, "finetune", &c.finetune, &problems);
    if (const json* e = f.sub("speed")) {
      shards::JsonFields g(*e, "speed", &problems, kStrict);
      g.get("task", &c.speed.task);
      g.get("data", &c.speed.data);
      g.get("episodes", &c.speed.episodes);
      g.get("samplers", &c.speed.samplers);
    }
    if (const json* e = f.sub("image_encoder")) {
      shards::JsonFields g(*e, "image_encoder", &problems, kStrict);
      g.get("objective", &c.image_encoder.objective);
      g.get("steps", &c.image_encoder.steps);
      g.get("batch", &c.image_encoder.batch);
      g.get("lr", &c.image_encoder.lr);
    }
    if (const json* e = f.sub("horizon_study")) {
      shards::JsonFields g(*e, "horizon_study", &problems, kStrict);
      g.get("horizons", &c.horizon_study.horizons);
      g.get("method", &c.horizon_study.method);
      g.get("tasks", &c.horizon_study.tasks);
      g.get("data", &c.horizon_study.data);
      g.get("windows", &c.horizon_study.windows);
    }
    if (const json* e = f.sub("eval")) {
      shards::JsonFields g(*e, "eval", &problems, kStrict);
      g.get("episodes", &c.eval.episodes);
      g.get("max_steps", &c.eval.max_steps);
      g.get("seed", &c.eval.seed);
      g.get("sampler", &c.eval.sampler);
      g.get("steps", &c.eval.steps);
      g.get("execute", &c.eval.execute);
    }
  }
  auto bad = [&](const std::string& key, const std::string& what) { problems.push_back({key, what}); };
  if (c.methods.empty()) bad("methods", "at least one method is needed");
  for (const auto& m : c.methods)
    if (auto s = find_method(m); !s.ok()) bad("methods", s.status().message());
  const auto& known = sim::downstream_tasks();
  if (c.tasks.empty()) bad("tasks", "at least one downstream task is needed");
  for (const auto& t : c.tasks)
    if (std::find(known.begin(), known.end(), t) == known.end()) bad("tasks", "unknown downstream task '" + t + "'");
  if (c.data.empty()) bad("data", "ph, mh or both");
  for (const auto& d : c.data)
    if (d != "ph" && d != "mh") bad("data", "expected ph or mh, got '" + d + "'");
  if (c.seeds.empty()) bad("seeds", "at least one seed is needed");
  if (c.threads < 1) bad("threads", "must be >= 1");
  if (c.demos_ph < 1 || c.demos_mh < 1) bad("demos_ph", "demonstration counts must be >= 1");
  if (c.eval.episodes < 1) bad("eval.episodes", "must be >= 1");
  if (!c.speed.task.empty()) {
    if (std::find(c.tasks.begin(), c.tasks.end(), c.speed.task) == c.tasks.end())
      bad("speed.task", "'" + c.speed.task + "' is not one of the configured tasks");
    if (std::find(c.data.begin(), c.data.end(), c.speed.data) == c.data.end())
      bad("speed.data", "'" + c.speed.data + "' is not one of the configured qualities");
    for (const auto& m : {"rold", "dp"})
      if (std::find(c.methods.begin(), c.methods.end(), m) == c.methods.end())
        bad("speed", std::string("the speed study compares rold and dp: '") + m + "' is not among the methods");
    for (const auto& sp : c.speed.samplers)
      if (auto r = parse_sampler_spec(sp); !r.ok()) bad("speed.samplers", r.status().message());
    if (c.speed.episodes < 1) bad("speed.episodes", "must be >= 1");
  }
  if (HorizonSettings& h = c.horizon_study; !h.horizons.empty()) {
    if (h.tasks.empty()) h.tasks = c.tasks;
    for (int v : h.horizons)
      if (v < 2 || v > 64) bad("horizon_study.horizons", "expected h in [2, 64], got " + std::to_string(v));
    if (auto m = find_method(h.method); !m.ok())
      bad("horizon_study.method", m.status().message());
    else if (m->stage != "finetune")
      bad("horizon_study.method", "'" + h.method + "' has no action autoencoder to draw latents from (rold and its "
                                  "ATA ablations have one)");
    for (const auto& t : h.tasks)
      if (std::find(c.tasks.begin(), c.tasks.end(), t) == c.tasks.end())
        bad("horizon_study.tasks", "'" + t + "' is not one of the configured tasks");
    if (std::find(c.data.begin(), c.data.end(), h.data) == c.data.end())
      bad("horizon_study.data", "'" + h.data + "' is not one of the configured qualities");
    if (h.windows < 100) bad("horizon_study.windows", "a t-SNE of fewer than 100 latents says little");
  }
  if (c.eval.max_steps < 1) bad("eval.max_steps", "must be >= 1");
  if (!trainer::parse_encoder_objective(c.image_encoder.objective).ok())
    bad("image_encoder.objective", "expected autoencoder or tcn, got '" + c.image_encoder.objective + "'");
  if (c.image_encoder.steps < 0 || c.image_encoder.batch < 2 || !(c.image_encoder.lr > 0))
    bad("image_encoder", "steps must be >= 0, batch >= 2 and lr > 0");
  for (const TrainSettings* t : {&c.pretrain, &c.finetune}) {
    if (t->steps < 1 || t->batch < 1 || !(t->peak_lr > 0))
      bad("pretrain/finetune", "steps, batch and peak_lr must be > 0");
    if (!(t->ema_decay >= 0 && t->ema_decay < 1)) bad("pretrain/finetune", "ema_decay must be in [0, 1)");
    if (auto on_mean = trainer::parse_lpg_latent(t->lpg_latent); !on_mean.ok())
      bad("pretrain/finetune", "lpg_latent: " + on_mean.status().message());
    if (auto p = trainer::parse_prediction(t->prediction); !p.ok())
      bad("pretrain/finetune", "prediction: " + p.status().message());
  }
  if (c.pretrain.prediction != c.finetune.prediction)  // a fine-tuning starts from the pre-trained denoiser
    bad("finetune.prediction", "must be pretrain's ('" + c.pretrain.prediction + "'), got '" + c.finetune.prediction + "'");
  if (!problems.empty()) {
    std::string m = name + ": " + std::to_string(problems.size()) + " problem(s):";
    for (const auto& p : problems) m += "\n  " + p.to_string();
    return invalid_argument(m);
  }
  if (c.name.empty()) c.name = "experiment";
  return c;
}

Result<ExperimentConfig> ExperimentConfig::from_yaml(const std::string& path) {
  ROLD_ASSIGN_OR_RETURN(std::string text, shards::read_file(path));
  return from_yaml_text(text, path);
}

Result<std::pair<trainer::Sampler, int>> parse_sampler_spec(const std::string& spec) {
  const size_t dash = spec.find('-');
  ROLD_ASSIGN_OR_RETURN(trainer::Sampler s, trainer::parse_sampler(spec.substr(0, dash)));
  int steps = s == trainer::Sampler::kDdpm ? 1000 : 50;
  if (dash != std::string::npos) {
    char* end = nullptr;
    const long v = std::strtol(spec.c_str() + dash + 1, &end, 10);
    if (*end || v < 1 || v > 1000 || s == trainer::Sampler::kDdpm || s == trainer::Sampler::kOde)
      return invalid_argument("sampler '" + spec + "': expected ddpm, ode, ddim-<steps> or dpm2m-<steps>");
    steps = static_cast<int>(v);
  }
  return std::pair{s, steps};
}

Result<Selection> parse_selection(const std::string& text, const ExperimentConfig& cfg) {
  Selection s;
  if (text.empty()) return s;
  std::vector<std::string> parts;
  size_t a = 0;
  for (;;) {
    const size_t b = text.find(':', a);
    parts.push_back(text.substr(a, b == std::string::npos ? std::string::npos : b - a));
    if (b == std::string::npos) break;
    a = b + 1;
  }
  if (parts.size() > 3) return invalid_argument("--only " + text + ": expected METHOD[:TASK[:DATA]]");
  s.method = parts[0];
  if (parts.size() > 1) s.task = parts[1];
  if (parts.size() > 2) s.data = parts[2];
  auto in = [](const std::vector<std::string>& v, const std::string& x) {
    return x.empty() || std::find(v.begin(), v.end(), x) != v.end();
  };
  if (!in(cfg.methods, s.method))
    return invalid_argument("--only: method '" + s.method + "' is not in the configuration");
  if (!in(cfg.tasks, s.task)) return invalid_argument("--only: task '" + s.task + "' is not in the configuration");
  if (!in(cfg.data, s.data)) return invalid_argument("--only: data '" + s.data + "' is not in the configuration");
  return s;
}

}  // namespace rold::experiment
