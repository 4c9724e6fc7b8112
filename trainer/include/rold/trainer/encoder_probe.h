// `rold encoder probe`: how much of the low-dimensional state a stored image feature keeps.
// Ridge regression from the features of a subset's frames (one view, or all views
// concatenated in name order) to chosen dims of the stored state, split by episode: held-out
// episodes for the score, the regularization picked on a validation split of the training
// episodes; the score is R^2 per target dim on the held-out frames.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "rold/shards/status.h"

namespace rold::trainer {

// Frames as rows: features X [n, F], targets Y [n, d] (row-major), and each row's episode.
// (Plain vectors: the trainer is compiled for the machine's vector units, its callers are
// not, and Eigen objects must not cross that line.)
struct ProbeData {
  int64_t rows = 0, features = 0, targets = 0;
  std::vector<double> x, y;
  std::vector<int64_t> episode;
  std::vector<std::string> target_names;  // d, e.g. "state[16]"
};

struct ProbeOptions {
  double holdout = 0.2;     // share of the episodes held out for the score
  double validation = 0.2;  // share of the remaining episodes that picks lambda
  uint64_t seed = 1;        // the episodes' shuffle
  std::vector<double> lambdas = {1e-4, 1e-3, 1e-2, 1e-1, 1, 10, 100, 1000};  // times the rows
};

struct ProbeResult {
  std::vector<double> r2;  // per target dim, on the held-out frames
  double lambda = 0;
  double validation_r2 = 0;  // mean over dims at the chosen lambda
  int64_t train_episodes = 0, test_episodes = 0, train_frames = 0, test_frames = 0;
};

// Features standardized with the training frames' mean and deviation; an intercept; the
// lambda with the best mean validation R^2, then refitted on all training episodes. Needs at
// least 3 episodes.
Result<ProbeResult> ridge_probe(const ProbeData& data, const ProbeOptions& options);

// A target "KEY:FROM:TO" (dims [FROM, TO) of KEY) or "KEY" (all of it). KEY is "state" (the
// stored state vector) or one of the subset's state keys, whose offsets the manifest's
// ingest section records (state_layout).
struct ProbeTarget {
  std::string key;
  int from = 0, to = -1;  // to -1: the key's end
};
Result<ProbeTarget> parse_probe_target(const std::string& text);

// Every frame of a subset: its image feature(s) of view (a name or "all") and the target dims.
Result<ProbeData> load_probe_data(const std::string& shards, const std::string& subset, const std::string& view,
                                  const std::vector<ProbeTarget>& targets);

}  // namespace rold::trainer
