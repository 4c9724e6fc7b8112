// The networks of model.md: ATA (DownsampleCVAE) and its task-aware / obs-agnostic / `act`
// variants, LPG (DownsampleObsLDM) with the frozen ATA under `autoencoder.`, the
// non-diffusion LPG, and the `dp` baseline. Parameter names and shapes are the PyTorch
// state_dict of model.md. Each model owns one ParamStore (parameters + one contiguous
// gradient buffer) and one activation Arena, both reused across steps.
#pragma once

#include <cstdint>
#include <memory>
#include <string>

#include "rold/shards/status.h"
#include "rold/trainer/blocks.h"
#include "rold/trainer/model_kind.h"

namespace rold::trainer {

// ---- configuration ------------------------------------------------------------------------
// An LPG's autoencoder uses the same d, heads, dz, h, A, F, S, n_img and the enc/cond/dec
// layer counts.
struct ModelConfig {
  ModelKind kind = ModelKind::kAta;
  std::string preset = "tiny";
  int d = 128, heads = 4;
  int enc_layers = 3;   // ATA z_encoder
  int cond_layers = 3;  // ATA conditioner
  int dec_layers = 6;   // ATA decoder
  int den_layers = 6;   // LPG / dp denoiser
  int dz = 32, h = 16, A = 7, F = 512, T = 768, S = 0;
  int n_img = 1;  // image feature tokens per sample
  bool task_aware = false, obs_agnostic = false;
  double dropout = 0.1, kl_weight = 0.01;

  int n_obs() const { return obs_agnostic ? 0 : n_img + (S > 0 ? 1 : 0); }
  // JSON stored under __metadata__["config"].
  std::string to_json() const;
  static Result<ModelConfig> from_json(const std::string& json);
  // "paper" (d=512, H=8), "small" (d=256, H=8), "tiny" (d=128, H=4) for the given kind.
  static Result<ModelConfig> preset_config(const std::string& preset, ModelKind kind);
  Status validate() const;
};

// Per-sample inputs; rows are samples. Pointers not needed by a model may be nullptr.
template <class T>
struct Inputs {
  int B = 0;
  const T* actions = nullptr;  // [B, h, A] (normalized)
  const T* mask = nullptr;     // [B, h, A] 1 = real dimension; nullptr = all real
  const T* img = nullptr;      // [B, n_img, F]
  const T* state = nullptr;    // [B, S] when S > 0
  const T* lang = nullptr;     // [B, T] when the model uses the instruction
  // A slice of a larger batch (data-parallel replicas, see slice_rows): these are rows
  // [row0, row0 + B) of B_all rows whose mask sums to mask_all. Losses are then normalised
  // by the whole batch and dropout masks are the whole batch's, so that the slices' losses
  // and gradients add up to the whole batch's. B_all = 0: not a slice.
  int row0 = 0, B_all = 0;
  double mask_all = 0;
};

// Rows [b0, b1) of a batch (not itself a slice) as a slice of it.
template <class T>
Inputs<T> slice_rows(const Inputs<T>& in, const ModelConfig& cfg, int b0, int b1);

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

  void declare(ParamStore<T>& ps, const ModelConfig& config, const std::string& prefix, bool trainable);
  void fill_buffers(ParamStore<T>& ps) const;
  // Observation and instruction tokens for a batch (cached for backward).
  void condition_forward(Ctx<T>& c, const Inputs<T>& in);
  // -> mean, logvar [B, dz] (clamped) in this->mean / this->logvar.
  void encode_forward(Ctx<T>& c, const Inputs<T>& in);
  // z [B, dz] -> this->pred [B, h, A].
  T* decode_forward(Ctx<T>& c, const T* z_in);
  // Full CVAE loss (mse + w kl). noise [B, dz] is used when c.training (reparameterization);
  // with backward, gradients are added into the store.
  double loss(Ctx<T>& c, const Inputs<T>& in, const T* noise, bool backward, double* mse, double* kl);
};

