// Timing of training steps and inference (not a test; build target trainer_bench).
//   trainer_bench [preset] [batch] [steps]     e.g. trainer_bench tiny 256 20
// Prints the median over `steps` timed iterations after 3 warm-up ones.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <string>
#include <vector>

#include "rold/trainer/optim.h"
#include "rold/trainer/policy.h"

using namespace rold::trainer;

namespace {
// ROLD_BENCH_CPU_TIME=1: process CPU time instead of wall time (a loaded, shared machine).
double now_ms() {
  static const bool cpu = std::getenv("ROLD_BENCH_CPU_TIME") != nullptr;
  if (cpu) {
    timespec ts;
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
    return ts.tv_sec * 1e3 + ts.tv_nsec * 1e-6;
  }
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now().time_since_epoch()).count();
}
template <class F>
double median_ms(int steps, F f) {
  for (int i = 0; i < 3; ++i) f();
  std::vector<double> t;
  for (int i = 0; i < steps; ++i) {
    const double a = now_ms();
    f();
    t.push_back(now_ms() - a);
  }
  std::sort(t.begin(), t.end());
  return t[t.size() / 2];
}
}  // namespace

int main(int argc, char** argv) {
  tune_process_allocator();
  const std::string preset = argc > 1 ? argv[1] : "tiny";
  const int B = argc > 2 ? std::atoi(argv[2]) : 256;
  const int steps = argc > 3 ? std::atoi(argv[3]) : 20;
  auto ac = ModelConfig::preset_config(preset, "ata");
  if (!ac.ok()) {
    std::fprintf(stderr, "%s\n", ac.status().to_string().c_str());
    return 2;
  }
  ModelConfig c = *ac;
  Rng rng(1);
  std::vector<float> actions(size_t(B) * c.h * c.A), img(size_t(B) * c.n_img * c.F), lang(size_t(B) * c.T),
      noise(size_t(B) * c.dz), z(size_t(B) * c.dz), t(B), eps(size_t(B) * c.dz);
  for (auto* v : {&actions, &img, &lang, &noise, &z, &eps})
    for (auto& x : *v) x = float(rng.normal() * 0.5);
  for (int b = 0; b < B; ++b) t[b] = float((b * 37) % 1000);
  Inputs<float> in;
  in.B = B;
  in.actions = actions.data();
  in.img = img.data();
  in.lang = lang.data();

  for (const char* kind : {"ata", "lpg"}) {
    ModelConfig mc = c;
    mc.kind = kind;
    auto m = Model<float>::create(mc).value();
    Adam adam(m->params().num_trainable(), {});
    auto& ps = m->params();
    const double ms = median_ms(steps, [&] {
      ps.zero_grad();
      if (mc.kind == "ata")
        m->ata_loss(in, noise.data(), true, true, &rng);
      else
        m->lpg_loss(in, z.data(), t.data(), eps.data(), true, true, &rng);
      clip_grad_norm(ps.grads().data(), ps.num_trainable(), 1.0);
      adam.step(ps.values().data(), ps.grads().data(), 1e-4);
    });
    std::printf("%s %s d=%d batch %d: train step %.2f ms, %.1f samples/s (%zu trainable params)\n",
                kind, preset.c_str(), mc.d, B, ms, B * 1000.0 / ms, ps.num_trainable());
    if (mc.kind == "lpg") {
      Inputs<float> one = in;
      one.B = 1;
      std::vector<float> e(c.dz), a(size_t(c.h) * c.A);
      const double step1 = median_ms(steps, [&] { m->lpg_epsilon(one, z.data(), t.data(), e.data()); });
      SampleOptions o;
      o.steps = 50;
      const double chunk = median_ms(std::max(5, steps / 4), [&] { (void)predict_actions(*m, one, o, a.data()); });
      o.sampler = Sampler::kOde;
      o.tol = 1e-3;
      long evals = 0;
      const double ode = median_ms(std::max(5, steps / 4), [&] {
        auto st = predict_actions(*m, one, o, a.data());
        if (st.ok()) evals = st->network_evals;
      });
      std::printf("lpg %s batch 1: denoising step %.3f ms, DDIM-50 chunk %.2f ms, ODE(tol 1e-3) chunk %.2f ms (%ld evals)\n",
                  preset.c_str(), step1, chunk, ode, evals);
    }
  }
  return 0;
}
