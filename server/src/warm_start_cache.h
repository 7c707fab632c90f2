// The warm-start cache: the last answer per grasp id, keyed also by a
// fingerprint of the grasp's geometry and friction so that a changed grasp
// under the same id is never warm-started from stale forces. Bounded in
// entries and in bytes (least recently used evicted first), entries expire
// after a time-to-live and expired ones are purged; thread-safe.
#pragma once

#include <chrono>
#include <cstdint>
#include <functional>
#include <list>
#include <mutex>
#include <string>
#include <unordered_map>

#include "grasp/core/types.h"

namespace graspd {

// 64-bit fingerprint of everything in a grasp that shapes its forces.
uint64_t Fingerprint(const grasp::Grasp& grasp);

class WarmStartCache {
 public:
  using Clock = std::chrono::steady_clock;
  // Told the new totals after every change (under the cache's lock: keep it
  // cheap, e.g. setting a gauge).
  using Observer = std::function<void(size_t entries, size_t bytes)>;

  WarmStartCache(int capacity, size_t max_bytes, double ttl_seconds);

  enum class Lookup { kHit, kMiss, kStale };  // stale: changed grasp or expired

  // The cached forces for id when the fingerprint matches and the entry is
  // fresh. A stale entry is dropped.
  Lookup Get(const std::string& id, uint64_t fingerprint, grasp::ForceMatrix* forces);
  // Stores (or replaces) id's forces; an entry larger than the byte bound
  // on its own is not kept.
  void Put(const std::string& id, uint64_t fingerprint, const grasp::ForceMatrix& forces);
  // Drops every expired entry (also done on each Put).
  void PurgeExpired();
  size_t size() const;
  size_t bytes() const;

  void SetObserver(Observer observer);
  // What one entry is charged: its id, its forces and the bookkeeping.
  static size_t EntryBytes(const std::string& id, const grasp::ForceMatrix& forces);

  // For tests: the clock used to judge freshness.
  void SetClockForTesting(std::function<Clock::time_point()> now) { now_ = std::move(now); }

 private:
  struct Entry;
  using LruList = std::list<Entry>;
  struct Entry {
    std::string id;
    uint64_t fingerprint;
    grasp::ForceMatrix forces;
    Clock::time_point stored;
    size_t bytes;
    std::list<LruList::iterator>::iterator age;  // its place in by_age_
  };

  void EraseLocked(LruList::iterator it);
  void PurgeExpiredLocked(Clock::time_point now);
  void NotifyLocked();

  const size_t capacity_;
  const size_t max_bytes_;
  const Clock::duration ttl_;
  std::function<Clock::time_point()> now_ = [] { return Clock::now(); };
  Observer observer_;
  mutable std::mutex mutex_;
  LruList lru_;                          // front: most recently used
  std::list<LruList::iterator> by_age_;  // front: stored longest ago
  std::unordered_map<std::string, LruList::iterator> index_;
  size_t bytes_ = 0;
};

}  // namespace graspd
