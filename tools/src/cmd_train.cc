// rold train: the training daemon (trainer/run.h) with signals, config overrides and the
// loss-curve plot.
#include <atomic>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <fstream>

#include <yaml-cpp/yaml.h>
#include <nlohmann/json.hpp>

#include "commands.h"
#include "rold/shards/comm.h"
#include "rold/shards/file_io.h"
#include "rold/shards/yaml_tree.h"
#include "rold/trainer/checkpoint_dir.h"
#include "rold/trainer/run.h"
#include "rold/tsne/plot.h"

namespace rold::tools {
namespace {

// key.sub.key=value (value parsed as YAML) applied to the loaded configuration.
Status apply_override(YAML::Node& root, const std::string& kv) {
  const size_t eq = kv.find('=');
  if (eq == std::string::npos || eq == 0) return invalid_argument("--set '" + kv + "': expected key=value");
  std::vector<std::string> path;
  std::string key = kv.substr(0, eq);
  for (size_t b = 0, e; b <= key.size(); b = e + 1) {
    e = key.find('.', b);
    if (e == std::string::npos) e = key.size();
    path.push_back(key.substr(b, e - b));
  }
  YAML::Node value;
  try {
    value = YAML::Load(kv.substr(eq + 1));
  } catch (const YAML::Exception& ex) {
    return invalid_argument("--set '" + kv + "': " + ex.what());
  }
  if (Status t = shards::check_yaml_tree(value); !t.ok()) return invalid_argument("--set '" + kv + "': " + t.message());
  std::vector<YAML::Node> chain{root};
  for (size_t i = 0; i + 1 < path.size(); ++i) {
    YAML::Node next = chain.back()[path[i]];
    if (!next.IsDefined() || next.IsNull()) next = YAML::Node(YAML::NodeType::Map);
    chain.back()[path[i]] = next;
    chain.push_back(chain.back()[path[i]]);
  }
  chain.back()[path.back()] = value;
  return Status::ok_status();
}

}  // namespace

Result<trainer::RunConfig> load_train_config(const std::string& path, const std::vector<std::string>& sets) {
  ROLD_ASSIGN_OR_RETURN(std::string text, shards::read_file(path));
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::Exception& e) {
    return invalid_argument(path + ": YAML error: " + e.what());
  }
  // before the overrides and the emitter walk it (a cyclic alias would overflow the stack)
  if (Status t = shards::check_yaml_tree(root); !t.ok()) return invalid_argument(path + ": " + t.message());
  if (!root.IsMap()) return invalid_argument(path + ": expected a mapping at the top");
  for (const auto& s : sets) ROLD_RETURN_IF_ERROR(apply_override(root, s));
  YAML::Emitter out;
  out << root;
  return trainer::RunConfig::from_yaml_text(out.c_str(), path);
}

Status write_loss_plot(const std::string& run_dir) {
  std::ifstream in(run_dir + "/metrics.jsonl");
  std::map<std::string, tsne::Curve> train, val;
  std::vector<std::string> order;
  std::string line;
  while (std::getline(in, line)) {
    auto j = nlohmann::json::parse(line, nullptr, false);
    if (!j.is_object() || !j.contains("step")) continue;
    const std::string ph = j.value("phase", std::string("?"));
    if (!train.count(ph)) {
      order.push_back(ph);
      auto kind = trainer::parse_model_kind(ph);
      const bool ata = kind.ok() && trainer::is_autoencoder(*kind);
      const bool regress = kind.ok() && *kind == trainer::ModelKind::kLpgRegress;
      const bool lisa = kind.ok() && *kind == trainer::ModelKind::kLisa;
      train[ph].name = ph + (ata       ? " train (mse + w kl)"
                             : lisa    ? " train (mse + vq + ce)"
                             : regress ? " train (latent mse)"
                                       : " train (noise mse)");
      val[ph].name = ph + (ata || lisa ? " validation (mse)"
                           : regress   ? " validation (latent mse)"
                                       : " validation (noise mse)");
      val[ph].dashed = true;
    }
    const double x = j["step"].get<double>();
    if (j.contains("loss") && j["loss"].is_number()) {
      train[ph].x.push_back(x);
      train[ph].y.push_back(j["loss"].get<double>());
    }
    if (j.contains("val_loss") && j["val_loss"].is_number()) {
      val[ph].x.push_back(x);
      val[ph].y.push_back(j["val_loss"].get<double>());
    }
  }
  std::vector<tsne::Curve> curves;
  for (const auto& ph : order) {
    if (!train[ph].x.empty()) curves.push_back(train[ph]);
    if (!val[ph].x.empty()) curves.push_back(val[ph]);
  }
  if (curves.empty()) return Status::ok_status();
  tsne::PlotOptions o;
  o.width = 1000;
  o.height = 600;
  std::string name = std::filesystem::path(run_dir).lexically_normal().filename().string();
  o.title = (name.empty() ? run_dir : name) + ": losses by step (log scale)";
  return tsne::write_curves_png(run_dir + "/loss.png", curves, true, o);
}