// ---- LPG network -------------------------------------------------------------------------
template <class T>
struct LpgNet {
  ModelConfig cfg;
  LinearM<T> z_up, z_down, language_emb;
  EncoderM<T> denoiser;
  ObsM<T> obs;
  typename ParamStore<T>::Id pe = 0;
  int B = 0, Tt = 0;
  T* out_full = nullptr;

  void declare(ParamStore<T>& ps, const ModelConfig& config);
  void fill_buffers(ParamStore<T>& ps) const;
  // epsilon(z_t, t) [B, dz] (or z itself for lpg_regress, called with z_t = 0, t = 0).
  T* forward(Ctx<T>& c, const Inputs<T>& in, const T* z_t, const T* t);
  void backward(Ctx<T>& c, const T* deps);
};

// ---- dp network: diffusion on the action chunk ---------------------------------------------
template <class T>
struct DpNet {
  ModelConfig cfg;
  LinearM<T> action_emb, action_head, language_emb;
  EncoderM<T> denoiser;
  ObsM<T> obs;
  typename ParamStore<T>::Id pe = 0;
  int B = 0, Tt = 0;

  void declare(ParamStore<T>& ps, const ModelConfig& config);
  void fill_buffers(ParamStore<T>& ps) const;
  // noise prediction [B, h, A] for noisy chunk x_t [B, h, A] at timesteps t [B].
  T* forward(Ctx<T>& c, const Inputs<T>& in, const T* x_t, const T* t);
  void backward(Ctx<T>& c, const T* deps);
};

// ---- models: a network + its store + its arena ---------------------------------------------
template <class T>
class Model {
 public:
  // Builds the network for cfg.kind and initialises parameters from seed.
  static Result<std::unique_ptr<Model>> create(const ModelConfig& cfg, uint64_t seed = 1);

  const ModelConfig& config() const { return cfg_; }
  ParamStore<T>& params() { return ps_; }
  const ParamStore<T>& params() const { return ps_; }
  Arena<T>& arena() { return arena_; }
  // The context of a pass over `in`; a slice of a larger batch (Inputs::B_all > 0) gets that
  // batch's dropout masks.
  Ctx<T> ctx(bool training, Rng* rng, const Inputs<T>& in = {});

  // ATA / act: eval-mode encode (z = mean) and decode.
  void ata_encode(const Inputs<T>& in, T* mean, T* logvar);
  void ata_decode(const Inputs<T>& in, const T* z, T* actions);
  // ATA / act loss; training uses noise [B, dz] and rng for dropout; backward adds grads.
  double ata_loss(const Inputs<T>& in, const T* noise, bool training, bool backward, Rng* rng, double* mse = nullptr,
                  double* kl = nullptr);
  // LPG: eval-mode epsilon [B, dz]; lpg_regress: z prediction (z_t and t ignored).
  void lpg_epsilon(const Inputs<T>& in, const T* z_t, const T* t, T* eps);
  // LPG loss MSE(eps, epsilon(z_t, t)) (lpg_regress: MSE(z, f(obs))), z_t built from z.
  double lpg_loss(const Inputs<T>& in, const T* z, const T* t, const T* eps, bool training, bool backward, Rng* rng);
  // LPG: the frozen autoencoder's eval-mode encode / decode.
  void lpg_encode(const Inputs<T>& in, T* mean);
  void lpg_decode(const Inputs<T>& in, const T* z, T* actions);
  // dp: eval-mode noise prediction [B, h, A]; loss on a noisy chunk.
  void dp_epsilon(const Inputs<T>& in, const T* x_t, const T* t, T* eps);
  double dp_loss(const Inputs<T>& in, const T* x0, const T* t, const T* eps, bool training, bool backward, Rng* rng);

  AtaNet<T>& ata() { return ata_; }  // for ata/act, and the autoencoder of an lpg
  LpgNet<T>& lpg() { return lpg_; }
  DpNet<T>& dp() { return dp_; }

 private:
  explicit Model(const ModelConfig& cfg) : cfg_(cfg) {}
  ModelConfig cfg_;
  ParamStore<T> ps_;
  Arena<T> arena_;
  AtaNet<T> ata_;
  LpgNet<T> lpg_;
  DpNet<T> dp_;
};

}  // namespace rold::trainer
