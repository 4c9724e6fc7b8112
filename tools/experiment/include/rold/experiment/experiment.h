// `rold experiment`: the paper's Table 1 as one resumable command (docs/experiments.md).
//
// A configuration names the methods (RoLD, its ablations and the baselines, with and
// without pre-training), the downstream tasks, the demonstration qualities (PH, MH) and the
// training seeds. The runner simulates the pre-training corpus and the downstream
// demonstrations, ingests both, pre-trains what the methods need (cells that share a
// pre-training share it), fine-tunes (one multi-task policy per method, quality and seed by
// default) and evaluates every (method, task, quality, seed) cell in closed loop under the
// paper's protocol. Every step is resumable: the simulation and the ingest finish or
// continue, training runs resume exactly, a finished cell is kept while its fingerprint (the
// configuration it depends on and the code) still matches.
//
//   DIR/data/{oxe,downstream}        the simulated sources
//   DIR/shards/{oxe,downstream}      their shard sets
//   DIR/runs/<run>-<hash>/           every training run (rold train's run directory)
//   DIR/cells/<cell>.json            one finished cell each
//   DIR/results.json, DIR/table.md   every matching cell, and the paper's Table 1 layout
//   DIR/table.png, DIR/pretrain_gain.png   the rates, and the gain from pre-training (Figure 3)
//   DIR/speed/*.json, DIR/speed.md   the sampler study (Table 2), when the config asks for it
//   DIR/horizon/*, DIR/horizon.md, DIR/horizon_tsne.png   the horizon study, when asked for
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "rold/shards/status.h"
#include "rold/trainer/model_kind.h"
#include "rold/trainer/policy.h"
#include "rold/trainer/run.h"

namespace rold::experiment {

// One row of the table: a method of the paper, pre-trained or not.
struct MethodSpec {
  std::string name;    // the configuration's word: rold, rold_scratch, dp, dp_scratch, ...
  std::string method;  // the cell's method: the name without "_scratch"
  std::string stage;   // rold train's stage of the fine-tuning: finetune, dp, act or lisa
  bool pretrained = true;
  nlohmann::json model = nlohmann::json::object();  // ModelConfig settings (task_aware, ...)
  trainer::ModelKind lpg_kind = trainer::ModelKind::kLpg;
  std::string label;  // the table's row label
};
// rold, rold_scratch, rold_regress, rold_task_aware, rold_obs_agnostic, dp, dp_scratch, act,
// act_scratch, lisa, lisa_scratch.
const std::vector<MethodSpec>& known_methods();
Result<MethodSpec> find_method(const std::string& name);

// Training settings of one kind of run (pre-training or fine-tuning).
struct TrainSettings {
  int64_t steps = 1000;    // per phase; fine-tuning: the LPG's
  int64_t ata_steps = -1;  // fine-tuning's ATA phase (-1: steps)
  int batch = 32;
  double peak_lr = 5e-4;
  int64_t warmup = 50;
  double ema_decay = 0;  // optim.ema_decay: > 0 evaluates the EMA of the weights (docs/training.md)
  bool scale_latents = false;  // train.scale_latents: the LPG diffuses unit-variance latents
  std::string lpg_latent = "sample";  // train.lpg_latent: sample (the paper's code) or mean
  std::string prediction = "epsilon";  // model.prediction of the lpg and dp runs: epsilon, sample, v_prediction
};

struct EvalSettings {
  int episodes = 50;
  int max_steps = 400;
  uint64_t seed = 1000;
  std::string sampler = "ddim";
  int steps = 50;
  int execute = 8;
};

// The paper's Table 2: the RoLD and DP policies of one task and quality (the first seed)
// evaluated with each sampler: seconds per action chunk and success.
struct SpeedSettings {
  std::string task, data = "ph";  // task "": no speed study
  int episodes = 20;
  // "ddpm" (1000 steps), "ddim-<steps>", "ode" (SUNDIALS, tolerance 0.1), "dpm2m-<steps>"
  std::vector<std::string> samplers = {"ddpm", "ddim-250", "ddim-100", "ddim-50", "ode", "dpm2m-20"};
};

// The paper's horizon study: one method trained at each action horizon h (its pre-training
// too), evaluated on some tasks, and the latents of its autoencoder over the downstream
// windows in a t-SNE per h, coloured by skill. The configuration's own horizon reuses the
// table's runs and cells.
struct HorizonSettings {
  std::vector<int> horizons;       // empty: no study
  std::string method = "rold";     // a method with an autoencoder (rold and its ATA ablations)
  std::vector<std::string> tasks;  // empty: the configuration's
  std::string data = "ph";
  int windows = 1500;  // latents per t-SNE, drawn from the tasks' downstream windows
};

// A trained image encoder for every method (`rold encoder train` on the corpus's frames,
// docs/experiments.md): the corpus is ingested once with the built-in encoder for its frames,
// the encoder trained on them, and the corpus and the downstream demonstrations ingested with
// it. steps = 0: the built-in encoder.
struct EncoderSettings {
  std::string objective = "autoencoder";  // or tcn
  int64_t steps = 0;
  int batch = 48;
  double lr = 1e-3;
  bool enabled() const { return steps > 0; }
};

struct ExperimentConfig {
  std::string name;
  nlohmann::json source;  // the configuration as read (results.json's "config")
  std::vector<std::string> methods;
  std::vector<std::string> tasks;
  std::vector<std::string> data = {"ph", "mh"};
  std::vector<uint64_t> seeds = {1};
  int threads = 2;
  std::string preset = "tiny";
  int horizon = 16;
  std::string corpus_preset = "default";
  int demos_ph = 200, demos_mh = 300;
  bool multi_task = true;
  bool all_views = false;  // fine-tuning reads every camera view, one image token each (data.all_views)
  int image_shift = 0;     // fine-tuning's random-shift augmentation, every method alike (data.image_shift)
  // The equal budgets: each baseline (dp, act, lisa, with or without pre-training) is
  // given the model width d whose parameter count is nearest RoLD's at the same data (every
  // tensor of the policy's model file, RoLD's ATA encoder included, as the table reports them);
  // false: the preset's width for every method.
  bool equal_parameters = true;
  // Model settings added to a method's (by MethodSpec::method): the widths equal_parameters
  // chose; set by the harness, not read from the configuration.
  std::map<std::string, nlohmann::json> method_model;
  std::string registry;  // the downstream registry ("" = configs/robomimic.yaml of the source tree)
  TrainSettings pretrain, finetune;
  EncoderSettings image_encoder;
  EvalSettings eval;
  SpeedSettings speed;
  HorizonSettings horizon_study;