// One training run from a configuration; used by `rold train` and `rold demo`. Under an MPI
// launcher every rank runs this: rank 0 prints and plots; a failure on any rank is printed
// with its rank and ends the whole job (Comm::abort) with the failure's exit status.
int run_train(const trainer::RunConfig& cfg, bool require_resume, bool quiet, const std::string& command,
              bool* finished) {
  if (finished) *finished = false;
  shards::Comm& comm = shards::Comm::world();
  const bool root = comm.is_root();
  auto fail = [&](const Status& st) {
    if (comm.size() == 1) return report_failure(command, st);
    std::fprintf(stderr, "rold %s: rank %d of %d: %s\n", command.c_str(), comm.rank(), comm.size(),
                 st.to_string().c_str());
    comm.abort(exit_code_for(st));
  };
  if (require_resume) {
    auto found = trainer::find_checkpoint(cfg.run_dir);
    if (!found.ok()) return fail(invalid_argument("--resume: " + found.status().message()));
  }
  StopSignals signals;
  trainer::RunHooks hooks;
  hooks.stop = signals.flag();
  hooks.comm = &comm;
  hooks.log = [&](const std::string& s) {
    if (quiet || !root) return;
    std::time_t t = std::time(nullptr);
    char b[16];
    std::strftime(b, sizeof b, "%H:%M:%S", std::localtime(&t));
    std::fprintf(stderr, "%s rold %s: %s\n", b, command.c_str(), s.c_str());
  };
  hooks.on_checkpoint = [&](const std::string&) {
    Status st = write_loss_plot(cfg.run_dir);
    if (!st.ok()) hooks.log("loss plot: " + st.to_string());
  };
  if (!comm.warning().empty()) hooks.log(comm.warning());
  auto r = trainer::run_training(cfg, hooks);
  if (!r.ok()) return fail(r.status());
  const auto& res = r.value();
  if (finished) *finished = res.finished;
  const std::string who = comm.size() > 1 ? "rank " + std::to_string(comm.rank()) + " of " +
                                                std::to_string(comm.size()) + ": "
                                          : "";
  const char* signal_name = signals.signal_name();
  if (!root) {
    if (!res.finished && signals.signal() != 0)
      std::fprintf(stderr, "rold %s: %severy rank stopped at step %lld after %s\n", command.c_str(), who.c_str(),
                   static_cast<long long>(res.step), signal_name);
    return kExitOk;
  }
  (void)write_loss_plot(cfg.run_dir);
  std::printf("rold %s: %s at step %lld (%s); best validation loss %.5g, last %.5g; %.0f samples/s; %.1f s\n",
              command.c_str(), res.finished ? "finished" : "stopped", static_cast<long long>(res.step),
              res.last_checkpoint.c_str(), res.best_val_loss, res.last_val_loss, res.samples_per_s, res.seconds);
  if (!res.finished && signals.signal() != 0)
    std::fprintf(stderr, "rold %s: %scheckpoint written after %s; run the same command to resume\n", command.c_str(),
                 who.c_str(), signal_name);
  else if (!res.finished && res.stop_requested)
    std::fprintf(stderr, "rold %s: %scheckpoint written after a stop request on another rank; run the same command "
                 "to resume\n", command.c_str(), who.c_str());
  return kExitOk;
}

void add_train_command(CLI::App& root, Action* action) {
  struct Flags {
    std::string config;
    std::vector<std::string> sets;
    bool resume = false, quiet = false;
  };
  auto f = std::make_shared<Flags>();
  CLI::App* c =
      root.add_subcommand("train",
                          "Pre-train (ata, lpg), fine-tune, or train the dp / act / lisa baselines from shards, "
                          "with checkpoints and exact resume");
  c->add_option("--config", f->config, "Run configuration (YAML, e.g. configs/train-ata.yaml)")
      ->required()
      ->check(CLI::ExistingFile);
  c->add_option("--set", f->sets, "Override a setting: key.sub=value (YAML value), repeatable");
  c->add_flag("--resume", f->resume, "Require a checkpoint to continue from (re-running the command resumes anyway)");
  c->add_flag("--quiet", f->quiet, "No progress lines");
  c->footer(
      "The run directory (`run:`) receives step-NNNNNNN/ checkpoints, latest, best-<phase>,\n"
      "metrics.jsonl, status.json, run.json and loss.png (docs/training.md). SIGTERM/SIGINT\n"
      "write a checkpoint and exit 0; the same command then continues exactly where it stopped.\n"
      "One writer per run directory: while a run holds <run>/.rold.lock, a second one there exits 3\n"
      "naming the holder's pid; a killed run's lock is taken over by the next.\n"
      "Data-parallel on N processes: `mpirun -np N rold train ...` or `srun rold train ...` (docs/training.md):\n"
      "the global batch is split between the ranks, gradients are summed with MPI_Allreduce, rank 0\n"
      "writes the run directory; SIGTERM to any rank stops every rank at one checkpoint.");
  c->callback([f, action] {
    *action = [f] {
      auto cfg = load_train_config(f->config, f->sets);
      if (!cfg.ok()) return report_failure("train", cfg.status());
      return run_train(cfg.value(), f->resume, f->quiet, "train");
    };
  });
}

}  // namespace rold::tools
