#include "warm_start_cache.h"

#include <cstring>
#include <iterator>

namespace graspd {
namespace {

// FNV-1a over the bytes of the values.
struct Hasher {
  uint64_t h = 1469598103934665603ull;
  void Bytes(const void* p, size_t n) {
    const unsigned char* b = static_cast<const unsigned char*>(p);
    for (size_t i = 0; i < n; ++i) h = (h ^ b[i]) * 1099511628211ull;
  }
  void Double(double v) {
    if (v == 0.0) v = 0.0;  // +0 and -0 alike
    Bytes(&v, sizeof v);
  }
  void Vec(const Eigen::Vector3d& v) {
    for (int i = 0; i < 3; ++i) Double(v[i]);
  }
};

}  // namespace

uint64_t Fingerprint(const grasp::Grasp& grasp) {
  Hasher h;
  const uint64_t k = grasp.contacts.size();
  h.Bytes(&k, sizeof k);
  for (const grasp::Contact& c : grasp.contacts) {
    h.Vec(c.position);
    h.Vec(c.normal);
    const unsigned char flags = (c.tangent ? 1 : 0) | (c.bitangent ? 2 : 0);
    h.Bytes(&flags, 1);
    if (c.tangent) h.Vec(*c.tangent);
    if (c.bitangent) h.Vec(*c.bitangent);
    const int model = static_cast<int>(c.model);
    h.Bytes(&model, sizeof model);
    h.Double(c.friction);
    h.Double(c.torsional_friction);
    h.Double(c.max_normal_force);
  }
  return h.h;
}

WarmStartCache::WarmStartCache(int capacity, size_t max_bytes, double ttl_seconds)
    : capacity_(capacity > 0 ? static_cast<size_t>(capacity) : 0),
      max_bytes_(max_bytes),
      ttl_(
          std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(ttl_seconds))) {
}

size_t WarmStartCache::EntryBytes(const std::string& id, const grasp::ForceMatrix& forces) {
  // The id is held twice (entry and index); a list node, a hash node and an
  // age node each carry a few pointers.
  return 2 * id.size() + static_cast<size_t>(forces.size()) * sizeof(double) + sizeof(Entry) + 128;
}

void WarmStartCache::SetObserver(Observer observer) {
  std::lock_guard<std::mutex> lock(mutex_);
  observer_ = std::move(observer);
  NotifyLocked();
}

void WarmStartCache::NotifyLocked() {
  if (observer_) observer_(lru_.size(), bytes_);
}

void WarmStartCache::EraseLocked(LruList::iterator it) {
  bytes_ -= it->bytes;
  by_age_.erase(it->age);
  index_.erase(it->id);
  lru_.erase(it);
}

void WarmStartCache::PurgeExpiredLocked(Clock::time_point now) {
  // Oldest first: stop at the first entry still fresh.
  while (!by_age_.empty() && now - by_age_.front()->stored > ttl_) {
    EraseLocked(by_age_.front());
  }
}

WarmStartCache::Lookup WarmStartCache::Get(const std::string& id, uint64_t fingerprint,
                                           grasp::ForceMatrix* forces) {
  std::lock_guard<std::mutex> lock(mutex_);
  auto it = index_.find(id);
  if (it == index_.end()) return Lookup::kMiss;
  const Entry& e = *it->second;
  if (e.fingerprint != fingerprint || now_() - e.stored > ttl_) {
    EraseLocked(it->second);
    NotifyLocked();
    return Lookup::kStale;
  }
  *forces = e.forces;
  lru_.splice(lru_.begin(), lru_, it->second);
  return Lookup::kHit;
}

void WarmStartCache::Put(const std::string& id, uint64_t fingerprint,
                         const grasp::ForceMatrix& forces) {
  if (capacity_ == 0 || id.empty()) return;
  const size_t bytes = EntryBytes(id, forces);
  std::lock_guard<std::mutex> lock(mutex_);
  const Clock::time_point now = now_();
  if (auto it = index_.find(id); it != index_.end()) {
    // The id's entry again (each warm-started call stores its answer): the
    // entry is updated where it is and moved to the front of both lists,
    // without a node or a copy of the id allocated.
    const LruList::iterator e = it->second;
    if (bytes == e->bytes) {
      e->fingerprint = fingerprint;
      e->forces = forces;  // same size: no allocation
      e->stored = now;
      by_age_.splice(by_age_.end(), by_age_, e->age);
      lru_.splice(lru_.begin(), lru_, e);
      PurgeExpiredLocked(now);
      NotifyLocked();
      return;
    }
    EraseLocked(e);
  }
  PurgeExpiredLocked(now);
  if (bytes <= max_bytes_) {
    lru_.push_front(Entry{id, fingerprint, forces, now, bytes, {}});
    lru_.front().age = by_age_.insert(by_age_.end(), lru_.begin());
    index_[id] = lru_.begin();
    bytes_ += bytes;
    while (lru_.size() > capacity_ || bytes_ > max_bytes_) EraseLocked(std::prev(lru_.end()));
  }
  NotifyLocked();
}

void WarmStartCache::PurgeExpired() {
  std::lock_guard<std::mutex> lock(mutex_);
  const size_t before = lru_.size();
  PurgeExpiredLocked(now_());
  if (lru_.size() != before) NotifyLocked();
}

size_t WarmStartCache::size() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return lru_.size();
}

size_t WarmStartCache::bytes() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return bytes_;
}

}  // namespace graspd
