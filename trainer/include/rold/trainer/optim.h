// Optimizer and schedule: Adam / AdamW over one flat parameter buffer (the trainable prefix
// of a ParamStore), global gradient-norm clipping, cosine learning rate with linear
// warm-up, and an exponential moving average of the weights.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include "rold/trainer/tensor.h"

namespace rold::trainer {

struct AdamOptions {
  double beta1 = 0.9, beta2 = 0.999, eps = 1e-8;
  double weight_decay = 0.0;
  bool decoupled = true;  // AdamW (decay applied to the weights); false: L2 added to the gradient
};

// torch.optim.Adam / AdamW semantics (bias-corrected moments).
class Adam {
 public:
  Adam() = default;
  Adam(size_t n, const AdamOptions& opt) : opt_(opt), m_(n, 0.f), v_(n, 0.f) {}
  // params[n] -= update(grads[n]) with learning rate lr; increments step().
  void step(float* params, const float* grads, double lr);
  int64_t steps() const { return t_; }
  const AdamOptions& options() const { return opt_; }
  // State, exposed for checkpoints: first and second moments, step count.
  AlignedVector<float>& m() { return m_; }
  AlignedVector<float>& v() { return v_; }
  const AlignedVector<float>& m() const { return m_; }
  const AlignedVector<float>& v() const { return v_; }
  void set_steps(int64_t t) { t_ = t; }
  void set_options(const AdamOptions& o) { opt_ = o; }

 private:
  AdamOptions opt_;
  AlignedVector<float> m_, v_;
  int64_t t_ = 0;
};

// Scales g so that its L2 norm is at most max_norm; returns the norm before clipping.
double clip_grad_norm(float* g, size_t n, double max_norm);

// Linear warm-up from 0 to peak over warmup steps, then cosine decay to min_lr at total.
double cosine_lr(int64_t step, int64_t warmup, int64_t total, double peak, double min_lr = 0.0);

// shadow = decay * shadow + (1 - decay) * params.
class Ema {
 public:
  void init(const float* params, size_t n) { shadow_.assign(params, params + n); }
  void update(const float* params, double decay);
  const AlignedVector<float>& shadow() const { return shadow_; }
  AlignedVector<float>& shadow() { return shadow_; }

 private:
  AlignedVector<float> shadow_;
};

}  // namespace rold::trainer
