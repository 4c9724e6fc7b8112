// `rold eval`: a trained policy in closed loop in a MuJoCo downstream task, fed the inputs
// it was trained on (tools/eval/include/rold/eval/eval.h, docs/sim.md).
#include <cstdio>
#include <memory>

#include "commands.h"
#include "rold/eval/eval.h"
#include "rold/shards/file_io.h"

namespace rold::tools {
namespace {

struct EvalFlags {
  eval::EvalOptions options;
  std::string sampler = "ddim", ensemble = "auto", json_out;
};

int run_eval_command(EvalFlags f) {
  f.options.sample.sampler = trainer::parse_sampler(f.sampler).value();  // CLI checked the name
  f.options.ensemble = f.ensemble == "on"    ? eval::EvalOptions::Ensemble::kOn
                       : f.ensemble == "off" ? eval::EvalOptions::Ensemble::kOff
                                             : eval::EvalOptions::Ensemble::kAuto;
  auto r = eval::evaluate_policy(f.options);
  if (!r.ok()) return report_failure("eval", r.status());
  const eval::EvalResult& e = r.value();
  std::printf(
      "rold eval: %s on %s (view %s): success %d/%d = %.2f, mean %.1f steps, %.2f ms per prediction "
      "(%ld predictions, %.1f s, %.2f episodes/s)\n",
      e.subset.c_str(), e.task.c_str(), e.view.c_str(), e.successes, e.episodes, e.success_rate, e.mean_steps,
      e.ms_per_prediction, e.predictions, e.seconds, e.seconds > 0 ? e.episodes / e.seconds : 0.0);
  if (!e.privileged_state.empty())
    std::printf("rold eval: NOT the paper's protocol: the policy reads privileged state (%s)\n",
                e.privileged_state.front().c_str());
  if (!f.json_out.empty()) {
    Status st = shards::write_file_atomic(f.json_out, e.to_json().dump(2));
    if (!st.ok()) return report_failure("eval", st);
  }
  return kExitOk;
}

}  // namespace

void add_eval_command(CLI::App& root, Action* action) {
  auto f = std::make_shared<EvalFlags>();
  eval::EvalOptions& o = f->options;
  CLI::App* app = root.add_subcommand("eval", "A trained policy in closed loop in a MuJoCo downstream task");
  app->add_option("--checkpoint", o.checkpoint,
                  "model.safetensors (lpg, lpg_regress, dp, act, lisa), a checkpoint directory or a run directory (its "
                  "newest good checkpoint)")
      ->required();
  app->add_option("--shards", o.shards, "the shard set the policy was fine-tuned on")->required();
  app->add_option("--subset", o.subset, "its subset, e.g. lift_ph or robomimic_lift_ph")->required();
  app->add_option("--task", o.task, "downstream task (docs/sim.md): lift, can, insertion, button, drawer, square, assembly, hammer, bin")->required();
  app->add_option("--registry", o.registry, "the ingest's registry (default: the path its manifest records)");
  app->add_option("--view", o.view, "camera view of the image feature, or all (default: the subset's canonical view; every view for a policy fine-tuned with data.all_views)");
  app->add_option("--episodes", o.episodes, "episodes (default 50, the paper's)")->check(CLI::Range(1, 100000));
  app->add_option("--seed", o.seed, "episode i resets the Env with seed + i (default 1000)");
  app->add_option("--max-steps", o.max_steps,
                  "control steps per episode (default 400, the paper's; 0: the task's own limit)")
      ->check(CLI::Range(0, 1000000));
  app->add_flag("--allow-privileged-state", o.allow_privileged_state,
                "evaluate a policy whose state input includes the object's pose (refused by default: the "
                "paper's protocol is proprioception only); the result says so");
  app->add_option("--ensemble", f->ensemble, "temporal ensembling of chunks (ACT's): auto (on for act), on, off")
      ->check(CLI::IsMember({"auto", "on", "off"}));
  app->add_option("--ensemble-m", o.ensemble_m, "the ensembling weights' decay m in exp(-m i) (default 0.01)")
      ->check(CLI::NonNegativeNumber);
  app->add_option("--sampler", f->sampler, "ddim, ddpm, ode or dpm2m")
      ->check(CLI::IsMember(
          std::vector<std::string>(std::begin(trainer::kSamplerNames), std::end(trainer::kSamplerNames))));
  app->add_option("--steps", o.sample.steps, "steps of ddim or dpm2m")->check(CLI::Range(1, 100000));
  app->add_option("--clip-sample", o.sample.clip.clip_range,
                  "ddpm and ddim: clip each predicted x0 (latent or chunk) to [-R, R], as diffusers' schedulers "
                  "do by default with R = 1 (default: no clipping)")
      ->check(CLI::PositiveNumber)
      ->each([&o](const std::string&) { o.sample.clip.clip_sample = true; });
  app->add_option("--tol", o.sample.tol, "relative/absolute tolerance of ode (default 0.1)")
      ->check(CLI::PositiveNumber);
  app->add_option("--threads", o.sample.threads,
                  "threads of the inference session (default 1; 2 pays at d=512 on free cores)")
      ->check(CLI::Range(0, 64));
  app->add_option("--workers", o.workers,
                  "episodes run in parallel, each worker with its own Env and copy of the model (default 1); the "
                  "result is the same for any count, the wall time per prediction is measured under their load")
      ->check(CLI::Range(1, 64));
  app->add_option("--execute", o.execute_steps, "actions of each predicted chunk executed before re-planning")
      ->check(CLI::Range(1, 100000));
  app->add_flag("--zero-latent", o.sample.zero_latent,
                "lpg: decode z = 0 with the policy's ATA instead of sampling the LPG (ACT's inference): what the "
                "LPG adds, in closed loop");
  app->add_option("--json", f->json_out, "write the result (per episode too) as JSON");
  app->callback([f, action] { *action = [f] { return run_eval_command(*f); }; });
}

}  // namespace rold::tools
