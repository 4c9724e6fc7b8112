// Action prediction for every model kind: the LPG samples a latent (DDPM, DDIM, the
// SUNDIALS ODE sampler or DPM-Solver++(2M)) and the frozen ATA decodes it; dp samples the
// action chunk directly; act decodes z = 0; lisa decodes the codebook row of its predicted
// code; the non-diffusion LPG decodes its regressed latent.
#pragma once

#include <cstdint>
#include <memory>
#include <string_view>

#include "rold/shards/status.h"
#include "rold/trainer/diffusion.h"
#include "rold/trainer/models.h"

namespace rold::trainer {

enum class Sampler { kDdpm, kDdim, kOde, kDpm2m };

// The names clients and configs use: ddpm, ddim, ode (SUNDIALS), dpm2m (DPM-Solver++(2M)).
inline constexpr const char* kSamplerNames[] = {"ddpm", "ddim", "ode", "dpm2m"};
Result<Sampler> parse_sampler(std::string_view name);  // InvalidArgument naming the choices

struct SampleOptions {
  Sampler sampler = Sampler::kDdim;
  int steps = 50;     // DDIM steps; DPM-Solver++(2M) network evaluations
  // ODE relative/absolute tolerance. 0.1: DDIM-50's action error or better in 16-19 network
  // evaluations on the models measured (docs/training.md); 1e-3 takes 130-170.
  double tol = 0.1;
  DdpmOptions clip;   // optional clipping of the predicted x0 (DDPM / DDIM)
  uint64_t seed = 0;  // initial noise (and DDPM's added noise)
  // lpg and dp at batch <= InferSession::kMaxBatch: the inference session of infer.h
  // (conditioning once per chunk, packed weights, products on `threads` threads, 0 = one);
  // false = the reference forward every step.
  bool fast_path = true;
  int threads = 0;
  // lpg: decode z = 0 (the prior's mean, as ACT infers) instead of the LPG's sample, so that
  // a closed loop measures what the LPG adds to the decoder's own reading of the observation.
  bool zero_latent = false;
};

struct SampleStats {
  long network_evals = 0;  // denoiser evaluations (ATA decode not counted)
};

class InferSession;

// A model and, where infer.h has a path for it (lpg and dp, fast_path), its inference
// session, made on the first chunk and kept for the next ones while the batch size and thread
// count stay the same: the session packs the weights once (0.05-0.5 s at d=512), so a control loop
// or a server predicts through one Policy. Not for concurrent calls; the model must not be
// trained while a Policy of it is in use.
class Policy {
 public:
  explicit Policy(Model<float>& model);
  ~Policy();
  Policy(const Policy&) = delete;
  Policy& operator=(const Policy&) = delete;
  Model<float>& model() { return model_; }
  // actions [B, h, A] for the batch of conditions in `in` (in.actions is not used).
  Result<SampleStats> predict(const Inputs<float>& in, const SampleOptions& opt, float* actions);

 private:
  Model<float>& model_;
  std::unique_ptr<InferSession> session_;
  int session_B_ = 0, session_threads_ = 0;
};

// The latents an LPG samples for the conditions in `in`, before its ATA decodes them: lpg, z
// [B, dz] from the initial noise drawn from opt.seed exactly as predict draws it, through the
// reference forward (no session: lpg_decode of it is predict's chunk with fast_path = false);
// lpg_regress, its regressed latent. Other kinds are an invalid_argument.
Result<SampleStats> sample_latents(Model<float>& model, const Inputs<float>& in, const SampleOptions& opt, float* z);

// One chunk through a Policy made for it (the session is not kept).
Result<SampleStats> predict_actions(Model<float>& model, const Inputs<float>& in, const SampleOptions& opt,
                                    float* actions);

}  // namespace rold::trainer
