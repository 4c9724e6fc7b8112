// Finite-difference gradient checks shared by the trainer tests (double precision).
#pragma once

#include <algorithm>
#include <cmath>
#include <functional>
#include <initializer_list>
#include <string>
#include <vector>

#include "rold/trainer/tensor.h"

namespace rold::trainer::testing {

struct GradCheck {
  double max_err = 0;  // max over checked entries of |a - n| / (floor + max(|a|, |n|))
  std::string worst;
  int checked = 0;
};

inline void record(GradCheck& r, const std::string& what, double a, double n, double floor) {
  const double err = std::abs(a - n) / (floor + std::max(std::abs(a), std::abs(n)));
  ++r.checked;
  if (err > r.max_err) {
    r.max_err = err;
    r.worst = what + ": analytic " + std::to_string(a) + " numeric " + std::to_string(n);
  }
}

// floor makes the metric absolute for gradients near zero (e.g. the key bias of attention,
// whose exact gradient is 0 and whose numeric one is rounding noise ~1e-10).
// Central differences of loss() w.r.t. x[i] for up to max_per entries spread over x.
inline void check_buffer(GradCheck& r, const std::string& name, double* x, const double* g,
                         size_t n, const std::function<double()>& loss, int max_per,
                         double h = 1e-5, double floor = 1e-4) {
  const size_t stride = std::max<size_t>(1, n / static_cast<size_t>(max_per));
  for (size_t i = 0; i < n; i += stride) {
    const double x0 = x[i];
    x[i] = x0 + h;
    const double lp = loss();
    x[i] = x0 - h;
    const double lm = loss();
    x[i] = x0;
    record(r, name + "[" + std::to_string(i) + "]", g[i], (lp - lm) / (2 * h), floor);
  }
}

// A buffer the loss reads (perturbed in place) and its analytic gradient, checked at up to
// max_per entries.
struct Checked {
  std::string name;
  std::vector<double>& x;
  const std::vector<double>& g;
  int max_per;
};

// check_buffer of each buffer, in order.
inline void check_buffers(GradCheck& r, std::initializer_list<Checked> buffers, const std::function<double()>& loss) {
  for (const Checked& b : buffers) check_buffer(r, b.name, b.x.data(), b.g.data(), b.x.size(), loss, b.max_per);
}

// Every trainable entry of ps (analytic gradients already in ps.grads()).
inline void check_params(GradCheck& r, ParamStore<double>& ps, const std::function<double()>& loss,
                         int max_per, double h = 1e-5, double floor = 1e-4) {
  const std::vector<double> g(ps.grads().begin(), ps.grads().end());  // loss() may overwrite
  for (const auto& e : ps.entries()) {
    if (!e.trainable) continue;
    check_buffer(r, e.name, ps.values().data() + e.offset, g.data() + e.offset, e.size, loss,
                 max_per, h, floor);
  }
}

inline std::vector<double> random_vec(Rng& rng, size_t n, double scale = 1.0) {
  std::vector<double> v(n);
  for (auto& x : v) x = rng.normal() * scale;
  return v;
}

inline double dot(const double* a, const double* b, size_t n) {
  double s = 0;
  for (size_t i = 0; i < n; ++i) s += a[i] * b[i];
  return s;
}

}  // namespace rold::trainer::testing
