// Whole models of trainer/src/models.cc: gradients of every trainable parameter against
// central finite differences (double, dropout on with fixed masks), state_dict names,
// arena reuse, float vs double.
#include "rold/trainer/models.h"

#include <gtest/gtest.h>

#include "trainer/grad_check.h"

namespace rold::trainer {
namespace {

using testing::check_params;
using testing::GradCheck;
using testing::random_vec;

ModelConfig small_config(ModelKind kind) {
  ModelConfig c;
  c.kind = kind;
  c.preset = "test";
  c.d = 8;
  c.heads = 2;
  c.enc_layers = 1;
  c.cond_layers = 1;
  c.dec_layers = 2;
  c.den_layers = 2;
  c.dz = 3;
  c.h = 3;
  c.A = 2;
  c.F = 8;
  c.T = 5;
  c.S = 0;
  c.n_img = 2;
  c.dropout = 0.1;
  if (kind == ModelKind::kAct || kind == ModelKind::kLisa) c.task_aware = true;
  c.codebook = 4;
  c.commitment = 0.3;
  c.code_weight = 0.7;
  return c;
}

struct Data {
  std::vector<double> actions, mask, img, state, lang, noise, z, t, eps;
  Inputs<double> in;
  Data(const ModelConfig& c, int B, uint64_t seed) {
    Rng rng(seed);
    actions = random_vec(rng, size_t(B) * c.h * c.A, 0.5);
    mask.assign(actions.size(), 1.0);
    mask[1] = 0.0;  // one absent dimension
    img = random_vec(rng, size_t(B) * c.n_img * c.F);
    state = random_vec(rng, size_t(B) * std::max(c.S, 1));
    lang = random_vec(rng, size_t(B) * c.T);
    noise = random_vec(rng, size_t(B) * c.dz);
    z = random_vec(rng, size_t(B) * c.dz);
    eps = random_vec(rng, size_t(B) * std::max(c.dz, c.h * c.A));
    for (int b = 0; b < B; ++b) t.push_back(double(137 * b + 50));
    in.B = B;
    in.actions = actions.data();
    in.mask = mask.data();
    in.img = img.data();
    in.state = c.S > 0 ? state.data() : nullptr;
    in.lang = lang.data();
  }
};

// Perturb every parameter so LayerNorms are not at their identity initialisation.
void randomize(Model<double>& m) {
  Rng r(5);
  for (auto& e : m.params().entries()) {
    if (e.name.size() >= 2 && e.name.compare(e.name.size() - 2, 2, "pe") == 0) continue;
    double* v = m.params().values().data() + e.offset;
    for (size_t i = 0; i < e.size; ++i) v[i] += 0.1 * r.normal();
  }
}

double check_model_grads(const ModelConfig& cfg, int per_tensor = 6) {
  auto mr = Model<double>::create(cfg, 3);
  EXPECT_TRUE(mr.ok()) << mr.status().to_string();
  auto& m = **mr;
  randomize(m);
  Data data(cfg, 2, 17);
  Rng rng(1);
  auto loss = [&](bool backward) -> double {
    rng = Rng(42);
    if (is_autoencoder(cfg.kind)) return m.ata_loss(data.in, data.noise.data(), true, backward, &rng);
    if (cfg.kind == ModelKind::kDp)
      return m.dp_loss(data.in, data.actions.data(), data.t.data(), data.eps.data(), true, backward, &rng);
    return m.lpg_loss(data.in, data.z.data(), data.t.data(), data.eps.data(), true, backward, &rng);
  };
  m.params().zero_grad();
  loss(true);
  GradCheck g;
  check_params(
      g, m.params(), [&] { return loss(false); }, per_tensor, 1e-5, 1e-4);
  EXPECT_GT(g.checked, 50);
  EXPECT_LT(g.max_err, 1e-5) << model_kind_name(cfg.kind) << ": " << g.worst;
  return g.max_err;
}

TEST(Models, AtaGradients) {
  check_model_grads(small_config(ModelKind::kAta));
}

TEST(Models, AtaWithLowDimStateAndOutLinearAdapter) {
  auto c = small_config(ModelKind::kAta);
  c.S = 3;
  c.F = 12;
  check_model_grads(c);
}

TEST(Models, TaskAwareAtaGradients) {
  auto c = small_config(ModelKind::kAta);
  c.task_aware = true;
  check_model_grads(c);
}

TEST(Models, ObsAgnosticAtaGradients) {
  auto c = small_config(ModelKind::kAta);
  c.obs_agnostic = true;
  check_model_grads(c);
}

TEST(Models, ActGradients) {
  check_model_grads(small_config(ModelKind::kAct));
}

TEST(Models, LpgGradients) {
  auto c = small_config(ModelKind::kLpg);
  c.S = 2;
  check_model_grads(c);
}

TEST(Models, DenoiserGradientsForEveryPrediction) {
  for (ModelKind k : {ModelKind::kLpg, ModelKind::kDp})
    for (Prediction p : {Prediction::kSample, Prediction::kV}) {
      auto c = small_config(k);
      c.prediction = p;
      c.latent_scale = 1.5;
      SCOPED_TRACE(std::string(model_kind_name(k)) + " " + kPredictionNames[int(p)]);
      check_model_grads(c);
    }
}

// The loss is the MSE between the network's raw output and the configured target, and
// lpg_epsilon / dp_epsilon give that same output converted to epsilon: recovered from it, the
// prediction reproduces the loss.
TEST(Models, DenoiserLossIsTheMseToItsPredictionTarget) {
  static const NoiseSchedule sched = NoiseSchedule::linear();
  for (ModelKind k : {ModelKind::kLpg, ModelKind::kDp})
    for (Prediction p : {Prediction::kEpsilon, Prediction::kSample, Prediction::kV}) {
      auto c = small_config(k);
      c.prediction = p;
      c.latent_scale = k == ModelKind::kLpg ? 2.0 : 1.0;
      auto m = Model<double>::create(c, 3).value();
      randomize(*m);
      const int B = 3;
      Data data(c, B, 19);
      const bool lpg = k == ModelKind::kLpg;
      const int n = lpg ? c.dz : c.h * c.A;
      const double* x0 = lpg ? data.z.data() : data.actions.data();
      std::vector<double> xt(size_t(B) * n), pred(xt.size());
      for (int b = 0; b < B; ++b) {
        const double ab = sched.alpha_bar(int(data.t[b]));
        for (int j = 0; j < n; ++j) {
          const size_t i = size_t(b) * n + j;
          xt[i] = std::sqrt(ab) * c.latent_scale * x0[i] + std::sqrt(1 - ab) * data.eps[i];
        }
      }
      double loss = 0;
      if (lpg) {
        loss = m->lpg_loss(data.in, data.z.data(), data.t.data(), data.eps.data(), false, false, nullptr);
        m->lpg_epsilon(data.in, xt.data(), data.t.data(), pred.data());
      } else {
        data.in.mask = nullptr;
        loss = m->dp_loss(data.in, data.actions.data(), data.t.data(), data.eps.data(), false, false, nullptr);
        m->dp_epsilon(data.in, xt.data(), data.t.data(), pred.data());
      }
      double want = 0;
      for (int b = 0; b < B; ++b) {
        const double ab = sched.alpha_bar(int(data.t[b])), a = std::sqrt(ab), s = std::sqrt(1 - ab);
        for (int j = 0; j < n; ++j) {
          const size_t i = size_t(b) * n + j;
          const double e = pred[i], x = c.latent_scale * x0[i];
          double out = e, target = data.eps[i];  // epsilon
          if (p == Prediction::kSample) out = (xt[i] - s * e) / a, target = x;
          if (p == Prediction::kV) out = (e - s * xt[i]) / a, target = a * data.eps[i] - s * x;
          want += (out - target) * (out - target);
        }
      }
      EXPECT_NEAR(loss, want / (double(B) * n), 1e-9 * (1 + loss))
          << model_kind_name(k) << " " << kPredictionNames[int(p)];
    }
}

TEST(Models, PredictionIsInTheConfigOfDenoisersOnly) {
  for (ModelKind k : {ModelKind::kAta, ModelKind::kLpg, ModelKind::kLpgRegress, ModelKind::kDp}) {
    ModelConfig c = ModelConfig::preset_config("tiny", k).value();
    EXPECT_EQ(c.to_json().find("prediction"), std::string::npos) << model_kind_name(k);  // epsilon: as before
    c.prediction = Prediction::kSample;
    const bool denoiser = k == ModelKind::kLpg || k == ModelKind::kDp;
    EXPECT_EQ(c.to_json().find(R"("prediction":"sample")") != std::string::npos, denoiser) << model_kind_name(k);
    if (denoiser) {
      EXPECT_EQ(ModelConfig::from_json(c.to_json()).value().prediction, Prediction::kSample);
    }
  }
  const auto bad = ModelConfig::from_json(R"({"kind":"lpg","prediction":"x0"})");
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("config 'prediction': prediction must be epsilon, sample or v_prediction"),
            std::string::npos)
      << bad.status().message();
}

TEST(Models, NonDiffusionLpgGradients) {
  check_model_grads(small_config(ModelKind::kLpgRegress));
}

TEST(Models, DpGradients) {
  auto c = small_config(ModelKind::kDp);
  c.F = 12;
  check_model_grads(c);
}

// lisa: finite differences see the loss with its stop-gradient values held (the codes, sg[z_e],
// sg[e], the straight-through offset), the function whose gradient the backward computes; the
// nearest codes of every perturbed pass must stay those of the unperturbed one.
TEST(Models, LisaGradientsWithTheStraightThroughEstimator) {
  const ModelConfig c = small_config(ModelKind::kLisa);
  auto m = Model<double>::create(c, 3).value();
  randomize(*m);
  Data data(c, 3, 17);
  std::vector<int> codes(3), base;
  LisaTerms t;
  t.codes = codes.data();
  Rng rng(1);
  auto loss = [&](bool backward) {
    rng = Rng(42);
    return m->lisa_loss(data.in, true, backward, &rng, &t);
  };
  m->params().zero_grad();
  const double l0 = loss(true);
  base = codes;
  m->hold_stop_gradients(true);
  EXPECT_EQ(loss(false), l0) << "held values are the pass's own at the base point";
  int flips = 0;
  GradCheck g;
  check_params(
      g, m->params(),
      [&] {
        const double l = loss(false);
        flips += codes != base;
        return l;
      },
      6, 1e-5, 1e-4);
  EXPECT_EQ(flips, 0) << "a perturbation moved z_e across a code boundary: choose a smaller step";
  EXPECT_GT(g.checked, 50);
  EXPECT_LT(g.max_err, 1e-5) << g.worst;
  for (const char* n : {"codebook.weight", "code_head.bias", "z_down.weight", "cls"}) {
    const auto* e = m->params().find(n);
    ASSERT_NE(e, nullptr) << n;
    double norm = 0;
    for (size_t i = 0; i < e->size; ++i) norm += std::abs(m->params().grads()[e->offset + i]);
    EXPECT_GT(norm, 0.0) << n << " gets a gradient";
  }
}

// Without holding anything: with beta = 0 the encoder's gradient is the decoder's gradient at
// z_q, which the loss shows when every codebook row moves by the same step (the codes stay):
// dL/dshift_j = sum_b dL/dz_q[b, j] + the codebook term's sum_b 2 (e - z_e)[b, j] / (B dz).
TEST(Models, LisaStraightThroughPassesTheDecodersGradientToTheEncoder) {
  ModelConfig c = small_config(ModelKind::kLisa);
  c.commitment = 0;
  c.code_weight = 0;
  auto m = Model<double>::create(c, 4).value();
  randomize(*m);
  const int B = 3, dz = c.dz;
  Data data(c, B, 23);
  std::vector<int> codes(B);
  LisaTerms t;
  t.codes = codes.data();
  auto& ps = m->params();
  ps.zero_grad();
  m->lisa_loss(data.in, false, true, nullptr, &t);
  const std::vector<int> base = codes;
  std::vector<double> ze(size_t(B) * dz);
  m->ata_encode(data.in, ze.data(), nullptr);
  const auto* bias = ps.find("z_down.bias");
  const auto* cb = ps.find("codebook.weight");
  ASSERT_EQ(cb->shape, (std::vector<int64_t>{c.codebook, dz}));
  const double h = 1e-6;
  for (int j = 0; j < dz; ++j) {
    auto shift = [&](double by) {
      for (int k = 0; k < c.codebook; ++k) ps.values()[cb->offset + size_t(k) * dz + j] += by;
    };
    double cb_term = 0;
    for (int b = 0; b < B; ++b)
      cb_term += 2 * (ps.values()[cb->offset + size_t(base[b]) * dz + j] - ze[size_t(b) * dz + j]) / (B * dz);
    shift(h);
    const double lp = m->lisa_loss(data.in, false, false, nullptr, &t);
    EXPECT_EQ(codes, base);
    shift(-2 * h);
    const double lm = m->lisa_loss(data.in, false, false, nullptr, &t);
    EXPECT_EQ(codes, base);
    shift(h);
    const double analytic = ps.grads()[bias->offset + j];
    EXPECT_NEAR(analytic, (lp - lm) / (2 * h) - cb_term, 1e-6 * (1 + std::abs(analytic))) << "dim " << j;
  }
}

TEST(Models, LisaQuantisesToTheNearestRowAndPredictsACodebookRow) {
  const ModelConfig c = small_config(ModelKind::kLisa);
  auto m = Model<double>::create(c, 5).value();
  randomize(*m);
  const int B = 3;
  Data data(c, B, 29);
  std::vector<int> codes(B), predicted(B);
  LisaTerms t;
  t.codes = codes.data();
  m->lisa_loss(data.in, false, false, nullptr, &t);
  std::vector<double> ze(size_t(B) * c.dz), z(size_t(B) * c.dz);
  m->ata_encode(data.in, ze.data(), nullptr);
  const double* cb = m->params().values().data() + m->params().find("codebook.weight")->offset;
  for (int b = 0; b < B; ++b) {
    auto dist = [&](int k) {
      double s = 0;
      for (int j = 0; j < c.dz; ++j) s += std::pow(ze[b * c.dz + j] - cb[k * c.dz + j], 2);
      return s;
    };
    for (int k = 0; k < c.codebook; ++k) EXPECT_LE(dist(codes[b]), dist(k)) << "row " << b << " code " << k;
  }
  m->lisa_latent(data.in, predicted.data(), z.data());
  for (int b = 0; b < B; ++b) {
    ASSERT_GE(predicted[b], 0);
    ASSERT_LT(predicted[b], c.codebook);
    for (int j = 0; j < c.dz; ++j) EXPECT_EQ(z[b * c.dz + j], cb[predicted[b] * c.dz + j]);
  }
}

TEST(Models, LisaStateDictNamesAndConfig) {
  const ModelConfig c = small_config(ModelKind::kLisa);
  auto m = Model<float>::create(c).value();
  const auto& ps = m->params();
  EXPECT_EQ(ps.find("codebook.weight")->shape, (std::vector<int64_t>{c.codebook, c.dz}));
  EXPECT_EQ(ps.find("code_head.weight")->shape, (std::vector<int64_t>{c.codebook, c.d}));
  EXPECT_EQ(ps.find("code_head.bias")->shape, (std::vector<int64_t>{c.codebook}));
  EXPECT_EQ(ps.find("z_down.weight")->shape, (std::vector<int64_t>{c.dz, c.d})) << "z_e only, no log-variance";
  EXPECT_NE(ps.find("language_emb.weight"), nullptr);
  auto act = Model<float>::create(small_config(ModelKind::kAct)).value();
  for (const auto& e : act->params().entries()) {
    if (e.name.rfind("z_down.", 0) == 0) continue;
    ASSERT_NE(ps.find(e.name), nullptr) << e.name;
    EXPECT_EQ(ps.find(e.name)->shape, e.shape) << e.name;
  }

  // lisa's settings round-trip; the other kinds' JSON carries none of them (old checkpoints'
  // configs are written as before).
  auto l = ModelConfig::preset_config("paper", ModelKind::kLisa).value();
  EXPECT_TRUE(l.task_aware);
  EXPECT_EQ(l.codebook, 32);
  EXPECT_EQ(l.commitment, 0.25);
  EXPECT_EQ(l.code_weight, 1.0);
  l.codebook = 7;
  l.commitment = 0.5;
  l.code_weight = 2;
  auto back = ModelConfig::from_json(l.to_json());
  ASSERT_TRUE(back.ok()) << back.status().to_string();
  EXPECT_EQ(back->to_json(), l.to_json());
  EXPECT_EQ(back->codebook, 7);
  EXPECT_EQ(back->commitment, 0.5);
  EXPECT_EQ(back->code_weight, 2.0);
  EXPECT_EQ(ModelConfig::preset_config("tiny", ModelKind::kAct).value().to_json(),
            R"({"A":7,"F":512,"S":0,"T":768,"cond_layers":3,"d":128,"dec_layers":6,"den_layers":6,"dropout":0.1,)"
            R"("dz":32,"enc_layers":3,"h":16,"heads":4,"kind":"act","kl_weight":0.01,"n_img":1,)"
            R"("obs_agnostic":false,"preset":"tiny","task_aware":true})");
  for (ModelKind k : {ModelKind::kAta, ModelKind::kLpg, ModelKind::kLpgRegress, ModelKind::kDp}) {
    const std::string j = ModelConfig::preset_config("small", k).value().to_json();
    for (const char* key : {"codebook", "commitment", "code_weight"})
      EXPECT_EQ(j.find(key), std::string::npos) << model_kind_name(k) << ": " << j;
  }
  EXPECT_FALSE(ModelConfig::from_json(R"({"kind":"lisa","task_aware":false})").ok());
  auto zero = ModelConfig::from_json(R"({"kind":"lisa","task_aware":true,"codebook":0})");
  ASSERT_FALSE(zero.ok());
  EXPECT_NE(zero.status().message().find("codebook (the number of codes) must be >= 1"), std::string::npos);
  EXPECT_FALSE(ModelConfig::from_json(R"({"kind":"lisa","task_aware":true,"commitment":-1})").ok());
}

TEST(Models, AtaStateDictNames) {
  auto c = small_config(ModelKind::kAta);
  c.S = 3;
  auto m = Model<float>::create(c).value();
  const auto& ps = m->params();
  for (const char* n :
       {"action_emb.weight", "cls", "z_encoder.encoder.layers.0.self_attn.in_proj_weight", "z_encoder.ln.weight",
        "z_down.weight", "z_up.weight", "conditioner.encoder.layers.0.linear1.weight",
        "decoder.decoder.layers.1.multihead_attn.out_proj.weight", "decoder.ln.bias", "action_head.weight",
        "img_emb.down.weight", "img_emb.ln.weight", "low_dim_emb.weight", "pe"})
    EXPECT_NE(ps.find(n), nullptr) << n;
  EXPECT_EQ(ps.find("language_emb.weight"), nullptr);  // task-agnostic
  EXPECT_EQ(ps.find("z_down.weight")->shape, (std::vector<int64_t>{2 * c.dz, c.d}));
  EXPECT_EQ(ps.find("pe")->shape, (std::vector<int64_t>{1, 2 * c.h, c.d}));
  EXPECT_EQ(ps.find("cls")->shape, (std::vector<int64_t>{1, c.d}));
  EXPECT_EQ(ps.find("low_dim_emb.weight")->shape, (std::vector<int64_t>{c.d, c.S}));
  EXPECT_EQ(ps.find("z_encoder.encoder.layers.0.linear1.weight")->shape, (std::vector<int64_t>{4 * c.d, c.d}));
}

TEST(Models, LpgHoldsFrozenAutoencoder) {
  auto c = small_config(ModelKind::kLpg);
  auto m = Model<float>::create(c).value();
  const auto& ps = m->params();
  for (const char* n : {"z_up.weight", "denoiser.encoder.layers.1.norm2.weight", "denoiser.ln.weight", "z_down.weight",
                        "language_emb.weight", "img_emb.up.bias", "pe", "autoencoder.z_encoder.ln.weight",
                        "autoencoder.pe", "autoencoder.img_emb.down.weight"})
    EXPECT_NE(ps.find(n), nullptr) << n;
  EXPECT_EQ(ps.find("z_down.weight")->shape, (std::vector<int64_t>{c.dz, c.d}));
  size_t trainable = 0;
  for (const auto& e : ps.entries()) {
    const bool frozen = e.name.rfind("autoencoder.", 0) == 0 || e.name == "pe";
    EXPECT_EQ(e.trainable, !frozen) << e.name;
    if (e.trainable) trainable += e.size;
  }
  EXPECT_EQ(ps.num_trainable(), trainable);
}

TEST(Models, PresetsFollowTheContract) {
  auto paper = ModelConfig::preset_config("paper", ModelKind::kAta).value();
  EXPECT_EQ(paper.d, 512);
  EXPECT_EQ(paper.heads, 8);
  EXPECT_EQ(paper.enc_layers, 3);
  EXPECT_EQ(paper.cond_layers, 3);
  EXPECT_EQ(paper.dec_layers, 6);
  EXPECT_EQ(paper.den_layers, 6);
  EXPECT_EQ(paper.dz, 32);
  EXPECT_EQ(paper.h, 16);
  EXPECT_EQ(ModelConfig::preset_config("small", ModelKind::kLpg).value().d, 256);
  EXPECT_EQ(ModelConfig::preset_config("tiny", ModelKind::kDp).value().d, 128);
  EXPECT_FALSE(ModelConfig::preset_config("huge", ModelKind::kAta).ok());
  auto j = ModelConfig::from_json(paper.to_json());
  ASSERT_TRUE(j.ok());
  EXPECT_EQ(j->to_json(), paper.to_json());
  EXPECT_FALSE(ModelConfig::from_json("{\"d\": 10, \"heads\": 4}").ok());
}

TEST(Models, TrainingStepAllocatesNothingAfterTheFirst) {
  for (ModelKind kind : {ModelKind::kAta, ModelKind::kLisa}) {
    auto c = ModelConfig::preset_config("tiny", kind).value();
    c.enc_layers = c.cond_layers = 1;
    c.dec_layers = 2;
    c.F = 128;
    auto m = Model<float>::create(c).value();
    const int B = 4;
    std::vector<float> a(B * c.h * c.A, 0.1f), img(B * c.F, 0.2f), noise(B * c.dz, 0.3f), lang(B * c.T, 0.4f);
    Inputs<float> in;
    in.B = B;
    in.actions = a.data();
    in.img = img.data();
    in.lang = lang.data();
    Rng rng(1);
    auto step = [&] {
      m->params().zero_grad();
      if (kind == ModelKind::kLisa)
        m->lisa_loss(in, true, true, &rng);
      else
        m->ata_loss(in, noise.data(), true, true, &rng);
    };
    step();
    const size_t blocks = m->arena().num_blocks(), cap = m->arena().capacity();
    for (int i = 0; i < 3; ++i) step();
    EXPECT_EQ(m->arena().num_blocks(), blocks) << model_kind_name(kind);
    EXPECT_EQ(m->arena().capacity(), cap) << model_kind_name(kind);
  }
}

TEST(Models, FloatForwardMatchesDouble) {
  auto c = small_config(ModelKind::kAta);
  c.d = 16;
  c.F = 16;
  auto md = Model<double>::create(c, 9).value();
  auto mf = Model<float>::create(c, 9).value();
  for (size_t i = 0; i < md->params().values().size(); ++i) mf->params().values()[i] = float(md->params().values()[i]);
  Data data(c, 3, 5);
  std::vector<float> img(data.img.begin(), data.img.end());
  Inputs<float> inf;
  inf.B = 3;
  inf.img = img.data();
  std::vector<double> zd(3 * c.dz), outd(3 * c.h * c.A);
  std::vector<float> zf(3 * c.dz), outf(3 * c.h * c.A);
  std::vector<float> actf(data.actions.begin(), data.actions.end());
  inf.actions = actf.data();
  md->ata_encode(data.in, zd.data(), nullptr);
  mf->ata_encode(inf, zf.data(), nullptr);
  for (size_t i = 0; i < zd.size(); ++i) EXPECT_NEAR(zf[i], zd[i], 1e-5 * (1 + std::abs(zd[i])));
  md->ata_decode(data.in, zd.data(), outd.data());
  mf->ata_decode(inf, zf.data(), outf.data());
  for (size_t i = 0; i < outd.size(); ++i) EXPECT_NEAR(outf[i], outd[i], 1e-5 * (1 + std::abs(outd[i])));
}

TEST(Models, GradientCheckCanFail) {
  // A wrong analytic gradient must be caught: corrupt one gradient entry and re-check.
  auto c = small_config(ModelKind::kAta);
  auto m = Model<double>::create(c, 3).value();
  randomize(*m);
  Data data(c, 2, 17);
  m->params().zero_grad();
  m->ata_loss(data.in, data.noise.data(), false, true, nullptr);
  m->params().grads()[0] += 0.05;
  GradCheck g;
  check_params(
      g, m->params(), [&] { return m->ata_loss(data.in, data.noise.data(), false, false, nullptr); }, 1000);
  EXPECT_GT(g.max_err, 1e-3);
}

}  // namespace
}  // namespace rold::trainer
