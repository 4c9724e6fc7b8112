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
#include <string>
#include <vector>

#include <Eigen/Core>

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

// ---- random numbers -----------------------------------------------------------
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
  std::vector<T>& values() { return values_; }
  const std::vector<T>& values() const { return values_; }
  std::vector<T>& grads() { return grads_; }
  const std::vector<T>& grads() const { return grads_; }
  size_t num_trainable() const { return grads_.size(); }
  void zero_grad();

 private:
  std::vector<Entry> entries_;
  std::vector<T> values_;
  std::vector<T> grads_;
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
