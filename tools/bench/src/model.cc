#include "rold/bench/model.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <cstdio>
#include <memory>
#include <thread>
#include <tuple>
#include <utility>
#include <vector>

#include "timing.h"
#include "rold/shards/comm.h"
#include "rold/trainer/checkpoint.h"
#include "rold/trainer/infer.h"
#include "rold/trainer/policy.h"
#include "rold/trainer/train.h"

namespace rold::bench {

// What the benches drive: trainer's public API only.
using trainer::DataParallel;
using trainer::InferSession;
using trainer::Inputs;
using trainer::load_model;
using trainer::Model;
using trainer::ModelConfig;
using trainer::ModelKind;
using trainer::model_kind_name;
using trainer::is_autoencoder;
using trainer::Optimizer;
using trainer::Policy;
using trainer::Rng;
using trainer::SampleOptions;
using trainer::Sampler;
using trainer::SampleStats;
using trainer::set_compute_threads;
using trainer::slice_rows;
using trainer::StepOptions;

namespace {
template <class F>
double median_ms(int steps, bool cpu, F&& f) {
  for (int i = 0; i < 3; ++i) f();
  std::vector<double> t;
  for (int i = 0; i < steps; ++i) {
    const double a = now_ms(cpu);
    f();
    t.push_back(now_ms(cpu) - a);
  }
  return median(std::move(t));
}

// Synthetic batch for a config.
struct Batch {
  std::vector<float> actions, img, state, lang, noise, z, t, eps, eps_act;
  Inputs<float> in;
  Batch(const ModelConfig& c, int B) {
    Rng rng(1);
    actions.resize(size_t(B) * c.h * c.A);
    img.resize(size_t(B) * c.n_img * c.F);
    state.resize(size_t(B) * c.S);
    lang.resize(size_t(B) * c.T);
    noise.resize(size_t(B) * c.dz);
    z.resize(size_t(B) * c.dz);
    eps.resize(size_t(B) * c.dz);
    eps_act.resize(actions.size());
    for (auto* v : {&actions, &img, &state, &lang, &noise, &z, &eps, &eps_act})
      for (auto& x : *v) x = float(rng.normal() * 0.5);
    for (int b = 0; b < B; ++b) t.push_back(float((b * 37) % 1000));
    in.B = B;
    in.actions = actions.data();
    in.img = img.data();
    in.state = state.data();
    in.lang = lang.data();
  }
};

// Matrix-product FLOPs of one forward pass per sample (2 per multiply-add), by token counts.
double forward_flops_per_sample(const ModelConfig& c) {
  const double d = c.d, d2 = d * d;
  const double enc = 24 * d2;  // per token: qkv 6d^2, out 2d^2, ff 16d^2
  const int no = c.n_obs();
  const double obs = c.n_img * (2.0 * c.F * (c.F / 4) * 2 + (c.d == c.F ? 0 : 2.0 * c.F * d));
  if (is_autoencoder(c.kind) || c.kind == ModelKind::kLisa) {
    const int te = 1 + c.h + no, tc = no + 1 + (c.task_aware ? 1 : 0);
    const double dec = c.h * (6 * d2 + 2 * d2 + 2 * d2 + 16 * d2) + tc * 4 * d2;  // + kv of memory
    // lisa's code predictor: a conditioner pass without the z token
    const int code_pass = c.kind == ModelKind::kLisa ? tc - 1 : 0;
    return te * enc * c.enc_layers + (tc + code_pass) * enc * c.cond_layers + dec * c.dec_layers + obs;
  }
  const int tt = c.kind == ModelKind::kDp ? 2 + no + c.h : 3 + no;
  return tt * enc * c.den_layers + obs;
}
}  // namespace

Result<TrainBench> bench_train(const BenchOptions& opt) {
  ROLD_ASSIGN_OR_RETURN(ModelConfig c, ModelConfig::preset_config(opt.preset, opt.kind));
  if (opt.batch < 1 || opt.steps < 1) return invalid_argument("batch and steps must be >= 1");
  shards::Comm* comm = opt.mpi ? &shards::Comm::world() : nullptr;
  const int ranks = comm ? comm->size() : 1;
  if (opt.batch < ranks)
    return invalid_argument("--batch " + std::to_string(opt.batch) + " is smaller than the " + std::to_string(ranks) +
                            " ranks");
  ROLD_ASSIGN_OR_RETURN(auto m, Model<float>::create(c));
  Batch b(c, opt.batch);
  StepOptions so;
  so.warmup = 10;
  Optimizer optim(m->params(), so);
  const int threads = opt.threads > 0 ? opt.threads : int(std::max(1u, std::thread::hardware_concurrency()));
  set_compute_threads(1);
  DataParallel replicas(*m, threads, comm);
  replicas.set_allreduce_bucket(size_t(std::max(1.0, opt.bucket_mib * 1048576.0 / sizeof(float))));
  Rng rng(7);
  auto& ps = m->params();
  TrainBench r;
  r.threads = threads;
  r.ranks = ranks;
  Status failed;
  auto step = [&] {
    ps.zero_grad();
    auto l = replicas.run(opt.batch, rng, true, [&](Model<float>& rm, int b0, int b1, Rng& rr) {
      const Inputs<float> in = slice_rows(b.in, c, b0, b1);
      DataParallel::Losses l;
      if (is_autoencoder(c.kind))
        l.loss = rm.ata_loss(in, b.noise.data() + size_t(b0) * c.dz, true, true, &rr);
      else if (c.kind == ModelKind::kLisa)
        l.loss = rm.lisa_loss(in, true, true, &rr);
      else if (c.kind == ModelKind::kDp)
        l.loss = rm.dp_loss(in, b.actions.data() + size_t(b0) * c.h * c.A, b.t.data() + b0,
                            b.eps_act.data() + size_t(b0) * c.h * c.A, true, true, &rr);
      else
        l.loss = rm.lpg_loss(in, b.z.data() + size_t(b0) * c.dz, b.t.data() + b0, b.eps.data() + size_t(b0) * c.dz,
                             true, true, &rr);
      return l;
    });
    if (!l.ok() && failed.ok()) failed = l.status();
    optim.step(ps);
  };
  if (comm) ROLD_RETURN_IF_ERROR(comm->barrier());
  for (int i = 0; i < 3; ++i) step();
  std::vector<double> total, reduce;
  for (int i = 0; i < opt.steps; ++i) {
    const double a = now_ms(opt.cpu_time);
    step();
    total.push_back(now_ms(opt.cpu_time) - a);
    reduce.push_back(replicas.last_comm().allreduce_seconds * 1000.0);
  }
  ROLD_RETURN_IF_ERROR(failed);
  if (comm && ranks > 1) {  // the same buckets alone, after a barrier: transfer without waiting
    std::vector<double> alone;
    float* g = ps.grads().data();
    const size_t n = ps.num_trainable(), bucket = size_t(std::max(1.0, opt.bucket_mib * 1048576.0 / sizeof(float)));
    for (int i = 0; i < opt.steps; ++i) {
      ROLD_RETURN_IF_ERROR(comm->barrier());
      const double a = now_ms(false);
      for (size_t k = 0; k < n; k += bucket) ROLD_RETURN_IF_ERROR(comm->allreduce_sum(g + k, std::min(bucket, n - k)));
      alone.push_back(now_ms(false) - a);
    }
    r.ms_allreduce_alone = median(std::move(alone));
  }
  std::vector<double> compute(total.size());
  for (size_t i = 0; i < total.size(); ++i) compute[i] = total[i] - reduce[i];
  r.ms_per_step = median(std::move(total));
  r.ms_compute = median(std::move(compute));
  r.ms_allreduce = median(std::move(reduce));
  r.allreduce_bytes = replicas.last_comm().allreduce_bytes;
  r.allreduce_messages = replicas.last_comm().messages;
  r.max_ms_compute = r.ms_compute;
  r.max_ms_allreduce = r.ms_allreduce;
  if (comm && ranks > 1) {  // the slowest rank's medians, on every rank
    double t[2] = {r.ms_compute, r.ms_allreduce};
    auto parts = comm->gather(std::string(reinterpret_cast<const char*>(t), sizeof t), 0);
    if (!parts.ok()) return parts.status();
    for (const auto& p : *parts) {
      double u[2];
      std::memcpy(u, p.data(), sizeof u);
      r.max_ms_compute = std::max(r.max_ms_compute, u[0]);
      r.max_ms_allreduce = std::max(r.max_ms_allreduce, u[1]);
    }
  }
  r.samples_per_s = opt.batch * 1000.0 / r.ms_per_step;
  r.gflops = 3.0 * forward_flops_per_sample(c) * opt.batch / (r.ms_per_step * 1e6);
  r.trainable_params = ps.num_trainable();
  return r;
}

Result<InferBench> bench_infer(const BenchOptions& opt) {
  std::unique_ptr<Model<float>> m;
  if (opt.checkpoint.empty()) {
    ROLD_ASSIGN_OR_RETURN(ModelConfig pc, ModelConfig::preset_config(opt.preset, opt.kind));
    ROLD_ASSIGN_OR_RETURN(m, Model<float>::create(pc));
  } else {
    ROLD_ASSIGN_OR_RETURN(m, load_model(opt.checkpoint));
  }
  const ModelConfig& c = m->config();
  if (c.kind != ModelKind::kLpg && c.kind != ModelKind::kDp)
    return invalid_argument("bench infer needs kind lpg or dp");
  const int B = opt.batch;
  Batch b(c, B);
  const bool lpg = c.kind == ModelKind::kLpg;
  InferBench r;
  std::vector<float> e(size_t(B) * c.h * c.A), a(size_t(B) * c.h * c.A);
  std::vector<float> x(lpg ? b.z : b.eps_act);
  if (InferSession::supports(c, B)) {
    const double t0 = now_ms(opt.cpu_time);
    InferSession session(*m, B, opt.threads);
    r.ms_session = now_ms(opt.cpu_time) - t0;
    session.set_condition(b.in);
    r.ms_step = median_ms(opt.steps, opt.cpu_time, [&] {
      if (lpg)
        session.lpg_epsilon(x.data(), b.t[0], e.data());
      else
        session.dp_epsilon(x.data(), b.t[0], e.data());
    });
    if (lpg) r.ms_decode = median_ms(opt.steps, opt.cpu_time, [&] { session.ata_decode(x.data(), a.data()); });
  }
  // After the session: OpenBLAS's threads keep spinning for a while after the reference's
  // products and took the session's second core (a 2-thread step timed 2.9 instead of 1.0 ms).
  r.ms_step_reference = median_ms(opt.steps, opt.cpu_time, [&] {
    if (lpg)
      m->lpg_epsilon(b.in, x.data(), b.t.data(), e.data());
    else
      m->dp_epsilon(b.in, x.data(), b.t.data(), e.data());
  });
  if (r.ms_step == 0) r.ms_step = r.ms_step_reference;
  // As a control loop predicts: one Policy, so the session is made once, not timed per chunk.
  Policy policy(*m);
  auto predict = [&](SampleOptions so) {
    so.threads = opt.threads;
    return policy.predict(b.in, so, a.data());
  };
  auto chunk_ms = [&](const SampleOptions& so) {
    return median_ms(opt.steps, opt.cpu_time, [&] { (void)predict(so); });
  };
  SampleOptions ddim;
  ddim.steps = 50;
  SampleOptions ddim_ref = ddim;
  ddim_ref.fast_path = false;
  r.ms_ddim50 = chunk_ms(ddim);
  r.ms_ddim50_reference = chunk_ms(ddim_ref);
  SampleOptions ode;
  ode.sampler = Sampler::kOde;
  if (!opt.sweep) return r;
  r.ms_ode = chunk_ms(ode);
  ROLD_ASSIGN_OR_RETURN(SampleStats ode_stats, predict(ode));
  r.ode_evals = ode_stats.network_evals;

  // Error against DDIM-1000 over seeds, for a sweep of settings of each sampler.
  const int kSeeds = 4;
  std::vector<std::vector<float>> ref(kSeeds);
  for (int sd = 0; sd < kSeeds; ++sd) {
    SampleOptions so;
    so.steps = 1000;
    so.seed = uint64_t(sd);
    ROLD_RETURN_IF_ERROR(predict(so).status());
    ref[sd] = a;
  }
  auto error = [&](SampleOptions so, long* evals) -> Result<double> {
    double err = 0;
    for (int sd = 0; sd < kSeeds; ++sd) {
      so.seed = uint64_t(sd);
      ROLD_ASSIGN_OR_RETURN(SampleStats st, predict(so));
      *evals = st.network_evals;
      for (size_t i = 0; i < a.size(); ++i) err += std::abs(a[i] - ref[sd][i]);
    }
    return err / (kSeeds * double(a.size()));
  };
  long evals = 0;
  for (int steps : {10, 20, 50, 100}) {
    SampleOptions so;
    so.steps = steps;
    ROLD_ASSIGN_OR_RETURN(double err, error(so, &evals));
    r.sweep.push_back({"ddim", double(steps), evals, err});
    if (steps == 50) r.err_ddim50 = err;
  }
  // Settings from cheap to accurate; the first within DDIM-50's error is timed.
  for (auto [sampler, settings, out] :
       {std::tuple{Sampler::kOde,
                   std::vector<double>{1, 0.3, 0.1, 0.07, 0.05, 0.04, 0.03, 0.02, 1e-2, 3e-3, 1e-3, 3e-4, 1e-4},
                   &r.ode},
        std::tuple{Sampler::kDpm2m, std::vector<double>{5, 8, 10, 12, 15, 20, 25, 30, 40, 50}, &r.dpm2m}}) {
    SampleOptions so;
    so.sampler = sampler;
    for (double v : settings) {
      if (sampler == Sampler::kOde)
        so.tol = v;
      else
        so.steps = int(v);
      ROLD_ASSIGN_OR_RETURN(double err, error(so, &evals));
      r.sweep.push_back({sampler == Sampler::kOde ? "ode" : "dpm2m", v, evals, err});
      *out = {err <= r.err_ddim50, v, evals, err, 0.0};
      if (out->matched) break;
    }
    out->ms = chunk_ms(so);
  }
  return r;
}

namespace {
// The first line of both reports.
void print_header(const BenchOptions& o, const char* what) {
  std::printf("rold bench %s: %s, batch %d, median of %d runs (%s time)\n", what,
              o.checkpoint.empty() ? (std::string(model_kind_name(o.kind)) + " " + o.preset).c_str() : o.checkpoint.c_str(), o.batch, o.steps,
              o.cpu_time ? "CPU" : "wall");
}
}  // namespace

Status run_train_bench(const BenchOptions& o) {
  const bool root = !o.mpi || shards::Comm::world().is_root();  // one report per job
  if (root) print_header(o, "train");
  ROLD_ASSIGN_OR_RETURN(TrainBench r, bench_train(o));
  if (!root) return {};
  std::printf(
      "  %zu trainable parameters, %d data-parallel replica%s\n  %8.2f ms per step, %8.1f samples/s, %6.1f GFLOP/s\n",
      r.trainable_params, r.threads, r.threads == 1 ? "" : "s", r.ms_per_step, r.samples_per_s, r.gflops);
  if (o.mpi) {
    const double ms_per_sample = r.max_ms_compute * r.ranks * r.threads / o.batch;
    std::printf(
        "  mpi: %d rank%s x %d thread%s, global batch %d (%d-%d rows per rank)\n"
        "  compute   %8.2f ms per step (rank 0; slowest rank %.2f): %.3f ms per sample and core\n"
        "  allreduce %8.3f ms per step (rank 0; slowest rank %.3f): %zu bytes in %d message%s (buckets of %g MiB)\n",
        r.ranks, r.ranks == 1 ? "" : "s", r.threads, r.threads == 1 ? "" : "s", o.batch, o.batch / r.ranks,
        (o.batch + r.ranks - 1) / r.ranks, r.ms_compute, r.max_ms_compute, ms_per_sample, r.ms_allreduce,
        r.max_ms_allreduce, r.allreduce_bytes, r.allreduce_messages, r.allreduce_messages == 1 ? "" : "s",
        o.bucket_mib);
    if (r.ranks == 1)
      std::printf("  (one process: no MPI_Allreduce; run under mpirun -np N for N ranks)\n");
    else
      std::printf("  allreduce %8.3f ms of the gradient buckets alone after a barrier (the step's figure also "
                  "waits for the slowest rank)\n",
                  r.ms_allreduce_alone);
  }
  return {};
}

Status run_infer_bench(const BenchOptions& o) {
  print_header(o, "infer");
  ROLD_ASSIGN_OR_RETURN(InferBench r, bench_infer(o));
  std::printf("  one denoising step:     %8.3f ms  (reference forward %8.3f ms)\n", r.ms_step, r.ms_step_reference);
  if (r.ms_decode > 0)
    std::printf("  ATA decode of a chunk:  %8.3f ms  (session made once per model in %.1f ms)\n", r.ms_decode,
                r.ms_session);
  std::printf("  DDIM-50 chunk:          %8.2f ms  (reference forward %8.2f ms)\n", r.ms_ddim50, r.ms_ddim50_reference);
  if (!o.sweep) return {};
  std::printf("  ODE chunk (tol %g):     %8.2f ms, %ld network evaluations\n", SampleOptions{}.tol, r.ms_ode,
              r.ode_evals);
  std::printf("  action error vs DDIM-1000 (mean |a - a_ref|, 4 seeds): DDIM-50 %.3g\n", r.err_ddim50);
  for (const auto& [name, m] : {std::pair{"ODE (SUNDIALS)", &r.ode}, std::pair{"DPM-Solver++(2M)", &r.dpm2m}})
    std::printf("  %-17s %s DDIM-50's error at %s %g: %ld evaluations, error %.3g, %8.2f ms (%.0f%% of DDIM-50)\n",
                name, m->matched ? "matches" : "does NOT reach", m == &r.ode ? "tol" : "steps", m->setting, m->evals,
                m->err, m->ms, 100.0 * m->ms / r.ms_ddim50);
  std::printf("  sweep (sampler setting: evaluations, error):");
  for (const auto& p : r.sweep) std::printf(" %s %g: %ld, %.3g;", p.sampler.c_str(), p.setting, p.evals, p.err);
  std::printf("\n");
  return {};
}

}  // namespace rold::bench
