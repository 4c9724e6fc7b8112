#include "rold/normalize/stats.h"

#include <algorithm>
#include <cmath>

namespace rold::normalize {

void DimStats::add(double v) {
  if (count == 0) {
    min = max = v;
  } else {
    min = std::min(min, v);
    max = std::max(max, v);
  }
  ++count;
  sum += v;
  sum_sq += v * v;
  sketch.add(v);
}

void DimStats::merge(const DimStats& o) {
  if (o.count == 0) return;
  if (count == 0) {
    min = o.min;
    max = o.max;
  } else {
    min = std::min(min, o.min);
    max = std::max(max, o.max);
  }
  count += o.count;
  sum += o.sum;
  sum_sq += o.sum_sq;
  sketch.merge(o.sketch);
}

double DimStats::stddev() const {
  if (count < 2) return 0.0;
  double m = mean();
  return std::sqrt(std::max(0.0, sum_sq / static_cast<double>(count) - m * m));
}

void ActionStats::add(const float* action, const uint8_t* mask, int64_t steps) {
  for (int64_t t = 0; t < steps; ++t)
    for (int d = 0; d < kActionDim; ++d) {
      float v = action[t * kActionDim + d];
      if (mask[t * kActionDim + d] && std::isfinite(v)) dims_[d].add(v);
    }
  steps_ += static_cast<uint64_t>(steps);
}

void ActionStats::compact() const {
  for (const DimStats& d : dims_) d.sketch.compact();
}

void ActionStats::merge(const ActionStats& o) {
  for (int d = 0; d < kActionDim; ++d) dims_[d].merge(o.dims_[d]);
  steps_ += o.steps_;
}

nlohmann::json ActionStats::to_json() const {
  nlohmann::json dims = nlohmann::json::array();
  for (const auto& d : dims_)
    dims.push_back({{"count", d.count},
                    {"sum", d.sum},
                    {"sum_sq", d.sum_sq},
                    {"min", d.min},
                    {"max", d.max},
                    {"sketch", d.sketch.to_json()}});
  return {{"steps", steps_}, {"dims", dims}};
}

Result<ActionStats> ActionStats::from_json(const nlohmann::json& j) {
  if (!j.is_object() || !j.contains("dims") || !j["dims"].is_array() || j["dims"].size() != kActionDim)
    return data_error("action statistics: expected {steps, dims[7]}");
  ActionStats s;
  s.steps_ = j.value("steps", uint64_t{0});
  for (int d = 0; d < kActionDim; ++d) {
    const auto& x = j["dims"][d];
    DimStats& o = s.dims_[d];
    o.count = x.value("count", uint64_t{0});
    o.sum = x.value("sum", 0.0);
    o.sum_sq = x.value("sum_sq", 0.0);
    o.min = x.value("min", 0.0);
    o.max = x.value("max", 0.0);
    if (!x.contains("sketch")) return data_error("action statistics: dimension without a sketch");
    ROLD_ASSIGN_OR_RETURN(o.sketch, QuantileSketch::from_json(x["sketch"]));
  }
  return s;
}

Normalization compute_normalization(const ActionStats& stats, const NormalizationOptions& opt) {
  Normalization n;
  n.mode = opt.downstream ? "downstream" : "pretrain";
  n.low_quantile = opt.low_quantile;
  n.high_quantile = opt.high_quantile;
  for (int d = 0; d < kActionDim; ++d) {
    const DimStats& s = stats.dim(d);
    DimNormalization& dn = n.dims[d];
    dn.count = s.count;
    dn.mean = s.mean();
    dn.std = s.stddev();
    dn.min = s.min;
    dn.max = s.max;
    if (s.count == 0) continue;
    if (d == kGripperSlot) {  // already mapped to {-1, +1}
      dn.low = -1;
      dn.high = 1;
      dn.real = true;
      continue;
    }
    if (opt.downstream) {
      dn.low = s.min;
      dn.high = s.max;
      dn.real = s.max - s.min >= opt.min_range;
      continue;
    }
    dn.low = s.sketch.quantile(opt.low_quantile);
    dn.high = s.sketch.quantile(opt.high_quantile);
    if (dn.high - dn.low < opt.min_range) {
      dn.real = false;  // constant: stays 0 and masked
      continue;
    }
    dn.real = true;
    dn.clipped_share = s.sketch.cdf(dn.low) + (1.0 - s.sketch.cdf(std::nextafter(dn.high, INFINITY)));
    dn.clipped_share = std::clamp(dn.clipped_share, 0.0, 1.0);
  }
  return n;
}

namespace {
// f(value, its dimension's normalization, its index) for every value of T x 7 actions.
template <class F>
void for_each_value(const Normalization& n, float* a, int64_t steps, F&& f) {
  for (int64_t t = 0; t < steps; ++t)
    for (int d = 0; d < kActionDim; ++d) f(a[t * kActionDim + d], n.dims[d], t * kActionDim + d);
}
}  // namespace

void Normalization::apply(float* a, uint8_t* mask, int64_t steps) const {
  const bool identity = mode == "downstream";
  for_each_value(*this, a, steps, [&](float& v, const DimNormalization& dn, int64_t i) {
    if (!dn.real) {
      v = 0.f;
      if (mask) mask[i] = 0;
    } else if (!identity) {
      const double x = std::clamp(static_cast<double>(v), dn.low, dn.high);
      v = static_cast<float>(2.0 * (x - dn.low) / (dn.high - dn.low) - 1.0);
    }
  });
}

void Normalization::invert(float* a, int64_t steps) const {
  if (mode == "downstream") return;
  for_each_value(*this, a, steps, [](float& v, const DimNormalization& dn, int64_t) {
    v = dn.real ? static_cast<float>((static_cast<double>(v) + 1.0) / 2.0 * (dn.high - dn.low) + dn.low) : 0.f;
  });
}

nlohmann::json Normalization::to_json() const {
  nlohmann::json dj = nlohmann::json::array();
  for (int d = 0; d < kActionDim; ++d) {
    const auto& x = dims[d];
    dj.push_back({{"name", kActionDimNames[d]},
                  {"real", x.real},
                  {"low", x.low},
                  {"high", x.high},
                  {"clipped_share", x.clipped_share},
                  {"mean", x.mean},
                  {"std", x.std},
                  {"min", x.min},
                  {"max", x.max},
                  {"count", x.count}});
  }
  return {{"mode", mode},
          {"low_quantile", low_quantile},
          {"high_quantile", high_quantile},
          {"formula", mode == "downstream" ? "identity" : "2 * (clip(x, low, high) - low) / (high - low) - 1"},
          {"dims", dj}};
}

Result<Normalization> Normalization::from_json(const nlohmann::json& j) {
  if (!j.is_object() || !j.contains("dims") || !j["dims"].is_array() || j["dims"].size() != kActionDim)
    return data_error("normalization section: expected {mode, dims[7]}");
  Normalization n;
  n.mode = j.value("mode", std::string("pretrain"));
  if (n.mode != "pretrain" && n.mode != "downstream")
    return data_error("normalization section: unknown mode '" + n.mode + "'");
  n.low_quantile = j.value("low_quantile", 0.01);
  n.high_quantile = j.value("high_quantile", 0.99);
  for (int d = 0; d < kActionDim; ++d) {
    const auto& x = j["dims"][d];
    auto& o = n.dims[d];
    o.real = x.value("real", false);
    o.low = x.value("low", 0.0);
    o.high = x.value("high", 0.0);
    o.clipped_share = x.value("clipped_share", 0.0);
    o.mean = x.value("mean", 0.0);
    o.std = x.value("std", 0.0);
    o.min = x.value("min", 0.0);
    o.max = x.value("max", 0.0);
    o.count = x.value("count", uint64_t{0});
    if (o.real && n.mode == "pretrain" && !(o.high > o.low))
      return data_error("normalization section: dimension " + std::to_string(d) + " has high <= low");
  }
  return n;
}

}  // namespace rold::normalize
