// Timing of training steps and inference for `rold bench train` / `rold bench infer` (the
// CLI lives in tools/; this is the library side). Medians over timed steps after warm-up.
#pragma once

#include <string>

#include "rold/shards/status.h"

namespace rold::trainer {

struct BenchOptions {
  std::string preset = "tiny";  // paper | small | tiny
  std::string kind = "ata";     // ata | lpg | dp
  int batch = 256;
  int steps = 20;               // timed steps (median), after 3 warm-up steps
  bool cpu_time = false;        // process CPU time instead of wall time (loaded machines)
};

struct TrainBench {
  double ms_per_step = 0;       // forward + backward + clip + Adam
  double samples_per_s = 0;
  double gflops = 0;            // achieved, from the counted matrix-product FLOPs
  size_t trainable_params = 0;
};
Result<TrainBench> bench_train(const BenchOptions& opt);

struct InferBench {
  double ms_per_denoise_step = 0;  // one epsilon evaluation at batch `batch`
  double ms_ddim50_chunk = 0;      // DDIM-50 + ATA decode (lpg) or DDIM-50 (dp)
  double ms_ode_chunk = 0;         // ODE sampler (tol 1e-3)
  long ode_evals = 0;
};
Result<InferBench> bench_infer(const BenchOptions& opt);

}  // namespace rold::trainer
