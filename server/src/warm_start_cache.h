// The warm-start cache: the last answer per grasp id, keyed also by a
// fingerprint of the grasp's geometry and friction so that a changed grasp
// under the same id is never warm-started from stale forces. Bounded (LRU)
// with a time-to-live; thread-safe.
#pragma once

#include <chrono>
#include <functional>
#include <cstdint>
#include <list>
#include <mutex>
#include <optional>
#include <string>
#include <unordered_map>

#include "grasp/core/types.h"

namespace graspd {

// 64-bit fingerprint of everything in a grasp that shapes its forces.
uint64_t Fingerprint(const grasp::Grasp& grasp);

class WarmStartCache {
 public:
  using Clock = std::chrono::steady_clock;

  WarmStartCache(int capacity, double ttl_seconds);

  enum class Lookup { kHit, kMiss, kStale };  // stale: changed grasp or expired

  // The cached forces for id when the fingerprint matches and the entry is
  // fresh. A stale entry is dropped.
  Lookup Get(const std::string& id, uint64_t fingerprint, grasp::ForceMatrix* forces);
  void Put(const std::string& id, uint64_t fingerprint, const grasp::ForceMatrix& forces);
  size_t size() const;

  // For tests: the clock used to judge freshness.
  void SetClockForTesting(std::function<Clock::time_point()> now) { now_ = std::move(now); }

 private:
  struct Entry {
    std::string id;
    uint64_t fingerprint;
    grasp::ForceMatrix forces;
    Clock::time_point stored;
  };
  const size_t capacity_;
  const Clock::duration ttl_;
  std::function<Clock::time_point()> now_ = [] { return Clock::now(); };
  mutable std::mutex mutex_;
  std::list<Entry> lru_;  // front: most recently used
  std::unordered_map<std::string, std::list<Entry>::iterator> index_;
};

}  // namespace graspd
