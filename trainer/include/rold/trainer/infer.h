// Eval-mode inference for action prediction (lpg and dp, batch 1-32): no autograd caches, all
// buffers allocated once per session, and matrix products over weights packed once per
// session so that each product streams its matrix at memory bandwidth (a GEMM packs the
// whole matrix per call, which costs more than the product when the left side has a few
// rows). A session runs every network evaluation as one fork of a small thread team that
// splits each product's output columns. Outputs equal the reference forward of models.h to
// float rounding.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <vector>

#include "rold/trainer/models.h"
#include "rold/trainer/team.h"

namespace rold::trainer {

// ---- few-row Linear: y[N,O] = x[N,I] W[O,I]^T + b over a packed W --------------------------
enum class Epilogue {
  kStore,  // y = x W^T + b
  kAdd,    // y += x W^T + b (residual)
  kGelu,   // y = gelu(x W^T + b)
  kLeaky,  // y = leaky_relu(x W^T + b)
};
// W [O, I] (PyTorch layout) repacked for products with few input rows: blocks of kPackCols
// output columns, each stored input-major ([I][kPackCols], zero past O). A product then reads
// the matrix once, front to back, as one stream, and needs no horizontal sums: it runs at
// memory bandwidth, where dot products over W's rows reached a third of it.
constexpr int kPackCols = 64;
inline int packed_blocks(int O) {
  return (O + kPackCols - 1) / kPackCols;
}
inline size_t packed_floats(int O, int I) {
  return size_t(packed_blocks(O)) * kPackCols * I;
}
// dst: packed_floats(O, I) floats, 64-byte aligned.
void pack_weight(float* dst, const float* w, int O, int I);
struct PackedWeight {
  const float* data = nullptr;
  int O = 0, I = 0;
  int blocks() const { return packed_blocks(O); }
};
// The output columns of blocks [k0, k1) (columns k0*kPackCols up to min(O, k1*kPackCols)); y's
// rows are ldy floats apart. b may be nullptr. Each column's sum runs over i in order, so the
// result does not depend on how the blocks are split between threads.
void linear_packed_forward(float* y, int ldy, const float* x, const PackedWeight& w, const float* b, int N, int k0,
                           int k1, Epilogue ep);

// ---- inference session ------------------------------------------------------------------
// For an lpg or dp model and a fixed batch size: set_condition() once per action chunk
// (instruction and observation tokens of the denoiser and, for lpg, of its ATA), then any
// number of lpg_epsilon() (dp_epsilon()) calls (what a sampler evaluates), then, for lpg,
// ata_decode(). The session copies the model's weights into
// its packed layout when it is made (about the size of the LPG's denoiser plus the ATA's
// conditioner and decoder: ~210 MB at d=512, ~13 MB at d=128), so make one per model and
// reuse it for every chunk; weights changed later (training) are not seen.
class InferSession {
 public:
  // True for the kinds this path implements (lpg, dp) at batch 1..kMaxBatch.
  static constexpr int kMaxBatch = 32;
  static bool supports(const ModelConfig& cfg, int B);
  // threads <= 0: one. A second thread takes half of every product's output columns, and each
  // product ends with a barrier: at d=512 two threads halve a step (batch 1: 1.8 -> 0.95 ms on
  // free cores), at d=128 batch 1 the barriers cost more than they save (0.08 ms with one
  // thread), and a partner descheduled by other load stalls every barrier.
  InferSession(Model<float>& model, int B, int threads = 0);
  ~InferSession();

  void set_condition(const Inputs<float>& in);
  // eps [B, dz] = epsilon(z_t [B, dz], t), one timestep for the batch.
  void lpg_epsilon(const float* z_t, float t, float* eps);
  // actions [B, h, A] from z [B, dz] with the frozen ATA.
  void ata_decode(const float* z, float* actions);
  // dp models (set_condition, then any number of these): eps [B, h, A] = epsilon(x_t [B, h, A], t).
  void dp_epsilon(const float* x_t, float t, float* eps);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace rold::trainer
