// One optimisation step over a model's contiguous gradient buffer (clip, Adam/AdamW with the
// cosine schedule, optional EMA), and the LPG's initialisation from a trained ATA.
#pragma once

#include <cstdint>

#include "rold/shards/status.h"
#include "rold/trainer/models.h"
#include "rold/trainer/optim.h"

namespace rold::trainer {

struct StepOptions {
  double peak_lr = 1e-4, min_lr = 0.0;
  int64_t warmup = 1000, total = 100000;
  double clip_norm = 1.0;   // <= 0: no clipping
  double ema_decay = 0.0;   // 0: no EMA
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
  const StepOptions& options() const { return opt_; }

 private:
  StepOptions opt_;
  Adam adam_;
  Ema ema_;
};

// Copies a trained ATA into an LPG: every ATA tensor to `autoencoder.<name>`, and the ATA's
// img_emb / low_dim_emb into the LPG's own (model.md: "initialised from the ATA's").
Status init_lpg_from_ata(Model<float>& lpg, const Model<float>& ata);

}  // namespace rold::trainer
