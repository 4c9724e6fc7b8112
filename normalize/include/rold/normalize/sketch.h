// A mergeable streaming quantile sketch (a merging t-digest with the k1 scale function):
// bounded memory, exact for small inputs, most precise at the tails where outlier bounds
// sit (with the default compression the 1st/99th percentiles are well within 0.1 percentile
// rank). Sketches built on different threads or MPI ranks merge into one; deterministic for
// a given order of adds and merges.
#pragma once

#include <cstdint>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "rold/shards/status.h"

namespace rold::normalize {

class QuantileSketch {
 public:
  explicit QuantileSketch(double compression = 1000.0);

  void add(double x, double weight = 1.0);  // NaN/Inf are ignored (count them before)
  void merge(const QuantileSketch& other);

  uint64_t count() const { return count_; }
  double min() const { return min_; }
  double max() const { return max_; }
  // The value at quantile q in [0, 1] (min at 0, max at 1); 0 when empty.
  double quantile(double q) const;
  // Fraction of the values strictly below x (interpolated).
  double cdf(double x) const;
  size_t centroid_count() const;
  // Merges the pending points into the centroids, as to_json does: a sketch compacted where
  // its JSON is written continues exactly as the one restored from that JSON (an ingest
  // resumed from its state computes the bounds of an uninterrupted one).
  void compact() const { flush(); }

  nlohmann::json to_json() const;
  static Result<QuantileSketch> from_json(const nlohmann::json& j);

 private:
  void flush() const;

  double compression_;
  mutable std::vector<std::pair<double, double>> centroids_;  // (mean, weight), sorted by mean
  mutable std::vector<std::pair<double, double>> buffer_;     // unsorted pending points
  mutable double total_weight_ = 0;                           // of centroids_
  uint64_t count_ = 0;
  double min_ = 0, max_ = 0;
};

}  // namespace rold::normalize
