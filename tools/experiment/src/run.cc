// The experiment runner (experiment.h): data, pre-training, fine-tuning and evaluation of
// every selected cell, each step resumable, and the results of every matching cell.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <map>
#include <numeric>
#include <set>

#include "rold/eval/eval.h"
#include "rold/experiment/experiment.h"
#include "rold/ingest/pipeline.h"
#include "rold/ingest/registry.h"
#include "rold/shards/file_io.h"
#include "rold/shards/hash.h"
#include "rold/shards/safetensors.h"
#include "rold/sim/corpus.h"
#include "rold/sim/robomimic.h"
#include "rold/trainer/checkpoint_dir.h"
#include "rold/trainer/encoder_train.h"
#include "rold/tsne/plot.h"

namespace rold::experiment {
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

std::string hash8(const json& j) {
  return shards::hex64(shards::fnv1a64(j.dump())).substr(0, 8);
}

// One training run of the plan; its directory name carries the hash of everything it
// depends on (its configuration, the data and the code), so a changed input is a new run.
struct PlannedRun {
  std::string label;  // for logs: "pretrain ata", "finetune rold ph seed 1"
  trainer::RunConfig config;
};

struct PlannedCell {
  MethodSpec method;
  std::string task, data, subset;
  uint64_t seed = 0;
  int horizon = 16;
  bool table = true;  // a cell of Table 1; false: of the horizon study alone
  std::vector<size_t> runs;  // indices into Plan::runs, in training order; the last is the policy
  std::string fingerprint, file;
};

struct Plan {
  std::vector<PlannedRun> runs;
  std::vector<PlannedCell> cells;
};

// The downstream subset of a task and quality in the registry: robomimic layout, the
// task's file, proprioception only.
Result<std::string> subset_for(const ingest::Registry& reg, const std::string& task, const std::string& data) {
  const std::string file = task + "/" + data + "/image.hdf5";
  for (const auto& s : reg.subsets) {
    if (s.format != "robomimic" || s.dataset != file) continue;
    bool privileged = false;
    for (const auto& k : s.state_keys) privileged |= k == "obs/object";
    if (!privileged) return s.name;
  }
  return invalid_argument("the downstream registry has no subset of " + file + " without privileged state");
}

trainer::RunConfig base_run(const ExperimentConfig& cfg, const TrainSettings& t, uint64_t seed, int horizon) {
  trainer::RunConfig c;
  c.seed = seed;
  c.threads = cfg.threads;
  c.data.horizon = horizon;
  c.data.val_fraction = 0.05;
  c.data.block_episodes = 32;
  c.data.windows_per_episode = 8;
  c.model = {{"preset", cfg.preset}, {"dropout", 0.1}};
  if (t.prediction != trainer::kPredictionNames[0]) c.model["prediction"] = t.prediction;
  c.batch = t.batch;
  c.steps = t.steps;
  c.scale_latents = t.scale_latents;
  c.lpg_on_mean = trainer::parse_lpg_latent(t.lpg_latent).value();  // checked by the config reader
  c.optim.peak_lr = t.peak_lr;
  c.optim.warmup = t.warmup;
  c.optim.ema_decay = t.ema_decay;
  c.optim.clip_norm = 1.0;
  c.kl_weight = 0.01;
  c.log_every = 10;
  c.validate_every = std::max<int64_t>(1, t.steps / 4);
  c.val_windows = 256;
  c.checkpoint_every = 250;
  c.checkpoint_minutes = 5;
  c.keep = 2;
  c.status_seconds = 2;
  return c;
}

class Planner {
 public:
  Planner(const ExperimentConfig& cfg, const std::string& out, const std::string& code, const json& data_fp)
      : cfg_(cfg), out_(out), code_(code), data_fp_(data_fp) {}

  Result<Plan> plan(const ingest::Registry& reg) {
    for (const auto& name : cfg_.methods) {
      ROLD_ASSIGN_OR_RETURN(MethodSpec m, find_method(name));
      for (const auto& data : cfg_.data)
        for (uint64_t seed : cfg_.seeds) ROLD_RETURN_IF_ERROR(add_cells(reg, m, data, seed, cfg_.horizon, cfg_.tasks));
    }
    // The horizon study: its method at every other h (the table's cells serve the table's h).
    const HorizonSettings& hs = cfg_.horizon_study;
    const bool in_table = std::find(cfg_.methods.begin(), cfg_.methods.end(), hs.method) != cfg_.methods.end();
    for (int h : hs.horizons) {
      if (h == cfg_.horizon && in_table) continue;
      ROLD_ASSIGN_OR_RETURN(MethodSpec m, find_method(hs.method));
      ROLD_RETURN_IF_ERROR(add_cells(reg, m, hs.data, cfg_.seeds.front(), h, hs.tasks));
    }
    return std::move(plan_);
  }

