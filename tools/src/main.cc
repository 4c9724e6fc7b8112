// rold: one binary, git-style subcommands (see `rold --help`).
#include <cstdio>

#include "commands.h"
#include "rold/trainer/tensor.h"
#include "rold/version.h"

namespace rold::tools {

int exit_code_for(const Status& status) {
  switch (status.code()) {
    case StatusCode::kOk: return kExitOk;
    case StatusCode::kInvalidArgument: return kExitUsage;
    case StatusCode::kNotFound:
    case StatusCode::kAlreadyExists:
    case StatusCode::kIoError: return kExitIoError;
    case StatusCode::kDataLoss:
    case StatusCode::kDataError:
    case StatusCode::kUnimplemented: return kExitDataError;
    case StatusCode::kCancelled: return kExitInterrupted;
    case StatusCode::kInternal: return kExitInternal;
  }
  return kExitInternal;
}

int report_failure(const std::string& command, const Status& status) {
  std::fprintf(stderr, "rold %s: %s\n", command.c_str(), status.to_string().c_str());
  return exit_code_for(status);
}

namespace {
StopSignals* g_stop_signals = nullptr;
void on_stop_signals(int signo) {
  if (g_stop_signals) g_stop_signals->request_stop(signo);
}
}  // namespace

StopSignals::StopSignals() : outer_(g_stop_signals) {
  struct sigaction sa {};
  sa.sa_handler = on_stop_signals;
  sigemptyset(&sa.sa_mask);
  g_stop_signals = this;
  sigaction(SIGTERM, &sa, &old_term_);
  sigaction(SIGINT, &sa, &old_int_);
}

StopSignals::~StopSignals() {
  sigaction(SIGTERM, &old_term_, nullptr);
  sigaction(SIGINT, &old_int_, nullptr);
  g_stop_signals = outer_;
}

}  // namespace rold::tools

int main(int argc, char** argv) {
  using namespace rold::tools;
  rold::trainer::tune_process_allocator();  // once per process: see its header
  CLI::App app{"rold: robot-trajectory data processing and latent-diffusion pre-training", "rold"};
  app.require_subcommand(1);
  app.set_version_flag("--version", std::string("rold ") + ROLD_VERSION);
  app.footer(
      "Exit codes: 0 ok, 1 usage error, 2 data error (corrupt or unexpected input),\n"
      "3 I/O error (missing file, permission, disk), 4 internal error, 5 source data lost\n"
      "(rold ingest: written without records it could not read; --allow-data-loss), 130 interrupted.\n"
      "Run `rold <command> --help` for a command's flags.");

  Action action;
  add_demo_command(app, &action);
  add_synth_command(app, &action);
  add_inspect_command(app, &action);
  add_verify_command(app, &action);
  add_bench_command(app, &action);
  add_ingest_command(app, &action);
  add_merge_command(app, &action);
  add_sim_command(app, &action);
  add_serve_command(app, &action);
  add_tsne_command(app, &action);
  add_eval_command(app, &action);
  add_diagnose_command(app, &action);
  add_train_command(app, &action);
  add_experiment_command(app, &action);
  add_encoder_command(app, &action);

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    int rc = app.exit(e);
    return rc == 0 ? kExitOk : kExitUsage;
  }
  if (!action) return kExitInternal;
  try {
    return action();
  } catch (const std::exception& e) {  // the one boundary where exceptions stop
    std::fprintf(stderr, "rold: internal error: %s\n", e.what());
    return kExitInternal;
  }
}
