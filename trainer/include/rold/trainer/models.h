// The networks of model.md: ATA (DownsampleCVAE) and its task-aware / obs-agnostic / `act`
// variants, the `lisa` baseline (the task-aware ATA with a VQ bottleneck), LPG
// (DownsampleObsLDM) with the frozen ATA under `autoencoder.`, the non-diffusion LPG, and the
// `dp` baseline. Parameter names and shapes are the PyTorch state_dict of model.md. Each model
// owns one ParamStore (parameters + one contiguous gradient buffer) and one activation Arena,
// both reused across steps.
#pragma once

#include <cstdint>
#include <memory>
#include <string>

#include "rold/shards/status.h"
#include "rold/trainer/diffusion.h"
#include "rold/trainer/model_kind.h"
#include "rold/trainer/tensor.h"

namespace rold::trainer {

// The networks themselves (trainer/src/nets.h) and the pass context (trainer/src/blocks.h).
template <class T>
struct Nets;
template <class T>
struct AtaNet;
template <class T>
struct LpgNet;
template <class T>
struct DpNet;
template <class T>
struct Ctx;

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
  // lisa: K codebook rows, the commitment weight beta and the code predictor's CE weight. In
  // the JSON of a lisa config only, so that the other kinds' configs (and checkpoints) stay as
  // they were.
  int codebook = 32;
  double commitment = 0.25, code_weight = 1.0;
  // lpg: the diffusion runs on latent_scale * z (the scale factor of latent diffusion,
  // Rombach et al. 2022, 4.3.2): training noises latent_scale * z, a sample is divided by it
  // before decoding. 1 (the paper's code) unless the run set train.scale_latents, which
  // makes it 1 / the std of the frozen ATA's posterior samples. In the JSON only when not 1.
  double latent_scale = 1.0;
  // lpg and dp: what the denoiser is trained to predict (diffusion.h): epsilon (the paper's
  // code), sample (x0) or v_prediction. lpg_epsilon / dp_epsilon return epsilon whatever it
  // is, so the samplers do not change. In the JSON of an lpg or dp config only when not
  // epsilon; ignored by the other kinds (a finetune run's model settings serve its ATA too).
  Prediction prediction = Prediction::kEpsilon;

  // lpg and dp run a diffusion (their prediction matters); the others do not.
  bool diffuses() const { return kind == ModelKind::kLpg || kind == ModelKind::kDp; }
  int n_obs() const { return obs_agnostic ? 0 : n_img + (S > 0 ? 1 : 0); }
  // Whether a forward pass reads the observation (n_img image features, the state): every
  // kind but an obs-agnostic autoencoder; an LPG's denoiser reads it even when its
  // autoencoder is obs-agnostic (the paper's obs-agnostic ATA ablation).
  bool reads_observation() const { return !obs_agnostic || is_lpg(kind); }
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

// The parts of a lisa loss (lisa_loss); each is its share of the whole batch's when the
// inputs are a slice, so that slices add up.
struct LisaTerms {
  double mse = 0;        // reconstruction
  double vq = 0;         // ||z_e - e||^2 per latent value: the codebook and the commitment term's value
  double ce = 0;         // the code predictor's cross-entropy against the chosen code
  double accuracy = 0;   // share of rows whose predicted code (argmax) is the chosen one
  int* codes = nullptr;  // [B] the chosen codes, when not nullptr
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
  ~Model();

  // ATA / act / lisa: eval-mode encode (z = mean; lisa: z_e, and logvar must be nullptr) and
  // decode.
  void ata_encode(const Inputs<T>& in, T* mean, T* logvar);
  void ata_decode(const Inputs<T>& in, const T* z, T* actions);
  // ATA / act loss; training uses noise [B, dz] and rng for dropout; backward adds grads.
  double ata_loss(const Inputs<T>& in, const T* noise, bool training, bool backward, Rng* rng, double* mse = nullptr,
                  double* kl = nullptr);
  // lisa: the loss recon + codebook + commitment * commit + code_weight * CE (models.cc);
  // training uses rng for dropout; backward adds grads.
  double lisa_loss(const Inputs<T>& in, bool training, bool backward, Rng* rng, LisaTerms* terms = nullptr);
  // lisa: the code predictor's code (argmax) and its codebook row z [B, dz] (eval mode).
  void lisa_latent(const Inputs<T>& in, int* codes, T* z);
  // Gradient checks: while held, lisa_loss reuses the stop-gradient values of the last pass
  // before (the codes, sg[z_e], sg[e] and the straight-through offset e - z_e), so that finite
  // differences see the function whose gradient the backward computes.
  void hold_stop_gradients(bool hold);
  // LPG: eval-mode epsilon [B, dz] (converted from the config's prediction); lpg_regress: z
  // prediction (z_t and t ignored).
  void lpg_epsilon(const Inputs<T>& in, const T* z_t, const T* t, T* eps);
  // LPG loss MSE(target, f(z_t, t)) with the config's prediction target (eps, latent_scale * z
  // or v) (lpg_regress: MSE(z, f(obs))), z_t built from latent_scale * z.
  double lpg_loss(const Inputs<T>& in, const T* z, const T* t, const T* eps, bool training, bool backward, Rng* rng);
  // lpg: set latent_scale (run.cc, at the start of an LPG phase, before its first step).
  void set_latent_scale(double s) { cfg_.latent_scale = s; }
  // LPG: the frozen autoencoder's eval-mode encode / decode.
  void lpg_encode(const Inputs<T>& in, T* mean);
  void lpg_decode(const Inputs<T>& in, const T* z, T* actions);
  // dp: eval-mode noise prediction [B, h, A] (converted from the config's prediction); loss on
  // a noisy chunk against the prediction target.
  void dp_epsilon(const Inputs<T>& in, const T* x_t, const T* t, T* eps);
  double dp_loss(const Inputs<T>& in, const T* x0, const T* t, const T* eps, bool training, bool backward, Rng* rng);

  // The networks, for the trainer's own code (the inference session packs their weights).
  AtaNet<T>& ata();  // for ata/act/lisa, and the autoencoder of an lpg
  LpgNet<T>& lpg();
  DpNet<T>& dp();

 private:
  explicit Model(const ModelConfig& cfg);
  // The context of a pass over `in`; a slice of a larger batch (Inputs::B_all > 0) gets that
  // batch's dropout masks.
  Ctx<T> ctx(bool training, Rng* rng, const Inputs<T>& in = {});

  ModelConfig cfg_;
  ParamStore<T> ps_;
  Arena<T> arena_;
  std::unique_ptr<Nets<T>> nets_;
};

}  // namespace rold::trainer
