// trainer/src/policy.cc: action prediction per model kind; the ODE sampler against DDIM
// (DDIM with eta = 0 is the Euler discretisation of the same probability-flow ODE).
#include "rold/trainer/policy.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <vector>

#include "rold/trainer/checkpoint.h"
#include "rold/trainer/train.h"

namespace rold::trainer {
namespace {

const std::string kDir = ROLD_TRAINER_FIXTURES;

struct Cond {
  std::vector<float> img, state, lang;
  Inputs<float> in;
  explicit Cond(const ModelConfig& c, int B) {
    Rng r(3);
    img.resize(size_t(B) * c.n_img * c.F);
    state.resize(size_t(B) * std::max(c.S, 1));
    lang.resize(size_t(B) * c.T);
    for (auto* v : {&img, &state, &lang})
      for (auto& x : *v) x = float(r.normal());
    in.B = B;
    in.img = img.data();
    in.state = state.data();
    in.lang = lang.data();
  }
};

double dist(const std::vector<float>& a, const std::vector<float>& b) {
  double s = 0;
  for (size_t i = 0; i < a.size(); ++i) s += (a[i] - b[i]) * (a[i] - b[i]);
  return std::sqrt(s);
}

TEST(Policy, OdeSamplerConvergesToTheSameSolutionAsFineDdim) {
  auto m = load_model(kDir + "/lpg.safetensors").value();
  const auto& c = m->config();
  Cond cond(c, 2);
  const size_t n = size_t(2) * c.h * c.A;
  std::vector<float> fine(n), coarse(n), ode(n);
  SampleOptions o;
  o.seed = 5;
  o.steps = 1000;
  ASSERT_TRUE(predict_actions(*m, cond.in, o, fine.data()).ok());
  o.steps = 5;
  ASSERT_TRUE(predict_actions(*m, cond.in, o, coarse.data()).ok());
  o.sampler = Sampler::kOde;
  o.tol = 1e-5;
  auto st = predict_actions(*m, cond.in, o, ode.data());
  ASSERT_TRUE(st.ok()) << st.status().to_string();
  // An untrained network is far from smooth between integer timesteps (sin(t) terms of the
  // timestep embedding), so the adaptive solver needs many evaluations here; accuracy is the
  // point of this test.
  EXPECT_GT(st->network_evals, 5);
  EXPECT_LT(st->network_evals, 5000);
  std::printf("ODE tol 1e-5: %ld evaluations, |ode - ddim1000| = %.3g, |ddim5 - ddim1000| = %.3g\n", st->network_evals,
              dist(ode, fine), dist(coarse, fine));
  EXPECT_LT(dist(ode, fine), 0.25 * dist(coarse, fine) + 1e-4);
}

TEST(Policy, KindsAndDeterminism) {
  auto dp = load_model(kDir + "/dp.safetensors").value();
  Cond cond(dp->config(), 1);
  const size_t n = size_t(dp->config().h) * dp->config().A;
  std::vector<float> a(n), b(n);
  SampleOptions o;
  o.steps = 10;
  o.seed = 9;
  auto st = predict_actions(*dp, cond.in, o, a.data());
  ASSERT_TRUE(st.ok());
  EXPECT_EQ(st->network_evals, 10);
  ASSERT_TRUE(predict_actions(*dp, cond.in, o, b.data()).ok());
  EXPECT_EQ(a, b);
  o.steps = 0;
  EXPECT_FALSE(predict_actions(*dp, cond.in, o, b.data()).ok());

  auto ata = load_model(kDir + "/ata.safetensors").value();
  EXPECT_EQ(predict_actions(*ata, cond.in, {}, a.data()).status().code(), StatusCode::kInvalidArgument);

  ModelConfig ac = ata->config();
  ac.kind = ModelKind::kAct;
  ac.task_aware = true;
  auto act = Model<float>::create(ac, 4).value();
  Cond ca(ac, 1);
  std::vector<float> z(ac.dz, 0.f), ref(n);
  ASSERT_TRUE(predict_actions(*act, ca.in, {}, a.data()).ok());
  act->ata_decode(ca.in, z.data(), ref.data());
  EXPECT_EQ(a, ref);

  ModelConfig rc = ata->config();
  rc.kind = ModelKind::kLpgRegress;
  auto reg = Model<float>::create(rc, 4).value();
  auto rs = predict_actions(*reg, ca.in, {}, a.data());
  ASSERT_TRUE(rs.ok());
  EXPECT_EQ(rs->network_evals, 1);
  std::vector<float> zr(rc.dz);
  ASSERT_TRUE(sample_latents(*reg, ca.in, {}, zr.data()).ok());
  reg->lpg_decode(ca.in, zr.data(), ref.data());
  EXPECT_EQ(a, ref);
  EXPECT_EQ(sample_latents(*ata, cond.in, {}, zr.data()).status().code(), StatusCode::kInvalidArgument);
}

// sample_latents is predict's latent: decoded, it is the reference path's chunk exactly, and
// the fast path's to float rounding.
TEST(Policy, SampledLatentsDecodeToThePredictedChunk) {
  auto m = load_model(kDir + "/lpg.safetensors").value();
  const auto& c = m->config();
  const int B = 3;
  Cond cond(c, B);
  const size_t n = size_t(B) * c.h * c.A;
  std::vector<float> z(size_t(B) * c.dz), decoded(n), reference(n), fast(n);
  SampleOptions o;
  o.steps = 8;
  o.seed = 21;
  auto st = sample_latents(*m, cond.in, o, z.data());
  ASSERT_TRUE(st.ok()) << st.status().to_string();
  EXPECT_EQ(st->network_evals, 8);
  m->lpg_decode(cond.in, z.data(), decoded.data());
  o.fast_path = false;
  ASSERT_TRUE(predict_actions(*m, cond.in, o, reference.data()).ok());
  EXPECT_EQ(decoded, reference);
  o.fast_path = true;
  ASSERT_TRUE(predict_actions(*m, cond.in, o, fast.data()).ok());
  EXPECT_LT(dist(decoded, fast), 1e-3 * (1 + dist(fast, std::vector<float>(n, 0.f))));
  o.seed = 22;  // another seed, another latent
  std::vector<float> z2(z.size());
  ASSERT_TRUE(sample_latents(*m, cond.in, o, z2.data()).ok());
  EXPECT_GT(dist(z, z2), 1e-3);

  // zero_latent: the LPG left out, the ATA decodes z = 0 (both paths), whatever the seed
  std::vector<float> zero(z.size(), 0.f), at_zero(n), zero_ref(n);
  m->lpg_decode(cond.in, zero.data(), at_zero.data());
  o.zero_latent = true;
  for (bool fast_path : {true, false}) {
    o.fast_path = fast_path;
    auto zs = predict_actions(*m, cond.in, o, zero_ref.data());
    ASSERT_TRUE(zs.ok()) << zs.status().to_string();
    EXPECT_EQ(zs->network_evals, 0);
    EXPECT_EQ(zero_ref, at_zero);
  }
  EXPECT_GT(dist(at_zero, fast), 1e-3);
}

// latent_scale s: the sampler runs in the scaled space with the same network, so a sample
// is the unscaled model's divided by s, and predict decodes that; the loss sees s * z.
TEST(Policy, LatentScaleDividesTheSampleAndScalesTheTrainingLatent) {
  auto m = load_model(kDir + "/lpg.safetensors").value();
  const ModelConfig c = m->config();
  const int B = 3;
  Cond cond(c, B);
  SampleOptions o;
  o.steps = 8;
  o.seed = 5;
  std::vector<float> z1(size_t(B) * c.dz), z2(z1.size());
  ASSERT_TRUE(sample_latents(*m, cond.in, o, z1.data()).ok());
  m->set_latent_scale(2.5);
  ASSERT_TRUE(sample_latents(*m, cond.in, o, z2.data()).ok());
  for (size_t i = 0; i < z1.size(); ++i) EXPECT_FLOAT_EQ(z2[i], z1[i] / 2.5f) << i;
  const size_t n = size_t(B) * c.h * c.A;
  std::vector<float> decoded(n), predicted(n);
  m->lpg_decode(cond.in, z2.data(), decoded.data());
  for (bool fast : {false, true}) {
    o.fast_path = fast;
    ASSERT_TRUE(predict_actions(*m, cond.in, o, predicted.data()).ok());
    EXPECT_LT(dist(decoded, predicted), 1e-3 * (1 + dist(decoded, std::vector<float>(n, 0.f)))) << fast;
  }
  // The loss of z at scale 2.5 is the loss of 2.5 z at scale 1.
  std::vector<float> z(size_t(B) * c.dz), z_scaled(z.size()), eps(z.size()), t(B, 300.f);
  Rng r(8);
  for (size_t i = 0; i < z.size(); ++i) {
    z[i] = float(r.normal());
    z_scaled[i] = 2.5f * z[i];
    eps[i] = float(r.normal());
  }
  const double scaled = m->lpg_loss(cond.in, z.data(), t.data(), eps.data(), false, false, nullptr);
  m->set_latent_scale(1.0);
  const double plain = m->lpg_loss(cond.in, z_scaled.data(), t.data(), eps.data(), false, false, nullptr);
  EXPECT_NEAR(scaled, plain, 1e-6 * plain);
  // In the config JSON only when not 1, and read back.
  ModelConfig k = c;
  EXPECT_EQ(k.to_json().find("latent_scale"), std::string::npos);
  k.latent_scale = 0.75;
  EXPECT_EQ(ModelConfig::from_json(k.to_json()).value().latent_scale, 0.75);
  k.latent_scale = -1;
  EXPECT_FALSE(ModelConfig::from_json(k.to_json()).ok());
}

// Trained and sampled end to end on a latent the observation determines (z = M x, var(z) ~ 1):
// an LPG that predicts x0 learns it, and its DDIM samples land on it. (With the paper's
// epsilon target the same network's samples run away, norm ~8x the latent's: the final
// LayerNorm bounds the output while eps at large t is x_t itself; docs/experiments.md.)
double trained_toy_lpg_sample_mse(Prediction prediction, double* target_var) {
  ModelConfig c = ModelConfig::preset_config("tiny", ModelKind::kLpg).value();
  c.d = 64;
  c.den_layers = 2;
  c.dz = 8;
  c.F = 16;
  c.T = 4;
  c.prediction = prediction;
  auto m = Model<float>::create(c, 7).value();
  Rng rng(11);
  std::vector<float> M(size_t(c.dz) * c.F);
  for (auto& v : M) v = float(rng.normal() / std::sqrt(double(c.F)));
  std::vector<float> img, z, lang;
  auto make = [&](int B) {
    img.resize(size_t(B) * c.F);
    z.assign(size_t(B) * c.dz, 0.f);
    lang.assign(size_t(B) * c.T, 0.f);
    for (auto& v : img) v = float(rng.normal());
    for (int b = 0; b < B; ++b)
      for (int j = 0; j < c.dz; ++j)
        for (int k = 0; k < c.F; ++k) z[size_t(b) * c.dz + j] += M[size_t(j) * c.F + k] * img[size_t(b) * c.F + k];
    Inputs<float> in;
    in.B = B;
    in.img = img.data();
    in.lang = lang.data();
    return in;
  };
  StepOptions so;
  so.peak_lr = 1e-3;
  so.warmup = 50;
  so.total = 300;
  Optimizer opt(m->params(), so);
  const int B = 32;
  std::vector<float> t(B), eps(size_t(B) * c.dz);
  for (int s = 0; s < so.total; ++s) {
    const Inputs<float> in = make(B);
    for (auto& v : t) v = float(std::min<uint64_t>(999, uint64_t(rng.uniform() * 1000)));
    for (auto& v : eps) v = float(rng.normal());
    m->params().zero_grad();
    m->lpg_loss(in, z.data(), t.data(), eps.data(), true, true, &rng);
    opt.step(m->params());
  }
  const Inputs<float> in = make(64);
  std::vector<float> zs(z.size());
  EXPECT_TRUE(sample_latents(*m, in, SampleOptions{}, zs.data()).ok());
  double err = 0, var = 0;
  for (size_t i = 0; i < z.size(); ++i) {
    err += (zs[i] - z[i]) * (zs[i] - z[i]);
    var += z[i] * z[i];
  }
  *target_var = var / double(z.size());
  return err / double(z.size());
}

TEST(Policy, AnLpgPredictingX0LearnsALatentTheObservationDetermines) {
  double var = 0;
  const double mse = trained_toy_lpg_sample_mse(Prediction::kSample, &var);
  EXPECT_GT(var, 0.5);
  std::printf("x0 LPG: sample MSE %.4f, latent variance %.4f\n", mse, var);
  EXPECT_LT(mse, 0.1 * var) << "DDIM-50 samples of the trained x0-predicting LPG miss the latent";
}

}  // namespace
}  // namespace rold::trainer