  // YAML (configs/experiments/*.yaml); unknown keys and wrong types name the key.
  static Result<ExperimentConfig> from_yaml_text(const std::string& text, const std::string& name);
  static Result<ExperimentConfig> from_yaml(const std::string& path);
};

// --only METHOD[:TASK[:DATA]]; an empty part selects all.
struct Selection {
  std::string method, task, data;
  bool matches(const std::string& m, const std::string& t, const std::string& d) const {
    return (method.empty() || method == m) && (task.empty() || task == t) && (data.empty() || data == d);
  }
};
Result<Selection> parse_selection(const std::string& text, const ExperimentConfig& cfg);

// A speed study's sampler word as the sampler and its steps.
Result<std::pair<trainer::Sampler, int>> parse_sampler_spec(const std::string& spec);
// speed.md: rows the samplers, for DP and RoLD the median seconds per chunk and the success.
std::string speed_markdown(const ExperimentConfig& cfg, const std::vector<nlohmann::json>& runs);
// horizon.md: rows the horizons, columns the study's tasks and their average (each rate with
// its Wilson interval), and per h how well the latents cluster by skill (`latents`: one
// object per h with "h", "windows", "knn_skill_agreement", "skills", "tsne_kl").
std::string horizon_markdown(const ExperimentConfig& cfg, const std::vector<nlohmann::json>& cells,
                             const std::vector<nlohmann::json>& latents);

// The horizon study's latents of one policy: `windows` windows of the subsets (at the
// policy's h) through its autoencoder, written as prefix.csv (latents.csv, with the skill
// column: each episode's episode_metadata/skill) and their t-SNE as prefix.png, coloured by
// skill (the same colour for a skill at every h). Returns
// {"h", "windows", "skills": {skill: count}, "knn_skill_agreement", "tsne_kl", "policy",
// "fingerprint"}.
struct HorizonLatentsRequest {
  std::string policy, policy_name;  // the policy's run directory (or checkpoint) and its name
  std::string shards;
  std::vector<std::string> subsets;
  int h = 16, windows = 1500, threads = 2;
  std::string prefix, fingerprint;
};
Result<nlohmann::json> horizon_latents(const HorizonLatentsRequest& r);
// The share of the k nearest neighbours (squared L2 in z) of each row that carry its label.
double knn_label_agreement(const std::vector<float>& z, size_t n, size_t dim, const std::vector<std::string>& labels,
                           size_t k, int threads);

// The Wilson score interval of k successes in n trials (z = 1.96: 95%).
std::pair<double, double> wilson_interval(int k, int n, double z = 1.96);

// results.json's "table": {row: {task: rate, "avg": rate}}, the rates averaged over the
// qualities and seeds present; and the paper's Table 1 as markdown (rows the methods, columns
// the tasks and the average, best in bold, each rate with its pooled Wilson interval).
nlohmann::json summary_table(const ExperimentConfig& cfg, const std::vector<nlohmann::json>& cells);
std::string table_markdown(const ExperimentConfig& cfg, const std::vector<nlohmann::json>& cells);
// Each row's policy size against RoLD's (the cells' "parameters"); "" when no cell has one.
std::string parameters_markdown(const ExperimentConfig& cfg, const std::vector<nlohmann::json>& cells);
// table.png (every row's rates per task with their intervals) and pretrain_gain.png (the
// paper's Figure 3: the rate of each pre-trained method minus its "_scratch" row's) in dir.
Status write_plots(const ExperimentConfig& cfg, const std::vector<nlohmann::json>& cells, const std::string& dir);

struct ExperimentOptions {
  std::string output;
  Selection only;
  std::string code_fingerprint;  // of the code that runs (the binary's hash)
  std::function<void(const std::string&)> log;
  // Runs (or resumes) one training run; false = stopped (SIGTERM/SIGINT): the experiment
  // stops too and a re-run continues. Default: trainer::run_training.
  std::function<Result<bool>(const trainer::RunConfig&)> train;
  const std::atomic<bool>* stop = nullptr;
};

struct ExperimentResult {
  int cells_run = 0, cells_kept = 0, cells_total = 0;
  bool stopped = false;
  nlohmann::json results;
};

Result<ExperimentResult> run_experiment(const ExperimentConfig& cfg, const ExperimentOptions& opt);

}  // namespace rold::experiment
