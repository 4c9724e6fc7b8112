// Closed-loop evaluation of a trained policy in the MuJoCo downstream tasks (docs/sim.md).
//
// The policy must see at evaluation exactly what it was trained on. Training inputs come
// from shards that `rold ingest` wrote from the robomimic HDF5 files of `rold sim
// downstream`; so each Env observation is turned into model inputs by the same chain:
//   image, state, text: the ingest's own normalize::ObservationTransform, rebuilt from the
//           settings the manifest's ingest section records, on the Env's RGB (top row
//           first, as the HDF5 stores it), the registry's `state:` keys in order from the
//           Env's low_dim (as tools/sim/src/robomimic.cc writes them), and the instruction;
//   action: the model's normalized chunk through Normalization::invert (identity for
//           downstream subsets) into Env::step.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "rold/normalize/stats.h"
#include "rold/shards/status.h"
#include "rold/sim/env.h"
#include "rold/trainer/models.h"
#include "rold/trainer/policy.h"

namespace rold::normalize {
class ObservationTransform;
}  // namespace rold::normalize

namespace rold::eval {

// ---- observation -> model inputs ------------------------------------------------------

// One camera view whose feature the policy reads.
struct ViewInput {
  std::string name;                                    // the stored view (agentview)
  std::string key;                                     // its source key in the registry (obs/agentview_image)
  sim::CameraMount camera = sim::CameraMount::kFront;  // the Env camera that key was written from
};

// What a subset's shards record about its inputs, resolved for the views the policy reads.
struct InputSpec {
  std::string subset;            // the full subset name in the shard set
  std::vector<ViewInput> views;  // one, or every view in the order the sampler's all_views gives them
  std::string view_names() const;  // "agentview" or "agentview+eye_in_hand"
  int image_size = 224;
  std::string image_encoder, text_encoder;  // specs for make_*_encoder ("builtin:1380928580")
  // The Env low_dim keys of the registry's state keys, in order, and their sizes (0: any).
  std::vector<std::pair<std::string, int>> state;
  // The state keys that are not proprioception (the object's pose): a policy that reads them
  // is not evaluated under the paper's protocol ("no auxiliary information ... like the pose
  // of the target object").
  std::vector<std::string> privileged_state;
  int state_dim = 0, feature_dim = 0, lang_dim = 0;  // feature_dim: per view
  std::string instruction;               // the text the stored embedding was computed from
  bool per_episode_instruction = false;  // the source had an instruction key: use the Env's
  normalize::Normalization normalization;
};

// The view argument of InputBuilder::open for a policy: view as given, or when "" every view
// ("all") for a policy that reads several image tokens (fine-tuned with data.all_views), else
// "" (the subset's canonical view).
std::string policy_view(const std::string& view, const trainer::ModelConfig& c);

// Builds model inputs from Env observations; one per thread (the encoders are not
// thread-safe).
class InputBuilder {
 public:
  // Reads the shard set's manifest (the subset's ingest and normalization sections), its
  // first stored episode and the registry the ingest ran with (registry = "": the path the
  // ingest section records). subset may omit the "robomimic_" prefix; view "" = the
  // subset's canonical view, "all" = every view with stored features, in the manifest
  // schema's key order (a policy fine-tuned with data.all_views). Errors name the subset,
  // view or key that does not fit.
  static Result<std::unique_ptr<InputBuilder>> open(const std::string& shards, const std::string& subset,
                                                    const std::string& view, const std::string& registry = "");
  ~InputBuilder();

  const InputSpec& spec() const { return spec_; }
  // The feature of one Env image of the spec's camera: [feature_dim], rounded to float16
  // and back as the shards store it.
  Status image_feature(const sim::Image& image, float* out);
  // Every view's feature, [views.size(), feature_dim], from the Env's images of those views in
  // order (what env_config renders).
  Status image_features(const std::vector<sim::Image>& images, float* out);
  // The low-dim state [state_dim] of an observation; a missing or wrongly sized key is an
  // error naming it.
  Status state(const sim::Observation& obs, float* out) const;
  // The instruction embedding [lang_dim] (per-episode instructions: of env_instruction).
  Status language(const std::string& env_instruction, float* out);
  // The Env configuration of a downstream task rendering only the spec's cameras, in order.
  Result<sim::EnvConfig> env_config(const std::string& task) const;

