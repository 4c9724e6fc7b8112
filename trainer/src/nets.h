// The networks of model.md as modules over the building blocks (blocks.h): observation
// tokens, the ATA (an ata, act or lisa model, or the frozen autoencoder of an LPG under
// `autoencoder.`), the LPG denoiser and the dp baseline. A Model owns one Nets and calls
// them in order; the inference session reads their weights.
#pragma once

#include <array>
#include <string>
#include <vector>

#include "blocks.h"
#include "rold/trainer/models.h"

namespace rold::trainer {

// ---- observation tokens: img_emb (+ low_dim_emb) -----------------------------------------
template <class T>
struct ObsM {
  ImgEmbM<T> img_emb;
  LinearM<T> low_dim_emb;
  int n_img = 0, S = 0, d = 0, B = 0;
  T* img_tok = nullptr;
  T* low_tok = nullptr;
  void declare(ParamStore<T>& ps, const std::string& prefix, const ModelConfig& cfg, bool trainable);
  T* forward(Ctx<T>& c, const Inputs<T>& in);  // -> [B, n_obs, d]
  void backward(Ctx<T>& c, const T* dobs);
};

// ---- ATA network (a module; owned by Ata or by Lpg under `autoencoder.`) ----------------
template <class T>
struct AtaNet {
  ModelConfig cfg;
  std::string prefix;
  LinearM<T> action_emb, z_down, z_up, action_head, language_emb;
  typename ParamStore<T>::Id cls = 0, pe = 0;
  EncoderM<T> z_encoder, conditioner;
  DecoderM<T> decoder;
  ObsM<T> obs;
  // forward caches
  int B = 0;
  T* obs_tok = nullptr;
  T* lang_tok = nullptr;
  T* logvar_raw = nullptr;
  T* mean = nullptr;
  T* logvar = nullptr;
  T* z = nullptr;
  T* pred = nullptr;
  // lisa: the codebook [K, dz] (`codebook.weight`, nn.Embedding's name) and the code predictor
  // `code_head` [K, d] over the mean of the conditioner's outputs for [language token, obs
  // tokens] (the conditioner without the latent token: the actions are not read).
  typename ParamStore<T>::Id codebook = 0;
  LinearM<T> code_head;
  EncoderM<T> code_conditioner;  // the conditioner's code pass: its weights, its own caches
  int Tp = 0;                    // tokens of the code predictor's conditioner pass
  T* logits = nullptr;           // [B, K]
  std::vector<int> codes;        // [B] the nearest codes of the last lisa pass
  // Stop-gradient values of a lisa pass (Model::hold_stop_gradients): the codes used, sg[z_e]
  // and sg[e] [B, dz]; kept from the last pass while `hold`.
  std::vector<int> sg_codes;
  std::vector<T> sg_ze, sg_e;
  bool hold = false;

  void declare(ParamStore<T>& ps, const ModelConfig& config, const std::string& prefix, bool trainable);
  void fill_buffers(ParamStore<T>& ps) const;
  // Observation and instruction tokens for a batch (cached for backward).
  void condition_forward(Ctx<T>& c, const Inputs<T>& in);
  // -> mean, logvar [B, dz] (clamped) in this->mean / this->logvar.
  void encode_forward(Ctx<T>& c, const Inputs<T>& in);
  // z [B, dz] -> this->pred [B, h, A].
  T* decode_forward(Ctx<T>& c, const T* z_in);
  // The backward of decode_forward from dpred [B, h, A]: adds into dobs / dlang (the tokens'
  // gradients, nullable when absent) and returns the gradient at z [B, dz].
  T* decode_backward(Ctx<T>& c, const T* dpred, T* dobs, T* dlang);
  // The backward of encode_forward from the gradient at z_down's output dml [B, 2dz] (lisa:
  // [B, dz]): adds into dobs.
  void encode_backward(Ctx<T>& c, const T* dml, T* dobs);
  // lisa: the code predictor's logits [B, K] for the tokens of condition_forward, and their
  // backward (adds into dobs / dlang).
  T* code_forward(Ctx<T>& c);
  void code_backward(Ctx<T>& c, const T* dlogits, T* dobs, T* dlang);
  // lisa: the loss recon + ||sg[z_e] - e||^2 + beta ||z_e - sg[e]||^2 + w CE(logits, code); the
  // decoder reads e, and its gradient there goes to z_e unchanged (straight-through).
  double vq_loss(Ctx<T>& c, const Inputs<T>& in, bool backward, LisaTerms* terms);
  // Full CVAE loss (mse + w kl). noise [B, dz] is used when c.training (reparameterization);
  // with backward, gradients are added into the store.
  double loss(Ctx<T>& c, const Inputs<T>& in, const T* noise, bool backward, double* mse, double* kl);
};

// ---- the denoisers' shared trunk (lpg, dp) ---------------------------------------------------
// An encoder over [timestep embedding, instruction, observation tokens (always, whatever
// obs_agnostic says), K query tokens]; the last K outputs are the prediction.
template <class T>
struct DenoiserNet {
  ModelConfig cfg;
  LinearM<T> language_emb;
  EncoderM<T> denoiser;
  ObsM<T> obs;
  typename ParamStore<T>::Id pe = 0;
  int B = 0, Tt = 0;
  T* out_full = nullptr;  // the encoder's output [B, Tt, d] of the last forward

  void fill_buffers(ParamStore<T>& ps) const;
  // The conditioning's parameters, declared after the net's own (the state_dict order).
  void declare_conditioning(ParamStore<T>& ps);
  int n_obs() const { return cfg.n_img + (cfg.S > 0 ? 1 : 0); }
  // The first three parts for a batch at timesteps t [B].
  std::array<T*, 3> condition(Ctx<T>& c, const Inputs<T>& in, const T* t);
  // The whole sequence with its K query tokens [B, K, d] through the encoder: the last K
  // outputs [B, K, d].
  T* denoise(Ctx<T>& c, const std::array<T*, 3>& cond, T* query, int K);
  // From the gradient at the last K outputs: the conditioning's parameters get theirs;
  // returns the gradient at the query tokens [B, K, d].
  T* denoise_backward(Ctx<T>& c, const T* dlast, int K);
};

// ---- LPG network: the latent's denoiser (or regressor) -----------------------------------------
template <class T>
struct LpgNet : DenoiserNet<T> {
  LinearM<T> z_up, z_down;

  void declare(ParamStore<T>& ps, const ModelConfig& config);
  // epsilon(z_t, t) [B, dz] (or z itself for lpg_regress, called with z_t = 0, t = 0).
  T* forward(Ctx<T>& c, const Inputs<T>& in, const T* z_t, const T* t);
  void backward(Ctx<T>& c, const T* deps);
};

// ---- dp network: diffusion on the action chunk ---------------------------------------------
template <class T>
struct DpNet : DenoiserNet<T> {
  LinearM<T> action_emb, action_head;

  void declare(ParamStore<T>& ps, const ModelConfig& config);
  // noise prediction [B, h, A] for noisy chunk x_t [B, h, A] at timesteps t [B].
  T* forward(Ctx<T>& c, const Inputs<T>& in, const T* x_t, const T* t);
  void backward(Ctx<T>& c, const T* deps);
};

// ---- the networks of one model ---------------------------------------------------------------
template <class T>
struct Nets {
  AtaNet<T> ata;
  LpgNet<T> lpg;
  DpNet<T> dp;
};

}  // namespace rold::trainer
