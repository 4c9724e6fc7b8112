// One optimisation step over a model's contiguous gradient buffer (clip, Adam/AdamW with the
// cosine schedule, optional EMA), and the LPG's initialisation from a trained ATA.
#pragma once

#include <algorithm>
#include <cstdint>
#include <functional>
#include <memory>
#include <vector>

#include "rold/shards/comm.h"
#include "rold/shards/status.h"
#include "rold/trainer/models.h"
#include "rold/trainer/optim.h"
#include "rold/trainer/team.h"

namespace rold::trainer {

struct StepOptions {
  double peak_lr = 1e-4, min_lr = 0.0;
  int64_t warmup = 1000, total = 100000;
  double clip_norm = 1.0;   // <= 0: no clipping
  // 0: no EMA. Else the shadow follows the weights with decay min(ema_decay, 1 - (1 + t)^-0.75)
  // after t earlier steps (diffusion_policy's EMAModel warm-up: short runs still average), and
  // the run's checkpoints, validation and evaluation use the shadow (docs/training.md).
  double ema_decay = 0.0;
  AdamOptions adam;
};

// Optimizer state for one model: Adam moments, the EMA shadow, the step count.
class Optimizer {
 public:
  Optimizer(const ParamStore<float>& ps, const StepOptions& opt);
  // Applies the gradients currently in ps.grads() (e.g. after an MPI_Allreduce of that one
  // buffer); returns the gradient norm before clipping. Does not zero the gradients.
  double step(ParamStore<float>& ps);
  double lr() const;  // learning rate of the next step
  Adam& adam() { return adam_; }
  const Adam& adam() const { return adam_; }
  Ema& ema() { return ema_; }
  const Ema& ema() const { return ema_; }
  bool has_ema() const { return opt_.ema_decay > 0; }
  const StepOptions& options() const { return opt_; }

 private:
  StepOptions opt_;
  Adam adam_;
  Ema ema_;
};

// ---- data parallelism: threads on one machine, ranks of an MPI job ----------------------
// A batch split by rows between `threads` replicas of a model, one per thread, each with
// single-threaded matrix products. At d=128 the products of a step (a few thousand rows by
// 128-512 columns) are too small for two BLAS threads: a quarter of the step went to the
// second thread waiting, and the row-wise work (LayerNorm, GELU, softmax, dropout) ran on one
// core. Replica 0 is the model itself; the others are built from its configuration and take
// its parameter values before every run. Each replica evaluates its rows as a slice of the
// batch (slice_rows: normalised by the whole batch, the whole batch's dropout masks), so
// their losses and gradients add up to the whole batch's, to float rounding, whatever the
// thread count; the sums run in replica order (bit-identical for a given thread count).
//
// With a process group of N > 1 ranks (shards::Comm, an MPI job), every rank holds the same
// batch and the same model and evaluates rows [B r / N, B (r + 1) / N) of it, split between
// its threads as above; after the threads' sum, the gradient buffer is summed over the ranks
// with MPI_Allreduce in buckets of kAllreduceBucket floats (set_allreduce_bucket), and the losses with it. Every
// rank then holds the whole batch's losses and gradients (the 1-process values to float
// rounding; bit-identical for a given N and thread count), and the same optimizer step keeps
// the ranks' models equal without sending weights.
class DataParallel {
 public:
  // comm: the ranks to sum over; nullptr or a one-process group: this process alone.
  DataParallel(Model<float>& model, int threads, shards::Comm* comm = nullptr);
  int size() const { return team_.size(); }
  int ranks() const { return comm_ ? comm_->size() : 1; }
  // floats (32 MiB), the default: the sum does not overlap the backward pass, so a bucket
  // only adds a per-message latency; 32 MiB keeps a few of them (docs/scale-out.md).
  static constexpr size_t kAllreduceBucket = size_t(8) << 20;
  void set_allreduce_bucket(size_t floats) { bucket_ = std::max<size_t>(1, floats); }
  struct Losses {
    double loss = 0, mse = 0, kl = 0;
    double vq = 0, ce = 0, accuracy = 0;  // lisa (LisaTerms)
  };
  // f(replica, b0, b1, rng) evaluates rows [b0, b1) of the batch (inputs from slice_rows) and
  // returns their share of the losses; run() sums them (over the ranks too). With `backward`,
  // the replicas' gradients are added into the model's buffer, which the caller zeroes as for
  // one model. Every replica gets a copy of rng (they draw the same dropout keys); rng ends
  // as after one pass over the whole batch. Calls of f run concurrently: f writes only its
  // rows. A rank left without rows (B < ranks) calls no f; with `backward` that is an
  // InvalidArgument (its rng would fall behind), which RunConfig::validate prevents.
  using Slice = std::function<Losses(Model<float>& replica, int b0, int b1, Rng& rng)>;
  Result<Losses> run(int B, Rng& rng, bool backward, const Slice& f);
  // This rank's rows of a batch of B: [first, last).
  std::pair<int, int> rank_rows(int B) const;

  // What the last run() spent in the ranks' sum (0 in a one-process group), for the bench.
  struct CommStats {
    double allreduce_seconds = 0;  // the gradient buckets and the losses
    size_t allreduce_bytes = 0;    // payload per rank
    int messages = 0;
  };
  const CommStats& last_comm() const { return stats_; }

 private:
  Model<float>& model_;
  std::vector<std::unique_ptr<Model<float>>> replicas_;  // members 1..threads-1
  ThreadTeam team_;
  shards::Comm* comm_ = nullptr;
  size_t bucket_ = kAllreduceBucket;
  CommStats stats_;
};

// OpenBLAS / Eigen threads for the matrix products (deterministic for a given count). A
// DataParallel with more than one thread wants 1.
void set_compute_threads(int n);

// Copies a trained ATA into an LPG: every ATA tensor to `autoencoder.<name>`, and the ATA's
// img_emb / low_dim_emb into the LPG's own (model.md: "initialised from the ATA's").
Status init_lpg_from_ata(Model<float>& lpg, const Model<float>& ata);

}  // namespace rold::trainer
