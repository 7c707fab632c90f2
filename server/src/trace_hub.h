// The trace hub: WatchTraces' fan-out of other callers' iterations and
// results to the watchers. Any call path publishes through a Call handle:
//
//   TraceHub::Call traced = hub.Begin(rpc, grasp_id);
//   if (traced) ...traced.Iteration([&](Iteration* out) { fill *out; })...;
//   traced.Result(response);
//
// With nobody watching, Begin is one relaxed atomic load and the handle is
// empty (no allocation, no lock, no conversion). A watcher never slows a
// solve: each has a bounded queue (kQueueEvents); an event that finds it
// full is dropped and counted, never waited for; when every watcher of a call
// is full, its iterations are not even converted.
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "grasp/v1/grasp.pb.h"
#include "metrics.h"

namespace graspd {

class TraceHub {
 public:
  // Events a watcher may have waiting: ~1024 iterations of a small grasp are
  // ~100 KB, and a watcher further behind than that is better served by
  // gaps than by old news.
  static constexpr size_t kQueueEvents = 1024;

  using EventPtr = std::shared_ptr<const grasp::v1::TraceEvent>;

  TraceHub(Metrics* metrics, int max_watchers);

  // One subscriber: its filter, its sampling and its queue.
  class Watcher {
   public:
    Watcher(std::string prefix, double sample_fraction)
        : prefix_(std::move(prefix)), sample_fraction_(sample_fraction) {}
    // Moves the waiting events into *out (empty when none came within wait);
    // false once the watcher is closed (graspd draining) and nothing is left.
    bool Take(std::vector<EventPtr>* out, std::chrono::milliseconds wait);
    uint64_t dropped() const { return dropped_.load(std::memory_order_relaxed); }

   private:
    friend class TraceHub;
    // Whether this watcher takes a call with this id (sampling counted here,
    // under the hub's lock).
    bool Wants(const std::string& grasp_id);
    // False when the queue was full (the event is dropped).
    bool Push(const EventPtr& event);
    bool HasRoom() const { return queued_.load(std::memory_order_relaxed) < kQueueEvents; }
    void Close();

    const std::string prefix_;
    const double sample_fraction_;
    double credit_ = 0;  // sampling: a call is taken each time this reaches 1
    std::mutex mutex_;
    std::condition_variable ready_;
    std::deque<EventPtr> queue_;
    std::atomic<size_t> queued_{0};  // queue_.size(), read without the lock
    bool closed_ = false;
    std::atomic<uint64_t> dropped_{0};
  };

  // A subscription, removed from the hub when destroyed.
  class Subscription {
   public:
    Subscription() = default;
    Subscription(TraceHub* hub, std::shared_ptr<Watcher> watcher)
        : hub_(hub), watcher_(std::move(watcher)) {}
    ~Subscription();
    Subscription(Subscription&& other) noexcept { *this = std::move(other); }
    Subscription& operator=(Subscription&& other) noexcept;
    explicit operator bool() const { return watcher_ != nullptr; }
    Watcher* operator->() const { return watcher_.get(); }

   private:
    TraceHub* hub_ = nullptr;
    std::shared_ptr<Watcher> watcher_;
  };

  // sample_fraction: 0 (every call) or in (0, 1]. Empty with *error set when
  // --max-watchers are watching, or graspd is draining.
  Subscription Subscribe(const std::string& prefix, double sample_fraction, std::string* error,
                         bool* draining);

  // One traced call; empty (false) when no watcher takes it.
  class Call {
   public:
    Call() = default;
    explicit operator bool() const { return !watchers_.empty(); }
    // fill(grasp::v1::Iteration*) writes the iteration; it is not called
    // when no watcher of this call has room (the event is dropped anyway).
    template <typename Fill>
    void Iteration(Fill&& fill) const {
      if (watchers_.empty()) return;
      if (!AnyRoom()) return DropAll();
      grasp::v1::TraceEvent event;
      fill(event.mutable_event()->mutable_iteration());
      Publish(&event);
    }
    void Result(const grasp::v1::SolveResponse& response) const;

   private:
    friend class TraceHub;
    void Publish(grasp::v1::TraceEvent* event) const;
    bool AnyRoom() const;
    void DropAll() const;
    TraceHub* hub_ = nullptr;
    const char* rpc_ = "";
    std::string grasp_id_;
    uint64_t call_id_ = 0;
    std::vector<std::shared_ptr<Watcher>> watchers_;
  };

  Call Begin(const char* rpc, const std::string& grasp_id) {
    if (watchers_count_.load(std::memory_order_relaxed) == 0) return Call();
    return BeginWatched(rpc, grasp_id);
  }

  // Draining: every watcher ends once it has taken what is queued; no new
  // ones.
  void CloseAll();
  int watchers() const { return watchers_count_.load(std::memory_order_relaxed); }
  int max_watchers() const { return max_watchers_; }

 private:
  Call BeginWatched(const char* rpc, const std::string& grasp_id);
  void Remove(const std::shared_ptr<Watcher>& watcher);

  Metrics* metrics_;
  const int max_watchers_;
  std::atomic<int> watchers_count_{0};
  std::mutex mutex_;
  std::vector<std::shared_ptr<Watcher>> watchers_;
  uint64_t next_call_id_ = 1;
  bool closed_ = false;
};

}  // namespace graspd
