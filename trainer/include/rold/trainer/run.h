// The training daemon: one run directory, one stage (ata, lpg, finetune, dp, act or lisa), trained from a
// shard set with the window sampler, checkpointed so that it can be trusted for days.
//
// Run directory (docs/training.md): the checkpoints and their `latest` / `best-<phase>`
// pointers as docs/checkpoints.md, "The checkpoint directory", describes them (written and
// checked through checkpoint_dir.h; a checkpoint that fails its checks is reported and the
// previous one used), and
//   <run>/metrics.jsonl     one JSON line per logged step and per validation
//   <run>/status.json       step, phase, losses, samples/s, ETA (rewritten every few seconds)
//   <run>/run.json          the resolved configuration and the data description
//
// Stages are lists of phases: ata = [ata], lpg = [lpg with the given ATA frozen], finetune =
// [ata, lpg] started from the pre-trained ATA and LPG with the low-dim state token added (or,
// with `init.* = none`, from random initialisation: the paper's "w/o pre-training"); the
// baselines are one phase each, dp = [dp], act = [act] and lisa = [lisa], from random
// initialisation or from `init.model`. `lpg_kind` lpg_regress makes the LPG phases the non-diffusion LPG.
// Resume (re-running the same command) restores model, optimizer, schedule, RNG and the
// sampler position: the losses after a resume equal those of an uninterrupted run.
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "rold/shards/status.h"
#include "rold/trainer/data.h"
#include "rold/trainer/model_kind.h"
#include "rold/trainer/models.h"
#include "rold/trainer/train.h"

namespace rold::trainer {

struct PhaseConfig {
  ModelKind kind = ModelKind::kAta;
  int64_t steps = 0;
};

// init.ata / init.lpg of a finetune stage: no pre-trained model, random initialisation.
inline constexpr const char* kInitNone = "none";

struct RunConfig {
  std::string run_dir;
  std::string stage = "ata";             // ata | lpg | finetune | dp | act | lisa
  ModelKind lpg_kind = ModelKind::kLpg;  // the kind of the lpg phases: kLpg or kLpgRegress
  WindowOptions data;
  nlohmann::json model = nlohmann::json::object();  // preset + ModelConfig overrides
  // Checkpoint dirs, run dirs (-> latest) or model files; "none" (finetune): random
  // initialisation. init_model: the pre-trained model of a dp, act or lisa stage (empty: random).
  std::string init_ata, init_lpg, init_model;
  int batch = 64;
  int64_t steps = 1000;             // per phase (finetune: ata_steps and steps for lpg)
  int64_t finetune_ata_steps = -1;  // -1: same as steps
  // An lpg phase diffuses latent_scale * z with latent_scale = 1 / the std of the frozen
  // ATA's posterior samples of the first training batches (ModelConfig::latent_scale);
  // false: latent_scale 1, the paper's code.
  bool scale_latents = false;
  // train.lpg_latent: what the lpg phases learn to produce for a window: "sample", a draw
  // z = mean + std * noise of the frozen ATA's posterior (the paper's code), or "mean", the
  // posterior mean (lpg_on_mean).
  bool lpg_on_mean = false;
  StepOptions optim;                // peak_lr 1e-4, warmup 1000, cosine to min_lr
  double kl_weight = 0.01;
  int64_t log_every = 10;
  int64_t validate_every = 200;
  int val_windows = 256;
  int64_t checkpoint_every = 500;
  double checkpoint_minutes = 10;
  int keep = 3;  // last K checkpoints (plus best and phase ends)
  double status_seconds = 2;
  uint64_t seed = 1;
  int threads = 1;
  int64_t stop_after = -1;  // tests: exit (with a checkpoint) at this global step

  // YAML (configs/train-*.yaml); paths are taken as written (relative to the working
  // directory); `name` labels errors. Unknown keys and wrong types are errors naming the key.
  static Result<RunConfig> from_yaml(const std::string& path);
  static Result<RunConfig> from_yaml_text(const std::string& text, const std::string& name);
  std::vector<PhaseConfig> phases() const;
  nlohmann::json to_json() const;
  // What must not change between a run and its resume (the losses would differ otherwise).
  nlohmann::json fingerprint() const;
  Status validate() const;
  // The model section applied to its preset for a phase of this kind: the configuration
  // before the data's dimensions (h, A, F, T, S, n_img) are set; errors name model.<key>.
  Result<ModelConfig> model_base(ModelKind kind) const;
};

struct RunResult {
  int64_t step = 0;
  bool finished = false;  // every phase done (false: stopped by a signal or stop_after)
  bool stop_requested = false;  // stopped by RunHooks::stop (on any rank of an MPI job)
  bool resumed = false;
  std::string resumed_from;  // checkpoint dir
  std::string last_checkpoint;
  double best_val_loss = 0, last_val_loss = 0, last_train_loss = 0;
  double samples_per_s = 0;  // median over the run's logged intervals
  double seconds = 0;
  std::vector<std::string> messages;  // e.g. a corrupt checkpoint skipped
};

struct RunHooks {
  std::function<void(const std::string& line)> log;  // one line per event
  std::function<void(const std::string& checkpoint_dir)> on_checkpoint;
  const std::atomic<bool>* stop = nullptr;  // set by SIGTERM/SIGINT: checkpoint and return
  // The ranks of an MPI job (shards::Comm::world() in `rold train`); nullptr or one process:
  // this process alone. With N > 1 ranks every rank runs run_training with the same
  // configuration: each trains its rows of every batch (DataParallel), rank 0 alone holds the
  // run directory's lock and writes checkpoints, metrics, status and run.json (and calls
  // on_checkpoint), every rank restores the checkpoint rank 0 resolved, and a stop set on any
  // rank stops every rank at the same step (agreed every step).
  shards::Comm* comm = nullptr;
};

// train.lpg_latent (and the experiment's pretrain/finetune lpg_latent): "sample" -> false,
// "mean" -> true (RunConfig::lpg_on_mean); InvalidArgument "expected sample or mean, got ..."
// otherwise.
Result<bool> parse_lpg_latent(const std::string& name);

// A YAML document as JSON, for the configurations read key by key (scalars: quoted ones are
// strings; true/false, null/~, integers and numbers are typed). A syntax error, or text that
// is not UTF-8 (the JSON is written back), names `name`.
Result<nlohmann::json> yaml_to_json(const std::string& text, const std::string& name);

// Trains (or resumes) the run; returns when every phase is done or on stop.
Result<RunResult> run_training(const RunConfig& cfg, const RunHooks& hooks = {});

// The configuration of the model a run ends with, the one its checkpoints' model file holds
// (for a finetune run: the LPG with its autoencoder), with the data's dimensions read from its
// shards; nothing is trained or written.
Result<ModelConfig> final_model_config(const RunConfig& cfg);
// The number of values of a model of this configuration (every tensor of its model file);
// -1 when the configuration makes no model.
int64_t parameter_count(const ModelConfig& c);

}  // namespace rold::trainer
