#include "blocks.h"

#include <cmath>
#include <cstring>

namespace rold::trainer {

namespace {
template <class T>
T* gp(Ctx<T>& c, typename ParamStore<T>::Id id) {
  return c.ps->grad(id);
}
template <class T>
T* offset_or_null(T* p, size_t off) {
  return p ? p + off : nullptr;
}
}  // namespace

// ---- Linear ----------------------------------------------------------------------------------
template <class T>
void LinearM<T>::declare(ParamStore<T>& ps, const std::string& name, int in_dim, int out_dim, bool trainable) {
  in = in_dim;
  out = out_dim;
  w = ps.declare(name + ".weight", {out, in}, trainable);
  b = ps.declare(name + ".bias", {out}, trainable);
}

template <class T>
T* LinearM<T>::forward(Ctx<T>& c, const T* x_in, int rows) {
  x = x_in;
  N = rows;
  T* y = c.arena->alloc(size_t(N) * out);  // [N, out]
  linear_forward(y, x, c.ps->value(w), c.ps->value(b), N, in, out);
  return y;
}

template <class T>
void LinearM<T>::backward(Ctx<T>& c, T* dx, const T* dout) {
  linear_backward(dx, gp(c, w), gp(c, b), dout, x, c.ps->value(w), N, in, out);
}

// ---- LayerNorm --------------------------------------------------------------------------------
template <class T>
void LayerNormM<T>::declare(ParamStore<T>& ps, const std::string& name, int dim, bool trainable) {
  C = dim;
  w = ps.declare(name + ".weight", {dim}, trainable);
  b = ps.declare(name + ".bias", {dim}, trainable);
}

template <class T>
T* LayerNormM<T>::forward(Ctx<T>& c, const T* x_in, int rows) {
  x = x_in;
  N = rows;
  T* y = c.arena->alloc(size_t(N) * C);
  mean = c.arena->alloc(N);
  rstd = c.arena->alloc(N);
  layernorm_forward(y, mean, rstd, x, c.ps->value(w), c.ps->value(b), N, C);
  return y;
}

template <class T>
void LayerNormM<T>::backward(Ctx<T>& c, T* dx, const T* dout) {
  layernorm_backward(dx, gp(c, w), gp(c, b), dout, x, c.ps->value(w), mean, rstd, N, C);
}

// ---- dropout ----------------------------------------------------------------------------------
template <class T>
const T* DropoutM<T>::forward(Ctx<T>& c, const T* x, size_t count) {
  n = count;
  if (!c.training || c.dropout <= 0.0) {
    scale = nullptr;
    return x;
  }
  assert(c.rng != nullptr);
  scale = c.arena->alloc(n);
  T* y = c.arena->alloc(n);
  dropout_forward(y, scale, x, n, c.dropout, *c.rng, c.first(n));
  return y;
}

template <class T>
void DropoutM<T>::backward(T* dx, const T* dout) const {
  if (scale)
    dropout_backward(dx, dout, scale, n);
  else
    add_inplace(dx, dout, n);
}

// ---- multi-head attention --------------------------------------------------------------------
template <class T>
void MhaM<T>::declare(ParamStore<T>& ps, const std::string& name, int dim, int heads, bool trainable) {
  assert(dim % heads == 0);
  d = dim;
  H = heads;
  in_w = ps.declare(name + ".in_proj_weight", {3 * d, d}, trainable);
  in_b = ps.declare(name + ".in_proj_bias", {3 * d}, trainable);
  out_proj.declare(ps, name + ".out_proj", d, d, trainable);
}

template <class T>
T* MhaM<T>::forward(Ctx<T>& c, const T* xq_in, const T* xkv_in, int B, int Tq, int Tk) {
  xq = xq_in;
  xkv = xkv_in;
  self = (xq == xkv && Tq == Tk);
  const T* W = c.ps->value(in_w);
  const T* bias = c.ps->value(in_b);
  const int Nq = B * Tq, Nk = B * Tk;
  shape = AttnShape{B, Tq, Tk, d, H, 0, 0, 0};
  const T *qp, *kp, *vp;
  if (self) {
    q = c.arena->alloc(size_t(Nq) * 3 * d);  // [N, 3d]: q | k | v
    kv = nullptr;
    linear_forward(q, xq, W, bias, Nq, d, 3 * d);
    qp = q;
    kp = q + d;
    vp = q + 2 * d;
    shape.sq = shape.sk = shape.sv = 3 * d;
  } else {
    q = c.arena->alloc(size_t(Nq) * d);       // [Nq, d]
    kv = c.arena->alloc(size_t(Nk) * 2 * d);  // [Nk, 2d]: k | v
    linear_forward(q, xq, W, bias, Nq, d, d);
    linear_forward(kv, xkv, W + size_t(d) * d, bias + d, Nk, d, 2 * d);
    qp = q;
    kp = kv;
    vp = kv + d;
    shape.sq = d;
    shape.sk = shape.sv = 2 * d;
  }
  const size_t np = size_t(B) * H * Tq * Tk;
  probs = c.arena->alloc(np);  // [B, H, Tq, Tk]
  drop = nullptr;
  if (c.training && c.dropout > 0.0) {
    assert(c.rng != nullptr);
    drop = c.arena->alloc(np);
    dropout_mask(drop, np, c.dropout, *c.rng, c.first(np));
  }
  ctx = c.arena->alloc(size_t(Nq) * d);  // [Nq, d]
  attention_forward(ctx, probs, qp, kp, vp, shape, drop);
  return out_proj.forward(c, ctx, Nq);
}

template <class T>
void MhaM<T>::backward(Ctx<T>& c, T* dxq, T* dxkv, const T* dout) {
  const int Nq = shape.B * shape.Tq, Nk = shape.B * shape.Tk;
  T* dctx = c.arena->alloc_zero(size_t(Nq) * d);
  out_proj.backward(c, dctx, dout);
  T* scratch = c.arena->alloc(size_t(shape.Tq) * shape.Tk);
  const T* W = c.ps->value(in_w);
  T* gW = gp(c, in_w);
  T* gb = gp(c, in_b);
  if (self) {
    T* dqkv = c.arena->alloc_zero(size_t(Nq) * 3 * d);
    attention_backward(dqkv, dqkv + d, dqkv + 2 * d, dctx, probs, q, q + d, q + 2 * d, shape, scratch, drop);
    linear_backward(dxq, gW, gb, dqkv, xq, W, Nq, d, 3 * d);
  } else {
    T* dq = c.arena->alloc_zero(size_t(Nq) * d);
    T* dkv = c.arena->alloc_zero(size_t(Nk) * 2 * d);
    attention_backward(dq, dkv, dkv + d, dctx, probs, q, kv, kv + d, shape, scratch, drop);
    linear_backward(dxq, gW, gb, dq, xq, W, Nq, d, d);
    linear_backward(dxkv, offset_or_null(gW, size_t(d) * d), offset_or_null(gb, size_t(d)), dkv, xkv, W + size_t(d) * d,
                    Nk, d, 2 * d);
  }
}

// ---- the pre-norm layers' shared residual blocks ----------------------------------------------
namespace {

// x + drop_out(linear2(drop(gelu(linear1(norm(x)))))) over N rows of d; *h1 keeps linear1's
// output for backward.
template <class T>
T* feed_forward(Ctx<T>& c, LayerNormM<T>& norm, LinearM<T>& linear1, LinearM<T>& linear2, DropoutM<T>& drop,
                DropoutM<T>& drop_out, const T* x, int N, int d, const T** h1) {
  const size_t n = size_t(N) * d;
  const T* b = norm.forward(c, x, N);
  T* h = linear1.forward(c, b, N);  // [N, 4d]
  *h1 = h;
  T* g = c.arena->alloc(n * 4);
  gelu_forward(g, h, n * 4);
  const T* gd = drop.forward(c, g, n * 4);
  const T* f = drop_out.forward(c, linear2.forward(c, gd, N), n);
  T* out = c.arena->alloc(n);
  for (size_t i = 0; i < n; ++i) out[i] = x[i] + f[i];
  return out;
}

// The gradient at feed_forward's input x (a fresh [N, d]) from the one at its output.
template <class T>
T* feed_forward_backward(Ctx<T>& c, LayerNormM<T>& norm, LinearM<T>& linear1, LinearM<T>& linear2,
                         const DropoutM<T>& drop, const DropoutM<T>& drop_out, const T* h1, const T* dout, size_t n) {
  T* dx = c.arena->alloc(n);
  std::memcpy(dx, dout, n * sizeof(T));
  T* df = c.arena->alloc_zero(n);
  drop_out.backward(df, dout);
  T* dgd = c.arena->alloc_zero(n * 4);
  linear2.backward(c, dgd, df);
  T* dg = c.arena->alloc_zero(n * 4);
  drop.backward(dg, dgd);
  T* dh = c.arena->alloc_zero(n * 4);
  gelu_backward(dh, dg, h1, n * 4);
  T* db = c.arena->alloc_zero(n);
  linear1.backward(c, db, dh);
  norm.backward(c, dx, db);
  return dx;
}

// x + drop(self_attn(norm(x))) over B x Tn tokens of d.
template <class T>
T* self_attention(Ctx<T>& c, LayerNormM<T>& norm, MhaM<T>& attn, DropoutM<T>& drop, const T* x, int B, int Tn, int d) {
  const size_t n = size_t(B) * Tn * d;
  const T* a = norm.forward(c, x, B * Tn);
  const T* sa = drop.forward(c, attn.forward(c, a, a, B, Tn, Tn), n);
  T* x1 = c.arena->alloc(n);  // [N, d]
  for (size_t i = 0; i < n; ++i) x1[i] = x[i] + sa[i];
  return x1;
}

// Adds the gradient at self_attention's input into dx (when given) from the one at its output.
template <class T>
void self_attention_backward(Ctx<T>& c, LayerNormM<T>& norm, MhaM<T>& attn, const DropoutM<T>& drop, T* dx,
                             const T* dout, size_t n) {
  if (dx) add_inplace(dx, dout, n);
  T* dsa = c.arena->alloc_zero(n);
  drop.backward(dsa, dout);
  T* da = c.arena->alloc_zero(n);
  attn.backward(c, da, da, dsa);
  norm.backward(c, dx, da);
}

}  // namespace

// ---- encoder layer -------------------------------------------------------------------------
template <class T>
void EncoderLayerM<T>::declare(ParamStore<T>& ps, const std::string& name, int dim, int heads, bool trainable) {
  d = dim;
  self_attn.declare(ps, name + ".self_attn", dim, heads, trainable);
  linear1.declare(ps, name + ".linear1", dim, 4 * dim, trainable);
  linear2.declare(ps, name + ".linear2", 4 * dim, dim, trainable);
  norm1.declare(ps, name + ".norm1", dim, trainable);
  norm2.declare(ps, name + ".norm2", dim, trainable);
}

template <class T>
T* EncoderLayerM<T>::forward(Ctx<T>& c, const T* x, int B, int Tn) {
  N = B * Tn;
  const T* x1 = self_attention(c, norm1, self_attn, dropout1, x, B, Tn, d);
  return feed_forward(c, norm2, linear1, linear2, dropout, dropout2, x1, N, d, &h1);
}

template <class T>
void EncoderLayerM<T>::backward(Ctx<T>& c, T* dx, const T* dout) {
  const size_t n = size_t(N) * d;
  const T* dx1 = feed_forward_backward(c, norm2, linear1, linear2, dropout, dropout2, h1, dout, n);
  self_attention_backward(c, norm1, self_attn, dropout1, dx, dx1, n);
}

// ---- decoder layer -------------------------------------------------------------------------
template <class T>
void DecoderLayerM<T>::declare(ParamStore<T>& ps, const std::string& name, int dim, int heads, bool trainable) {
  d = dim;
  self_attn.declare(ps, name + ".self_attn", dim, heads, trainable);
  multihead_attn.declare(ps, name + ".multihead_attn", dim, heads, trainable);
  linear1.declare(ps, name + ".linear1", dim, 4 * dim, trainable);
  linear2.declare(ps, name + ".linear2", 4 * dim, dim, trainable);
  norm1.declare(ps, name + ".norm1", dim, trainable);
  norm2.declare(ps, name + ".norm2", dim, trainable);
  norm3.declare(ps, name + ".norm3", dim, trainable);
}

template <class T>
T* DecoderLayerM<T>::forward(Ctx<T>& c, const T* x, const T* mem, int B, int Tq, int Tk) {
  N = B * Tq;
  const size_t n = size_t(N) * d;
  const T* x1 = self_attention(c, norm1, self_attn, dropout1, x, B, Tq, d);
  const T* b = norm2.forward(c, x1, N);
  const T* ca = dropout2.forward(c, multihead_attn.forward(c, b, mem, B, Tq, Tk), n);
  T* x2 = c.arena->alloc(n);
  for (size_t i = 0; i < n; ++i) x2[i] = x1[i] + ca[i];
  return feed_forward(c, norm3, linear1, linear2, dropout, dropout3, x2, N, d, &h1);
}

template <class T>
void DecoderLayerM<T>::backward(Ctx<T>& c, T* dx, T* dmem, const T* dout) {
  const size_t n = size_t(N) * d;
  const T* dx2 = feed_forward_backward(c, norm3, linear1, linear2, dropout, dropout3, h1, dout, n);
  // cross-attention block
  T* dx1 = c.arena->alloc(n);
  std::memcpy(dx1, dx2, n * sizeof(T));
  T* dca = c.arena->alloc_zero(n);
  dropout2.backward(dca, dx2);
  T* db = c.arena->alloc_zero(n);
  multihead_attn.backward(c, db, dmem, dca);
  norm2.backward(c, dx1, db);
  self_attention_backward(c, norm1, self_attn, dropout1, dx, dx1, n);
}

// ---- wrapped encoder / decoder ----------------------------------------------------------------
namespace {

// <name>.<stack>.layers.L.* for every layer, then <name>.ln.
template <class T, class Layer>
void declare_stack(ParamStore<T>& ps, const std::string& name, const char* stack, int dim, int heads, int n_layers,
                   bool trainable, std::vector<Layer>* layers, LayerNormM<T>* ln) {
  layers->resize(n_layers);
  for (int L = 0; L < n_layers; ++L)
    (*layers)[L].declare(ps, name + "." + stack + ".layers." + std::to_string(L), dim, heads, trainable);
  ln->declare(ps, name + ".ln", dim, trainable);
}

// Back through ln and the layers, last first; step(L, gin, g) runs layer L's backward. The
// first layer's input gradient goes into dx.
template <class T, class Step>
void backward_stack(Ctx<T>& c, LayerNormM<T>& ln, size_t n_layers, int d, T* dx, const T* dout, Step&& step) {
  const size_t n = size_t(ln.N) * d;
  T* g = c.arena->alloc_zero(n);
  ln.backward(c, g, dout);
  for (size_t L = n_layers; L-- > 0;) {
    T* gin = (L == 0) ? dx : c.arena->alloc_zero(n);
    step(L, gin, g);
    g = gin;
  }
}

}  // namespace

template <class T>
void EncoderM<T>::declare(ParamStore<T>& ps, const std::string& name, int dim, int heads, int n_layers,
                          bool trainable) {
  d = dim;
  declare_stack(ps, name, "encoder", dim, heads, n_layers, trainable, &layers, &ln);
}

template <class T>
T* EncoderM<T>::forward(Ctx<T>& c, const T* x, int B, int Tn) {
  const T* h = x;
  for (auto& l : layers) h = l.forward(c, h, B, Tn);
  return ln.forward(c, h, B * Tn);
}

template <class T>
void EncoderM<T>::backward(Ctx<T>& c, T* dx, const T* dout) {
  backward_stack(c, ln, layers.size(), d, dx, dout, [&](size_t L, T* gin, T* g) { layers[L].backward(c, gin, g); });
}

template <class T>
void DecoderM<T>::declare(ParamStore<T>& ps, const std::string& name, int dim, int heads, int n_layers,
                          bool trainable) {
  d = dim;
  declare_stack(ps, name, "decoder", dim, heads, n_layers, trainable, &layers, &ln);
}

template <class T>
T* DecoderM<T>::forward(Ctx<T>& c, const T* x, const T* mem, int B, int Tq, int Tk) {
  const T* h = x;
  for (auto& l : layers) h = l.forward(c, h, mem, B, Tq, Tk);
  return ln.forward(c, h, B * Tq);
}

template <class T>
void DecoderM<T>::backward(Ctx<T>& c, T* dx, T* dmem, const T* dout) {
  backward_stack(c, ln, layers.size(), d, dx, dout,
                 [&](size_t L, T* gin, T* g) { layers[L].backward(c, gin, dmem, g); });
}

// ---- image adapter ---------------------------------------------------------------------------
template <class T>
void ImgEmbM<T>::declare(ParamStore<T>& ps, const std::string& name, int feat, int dim, bool trainable) {
  F = feat;
  d = dim;
  assert(F % 4 == 0);
  down.declare(ps, name + ".down", F, F / 4, trainable);
  up.declare(ps, name + ".up", F / 4, F, trainable);
  if (d == F)
    ln.declare(ps, name + ".ln", d, trainable);
  else
    out_linear.declare(ps, name + ".out_linear", F, d, trainable);
}

template <class T>
T* ImgEmbM<T>::forward(Ctx<T>& c, const T* x, int rows) {
  N = rows;
  T* h = down.forward(c, x, N);  // [N, F/4]
  hdown = h;
  T* a = c.arena->alloc(size_t(N) * (F / 4));
  leaky_relu_forward(a, h, size_t(N) * (F / 4));
  T* u = up.forward(c, a, N);  // [N, F]
  add_inplace(u, x, size_t(N) * F);
  return d == F ? ln.forward(c, u, N) : out_linear.forward(c, u, N);
}

template <class T>
void ImgEmbM<T>::backward(Ctx<T>& c, T* dx, const T* dout) {
  T* dr = c.arena->alloc_zero(size_t(N) * F);  // gradient of the residual sum
  if (d == F)
    ln.backward(c, dr, dout);
  else
    out_linear.backward(c, dr, dout);
  if (dx) add_inplace(dx, dr, size_t(N) * F);
  T* da = c.arena->alloc_zero(size_t(N) * (F / 4));
  up.backward(c, da, dr);
  T* dh = c.arena->alloc_zero(size_t(N) * (F / 4));
  leaky_relu_backward(dh, da, hdown, size_t(N) * (F / 4));
  down.backward(c, dx, dh);
}

// ---- token concatenation -------------------------------------------------------------------
template <class T>
int total_tokens(std::span<const Seg<T>> segs) {
  int n = 0;
  for (const auto& s : segs) n += s.n;
  return n;
}

template <class T>
void cat_tokens(T* out, std::span<const Seg<T>> segs, int B, int d) {
  const int Tt = total_tokens(segs);
  for (int b = 0; b < B; ++b) {
    int t = 0;
    for (const auto& s : segs) {
      const T* src = s.shared ? s.x : s.x + size_t(b) * s.n * d;
      std::memcpy(out + (size_t(b) * Tt + t) * d, src, size_t(s.n) * d * sizeof(T));
      t += s.n;
    }
  }
}

template <class T>
void cat_tokens_backward(std::span<const Seg<T>> segs, const T* dout, int B, int d) {
  const int Tt = total_tokens(segs);
  for (int b = 0; b < B; ++b) {
    int t = 0;
    for (const auto& s : segs) {
      if (s.dx) {
        T* dst = s.shared ? s.dx : s.dx + size_t(b) * s.n * d;
        add_inplace(dst, dout + (size_t(b) * Tt + t) * d, size_t(s.n) * d);
      }
      t += s.n;
    }
  }
}

// ---- initialisation ---------------------------------------------------------------------------
template <class T>
void init_parameters(ParamStore<T>& ps, Rng& rng) {
  for (const auto& e : ps.entries()) {
    T* v = ps.values().data() + e.offset;
    const std::string& n = e.name;
    auto ends_with = [&](const char* suf) {
      const size_t l = std::strlen(suf);
      return n.size() >= l && n.compare(n.size() - l, l, suf) == 0;
    };
    const bool is_norm =
        n.find(".norm") != std::string::npos || n.find(".ln.") != std::string::npos || n.rfind("ln.", 0) == 0;
    if (ends_with(".pe") || n == "pe") continue;  // buffers are filled by the model
    if (is_norm) {
      for (size_t i = 0; i < e.size; ++i) v[i] = ends_with(".weight") ? T(1) : T(0);
    } else if (ends_with("in_proj_weight")) {
      const double a = std::sqrt(6.0 / double(e.shape[0] + e.shape[1]));
      for (size_t i = 0; i < e.size; ++i) v[i] = T((2 * rng.uniform() - 1) * a);
    } else if (ends_with("in_proj_bias") || ends_with("out_proj.bias")) {
      for (size_t i = 0; i < e.size; ++i) v[i] = T(0);
    } else if (e.shape.size() == 2 && ends_with(".weight")) {
      const double a = 1.0 / std::sqrt(double(e.shape[1]));
      for (size_t i = 0; i < e.size; ++i) v[i] = T((2 * rng.uniform() - 1) * a);
    } else if (ends_with(".bias")) {
      const auto* w = ps.find(n.substr(0, n.size() - 5) + ".weight");
      const double a = (w && w->shape.size() == 2) ? 1.0 / std::sqrt(double(w->shape[1])) : 0.0;
      for (size_t i = 0; i < e.size; ++i) v[i] = T((2 * rng.uniform() - 1) * a);
    } else {
      for (size_t i = 0; i < e.size; ++i) v[i] = T(rng.normal() * 0.02);
    }
  }
}

#define ROLD_INSTANTIATE(T)                                                          \
  template struct LinearM<T>;                                                        \
  template struct LayerNormM<T>;                                                     \
  template struct DropoutM<T>;                                                       \
  template struct MhaM<T>;                                                           \
  template struct EncoderLayerM<T>;                                                  \
  template struct DecoderLayerM<T>;                                                  \
  template struct EncoderM<T>;                                                       \
  template struct DecoderM<T>;                                                       \
  template struct ImgEmbM<T>;                                                        \
  template void cat_tokens<T>(T*, std::span<const Seg<T>>, int, int);                \
  template void cat_tokens_backward<T>(std::span<const Seg<T>>, const T*, int, int); \
  template int total_tokens<T>(std::span<const Seg<T>>);                             \
  template void init_parameters<T>(ParamStore<T>&, Rng&);

ROLD_INSTANTIATE(float)
ROLD_INSTANTIATE(double)
#undef ROLD_INSTANTIATE

}  // namespace rold::trainer
