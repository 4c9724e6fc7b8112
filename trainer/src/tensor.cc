#include "rold/trainer/tensor.h"

#include <algorithm>
#include <cstdlib>
#include <cstring>
#include <malloc.h>
#include <numbers>

namespace rold::trainer {

Rng::Rng(uint64_t seed) {
  for (auto& s : s_) s = shards::splitmix64_next(&seed);
}

uint64_t Rng::next_u64() { return shards::xoshiro256ss_next(s_); }

double Rng::uniform() { return static_cast<double>(next_u64() >> 11) * 0x1.0p-53; }

double Rng::normal() {
  if (has_spare_) {
    has_spare_ = false;
    return spare_;
  }
  double u1 = uniform();
  while (u1 <= 0.0) u1 = uniform();
  const double u2 = uniform();
  const double r = std::sqrt(-2.0 * std::log(u1));
  spare_ = r * std::sin(2.0 * std::numbers::pi * u2);
  has_spare_ = true;
  return r * std::cos(2.0 * std::numbers::pi * u2);
}

template <class T>
typename ParamStore<T>::Id ParamStore<T>::declare(std::string name, std::vector<int64_t> shape,
                                                  bool trainable) {
  assert(!finalized_);
  Entry e;
  e.name = std::move(name);
  e.size = 1;
  for (int64_t s : shape) e.size *= static_cast<size_t>(s);
  e.shape = std::move(shape);
  e.trainable = trainable;
  entries_.push_back(std::move(e));
  return entries_.size() - 1;
}

template <class T>
void ParamStore<T>::finalize() {
  assert(!finalized_);
  size_t off = 0;
  for (auto& e : entries_)
    if (e.trainable) { e.offset = off; off += e.size; }
  const size_t n_trainable = off;
  for (auto& e : entries_)
    if (!e.trainable) { e.offset = off; off += e.size; }
  values_.assign(off, T(0));
  grads_.assign(n_trainable, T(0));
  finalized_ = true;
}

template <class T>
const typename ParamStore<T>::Entry* ParamStore<T>::find(const std::string& name) const {
  for (const auto& e : entries_)
    if (e.name == name) return &e;
  return nullptr;
}

template <class T>
void ParamStore<T>::zero_grad() {
  std::fill(grads_.begin(), grads_.end(), T(0));
}

template <class T>
T* Arena<T>::alloc(size_t n) {
  n = (n + 15) & ~size_t{15};  // keep every buffer 64-byte aligned
  while (block_ < blocks_.size()) {
    if (used_ + n <= blocks_[block_].size) {
      T* p = blocks_[block_].data.get() + used_;
      used_ += n;
      return p;
    }
    ++block_;
    used_ = 0;
  }
  Block b;
  b.size = std::max(n, block_elems_);
  T* raw = static_cast<T*>(std::aligned_alloc(64, b.size * sizeof(T)));
  assert(raw != nullptr);
  b.data = std::unique_ptr<T[], void (*)(T*)>(raw, [](T* p) { std::free(p); });
  blocks_.push_back(std::move(b));
  block_ = blocks_.size() - 1;
  used_ = n;
  return blocks_[block_].data.get();
}

template <class T>
T* Arena<T>::alloc_zero(size_t n) {
  T* p = alloc(n);
  std::memset(static_cast<void*>(p), 0, n * sizeof(T));
  return p;
}

template <class T>
size_t Arena<T>::capacity() const {
  size_t c = 0;
  for (const auto& b : blocks_) c += b.size;
  return c;
}

void tune_process_allocator() {
  mallopt(M_MMAP_THRESHOLD, 1 << 30);
  mallopt(M_TRIM_THRESHOLD, 1 << 30);
}

template class ParamStore<float>;
template class ParamStore<double>;
template class Arena<float>;
template class Arena<double>;

}  // namespace rold::trainer
