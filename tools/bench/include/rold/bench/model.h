// `rold bench train` and `rold bench infer`: training steps and sampling of a model of a
// preset (random weights) or of a checkpoint, timed through trainer's public API. Every
// figure is the upper median of `steps` timed runs after 3 warm-up runs.
#pragma once

#include <cstddef>
#include <string>
#include <vector>

#include "rold/shards/status.h"
#include "rold/trainer/model_kind.h"

namespace rold::bench {

// ---- options --------------------------------------------------------------------------

struct BenchOptions {
  std::string preset = "tiny";  // paper | small | tiny
  trainer::ModelKind kind = trainer::ModelKind::kAta;  // ata | act | lisa | lpg | dp (infer: lpg | dp)
  int batch = 256;
  int steps = 20;          // timed runs (median), after 3 warm-up runs
  bool cpu_time = false;   // process CPU time instead of wall time (loaded machines)
  std::string checkpoint;  // infer: this model.safetensors instead of random weights
  int threads = 0;         // infer: inference-session threads (0 = one); train: data-parallel
                           // replicas, one thread each (0 = the hardware's threads)
  bool sweep = true;       // infer: also the ODE chunk and the samplers' error sweep
  // train: data-parallel over the ranks of the MPI job this process belongs to (mpirun -np N
  // rold bench train --mpi): `batch` is the global batch, each rank computes its share, the
  // gradients are summed with MPI_Allreduce in buckets of bucket_mib MiB.
  bool mpi = false;
  double bucket_mib = 32;  // DataParallel::kAllreduceBucket
};

// ---- training steps -------------------------------------------------------------------

struct TrainBench {
  double ms_per_step = 0;  // forward + backward + clip + Adam
  double samples_per_s = 0;
  double gflops = 0;  // achieved, from the counted matrix-product FLOPs
  size_t trainable_params = 0;
  int threads = 1;  // data-parallel replicas (per rank)
  // --mpi: medians over the timed steps, this rank's; the slowest rank's as max_*.
  int ranks = 1;
  double ms_compute = 0;    // the step without the ranks' sum: forward, backward, thread sum, Adam
  double ms_allreduce = 0;  // the gradient buckets' and the losses' MPI_Allreduce
  double max_ms_compute = 0, max_ms_allreduce = 0;
  double ms_allreduce_alone = 0;  // the same buckets after a barrier: the transfer, no waiting
  size_t allreduce_bytes = 0;  // payload per rank per step
  int allreduce_messages = 0;
};
// Times forward + backward + clip + Adam on a synthetic batch of the preset's model.
Result<TrainBench> bench_train(const BenchOptions& opt);
// Prints the `rold bench train` report of bench_train to stdout.
Status run_train_bench(const BenchOptions& opt);

// ---- sampling -------------------------------------------------------------------------

// Action error = mean |a - a_ref| over the decoded chunk, averaged over seeds, a_ref from
// DDIM-1000 from the same initial noise. "reference" = the training-path forward every step
// (Model::lpg_epsilon / dp_epsilon), the path before the inference session existed.
struct InferBench {
  double ms_step_reference = 0;  // one epsilon evaluation at batch `batch`
  double ms_step = 0;            // the same on the inference session (lpg, batch <= 2)
  double ms_session = 0;         // making the session (packing the weights), once per model
  double ms_decode = 0;          // the session's ATA decode of one chunk
  double ms_ddim50_reference = 0;
  double ms_ddim50 = 0;  // DDIM-50 + ATA decode (lpg) or DDIM-50 (dp)
  double ms_ode = 0;     // SUNDIALS ODE sampler at SampleOptions' default tolerance
  long ode_evals = 0;
  double err_ddim50 = 0;
  // The cheapest ODE tolerance / DPM-Solver++(2M) step count of a sweep whose error is at most
  // DDIM-50's (matched false: none was; the most accurate setting is reported).
  struct Matched {
    bool matched = false;
    double setting = 0;  // tolerance or steps
    long evals = 0;
    double err = 0;
    double ms = 0;
  };
  Matched ode, dpm2m;
  struct Point {
    std::string sampler;
    double setting;
    long evals;
    double err;
  };
  std::vector<Point> sweep;  // every setting tried, for the error-vs-cost table
};
// Times one denoising step, the ATA decode and DDIM-50 chunks of an lpg or dp model, and
// with opt.sweep the ODE chunk and the samplers' error against DDIM-1000.
Result<InferBench> bench_infer(const BenchOptions& opt);
// Prints the `rold bench infer` report of bench_infer to stdout.
Status run_infer_bench(const BenchOptions& opt);

}  // namespace rold::bench
