#include "rold/trainer/policy.h"

#include <algorithm>
#include <iterator>
#include <string>
#include <vector>

#include "rold/trainer/infer.h"

namespace rold::trainer {

Result<Sampler> parse_sampler(std::string_view name) {
  for (int i = 0; i < static_cast<int>(std::size(kSamplerNames)); ++i)
    if (name == kSamplerNames[i]) return static_cast<Sampler>(i);
  return invalid_argument("sampler must be ddpm, ddim, ode or dpm2m, got '" + std::string(name) + "'");
}

namespace {
Result<long> run_sampler(const NoiseSchedule& s, const EpsFn& f, float* x, size_t n, const SampleOptions& opt,
                         Rng& rng) {
  switch (opt.sampler) {
    case Sampler::kDdpm:
      return long(ddpm_sample(s, f, x, n, rng, opt.clip));
    case Sampler::kDdim:
      if (opt.steps < 1 || opt.steps > s.num_steps())
        return invalid_argument("DDIM steps must be in [1, " + std::to_string(s.num_steps()) + "]");
      return long(ddim_sample(s, f, x, n, opt.steps, opt.clip));
    case Sampler::kDpm2m:
      if (opt.steps < 1) return invalid_argument("DPM-Solver steps must be >= 1");
      return long(dpm2m_sample(s, f, x, n, opt.steps));
    case Sampler::kOde: {
      ROLD_ASSIGN_OR_RETURN(OdeStats st, ode_sample(s, f, x, n, opt.tol));
      return st.network_evals;
    }
  }
  return internal_error("unknown sampler");
}

// An lpg samples latent_scale * z: back to the ATA's latent space.
void unscale_latents(const ModelConfig& c, float* x, size_t n) {
  if (c.latent_scale == 1.0) return;
  const float inv = float(1.0 / c.latent_scale);
  for (size_t i = 0; i < n; ++i) x[i] *= inv;
}
}  // namespace

Policy::Policy(Model<float>& model) : model_(model) {}
Policy::~Policy() = default;

Result<SampleStats> predict_actions(Model<float>& model, const Inputs<float>& in, const SampleOptions& opt,
                                    float* actions) {
  return Policy(model).predict(in, opt, actions);
}

Result<SampleStats> sample_latents(Model<float>& model, const Inputs<float>& in, const SampleOptions& opt, float* z) {
  const ModelConfig& c = model.config();
  SampleStats stats;
  if (c.kind == ModelKind::kLpgRegress) {
    model.lpg_epsilon(in, nullptr, nullptr, z);
    stats.network_evals = 1;
    return stats;
  }
  if (c.kind != ModelKind::kLpg)
    return invalid_argument(std::string("model kind '") + model_kind_name(c.kind) +
                            "' samples no latent (use lpg or lpg_regress)");
  static const NoiseSchedule sched = NoiseSchedule::linear();
  Rng rng(opt.seed);
  const size_t n = size_t(in.B) * c.dz;
  for (size_t i = 0; i < n; ++i) z[i] = float(rng.normal());  // predict's order
  std::vector<float> tb(in.B);
  const EpsFn f = [&](const float* xt, float t, float* eps) {
    std::fill(tb.begin(), tb.end(), t);
    model.lpg_epsilon(in, xt, tb.data(), eps);
  };
  ROLD_ASSIGN_OR_RETURN(stats.network_evals, run_sampler(sched, f, z, n, opt, rng));
  unscale_latents(c, z, n);
  return stats;
}

Result<SampleStats> Policy::predict(const Inputs<float>& in, const SampleOptions& opt, float* actions) {
  Model<float>& model = model_;
  const ModelConfig& c = model.config();
  const int B = in.B;
  static const NoiseSchedule sched = NoiseSchedule::linear();
  Rng rng(opt.seed);
  SampleStats stats;
  if (c.kind == ModelKind::kAct) {
    std::vector<float> z(size_t(B) * c.dz, 0.f);
    model.ata_decode(in, z.data(), actions);
    return stats;
  }
  if (c.kind == ModelKind::kLisa) {  // the predicted code's codebook row, decoded
    std::vector<int> codes(B);
    std::vector<float> z(size_t(B) * c.dz);
    model.lisa_latent(in, codes.data(), z.data());
    model.ata_decode(in, z.data(), actions);
    stats.network_evals = 1;
    return stats;
  }
  if (c.kind == ModelKind::kLpgRegress) {
    std::vector<float> z(size_t(B) * c.dz);
    model.lpg_epsilon(in, nullptr, nullptr, z.data());
    model.lpg_decode(in, z.data(), actions);
    stats.network_evals = 1;
    return stats;
  }
  if (c.kind == ModelKind::kLpg && opt.zero_latent) {  // the LPG left out: its ATA decodes z = 0
    std::vector<float> z(size_t(B) * c.dz, 0.f);
    model.lpg_decode(in, z.data(), actions);
    return stats;
  }
  if (c.kind == ModelKind::kLpg || c.kind == ModelKind::kDp) {
    const bool lpg = c.kind == ModelKind::kLpg;
    const size_t n = size_t(B) * (lpg ? c.dz : c.h * c.A);
    std::vector<float> x(n), tb(B);
    for (auto& v : x) v = float(rng.normal());
    if (opt.fast_path && InferSession::supports(c, B)) {
      if (!session_ || session_B_ != B || session_threads_ != opt.threads) {
        session_.reset();  // one packed copy of the weights at a time
        session_ = std::make_unique<InferSession>(model, B, opt.threads);
        session_B_ = B;
        session_threads_ = opt.threads;
      }
      InferSession& session = *session_;
      session.set_condition(in);
      const EpsFn f = [&](const float* xt, float t, float* eps) {
        if (lpg)
          session.lpg_epsilon(xt, t, eps);
        else
          session.dp_epsilon(xt, t, eps);
      };
      ROLD_ASSIGN_OR_RETURN(stats.network_evals, run_sampler(sched, f, x.data(), n, opt, rng));
      if (lpg) {
        unscale_latents(c, x.data(), n);
        session.ata_decode(x.data(), actions);
      } else {
        std::copy(x.begin(), x.end(), actions);
      }
      return stats;
    }
    EpsFn f = [&](const float* xt, float t, float* eps) {
      std::fill(tb.begin(), tb.end(), t);
      if (lpg)
        model.lpg_epsilon(in, xt, tb.data(), eps);
      else
        model.dp_epsilon(in, xt, tb.data(), eps);
    };
    ROLD_ASSIGN_OR_RETURN(stats.network_evals, run_sampler(sched, f, x.data(), n, opt, rng));
    if (lpg) {
      unscale_latents(c, x.data(), n);
      model.lpg_decode(in, x.data(), actions);
    } else {
      std::copy(x.begin(), x.end(), actions);
    }
    return stats;
  }
  return invalid_argument(std::string("model kind '") + model_kind_name(c.kind) +
                          "' does not predict actions (use act, lisa, lpg, lpg_regress or dp)");
}

}  // namespace rold::trainer
