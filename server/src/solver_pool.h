// graspd's own threads for the solves of callback-API calls. gRPC 1.51 runs
// callback reactions on a few threads (clamp(cores / 2, 2, 16)) that
// Health/Check and every other callback call need too, so a solve that may
// take long is handed to these `workers` threads, which finish its call.
#pragma once

#include <condition_variable>
#include <deque>
#include <functional>
#include <mutex>
#include <thread>
#include <vector>

namespace graspd {

class SolverPool {
 public:
  // `capacity` bounds the tasks waiting for a thread (admission bounds the
  // calls, so a full queue means a bug or a bound set too low).
  SolverPool(int threads, int capacity);
  // Runs every task already queued, then joins the threads.
  ~SolverPool();
  SolverPool(const SolverPool&) = delete;
  SolverPool& operator=(const SolverPool&) = delete;

  // Queues the task; false, without queuing it, when `capacity` tasks wait.
  bool Submit(std::function<void()> task);
  int capacity() const { return capacity_; }

 private:
  void Loop();

  const int capacity_;
  std::mutex mutex_;
  std::condition_variable ready_;
  std::deque<std::function<void()>> queue_;
  bool stopping_ = false;
  std::vector<std::thread> threads_;
};

}  // namespace graspd
