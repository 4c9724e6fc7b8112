// Tiny models for the tests that save, load, train or evaluate one.
#pragma once

#include "rold/trainer/models.h"

namespace rold::trainer::testing_support {

// The sizes a test chooses; everything else keeps ModelConfig's default.
struct ModelSizes {
  int d, heads, dz, h, F, T, S = 0;
};

// A model of `kind` of the given sizes with one layer in each of its stacks (z encoder,
// conditioner, decoder, denoiser).
inline ModelConfig one_layer_config(ModelKind kind, const ModelSizes& s) {
  return {.kind = kind,
          .d = s.d,
          .heads = s.heads,
          .enc_layers = 1,
          .cond_layers = 1,
          .dec_layers = 1,
          .den_layers = 1,
          .dz = s.dz,
          .h = s.h,
          .F = s.F,
          .T = s.T,
          .S = s.S,
          .task_aware = kind == ModelKind::kAct || kind == ModelKind::kLisa};  // both read the instruction
}

}  // namespace rold::trainer::testing_support
