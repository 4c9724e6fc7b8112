// Where a RoLD policy fails (rold diagnose, docs/experiments.md "Diagnosing a policy").
//
// A RoLD policy is an ATA (an h-step action chunk -> latent z given the observation, and back)
// and an LPG (z sampled given the observation); the policy decodes the sampled z and executes
// its first actions. Two questions, each with a scale to read it against:
//   ata: does the ATA reconstruct demonstration chunks it was not trained on (MSE in the
//        model's normalized units, per action group, next to the mean chunk's), and do the
//        reconstructed chunks still solve the task when executed from the demo's own reset
//        seed (next to the raw demo actions replayed open loop)?
//   lpg: does the latent the LPG samples given a demo's observation decode to that demo's
//        chunk (next to the ATA's own reconstruction, the floor; the mean chunk; and the
//        same LPG given another episode's observation: if that is as good, the policy ignores
//        what it sees)? And in latent space: how far is the sample from the ATA's posterior
//        mean, against a draw from the prior?
// Windows are cut from the shards as the window sampler cuts them (trainer/data.h: normalized
// actions, the last action repeated past the episode's end with mask 0, the observation of
// the window's first step) with the views rold eval feeds the policy: by default the subset's
// canonical view for a policy with one image token, and for one fine-tuned on every view
// (data.all_views, n_img > 1) every view's stored feature side by side, in the manifest
// schema's key order, as the image input [B, V, F]; and held out by the run's own split
// (is_validation_episode with the val_fraction its checkpoint records).
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "rold/shards/status.h"
#include "rold/sim/env.h"
#include "rold/trainer/policy.h"

namespace rold::eval {

// ---- chunk errors ------------------------------------------------------------------------

// The masked mean squared error of chunks [B, h, 7] against the demo's, per action group of
// the unified action: position (dims 0-2), rotation (3-5), gripper (6), and all seven.
struct GroupMse {
  double position = 0, rotation = 0, gripper = 0, all = 0;
  nlohmann::json to_json() const;
};

// Sums of masked squared errors, added batch by batch.
class MseAccumulator {
 public:
  // pred, target, mask: [B, h, 7]; mask 1 where the value counts.
  void add(const float* pred, const float* target, const float* mask, int B, int h);
  GroupMse mean() const;  // 0 for a group with no counted value
  double count() const { return n_[3]; }

