#include "layers.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <vector>

#include <unsupported/Eigen/SpecialFunctions>

namespace rold::trainer {

// ---- Linear ------------------------------------------------------------------------------
template <class T>
void linear_forward(T* out, const T* in, const T* w, const T* b, int N, int I, int O) {
  MatMap<T> y(out, N, O);
  y.noalias() = CMatMap<T>(in, N, I) * CMatMap<T>(w, O, I).transpose();
  if (b) y.rowwise() += CVecMap<T>(b, O).transpose();
}

template <class T>
void linear_forward_naive(T* out, const T* in, const T* w, const T* b, int N, int I, int O) {
  for (int n = 0; n < N; ++n)
    for (int o = 0; o < O; ++o) {
      double acc = b ? static_cast<double>(b[o]) : 0.0;
      for (int i = 0; i < I; ++i)
        acc += static_cast<double>(in[size_t(n) * I + i]) * w[size_t(o) * I + i];
      out[size_t(n) * O + o] = static_cast<T>(acc);
    }
}

template <class T>
void linear_backward(T* din, T* dw, T* db, const T* dout, const T* in, const T* w, int N, int I,
                     int O) {
  CMatMap<T> g(dout, N, O);
  if (din) MatMap<T>(din, N, I).noalias() += g * CMatMap<T>(w, O, I);
  if (dw) MatMap<T>(dw, O, I).noalias() += g.transpose() * CMatMap<T>(in, N, I);
  if (db) VecMap<T>(db, O) += g.colwise().sum().transpose();
}

template <class T>
void linear_backward_naive(T* din, T* dw, T* db, const T* dout, const T* in, const T* w, int N,
                           int I, int O) {
  for (int n = 0; n < N; ++n)
    for (int o = 0; o < O; ++o) {
      const T g = dout[size_t(n) * O + o];
      if (db) db[o] += g;
      for (int i = 0; i < I; ++i) {
        if (din) din[size_t(n) * I + i] += g * w[size_t(o) * I + i];
        if (dw) dw[size_t(o) * I + i] += g * in[size_t(n) * I + i];
      }
    }
}

// ---- LayerNorm --------------------------------------------------------------------------------
template <class T>
void layernorm_forward(T* out, T* mean, T* rstd, const T* in, const T* w, const T* b, int N,
                       int C) {
  for (int n = 0; n < N; ++n) {
    const T* x = in + size_t(n) * C;
    T* y = out + size_t(n) * C;
    T m = 0;
    for (int c = 0; c < C; ++c) m += x[c];
    m /= C;
    T v = 0;
    for (int c = 0; c < C; ++c) v += (x[c] - m) * (x[c] - m);
    v /= C;
    const T s = T(1) / std::sqrt(v + T(kLayerNormEps));
    for (int c = 0; c < C; ++c) y[c] = (x[c] - m) * s * w[c] + b[c];
    mean[n] = m;
    rstd[n] = s;
  }
}

template <class T>
void layernorm_backward(T* din, T* dw, T* db, const T* dout, const T* in, const T* w,
                        const T* mean, const T* rstd, int N, int C) {
  for (int n = 0; n < N; ++n) {
    const T* x = in + size_t(n) * C;
    const T* g = dout + size_t(n) * C;
    const T m = mean[n], s = rstd[n];
    T dnorm_mean = 0, dnorm_norm_mean = 0;
    for (int c = 0; c < C; ++c) {
      const T norm = (x[c] - m) * s;
      const T dnorm = g[c] * w[c];
      dnorm_mean += dnorm;
      dnorm_norm_mean += dnorm * norm;
      if (dw) dw[c] += g[c] * norm;
      if (db) db[c] += g[c];
    }
    dnorm_mean /= C;
    dnorm_norm_mean /= C;
    if (din) {
      T* dx = din + size_t(n) * C;
      for (int c = 0; c < C; ++c) {
        const T norm = (x[c] - m) * s;
        dx[c] += s * (g[c] * w[c] - dnorm_mean - norm * dnorm_norm_mean);
      }
    }
  }
}

// ---- element-wise -------------------------------------------------------------------------
template <class T>
void gelu_forward(T* out, const T* in, size_t n) {
  // Eigen's vectorised erf (float: a rational approximation good to a few ulp).
  using A = Eigen::Array<T, Eigen::Dynamic, 1>;
  const T r2 = T(1) / std::sqrt(T(2));
  Eigen::Map<const A> x(in, Eigen::Index(n));
  Eigen::Map<A>(out, Eigen::Index(n)) = T(0.5) * x * (T(1) + (x * r2).erf());
}

template <class T>
void gelu_forward_naive(T* out, const T* in, size_t n) {
  const T r2 = T(1) / std::sqrt(T(2));
  for (size_t i = 0; i < n; ++i) out[i] = T(0.5) * in[i] * (T(1) + std::erf(in[i] * r2));
}

template <class T>
void gelu_backward(T* din, const T* dout, const T* in, size_t n) {
  using A = Eigen::Array<T, Eigen::Dynamic, 1>;
  const T r2 = T(1) / std::sqrt(T(2));
  const T rpi = T(1) / std::sqrt(T(2) * T(std::numbers::pi));
  Eigen::Map<const A> x(in, Eigen::Index(n)), g(dout, Eigen::Index(n));
  Eigen::Map<A>(din, Eigen::Index(n)) +=
      g * (T(0.5) * (T(1) + (x * r2).erf()) + x * (T(-0.5) * x * x).exp() * rpi);
}

template <class T>
void leaky_relu_forward(T* out, const T* in, size_t n) {
  for (size_t i = 0; i < n; ++i) out[i] = in[i] > T(0) ? in[i] : T(kLeakySlope) * in[i];
}

template <class T>
void leaky_relu_backward(T* din, const T* dout, const T* in, size_t n) {
  for (size_t i = 0; i < n; ++i) din[i] += in[i] > T(0) ? dout[i] : T(kLeakySlope) * dout[i];
}

template <class T>
void dropout_mask(T* scale, size_t n, double p, Rng& rng, size_t first) {
  // Counter-based: splitmix64 of (one draw of rng + pair index steps) gives two 32-bit
  // uniforms per pair of elements, in a loop the compiler vectorises. Drawing every pair from
  // the generator's serial stream was ~17% of a d=128 training step.
  const T keep = T(1.0 / (1.0 - p));
  const uint64_t thr = uint64_t(p * 4294967296.0);
  const uint64_t key = rng.next_u64();
  auto mix = [key](uint64_t j) { return splitmix64(key + j * 0x9e3779b97f4a7c15ULL); };
  auto one = [&](size_t g) {  // element g of the whole mask
    const uint64_t r = mix(g / 2);
    return ((g % 2 ? r >> 32 : r & 0xffffffffu) < thr) ? T(0) : keep;
  };
  size_t i = 0;
  if (first % 2 && n > 0) scale[i++] = one(first);
  const size_t j0 = (first + i) / 2, pairs = (n - i) / 2;
  T* s = scale + i;
  for (size_t j = 0; j < pairs; ++j) {
    const uint64_t r = mix(j0 + j);
    s[2 * j] = (r & 0xffffffffu) < thr ? T(0) : keep;
    s[2 * j + 1] = (r >> 32) < thr ? T(0) : keep;
  }
  for (i += 2 * pairs; i < n; ++i) scale[i] = one(first + i);
}

template <class T>
void dropout_forward(T* out, T* scale, const T* in, size_t n, double p, Rng& rng, size_t first) {
  dropout_mask(scale, n, p, rng, first);
  for (size_t i = 0; i < n; ++i) out[i] = in[i] * scale[i];
}

template <class T>
void dropout_backward(T* din, const T* dout, const T* scale, size_t n) {
  for (size_t i = 0; i < n; ++i) din[i] += dout[i] * scale[i];
}

template <class T>
void add_inplace(T* out, const T* a, size_t n) {
  for (size_t i = 0; i < n; ++i) out[i] += a[i];
}

// ---- attention -----------------------------------------------------------------------------
template <class T>
void attention_forward(T* ctx, T* probs, const T* q, const T* k, const T* v, const AttnShape& s,
                       const T* drop) {
  const int hs = s.D / s.H;
  const T scale = T(1) / std::sqrt(T(hs));
  for (int b = 0; b < s.B; ++b)
    for (int h = 0; h < s.H; ++h) {
      CStrMap<T> Q(q + size_t(b) * s.Tq * s.sq + h * hs, s.Tq, hs, Eigen::OuterStride<>(s.sq));
      CStrMap<T> K(k + size_t(b) * s.Tk * s.sk + h * hs, s.Tk, hs, Eigen::OuterStride<>(s.sk));
      CStrMap<T> V(v + size_t(b) * s.Tk * s.sv + h * hs, s.Tk, hs, Eigen::OuterStride<>(s.sv));
      MatMap<T> P(probs + (size_t(b) * s.H + h) * s.Tq * s.Tk, s.Tq, s.Tk);
      P.noalias() = (Q * K.transpose()) * scale;
      for (int i = 0; i < s.Tq; ++i) {
        auto row = P.row(i);
        const T mx = row.maxCoeff();
        row = (row.array() - mx).exp();
        row /= row.sum();
      }
      StrMap<T> O(ctx + size_t(b) * s.Tq * s.D + h * hs, s.Tq, hs, Eigen::OuterStride<>(s.D));
      if (drop)
        O.noalias() = P.cwiseProduct(CMatMap<T>(drop + (size_t(b) * s.H + h) * s.Tq * s.Tk, s.Tq, s.Tk)) * V;
      else
        O.noalias() = P * V;
    }
}

template <class T>
void attention_forward_naive(T* ctx, T* probs, const T* q, const T* k, const T* v,
                             const AttnShape& s) {
  const int hs = s.D / s.H;
  const double scale = 1.0 / std::sqrt(double(hs));
  for (int b = 0; b < s.B; ++b)
    for (int h = 0; h < s.H; ++h)
      for (int i = 0; i < s.Tq; ++i) {
        const T* qi = q + (size_t(b) * s.Tq + i) * s.sq + h * hs;
        T* p = probs + ((size_t(b) * s.H + h) * s.Tq + i) * s.Tk;
        double mx = -1e300;
        std::vector<double> sc(s.Tk);
        for (int j = 0; j < s.Tk; ++j) {
          const T* kj = k + (size_t(b) * s.Tk + j) * s.sk + h * hs;
          double acc = 0;
          for (int c = 0; c < hs; ++c) acc += double(qi[c]) * kj[c];
          sc[j] = acc * scale;
          mx = std::max(mx, sc[j]);
        }
        double sum = 0;
        for (int j = 0; j < s.Tk; ++j) sum += (sc[j] = std::exp(sc[j] - mx));
        for (int j = 0; j < s.Tk; ++j) p[j] = T(sc[j] / sum);
        T* o = ctx + (size_t(b) * s.Tq + i) * s.D + h * hs;
        for (int c = 0; c < hs; ++c) {
          double acc = 0;
          for (int j = 0; j < s.Tk; ++j)
            acc += (sc[j] / sum) * v[(size_t(b) * s.Tk + j) * s.sv + h * hs + c];
          o[c] = T(acc);
        }
      }
}

template <class T>
void attention_backward(T* dq, T* dk, T* dv, const T* dctx, const T* probs, const T* q,
                        const T* k, const T* v, const AttnShape& s, T* scratch, const T* drop) {
  const int hs = s.D / s.H;
  const T scale = T(1) / std::sqrt(T(hs));
  MatMap<T> dP(scratch, s.Tq, s.Tk);
  for (int b = 0; b < s.B; ++b)
    for (int h = 0; h < s.H; ++h) {
      CStrMap<T> Q(q + size_t(b) * s.Tq * s.sq + h * hs, s.Tq, hs, Eigen::OuterStride<>(s.sq));
      CStrMap<T> K(k + size_t(b) * s.Tk * s.sk + h * hs, s.Tk, hs, Eigen::OuterStride<>(s.sk));
      CStrMap<T> V(v + size_t(b) * s.Tk * s.sv + h * hs, s.Tk, hs, Eigen::OuterStride<>(s.sv));
      StrMap<T> dQ(dq + size_t(b) * s.Tq * s.sq + h * hs, s.Tq, hs, Eigen::OuterStride<>(s.sq));
      StrMap<T> dK(dk + size_t(b) * s.Tk * s.sk + h * hs, s.Tk, hs, Eigen::OuterStride<>(s.sk));
      StrMap<T> dV(dv + size_t(b) * s.Tk * s.sv + h * hs, s.Tk, hs, Eigen::OuterStride<>(s.sv));
      CMatMap<T> P(probs + (size_t(b) * s.H + h) * s.Tq * s.Tk, s.Tq, s.Tk);
      CStrMap<T> dO(dctx + size_t(b) * s.Tq * s.D + h * hs, s.Tq, hs, Eigen::OuterStride<>(s.D));
      if (drop) {
        CMatMap<T> D(drop + (size_t(b) * s.H + h) * s.Tq * s.Tk, s.Tq, s.Tk);
        dV.noalias() += P.cwiseProduct(D).transpose() * dO;
        dP.noalias() = dO * V.transpose();
        dP.array() *= D.array();
      } else {
        dV.noalias() += P.transpose() * dO;
        dP.noalias() = dO * V.transpose();
      }
      // softmax backward: dS = P * (dP - rowsum(P * dP)), then the score scale
      for (int i = 0; i < s.Tq; ++i) {
        const T dot = P.row(i).dot(dP.row(i));
        dP.row(i) = (P.row(i).array() * (dP.row(i).array() - dot) * scale).matrix();
      }
      dQ.noalias() += dP * K;
      dK.noalias() += dP.transpose() * Q;
    }
}

// ---- embeddings ------------------------------------------------------------------------------
template <class T>
void position_embedding(T* pe, int P, int d) {
  for (int p = 0; p < P; ++p)
    for (int i = 0; 2 * i < d; ++i) {
      // float32 arithmetic as torch computes it: exp(arange(0, d, 2) * (-ln(10000) / d))
      const float w = std::exp(float(2 * i) * (-std::log(10000.0f) / float(d)));
      const float arg = float(p) * w;
      pe[size_t(p) * d + 2 * i] = T(std::sin(arg));
      if (2 * i + 1 < d) pe[size_t(p) * d + 2 * i + 1] = T(std::cos(arg));
    }
}

template <class T>
void timestep_embedding(T* emb, double t, int d) {
  // float32 arithmetic as the PyTorch reference computes it.
  const int half = d / 2;
  const float c = float(std::log(10000.0) / double(half - 1));
  for (int j = 0; j < half; ++j) {
    const float f = std::exp(float(j) * -c);
    const float arg = float(t) * f;
    emb[j] = T(std::sin(arg));
    emb[half + j] = T(std::cos(arg));
  }
}

// ---- losses ------------------------------------------------------------------------------------
template <class T>
double mse_loss(const T* pred, const T* target, const T* mask, size_t n, T* dpred, double scale, double count) {
  double own = 0, acc = 0;
  for (size_t i = 0; i < n; ++i) {
    const double m = mask ? double(mask[i]) : 1.0;
    const double e = double(pred[i]) - double(target[i]);
    acc += m * e * e;
    own += m;
  }
  if (!(count > 0)) count = own;
  if (count <= 0) return 0.0;
  if (dpred)
    for (size_t i = 0; i < n; ++i) {
      const double m = mask ? double(mask[i]) : 1.0;
      dpred[i] += T(scale * 2.0 * m * (double(pred[i]) - double(target[i])) / count);
    }
  return acc / count;
}

template <class T>
double kl_loss(const T* mean, const T* logvar, int B, int dz, T* dmean, T* dlogvar, double scale, int B_norm) {
  double acc = 0;
  const size_t n = size_t(B) * dz;
  if (B_norm > 0) B = B_norm;
  for (size_t i = 0; i < n; ++i) {
    const double m = mean[i], lv = logvar[i];
    acc += 0.5 * (m * m + std::exp(lv) - 1.0 - lv);
    if (dmean) dmean[i] += T(scale * m / B);
    if (dlogvar) dlogvar[i] += T(scale * 0.5 * (std::exp(lv) - 1.0) / B);
  }
  return acc / B;
}

template <class T>
void vq_nearest(int* codes, const T* z, const T* codebook, int N, int K, int D) {
  for (int n = 0; n < N; ++n) {
    double best = std::numeric_limits<double>::infinity();
    codes[n] = 0;
    for (int k = 0; k < K; ++k) {
      double dist = 0;
      for (int j = 0; j < D; ++j) {
        const double e = double(z[size_t(n) * D + j]) - double(codebook[size_t(k) * D + j]);
        dist += e * e;
      }
      if (dist < best) {  // strict: the lower index keeps a tie
        best = dist;
        codes[n] = k;
      }
    }
  }
}

template <class T>
double cross_entropy_loss(const T* logits, const int* target, int N, int K, T* dlogits, double scale, int N_norm,
                          int* hits) {
  const double norm = N_norm > 0 ? N_norm : N;
  double acc = 0;
  for (int n = 0; n < N; ++n) {
    const T* l = logits + size_t(n) * K;
    const int top = int(std::max_element(l, l + K) - l);
    if (hits && top == target[n]) ++*hits;
    double sum = 0;
    for (int k = 0; k < K; ++k) sum += std::exp(double(l[k]) - double(l[top]));
    acc += double(l[top]) + std::log(sum) - double(l[target[n]]);
    if (dlogits)
      for (int k = 0; k < K; ++k) {
        const double p = std::exp(double(l[k]) - double(l[top])) / sum;
        dlogits[size_t(n) * K + k] += T(scale * (p - (k == target[n] ? 1.0 : 0.0)) / norm);
      }
  }
  return acc / norm;
}

// ---- image layers --------------------------------------------------------------------------
template <class T>
void im2col(T* col, const T* in, const ConvShape& s) {
  const int Ho = s.Ho(), Wo = s.Wo(), kkc = s.k * s.k * s.C;
  for (int n = 0; n < s.N; ++n)
    for (int oy = 0; oy < Ho; ++oy)
      for (int ox = 0; ox < Wo; ++ox) {
        T* dst = col + ((size_t(n) * Ho + oy) * Wo + ox) * kkc;
        for (int ky = 0; ky < s.k; ++ky) {
          const int iy = oy * s.stride + ky - s.pad;
          for (int kx = 0; kx < s.k; ++kx) {
            const int ix = ox * s.stride + kx - s.pad;
            T* tap = dst + (ky * s.k + kx) * s.C;
            if (iy < 0 || iy >= s.H || ix < 0 || ix >= s.W)
              std::fill(tap, tap + s.C, T(0));
            else
              std::copy_n(in + ((size_t(n) * s.H + iy) * s.W + ix) * s.C, s.C, tap);
          }
        }
      }
}

template <class T>
void col2im_add(T* din, const T* dcol, const ConvShape& s) {
  const int Ho = s.Ho(), Wo = s.Wo(), kkc = s.k * s.k * s.C;
  for (int n = 0; n < s.N; ++n)
    for (int oy = 0; oy < Ho; ++oy)
      for (int ox = 0; ox < Wo; ++ox) {
        const T* src = dcol + ((size_t(n) * Ho + oy) * Wo + ox) * kkc;
        for (int ky = 0; ky < s.k; ++ky) {
          const int iy = oy * s.stride + ky - s.pad;
          if (iy < 0 || iy >= s.H) continue;
          for (int kx = 0; kx < s.k; ++kx) {
            const int ix = ox * s.stride + kx - s.pad;
            if (ix < 0 || ix >= s.W) continue;
            const T* tap = src + (ky * s.k + kx) * s.C;
            T* d = din + ((size_t(n) * s.H + iy) * s.W + ix) * s.C;
            for (int c = 0; c < s.C; ++c) d[c] += tap[c];
          }
        }
      }
}

template <class T>
void conv2d_forward(T* out, T* col, const T* in, const T* w, const T* b, const ConvShape& s) {
  im2col(col, in, s);
  linear_forward(out, col, w, b, s.N * s.Ho() * s.Wo(), s.k * s.k * s.C, s.O);
}

template <class T>
void conv2d_forward_naive(T* out, const T* in, const T* w, const T* b, const ConvShape& s) {
  const int Ho = s.Ho(), Wo = s.Wo();
  for (int n = 0; n < s.N; ++n)
    for (int oy = 0; oy < Ho; ++oy)
      for (int ox = 0; ox < Wo; ++ox)
        for (int o = 0; o < s.O; ++o) {
          double acc = b ? double(b[o]) : 0.0;
          for (int ky = 0; ky < s.k; ++ky)
            for (int kx = 0; kx < s.k; ++kx) {
              const int iy = oy * s.stride + ky - s.pad, ix = ox * s.stride + kx - s.pad;
              if (iy < 0 || iy >= s.H || ix < 0 || ix >= s.W) continue;
              for (int c = 0; c < s.C; ++c)
                acc += double(in[((size_t(n) * s.H + iy) * s.W + ix) * s.C + c]) *
                       double(w[size_t(o) * s.k * s.k * s.C + (ky * s.k + kx) * s.C + c]);
            }
          out[((size_t(n) * Ho + oy) * Wo + ox) * s.O + o] = T(acc);
        }
}

template <class T>
void conv2d_backward(T* din, T* dw, T* db, const T* dout, const T* col, const T* w, const ConvShape& s, T* dcol) {
  const int M = s.N * s.Ho() * s.Wo(), I = s.k * s.k * s.C;
  if (din) std::fill(dcol, dcol + size_t(M) * I, T(0));
  linear_backward(din ? dcol : static_cast<T*>(nullptr), dw, db, dout, col, w, M, I, s.O);
  if (din) col2im_add(din, dcol, s);
}

template <class T>
void relu_forward(T* out, const T* in, size_t n) {
  for (size_t i = 0; i < n; ++i) out[i] = in[i] > T(0) ? in[i] : T(0);
}

template <class T>
void relu_backward(T* din, const T* dout, const T* in, size_t n) {
  for (size_t i = 0; i < n; ++i)
    if (in[i] > T(0)) din[i] += dout[i];
}

namespace {
template <class T>
T grid_coord(int i, int n) {
  return n > 1 ? T(2) * T(i) / T(n - 1) - T(1) : T(0);
}
}  // namespace

template <class T>
void spatial_softmax_forward(T* kp, T* probs, const T* in, T alpha, int N, int H, int W, int C) {
  const int HW = H * W;
  for (int n = 0; n < N; ++n) {
    const T* x = in + size_t(n) * HW * C;
    for (int c = 0; c < C; ++c) {
      T* p = probs + (size_t(n) * C + c) * HW;
      T top = x[c];
      for (int i = 1; i < HW; ++i) top = std::max(top, x[size_t(i) * C + c]);
      T sum = 0;
      for (int i = 0; i < HW; ++i) {
        p[i] = std::exp(alpha * (x[size_t(i) * C + c] - top));
        sum += p[i];
      }
      const T inv = T(1) / sum;
      T ex = 0, ey = 0;
      for (int h = 0; h < H; ++h) {
        const T yh = grid_coord<T>(h, H);
        for (int w = 0; w < W; ++w) {
          T& q = p[h * W + w];
          q *= inv;
          ex += q * grid_coord<T>(w, W);
          ey += q * yh;
        }
      }
      kp[size_t(n) * 2 * C + 2 * c] = ex;
      kp[size_t(n) * 2 * C + 2 * c + 1] = ey;
    }
  }
}

template <class T>
void spatial_softmax_backward(T* din, T* dalpha, const T* dkp, const T* probs, const T* in, T alpha, int N, int H,
                              int W, int C) {
  const int HW = H * W;
  for (int n = 0; n < N; ++n) {
    const T* x = in + size_t(n) * HW * C;
    T* dx = din ? din + size_t(n) * HW * C : nullptr;
    for (int c = 0; c < C; ++c) {
      const T* p = probs + (size_t(n) * C + c) * HW;
      const T gx = dkp[size_t(n) * 2 * C + 2 * c], gy = dkp[size_t(n) * 2 * C + 2 * c + 1];
      // d kp / d p_i = (x_i, y_i); through the softmax: dz_i = p_i (g_i - sum_j p_j g_j).
      T mean = 0;
      for (int h = 0; h < H; ++h)
        for (int w = 0; w < W; ++w) mean += p[h * W + w] * (gx * grid_coord<T>(w, W) + gy * grid_coord<T>(h, H));
      for (int h = 0; h < H; ++h)
        for (int w = 0; w < W; ++w) {
          const int i = h * W + w;
          const T dz = p[i] * (gx * grid_coord<T>(w, W) + gy * grid_coord<T>(h, H) - mean);
          if (dx) dx[size_t(i) * C + c] += alpha * dz;
          if (dalpha) *dalpha += x[size_t(i) * C + c] * dz;
        }
    }
  }
}

template <class T>
void avgpool_forward(T* out, const T* in, int N, int H, int W, int C, int G) {
  const int bh = H / G, bw = W / G;
  const T inv = T(1) / T(bh * bw);
  std::fill(out, out + size_t(N) * G * G * C, T(0));
  for (int n = 0; n < N; ++n)
    for (int y = 0; y < H; ++y)
      for (int x = 0; x < W; ++x) {
        const T* src = in + ((size_t(n) * H + y) * W + x) * C;
        T* dst = out + ((size_t(n) * G + y / bh) * G + x / bw) * C;
        for (int c = 0; c < C; ++c) dst[c] += src[c] * inv;
      }
}

template <class T>
void avgpool_backward(T* din, const T* dout, int N, int H, int W, int C, int G) {
  const int bh = H / G, bw = W / G;
  const T inv = T(1) / T(bh * bw);
  for (int n = 0; n < N; ++n)
    for (int y = 0; y < H; ++y)
      for (int x = 0; x < W; ++x) {
        T* d = din + ((size_t(n) * H + y) * W + x) * C;
        const T* g = dout + ((size_t(n) * G + y / bh) * G + x / bw) * C;
        for (int c = 0; c < C; ++c) d[c] += g[c] * inv;
      }
}

template <class T>
void l2_normalize_forward(T* y, T* norms, const T* x, int N, int D) {
  for (int n = 0; n < N; ++n) {
    T s = 0;
    for (int d = 0; d < D; ++d) s += x[size_t(n) * D + d] * x[size_t(n) * D + d];
    const T r = std::max(std::sqrt(s), T(1e-12));
    norms[n] = r;
    for (int d = 0; d < D; ++d) y[size_t(n) * D + d] = x[size_t(n) * D + d] / r;
  }
}

template <class T>
void l2_normalize_backward(T* dx, const T* dy, const T* y, const T* norms, int N, int D) {
  for (int n = 0; n < N; ++n) {
    const T* yn = y + size_t(n) * D;
    const T* g = dy + size_t(n) * D;
    T dot = 0;
    for (int d = 0; d < D; ++d) dot += yn[d] * g[d];
    for (int d = 0; d < D; ++d) dx[size_t(n) * D + d] += (g[d] - yn[d] * dot) / norms[n];
  }
}

#define ROLD_INSTANTIATE(T)                                                                                           \
  template void linear_forward<T>(T*, const T*, const T*, const T*, int, int, int);                                   \
  template void linear_forward_naive<T>(T*, const T*, const T*, const T*, int, int, int);                             \
  template void linear_backward<T>(T*, T*, T*, const T*, const T*, const T*, int, int, int);                          \
  template void linear_backward_naive<T>(T*, T*, T*, const T*, const T*, const T*, int, int, int);                    \
  template void layernorm_forward<T>(T*, T*, T*, const T*, const T*, const T*, int, int);                             \
  template void layernorm_backward<T>(T*, T*, T*, const T*, const T*, const T*, const T*, const T*, int, int);        \
  template void gelu_forward<T>(T*, const T*, size_t);                                                                \
  template void gelu_forward_naive<T>(T*, const T*, size_t);                                                          \
  template void gelu_backward<T>(T*, const T*, const T*, size_t);                                                     \
  template void leaky_relu_forward<T>(T*, const T*, size_t);                                                          \
  template void leaky_relu_backward<T>(T*, const T*, const T*, size_t);                                               \
  template void dropout_forward<T>(T*, T*, const T*, size_t, double, Rng&, size_t);                                   \
  template void dropout_mask<T>(T*, size_t, double, Rng&, size_t);                                                    \
  template void dropout_backward<T>(T*, const T*, const T*, size_t);                                                  \
  template void add_inplace<T>(T*, const T*, size_t);                                                                 \
  template void im2col<T>(T*, const T*, const ConvShape&);                                                           \
  template void col2im_add<T>(T*, const T*, const ConvShape&);                                                       \
  template void conv2d_forward<T>(T*, T*, const T*, const T*, const T*, const ConvShape&);                           \
  template void conv2d_forward_naive<T>(T*, const T*, const T*, const T*, const ConvShape&);                         \
  template void conv2d_backward<T>(T*, T*, T*, const T*, const T*, const T*, const ConvShape&, T*);                  \
  template void relu_forward<T>(T*, const T*, size_t);                                                               \
  template void relu_backward<T>(T*, const T*, const T*, size_t);                                                    \
  template void spatial_softmax_forward<T>(T*, T*, const T*, T, int, int, int, int);                                 \
  template void spatial_softmax_backward<T>(T*, T*, const T*, const T*, const T*, T, int, int, int, int);            \
  template void avgpool_forward<T>(T*, const T*, int, int, int, int, int);                                           \
  template void avgpool_backward<T>(T*, const T*, int, int, int, int, int);                                          \
  template void l2_normalize_forward<T>(T*, T*, const T*, int, int);                                                 \
  template void l2_normalize_backward<T>(T*, const T*, const T*, const T*, int, int);                                \
  template void attention_forward<T>(T*, T*, const T*, const T*, const T*, const AttnShape&, const T*);               \
  template void attention_forward_naive<T>(T*, T*, const T*, const T*, const T*, const AttnShape&);                   \
  template void attention_backward<T>(T*, T*, T*, const T*, const T*, const T*, const T*, const T*, const AttnShape&, \
                                      T*, const T*);                                                                  \
  template void position_embedding<T>(T*, int, int);                                                                  \
  template void timestep_embedding<T>(T*, double, int);                                                               \
  template double mse_loss<T>(const T*, const T*, const T*, size_t, T*, double, double);                              \
  template double kl_loss<T>(const T*, const T*, int, int, T*, T*, double, int);                                      \
  template void vq_nearest<T>(int*, const T*, const T*, int, int, int);                                               \
  template double cross_entropy_loss<T>(const T*, const int*, int, int, T*, double, int, int*);

ROLD_INSTANTIATE(float)
ROLD_INSTANTIATE(double)
#undef ROLD_INSTANTIATE

}  // namespace rold::trainer