 private:
  // The cells of method m, quality `data` and seed at horizon h for `tasks`, and the runs
  // they need. The policy is fine-tuned on all of the configuration's tasks (multi-task) or
  // on the cell's task alone.
  Status add_cells(const ingest::Registry& reg, const MethodSpec& m, const std::string& data, uint64_t seed, int h,
                   const std::vector<std::string>& tasks) {
    std::vector<std::string> subsets;
    for (const auto& task : cfg_.tasks) {
      ROLD_ASSIGN_OR_RETURN(std::string s, subset_for(reg, task, data));
      subsets.push_back(s);
    }
    const bool table = h == cfg_.horizon;
    std::vector<size_t> pre = pretraining(m, seed, h);
    for (const auto& task : tasks) {
      const size_t ti = std::find(cfg_.tasks.begin(), cfg_.tasks.end(), task) - cfg_.tasks.begin();
      PlannedCell c;
      c.method = m;
      c.task = task;
      c.data = data;
      c.subset = subsets[ti];
      c.seed = seed;
      c.horizon = h;
      c.table = table;
      c.runs = pre;
      c.runs.push_back(finetuning(m, seed, h, data, cfg_.multi_task ? subsets : std::vector{subsets[ti]}, pre));
      const auto& ft = plan_.runs[c.runs.back()].config;
      const json e = {{"episodes", cfg_.eval.episodes}, {"max_steps", cfg_.eval.max_steps},
                      {"seed", cfg_.eval.seed},         {"sampler", cfg_.eval.sampler},
                      {"steps", cfg_.eval.steps},       {"execute", cfg_.eval.execute}};
      c.fingerprint = hash8({{"policy", fs::path(ft.run_dir).filename().string()},
                             {"eval", e},
                             {"task", c.task},
                             {"subset", c.subset}}) +
                      hash8({{"code", code_}});
      c.file = out_ + (table ? "/cells/" : "/horizon/") + m.name + h_suffix(h) + "-" + c.task + "-" + data + "-s" +
               std::to_string(seed) + ".json";
      plan_.cells.push_back(std::move(c));
    }
    return Status::ok_status();
  }

  // The run of `c` in the plan (once: a run several cells need is planned once). Its hash
  // does not depend on where the output is (paths in it are relative to the output).
  size_t add(const std::string& name, const std::string& label, trainer::RunConfig c) {
    // scale_latents reaches only the runs with a latent-diffusion phase, lpg_latent those with
    // an lpg phase (the others' run.json and fingerprint stay as without them)
    const bool lpg_phase = c.stage == "lpg" || c.stage == "finetune";
    if (!lpg_phase || c.lpg_kind != trainer::ModelKind::kLpg) c.scale_latents = false;
    if (!lpg_phase) c.lpg_on_mean = false;
    // and prediction those with a diffusion (the lpg phases of lpg kind, dp)
    if (!(lpg_phase && c.lpg_kind == trainer::ModelKind::kLpg) && c.stage != "dp") c.model.erase("prediction");
    std::string config = c.fingerprint().dump();
    for (size_t at; (at = config.find(out_ + "/")) != std::string::npos;) config.replace(at, out_.size(), "$OUT");
    const json key = {{"config", config}, {"data", data_fp_}, {"code", code_}};
    c.run_dir = out_ + "/runs/" + name + "-" + hash8(key);
    for (size_t i = 0; i < plan_.runs.size(); ++i)
      if (plan_.runs[i].config.run_dir == c.run_dir) return i;
    plan_.runs.push_back({label, std::move(c)});
    return plan_.runs.size() - 1;
  }

  trainer::RunConfig on_corpus(const MethodSpec& m, const std::string& stage, uint64_t seed, int h) const {
    trainer::RunConfig c = base_run(cfg_, cfg_.pretrain, seed, h);
    c.stage = stage;
    c.data.shards = {out_ + "/shards/oxe"};
    apply_model(m, &c);
    return c;
  }

