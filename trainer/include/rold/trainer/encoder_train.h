// Self-supervised training of the image encoder that `image_encoder: trained:PATH` runs at
// ingest (normalize/src/trained_encoder.cc): frames of a shard set's stored JPEGs, one of
// two objectives (trainer/src/encoder_net.h has the network and both), Adam, and a run
// directory next to the output with atomic checkpoints, so that a stopped run continued with
// the same options ends with the same weights, bit for bit, as one that never stopped.
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "rold/shards/status.h"

namespace rold::trainer {

// The network's sizes (encoder_net.h). Output dim 2 K + G G K.
struct EncoderArch {
  int input = 64;      // S: side of the RGB input, a multiple of 2 G
  int c1 = 32, c2 = 32;
  int keypoints = 16;  // K
  int grid = 4;        // G
  int maps() const { return input / 2; }
  int feature_dim() const { return 2 * keypoints + grid * grid * keypoints; }
};
inline constexpr const char* kEncoderArchName = "rold-ssm-v1";

enum class EncoderObjective { kTcn, kAutoencoder };
const char* encoder_objective_name(EncoderObjective o);  // "tcn", "autoencoder"
Result<EncoderObjective> parse_encoder_objective(const std::string& name);

struct EncoderTrainOptions {
  std::string shards;                // the shard set's root
  std::vector<std::string> subsets;  // empty: every subset with episodes
  std::string view = "all";          // a view name, or "all"
  std::string output;                // the final .safetensors; the run directory is output + ".run"
  EncoderArch arch;
  EncoderObjective objective = EncoderObjective::kAutoencoder;
  int64_t steps = 1000;
  int batch = 48;           // images per step (tcn: 3 per anchor)
  double lr = 1e-3;         // peak; 50 warm-up steps, cosine to lr / 10
  uint64_t seed = 1;
  int threads = 1;          // the batch split into slices (the sums' order, so the bits, depend on it)
  int64_t checkpoint_every = 100;
  int64_t stop_after = 0;   // > 0: checkpoint and return after this step (as if stopped)
  int max_frames_per_episode = 0;  // > 0: every k-th frame so that at most this many are kept
  const std::atomic<bool>* stop = nullptr;  // set (SIGTERM/SIGINT): checkpoint and return
};

struct EncoderTrainResult {
  int64_t step = 0;          // steps done
  bool finished = false;     // all steps done and the output written
  bool resumed = false;      // continued from the run directory
  int64_t resumed_from = 0;
  double loss = 0;           // mean loss of the last 20 steps
  int64_t frames = 0;        // frames in memory
  double seconds = 0;        // of this call's training steps
};

// Trains (or continues, when output + ".run" holds a checkpoint of the same options) and
// writes output with the encoder's tensors and metadata (encoder_train.cc lists them).
// progress (nullable) gets a line every few steps.
Result<EncoderTrainResult> train_image_encoder(const EncoderTrainOptions& options,
                                               const std::function<void(const std::string&)>& progress = {});

}  // namespace rold::trainer
