#include "rold/trainer/diffusion.h"

#include <algorithm>
#include <cmath>
#include <iterator>
#include <string>
#include <vector>

#include <cvode/cvode.h>
#include <nvector/nvector_serial.h>
#include <sundials/sundials_context.h>
#include <sunnonlinsol/sunnonlinsol_fixedpoint.h>

namespace rold::trainer {

// ---- schedule ----------------------------------------------------------------------------------
NoiseSchedule NoiseSchedule::linear(int num_steps, double beta_start, double beta_end) {
  NoiseSchedule s;
  s.betas_.resize(num_steps);
  s.alpha_bar_.resize(num_steps);
  s.log_sigma_.resize(num_steps);
  double ab = 1.0;
  for (int t = 0; t < num_steps; ++t) {
    const double b =
        num_steps == 1 ? beta_start : beta_start + (beta_end - beta_start) * t / (num_steps - 1);
    s.betas_[t] = b;
    ab *= 1.0 - b;
    s.alpha_bar_[t] = ab;
    s.log_sigma_[t] = 0.5 * std::log((1.0 - ab) / ab);
  }
  return s;
}

double NoiseSchedule::sigma(double t) const {
  const int n = num_steps();
  t = std::clamp(t, 0.0, double(n - 1));
  const int i = std::min(int(t), n - 2);
  const double w = t - i;
  return std::exp((1 - w) * log_sigma_[i] + w * log_sigma_[i + 1]);
}

double NoiseSchedule::t_of_sigma(double sigma) const {
  const double ls = std::log(sigma);
  const int n = num_steps();
  if (ls <= log_sigma_[0]) return 0.0;
  if (ls >= log_sigma_[n - 1]) return double(n - 1);
  const int i = int(std::upper_bound(log_sigma_.begin(), log_sigma_.end(), ls) - log_sigma_.begin()) - 1;
  return i + (ls - log_sigma_[i]) / (log_sigma_[i + 1] - log_sigma_[i]);
}

double NoiseSchedule::alpha_bar_at(double t) const {
  if (t == std::floor(t) && t >= 0 && t < num_steps()) return alpha_bar_[int(t)];
  const double sg = sigma(t);
  return 1.0 / (1.0 + sg * sg);
}

// ---- predictions -------------------------------------------------------------------------------
template <class T>
void prediction_target(Prediction p, double ab, const T* x0, const T* eps, T* target, size_t n) {
  const double a = std::sqrt(ab), b = std::sqrt(1.0 - ab);
  for (size_t i = 0; i < n; ++i) {
    switch (p) {
      case Prediction::kEpsilon: target[i] = eps[i]; break;
      case Prediction::kSample: target[i] = x0[i]; break;
      case Prediction::kV: target[i] = T(a * double(eps[i]) - b * double(x0[i])); break;
    }
  }
}

template <class T>
void to_epsilon(Prediction p, double ab, const T* x_t, T* pred, size_t n) {
  const double a = std::sqrt(ab), b = std::sqrt(1.0 - ab);
  if (p == Prediction::kSample)  // x_t = a x0 + b eps
    for (size_t i = 0; i < n; ++i) pred[i] = T((double(x_t[i]) - a * double(pred[i])) / b);
  else if (p == Prediction::kV)  // eps = a v + b x_t
    for (size_t i = 0; i < n; ++i) pred[i] = T(a * double(pred[i]) + b * double(x_t[i]));
}

template void prediction_target<float>(Prediction, double, const float*, const float*, float*, size_t);
template void prediction_target<double>(Prediction, double, const double*, const double*, double*, size_t);
template void to_epsilon<float>(Prediction, double, const float*, float*, size_t);
template void to_epsilon<double>(Prediction, double, const double*, double*, size_t);

// ---- DDPM ---------------------------------------------------------------------------------------
void ddpm_step(const NoiseSchedule& s, int t, const float* eps, const float* noise, float* x,
               size_t n, const DdpmOptions& opt) {
  const double ab = s.alpha_bar(t), ab_prev = s.alpha_bar(t - 1);
  const double beta = 1.0 - ab / ab_prev;  // = beta_t
  const double c0 = std::sqrt(ab_prev) * beta / (1.0 - ab);
  const double ct = std::sqrt(1.0 - beta) * (1.0 - ab_prev) / (1.0 - ab);
  const double var = std::max((1.0 - ab_prev) / (1.0 - ab) * beta, 1e-20);
  for (size_t i = 0; i < n; ++i) {
    double x0 = (x[i] - std::sqrt(1.0 - ab) * eps[i]) / std::sqrt(ab);
    if (opt.clip_sample) x0 = std::clamp(x0, -opt.clip_range, opt.clip_range);
    double m = c0 * x0 + ct * x[i];
    if (t > 0) m += std::sqrt(var) * noise[i];
    x[i] = float(m);
  }
}

int ddpm_sample(const NoiseSchedule& s, const EpsFn& f, float* x, size_t n, Rng& rng,
                const DdpmOptions& opt) {
  std::vector<float> eps(n), noise(n);
  int evals = 0;
  for (int t = s.num_steps() - 1; t >= 0; --t) {
    f(x, float(t), eps.data());
    ++evals;
    for (auto& z : noise) z = float(rng.normal());
    ddpm_step(s, t, eps.data(), noise.data(), x, n, opt);
  }
  return evals;
}

// ---- DDIM ----------------------------------------------------------------------------------------
std::vector<int> ddim_timesteps(const NoiseSchedule& s, int steps) {
  const int ratio = s.num_steps() / steps;
  std::vector<int> ts(steps);
  for (int i = 0; i < steps; ++i) ts[i] = (steps - 1 - i) * ratio;
  return ts;
}

void ddim_step(const NoiseSchedule& s, int t, int prev_t, const float* eps, float* x, size_t n,
               const DdpmOptions& opt) {
  const double ab = s.alpha_bar(t), ab_prev = s.alpha_bar(prev_t);
  for (size_t i = 0; i < n; ++i) {
    double x0 = (x[i] - std::sqrt(1.0 - ab) * eps[i]) / std::sqrt(ab);
    double e = eps[i];
    if (opt.clip_sample) {
      x0 = std::clamp(x0, -opt.clip_range, opt.clip_range);
      e = (x[i] - std::sqrt(ab) * x0) / std::sqrt(1.0 - ab);
    }
    x[i] = float(std::sqrt(ab_prev) * x0 + std::sqrt(1.0 - ab_prev) * e);
  }
}

int ddim_sample(const NoiseSchedule& s, const EpsFn& f, float* x, size_t n, int steps,
                const DdpmOptions& opt) {
  const std::vector<int> ts = ddim_timesteps(s, steps);
  const int ratio = s.num_steps() / steps;
  std::vector<float> eps(n);
  for (int t : ts) {
    f(x, float(t), eps.data());
    ddim_step(s, t, t - ratio, eps.data(), x, n, opt);
  }
  return steps;
}

// ---- probability-flow ODE ----------------------------------------------------------------------
namespace {
struct OdeData {
  const NoiseSchedule* s;
  const EpsFn* f;
  std::vector<float> x, eps;
  long evals = 0;
};

// With y = x / sqrt(alpha_bar) = x0 + sigma eps and the data prediction D = y - sigma eps,
// the probability-flow ODE is dy/dsigma = (y - D) / sigma. In s = 1/sigma and w = y s it is
// dw/ds = D(w / s, 1 / s): its right-hand side is the model's current guess of x0, which
// changes slowly, so a linear multistep or Runge-Kutta method is exact where D is constant and
// its steps are limited only by how D changes (the variable change DPM-Solver++ builds on). In
// u = log(sigma), the old variable, dy/du = sigma eps, which varies over decades.
int ode_rhs(sunrealtype s_inv, N_Vector w, N_Vector wdot, void* user) {
  auto* d = static_cast<OdeData*>(user);
  const sunrealtype* wv = N_VGetArrayPointer(w);
  sunrealtype* dv = N_VGetArrayPointer(wdot);
  const double sg = 1.0 / double(s_inv);
  const double t = d->s->t_of_sigma(sg);
  const double scale = 1.0 / std::sqrt(1.0 + sg * sg);  // sqrt(alpha_bar)
  for (size_t i = 0; i < d->x.size(); ++i) d->x[i] = float(wv[i] * sg * scale);
  (*d->f)(d->x.data(), float(t), d->eps.data());
  ++d->evals;
  for (size_t i = 0; i < d->x.size(); ++i) dv[i] = wv[i] * sg - sg * d->eps[i];  // D = y - sigma eps
  return 0;
}
}  // namespace

Result<OdeStats> ode_sample(const NoiseSchedule& s, const EpsFn& f, float* x, size_t n,
                            double tol) {
  if (!(tol > 0)) return invalid_argument("ODE tolerance must be positive");
  SUNContext ctx = nullptr;
  if (SUNContext_Create(nullptr, &ctx) != 0) return internal_error("SUNContext_Create failed");
  OdeData data{&s, &f, std::vector<float>(n), std::vector<float>(n)};
  const double sig_max = s.sigma(s.num_steps() - 1), sig_min = s.sigma(0);
  N_Vector w = N_VNew_Serial(static_cast<sunindextype>(n), ctx);
  sunrealtype* wv = N_VGetArrayPointer(w);
  const double a0 = std::sqrt(1.0 + sig_max * sig_max);  // 1 / sqrt(alpha_bar)
  const double s0 = 1.0 / sig_max, s1 = 1.0 / sig_min;   // s = 1 / sigma
  for (size_t i = 0; i < n; ++i) wv[i] = x[i] * a0 * s0;  // w = y s
  Status st;
  OdeStats stats;
  // Adams-Moulton of variable order with fixed-point iteration: one network evaluation per
  // step and iteration, where a Runge-Kutta step costs two or more. Measured at DDIM-50's
  // action error (rold bench infer): 11-14 evaluations on a trained and two random LPGs,
  // against 14-25 for ARKODE's Heun-Euler 2(1), the best of its explicit tables.
  void* mem = CVodeCreate(CV_ADAMS, ctx);
  SUNNonlinearSolver nls = mem ? SUNNonlinSol_FixedPoint(w, 0, ctx) : nullptr;
  if (!mem || !nls || CVodeInit(mem, ode_rhs, s0, w) != CV_SUCCESS || CVodeSetNonlinearSolver(mem, nls) != CV_SUCCESS) {
    st = internal_error("setting up CVODE failed");
  } else {
    CVodeSetUserData(mem, &data);
    CVodeSStolerances(mem, tol, tol);
    // The first step takes sigma from sigma_max to sigma_max / 1.1 (about half of DDIM-50's
    // first step). CVODE's own estimate, from a difference quotient of the network's output,
    // was ~1e-3 of that: the output wiggles between the integer timesteps it was trained on,
    // and growing the step back cost 4-6 evaluations.
    CVodeSetInitStep(mem, 0.1 * s0);
    CVodeSetMaxNumSteps(mem, 100000);
    CVodeSetStopTime(mem, s1);
    sunrealtype tret = s0;
    const int flag = CVode(mem, s1, w, &tret, CV_NORMAL);
    if (flag < 0) {
      st = internal_error("CVODE failed with flag " + std::to_string(flag) + " (" + CVodeGetReturnFlagName(flag) +
                          ") at sigma " + std::to_string(1.0 / tret));
    } else {
      // last Euler step from sigma_min to 0: x0 = y - sigma_min * eps(x, t=0), y = w sigma_min
      const double scale = 1.0 / std::sqrt(1.0 + sig_min * sig_min);
      for (size_t i = 0; i < n; ++i) data.x[i] = float(wv[i] * sig_min * scale);
      f(data.x.data(), 0.0f, data.eps.data());
      ++data.evals;
      for (size_t i = 0; i < n; ++i) x[i] = float(wv[i] * sig_min - sig_min * data.eps[i]);
      long nst = 0;
      CVodeGetNumSteps(mem, &nst);
      stats.steps = nst;
      stats.network_evals = data.evals;
    }
  }
  if (mem) CVodeFree(&mem);
  if (nls) SUNNonlinSolFree(nls);
  N_VDestroy(w);
  SUNContext_Free(&ctx);
  if (!st.ok()) return st;
  return stats;
}

// ---- DPM-Solver++(2M) ----------------------------------------------------------------------
int dpm2m_sample(const NoiseSchedule& s, const EpsFn& f, float* x, size_t n, int steps) {
  assert(steps >= 1);
  // y = x / sqrt(alpha_bar) = x0 + sigma eps; with D constant over a step the ODE's exact
  // solution is y' = (sigma'/sigma) y + (1 - sigma'/sigma) D (that alone is DDIM); 2M
  // extrapolates D linearly in lambda = -log(sigma) from the previous evaluation.
  const double ls0 = std::log(s.sigma(s.num_steps() - 1)), ls1 = std::log(s.sigma(0));
  std::vector<double> y(n), D(n), D_prev(n);
  std::vector<float> eps(n);
  double sg = std::exp(ls0), h_prev = 0;
  for (size_t i = 0; i < n; ++i) y[i] = x[i] * std::sqrt(1.0 + sg * sg);
  for (int k = 0; k < steps; ++k) {
    const double scale = 1.0 / std::sqrt(1.0 + sg * sg);  // sqrt(alpha_bar)
    for (size_t i = 0; i < n; ++i) x[i] = float(y[i] * scale);
    f(x, float(s.t_of_sigma(sg)), eps.data());
    for (size_t i = 0; i < n; ++i) D[i] = y[i] - sg * eps[i];
    if (k + 1 == steps) {  // sigma(0) -> 0: y = D
      for (size_t i = 0; i < n; ++i) x[i] = float(D[i]);
      break;
    }
    const double sg_next = std::exp(ls0 + (ls1 - ls0) * (k + 1) / (steps - 1));
    const double h = std::log(sg / sg_next), ratio = sg_next / sg;
    const double c = k == 0 ? 0.0 : h / (2 * h_prev);  // D' = (1 + c) D - c D_prev
    for (size_t i = 0; i < n; ++i) y[i] = ratio * y[i] + (1 - ratio) * ((1 + c) * D[i] - c * D_prev[i]);
    std::swap(D, D_prev);
    sg = sg_next;
    h_prev = h;
  }
  return steps;
}

}  // namespace rold::trainer
