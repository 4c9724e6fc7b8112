#include "rold/trainer/bench.h"

#include <algorithm>
#include <chrono>
#include <ctime>
#include <vector>

#include "rold/trainer/policy.h"
#include "rold/trainer/train.h"

namespace rold::trainer {

namespace {
double now_ms(bool cpu) {
  if (cpu) {
    timespec ts;
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
    return double(ts.tv_sec) * 1e3 + double(ts.tv_nsec) * 1e-6;
  }
  return std::chrono::duration<double, std::milli>(
             std::chrono::steady_clock::now().time_since_epoch()).count();
}

template <class F>
double median_ms(int steps, bool cpu, F&& f) {
  for (int i = 0; i < 3; ++i) f();
  std::vector<double> t;
  for (int i = 0; i < steps; ++i) {
    const double a = now_ms(cpu);
    f();
    t.push_back(now_ms(cpu) - a);
  }
  std::sort(t.begin(), t.end());
  return t[t.size() / 2];
}

// Synthetic batch for a config.
struct Batch {
  std::vector<float> actions, img, lang, noise, z, t, eps, eps_act;
  Inputs<float> in;
  Batch(const ModelConfig& c, int B) {
    Rng rng(1);
    actions.resize(size_t(B) * c.h * c.A);
    img.resize(size_t(B) * c.n_img * c.F);
    lang.resize(size_t(B) * c.T);
    noise.resize(size_t(B) * c.dz);
    z.resize(size_t(B) * c.dz);
    eps.resize(size_t(B) * c.dz);
    eps_act.resize(actions.size());
    for (auto* v : {&actions, &img, &lang, &noise, &z, &eps, &eps_act})
      for (auto& x : *v) x = float(rng.normal() * 0.5);
    for (int b = 0; b < B; ++b) t.push_back(float((b * 37) % 1000));
    in.B = B;
    in.actions = actions.data();
    in.img = img.data();
    in.lang = lang.data();
  }
};

// Matrix-product FLOPs of one forward pass per sample (2 per multiply-add), by token counts.
double forward_flops_per_sample(const ModelConfig& c) {
  const double d = c.d, d2 = d * d;
  const double enc = 24 * d2;  // per token: qkv 6d^2, out 2d^2, ff 16d^2
  const int no = c.n_obs();
  const double obs = c.n_img * (2.0 * c.F * (c.F / 4) * 2 + (c.d == c.F ? 0 : 2.0 * c.F * d));
  if (c.kind == "ata" || c.kind == "act") {
    const int te = 1 + c.h + no, tc = no + 1 + (c.task_aware ? 1 : 0);
    const double dec = c.h * (6 * d2 + 2 * d2 + 2 * d2 + 16 * d2) + tc * 4 * d2;  // + kv of memory
    return te * enc * c.enc_layers + tc * enc * c.cond_layers + dec * c.dec_layers + obs;
  }
  const int tt = c.kind == "dp" ? 2 + no + c.h : 3 + no;
  return tt * enc * c.den_layers + obs;
}
}  // namespace

Result<TrainBench> bench_train(const BenchOptions& opt) {
  ROLD_ASSIGN_OR_RETURN(ModelConfig c, ModelConfig::preset_config(opt.preset, opt.kind));
  if (opt.batch < 1 || opt.steps < 1) return invalid_argument("batch and steps must be >= 1");
  ROLD_ASSIGN_OR_RETURN(auto m, Model<float>::create(c));
  Batch b(c, opt.batch);
  StepOptions so;
  so.warmup = 10;
  Optimizer optim(m->params(), so);
  Rng rng(7);
  auto& ps = m->params();
  TrainBench r;
  r.ms_per_step = median_ms(opt.steps, opt.cpu_time, [&] {
    ps.zero_grad();
    if (c.kind == "ata" || c.kind == "act")
      (void)m->ata_loss(b.in, b.noise.data(), true, true, &rng);
    else if (c.kind == "dp")
      (void)m->dp_loss(b.in, b.actions.data(), b.t.data(), b.eps_act.data(), true, true, &rng);
    else
      (void)m->lpg_loss(b.in, b.z.data(), b.t.data(), b.eps.data(), true, true, &rng);
    optim.step(ps);
  });
  r.samples_per_s = opt.batch * 1000.0 / r.ms_per_step;
  r.gflops = 3.0 * forward_flops_per_sample(c) * opt.batch / (r.ms_per_step * 1e6);
  r.trainable_params = ps.num_trainable();
  return r;
}

Result<InferBench> bench_infer(const BenchOptions& opt) {
  if (opt.kind != "lpg" && opt.kind != "dp") return invalid_argument("bench infer needs kind lpg or dp");
  ROLD_ASSIGN_OR_RETURN(ModelConfig c, ModelConfig::preset_config(opt.preset, opt.kind));
  ROLD_ASSIGN_OR_RETURN(auto m, Model<float>::create(c));
  Batch b(c, opt.batch);
  InferBench r;
  std::vector<float> e(size_t(opt.batch) * c.h * c.A), a(size_t(opt.batch) * c.h * c.A);
  std::vector<float> x(opt.kind == "lpg" ? b.z : b.eps_act);
  r.ms_per_denoise_step = median_ms(opt.steps, opt.cpu_time, [&] {
    if (opt.kind == "lpg")
      m->lpg_epsilon(b.in, x.data(), b.t.data(), e.data());
    else
      m->dp_epsilon(b.in, x.data(), b.t.data(), e.data());
  });
  SampleOptions so;
  so.steps = 50;
  const int chunk_steps = std::max(3, opt.steps / 4);
  r.ms_ddim50_chunk = median_ms(chunk_steps, opt.cpu_time, [&] { (void)predict_actions(*m, b.in, so, a.data()); });
  so.sampler = Sampler::kOde;
  so.tol = 1e-3;
  r.ms_ode_chunk = median_ms(chunk_steps, opt.cpu_time, [&] {
    auto st = predict_actions(*m, b.in, so, a.data());
    if (st.ok()) r.ode_evals = st->network_evals;
  });
  return r;
}

}  // namespace rold::trainer
