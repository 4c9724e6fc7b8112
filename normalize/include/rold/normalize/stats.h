// Per-subset, per-dimension statistics of the unified action, gathered in the same single
// pass as everything else and mergeable (threads now, MPI ranks later); the normalization
// derived from them (outlier bounds from quantiles, clip, rescale to [-1, 1] per DIMENSION),
// its JSON form for the manifest, and its application and inverse for readers.
#pragma once

#include <array>
#include <cstdint>
#include <string>

#include <nlohmann/json.hpp>

#include "rold/normalize/action.h"
#include "rold/normalize/sketch.h"
#include "rold/shards/status.h"

namespace rold::normalize {

struct DimStats {
  uint64_t count = 0;  // real (masked-in) values seen
  double sum = 0, sum_sq = 0, min = 0, max = 0;
  QuantileSketch sketch;
  void add(double v);
  void merge(const DimStats& o);
  double mean() const { return count ? sum / static_cast<double>(count) : 0.0; }
  double stddev() const;
};

class ActionStats {
 public:
  // Adds T unified actions (T x 7) where mask is 1; non-finite values are not added.
  void add(const float* action, const uint8_t* mask, int64_t steps);
  void merge(const ActionStats& o);
  const DimStats& dim(int d) const { return dims_[d]; }
  uint64_t steps() const { return steps_; }
  nlohmann::json to_json() const;  // includes the sketches (for a later merge)
  void compact() const;             // QuantileSketch::compact of every dimension
  static Result<ActionStats> from_json(const nlohmann::json& j);

 private:
  std::array<DimStats, kActionDim> dims_;
  uint64_t steps_ = 0;
};

struct NormalizationOptions {
  double low_quantile = 0.01, high_quantile = 0.99;
  // Downstream mode keeps the original action distribution (identity), as the paper does
  // for fine-tuning data; statistics are still recorded.
  bool downstream = false;
  double min_range = 1e-6;  // a dimension whose bounds are closer than this is constant
};

struct DimNormalization {
  bool real = false;       // false: absent or constant -> normalized value 0, masked
  double low = 0, high = 0;  // clip bounds (pretraining mode)
  double clipped_share = 0;  // fraction of real values outside [low, high]
  double mean = 0, std = 0, min = 0, max = 0;
  uint64_t count = 0;
};

struct Normalization {
  std::string mode = "pretrain";  // "pretrain" (clip + [-1, 1]) or "downstream" (identity)
  double low_quantile = 0.01, high_quantile = 0.99;
  std::array<DimNormalization, kActionDim> dims;

  // In place, T x 7: clip and rescale each real dimension; unreal ones become 0 and their
  // mask 0 (mask may be null). Downstream mode leaves values as they are.
  void apply(float* action, uint8_t* mask, int64_t steps) const;
  // Undoes apply (within the bounds: clipped values come back as the bound).
  void invert(float* action, int64_t steps) const;

  nlohmann::json to_json() const;
  static Result<Normalization> from_json(const nlohmann::json& j);
};

Normalization compute_normalization(const ActionStats& stats, const NormalizationOptions& options);

}  // namespace rold::normalize
