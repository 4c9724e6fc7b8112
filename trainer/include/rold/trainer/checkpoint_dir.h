// The checkpoint directory (docs/checkpoints.md, "The checkpoint directory"): the names of a
// run's checkpoints and pointer files, the checks a checkpoint must pass, the order in which
// one is written, and the search for every checkpoint under a root. The one owner of that
// layout: the training daemon, `rold eval` and the server all go through it.
//
//   <run>/step-NNNNNNN/{model.safetensors, optim.safetensors, state.json}
//   <run>/.tmp-step-NNNNNNN/   a checkpoint being written (never read, removed on restart)
//   <run>/latest, <run>/best-<phase>   pointer files: the name of a sibling checkpoint
#pragma once

#include <cstdint>
#include <limits>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "rold/shards/status.h"
#include "rold/trainer/model_kind.h"
#include "rold/trainer/models.h"

namespace rold::trainer {

// ---- names ---------------------------------------------------------------------------------
inline constexpr const char* kModelFile = "model.safetensors";
inline constexpr const char* kOptimizerFile = "optim.safetensors";
inline constexpr const char* kStateFile = "state.json";
inline constexpr const char* kLatestPointer = "latest";

// "step-0000042": the directory of the checkpoint taken after `step` global steps.
std::string checkpoint_name(int64_t step);
// "best-ata": the pointer to the phase's checkpoint with the lowest validation loss.
std::string best_pointer_name(ModelKind phase);
// The run's step-* directories as (step, path), oldest first.
std::vector<std::pair<int64_t, std::string>> list_step_dirs(const std::string& run_dir);

// ---- pointer files -------------------------------------------------------------------------
// The checkpoint name a pointer file holds (trailing whitespace removed); "" when unreadable.
std::string read_pointer(const std::string& path);
// Atomically replaces <run_dir>/<pointer> by "<name>\n".
Status write_pointer(const std::string& run_dir, const std::string& pointer, const std::string& name);

// ---- checks --------------------------------------------------------------------------------
struct CheckpointInfo {
  std::string dir;  // absolute
  int64_t step = 0;
  nlohmann::json state;  // state.json
};
// Checks one checkpoint directory: state.json is an object with an integer step and a files
// map that lists model.safetensors; every listed file has its recorded size and CRC-32C; the
// model file is valid safetensors. The error names the file and what was wrong.
Result<CheckpointInfo> check_checkpoint(const std::string& dir);
// The newest checkpoint of a run that passes its checks: `latest` first, then every step-*
// directory newest first. Every rejected candidate adds a message naming it and what was
// wrong. not_found when there is none.
Result<CheckpointInfo> find_checkpoint(const std::string& run_dir, std::vector<std::string>* messages = nullptr);
// A model path from a checkpoint dir, a run dir (its latest good checkpoint), a run's `latest`
// or `best-<phase>` pointer file, or a model file (returned as given).
Result<std::string> resolve_model_path(const std::string& path);

// ---- writing -------------------------------------------------------------------------------
// A crash leaves the previous checkpoint or the new one, never half of one under its name:
//   dir = begin_checkpoint(run, step); the files, each written atomically, into dir;
//   write_checkpoint_state(dir, ...); commit_checkpoint(run, step); then the pointers
//   (best-<phase> before latest).
// An empty <run_dir>/.tmp-<name> (a leftover of that name removed); returns its path.
Result<std::string> begin_checkpoint(const std::string& run_dir, int64_t step);
// Writes <dir>/state.json atomically: `state` plus a files map with each named file's size
// and CRC-32C, as check_checkpoint expects.
Status write_checkpoint_state(const std::string& dir, nlohmann::json state, const std::vector<std::string>& files);
// Renames <run_dir>/.tmp-<name> to <run_dir>/<name> (replacing one of the same step left by
// an abandoned session) and fsyncs the run directory; returns "<run_dir>/<name>".
Result<std::string> commit_checkpoint(const std::string& run_dir, int64_t step);
// Removes every .tmp-* directory of a run (checkpoints a crash left unfinished).
void remove_unfinished_checkpoints(const std::string& run_dir);

// ---- every checkpoint under a root (the server's catalog) ----------------------------------
// Every directory at most six levels below root holding model.safetensors and state.json, in
// directory order; directories whose names start with '.' (and symlinks) are never entered.
// An error when root cannot be read.
Result<std::vector<std::string>> list_checkpoint_dirs(const std::string& root);
struct CheckpointSummary {
  CheckpointInfo info;
  ModelConfig config;                                          // the model file's __metadata__["config"]
  double val_loss = std::numeric_limits<double>::quiet_NaN();  // state.json's val_loss (or
                                                               // validation_loss) when a number
};
// check_checkpoint, and the model file's config must be valid: the checkpoint as a server
// lists it, or why it cannot be served.
Result<CheckpointSummary> inspect_checkpoint(const std::string& dir);

}  // namespace rold::trainer
