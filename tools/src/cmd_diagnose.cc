// `rold diagnose ata|lpg`: where a RoLD policy fails, in figures (tools/eval/include/rold/eval/
// diagnose.h, docs/experiments.md "Diagnosing a policy").
#include <cstdio>
#include <memory>

#include "commands.h"
#include "rold/eval/diagnose.h"
#include "rold/shards/file_io.h"

namespace rold::tools {
namespace {

struct DiagnoseFlags {
  eval::AtaDiagnoseOptions ata;
  eval::LpgDiagnoseOptions lpg;
  std::string sampler = "ddim", json_out;
};

int finish(const char* command, const std::string& text, const nlohmann::json& j, const std::string& json_out) {
  std::fputs(text.c_str(), stdout);
  if (!json_out.empty()) {
    Status st = shards::write_file_atomic(json_out, j.dump(2) + "\n");
    if (!st.ok()) return report_failure(command, st);
  }
  return kExitOk;
}

int run_ata(const DiagnoseFlags& f) {
  auto r = eval::diagnose_ata(f.ata);
  if (!r.ok()) return report_failure("diagnose ata", r.status());
  return finish("diagnose ata", r->to_text(), r->to_json(), f.json_out);
}

int run_lpg(DiagnoseFlags f) {
  f.lpg.sample.sampler = trainer::parse_sampler(f.sampler).value();  // CLI checked the name
  auto r = eval::diagnose_lpg(f.lpg);
  if (!r.ok()) return report_failure("diagnose lpg", r.status());
  return finish("diagnose lpg", r->to_text(), r->to_json(), f.json_out);
}

void add_common(CLI::App* app, std::string& checkpoint, std::string& shards, std::string& subset, std::string& view,
                std::string& split, double& val_fraction, std::string& json_out) {
  app->add_option("--checkpoint", checkpoint, "model.safetensors, a checkpoint directory or a run directory")
      ->required();
  app->add_option("--shards", shards, "the shard set the run trained on")->required();
  app->add_option("--subset", subset, "its subset, e.g. lift_ph or robomimic_lift_ph")->required();
  app->add_option("--view", view,
                  "camera view of the image feature, or all: every view's, side by side in the manifest schema's "
                  "order (default: the subset's canonical view; all for a policy fine-tuned with data.all_views, "
                  "n_img > 1, as rold eval)");
  app->add_option("--split", split,
                  "the windows' episodes: val (held out by the run's split, default), train or all")
      ->check(CLI::IsMember({"val", "train", "all"}));
  app->add_option("--val-fraction", val_fraction,
                  "the split's val_fraction (default: the checkpoint's, else 0.05)")
      ->check(CLI::Range(0.0, 1.0));
  app->add_option("--json", json_out, "write the figures as JSON");
}

}  // namespace

void add_diagnose_command(CLI::App& root, Action* action) {
  auto f = std::make_shared<DiagnoseFlags>();
  CLI::App* app = root.add_subcommand("diagnose", "Where a RoLD policy fails: its ATA's and its LPG's figures");
  app->require_subcommand(1);

  CLI::App* ata = app->add_subcommand(
      "ata", "The ATA's reconstruction of held-out demo chunks (vs the mean chunk) and the demos replayed from their "
             "seeds with reconstructed chunks (vs the raw actions)");
  eval::AtaDiagnoseOptions& a = f->ata;
  add_common(ata, a.checkpoint, a.shards, a.subset, a.view, a.split, a.val_fraction, f->json_out);
  ata->add_option("--hdf5", a.hdf5,
                  "the robomimic HDF5 file the subset was ingested from, written with demo seeds (rold sim "
                  "downstream): replay its demos");
  ata->add_option("--task", a.task, "the downstream task (default: from the subset's name)");
  ata->add_option("--episodes", a.episodes, "demos of the file replayed (its first; default 10)")
      ->check(CLI::Range(0, 100000));
  ata->add_option("--execute", a.execute, "actions of each reconstructed chunk executed (default 8)")
      ->check(CLI::Range(1, 100000));
  ata->add_flag("--closed-loop", a.closed_loop,
                "also replay with the ATA conditioned on the Env's own observation (every view it reads, rendered) "
                "instead of the stored one");
  ata->add_option("--registry", a.registry, "closed loop: the ingest's registry (default: the path it recorded)");
  ata->callback([f, action] { *action = [f] { return run_ata(*f); }; });

  CLI::App* lpg = app->add_subcommand(
      "lpg", "The LPG's sampled latents decoded against held-out demo chunks, next to the ATA's reconstruction, the "
             "mean chunk and the LPG given another episode's observation; latent distances");
  eval::LpgDiagnoseOptions& l = f->lpg;
  add_common(lpg, l.checkpoint, l.shards, l.subset, l.view, l.split, l.val_fraction, f->json_out);
  lpg->add_option("--windows", l.windows, "at most this many windows, spread over the split (default 256)")
      ->check(CLI::Range(1, 1000000));
  lpg->add_option("--samples", l.samples, "latents sampled per window (default 4)")->check(CLI::Range(1, 1000));
  lpg->add_option("--sampler", f->sampler, "ddim, ddpm, ode or dpm2m")
      ->check(CLI::IsMember(
          std::vector<std::string>(std::begin(trainer::kSamplerNames), std::end(trainer::kSamplerNames))));
  lpg->add_option("--steps", l.sample.steps, "steps of ddim or dpm2m (default 50)")->check(CLI::Range(1, 1000));
  lpg->add_option("--tol", l.sample.tol, "relative/absolute tolerance of ode (default 0.1)")
      ->check(CLI::PositiveNumber);
  lpg->add_option("--seed", l.sample.seed, "seed of the samples and of the wrong-observation pairing (default 0)");
  lpg->callback([f, action] { *action = [f] { return run_lpg(*f); }; });
}

}  // namespace rold::tools
