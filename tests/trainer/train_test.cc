// trainer/src/train.cc: a few optimisation steps fit a fixed batch (the whole chain of
// gradients, clipping, Adam and schedule works together); LPG initialisation from an ATA.
#include "rold/trainer/train.h"

#include <gtest/gtest.h>

#include <vector>

namespace rold::trainer {
namespace {

ModelConfig cfg(const std::string& kind) {
  ModelConfig c;
  c.kind = kind;
  c.d = 32;
  c.heads = 4;
  c.enc_layers = c.cond_layers = c.dec_layers = c.den_layers = 1;
  c.dz = 8;
  c.h = 4;
  c.F = 32;
  c.T = 8;
  c.dropout = 0.1;
  return c;
}

TEST(Train, AtaFitsAFixedBatch) {
  auto m = Model<float>::create(cfg("ata"), 1).value();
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

TEST(Train, LpgInitialisedFromAta) {
  auto ata = Model<float>::create(cfg("ata"), 3).value();
  auto lpg = Model<float>::create(cfg("lpg"), 4).value();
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
  auto other = cfg("ata");
  other.d = 64;
  auto wrong = Model<float>::create(other, 3).value();
  EXPECT_FALSE(init_lpg_from_ata(*lpg, *wrong).ok());
  EXPECT_FALSE(init_lpg_from_ata(*ata, *ata).ok());
}

}  // namespace
}  // namespace rold::trainer
