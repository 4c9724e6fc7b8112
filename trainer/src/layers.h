// Layer kernels as forward/backward pairs (llm.c style), on row-major buffers whose rows
// are batch x tokens. Every backward ADDS into its gradient outputs; a gradient pointer
// may be nullptr when that gradient is not wanted (frozen parameter, input of the graph).
// The *_naive versions are plain loops kept as references for the fast (Eigen) kernels.
#pragma once

#include <cstddef>
#include <cstdint>

#include "rold/trainer/tensor.h"

namespace rold::trainer {

inline constexpr double kLayerNormEps = 1e-5;
inline constexpr double kLeakySlope = 0.01;

// ---- Linear: out[N,O] = in[N,I] W[O,I]^T + b[O] -----------------------------------------
template <class T>
void linear_forward(T* out, const T* in, const T* w, const T* b, int N, int I, int O);
template <class T>
void linear_forward_naive(T* out, const T* in, const T* w, const T* b, int N, int I, int O);
// din[N,I] += dout W; dw[O,I] += dout^T in; db[O] += sum_rows dout.
template <class T>
void linear_backward(T* din, T* dw, T* db, const T* dout, const T* in, const T* w, int N, int I,
                     int O);
template <class T>
void linear_backward_naive(T* din, T* dw, T* db, const T* dout, const T* in, const T* w, int N,
                           int I, int O);

// ---- LayerNorm over the last dim C (biased variance, eps 1e-5) --------------------------
// mean[N], rstd[N] are saved for backward.
template <class T>
void layernorm_forward(T* out, T* mean, T* rstd, const T* in, const T* w, const T* b, int N,
                       int C);
template <class T>
void layernorm_backward(T* din, T* dw, T* db, const T* dout, const T* in, const T* w,
                        const T* mean, const T* rstd, int N, int C);

// ---- element-wise ---------------------------------------------------------------------------
// Exact GELU: 0.5 x (1 + erf(x / sqrt 2)).
template <class T>
void gelu_forward(T* out, const T* in, size_t n);
template <class T>
void gelu_forward_naive(T* out, const T* in, size_t n);  // std::erf per element
template <class T>
void gelu_backward(T* din, const T* dout, const T* in, size_t n);
// LeakyReLU with slope 0.01.
template <class T>
void leaky_relu_forward(T* out, const T* in, size_t n);
template <class T>
void leaky_relu_backward(T* din, const T* dout, const T* in, size_t n);
// Inverted dropout: scale[i] = 0 or 1/(1-p), drawn from rng; out = in * scale.
template <class T>
void dropout_forward(T* out, T* scale, const T* in, size_t n, double p, Rng& rng, size_t first = 0);
// scale[i] = 0 with probability p (32-bit resolution), else 1/(1-p). One draw of rng keys the
// whole mask, and element i's value depends only on that key and first + i: the n values are
// elements [first, first + n) of a longer mask drawn with the same key (a batch's rows split
// between data-parallel replicas get the masks of the whole batch).
template <class T>
void dropout_mask(T* scale, size_t n, double p, Rng& rng, size_t first = 0);
template <class T>
void dropout_backward(T* din, const T* dout, const T* scale, size_t n);
// out[i] += a[i]
template <class T>
void add_inplace(T* out, const T* a, size_t n);

// ---- image layers (NHWC: row (n, y, x) of a [N*H*W, C] buffer holds the C channels of one pixel) ----
// 2-D convolution, square kernel k, stride, zero padding pad. w[O, k*k*C] has its columns in
// (ky, kx, c) order (a conv weight [O, C, k, k] of PyTorch, permuted to [O, k, k, C] and
// flattened), b[O] (nullable). out[N, Ho, Wo, O], Ho = (H + 2 pad - k) / stride + 1.
// col[N*Ho*Wo, k*k*C] receives the im2col matrix of in (saved for backward): the product is
// linear_forward(out, col, w, b).
struct ConvShape {
  int N, H, W, C, O, k, stride, pad;
  int Ho() const { return (H + 2 * pad - k) / stride + 1; }
  int Wo() const { return (W + 2 * pad - k) / stride + 1; }
  size_t col_size() const { return size_t(N) * Ho() * Wo() * k * k * C; }
  size_t out_size() const { return size_t(N) * Ho() * Wo() * O; }
  size_t in_size() const { return size_t(N) * H * W * C; }
};
template <class T>
void im2col(T* col, const T* in, const ConvShape& s);
// din[N,H,W,C] += the scatter of dcol (im2col's adjoint).
template <class T>
void col2im_add(T* din, const T* dcol, const ConvShape& s);
template <class T>
void conv2d_forward(T* out, T* col, const T* in, const T* w, const T* b, const ConvShape& s);
template <class T>
void conv2d_forward_naive(T* out, const T* in, const T* w, const T* b, const ConvShape& s);
// din (nullable) += ..., dw += ..., db (nullable) += ...; col is forward's; dcol is scratch of
// col_size() values (overwritten).
template <class T>
void conv2d_backward(T* din, T* dw, T* db, const T* dout, const T* col, const T* w, const ConvShape& s, T* dcol);

// ReLU: out = max(in, 0); din += dout where in > 0.
template <class T>
void relu_forward(T* out, const T* in, size_t n);
template <class T>
void relu_backward(T* din, const T* dout, const T* in, size_t n);

// Spatial softmax (Finn et al. 2016): for each image n and channel c of in[N, H, W, C], the
// softmax of alpha * in over the H x W positions, and its expected position
// kp[n, 2c] = sum p x_w, kp[n, 2c + 1] = sum p y_h, x_w = 2 w / (W - 1) - 1, y_h likewise
// (in [-1, 1]; x to the right, y down). alpha (> 0, an inverse temperature) is one scalar.
// probs[N, C, H*W] is saved for backward.
template <class T>
void spatial_softmax_forward(T* kp, T* probs, const T* in, T alpha, int N, int H, int W, int C);
template <class T>
void spatial_softmax_backward(T* din, T* dalpha, const T* dkp, const T* probs, const T* in, T alpha, int N, int H,
                              int W, int C);

// Average pooling of in[N, H, W, C] onto a G x G grid (H and W multiples of G):
// out[N, G, G, C].
template <class T>
void avgpool_forward(T* out, const T* in, int N, int H, int W, int C, int G);
template <class T>
void avgpool_backward(T* din, const T* dout, int N, int H, int W, int C, int G);

// Rows of x[N, D] scaled to unit L2 norm (norm floored at 1e-12): y = x / |x|; norms[N] saved.
template <class T>
void l2_normalize_forward(T* y, T* norms, const T* x, int N, int D);
template <class T>
void l2_normalize_backward(T* dx, const T* dy, const T* y, const T* norms, int N, int D);

// ---- scaled dot-product attention core -------------------------------------------------------
// q rows are B*Tq tokens with row stride sq, k/v rows B*Tk tokens with strides sk/sv; head hd
// of a row occupies columns [hd*D/H, (hd+1)*D/H). Scores scaled by 1/sqrt(D/H), softmax over
// keys, no mask. probs[B,H,Tq,Tk] is saved for backward; ctx[B*Tq, D] is the concatenation.
// drop (nullable, [B,H,Tq,Tk] of 0 or 1/(1-p)) is nn.MultiheadAttention's dropout on the
// attention weights in training: ctx = (probs * drop) v; probs stays the undropped softmax.
struct AttnShape {
  int B, Tq, Tk, D, H;
  int sq, sk, sv;
};
template <class T>
void attention_forward(T* ctx, T* probs, const T* q, const T* k, const T* v, const AttnShape& s,
                       const T* drop = nullptr);
template <class T>
void attention_forward_naive(T* ctx, T* probs, const T* q, const T* k, const T* v,
                             const AttnShape& s);
// dq/dk/dv use the same strides as q/k/v and are added into; scratch holds Tq*Tk values.
template <class T>
void attention_backward(T* dq, T* dk, T* dv, const T* dctx, const T* probs, const T* q,
                        const T* k, const T* v, const AttnShape& s, T* scratch,
                        const T* drop = nullptr);

// ---- embeddings ------------------------------------------------------------------------------
// pe[P, d]: pe[p, 2i] = sin(p w_i), pe[p, 2i+1] = cos(p w_i), w_i = exp(-2i ln(10000) / d).
template <class T>
void position_embedding(T* pe, int P, int d);
// emb[d] = [sin(t f_j), cos(t f_j)], f_j = exp(-j ln(10000) / (d/2 - 1)), j < d/2.
template <class T>
void timestep_embedding(T* emb, double t, int d);

// ---- losses ----------------------------------------------------------------------------------
// Masked MSE: sum(mask (pred - target)^2) / count, count = sum(mask) (mask nullptr = all
// ones) unless given (> 0: the count of a whole batch these n values are a slice of). Adds
// scale * dloss/dpred into dpred when dpred is not nullptr. Returns the loss.
template <class T>
double mse_loss(const T* pred, const T* target, const T* mask, size_t n, T* dpred, double scale, double count = 0);
// KL(N(mean, exp(logvar)) || N(0, 1)) = 0.5 sum_dz(mean^2 + exp(logvar) - 1 - logvar),
// averaged over the B rows, or over B_norm > 0 (the rows of a whole batch these are a slice
// of). Adds scale * gradients into dmean/dlogvar when not nullptr.
template <class T>
double kl_loss(const T* mean, const T* logvar, int B, int dz, T* dmean, T* dlogvar, double scale, int B_norm = 0);

// ---- vector quantisation (lisa) ---------------------------------------------------------------
// codes[n] = argmin_k ||z[n] - codebook[k]||^2 over the K rows of codebook [K, D] for the N rows
// of z [N, D]; a tie goes to the lower index.
template <class T>
void vq_nearest(int* codes, const T* z, const T* codebook, int N, int K, int D);
// Mean cross-entropy of logits [N, K] against the classes target [N]: sum_n (logsumexp(l_n) -
// l_n[target_n]) / N, or / N_norm > 0 (the rows of a whole batch these are a slice of). Adds
// scale * dloss/dlogits into dlogits when not nullptr; hits (nullable) counts the rows whose
// argmax (lower index on ties) is the target.
template <class T>
double cross_entropy_loss(const T* logits, const int* target, int N, int K, T* dlogits, double scale, int N_norm = 0,
                          int* hits = nullptr);

}  // namespace rold::trainer
