// `rold demo`: the main job end to end on built-in data. Generate the simulated Open-X-style
// corpus and the downstream lift demonstrations (MuJoCo), train the image encoder on the
// corpus's frames and ingest both with it, pre-train the ATA and the LPG, fine-tune on lift
// from pixels and proprioception, evaluate the policy in closed loop under the paper's
// protocol, serve the checkpoints over DDS and draw the t-SNE of streamed latents, write a
// report.
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <thread>

#include <nlohmann/json.hpp>

#include "commands.h"
#include "rold/eval/eval.h"
#include "rold/ingest/pipeline.h"
#include "rold/server/client.h"
#include "rold/server/service.h"
#include "rold/shards/file_io.h"
#include "rold/sim/corpus.h"
#include "rold/sim/robomimic.h"
#include "rold/trainer/checkpoint_dir.h"
#include "rold/trainer/encoder_train.h"
#include "rold/trainer/run.h"
#include "rold/tsne/latents_csv.h"
#include "rold/tsne/plot.h"
#include "rold/tsne/tsne.h"

namespace rold::tools {
namespace {
namespace fs = std::filesystem;
using nlohmann::json;

struct DemoFlags {
  std::string output = "rold-demo";
  std::string configs;  // folder with robomimic.yaml and demo/*.yaml
  std::string sim_preset = "default";
  int demos = 30;     // downstream lift demonstrations
  int64_t steps = 0;  // > 0: steps of every training phase and of the encoder (default: the demo configs')
  int64_t encoder_steps = 400;  // of the image encoder (autoencoder objective, batch 48)
  int eval_episodes = 20;
  int latents = 2000;  // of the pre-training corpus, streamed by the DDS service, for t-SNE
  bool force = false, quiet = false;
};

std::string find_configs(const std::string& flag) {
  if (!flag.empty()) return flag;
  for (const char* c : {"configs", ROLD_SOURCE_DIR "/configs"})
    if (fs::exists(std::string(c) + "/demo/ata.yaml")) return c;
  return "configs";
}

class Clock {
 public:
  double lap() {
    auto now = std::chrono::steady_clock::now();
    double s = std::chrono::duration<double>(now - last_).count();
    last_ = now;
    return s;
  }
  double total() const { return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count(); }

