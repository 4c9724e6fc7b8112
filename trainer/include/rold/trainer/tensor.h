// Storage for the numeric core: row-major matrix views, the parameter store (all
// parameters of a model in one buffer, all trainable gradients in another), the
// activation arena (bump allocator whose blocks are kept across steps), and the
// deterministic random generator every stochastic layer takes explicitly.
#pragma once

#include <cassert>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <new>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "rold/shards/hash.h"

namespace rold::trainer {

// ---- matrix views -----------------------------------------------------------
template <class T>
using RowMat = Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
template <class T>
using MatMap = Eigen::Map<RowMat<T>>;
template <class T>
using CMatMap = Eigen::Map<const RowMat<T>>;
template <class T>
using StrMap = Eigen::Map<RowMat<T>, 0, Eigen::OuterStride<>>;
template <class T>
using CStrMap = Eigen::Map<const RowMat<T>, 0, Eigen::OuterStride<>>;
template <class T>
using VecMap = Eigen::Map<Eigen::Matrix<T, Eigen::Dynamic, 1>>;
template <class T>
using CVecMap = Eigen::Map<const Eigen::Matrix<T, Eigen::Dynamic, 1>>;

// ---- aligned storage -----------------------------------------------------------
// 64-byte aligned vectors for parameters, gradients and optimizer state. Eigen's
// vectorized loops and reductions peel a head that depends on the address modulo 64, so
// with malloc's 16-byte alignment the same model could sum in a different order in
// another process (or after another allocation history), and a resumed run would drift from
// an uninterrupted one in the last bits. A fixed alignment makes the arithmetic repeatable.
template <class T, size_t Align = 64>
struct AlignedAllocator {
  using value_type = T;
  template <class U>
  struct rebind {
    using other = AlignedAllocator<U, Align>;
  };
  AlignedAllocator() = default;
  template <class U>
  AlignedAllocator(const AlignedAllocator<U, Align>&) {}
  T* allocate(size_t n) {
    void* p = ::operator new(n * sizeof(T), std::align_val_t(Align));
    return static_cast<T*>(p);
  }
  void deallocate(T* p, size_t) { ::operator delete(p, std::align_val_t(Align)); }
  template <class U>
  bool operator==(const AlignedAllocator<U, Align>&) const { return true; }
};
template <class T>
using AlignedVector = std::vector<T, AlignedAllocator<T>>;

// ---- random numbers -----------------------------------------------------------
// shards::splitmix64: Rng's seeding steps it; the data split, the window sampler and dropout
// masks hash with it.
using shards::splitmix64;

// splitmix64-seeded xoshiro256**: the same seed gives the same stream everywhere.
class Rng {
 public:
  explicit Rng(uint64_t seed = 0x5eedULL);
  uint64_t next_u64();
  // Uniform in [0, 1).
  double uniform();
  // true with probability p (53-bit resolution), cheaper than uniform() < p.
  bool bernoulli(uint64_t threshold) { return (next_u64() >> 11) < threshold; }
  static uint64_t bernoulli_threshold(double p) { return uint64_t(p * 0x1.0p53); }
  // Standard normal (Box-Muller, both values used).
  double normal();

  // The whole generator state, for checkpoints (a restored Rng continues the same stream).
  struct State {
    uint64_t s[4];
    bool has_spare;
    double spare;
  };
  State state() const { return {{s_[0], s_[1], s_[2], s_[3]}, has_spare_, spare_}; }
  void set_state(const State& st) {
    for (int i = 0; i < 4; ++i) s_[i] = st.s[i];
    has_spare_ = st.has_spare;
    spare_ = st.spare;
  }

 private:
  uint64_t s_[4];
  bool has_spare_ = false;
  double spare_ = 0.0;
};

// ---- parameter store ------------------------------------------------------------
// Parameters are declared (name, shape, trainable) while a model is built, then
// finalize() lays them out: trainable ones first, contiguous, so that the gradient
// buffer (trainable only) is one block an MPI_Allreduce can reduce in one call.
template <class T>
class ParamStore {
 public:
  struct Entry {
    std::string name;
    std::vector<int64_t> shape;
    size_t size = 0;
    size_t offset = 0;  // into values(); for trainable entries also into grads()
    bool trainable = true;
  };
  using Id = size_t;

  Id declare(std::string name, std::vector<int64_t> shape, bool trainable = true);
  void finalize();
  bool finalized() const { return finalized_; }

  T* value(Id id) { assert(finalized_); return values_.data() + entries_[id].offset; }
  const T* value(Id id) const { assert(finalized_); return values_.data() + entries_[id].offset; }
  // nullptr for a frozen parameter: backward passes skip its gradient.
  T* grad(Id id) {
    assert(finalized_);
    return entries_[id].trainable ? grads_.data() + entries_[id].offset : nullptr;
  }

  const std::vector<Entry>& entries() const { return entries_; }
  const Entry* find(const std::string& name) const;
  AlignedVector<T>& values() { return values_; }
  const AlignedVector<T>& values() const { return values_; }
  AlignedVector<T>& grads() { return grads_; }
  const AlignedVector<T>& grads() const { return grads_; }
  size_t num_trainable() const { return grads_.size(); }
  void zero_grad();

 private:
  std::vector<Entry> entries_;
  AlignedVector<T> values_;
  AlignedVector<T> grads_;
  bool finalized_ = false;
};

// ---- activation arena -------------------------------------------------------------
// Bump allocator. reset() rewinds without freeing, so a training step that makes the
// same requests as the previous one allocates nothing. Blocks are 64-byte aligned.
template <class T>
class Arena {
 public:
  explicit Arena(size_t block_elems = size_t{1} << 20) : block_elems_(block_elems) {}
  T* alloc(size_t n);
  T* alloc_zero(size_t n);
  void reset() { block_ = 0; used_ = 0; }
  size_t num_blocks() const { return blocks_.size(); }
  size_t capacity() const;

 private:
  struct Block {
    std::unique_ptr<T[], void (*)(T*)> data{nullptr, nullptr};
    size_t size = 0;
  };
  size_t block_elems_;
  std::vector<Block> blocks_;
  size_t block_ = 0;
  size_t used_ = 0;
};

// Keeps freed large blocks in the process heap (glibc mallopt: no mmap/munmap per block),
// so Eigen's per-product packing buffers do not fault fresh pages (~10 us each here) on
// every training step. Process-wide: call once from an executable's main.
void tune_process_allocator();

}  // namespace rold::trainer
