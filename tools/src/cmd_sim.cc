// `rold sim`: the MuJoCo simulation. generate (the synthetic Open-X-style corpus as TFDS
// directories), downstream (robomimic HDF5 demos), rollout (closed-loop success rate),
// registry (the ingest registry of the corpus), list.
#include <chrono>
#include <cstdio>
#include <filesystem>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "commands.h"
#include "rold/sim/corpus.h"
#include "rold/sim/robomimic.h"
#include "rold/sim/rollout.h"
#include "rold/sim/scene.h"

namespace rold::tools {
namespace {

struct GenerateFlags {
  std::string preset = "default", output;
  int episodes = 0, workers = 2;
  uint64_t seed = 0;
  std::vector<std::string> subsets;
  bool quiet = false;
};

int run_generate(const GenerateFlags& f) {
  auto preset = sim::find_preset(f.preset);
  if (!preset.ok()) return report_failure("sim generate", preset.status());
  sim::GenerateOptions o;
  o.output = f.output;
  o.preset = *preset;
  o.episodes_override = f.episodes;
  o.seed = f.seed;
  o.workers = f.workers;
  o.only = f.subsets;
  o.progress = !f.quiet;
  auto r = sim::generate_corpus(o);
  if (!r.ok()) return report_failure("sim generate", r.status());
  int kept = 0, excluded = 0, episodes = 0;
  uint64_t bytes = 0;
  for (const auto& s : r->subsets) {
    (s.include ? kept : excluded)++;
    episodes += s.episodes;
    bytes += s.bytes;
  }
  std::printf("rold sim generate: preset %s: %d kept + %d excluded subsets, %d episodes, %ld steps, %.1f MiB in %s\n",
              o.preset.name.c_str(), kept, excluded, episodes, r->control_steps, bytes / 1048576.0, f.output.c_str());
  std::printf("  %.1f s, %ld frames (%.0f frames/s), %.0f control steps/s, %.0f physics steps/s (2 workers share the cores)\n",
              r->seconds, r->frames, r->frames / r->seconds, r->control_steps / r->seconds, r->physics_steps / r->seconds);
  std::printf("  registry: %s/registry.yaml (same as configs/sim-oxe24.yaml); summary: %s/sim_corpus.json\n",
              f.output.c_str(), f.output.c_str());
  return kExitOk;
}

struct DownstreamFlags {
  std::string output;
  std::vector<std::string> tasks;
  int demos = 20;
  uint64_t seed = 0;
  bool no_images = false;
};

int run_downstream(const DownstreamFlags& f) {
  sim::DownstreamOptions o;
  o.output = f.output;
  o.tasks = f.tasks;
  o.demos = f.demos;
  o.seed = f.seed;
  o.images = !f.no_images;
  const auto t0 = std::chrono::steady_clock::now();
  auto r = sim::write_downstream(o);
  if (!r.ok()) return report_failure("sim downstream", r.status());
  for (const auto& rep : *r)
    std::printf("  %-48s %3d demos %6d samples (expert %d/%d successful)\n", rep.path.c_str(), rep.demos, rep.samples,
                rep.expert_successes, rep.attempts);
  std::printf("rold sim downstream: %zu files in %.1f s\n", r->size(),
              std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  return kExitOk;
}

struct RolloutFlags {
  std::string task = "lift", policy = "expert", embodiment, frames;
  int episodes = 50;
  uint64_t seed = 0;
  double noise = 0.05, pause = 0.0, rot_noise = 0.02;
};

int run_rollout(const RolloutFlags& f) {
  if (f.policy != "expert")
    return report_failure("sim rollout", invalid_argument("policy '" + f.policy + "': only 'expert' is built in"));
  sim::EnvConfig cfg;
  const auto& ds = sim::downstream_tasks();
  if (f.embodiment.empty() && std::find(ds.begin(), ds.end(), f.task) != ds.end()) {
    auto c = sim::downstream_env_config(f.task, !f.frames.empty());
    if (!c.ok()) return report_failure("sim rollout", c.status());
    cfg = *c;
  } else {
    auto fam = sim::parse_task_family(f.task);
    if (!fam.ok()) return report_failure("sim rollout", fam.status());
    auto e = sim::find_embodiment(f.embodiment.empty() ? "sim_panda" : f.embodiment);
    if (!e.ok()) return report_failure("sim rollout", e.status());
    cfg.embodiment = (*e)->name;
    cfg.task = *fam;
    cfg.action = sim::default_action_spec(**e);
    if (!f.frames.empty()) cfg.cameras = {{(*e)->cameras.front(), 128, 128}};
  }
  auto env = sim::Env::create(cfg);
  if (!env.ok()) return report_failure("sim rollout", env.status());
  sim::RolloutOptions ro;
  ro.noise.sigma = f.noise;
  ro.noise.pause_prob = f.pause;
  ro.noise.rot_sigma = f.rot_noise;
  ro.keep_observations = false;
  int ok = 0;
  double steps = 0;
  const auto t0 = std::chrono::steady_clock::now();
  for (int i = 0; i < f.episodes; ++i) {
    ro.keep_observations = !f.frames.empty() && i == 0;
    auto rec = sim::run_expert_episode(**env, sim::derive_seed(f.seed, "rollout", i), ro);
    if (!rec.ok()) return report_failure("sim rollout", rec.status());
    ok += rec->success ? 1 : 0;
    steps += rec->steps;
    if (ro.keep_observations) {
      std::filesystem::create_directories(f.frames);
      for (size_t t = 0; t < rec->observations.size(); ++t) {
        const sim::Image& im = rec->observations[t].images[0];
        cv::Mat rgb(im.height, im.width, CV_8UC3, const_cast<uint8_t*>(im.rgb.data())), bgr;
        cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
        char name[64];
        std::snprintf(name, sizeof name, "/step_%03zu.png", t);
        cv::imwrite(f.frames + name, bgr);
      }
      std::printf("  frames of episode 0: %s/step_*.png (%zu) '%s'\n", f.frames.c_str(), rec->observations.size(),
                  rec->instruction.c_str());
    }
  }
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::printf("rold sim rollout: task %s, embodiment %s, policy %s: success %d/%d = %.2f (mean %.1f steps, limit %d, "
              "%.1f s)\n",
              f.task.c_str(), cfg.embodiment.c_str(), f.policy.c_str(), ok, f.episodes,
              f.episodes ? static_cast<double>(ok) / f.episodes : 0.0, f.episodes ? steps / f.episodes : 0.0,
              (*env)->max_steps(), secs);
  return kExitOk;
}

int run_list() {
  std::printf("embodiments:\n");
  for (const auto& e : sim::embodiments())
    std::printf("  %-18s %-14s %5.1f Hz  gripper %.3f m  %s\n", e.name.c_str(), sim::control_kind_name(e.control),
                e.default_hz, 2 * e.finger_open_half, e.robot.c_str());
  std::printf("tasks:");
  for (auto t : sim::all_task_families()) std::printf(" %s", sim::task_family_name(t));
  std::printf("\ndownstream tasks:");
  for (const auto& t : sim::downstream_tasks()) std::printf(" %s", t.c_str());
  std::printf("\nsubsets:\n");
  for (const auto& s : sim::corpus_subsets())
    std::printf("  %-36s %-8s %-17s %-22s %5.1f Hz  imitates %s\n", s.name.c_str(), s.include ? "kept" : "EXCLUDE",
                s.embodiment.c_str(), sim::action_kind_name(s.action.kind), s.hz, s.imitates.c_str());
  return kExitOk;
}

}  // namespace

void add_sim_command(CLI::App& root, Action* action) {
  CLI::App* sim = root.add_subcommand("sim", "MuJoCo simulation: synthetic corpora, downstream demos, rollouts");
  sim->require_subcommand(1);

  auto g = std::make_shared<GenerateFlags>();
  CLI::App* gen = sim->add_subcommand("generate", "Write the synthetic Open-X-style corpus (TFDS directories)");
  gen->add_option("--preset", g->preset, "oxe24, tiny, default or full")->check(CLI::IsMember({"oxe24", "tiny", "default", "full"}));
  gen->add_option("-o,--output", g->output, "Output directory")->required();
  gen->add_option("--episodes", g->episodes, "Episodes per kept subset (overrides the preset)")->check(CLI::PositiveNumber);
  gen->add_option("--seed", g->seed, "Seed");
  gen->add_option("--workers", g->workers, "Worker threads (one renderer each)")->check(CLI::Range(1, 8));
  gen->add_option("--subsets", g->subsets, "Only these subsets")->delimiter(',');
  gen->add_flag("-q,--quiet", g->quiet, "No progress lines");
  gen->callback([g, action] { *action = [g] { return run_generate(*g); }; });

  auto d = std::make_shared<DownstreamFlags>();
  CLI::App* down = sim->add_subcommand("downstream", "Write PH/MH robomimic HDF5 demos of the downstream tasks");
  down->add_option("-o,--output", d->output, "Output directory")->required();
  down->add_option("--tasks", d->tasks, "Tasks (lift, can, insertion, button, drawer, square, assembly, hammer, bin)")->delimiter(',');
  down->add_option("--demos", d->demos, "Demos per file")->check(CLI::PositiveNumber);
  down->add_option("--seed", d->seed, "Seed");
  down->add_flag("--no-images", d->no_images, "Low-dimensional observations only");
  down->callback([d, action] { *action = [d] { return run_downstream(*d); }; });

  auto r = std::make_shared<RolloutFlags>();
  CLI::App* roll = sim->add_subcommand("rollout", "Closed-loop episodes; reports the success rate");
  roll->add_option("--task", r->task, "Downstream task or task family");
  roll->add_option("--policy", r->policy, "Policy (expert)");
  roll->add_option("--embodiment", r->embodiment, "Embodiment (default: the downstream Panda)");
  roll->add_option("--episodes", r->episodes, "Episodes")->check(CLI::PositiveNumber);
  roll->add_option("--seed", r->seed, "Seed");
  roll->add_option("--noise", r->noise, "Expert noise (fraction of the per-step motion limit)");
  roll->add_option("--pause", r->pause, "Expert pause probability per step");
  roll->add_option("--rot-noise", r->rot_noise, "Expert noise on roll/pitch/yaw, radians per step (default 0.02; "
                   "the downstream PH demos use --noise 0.04 --rot-noise 0.01)");
  roll->add_option("--frames", r->frames, "Save the first episode's camera frames as PNG here");
  roll->callback([r, action] { *action = [r] { return run_rollout(*r); }; });

  CLI::App* reg = sim->add_subcommand("registry", "Print the ingest registry of the corpus (configs/sim-oxe24.yaml)");
  reg->callback([action] {
    *action = [] {
      std::fputs(sim::corpus_registry_yaml().c_str(), stdout);
      return static_cast<int>(kExitOk);
    };
  });
  CLI::App* list = sim->add_subcommand("list", "List embodiments, tasks and subsets");
  list->callback([action] { *action = [] { return run_list(); }; });
}

}  // namespace rold::tools