 private:
  std::chrono::steady_clock::time_point start_ = std::chrono::steady_clock::now(), last_ = start_;
};

int run_demo(const DemoFlags& f) {
  const std::string out = f.output, configs = find_configs(f.configs);
  // Without --force an existing output is continued: finished stages are kept (simulation
  // and ingest are deterministic, a finished ingest or training run changes nothing) and an
  // interrupted training run resumes.
  const bool resuming = fs::exists(out + "/report.json") || fs::exists(out + "/sim");
  if (fs::exists(out) && f.force) fs::remove_all(out);
  fs::create_directories(out);
  if (resuming && !f.force) std::printf("rold demo: continuing in %s (--force starts over)\n", out.c_str());
  Clock clock;
  json report = {{"output", fs::absolute(out).string()}, {"stages", json::object()}};
  auto stage_done = [&](const std::string& name, json j) {
    j["seconds"] = clock.lap();
    std::printf("rold demo: %s done in %.1f s\n", name.c_str(), j["seconds"].get<double>());
    std::fflush(stdout);
    report["stages"][name] = j;
  };

  // 1. The simulated corpus in TFDS/RLDS layout, and downstream demonstrations as robomimic HDF5.
  std::printf("rold demo: [1/8] simulating the '%s' Open-X-style corpus (MuJoCo)\n", f.sim_preset.c_str());
  sim::GenerateOptions g;
  g.output = out + "/sim/oxe";
  auto preset = sim::find_preset(f.sim_preset);
  if (!preset.ok()) return report_failure("demo", preset.status());
  g.preset = preset.value();
  g.progress = !f.quiet;
  sim::DownstreamOptions d;
  d.output = out + "/sim/downstream";
  d.tasks = {"lift"};
  d.demos = f.demos;
  const std::string done_marker = out + "/sim/done.json";
  if (!fs::exists(done_marker)) {
    fs::remove_all(out + "/sim");
    auto gen = sim::generate_corpus(g);
    if (!gen.ok()) return report_failure("demo", gen.status());
    int episodes = 0;
    for (const auto& s : gen.value().subsets) episodes += s.episodes;
    auto down = sim::write_downstream(d);
    if (!down.ok()) return report_failure("demo", down.status());
    json sj = {{"preset", f.sim_preset},
               {"subsets", gen.value().subsets.size()},
               {"episodes", episodes},
               {"frames", gen.value().frames},
               {"downstream_files", down.value().size()}};
    if (Status st = shards::write_file_atomic(done_marker, sj.dump(2) + "\n"); !st.ok())
      return report_failure("demo", st);
  }
  auto sim_done = shards::read_file(done_marker);
  json sim_json = sim_done.ok() ? json::parse(sim_done.value(), nullptr, false) : json();
  if (sim_json.value("preset", std::string()) != f.sim_preset)
    return report_failure("demo", invalid_argument(out + " was simulated with --sim-preset " +
                                                   sim_json.value("preset", std::string("?")) +
                                                   "; pass the same preset, or --force to start over"));
  stage_done("simulate", sim_json);

  // 2. The image encoder, trained on the corpus's frames (ingested once with the built-in
  // encoder, which keeps the JPEGs): the built-in one keeps too little of where the cube is
  // for a policy that sees only pixels (docs/experiments.md).
  std::printf("rold demo: [2/8] training the image encoder on the corpus's frames\n");
  std::fflush(stdout);
  ingest::IngestOptions io;
  io.registry = g.output + "/registry.yaml";
  io.input = g.output;
  io.output = out + "/shards/oxe-frames";
  io.progress = f.quiet ? nullptr : stderr;
  auto frames = ingest::run_ingest(io);
  if (!frames.ok()) return report_failure("demo", frames.status());
  // The demo's data is simulated here: a record rold cannot read back is an error, not a warning.
  if (Status st = ingest::refuse_data_loss(*frames); !st.ok()) return report_failure("demo", st);
  trainer::EncoderTrainOptions enc_opt;
  enc_opt.shards = io.output;
  enc_opt.output = out + "/encoder/encoder.safetensors";
  enc_opt.steps = f.steps > 0 ? f.steps : f.encoder_steps;
  enc_opt.threads = 2;
  fs::create_directories(out + "/encoder");
  auto enc = trainer::train_image_encoder(enc_opt, [&](const std::string& line) {
    if (!f.quiet) std::fprintf(stderr, "%s\n", line.c_str());
  });
  if (!enc.ok()) return report_failure("demo", enc.status());
  stage_done("encoder", {{"output", enc_opt.output},
                         {"objective", trainer::encoder_objective_name(enc_opt.objective)},
                         {"steps", enc.value().step},
                         {"frames", enc.value().frames},
                         {"loss", enc.value().loss}});

  // 3. Ingest both with it (the registry of the corpus is written next to it).
  std::printf("rold demo: [3/8] ingesting the corpus and the downstream demonstrations (trained encoder)\n");
  io.image_encoder = "trained:" + enc_opt.output;
  io.output = out + "/shards/oxe";
  auto rep = ingest::run_ingest(io);
  if (!rep.ok()) return report_failure("demo", rep.status());
  if (Status st = ingest::refuse_data_loss(*rep); !st.ok()) return report_failure("demo", st);
  std::printf("%s", ingest::summarize_report(rep.value()).c_str());
  ingest::IngestOptions id = io;
  id.registry = configs + "/robomimic.yaml";
  id.input = d.output;
  id.output = out + "/shards/downstream";
  id.subsets = {"robomimic_lift_ph"};
  auto rep2 = ingest::run_ingest(id);
  if (!rep2.ok()) return report_failure("demo", rep2.status());
  if (Status st = ingest::refuse_data_loss(*rep2); !st.ok()) return report_failure("demo", st);
  json excluded = json::array();
  for (const auto& [name, s] : rep.value()["subsets"].items())
    if (s.value("excluded", false))
      excluded.push_back({{"subset", name},
                          {"kind", s.value("exclude_kind", std::string())},
                          {"reason", s.value("reason", std::string())}});
  stage_done("ingest",
             {{"oxe", rep.value()["totals"]}, {"downstream", rep2.value()["totals"]}, {"excluded_subsets", excluded}});

  // 4-6. Pre-train the ATA, then the LPG; fine-tune both on lift.
  const std::string runs = out + "/runs";
  struct Stage {
    const char* name;
    const char* config;
    std::vector<std::string> sets;
  };
  std::vector<Stage> stages = {
      {"pretrain_ata", "ata.yaml", {"run=" + runs + "/ata", "data.shards=" + io.output}},
      {"pretrain_lpg", "lpg.yaml", {"run=" + runs + "/lpg", "data.shards=" + io.output, "init.ata=" + runs + "/ata"}},
      {"finetune",
       "finetune.yaml",
       {"run=" + runs + "/finetune", "data.shards=" + id.output, "init.ata=" + runs + "/ata",
        "init.lpg=" + runs + "/lpg"}},
  };
  int k = 4;
  for (auto& s : stages) {
    if (f.steps > 0) {
      s.sets.push_back("train.steps=" + std::to_string(f.steps));
      s.sets.push_back("train.finetune_ata_steps=" + std::to_string(f.steps));
    }
    std::printf("rold demo: [%d/8] %s (%s/demo/%s)\n", k++, s.name, configs.c_str(), s.config);
    std::fflush(stdout);
    auto cfg = load_train_config(configs + "/demo/" + s.config, s.sets);
    if (!cfg.ok()) return report_failure("demo", cfg.status());
    int rc = run_train(cfg.value(), false, f.quiet, "demo");
    if (rc != kExitOk) return rc;
    auto st = shards::read_file(cfg.value().run_dir + "/status.json");
    json status = st.ok() ? json::parse(st.value(), nullptr, false) : json();
    if (status.value("state", std::string()) != "finished")
      return report_failure(
          "demo",
          Status(StatusCode::kCancelled,
                 std::string(s.name) + " stopped before its end; run `rold demo` again (without --force) to continue"));
    stage_done(s.name, {{"run", cfg.value().run_dir}, {"status", status}});
  }

  // 7. The fine-tuned policy in closed loop on the simulated lift task (DDIM-50), under the
  // paper's protocol: pixels (both cameras) and proprioception, no object state.
  json eval_json = nullptr;
  if (f.eval_episodes > 0) {
    std::printf("rold demo: [7/8] evaluating the fine-tuned policy on lift in closed loop (%d episodes, DDIM-50)\n",
                f.eval_episodes);
    std::fflush(stdout);
    eval::EvalOptions eo;
    eo.checkpoint = runs + "/finetune";  // its newest good checkpoint
    eo.shards = id.output;
    eo.subset = "robomimic_lift_ph";
    eo.task = "lift";
    eo.registry = id.registry;
    eo.episodes = f.eval_episodes;
    eo.workers = 2;  // the same result for any number (docs/sim.md)
    auto ev = eval::evaluate_policy(eo);
    if (!ev.ok()) return report_failure("demo", ev.status());
    eval_json = ev.value().to_json();
    if (Status st = shards::write_file_atomic(out + "/eval.json", eval_json.dump(2) + "\n"); !st.ok())
      return report_failure("demo", st);
    std::printf(
        "rold demo: lift success %d/%d (%.0f%%) in at most %d steps, %.1f ms per action chunk (from pixels and "
        "proprioception, the paper's protocol)\n",
        ev.value().successes, ev.value().episodes, 100.0 * ev.value().success_rate, ev.value().max_steps,
        ev.value().ms_per_prediction);
    stage_done("evaluate", {{"checkpoint", eo.checkpoint},
                            {"successes", ev.value().successes},
                            {"episodes", ev.value().episodes},
                            {"success_rate", ev.value().success_rate},
                            {"max_steps", ev.value().max_steps},
                            {"privileged_state", ev.value().privileged_state},
                            {"ms_per_prediction", ev.value().ms_per_prediction}});
  }

  // 7. Serve the checkpoints over DDS (loopback, a partition of this process), stream the
  // latents of the pre-training corpus from the pre-trained ATA, and draw their t-SNE.
  if (f.latents > 0) {
    std::printf("rold demo: [8/8] serving %s over DDS; %d latents of the corpus; t-SNE\n", runs.c_str(), f.latents);
    std::fflush(stdout);
    auto ata = trainer::find_checkpoint(runs + "/ata");
    if (!ata.ok()) return report_failure("demo", ata.status());
    server::ServiceOptions so;
    so.checkpoints_dir = runs;
    so.shards_dir = out + "/shards";
    so.dds.partition = "rold-demo-" + std::to_string(::getpid());
    so.log = false;
    server::Service service(so);
    if (Status st = service.start(); !st.ok()) return report_failure("demo", st);
    Status run_status;
    std::thread loop([&] { run_status = service.run(); });
    server::ClientOptions co;
    co.dds = so.dds;
    co.client_id = "rold-demo";
    tsne::LatentsTable table;
    size_t served = 0;
    Status st = [&]() -> Status {
      ROLD_ASSIGN_OR_RETURN(auto client, server::Client::connect(co));
      ROLD_ASSIGN_OR_RETURN(auto list, client->checkpoints(100));
      served = list.size();
      server::LatentsQuery q;
      q.shard_set = "oxe";
      q.n = static_cast<uint32_t>(f.latents);
      const std::string id = fs::relative(ata.value().dir, fs::absolute(runs)).generic_string();
      ROLD_ASSIGN_OR_RETURN(auto r, client->latents(id, q));
      add_latent_rows(&table, r.labels, r.z, r.dz);
      return Status::ok_status();
    }();
    service.stop();
    loop.join();
    if (!st.ok()) return report_failure("demo", st);
    const std::string csv = out + "/latents.csv", png = out + "/tsne.png";
    if (Status w = shards::write_file_atomic(csv, tsne::format_latents_csv(table)); !w.ok())
      return report_failure("demo", w);
    auto t = tsne::run_tsne(table.z, table.rows(), table.dim, tsne::TsneOptions{});
    if (!t.ok()) return report_failure("demo", t.status());
    tsne::PlotOptions po;
    po.title = "t-SNE of " + std::to_string(table.rows()) + " ATA latents of the pre-training corpus, by subset";
    if (Status w = tsne::write_scatter_png(png, t.value().y, table.subset, po); !w.ok())
      return report_failure("demo", w);
    stage_done("serve_latents_tsne",
               {{"checkpoints_served", served}, {"latents", table.rows()}, {"csv", csv}, {"png", png}});
  }

  report["seconds"] = clock.total();
  const std::string rp = out + "/report.json";
  if (Status st = shards::write_file_atomic(rp, report.dump(2) + "\n"); !st.ok()) return report_failure("demo", st);
  std::printf(
      "\nrold demo: the main job took %.0f s.\n"
      "  shards:      %s/shards/{oxe,downstream} (rold inspect, rold verify)\n"
      "  checkpoints: %s/{ata,lpg,finetune}/step-*/ (latest, best-<phase>)\n"
      "  plots:       %s/*/loss.png\n"
      "  evaluation:  %s/eval.json\n"
      "  latents:     %s/latents.csv, t-SNE %s/tsne.png\n"
      "  report:      %s\n",
      report["seconds"].get<double>(), out.c_str(), runs.c_str(), runs.c_str(), out.c_str(), out.c_str(), out.c_str(),
      rp.c_str());
  return kExitOk;
}

}  // namespace

void add_demo_command(CLI::App& root, Action* action) {
  auto f = std::make_shared<DemoFlags>();
  CLI::App* c = root.add_subcommand(
      "demo", "Run the main job on built-in simulated data: simulate, ingest, pre-train, fine-tune, evaluate");
  c->add_option("-o,--output", f->output, "Output directory");
  c->add_option("--configs", f->configs,
                "Folder with robomimic.yaml and demo/*.yaml (default: ./configs, else the source tree's)");
  c->add_option("--sim-preset", f->sim_preset, "Simulated corpus preset: tiny, default, oxe24, full");
  c->add_option("--demos", f->demos, "Downstream lift demonstrations")->check(CLI::PositiveNumber);
  c->add_option("--steps", f->steps, "Steps of every training phase and of the image encoder (default: the demo configs')")
      ->check(CLI::PositiveNumber);
  c->add_option("--encoder-steps", f->encoder_steps, "Steps of the image encoder's training (default 400)")
      ->check(CLI::PositiveNumber);
  c->add_option("--eval-episodes", f->eval_episodes, "Closed-loop evaluation episodes")->check(CLI::NonNegativeNumber);
  c->add_option("--latents", f->latents, "Latents of the corpus streamed over DDS for the t-SNE picture (0: skip)")
      ->check(CLI::NonNegativeNumber);
  c->add_flag("--force", f->force, "Start over: replace an existing output (default: continue it)");
  c->add_flag("--quiet", f->quiet, "No progress lines");
  c->callback([f, action] { *action = [f] { return run_demo(*f); }; });
}

}  // namespace rold::tools
