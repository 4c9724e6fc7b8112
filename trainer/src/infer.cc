#include "rold/trainer/infer.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>

#if defined(__x86_64__)
#include <immintrin.h>
#endif

namespace rold::trainer {

// ---- few-row Linear ----------------------------------------------------------------------
namespace {

#if defined(__AVX512F__)
// Sum of the 16 lanes. The maskz forms: GCC 12's unmasked shuffles (and
// _mm512_reduce_add_ps) start from _mm512_undefined_ps and trip -Wuninitialized (bug 105593).
inline float lane_sum(__m512 v) {
  const __mmask16 all = 0xffff;
  v = _mm512_add_ps(v, _mm512_maskz_shuffle_f32x4(all, v, v, _MM_SHUFFLE(1, 0, 3, 2)));
  v = _mm512_add_ps(v, _mm512_maskz_shuffle_f32x4(all, v, v, _MM_SHUFFLE(2, 3, 0, 1)));
  v = _mm512_add_ps(v, _mm512_maskz_permute_ps(all, v, _MM_SHUFFLE(1, 0, 3, 2)));
  v = _mm512_add_ps(v, _mm512_maskz_permute_ps(all, v, _MM_SHUFFLE(2, 3, 0, 1)));
  return _mm512_cvtss_f32(v);
}
#endif

// How far ahead of the loads the weight rows are prefetched (the hardware prefetcher alone
// keeps too few lines in flight for 4 concurrent streams).
constexpr int kPrefetchBytes = 1024;

// out[r][k] = x[r, :] . w[k, :] for R <= 4 input rows and K <= 4 weight rows.
template <int R, int K>
void dot_block(const float* x, const float* w, int I, float (&out)[4][4]) {
#if defined(__AVX512F__)
  __m512 acc[R][K];
  for (int r = 0; r < R; ++r)
    for (int k = 0; k < K; ++k) acc[r][k] = _mm512_setzero_ps();
  auto step = [&](int i, __mmask16 m) {
    __m512 wv[K];
    for (int k = 0; k < K; ++k) {
      _mm_prefetch(reinterpret_cast<const char*>(w + size_t(k) * I + i) + kPrefetchBytes, _MM_HINT_T0);
      wv[k] = _mm512_maskz_loadu_ps(m, w + size_t(k) * I + i);
    }
    for (int r = 0; r < R; ++r) {
      const __m512 xv = _mm512_maskz_loadu_ps(m, x + size_t(r) * I + i);
      for (int k = 0; k < K; ++k) acc[r][k] = _mm512_fmadd_ps(xv, wv[k], acc[r][k]);
    }
  };
  int i = 0;
  for (; i + 16 <= I; i += 16) step(i, __mmask16(0xffff));
  if (i < I) step(i, __mmask16((1u << (I - i)) - 1));
  if constexpr (R == 4 && K == 4) {
    // All 16 sums at once: a transpose-and-add tree (45 instructions instead of 16 x 9).
    const __mmask16 all = 0xffff;
    __m512 c[8], f[4], u[2];
    for (int m = 0; m < 8; ++m) {  // 512 -> 256 lanes per vector, two vectors per register
      const __m512 a = acc[(2 * m) / 4][(2 * m) % 4], b = acc[(2 * m + 1) / 4][(2 * m + 1) % 4];
      c[m] = _mm512_add_ps(_mm512_maskz_shuffle_f32x4(all, a, b, 0x44), _mm512_maskz_shuffle_f32x4(all, a, b, 0xee));
    }
    for (int m = 0; m < 4; ++m)  // -> 128
      f[m] = _mm512_add_ps(_mm512_maskz_shuffle_f32x4(all, c[2 * m], c[2 * m + 1], 0x88),
                           _mm512_maskz_shuffle_f32x4(all, c[2 * m], c[2 * m + 1], 0xdd));
    for (int m = 0; m < 2; ++m)  // -> 64
      u[m] = _mm512_add_ps(_mm512_maskz_shuffle_ps(all, f[2 * m], f[2 * m + 1], 0x44),
                           _mm512_maskz_shuffle_ps(all, f[2 * m], f[2 * m + 1], 0xee));
    const __m512 sums =
        _mm512_add_ps(_mm512_maskz_shuffle_ps(all, u[0], u[1], 0x88), _mm512_maskz_shuffle_ps(all, u[0], u[1], 0xdd));
    alignas(64) float lanes[16];  // lane 4k + r holds x[r] . w[k]
    _mm512_store_ps(lanes, sums);
    for (int r = 0; r < 4; ++r)
      for (int k = 0; k < 4; ++k) out[r][k] = lanes[4 * k + r];
  } else {
    for (int r = 0; r < R; ++r)
      for (int k = 0; k < K; ++k) out[r][k] = lane_sum(acc[r][k]);
  }
#else
  for (int r = 0; r < R; ++r)
    for (int k = 0; k < K; ++k)
      out[r][k] = CVecMap<float>(x + size_t(r) * I, I).dot(CVecMap<float>(w + size_t(k) * I, I));
#endif
}

template <int K>
void dot_rows(int R, const float* x, const float* w, int I, float (&out)[4][4]) {
  switch (R) {
    case 1:
      return dot_block<1, K>(x, w, I, out);
    case 2:
      return dot_block<2, K>(x, w, I, out);
    case 3:
      return dot_block<3, K>(x, w, I, out);
    default:
      return dot_block<4, K>(x, w, I, out);
  }
}

}  // namespace

void linear_rows_forward(float* y, int ldy, const float* x, const float* w, const float* b, int N, int I, int o0,
                         int o1, Epilogue ep) {
  float out[4][4];
  for (int o = o0; o < o1;) {
    const int K = o1 - o >= 4 ? 4 : 1;
    const float* wo = w + size_t(o) * I;
    for (int n = 0; n < N; n += 4) {
      const int R = std::min(4, N - n);
      if (K == 4)
        dot_rows<4>(R, x + size_t(n) * I, wo, I, out);
      else
        dot_rows<1>(R, x + size_t(n) * I, wo, I, out);
      for (int r = 0; r < R; ++r)
        for (int k = 0; k < K; ++k) {
          const float v = out[r][k] + (b ? b[o + k] : 0.f);
          float& dst = y[size_t(n + r) * ldy + o + k];
          dst = ep == Epilogue::kAdd ? dst + v : v;
        }
    }
    o += K;
  }
  if (ep == Epilogue::kGelu || ep == Epilogue::kLeaky)
    for (int n = 0; n < N; ++n) {
      float* row = y + size_t(n) * ldy + o0;
      if (ep == Epilogue::kGelu)
        gelu_forward(row, row, size_t(o1 - o0));
      else
        leaky_relu_forward(row, row, size_t(o1 - o0));
    }
}

// ---- thread team ----------------------------------------------------------------------------
namespace {
// About 20-60 us of spinning before an idle member sleeps or a barrier yields its core (when
// the partner was descheduled, spinning longer only delays it further).
constexpr int kSpins = 1 << 10;
inline void cpu_relax() {
#if defined(__x86_64__)
  _mm_pause();
#endif
}
}  // namespace

ThreadTeam::ThreadTeam(int threads) : n_(std::max(1, threads)) {
  for (int t = 1; t < n_; ++t) threads_.emplace_back([this, t] { member(t); });
}

ThreadTeam::~ThreadTeam() {
  stop_.store(true, std::memory_order_relaxed);
  job_gen_.fetch_add(1, std::memory_order_release);
  job_gen_.notify_all();
  for (auto& t : threads_) t.join();
}

void ThreadTeam::run(const std::function<void(int)>& f) {
  if (n_ == 1) return f(0);
  job_ = &f;
  job_gen_.fetch_add(1, std::memory_order_release);
  job_gen_.notify_all();
  f(0);
  barrier();
}

void ThreadTeam::member(int tid) {
  uint32_t seen = 0;
  for (;;) {
    uint32_t g;
    for (int i = 0; (g = job_gen_.load(std::memory_order_acquire)) == seen; ++i) {
      if (i < kSpins)
        cpu_relax();
      else
        job_gen_.wait(seen, std::memory_order_acquire);
    }
    seen = g;
    if (stop_.load(std::memory_order_relaxed)) return;
    (*job_)(tid);
    barrier();
  }
}

void ThreadTeam::barrier() {
  if (n_ == 1) return;
  const uint32_t g = barrier_gen_.load(std::memory_order_acquire);
  if (arrived_.fetch_add(1, std::memory_order_acq_rel) == n_ - 1) {
    arrived_.store(0, std::memory_order_relaxed);
    barrier_gen_.fetch_add(1, std::memory_order_release);
    return;
  }
  for (int i = 0; barrier_gen_.load(std::memory_order_acquire) == g; ++i) {
    if (i < kSpins)
      cpu_relax();
    else
      std::this_thread::yield();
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
  const int B, d, Tt, Tc, no_lpg, no_ata;
  ThreadTeam team;

  // Shared buffers (rows are B x tokens).
  AlignedVector<float> lang_lpg, obs_lpg;                   // [B, d], [B, no_lpg, d]: per chunk
  AlignedVector<float> lang_ata, obs_ata;                   // the ATA's own tokens: per chunk
  AlignedVector<float> x;                                   // [B, Tt, d] denoiser residual stream
  AlignedVector<float> xc, mem;                             // [B, Tc, d] conditioner stream and its output
  AlignedVector<float> xd;                                  // [B, h, d] decoder stream
  AlignedVector<float> qkv, kv, hid;                        // [rows, 3d], [B*Tc, 2d], [rows, 4d]
  AlignedVector<float> img_down, img_up, img_tok, low_tok;  // img_emb / low_dim_emb
  // Per member: LayerNorm output, attention context, scores, LayerNorm statistics.
  struct Scratch {
    AlignedVector<float> a, ctx, p, mean, rstd;
  };
  std::vector<Scratch> scratch;

  Impl(Model<float>& m, int batch, int threads)
      : cfg(m.config()),
        ps(m.params()),
        lpg(m.lpg()),
        ata(m.ata()),
        B(batch),
        d(cfg.d),
        Tt(3 + cfg.n_img + (cfg.S > 0 ? 1 : 0)),
        Tc((cfg.task_aware ? 1 : 0) + cfg.n_obs() + 1),
        no_lpg(cfg.n_img + (cfg.S > 0 ? 1 : 0)),
        no_ata(cfg.n_obs()),
        team(threads) {
    const size_t rows = size_t(B) * std::max({Tt, Tc, cfg.h});
    const size_t rows_img = size_t(B) * cfg.n_img;
    lang_lpg.resize(size_t(B) * d);
    obs_lpg.resize(size_t(B) * no_lpg * d);
    lang_ata.resize(size_t(B) * d);
    obs_ata.resize(size_t(B) * no_ata * d);
    x.resize(size_t(B) * Tt * d);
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
  }

  const float* W(typename ParamStore<float>::Id id) const { return ps.value(id); }

  // The work of one member inside a team.run().
  struct Member {
    Impl& s;
    const int tid;
    Scratch& sc;

    // Output columns [o0, o1) of a product with O columns (16-float aligned edges).
    std::pair<int, int> cols(int O) const {
      const int n = s.team.size();
      auto edge = [&](int t) { return t == n ? O : std::min(O, int((int64_t(O) * t / n + 8) / 16 * 16)); };
      return {edge(tid), edge(tid + 1)};
    }
    // y[N, O] (rows ldy apart) from x[N, I]; ends with a barrier.
    void linear(float* y, int ldy, const float* xin, const float* w, const float* b, int N, int I, int O, Epilogue ep) {
      const auto [o0, o1] = cols(O);
      linear_rows_forward(y, ldy, xin, w, b, N, I, o0, o1, ep);
      s.team.barrier();
    }
    void linear(float* y, const float* xin, const Lin& l, int N, Epilogue ep, int ldy = 0) {
      linear(y, ldy ? ldy : l.out, xin, s.W(l.w), s.W(l.b), N, l.in, l.out, ep);
    }
    // Private LayerNorm of N rows into sc.a.
    const float* norm(const float* xin, const LayerNormM<float>& ln, int N) {
      layernorm_forward(sc.a.data(), sc.mean.data(), sc.rstd.data(), xin, s.W(ln.w), s.W(ln.b), N, ln.C);
      return sc.a.data();
    }
    // Private attention of B x Tq queries over B x Tk keys/values (row strides sq, sk, sv).
    const float* attend(const float* q, int sq, const float* k, int sk, const float* v, int sv, int Tq, int Tk) {
      const int H = s.cfg.heads, hs = s.d / H;
      const float scale = 1.f / std::sqrt(float(hs));
      float* p = sc.p.data();
      for (int b = 0; b < s.B; ++b)
        for (int i = 0; i < Tq; ++i)
          for (int hd = 0; hd < H; ++hd) {
            CVecMap<float> qi(q + (size_t(b) * Tq + i) * sq + hd * hs, hs);
            float mx = -std::numeric_limits<float>::infinity();
            for (int j = 0; j < Tk; ++j) {
              p[j] = qi.dot(CVecMap<float>(k + (size_t(b) * Tk + j) * sk + hd * hs, hs)) * scale;
              mx = std::max(mx, p[j]);
            }
            float sum = 0;
            for (int j = 0; j < Tk; ++j) sum += (p[j] = std::exp(p[j] - mx));
            VecMap<float> o(sc.ctx.data() + (size_t(b) * Tq + i) * s.d + hd * hs, hs);
            o.setZero();
            for (int j = 0; j < Tk; ++j)
              o += (p[j] / sum) * CVecMap<float>(v + (size_t(b) * Tk + j) * sv + hd * hs, hs);
          }
      return sc.ctx.data();
    }
    // x[B*Tn, d] += SA(norm(x)) over Tn tokens per sample.
    void self_attention(float* xs, const LayerNormM<float>& ln, const MhaM<float>& sa, int Tn) {
      const int N = s.B * Tn, d = s.d;
      linear(s.qkv.data(), 3 * d, norm(xs, ln, N), s.W(sa.in_w), s.W(sa.in_b), N, d, 3 * d, Epilogue::kStore);
      const float* q = s.qkv.data();
      linear(xs, attend(q, 3 * d, q + d, 3 * d, q + 2 * d, 3 * d, Tn, Tn), sa.out_proj, N, Epilogue::kAdd);
    }
    // x[B*N, d] += linear2(gelu(linear1(norm(x)))).
    void feed_forward(float* xs, const LayerNormM<float>& ln, const Lin& l1, const Lin& l2, int N) {
      linear(s.hid.data(), norm(xs, ln, N), l1, N, Epilogue::kGelu);
      linear(xs, s.hid.data(), l2, N, Epilogue::kAdd);
    }
    void encoder_layers(const EncoderM<float>& e, float* xs, int Tn) {
      for (const auto& l : e.layers) {
        self_attention(xs, l.norm1, l.self_attn, Tn);
        feed_forward(xs, l.norm2, l.linear1, l.linear2, s.B * Tn);
      }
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
    for (int b = 0; b < B; ++b)
      std::memcpy(dst + (size_t(b) * T + t) * d, src + size_t(b) * n * d, size_t(n) * d * sizeof(float));
  }
};

bool InferSession::supports(const ModelConfig& cfg, int B) {
  // Beyond a few rows per product the GEMM's packing pays for itself.
  return cfg.kind == "lpg" && B >= 1 && B <= 2;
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
    m.linear(s.lang_lpg.data(), in.lang, s.lpg.language_emb, s.B, Epilogue::kStore);
    m.obs_tokens(s.lpg.obs, in, s.obs_lpg.data());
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
      s.put_tokens(s.x.data(), Tt, 1, s.lang_lpg.data(), 1);
      s.put_tokens(s.x.data(), Tt, 2, s.obs_lpg.data(), s.no_lpg);
    }
    m.linear(&s.x[size_t(Tt - 1) * d], z_t, s.lpg.z_up, s.B, Epilogue::kStore, Tt * d);
    m.encoder_layers(s.lpg.denoiser, s.x.data(), Tt);
    // only the last token of each sample is read out
    for (int b = 0; b < s.B; ++b)
      layernorm_forward(&m.sc.a[size_t(b) * d], &m.sc.mean[b], &m.sc.rstd[b], &s.x[(size_t(b) * Tt + Tt - 1) * d],
                        s.W(s.lpg.denoiser.ln.w), s.W(s.lpg.denoiser.ln.b), 1, d);
    m.linear(eps, m.sc.a.data(), s.lpg.z_down, s.B, Epilogue::kStore);
  });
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
      const auto [q0, q1] = m.cols(d);
      linear_rows_forward(s.qkv.data(), d, m.norm(s.xd.data(), l.norm2, N), Wi, bi, N, d, q0, q1, Epilogue::kStore);
      const auto [k0, k1] = m.cols(2 * d);
      linear_rows_forward(s.kv.data(), 2 * d, s.mem.data(), Wi + size_t(d) * d, bi + d, s.B * Tc, d, k0, k1,
                          Epilogue::kStore);
      s.team.barrier();
      m.linear(s.xd.data(), m.attend(s.qkv.data(), d, s.kv.data(), 2 * d, s.kv.data() + d, 2 * d, h, Tc), ca.out_proj,
               N, Epilogue::kAdd);
      m.feed_forward(s.xd.data(), l.norm3, l.linear1, l.linear2, N);
    }
    m.linear(actions, m.norm(s.xd.data(), a.decoder.ln, N), a.action_head, N, Epilogue::kStore);
  });
}

}  // namespace rold::trainer
