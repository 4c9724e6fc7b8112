#include "rold/trainer/infer.h"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <new>
#include <unordered_map>

#include <sys/mman.h>

#if defined(__x86_64__)
#include <immintrin.h>
#endif

#include "nets.h"

namespace rold::trainer {

// ---- few-row Linear over a packed weight ------------------------------------------------
void pack_weight(float* dst, const float* w, int O, int I) {
  constexpr int kTile = 16;  // 64 rows x 16 inputs in, 16 x 64 out: both sides stay in L1
  for (int k = 0; k * kPackCols < O; ++k) {
    float* blk = dst + size_t(k) * kPackCols * I;
    const int c0 = k * kPackCols, nc = std::min(kPackCols, O - c0);
    if (nc < kPackCols) std::fill(blk, blk + size_t(kPackCols) * I, 0.f);
    for (int i0 = 0; i0 < I; i0 += kTile) {
      const int i1 = std::min(I, i0 + kTile);
      for (int c = 0; c < nc; ++c) {
        const float* src = w + size_t(c0 + c) * I;
        for (int i = i0; i < i1; ++i) blk[size_t(i) * kPackCols + c] = src[i];
      }
    }
  }
}

namespace {
static_assert(kPackCols == 64, "the AVX-512 kernel holds a block row in four registers");

// How far ahead of the loads the packed stream is prefetched: 8 KB (measured on 80 MB of
// weights: 2 KB ahead 36, 8 KB ahead 40 GB/s at 5 rows, which is this machine's one-thread
// memory bandwidth; without it 23).
constexpr int kPrefetchFloats = 2048;

// y[R rows, nc <= 64 columns] = x[R, I] . block + b for one packed block (no epilogue but kAdd).
template <int R>
void packed_block(float* y, int ldy, const float* x, int ldx, const float* blk, const float* b, int I, int nc,
                  bool add) {
#if defined(__AVX512F__)
  __m512 acc[R][4];
#pragma GCC unroll 8
  for (int r = 0; r < R; ++r)
#pragma GCC unroll 4
    for (int j = 0; j < 4; ++j) acc[r][j] = _mm512_setzero_ps();
  for (int i = 0; i < I; ++i) {
    const float* w = blk + size_t(i) * kPackCols;
    _mm_prefetch(reinterpret_cast<const char*>(w + kPrefetchFloats), _MM_HINT_T0);
    _mm_prefetch(reinterpret_cast<const char*>(w + kPrefetchFloats + 16), _MM_HINT_T0);
    _mm_prefetch(reinterpret_cast<const char*>(w + kPrefetchFloats + 32), _MM_HINT_T0);
    _mm_prefetch(reinterpret_cast<const char*>(w + kPrefetchFloats + 48), _MM_HINT_T0);
    const __m512 w0 = _mm512_load_ps(w), w1 = _mm512_load_ps(w + 16), w2 = _mm512_load_ps(w + 32),
                 w3 = _mm512_load_ps(w + 48);
#pragma GCC unroll 8
    for (int r = 0; r < R; ++r) {
      const __m512 xv = _mm512_set1_ps(x[size_t(r) * ldx + i]);
      acc[r][0] = _mm512_fmadd_ps(xv, w0, acc[r][0]);
      acc[r][1] = _mm512_fmadd_ps(xv, w1, acc[r][1]);
      acc[r][2] = _mm512_fmadd_ps(xv, w2, acc[r][2]);
      acc[r][3] = _mm512_fmadd_ps(xv, w3, acc[r][3]);
    }
  }
#pragma GCC unroll 4
  for (int j = 0; j < 4; ++j) {
    const int lanes = std::clamp(nc - 16 * j, 0, 16);
    if (lanes == 0) break;
    const __mmask16 m = __mmask16((1u << lanes) - 1);
    const __m512 bv = b ? _mm512_maskz_loadu_ps(m, b + 16 * j) : _mm512_setzero_ps();
#pragma GCC unroll 8
    for (int r = 0; r < R; ++r) {
      float* dst = y + size_t(r) * ldy + 16 * j;
      __m512 v = _mm512_add_ps(acc[r][j], bv);
      if (add) v = _mm512_add_ps(v, _mm512_maskz_loadu_ps(m, dst));
      _mm512_mask_storeu_ps(dst, m, v);
    }
  }
#else
  float acc[R][kPackCols] = {};
  for (int i = 0; i < I; ++i)
    for (int r = 0; r < R; ++r) {
      const float xv = x[size_t(r) * ldx + i];
      for (int c = 0; c < kPackCols; ++c) acc[r][c] += xv * blk[size_t(i) * kPackCols + c];
    }
  for (int r = 0; r < R; ++r)
    for (int c = 0; c < nc; ++c) {
      const float v = acc[r][c] + (b ? b[c] : 0.f);
      float& dst = y[size_t(r) * ldy + c];
      dst = add ? dst + v : v;
    }
#endif
}

// Up to 6 rows per pass over a block (24 accumulators + 4 weights + 1 broadcast registers);
// further rows re-read the block from L2.
constexpr int kRowsPerPass = 6;
using BlockFn = void (*)(float*, int, const float*, int, const float*, const float*, int, int, bool);
constexpr BlockFn kBlockFns[kRowsPerPass + 1] = {nullptr,         packed_block<1>, packed_block<2>, packed_block<3>,
                                                 packed_block<4>, packed_block<5>, packed_block<6>};
}  // namespace

void linear_packed_forward(float* y, int ldy, const float* x, const PackedWeight& w, const float* b, int N, int k0,
                           int k1, Epilogue ep) {
  const int I = w.I, O = w.O;
  k1 = std::min(k1, w.blocks());
  if (k0 >= k1) return;
  for (int k = k0; k < k1; ++k) {
    const int c0 = k * kPackCols, nc = std::min(kPackCols, O - c0);
    const float* blk = w.data + size_t(k) * kPackCols * I;
    for (int n = 0; n < N; n += kRowsPerPass) {
      const int R = std::min(kRowsPerPass, N - n);
      kBlockFns[R](y + size_t(n) * ldy + c0, ldy, x + size_t(n) * I, I, blk, b ? b + c0 : nullptr, I, nc,
                   ep == Epilogue::kAdd);
    }
  }
  if (ep == Epilogue::kGelu || ep == Epilogue::kLeaky) {
    const int o0 = k0 * kPackCols, o1 = std::min(O, k1 * kPackCols);
    for (int n = 0; n < N; ++n) {
      float* row = y + size_t(n) * ldy + o0;
      if (ep == Epilogue::kGelu)
        gelu_forward(row, row, size_t(o1 - o0));
      else
        leaky_relu_forward(row, row, size_t(o1 - o0));
    }
  }
}

// ---- inference session ------------------------------------------------------------------
// Every network evaluation is one team.run(); inside it each member computes its share of
// the output columns of every product (one barrier per product), and redoes the small
// row-wise work (LayerNorm, attention over a few tokens) itself into private buffers rather
// than waiting for a barrier.
struct InferSession::Impl {
  using Lin = LinearM<float>;
  const ModelConfig cfg;
  const ParamStore<float>& ps;
  const LpgNet<float>& lpg;
  const AtaNet<float>& ata;
  const DpNet<float>& dp;
  const bool is_dp;  // dp: the chunk is the diffusion variable, no ATA
  const int B, d, no_den, no_ata, Tt, Tc;
  const int n_out;  // tokens the denoiser's output is read from (last of each sample): 1, or h for dp
  ThreadTeam team;

