// trainer/src/diffusion.cc: schedule values, DDIM spacing, and samplers against an exact
// denoiser (data concentrated at one point mu, so eps*(x, t) is known in closed form).
#include "rold/trainer/diffusion.h"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

namespace rold::trainer {
namespace {

TEST(Schedule, LinearBetasAndAlphaBar) {
  const auto s = NoiseSchedule::linear();
  EXPECT_EQ(s.num_steps(), 1000);
  EXPECT_DOUBLE_EQ(s.beta(0), 1e-4);
  EXPECT_NEAR(s.beta(999), 0.02, 1e-15);
  EXPECT_NEAR(s.alpha_bar(0), 1 - 1e-4, 1e-15);
  EXPECT_DOUBLE_EQ(s.alpha_bar(-1), 1.0);
  EXPECT_NEAR(s.alpha_bar(999), 4.035e-5, 1e-7);  // diffusers: alphas_cumprod[-1] = 4.0358e-05
  for (double t : {0.0, 10.5, 500.0, 998.25})
    EXPECT_NEAR(s.t_of_sigma(s.sigma(t)), t, 1e-9);
}

TEST(Ddim, LeadingSpacing) {
  const auto s = NoiseSchedule::linear();
  const auto ts = ddim_timesteps(s, 50);
  ASSERT_EQ(ts.size(), 50u);
  EXPECT_EQ(ts.front(), 980);
  EXPECT_EQ(ts[1], 960);
  EXPECT_EQ(ts.back(), 0);
  const auto t250 = ddim_timesteps(s, 250);
  EXPECT_EQ(t250.front(), 996);
}

// Exact noise prediction when all data sits at mu.
EpsFn exact_eps(const NoiseSchedule& s, std::vector<float> mu) {
  return [&s, mu](const float* x, float t, float* eps) {
    const int lo = std::min(int(t), s.num_steps() - 1);
    // interpolate alpha_bar through sigma for fractional t (ODE sampler)
    const double sg = s.sigma(t);
    const double ab = (t == float(lo)) ? s.alpha_bar(lo) : 1.0 / (1.0 + sg * sg);
    for (size_t i = 0; i < mu.size(); ++i)
      eps[i] = float((x[i] - std::sqrt(ab) * mu[i]) / std::sqrt(1 - ab));
  };
}

TEST(Samplers, DdimAndOdeRecoverTheDataPoint) {
  const auto s = NoiseSchedule::linear();
  const std::vector<float> mu{0.5f, -0.25f, 0.75f, 0.f};
  Rng rng(3);
  std::vector<float> x0(4);
  for (auto& v : x0) v = float(rng.normal());
  auto f = exact_eps(s, mu);
  std::vector<float> x = x0;
  ddim_sample(s, f, x.data(), x.size(), 50, {});
  for (size_t i = 0; i < mu.size(); ++i) EXPECT_NEAR(x[i], mu[i], 1e-3);
  x = x0;
  auto st = ode_sample(s, f, x.data(), x.size(), 1e-4);
  ASSERT_TRUE(st.ok()) << st.status().to_string();
  EXPECT_GT(st->network_evals, 2);
  EXPECT_LT(st->network_evals, 500);
  for (size_t i = 0; i < mu.size(); ++i) EXPECT_NEAR(x[i], mu[i], 1e-3);
  EXPECT_FALSE(ode_sample(s, f, x.data(), x.size(), 0.0).ok());
}

TEST(Samplers, DdpmRecoversTheDataPointAndClips) {
  const auto s = NoiseSchedule::linear();
  const std::vector<float> mu{0.5f, -0.25f};
  Rng rng(4);
  std::vector<float> x{float(rng.normal()), float(rng.normal())};
  EXPECT_EQ(ddpm_sample(s, exact_eps(s, mu), x.data(), 2, rng, {}), 1000);
  EXPECT_NEAR(x[0], 0.5, 2e-2);
  EXPECT_NEAR(x[1], -0.25, 2e-2);
  // one step with a clipped prediction: x0 estimate 3 is clipped to 1
  const double ab = s.alpha_bar(10);
  std::vector<float> xt{float(std::sqrt(ab) * 3.0)}, eps{0.f}, noise{0.f};
  DdpmOptions clip;
  clip.clip_sample = true;
  ddpm_step(s, 10, eps.data(), noise.data(), xt.data(), 1, clip);
  const double ab_prev = s.alpha_bar(9), beta = s.beta(10);
  const double expect = std::sqrt(ab_prev) * beta / (1 - ab) * 1.0 +
                        std::sqrt(1 - beta) * (1 - ab_prev) / (1 - ab) * std::sqrt(ab) * 3.0;
  EXPECT_NEAR(xt[0], expect, 1e-5);
}

}  // namespace
}  // namespace rold::trainer
