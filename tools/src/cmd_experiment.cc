// `rold experiment`: the paper's Table 1 as one resumable command (rold/experiment/experiment.h,
// docs/experiments.md).
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <memory>

#include "commands.h"
#include "rold/experiment/experiment.h"
#include "rold/shards/file_io.h"
#include "rold/shards/hash.h"

namespace rold::tools {
namespace {
namespace fs = std::filesystem;

struct ExperimentFlags {
  std::string config, output, only, registry;
};

// The code a cell ran with: the hash of this executable.
Result<std::string> code_fingerprint() {
  ROLD_ASSIGN_OR_RETURN(std::string exe, shards::read_file("/proc/self/exe"));
  return shards::hex64(shards::fnv1a64(exe));
}

int run_experiment_command(const ExperimentFlags& f) {
  auto cfg = experiment::ExperimentConfig::from_yaml(f.config);
  if (!cfg.ok()) return report_failure("experiment", cfg.status());
  if (!f.registry.empty()) cfg->registry = f.registry;
  if (cfg->registry.empty())
    for (const char* c : {"configs/robomimic.yaml", ROLD_SOURCE_DIR "/configs/robomimic.yaml"})
      if (fs::exists(c)) {
        cfg->registry = c;
        break;
      }
  auto only = experiment::parse_selection(f.only, cfg.value());
  if (!only.ok()) return report_failure("experiment", only.status());
  auto code = code_fingerprint();
  if (!code.ok()) return report_failure("experiment", code.status());
  // SIGTERM/SIGINT stop at the next safe point: inside a training run its next checkpoint
  // (rold train's own handler), elsewhere before the next cell or in the encoder's training.
  StopSignals signals;
  experiment::ExperimentOptions o;
  o.stop = signals.flag();
  o.output = f.output;
  o.only = only.value();
  o.code_fingerprint = code.value();
  o.log = [&](const std::string& s) {
    std::time_t t = std::time(nullptr);
    char b[16];
    std::strftime(b, sizeof b, "%H:%M:%S", std::localtime(&t));
    std::printf("%s rold experiment: %s\n", b, s.c_str());
    std::fflush(stdout);
  };
  o.train = [&](const trainer::RunConfig& c) -> Result<bool> {
    bool finished = false;
    if (int rc = run_train(c, false, true, "experiment", &finished); rc != kExitOk)
      return data_error("the training run " + c.run_dir + " failed (the reason is above)");
    return finished;
  };
  auto r = experiment::run_experiment(cfg.value(), o);
  if (!r.ok()) return report_failure("experiment", r.status());
  std::printf(
      "rold experiment: %d cells run, %d kept (of %d selected); %zu of %d cells of the configuration in "
      "%s/results.json, "
      "the table in %s/table.md\n",
      r->cells_run, r->cells_kept, r->cells_total, r->results["cells"].size(), r->results["cells_expected"].get<int>(),
      f.output.c_str(), f.output.c_str());
  if (r->stopped) {
    std::fprintf(stderr, "rold experiment: stopped; run the same command to continue\n");
    return kExitInterrupted;
  }
  return kExitOk;
}

}  // namespace

void add_experiment_command(CLI::App& root, Action* action) {
  auto f = std::make_shared<ExperimentFlags>();
  CLI::App* c = root.add_subcommand(
      "experiment",
      "The paper's Table 1: every method x task x quality x seed trained and evaluated in closed loop, resumable");
  c->add_option("--config", f->config, "experiment configuration (configs/experiments/*.yaml)")->required();
  c->add_option("--output", f->output, "output directory (re-run the same command to continue)")->required();
  c->add_option("--only", f->only, "METHOD[:TASK[:DATA]]: run only these cells (and the pre-training they need)");
  c->add_option("--registry", f->registry, "downstream registry (default: configs/robomimic.yaml)");
  c->callback([f, action] { *action = [f] { return run_experiment_command(*f); }; });
}

}  // namespace rold::tools
