// trainer/src/train.cc: a few optimisation steps fit a fixed batch (the whole chain of
// gradients, clipping, Adam and schedule works together); LPG initialisation from an ATA;
// data-parallel replicas add up to one model's pass over the whole batch.
#include "rold/trainer/train.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "trainer/data_parallel_testing.h"
#include "trainer/model_testing.h"

namespace rold::trainer {
namespace {

using testing_support::Batch;
using testing_support::slice_loss;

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
      testing_support::WholeBatchPass ref(c, bt);

      auto model = Model<float>::create(c, 9).value();
      DataParallel dp(*model, threads);
      Rng r2(21);
      model->params().zero_grad();
      const auto run = dp.run(B, r2, true, [&](Model<float>& m, int b0, int b1, Rng& rng) {
        return slice_loss(m, bt, slice_rows(bt.in, c, b0, b1), b0, rng);
      });
      ASSERT_TRUE(run.ok()) << run.status().to_string();
      testing_support::expect_whole_batch(*run, *model, r2, ref.losses, *ref.one, ref.rng);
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
      ASSERT_TRUE(dp.run(9, rng, true, [&](Model<float>& m, int b0, int b1, Rng& r) {
                      return slice_loss(m, bt, slice_rows(bt.in, c, b0, b1), b0, r);
                    }).ok());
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