 private:
  InputBuilder() = default;
  InputSpec spec_;
  std::unique_ptr<normalize::ObservationTransform> transform_;
  std::vector<float> lang_;
  std::string lang_text_;
};

// ---- closed-loop evaluation -------------------------------------------------------------

// ACT's temporal ensembling (Zhao et al. 2023, "Learning Fine-Grained Bimanual Manipulation
// with Low-Cost Hardware"): a chunk of h actions is predicted at every step, and the action
// executed at step t is the weighted mean of the predictions for t of every chunk that covers
// it, weights exp(-m i) with i = 0 the oldest chunk.
class TemporalEnsemble {
 public:
  TemporalEnsemble(int h, int action_dim, double m) : h_(h), a_(action_dim), m_(m) {}
  // The chunk [h, action_dim] predicted at step t (t = 0 starts a new episode).
  void add(int t, const float* chunk);
  // The action of step t (after add(t, ...)): [action_dim].
  std::vector<float> action(int t) const;

 private:
  int h_, a_;
  double m_;
  std::vector<std::pair<int, std::vector<float>>> chunks_;  // (step predicted at, chunk), oldest first
};

struct EvalOptions {
  std::string checkpoint;  // model.safetensors (lpg, lpg_regress, dp, act, lisa), a checkpoint or run directory
  std::string shards;      // the shard set the policy was fine-tuned on
  std::string subset;      // e.g. "lift_ph" or "robomimic_lift_ph"
  std::string task;        // a downstream task (sim::downstream_tasks())
  std::string registry;    // "" = the path recorded by the ingest
  // The paper's protocol by default: 50 episodes of at most 400 control steps from the
  // fixed seeds seed + i (the demonstrations' seeds are 64-bit hashes of the task and
  // attempt, tools/sim/src/robomimic.cc: disjoint from these), proprioception only.
  int episodes = 50;
  uint64_t seed = 1000;  // episode i starts from Env::reset(seed + i)
  int max_steps = 400;   // control steps per episode; 0: the task's own time limit
  // A policy whose inputs include privileged state (InputSpec::privileged_state) is refused
  // unless this is set; its result then says so (EvalResult::privileged_state).
  bool allow_privileged_state = false;
  std::string view;       // "" = the subset's canonical view (every view for a policy that reads several); "all"
  int execute_steps = 8;  // actions of each predicted chunk executed before re-planning
  // ACT's temporal ensembling (Zhao et al. 2023): a chunk predicted at every step, and the
  // action executed is the mean of every earlier chunk's prediction for this step, weighted
  // exp(-m i) with i = 0 the oldest. kAuto: on for act checkpoints, off for the others.
  enum class Ensemble { kAuto, kOn, kOff } ensemble = Ensemble::kAuto;
  double ensemble_m = 0.01;
  trainer::SampleOptions sample;  // DDIM 50 by default; its seed is mixed per prediction
  // Episodes run on this many threads, each with its own Env, inputs and copy of the model.
  // An episode's outcome depends only on its index, so the result (but the wall times) is
  // the same for any count.
  int workers = 1;
};

struct EpisodeOutcome {
  uint64_t seed = 0;
  bool success = false;
  int steps = 0;
  int predictions = 0;
};

struct EvalResult {
  std::string subset, task, view;
  std::string model_kind;  // of the evaluated checkpoint ("" for evaluate_with)
  bool temporal_ensemble = false;
  std::string sampler;  // of a diffusion policy: "ddim-50", "ddpm-1000 clip 1", "ode tol 0.1" ("" otherwise)
  int max_steps = 0;                          // the episodes' step limit
  std::vector<std::string> privileged_state;  // non-empty: not the paper's protocol
  int episodes = 0, successes = 0;
  double success_rate = 0;
  double mean_steps = 0;
  long predictions = 0;
  double ms_per_prediction = 0;  // median wall time of one policy call
  double seconds = 0;            // the whole loop
  std::vector<EpisodeOutcome> per_episode;
  nlohmann::json to_json() const;
};

// A chunk policy: from the inputs of the current observation, up to k Env actions (7 each,
// row-major) to execute before the next call. evaluate_policy's is the trained model.
using ChunkPolicy = std::function<Result<std::vector<float>>(sim::Env& env, const trainer::Inputs<float>& in,
                                                             uint64_t prediction_seed)>;

// Runs opt.episodes episodes of opt.task with the given policy and counts successes.
Result<EvalResult> evaluate_with(const EvalOptions& opt, InputBuilder& inputs, const ChunkPolicy& policy);

// Loads the checkpoint, checks it against the subset's inputs (F, S, T, n_img = the views) and
// evaluates it closed loop.
Result<EvalResult> evaluate_policy(const EvalOptions& opt);

}  // namespace rold::eval
