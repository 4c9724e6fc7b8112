// The command modules of the `rold` binary. Each adds its subcommands to the root app and,
// when one of them is chosen, stores what to run in *action. Commands stay thin: they parse
// flags, call a library, and map its Status to an exit code.
#pragma once

#include <signal.h>

#include <atomic>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "rold/shards/status.h"

namespace rold::tools {

// Exit codes of every rold command (also in README and `rold --help`).
enum ExitCode : int {
  kExitOk = 0,
  kExitUsage = 1,         // bad flags or arguments
  kExitDataError = 2,     // input data is corrupt, truncated or not what was expected
  kExitIoError = 3,       // the system refused: missing file, permission, disk full
  kExitInternal = 4,      // a bug in rold
  kExitDataLoss = 5,      // rold ingest: written without source records it could not read; 0 with --allow-data-loss
  kExitInterrupted = 130  // stopped by SIGINT/SIGTERM before finishing
};

// Maps a failed Status to an exit code after printing "rold <command>: <status>" to stderr.
int report_failure(const std::string& command, const Status& status);
int exit_code_for(const Status& status);

// While it lives, SIGTERM and SIGINT set flag() instead of killing the process; the handlers
// before it are restored when it ends. For commands that stop cleanly at their next safe
// point (exit 130). Instances nest (rold train's inside rold experiment's): the inner one
// takes the signals while it lives.
class StopSignals {
 public:
  StopSignals();
  ~StopSignals();
  StopSignals(const StopSignals&) = delete;
  StopSignals& operator=(const StopSignals&) = delete;
  const std::atomic<bool>* flag() const { return &stop_; }
  int signal() const { return signo_.load(); }  // SIGTERM or SIGINT once one came, else 0
  const char* signal_name() const { return signal() == SIGINT ? "SIGINT" : "SIGTERM"; }
  void request_stop(int signo) {  // what the handler does (async-signal-safe)
    signo_.store(signo);
    stop_.store(true);
  }

 private:
  std::atomic<bool> stop_{false};
  std::atomic<int> signo_{0};
  StopSignals* outer_;
  struct sigaction old_term_ {}, old_int_{};
};

using Action = std::function<int()>;

void add_inspect_command(CLI::App& root, Action* action);
void add_verify_command(CLI::App& root, Action* action);
void add_bench_command(CLI::App& root, Action* action);
void add_demo_command(CLI::App& root, Action* action);
void add_synth_command(CLI::App& root, Action* action);
void add_ingest_command(CLI::App& root, Action* action);
void add_merge_command(CLI::App& root, Action* action);
void add_sim_command(CLI::App& root, Action* action);
void add_serve_command(CLI::App& root, Action* action);  // serve, query, encode, latents, act, security
void add_tsne_command(CLI::App& root, Action* action);
void add_eval_command(CLI::App& root, Action* action);
void add_diagnose_command(CLI::App& root, Action* action);
void add_train_command(CLI::App& root, Action* action);
void add_experiment_command(CLI::App& root, Action* action);
void add_encoder_command(CLI::App& root, Action* action);  // encoder train, encoder probe

}  // namespace rold::tools

namespace rold::trainer {
struct RunConfig;
}

namespace rold::tools {
// Shared by `rold train`, `rold demo` and `rold experiment` (cmd_train.cc). run_train
// returns the exit code; *finished (when given) says whether every phase is done (false:
// stopped by SIGTERM/SIGINT, a checkpoint written).
Result<trainer::RunConfig> load_train_config(const std::string& path, const std::vector<std::string>& sets);
int run_train(const trainer::RunConfig& cfg, bool require_resume, bool quiet, const std::string& command,
              bool* finished = nullptr);
Status write_loss_plot(const std::string& run_dir);
}  // namespace rold::tools

namespace rold::server {
struct LatentLabelView;
}
namespace rold::tsne {
struct LatentsTable;
}

namespace rold::tools {
// Appends streamed latents and their labels to a latents.csv table (cmd_serve.cc).
void add_latent_rows(tsne::LatentsTable* t, const std::vector<server::LatentLabelView>& labels,
                     const std::vector<float>& z, uint32_t dz);

}  // namespace rold::tools
