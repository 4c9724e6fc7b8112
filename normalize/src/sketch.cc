#include "rold/normalize/sketch.h"

#include <algorithm>
#include <cmath>

namespace rold::normalize {
namespace {

double k_scale(double q, double compression) { return compression / (2.0 * M_PI) * std::asin(2.0 * q - 1.0); }

}  // namespace

QuantileSketch::QuantileSketch(double compression) : compression_(compression) {}

void QuantileSketch::add(double x, double weight) {
  if (!std::isfinite(x) || !(weight > 0)) return;
  if (count_ == 0) {
    min_ = max_ = x;
  } else {
    min_ = std::min(min_, x);
    max_ = std::max(max_, x);
  }
  count_ += static_cast<uint64_t>(weight);
  buffer_.emplace_back(x, weight);
  if (buffer_.size() >= static_cast<size_t>(4 * compression_)) flush();
}

void QuantileSketch::merge(const QuantileSketch& o) {
  if (o.count_ == 0) return;
  o.flush();
  if (count_ == 0) {
    min_ = o.min_;
    max_ = o.max_;
  } else {
    min_ = std::min(min_, o.min_);
    max_ = std::max(max_, o.max_);
  }
  count_ += o.count_;
  for (const auto& c : o.centroids_) buffer_.push_back(c);
  flush();
}

void QuantileSketch::flush() const {
  if (buffer_.empty()) return;
  std::vector<std::pair<double, double>> all;
  all.reserve(centroids_.size() + buffer_.size());
  all.insert(all.end(), centroids_.begin(), centroids_.end());
  all.insert(all.end(), buffer_.begin(), buffer_.end());
  buffer_.clear();
  std::stable_sort(all.begin(), all.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
  double total = 0;
  for (const auto& c : all) total += c.second;
  centroids_.clear();
  double done = 0;  // weight of the finished centroids
  double mean = all[0].first, weight = all[0].second;
  double k_left = k_scale(0.0, compression_);
  for (size_t i = 1; i < all.size(); ++i) {
    double q_right = (done + weight + all[i].second) / total;
    if (k_scale(std::min(q_right, 1.0), compression_) - k_left <= 1.0) {
      weight += all[i].second;
      mean += (all[i].first - mean) * all[i].second / weight;
    } else {
      centroids_.emplace_back(mean, weight);
      done += weight;
      k_left = k_scale(std::min(done / total, 1.0), compression_);
      mean = all[i].first;
      weight = all[i].second;
    }
  }
  centroids_.emplace_back(mean, weight);
  total_weight_ = total;
}

size_t QuantileSketch::centroid_count() const {
  flush();
  return centroids_.size();
}

double QuantileSketch::quantile(double q) const {
  flush();
  if (centroids_.empty()) return 0.0;
  q = std::clamp(q, 0.0, 1.0);
  if (centroids_.size() == 1) return centroids_[0].first;
  double target = q * total_weight_;
  const auto& c = centroids_;
  // Centroid i's weight is spread around its mean: cumulative weight at its mean is
  // before_i + w_i / 2; a singleton sits exactly at its value.
  double before = 0;
  double first_mid = c[0].second / 2;
  if (target <= first_mid) {
    if (c[0].second <= 1) return c[0].first;
    return min_ + (c[0].first - min_) * (target / first_mid);
  }
  for (size_t i = 0; i + 1 < c.size(); ++i) {
    double mid_i = before + c[i].second / 2;
    double mid_j = before + c[i].second + c[i + 1].second / 2;
    if (target <= mid_j) {
      // Singletons are exact points: hold their value over their unit of weight.
      double lo = mid_i, hi = mid_j;
      if (c[i].second <= 1 && target - mid_i < 0.5) return c[i].first;
      if (c[i + 1].second <= 1 && mid_j - target < 0.5) return c[i + 1].first;
      if (c[i].second <= 1) lo += 0.5;
      if (c[i + 1].second <= 1) hi -= 0.5;
      if (hi <= lo) return c[i + 1].first;
      double f = std::clamp((target - lo) / (hi - lo), 0.0, 1.0);
      return c[i].first + f * (c[i + 1].first - c[i].first);
    }
    before += c[i].second;
  }
  const auto& last = c.back();
  double last_mid = total_weight_ - last.second / 2;
  if (last.second <= 1) return last.first;
  double f = std::clamp((target - last_mid) / (last.second / 2), 0.0, 1.0);
  return last.first + f * (max_ - last.first);
}

double QuantileSketch::cdf(double x) const {
  flush();
  if (centroids_.empty()) return 0.0;
  if (x <= min_) return 0.0;
  if (x > max_) return 1.0;
  const auto& c = centroids_;
  double before = 0;
  // Below the first centroid's mean.
  if (x < c[0].first) {
    double span = c[0].first - min_;
    double f = span > 0 ? (x - min_) / span : 0.0;
    return f * (c[0].second / 2) / total_weight_;
  }
  for (size_t i = 0; i + 1 < c.size(); ++i) {
    if (x < c[i + 1].first) {
      double mid_i = before + c[i].second / 2, mid_j = before + c[i].second + c[i + 1].second / 2;
      if (x == c[i].first) return (before + (c[i].second <= 1 ? 0.0 : c[i].second / 2)) / total_weight_;
      if (c[i].second <= 1) mid_i = before + c[i].second;
      if (c[i + 1].second <= 1) mid_j = before + c[i].second;
      double f = (x - c[i].first) / (c[i + 1].first - c[i].first);
      return (mid_i + f * (mid_j - mid_i)) / total_weight_;
    }
    before += c[i].second;
  }
  const auto& last = c.back();
  if (x == last.first) return (before + (last.second <= 1 ? 0.0 : last.second / 2)) / total_weight_;
  double span = max_ - last.first;
  double f = span > 0 ? (x - last.first) / span : 1.0;
  return (before + last.second / 2 + f * last.second / 2) / total_weight_;
}

nlohmann::json QuantileSketch::to_json() const {
  flush();
  nlohmann::json means = nlohmann::json::array(), weights = nlohmann::json::array();
  for (const auto& c : centroids_) {
    means.push_back(c.first);
    weights.push_back(c.second);
  }
  return {{"compression", compression_}, {"count", count_}, {"min", min_}, {"max", max_},
          {"means", means},               {"weights", weights}};
}

Result<QuantileSketch> QuantileSketch::from_json(const nlohmann::json& j) {
  if (!j.is_object() || !j.contains("means") || !j.contains("weights") || !j["means"].is_array() ||
      !j["weights"].is_array() || j["means"].size() != j["weights"].size())
    return data_error("quantile sketch: expected {compression, count, min, max, means, weights}");
  QuantileSketch s(j.value("compression", 1000.0));
  s.count_ = j.value("count", uint64_t{0});
  s.min_ = j.value("min", 0.0);
  s.max_ = j.value("max", 0.0);
  for (size_t i = 0; i < j["means"].size(); ++i) {
    s.centroids_.emplace_back(j["means"][i].get<double>(), j["weights"][i].get<double>());
    s.total_weight_ += s.centroids_.back().second;
  }
  return s;
}

}  // namespace rold::normalize
