// Timing tool over trainer/src/bench.cc (not a test; build target trainer_bench):
//   trainer_bench [preset] [batch] [steps] [kind...]   e.g. trainer_bench tiny 256 20 ata lpg
// ROLD_BENCH_CPU_TIME=1 reports process CPU time instead of wall time (loaded machine).
#include <cstdio>
#include <cstdlib>
#include <algorithm>
#include <string>
#include <vector>

#include "rold/trainer/bench.h"
#include "rold/trainer/tensor.h"

using namespace rold::trainer;

int main(int argc, char** argv) {
  tune_process_allocator();
  BenchOptions o;
  o.preset = argc > 1 ? argv[1] : "tiny";
  o.batch = argc > 2 ? std::atoi(argv[2]) : 256;
  o.steps = argc > 3 ? std::atoi(argv[3]) : 20;
  o.cpu_time = std::getenv("ROLD_BENCH_CPU_TIME") != nullptr;
  const char* what = o.cpu_time ? "cpu" : "wall";
  std::vector<std::string> kinds(argv + std::min(argc, 4), argv + argc);
  if (kinds.empty()) kinds = {"ata", "lpg"};
  for (const auto& kind : kinds) {
    o.kind = kind;
    auto t = bench_train(o);
    if (!t.ok()) {
      std::fprintf(stderr, "%s\n", t.status().to_string().c_str());
      return 2;
    }
    std::printf("train %s %s batch %d: %.2f ms/step (%s), %.1f samples/s, %.1f GFLOP/s, %zu params\n",
                o.kind.c_str(), o.preset.c_str(), o.batch, t->ms_per_step, what, t->samples_per_s,
                t->gflops, t->trainable_params);
    if (o.kind == "lpg" || o.kind == "dp") {
      BenchOptions one = o;
      one.batch = 1;
      auto r = bench_infer(one);
      if (!r.ok()) {
        std::fprintf(stderr, "%s\n", r.status().to_string().c_str());
        return 2;
      }
      std::printf(
          "infer %s %s batch 1: step %.3f ms, DDIM-50 chunk %.2f ms, ODE(1e-3) chunk %.2f ms (%ld evals) (%s)\n",
          o.kind.c_str(), o.preset.c_str(), r->ms_step, r->ms_ddim50, r->ms_ode, r->ode_evals, what);
    }
    std::fflush(stdout);
  }
  return 0;
}
