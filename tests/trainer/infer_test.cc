// trainer/src/infer.cc: the packed few-row Linear against the naive one, the thread team, and the
// inference session against the reference (training-path) forward of models.cc.
#include "rold/trainer/infer.h"

#include <gtest/gtest.h>

#include <cmath>
#include <memory>
#include <string>
#include <vector>

#include "layers.h"

namespace rold::trainer {
namespace {

std::vector<float> normal_vec(Rng& rng, size_t n) {
  std::vector<float> v(n);
  for (auto& x : v) x = float(rng.normal());
  return v;
}

std::vector<float, AlignedAllocator<float>> packed(const std::vector<float>& w, int O, int I) {
  std::vector<float, AlignedAllocator<float>> p(packed_floats(O, I), -1.f);
  pack_weight(p.data(), w.data(), O, I);
  return p;
}

TEST(LinearPacked, MatchesNaiveForEveryShapeSliceAndEpilogue) {
  Rng rng(1);
  for (int N : {1, 2, 3, 4, 5, 6, 7, 9, 13, 17})
    for (int I : {1, 7, 16, 33, 512})
      for (int O : {1, 5, 16, 37, 64, 65, 130, 200}) {
        const auto x = normal_vec(rng, size_t(N) * I), w = normal_vec(rng, size_t(O) * I), b = normal_vec(rng, O),
                   y0 = normal_vec(rng, size_t(N) * O);
        const auto p = packed(w, O, I);
        const PackedWeight pw{p.data(), O, I};
        std::vector<float> ref(size_t(N) * O);
        linear_forward_naive(ref.data(), x.data(), w.data(), b.data(), N, I, O);
        for (Epilogue ep : {Epilogue::kStore, Epilogue::kAdd, Epilogue::kGelu, Epilogue::kLeaky}) {
          std::vector<float> want = ref;
          if (ep == Epilogue::kAdd)
            for (size_t i = 0; i < want.size(); ++i) want[i] += y0[i];
          if (ep == Epilogue::kGelu) gelu_forward_naive(want.data(), ref.data(), want.size());
          if (ep == Epilogue::kLeaky) leaky_relu_forward(want.data(), ref.data(), want.size());
          std::vector<float> y = y0;
          const int cut = pw.blocks() / 3;  // two slices, as two team members compute them
          linear_packed_forward(y.data(), O, x.data(), pw, b.data(), N, 0, cut, ep);
          linear_packed_forward(y.data(), O, x.data(), pw, b.data(), N, cut, pw.blocks(), ep);
          for (size_t i = 0; i < y.size(); ++i)
            ASSERT_NEAR(y[i], want[i], 2e-5f * (std::sqrt(float(I)) + std::abs(want[i])))
                << "N=" << N << " I=" << I << " O=" << O << " epilogue " << int(ep) << " at " << i;
        }
      }
}

TEST(LinearPacked, PacksInputMajorBlocksZeroPadded) {
  const int O = 70, I = 3;
  std::vector<float> w(O * I);
  for (int o = 0; o < O; ++o)
    for (int i = 0; i < I; ++i) w[o * I + i] = float(1000 * o + i);
  const auto p = packed(w, O, I);
  ASSERT_EQ(p.size(), size_t(2 * kPackCols * I));
  for (int k = 0; k < 2; ++k)
    for (int i = 0; i < I; ++i)
      for (int c = 0; c < kPackCols; ++c) {
        const int o = k * kPackCols + c;
        EXPECT_EQ(p[(size_t(k) * I + i) * kPackCols + c], o < O ? float(1000 * o + i) : 0.f)
            << k << "," << i << "," << c;
      }
}

TEST(LinearPacked, WritesOnlyItsColumnsOfStridedRows) {
  Rng rng(2);
  const int N = 3, I = 20, O = 150, ldy = 170;
  const auto x = normal_vec(rng, N * I), w = normal_vec(rng, O * I);
  const auto p = packed(w, O, I);
  std::vector<float> y(N * ldy, 7.f), ref(N * O);
  linear_packed_forward(y.data(), ldy, x.data(), PackedWeight{p.data(), O, I}, nullptr, N, 1, 2, Epilogue::kStore);
  linear_forward_naive(ref.data(), x.data(), w.data(), static_cast<const float*>(nullptr), N, I, O);
  for (int n = 0; n < N; ++n)
    for (int c = 0; c < ldy; ++c) {
      const float v = y[n * ldy + c];
      if (c >= kPackCols && c < 2 * kPackCols)
        EXPECT_NEAR(v, ref[n * O + c], 1e-4f);
      else
        EXPECT_EQ(v, 7.f) << n << "," << c;
    }
}

TEST(ThreadTeam, EveryMemberRunsAndBarriersOrderThePhases) {
  for (int n : {1, 2, 3}) {
    ThreadTeam team(n);
    std::vector<int> a(n), b(n);
    for (int rep = 0; rep < 200; ++rep) {
      team.run([&](int tid) {
        a[tid] = rep;
        team.barrier();
        int s = 0;  // every member sees every write of the first phase
        for (int v : a) s += v == rep;
        b[tid] = s;
      });
      for (int t = 0; t < n; ++t) ASSERT_EQ(b[t], n) << "team of " << n << ", rep " << rep;
    }
  }
}

// Random weights everywhere (LayerNorm gains and biases too), then session vs reference.
struct Case {
  int d, heads, n_img, S, F, B, threads;
  bool task_aware, obs_agnostic;
};

// A model of `kind` shaped by k, every parameter but pe moved off its initialisation.
std::unique_ptr<Model<float>> noisy_model(ModelKind kind, const Case& k, Rng& rng,
                                          Prediction prediction = Prediction::kEpsilon) {
  ModelConfig c;
  c.kind = kind;
  c.prediction = prediction;
  c.d = k.d;
  c.heads = k.heads;
  c.n_img = k.n_img;
  c.S = k.S;
  c.F = k.F;
  c.T = 40;
  c.task_aware = k.task_aware;
  c.obs_agnostic = k.obs_agnostic;
  c.enc_layers = 1;
  c.cond_layers = 2;
  c.dec_layers = 2;
  c.den_layers = 3;
  auto m = Model<float>::create(c, 11).value();
  for (const auto& e : m->params().entries()) {
    if (e.name.ends_with("pe")) continue;
    float* v = m->params().values().data() + e.offset;
    for (size_t i = 0; i < e.size; ++i) v[i] += float(0.1 * rng.normal());
  }
  return m;
}

// Random conditions for a batch of B.
struct Conditions {
  std::vector<float> img, state, lang;
  Inputs<float> in;
  Conditions(const ModelConfig& c, int B, Rng& rng)
      : img(normal_vec(rng, size_t(B) * c.n_img * c.F)),
        state(normal_vec(rng, size_t(B) * std::max(c.S, 1))),
        lang(normal_vec(rng, size_t(B) * c.T)) {
    in.B = B;
    in.img = img.data();
    in.state = state.data();
    in.lang = lang.data();
  }
};

TEST(InferSession, MatchesTheReferenceForward) {
  const Case cases[] = {
      {32, 4, 1, 0, 64, 1, 2, false, false},   {32, 4, 2, 5, 64, 2, 2, false, false},
      {64, 8, 1, 0, 64, 1, 1, false, false},  // d == F: img_emb ends with its LayerNorm
      {48, 4, 3, 3, 32, 2, 3, true, false},    {32, 2, 1, 0, 64, 1, 2, false, true},
      {128, 8, 1, 0, 512, 1, 2, false, false}, {32, 4, 1, 2, 64, 7, 2, false, false},
  };
  for (const Case& k : cases) {
    Rng rng(5);
    auto m = noisy_model(ModelKind::kLpg, k, rng);
    const ModelConfig& c = m->config();
    const int B = k.B;
    const Conditions cond(c, B, rng);
    const Inputs<float>& in = cond.in;
    const auto z = normal_vec(rng, size_t(B) * c.dz);
    ASSERT_TRUE(InferSession::supports(c, B));
    InferSession s(*m, B, k.threads);
    s.set_condition(in);
    const std::string what = "d=" + std::to_string(k.d) + " n_img=" + std::to_string(k.n_img) +
                             " S=" + std::to_string(k.S) + " B=" + std::to_string(B);
    std::vector<float> got(size_t(B) * c.dz), want(got.size());
    for (float t : {0.f, 37.f, 999.f}) {
      const std::vector<float> tb(B, t);
      m->lpg_epsilon(in, z.data(), tb.data(), want.data());
      s.lpg_epsilon(z.data(), t, got.data());
      for (size_t i = 0; i < got.size(); ++i)
        ASSERT_NEAR(got[i], want[i], 1e-4f * (1 + std::abs(want[i]))) << what << " t=" << t << " at " << i;
    }
    std::vector<float> act(size_t(B) * c.h * c.A), act_ref(act.size());
    m->lpg_decode(in, z.data(), act_ref.data());
    s.ata_decode(z.data(), act.data());
    for (size_t i = 0; i < act.size(); ++i)
      ASSERT_NEAR(act[i], act_ref[i], 1e-4f * (1 + std::abs(act_ref[i]))) << what << " decode at " << i;
  }
}

TEST(InferSession, DpMatchesTheReferenceForward) {
  const Case cases[] = {
      {32, 4, 1, 0, 64, 1, 1, false, false},
      {32, 4, 2, 5, 64, 3, 2, false, false},
      {64, 8, 1, 0, 64, 2, 2, false, false},  // d == F
      {48, 4, 1, 3, 32, 5, 3, false, false},
  };
  for (const Case& k : cases) {
    Rng rng(6);
    auto m = noisy_model(ModelKind::kDp, k, rng);
    const ModelConfig& c = m->config();
    const int B = k.B;
    const Conditions cond(c, B, rng);
    const Inputs<float>& in = cond.in;
    const auto xt = normal_vec(rng, size_t(B) * c.h * c.A);
    ASSERT_TRUE(InferSession::supports(c, B));
    InferSession s(*m, B, k.threads);
    s.set_condition(in);
    std::vector<float> got(xt.size()), want(xt.size());
    for (float t : {0.f, 512.f, 999.f}) {
      const std::vector<float> tb(B, t);
      m->dp_epsilon(in, xt.data(), tb.data(), want.data());
      s.dp_epsilon(xt.data(), t, got.data());
      for (size_t i = 0; i < got.size(); ++i)
        ASSERT_NEAR(got[i], want[i], 1e-4f * (1 + std::abs(want[i])))
            << "dp d=" << k.d << " B=" << B << " t=" << t << " at " << i;
    }
  }
}

// A denoiser trained for x0 or v: the session and the reference forward both return epsilon,
// the network's output converted once (the same weights as an epsilon model give the raw
// output).
TEST(InferSession, ConvertsTheConfiguredPredictionToEpsilon) {
  const Case k{32, 4, 1, 0, 64, 3, 2, false, false};
  static const NoiseSchedule sched = NoiseSchedule::linear();
  for (ModelKind kind : {ModelKind::kLpg, ModelKind::kDp}) {
    for (Prediction p : {Prediction::kSample, Prediction::kV}) {
      Rng r_raw(8), r(8);
      auto raw = noisy_model(kind, k, r_raw);
      auto m = noisy_model(kind, k, r, p);
      const ModelConfig& c = m->config();
      const Conditions cond(c, k.B, r);
      const int n = kind == ModelKind::kLpg ? c.dz : c.h * c.A;
      const auto x = normal_vec(r, size_t(k.B) * n);
      InferSession s(*m, k.B, k.threads);
      s.set_condition(cond.in);
      std::vector<float> out(x.size()), want(x.size()), got(x.size());
      for (float t : {0.f, 500.f, 999.f}) {
        const std::vector<float> tb(k.B, t);
        if (kind == ModelKind::kLpg) {
          raw->lpg_epsilon(cond.in, x.data(), tb.data(), out.data());
          m->lpg_epsilon(cond.in, x.data(), tb.data(), want.data());
          s.lpg_epsilon(x.data(), t, got.data());
        } else {
          raw->dp_epsilon(cond.in, x.data(), tb.data(), out.data());
          m->dp_epsilon(cond.in, x.data(), tb.data(), want.data());
          s.dp_epsilon(x.data(), t, got.data());
        }
        to_epsilon(p, sched.alpha_bar(int(t)), x.data(), out.data(), out.size());
        for (size_t i = 0; i < x.size(); ++i) {
          ASSERT_NEAR(want[i], out[i], 1e-4f * (1 + std::abs(out[i]))) << kPredictionNames[int(p)] << " t=" << t;
          ASSERT_NEAR(got[i], out[i], 1e-4f * (1 + std::abs(out[i]))) << kPredictionNames[int(p)] << " t=" << t;
        }
      }
    }
  }
}

// The session packs lpg and dp only; the other policy kinds take the reference forward.
TEST(InferSession, SupportsOnlyLpgAndDp) {
  for (ModelKind k : {ModelKind::kAta, ModelKind::kAct, ModelKind::kLpgRegress, ModelKind::kLisa})
    EXPECT_FALSE(InferSession::supports(ModelConfig::preset_config("tiny", k).value(), 1)) << model_kind_name(k);
  EXPECT_TRUE(InferSession::supports(ModelConfig::preset_config("tiny", ModelKind::kLpg).value(), 1));
}

}  // namespace
}  // namespace rold::trainer