  // Shared buffers (rows are B x tokens).
  AlignedVector<float> lang_den, obs_den;                   // the denoiser's (lpg or dp) tokens: per chunk
  AlignedVector<float> lang_ata, obs_ata;                   // the ATA's own tokens: per chunk
  AlignedVector<float> x;                                   // [B, Tt, d] denoiser residual stream
  AlignedVector<float> x_last;                              // [B, n_out, d] its read-out tokens, last layer
  AlignedVector<float> xc, mem;                             // [B, Tc, d] conditioner stream and its output
  AlignedVector<float> xd;                                  // [B, h, d] decoder stream
  AlignedVector<float> qkv, kv, hid;                        // [rows, 3d], [B*Tc, 2d], [rows, 4d]
  AlignedVector<float> img_down, img_up, img_tok, low_tok;  // img_emb / low_dim_emb
  // Per member: LayerNorm output, attention context, scores, LayerNorm statistics.
  struct Scratch {
    AlignedVector<float> a, ctx, p, mean, rstd;
  };
  std::vector<Scratch> scratch;

  // The denoiser's output for the B rows of n values at x_t (timestep t) becomes epsilon.
  void to_epsilon(const float* x_t, float t, float* out, int n) const {
    if (cfg.prediction == Prediction::kEpsilon) return;
    static const NoiseSchedule sched = NoiseSchedule::linear();
    trainer::to_epsilon(cfg.prediction, sched.alpha_bar_at(double(t)), x_t, out, size_t(B) * n);
  }
  // Every product's weight, packed once per session (pack_weight) into one arena, in the order
  // a network evaluation reads them, and found by the weight's address in the model.
  struct FreeArena {
    void operator()(float* p) const { std::free(p); }
  };
  std::unique_ptr<float[], FreeArena> arena;
  std::unordered_map<const float*, PackedWeight> packed;