  // The method's model settings: its own (MethodSpec::model), then the widths equal_parameters
  // chose for it.
  void apply_model(const MethodSpec& m, trainer::RunConfig* c) const {
    for (const auto& [k, v] : m.model.items()) c->model[k] = v;
    if (auto it = cfg_.method_model.find(m.method); it != cfg_.method_model.end())
      for (const auto& [k, v] : it->second.items()) c->model[k] = v;
  }

  // Run names carry "-h<h>" when h is not the configuration's horizon.
  std::string h_suffix(int h) const { return h == cfg_.horizon ? "" : "-h" + std::to_string(h); }

  std::vector<size_t> pretraining(const MethodSpec& m, uint64_t seed, int h) {
    if (!m.pretrained) return {};
    const std::string s = h_suffix(h) + "-s" + std::to_string(seed);
    if (m.stage != "finetune")
      return {add("pre-" + m.stage + s, "pre-train " + m.stage, on_corpus(m, m.stage, seed, h))};
    std::string variant = m.model.empty() ? "" : "-" + m.model.begin().key();
    const size_t ata = add("pre-ata" + variant + s, "pre-train ata" + variant, on_corpus(m, "ata", seed, h));
    trainer::RunConfig lpg = on_corpus(m, "lpg", seed, h);
    lpg.lpg_kind = m.lpg_kind;
    lpg.init_ata = plan_.runs[ata].config.run_dir;
    const std::string kind = trainer::model_kind_name(m.lpg_kind);
    return {ata, add("pre-" + kind + variant + s, "pre-train " + kind + variant, lpg)};
  }

  size_t finetuning(const MethodSpec& m, uint64_t seed, int h, const std::string& data,
                    const std::vector<std::string>& subsets, const std::vector<size_t>& pre) {
    trainer::RunConfig c = base_run(cfg_, cfg_.finetune, seed, h);
    c.stage = m.stage;
    c.data.shards = {out_ + "/shards/downstream"};
    c.data.subsets = subsets;
    c.data.use_state = true;
    c.data.all_views = cfg_.all_views;
    c.data.image_shift = cfg_.image_shift;
    apply_model(m, &c);
    c.lpg_kind = m.lpg_kind;
    const int64_t ata_steps = cfg_.finetune.ata_steps < 0 ? cfg_.finetune.steps : cfg_.finetune.ata_steps;
    if (m.stage == "finetune") {
      c.finetune_ata_steps = ata_steps;
      if (m.pretrained) {
        c.init_ata = plan_.runs[pre[0]].config.run_dir;
        c.init_lpg = plan_.runs[pre[1]].config.run_dir;
      } else {
        c.init_ata = c.init_lpg = trainer::kInitNone;
      }
    } else {
      c.steps = ata_steps + cfg_.finetune.steps;  // the baselines get RoLD's two phases' budget in one
      c.validate_every = std::max<int64_t>(1, c.steps / 4);
      if (m.pretrained) c.init_model = plan_.runs[pre[0]].config.run_dir;
    }
    const std::string what = cfg_.multi_task ? "all" : subsets[0];
    return add("ft-" + m.name + h_suffix(h) + "-" + data + "-" + what + "-s" + std::to_string(seed),
               "fine-tune " + m.name + " " + data + " seed " + std::to_string(seed), c);
  }

