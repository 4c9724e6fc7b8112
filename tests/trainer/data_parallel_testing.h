// What the tests of data-parallel training share (tests/trainer/train_test.cc: threads;
// tests/mpi/data_parallel_mpi_test.cc: ranks): a batch of every input a model may read, and
// the training loss of a kind on a slice of it.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <memory>
#include <vector>

#include <gtest/gtest.h>

#include "rold/trainer/models.h"
#include "rold/trainer/train.h"

namespace rold::trainer::testing_support {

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
inline DataParallel::Losses slice_loss(Model<float>& m, const Batch& bt, const Inputs<float>& in, int b0, Rng& rng) {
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


// The reference of a data-parallel pass: one model (seed 9) over the whole batch, its
// generator seeded 21 (a pass to compare starts a model and a generator the same way).
struct WholeBatchPass {
  std::unique_ptr<Model<float>> one;
  Rng rng{21};
  DataParallel::Losses losses;
  WholeBatchPass(const ModelConfig& c, const Batch& bt) : one(Model<float>::create(c, 9).value()) {
    one->params().zero_grad();
    losses = slice_loss(*one, bt, bt.in, 0, rng);
  }
};

// A data-parallel pass (sum, its model and generator) against one model's pass over the
// whole batch (whole, one, r1): the losses and the gradient to float rounding, the
// generator where one pass leaves it.
inline void expect_whole_batch(const DataParallel::Losses& sum, const Model<float>& model, Rng& r2,
                               const DataParallel::Losses& whole, const Model<float>& one, Rng& r1) {
  EXPECT_NEAR(sum.loss, whole.loss, 1e-5 * std::abs(whole.loss));
  EXPECT_NEAR(sum.mse, whole.mse, 1e-5 * std::abs(whole.mse) + 1e-12);
  EXPECT_NEAR(sum.kl, whole.kl, 1e-5 * std::abs(whole.kl) + 1e-12);
  EXPECT_NEAR(sum.vq, whole.vq, 1e-5 * std::abs(whole.vq) + 1e-12);
  EXPECT_NEAR(sum.ce, whole.ce, 1e-5 * std::abs(whole.ce) + 1e-12);
  EXPECT_NEAR(sum.accuracy, whole.accuracy, 1e-12);
  EXPECT_EQ(r2.next_u64(), r1.next_u64()) << "the generator ends as after one pass";
  const auto& g1 = one.params().grads();
  const auto& g2 = model.params().grads();
  ASSERT_EQ(g1.size(), g2.size());
  double gmax = 0, dmax = 0;
  for (size_t i = 0; i < g1.size(); ++i) {
    gmax = std::max(gmax, double(std::abs(g1[i])));
    dmax = std::max(dmax, double(std::abs(g1[i] - g2[i])));
  }
  EXPECT_GT(gmax, 0.0);
  EXPECT_LT(dmax, 1e-5 * gmax) << "largest gradient " << gmax;
}

}  // namespace rold::trainer::testing_support