  const PackedWeight& packed_weight(const float* w) const {
    const auto it = packed.find(w);
    assert(it != packed.end());
    return it->second;
  }

  Impl(Model<float>& m, int batch, int threads)
      : cfg(m.config()),
        ps(m.params()),
        lpg(m.lpg()),
        ata(m.ata()),
        dp(m.dp()),
        is_dp(cfg.kind == ModelKind::kDp),
        B(batch),
        d(cfg.d),
        no_den(cfg.n_img + (cfg.S > 0 ? 1 : 0)),
        no_ata(is_dp ? 0 : cfg.n_obs()),
        Tt((is_dp ? 2 + cfg.h : 3) + no_den),
        Tc((cfg.task_aware ? 1 : 0) + cfg.n_obs() + 1),
        n_out(is_dp ? cfg.h : 1),
        team(threads) {
    const size_t rows = size_t(B) * std::max({Tt, Tc, cfg.h});
    const size_t rows_img = size_t(B) * cfg.n_img;
    lang_den.resize(size_t(B) * d);
    obs_den.resize(size_t(B) * no_den * d);
    lang_ata.resize(size_t(B) * d);
    obs_ata.resize(size_t(B) * no_ata * d);
    x.resize(size_t(B) * Tt * d);
    x_last.resize(size_t(B) * n_out * d);
    xc.resize(size_t(B) * Tc * d);
    mem.resize(size_t(B) * Tc * d);
    xd.resize(size_t(B) * cfg.h * d);
    qkv.resize(rows * 3 * d);
    kv.resize(size_t(B) * Tc * 2 * d);
    hid.resize(rows * 4 * d);
    img_down.resize(rows_img * (cfg.F / 4));
    img_up.resize(rows_img * cfg.F);
    img_tok.resize(rows_img * d);
    low_tok.resize(size_t(B) * d);
    scratch.resize(team.size());
    for (auto& s : scratch) {
      s.a.resize(rows * std::max(d, cfg.F));
      s.ctx.resize(rows * d);
      s.p.resize(std::max({Tt, Tc, cfg.h}));
      s.mean.resize(rows);
      s.rstd.resize(rows);
    }
    pack_weights();
  }