  const ExperimentConfig& cfg_;
  std::string out_, code_;
  json data_fp_;
  Plan plan_;
};

bool is_baseline(const MethodSpec& m) {
  return m.stage == "dp" || m.stage == "act" || m.stage == "lisa";
}

// equal_parameters: for each baseline of the plan, the width d (a multiple of its heads) whose
// policy has the parameter count nearest RoLD's, at the data and settings of the baseline's
// first fine-tuning run; RoLD's count is that of the same run as RoLD's (its LPG with its
// autoencoder, the model file the table counts). Needs the downstream shards (the dimensions).
Result<std::map<std::string, json>> equal_parameter_widths(const ExperimentConfig& cfg, const Plan& plan,
                                                           const std::function<void(const std::string&)>& log) {
  std::map<std::string, json> widths;
  for (const auto& cell : plan.cells) {
    const MethodSpec& m = cell.method;
    if (!cell.table || !is_baseline(m) || widths.count(m.method)) continue;
    const trainer::RunConfig& own = plan.runs[cell.runs.back()].config;
    trainer::RunConfig rold = own;  // the same run as RoLD's
    rold.stage = "finetune";
    rold.lpg_kind = trainer::ModelKind::kLpg;
    rold.init_model.clear();
    rold.init_ata = rold.init_lpg = trainer::kInitNone;
    rold.finetune_ata_steps = own.steps;
    rold.model = {{"preset", cfg.preset}, {"dropout", own.model.value("dropout", 0.1)}};
    ROLD_ASSIGN_OR_RETURN(trainer::ModelConfig rc, trainer::final_model_config(rold));
    ROLD_ASSIGN_OR_RETURN(trainer::ModelConfig mc, trainer::final_model_config(own));
    const int64_t target = trainer::parameter_count(rc);
    const int step = std::lcm(mc.heads, 2);
    auto count_at = [&](int d) {
      trainer::ModelConfig c = mc;
      c.d = d;
      return trainer::parameter_count(c);
    };
    // The count grows with d: the last d at or below the target, or the first above it.
    int lo = 1, hi = std::max(2, 8 * mc.d / step);
    while (lo < hi) {
      const int mid = (lo + hi + 1) / 2;
      if (count_at(mid * step) <= target)
        lo = mid;
      else
        hi = mid - 1;
    }
    int d = lo * step;
    int64_t n = count_at(d);
    if (const int64_t above = count_at(d + step); std::abs(above - target) < std::abs(n - target)) {
      d += step;
      n = above;
    }
    if (n <= 0) return internal_error("equal_parameters: no " + m.method + " model of width " + std::to_string(d));
    widths[m.method] = {{"d", d}};
    char line[200];
    std::snprintf(line, sizeof line,
                  "equal budgets: %s at d = %d (preset %d): %.3f M parameters, RoLD's %.3f M (%+.1f%%)",
                  m.method.c_str(), d, mc.d, n / 1e6, target / 1e6, 100.0 * (double(n) / double(target) - 1));
    if (log) log(line);
  }
  return widths;
}

// A run's elapsed seconds from its status file.
double run_seconds(const std::string& run_dir) {
  auto t = shards::read_file(run_dir + "/status.json");
  json j = t.ok() ? json::parse(t.value(), nullptr, false) : json();
  return j.is_object() ? j.value("elapsed_s", 0.0) : 0.0;
}

std::string rel(const std::string& p, const std::string& root) {
  return fs::path(p).lexically_relative(root).string();
}

// The number of values in a checkpoint's model file (every tensor).
Result<int64_t> checkpoint_parameters(const std::string& checkpoint_dir) {
  ROLD_ASSIGN_OR_RETURN(shards::SafetensorsFile f, shards::SafetensorsFile::read(checkpoint_dir + "/model.safetensors"));
  return f.values();
}

// A cell's policy in closed loop under the configuration's protocol, with a given sampler.
Result<eval::EvalResult> evaluate(const ExperimentConfig& cfg, const std::string& out, const PlannedCell& c,
                                  const std::string& policy_dir, trainer::Sampler sampler, int steps, int episodes,
                                  int workers) {
  eval::EvalOptions eo;
  eo.checkpoint = policy_dir;
  eo.shards = out + "/shards/downstream";
  eo.subset = c.subset;
  eo.task = c.task;
  eo.registry = cfg.registry;
  eo.episodes = episodes;
  eo.seed = cfg.eval.seed;
  eo.max_steps = cfg.eval.max_steps;
  eo.execute_steps = cfg.eval.execute;
  eo.sample.sampler = sampler;
  eo.sample.steps = steps;
  eo.workers = workers;
  return eval::evaluate_policy(eo);
}

// The value of a finished file whose fingerprint is `fp`, or null.
json kept(const std::string& file, const std::string& fp) {
  auto t = shards::read_file(file);
  if (!t.ok()) return nullptr;
  json j = json::parse(t.value(), nullptr, false);
  return j.is_object() && j.value("fingerprint", "") == fp ? j : json(nullptr);
}

// The horizon study's outputs: its cells (the table's at the table's h), the latents of each
// h's policy once all of its cells are done (kept while the policy and code match), and
// horizon.md and horizon_tsne.png of what there is. {"cells": [...], "latents": [...]}.
Result<json> horizon_study(const ExperimentConfig& cfg, const ExperimentOptions& opt, const Plan& plan,
                           const ingest::Registry& reg, bool stopped) {
  const HorizonSettings& hs = cfg.horizon_study;
  const std::string& out = opt.output;
  std::vector<json> cells, latents;
  std::vector<std::string> pngs;
  std::vector<std::string> subsets;
  for (const auto& t : hs.tasks) {
    ROLD_ASSIGN_OR_RETURN(std::string s, subset_for(reg, t, hs.data));
    subsets.push_back(s);
  }
  for (int h : hs.horizons) {
    const PlannedCell* policy_cell = nullptr;
    bool all = true;
    for (const auto& c : plan.cells) {
      if (c.horizon != h || c.method.name != hs.method || c.data != hs.data || c.seed != cfg.seeds.front() ||
          std::find(hs.tasks.begin(), hs.tasks.end(), c.task) == hs.tasks.end())
        continue;
      policy_cell = &c;
      json j = kept(c.file, c.fingerprint);
      all &= !j.is_null();
      if (!j.is_null()) cells.push_back(std::move(j));
    }
    if (!policy_cell || !all) continue;
    const std::string policy = plan.runs[policy_cell->runs.back()].config.run_dir;
    const std::string prefix = out + "/horizon/latents-h" + std::to_string(h);
    const std::string fp = policy_cell->fingerprint + hash8({{"windows", hs.windows}, {"subsets", subsets}});
    json l = kept(prefix + ".json", fp);
    if (l.is_null() && !stopped && opt.only.matches(hs.method, "", hs.data)) {
      if (opt.log) opt.log("horizon study: latents and t-SNE of h = " + std::to_string(h));
      HorizonLatentsRequest r;
      r.policy = policy;
      r.policy_name = rel(policy, out);
      r.shards = out + "/shards/downstream";
      r.subsets = subsets;
      r.h = h;
      r.windows = hs.windows;
      r.threads = cfg.threads;
      r.prefix = prefix;
      r.fingerprint = fp;
      ROLD_ASSIGN_OR_RETURN(l, horizon_latents(r));
      ROLD_RETURN_IF_ERROR(shards::write_file_atomic(prefix + ".json", l.dump(2) + "\n"));
    }
    if (l.is_null()) continue;
    latents.push_back(l);
    pngs.push_back(prefix + ".png");
  }
  ROLD_RETURN_IF_ERROR(shards::write_file_atomic(
      out + "/horizon.md", "# " + cfg.name + ": the action horizon h\n\n" + horizon_markdown(cfg, cells, latents)));
  if (!pngs.empty()) ROLD_RETURN_IF_ERROR(tsne::write_tiled_png(out + "/horizon_tsne.png", pngs, 2));
  return json{{"cells", cells}, {"latents", latents}};
}

}  // namespace

