// trainer/src/optim.cc against hand-computed torch.optim semantics.
#include "rold/trainer/optim.h"

#include <gtest/gtest.h>

#include <cmath>

namespace rold::trainer {
namespace {

TEST(Adam, FirstStepsMatchTorchFormulas) {
  AdamOptions o;
  Adam adam(1, o);
  float p = 1.0f;
  const float g1 = 0.5f, g2 = -0.25f;
  adam.step(&p, &g1, 0.1);
  // step 1: m = 0.05, v = 0.00025; update = lr * mhat / (sqrt(vhat) + eps) = 0.1 * sign
  EXPECT_NEAR(p, 1.0 - 0.1 * 0.5 / (0.5 + 1e-8), 1e-6);
  adam.step(&p, &g2, 0.1);
  const double m = 0.9 * 0.05 + 0.1 * g2, v = 0.999 * 0.00025 + 0.001 * g2 * g2;
  const double upd = 0.1 / (1 - 0.81) * m / (std::sqrt(v) / std::sqrt(1 - 0.999 * 0.999) + 1e-8);
  EXPECT_NEAR(p, 1.0 - 0.1 * 0.5 / (0.5 + 1e-8) - upd, 1e-6);
  EXPECT_EQ(adam.steps(), 2);
}

TEST(Adam, DecoupledWeightDecay) {
  AdamOptions o;
  o.weight_decay = 0.1;
  Adam adam(1, o);
  float p = 2.0f;
  const float g = 0.0f;
  adam.step(&p, &g, 0.5);
  EXPECT_NEAR(p, 2.0 * (1 - 0.05), 1e-6);  // zero gradient: only the decay acts
}

TEST(Schedule, CosineWithWarmup) {
  EXPECT_DOUBLE_EQ(cosine_lr(0, 1000, 10000, 1e-4), 0.0);
  EXPECT_DOUBLE_EQ(cosine_lr(500, 1000, 10000, 1e-4), 0.5e-4);
  EXPECT_DOUBLE_EQ(cosine_lr(1000, 1000, 10000, 1e-4), 1e-4);
  EXPECT_NEAR(cosine_lr(5500, 1000, 10000, 1e-4), 0.5e-4, 1e-12);
  EXPECT_NEAR(cosine_lr(10000, 1000, 10000, 1e-4, 1e-6), 1e-6, 1e-15);
}

TEST(Clip, ScalesToMaxNorm) {
  float g[2] = {3.f, 4.f};
  EXPECT_NEAR(clip_grad_norm(g, 2, 1.0), 5.0, 1e-6);
  EXPECT_NEAR(std::sqrt(g[0] * g[0] + g[1] * g[1]), 1.0, 1e-5);
  float h[2] = {0.3f, 0.4f};
  clip_grad_norm(h, 2, 1.0);
  EXPECT_FLOAT_EQ(h[0], 0.3f);
}

TEST(Ema, MovingAverage) {
  float p[1] = {1.f};
  Ema e;
  e.init(p, 1);
  p[0] = 3.f;
  e.update(p, 0.75);
  EXPECT_FLOAT_EQ(e.shadow()[0], 1.5f);
}

}  // namespace
}  // namespace rold::trainer
