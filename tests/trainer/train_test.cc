// trainer/src/train.cc: a few optimisation steps fit a fixed batch (the whole chain of
// gradients, clipping, Adam and schedule works together); LPG initialisation from an ATA;
// data-parallel replicas add up to one model's pass over the whole batch.
#include "rold/trainer/train.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "trainer/model_testing.h"

namespace rold::trainer {
namespace {

ModelConfig cfg(ModelKind kind) {
  ModelConfig c = testing_support::one_layer_config(kind, {.d = 32, .heads = 4, .dz = 8, .h = 4, .F = 32, .T = 8});
  c.dropout = 0.1;
  return c;
}

TEST(Train, AtaFitsAFixedBatch) {
  auto m = Model<float>::create(cfg(ModelKind::kAta), 1).value();
  const auto& c = m->config();
  const int B = 8;
  Rng rng(2);
  std::vector<float> a(size_t(B) * c.h * c.A), img(size_t(B) * c.F), noise(size_t(B) * c.dz);
  for (auto& v : a) v = float(rng.uniform() * 2 - 1);
  for (auto& v : img) v = float(rng.normal());
  Inputs<float> in;
  in.B = B;
  in.actions = a.data();
  in.img = img.data();
  StepOptions so;
  so.peak_lr = 1e-3;
  so.warmup = 10;
  so.total = 200;
  so.ema_decay = 0.9;
  Optimizer opt(m->params(), so);
  double first = 0, last = 0;
  for (int s = 0; s < 150; ++s) {
    for (auto& v : noise) v = float(rng.normal());
    m->params().zero_grad();
    const double l = m->ata_loss(in, noise.data(), true, true, &rng);
    if (s == 0) first = l;
    last = l;
    opt.step(m->params());
  }
  EXPECT_EQ(opt.adam().steps(), 150);
  EXPECT_LT(last, 0.5 * first) << "first " << first << " last " << last;
  EXPECT_NE(opt.ema().shadow()[0], m->params().values()[0]);
}

// One batch of every input a model may read, with a mask of varying real dimensions.
struct Batch {
  std::vector<float> a, mask, img, state, lang, noise, z, t, eps, eps_act;
  Inputs<float> in;
  Batch(const ModelConfig& c, int B, uint64_t seed) {
    Rng rng(seed);
    auto fill = [&](std::vector<float>& v, size_t n) {
      v.resize(n);
      for (auto& x : v) x = float(rng.normal() * 0.5);
    };
    fill(a, size_t(B) * c.h * c.A);
    fill(img, size_t(B) * c.n_img * c.F);
    fill(state, size_t(B) * c.S);
    fill(lang, size_t(B) * c.T);
    fill(noise, size_t(B) * c.dz);
    fill(z, size_t(B) * c.dz);
    fill(eps, size_t(B) * c.dz);
    fill(eps_act, a.size());
    mask.resize(a.size());
    for (int b = 0; b < B; ++b)  // sample b has 2 + b % 6 real dimensions
      for (int s = 0; s < c.h; ++s)
        for (int j = 0; j < c.A; ++j) mask[(size_t(b) * c.h + s) * c.A + j] = j < 2 + b % 6 ? 1.f : 0.f;
    for (int b = 0; b < B; ++b) t.push_back(float((b * 131) % 1000));
    in.B = B;
    in.actions = a.data();
    in.mask = mask.data();
    in.img = img.data();
    in.state = state.data();
    in.lang = lang.data();
  }
};

// The training loss of a kind on rows [b0, b1) (the whole batch when not a slice).
DataParallel::Losses slice_loss(Model<float>& m, const Batch& bt, const Inputs<float>& in, int b0, Rng& rng) {
  const ModelConfig& c = m.config();
  const size_t oz = size_t(b0) * c.dz, oa = size_t(b0) * c.h * c.A;
  DataParallel::Losses l;
  if (c.kind == ModelKind::kAta) {
    l.loss = m.ata_loss(in, bt.noise.data() + oz, true, true, &rng, &l.mse, &l.kl);
  } else if (c.kind == ModelKind::kLisa) {
    LisaTerms t;
    l.loss = m.lisa_loss(in, true, true, &rng, &t);
    l.mse = t.mse;
    l.vq = t.vq;
    l.ce = t.ce;
    l.accuracy = t.accuracy;
  } else if (c.kind == ModelKind::kDp) {
    l.loss = m.dp_loss(in, bt.a.data() + oa, bt.t.data() + b0, bt.eps_act.data() + oa, true, true, &rng);
  } else {
    l.loss = m.lpg_loss(in, bt.z.data() + oz, bt.t.data() + b0, bt.eps.data() + oz, true, true, &rng);
  }
  return l;
}

TEST(DataParallel, SlicesAddUpToTheWholeBatch) {
  // Replicas see the batch's masks, normalisers and dropout masks: the loss and the gradient
  // equal one model's on the whole batch (dropout on, uneven splits, fewer rows than threads).
  for (ModelKind kind : {ModelKind::kAta, ModelKind::kLpg, ModelKind::kDp, ModelKind::kLisa}) {
    ModelConfig c = cfg(kind);
    c.S = 3;
    if (kind == ModelKind::kAta) c.task_aware = true;
    for (const auto& [B, threads] : std::vector<std::pair<int, int>>{{7, 2}, {7, 3}, {2, 3}}) {
      SCOPED_TRACE(model_kind_name(kind) + std::string(" B=") + std::to_string(B) +
                   " threads=" + std::to_string(threads));
      Batch bt(c, B, 5);
      auto one = Model<float>::create(c, 9).value();
      Rng r1(21);
      one->params().zero_grad();
      const auto whole = slice_loss(*one, bt, bt.in, 0, r1);

      auto model = Model<float>::create(c, 9).value();
      DataParallel dp(*model, threads);
      Rng r2(21);
      model->params().zero_grad();
      const auto sum = dp.run(B, r2, true, [&](Model<float>& m, int b0, int b1, Rng& rng) {
        return slice_loss(m, bt, slice_rows(bt.in, c, b0, b1), b0, rng);
      });
      EXPECT_NEAR(sum.loss, whole.loss, 1e-5 * std::abs(whole.loss));
      EXPECT_NEAR(sum.mse, whole.mse, 1e-5 * std::abs(whole.mse) + 1e-12);
      EXPECT_NEAR(sum.kl, whole.kl, 1e-5 * std::abs(whole.kl) + 1e-12);
      EXPECT_NEAR(sum.vq, whole.vq, 1e-5 * std::abs(whole.vq) + 1e-12);
      EXPECT_NEAR(sum.ce, whole.ce, 1e-5 * std::abs(whole.ce) + 1e-12);
      EXPECT_NEAR(sum.accuracy, whole.accuracy, 1e-12);
      EXPECT_EQ(r2.next_u64(), r1.next_u64()) << "the generator ends as after one pass";
      const auto& g1 = one->params().grads();
      const auto& g2 = model->params().grads();
      ASSERT_EQ(g1.size(), g2.size());
      double gmax = 0, dmax = 0;
      for (size_t i = 0; i < g1.size(); ++i) {
        gmax = std::max(gmax, double(std::abs(g1[i])));
        dmax = std::max(dmax, double(std::abs(g1[i] - g2[i])));
      }
      EXPECT_GT(gmax, 0.0);
      EXPECT_LT(dmax, 1e-5 * gmax) << "largest gradient " << gmax;
    }
  }
}

TEST(DataParallel, IsBitIdenticalForAThreadCount) {
  ModelConfig c = cfg(ModelKind::kAta);
  Batch bt(c, 9, 6);
  std::vector<float> grads[2];
  for (auto& g : grads) {
    auto model = Model<float>::create(c, 9).value();
    DataParallel dp(*model, 2);
    Rng rng(3);
    for (int step = 0; step < 2; ++step) {  // the second run refreshes the replica's values
      model->params().zero_grad();
      dp.run(9, rng, true, [&](Model<float>& m, int b0, int b1, Rng& r) {
        return slice_loss(m, bt, slice_rows(bt.in, c, b0, b1), b0, r);
      });
      for (auto& v : model->params().values()) v *= 0.99f;
    }
    g.assign(model->params().grads().begin(), model->params().grads().end());
  }
  EXPECT_EQ(grads[0], grads[1]);
}

TEST(Train, LpgInitialisedFromAta) {
  auto ata = Model<float>::create(cfg(ModelKind::kAta), 3).value();
  auto lpg = Model<float>::create(cfg(ModelKind::kLpg), 4).value();
  ASSERT_TRUE(init_lpg_from_ata(*lpg, *ata).ok());
  const auto& lp = lpg->params();
  const auto& ap = ata->params();
  for (const char* n : {"img_emb.down.weight", "img_emb.ln.bias"}) {
    const auto* own = lp.find(n);
    const auto* frozen = lp.find(std::string("autoencoder.") + n);
    const auto* src = ap.find(n);
    for (size_t i = 0; i < src->size; ++i) {
      ASSERT_EQ(lp.values()[own->offset + i], ap.values()[src->offset + i]);
      ASSERT_EQ(lp.values()[frozen->offset + i], ap.values()[src->offset + i]);
    }
  }
  auto other = cfg(ModelKind::kAta);
  other.d = 64;
  auto wrong = Model<float>::create(other, 3).value();
  EXPECT_FALSE(init_lpg_from_ata(*lpg, *wrong).ok());
  EXPECT_FALSE(init_lpg_from_ata(*ata, *ata).ok());
}

}  // namespace
}  // namespace rold::trainer
