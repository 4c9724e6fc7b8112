// A small fork/join team of threads: the inference session splits each product's columns
// over one, and data-parallel training runs one model replica on each member.
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <thread>
#include <vector>

namespace rold::trainer {

// run(f) calls f(tid) on every member (tid 0 is the caller) and returns when all are done;
// inside f, barrier() waits for the whole team. Idle members spin briefly, then sleep.
class ThreadTeam {
 public:
  explicit ThreadTeam(int threads);
  ~ThreadTeam();
  ThreadTeam(const ThreadTeam&) = delete;
  ThreadTeam& operator=(const ThreadTeam&) = delete;
  int size() const { return n_; }
  void run(const std::function<void(int)>& f);
  void barrier();

 private:
  void member(int tid);
  int n_;
  std::vector<std::thread> threads_;
  const std::function<void(int)>* job_ = nullptr;
  std::atomic<uint32_t> job_gen_{0};
  std::atomic<int> arrived_{0};
  std::atomic<uint32_t> barrier_gen_{0};
  std::atomic<bool> stop_{false};
};

}  // namespace rold::trainer
