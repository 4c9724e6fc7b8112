#include "rold/trainer/models.h"

#include "nets.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>

#include <nlohmann/json.hpp>

#include "rold/trainer/diffusion.h"

namespace rold::trainer {

namespace {
template <class T>
void fill_pe(ParamStore<T>& ps, typename ParamStore<T>::Id id, int P, int d) {
  position_embedding(ps.value(id), P, d);
}

// A denoiser's output for B rows of n values at x_t, row b at timestep t[b], becomes epsilon.
template <class T>
void to_epsilon_rows(const ModelConfig& cfg, int B, int n, const T* x_t, const T* t, T* out) {
  if (cfg.prediction == Prediction::kEpsilon) return;
  static const NoiseSchedule sched = NoiseSchedule::linear();
  for (int b = 0; b < B; ++b)
    to_epsilon(cfg.prediction, sched.alpha_bar_at(double(t[b])), x_t + size_t(b) * n, out + size_t(b) * n,
               size_t(n));
}

}  // namespace

// ---- observation tokens ----------------------------------------------------------------------
template <class T>
void ObsM<T>::declare(ParamStore<T>& ps, const std::string& prefix, const ModelConfig& cfg, bool trainable) {
  n_img = cfg.n_img;
  S = cfg.S;
  d = cfg.d;
  img_emb.declare(ps, prefix + "img_emb", cfg.F, cfg.d, trainable);
  if (S > 0) low_dim_emb.declare(ps, prefix + "low_dim_emb", S, cfg.d, trainable);
}

template <class T>
T* ObsM<T>::forward(Ctx<T>& c, const Inputs<T>& in) {
  B = in.B;
  img_tok = img_emb.forward(c, in.img, B * n_img);  // [B, n_img, d]
  if (S == 0) return img_tok;
  low_tok = low_dim_emb.forward(c, in.state, B);  // [B, d]
  const std::array<Seg<T>, 2> segs{Seg<T>{img_tok, nullptr, n_img, false}, Seg<T>{low_tok, nullptr, 1, false}};
  T* out = c.arena->alloc(size_t(B) * (n_img + 1) * d);
  cat_tokens<T>(out, segs, B, d);
  return out;
}

template <class T>
void ObsM<T>::backward(Ctx<T>& c, const T* dobs) {
  if (S == 0) {
    img_emb.backward(c, nullptr, dobs);
    return;
  }
  T* dimg = c.arena->alloc_zero(size_t(B) * n_img * d);
  T* dlow = c.arena->alloc_zero(size_t(B) * d);
  const std::array<Seg<T>, 2> segs{Seg<T>{img_tok, dimg, n_img, false}, Seg<T>{low_tok, dlow, 1, false}};
  cat_tokens_backward<T>(segs, dobs, B, d);
  img_emb.backward(c, nullptr, dimg);
  low_dim_emb.backward(c, nullptr, dlow);
}

// ---- ATA --------------------------------------------------------------------------------------
template <class T>
void AtaNet<T>::declare(ParamStore<T>& ps, const ModelConfig& config, const std::string& pfx, bool trainable) {
  cfg = config;
  prefix = pfx;
  const int d = cfg.d;
  action_emb.declare(ps, pfx + "action_emb", cfg.A, d, trainable);
  cls = ps.declare(pfx + "cls", {1, d}, trainable);
  z_encoder.declare(ps, pfx + "z_encoder", d, cfg.heads, cfg.enc_layers, trainable);
  const bool vq = cfg.kind == ModelKind::kLisa;
  z_down.declare(ps, pfx + "z_down", d, vq ? cfg.dz : 2 * cfg.dz, trainable);  // lisa: z_e, no log-variance
  z_up.declare(ps, pfx + "z_up", cfg.dz, d, trainable);
  conditioner.declare(ps, pfx + "conditioner", d, cfg.heads, cfg.cond_layers, trainable);
  decoder.declare(ps, pfx + "decoder", d, cfg.heads, cfg.dec_layers, trainable);
  action_head.declare(ps, pfx + "action_head", d, cfg.A, trainable);
  if (!cfg.obs_agnostic) obs.declare(ps, pfx, cfg, trainable);
  if (cfg.task_aware) language_emb.declare(ps, pfx + "language_emb", cfg.T, d, trainable);
  pe = ps.declare(pfx + "pe", {1, 2 * cfg.h, d}, /*trainable=*/false);
  if (vq) {
    codebook = ps.declare(pfx + "codebook.weight", {cfg.codebook, cfg.dz}, trainable);
    code_head.declare(ps, pfx + "code_head", d, cfg.codebook, trainable);
  }
}

template <class T>
void AtaNet<T>::fill_buffers(ParamStore<T>& ps) const {
  fill_pe(ps, pe, 2 * cfg.h, cfg.d);
}

template <class T>
void AtaNet<T>::condition_forward(Ctx<T>& c, const Inputs<T>& in) {
  B = in.B;
  obs_tok = cfg.obs_agnostic ? nullptr : obs.forward(c, in);
  lang_tok = cfg.task_aware ? language_emb.forward(c, in.lang, B) : nullptr;
}

template <class T>
void AtaNet<T>::encode_forward(Ctx<T>& c, const Inputs<T>& in) {
  const int d = cfg.d, h = cfg.h, dz = cfg.dz, no = cfg.n_obs();
  T* act = action_emb.forward(c, in.actions, B * h);  // [B, h, d]
  const T* pe_v = c.ps->value(pe);
  for (int b = 0; b < B; ++b) add_inplace(act + size_t(b) * h * d, pe_v, size_t(h) * d);
  const std::array<Seg<T>, 3> segs{Seg<T>{c.ps->value(cls), nullptr, 1, true}, Seg<T>{act, nullptr, h, false},
                                   Seg<T>{obs_tok, nullptr, no, false}};
  const std::span<const Seg<T>> sp(segs.data(), no > 0 ? 3 : 2);
  const int Te = total_tokens(sp);
  T* x = c.arena->alloc(size_t(B) * Te * d);  // [B, Te, d]
  cat_tokens(x, sp, B, d);
  T* y = z_encoder.forward(c, x, B, Te);
  T* first = c.arena->alloc(size_t(B) * d);  // [B, d] output at the cls position
  for (int b = 0; b < B; ++b) std::memcpy(first + size_t(b) * d, y + size_t(b) * Te * d, d * sizeof(T));
  T* ml = z_down.forward(c, first, B);  // [B, 2dz]; lisa: z_e [B, dz]
  if (cfg.kind == ModelKind::kLisa) {
    mean = ml;
    logvar = logvar_raw = nullptr;
    return;
  }
  mean = c.arena->alloc(size_t(B) * dz);
  logvar = c.arena->alloc(size_t(B) * dz);
  logvar_raw = c.arena->alloc(size_t(B) * dz);
  for (int b = 0; b < B; ++b)
    for (int j = 0; j < dz; ++j) {
      mean[size_t(b) * dz + j] = ml[size_t(b) * 2 * dz + j];
      const T lv = ml[size_t(b) * 2 * dz + dz + j];
      logvar_raw[size_t(b) * dz + j] = lv;
      logvar[size_t(b) * dz + j] = std::clamp(lv, T(-30), T(20));
    }
}

template <class T>
T* AtaNet<T>::decode_forward(Ctx<T>& c, const T* z_in) {
  const int d = cfg.d, h = cfg.h, no = cfg.n_obs();
  z = const_cast<T*>(z_in);
  T* zt = z_up.forward(c, z_in, B);  // [B, d]
  std::array<Seg<T>, 3> segs{};
  int ns = 0;
  if (lang_tok) segs[ns++] = Seg<T>{lang_tok, nullptr, 1, false};
  if (no > 0) segs[ns++] = Seg<T>{obs_tok, nullptr, no, false};
  segs[ns++] = Seg<T>{zt, nullptr, 1, false};
  const std::span<const Seg<T>> sp(segs.data(), ns);
  const int Tc = total_tokens(sp);
  T* x = c.arena->alloc(size_t(B) * Tc * d);
  cat_tokens(x, sp, B, d);
  T* mem = conditioner.forward(c, x, B, Tc);  // [B, Tc, d]
  T* q = c.arena->alloc(size_t(B) * h * d);   // queries pe[0:h] for every sample
  for (int b = 0; b < B; ++b) std::memcpy(q + size_t(b) * h * d, c.ps->value(pe), size_t(h) * d * sizeof(T));
  T* y = decoder.forward(c, q, mem, B, h, Tc);
  pred = action_head.forward(c, y, B * h);  // [B, h, A]
  return pred;
}

template <class T>
T* AtaNet<T>::decode_backward(Ctx<T>& c, const T* dpred, T* dobs, T* dlang) {
  const int d = cfg.d, h = cfg.h, dz = cfg.dz, no = cfg.n_obs();
  T* dy = c.arena->alloc_zero(size_t(B) * h * d);
  action_head.backward(c, dy, dpred);
  const int Tc = (lang_tok ? 1 : 0) + no + 1;
  T* dmem = c.arena->alloc_zero(size_t(B) * Tc * d);
  decoder.backward(c, nullptr, dmem, dy);
  T* dx = c.arena->alloc_zero(size_t(B) * Tc * d);
  conditioner.backward(c, dx, dmem);
  T* dzt = c.arena->alloc_zero(size_t(B) * d);
  std::array<Seg<T>, 3> segs{};
  int ns = 0;
  if (lang_tok) segs[ns++] = Seg<T>{lang_tok, dlang, 1, false};
  if (no > 0) segs[ns++] = Seg<T>{obs_tok, dobs, no, false};
  segs[ns++] = Seg<T>{nullptr, dzt, 1, false};
  cat_tokens_backward<T>(std::span<const Seg<T>>(segs.data(), ns), dx, B, d);
  T* dzs = c.arena->alloc_zero(size_t(B) * dz);
  z_up.backward(c, dzs, dzt);
  return dzs;
}

template <class T>
void AtaNet<T>::encode_backward(Ctx<T>& c, const T* dml, T* dobs) {
  const int d = cfg.d, h = cfg.h, no = cfg.n_obs();
  T* dfirst = c.arena->alloc_zero(size_t(B) * d);
  z_down.backward(c, dfirst, dml);
  const int Te = 1 + h + no;
  T* dyenc = c.arena->alloc_zero(size_t(B) * Te * d);
  for (int b = 0; b < B; ++b) std::memcpy(dyenc + size_t(b) * Te * d, dfirst + size_t(b) * d, d * sizeof(T));
  T* dxenc = c.arena->alloc_zero(size_t(B) * Te * d);
  z_encoder.backward(c, dxenc, dyenc);
  T* dact = c.arena->alloc_zero(size_t(B) * h * d);
  const std::array<Seg<T>, 3> segs{Seg<T>{nullptr, c.ps->grad(cls), 1, true}, Seg<T>{nullptr, dact, h, false},
                                   Seg<T>{nullptr, dobs, no, false}};
  cat_tokens_backward<T>(std::span<const Seg<T>>(segs.data(), no > 0 ? 3 : 2), dxenc, B, d);
  action_emb.backward(c, nullptr, dact);
}

template <class T>
double AtaNet<T>::loss(Ctx<T>& c, const Inputs<T>& in, const T* noise, bool backward, double* mse_out, double* kl_out) {
  const int d = cfg.d, h = cfg.h, dz = cfg.dz, A = cfg.A, no = cfg.n_obs();
  condition_forward(c, in);
  encode_forward(c, in);
  T* zs = c.arena->alloc(size_t(B) * dz);
  for (size_t i = 0; i < size_t(B) * dz; ++i)
    zs[i] = c.training ? mean[i] + std::exp(logvar[i] / T(2)) * noise[i] : mean[i];
  decode_forward(c, zs);
  const size_t na = size_t(B) * h * A;
  T* dpred = backward ? c.arena->alloc_zero(na) : nullptr;
  const double mse = mse_loss(pred, in.actions, in.mask, na, dpred, 1.0, in.mask_all);
  T* dmean = backward ? c.arena->alloc_zero(size_t(B) * dz) : nullptr;
  T* dlogvar = backward ? c.arena->alloc_zero(size_t(B) * dz) : nullptr;
  const double kl = kl_loss(mean, logvar, B, dz, dmean, dlogvar, cfg.kl_weight, in.B_all);
  if (mse_out) *mse_out = mse;
  if (kl_out) *kl_out = kl;
  if (!backward) return mse + cfg.kl_weight * kl;

  T* dobs = no > 0 ? c.arena->alloc_zero(size_t(B) * no * d) : nullptr;
  T* dlang = lang_tok ? c.arena->alloc_zero(size_t(B) * d) : nullptr;
  const T* dzs = decode_backward(c, dpred, dobs, dlang);
  // reparameterization and clamp
  T* dml = c.arena->alloc_zero(size_t(B) * 2 * dz);
  for (int b = 0; b < B; ++b)
    for (int j = 0; j < dz; ++j) {
      const size_t i = size_t(b) * dz + j;
      T gm = dmean[i] + dzs[i];
      T gl = dlogvar[i];
      if (c.training) gl += dzs[i] * noise[i] * T(0.5) * std::exp(logvar[i] / T(2));
      const T raw = logvar_raw[i];
      if (raw < T(-30) || raw > T(20)) gl = 0;
      dml[size_t(b) * 2 * dz + j] = gm;
      dml[size_t(b) * 2 * dz + dz + j] = gl;
    }
  encode_backward(c, dml, dobs);
  if (no > 0) obs.backward(c, dobs);
  if (lang_tok) language_emb.backward(c, nullptr, dlang);
  return mse + cfg.kl_weight * kl;
}

// ---- lisa: the VQ bottleneck and the code predictor ------------------------------------------
template <class T>
T* AtaNet<T>::code_forward(Ctx<T>& c) {
  const int d = cfg.d, no = cfg.n_obs();
  std::array<Seg<T>, 2> segs{};
  int ns = 0;
  if (lang_tok) segs[ns++] = Seg<T>{lang_tok, nullptr, 1, false};
  if (no > 0) segs[ns++] = Seg<T>{obs_tok, nullptr, no, false};
  const std::span<const Seg<T>> sp(segs.data(), ns);
  Tp = total_tokens(sp);
  T* x = c.arena->alloc(size_t(B) * Tp * d);
  cat_tokens(x, sp, B, d);
  code_conditioner = conditioner;  // the same weights, caches of their own (no allocation once sized)
  const T* y = code_conditioner.forward(c, x, B, Tp);  // [B, Tp, d]
  T* pooled = c.arena->alloc_zero(size_t(B) * d);
  for (int b = 0; b < B; ++b)
    for (int t = 0; t < Tp; ++t)
      for (int j = 0; j < d; ++j) pooled[size_t(b) * d + j] += y[(size_t(b) * Tp + t) * d + j] / T(Tp);
  logits = code_head.forward(c, pooled, B);  // [B, K]
  return logits;
}

template <class T>
void AtaNet<T>::code_backward(Ctx<T>& c, const T* dlogits, T* dobs, T* dlang) {
  const int d = cfg.d, no = cfg.n_obs();
  T* dpooled = c.arena->alloc_zero(size_t(B) * d);
  code_head.backward(c, dpooled, dlogits);
  T* dy = c.arena->alloc(size_t(B) * Tp * d);
  for (int b = 0; b < B; ++b)
    for (int t = 0; t < Tp; ++t)
      for (int j = 0; j < d; ++j) dy[(size_t(b) * Tp + t) * d + j] = dpooled[size_t(b) * d + j] / T(Tp);
  T* dx = c.arena->alloc_zero(size_t(B) * Tp * d);
  code_conditioner.backward(c, dx, dy);
  std::array<Seg<T>, 2> segs{};
  int ns = 0;
  if (lang_tok) segs[ns++] = Seg<T>{lang_tok, dlang, 1, false};
  if (no > 0) segs[ns++] = Seg<T>{obs_tok, dobs, no, false};
  cat_tokens_backward<T>(std::span<const Seg<T>>(segs.data(), ns), dx, B, d);
}

template <class T>
double AtaNet<T>::vq_loss(Ctx<T>& c, const Inputs<T>& in, bool backward, LisaTerms* terms) {
  const int d = cfg.d, h = cfg.h, dz = cfg.dz, A = cfg.A, K = cfg.codebook, no = cfg.n_obs();
  condition_forward(c, in);  // sets B
  encode_forward(c, in);     // mean = z_e [B, dz]
  const size_t nz = size_t(B) * dz;
  const T* cb = c.ps->value(codebook);
  auto chosen_rows = [&](T* out) {  // [B, dz]: the codebook rows of sg_codes
    for (int b = 0; b < B; ++b) std::memcpy(out + size_t(b) * dz, cb + size_t(sg_codes[b]) * dz, dz * sizeof(T));
  };
  codes.resize(B);
  vq_nearest(codes.data(), mean, cb, B, K, dz);
  if (!hold || sg_codes.size() != size_t(B)) {  // the stop-gradient values of this pass
    sg_codes = codes;
    sg_ze.assign(mean, mean + nz);
    sg_e.resize(nz);
    chosen_rows(sg_e.data());
  }
  // The chosen rows e [B, dz] and the decoder's input z_e + sg[e - z_e] (= e; straight-through).
  T* e = c.arena->alloc(nz);
  T* zq = c.arena->alloc(nz);
  chosen_rows(e);
  for (size_t i = 0; i < nz; ++i) zq[i] = mean[i] + (sg_e[i] - sg_ze[i]);
  decode_forward(c, zq);
  const size_t na = size_t(B) * h * A;
  T* dpred = backward ? c.arena->alloc_zero(na) : nullptr;
  const double mse = mse_loss(pred, in.actions, in.mask, na, dpred, 1.0, in.mask_all);
  // Per latent value of the whole batch, as the KL is per row of it.
  const double count = double(in.B_all > 0 ? in.B_all : B) * dz;
  T* de = backward ? c.arena->alloc_zero(nz) : nullptr;
  T* dze = backward ? c.arena->alloc_zero(nz) : nullptr;
  const double codebook_term = mse_loss(e, sg_ze.data(), static_cast<const T*>(nullptr), nz, de, 1.0, count);
  const double commit = mse_loss(mean, sg_e.data(), static_cast<const T*>(nullptr), nz, dze, cfg.commitment, count);
  code_forward(c);
  T* dlogits = backward ? c.arena->alloc_zero(size_t(B) * K) : nullptr;
  int hits = 0;
  const double ce = cross_entropy_loss(logits, sg_codes.data(), B, K, dlogits, cfg.code_weight, in.B_all, &hits);
  const double loss = mse + codebook_term + cfg.commitment * commit + cfg.code_weight * ce;
  if (terms) {
    terms->mse = mse;
    terms->vq = codebook_term;
    terms->ce = ce;
    terms->accuracy = double(hits) / (in.B_all > 0 ? in.B_all : B);
    if (terms->codes) std::copy(codes.begin(), codes.end(), terms->codes);
  }
  if (!backward) return loss;

  T* dobs = no > 0 ? c.arena->alloc_zero(size_t(B) * no * d) : nullptr;
  T* dlang = lang_tok ? c.arena->alloc_zero(size_t(B) * d) : nullptr;
  code_backward(c, dlogits, dobs, dlang);
  add_inplace(dze, decode_backward(c, dpred, dobs, dlang), nz);  // straight-through
  T* gcb = c.ps->grad(codebook);
  for (int b = 0; b < B; ++b) add_inplace(gcb + size_t(sg_codes[b]) * dz, de + size_t(b) * dz, dz);
  encode_backward(c, dze, dobs);
  if (no > 0) obs.backward(c, dobs);
  if (lang_tok) language_emb.backward(c, nullptr, dlang);
  return loss;
}

// ---- the denoisers' trunk ------------------------------------------------------------------------
template <class T>
void DenoiserNet<T>::declare_conditioning(ParamStore<T>& ps) {
  language_emb.declare(ps, "language_emb", cfg.T, cfg.d, true);
  ModelConfig oc = cfg;
  oc.obs_agnostic = false;
  obs.declare(ps, "", oc, true);
  pe = ps.declare("pe", {1, 2 * cfg.h, cfg.d}, false);
}

template <class T>
void DenoiserNet<T>::fill_buffers(ParamStore<T>& ps) const {
  fill_pe(ps, pe, 2 * cfg.h, cfg.d);
}

template <class T>
std::array<T*, 3> DenoiserNet<T>::condition(Ctx<T>& c, const Inputs<T>& in, const T* t) {
  const int d = cfg.d;
  B = in.B;
  T* temb = c.arena->alloc(size_t(B) * d);  // [B, d]
  for (int b = 0; b < B; ++b) timestep_embedding(temb + size_t(b) * d, double(t[b]), d);
  T* lang = language_emb.forward(c, in.lang, B);
  return {temb, lang, obs.forward(c, in)};
}

template <class T>
T* DenoiserNet<T>::denoise(Ctx<T>& c, const std::array<T*, 3>& cond, T* query, int K) {
  const int d = cfg.d, no = n_obs();
  const std::array<Seg<T>, 4> segs{Seg<T>{cond[0], nullptr, 1, false}, Seg<T>{cond[1], nullptr, 1, false},
                                   Seg<T>{cond[2], nullptr, no, false}, Seg<T>{query, nullptr, K, false}};
  Tt = total_tokens<T>(segs);
  T* x = c.arena->alloc(size_t(B) * Tt * d);
  cat_tokens<T>(x, segs, B, d);
  out_full = denoiser.forward(c, x, B, Tt);
  T* last = c.arena->alloc(size_t(B) * K * d);
  for (int b = 0; b < B; ++b)
    std::memcpy(last + size_t(b) * K * d, out_full + (size_t(b) * Tt + Tt - K) * d, size_t(K) * d * sizeof(T));
  return last;
}

template <class T>
T* DenoiserNet<T>::denoise_backward(Ctx<T>& c, const T* dlast, int K) {
  const int d = cfg.d, no = n_obs();
  T* dy = c.arena->alloc_zero(size_t(B) * Tt * d);
  for (int b = 0; b < B; ++b)
    std::memcpy(dy + (size_t(b) * Tt + Tt - K) * d, dlast + size_t(b) * K * d, size_t(K) * d * sizeof(T));
  T* dx = c.arena->alloc_zero(size_t(B) * Tt * d);
  denoiser.backward(c, dx, dy);
  T* dlang = c.arena->alloc_zero(size_t(B) * d);
  T* dobs = c.arena->alloc_zero(size_t(B) * no * d);
  T* dquery = c.arena->alloc_zero(size_t(B) * K * d);
  const std::array<Seg<T>, 4> segs{Seg<T>{nullptr, nullptr, 1, false}, Seg<T>{nullptr, dlang, 1, false},
                                   Seg<T>{nullptr, dobs, no, false}, Seg<T>{nullptr, dquery, K, false}};
  cat_tokens_backward<T>(segs, dx, B, d);
  obs.backward(c, dobs);
  language_emb.backward(c, nullptr, dlang);
  return dquery;
}

// ---- LPG ------------------------------------------------------------------------------------
template <class T>
void LpgNet<T>::declare(ParamStore<T>& ps, const ModelConfig& config) {
  this->cfg = config;
  const int d = config.d;
  z_up.declare(ps, "z_up", config.dz, d, true);
  this->denoiser.declare(ps, "denoiser", d, config.heads, config.den_layers, true);
  z_down.declare(ps, "z_down", d, config.dz, true);
  this->declare_conditioning(ps);
}

template <class T>
T* LpgNet<T>::forward(Ctx<T>& c, const Inputs<T>& in, const T* z_t, const T* t) {
  const std::array<T*, 3> cond = this->condition(c, in, t);
  T* zt = z_up.forward(c, z_t, in.B);
  return z_down.forward(c, this->denoise(c, cond, zt, 1), in.B);  // [B, dz]
}

template <class T>
void LpgNet<T>::backward(Ctx<T>& c, const T* deps) {
  T* dlast = c.arena->alloc_zero(size_t(this->B) * this->cfg.d);
  z_down.backward(c, dlast, deps);
  z_up.backward(c, nullptr, this->denoise_backward(c, dlast, 1));
}

// ---- dp ---------------------------------------------------------------------------------------
template <class T>
void DpNet<T>::declare(ParamStore<T>& ps, const ModelConfig& config) {
  this->cfg = config;
  const int d = config.d;
  action_emb.declare(ps, "action_emb", config.A, d, true);
  this->denoiser.declare(ps, "denoiser", d, config.heads, config.den_layers, true);
  action_head.declare(ps, "action_head", d, config.A, true);
  this->declare_conditioning(ps);
}

template <class T>
T* DpNet<T>::forward(Ctx<T>& c, const Inputs<T>& in, const T* x_t, const T* t) {
  const int d = this->cfg.d, h = this->cfg.h, B = in.B;
  const std::array<T*, 3> cond = this->condition(c, in, t);
  T* act = action_emb.forward(c, x_t, B * h);
  const T* pe_v = c.ps->value(this->pe);
  for (int b = 0; b < B; ++b) add_inplace(act + size_t(b) * h * d, pe_v, size_t(h) * d);
  return action_head.forward(c, this->denoise(c, cond, act, h), B * h);  // [B, h, A]
}

template <class T>
void DpNet<T>::backward(Ctx<T>& c, const T* deps) {
  const int h = this->cfg.h;
  T* dlast = c.arena->alloc_zero(size_t(this->B) * h * this->cfg.d);
  action_head.backward(c, dlast, deps);
  action_emb.backward(c, nullptr, this->denoise_backward(c, dlast, h));
}

// ---- Model -------------------------------------------------------------------------------------
template <class T>
Model<T>::Model(const ModelConfig& cfg) : cfg_(cfg), nets_(std::make_unique<Nets<T>>()) {}

template <class T>
Model<T>::~Model() = default;

template <class T>
AtaNet<T>& Model<T>::ata() {
  return nets_->ata;
}
template <class T>
LpgNet<T>& Model<T>::lpg() {
  return nets_->lpg;
}
template <class T>
DpNet<T>& Model<T>::dp() {
  return nets_->dp;
}

template <class T>
Result<std::unique_ptr<Model<T>>> Model<T>::create(const ModelConfig& cfg, uint64_t seed) {
  ROLD_RETURN_IF_ERROR(cfg.validate());
  std::unique_ptr<Model<T>> m(new Model<T>(cfg));
  if (is_autoencoder(cfg.kind) || cfg.kind == ModelKind::kLisa) {
    m->nets_->ata.declare(m->ps_, cfg, "", true);
  } else if (is_lpg(cfg.kind)) {
    m->nets_->lpg.declare(m->ps_, cfg);
    m->nets_->ata.declare(m->ps_, cfg, "autoencoder.", false);
  } else {
    m->nets_->dp.declare(m->ps_, cfg);
  }
  m->ps_.finalize();
  Rng rng(seed);
  init_parameters(m->ps_, rng);
  if (cfg.kind != ModelKind::kDp) m->nets_->ata.fill_buffers(m->ps_);
  if (is_lpg(cfg.kind)) m->nets_->lpg.fill_buffers(m->ps_);
  if (cfg.kind == ModelKind::kDp) m->nets_->dp.fill_buffers(m->ps_);
  return m;
}

template <class T>
Ctx<T> Model<T>::ctx(bool training, Rng* rng, const Inputs<T>& in) {
  Ctx<T> c;
  c.ps = &ps_;
  c.arena = &arena_;
  c.training = training;
  c.dropout = cfg_.dropout;
  c.rng = rng;
  if (in.B_all > 0) {
    c.row0 = in.row0;
    c.rows = in.B;
  }
  return c;
}

template <class T>
void Model<T>::ata_encode(const Inputs<T>& in, T* mean, T* logvar) {
  arena_.reset();
  Ctx<T> c = ctx(false, nullptr);
  nets_->ata.condition_forward(c, in);
  nets_->ata.encode_forward(c, in);
  const size_t n = size_t(in.B) * cfg_.dz;
  assert(!logvar || nets_->ata.logvar);  // lisa has none
  if (mean) std::memcpy(mean, nets_->ata.mean, n * sizeof(T));
  if (logvar) std::memcpy(logvar, nets_->ata.logvar, n * sizeof(T));
}

template <class T>
void Model<T>::ata_decode(const Inputs<T>& in, const T* z, T* actions) {
  arena_.reset();
  Ctx<T> c = ctx(false, nullptr);
  nets_->ata.condition_forward(c, in);
  const T* p = nets_->ata.decode_forward(c, z);
  std::memcpy(actions, p, size_t(in.B) * cfg_.h * cfg_.A * sizeof(T));
}

template <class T>
double Model<T>::ata_loss(const Inputs<T>& in, const T* noise, bool training, bool backward, Rng* rng, double* mse,
                          double* kl) {
  arena_.reset();
  Ctx<T> c = ctx(training, rng, in);
  return nets_->ata.loss(c, in, noise, backward, mse, kl);
}

template <class T>
double Model<T>::lisa_loss(const Inputs<T>& in, bool training, bool backward, Rng* rng, LisaTerms* terms) {
  assert(cfg_.kind == ModelKind::kLisa);
  arena_.reset();
  Ctx<T> c = ctx(training, rng, in);
  return nets_->ata.vq_loss(c, in, backward, terms);
}

template <class T>
void Model<T>::lisa_latent(const Inputs<T>& in, int* codes, T* z) {
  assert(cfg_.kind == ModelKind::kLisa);
  arena_.reset();
  Ctx<T> c = ctx(false, nullptr);
  AtaNet<T>& a = nets_->ata;
  a.condition_forward(c, in);
  const T* logits = a.code_forward(c);
  const int K = cfg_.codebook, dz = cfg_.dz;
  for (int b = 0; b < in.B; ++b) {
    const T* l = logits + size_t(b) * K;
    codes[b] = int(std::max_element(l, l + K) - l);  // the lower index on ties
    std::memcpy(z + size_t(b) * dz, ps_.value(a.codebook) + size_t(codes[b]) * dz, dz * sizeof(T));
  }
}

template <class T>
void Model<T>::hold_stop_gradients(bool hold) {
  nets_->ata.hold = hold;
}

template <class T>
void Model<T>::lpg_epsilon(const Inputs<T>& in, const T* z_t, const T* t, T* eps) {
  arena_.reset();
  Ctx<T> c = ctx(false, nullptr);
  if (cfg_.kind == ModelKind::kLpgRegress) {  // the regressor sees no latent and no timestep
    T* zero = arena_.alloc_zero(size_t(in.B) * cfg_.dz);
    T* t0 = arena_.alloc_zero(size_t(in.B));
    z_t = zero;
    t = t0;
  }
  const T* e = nets_->lpg.forward(c, in, z_t, t);
  std::memcpy(eps, e, size_t(in.B) * cfg_.dz * sizeof(T));
  if (cfg_.kind == ModelKind::kLpg) to_epsilon_rows(cfg_, in.B, cfg_.dz, z_t, t, eps);
}

template <class T>
double Model<T>::lpg_loss(const Inputs<T>& in, const T* z, const T* t, const T* eps, bool training, bool backward,
                          Rng* rng) {
  arena_.reset();
  Ctx<T> c = ctx(training, rng, in);
  const int dz = cfg_.dz;
  const size_t n = size_t(in.B) * dz;
  T* zt = arena_.alloc(n);
  T* tt = arena_.alloc(in.B);
  const bool regress = cfg_.kind == ModelKind::kLpgRegress;
  const double scale = cfg_.latent_scale;
  static const NoiseSchedule sched = NoiseSchedule::linear();
  T* target = regress || cfg_.prediction == Prediction::kEpsilon ? nullptr : arena_.alloc(n);
  for (int b = 0; b < in.B; ++b) {
    const int ti = regress ? 0 : std::clamp(int(t[b]), 0, sched.num_steps() - 1);
    tt[b] = regress ? T(0) : t[b];
    const double ab = sched.alpha_bar(ti);
    for (int j = 0; j < dz; ++j) {
      const size_t i = size_t(b) * dz + j;
      zt[i] = regress ? T(0) : T(std::sqrt(ab) * scale * z[i] + std::sqrt(1 - ab) * eps[i]);
    }
    if (target) {  // x0 = scale * z
      T* x0 = target + size_t(b) * dz;
      for (int j = 0; j < dz; ++j) x0[j] = T(scale * z[size_t(b) * dz + j]);
      prediction_target(cfg_.prediction, ab, x0, eps + size_t(b) * dz, x0, size_t(dz));
    }
  }
  const T* pred = nets_->lpg.forward(c, in, zt, tt);
  T* dpred = backward ? arena_.alloc_zero(n) : nullptr;
  const double l = mse_loss(pred, regress ? z : target ? target : eps, static_cast<const T*>(nullptr), n, dpred, 1.0,
                            double(in.B_all) * dz);
  if (backward) nets_->lpg.backward(c, dpred);
  return l;
}

template <class T>
void Model<T>::lpg_encode(const Inputs<T>& in, T* mean) {
  ata_encode(in, mean, nullptr);
}

template <class T>
void Model<T>::lpg_decode(const Inputs<T>& in, const T* z, T* actions) {
  ata_decode(in, z, actions);
}

template <class T>
void Model<T>::dp_epsilon(const Inputs<T>& in, const T* x_t, const T* t, T* eps) {
  arena_.reset();
  Ctx<T> c = ctx(false, nullptr);
  const T* e = nets_->dp.forward(c, in, x_t, t);
  std::memcpy(eps, e, size_t(in.B) * cfg_.h * cfg_.A * sizeof(T));
  to_epsilon_rows(cfg_, in.B, cfg_.h * cfg_.A, x_t, t, eps);
}

template <class T>
double Model<T>::dp_loss(const Inputs<T>& in, const T* x0, const T* t, const T* eps, bool training, bool backward,
                         Rng* rng) {
  arena_.reset();
  Ctx<T> c = ctx(training, rng, in);
  const int ha = cfg_.h * cfg_.A;
  const size_t n = size_t(in.B) * ha;
  static const NoiseSchedule sched = NoiseSchedule::linear();
  T* xt = arena_.alloc(n);
  T* target = cfg_.prediction == Prediction::kEpsilon ? nullptr : arena_.alloc(n);
  for (int b = 0; b < in.B; ++b) {
    const double ab = sched.alpha_bar(std::clamp(int(t[b]), 0, sched.num_steps() - 1));
    for (int j = 0; j < ha; ++j) {
      const size_t i = size_t(b) * ha + j;
      xt[i] = T(std::sqrt(ab) * x0[i] + std::sqrt(1 - ab) * eps[i]);
    }
    if (target) {
      const size_t o = size_t(b) * ha;
      prediction_target(cfg_.prediction, ab, x0 + o, eps + o, target + o, size_t(ha));
    }
  }
  const T* pred = nets_->dp.forward(c, in, xt, t);
  T* dpred = backward ? arena_.alloc_zero(n) : nullptr;
  const double l = mse_loss(pred, target ? target : eps, in.mask, n, dpred, 1.0, in.mask_all);
  if (backward) nets_->dp.backward(c, dpred);
  return l;
}

template <class T>
Inputs<T> slice_rows(const Inputs<T>& in, const ModelConfig& cfg, int b0, int b1) {
  assert(in.B_all == 0 && 0 <= b0 && b0 <= b1 && b1 <= in.B);
  Inputs<T> s = in;
  const size_t ha = size_t(cfg.h) * cfg.A;
  auto rows = [b0](const T* p, size_t per) { return p ? p + size_t(b0) * per : nullptr; };
  s.B = b1 - b0;
  s.actions = rows(in.actions, ha);
  s.mask = rows(in.mask, ha);
  s.img = rows(in.img, size_t(cfg.n_img) * cfg.F);
  s.state = rows(in.state, size_t(cfg.S));
  s.lang = rows(in.lang, size_t(cfg.T));
  s.row0 = b0;
  s.B_all = in.B;
  s.mask_all = double(in.B) * ha;
  if (in.mask) {
    s.mask_all = 0;
    for (size_t i = 0; i < size_t(in.B) * ha; ++i) s.mask_all += double(in.mask[i]);
  }
  return s;
}

template Inputs<float> slice_rows(const Inputs<float>&, const ModelConfig&, int, int);
template Inputs<double> slice_rows(const Inputs<double>&, const ModelConfig&, int, int);
template struct ObsM<float>;
template struct ObsM<double>;
template struct AtaNet<float>;
template struct AtaNet<double>;
template struct DenoiserNet<float>;
template struct DenoiserNet<double>;
template struct LpgNet<float>;
template struct LpgNet<double>;
template struct DpNet<float>;
template struct DpNet<double>;
template class Model<float>;
template class Model<double>;

}  // namespace rold::trainer