 private:
  double sum_[4] = {0, 0, 0, 0}, n_[4] = {0, 0, 0, 0};  // position, rotation, gripper, all
};

// The mean chunk [h, 7] of windows [B, h, 7]: per step and dimension the mean over the rows
// whose mask is 1 there (0 where none is).
std::vector<float> mean_chunk(const float* actions, const float* mask, int B, int h);

// ---- replay ------------------------------------------------------------------------------

struct ReplayRun {
  bool success = false;
  int steps = 0;     // Env steps taken
  double drift = 0;  // max |ee_pos(Env) - eef[t]| at the steps where chunk() was asked, m
};
// The actions to execute from step t of a replay (row-major [k, 7], k >= 1), given the Env and
// its current observation.
using ReplayChunk = std::function<Result<std::vector<float>>(sim::Env& env, const sim::Observation& obs, int t)>;
// Resets env from seed and executes the first min(execute, k, T - t) actions of chunk(t) for
// t = 0, then the step it reached, ... until T actions, the first success or the Env's limit.
// eef: the demo's stored end-effector positions [T, 3] (the drift's reference).
Result<ReplayRun> replay_chunks(sim::Env& env, uint64_t seed, int T, int execute, const std::vector<double>& eef,
                                const ReplayChunk& chunk);

// ---- rold diagnose ata -------------------------------------------------------------------

struct AtaDiagnoseOptions {
  std::string checkpoint;  // an ata, lpg or lpg_regress model (an LPG's frozen ATA), checkpoint or run dir
  std::string shards;      // the shard set it was trained on
  std::string subset;      // e.g. "lift_ph" or "robomimic_lift_ph"
  std::string hdf5;        // the robomimic HDF5 file the subset was ingested from ("": no replay)
  std::string task;        // the downstream task; "" = inferred from the subset's name
  std::string view;        // "" = the canonical view, or "all" for a model with n_img > 1 (eval.h policy_view)
  std::string registry;    // closed loop only: "" = the path the ingest recorded
  std::string split = "val";  // windows of the val split, the train split or all episodes
  double val_fraction = -1;   // < 0: the checkpoint's (state.json), else 0.05 with a note
  int episodes = 10;          // demos replayed (the file's first, in order)
  int execute = 8;            // actions of each reconstructed chunk executed
  bool closed_loop = false;   // also replay conditioned on the Env's own observation
};

struct ReplayOutcome {
  std::string demo;
  uint64_t seed = 0;
  uint64_t episode = 0;   // the shard episode k it was ingested as
  bool held_out = false;  // a validation episode of the run's split
  int steps = 0;          // the demo's length
  bool raw_success = false;
  double raw_drift = 0;  // max |ee_pos(Env) - ee_pos(stored)| over the raw replay, m
  // The raw actions plus Gaussian noise of the ATA's held-out RMSE per group (normalized
  // units): whether errors of that size, were they random, would still solve the task open loop.
  bool noisy_success = false;
  bool ata_success = false;
  int ata_steps = 0;
  double ata_drift = 0;  // the same at the re-planning steps of the ATA replay, m
  GroupMse ata_mse;      // of the reconstructed chunks it executed from
  bool closed_success = false;  // with closed_loop
  int closed_steps = 0;
  // max |feature(Env's rendering) - stored feature| at the demo's reset, over every view fed:
  // 0 when the closed loop sees the frames the ATA was trained on.
  double closed_feature_gap = 0;
};

struct AtaDiagnosis {
  std::string checkpoint, model_kind, subset, split, task, hdf5;
  std::string view;  // the views fed, joined by '+': "agentview+eye_in_hand"
  double val_fraction = 0;
  std::string val_fraction_from;  // "checkpoint", "option" or "default"
  int h = 0, execute = 0;
  int episodes = 0, windows = 0, baseline_windows = 0;  // evaluated / mean-chunk windows
  std::string baseline_from;                            // the split the mean chunk is of
  GroupMse reconstruction, mean_chunk;
  std::vector<ReplayOutcome> replays;
  bool closed_loop = false;
  std::vector<std::string> notes;  // what to keep in mind reading the figures
  nlohmann::json to_json() const;
  std::string to_text() const;
};

Result<AtaDiagnosis> diagnose_ata(const AtaDiagnoseOptions& opt);

// ---- rold diagnose lpg -------------------------------------------------------------------

struct LpgDiagnoseOptions {
  std::string checkpoint;  // an lpg or lpg_regress model (a finetune or lpg run)
  std::string shards, subset;
  std::string view;  // "" = the canonical view, or "all" for a model with n_img > 1 (eval.h policy_view)
  std::string split = "val";
  double val_fraction = -1;
  int windows = 256;  // at most this many windows, spread evenly over the split's steps
  int samples = 4;    // latents sampled per window (and per window with the wrong observation)
  trainer::SampleOptions sample;  // DDIM 50 by default; seed mixed per sample
};

struct LpgDiagnosis {
  std::string checkpoint, model_kind, subset, split;
  std::string view;     // the views fed, joined by '+'
  std::string sampler;  // "ddim 50", "ode tol 0.1", "ddpm 1000", "regression"
  double val_fraction = 0;
  std::string val_fraction_from;
  int h = 0, dz = 0, steps = 0, samples = 0, windows = 0, episodes = 0, baseline_windows = 0;
  std::string baseline_from;
  GroupMse sampled;         // decode(z sampled | the demo's observation) vs the demo's chunk
  GroupMse best_of_samples; // per window the sample of least MSE (all groups), averaged
  GroupMse reconstruction;  // decode(z posterior mean), the floor
  GroupMse mean_chunk;      // the train split's mean chunk
  GroupMse wrong_obs;       // the whole policy given another episode's observation
  GroupMse prior;           // decode(z ~ N(0, I) | the demo's observation)
  GroupMse prior_mean;      // decode(z = 0 | the demo's observation): ACT's inference on this decoder
  // Latent distances (L2, averaged over windows and samples) to the ATA's posterior mean.
  double z_sampled = 0, z_wrong_obs = 0, z_prior = 0;
  // Their norms (mean L2): the posterior mean's, the LPG sample's and the prior draw's.
  double z_posterior_norm = 0, z_sampled_norm = 0, z_prior_norm = 0;
  std::vector<std::string> notes;
  nlohmann::json to_json() const;
  std::string to_text() const;
};

Result<LpgDiagnosis> diagnose_lpg(const LpgDiagnoseOptions& opt);

}  // namespace rold::eval
