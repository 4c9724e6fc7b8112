// The window sampler: training samples drawn from a shard set (shards/FORMAT.md) as the
// paper trains on them. A sample is an h-step window of one episode's normalized unified
// actions with its mask, the frozen image feature of the window's first step from one camera
// view chosen at random (or from every view: all_views), the instruction embedding of that step and (fine-tuning) its
// low-dim state.
//
// Sampling. Blocks of `block_episodes` episodes are drawn: each slot picks a subset by
// weight (its number of train steps by default, or configured), then an episode of that
// subset with probability proportional to its length; each episode read yields
// `windows_per_episode` windows with a uniform start step and a uniform view, and the
// block's windows are shuffled. So every train step of a subset is equally likely to start
// a window. Block b is a pure function of (seed, b): the position in the stream is (block,
// offset) and seek() restores it exactly. A background thread reads and decodes the next
// block while the trainer consumes the current one; at most two blocks are held.
//
// Episode ends: a window may start at any step 0..T-1. Steps past the episode's end are
// padded with its last action and their mask is 0 (they carry no loss).
//
// Split: an episode (subset, k) belongs to validation when
// splitmix64(fnv1a64(subset) ^ k) / 2^64 < val_fraction, so the split is stable across runs,
// thread counts and appends to a subset. Subsets whose manifest filter_report says
// excluded are skipped (and listed by describe()).
//
// Several roots: the subsets of every root, in name order as for one root, each read from
// its own root with its own normalization; describe() names every root (a single root as a
// string, as before).
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "rold/shards/status.h"
#include "rold/trainer/models.h"

namespace rold::trainer {

enum class Split { kTrain, kValidation };

struct WindowOptions {
  // The shard set roots: one, or several sampled as one set (their subsets together; a
  // subset name in two roots is an error naming both: rold merge makes one set of them).
  std::vector<std::string> shards;
  int horizon = 16;                      // h
  std::vector<std::string> subsets;      // empty: every subset not excluded
  std::map<std::string, double> weights; // empty: by train steps; else a weight per subset (others 0)
  double val_fraction = 0.05;
  bool use_state = false;                // fine-tuning: steps/observation/state as the low-dim input
  // Every view's feature of the first step, in key order, instead of one view at random
  // (fine-tuning on a downstream set whose subsets have the same number of views: the model
  // then reads one image token per view, as robomimic's policies read both cameras).
  bool all_views = false;
  // Random-shift augmentation (DrQ's pad-and-crop, robomimic's crop randomizer; DP and ACT
  // train with it): each training window's image feature is computed afresh from the stored
  // JPEG, moved by (dx, dy) drawn uniformly in [-image_shift, image_shift]^2 pixels of the
  // stored square (border replicated), by the ingest's own image encoder (the manifest's
  // name and checksum). Validation and episode windows, and evaluation, keep the stored
  // features. 0: off (the stored features only). Needs the JPEGs (keep_jpeg) in the shards.
  int image_shift = 0;
  int block_episodes = 32;
  int windows_per_episode = 8;
  uint64_t seed = 1;
};

// A batch of B windows, row-major, ready for Inputs.
struct Batch {
  int B = 0, h = 0, A = 0, F = 0, T = 0, S = 0, V = 1;
  std::vector<float> actions;  // [B, h, A], normalized to [-1, 1] (downstream: as stored)
  std::vector<float> mask;     // [B, h, A], 1 = real dimension and real step
  std::vector<float> img;      // [B, V, F]: one view's (all_views: every view's) feature of the first step
  std::vector<float> state;    // [B, S] when S > 0
  std::vector<float> lang;     // [B, T]; zeros where the subset has no embedding
  std::vector<int> subset;     // index into WindowSampler::subsets(), per row
  // Where each row comes from (labels for latents; the trainer ignores them): episode index
  // k in its subset, first step of the window, that step's language instruction ("" when
  // the episode has none) and the episode's skill label (episode_metadata/skill, "" when none).
  std::vector<uint64_t> episode;
  std::vector<int64_t> start;
  std::vector<std::string> instruction, skill;
  Inputs<float> inputs() const;  // pointers into this batch (state/lang nullptr when 0-dim)
};

struct SamplerPosition {
  uint64_t block = 0, offset = 0;
  nlohmann::json to_json() const;
  static Result<SamplerPosition> from_json(const nlohmann::json& j);
};

struct SubsetStats {
  std::string name;
  uint64_t train_episodes = 0, train_steps = 0, val_episodes = 0, val_steps = 0;
  double weight = 0;  // normalized sampling probability
};

// The roots as configurations and run.json write them: one root as its path (as before there
// could be several), several as a list; and as text for messages ("a", "a, b").
nlohmann::json shard_roots_json(const std::vector<std::string>& roots);
std::string shard_roots_text(const std::vector<std::string>& roots);

// The split rule above: whether episode k of `subset` is a validation episode at val_fraction
// (what the sampler, and so a run's validation loss, holds out).
bool is_validation_episode(const std::string& subset, uint64_t k, double val_fraction);

class WindowSampler {
 public:
  // Opens the sets, reads the manifests, indexes and normalizations; errors name the subset
  // and key (no subset left, feature or embedding dims that differ between subsets, a
  // configured weight for an unknown subset, missing state when use_state, a subset in two
  // roots, ...).
  static Result<std::unique_ptr<WindowSampler>> open(const WindowOptions& opt);
  ~WindowSampler();

  int horizon() const;
  int action_dim() const;   // A (7)
  int feature_dim() const;  // F
  int views_per_sample() const;  // V: 1, or with all_views the subsets' number of views
  int lang_dim() const;     // T (0 when no subset has an embedding)
  int state_dim() const;    // S (0 unless use_state)
  const std::vector<SubsetStats>& subsets() const;
  nlohmann::json describe() const;  // subsets, weights, split sizes, skipped subsets and why

  // The next B train windows of the endless stream; data errors name file and offset.
  Status next(int B, Batch* out);
  SamplerPosition position() const;
  Status seek(const SamplerPosition& p);

  // A fixed validation set: up to max_windows windows from the validation episodes (starts
  // spread evenly over each episode, the view chosen by a hash), the same for every call and
  // run, cut into batches of at most B.
  Result<std::vector<Batch>> validation(int B, int max_windows) const;

  // Every window of episode k of subsets()[subset], train or validation alike: one per start
  // step 0..T-1 in order, the view chosen by the same hash as validation(). One batch of T rows
  // (not_found when the subset has no episode k).
  Status episode_windows(int subset, uint64_t k, Batch* out) const;

 private:
  struct Impl;
  explicit WindowSampler(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace rold::trainer
