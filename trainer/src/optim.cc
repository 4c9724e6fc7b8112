#include "rold/trainer/optim.h"

#include <algorithm>
#include <cmath>
#include <numbers>

namespace rold::trainer {

void Adam::step(float* params, const float* grads, double lr) {
  ++t_;
  const double b1 = opt_.beta1, b2 = opt_.beta2;
  const double bc1 = 1.0 - std::pow(b1, double(t_));
  const double bc2 = 1.0 - std::pow(b2, double(t_));
  const double step_size = lr / bc1;
  const double sqrt_bc2 = std::sqrt(bc2);
  for (size_t i = 0; i < m_.size(); ++i) {
    double g = grads[i];
    if (opt_.weight_decay != 0.0) {
      if (opt_.decoupled)
        params[i] = float(params[i] * (1.0 - lr * opt_.weight_decay));
      else
        g += opt_.weight_decay * params[i];
    }
    m_[i] = float(b1 * m_[i] + (1 - b1) * g);
    v_[i] = float(b2 * v_[i] + (1 - b2) * g * g);
    const double denom = std::sqrt(double(v_[i])) / sqrt_bc2 + opt_.eps;
    params[i] = float(params[i] - step_size * m_[i] / denom);
  }
}

double clip_grad_norm(float* g, size_t n, double max_norm) {
  double ss = 0;
  for (size_t i = 0; i < n; ++i) ss += double(g[i]) * g[i];
  const double norm = std::sqrt(ss);
  if (norm > max_norm && norm > 0) {
    const float s = float(max_norm / (norm + 1e-6));
    for (size_t i = 0; i < n; ++i) g[i] *= s;
  }
  return norm;
}

double cosine_lr(int64_t step, int64_t warmup, int64_t total, double peak, double min_lr) {
  if (warmup > 0 && step < warmup) return peak * double(step) / double(warmup);
  if (total <= warmup) return peak;
  const double p = std::clamp(double(step - warmup) / double(total - warmup), 0.0, 1.0);
  return min_lr + 0.5 * (peak - min_lr) * (1.0 + std::cos(std::numbers::pi * p));
}

void Ema::update(const float* params, double decay) {
  for (size_t i = 0; i < shadow_.size(); ++i)
    shadow_[i] = float(decay * shadow_[i] + (1.0 - decay) * params[i]);
}

}  // namespace rold::trainer