  // The products of set_condition, lpg_epsilon and ata_decode (dp: dp_epsilon), in that order.
  void pack_weights() {
    struct Job {
      const float* w;
      int O, I;
    };
    std::vector<Job> jobs;
    auto lin = [&](const Lin& l) { jobs.push_back({W(l.w), l.out, l.in}); };
    auto obs = [&](const ObsM<float>& o) {
      lin(o.img_emb.down);
      lin(o.img_emb.up);
      if (o.img_emb.d != o.img_emb.F) lin(o.img_emb.out_linear);
      if (o.S > 0) lin(o.low_dim_emb);
    };
    auto self_attn = [&](const MhaM<float>& a) {
      jobs.push_back({W(a.in_w), 3 * a.d, a.d});
      lin(a.out_proj);
    };
    auto encoder = [&](const EncoderM<float>& e) {
      for (const auto& l : e.layers) {
        self_attn(l.self_attn);
        lin(l.linear1);
        lin(l.linear2);
      }
    };
    if (is_dp) {
      lin(dp.language_emb);
      obs(dp.obs);
      lin(dp.action_emb);
      encoder(dp.denoiser);
      lin(dp.action_head);
    } else {
      lin(lpg.language_emb);
      obs(lpg.obs);
      if (cfg.task_aware) lin(ata.language_emb);
      if (no_ata > 0) obs(ata.obs);
      lin(lpg.z_up);
      encoder(lpg.denoiser);
      lin(lpg.z_down);
      lin(ata.z_up);
      encoder(ata.conditioner);
      for (const auto& l : ata.decoder.layers) {
        self_attn(l.self_attn);
        const MhaM<float>& ca = l.multihead_attn;  // q rows, then k|v rows, two products
        jobs.push_back({W(ca.in_w), ca.d, ca.d});
        jobs.push_back({W(ca.in_w) + size_t(ca.d) * ca.d, 2 * ca.d, ca.d});
        lin(ca.out_proj);
        lin(l.linear1);
        lin(l.linear2);
      }
      lin(ata.action_head);
    }
    size_t total = 0;
    for (const Job& j : jobs) total += packed_floats(j.O, j.I);
    // 2 MiB-aligned and on transparent huge pages where the kernel allows it: a paper-size
    // session packs ~200 MB, which in 4 KiB pages would cost ~0.5 s of first touches and a
    // TLB miss every 4 KiB of each network evaluation.
    constexpr size_t kHuge = size_t(2) << 20;
    const size_t bytes = (total * sizeof(float) + kHuge - 1) / kHuge * kHuge;
    arena.reset(static_cast<float*>(std::aligned_alloc(kHuge, bytes)));
    if (!arena) throw std::bad_alloc();
#if defined(MADV_HUGEPAGE)
    (void)madvise(arena.get(), bytes, MADV_HUGEPAGE);
#endif
    float* at = arena.get();
    for (const Job& j : jobs) {
      if (packed.count(j.w)) continue;
      pack_weight(at, j.w, j.O, j.I);
      packed.emplace(j.w, PackedWeight{at, j.O, j.I});
      at += packed_floats(j.O, j.I);
    }
  }

  const float* W(typename ParamStore<float>::Id id) const {
    return ps.value(id);
  }

  // The work of one member inside a team.run().
  struct Member {
    Impl& s;
    const int tid;
    Scratch& sc;

