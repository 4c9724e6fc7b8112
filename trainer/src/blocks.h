// Modules built from the layer kernels: each declares its parameters (PyTorch state_dict
// names) in a ParamStore, and has forward (caches what backward needs, buffers from the
// arena) and backward (adds into parameter gradients and into the input gradient given).
#pragma once

#include <span>
#include <string>
#include <vector>

#include "layers.h"
#include "rold/trainer/tensor.h"

namespace rold::trainer {

// What a forward/backward pass needs besides its inputs.
template <class T>
struct Ctx {
  ParamStore<T>* ps = nullptr;
  Arena<T>* arena = nullptr;
  bool training = false;
  double dropout = 0.0;  // probability, used only when training
  Rng* rng = nullptr;     // dropout masks; required when training with dropout > 0
  // When the batch is rows [row0, row0 + rows) of a larger one (a data-parallel slice, see
  // Inputs): dropout masks are that batch's. rows = 0: not a slice.
  int row0 = 0, rows = 0;
  // Offset of a per-sample buffer of n values (batch outermost) in the whole batch's.
  size_t first(size_t n) const {
    assert(rows == 0 || n % rows == 0);
    return rows > 0 ? n / rows * row0 : 0;
  }
};

// ---- Linear(i, o): weight [o, i], bias [o] --------------------------------------------------
template <class T>
struct LinearM {
  typename ParamStore<T>::Id w = 0, b = 0;
  int in = 0, out = 0;
  const T* x = nullptr;  // [N, in]
  int N = 0;
  void declare(ParamStore<T>& ps, const std::string& name, int in_dim, int out_dim,
               bool trainable);
  T* forward(Ctx<T>& c, const T* x_in, int rows);             // -> [rows, out]
  void backward(Ctx<T>& c, T* dx, const T* dout);             // dx may be nullptr
};

// ---- LayerNorm(C): weight [C], bias [C] ----------------------------------------------------
template <class T>
struct LayerNormM {
  typename ParamStore<T>::Id w = 0, b = 0;
  int C = 0;
  const T* x = nullptr;
  T* mean = nullptr;
  T* rstd = nullptr;
  int N = 0;
  void declare(ParamStore<T>& ps, const std::string& name, int dim, bool trainable);
  T* forward(Ctx<T>& c, const T* x_in, int rows);
  void backward(Ctx<T>& c, T* dx, const T* dout);
};

// ---- dropout (identity outside training) ---------------------------------------------------
template <class T>
struct DropoutM {
  T* scale = nullptr;  // nullptr when the last forward was the identity
  size_t n = 0;
  const T* forward(Ctx<T>& c, const T* x, size_t count);
  void backward(T* dx, const T* dout) const;  // dx += dout * scale
};

// ---- nn.MultiheadAttention(d, H, batch_first) ----------------------------------------------
template <class T>
struct MhaM {
  typename ParamStore<T>::Id in_w = 0, in_b = 0;
  LinearM<T> out_proj;
  int d = 0, H = 0;
  bool self = true;
  const T* xq = nullptr;
  const T* xkv = nullptr;
  T* q = nullptr;   // self: qkv [N, 3d]; cross: q [Nq, d]
  T* kv = nullptr;  // cross only: [Nk, 2d]
  T* probs = nullptr;
  T* drop = nullptr;  // attention-weight dropout scales, nullptr outside training
  T* ctx = nullptr;  // [Nq, d]
  AttnShape shape{};
  void declare(ParamStore<T>& ps, const std::string& name, int dim, int heads, bool trainable);
  // Self-attention when xkv == xq; queries [B*Tq, d], keys/values [B*Tk, d].
  T* forward(Ctx<T>& c, const T* xq_in, const T* xkv_in, int B, int Tq, int Tk);
  void backward(Ctx<T>& c, T* dxq, T* dxkv, const T* dout);
};

// ---- nn.TransformerEncoderLayer(norm_first, gelu, ff 4d) ----------------------------------
template <class T>
struct EncoderLayerM {
  LayerNormM<T> norm1, norm2;
  MhaM<T> self_attn;
  LinearM<T> linear1, linear2;
  DropoutM<T> dropout1, dropout, dropout2;
  const T* h1 = nullptr;  // linear1 output (gelu input)
  int N = 0, d = 0;
  void declare(ParamStore<T>& ps, const std::string& name, int dim, int heads, bool trainable);
  T* forward(Ctx<T>& c, const T* x, int B, int Tn);
  void backward(Ctx<T>& c, T* dx, const T* dout);
};

// ---- nn.TransformerDecoderLayer(norm_first, gelu, ff 4d) ----------------------------------
template <class T>
struct DecoderLayerM {
  LayerNormM<T> norm1, norm2, norm3;
  MhaM<T> self_attn, multihead_attn;
  LinearM<T> linear1, linear2;
  DropoutM<T> dropout1, dropout2, dropout, dropout3;
  const T* h1 = nullptr;
  int N = 0, d = 0;
  void declare(ParamStore<T>& ps, const std::string& name, int dim, int heads, bool trainable);
  T* forward(Ctx<T>& c, const T* x, const T* mem, int B, int Tq, int Tk);
  void backward(Ctx<T>& c, T* dx, T* dmem, const T* dout);
};

// ---- WrappedTransformerEncoder: <name>.encoder.layers.L.*, then <name>.ln ----------------
template <class T>
struct EncoderM {
  std::vector<EncoderLayerM<T>> layers;
  LayerNormM<T> ln;
  int d = 0;
  void declare(ParamStore<T>& ps, const std::string& name, int dim, int heads, int n_layers,
               bool trainable);
  T* forward(Ctx<T>& c, const T* x, int B, int Tn);
  void backward(Ctx<T>& c, T* dx, const T* dout);
};

// ---- WrappedTransformerDecoder: <name>.decoder.layers.L.*, then <name>.ln -----------------
template <class T>
struct DecoderM {
  std::vector<DecoderLayerM<T>> layers;
  LayerNormM<T> ln;
  int d = 0;
  void declare(ParamStore<T>& ps, const std::string& name, int dim, int heads, int n_layers,
               bool trainable);
  T* forward(Ctx<T>& c, const T* x, const T* mem, int B, int Tq, int Tk);
  void backward(Ctx<T>& c, T* dx, T* dmem, const T* dout);
};

// ---- image adapter img_emb --------------------------------------------------------------------
// d == F: ln(x + up(leaky(down(x)))), down [d/4, d]; else out_linear(x + up(leaky(down(x)))),
// down [F/4, F], out_linear [d, F]. One output token per input feature row.
template <class T>
struct ImgEmbM {
  LinearM<T> down, up, out_linear;
  LayerNormM<T> ln;
  int F = 0, d = 0;
  const T* hdown = nullptr;
  int N = 0;
  void declare(ParamStore<T>& ps, const std::string& name, int feat, int dim, bool trainable);
  T* forward(Ctx<T>& c, const T* x, int rows);
  void backward(Ctx<T>& c, T* dx, const T* dout);
};

// ---- token concatenation ------------------------------------------------------------------
// A segment of n tokens per sample: x is [B, n, d], or [n, d] shared by every sample when
// shared is true. dx (nullable) receives the gradient (summed over the batch when shared).
template <class T>
struct Seg {
  const T* x;
  T* dx;
  int n;
  bool shared;
};
template <class T>
void cat_tokens(T* out, std::span<const Seg<T>> segs, int B, int d);
template <class T>
void cat_tokens_backward(std::span<const Seg<T>> segs, const T* dout, int B, int d);
template <class T>
int total_tokens(std::span<const Seg<T>> segs);

// Parameter initialisation in the spirit of PyTorch's defaults (uniform +-1/sqrt(fan_in)
// for Linear, xavier for in_proj, ones/zeros for LayerNorm), drawn from rng.
template <class T>
void init_parameters(ParamStore<T>& ps, Rng& rng);

}  // namespace rold::trainer
