// trainer/src/diffusion.cc: schedule values, DDIM spacing, and samplers against an exact
// denoiser (data concentrated at one point mu, so eps*(x, t) is known in closed form).
#include "rold/trainer/diffusion.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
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

TEST(Schedule, AlphaBarAtARealTimestep) {
  const auto s = NoiseSchedule::linear();
  for (int t : {0, 1, 500, 999}) EXPECT_EQ(s.alpha_bar_at(t), s.alpha_bar(t));
  const double mid = s.alpha_bar_at(10.5);
  EXPECT_LT(mid, s.alpha_bar(10));
  EXPECT_GT(mid, s.alpha_bar(11));
  EXPECT_NEAR(1.0 / (1.0 + std::pow(s.sigma(10.5), 2)), mid, 1e-15);
}

// Every target converts back to the noise it was made with, at both ends of the schedule.
TEST(Prediction, TargetsConvertBackToEpsilon) {
  const auto s = NoiseSchedule::linear();
  for (Prediction p : {Prediction::kEpsilon, Prediction::kSample, Prediction::kV}) {
    for (int t : {0, 1, 480, 999}) {
      const double ab = s.alpha_bar(t);
      const std::vector<double> x0{0.3, -1.7, 4.0}, eps{1.1, 0.2, -2.5};
      std::vector<double> target(3), x_t(3);
      prediction_target(p, ab, x0.data(), eps.data(), target.data(), 3);
      for (int i = 0; i < 3; ++i) x_t[i] = std::sqrt(ab) * x0[i] + std::sqrt(1 - ab) * eps[i];
      if (p == Prediction::kSample) {
        EXPECT_EQ(target, x0);
      } else if (p == Prediction::kEpsilon) {
        EXPECT_EQ(target, eps);
      } else {
        EXPECT_NEAR(target[0], std::sqrt(ab) * 1.1 - std::sqrt(1 - ab) * 0.3, 1e-15);
      }
      to_epsilon(p, ab, x_t.data(), target.data(), 3);
      for (int i = 0; i < 3; ++i) EXPECT_NEAR(target[i], eps[i], 1e-9) << kPredictionNames[int(p)] << " t=" << t;
    }
  }
  EXPECT_EQ(parse_prediction("v_prediction").value(), Prediction::kV);
  EXPECT_EQ(parse_prediction("sample").value(), Prediction::kSample);
  const auto bad = parse_prediction("x0");
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("epsilon, sample or v_prediction, got 'x0'"), std::string::npos);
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

// Data ~ N(mu, v I): in y = x / sqrt(alpha_bar) = x0 + sigma eps the optimal denoiser is
// D = mu + v / (v + sigma^2) (y - mu), and the probability-flow ODE scales y - mu by
// sqrt((v + sigma^2) / (v + sigma_start^2)). Every sampler here ends with x = D at sigma(0)
// (DDIM's last step, the ODE's last Euler step), so that is the exact answer they approach.
struct GaussianData {
  const NoiseSchedule& s;
  std::vector<float> mu;
  double v;
  EpsFn eps() const {
    return [this](const float* x, float t, float* e) {
      const double sg = s.sigma(t);
      for (size_t i = 0; i < mu.size(); ++i) {
        const double y = x[i] * std::sqrt(1 + sg * sg);
        e[i] = float(sg * (y - mu[i]) / (v + sg * sg));
      }
    };
  }
  // From x at timestep t_start (DDIM's leading spacing starts below T-1).
  std::vector<double> exact(const std::vector<float>& x_T, int t_start) const {
    const double s0 = s.sigma(t_start), s1 = s.sigma(0);
    const double to_s1 = std::sqrt((v + s1 * s1) / (v + s0 * s0)), denoise = v / (v + s1 * s1);
    std::vector<double> x0(x_T.size());
    for (size_t i = 0; i < x0.size(); ++i) x0[i] = mu[i] + (x_T[i] * std::sqrt(1 + s0 * s0) - mu[i]) * to_s1 * denoise;
    return x0;
  }
  // Mean absolute error of a sampler over a few starting points.
  template <class Sample>
  double error(Sample&& sample, int t_start) const {
    Rng rng(9);
    double err = 0;
    int count = 0;
    for (int rep = 0; rep < 8; ++rep) {
      std::vector<float> x(mu.size());
      for (auto& e : x) e = float(rng.normal());
      const auto want = exact(x, t_start);
      sample(x.data());
      for (size_t i = 0; i < x.size(); ++i, ++count) err += std::abs(x[i] - want[i]);
    }
    return err / count;
  }
};

TEST(Samplers, Dpm2mSolvesTheGaussianOdeToSecondOrder) {
  const auto s = NoiseSchedule::linear();
  const GaussianData g{s, {0.5f, -0.25f, 0.75f, 0.f, 1.5f, -1.f}, 0.04};
  const EpsFn f = g.eps();
  const double ddim50 = g.error([&](float* x) { ddim_sample(s, f, x, g.mu.size(), 50, {}); }, ddim_timesteps(s, 50)[0]);
  auto dpm = [&](int steps) {
    return g.error([&](float* x) { dpm2m_sample(s, f, x, g.mu.size(), steps); }, s.num_steps() - 1);
  };
  const double e10 = dpm(10), e20 = dpm(20), e40 = dpm(40), e80 = dpm(80);
  std::printf("Gaussian ODE, mean |x - exact|: DDIM-50 %.2e; DPM-Solver++(2M) 10: %.2e, 20: %.2e, 40: %.2e, 80: %.2e\n",
              ddim50, e10, e20, e40, e80);
  EXPECT_LT(e10, ddim50);  // a fifth of DDIM's evaluations, a smaller error
  // second order once the steps are small: doubling them divides the error by ~4
  EXPECT_LT(e40, e20 / 3);
  EXPECT_LT(e80, e40 / 3);
  EXPECT_NEAR(dpm(1000), 0.0, 1e-4);  // and it converges to the exact solution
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
