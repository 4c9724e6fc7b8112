// Modules of trainer/src/blocks.cc: every module's parameter and input gradients against
// central finite differences in double precision, dropout included (fixed masks).
#include "blocks.h"

#include <gtest/gtest.h>

#include <array>
#include <functional>

#include "trainer/grad_check.h"

namespace rold::trainer {
namespace {

using testing::check_buffer;
using testing::check_buffers;
using testing::check_params;
using testing::dot;
using testing::GradCheck;
using testing::random_vec;

// A store with randomised parameters (LayerNorm too, so its gradients are not degenerate).
struct Fixture {
  ParamStore<double> ps;
  Arena<double> arena{4096};
  Rng rng{11};
  Ctx<double> ctx(bool training, double p) {
    Ctx<double> c;
    c.ps = &ps;
    c.arena = &arena;
    c.training = training;
    c.dropout = p;
    c.rng = &rng;
    return c;
  }
  void finalize() {
    ps.finalize();
    Rng r(3);
    init_parameters(ps, r);
    for (auto& v : ps.values()) v += 0.1 * r.normal();
  }
};

// Runs forward (through fwd, returning the output) and a dot product with R as the loss.
struct Harness {
  Fixture& f;
  bool training;
  double p;
  std::vector<double> R;
  std::function<double*(Ctx<double>&)> fwd;
  double loss() {
    f.arena.reset();
    f.rng = Rng(99);  // the same dropout masks on every evaluation
    Ctx<double> c = f.ctx(training, p);
    const double* y = fwd(c);
    return dot(y, R.data(), R.size());
  }
  // One loss(), then backward (of dL/dy = R, in the same mode): every parameter's gradient (at
  // per_param entries each) and the given inputs' against finite differences of loss().
  GradCheck check(const std::function<void(Ctx<double>&)>& backward, int per_param,
                  std::initializer_list<testing::Checked> inputs) {
    loss();
    Ctx<double> c = f.ctx(training, p);
    backward(c);
    GradCheck g;
    check_params(
        g, f.ps, [&] { return loss(); }, per_param);
    check_buffers(g, inputs, [&] { return loss(); });
    return g;
  }
};

TEST(Blocks, LinearModule) {
  Fixture f;
  LinearM<double> lin;
  lin.declare(f.ps, "lin", 6, 5, true);
  f.finalize();
  Rng rng(1);
  auto x = random_vec(rng, 4 * 6);
  Harness h{f, false, 0, random_vec(rng, 4 * 5), [&](Ctx<double>& c) { return lin.forward(c, x.data(), 4); }};
  std::vector<double> dx(x.size(), 0);
  const GradCheck g = h.check([&](Ctx<double>& c) { lin.backward(c, dx.data(), h.R.data()); }, 50, {{"x", x, dx, 50}});
  EXPECT_LT(g.max_err, 1e-5) << g.worst;
  EXPECT_EQ(f.ps.entries()[0].name, "lin.weight");
  EXPECT_EQ(f.ps.entries()[0].shape, (std::vector<int64_t>{5, 6}));
}

void check_mha(bool self) {
  Fixture f;
  MhaM<double> mha;
  mha.declare(f.ps, "attn", 8, 2, true);
  f.finalize();
  Rng rng(2);
  const int B = 2, Tq = 3, Tk = self ? 3 : 5;
  auto xq = random_vec(rng, B * Tq * 8), xkv = random_vec(rng, B * Tk * 8);
  Harness h{f, false, 0, random_vec(rng, B * Tq * 8),
            [&](Ctx<double>& c) { return mha.forward(c, xq.data(), self ? xq.data() : xkv.data(), B, Tq, Tk); }};
  std::vector<double> dxq(xq.size(), 0), dxkv(xkv.size(), 0);
  GradCheck g =
      h.check([&](Ctx<double>& c) { mha.backward(c, dxq.data(), self ? dxq.data() : dxkv.data(), h.R.data()); }, 40,
              {{"xq", xq, dxq, 48}});
  if (!self) check_buffer(g, "xkv", xkv.data(), dxkv.data(), xkv.size(), [&] { return h.loss(); }, 80);
  EXPECT_LT(g.max_err, 1e-5) << g.worst;
  EXPECT_GT(g.checked, 100);
}

TEST(Blocks, SelfAttention) { check_mha(true); }
TEST(Blocks, CrossAttention) { check_mha(false); }

TEST(Blocks, EncoderLayerWithDropout) {
  Fixture f;
  EncoderLayerM<double> layer;
  layer.declare(f.ps, "enc", 8, 2, true);
  f.finalize();
  Rng rng(3);
  const int B = 2, Tn = 4;
  auto x = random_vec(rng, B * Tn * 8);
  Harness h{f, true, 0.2, random_vec(rng, B * Tn * 8),
            [&](Ctx<double>& c) { return layer.forward(c, x.data(), B, Tn); }};
  std::vector<double> dx(x.size(), 0);
  const GradCheck g =
      h.check([&](Ctx<double>& c) { layer.backward(c, dx.data(), h.R.data()); }, 30, {{"x", x, dx, 64}});
  EXPECT_LT(g.max_err, 1e-5) << g.worst;
}

TEST(Blocks, DecoderLayerWithDropout) {
  Fixture f;
  DecoderLayerM<double> layer;
  layer.declare(f.ps, "dec", 8, 2, true);
  f.finalize();
  Rng rng(4);
  const int B = 2, Tq = 3, Tk = 4;
  auto x = random_vec(rng, B * Tq * 8), mem = random_vec(rng, B * Tk * 8);
  Harness h{f, true, 0.2, random_vec(rng, B * Tq * 8),
            [&](Ctx<double>& c) { return layer.forward(c, x.data(), mem.data(), B, Tq, Tk); }};
  std::vector<double> dx(x.size(), 0), dmem(mem.size(), 0);
  const GradCheck g = h.check([&](Ctx<double>& c) { layer.backward(c, dx.data(), dmem.data(), h.R.data()); }, 30,
                              {{"x", x, dx, 48}, {"mem", mem, dmem, 64}});
  EXPECT_LT(g.max_err, 1e-5) << g.worst;
}

TEST(Blocks, WrappedEncoderAndDecoder) {
  Fixture f;
  EncoderM<double> enc;
  DecoderM<double> dec;
  enc.declare(f.ps, "cond", 8, 4, 2, true);
  dec.declare(f.ps, "dec", 8, 4, 2, true);
  f.finalize();
  EXPECT_NE(f.ps.find("cond.encoder.layers.1.linear2.weight"), nullptr);
  EXPECT_NE(f.ps.find("cond.ln.bias"), nullptr);
  EXPECT_NE(f.ps.find("dec.decoder.layers.1.multihead_attn.in_proj_weight"), nullptr);
  EXPECT_NE(f.ps.find("dec.decoder.layers.0.norm3.weight"), nullptr);
  Rng rng(5);
  const int B = 2, Tq = 3, Tk = 4;
  auto x = random_vec(rng, B * Tk * 8), q = random_vec(rng, B * Tq * 8);
  Harness h{f, false, 0, random_vec(rng, B * Tq * 8), [&](Ctx<double>& c) {
              double* mem = enc.forward(c, x.data(), B, Tk);
              return dec.forward(c, q.data(), mem, B, Tq, Tk);
            }};
  std::vector<double> dq(q.size(), 0), dx(x.size(), 0), dmem(x.size(), 0);
  const GradCheck g = h.check(
      [&](Ctx<double>& c) {
        dec.backward(c, dq.data(), dmem.data(), h.R.data());
        enc.backward(c, dx.data(), dmem.data());
      },
      12, {{"x", x, dx, 64}, {"q", q, dq, 48}});
  EXPECT_LT(g.max_err, 1e-5) << g.worst;
}

void check_img_emb(int F, int d) {
  Fixture f;
  ImgEmbM<double> m;
  m.declare(f.ps, "img_emb", F, d, true);
  f.finalize();
  EXPECT_EQ(f.ps.find("img_emb.down.weight")->shape, (std::vector<int64_t>{F / 4, F}));
  EXPECT_EQ(f.ps.find("img_emb.up.weight")->shape, (std::vector<int64_t>{F, F / 4}));
  if (F == d) {
    EXPECT_NE(f.ps.find("img_emb.ln.weight"), nullptr);
    EXPECT_EQ(f.ps.find("img_emb.out_linear.weight"), nullptr);
  } else {
    EXPECT_EQ(f.ps.find("img_emb.out_linear.weight")->shape, (std::vector<int64_t>{d, F}));
    EXPECT_EQ(f.ps.find("img_emb.ln.weight"), nullptr);
  }
  Rng rng(6);
  auto x = random_vec(rng, 3 * F);
  Harness h{f, false, 0, random_vec(rng, 3 * d), [&](Ctx<double>& c) { return m.forward(c, x.data(), 3); }};
  std::vector<double> dx(x.size(), 0);
  const GradCheck g = h.check([&](Ctx<double>& c) { m.backward(c, dx.data(), h.R.data()); }, 40, {{"x", x, dx, 60}});
  EXPECT_LT(g.max_err, 1e-5) << g.worst;
}

TEST(Blocks, ImageAdapterResidualBottleneck) { check_img_emb(16, 16); }
TEST(Blocks, ImageAdapterWithOutLinear) { check_img_emb(24, 8); }

TEST(Blocks, TokenConcatenationRoundTrip) {
  const int B = 2, d = 3;
  std::vector<double> shared{1, 2, 3}, per(B * 2 * d);
  for (size_t i = 0; i < per.size(); ++i) per[i] = 10 + double(i);
  std::vector<double> dsh(d, 0), dper(per.size(), 0);
  const std::array<Seg<double>, 2> segs{Seg<double>{shared.data(), dsh.data(), 1, true},
                                        Seg<double>{per.data(), dper.data(), 2, false}};
  std::vector<double> out(B * 3 * d);
  cat_tokens<double>(out.data(), segs, B, d);
  // sample 1, token 0 is the shared row; token 2 is its second own row (values 19, 20, 21)
  EXPECT_EQ(out[(1 * 3 + 0) * d + 2], 3);
  EXPECT_EQ(out[(1 * 3 + 2) * d + 0], 19);
  std::vector<double> g(out.size(), 1.0);
  cat_tokens_backward<double>(segs, g.data(), B, d);
  for (double v : dsh) EXPECT_EQ(v, 2.0);  // summed over the batch
  for (double v : dper) EXPECT_EQ(v, 1.0);
}

TEST(Blocks, FrozenParametersGetNoGradientBuffer) {
  ParamStore<float> ps;
  LinearM<float> a, b;
  a.declare(ps, "a", 3, 2, true);
  b.declare(ps, "autoencoder.b", 3, 2, false);
  ps.finalize();
  EXPECT_EQ(ps.num_trainable(), 8u);
  EXPECT_EQ(ps.values().size(), 16u);
  EXPECT_EQ(ps.grad(b.w), nullptr);
  EXPECT_NE(ps.grad(a.w), nullptr);
}

}  // namespace
}  // namespace rold::trainer