    // Packed blocks [k0, k1) of a product with O output columns, and their columns.
    std::pair<int, int> blocks(int O) const {
      const int n = s.team.size(), nb = packed_blocks(O);
      return {nb * tid / n, nb * (tid + 1) / n};
    }
    std::pair<int, int> cols(int O) const {
      const auto [k0, k1] = blocks(O);
      return {std::min(O, k0 * kPackCols), std::min(O, k1 * kPackCols)};
    }
    // This member's columns of y[N, O] (rows ldy apart) = x[N, I] w^T + b, w packed at session
    // start; no barrier.
    void product(float* y, int ldy, const float* xin, const float* w, const float* b, int N, Epilogue ep) {
      const PackedWeight& p = s.packed_weight(w);
      const auto [k0, k1] = blocks(p.O);
      linear_packed_forward(y, ldy, xin, p, b, N, k0, k1, ep);
    }
    // The whole product, ending with a barrier.
    void linear(float* y, int ldy, const float* xin, const float* w, const float* b, int N, Epilogue ep) {
      product(y, ldy, xin, w, b, N, ep);
      s.team.barrier();
    }
    void linear(float* y, const float* xin, const Lin& l, int N, Epilogue ep, int ldy = 0) {
      linear(y, ldy ? ldy : l.out, xin, s.W(l.w), s.W(l.b), N, ep);
    }
    // Private LayerNorm of N rows into sc.a.
    const float* norm(const float* xin, const LayerNormM<float>& ln, int N) {
      layernorm_forward(sc.a.data(), sc.mean.data(), sc.rstd.data(), xin, s.W(ln.w), s.W(ln.b), N, ln.C);
      return sc.a.data();
    }
    // Private attention of B x Tq queries over B x Tk keys/values (row strides sq, sk, sv); only
    // the queries from q0 on of each sample, whose contexts are rows b * (Tq - q0) + i - q0.
    const float* attend(const float* q, int sq, const float* k, int sk, const float* v, int sv, int Tq, int Tk,
                        int q0 = 0) {
      const int H = s.cfg.heads, hs = s.d / H;
      const float scale = 1.f / std::sqrt(float(hs));
      float* p = sc.p.data();
      for (int b = 0; b < s.B; ++b)
        for (int i = q0; i < Tq; ++i)
          for (int hd = 0; hd < H; ++hd) {
            CVecMap<float> qi(q + (size_t(b) * Tq + i) * sq + hd * hs, hs);
            float mx = -std::numeric_limits<float>::infinity();
            for (int j = 0; j < Tk; ++j) {
              p[j] = qi.dot(CVecMap<float>(k + (size_t(b) * Tk + j) * sk + hd * hs, hs)) * scale;
              mx = std::max(mx, p[j]);
            }
            float sum = 0;
            for (int j = 0; j < Tk; ++j) sum += (p[j] = std::exp(p[j] - mx));
            VecMap<float> o(sc.ctx.data() + (size_t(b) * (Tq - q0) + i - q0) * s.d + hd * hs, hs);
            o.setZero();
            for (int j = 0; j < Tk; ++j)
              o += (p[j] / sum) * CVecMap<float>(v + (size_t(b) * Tk + j) * sv + hd * hs, hs);
          }
      return sc.ctx.data();
    }
    // x[B*Tn, d] += SA(norm(x)) over Tn tokens per sample.
    void self_attention(float* xs, const LayerNormM<float>& ln, const MhaM<float>& sa, int Tn) {
      const int N = s.B * Tn, d = s.d;
      linear(s.qkv.data(), 3 * d, norm(xs, ln, N), s.W(sa.in_w), s.W(sa.in_b), N, Epilogue::kStore);
      const float* q = s.qkv.data();
      linear(xs, attend(q, 3 * d, q + d, 3 * d, q + 2 * d, 3 * d, Tn, Tn), sa.out_proj, N, Epilogue::kAdd);
    }
    // x[B*N, d] += linear2(gelu(linear1(norm(x)))).
    void feed_forward(float* xs, const LayerNormM<float>& ln, const Lin& l1, const Lin& l2, int N) {
      linear(s.hid.data(), norm(xs, ln, N), l1, N, Epilogue::kGelu);
      linear(xs, s.hid.data(), l2, N, Epilogue::kAdd);
    }
    void encoder_layer(const EncoderLayerM<float>& l, float* xs, int Tn) {
      self_attention(xs, l.norm1, l.self_attn, Tn);
      feed_forward(xs, l.norm2, l.linear1, l.linear2, s.B * Tn);
    }
    void encoder_layers(const EncoderM<float>& e, float* xs, int Tn) {
      for (const auto& l : e.layers) encoder_layer(l, xs, Tn);
    }
    // An encoder layer of which only the last n tokens of each sample are read: every row
    // gives keys and values, the rest is done for those rows alone, into last [B, n, d] (a
    // copy of them, made by tid 0 on entry; an exact shortcut, each row's arithmetic is the
    // same).
    void encoder_layer_last(const EncoderLayerM<float>& l, const float* xs, int Tn, int n, float* last) {
      const int N = s.B * Tn, d = s.d;
      if (tid == 0)  // ordered before the out projection by the qkv product's barrier
        for (int b = 0; b < s.B; ++b)
          std::memcpy(last + size_t(b) * n * d, xs + (size_t(b) * Tn + Tn - n) * d, size_t(n) * d * sizeof(float));
      linear(s.qkv.data(), 3 * d, norm(xs, l.norm1, N), s.W(l.self_attn.in_w), s.W(l.self_attn.in_b), N,
             Epilogue::kStore);
      const float* q = s.qkv.data();
      linear(last, attend(q, 3 * d, q + d, 3 * d, q + 2 * d, 3 * d, Tn, Tn, Tn - n), l.self_attn.out_proj, s.B * n,
             Epilogue::kAdd);
      feed_forward(last, l.norm2, l.linear1, l.linear2, s.B * n);
    }
    // The denoiser over x [B, Tt, d]; returns its final LayerNorm of the read-out tokens
    // [B, n_out, d] (private rows).
    const float* denoise(const EncoderM<float>& e) {
      for (size_t L = 0; L + 1 < e.layers.size(); ++L) encoder_layer(e.layers[L], s.x.data(), s.Tt);
      encoder_layer_last(e.layers.back(), s.x.data(), s.Tt, s.n_out, s.x_last.data());
      return norm(s.x_last.data(), e.ln, s.B * s.n_out);
    }
    // LayerNorm of N rows in place, rows split between members; ends with a barrier.
    void norm_shared(float* out, const float* xin, const LayerNormM<float>& ln, int N) {
      const int n = s.team.size(), r0 = N * tid / n, r1 = N * (tid + 1) / n;
      layernorm_forward(out + size_t(r0) * ln.C, sc.mean.data(), sc.rstd.data(), xin + size_t(r0) * ln.C, s.W(ln.w),
                        s.W(ln.b), r1 - r0, ln.C);
      s.team.barrier();
    }
    // Observation tokens [B, n_obs, d] of an ObsM (img_emb, then low_dim_emb when S > 0).
    void obs_tokens(const ObsM<float>& o, const Inputs<float>& in, float* out) {
      const ImgEmbM<float>& e = o.img_emb;
      const int R = s.B * o.n_img, F = e.F;
      linear(s.img_down.data(), in.img, e.down, R, Epilogue::kLeaky);
      const auto [c0, c1] = cols(F);  // residual input, then the up projection added into it
      for (int r = 0; r < R; ++r)
        std::memcpy(&s.img_up[size_t(r) * F + c0], in.img + size_t(r) * F + c0, size_t(c1 - c0) * sizeof(float));
      linear(s.img_up.data(), s.img_down.data(), e.up, R, Epilogue::kAdd);
      if (e.d == F)
        norm_shared(s.img_tok.data(), s.img_up.data(), e.ln, R);
      else
        linear(s.img_tok.data(), s.img_up.data(), e.out_linear, R, Epilogue::kStore);
      if (o.S > 0) linear(s.low_tok.data(), in.state, o.low_dim_emb, s.B, Epilogue::kStore);
      if (tid == 0) {
        const int no = o.n_img + (o.S > 0 ? 1 : 0);
        for (int b = 0; b < s.B; ++b) {
          float* dst = out + size_t(b) * no * s.d;
          std::memcpy(dst, &s.img_tok[size_t(b) * o.n_img * s.d], size_t(o.n_img) * s.d * sizeof(float));
          if (o.S > 0) std::memcpy(dst + size_t(o.n_img) * s.d, &s.low_tok[size_t(b) * s.d], s.d * sizeof(float));
        }
      }
      s.team.barrier();
    }
  };

