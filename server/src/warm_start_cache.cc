#include "warm_start_cache.h"

#include <cstring>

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

WarmStartCache::WarmStartCache(int capacity, double ttl_seconds)
    : capacity_(capacity > 0 ? static_cast<size_t>(capacity) : 0),
      ttl_(std::chrono::duration_cast<Clock::duration>(
          std::chrono::duration<double>(ttl_seconds))) {}

WarmStartCache::Lookup WarmStartCache::Get(const std::string& id, uint64_t fingerprint,
                                           grasp::ForceMatrix* forces) {
  std::lock_guard<std::mutex> lock(mutex_);
  auto it = index_.find(id);
  if (it == index_.end()) return Lookup::kMiss;
  const Entry& e = *it->second;
  if (e.fingerprint != fingerprint || now_() - e.stored > ttl_) {
    lru_.erase(it->second);
    index_.erase(it);
    return Lookup::kStale;
  }
  *forces = e.forces;
  lru_.splice(lru_.begin(), lru_, it->second);
  return Lookup::kHit;
}

void WarmStartCache::Put(const std::string& id, uint64_t fingerprint,
                         const grasp::ForceMatrix& forces) {
  if (capacity_ == 0 || id.empty()) return;
  std::lock_guard<std::mutex> lock(mutex_);
  auto it = index_.find(id);
  if (it != index_.end()) {
    Entry& e = *it->second;
    e.fingerprint = fingerprint;
    e.forces = forces;
    e.stored = now_();
    lru_.splice(lru_.begin(), lru_, it->second);
    return;
  }
  lru_.push_front(Entry{id, fingerprint, forces, now_()});
  index_[id] = lru_.begin();
  while (lru_.size() > capacity_) {
    index_.erase(lru_.back().id);
    lru_.pop_back();
  }
}

size_t WarmStartCache::size() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return lru_.size();
}

}  // namespace graspd
