#include "rold/trainer/team.h"

#include <algorithm>

#if defined(__x86_64__)
#include <immintrin.h>
#endif

namespace rold::trainer {

namespace {
// About 20-60 us of spinning before an idle member sleeps or a barrier yields its core (when
// the partner was descheduled, spinning longer only delays it further).
constexpr int kSpins = 1 << 10;
inline void cpu_relax() {
#if defined(__x86_64__)
  _mm_pause();
#endif
}
}  // namespace

ThreadTeam::ThreadTeam(int threads) : n_(std::max(1, threads)) {
  for (int t = 1; t < n_; ++t) threads_.emplace_back([this, t] { member(t); });
}

ThreadTeam::~ThreadTeam() {
  stop_.store(true, std::memory_order_relaxed);
  job_gen_.fetch_add(1, std::memory_order_release);
  job_gen_.notify_all();
  for (auto& t : threads_) t.join();
}

void ThreadTeam::run(const std::function<void(int)>& f) {
  if (n_ == 1) return f(0);
  job_ = &f;
  job_gen_.fetch_add(1, std::memory_order_release);
  job_gen_.notify_all();
  f(0);
  barrier();
}

void ThreadTeam::member(int tid) {
  uint32_t seen = 0;
  for (;;) {
    uint32_t g;
    for (int i = 0; (g = job_gen_.load(std::memory_order_acquire)) == seen; ++i) {
      if (i < kSpins)
        cpu_relax();
      else
        job_gen_.wait(seen, std::memory_order_acquire);
    }
    seen = g;
    if (stop_.load(std::memory_order_relaxed)) return;
    (*job_)(tid);
    barrier();
  }
}

void ThreadTeam::barrier() {
  if (n_ == 1) return;
  const uint32_t g = barrier_gen_.load(std::memory_order_acquire);
  if (arrived_.fetch_add(1, std::memory_order_acq_rel) == n_ - 1) {
    arrived_.store(0, std::memory_order_relaxed);
    barrier_gen_.fetch_add(1, std::memory_order_release);
    return;
  }
  for (int i = 0; barrier_gen_.load(std::memory_order_acquire) == g; ++i) {
    if (i < kSpins)
      cpu_relax();
    else
      std::this_thread::yield();
  }
}

}  // namespace rold::trainer
