// Diffusion on latents (LPG) or action chunks (dp): the DDPM noise schedule, DDPM and DDIM
// samplers, an adaptive probability-flow ODE sampler integrated by SUNDIALS CVODE, and a
// fixed-step second-order solver of the same ODE (DPM-Solver++(2M)).
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <string_view>
#include <vector>

#include "rold/shards/status.h"
#include "rold/trainer/tensor.h"

namespace rold::trainer {

// ---- schedule ----------------------------------------------------------------------------
// betas linear in [beta_start, beta_end] over num_steps (diffusers "linear"), alpha_bar the
// cumulative product of 1 - beta.
class NoiseSchedule {
 public:
  static NoiseSchedule linear(int num_steps = 1000, double beta_start = 1e-4,
                              double beta_end = 0.02);
  int num_steps() const { return static_cast<int>(betas_.size()); }
  double beta(int t) const { return betas_[t]; }
  double alpha_bar(int t) const { return t < 0 ? 1.0 : alpha_bar_[t]; }
  // Linear interpolation of log(sigma) between integer timesteps, sigma^2 = (1-ab)/ab;
  // t in [0, num_steps - 1].
  double sigma(double t) const;
  // The inverse of sigma(t) on [sigma(0), sigma(num_steps - 1)].
  double t_of_sigma(double sigma) const;
  // alpha_bar at a real t (the samplers of the ODE evaluate between timesteps):
  // 1 / (1 + sigma(t)^2), alpha_bar(t) itself at an integer t.
  double alpha_bar_at(double t) const;

 private:
  std::vector<double> betas_, alpha_bar_, log_sigma_;
};

// ---- what the denoiser predicts ---------------------------------------------------------------
// diffusers' prediction_type: the noise eps (the paper's code), the clean sample x0
// ("sample"), or v = sqrt(ab) eps - sqrt(1 - ab) x0 (Salimans & Ho 2022, "v_prediction").
// The samplers below take eps; to_epsilon converts a prediction made at x_t. A denoiser
// whose output passes a final LayerNorm (ours, model.md) has an output of bounded size, while
// eps at large t is x_t itself: its eps errors there reach x0 multiplied by 1 / sqrt(ab)
// (about 140 at t = 980), so DDIM's early steps can run away (docs/experiments.md). x0 and v
// are bounded targets.
enum class Prediction { kEpsilon, kSample, kV };
inline constexpr const char* kPredictionNames[] = {"epsilon", "sample", "v_prediction"};
inline Result<Prediction> parse_prediction(std::string_view name) {
  for (int i = 0; i < 3; ++i)
    if (name == kPredictionNames[i]) return static_cast<Prediction>(i);
  return invalid_argument("prediction must be epsilon, sample or v_prediction, got '" + std::string(name) + "'");
}
// The training target for clean values x0 noised with eps at alpha_bar ab (n values).
template <class T>
void prediction_target(Prediction p, double ab, const T* x0, const T* eps, T* target, size_t n);
// pred (n values, predicted at x_t with alpha_bar ab) becomes eps, in place.
template <class T>
void to_epsilon(Prediction p, double ab, const T* x_t, T* pred, size_t n);

// The network: eps[B*n] = f(x_t[B*n], t) for one timestep shared by the whole batch.
using EpsFn = std::function<void(const float* x_t, float t, float* eps)>;

// ---- DDPM ----------------------------------------------------------------------------------
struct DdpmOptions {
  bool clip_sample = false;  // clip predicted x0 to [-clip_range, clip_range]
  double clip_range = 1.0;
};
// One reverse step t -> t-1 (diffusers DDPMScheduler, epsilon prediction, "fixed_small"
// variance): x is updated in place; noise [n] is used when t > 0.
void ddpm_step(const NoiseSchedule& s, int t, const float* eps, const float* noise, float* x,
               size_t n, const DdpmOptions& opt);
// Full ancestral sampling from x (initial noise, updated in place); returns evaluations.
int ddpm_sample(const NoiseSchedule& s, const EpsFn& f, float* x, size_t n, Rng& rng,
                const DdpmOptions& opt);

// ---- DDIM -----------------------------------------------------------------------------------
// diffusers "leading" spacing: step_ratio = T / steps, timesteps (steps-1..0) * step_ratio.
std::vector<int> ddim_timesteps(const NoiseSchedule& s, int steps);
// Deterministic (eta = 0) update t -> prev_t (prev_t < 0 means alpha_bar = 1).
void ddim_step(const NoiseSchedule& s, int t, int prev_t, const float* eps, float* x, size_t n,
               const DdpmOptions& opt);
int ddim_sample(const NoiseSchedule& s, const EpsFn& f, float* x, size_t n, int steps,
                const DdpmOptions& opt);

// ---- probability-flow ODE -------------------------------------------------------------------
// In y = x / sqrt(alpha_bar), sigma = sqrt((1 - ab) / ab) the ODE is dy/dsigma = eps(x, t)
// (DDIM with eta = 0 is its Euler discretisation). It is integrated as dw/ds = D(w / s, 1 / s)
// in s = 1 / sigma, w = y s, whose right-hand side is the data prediction D = y - sigma eps,
// from sigma(T-1) to sigma(0) by CVODE's adaptive Adams-Moulton method (orders 1-12,
// fixed-point iteration) with relative and absolute tolerance tol, then one Euler step to
// sigma = 0. x holds the initial noise on input and the sample on output.
struct OdeStats {
  long network_evals = 0;
  long steps = 0;
};
Result<OdeStats> ode_sample(const NoiseSchedule& s, const EpsFn& f, float* x, size_t n,
                            double tol);

// ---- DPM-Solver++(2M) -----------------------------------------------------------------------
// The same probability-flow ODE in fixed steps (Lu et al. 2022, multistep second order, data
// prediction D = y - sigma eps): `steps` network evaluations at sigmas uniform in log(sigma)
// from sigma(T-1) to sigma(0), then x = D at sigma(0). The first step is DDIM's.
int dpm2m_sample(const NoiseSchedule& s, const EpsFn& f, float* x, size_t n, int steps);

}  // namespace rold::trainer
