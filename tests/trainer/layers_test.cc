// Kernels of trainer/src/layers.cc: finite-difference gradients (double), fast vs naive.
#include "layers.h"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "trainer/grad_check.h"

namespace rold::trainer {
namespace {

using testing::check_buffer;
using testing::check_buffers;
using testing::dot;
using testing::GradCheck;
using testing::random_vec;

TEST(Linear, GradientMatchesFiniteDifferences) {
  Rng rng(1);
  const int N = 5, I = 7, O = 4;
  auto x = random_vec(rng, N * I), w = random_vec(rng, O * I), b = random_vec(rng, O);
  auto r = random_vec(rng, N * O);
  std::vector<double> y(N * O);
  auto loss = [&] {
    linear_forward(y.data(), x.data(), w.data(), b.data(), N, I, O);
    return dot(y.data(), r.data(), y.size());
  };
  std::vector<double> dx(N * I, 0), dw(O * I, 0), db(O, 0);
  loss();
  linear_backward(dx.data(), dw.data(), db.data(), r.data(), x.data(), w.data(), N, I, O);
  GradCheck g;
  check_buffers(g, {{"x", x, dx, 100}, {"w", w, dw, 100}, {"b", b, db, 100}}, loss);
  EXPECT_LT(g.max_err, 1e-7) << g.worst;
}

TEST(Linear, BackwardAddsIntoGradients) {
  const int N = 2, I = 3, O = 2;
  std::vector<float> x(N * I, 1.f), w(O * I, 1.f), dout(N * O, 1.f);
  std::vector<float> dx(N * I, 5.f), dw(O * I, 5.f), db(O, 5.f);
  linear_backward(dx.data(), dw.data(), db.data(), dout.data(), x.data(), w.data(), N, I, O);
  for (float v : dx) EXPECT_FLOAT_EQ(v, 5.f + 2.f);
  for (float v : dw) EXPECT_FLOAT_EQ(v, 5.f + 2.f);
  for (float v : db) EXPECT_FLOAT_EQ(v, 5.f + 2.f);
}

TEST(Linear, FastMatchesNaive) {
  Rng rng(2);
  const int N = 37, I = 64, O = 48;
  std::vector<float> x(N * I), w(O * I), b(O), g(N * O);
  for (auto* v : {&x, &w, &b, &g})
    for (auto& e : *v) e = float(rng.normal());
  std::vector<float> y1(N * O), y2(N * O);
  linear_forward(y1.data(), x.data(), w.data(), b.data(), N, I, O);
  linear_forward_naive(y2.data(), x.data(), w.data(), b.data(), N, I, O);
  for (size_t i = 0; i < y1.size(); ++i) ASSERT_NEAR(y1[i], y2[i], 1e-4f * (1 + std::abs(y2[i])));
  std::vector<float> dx1(N * I, 0), dw1(O * I, 0), db1(O, 0), dx2(N * I, 0), dw2(O * I, 0), db2(O, 0);
  linear_backward(dx1.data(), dw1.data(), db1.data(), g.data(), x.data(), w.data(), N, I, O);
  linear_backward_naive(dx2.data(), dw2.data(), db2.data(), g.data(), x.data(), w.data(), N, I, O);
  for (size_t i = 0; i < dx1.size(); ++i) ASSERT_NEAR(dx1[i], dx2[i], 1e-4f * (1 + std::abs(dx2[i])));
  for (size_t i = 0; i < dw1.size(); ++i) ASSERT_NEAR(dw1[i], dw2[i], 1e-4f * (1 + std::abs(dw2[i])));
  for (size_t i = 0; i < db1.size(); ++i) ASSERT_NEAR(db1[i], db2[i], 1e-4f * (1 + std::abs(db2[i])));
}

TEST(LayerNorm, ForwardNormalizesWithBiasedVariance) {
  std::vector<double> x{1, 2, 3, 4}, w{1, 1, 1, 1}, b{0, 0, 0, 0}, y(4), m(1), s(1);
  layernorm_forward(y.data(), m.data(), s.data(), x.data(), w.data(), b.data(), 1, 4);
  EXPECT_DOUBLE_EQ(m[0], 2.5);
  EXPECT_NEAR(s[0], 1.0 / std::sqrt(1.25 + 1e-5), 1e-12);
  EXPECT_NEAR(y[0], -1.5 / std::sqrt(1.25 + 1e-5), 1e-12);
}

TEST(LayerNorm, GradientMatchesFiniteDifferences) {
  Rng rng(3);
  const int N = 4, C = 9;
  auto x = random_vec(rng, N * C), w = random_vec(rng, C), b = random_vec(rng, C);
  auto r = random_vec(rng, N * C);
  std::vector<double> y(N * C), m(N), s(N);
  auto loss = [&] {
    layernorm_forward(y.data(), m.data(), s.data(), x.data(), w.data(), b.data(), N, C);
    return dot(y.data(), r.data(), y.size());
  };
  loss();
  std::vector<double> dx(N * C, 0), dw(C, 0), db(C, 0);
  layernorm_backward(dx.data(), dw.data(), db.data(), r.data(), x.data(), w.data(), m.data(), s.data(), N, C);
  GradCheck g;
  check_buffers(g, {{"x", x, dx, 100}, {"w", w, dw, 100}, {"b", b, db, 100}}, loss);
  EXPECT_LT(g.max_err, 1e-6) << g.worst;
}

TEST(Elementwise, GeluIsTheErfFormAndItsGradientChecks) {
  std::vector<double> x{-3, -1, -0.5, 0, 0.5, 1, 3}, y(7);
  gelu_forward(y.data(), x.data(), 7);
  EXPECT_NEAR(y[5], 0.8413447460685429, 1e-12);   // 1 * Phi(1)
  EXPECT_NEAR(y[1], -0.15865525393145707, 1e-12);  // tanh form gives -0.158808
  Rng rng(4);
  auto r = random_vec(rng, 7);
  auto loss = [&] {
    gelu_forward(y.data(), x.data(), 7);
    return dot(y.data(), r.data(), 7);
  };
  std::vector<double> dx(7, 0);
  gelu_backward(dx.data(), r.data(), x.data(), 7);
  GradCheck g;
  check_buffer(g, "x", x.data(), dx.data(), 7, loss, 7);
  EXPECT_LT(g.max_err, 1e-7) << g.worst;
}

TEST(Elementwise, VectorisedGeluMatchesStdErf) {
  const size_t n = 4001;
  std::vector<float> x(n), a(n), b(n);
  for (size_t i = 0; i < n; ++i) x[i] = -10.f + 20.f * float(i) / float(n - 1);
  gelu_forward(a.data(), x.data(), n);
  gelu_forward_naive(b.data(), x.data(), n);
  for (size_t i = 0; i < n; ++i) ASSERT_NEAR(a[i], b[i], 2e-6f * (1 + std::abs(b[i]))) << x[i];
}

TEST(Elementwise, LeakyReluSlopeAndGradient) {
  std::vector<double> x{-2, -0.3, 0.4, 2}, y(4), r{1, 2, 3, 4}, dx(4, 0);
  leaky_relu_forward(y.data(), x.data(), 4);
  EXPECT_DOUBLE_EQ(y[0], -0.02);
  EXPECT_DOUBLE_EQ(y[3], 2);
  auto loss = [&] {
    leaky_relu_forward(y.data(), x.data(), 4);
    return dot(y.data(), r.data(), 4);
  };
  leaky_relu_backward(dx.data(), r.data(), x.data(), 4);
  GradCheck g;
  check_buffer(g, "x", x.data(), dx.data(), 4, loss, 4);
  EXPECT_LT(g.max_err, 1e-7) << g.worst;
}

TEST(Elementwise, DropoutMaskOfASliceIsTheWholeMasks) {
  // A slice [first, first + n) drawn with the same generator state is that part of the whole
  // mask, for even and odd starts and lengths (data-parallel replicas rely on it).
  const size_t n = 1001;
  std::vector<float> whole(n);
  Rng a(11);
  dropout_mask(whole.data(), n, 0.3, a);
  for (size_t first : {0, 1, 2, 7, 500, 999}) {
    for (size_t len : {size_t(1), size_t(2), size_t(3), n - first}) {
      if (first + len > n) continue;
      std::vector<float> part(len);
      Rng b(11);
      dropout_mask(part.data(), len, 0.3, b, first);
      for (size_t i = 0; i < len; ++i) ASSERT_EQ(part[i], whole[first + i]) << first << "+" << i;
    }
  }
}

TEST(Elementwise, DropoutIsDeterministicAndScaled) {
  const size_t n = 20000;
  std::vector<float> x(n, 1.f), y1(n), y2(n), s1(n), s2(n);
  Rng a(7), b(7);
  dropout_forward(y1.data(), s1.data(), x.data(), n, 0.1, a);
  dropout_forward(y2.data(), s2.data(), x.data(), n, 0.1, b);
  EXPECT_EQ(y1, y2);
  size_t zeros = 0;
  for (float v : y1) {
    if (v == 0.f) ++zeros;
    else EXPECT_FLOAT_EQ(v, 1.f / 0.9f);
  }
  EXPECT_NEAR(double(zeros) / n, 0.1, 0.01);
  std::vector<float> dx(n, 0.f);
  dropout_backward(dx.data(), x.data(), s1.data(), n);
  EXPECT_EQ(dx, y1);
}

AttnShape shape(int B, int Tq, int Tk, int D, int H, int sq, int sk, int sv) {
  return AttnShape{B, Tq, Tk, D, H, sq, sk, sv};
}

TEST(Attention, FastMatchesNaive) {
  Rng rng(5);
  const int B = 3, Tq = 5, Tk = 7, D = 16, H = 4;
  std::vector<float> q(B * Tq * 3 * D), kv(B * Tk * 2 * D);
  for (auto& v : q) v = float(rng.normal());
  for (auto& v : kv) v = float(rng.normal());
  const AttnShape s = shape(B, Tq, Tk, D, H, 3 * D, 2 * D, 2 * D);
  std::vector<float> c1(B * Tq * D), c2(B * Tq * D), p1(B * H * Tq * Tk), p2(B * H * Tq * Tk);
  attention_forward(c1.data(), p1.data(), q.data(), kv.data(), kv.data() + D, s);
  attention_forward_naive(c2.data(), p2.data(), q.data(), kv.data(), kv.data() + D, s);
  for (size_t i = 0; i < c1.size(); ++i) ASSERT_NEAR(c1[i], c2[i], 1e-5f);
  for (size_t i = 0; i < p1.size(); ++i) ASSERT_NEAR(p1[i], p2[i], 1e-6f);
}

// Attention's q, k and v gradients of a dot-product loss against finite differences, with a
// fixed dropout mask on the attention weights when asked (every third one dropped, the others
// scaled by 1 / 0.7).
GradCheck attention_grad_check(uint64_t seed, bool dropout) {
  Rng rng(seed);
  const int B = 2, Tq = 3, Tk = 4, D = 8, H = 2;
  auto q = random_vec(rng, B * Tq * D), k = random_vec(rng, B * Tk * D), v = random_vec(rng, B * Tk * D);
  auto r = random_vec(rng, B * Tq * D);
  std::vector<double> drop(B * H * Tq * Tk);
  for (size_t i = 0; i < drop.size(); ++i) drop[i] = (i % 3 == 0) ? 0.0 : 1.0 / 0.7;
  const double* mask = dropout ? drop.data() : nullptr;
  const AttnShape s = shape(B, Tq, Tk, D, H, D, D, D);
  std::vector<double> ctx(B * Tq * D), p(B * H * Tq * Tk), scratch(Tq * Tk);
  auto loss = [&] {
    attention_forward(ctx.data(), p.data(), q.data(), k.data(), v.data(), s, mask);
    return dot(ctx.data(), r.data(), ctx.size());
  };
  loss();
  std::vector<double> dq(q.size(), 0), dk(k.size(), 0), dv(v.size(), 0);
  attention_backward(dq.data(), dk.data(), dv.data(), r.data(), p.data(), q.data(), k.data(), v.data(), s,
                     scratch.data(), mask);
  GradCheck g;
  check_buffers(g, {{"q", q, dq, 100}, {"k", k, dk, 100}, {"v", v, dv, 100}}, loss);
  return g;
}

TEST(Attention, GradientMatchesFiniteDifferences) {
  const GradCheck g = attention_grad_check(6, false);
  EXPECT_LT(g.max_err, 1e-6) << g.worst;
}

TEST(Attention, GradientWithAttentionWeightDropout) {
  const GradCheck g = attention_grad_check(16, true);
  EXPECT_LT(g.max_err, 1e-6) << g.worst;
}

TEST(Embeddings, PositionEmbeddingFormula) {
  const int P = 8, d = 6;
  std::vector<double> pe(P * d);
  position_embedding(pe.data(), P, d);
  for (int p = 0; p < P; ++p)
    for (int i = 0; 2 * i < d; ++i) {
      const double w = std::exp(-2.0 * i * std::log(10000.0) / d);
      EXPECT_NEAR(pe[p * d + 2 * i], std::sin(p * w), 1e-5);
      EXPECT_NEAR(pe[p * d + 2 * i + 1], std::cos(p * w), 1e-5);
    }
}

TEST(Embeddings, TimestepEmbeddingFormula) {
  const int d = 8, half = 4;
  std::vector<double> e(d);
  timestep_embedding(e.data(), 37.0, d);
  for (int j = 0; j < half; ++j) {
    const double f = std::exp(-j * std::log(10000.0) / (half - 1));
    EXPECT_NEAR(e[j], std::sin(37.0 * f), 1e-5);
    EXPECT_NEAR(e[half + j], std::cos(37.0 * f), 1e-5);
  }
}

TEST(Losses, MaskedMseAndKlGradients) {
  Rng rng(8);
  const int n = 12;
  auto p = random_vec(rng, n), t = random_vec(rng, n);
  std::vector<double> mask(n, 1.0);
  mask[3] = mask[7] = 0.0;
  std::vector<double> dp(n, 0);
  const double l = mse_loss(p.data(), t.data(), mask.data(), n, dp.data(), 1.0);
  double ref = 0;
  for (int i = 0; i < n; ++i) ref += mask[i] * (p[i] - t[i]) * (p[i] - t[i]);
  EXPECT_NEAR(l, ref / 10.0, 1e-12);
  EXPECT_EQ(dp[3], 0.0);
  GradCheck g;
  auto mse = [&] { return mse_loss(p.data(), t.data(), mask.data(), n, static_cast<double*>(nullptr), 1.0); };
  check_buffer(g, "mse", p.data(), dp.data(), n, mse, n);
  const int B = 3, dz = 4;
  auto m = random_vec(rng, B * dz), lv = random_vec(rng, B * dz);
  std::vector<double> dm(B * dz, 0), dl(B * dz, 0);
  kl_loss(m.data(), lv.data(), B, dz, dm.data(), dl.data(), 1.0);
  auto kl = [&] { return kl_loss(m.data(), lv.data(), B, dz, static_cast<double*>(nullptr), static_cast<double*>(nullptr), 1.0); };
  check_buffers(g, {{"kl.mean", m, dm, 100}, {"kl.logvar", lv, dl, 100}}, kl);
  EXPECT_LT(g.max_err, 1e-7) << g.worst;
  std::vector<double> zero(B * dz, 0.0);
  EXPECT_DOUBLE_EQ(kl_loss(zero.data(), zero.data(), B, dz, static_cast<double*>(nullptr), static_cast<double*>(nullptr), 1.0), 0.0);
}

TEST(Quantiser, NearestRowByBruteForceTiesToTheLowerIndex) {
  Rng rng(12);
  const int N = 9, K = 5, D = 3;
  auto z = random_vec(rng, N * D), cb = random_vec(rng, K * D);
  for (int j = 0; j < D; ++j) cb[4 * D + j] = cb[1 * D + j];        // rows 1 and 4 tie everywhere
  for (int j = 0; j < D; ++j) z[0 * D + j] = cb[4 * D + j] + 1e-3;  // row 0 sits on the tie
  std::vector<int> codes(N, -1);
  vq_nearest(codes.data(), z.data(), cb.data(), N, K, D);
  EXPECT_EQ(codes[0], 1) << "a tie goes to the lower index";
  for (int n = 0; n < N; ++n) {
    double best = 1e300;
    int arg = -1;
    for (int k = 0; k < K; ++k) {
      double dist = 0;
      for (int j = 0; j < D; ++j) dist += (z[n * D + j] - cb[k * D + j]) * (z[n * D + j] - cb[k * D + j]);
      if (dist < best - 1e-15) best = dist, arg = k;
    }
    EXPECT_EQ(codes[n], arg) << "row " << n;
  }
}

TEST(Losses, CrossEntropyGradientAndAccuracy) {
  Rng rng(9);
  const int N = 4, K = 6;
  auto l = random_vec(rng, N * K, 2.0);
  const std::vector<int> target = {0, 5, 2, 2};
  l[1 * K + 5] = 9;  // row 1 predicts its target
  std::vector<double> dl(N * K, 0);
  int hits = 0;
  const double ce = cross_entropy_loss(l.data(), target.data(), N, K, dl.data(), 1.0, 8, &hits);
  double ref = 0;
  for (int n = 0; n < N; ++n) {
    double s = 0;
    for (int k = 0; k < K; ++k) s += std::exp(l[n * K + k]);
    ref += std::log(s) - l[n * K + target[n]];
  }
  EXPECT_NEAR(ce, ref / 8, 1e-12) << "normalised by the whole batch's 8 rows";
  EXPECT_GE(hits, 1);
  GradCheck g;
  auto f = [&] { return cross_entropy_loss(l.data(), target.data(), N, K, static_cast<double*>(nullptr), 1.0, 8); };
  check_buffer(g, "ce", l.data(), dl.data(), l.size(), f, 100);
  EXPECT_LT(g.max_err, 1e-7) << g.worst;
}

// ---- image layers ---------------------------------------------------------------------------

TEST(Conv2d, FastMatchesNaiveWithStrideAndPadding) {
  Rng rng(31);
  for (const ConvShape s : {ConvShape{2, 7, 6, 3, 5, 3, 2, 1}, ConvShape{1, 8, 8, 4, 6, 5, 2, 2},
                            ConvShape{3, 5, 5, 2, 3, 1, 1, 0}, ConvShape{1, 6, 9, 3, 4, 3, 1, 0}}) {
    auto x = random_vec(rng, s.in_size()), w = random_vec(rng, size_t(s.O) * s.k * s.k * s.C), b = random_vec(rng, s.O);
    std::vector<double> fast(s.out_size()), naive(s.out_size()), col(s.col_size());
    conv2d_forward(fast.data(), col.data(), x.data(), w.data(), b.data(), s);
    conv2d_forward_naive(naive.data(), x.data(), w.data(), b.data(), s);
    for (size_t i = 0; i < fast.size(); ++i) ASSERT_NEAR(fast[i], naive[i], 1e-12) << "k=" << s.k << " at " << i;
  }
}

TEST(Conv2d, OutputSizeAndAKnownValue) {
  // 1 image 4x4x1 of ones, a 3x3 kernel of ones, stride 2, pad 1: 2x2 outputs; the corner
  // window covers 4 pixels, the others 6 or 9.
  const ConvShape s{1, 4, 4, 1, 1, 3, 2, 1};
  EXPECT_EQ(s.Ho(), 2);
  EXPECT_EQ(s.Wo(), 2);
  std::vector<float> x(16, 1.f), w(9, 1.f), out(4), col(s.col_size());
  conv2d_forward(out.data(), col.data(), x.data(), w.data(), static_cast<const float*>(nullptr), s);
  EXPECT_EQ(out, (std::vector<float>{4, 6, 6, 9}));
}

TEST(Conv2d, GradientMatchesFiniteDifferences) {
  Rng rng(32);
  for (const ConvShape s : {ConvShape{2, 7, 6, 3, 4, 3, 2, 1}, ConvShape{1, 6, 6, 2, 3, 5, 1, 2}}) {
    auto x = random_vec(rng, s.in_size()), w = random_vec(rng, size_t(s.O) * s.k * s.k * s.C), b = random_vec(rng, s.O);
    auto r = random_vec(rng, s.out_size());
    std::vector<double> y(s.out_size()), col(s.col_size()), dcol(s.col_size());
    auto loss = [&] {
      conv2d_forward(y.data(), col.data(), x.data(), w.data(), b.data(), s);
      return dot(y.data(), r.data(), y.size());
    };
    std::vector<double> dx(x.size(), 0), dw(w.size(), 0), db(b.size(), 0);
    loss();
    conv2d_backward(dx.data(), dw.data(), db.data(), r.data(), col.data(), w.data(), s, dcol.data());
    GradCheck g;
    check_buffers(g, {{"x", x, dx, 200}, {"w", w, dw, 200}, {"b", b, db, 10}}, loss);
    EXPECT_LT(g.max_err, 1e-7) << g.worst;
  }
}

TEST(Elementwise, ReluValuesAndGradient) {
  Rng rng(33);
  auto x = random_vec(rng, 40), r = random_vec(rng, 40);
  std::vector<double> y(40);
  auto loss = [&] {
    relu_forward(y.data(), x.data(), x.size());
    return dot(y.data(), r.data(), y.size());
  };
  loss();
  for (size_t i = 0; i < x.size(); ++i) EXPECT_EQ(y[i], x[i] > 0 ? x[i] : 0.0);
  std::vector<double> dx(40, 0);
  relu_backward(dx.data(), r.data(), x.data(), x.size());
  GradCheck g;
  check_buffers(g, {{"x", x, dx, 40}}, loss);
  EXPECT_LT(g.max_err, 1e-7) << g.worst;
}

TEST(SpatialSoftmax, APeakGivesItsPosition) {
  // One 5x3 map (H=5, W=3), 2 channels: channel 0 peaks at (y=4, x=0), channel 1 is flat.
  std::vector<double> x(5 * 3 * 2, 0.0), kp(4), probs(2 * 15);
  x[(4 * 3 + 0) * 2 + 0] = 50.0;
  spatial_softmax_forward(kp.data(), probs.data(), x.data(), 1.0, 1, 5, 3, 2);
  EXPECT_NEAR(kp[0], -1.0, 1e-12);  // x of the left column
  EXPECT_NEAR(kp[1], 1.0, 1e-12);   // y of the bottom row
  EXPECT_NEAR(kp[2], 0.0, 1e-15);   // flat: the centre
  EXPECT_NEAR(kp[3], 0.0, 1e-15);
}

TEST(SpatialSoftmax, GradientMatchesFiniteDifferencesIncludingTemperature) {
  Rng rng(34);
  const int N = 2, H = 4, W = 5, C = 3;
  auto x = random_vec(rng, size_t(N) * H * W * C), r = random_vec(rng, size_t(N) * 2 * C);
  std::vector<double> alpha{1.7}, kp(r.size()), probs(size_t(N) * C * H * W);
  auto loss = [&] {
    spatial_softmax_forward(kp.data(), probs.data(), x.data(), alpha[0], N, H, W, C);
    return dot(kp.data(), r.data(), kp.size());
  };
  loss();
  std::vector<double> dx(x.size(), 0), dalpha(1, 0);
  spatial_softmax_backward(dx.data(), dalpha.data(), r.data(), probs.data(), x.data(), alpha[0], N, H, W, C);
  GradCheck g;
  check_buffers(g, {{"x", x, dx, 120}, {"alpha", alpha, dalpha, 1}}, loss);
  EXPECT_LT(g.max_err, 1e-7) << g.worst;
}

TEST(AvgPool, ValuesAndGradient) {
  Rng rng(35);
  const int N = 2, H = 4, W = 6, C = 3, G = 2;
  auto x = random_vec(rng, size_t(N) * H * W * C), r = random_vec(rng, size_t(N) * G * G * C);
  std::vector<double> y(r.size());
  auto loss = [&] {
    avgpool_forward(y.data(), x.data(), N, H, W, C, G);
    return dot(y.data(), r.data(), y.size());
  };
  loss();
  // Cell (n=1, gy=1, gx=0, c=2): rows 2..3, columns 0..2.
  double mean = 0;
  for (int yy = 2; yy < 4; ++yy)
    for (int xx = 0; xx < 3; ++xx) mean += x[((size_t(1) * H + yy) * W + xx) * C + 2] / 6.0;
  EXPECT_NEAR(y[((size_t(1) * G + 1) * G + 0) * C + 2], mean, 1e-12);
  std::vector<double> dx(x.size(), 0);
  avgpool_backward(dx.data(), r.data(), N, H, W, C, G);
  GradCheck g;
  check_buffers(g, {{"x", x, dx, 144}}, loss);
  EXPECT_LT(g.max_err, 1e-7) << g.worst;
}

TEST(L2Normalize, UnitRowsAndGradient) {
  Rng rng(36);
  const int N = 3, D = 5;
  auto x = random_vec(rng, N * D), r = random_vec(rng, N * D);
  std::vector<double> y(N * D), norms(N);
  auto loss = [&] {
    l2_normalize_forward(y.data(), norms.data(), x.data(), N, D);
    return dot(y.data(), r.data(), y.size());
  };
  loss();
  for (int n = 0; n < N; ++n) EXPECT_NEAR(dot(y.data() + n * D, y.data() + n * D, D), 1.0, 1e-12);
  std::vector<double> dx(x.size(), 0);
  l2_normalize_backward(dx.data(), r.data(), y.data(), norms.data(), N, D);
  GradCheck g;
  check_buffers(g, {{"x", x, dx, 15}}, loss);
  EXPECT_LT(g.max_err, 1e-7) << g.worst;
}

}  // namespace
}  // namespace rold::trainer