  template <class F>
  void run(F&& f) {
    const std::function<void(int)> job = [&](int tid) {
      Member mb{*this, tid, scratch[tid]};
      f(mb);
    };
    team.run(job);
  }

  // Copies `n` tokens of every sample from src [B, n, d] to rows [t, t+n) of dst [B, T, d].
  void put_tokens(float* dst, int T, int t, const float* src, int n) const {
    if (n == 0) return;  // e.g. an obs-agnostic ATA: src may be an empty vector's null data()
    for (int b = 0; b < B; ++b)
      std::memcpy(dst + (size_t(b) * T + t) * d, src + size_t(b) * n * d, size_t(n) * d * sizeof(float));
  }
};

bool InferSession::supports(const ModelConfig& cfg, int B) {
  // Measured at batch 32 (d=512, 2 threads): lpg step 16 ms vs 28 ms, dp 71 vs 91 ms for the
  // reference's GEMMs, which pack the weights on every call; beyond that it is not measured.
  return (cfg.kind == ModelKind::kLpg || cfg.kind == ModelKind::kDp) && B >= 1 && B <= kMaxBatch;
}

InferSession::InferSession(Model<float>& model, int B, int threads) {
  assert(supports(model.config(), B));
  if (threads <= 0) threads = 1;
  impl_ = std::make_unique<Impl>(model, B, threads);
}

InferSession::~InferSession() = default;

void InferSession::set_condition(const Inputs<float>& in) {
  Impl& s = *impl_;
  assert(in.B == s.B);
  s.run([&](Impl::Member& m) {
    if (s.is_dp) {
      m.linear(s.lang_den.data(), in.lang, s.dp.language_emb, s.B, Epilogue::kStore);
      m.obs_tokens(s.dp.obs, in, s.obs_den.data());
      return;
    }
    m.linear(s.lang_den.data(), in.lang, s.lpg.language_emb, s.B, Epilogue::kStore);
    m.obs_tokens(s.lpg.obs, in, s.obs_den.data());
    if (s.cfg.task_aware) m.linear(s.lang_ata.data(), in.lang, s.ata.language_emb, s.B, Epilogue::kStore);
    if (s.no_ata > 0) m.obs_tokens(s.ata.obs, in, s.obs_ata.data());
  });
}

void InferSession::lpg_epsilon(const float* z_t, float t, float* eps) {
  Impl& s = *impl_;
  const int d = s.d, Tt = s.Tt;
  s.run([&](Impl::Member& m) {
    // tokens [temb(t), instruction, obs..., z_up(z_t)]
    if (m.tid == 0) {
      for (int b = 0; b < s.B; ++b) timestep_embedding(&s.x[size_t(b) * Tt * d], double(t), d);
      s.put_tokens(s.x.data(), Tt, 1, s.lang_den.data(), 1);
      s.put_tokens(s.x.data(), Tt, 2, s.obs_den.data(), s.no_den);
    }
    m.linear(&s.x[size_t(Tt - 1) * d], z_t, s.lpg.z_up, s.B, Epilogue::kStore, Tt * d);
    m.linear(eps, m.denoise(s.lpg.denoiser), s.lpg.z_down, s.B, Epilogue::kStore);  // the last token
  });
  s.to_epsilon(z_t, t, eps, s.cfg.dz);
}

void InferSession::dp_epsilon(const float* x_t, float t, float* eps) {
  Impl& s = *impl_;
  assert(s.is_dp);
  const int d = s.d, Tt = s.Tt, h = s.cfg.h, t_act = Tt - h;
  s.run([&](Impl::Member& m) {
    // tokens [temb(t), instruction, obs..., action_emb(x_t) + pe[0:h]]
    if (m.tid == 0) {
      for (int b = 0; b < s.B; ++b) timestep_embedding(&s.x[size_t(b) * Tt * d], double(t), d);
      s.put_tokens(s.x.data(), Tt, 1, s.lang_den.data(), 1);
      s.put_tokens(s.x.data(), Tt, 2, s.obs_den.data(), s.no_den);
    }
    const float* pe = s.W(s.dp.pe);
    const auto [c0, c1] = m.cols(d);  // this member's columns: its product, then + pe
    for (int b = 0; b < s.B; ++b) {
      float* act = &s.x[(size_t(b) * Tt + t_act) * d];
      m.product(act, d, x_t + size_t(b) * h * s.cfg.A, s.W(s.dp.action_emb.w), s.W(s.dp.action_emb.b), h,
                Epilogue::kStore);
      for (int j = 0; j < h; ++j)
        for (int c = c0; c < c1; ++c) act[size_t(j) * d + c] += pe[size_t(j) * d + c];
    }
    s.team.barrier();
    m.linear(eps, m.denoise(s.dp.denoiser), s.dp.action_head, s.B * h, Epilogue::kStore);  // the h action tokens
  });
  s.to_epsilon(x_t, t, eps, h * s.cfg.A);
}

void InferSession::ata_decode(const float* z, float* actions) {
  Impl& s = *impl_;
  const int d = s.d, Tc = s.Tc, h = s.cfg.h;
  const AtaNet<float>& a = s.ata;
  s.run([&](Impl::Member& m) {
    // memory tokens [instruction (task-aware), obs..., z_up(z)]; queries pe[0:h]
    if (m.tid == 0) {
      int t = 0;
      if (s.cfg.task_aware) s.put_tokens(s.xc.data(), Tc, t++, s.lang_ata.data(), 1);
      s.put_tokens(s.xc.data(), Tc, t, s.obs_ata.data(), s.no_ata);
      for (int b = 0; b < s.B; ++b) std::memcpy(&s.xd[size_t(b) * h * d], s.W(a.pe), size_t(h) * d * sizeof(float));
    }
    m.linear(&s.xc[size_t(Tc - 1) * d], z, a.z_up, s.B, Epilogue::kStore, Tc * d);
    m.encoder_layers(a.conditioner, s.xc.data(), Tc);
    m.norm_shared(s.mem.data(), s.xc.data(), a.conditioner.ln, s.B * Tc);
    const int N = s.B * h;
    for (const auto& l : a.decoder.layers) {
      m.self_attention(s.xd.data(), l.norm1, l.self_attn, h);
      // cross-attention: q from the stream, k|v from the memory, one barrier for both
      const MhaM<float>& ca = l.multihead_attn;
      const float *Wi = s.W(ca.in_w), *bi = s.W(ca.in_b);
      m.product(s.qkv.data(), d, m.norm(s.xd.data(), l.norm2, N), Wi, bi, N, Epilogue::kStore);
      m.product(s.kv.data(), 2 * d, s.mem.data(), Wi + size_t(d) * d, bi + d, s.B * Tc, Epilogue::kStore);
      s.team.barrier();
      m.linear(s.xd.data(), m.attend(s.qkv.data(), d, s.kv.data(), 2 * d, s.kv.data() + d, 2 * d, h, Tc), ca.out_proj,
               N, Epilogue::kAdd);
      m.feed_forward(s.xd.data(), l.norm3, l.linear1, l.linear2, N);
    }
    m.linear(actions, m.norm(s.xd.data(), a.decoder.ln, N), a.action_head, N, Epilogue::kStore);
  });
}

}  // namespace rold::trainer