Result<ExperimentResult> run_experiment(const ExperimentConfig& cfg, const ExperimentOptions& opt) {
  const std::string out = opt.output;
  auto log = [&](const std::string& s) {
    if (opt.log) opt.log(s);
  };
  if (cfg.registry.empty()) return invalid_argument("the experiment needs the downstream registry");
  std::error_code ec;
  std::vector<std::string> dirs = {"/cells"};
  if (!cfg.horizon_study.horizons.empty()) dirs.push_back("/horizon");
  for (const auto& d : dirs) {
    fs::create_directories(out + d, ec);
    if (ec) return io_error("cannot create " + out + d + ": " + ec.message());
  }

  // 1. The sources: the corpus and the downstream demonstrations of every configured task.
  json data_fp = {{"corpus_preset", cfg.corpus_preset}, {"tasks", cfg.tasks},     {"demos_ph", cfg.demos_ph},
                  {"demos_mh", cfg.demos_mh},           {"horizon", cfg.horizon}, {"code", opt.code_fingerprint}};
  if (cfg.image_encoder.enabled())  // written only when set: the built-in's fingerprints stay
    data_fp["image_encoder"] = {{"objective", cfg.image_encoder.objective},
                                {"steps", cfg.image_encoder.steps},
                                {"batch", cfg.image_encoder.batch},
                                {"lr", cfg.image_encoder.lr}};
  const std::string marker = out + "/data/done.json";
  auto have = shards::read_file(marker);
  if (!have.ok() || json::parse(have.value(), nullptr, false) != data_fp) {
    log("simulating the '" + cfg.corpus_preset + "' corpus and the downstream demonstrations");
    fs::remove_all(out + "/data", ec);
    fs::remove_all(out + "/shards", ec);
    sim::GenerateOptions g;
    g.output = out + "/data/oxe";
    ROLD_ASSIGN_OR_RETURN(g.preset, sim::find_preset(cfg.corpus_preset));
    g.workers = cfg.threads;
    g.progress = false;
    ROLD_RETURN_IF_ERROR(sim::generate_corpus(g).status());
    sim::DownstreamOptions d;
    d.output = out + "/data/downstream";
    d.tasks = cfg.tasks;
    d.demos = cfg.demos_ph;
    d.demos_mh = cfg.demos_mh;
    ROLD_RETURN_IF_ERROR(sim::write_downstream(d).status());
    ROLD_RETURN_IF_ERROR(shards::write_file_atomic(marker, data_fp.dump(2) + "\n"));
  }

  // 2. Their shard sets (a finished ingest run again changes nothing).
  ROLD_ASSIGN_OR_RETURN(ingest::Registry reg, ingest::load_registry(cfg.registry));
  ROLD_ASSIGN_OR_RETURN(Plan plan, Planner(cfg, out, opt.code_fingerprint, data_fp).plan(reg));
  {
    // The data is rold's own: a record it cannot read back is a bug or a damaged disk, and
    // the table must not be trained on a set that silently omits it.
    auto ingest_generated = [](const ingest::IngestOptions& o) -> Status {
      ROLD_ASSIGN_OR_RETURN(json report, ingest::run_ingest(o));
      return ingest::refuse_data_loss(report);
    };
    ingest::IngestOptions io;
    io.registry = out + "/data/oxe/registry.yaml";
    io.input = out + "/data/oxe";
    io.output = out + "/shards/oxe";
    io.workers = cfg.threads;
    if (cfg.image_encoder.enabled()) {
      // The corpus's frames (the built-in encoder's ingest keeps the JPEGs), the encoder
      // trained on them (resumable), then every shard set ingested with it.
      io.output = out + "/shards/oxe-frames";
      if (!fs::exists(io.output + "/report.json")) log("ingesting the corpus's frames");
      ROLD_RETURN_IF_ERROR(ingest_generated(io));
      trainer::EncoderTrainOptions eo;
      eo.shards = io.output;
      eo.output = out + "/encoder/encoder.safetensors";
      ROLD_ASSIGN_OR_RETURN(eo.objective, trainer::parse_encoder_objective(cfg.image_encoder.objective));
      eo.steps = cfg.image_encoder.steps;
      eo.batch = cfg.image_encoder.batch;
      eo.lr = cfg.image_encoder.lr;
      eo.threads = cfg.threads;
      eo.stop = opt.stop;
      fs::create_directories(out + "/encoder", ec);
      if (!fs::exists(eo.output)) {  // written last, atomically: a finished encoder is kept as it is
        log("training the image encoder (" + cfg.image_encoder.objective + ")");
        ROLD_ASSIGN_OR_RETURN(trainer::EncoderTrainResult er, trainer::train_image_encoder(eo));
        if (!er.finished) return Status(StatusCode::kCancelled, "stopped while training the image encoder");
      }
      io.image_encoder = "trained:" + eo.output;
      io.output = out + "/shards/oxe";
    }
    if (!fs::exists(io.output + "/report.json")) log("ingesting the corpus");
    ROLD_RETURN_IF_ERROR(ingest_generated(io));
    io.registry = cfg.registry;
    io.input = out + "/data/downstream";
    io.output = out + "/shards/downstream";
    std::set<std::string> subsets;
    for (const auto& c : plan.cells) subsets.insert(c.subset);
    io.subsets.assign(subsets.begin(), subsets.end());
    if (!fs::exists(io.output + "/report.json")) log("ingesting the downstream demonstrations");
    ROLD_RETURN_IF_ERROR(ingest_generated(io));
  }

  // 3. Equal budgets: the baselines planned again at the widths that match RoLD's size.
  if (cfg.equal_parameters) {
    ExperimentConfig sized = cfg;
    ROLD_ASSIGN_OR_RETURN(sized.method_model, equal_parameter_widths(cfg, plan, opt.log));
    if (!sized.method_model.empty()) {
      ROLD_ASSIGN_OR_RETURN(plan, Planner(sized, out, opt.code_fingerprint, data_fp).plan(reg));
    }
  }

  // 4. The selected cells, in order; a finished cell with the same fingerprint is kept.
  auto train = opt.train ? opt.train : [](const trainer::RunConfig& c) -> Result<bool> {
    ROLD_ASSIGN_OR_RETURN(trainer::RunResult r, trainer::run_training(c));
    return r.finished;
  };
  ExperimentResult result;
  std::vector<const PlannedCell*> todo;
  for (const auto& c : plan.cells)
    if (opt.only.matches(c.method.name, c.task, c.data)) todo.push_back(&c);
  result.cells_total = static_cast<int>(todo.size());
  std::set<size_t> trained;  // runs finished in this process
  // Trains (or resumes) the runs a cell needs, in order; false: stopped by a signal.
  auto train_runs = [&](const PlannedCell& c, const std::string& n) -> Result<bool> {
    for (size_t r : c.runs) {
      if (trained.count(r)) continue;
      log(n + ": " + plan.runs[r].label + " (" + rel(plan.runs[r].config.run_dir, out) + ")");
      ROLD_ASSIGN_OR_RETURN(bool finished, train(plan.runs[r].config));
      if (!finished) return false;
      trained.insert(r);
    }
    return true;
  };
  double cell_seconds = 0;
  for (size_t i = 0; i < todo.size(); ++i) {
    const PlannedCell& c = *todo[i];
    const std::string id = c.method.name + ":" + c.task + ":" + c.data + " seed " + std::to_string(c.seed);
    const std::string n = "cell " + std::to_string(i + 1) + "/" + std::to_string(todo.size()) + " " + id;
    if (!kept(c.file, c.fingerprint).is_null()) {
      ++result.cells_kept;
      continue;
    }
    if (opt.stop && opt.stop->load()) {
      result.stopped = true;
      break;
    }
    const auto t0 = std::chrono::steady_clock::now();
    ROLD_ASSIGN_OR_RETURN(bool finished, train_runs(c, n));
    if (!finished) {
      result.stopped = true;
      break;
    }
    const trainer::RunConfig& policy = plan.runs[c.runs.back()].config;
    log(n + ": evaluating " + std::to_string(cfg.eval.episodes) + " episodes");
    ROLD_ASSIGN_OR_RETURN(trainer::Sampler sampler, trainer::parse_sampler(cfg.eval.sampler));
    ROLD_ASSIGN_OR_RETURN(eval::EvalResult ev,
                          evaluate(cfg, out, c, policy.run_dir, sampler, cfg.eval.steps, cfg.eval.episodes,
                                   cfg.threads));
    ROLD_ASSIGN_OR_RETURN(trainer::CheckpointInfo ck, trainer::find_checkpoint(policy.run_dir));
    ROLD_ASSIGN_OR_RETURN(int64_t parameters, checkpoint_parameters(ck.dir));
    double pre_seconds = 0;
    for (size_t k = 0; k + 1 < c.runs.size(); ++k) pre_seconds += run_seconds(plan.runs[c.runs[k]].config.run_dir);
    const auto [lo, hi] = wilson_interval(ev.successes, ev.episodes);
    const json cell = {{"row", c.method.name},
                       {"method", c.method.method},
                       {"pretrained", c.method.pretrained},
                       {"task", c.task},
                       {"data", c.data},
                       {"seed", c.seed},
                       {"horizon", c.horizon},
                       {"subset", c.subset},
                       {"model_kind", ev.model_kind},
                       {"episodes", ev.episodes},
                       {"successes", ev.successes},
                       {"success_rate", ev.success_rate},
                       {"ci95", {lo, hi}},
                       {"mean_steps", ev.mean_steps},
                       {"ms_per_chunk", ev.ms_per_prediction},
                       {"train_seconds", run_seconds(policy.run_dir)},
                       {"pretrain_seconds", pre_seconds},
                       {"eval_seconds", ev.seconds},
                       {"parameters", parameters},
                       {"checkpoint", rel(ck.dir, out)},
                       {"fingerprint", c.fingerprint}};
    ROLD_RETURN_IF_ERROR(shards::write_file_atomic(c.file, cell.dump(2) + "\n"));
    ++result.cells_run;
    cell_seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const double eta = cell_seconds / result.cells_run * double(todo.size() - i - 1);
    char b[160];
    std::snprintf(b, sizeof b, ": %d/%d = %.2f [%.2f, %.2f], %.0f s; ETA %.0f min", ev.successes, ev.episodes,
                  ev.success_rate, lo, hi, cell_seconds / result.cells_run, eta / 60);
    log(n + b);
  }

  // 5. The speed study (Table 2): the table's rold and dp policies of one task and quality
  // with each sampler (not the horizon study's), when the selection includes them.
  std::vector<json> speed;
  if (!cfg.speed.task.empty()) {
    fs::create_directories(out + "/speed", ec);
    for (const PlannedCell& c : plan.cells) {
      if (!c.table || c.task != cfg.speed.task || c.data != cfg.speed.data || c.seed != cfg.seeds.front() ||
          (c.method.name != "rold" && c.method.name != "dp"))
        continue;
      for (const auto& sp : cfg.speed.samplers) {
        const std::string file = out + "/speed/" + c.method.name + "-" + sp + ".json";
        const std::string fp = c.fingerprint + hash8({{"sampler", sp}, {"episodes", cfg.speed.episodes}});
        json j = kept(file, fp);
        if (opt.stop && opt.stop->load()) result.stopped = true;
        if (j.is_null() && !result.stopped && opt.only.matches(c.method.name, c.task, c.data)) {
          ROLD_ASSIGN_OR_RETURN(bool finished,
                                train_runs(c, "speed " + c.method.name));  // finished runs return at once
          if (!finished) {
            result.stopped = true;
            continue;
          }
          ROLD_ASSIGN_OR_RETURN(auto spec, parse_sampler_spec(sp));
          log("speed: " + c.method.name + " " + c.task + " " + c.data + " with " + sp);
          ROLD_ASSIGN_OR_RETURN(eval::EvalResult ev, evaluate(cfg, out, c, plan.runs[c.runs.back()].config.run_dir,
                                                              spec.first, spec.second, cfg.speed.episodes,
                                                              1));  // one worker: latency without contention
          j = {{"row", c.method.name},
               {"sampler", sp},
               {"task", c.task},
               {"data", c.data},
               {"seed", c.seed},
               {"episodes", ev.episodes},
               {"successes", ev.successes},
               {"success_rate", ev.success_rate},
               {"ms_per_chunk", ev.ms_per_prediction},
               {"fingerprint", fp}};
          ROLD_RETURN_IF_ERROR(shards::write_file_atomic(file, j.dump(2) + "\n"));
        }
        if (!j.is_null()) speed.push_back(j);
      }
    }
  }

  // 6. Every cell of the configuration whose fingerprint matches (this run's and earlier
  // runs' of other selections), in the plan's order.
  std::vector<json> cells;
  for (const auto& c : plan.cells)
    if (c.table)
      if (json j = kept(c.file, c.fingerprint); !j.is_null()) cells.push_back(j);
  const auto expected = std::count_if(plan.cells.begin(), plan.cells.end(), [](const auto& c) { return c.table; });
  result.results = {{"config", cfg.source}, {"code", opt.code_fingerprint},       {"cells_expected", expected},
                    {"cells", cells},       {"table", summary_table(cfg, cells)}, {"speed", speed}};
  if (!cfg.horizon_study.horizons.empty()) {
    ROLD_ASSIGN_OR_RETURN(json h, horizon_study(cfg, opt, plan, reg, result.stopped));
    result.results["horizon"] = std::move(h);
  }
  ROLD_RETURN_IF_ERROR(shards::write_file_atomic(out + "/results.json", result.results.dump(2) + "\n"));
  ROLD_RETURN_IF_ERROR(
      shards::write_file_atomic(out + "/table.md", "# " + cfg.name + "\n\n" + table_markdown(cfg, cells)));
  ROLD_RETURN_IF_ERROR(write_plots(cfg, cells, out));
  if (!cfg.speed.task.empty())
    ROLD_RETURN_IF_ERROR(shards::write_file_atomic(
        out + "/speed.md", "# " + cfg.name + ": samplers (the paper's Table 2)\n\n" + speed_markdown(cfg, speed)));
  return result;
}

}  // namespace rold::experiment
