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
  if (kind == ModelKind::kAct) c.task_aware = true;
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

TEST(Models, NonDiffusionLpgGradients) {
  check_model_grads(small_config(ModelKind::kLpgRegress));
}

TEST(Models, DpGradients) {
  auto c = small_config(ModelKind::kDp);
  c.F = 12;
  check_model_grads(c);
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
  auto c = ModelConfig::preset_config("tiny", ModelKind::kAta).value();
  c.enc_layers = c.cond_layers = 1;
  c.dec_layers = 2;
  c.F = 128;
  auto m = Model<float>::create(c).value();
  const int B = 4;
  std::vector<float> a(B * c.h * c.A, 0.1f), img(B * c.F, 0.2f), noise(B * c.dz, 0.3f);
  Inputs<float> in;
  in.B = B;
  in.actions = a.data();
  in.img = img.data();
  Rng rng(1);
  m->params().zero_grad();
  m->ata_loss(in, noise.data(), true, true, &rng);
  const size_t blocks = m->arena().num_blocks(), cap = m->arena().capacity();
  for (int i = 0; i < 3; ++i) {
    m->params().zero_grad();
    m->ata_loss(in, noise.data(), true, true, &rng);
  }
  EXPECT_EQ(m->arena().num_blocks(), blocks);
  EXPECT_EQ(m->arena().capacity(), cap);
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
